"""Runs clutter clearing (thesis 6.2.1, fig. 3-4) and reports it: `run_clutter_clearing` drops the
six YCB objects into bin1 of the clutter_bins scenario (`clutter_scenario`, seeded), runs a
clutter-clearing tree (trees.py) on ground-truth poses (thesis fig. 6-3), on the full perception
stack (fig. 6-1) or from the point cloud alone, and returns a ClutterResult: what ended in bin2
(from the simulator), and why the other objects did not. Everything is seeded and the tree runs
on simulated time, so the same seed gives the same numbers."""

from __future__ import annotations

import dataclasses
import logging
import time
import types

import numpy as np
from pydrake.systems.analysis import Simulator

from manipulation.integration.cloud_diagram import CLOUD_FORCE_LIMIT, BuildCloudClearingDiagram
from manipulation.integration.full_stack import BuildFullStackDiagram, pose_errors
from manipulation.integration.ground_truth import BuildGroundTruthPlanningDiagram
from manipulation.planning.behavior_tree import FAILURE, SUCCESS
from manipulation.station import DepthNoise, LoadScenario
from manipulation.tasks.clutter.bins import SOURCE_BIN, TARGET_BIN, where
from manipulation.tasks.clutter.ledger import MAX_ATTEMPTS, CloudLedger
from manipulation.tasks.clutter.trees import MakeCloudClearingTree, MakeClutterTree

logger = logging.getLogger("manipulation.integration")

PERCEPTIONS = ("ground_truth", "full", "cloud")
MAX_TIME = 300.0  # s of simulated time for the whole task (six objects)
# s the arm stands still at home before each choice, with perception: the tracker samples at
# the first tick it stands still there (FULL_STACK_OPTIONS), and the tree reads it a tick later.
LOOK_TIME = 0.5
SETTLE_TIME = 1.0  # s simulated after the tree's SUCCESS, for the last object to rest


@dataclasses.dataclass
class ClutterResult:
    """What one run of run_clutter_clearing saw.

    `cleared_objects`: the objects in bin2 at the end (the simulator's poses); `locations`:
    where each object is then ("bin1", "bin2", "elsewhere"). `finished`: the tree ended (SUCCESS,
    or FAILURE of its last MoveHome) before `max_time`; `task_time` (s, simulated) is when it
    did, else max_time. `failures`: the failed attempts by cause (FAILURE_CAUSES; an attempt
    running at max_time counts as "timeout"); `uncleared`: each object not in bin2 at the end
    and why (its last attempt's cause; "timeout" if time ran out before it was done;
    "knocked_out" if it left bin1 without an attempt of its own). `pose_errors` (perception
    other than ground truth): each object's pose error (manipulation.perception.pose_error,
    ADD-S) when the tree first had it in bin1 (at the first look that found it there).
    `seen_in_bin1`: the objects that had a pose in bin1 at some tick (with perception, those
    the stack ever found there). `wall_time` (s) is the only number that is not the same on
    every run of the same seed."""

    seed: int
    perception: str
    objects: tuple
    cleared_objects: list
    locations: dict
    finished: bool
    task_time: float
    failures: dict
    uncleared: dict
    attempts: list
    wall_time: float
    pose_errors: dict | None
    message: str
    tree: str = ""
    seen_in_bin1: tuple = ()

    @property
    def num_objects(self) -> int:
        return len(self.objects)

    @property
    def cleared(self) -> int:
        return len(self.cleared_objects)

    @property
    def cleared_fraction(self) -> float:
        return self.cleared / self.num_objects if self.objects else 0.0

    def numbers(self) -> dict:
        """Every deterministic result, as plain data (no wall time, no tree text)."""
        return {
            "seed": self.seed,
            "perception": self.perception,
            "objects": list(self.objects),
            "cleared": self.cleared,
            "cleared_objects": list(self.cleared_objects),
            "locations": dict(self.locations),
            "finished": self.finished,
            "task_time": round(self.task_time, 6),
            "failures": dict(self.failures),
            "uncleared": dict(self.uncleared),
            "attempts": [dataclasses.asdict(a) for a in self.attempts],
            "pose_errors": self.pose_errors,
            "seen_in_bin1": list(self.seen_in_bin1),
        }


def clutter_scenario(seed: int = 0, *, cameras=()):
    """The shipped clutter_bins scenario (thesis fig. 3-4) with `seed` (the objects' drop
    poses), without cameras by default (`cameras=None` keeps the setup's three)."""
    scenario = LoadScenario(filename="clutter_bins")
    scenario = dataclasses.replace(scenario, seed=int(seed))
    if cameras is not None:
        scenario.cameras = list(cameras)
    return scenario


