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
    │           └── Selector "Stir or pick"           (memory=True)
    │               ├── Sequence: StirCalledFor? -> RecordStir: StirBin1
    │               └── RecordCloudAttempt: CloudPick -> DropInBin2
    └── MoveHome

ReadBin1Cloud keeps what the cameras see in bin1 as the pile, and what the gripper must not
touch apart: bin1's walls, and what lies on its rim or over it outside (a dropped object);
points of the robot itself (in view when the arm could not go home) are neither.
CloudPick plans the candidates of `bin_grasp_candidates` best first (with the RELAXED rules
when none passes the STRICT ones; the planning world has
the bins and the robot, no objects: the cloud stood for them when the grasp was chosen) and
holds what the fingers closed on (commanded to CLOUD_SQUEEZE, past closed, so that they squeeze
with the whole CLOUD_FORCE_LIMIT, the WSG 50's rated 80 N): they stop short of closing
(HELD_WIDTH). DropInBin2 carries it straight over to bin2 (at CARRY_SPEED, faster than the
lines in the pile), high enough for any YCB object to clear the rims, and opens.
A failed grasp's point (missed, slipped, out of reach, or blocked on the way: the planning
world does not hold what the arm ran into, and the next plan there meets it again) is avoided
by the next choices, until an attempt succeeds; where the arm was blocked or the fingers
closed on nothing, no grasp is tried at all (NO_GO_RADIUS). When no grasp fits (or none can be
reached), or STIR_AFTER_FAILURES picks in a row failed, StirBin1 first pushes the closed
fingertips through a top of the pile, towards the empty part of the bin, or rolls what lies
against a wall away from it (stir_strokes; at most MAX_STIRS a run; the gripper upright or
leaned away from the robot, which reaches the far side of bin1): a pile that offers no grasp
offers another once it has moved. A top stirred since the last cleared pick is stirred after
the others: stirred again, it mostly stays put. An action whose arm falls BLOCKED_ERROR behind
its plan stops there (a stir rises from where it is): kept pushing, the arm's command would
run ahead of it (the plan runner takes a plan that starts more than 0.1 rad from its command
only where the arm stands still).

The runner (clutter.run_clutter_clearing(perception="cloud")) counts what ends in bin2 from
the simulator, as for the other variants, and names the objects each attempt moved.

The full stack's clutter tree (clutter.MakeClutterTree with a CloudLedger) uses the same "Stir
or pick" (MakeStirOrPick) first, and the objects' poses when the cloud shows too little in bin1
to grasp. Its planning world holds the perceived objects; the actions here take them out of it
(they are what is grasped or pushed).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.common.value import Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from manipulation.perception.grasp_selection import (
    RELAXED,
    STRICT,
    bin_grasp_candidates,
    grasp_rotation,
    outside_boxes,
)
from manipulation.planning import ik
from manipulation.planning.behavior_tree import CLOUD_KEY, BehaviorTree
from manipulation.planning.behaviors import (
    LINE_SPEED,
    PREGRASP_DISTANCE,
    WSG_CLOSED,
    WSG_OPEN,
    Action,
    Behavior,
    Condition,
    MoveHome,
    RobotModel,
)
from manipulation.planning.failure_causes import FailureCause, failed_action
from manipulation.planning.plan_data import PlanData
from manipulation.station.gripper import GRIPPER

logger = logging.getLogger("manipulation.integration")

