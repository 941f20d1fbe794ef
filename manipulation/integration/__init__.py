"""Integration: the diagram builders of thesis figs. 6-1, 6-2 and 6-3, the module swaps, the
tracker and the cloud-clearing diagram: the one place that wires station, perception and
planning together (the layers are in docs/design.md).

- `full_stack`: `BuildFullStackDiagram` (fig. 6-1: station, perception, ObjectPoseTracker,
  BehaviorTree, RobotPlanRunner; simulated or on the hardware station's LCM interface) and
  `BuildPerceptionDiagram` (fig. 6-2: station and perception, with the ground truth to compare).
- `ground_truth`: `BuildGroundTruthPlanningDiagram` (fig. 6-3: planning on the simulator's poses)
  and `GroundTruthPoseBundle`.
- `modules`: the modules' ports (the contract of docs/ports.md, `MODULE_PORTS`) and
  `CheckModulePorts`, which every replacement passes before it is wired in (thesis 6.1.2).
- `tracker`: `ObjectPoseTracker`, the perceived poses held between perception updates and the
  held object carried with the hand.
- `wiring`: the pieces the builders share (`AddStation`, `AddPerception`, `AddPlanning`).
- `cloud_diagram`: `BuildCloudClearingDiagram`, the station, its merged cloud and a tree that
  grasps from the cloud alone (nothing recognised).
The tasks that run on these diagrams (stowing, clutter clearing, the benchmark, the demo) are
`manipulation.tasks`.

`import manipulation.integration` does not load torch: the DOPE estimator is imported when a
builder first makes one.
"""

from manipulation.integration.full_stack import (
    PERCEPTION_PERIOD,
    BuildFullStackDiagram,
    BuildPerceptionDiagram,
    FullStackDiagram,
    PerceptionDiagram,
)
from manipulation.integration.ground_truth import (
    BuildGroundTruthPlanningDiagram,
    GroundTruthPlanningDiagram,
    GroundTruthPoseBundle,
)
from manipulation.integration.modules import MODULE_PORTS, CheckModulePorts, ModulePortError
from manipulation.integration.tracker import ObjectPoseTracker
from manipulation.integration.wiring import MakeStationPoseEstimator, MakeStationPoseRefinement

__all__ = [
    "BuildFullStackDiagram",
    "BuildGroundTruthPlanningDiagram",
    "BuildPerceptionDiagram",
    "CheckModulePorts",
    "FullStackDiagram",
    "GroundTruthPlanningDiagram",
    "GroundTruthPoseBundle",
    "MODULE_PORTS",
    "MakeStationPoseEstimator",
    "MakeStationPoseRefinement",
    "ModulePortError",
    "ObjectPoseTracker",
    "PERCEPTION_PERIOD",
    "PerceptionDiagram",
]