def _check_arguments(seed, perception, max_time):
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if perception not in PERCEPTIONS:
        raise ValueError(f"perception must be one of {list(PERCEPTIONS)}, got {perception!r}")
    if not (isinstance(max_time, (int, float)) and np.isfinite(max_time) and max_time > 0):
        raise ValueError(f"max_time must be a positive number of seconds, got {max_time!r}")


# BuildFullStackDiagram's options for the clutter task. The tracker looks only while the arm
# stands still at home (LookAtBin1 takes it there before each choice): in a pick the views of
# the pile are mostly the arm's, and each look renders the cameras and refines every object. The
# tree reads the merged cloud too, and grasps first from it (then on the poses), squeezing as
# cloud clearing does (a pick on a pose closes with less than 40 N). Nothing in the clutter stack
# reads a colour but the estimator (camera 0's image): the other cameras' colour images are not
# rendered.
FULL_STACK_OPTIONS = types.MappingProxyType(
    {
        "perceive_from_home": True,
        "tree_point_cloud": True,
        "wsg_force_limit": CLOUD_FORCE_LIMIT,
        "point_cloud_colors": False,
    }
)


def _build(scenario, perception, make_root, meshcat, tick_period):
    """(diagram, station, behavior tree System) of the task's diagram for `perception`."""
    if perception == "ground_truth":
        # The gripper squeezes as on the full stack and the cloud: the variants differ only in
        # what the tree plans on.
        built = BuildGroundTruthPlanningDiagram(
            scenario, make_root, meshcat, tick_period, wsg_force_limit=CLOUD_FORCE_LIMIT
        )
    elif perception == "cloud":
        built = BuildCloudClearingDiagram(scenario, make_root, meshcat, tick_period)
    else:
        built = BuildFullStackDiagram(
            scenario, make_root, meshcat, tick_period=tick_period, **FULL_STACK_OPTIONS
        )
    return built.diagram, built.station, built.behavior_tree


def _root_maker(perception: str, made: dict, select=None, well_seen: bool = False):
    """The `make_root(robot_model)` of the task's diagram builder for `perception`: the tree of
    trees.py that the perception calls for, also kept as `made["root"]` (`select`: the cloud
    tree's grasp selection, None for the course's; `well_seen`: MakeClutterTree's, on the full
    stack)."""
    ground_truth, cloud = perception == "ground_truth", perception == "cloud"

    def make_root(robot_model):
        if cloud:
            robot_model.park_objects()  # nothing is recognised: the cloud stands for them
            made["root"] = MakeCloudClearingTree(robot_model, select=select)
            return made["root"]
        if not ground_truth:
            # The scenario's poses are where the objects were dropped from: until perception
            # finds one, it is nowhere in the planning world (not a phantom above the pile).
            robot_model.park_objects()
        if ground_truth:
            made["root"] = MakeClutterTree(robot_model)
        else:
            made["root"] = MakeClutterTree(
                robot_model,
                look_time=LOOK_TIME,
                cloud=CloudLedger(robot_model),
                well_seen=well_seen,
            )
        return made["root"]

    return make_root


