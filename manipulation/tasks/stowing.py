"""The stowing task run: the stowing trees (planning.stowing, thesis fig. 5-1) ticked on the
ground-truth planning diagram (fig. 6-3) until the can rests on its shelf.

`run_stowing` runs any of the three trees (`tree=`), optionally knocks the object out of the
gripper on the way (`KnockOut`, the planning chapter's disturbance), and can replan a failed
feed-forward plan from the state the world is in (`replan=True`).
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator

from manipulation.integration.ground_truth import BuildGroundTruthPlanningDiagram
from manipulation.planning import strips
from manipulation.planning.behavior_tree import FAILURE, SUCCESS
from manipulation.planning.behaviors import Z_W, Place, RobotModel, footprint_radius, object_extent
from manipulation.planning.stowing import (
    SOUP,
    TREES,
    MakeFeedForwardStowingTree,
    PlanExecutor,
    stowing_state,
)

logger = logging.getLogger("manipulation.tasks")

# Where run_stowing(seed=...) draws the can on the table (the world's x, y, m): in reach and
# clear of the shipped scenario's mustard bottle and cracker box.
SOUP_RANDOM_REGION = ((0.42, 0.58), (-0.10, 0.06))
# The open fingers of the arm at its start reach down to 8 cm above the table here (world x,
# y, m); a can drawn under them would start inside the gripper.
HOME_FINGERS_XY = ((0.45, -0.056), (0.45, 0.056))
SETTLE_TIME = 0.5  # s simulated after SUCCESS, for the can to come to rest
# Place's stages (behaviors.Place), in the order it runs them; "lift" only for an object Place
# finds still down on its support.
PLACE_STAGES = ("lift", "transit", "enter", "lower", "release", "retreat")
# Where KnockOut drops the object by default (world x, y, m): on the table, in reach, clear of
# the shipped scenario's other objects and of the arm's path to the cabinet.
KNOCK_OUT_XY = (0.55, 0.02)
MAX_REPLANS = 3  # a feed-forward plan that keeps failing is given up after this many replans


@dataclasses.dataclass(frozen=True)
class KnockOut:
    """The disturbance of the planning chapter: when Place enters `stage` (default "transit"),
    the object is knocked out of the gripper and lands back on the table at `xy` (world x, y,
    m; default KNOCK_OUT_XY), upright as it started, at rest. Once per run."""

    stage: str = "transit"
    xy: tuple[float, float] | None = None

    def __post_init__(self):
        if self.stage not in PLACE_STAGES:
            raise ValueError(
                f"KnockOut: unknown stage {self.stage!r}; Place's stages are {list(PLACE_STAGES)}"
            )
        if self.xy is not None:
            xy = np.asarray(self.xy, dtype=float)
            if xy.shape != (2,) or not np.all(np.isfinite(xy)):
                raise ValueError(f"KnockOut: xy must be the world's (x, y) in m, got {self.xy!r}")
            object.__setattr__(self, "xy", (float(xy[0]), float(xy[1])))


@dataclasses.dataclass
class StowingResult:
    """What run_stowing saw. `time` is the simulated time at SUCCESS (or at the end); `final_pose`
    the object's pose X_WO at the end; `on` the surface it rests on then; `min_table_distance`
    the smallest signed distance (m) between the robot (iiwa and WSG) and the table over the
    run; `planning_time` each action's total planning wall time (s), over every tree a replan
    swapped out too. `tree_kind` is run_stowing's `tree`, `disturbed` whether the KnockOut
    happened, `replans` how many times a failed feed-forward plan was replanned,
    `simulated_time` the simulated time at the end of the run (after SETTLE_TIME)."""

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
    tree_kind: str = "reactive"
    disturbed: bool = False
    replans: int = 0
    simulated_time: float = 0.0


def stowing_scenario(scenario=None, seed: int | None = None, cameras=()):
    """The cabinet scenario (or `scenario`), without cameras by default (`cameras=None` keeps
    the scenario's); with `seed`, the can stands upright at a random spot of the table
    (SOUP_RANDOM_REGION, any yaw) drawn with that seed. Returns a new Scenario."""
    from manipulation.station import LoadScenario, Pose, Scenario

    if scenario is None:
        scenario = LoadScenario(filename="cabinet")
    elif not isinstance(scenario, Scenario):
        scenario = LoadScenario(filename=scenario)
    scenario = dataclasses.replace(
        scenario, manipulands=[dataclasses.replace(m) for m in scenario.manipulands]
    )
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
                m.pose = Pose(
                    xyz=[float(x), float(y), float(z)],
                    rpy_deg=[-90.0, 0.0, float(rng.uniform(-180.0, 180.0))],
                )
                m.random_pose = None
    return scenario


class RobotTableDistance:
    """The smallest signed distance (m) between the robot's collision geometry (iiwa links 1-7
    and the WSG) and the table's, `max_distance` if none is closer: called with the station's
    context, at every check of a run. The pairs (those the scene does not filter out) are
    found once; each is measured on its own (the same narrow phase as the scene's pairwise
    query, without the pairs between everything else)."""

    def __init__(self, station, station_context, max_distance: float = 0.05):
        plant = station.plant()
        self._port = station.GetOutputPort("query_object")
        self._max = max_distance
        inspector = self._port.Eval(station_context).inspector()
        robot = []
        for name in ("iiwa", "wsg"):
            for b in plant.GetBodyIndices(plant.GetModelInstanceByName(name)):
                body = plant.get_body(b)
                if body.name() != "iiwa_link_0":
                    robot.extend(plant.GetCollisionGeometriesForBody(body))
        table = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top"))
        self._pairs = [
            (r, t) for r in robot for t in table if not inspector.CollisionFiltered(r, t)
        ]

    def __call__(self, station_context) -> float:
        query = self._port.Eval(station_context)
        best = self._max
        for r, t in self._pairs:
            best = min(best, query.ComputeSignedDistancePairClosestPoints(r, t).distance)
        return float(best)


def knocked_out_pose(robot_model: RobotModel, object: str, R_WO, xy=None) -> RigidTransform:
    """Where KnockOut puts `object`: at rest on the table at `xy` (world x, y, m; default
    KNOCK_OUT_XY) with orientation R_WO (the one it started in). Raises ValueError if the spot
    is not on the table, all of the object's footprint inside it."""
    name = robot_model.resolve_object(object)
    table = robot_model.surfaces.get("table")
    if table is None:
        raise ValueError("KnockOut drops the object on the table, and this setup has none")
    xy = KNOCK_OUT_XY if xy is None else xy
    X = RigidTransform(R_WO, [xy[0], xy[1], table.z])
    if not table.contains_xy(
        X.translation(), margin=footprint_radius(robot_model.objects[name], X)
    ):
        raise ValueError(f"KnockOut: xy = ({xy[0]:.3f}, {xy[1]:.3f}) is not on the table")
    # Half a millimetre above the top: it starts out of contact and settles at once.
    height = object_extent(robot_model.objects[name], X.rotation(), Z_W)
    return RigidTransform(R_WO, [xy[0], xy[1], table.z + height / 2 + 5e-4])