CLOUD_SETTLE_TIME = 3.0      # s: the dropped objects have come to rest (they fall 0.3-0.9 m)
CLOUD_LOOK_WAIT = 0.3        # s the arm stands still at home before the cloud is read
VOXEL_SIZE = 0.005           # m between the cloud's points once it is downsampled
WALL_MARGIN = 0.005          # m: points this close to the bin's walls and floor are the bin's
ABOVE_RIM = 0.12             # m: points higher above bin1's rim are the robot's, not the pile's
OUTSIDE_REACH = 0.15         # m outside bin1's walls that what lies on or over its rim is seen
ROBOT_MARGIN = 0.03          # m: points this near the robot's collision shapes are the robot's
NORMAL_RADIUS = 0.012        # m: the normals are fit to the neighbours this close
EMPTY_POINTS = 40            # fewer points than this in bin1: it is empty
MAX_CLOUD_ATTEMPTS = 40      # attempts in a run
MAX_FAILURES_IN_A_ROW = 16   # failed attempts in a row, and bin1 is given up on
CLOUD_MAX_GRASPS = 10        # grasps planned in full per attempt, of those the IK screen passes
CLOUD_MAX_SCREENED = 60      # grasps screened by IK per attempt, best first
CLOUD_MIN_DISTANCE = 0.004   # m, robot to the bins, at every IK knot
HELD_WIDTH = 0.004           # m: fingers closed further than this hold nothing
BLOCKED_ERROR = 0.06         # rad: the arm this far from its plan (allowing for lag) is blocked
# N: the force limit the cloud run's gripper squeezes with, the WSG 50's rated grip force (the
# model's finger effort limit), not the stations' 40 N (WSG_FORCE_LIMIT). A cloud grasp is
# often off an object's middle or on a curved flank: over 20 seeds at 40 N, 68 of the 171
# grasps that held after closing slipped during the lift; at 80 N (and the faster carry),
# 58 of 156. Most slips are of grasps that only the RELAXED rules let through.
CLOUD_FORCE_LIMIT = 80.0
# m: the finger separation CloudPick commands to close. The WSG controller's force is its
# proportional gain (Drake's SchunkWsgPositionController: 200 N/m) times the distance to the
# command, capped by the force limit: closing to 0 squeezes a 30 mm object with 6 N, and
# cloud grasps let it turn out. Closing to -0.45 m squeezes anything with the whole
# CLOUD_FORCE_LIMIT (200 N/m x 0.45 m = 90 N, over it).
CLOUD_SQUEEZE = -0.45
MAX_STIRS = 16               # stirs of the pile in a run
STIR_AFTER_FAILURES = 3      # failed attempts in a row (of any cause) that call for a stir
STIR_DEPTH = 0.035           # m below the top of the pile that the closed fingertips push
STIR_FLOOR = 0.03            # m above bin1's floor that the fingertips stay, at least
STIR_RUN_UP = 0.06           # m before the top point that the stroke starts
STIR_FOLLOW = 0.09           # m past it that the stroke ends
STIR_WALL_MARGIN = 0.03      # m the fingertips keep from bin1's walls (the planner checks the rest)
STIR_CELL = 0.02             # m: the grid the empty part of bin1 is found on
STIR_NEAR_WALL = 0.07        # m: a top this close to a wall is rolled away from it first
# m from the wall along which it rolls that a roll's start is also tried, when the top reaches
# there: pressed in a corner, the gripper's body (146 mm across the stroke) meets that wall.
STIR_CORNER_ROOM = 0.09
# A stir's top: the points less than STIR_TOP_HEIGHT (m) below its highest one, joined to it
# by steps of at most STIR_TOP_STEP (m) across. The targets are the highest points of
# different tops (a box's flat top is one target, not four), and a target this close across
# (m) and in height (m) to a top stirred since the last cleared pick is that top again: the
# strokes of other tops go first.
STIR_TOP_HEIGHT = 0.01
STIR_TOP_STEP = 0.012
STIR_REPEAT_RADIUS = 0.02
STIR_REPEAT_HEIGHT = 0.02
# m: a grasp centred this close across to where the arm was blocked on the way to one, or
# the fingers closed on nothing (since the last cleared pick), is not tried: the next plan
# there meets the same thing, or the cloud there shows what the fingers cannot hold.
NO_GO_RADIUS = 0.03
STIR_PRESS = 0.005           # m into the top the fingertips press, rolling it
STIR_TILTS_DEG = (0.0, 20.0, 40.0)   # the stroke's approach leaned away from the robot
STIR_SPEED = 0.04            # m/s along the stroke (a slow push moves objects, not the arm)
CARRY_SPEED = 0.2            # m/s: the gripper's average speed on the line over to bin2
CARRY_HEIGHT = 0.24          # m: the fingertips this far above the highest rim when carrying


