"""The stowing task (thesis fig. 5-1): pick the soup can up from the table and put it on a shelf of
the cabinet, as a hand-designed reactive tree, and a run of it on ground-truth poses (fig. 6-3).

    Selector "Stow"                       (memory=False: checked from the left every tick)
    ├── On(soup, shelf)?
    └── Sequence "Pick and place"         (memory=True: a started action is not interrupted)
        ├── Selector: Reachable(shelf)? | OpenDoor(door)
        ├── Selector: Holding(soup)?    | Pick(soup)
        └── Place(soup, shelf)

The two inner Selectors have memory too, unlike the thesis's: an action they have started
finishes before the condition before it is looked at again. Without it, Holding would cut Pick
off the moment the fingers close (before the lift), and Reachable would cut OpenDoor off as the
door passes 60 degrees, with the gripper still on the handle.

The tree needs no plan of the whole task: if the can falls out of the gripper, Place fails, the
sequence fails, and the next tick starts it again from the top, where Holding is now false and
Pick runs again.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import py_trees
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from manipulation.planning.behavior_tree import FAILURE, SUCCESS
from manipulation.planning.behaviors import (
    Holding,
    On,
    OpenDoor,
    Pick,
    Place,
    Reachable,
    RobotModel,
)

SOUP = "005_tomato_soup_can"
# Where run_stowing(seed=...) draws the can on the table (the world's x, y, m): in reach and
# clear of the shipped scenario's mustard bottle and cracker box.
SOUP_RANDOM_REGION = ((0.42, 0.58), (-0.10, 0.06))
# The open fingers of the arm at its start reach down to 8 cm above the table here (world x,
# y, m); a can drawn under them would start inside the gripper.
HOME_FINGERS_XY = ((0.45, -0.056), (0.45, 0.056))
SETTLE_TIME = 0.5   # s simulated after SUCCESS, for the can to come to rest


def MakeStowingTree(robot_model: RobotModel, object: str = SOUP, shelf: str = "bottom_shelf",
                    door: str | None = "right_door") -> py_trees.behaviour.Behaviour:
    """The tree of thesis fig. 5-1 (module docstring) for `object` and `shelf`. Each condition
    is its own instance (py_trees allows one parent per behaviour). `door` is the door to open
    when the shelf is shut (the right door uncovers the shelves' half on the robot's right);
    None, or a setup without doors, leaves the door branch out."""
    object = robot_model.resolve_object(object)
    robot_model.resolve_surface(shelf)
    pick_and_place = [
        # memory=True: once Pick runs it finishes its lift; without memory, Holding would cut
        # it off the moment the fingers close on the can.
        py_trees.composites.Selector("Holding or pick", memory=True, children=[
            Holding(object, robot_model), Pick(robot_model, object, grasp="side")]),
        Place(robot_model, object, shelf),
    ]
    surface = robot_model.surfaces[shelf]
    if door is not None and surface.doors:
        robot_model.resolve_door(door)
        # memory=True for the same reason: OpenDoor lets go of the handle and backs off before
        # the tree moves on, though Reachable holds as soon as the door passes 60 degrees.
        pick_and_place.insert(0, py_trees.composites.Selector(
            "Reachable or open", memory=True, children=[
                Reachable(shelf, robot_model), OpenDoor(door, robot_model)]))
    return py_trees.composites.Selector("Stow", memory=False, children=[
        On(object, shelf, robot_model),
        py_trees.composites.Sequence("Pick and place", memory=True, children=pick_and_place),
    ])


@dataclasses.dataclass
class StowingResult:
    """What run_stowing saw. `time` is the simulated time at SUCCESS (or at the end); `final_pose`
    the object's pose X_WO at the end; `on` the surface it rests on then; `min_table_distance`
    the smallest signed distance (m) between the robot (iiwa and WSG) and the table over the
    run; `planning_time` each action's total planning wall time (s)."""

    success: bool
    time: float
    final_pose: RigidTransform
    on: str | None
    status: int
    message: str
    wall_time: float
    min_table_distance: float
    planning_time: dict = dataclasses.field(default_factory=dict)
    tree: str = ""


def stowing_scenario(scenario=None, seed: int | None = None, cameras=()):
    """The cabinet scenario (or `scenario`), without cameras by default (`cameras=None` keeps
    the scenario's); with `seed`, the can stands upright at a random spot of the table
    (SOUP_RANDOM_REGION, any yaw) drawn with that seed. Returns a new Scenario."""
    from manipulation.station import LoadScenario, Pose, Scenario

    if scenario is None:
        scenario = LoadScenario(filename="cabinet")
    elif not isinstance(scenario, Scenario):
        scenario = LoadScenario(filename=scenario)
    scenario = dataclasses.replace(scenario, manipulands=[dataclasses.replace(m) for m in
                                                          scenario.manipulands])
    if cameras is not None:
        scenario.cameras = list(cameras)
    if seed is not None:
        scenario.seed = int(seed)
        rng = np.random.default_rng(seed)
        for m in scenario.manipulands:
            if m.model == SOUP:
                # A fixed pose, not a RandomPose: "yaw" there turns the model's own frame
                # about z, which for the can (its axis is its y) would lay it down.
                while True:
                    x = rng.uniform(*SOUP_RANDOM_REGION[0])
                    y = rng.uniform(*SOUP_RANDOM_REGION[1])
                    if min(np.hypot(x - f[0], y - f[1]) for f in HOME_FINGERS_XY) > 0.06:
                        break
                z = m.pose.xyz[2] if m.pose is not None else 0.0385
                m.pose = Pose(xyz=[float(x), float(y), float(z)],
                              rpy_deg=[-90.0, 0.0, float(rng.uniform(-180.0, 180.0))])
                m.random_pose = None
    return scenario


