"""The behaviours that act on what the merged point cloud shows in bin1, without telling the
objects apart: ReadBin1Cloud keeps the look in the CloudLedger, Bin1HasPoints and
Bin1LooksEmpty judge it, CloudPick grasps what a grasp from above fits best on it
(perception.grasp_selection, the RELAXED rules only when nothing passes the STRICT ones), and
DropInBin2 carries what it holds over bin2 and lets go.

The planning world of these actions holds the bins and the robot, no objects: the cloud stood
for them when the grasp was chosen. CloudPick squeezes past closed (CLOUD_SQUEEZE), with the
whole force limit of the cloud run's gripper: a cloud grasp is often off an object's middle or
on a curved flank, and slips when squeezed less. A failed grasp's point is avoided by the next
choices until a pick succeeds, and where the arm was blocked or the fingers closed on nothing
no grasp is tried at all (CloudLedger.no_go): the planning world does not hold what the arm ran
into, and the next plan there meets it again. An action whose arm falls BLOCKED_ERROR behind its
plan stops there (arm_blocked)."""

from __future__ import annotations

import logging

import numpy as np
from py_trees.common import Access, Status
from pydrake.math import RigidTransform, RotationMatrix

from manipulation.perception.grasp_selection import (
    RELAXED,
    STRICT,
    CloudGrasp,
    bin_grasp_candidates,
)
from manipulation.planning import ik
from manipulation.planning.behavior_tree import CLOUD_KEY
from manipulation.planning.behaviors import MOTION, PICK, Action, Behavior, Condition, RobotModel
from manipulation.planning.failure_causes import FailureCause
from manipulation.planning.plan_data import PlanData
from manipulation.station import GRIPPER
from manipulation.tasks.clutter.bins import TARGET_BIN
from manipulation.tasks.clutter.ledger import CloudLedger

logger = logging.getLogger("manipulation.integration")

EMPTY_POINTS = 40  # fewer points than this in bin1: it is empty
MAX_CLOUD_ATTEMPTS = 40  # attempts in a run
MAX_FAILURES_IN_A_ROW = 16  # failed attempts in a row, and bin1 is given up on
CLOUD_MAX_GRASPS = 10  # grasps planned in full per attempt, of those the IK screen passes
CLOUD_MAX_SCREENED = 60  # grasps screened by IK per attempt, best first
CLOUD_MIN_DISTANCE = 0.004  # m, robot to the bins, at every IK knot
HELD_WIDTH = 0.004  # m: fingers closed further than this hold nothing
BLOCKED_ERROR = 0.06  # rad: the arm this far from its plan (allowing for lag) is blocked
# m: the finger separation CloudPick commands to close. The WSG controller's force is its
# proportional gain (Drake's SchunkWsgPositionController: 200 N/m) times the distance to the
# command, capped by the force limit: closing to 0 squeezes a 30 mm object with 6 N, and
# cloud grasps let it turn out. Closing to -0.45 m squeezes anything with the whole
# CLOUD_FORCE_LIMIT (integration.cloud_diagram; 200 N/m x 0.45 m = 90 N, over it).
CLOUD_SQUEEZE = -0.45
CARRY_SPEED = 0.2  # m/s: the gripper's average speed on the line over to bin2
CARRY_HEIGHT = 0.24  # m: the fingertips this far above the highest rim when carrying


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
            return self._fail(
                "no point cloud on the blackboard: build the BehaviorTree with "
                "point_cloud=True and connect its 'point_cloud' input"
            )
        self.ledger.look(
            read(),
            float(self.read("time")),
            q=self.read("q"),
            wsg_width=float(self.read("wsg_width")),
        )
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


def arm_blocked(action: Action, stage, error: float = BLOCKED_ERROR) -> bool:
    """Whether the arm is `error` (rad) from every point of `stage`'s plan of the last 0.3 s
    (the runner starts a plan a tick or so after it is issued). Caught early, the runner's
    command is still near the arm, so the next plan (which starts where the arm is) is taken:
    the runner refuses a plan that starts 0.1 rad from its command."""
    t = float(action.read("time")) - stage.t_issued
    q = action.q()
    behind = min(
        float(np.max(np.abs(q - stage.plan.q(min(max(t - lag, 0.0), stage.plan.duration())))))
        for lag in np.arange(0.0, 0.31, 0.05)
    )
    return behind > error


def _held(width: float) -> bool:
    return width > HELD_WIDTH


class CloudAction(Action):
    """An action on what the cloud shows: no object is in its planning world. On the full stack
    (trees.MakeClutterTree with a cloud ledger) the perceived objects would be, and the
    grasp or the push is on them."""

    def sync_world(self):
        super().sync_world()
        self.robot.park_objects()