class _RunWatch:
    """What the runner watches of a run between steps of the simulation: the objects' true poses
    (`last`), the tree's status (`status`, and `t_end` once it ended), the names of what each
    attempt on the cloud moved into bin2, and (perception "full") each object's pose error when
    the tree first has it in bin1 (`errors`)."""

    def __init__(self, simulator, station, tree, ledger, perception: str):
        self.tree, self.ledger = tree, ledger
        root_context = simulator.get_context()
        self.tree_context = tree.GetMyContextFromRoot(root_context)
        self.plant = station.plant()
        self.plant_context = self.plant.GetMyContextFromRoot(root_context)
        self.bodies = {n: ledger.robot.object_bodies[n] for n in ledger.objects}
        self.errors = {} if perception == "full" else None
        self.status, self.t_end = 1, None
        # The attempts on the cloud (perception "cloud", and "full" before it turns to poses):
        # the runner names what each moved into bin2, from the simulator (the tree does not
        # know).
        self.on_cloud = (
            ledger.attempts if perception == "cloud" else getattr(ledger.cloud, "attempts", None)
        )
        self.bin2_at_start, self.named = {}, 0
        self.last = None

    def truth(self) -> dict:
        return {
            n: self.plant.EvalBodyPoseInWorld(self.plant_context, b) for n, b in self.bodies.items()
        }

    def step(self, t: float):
        """Takes in the run as it is at simulated time t."""
        self.last = self.truth()
        if self.on_cloud is not None:
            self._name_cloud_attempts()
        if self.errors is not None and len(self.ledger.seen_in_bin1) > len(self.errors):
            self._take_pose_errors()
        if self.t_end is None:
            self.status = int(self.tree.GetOutputPort("status").Eval(self.tree_context)[0])
            if self.status in (SUCCESS, FAILURE):
                self.t_end = t

    def _name_cloud_attempts(self):
        ledger, on_cloud = self.ledger, self.on_cloud
        now = {n for n, X in self.last.items() if where(ledger.bins, X) == TARGET_BIN}
        for i in range(self.named, len(on_cloud)):
            self.bin2_at_start.setdefault(i, now)
        while self.named < len(on_cloud) and on_cloud[self.named].t_end is not None:
            on_cloud[self.named].object = ", ".join(
                sorted(now - self.bin2_at_start.pop(self.named))
            )
            self.named += 1

    def _take_pose_errors(self):
        # An object's pose error is taken when the tree first has it in bin1: the tree
        # acts on that estimate (picks, and on the cloud first, may come much later).
        ledger, errors, last = self.ledger, self.errors, self.last
        estimated = self.tree.GetInputPort("pose_bundle").Eval(self.tree_context)
        for n in ledger.objects:
            if n in ledger.seen_in_bin1 and n not in errors and n in estimated:
                errors[n] = pose_errors({n: estimated[n]}, {n: last[n]})[n]


def _simulate(simulator, watch: _RunWatch, seed, max_time, check_period) -> tuple[str, float]:
    """Advances the simulation by `check_period` at a time, `watch` taking in each step, until
    SETTLE_TIME after the tree ended or `max_time`: (why the simulation failed, or "", the
    simulated time reached)."""
    broke, t = "", 0.0
    while t < max_time - 1e-9:
        t_last, t = t, min(t + check_period, max_time)
        try:
            simulator.AdvanceTo(t)
        except RuntimeError as error:
            if "non-finite" not in str(error):
                raise
            # The contact solver blew up (the fingers deep in a squeezed object): the run
            # ends there, with what the last good state shows.
            broke, t = str(error).splitlines()[0], t_last
            logger.warning(
                "clutter run seed %d: the simulation failed after t = %.1f s: %s",
                seed,
                t_last,
                broke,
            )
            break
        watch.step(t)
        if watch.t_end is not None and t >= watch.t_end + SETTLE_TIME:
            break
    return broke, t


def run_clutter_clearing(
    seed: int = 0,
    *,
    perception: str = "ground_truth",
    max_time: float = MAX_TIME,
    meshcat=None,
    tick_period: float = 0.1,
    check_period: float = 0.1,
    depth_noise: bool = False,
    select=None,
    well_seen: bool | None = None,
) -> ClutterResult:
    """Runs the clutter-clearing tree on the clutter_bins scenario dropped with `seed`, until
    the tree ends (then SETTLE_TIME more) or `max_time` s of simulated time.

    Args:
        perception: "ground_truth" (the simulator's poses, thesis fig. 6-3,
            BuildGroundTruthPlanningDiagram, MakeClutterTree), "full" (cameras, pose
            estimator, refinement and tracker, fig. 6-1, BuildFullStackDiagram; MakeClutterTree
            with a CloudLedger and `well_seen`: the poses that bin1's cloud bears out, then
            grasps on the merged cloud, then the other poses)
            or "cloud" (cameras and the merged cloud only,
            BuildCloudClearingDiagram, MakeCloudClearingTree; the runner names the objects each
            attempt moved into bin2, from the simulator).
        meshcat: if given, the run is drawn and recorded there (in real time).
        check_period: s between the runner's looks at the tree's status and, with
            perception, at the pose errors of the objects newly found in bin1.
        depth_noise: the cameras' depth images with the station's RealSense-like noise
            (`DepthNoise()`, seeded with the scenario's seed); no effect on ground truth.
        select: perception "cloud" only: a grasp selection in place of the course's,
            `select(p_W, normals_W, walls_W, floor_z, base_xy, avoid)` -> X_WG or None
            (CloudPick).
        well_seen: perception "full" only: a pose that bin1's cloud bears out is picked
            before any grasp on the cloud (MakeClutterTree's `well_seen`); None (the default)
            is True on the full stack, False to grasp on the cloud first.
    """
    _check_arguments(seed, perception, max_time)
    if select is not None and perception != "cloud":
        raise ValueError("a grasp selection (select) is for perception 'cloud' only")
    if well_seen and perception != "full":
        raise ValueError("well_seen is for perception 'full' only")
    well_seen = perception == "full" if well_seen is None else well_seen
    scenario = clutter_scenario(seed, cameras=() if perception == "ground_truth" else None)
    if depth_noise:
        scenario = dataclasses.replace(scenario, depth_noise=DepthNoise())
    made = {}
    diagram, station, tree = _build(
        scenario, perception, _root_maker(perception, made, select, well_seen), meshcat, tick_period
    )
    ledger = made["root"].ledger
    simulator = Simulator(diagram)
    watch = _RunWatch(simulator, station, tree, ledger, perception)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
        meshcat.StartRecording()
    start = time.perf_counter()
    simulator.Initialize()
    watch.last = watch.truth()
    broke, t = _simulate(simulator, watch, seed, max_time, check_period)
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    if broke and ledger.current is not None:
        ledger.current.outcome, ledger.current.reason = "simulation_failed", broke
        ledger.current.t_end = float(t)
    result = _result(
        seed,
        perception,
        ledger,
        watch.last,
        watch.t_end,
        max_time,
        watch.status,
        wall,
        watch.errors,
        tree.tree_string(),
        watch.on_cloud if perception != "cloud" else None,
    )
    if broke:
        result.uncleared = {n: "simulation_failed" for n in result.uncleared}
        result.task_time = float(t)
        result.message += f"; the simulation failed after t = {t:.1f} s ({broke})"
    return result


