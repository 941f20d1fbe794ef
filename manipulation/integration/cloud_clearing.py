"""Clutter clearing from the point cloud alone (perception "cloud"): the robot does not know
which objects lie in bin1, only what its three cameras see there. It grasps whatever a grasp
from above fits best on the merged cloud (perception.grasp_selection) and lets go of it over
bin2, until bin1 looks empty (thesis 6.2.1: perception "from only recognizing that there is a
pile in front of the robot [4] to recognizing each object").

    Sequence "Clear bin1 from the cloud"              (memory=True)
    ├── WaitUntil(CLOUD_SETTLE_TIME)                  (the objects are dropped at t = 0)
    ├── Selector "Until bin1 looks empty"             (memory=False: checked every tick)
    │   ├── Bin1LooksEmpty?                           (a fresh look finds fewer than
    │   │                                              EMPTY_POINTS there, or too many
    │   │                                              failures in a row)
    │   └── Keep going (FAILURE, SUCCESS -> RUNNING)
    │       └── Sequence "Move what is on top"        (memory=True)
    │           ├── Recover                           (gripper open, empty, clear above)
    │           ├── LookAtBin1                        (home: out of the cameras' view; still)
    │           ├── ReadBin1Cloud                     (the cloud, cropped to bin1's inside)
    │           ├── Bin1HasPoints?
    │           └── RecordCloudAttempt: CloudPick -> DropInBin2
    └── MoveHome

CloudPick plans the candidates of `bin_grasp_candidates` best first (with the RELAXED rules
when none passes the STRICT ones; the planning world has
the bins and the robot, no objects: the cloud stood for them when the grasp was chosen) and
holds what the fingers closed on: they stop short of closing (HELD_WIDTH). DropInBin2 carries
it straight over to bin2, high enough for any YCB object to clear the rims, and opens.
A failed grasp's point (missed, slipped or out of reach) is avoided by the next choices, until
an attempt succeeds.

The runner (clutter.run_clutter_clearing(perception="cloud")) counts what ends in bin2 from
the simulator, as for the other variants, and names the objects each attempt moved.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource
from pydrake.common.value import Value

from manipulation.perception.grasp_selection import (
    RELAXED,
    STRICT,
    bin_grasp_candidates,
    outside_boxes,
)
from manipulation.planning import ik
from manipulation.planning.behavior_tree import CLOUD_KEY, BehaviorTree
from manipulation.planning.behaviors import (
    PREGRASP_DISTANCE,
    WSG_CLOSED,
    WSG_OPEN,
    MoveHome,
    RobotModel,
    _Action,
    _Behaviour,
    _Condition,
)

logger = logging.getLogger("manipulation.integration")

CLOUD_SETTLE_TIME = 3.0      # s: the dropped objects have come to rest (they fall 0.3-0.9 m)
CLOUD_LOOK_WAIT = 0.3        # s the arm stands still at home before the cloud is read
VOXEL_SIZE = 0.005           # m between the cloud's points once it is downsampled
WALL_MARGIN = 0.005          # m: points this close to the bin's walls and floor are the bin's
ABOVE_RIM = 0.12             # m: points higher above bin1's rim are the robot's, not the pile's
NORMAL_RADIUS = 0.012        # m: the normals are fit to the neighbours this close
EMPTY_POINTS = 40            # fewer points than this in bin1: it is empty
MAX_CLOUD_ATTEMPTS = 24      # attempts in a run
MAX_FAILURES_IN_A_ROW = 6    # failed attempts in a row, and bin1 is given up on
CLOUD_MAX_GRASPS = 10        # grasps planned in full per attempt, of those the IK screen passes
CLOUD_MAX_SCREENED = 60      # grasps screened by IK per attempt, best first
CLOUD_MIN_DISTANCE = 0.004   # m, robot to the bins, at every IK knot
HELD_WIDTH = 0.004           # m: fingers closed further than this hold nothing
CARRY_HEIGHT = 0.24          # m: the fingertips this far above the highest rim when carrying


class CloudLedger:
    """The attempts of one cloud run, shared by the tree and read by the runner: `attempts`
    (clutter.Attempt; the runner fills in `object`), the failed grasps' points (`avoid`),
    the cropped cloud of the last look (`bin1_points`, 3 x N) and when it was taken."""

    def __init__(self, robot_model: RobotModel):
        from manipulation.integration.clutter import SOURCE_BIN, bin_boxes, bin_volumes

        self.robot = robot_model
        self.bins = bin_volumes(robot_model)
        self.source = self.bins[SOURCE_BIN]
        self.boxes = bin_boxes(robot_model, SOURCE_BIN)
        plant = robot_model.plant
        base = plant.GetBodyByName("iiwa_link_0", robot_model.iiwa)
        self.base_xy = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(),
                                                 base).translation()[:2]
        self.attempts: list = []
        self.current = None
        self.avoid: list[np.ndarray] = []
        self.bin1_points: np.ndarray | None = None
        self.bin1_normals: np.ndarray | None = None
        self.bin1_walls: np.ndarray | None = None
        self.last_look: float | None = None
        self.objects = tuple(robot_model.objects)
        self.seen_in_bin1: set[str] = set()   # nothing is recognised, so none is ever seen

    def looked_since_last_attempt(self) -> bool:
        if self.last_look is None or self.bin1_points is None:
            return False
        ends = [a.t_end for a in self.attempts if a.t_end is not None]
        return not ends or self.last_look >= max(ends) - 1e-9

    def failures_in_a_row(self) -> int:
        n = 0
        for a in reversed(self.attempts):
            if a.outcome == "running":
                continue
            if a.outcome == "cleared":
                break
            n += 1
        return n

    def look(self, cloud, t: float):
        """Keeps what `cloud` (the merged cloud, in W) shows in bin1 (`crop`) and its normals
        (NORMAL_RADIUS), as the look at time t."""
        from manipulation.perception import estimate_normals, make_point_cloud

        p, self.bin1_walls = self.crop(cloud)
        self.bin1_points, self.last_look = p, float(t)
        self.bin1_normals = (estimate_normals(make_point_cloud(p), NORMAL_RADIUS).normals()
                             if p.shape[1] else np.zeros((3, 0)))

    def crop(self, cloud) -> tuple[np.ndarray, np.ndarray]:
        """The points of `cloud` (a Drake PointCloud in W) inside bin1 clear of its walls and
        floor, and those of its walls and floor (up to ABOVE_RIM over the rim), each
        downsampled to VOXEL_SIZE: (3 x N, 3 x M)."""
        from manipulation.perception import downsample, make_point_cloud

        p = cloud.xyzs()
        p = p[:, np.all(np.isfinite(p), axis=0)]
        b = self.source
        p_S = b.X_WS.inverse().multiply(p)
        inside = ((np.abs(p_S[0]) < b.half_x + 0.03) & (np.abs(p_S[1]) < b.half_y + 0.03)
                  & (p[2] < b.rim_z + ABOVE_RIM) & (p[2] > b.floor_z - 0.03))
        p = p[:, inside]
        pile = outside_boxes(p, self.boxes, WALL_MARGIN)

        def thin(q, size):
            return downsample(make_point_cloud(q), size).xyzs() if q.shape[1] else q
        # The walls only stop the gripper: coarser points do.
        return thin(p[:, pile], VOXEL_SIZE), thin(p[:, ~pile], 2 * VOXEL_SIZE)

    def start(self, attempt):
        self.current = attempt
        self.attempts.append(attempt)

    def finish(self, outcome: str, reason: str, t: float):
        a = self.current
        a.outcome, a.reason, a.t_end = outcome, reason, t
        self.current = None
        logger.info("cloud attempt %d at t = %.1f-%.1f s: %s%s", len(self.attempts),
                    a.t_start, t, outcome, f" ({reason})" if reason else "")


# --- Behaviours -----------------------------------------------------------------------------------


class WaitUntil(_Behaviour):
    """RUNNING until the simulated time is `t` s, then SUCCESS."""

    def __init__(self, t: float, name: str | None = None):
        super().__init__(name or f"WaitUntil({t:g} s)")
        self.t = float(t)

    def _update(self) -> Status:
        if float(self.read("time")) >= self.t - 1e-9:
            return Status.SUCCESS
        self.feedback_message = "waiting for the objects to settle"
        return Status.RUNNING


class ReadBin1Cloud(_Behaviour):
    """Reads the merged cloud (the blackboard's `point_cloud`), crops it to bin1 and keeps it in
    the ledger: SUCCESS."""

    def __init__(self, ledger: CloudLedger, name: str = "ReadBin1Cloud"):
        super().__init__(name)
        self.ledger = ledger
        self.blackboard.register_key(CLOUD_KEY, access=Access.READ)

    def _update(self) -> Status:
        try:
            read = self.blackboard.get(CLOUD_KEY)
        except KeyError:
            return self._fail("no point cloud on the blackboard: build the BehaviorTree with "
                              "point_cloud=True and connect its 'point_cloud' input")
        self.ledger.look(read(), float(self.read("time")))
        self.feedback_message = f"{self.ledger.bin1_points.shape[1]} points in bin1"
        return Status.SUCCESS


class Bin1HasPoints(_Condition):
    def __init__(self, ledger: CloudLedger, name: str = "Bin1HasPoints?"):
        super().__init__(name)
        self.ledger = ledger

    def check(self):
        n = 0 if self.ledger.bin1_points is None else self.ledger.bin1_points.shape[1]
        return n >= EMPTY_POINTS, f"{n} points in bin1"


class Bin1LooksEmpty(_Condition):
    """SUCCESS when no attempt runs and either the last look (taken since the last attempt)
    found fewer than EMPTY_POINTS points in bin1, or MAX_FAILURES_IN_A_ROW attempts in a row
    failed, or MAX_CLOUD_ATTEMPTS were made."""

    def __init__(self, ledger: CloudLedger, name: str = "Bin1LooksEmpty?"):
        super().__init__(name)
        self.ledger = ledger

    def check(self):
        ledger = self.ledger
        if ledger.current is not None:
            return False, "an attempt is running"
        if ledger.failures_in_a_row() >= MAX_FAILURES_IN_A_ROW:
            return True, f"{ledger.failures_in_a_row()} failed attempts in a row"
        if len(ledger.attempts) >= MAX_CLOUD_ATTEMPTS:
            return True, f"{len(ledger.attempts)} attempts made"
        if not ledger.looked_since_last_attempt():
            return False, "not looked since the last attempt"
        n = ledger.bin1_points.shape[1]
        return n < EMPTY_POINTS, f"{n} points in bin1"


def _held(width: float) -> bool:
    return width > HELD_WIDTH


class CloudPick(_Action):
    """Grasps what the cloud offers (module docstring): stages approach (fingers opening to
    the WSG's stroke), insert, close, lift (straight up until the fingertips are CARRY_HEIGHT
    above the highest rim, or as far as the arm reaches). SUCCESS when the fingers hold
    something at the end of the lift; FAILURE with the reason otherwise."""

    def __init__(self, robot_model: RobotModel, ledger: CloudLedger, name: str = "CloudPick"):
        super().__init__(robot_model, name)
        self.ledger = ledger
        self.chosen = None
        self.rim_z = max(v.rim_z for v in ledger.bins.values())

    def start(self) -> Status:
        ledger, robot = self.ledger, self.robot
        points = ledger.bin1_points
        self.chosen = None
        if points is None:
            return self.fail("no grasp fits: bin1 has not been looked at")
        # The objects stay parked (run_clutter_clearing): the cloud stands for them.
        self.sync_world()
        grasps = []
        for rules in (STRICT, RELAXED):
            # The relaxed thresholds only when nothing passes the strict ones.
            grasps = bin_grasp_candidates(points, floor_z=ledger.source.floor_z,
                                          normals_W=ledger.bin1_normals,
                                          obstacles_W=ledger.bin1_walls,
                                          base_xy=ledger.base_xy, seed=len(ledger.attempts),
                                          avoid=ledger.avoid, rules=rules)
            if grasps:
                if rules is RELAXED:
                    for g in grasps:
                        g.label = "relaxed " + g.label
                break
        if not grasps:
            return self.fail(f"no grasp fits what the cloud shows in bin1 ({points.shape[1]} "
                             "points)")
        q = self.q()
        robot.set_fingers(ik.WSG_OPENING)
        failures, tried = [], 0
        for g in grasps[:CLOUD_MAX_SCREENED]:
            if tried >= CLOUD_MAX_GRASPS:
                break
            plans = self._plan(q, g.X_WG)
            if isinstance(plans, str):
                failures.append(f"{g.label}: {plans}")
                # Screened out (IK alone) costs little; a planned one counts.
                tried += not plans.startswith("screen")
                continue
            self.chosen = (g.label, g.X_WG, g.center)
            self._plans = plans
            logger.info("%s: %s", self.name, g.label)
            return self.issue("approach", plans["approach"], ik.WSG_OPENING)
        # The best grasp's point is avoided next time: it cannot be taken from here.
        self.ledger.avoid.append(grasps[0].center)
        failures.sort(key=lambda f: "screen" in f)
        return self.fail(f"no feasible grasp of the pile ({tried} planned, "
                         f"{len(failures) - tried} screened out): " + " | ".join(failures[:3])
                         + (" | ..." if len(failures) > 3 else ""))

    @staticmethod
    def _tip(X_WG: RigidTransform) -> np.ndarray:
        return X_WG.translation() + X_WG.rotation().col(1) * ik.FINGERTIP_Y

    def _plan(self, q, X_WG: RigidTransform):
        robot = self.robot
        grasp = ik.SolveGraspIK(robot.plant, X_WG, q, plant_context=robot.context,
                                min_distance=None)
        if not grasp.success:
            return f"screen: grasp: {grasp.message}"
        room = robot.clearance(grasp.q)
        if room.robot < CLOUD_MIN_DISTANCE:
            return (f"screen: grasp: the robot would be {1000 * room.robot:.1f} mm from a "
                    f"collision ({room.robot_pair})")
        X_pre = ik.lift_pose(X_WG, PREGRASP_DISTANCE)
        pre = robot.solve_ik(X_pre, grasp.q, min_distance=CLOUD_MIN_DISTANCE)
        if not pre.success:
            return f"screen: pre-grasp: {pre.message}"
        tip_z = self._tip(X_WG)[2]
        X_lift = ik.lift_pose(X_WG, max(self.rim_z + CARRY_HEIGHT - tip_z, 0.05))
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        line = self.line_knots(pre.q, X_pre, X_WG, None, CLOUD_MIN_DISTANCE)
        if isinstance(line, ik.IkResult):
            return f"grasp: {line.message}"
        knots, lengths = line
        insert = robot.joint_plan(knots, lengths)
        why = robot.check_plan(insert)
        if why:
            return f"insert: {why}"
        line = self.line_knots(knots[-1], X_WG, X_lift, None, None)
        if isinstance(line, ik.IkResult):
            # As far up as the arm reaches.
            line = self.line_knots(knots[-1], X_WG, ik.lift_pose(X_WG, 0.15), None, None)
            if isinstance(line, ik.IkResult):
                return f"lift: {line.message}"
        lift = robot.joint_plan(*line)
        why = robot.check_plan(lift)
        if why:
            return f"lift: {why}"
        return {"approach": approach, "insert": insert, "lift": lift}

    def during(self, stage) -> Status | None:
        if stage.name == "lift" and not _held(float(self.read("wsg_width"))):
            return self._slipped()
        return None

    def _slipped(self) -> Status:
        # Not the same grasp again: the next ones are centred elsewhere (until one succeeds).
        self.ledger.avoid.append(self.chosen[2])
        return self.fail("what was grasped slipped out of the gripper during the lift")

    def next_stage(self, stage) -> Status:
        if stage.name == "approach":
            return self.issue("insert", self.from_here(self._plans["insert"]))
        if stage.name == "insert":
            return self.hold("close", WSG_CLOSED)
        width = float(self.read("wsg_width"))
        if stage.name == "close":
            if not _held(width):
                self.ledger.avoid.append(self.chosen[2])
                return self.fail(f"nothing is held: not held after closing (the fingers are "
                                 f"{1000 * width:.1f} mm apart)")
            return self.issue("lift", self.from_here(self._plans["lift"]))
        if _held(width):
            self.stage = None
            self.feedback_message = f"holding something {1000 * width:.0f} mm wide"
            return Status.SUCCESS
        return self._slipped()


class DropInBin2(_Action):
    """Carries what the gripper holds over bin2's middle, the fingertips CARRY_HEIGHT above the
    highest rim and pointing down, along a straight line (or any clear path there), and opens
    the fingers: SUCCESS. FAILURE if it leaves the gripper on the way."""

    def __init__(self, robot_model: RobotModel, ledger: CloudLedger, name: str = "DropInBin2"):
        from manipulation.integration.clutter import TARGET_BIN

        super().__init__(robot_model, name)
        self.ledger = ledger
        self.target = ledger.bins[TARGET_BIN]
        self.rim_z = max(v.rim_z for v in ledger.bins.values())

    def start(self) -> Status:
        if not _held(float(self.read("wsg_width"))):
            return self.fail("nothing is in the gripper: it left the gripper during the lift")
        self.sync_world()
        q = self.q()
        X_now = self.robot.X_WG(q)
        # Straight down, the fingers closing along the same level direction as now.
        x = X_now.rotation().col(0)
        x = np.array([x[0], x[1], 0.0])
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
        y = np.array([0.0, 0.0, -1.0])
        R = RotationMatrix(np.column_stack([x, y, np.cross(x, y)]))
        p_tip = self.target.X_WS.translation().copy()
        p_tip[2] = self.rim_z + CARRY_HEIGHT
        X_drop = RigidTransform(R, p_tip - R.col(1) * ik.FINGERTIP_Y)
        line = self.line_knots(q, X_now, X_drop, None, None)
        if not isinstance(line, ik.IkResult):
            plan = self.robot.joint_plan(*line)
            if not self.robot.check_plan(plan):
                return self.issue("carry", plan)
        goal = self.robot.solve_ik(X_drop, q)
        if not goal.success:
            return self.fail(f"no reachable spot over bin2: {goal.message}")
        plan, why = self.path_to(goal.q)
        if plan is None:
            return self.fail(f"no reachable spot over bin2: {why}")
        return self.issue("carry", plan)

    def during(self, stage) -> Status | None:
        if stage.name == "carry" and not _held(float(self.read("wsg_width"))):
            return self.fail("what was grasped left the gripper during the carry")
        return None

    def next_stage(self, stage) -> Status:
        if stage.name == "carry":
            return self.hold("release", WSG_OPEN)
        self.stage = None
        self.feedback_message = "let go of over bin2"
        return Status.SUCCESS


class RecordCloudAttempt(py_trees.decorators.Decorator):
    """Runs one pick and drop (its child) and records it in the ledger: "cleared" on SUCCESS
    (the runner checks what really went into bin2), else the cause of the failing action's
    reason (clutter.failure_cause). SUCCESS either way; an attempt running longer than
    `timeout` s is stopped and recorded as "attempt_timeout"."""

    def __init__(self, child, ledger: CloudLedger, timeout: float | None = None,
                 name: str = "RecordCloudAttempt"):
        from manipulation.integration.clutter import ATTEMPT_TIMEOUT

        super().__init__(name, child)
        self.ledger = ledger
        self.timeout = float(ATTEMPT_TIMEOUT if timeout is None else timeout)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        self.blackboard.register_key("time", access=Access.READ)
        self.blackboard.register_key("plan", access=Access.WRITE)

    def initialise(self):
        from manipulation.integration.clutter import Attempt

        self.ledger.start(Attempt("", float(self.blackboard.time)))

    def update(self) -> Status:
        from manipulation.integration.clutter import _failure_reason, failure_cause

        t = float(self.blackboard.time)
        attempt = self.ledger.current
        pick = next((b for b in self.decorated.iterate() if isinstance(b, CloudPick)), None)
        if pick is not None and pick.chosen is not None:
            attempt.grasp = pick.chosen[0]
        status = self.decorated.status
        if status == Status.RUNNING:
            if t - attempt.t_start <= self.timeout:
                return Status.RUNNING
            self.blackboard.plan = None
            self.ledger.finish("attempt_timeout", f"not done after {self.timeout:.0f} s", t)
            return Status.SUCCESS
        if status == Status.SUCCESS:
            self.ledger.finish("cleared", "", t)
            self.ledger.avoid.clear()     # the pile has changed: every place is worth a try
            return Status.SUCCESS
        reason = _failure_reason(self.decorated).removeprefix("(unchanged) ")
        self.ledger.finish(failure_cause(reason), reason, t)
        return Status.SUCCESS


def MakeCloudClearingTree(robot_model: RobotModel,
                          ledger: CloudLedger | None = None) -> py_trees.behaviour.Behaviour:
    """The cloud clearing tree (module docstring), run once (a OneShot root); its ledger is
    `root.ledger`."""
    from manipulation.integration.clutter import LookAtBin1, Recover

    if ledger is None:
        ledger = CloudLedger(robot_model)
    attempt = py_trees.composites.Sequence("Pick and drop", memory=True, children=[
        CloudPick(robot_model, ledger), DropInBin2(robot_model, ledger)])
    move_one = py_trees.composites.Sequence("Move what is on top", memory=True, children=[
        Recover(robot_model, ledger), LookAtBin1(robot_model, ledger, CLOUD_LOOK_WAIT),
        ReadBin1Cloud(ledger), Bin1HasPoints(ledger), RecordCloudAttempt(attempt, ledger)])
    keep_going = py_trees.decorators.FailureIsRunning(
        name="Keep going", child=py_trees.decorators.SuccessIsRunning(
            name="Next", child=move_one))
    task = py_trees.composites.Sequence("Clear bin1 from the cloud", memory=True, children=[
        WaitUntil(CLOUD_SETTLE_TIME),
        py_trees.composites.Selector("Until bin1 looks empty", memory=False, children=[
            Bin1LooksEmpty(ledger), keep_going]),
        MoveHome(robot_model),
    ])
    root = py_trees.decorators.OneShot(
        name="Once", child=task, policy=py_trees.common.OneShotPolicy.ON_COMPLETION)
    root.ledger = ledger
    return root


@dataclasses.dataclass
class CloudClearingDiagram:
    """What BuildCloudClearingDiagram built."""

    diagram: object
    station: object
    robot_model: RobotModel
    behavior_tree: object
    point_cloud: object


def BuildCloudClearingDiagram(scenario, make_root, meshcat=None, tick_period: float = 0.1):
    """The station (with its cameras), the point-cloud pipeline, a BehaviorTree of
    `make_root(robot_model)` reading the merged cloud (and an empty pose bundle: nothing is
    recognised), and the plan runner: a CloudClearingDiagram."""
    from manipulation.integration.wiring import AddPlanning, AddStation
    from manipulation.perception import AddPointCloudPipeline

    builder = DiagramBuilder()
    station, robot_model = AddStation(builder, scenario, meshcat)
    if not station.camera_names():
        raise ValueError("perception 'cloud' needs the station's cameras; this scenario has "
                         "none")
    cloud = AddPointCloudPipeline(builder, station)
    nothing = builder.AddNamedSystem("no_poses", ConstantValueSource(Value({})))
    root = make_root(robot_model)
    planning = AddPlanning(
        builder, station, robot_model, nothing.get_output_port(), object_names=[],
        tick_period=tick_period, point_cloud=cloud,
        behavior_tree=lambda rm: BehaviorTree(root, [], tick_period, rm, point_cloud=True))
    diagram = builder.Build()
    diagram.set_name("cloud_clearing")

    return CloudClearingDiagram(diagram, station, robot_model, planning.behavior_tree, cloud)


__all__ = ["BuildCloudClearingDiagram", "Bin1LooksEmpty", "CloudClearingDiagram", "CloudLedger", "CloudPick",
           "DropInBin2", "MakeCloudClearingTree", "ReadBin1Cloud", "RecordCloudAttempt",
           "WaitUntil"]
