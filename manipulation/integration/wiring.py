"""The pieces every builder of this package is made of (thesis figs. 6-1 to 6-3): the
station, the planning stack (BehaviorTree and RobotPlanRunner, wired to the station) and the
perception stack (estimator, point clouds, PoseRefinement). Each piece adds its Systems to a
DiagramBuilder and returns the ports the next piece needs, so that the full stack and its two
sub-diagrams are the same code, put together differently.

Every module is built by `modules.MakeModule` (a System, or a function that makes one) and
checked against the contract table (`modules.MODULE_PORTS`) before it is connected by its
port names.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import py_trees
from pydrake.systems.framework import DiagramBuilder, OutputPort, System
from pydrake.systems.primitives import ConstantVectorSource

from manipulation.integration.modules import ConnectModule, MakeModule
from manipulation.planning.behavior_tree import BehaviorTree
from manipulation.planning.behaviors import RobotModel
from manipulation.planning.plan_runner import RobotPlanRunner
from manipulation.station.scenario import WSG_FORCE_LIMIT

# What the planning modules read from the station, by their port names.
TREE_STATION_INPUTS = {
    "iiwa_position": "iiwa_position_measured",
    "iiwa_velocity": "iiwa_velocity_estimated",
    "iiwa_torque_external": "iiwa_torque_external",
    "wsg_state": "wsg_state_measured",
    "wsg_force": "wsg_force_measured",
}
RUNNER_STATION_INPUTS = (
    "iiwa_position_measured",
    "iiwa_velocity_estimated",
    "iiwa_torque_external",
)


def LoadStationScenario(scenario):
    """A Scenario from a Scenario or a scenario file name (`cabinet`, a path, ...)."""
    from manipulation.station import LoadScenario, Scenario

    if isinstance(scenario, Scenario):
        return scenario
    return LoadScenario(filename=Path(scenario) if isinstance(scenario, Path) else scenario)


def AddStation(
    builder: DiagramBuilder,
    scenario,
    meshcat=None,
    *,
    hardware: bool = False,
    lcm=None,
    wait_for_robot: float = 10.0,
):
    """Adds the ManipulationStation of `scenario` (simulated, or `hardware=True` over `lcm`)
    and returns (station, robot_model): the RobotModel the planners plan on is the simulated
    station itself, or, for a hardware station, a model built from its scenario."""
    from manipulation.station import MakeManipulationStation

    scenario = LoadStationScenario(scenario)
    station = builder.AddSystem(
        MakeManipulationStation(
            scenario, meshcat=meshcat, hardware=hardware, lcm=lcm, wait_for_robot=wait_for_robot
        )
    )
    robot_model = RobotModel(station.scenario if hardware else station)
    return station, robot_model


def MakeStationPlanRunner(
    station, robot_model: RobotModel, control_period: float = 0.005
) -> RobotPlanRunner:
    """The default runner: a RobotPlanRunner on the robot model's plant."""
    return RobotPlanRunner(robot_model.plant, control_period)


@dataclasses.dataclass
class PlanningStack:
    """What AddPlanning added: the tree (or the planner in its place) and the runner."""

    behavior_tree: System
    plan_runner: System
    object_names: list