class CloudPick(CloudAction):
    """Grasps what the cloud offers (module docstring): stages approach (fingers opening to
    the WSG's stroke), insert, close, lift (straight up until the fingertips are CARRY_HEIGHT
    above the highest rim, or as far as the arm reaches). SUCCESS when the fingers hold
    something at the end of the lift; FAILURE with the reason and its cause otherwise.

    `select`, if given, chooses the grasp instead of the course's selection:
    `select(p_W, normals_W, walls_W, floor_z, base_xy, avoid)` (bin1's cropped cloud and
    its normals, 3 x N, its walls' points, 3 x M, the floor's height, the robot base's xy,
    the points near which grasps failed since the last cleared pick) returns one X_WG or
    None; it is planned as the course's best grasp is."""

    def __init__(
        self,
        robot_model: RobotModel,
        ledger: CloudLedger,
        name: str = "CloudPick",
        select=None,
    ):
        super().__init__(robot_model, name)
        self.ledger = ledger
        self.chosen = None
        self.rim_z = max(v.rim_z for v in ledger.bins.values())
        # Another grasp selection in place of the course's (an exercise's):
        # select(p_W, normals_W, walls_W, floor_z, base_xy, avoid) -> X_WG or None.
        self.select = select

    def start(self) -> Status:
        ledger, robot = self.ledger, self.robot
        points = ledger.bin1_points
        self.chosen = None
        if points is None:
            return self.fail("no grasp fits: bin1 has not been looked at", FailureCause.NO_GRASP)
        # The objects stay parked (run_clutter_clearing): the cloud stands for them.
        self.sync_world()
        grasps = self._selected(points) if self.select is not None else self._candidates(points)
        if not grasps:
            return self.fail(
                f"no grasp fits what the cloud shows in bin1 ({points.shape[1]} points)",
                FailureCause.NO_GRASP,
            )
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
        return self.fail(
            f"no feasible grasp of the pile ({tried} planned, "
            f"{len(failures) - tried} screened out): "
            + " | ".join(failures[:3])
            + (" | ..." if len(failures) > 3 else ""),
            FailureCause.BLOCKED if tried == 0 else FailureCause.IK_INFEASIBLE,
        )

    def _candidates(self, points) -> list[CloudGrasp]:
        """The course's grasps of the pile, best first."""
        ledger = self.ledger
        grasps = []
        for rules in (STRICT, RELAXED):
            # The relaxed thresholds only when nothing passes the strict ones.
            grasps = bin_grasp_candidates(
                points,
                floor_z=ledger.source.floor_z,
                normals_W=ledger.bin1_normals,
                obstacles_W=ledger.bin1_walls,
                base_xy=ledger.base_xy,
                seed=len(ledger.attempts),
                avoid=ledger.avoid,
                rules=rules,
            )
            # Centring may bring a grasp back to an avoided point (which a slipped grasp's
            # neighbour may well hold), but not to a no-go place.
            grasps = [g for g in grasps if not ledger.near_no_go(g.center)]
            if grasps:
                if rules is RELAXED:
                    for g in grasps:
                        g.label = "relaxed " + g.label
                break
        return grasps

    def _selected(self, points) -> list[CloudGrasp]:
        """The one grasp of `select` (none if it returns None, or a no-go place), centred
        between the pads (the point a failed grasp leaves avoided)."""
        ledger = self.ledger
        X_WG = self.select(
            points,
            ledger.bin1_normals,
            ledger.bin1_walls,
            ledger.source.floor_z,
            np.array(ledger.base_xy),
            [np.array(a) for a in ledger.avoid],
        )
        if X_WG is None:
            return []
        if not isinstance(X_WG, RigidTransform):
            raise TypeError(
                f"the grasp selection must return a RigidTransform X_WG or None, not a "
                f"{type(X_WG).__name__}"
            )
        center = X_WG.multiply([0.0, (GRIPPER.palm_face_y + GRIPPER.fingertip_y) / 2, 0.0])
        if ledger.near_no_go(center):
            return []
        label = "selected grasp at ({:.3f}, {:.3f}, {:.3f})".format(*center)
        return [CloudGrasp(X_WG, 0.0, 0.0, 0.0, label, center=center)]

    @staticmethod
    def _tip(X_WG: RigidTransform) -> np.ndarray:
        return X_WG.translation() + X_WG.rotation().col(1) * GRIPPER.fingertip_y

    def _plan(self, q, X_WG: RigidTransform):
        robot = self.robot
        grasp = ik.SolveGraspIK(
            robot.plant, X_WG, q, plant_context=robot.context, min_distance=None
        )
        if not grasp.success:
            return f"screen: grasp: {grasp.message}"
        room = robot.clearance(grasp.q)
        if room.robot < CLOUD_MIN_DISTANCE:
            return (
                f"screen: grasp: the robot would be {1000 * room.robot:.1f} mm from a "
                f"collision ({room.robot_pair})"
            )
        X_pre = ik.lift_pose(X_WG, PICK.pregrasp_distance)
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
        if stage.name != "close" and arm_blocked(self, stage):
            self._rule_out_here()
            return self.fail(
                f"stage '{stage.name}' did not finish: the arm is blocked",
                FailureCause.STAGE_TIMEOUT,
            )
        return None

    def _rule_out_here(self):
        # Blocked on the way, or closed on nothing: no grasp here again (until one succeeds).
        self.ledger.avoid.append(self.chosen[2])
        self.ledger.no_go.append(np.asarray(self.chosen[2], dtype=float))

    def _slipped(self) -> Status:
        # Not the same grasp again: the next ones are centred elsewhere (until one succeeds).
        self.ledger.avoid.append(self.chosen[2])
        return self.fail(
            "what was grasped slipped out of the gripper during the lift", FailureCause.SLIPPED
        )

    def next_stage(self, stage) -> Status:
        if stage.name == "approach":
            return self.issue("insert", self.from_here(self._plans["insert"]))
        if stage.name == "insert":
            return self.hold("close", CLOUD_SQUEEZE)
        width = float(self.read("wsg_width"))
        if stage.name == "close":
            if not _held(width):
                self._rule_out_here()
                return self.fail(
                    f"nothing is held: not held after closing (the fingers are "
                    f"{1000 * width:.1f} mm apart)",
                    FailureCause.GRASP_MISSED,
                )
            return self.issue("lift", self.from_here(self._plans["lift"]))
        if _held(width):
            self.stage = None
            self.feedback_message = f"holding something {1000 * width:.0f} mm wide"
            return Status.SUCCESS
        return self._slipped()