class CloudLedger:
    """The attempts of one cloud run, shared by the tree and read by the runner: `attempts`
    (clutter.Attempt; the runner fills in `object`), the failed grasps' points (`avoid`), those
    where the arm was blocked on the way or the fingers closed on nothing (`no_go`), the tops
    stirred (`stirred`, 3 x M points each; these three since the last cleared pick), the
    cropped cloud of the last look (`bin1_points`, 3 x N) and when it was taken."""

    def __init__(self, robot_model: RobotModel):
        from manipulation.tasks.clutter.clutter import SOURCE_BIN, bin_boxes, bin_volumes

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
        self.no_go: list[np.ndarray] = []
        self.stirred: list[np.ndarray] = []
        self.bin1_points: np.ndarray | None = None
        self.bin1_normals: np.ndarray | None = None
        self.bin1_walls: np.ndarray | None = None
        self.last_look: float | None = None
        self.objects = tuple(robot_model.objects)
        self.seen_in_bin1: set[str] = set()   # nothing is recognised, so none is ever seen

    def picks(self) -> list:
        """The pick attempts (not the stirs)."""
        return [a for a in self.attempts if not _is_stir(a)]

    def stirs(self) -> list:
        return [a for a in self.attempts if _is_stir(a)]

    def looked_since_last_attempt(self) -> bool:
        if self.last_look is None or self.bin1_points is None:
            return False
        ends = [a.t_end for a in self.attempts if a.t_end is not None]
        return not ends or self.last_look >= max(ends) - 1e-9

    def failures_in_a_row(self) -> int:
        n = 0
        for a in reversed(self.attempts):
            if a.outcome == "running" or _is_stir(a):
                continue
            if a.outcome == "cleared":
                break
            n += 1
        return n

    def look(self, cloud, t: float, q=None, wsg_width: float = 0.0):
        """Keeps what `cloud` (the merged cloud, in W) shows in bin1 (`crop`) and its normals
        (NORMAL_RADIUS), as the look at time t. With the arm's configuration `q` (and the
        fingers `wsg_width` apart), the points within ROBOT_MARGIN of the robot are left out:
        when the arm cannot go home, the look is taken with it in view, and a grasp of its own
        fingers would hold nothing."""
        from manipulation.perception import estimate_normals, make_point_cloud

        p, self.bin1_walls = self.crop(cloud)
        if q is not None:
            p = p[:, ~self.robot.near_robot(p, q, wsg_width, ROBOT_MARGIN)]
            walls = self.bin1_walls
            self.bin1_walls = walls[:, ~self.robot.near_robot(walls, q, wsg_width, ROBOT_MARGIN)]
        self.bin1_points, self.last_look = p, float(t)
        self.bin1_normals = (estimate_normals(make_point_cloud(p), NORMAL_RADIUS).normals()
                             if p.shape[1] else np.zeros((3, 0)))

    def crop(self, cloud) -> tuple[np.ndarray, np.ndarray]:
        """The points of `cloud` (a Drake PointCloud in W) inside bin1 clear of its walls and
        floor, and those the gripper must not touch: its walls and floor (up to ABOVE_RIM over
        the rim) and what lies on its rim or over it, up to OUTSIDE_REACH outside; each
        downsampled to VOXEL_SIZE (the second, coarser): (3 x N, 3 x M)."""
        from manipulation.perception import downsample, make_point_cloud

        p = cloud.xyzs()
        p = p[:, np.all(np.isfinite(p), axis=0)]
        b = self.source
        p_S = b.X_WS.inverse().multiply(p)

        def within(margin):   # bin1's footprint grown by margin, up to ABOVE_RIM over the rim
            return ((np.abs(p_S[0]) < b.half_x + margin) & (np.abs(p_S[1]) < b.half_y + margin)
                    & (p[2] < b.rim_z + ABOVE_RIM))
        inside = within(0.03) & (p[2] > b.floor_z - 0.03)
        # What lies on the rim or over it, outside: an object dropped there sticks out of the
        # crop, and the fingers must not come down on the part the crop leaves out.
        over_rim = ~inside & within(OUTSIDE_REACH) & (p[2] > b.rim_z - 0.02)
        outside = p[:, over_rim]
        p = p[:, inside]
        pile = outside_boxes(p, self.boxes, WALL_MARGIN)

        def thin(q, size):
            return downsample(make_point_cloud(q), size).xyzs() if q.shape[1] else q
        # The walls only stop the gripper: coarser points do.
        return (thin(p[:, pile], VOXEL_SIZE),
                thin(np.hstack([p[:, ~pile], outside]), 2 * VOXEL_SIZE))

    def near_no_go(self, p_W) -> bool:
        """Whether `p_W` is within NO_GO_RADIUS across of a place in `no_go`."""
        return any(np.linalg.norm(np.asarray(p_W)[:2] - b[:2]) < NO_GO_RADIUS
                   for b in self.no_go)

    def stirred_before(self, target) -> bool:
        """Whether `target` (a stir's target, in W) lies on a top stirred since the last
        cleared pick (within STIR_REPEAT_RADIUS across and STIR_REPEAT_HEIGHT in height of
        one of its points)."""
        target = np.asarray(target, dtype=float)
        return any(np.any((np.hypot(*(top[:2] - target[:2, None])) < STIR_REPEAT_RADIUS)
                          & (np.abs(top[2] - target[2]) < STIR_REPEAT_HEIGHT))
                   for top in self.stirred)

    def cleared(self):
        """A pick succeeded: the pile has changed, every place is worth a try again."""
        self.avoid.clear()
        self.no_go.clear()
        self.stirred.clear()

    def start(self, attempt):
        self.current = attempt
        self.attempts.append(attempt)

    def finish(self, outcome: str, reason: str, t: float):
        a = self.current
        a.outcome, a.reason, a.t_end = str(outcome), reason, t
        self.current = None
        logger.info("cloud attempt %d at t = %.1f-%.1f s: %s%s", len(self.attempts),
                    a.t_start, t, outcome, f" ({reason})" if reason else "")


# --- Behaviours -----------------------------------------------------------------------------------


class WaitUntil(Behavior):
    """RUNNING until the simulated time is `t` s, then SUCCESS."""

    def __init__(self, t: float, name: str | None = None):
        super().__init__(name or f"WaitUntil({t:g} s)")
        self.t = float(t)

    def _update(self) -> Status:
        if float(self.read("time")) >= self.t - 1e-9:
            return Status.SUCCESS
        self.feedback_message = "waiting for the objects to settle"
        return Status.RUNNING


class ReadBin1Cloud(Behavior):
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
        self.ledger.look(read(), float(self.read("time")), q=self.read("q"),
                         wsg_width=float(self.read("wsg_width")))
        self.feedback_message = f"{self.ledger.bin1_points.shape[1]} points in bin1"
        return Status.SUCCESS


class Bin1HasPoints(Condition):
    def __init__(self, ledger: CloudLedger, name: str = "Bin1HasPoints?"):
        super().__init__(name)
        self.ledger = ledger

    def check(self):
        n = 0 if self.ledger.bin1_points is None else self.ledger.bin1_points.shape[1]
        return n >= EMPTY_POINTS, f"{n} points in bin1"


class Bin1LooksEmpty(Condition):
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
        if len(ledger.picks()) >= MAX_CLOUD_ATTEMPTS:
            return True, f"{len(ledger.picks())} attempts made"
        if not ledger.looked_since_last_attempt():
            return False, "not looked since the last attempt"
        n = ledger.bin1_points.shape[1]
        return n < EMPTY_POINTS, f"{n} points in bin1"


def _is_stir(attempt) -> bool:
    return attempt.kind == "stir"


def _blocked(action: Action, stage) -> bool:
    """Whether the arm is BLOCKED_ERROR from every point of `stage`'s plan of the last 0.3 s
    (the runner starts a plan a tick or so after it is issued). Caught early, the runner's
    command is still near the arm, so the next plan (which starts where the arm is) is taken:
    the runner refuses a plan that starts 0.1 rad from its command."""
    t = float(action.read("time")) - stage.t_issued
    q = action.q()
    behind = min(float(np.max(np.abs(q - stage.plan.q(min(max(t - lag, 0.0),
                                                           stage.plan.duration())))))
                 for lag in np.arange(0.0, 0.31, 0.05))
    return behind > BLOCKED_ERROR