def AddPlanning(
    builder: DiagramBuilder,
    station,
    robot_model: RobotModel,
    pose_bundle: OutputPort,
    root=None,
    *,
    object_names=None,
    tick_period: float = 0.1,
    behavior_tree=None,
    plan_runner=None,
    control_period: float = 0.005,
    wsg_force_limit: float = WSG_FORCE_LIMIT,
    point_cloud: OutputPort | None = None,
) -> PlanningStack:
    """Adds the planning stack: the planner (default: a BehaviorTree ticking `root` every
    `tick_period`, about `object_names`, default every manipuland), reading the station's arm
    and gripper state and `pose_bundle`; a RobotPlanRunner (default: on the robot model's
    plant, every `control_period`) playing its plans into the station's `iiwa_position` and
    `iiwa_feedforward_torque`; its `wsg_position` into the station's, with a constant
    `wsg_force_limit` (N).

    `root`: a py_trees Behaviour, or a function robot_model -> Behaviour. `behavior_tree` and
    `plan_runner`: a System, or a function robot_model -> System, in place of the defaults
    (then `root` is not used); their ports are checked against the contract table. A runner
    without `iiwa_torque_command` gets zero feed-forward torque. A tree with a `point_cloud`
    input reads `point_cloud` (the merged cloud's port); given one, the default tree has that
    input (its blackboard's `point_cloud`)."""
    simulation = not station.hardware
    names = list(robot_model.objects) if object_names is None else list(object_names)
    if behavior_tree is None:
        if root is None:
            raise TypeError(
                "give the tree's root (a py_trees Behaviour, or a function "
                "robot_model -> Behaviour), or a behavior_tree System"
            )
        if not isinstance(root, py_trees.behaviour.Behaviour):
            if not callable(root):
                raise TypeError(
                    "root must be a py_trees Behaviour or a function robot_model "
                    f"-> Behaviour, got {type(root).__name__}"
                )
            root = root(robot_model)
        behavior_tree = BehaviorTree(
            root, names, tick_period, robot_model, point_cloud=point_cloud is not None
        )
    elif root is not None:
        raise TypeError(
            "give either root (for the default BehaviorTree) or behavior_tree, not both"
        )
    if plan_runner is None:
        plan_runner = MakeStationPlanRunner(station, robot_model, control_period)
    # The defaults are checked too: the contract table is what the wiring below relies on.
    tree = MakeModule("behavior_tree", behavior_tree, robot_model, simulation=simulation)
    runner = MakeModule("plan_runner", plan_runner, robot_model, simulation=simulation)
    builder.AddNamedSystem("behavior_tree", tree)
    builder.AddNamedSystem("plan_runner", runner)

    sources = {port: station.GetOutputPort(name) for port, name in TREE_STATION_INPUTS.items()}
    if point_cloud is not None:
        sources["point_cloud"] = point_cloud
    ConnectModule(builder, "behavior_tree", tree, {**sources, "pose_bundle": pose_bundle})
    ConnectPlanRunner(builder, station, runner, tree.GetOutputPort("plan_data"))
    ConnectGripper(builder, station, tree.GetOutputPort("wsg_position"), wsg_force_limit)
    return PlanningStack(tree, runner, names)


def ConnectPlanRunner(
    builder: DiagramBuilder, station, runner: System, plan_data: OutputPort | None
) -> None:
    """Connects a plan runner (checked) between the station's arm ports: its inputs from the
    station by name and `plan_data` (None leaves it unconnected: the runner holds the arm),
    its commands to `iiwa_position` and `iiwa_feedforward_torque` (zero without a torque
    command)."""
    sources = {name: station.GetOutputPort(name) for name in RUNNER_STATION_INPUTS}
    if plan_data is not None:
        sources["plan_data"] = plan_data
    ConnectModule(builder, "plan_runner", runner, sources, optional=("plan_data",))
    builder.Connect(
        runner.GetOutputPort("iiwa_position_command"), station.GetInputPort("iiwa_position")
    )
    if runner.HasOutputPort("iiwa_torque_command"):
        torque = runner.GetOutputPort("iiwa_torque_command")
    else:
        torque = builder.AddNamedSystem(
            "zero_feedforward_torque", ConstantVectorSource([0.0] * 7)
        ).get_output_port()
    builder.Connect(torque, station.GetInputPort("iiwa_feedforward_torque"))


def ConnectGripper(
    builder: DiagramBuilder,
    station,
    wsg_position: OutputPort,
    wsg_force_limit: float = WSG_FORCE_LIMIT,
) -> None:
    """The gripper's set point from `wsg_position`, its force limit constant (N)."""
    builder.Connect(wsg_position, station.GetInputPort("wsg_position"))
    force = builder.AddNamedSystem("wsg_force_limit", ConstantVectorSource([wsg_force_limit]))
    builder.Connect(force.get_output_port(), station.GetInputPort("wsg_force_limit"))


# --- Perception ---------------------------------------------------------------------------