def _in_place_stage(root, name: str, stage: str) -> bool:
    return any(
        isinstance(b, Place) and b.object == name and b.stage is not None and b.stage.name == stage
        for b in root.iterate()
    )


def _failure_reasons(root) -> str:
    failed = [
        b
        for b in root.iterate()
        if b.status == py_trees.common.Status.FAILURE and getattr(b, "failure_reason", "")
    ]
    return "; ".join(f"{b.name}: {b.failure_reason}" for b in failed)


def _blackboard_facts() -> dict:
    """The facts the BehaviorTree System last wrote to the blackboard."""
    client = py_trees.blackboard.Client(name="run_stowing")
    keys = ("q", "holding", "on", "door_open")
    for key in keys:
        client.register_key(key, access=Access.READ)
    return {key: getattr(client, key) for key in keys}


def stowing_outcome(
    robot,
    root,
    name: str,
    X_WO: RigidTransform,
    shelf: str,
    t_success: float | None,
    status: int,
    max_time: float,
    stopped: str | None = None,
) -> tuple[bool, str | None, str]:
    """(success, the surface the object rests on, a message) at the end of a stowing run:
    success is the tree's SUCCESS (at `t_success`) and the object `name`, at X_WO, resting on
    `shelf`. `stopped` says why a run ended early; else a failure names the tree's failed
    behaviours and why."""
    on = robot.resting_on(name, X_WO)
    success = t_success is not None and on == shelf
    if success:
        message = f"{name} on {shelf} at t = {t_success:.2f} s"
    elif t_success is not None:
        message = f"the tree reported SUCCESS at t = {t_success:.2f} s but {name} is on {on}"
    elif stopped:
        message = stopped
    else:
        reasons = _failure_reasons(root)
        state = "FAILURE" if status == FAILURE else "RUNNING"
        message = f"not done after {max_time:.0f} s (status {state})"
        if reasons:
            message += f": {reasons}"
    return success, on, message


