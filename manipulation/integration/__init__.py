"""Integration: the full-stack builders (thesis figs. 6-1, 6-2, 6-3), tasks and benchmarks — the one place that wires station, perception and planning together.

- `full_stack`: `BuildFullStackDiagram` (fig. 6-1: station, perception, ObjectPoseTracker,
  BehaviorTree, RobotPlanRunner; simulated or on the hardware station's LCM interface) and
  `BuildPerceptionDiagram` (fig. 6-2: station and perception, with the ground truth to compare).
- `ground_truth`: `BuildGroundTruthPlanningDiagram` (fig. 6-3: planning on the simulator's poses)
  and `GroundTruthPoseBundle`.
- `modules`: the modules' ports (design.md's contract table, `MODULE_PORTS`) and
  `CheckModulePorts`, which every replacement passes before it is wired in (thesis 6.1.2).
- `tracker`: `ObjectPoseTracker`, the perceived poses held between perception updates and the
  held object carried with the hand.
- `wiring`: the pieces the three builders share (`AddStation`, `AddPerception`, `AddPlanning`).
- `tasks`: `run_stowing_with_perception`, the stowing task on the full stack.
- `clutter`: `run_clutter_clearing`, the clutter-clearing task (thesis 6.2.1) on ground truth,
  on the full stack, or from the point cloud alone (`cloud_clearing`: grasps chosen on the
  merged cloud, nothing recognised); `benchmark`, its seeded sweep
  (`python -m manipulation.integration.benchmark`).
- `demo`: the headless full-stack stowing demo (`python -m manipulation.integration.demo`).

`import manipulation.integration` does not load torch: the DOPE estimator is imported when a
builder first makes one.
"""

from manipulation.integration.ground_truth import (
    BuildGroundTruthPlanningDiagram,
    GroundTruthPlanningDiagram,
    GroundTruthPoseBundle,
)
from manipulation.integration.modules import MODULE_PORTS, CheckModulePorts, ModulePortError
from manipulation.integration.tracker import ObjectPoseTracker
from manipulation.integration.full_stack import (
    PERCEPTION_PERIOD,
    BuildFullStackDiagram,
    BuildPerceptionDiagram,
    FullStackDiagram,
    PerceptionDiagram,
)
from manipulation.integration.wiring import MakeStationPoseEstimator, MakeStationPoseRefinement

__all__ = ["BuildFullStackDiagram", "BuildGroundTruthPlanningDiagram", "BuildPerceptionDiagram",
           "CheckModulePorts", "FullStackDiagram", "GroundTruthPlanningDiagram",
           "GroundTruthPoseBundle", "MODULE_PORTS", "MakeStationPoseEstimator",
           "MakeStationPoseRefinement", "ModulePortError", "ObjectPoseTracker",
           "PERCEPTION_PERIOD", "PerceptionDiagram", "run_clutter_clearing",
           "run_stowing_with_perception"]


def __getattr__(name):
    # tasks imports planning.stowing, clutter the planning behaviours; load them on first use.
    if name == "run_stowing_with_perception":
        from manipulation.integration.tasks import run_stowing_with_perception

        return run_stowing_with_perception
    if name == "run_clutter_clearing":
        from manipulation.integration.clutter import run_clutter_clearing

        return run_clutter_clearing
    raise AttributeError(f"module 'manipulation.integration' has no attribute {name!r}")