def MakeStationPoseEstimator(station) -> System:
    """The default pose estimator: the DOPE-like DopePoseEstimator on the station's camera
    `ESTIMATOR_CAMERA` ("0", the camera its weights were trained for), for every object its
    weights know (MakeDopePoseEstimator; torch is imported here, on first use)."""
    from manipulation.perception.dope import MakeDopePoseEstimator

    return MakeDopePoseEstimator(station)


# Model points per object in the full stack's refinement. ICP's cost grows with them, and the
# stack runs it at every perception update: half of MakePoseRefinement's 2000 give the same
# poses to well under a millimetre, in less time.
REFINEMENT_MODEL_POINTS = 1000


def MakeStationPoseRefinement(station, num_points: int = REFINEMENT_MODEL_POINTS) -> System:
    """The default refinement: PoseRefinement (MakePoseRefinement) with a model of every object
    of the station's scenario, of `num_points` points each, and the station's guess corrections
    (`station_guess_corrections`). In the cabinet setup, with the thesis's default segmentation
    and ICP. In the clutter setup the objects lie in a pile in a bin: each is segmented without
    the bins' points (`segment_box_off_static`) and aligned by trimmed ICP (`align_trimmed`),
    which ignores the neighbours' points that the box keeps; a pose the cloud does not bear out
    (`fits_the_cloud`: in a pile the estimator's misses are tens of centimetres off, where
    nothing is segmented) is left out rather than passed on."""
    import functools

    from manipulation.perception import (
        MakePoseRefinement,
        align_trimmed,
        fits_the_cloud,
        segment_box_off_static,
    )

    names = list(dict.fromkeys(m.model for m in station.scenario.manipulands))
    corrections = station_guess_corrections(station)
    if station.scenario.setup != "clutter_bins":
        return MakePoseRefinement(names, num_points=num_points, corrections=corrections)
    segment = functools.partial(
        segment_box_off_static, static_boxes=static_boxes(station, ("bin1", "bin2"))
    )
    return MakePoseRefinement(
        names,
        segmentations={n: segment for n in names},
        alignments={n: align_trimmed for n in names},
        corrections=corrections,
        num_points=num_points,
        checks={n: fits_the_cloud for n in names},
    )


def station_guess_corrections(station) -> dict:
    """name -> the guess correction of each object of the station's scenario (PoseRefinement's
    `correct`): in the clutter setup, with the estimator's camera, the guess moved along its
    line of sight onto the surface the cloud shows there first (`snap_along_ray`; the bins'
    walls and floor not counting). The camera is over a metre from the pile, where a few
    pixels of keypoint error are centimetres of depth. {} otherwise: on the shelves the same
    move, even only where it fits the cloud better (`snap_if_it_fits`), had the stowing run on
    the default scene fail (a neighbour of the soup can read as held)."""
    import functools

    from manipulation.perception import snap_along_ray
    from manipulation.perception.dope import ESTIMATOR_CAMERA

    if station.scenario.setup != "clutter_bins" or ESTIMATOR_CAMERA not in station.camera_names():
        return {}
    correct = functools.partial(
        snap_along_ray,
        static_boxes=static_boxes(station, ("bin1", "bin2")),
        p_WC=station.camera_pose(ESTIMATOR_CAMERA).translation(),
    )
    return {m.model: correct for m in station.scenario.manipulands}


def static_boxes(station, model_instances) -> list:
    """The box collision geometries of the welded bodies of `model_instances` of the station's
    plant (not a door on its hinge), as [(X_WB, half sizes)] in the world frame."""
    from pydrake.geometry import Box

    plant = station.plant()
    inspector = station.scene_graph().model_inspector()
    context = plant.CreateDefaultContext()
    boxes = []
    for name in model_instances:
        instance = plant.GetModelInstanceByName(name)
        for index in plant.GetBodyIndices(instance):
            body = plant.get_body(index)
            if not plant.IsAnchored(body):
                continue
            X_WB = plant.EvalBodyPoseInWorld(context, body)
            for g in plant.GetCollisionGeometriesForBody(body):
                shape = inspector.GetShape(g)
                if isinstance(shape, Box):
                    boxes.append(
                        (
                            X_WB @ inspector.GetPoseInFrame(g),
                            np.array([shape.width(), shape.depth(), shape.height()]) / 2,
                        )
                    )
    return boxes