def _held(width: float) -> bool:
    return width > HELD_WIDTH


class _CloudAction(Action):
    """An action on what the cloud shows: no object is in its planning world. On the full stack
    (clutter.MakeClutterTree with a cloud ledger) the perceived objects would be, and the
    grasp or the push is on them."""

    def sync_world(self):
        super().sync_world()
        self.robot.park_objects()


class CloudPick(_CloudAction):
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
            return self.fail("no grasp fits: bin1 has not been looked at", FailureCause.NO_GRASP)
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
            # Centring may bring a grasp back to an avoided point (which a slipped grasp's
            # neighbour may well hold), but not to a no-go place.
            grasps = [g for g in grasps if not ledger.near_no_go(g.center)]
            if grasps:
                if rules is RELAXED:
                    for g in grasps:
                        g.label = "relaxed " + g.label
                break
        if not grasps:
            return self.fail(f"no grasp fits what the cloud shows in bin1 ({points.shape[1]} "
                             "points)", FailureCause.NO_GRASP)
        q = self.q()
        robot.set_fingers(GRIPPER.max_opening)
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
            return self.issue("approach", plans["approach"], GRIPPER.max_opening)
        # The best grasp's point is avoided next time: it cannot be taken from here.
        self.ledger.avoid.append(grasps[0].center)
        failures.sort(key=lambda f: "screen" in f)
        return self.fail(f"no feasible grasp of the pile ({tried} planned, "
                         f"{len(failures) - tried} screened out): " + " | ".join(failures[:3])
                         + (" | ..." if len(failures) > 3 else ""),
                         FailureCause.BLOCKED if tried == 0 else FailureCause.IK_INFEASIBLE)

    @staticmethod
    def _tip(X_WG: RigidTransform) -> np.ndarray:
        return X_WG.translation() + X_WG.rotation().col(1) * GRIPPER.fingertip_y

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
        if stage.name != "close" and _blocked(self, stage):
            self._rule_out_here()
            return self.fail(f"stage '{stage.name}' did not finish: the arm is blocked", FailureCause.STAGE_TIMEOUT)
        return None

    def _rule_out_here(self):
        # Blocked on the way, or closed on nothing: no grasp here again (until one succeeds).
        self.ledger.avoid.append(self.chosen[2])
        self.ledger.no_go.append(np.asarray(self.chosen[2], dtype=float))

    def _slipped(self) -> Status:
        # Not the same grasp again: the next ones are centred elsewhere (until one succeeds).
        self.ledger.avoid.append(self.chosen[2])
        return self.fail("what was grasped slipped out of the gripper during the lift", FailureCause.SLIPPED)

    def next_stage(self, stage) -> Status:
        if stage.name == "approach":
            return self.issue("insert", self.from_here(self._plans["insert"]))
        if stage.name == "insert":
            return self.hold("close", CLOUD_SQUEEZE)
        width = float(self.read("wsg_width"))
        if stage.name == "close":
            if not _held(width):
                self._rule_out_here()
                return self.fail(f"nothing is held: not held after closing (the fingers are "
                                 f"{1000 * width:.1f} mm apart)", FailureCause.GRASP_MISSED)
            return self.issue("lift", self.from_here(self._plans["lift"]))
        if _held(width):
            self.stage = None
            self.feedback_message = f"holding something {1000 * width:.0f} mm wide"
            return Status.SUCCESS
        return self._slipped()


class DropInBin2(_CloudAction):
    """Carries what the gripper holds over bin2's middle, the fingertips CARRY_HEIGHT above the
    highest rim and pointing down, along a straight line (or any clear path there), and opens
    the fingers: SUCCESS. FAILURE if it leaves the gripper on the way."""

    def __init__(self, robot_model: RobotModel, ledger: CloudLedger, name: str = "DropInBin2"):
        from manipulation.tasks.clutter.clutter import TARGET_BIN

        super().__init__(robot_model, name)
        self.ledger = ledger
        self.target = ledger.bins[TARGET_BIN]
        self.rim_z = max(v.rim_z for v in ledger.bins.values())

    def start(self) -> Status:
        if not _held(float(self.read("wsg_width"))):
            return self.fail("nothing is in the gripper: it left the gripper during the lift", FailureCause.DROPPED_IN_TRANSIT)
        self.sync_world()
        plan, why = self.plan_carry(self.q())
        if plan is None:
            return self.fail(f"no reachable spot over bin2: {why}", FailureCause.PLACE_INFEASIBLE)
        return self.issue("carry", plan)

    def plan_carry(self, q) -> tuple[PlanData | None, str]:
        """The carry from `q` to over bin2's middle, the fingertips CARRY_HEIGHT above the rims
        and pointing down: the straight line there at CARRY_SPEED if it is clear, else a path
        to its end; (None, why) if there is no way."""
        X_now = self.robot.X_WG(q)
        # Straight down, the fingers closing along the same level direction as now.
        x = X_now.rotation().col(0)
        x = np.array([x[0], x[1], 0.0])
        x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-6 else np.array([1.0, 0.0, 0.0])
        y = np.array([0.0, 0.0, -1.0])
        R = RotationMatrix(np.column_stack([x, y, np.cross(x, y)]))
        p_tip = self.target.X_WS.translation().copy()
        p_tip[2] = self.rim_z + CARRY_HEIGHT
        X_drop = RigidTransform(R, p_tip - R.col(1) * GRIPPER.fingertip_y)
        line = self.line_knots(q, X_now, X_drop, None, None)
        if not isinstance(line, ik.IkResult):
            knots, lengths = line
            # Above the rims nothing is near: faster than the lines into and out of the pile.
            plan = self.robot.joint_plan(knots, [d * LINE_SPEED / CARRY_SPEED for d in lengths])
            if not self.robot.check_plan(plan):
                return plan, ""
        goal = self.robot.solve_ik(X_drop, q)
        if not goal.success:
            return None, goal.message
        return self.path_to(goal.q, q_start=q)

    def during(self, stage) -> Status | None:
        if stage.name == "carry" and not _held(float(self.read("wsg_width"))):
            return self.fail("what was grasped left the gripper during the carry", FailureCause.DROPPED_IN_TRANSIT)
        if stage.name == "carry" and _blocked(self, stage):
            return self.fail("stage 'carry' did not finish: the arm is blocked", FailureCause.STAGE_TIMEOUT)
        return None

    def next_stage(self, stage) -> Status:
        if stage.name == "carry":
            return self.hold("release", WSG_OPEN)
        self.stage = None
        self.feedback_message = "let go of over bin2"
        return Status.SUCCESS


