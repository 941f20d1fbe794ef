"""The full stack (thesis fig. 6-1) and its perception-only sub-diagram (fig. 6-2).

    station camera images -> DepthImageToPointCloud (per camera) -> PointCloudConcatenation
    station camera_0_rgb_image -> pose estimator (DOPE) -> pose_bundle
    pose_bundle, point_cloud -> PoseRefinement -> refined_pose_bundle
    refined_pose_bundle -> ObjectPoseTracker -> BehaviorTree -> RobotPlanRunner -> station

It uses only the station's hardware ports, so it runs on the simulated station and, with
`hardware=True`, on the LCM interface of a real one (docs/design.md); the ground-truth diagram
(fig. 6-3, `ground_truth.py`) is its planning half, from the same pieces (`wiring.py`). Every
module is an argument whose default is the thesis's, checked against the port contract before
it is wired in by name (`modules.py`), e.g. `pose_estimator=lambda station:
GroundTruthPoseBundle(station.plant()), refinement=None`. Perception is sampled every
PERCEPTION_PERIOD, not at every tick; the held object comes from the hand (tracker.py). The
doors' poses come from the station's measured state in simulation and from the scenario's
`cabinet_doors_open_deg` on hardware: a deliberate simplification, since the perception finds
the objects only. On hardware too the runner latches the arm's position at its first update,
after the LCM receivers have taken in the robot's first status.
"""

from __future__ import annotations

import dataclasses

from pydrake.common.value import Value
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort, System
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from manipulation.integration.ground_truth import GroundTruthPoseBundle
from manipulation.integration.modules import ConnectModule, MakeModule
from manipulation.integration.tracker import ObjectPoseTracker
from manipulation.integration.wiring import (
    WSG_FORCE_LIMIT,
    AddPerception,
    AddPlanning,
    AddStation,
    ConnectGripper,
    ConnectPlanRunner,
    MakeStationPlanRunner,
    MakeStationPoseEstimator,
    MakeStationPoseRefinement,
    PerceptionStack,
)
from manipulation.planning.behaviors import RobotModel

# How often the full stack looks (s of simulated time). A look (rendering the three cameras,
# merging their clouds, the network and ICP for every object) costs far more wall time than a
# tick of the tree (10 Hz), so looking at every tick would make each task many times slower.
# Nothing the tree plans with moves unless the robot moves it (and the held object is tracked
# from the hand), each stage of a plan lasts one to a few seconds, and a can knocked out of the
# hand is seen again within a period.
PERCEPTION_PERIOD = 1.0


def door_poses_from_scenario(robot_model: RobotModel) -> dict:
    """The doors' poses X_WD at the scenario's `cabinet_doors_open_deg` (the robot model's
    default configuration): what is known of them without a sensor."""
    plant = robot_model.plant
    context = plant.CreateDefaultContext()
    return {
        d: plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(d)) for d in robot_model.doors
    }


def AddDoorPoses(
    builder: DiagramBuilder, station, robot_model: RobotModel, door_poses="station"
) -> OutputPort | None:
    """Adds the source of the doors' poses and returns its port (None: no doors).
    `door_poses="station"`: in simulation GroundTruthPoseBundle of the doors on the station's
    `body_poses` (the measured door state), on hardware a constant at the scenario's door
    angles; or a System (or function station -> System) with a `pose_bundle` output, checked
    against the contract table (`door_poses`); or None."""
    if door_poses is None or not robot_model.doors:
        return None
    if isinstance(door_poses, str):
        if door_poses != "station":
            raise ValueError(f"door_poses must be 'station', a System or None, got {door_poses!r}")
        if station.hardware:
            source = builder.AddNamedSystem(
                "door_poses", ConstantValueSource(Value(door_poses_from_scenario(robot_model)))
            )
            return source.get_output_port()
        door_poses = GroundTruthPoseBundle(station.plant(), list(robot_model.doors))
    system = MakeModule("door_poses", door_poses, station, simulation=not station.hardware)
    builder.AddNamedSystem("door_poses", system)
    ConnectModule(
        builder, "door_poses", system, {"body_poses": lambda: station.GetOutputPort("body_poses")}
    )
    return system.GetOutputPort("pose_bundle")