class DropInBin2(CloudAction):
    """Carries what the gripper holds over bin2's middle, the fingertips CARRY_HEIGHT above the
    highest rim and pointing down, along a straight line (or any clear path there), and opens
    the fingers: SUCCESS. FAILURE if it leaves the gripper on the way."""

    def __init__(self, robot_model: RobotModel, ledger: CloudLedger, name: str = "DropInBin2"):
        super().__init__(robot_model, name)
        self.ledger = ledger
        self.target = ledger.bins[TARGET_BIN]
        self.rim_z = max(v.rim_z for v in ledger.bins.values())

    def start(self) -> Status:
        if not _held(float(self.read("wsg_width"))):
            return self.fail(
                "nothing is in the gripper: it left the gripper during the lift",
                FailureCause.DROPPED_IN_TRANSIT,
            )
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
            plan = self.robot.joint_plan(
                knots, [d * MOTION.line_speed / CARRY_SPEED for d in lengths]
            )
            if not self.robot.check_plan(plan):
                return plan, ""
        goal = self.robot.solve_ik(X_drop, q)
        if not goal.success:
            return None, goal.message
        return self.path_to(goal.q, q_start=q)

    def during(self, stage) -> Status | None:
        if stage.name == "carry" and not _held(float(self.read("wsg_width"))):
            return self.fail(
                "what was grasped left the gripper during the carry",
                FailureCause.DROPPED_IN_TRANSIT,
            )
        if stage.name == "carry" and arm_blocked(self, stage):
            return self.fail(
                "stage 'carry' did not finish: the arm is blocked", FailureCause.STAGE_TIMEOUT
            )
        return None

    def next_stage(self, stage) -> Status:
        if stage.name == "carry":
            return self.hold("release", MOTION.wsg_open)
        self.stage = None
        self.feedback_message = "let go of over bin2"
        return Status.SUCCESS


__all__ = [
    "BLOCKED_ERROR",
    "CARRY_HEIGHT",
    "CARRY_SPEED",
    "CLOUD_MAX_GRASPS",
    "CLOUD_MAX_SCREENED",
    "CLOUD_MIN_DISTANCE",
    "CLOUD_SQUEEZE",
    "EMPTY_POINTS",
    "HELD_WIDTH",
    "MAX_CLOUD_ATTEMPTS",
    "MAX_FAILURES_IN_A_ROW",
    "Bin1HasPoints",
    "Bin1LooksEmpty",
    "CloudAction",
    "CloudPick",
    "DropInBin2",
    "ReadBin1Cloud",
    "arm_blocked",
]