@dataclasses.dataclass(frozen=True)
class StirStroke:
    """A straight push of the closed fingertips (points in W) from `start` to `end`, at one
    height, through `target`, the highest point of a top of the pile; `top` (3 x M): the
    points of that top (STIR_TOP_HEIGHT), the target alone if not given."""

    start: np.ndarray
    end: np.ndarray
    target: np.ndarray
    top: np.ndarray | None = dataclasses.field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if self.top is None:
            object.__setattr__(self, "top", np.asarray(self.target, dtype=float)[:, None])

    @property
    def direction(self) -> np.ndarray:
        d = self.end - self.start
        return d / np.linalg.norm(d)


def stir_strokes(p_W: np.ndarray, source, max_targets: int = 4) -> list[StirStroke]:
    """Pushes that topple or spread the pile in `source` (a clutter.BinVolume) that the cloud
    `p_W` (3 x N, in W, cropped to its inside) shows, best first: through the highest points
    of its tops (STIR_TOP_HEIGHT; at least 6 cm apart), STIR_DEPTH below them, towards the
    emptiest part of the bin (the middle of the STIR_CELL cells with no points), or turned 45
    or 90 degrees from there.
    A stroke is kept if both its ends keep STIR_WALL_MARGIN from the walls, and nothing the
    cloud shows stands where the fingers and the gripper's body come down at its start. A top
    within STIR_NEAR_WALL of a wall is first pressed on (STIR_PRESS) and rolled or dragged
    straight away from that wall; in a corner, also where it reaches STIR_CORNER_ROOM from the
    other wall."""
    p_W = np.asarray(p_W, dtype=float)
    if p_W.ndim != 2 or p_W.shape[0] != 3:
        raise ValueError(f"stir_strokes: p_W must be 3 x N points, got shape {p_W.shape}")
    if p_W.shape[1] == 0:
        return []
    X_SW = source.X_WS.inverse()
    p_S = X_SW.multiply(p_W)
    hx, hy = source.half_x - STIR_WALL_MARGIN, source.half_y - STIR_WALL_MARGIN
    # The emptiest part: the middle of the cells (inside the margins) with no points.
    xs = np.arange(-hx, hx + 1e-9, STIR_CELL)
    ys = np.arange(-hy, hy + 1e-9, STIR_CELL)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    ix = np.floor((p_S[0] + hx) / STIR_CELL + 0.5).astype(int)
    iy = np.floor((p_S[1] + hy) / STIR_CELL + 0.5).astype(int)
    occupied = np.zeros(gx.shape, dtype=bool)
    ok = (ix >= 0) & (ix < len(xs)) & (iy >= 0) & (iy < len(ys))
    occupied[ix[ok], iy[ok]] = True
    empty = cells[~occupied.ravel()]
    empty_middle = empty.mean(axis=0) if len(empty) else np.zeros(2)
    # The targets: the highest points, each at least 6 cm from the ones before and not on
    # their tops.
    targets, tops = [], []
    on_a_top = np.zeros(p_W.shape[1], dtype=bool)
    # (Heights are world heights, p_W[2]: the bin is level.)
    for k in np.argsort(-p_W[2]):
        if not on_a_top[k] and all(np.linalg.norm(p_S[:2, k] - p_S[:2, j]) > 0.06
                                   for j in targets):
            targets.append(k)
            top = _top_of(p_W, k)
            on_a_top |= top
            tops.append(p_W[:, top].copy())
            if len(targets) == max_targets:
                break
    strokes = []
    for k, top in zip(targets, tops):
        t = p_S[:, k]
        # Against a wall, nothing fits between: the fingertips press on its top and roll or
        # drag it away from the wall.
        room = np.array([hx + STIR_WALL_MARGIN - abs(t[0]), hy + STIR_WALL_MARGIN - abs(t[1])])
        wall = int(np.argmin(room))
        if room[wall] < STIR_NEAR_WALL:
            u = np.zeros(2)
            u[wall] = -np.sign(t[wall])
            start = np.clip(t[:2], [-hx, -hy], [hx, hy])
            starts = [start]
            other = 1 - wall
            if room[other] < STIR_CORNER_ROOM:
                # In a corner: also pressed farther from the other wall, where the top
                # reaches (cloud points as high within 15 mm there).
                moved = start.copy()
                moved[other] = np.sign(t[other]) * ((hx, hy)[other] + STIR_WALL_MARGIN
                                                    - STIR_CORNER_ROOM)
                under = ((np.hypot(*(p_S[:2] - moved[:, None])) < 0.015)
                         & (p_W[2] > p_W[2, k] - 0.015))
                if np.any(under):
                    starts.append(moved)
            for start in starts:
                end = np.clip(start + STIR_FOLLOW * u, [-hx, -hy], [hx, hy])
                if np.linalg.norm(end - start) < 0.03:
                    continue
                ends = [source.X_WS.multiply(np.array([q[0], q[1], 0.0])) for q in (start, end)]
                for e in ends:
                    e[2] = max(source.floor_z + STIR_FLOOR, p_W[2, k] - STIR_PRESS)
                strokes.append(StirStroke(ends[0], ends[1], p_W[:, k].copy(), top))
        z_tip = max(source.floor_z + STIR_FLOOR, p_W[2, k] - STIR_DEPTH)
        toward = empty_middle - t[:2]
        if np.linalg.norm(toward) < 0.02:
            toward = -t[:2]                    # towards the middle of the bin
        if np.linalg.norm(toward) < 0.02:
            toward = np.array([1.0, 0.0])
        toward = toward / np.linalg.norm(toward)
        for turn in np.radians([0.0, 45.0, -45.0, 90.0, -90.0]):
            c, s_ = np.cos(turn), np.sin(turn)
            u = np.array([c * toward[0] - s_ * toward[1], s_ * toward[0] + c * toward[1]])
            start = t[:2] - STIR_RUN_UP * u
            end = t[:2] + STIR_FOLLOW * u
            if np.any(np.abs(start) > [hx, hy]):
                continue
            # The stroke stops at the margin.
            for i in range(2):
                if abs(end[i]) > (hx, hy)[i]:
                    end = start + (end - start) * ((np.sign(end[i]) * (hx, hy)[i] - start[i])
                                                   / (end[i] - start[i]))
            if np.linalg.norm(end - t[:2]) < 0.03 or np.dot(end - t[:2], u) <= 0:
                continue
            # Nothing where the fingers (within 3 cm) or the body (146 x 50 mm, across the
            # stroke, a finger's length up) come down.
            d = p_S[:2] - start[:, None]
            along, across = u @ d, np.array([-u[1], u[0]]) @ d
            fingers = (np.hypot(along, across) < 0.03) & (p_W[2] > z_tip + 0.01)
            body = ((np.abs(along) < 0.035) & (np.abs(across) < 0.08)
                    & (p_W[2] > z_tip + GRIPPER.finger_length - 0.01))
            if np.any(fingers | body):
                continue
            ends = [source.X_WS.multiply(np.array([q[0], q[1], 0.0])) for q in (start, end)]
            for e in ends:
                e[2] = z_tip
            strokes.append(StirStroke(ends[0], ends[1], p_W[:, k].copy(), top))
    return strokes