def AddPointCloudVisualizer(
    builder: DiagramBuilder,
    meshcat,
    point_cloud: OutputPort,
    publish_period: float,
    path: str = "point_cloud",
) -> System:
    """Drake's MeshcatPointCloudVisualizer on the merged cloud, publishing every
    `publish_period` (each publish renders the cameras again: keep it at the perception
    period). It only publishes, so the simulation is the same with or without it."""
    from pydrake.geometry import MeshcatPointCloudVisualizer

    visualizer = builder.AddNamedSystem(
        "point_cloud_visualizer", MeshcatPointCloudVisualizer(meshcat, path, publish_period)
    )
    builder.Connect(point_cloud, visualizer.cloud_input_port())
    return visualizer


@dataclasses.dataclass
class FullStackDiagram:
    """The built diagram of thesis fig. 6-1 and handles to its parts (`refinement` is None
    without one, `door_poses` None without doors)."""

    diagram: Diagram
    station: Diagram
    robot_model: RobotModel
    pose_estimator: System
    refinement: System | None
    tracker: ObjectPoseTracker
    behavior_tree: System
    plan_runner: System
    door_poses: OutputPort | None = None
    point_cloud: OutputPort | None = None

    def subcontexts(self, root_context):
        """(station context, plant context) inside a root context of `diagram` (simulation;
        the plant context is None on a hardware station)."""
        station_context = self.station.GetMyContextFromRoot(root_context)
        if self.station.hardware:
            return station_context, None
        return station_context, self.station.plant().GetMyContextFromRoot(root_context)

    def pose_bundle(self, root_context) -> dict:
        """What the tree sees now: the tracker's output."""
        return self.tracker.GetOutputPort("pose_bundle").Eval(
            self.tracker.GetMyContextFromRoot(root_context)
        )


def BuildFullStackDiagram(
    scenario,
    root=None,
    meshcat=None,
    *,
    pose_estimator=MakeStationPoseEstimator,
    refinement=MakeStationPoseRefinement,
    behavior_tree=None,
    plan_runner=None,
    door_poses="station",
    perception_period: float = PERCEPTION_PERIOD,
    tick_period: float = 0.1,
    control_period: float = 0.005,
    object_names=None,
    estimator_camera: str | None = None,
    hardware: bool = False,
    lcm=None,
    wait_for_robot: float = 10.0,
    show_point_cloud: bool = False,
    wsg_force_limit: float = WSG_FORCE_LIMIT,
    keep_history: bool = False,
    perceive_only_when_still: bool = False,
    perceive_from_home: bool = False,
    tree_point_cloud: bool = False,
    point_cloud_colors: bool = True,
) -> FullStackDiagram:
    """Thesis fig. 6-1 (module docstring): station, perception, tracker, tree, runner.

    - `scenario`: a Scenario or a scenario file name. `hardware=True` builds the station's LCM
      interface instead of the simulation (`lcm`, `wait_for_robot`: MakeManipulationStation's).
    - `root`: the tree's root Behaviour, or a function robot_model -> root (the RobotModel is
      the simulated station, or on hardware one built from the scenario).
    - `pose_estimator` (default: DOPE on camera `estimator_camera`, "0") and `refinement`
      (default: PoseRefinement of the scenario's objects; None: no refinement): a System, or a
      function station -> System; the estimator may read `rgb_image` or, in simulation, the
      ground truth `body_poses` (GroundTruthPoseBundle in its place).
    - `behavior_tree` (default: a BehaviorTree of `root`, ticking every `tick_period`, about
      `object_names`, default every manipuland) and `plan_runner` (default: a RobotPlanRunner
      every `control_period`): a System, or a function robot_model -> System.
    - `door_poses`: where the doors' poses come from (`AddDoorPoses`): by default the
      station's measured door state in simulation, the scenario's door angles on hardware —
      a deliberate simplification: the perception does not look at the doors.
    - `perception_period` (s): how often the tracker samples the refined bundle (see
      PERCEPTION_PERIOD for why 1 s); the tracker updates the held object every tick.
      `keep_history` records the perceived bundles (ObjectPoseTracker.history);
      `perceive_only_when_still` holds a sample while the arm moves (the tracker's
      `only_when_still`), `perceive_from_home` until it stands still at home (the tracker's
      `look_from`, the robot model's q_home).
    - `tree_point_cloud`: the default BehaviorTree reads the merged cloud too (its
      blackboard's `point_cloud`: the clutter tree grasps from it first, then on the poses).
      `point_cloud_colors=False`: the merged cloud without colours, where nothing reads them
      (AddPerception).
    - With `meshcat`, the simulated station draws the scene and its contact forces there, and
      `show_point_cloud` adds the merged cloud, published at the perception period.

    Every replacement is checked against the contract table (modules.MODULE_PORTS) before it
    is connected: a port that does not match raises ModulePortError naming it.
    """
    _check_tree_arguments(root, behavior_tree)
    builder = DiagramBuilder()
    station, robot_model = AddStation(
        builder, scenario, meshcat, hardware=hardware, lcm=lcm, wait_for_robot=wait_for_robot
    )
    perception = AddPerception(
        builder,
        station,
        pose_estimator=pose_estimator,
        refinement=refinement,
        estimator_camera=estimator_camera,
        point_cloud=(show_point_cloud and meshcat is not None) or tree_point_cloud,
        point_cloud_colors=point_cloud_colors,
    )
    tracker, doors = _AddTracker(
        builder,
        station,
        robot_model,
        perception,
        door_poses,
        perception_period,
        tick_period,
        hardware,
        keep_history,
        perceive_only_when_still,
        perceive_from_home,
    )
    planning = AddPlanning(
        builder,
        station,
        robot_model,
        tracker.GetOutputPort("pose_bundle"),
        root,
        object_names=object_names,
        tick_period=tick_period,
        behavior_tree=behavior_tree,
        plan_runner=plan_runner,
        control_period=control_period,
        wsg_force_limit=wsg_force_limit,
        point_cloud=perception.point_cloud if tree_point_cloud else None,
    )
    if show_point_cloud and meshcat is not None:
        AddPointCloudVisualizer(builder, meshcat, perception.point_cloud, perception_period)
    diagram = builder.Build()
    diagram.set_name("full_stack")
    return FullStackDiagram(
        diagram,
        station,
        robot_model,
        perception.pose_estimator,
        perception.refinement,
        tracker,
        planning.behavior_tree,
        planning.plan_runner,
        doors,
        perception.point_cloud,
    )