def robot_table_distance(station, station_context, max_distance: float = 0.05) -> float:
    """The smallest signed distance (m) between the robot's collision geometry (iiwa links 1-7
    and the WSG) and the table's, max_distance if none is closer."""
    plant = station.plant()
    query = station.GetOutputPort("query_object").Eval(station_context)
    inspector = query.inspector()
    robot = set()
    for name in ("iiwa", "wsg"):
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName(name)):
            body = plant.get_body(b)
            if body.name() != "iiwa_link_0":
                robot.update(plant.GetCollisionGeometriesForBody(body))
    table = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top")))
    best = max_distance
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
        if (pair.id_A in robot and pair.id_B in table) or (pair.id_B in robot and
                                                           pair.id_A in table):
            best = min(best, pair.distance)
    del inspector
    return float(best)


def run_stowing(scenario=None, seed: int | None = None, meshcat=None, max_time: float = 40.0, *,
                object: str = SOUP, shelf: str = "bottom_shelf", tick_period: float = 0.1,
                check_period: float = 0.02) -> StowingResult:
    """Runs the stowing tree on the ground-truth planning diagram (thesis fig. 6-3) until the
    tree reports SUCCESS (then SETTLE_TIME more) or `max_time` (s) of simulated time.

    `scenario`: a Scenario or file name (default: the shipped cabinet scenario, without
    cameras); `seed`: draws the can's position on the table (see `stowing_scenario`). Every
    `check_period` the robot-table distance is measured. Success means the tree's SUCCESS and
    the object resting on the shelf, free of the gripper, at the end.
    """
    from manipulation.integration.ground_truth import BuildGroundTruthPlanningDiagram

    scenario = stowing_scenario(scenario, seed)
    built = BuildGroundTruthPlanningDiagram(
        scenario, lambda robot_model: MakeStowingTree(robot_model, object, shelf), meshcat,
        tick_period)
    diagram, station, tree = built.diagram, built.station, built.behavior_tree
    simulator = Simulator(diagram)
    root_context = simulator.get_context()
    station_context = station.GetMyContextFromRoot(root_context)
    tree_context = tree.GetMyContextFromRoot(root_context)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
        meshcat.StartRecording()
    start = time.perf_counter()
    simulator.Initialize()
    min_distance = robot_table_distance(station, station_context)
    status, t_success = 1, None
    t = 0.0
    while t < max_time - 1e-9:
        t = min(t + check_period, max_time)
        simulator.AdvanceTo(t)
        min_distance = min(min_distance, robot_table_distance(station, station_context))
        status = int(tree.GetOutputPort("status").Eval(tree_context)[0])
        if status == SUCCESS and t_success is None:
            t_success = t
        if t_success is not None and t >= t_success + SETTLE_TIME:
            break
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()

    name = built.robot_model.resolve_object(object)
    plant = station.plant()
    X_WO = plant.EvalBodyPoseInWorld(plant.GetMyContextFromRoot(root_context),
                                     built.robot_model._bodies[name])
    on = built.robot_model.resting_on(name, X_WO)
    success = t_success is not None and on == shelf
    if success:
        message = f"{name} on {shelf} at t = {t_success:.2f} s"
    elif t_success is not None:
        message = f"the tree reported SUCCESS at t = {t_success:.2f} s but {name} is on {on}"
    else:
        failed = [b for b in built.behavior_tree.root().iterate() if b.status ==
                  py_trees.common.Status.FAILURE and getattr(b, "failure_reason", "")]
        reasons = "; ".join(f"{b.name}: {b.failure_reason}" for b in failed)
        state = "FAILURE" if status == FAILURE else "RUNNING"
        message = f"not done after {max_time:.0f} s (status {state})"
        if reasons:
            message += f": {reasons}"
    planning = {b.name: float(np.sum(b.planning_times))
                for b in built.behavior_tree.root().iterate() if hasattr(b, "planning_times")}
    return StowingResult(success, float(t_success if t_success is not None else t), X_WO, on,
                         status, message, wall, min_distance, planning, tree.tree_string())


__all__ = ["MakeStowingTree", "SOUP", "StowingResult", "robot_table_distance", "run_stowing",
           "stowing_scenario"]