def _top_of(p_W: np.ndarray, k: int) -> np.ndarray:
    """The mask of the points of the top whose highest point is p_W[:, k]: those less than
    STIR_TOP_HEIGHT below it, joined to it by steps of at most STIR_TOP_STEP across."""
    from scipy.spatial import cKDTree

    band = np.flatnonzero(p_W[2] > p_W[2, k] - STIR_TOP_HEIGHT)
    tree = cKDTree(p_W[:2, band].T)
    start = int(np.flatnonzero(band == k)[0])
    seen = np.zeros(band.size, dtype=bool)
    seen[start], frontier = True, [start]
    while frontier:
        nxt = []
        for near in tree.query_ball_point(p_W[:2, band[frontier]].T, STIR_TOP_STEP):
            fresh = [j for j in near if not seen[j]]
            seen[fresh] = True
            nxt.extend(fresh)
        frontier = nxt
    mask = np.zeros(p_W.shape[1], dtype=bool)
    mask[band[seen]] = True
    return mask


class StirBin1(_CloudAction):
    """Pushes the closed fingertips through the top of the pile (stir_strokes, the first that
    can be planned): stages approach (above the stroke's start), descend, push (at
    STIR_SPEED), rise. SUCCESS when the gripper is back up; FAILURE if no stroke can be
    planned or the arm is blocked."""

    def __init__(self, robot_model: RobotModel, ledger: CloudLedger, name: str = "StirBin1"):
        super().__init__(robot_model, name)
        self.ledger = ledger
        self.chosen = None
        self.blocked_at = None

    def _X_WG(self, stroke: StirStroke, p_tip, turn: float = 0.0,
              tilt: float = 0.0) -> RigidTransform:
        # Pointing down, the closing axis across the stroke (the fingers push side by side),
        # or turned by `turn` (rad) about the vertical (the closed fingers push as well any
        # way round; the arm reaches some turns and not others), the approach leaned by `tilt`
        # (rad) about the closing axis, away from the robot's base (grasp_rotation): the far
        # side of bin1 is out of reach straight down.
        u = stroke.direction
        R = grasp_rotation(np.arctan2(u[1], u[0]) + np.pi / 2 + turn, tilt, p_tip,
                           self.ledger.base_xy)
        return RigidTransform(R, np.asarray(p_tip, dtype=float) - R.col(1) * GRIPPER.fingertip_y)

    def start(self) -> Status:
        ledger = self.ledger
        self.chosen, self.blocked_at = None, None
        if ledger.bin1_points is None:
            return self.fail("no stir: bin1 has not been looked at")
        self.sync_world()
        strokes = stir_strokes(ledger.bin1_points, ledger.source)
        if not strokes:
            return self.fail("no stir stroke fits what the cloud shows in bin1")
        # A top stirred since the last cleared pick and stirred again mostly stays put (a
        # box too wide to grasp, a bottle the fingertips slide over): other tops first.
        again = [ledger.stirred_before(s.target) for s in strokes]
        strokes = ([s for s, a in zip(strokes, again) if not a]
                   + [s for s, a in zip(strokes, again) if a])
        found = self.plan_stroke(self.q(), strokes)
        if isinstance(found, str):
            return self.fail(found)
        self.chosen, self._plans = found
        ledger.stirred.append(self.chosen.top)
        self.feedback_message = (f"stir from {np.round(self.chosen.start, 3)} to "
                                 f"{np.round(self.chosen.end, 3)}")
        logger.info("%s: %s", self.name, self.feedback_message)
        return self.issue("approach", self._plans["approach"], WSG_CLOSED)

    def plan_stroke(self, q, strokes: list[StirStroke]):
        """The first of `strokes` (up to CLOUD_MAX_GRASPS) that can be planned from q, the
        gripper upright or leaned (STIR_TILTS_DEG) and turned any of four ways: (stroke, its
        plans by stage), or why none can (str).
        Uses the scratch world as it is set, the fingers closed."""
        # The fingers close on the way (the approach commands WSG_CLOSED) and push closed:
        # planned open, a stroke along a wall puts an open finger into it.
        self.robot.set_fingers(WSG_CLOSED)
        whys = []
        for stroke in strokes[:CLOUD_MAX_GRASPS]:
            for tilt in np.radians(STIR_TILTS_DEG):
                for turn in np.radians([0.0, 90.0, 180.0, 270.0]):
                    plans = self._plan(q, stroke, turn, tilt)
                    if not isinstance(plans, str):
                        return stroke, plans
            whys.append(plans)
        return (f"no stir stroke can be planned ({len(whys)} tried): "
                + " | ".join(whys[:3]))

    def _plan(self, q, stroke: StirStroke, turn: float, tilt: float = 0.0):
        robot = self.robot
        X_start = self._X_WG(stroke, stroke.start, turn, tilt)
        X_end = self._X_WG(stroke, stroke.end, turn, tilt)
        X_above = ik.lift_pose(X_start, PREGRASP_DISTANCE)
        pre = robot.solve_ik(X_above, q, min_distance=CLOUD_MIN_DISTANCE)
        if not pre.success:
            return f"above the start: {pre.message}"
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        plans, last = {"approach": approach}, pre.q
        slow = LINE_SPEED / STIR_SPEED
        for name, X_a, X_b, room, scale in (
                ("descend", X_above, X_start, CLOUD_MIN_DISTANCE, 1.0),
                ("push", X_start, X_end, CLOUD_MIN_DISTANCE, slow),
                ("rise", X_end, ik.lift_pose(X_end, PREGRASP_DISTANCE), None, 1.0)):
            line = self.line_knots(last, X_a, X_b, None, room)
            if isinstance(line, ik.IkResult):
                return f"{name}: {line.message}"
            knots, lengths = line
            plan = robot.joint_plan(knots, [scale * x for x in lengths])
            why = robot.check_plan(plan)
            if why:
                return f"{name}: {why}"
            plans[name], last = plan, knots[-1]
        return plans

    def during(self, stage) -> Status | None:
        if stage.name == "rise" or not _blocked(self, stage):
            return None
        if stage.name == "approach":
            return self.fail("stage 'approach' did not finish: the arm is blocked", FailureCause.STAGE_TIMEOUT)
        # Pushed as far as it goes: up from here.
        logger.info("%s: the %s is blocked; rising from here", self.name, stage.name)
        q = self.q()
        X = self.robot.X_WG(q)
        line = self.line_knots(q, X, ik.lift_pose(X, PREGRASP_DISTANCE), None, None)
        if isinstance(line, ik.IkResult):
            return self.fail(f"stage '{stage.name}' did not finish: the arm is blocked, and "
                             f"cannot rise: {line.message}", FailureCause.STAGE_TIMEOUT)
        self.blocked_at = stage.name
        return self.issue("rise", self.robot.joint_plan(*line))

    def next_stage(self, stage) -> Status:
        following = {"approach": "descend", "descend": "push", "push": "rise"}
        if stage.name in following:
            name = following[stage.name]
            return self.issue(name, self.from_here(self._plans[name]))
        self.stage = None
        self.feedback_message = ("stirred" if self.blocked_at is None else
                                 f"stirred (the {self.blocked_at} was blocked)")
        return Status.SUCCESS