def _check_tree_arguments(root, behavior_tree) -> None:
    """Raises TypeError unless exactly one of the tree's `root` and `behavior_tree` is given."""
    if (root is None) == (behavior_tree is None):
        raise TypeError(
            "give the tree's root (a py_trees Behaviour, or a function robot_model "
            "-> Behaviour) or a behavior_tree System, one of them"
        )


def _AddTracker(
    builder: DiagramBuilder,
    station,
    robot_model: RobotModel,
    perception: PerceptionStack,
    door_poses,
    perception_period: float,
    tick_period: float,
    hardware: bool,
    keep_history: bool,
    perceive_only_when_still: bool,
    perceive_from_home: bool,
) -> tuple[ObjectPoseTracker, OutputPort | None]:
    """Adds the ObjectPoseTracker on the perceived bundle, the arm, the fingers and the doors."""
    tracker = builder.AddNamedSystem(
        "object_pose_tracker",
        ObjectPoseTracker(
            robot_model,
            perception_period,
            tick_period,
            sample_at_initialization=not hardware,
            keep_history=keep_history,
            only_when_still=perceive_only_when_still,
            look_from=robot_model.q_home if perceive_from_home else None,
        ),
    )
    builder.Connect(perception.pose_bundle, tracker.GetInputPort("pose_bundle"))
    builder.Connect(
        station.GetOutputPort("iiwa_position_measured"), tracker.GetInputPort("iiwa_position")
    )
    builder.Connect(station.GetOutputPort("wsg_state_measured"), tracker.GetInputPort("wsg_state"))
    doors = AddDoorPoses(builder, station, robot_model, door_poses)
    if doors is not None:
        builder.Connect(doors, tracker.GetInputPort("door_poses"))
    return tracker, doors


# --- Perception only (fig. 6-2) ---------------------------------------------------------------


@dataclasses.dataclass
class PerceptionDiagram:
    """The built diagram of thesis fig. 6-2 and handles to its parts. Its output ports:
    `pose_bundle` (the estimator's), `refined_pose_bundle` (with a refinement),
    `point_cloud` (the merged cloud, if the refinement reads it or it is shown),
    `annotated_image` (if the estimator has one) and, in
    simulation, `ground_truth_pose_bundle` (every manipuland's true pose)."""

    diagram: Diagram
    station: Diagram
    pose_estimator: System
    refinement: System | None
    ground_truth: GroundTruthPoseBundle | None

    def errors(self, root_context, model_points: int = 2000) -> dict:
        """{object: {"estimate": pose_error, "refined": pose_error}} against the ground truth
        (simulation), for every manipuland the bundle has; ADD-S (`pose_error(...,
        symmetric=True)`: the estimator tells the objects only up to their symmetries)."""
        if self.ground_truth is None:
            raise RuntimeError("no ground truth on a hardware station")
        context = self.diagram.GetMyContextFromRoot(root_context)
        truth = self.diagram.GetOutputPort("ground_truth_pose_bundle").Eval(context)
        out = {}
        for label in ("pose_bundle", "refined_pose_bundle"):
            if not self.diagram.HasOutputPort(label):
                continue
            bundle = self.diagram.GetOutputPort(label).Eval(context)
            key = "estimate" if label == "pose_bundle" else "refined"
            for name, error in pose_errors(bundle, truth, model_points).items():
                out.setdefault(name, {})[key] = error
        return out