def run_stowing(
    scenario=None,
    seed: int | None = None,
    meshcat=None,
    max_time: float = 40.0,
    *,
    object: str = SOUP,
    shelf: str = "bottom_shelf",
    tick_period: float = 0.1,
    check_period: float = 0.02,
    tree: str = "reactive",
    disturbance: KnockOut | None = None,
    replan: bool = False,
) -> StowingResult:
    """Runs a stowing tree on the ground-truth planning diagram (thesis fig. 6-3) until the
    tree reports SUCCESS (then SETTLE_TIME more) or `max_time` (s) of simulated time.

    `scenario`: a Scenario or file name (default: the shipped cabinet scenario, without
    cameras); `seed`: draws the can's position on the table (see `stowing_scenario`). Every
    `check_period` the robot-table distance is measured. Success means the tree's SUCCESS and
    the object resting on the shelf, free of the gripper, at the end.

    `tree`: "reactive" (MakeStowingTree, thesis fig. 5-1), "pa_bt" (MakePaBtStowingTree) or
    "feed_forward" (MakeFeedForwardStowingTree, run once by a PlanExecutor: its FAILURE is
    final, and ends the run). `disturbance`: a KnockOut, done at the first check after Place
    enters its stage. `replan` (feed_forward only; a reactive tree recovers by itself, and the
    flag is ignored): when the plan fails, the symbolic state is read from the world
    (`stowing_state` of the blackboard's facts), pyperplan plans again from it and the new
    plan is swapped in, at most MAX_REPLANS times.
    """
    _check_run_arguments(tree, disturbance, check_period)
    scenario = stowing_scenario(scenario, seed)
    feed_forward = tree == "feed_forward"

    def make_root(robot_model):
        root = TREES[tree](robot_model, object, shelf)
        return PlanExecutor(root) if feed_forward else root

    built = BuildGroundTruthPlanningDiagram(scenario, make_root, meshcat, tick_period)
    run = _StowingRun(built, object, disturbance)
    if meshcat is not None:
        run.simulator.set_target_realtime_rate(1.0)
        meshcat.StartRecording()
    start = time.perf_counter()
    run.simulator.Initialize()
    table_distance = RobotTableDistance(run.station, run.station_context)
    min_distance = table_distance(run.station_context)
    status, t_success, stopped = 1, None, ""
    t = 0.0
    while t < max_time - 1e-9:
        t = min(t + check_period, max_time)
        run.simulator.AdvanceTo(t)
        min_distance = min(min_distance, table_distance(run.station_context))
        run.disturb_if_due(t)
        status = int(run.bt.GetOutputPort("status").Eval(run.tree_context)[0])
        if status == SUCCESS and t_success is None:
            t_success = t
        if t_success is not None and t >= t_success + SETTLE_TIME:
            break
        if feed_forward and run.bt.root().final_status == Status.FAILURE:
            stopped = run.replan(t, object, shelf, replan)
            if stopped:
                break
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return run.result(t, t_success, status, stopped, shelf, max_time, wall, min_distance, tree)


def _check_run_arguments(tree, disturbance, check_period):
    if tree not in TREES:
        raise ValueError(f"unknown tree kind {tree!r}; the kinds are {list(TREES)}")
    if disturbance is not None and not isinstance(disturbance, KnockOut):
        raise TypeError(f"disturbance must be a KnockOut or None, got {type(disturbance).__name__}")
    if not check_period > 0:
        raise ValueError(f"check_period must be positive (s), got {check_period}")