class StirCalledFor(Condition):
    """SUCCESS when the pile should be stirred before the next pick: the last pick failed
    because no grasp fits (or none can be reached), or STIR_AFTER_FAILURES picks in a row
    failed; and there has been no stir since, and fewer than MAX_STIRS in the run."""

    def __init__(self, ledger: CloudLedger, name: str = "StirCalledFor?"):
        super().__init__(name)
        self.ledger = ledger

    def check(self):
        ledger = self.ledger
        if len(ledger.stirs()) >= MAX_STIRS:
            return False, f"{MAX_STIRS} stirs made"
        done = [a for a in ledger.attempts if a.outcome != "running"]
        if not done or _is_stir(done[-1]):
            return False, "no pick since the last stir"
        last = done[-1]
        if last.outcome in ("no_grasp", "ik_infeasible", "blocked"):
            return True, f"the last pick failed: {last.outcome}"
        if ledger.failures_in_a_row() >= STIR_AFTER_FAILURES:
            return True, f"{ledger.failures_in_a_row()} picks in a row failed"
        return False, "the last pick did not call for it"


class RecordCloudAttempt(py_trees.decorators.Decorator):
    """Runs one pick and drop (its child) and records it in the ledger: "cleared" on SUCCESS
    (the runner checks what really went into bin2), else the cause of the failing action's
    reason (clutter.failure_cause). SUCCESS either way; an attempt running longer than
    `timeout` s is stopped and recorded as "attempt_timeout"."""

    def __init__(self, child, ledger: CloudLedger, timeout: float | None = None,
                 name: str = "RecordCloudAttempt", kind: str = "pick"):
        from manipulation.tasks.clutter.clutter import ATTEMPT_TIMEOUT

        super().__init__(name, child)
        self.ledger = ledger
        self.kind = kind
        self.timeout = float(ATTEMPT_TIMEOUT if timeout is None else timeout)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        self.blackboard.register_key("time", access=Access.READ)
        self.blackboard.register_key("plan", access=Access.WRITE)

    def initialise(self):
        from manipulation.tasks.clutter.clutter import Attempt

        self.ledger.start(Attempt("", float(self.blackboard.time), kind=self.kind))

    def update(self) -> Status:
        t = float(self.blackboard.time)
        attempt = self.ledger.current
        pick = next((b for b in self.decorated.iterate() if isinstance(b, CloudPick)), None)
        if pick is not None and pick.chosen is not None:
            attempt.grasp = pick.chosen[0]
        stir = next((b for b in self.decorated.iterate() if isinstance(b, StirBin1)), None)
        if stir is not None and stir.chosen is not None:
            attempt.grasp = (f"stir from {np.round(stir.chosen.start, 3).tolist()} to "
                             f"{np.round(stir.chosen.end, 3).tolist()}")
        status = self.decorated.status
        if self.kind == "stir" and status != Status.RUNNING:
            reason = "" if status == Status.SUCCESS else failed_action(self.decorated)[0]
            self.ledger.finish("stirred" if status == Status.SUCCESS else "stir_failed",
                               reason, t)
            return Status.SUCCESS
        if status == Status.RUNNING:
            if t - attempt.t_start <= self.timeout:
                return Status.RUNNING
            self.blackboard.plan = None
            self.ledger.finish("attempt_timeout", f"not done after {self.timeout:.0f} s", t)
            return Status.SUCCESS
        if status == Status.SUCCESS:
            self.ledger.finish("cleared", "", t)
            self.ledger.cleared()
            return Status.SUCCESS
        reason, cause = failed_action(self.decorated)
        self.ledger.finish(cause, reason, t)
        return Status.SUCCESS