def _result(
    seed, perception, ledger, poses, t_end, max_time, status, wall, errors, tree_text, on_cloud=None
):
    locations = {n: where(ledger.bins, poses[n]) for n in ledger.objects}
    cleared = [n for n in ledger.objects if locations[n] == TARGET_BIN]
    # Every attempt in the order they started: on poses, and (full perception) on the cloud.
    attempts = sorted(ledger.attempts + list(on_cloud or []), key=lambda a: a.t_start)
    failures = {}
    for a in attempts:
        outcome = "timeout" if a.outcome == "running" else a.outcome
        if outcome != "cleared" and a.kind == "pick":
            failures[outcome] = failures.get(outcome, 0) + 1
    uncleared = {}
    for n in ledger.objects:
        if n in cleared:
            continue
        if perception == "cloud":
            # Attempts are not on an object: what is left is where it is.
            uncleared[n] = (
                "knocked_out"
                if locations[n] != SOURCE_BIN
                else "timeout"
                if t_end is None
                else "not_picked"
            )
            continue
        mine = [a for a in attempts if a.object == n]
        if mine and mine[-1].outcome == "running":
            uncleared[n] = "timeout"
        elif mine and mine[-1].outcome == "cleared":
            uncleared[n] = "knocked_out"  # it was put in bin2 and left it
        elif locations[n] != SOURCE_BIN and not (
            mine and locations[n] == "elsewhere" and mine[-1].outcome != "cleared"
        ):
            uncleared[n] = "knocked_out"
        elif t_end is None and (not mine or ledger.failures(n) < MAX_ATTEMPTS):
            uncleared[n] = "timeout"
        elif not mine and (n in ledger.unseen or n not in ledger.seen_in_bin1):
            uncleared[n] = "not_perceived"
        else:
            uncleared[n] = mine[-1].outcome if mine else "other"
    finished = t_end is not None
    text = f"{len(cleared)} of {len(ledger.objects)} objects in {TARGET_BIN}"
    if finished:
        text += f"; the tree {'ended' if status == SUCCESS else 'failed'} at t = {t_end:.1f} s"
    else:
        text += f"; not done after {max_time:.0f} s"
    if uncleared:
        text += "; not cleared: " + ", ".join(f"{n} ({c})" for n, c in uncleared.items())
    return ClutterResult(
        int(seed),
        perception,
        tuple(ledger.objects),
        cleared,
        locations,
        finished,
        float(t_end if finished else max_time),
        failures,
        uncleared,
        [dataclasses.replace(a) for a in attempts],
        wall,
        errors,
        text,
        tree_text,
        tuple(n for n in ledger.objects if n in ledger.seen_in_bin1),
    )


__all__ = [
    "FULL_STACK_OPTIONS",
    "LOOK_TIME",
    "MAX_TIME",
    "PERCEPTIONS",
    "SETTLE_TIME",
    "ClutterResult",
    "clutter_scenario",
    "run_clutter_clearing",
]