class _StowingRun:
    """One run_stowing simulation: the diagram's parts it reads, the disturbance it applies,
    the feed-forward plans it retires when it replans."""

    def __init__(self, built, object: str, disturbance: KnockOut | None):
        self.station, self.bt = built.station, built.behavior_tree
        self.robot = built.robot_model
        self.name = self.robot.resolve_object(object)
        self.simulator = Simulator(built.diagram)
        root_context = self.simulator.get_context()
        self.station_context = self.station.GetMyContextFromRoot(root_context)
        self.tree_context = self.bt.GetMyContextFromRoot(root_context)
        self.plant = self.station.plant()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(root_context)
        self.body = self.robot.object_bodies[self.name]
        self.disturbance, self.X_WO_knocked, self.t_disturbed = disturbance, None, None
        if disturbance is not None:
            R_WO = self.plant.EvalBodyPoseInWorld(self.plant_context, self.body).rotation()
            self.X_WO_knocked = knocked_out_pose(self.robot, self.name, R_WO, disturbance.xy)
        self.retired, self.replans = [], 0

    def disturb_if_due(self, t: float):
        """Knocks the object out of the gripper at the first check in the disturbance's
        stage of Place (once)."""
        if (
            self.X_WO_knocked is not None
            and self.t_disturbed is None
            and _in_place_stage(self.bt.root(), self.name, self.disturbance.stage)
        ):
            self.plant.SetFreeBodyPose(self.plant_context, self.body, self.X_WO_knocked)
            self.plant.SetFreeBodySpatialVelocity(
                self.plant_context, self.body, SpatialVelocity(np.zeros(6))
            )
            self.t_disturbed = t
            logger.info(
                "run_stowing: t = %.2f s: %s knocked out of the gripper (Place's %s)",
                t,
                self.name,
                self.disturbance.stage,
            )

    def replan(self, t: float, object: str, shelf: str, replan: bool) -> str:
        """After the feed-forward plan failed: swaps in a plan from the world's state, or
        returns why the run stops ("" when it goes on)."""
        executor = self.bt.root()
        reasons = _failure_reasons(executor) or "no reason given"
        if not replan:
            return (
                f"the feed-forward plan failed at t = {t:.2f} s ({reasons}); it is "
                "not replanned (replan=False)"
            )
        if self.replans >= MAX_REPLANS:
            return (
                f"the feed-forward plan failed at t = {t:.2f} s ({reasons}) after "
                f"{self.replans} replans (MAX_REPLANS)"
            )
        state = stowing_state(self.robot, self.name, _blackboard_facts())
        try:
            plan = MakeFeedForwardStowingTree(self.robot, object, shelf, state=state)
        except strips.PlanningError as error:
            return (
                f"the feed-forward plan failed at t = {t:.2f} s ({reasons}), and "
                f"replanning from {{{', '.join(sorted(map(str, state)))}}} found no "
                f"plan: {error}"
            )
        self.retired.append(executor.plan)
        executor.swap(plan)
        self.replans += 1
        logger.info(
            "run_stowing: t = %.2f s: replan %d from {%s}: %s",
            t,
            self.replans,
            ", ".join(sorted(map(str, state))),
            ", ".join(c.name for c in plan.children),
        )
        return ""

    def result(
        self, t, t_success, status, stopped, shelf, max_time, wall, min_distance, tree
    ) -> StowingResult:
        X_WO = self.plant.EvalBodyPoseInWorld(self.plant_context, self.body)
        success, on, message = stowing_outcome(
            self.robot, self.bt.root(), self.name, X_WO, shelf, t_success, status, max_time, stopped
        )
        if self.t_disturbed is not None or self.replans:
            notes = []
            if self.t_disturbed is not None:
                notes.append(f"knocked out of the gripper at t = {self.t_disturbed:.2f} s")
            if self.replans:
                notes.append(f"{self.replans} replan{'s' if self.replans > 1 else ''}")
            message += f" ({'; '.join(notes)})"
        planning = {}
        for root in [*self.retired, self.bt.root()]:
            for b in root.iterate():
                if hasattr(b, "planning_times"):
                    planning[b.name] = planning.get(b.name, 0.0) + float(np.sum(b.planning_times))
        return StowingResult(
            success,
            float(t_success if t_success is not None else t),
            X_WO,
            on,
            status,
            message,
            wall,
            min_distance,
            planning,
            self.bt.tree_string(),
            tree_kind=tree,
            disturbed=self.t_disturbed is not None,
            replans=self.replans,
            simulated_time=float(t),
        )


__all__ = [
    "HOME_FINGERS_XY",
    "KNOCK_OUT_XY",
    "KnockOut",
    "MAX_REPLANS",
    "PLACE_STAGES",
    "SETTLE_TIME",
    "SOUP_RANDOM_REGION",
    "StowingResult",
    "knocked_out_pose",
    "RobotTableDistance",
    "run_stowing",
    "stowing_outcome",
    "stowing_scenario",
]