def MakeStirOrPick(robot_model: RobotModel, ledger: CloudLedger) -> py_trees.behaviour.Behaviour:
    """The tree's "Stir or pick" (module docstring) on `ledger`'s last look: a stir if one is
    called for, else a pick and drop, each recorded in the ledger."""
    attempt = py_trees.composites.Sequence("Pick and drop", memory=True, children=[
        CloudPick(robot_model, ledger), DropInBin2(robot_model, ledger)])
    stir = py_trees.composites.Sequence("Stir if called for", memory=True, children=[
        StirCalledFor(ledger), RecordCloudAttempt(StirBin1(robot_model, ledger), ledger,
                                                  name="RecordStir", kind="stir")])
    # memory: a running stir is not cut short when its condition no longer holds.
    return py_trees.composites.Selector("Stir or pick", memory=True, children=[
        stir, RecordCloudAttempt(attempt, ledger)])


def MakeCloudClearingTree(robot_model: RobotModel,
                          ledger: CloudLedger | None = None) -> py_trees.behaviour.Behaviour:
    """The cloud clearing tree (module docstring), run once (a OneShot root); its ledger is
    `root.ledger`."""
    from manipulation.tasks.clutter.clutter import LookAtBin1, Recover

    if ledger is None:
        ledger = CloudLedger(robot_model)
    move_one = py_trees.composites.Sequence("Move what is on top", memory=True, children=[
        Recover(robot_model, ledger), LookAtBin1(robot_model, ledger, CLOUD_LOOK_WAIT),
        ReadBin1Cloud(ledger), Bin1HasPoints(ledger), MakeStirOrPick(robot_model, ledger)])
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


def BuildCloudClearingDiagram(scenario, make_root, meshcat=None, tick_period: float = 0.1,
                              wsg_force_limit: float = CLOUD_FORCE_LIMIT):
    """The station (with its cameras), the point-cloud pipeline, a BehaviorTree of
    `make_root(robot_model)` reading the merged cloud (and an empty pose bundle: nothing is
    recognised), and the plan runner, the gripper squeezing with `wsg_force_limit` (N): a
    CloudClearingDiagram."""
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
        tick_period=tick_period, point_cloud=cloud, wsg_force_limit=wsg_force_limit,
        behavior_tree=lambda rm: BehaviorTree(root, [], tick_period, rm, point_cloud=True))
    diagram = builder.Build()
    diagram.set_name("cloud_clearing")

    return CloudClearingDiagram(diagram, station, robot_model, planning.behavior_tree, cloud)


__all__ = ["BuildCloudClearingDiagram", "Bin1LooksEmpty", "CloudClearingDiagram", "CloudLedger",
           "CloudPick", "DropInBin2", "MakeCloudClearingTree", "MakeStirOrPick", "ReadBin1Cloud",
           "RecordCloudAttempt", "StirBin1", "StirCalledFor", "StirStroke", "WaitUntil",
           "stir_strokes"]