def pose_errors(estimated: dict, truth: dict, model_points: int = 2000) -> dict:
    """pose_error of every object in both `estimated` and `truth` (YCB objects, by name):
    ADD-S (symmetric=True: the estimator tells objects apart only up to their symmetries),
    over `model_points` points of the object's model (ADD-S cannot be smaller than their
    spacing: about 4 mm for the soup can at 500)."""
    from manipulation.models import YCB_OBJECTS
    from manipulation.perception import model_point_cloud, pose_error

    errors = {}
    for name, X_true in truth.items():
        if name in estimated and name in YCB_OBJECTS:
            errors[name] = pose_error(
                X_true, estimated[name], model_point_cloud(name, model_points), symmetric=True
            )
    return errors


def BuildPerceptionDiagram(
    scenario,
    meshcat=None,
    *,
    pose_estimator=MakeStationPoseEstimator,
    refinement=MakeStationPoseRefinement,
    estimator_camera: str | None = None,
    show_point_cloud: bool = False,
    publish_period: float = 1.0,
    hardware: bool = False,
    lcm=None,
    wait_for_robot: float = 10.0,
) -> PerceptionDiagram:
    """Thesis fig. 6-2: the station and the perception stack of the full stack (the same
    `AddPerception`, the same module arguments), without planning: the arm holds where it
    is (a RobotPlanRunner with no plan), the fingers at the scenario's opening. The results
    are the diagram's output ports (see PerceptionDiagram); in simulation the ground truth is
    one of them, to compare with (`PerceptionDiagram.errors`). The outputs are computed when
    they are evaluated. With `meshcat`, the simulated station draws the scene and contacts,
    and `show_point_cloud` the merged cloud every `publish_period` (s)."""
    builder = DiagramBuilder()
    station, robot_model = AddStation(
        builder, scenario, meshcat, hardware=hardware, lcm=lcm, wait_for_robot=wait_for_robot
    )
    perception = AddPerception(
        builder,
        station,
        pose_estimator=pose_estimator,
        refinement=refinement,
        estimator_camera=estimator_camera,
        point_cloud=show_point_cloud,
    )
    hold = builder.AddNamedSystem("hold_arm", MakeStationPlanRunner(station, robot_model))
    ConnectPlanRunner(builder, station, hold, plan_data=None)
    fingers = builder.AddNamedSystem(
        "wsg_position", ConstantVectorSource([station.scenario.wsg_initial_position])
    )
    ConnectGripper(builder, station, fingers.get_output_port())

    estimator = perception.pose_estimator
    builder.ExportOutput(estimator.GetOutputPort("pose_bundle"), "pose_bundle")
    if perception.refinement is not None:
        builder.ExportOutput(perception.pose_bundle, "refined_pose_bundle")
    if perception.point_cloud is not None:
        builder.ExportOutput(perception.point_cloud, "point_cloud")
    if estimator.HasOutputPort("annotated_image"):
        builder.ExportOutput(estimator.GetOutputPort("annotated_image"), "annotated_image")
    truth = None
    if not hardware:
        truth = builder.AddNamedSystem(
            "ground_truth", GroundTruthPoseBundle(station.plant(), list(robot_model.objects))
        )
        builder.Connect(station.GetOutputPort("body_poses"), truth.GetInputPort("body_poses"))
        builder.ExportOutput(truth.GetOutputPort("pose_bundle"), "ground_truth_pose_bundle")
    if show_point_cloud and meshcat is not None:
        AddPointCloudVisualizer(builder, meshcat, perception.point_cloud, publish_period)
    diagram = builder.Build()
    diagram.set_name("perception")
    return PerceptionDiagram(diagram, station, estimator, perception.refinement, truth)


__all__ = [
    "AddDoorPoses",
    "AddPointCloudVisualizer",
    "BuildFullStackDiagram",
    "BuildPerceptionDiagram",
    "FullStackDiagram",
    "PERCEPTION_PERIOD",
    "PerceptionDiagram",
    "door_poses_from_scenario",
    "pose_errors",
]