def _add_named(builder: DiagramBuilder, default_name: str, system: System) -> System:
    """Adds `system`, named `default_name` unless it has a name of its own."""
    if not system.get_name():
        system.set_name(default_name)
    return builder.AddSystem(system)


@dataclasses.dataclass
class PerceptionStack:
    """What AddPerception added. `pose_bundle` is the port of the stack's result: the refined
    bundle, or the estimator's without a refinement; `point_cloud` the merged cloud's port
    (None if nothing needed it)."""

    pose_estimator: System
    refinement: System | None
    pose_bundle: OutputPort
    point_cloud: OutputPort | None


def AddPerception(
    builder: DiagramBuilder,
    station,
    *,
    pose_estimator=MakeStationPoseEstimator,
    refinement=MakeStationPoseRefinement,
    estimator_camera: str | None = None,
    point_cloud: bool = False,
    point_cloud_colors: bool = True,
) -> PerceptionStack:
    """Adds the perception stack of thesis fig. 6-2 for `station`: the pose estimator on the
    colour image of camera `estimator_camera` (default: the DOPE weights' camera "0"); the
    point-cloud pipeline (one DepthImageToPointCloud per camera into a PointCloudConcatenation,
    `AddPointCloudPipeline`), if the refinement reads a `point_cloud` or `point_cloud` is True;
    the refinement on the merged cloud, with the estimator's bundle as its initial guess.

    `pose_estimator` and `refinement`: a System, or a function station -> System; checked
    against the contract table and connected by port name (an estimator may read the
    simulated station's `body_poses` instead of an image: GroundTruthPoseBundle).
    `refinement=None` leaves it out: the estimator's bundle is the result.
    `point_cloud_colors=False` builds the merged cloud without colours, for a refinement
    that does not read them: the cameras' colour images are then rendered only where the
    estimator reads one."""
    from manipulation.perception import AddPointCloudPipeline

    simulation = not station.hardware
    estimator = _add_named(
        builder,
        "pose_estimator",
        MakeModule("pose_estimator", pose_estimator, station, simulation=simulation),
    )
    if estimator_camera is None:
        from manipulation.perception.dope import ESTIMATOR_CAMERA as estimator_camera
    cloud = []

    def merged_cloud():
        if not cloud:
            cloud.append(AddPointCloudPipeline(builder, station, colors=point_cloud_colors))
        return cloud[0]

    ConnectModule(
        builder,
        "pose_estimator",
        estimator,
        {
            "rgb_image": lambda: station.GetOutputPort(f"camera_{estimator_camera}_rgb_image"),
            "body_poses": lambda: station.GetOutputPort("body_poses"),
        },
    )
    result = estimator.GetOutputPort("pose_bundle")
    refiner = None
    if refinement is not None:
        refiner = _add_named(
            builder,
            "pose_refinement",
            MakeModule("refinement", refinement, station, simulation=simulation),
        )
        ConnectModule(
            builder, "refinement", refiner, {"pose_bundle": result, "point_cloud": merged_cloud}
        )
        result = refiner.GetOutputPort("refined_pose_bundle")
    if point_cloud:
        merged_cloud()
    return PerceptionStack(estimator, refiner, result, cloud[0] if cloud else None)


__all__ = [
    "AddPerception",
    "AddPlanning",
    "AddStation",
    "ConnectGripper",
    "ConnectPlanRunner",
    "LoadStationScenario",
    "MakeStationPlanRunner",
    "MakeStationPoseEstimator",
    "MakeStationPoseRefinement",
    "PerceptionStack",
    "REFINEMENT_MODEL_POINTS",
    "PlanningStack",
    "RUNNER_STATION_INPUTS",
    "TREE_STATION_INPUTS",
    "WSG_FORCE_LIMIT",
    "station_guess_corrections",
]
