"""Clutter clearing (thesis 6.2.1, fig. 3-4): the six YCB objects lie where they fell in bin1; the
robot moves them into bin2, one at a time, and the run says how many it cleared and why the
others were not.

    Sequence "Clear bin1"                             (memory=True)
    ├── WaitUntilSettled                              (the objects are dropped at t = 0)
    ├── Selector "Until bin1 is done"                 (memory=False: checked every tick)
    │   ├── Bin1Done?                                 (nothing left that is worth a try;
    │   │                                              with perception, after a fresh look)
    │   └── Keep going (FAILURE, SUCCESS -> RUNNING)
    │       └── Sequence "Move one object"            (memory=True)
    │           ├── Recover                           (gripper open, empty, clear above)
    │           ├── LookAtBin1                        (with perception: home, out of the
    │           │                                      cameras' way, and still)
    │           ├── ChooseNext                        (writes `clutter_target`)
    │           └── Selector "The chosen one"         (memory=True)
    │               ├── Sequence: IsTarget(o1)? -> RecordAttempt(o1):
    │               │       ClutterPick(o1) -> BinPlace(o1, bin2)
    │               └── ... one branch per object
    └── MoveHome

With full perception the tree also reads bin1's merged cloud at each look (ReadBin1Cloud), and
a Selector "The cloud, else a known object" comes in place of ChooseNext and the chosen one:
first the cloud clearing tree's "Stir or pick" (cloud_clearing.py) grasps what the cloud shows
in bin1 and lets go of it over bin2; only when the cloud shows too little there to grasp
(Bin1HasPoints? fails) does the tree choose an object by its estimated pose. Bin1 is done only
when, besides, the cloud looks empty (Bin1LooksEmpty?). Why the cloud first: grasps on poses
lose to grasps on the cloud even when the poses are exact (ground truth clears 77 of 120 over
20 seeds, the cloud alone 96), and the estimator's poses are not exact (about 50 mm and 28
degrees off, and 39 of the 120 objects never perceived in the pile): with poses first, 5 of the
83 objects cleared came from them, at the cost of 296 attempts; with the cloud first, 99 of 120
are cleared.

The order (ChooseNext): the objects that a grasp from above fits first (Pick's grasp="down":
down onto the object, across a side narrow enough for the WSG's 110 mm stroke), then the
topmost first (its top highest: nothing lies on it). ClutterPick is Pick for clutter (grasps
from above, screened for reach and for room around the fingers) and BinPlace is Place into a
bin (the gripper may turn about the vertical). An object whose attempt failed is not tried
again until something in the bin has moved (the same attempt would fail the same way), and
not after MAX_ATTEMPTS.

RecordAttempt records each attempt's outcome, a failure by its cause (FAILURE_CAUSES, from
the failing action's reason), and turns it into SUCCESS: the tree moves on to the next object
instead of stopping. An attempt that takes longer than ATTEMPT_TIMEOUT is cut off. Recover then
lifts the gripper out of the bin and opens it before the next choice.

`run_clutter_clearing` runs the task on ground-truth poses (thesis fig. 6-3), on the full
perception stack (fig. 6-1, with the cloud for what has no pose), or from the point cloud
alone (perception "cloud": the tree of cloud_clearing.py, which grasps what the cloud shows
without telling the objects apart) and returns a ClutterResult. Everything is seeded and the
tree runs on simulated time, so the same seed gives the same numbers.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from manipulation.planning import ik
from manipulation.planning.behavior_tree import FAILURE, SUCCESS
from manipulation.planning.behaviors import (
    LIFT_HEIGHT,
    PREGRASP_DISTANCE,
    WSG_OPEN,
    Z_W,
    Action,
    Behavior,
    Condition,
    MoveHome,
    Pick,
    Place,
    RobotModel,
    down_grasp_candidates,
    footprint_radius,
    object_extent,
)
from manipulation.planning.failure_causes import FailureCause, failed_action
from manipulation.station.gripper import GRIPPER

logger = logging.getLogger("manipulation.integration")

SOURCE_BIN, TARGET_BIN = "bin1", "bin2"
PERCEPTIONS = ("ground_truth", "full", "cloud")
MAX_ATTEMPTS = 3            # per object
# The fingers open up to the WSG's full stroke to grasp from above: the sugar box and the potted
# meat can lying flat are 89 and 82 mm wide, too wide for room either side of Pick's 100 mm.
OPENING_MARGIN = 0.008      # m between each open finger and the object, for a pick
PICK_SHIFTS = (0.0, 0.025, -0.025)   # m off the object's centre (down_grasp_candidates)
# The approach's lean (down_grasp_candidates; positive: the palm towards the robot). The steep
# leans reach the far side of bin1, beyond a vertical approach, and keep the palm off the wall
# that an object lies against: on settled seeds 0-4 they took the objects with a grasp that
# passes the IK screen from 20 to 26 of 30 (only the cracker box lying flat, too wide for the
# stroke every way, and one can in a corner had none).
PICK_TILTS_DEG = (0.0, 20.0, -20.0, 40.0, 55.0, 70.0)
PICK_MAX_GRASPS = 8         # grasps planned in full, of those that pass the IK screen
PICK_CLOSINGS = 8           # closing directions screened per tilt, the best first
CLUTTER_MIN_DISTANCE = 0.004   # m, robot to everything, at every IK knot of a pick in clutter
# m: a grasp whose fingers would overlap the target's neighbours (never the bins) by up to this
# is still tried, after every grasp that does not: going down, the fingers push them aside.
# In a pile two objects that lie against each other otherwise block each other for good.
NEIGHBOUR_OVERLAP = 0.012
LIFT_CLEARANCE = 0.05       # m: a picked object is lifted until it is this far above the rims
PLACE_TURNS_DEG = (0.0, 90.0, -90.0, 180.0)
PILE_STEP = 0.04            # m between the spots tried on the pile, once bin2's floor is full
PILE_CLEARANCE = 0.01       # m above the pile's top where the object is let go of
ATTEMPT_TIMEOUT = 90.0      # s of simulated time for one pick and place
MAX_TIME = 300.0            # s of simulated time for the whole task (six objects)
# s the arm stands still at home before each choice, with perception: the tracker samples once
# a period (PERCEPTION_PERIOD, 1 s) while the arm is still, and the tree reads it a tick later.
LOOK_TIME = 1.3
SETTLE_TIME = 1.0           # s simulated after the tree's SUCCESS, for the last object to rest
# The objects are at rest when none moved more than this between two ticks for SETTLE_WINDOW
# (or after SETTLE_LIMIT s, whatever they do).
SETTLE_MOTION = (0.001, np.radians(1.0))     # m, rad
SETTLE_WINDOW = 1.5         # s: longer than the full stack's perception period (1 s)
SETTLE_LIMIT = 8.0          # s
# Two poses of the bin's contents are the same world when no object moved more than this.
SAME_WORLD = (0.01, np.radians(5.0))         # m, rad
RECOVER_CLEARANCE = 0.01    # m: nearer than this to anything, Recover lifts the gripper first
RECOVER_HEIGHT = 0.25       # m: ... until G is this far above the highest bin rim
BIN_MARGIN = 0.05           # m: an object's centre up to this above the rim is still in the bin

# The causes a failed attempt is recorded under (planning.failure_causes.FailureCause, in its
# order); an attempt's outcome is one of them, or "cleared".
FAILURE_CAUSES = tuple(c.value for c in FailureCause)
TARGET_KEY = "clutter_target"


# --- The bins ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class BinVolume:
    """The inside of a bin: its floor (a Surface of the robot model) up to its rim."""

    name: str
    floor_z: float
    rim_z: float
    X_WS: RigidTransform
    half_x: float
    half_y: float

    def contains(self, p_W) -> bool:
        """Whether a point (an object's centre) is inside the bin, up to BIN_MARGIN above its
        rim (an object lying on others may stick out)."""
        p_S = self.X_WS.inverse() @ np.asarray(p_W, dtype=float)
        return bool(abs(p_S[0]) <= self.half_x and abs(p_S[1]) <= self.half_y
                    and self.floor_z - 0.02 < p_W[2] < self.rim_z + BIN_MARGIN)


def bin_volumes(robot_model: RobotModel) -> dict[str, BinVolume]:
    """The bins of the robot model's setup: their floors (`robot_model.surfaces`) and rims (the
    top of their collision geometry)."""
    out = {}
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    for name in (SOURCE_BIN, TARGET_BIN):
        if name not in robot_model.surfaces:
            continue
        rim = max(max((X_WB @ (c * half))[2] for c in corners)
                  for X_WB, half in bin_boxes(robot_model, name))
        s = robot_model.surfaces[name]
        out[name] = BinVolume(name, s.z, float(rim), s.X_WS, s.half_x, s.half_y)
    if set(out) != {SOURCE_BIN, TARGET_BIN}:
        raise ValueError(f"clutter clearing needs the clutter_bins setup (bins {SOURCE_BIN} and "
                         f"{TARGET_BIN}); this station's surfaces are "
                         f"{list(robot_model.surfaces)}")
    return out


def bin_boxes(robot_model: RobotModel, name: str) -> list:
    """The collision boxes of bin `name`'s walls and floor: [(X_WB, half sizes)]."""
    plant = robot_model.plant
    inspector = robot_model._query().inspector()
    body = plant.GetBodyByName("bin_base", plant.GetModelInstanceByName(name))
    X_WB = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), body)
    out = []
    for g in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(g)
        if hasattr(shape, "width"):
            out.append((X_WB @ inspector.GetPoseInFrame(g),
                        np.array([shape.width(), shape.depth(), shape.height()]) / 2))
    return out


def where(bins: dict[str, BinVolume], X_WO: RigidTransform | None) -> str:
    """"bin1", "bin2", or "elsewhere" (out of both, or not known)."""
    if X_WO is not None:
        for name, volume in bins.items():
            if volume.contains(X_WO.translation()):
                return name
    return "elsewhere"


def _same_world(a: dict, b: dict) -> bool:
    for name, X in a.items():
        Y = b.get(name)
        if Y is None:
            return False
        if (np.linalg.norm(X.translation() - Y.translation()) > SAME_WORLD[0] or
                (X.rotation().inverse() @ Y.rotation()).ToAngleAxis().angle() > SAME_WORLD[1]):
            return False
    return len(a) == len(b)


# --- The ledger: what was tried, and what came of it ----------------------------------------------


@dataclasses.dataclass
class Attempt:
    """One pick and place of `object`: simulated start and end times (s), `outcome` ("cleared",
    "running", or a failure cause), the failing action's `reason`, and the grasp Pick chose.
    `kind` "stir" is a push through the pile (cloud clearing), not a pick: its outcome is
    "stirred" or "stir_failed", and it is not counted among the failed attempts."""

    object: str
    t_start: float
    t_end: float | None = None
    outcome: str = "running"
    reason: str = ""
    grasp: str = ""
    kind: str = "pick"


class ClutterLedger:
    """The attempts of one run, shared by the tree's ChooseNext, Bin1Done and RecordAttempt
    (and read by the runner). `poses_after[i]` is the world (the pose bundle) when attempt i
    ended."""

    def __init__(self, robot_model: RobotModel, objects):
        self.robot = robot_model
        self.objects = tuple(objects)
        self.bins = bin_volumes(robot_model)
        self.attempts: list[Attempt] = []
        self.poses_after: list[dict] = []
        self.current: Attempt | None = None
        self.unseen: set[str] = set()    # objects the last `order` had no pose for
        # Objects that were ever seen in bin1 (a pose there): perception may place one
        # elsewhere, or not at all, for the whole run.
        self.seen_in_bin1: set[str] = set()
        # When LookAtBin1 last finished (s): the poses read after it are a fresh look.
        self.last_look: float | None = None
        # The cloud ledger of a tree that also grasps from the cloud (MakeClutterTree).
        self.cloud = None

    def looked_since_last_attempt(self) -> bool:
        """Whether the tree has looked at the bins (LookAtBin1) since the last attempt ended."""
        if self.last_look is None:
            return False
        ends = [a.t_end for a in self.attempts if a.t_end is not None]
        return not ends or self.last_look >= max(ends) - 1e-9

    def failures(self, name: str) -> int:
        return sum(a.object == name and a.outcome != "cleared" for a in self.attempts
                   if a.outcome != "running")

    def blocked(self, name: str, poses: dict) -> bool:
        """Whether the last attempt on `name` failed and nothing has moved since."""
        for a, after in zip(reversed(self.attempts), reversed(self.poses_after)):
            if a.object == name:
                return a.outcome != "cleared" and _same_world(after, poses)
        return False

    def order(self, poses: dict) -> list[str]:
        """The objects in bin1 still worth a try (module docstring), best first."""
        ranked = []
        self.unseen = {n for n in self.objects if n not in poses}
        for name in self.objects:
            X = poses.get(name)
            if X is None or where(self.bins, X) != SOURCE_BIN:
                continue
            self.seen_in_bin1.add(name)
            if self.failures(name) >= MAX_ATTEMPTS or self.blocked(name, poses):
                continue
            model = self.robot.objects[name]
            graspable = bool(down_grasp_candidates(model, X, opening=GRIPPER.max_opening))
            top = X.translation()[2] + object_extent(model, X.rotation(), Z_W) / 2
            ranked.append((not graspable, -round(float(top), 3), name))
        return [r[-1] for r in sorted(ranked)]

    def start(self, attempt: Attempt):
        self.current = attempt
        self.attempts.append(attempt)
        self.poses_after.append({})

    def finish(self, outcome: str, reason: str, t: float, poses: dict):
        a = self.current
        a.outcome, a.reason, a.t_end = str(outcome), reason, t
        self.poses_after[-1] = dict(poses)
        self.current = None
        if outcome == "cleared" and self.cloud is not None:
            self.cloud.cleared()   # the pile has changed: every place is worth a try again
        logger.info("attempt on %s at t = %.1f-%.1f s: %s%s", a.object, a.t_start, t, outcome,
                    f" ({reason})" if reason else "")


# --- Behaviours -----------------------------------------------------------------------------------


class WaitUntilSettled(Behavior):
    """RUNNING until the pose bundle has poses and none of them has moved more than SETTLE_MOTION
    from one tick to the next for SETTLE_WINDOW s (the objects were dropped into the bin; the
    window is longer than the full stack's perception period, between whose samples the poses
    do not change), then SUCCESS; SUCCESS anyway after SETTLE_LIMIT s."""

    def __init__(self, name: str = "WaitUntilSettled"):
        super().__init__(name)
        self._last, self._moved_at = None, 0.0

    def initialise(self):
        self._last, self._moved_at = None, float(self.read("time"))

    def _update(self) -> Status:
        poses, t = self.read("poses"), float(self.read("time"))
        last = self._last
        if last is None or set(last) != set(poses) or any(
                np.linalg.norm(X.translation() - last[n].translation()) > SETTLE_MOTION[0]
                or (X.rotation().inverse() @ last[n].rotation()).ToAngleAxis().angle()
                > SETTLE_MOTION[1] for n, X in poses.items()):
            self._moved_at = t
        self._last = dict(poses)
        if (poses and t - self._moved_at >= SETTLE_WINDOW - 1e-9) or t >= SETTLE_LIMIT:
            self.feedback_message = f"settled at t = {t:.1f} s"
            return Status.SUCCESS
        self.feedback_message = ("the objects are still moving" if poses else
                                 "no poses yet")
        return Status.RUNNING


class Bin1Done(Condition):
    """SUCCESS when no attempt runs, the gripper is empty, the tree has looked at the bins since
    the last attempt (with `need_look`: what perception sees after a pick may be new) and no
    object in bin1 is worth a try."""

    def __init__(self, ledger: ClutterLedger, name: str = "Bin1Done?", need_look: bool = True):
        super().__init__(name)
        self.ledger = ledger
        self.need_look = need_look

    def check(self):
        if self.ledger.current is not None:
            return False, f"moving {self.ledger.current.object}"
        if self.read("holding") is not None:
            return False, f"holding {self.read('holding')}"
        if self.need_look and not self.ledger.looked_since_last_attempt():
            return False, "not looked at the bins since the last attempt"
        left = self.ledger.order(self.read("poses"))
        return not left, f"left to try: {left}" if left else "nothing left to try"


class ChooseNext(Behavior):
    """Writes the next object to move (ClutterLedger.order; an object still held, first) to the
    blackboard's `clutter_target`: SUCCESS; FAILURE (and None) when nothing is left."""

    def __init__(self, ledger: ClutterLedger, name: str = "ChooseNext"):
        super().__init__(name)
        self.ledger = ledger
        self.blackboard.register_key(TARGET_KEY, access=Access.WRITE)

    def _update(self) -> Status:
        order = self.ledger.order(self.read("poses"))
        held = self.read("holding")
        if held in self.ledger.objects and self.ledger.failures(held) < MAX_ATTEMPTS:
            # Still in the hand (Recover could not shake it off): it goes first, straight to
            # its Place (Pick succeeds at once on a held object).
            order = [held] + [o for o in order if o != held]
        target = order[0] if order else None
        setattr(self.blackboard, TARGET_KEY, target)
        if target is None:
            self.feedback_message = "nothing left to try"
            return Status.FAILURE
        self.feedback_message = f"next: {target} (then {order[1:]})"
        return Status.SUCCESS


class IsTarget(Condition):
    """SUCCESS while `object` is the blackboard's `clutter_target`."""

    def __init__(self, object: str, name: str | None = None):
        super().__init__(name or f"IsTarget({object})?")
        self.object = object
        self.blackboard.register_key(TARGET_KEY, access=Access.READ)

    def check(self):
        target = self.blackboard.get(TARGET_KEY) if self.blackboard.exists(TARGET_KEY) else None
        return target == self.object, f"the target is {target}"


class Recover(Action):
    """Leaves the gripper open, empty and clear for the next pick: if it is nearer than
    RECOVER_CLEARANCE to anything or holds something, straight up until G is RECOVER_HEIGHT
    above the highest bin rim (IK without clearance: it starts in contact); then, if the
    fingers are not open, opens them (a held object drops), and to the full stroke if what they
    hold is still between them. SUCCESS at once when all is well;
    a lift that IK cannot do is skipped (logged), so that the task goes on."""

    def __init__(self, robot_model: RobotModel, ledger: ClutterLedger, name: str = "Recover"):
        super().__init__(robot_model, name)
        self.rim_z = max(v.rim_z for v in ledger.bins.values())

    def start(self) -> Status:
        q = self.q()
        self.sync_world()
        X_WG = self.robot.X_WG(q)
        z_goal = self.rim_z + RECOVER_HEIGHT
        near = self.robot.clearance(q).robot < RECOVER_CLEARANCE
        if (near or self.read("holding") is not None) and X_WG.translation()[2] < z_goal:
            X_up = RigidTransform(X_WG.rotation(), X_WG.translation() + [
                0.0, 0.0, z_goal - X_WG.translation()[2]])
            line = self.line_knots(q, X_WG, X_up, None, None)
            if isinstance(line, tuple):
                return self.issue("lift", self.robot.joint_plan(*line))
            logger.warning("%s: cannot lift the gripper out: %s", self.name, line.message)
        return self._open_or_done()

    def _open_or_done(self) -> Status:
        width, held = float(self.read("wsg_width")), self.read("holding")
        if width < WSG_OPEN - 0.01:
            return self.hold("open", WSG_OPEN)
        if held is not None and width < GRIPPER.max_opening - 0.005:
            # Open and still holding: a box gripped skew, across its corners, spans more than
            # WSG_OPEN. The full stroke lets it go.
            return self.hold("open", GRIPPER.max_opening)
        self.feedback_message = "clear"
        return Status.SUCCESS

    def next_stage(self, stage) -> Status:
        if stage.name == "lift":
            return self._open_or_done()
        self.stage = None
        self.feedback_message = "clear"
        return Status.SUCCESS


class Look(Behavior):
    """Stands still for `wait` s (at least a perception period: the full stack's tracker samples
    only while the arm is still), then notes the look in the ledger: SUCCESS."""

    def __init__(self, ledger: ClutterLedger, wait: float, name: str = "Look"):
        super().__init__(name)
        self.ledger, self.wait = ledger, float(wait)
        self._since = None

    def initialise(self):
        self._since = None

    def _update(self) -> Status:
        t = float(self.read("time"))
        if self._since is None:
            self._since = t
        if t - self._since < self.wait - 1e-9:
            self.feedback_message = f"looking ({t - self._since:.1f} of {self.wait:.1f} s)"
            return Status.RUNNING
        self.ledger.last_look = t
        self.feedback_message = f"looked at t = {t:.1f} s"
        return Status.SUCCESS


def LookAtBin1(robot_model: RobotModel, ledger: ClutterLedger,
               wait: float) -> py_trees.behaviour.Behaviour:
    """A fresh look at the pile before the next choice: the arm goes home (its home pose is clear
    of the cameras' view of bin1), then Look. A home that cannot be reached (no clear path) is
    skipped, and the look taken from where the arm is, so that the task goes on."""
    home = py_trees.decorators.FailureIsSuccess(name="Home, if it can",
                                                child=MoveHome(robot_model))
    return py_trees.composites.Sequence("LookAtBin1", memory=True,
                                        children=[home, Look(ledger, wait)])


class ClutterPick(Pick):
    """Pick (grasp="down") for an object in clutter, where the objects lie close to each other
    and to the bin's walls:

    - grasps from above (down_grasp_candidates, leaning by PICK_TILTS_DEG), the fingers opened
      only OPENING_MARGIN wider than the object each side;
    - each grasp screened by IK without clearance at the grasp, at the pre-grasp above it and
      at the lift's end (the far side of a bin is at the edge of the arm's reach, and the
      pre-grasp and the lift are higher still), then tried in order, those with
      CLUTTER_MIN_DISTANCE of room first, then those that lift the object clear of the rims,
      and last those whose fingers push a neighbour aside (they overlap other objects, by
      NEIGHBOUR_OVERLAP at most, and nothing else);
    - planned as Pick plans (approach, insert, close, lift) but from the screened
      configurations, with CLUTTER_MIN_DISTANCE instead of Pick's 1 cm at every IK knot (the
      paths are still checked for PATH_CLEARANCE), and lifted until the object's lowest point
      is at `lift_to` (m, in W: clear above the bins' rims), or where that is out of reach by
      LIFT_HEIGHT."""

    def __init__(self, robot_model: RobotModel, object: str, *, lift_to: float | None = None,
                 **options):
        options.setdefault("opening", GRIPPER.max_opening)
        options.setdefault("max_grasps", PICK_MAX_GRASPS)
        super().__init__(robot_model, object, grasp="down", **options)
        self.max_opening = self.opening
        self.lift_to = lift_to
        self._seeds, self._pushing = {}, {}

    def opening_for(self, X_WG: RigidTransform, X_WO: RigidTransform) -> float:
        """How far to open the fingers for grasp X_WG of the object at X_WO."""
        width = object_extent(self.model, X_WO.rotation(), X_WG.rotation().col(0))
        return float(min(self.max_opening, width + 2 * OPENING_MARGIN))

    def candidates(self, X_WO: RigidTransform, q):
        robot = self.robot
        scored, self._seeds, closings = [], {}, {}
        self._pushing = {}
        for i, (X, label) in enumerate(down_grasp_candidates(
                self.model, X_WO, opening=self.max_opening, tilts_deg=PICK_TILTS_DEG,
                shifts=PICK_SHIFTS)):
            # The first few closings of each tilt (a closing, its shifts and turns count as
            # one).
            tilt = label.split(",")[1]
            key = (tilt, label.split(" closing at ")[1].split(" deg")[0])
            closings.setdefault(tilt, set()).add(key)
            if len(closings[tilt]) > PICK_CLOSINGS:
                continue
            robot.set_fingers(self.opening_for(X, X_WO))
            grasp = ik.SolveGraspIK(robot.plant, X, q, plant_context=robot.context,
                                    ignore_object=self.object, min_distance=None)
            if not grasp.success:
                yield None, label, f"grasp: {grasp.message}"
                continue
            # The gripper's pose is the grasp's: if the gripper itself is in something there,
            # no arm configuration can help (but a neighbour can be pushed aside a little).
            room = robot.clearance(grasp.q, ignore=(self.object,))
            push = room.gripper < CLUTTER_MIN_DISTANCE
            if push and not self._pushes_only_neighbours(grasp.q, room):
                yield None, label, (f"grasp: the gripper would be {1000 * room.gripper:.1f} mm "
                                    f"from a collision ({room.gripper_pair})")
                continue
            pre = ik.SolveGraspIK(robot.plant, ik.lift_pose(X, PREGRASP_DISTANCE), grasp.q,
                                  plant_context=robot.context, min_distance=None)
            if not pre.success:
                yield None, label, f"pre-grasp: {pre.message}"
                continue
            above = robot.clearance(pre.q)
            if above.gripper < CLUTTER_MIN_DISTANCE:
                yield None, label, (f"pre-grasp: the gripper would be {1000 * above.gripper:.1f} "
                                    f"mm from a collision ({above.gripper_pair})")
                continue
            # And the lift's end: far out in bin1, a vertical gripper cannot reach far above
            # the grasp, and a grasp whose object cannot be lifted out is no use.
            lifted = None
            for height in self._lift_heights(X_WO):
                lift = ik.SolveGraspIK(robot.plant, ik.lift_pose(X, height), pre.q,
                                       plant_context=robot.context, min_distance=None)
                if lift.success:
                    lifted = height
                    break
            if lifted is None:
                yield None, label, f"lift: {lift.message}"
                continue
            self._seeds[_key(X)] = (grasp.q, pre.q)
            self._pushing[_key(X)] = push
            scored.append((push, min(room.robot, above.robot) < CLUTTER_MIN_DISTANCE,
                           lifted < self._lift_heights(X_WO)[0], i, X,
                           label + (", pushing a neighbour" if push else "")))
        for *_, X, label in sorted(scored, key=lambda s: s[:4]):
            yield X, label, ""

    def _others(self) -> tuple:
        return tuple(o for o in self.robot.objects if o != self.object)

    def _pushes_only_neighbours(self, q, room) -> bool:
        """Whether the gripper at q overlaps only other objects (never the bins or the robot's
        surroundings), by NEIGHBOUR_OVERLAP at most."""
        if room.gripper < -NEIGHBOUR_OVERLAP:
            return False
        fixed = self.robot.clearance(q, ignore=self._others() + (self.object,))
        return fixed.gripper >= CLUTTER_MIN_DISTANCE

    def _lift_heights(self, X_WO: RigidTransform) -> list[float]:
        """How far up from the grasp a lift goes (m), in order: until the object clears the
        rims (`lift_to`), or else by LIFT_HEIGHT."""
        heights = [LIFT_HEIGHT]
        if self.lift_to is not None:
            bottom = X_WO.translation()[2] - object_extent(self.model, X_WO.rotation(), Z_W) / 2
            if self.lift_to - bottom > LIFT_HEIGHT:
                heights.insert(0, self.lift_to - bottom)
        return heights

    def _plan_grasp(self, q, X_WG: RigidTransform, X_WO: RigidTransform):
        robot, name = self.robot, self.object
        # Pick opens the fingers to `self.opening` on the approach: this grasp's.
        self.opening = self.opening_for(X_WG, X_WO)
        robot.set_fingers(self.opening)
        q_grasp, q_pre = self._seeds.get(_key(X_WG), (q, q))
        X_pre = ik.lift_pose(X_WG, PREGRASP_DISTANCE)
        pre = robot.solve_ik(X_pre, q_pre, min_distance=CLUTTER_MIN_DISTANCE)
        if not pre.success:
            return f"pre-grasp: {pre.message}"
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        push = self._pushing.get(_key(X_WG), False)
        # A grasp that pushes a neighbour aside goes down through it: no clearance from the
        # neighbours at the knots, but the path is checked twice, clear of everything else and
        # into the neighbours by NEIGHBOUR_OVERLAP at most.
        line = self.line_knots(pre.q, X_pre, X_WG, name, None if push else CLUTTER_MIN_DISTANCE)
        if isinstance(line, ik.IkResult):
            return f"grasp: {line.message}"
        knots, lengths = line
        insert = robot.joint_plan(knots, lengths)
        why = robot.check_plan(insert, ignore=(name,) + (self._others() if push else ()))
        if not why and push:
            why = robot.check_plan(insert, ignore=(name,), robot_clearance=-NEIGHBOUR_OVERLAP)
        if why:
            return f"insert: {why}"
        # Up until the object clears the rims, or (a tall object, out of reach up there) by
        # LIFT_HEIGHT, and the transit takes it over the rim.
        heights = self._lift_heights(X_WO)
        X_GO = X_WG.inverse() @ X_WO
        robot.set_fingers(object_extent(self.model, X_WO.rotation(), X_WG.rotation().col(0)))
        why = ""
        try:
            for height in heights:
                line = self.line_knots(knots[-1], X_WG, ik.lift_pose(X_WG, height), name,
                                       None if push else CLUTTER_MIN_DISTANCE)
                if isinstance(line, ik.IkResult):
                    why = why or line.message
                    continue
                lift = robot.joint_plan(*line)
                if push:   # it starts among the neighbours it pushed
                    problem = robot.check_plan(lift, ignore=self._others(), held=(name, X_GO)) \
                        or robot.check_plan(lift, held=(name, X_GO),
                                            robot_clearance=-NEIGHBOUR_OVERLAP,
                                            held_clearance=-NEIGHBOUR_OVERLAP)
                else:
                    problem = robot.check_plan(lift, held=(name, X_GO))
                if not problem:
                    return {"approach": approach, "insert": insert, "lift": lift}
                why = why or problem
        finally:
            robot.set_object_pose(name, X_WO)
            robot.set_fingers(self.opening)
        return f"lift: {why}"


def _key(X: RigidTransform) -> tuple:
    return tuple(np.round(X.GetAsMatrix34().reshape(-1), 9))


class BinPlace(Place):
    """Place into a bin: as Place, but at each spot the gripper may also turn about the
    vertical (PLACE_TURNS_DEG, in order) with the object in it (a grasp from above leans away
    from the robot at bin1, which is the wrong way at bin2; in a bin the object's yaw does not
    matter); and when the bin's floor has no free spot left, onto the pile, where it is lowest
    (its top under the object's footprint, PILE_CLEARANCE above it). If the object still reads
    as held once the fingers have opened, they open to the full stroke before the retreat."""

    def spots(self, X_WO: RigidTransform) -> list[np.ndarray]:
        spots = super().spots(X_WO)
        if spots:
            return spots
        s = self.surface
        radius = footprint_radius(self.model, X_WO)
        margin = radius + 0.01    # inside the walls
        out = []
        for x in np.arange(-s.half_x + margin, s.half_x - margin + 1e-9, PILE_STEP):
            for y in np.arange(-s.half_y + margin, s.half_y - margin + 1e-9, PILE_STEP):
                p_W = s.X_WS @ np.array([x, y, 0.0])
                height = self._pile_top(p_W[:2], radius) - s.z
                out.append((round(height, 2), round(abs(np.linalg.norm(p_W[:2]) - 0.5), 2),
                            p_W[:2]))
        out.sort(key=lambda o: o[:2])
        return [o[2] for o in out]

    def _pile_top(self, p_xy, radius: float) -> float:
        """The highest top (z in W) of the other objects in the bin that a circle of `radius`
        at p_xy overlaps; the floor's if none."""
        s, top = self.surface, self.surface.z
        for name, X in self.read("poses").items():
            if name == self.object or name not in self.robot.objects:
                continue
            model = self.robot.objects[name]
            p = X.translation()
            if s.contains_xy(p, margin=-0.1) and np.linalg.norm(p[:2] - p_xy) < (
                    radius + footprint_radius(model, X)):
                top = max(top, p[2] + object_extent(model, X.rotation(), Z_W) / 2)
        return float(top)

    def _plan_spot(self, q, X_WG, X_GO, X_WO, p_xy):
        surface = self.surface
        top = self._pile_top(p_xy, footprint_radius(self.model, X_WO))
        if top > surface.z + 1e-6:
            # Place puts the object down on its surface: here, the pile's top.
            raised = surface.X_WS.translation() + [0.0, 0.0, top + PILE_CLEARANCE - surface.z]
            self.surface = dataclasses.replace(
                surface, X_WS=RigidTransform(surface.X_WS.rotation(), raised))
        first = None
        try:
            for turn in PLACE_TURNS_DEG:
                R_WG = RotationMatrix.MakeZRotation(np.radians(turn)) @ X_WG.rotation()
                plans = super()._plan_spot(q, RigidTransform(R_WG, X_WG.translation()), X_GO,
                                           X_WO, p_xy)
                if not isinstance(plans, str):
                    return plans
                first = first or plans
        finally:
            self.surface = surface
        return f"{first} (and {len(PLACE_TURNS_DEG) - 1} turns of the gripper)"

    def next_stage(self, stage) -> Status:
        # A box gripped skew, across its corners, can span more than the fingers open to let
        # go (WSG_OPEN) and still read as held after the release; the full stack's tracker
        # would then carry it away with the hand. The fingers open to the full stroke first.
        if stage.name == "release" and self.read("holding") == self.object:
            return self.hold("release wide", GRIPPER.max_opening)
        if stage.name == "release wide":
            return self.issue("retreat", self.from_here(self._plans["retreat"]))
        return super().next_stage(stage)


class RecordAttempt(py_trees.decorators.Decorator):
    """Runs one attempt on `object` (its child: Pick, then Place) and records it in the ledger:
    "cleared" on SUCCESS, and on FAILURE its cause (failure_cause of the failing action's
    reason; a Place that ends with the object in bin2, on top of another, is "cleared"). It
    returns SUCCESS either way, so that the tree goes on to the next object; an attempt still
    running after `timeout` s is stopped (the arm holds still) and recorded as
    "attempt_timeout"."""

    def __init__(self, child, object: str, ledger: ClutterLedger, timeout: float = ATTEMPT_TIMEOUT,
                 name: str | None = None):
        super().__init__(name or f"RecordAttempt({object})", child)
        self.object, self.ledger, self.timeout = object, ledger, float(timeout)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        for key in ("poses", "time", "holding"):
            self.blackboard.register_key(key, access=Access.READ)
        self.blackboard.register_key("plan", access=Access.WRITE)

    def initialise(self):
        self.ledger.start(Attempt(self.object, float(self.blackboard.time)))

    def update(self) -> Status:
        t, poses = float(self.blackboard.time), self.blackboard.poses
        attempt = self.ledger.current
        status = self.decorated.status
        pick = next((b for b in self.decorated.iterate() if isinstance(b, Pick)), None)
        if pick is not None and pick.chosen is not None:
            attempt.grasp = pick.chosen[0]
        if status == Status.RUNNING:
            if t - attempt.t_start <= self.timeout:
                return Status.RUNNING
            self.blackboard.plan = None   # stop where it is; the child is stopped on return
            self.ledger.finish("attempt_timeout", f"not done after {self.timeout:.0f} s", t,
                               poses)
            return Status.SUCCESS
        if status == Status.SUCCESS:
            self.ledger.finish("cleared", "", t, poses)
            return Status.SUCCESS
        reason, cause = failed_action(self.decorated)
        if where(self.ledger.bins, poses.get(self.object)) == TARGET_BIN and (
                self.blackboard.holding != self.object):
            # Let go of in bin2 all the same (it slipped on the way down, or it lies on
            # another object and not on the floor, as Place wants).
            cause, reason = "cleared", f"in {TARGET_BIN}, though: {reason}"
        self.ledger.finish(cause, reason, t, poses)
        return Status.SUCCESS


def MakeClutterTree(robot_model: RobotModel, ledger: ClutterLedger | None = None,
                    objects=None, look_time: float | None = None,
                    cloud=None) -> py_trees.behaviour.Behaviour:
    """The clutter-clearing tree (module docstring; run once: a OneShot decorator at the root)
    for `objects` (default: every manipuland), sharing `ledger` (default: a new one, reachable
    as `root.ledger`). With `look_time` (s; with perception, longer than its period), before
    each choice the arm goes home and stands still that long (LookAtBin1), and bin1 is done
    only after such a look; without, the tree chooses from where the arm is (ground truth needs
    no look).

    With `cloud` (a cloud_clearing.CloudLedger; the tree's BehaviorTree then reads the merged
    cloud) each look also reads bin1's cloud, and the tree grasps first what the cloud shows
    there (cloud_clearing.MakeStirOrPick), turning to the objects' poses only when the cloud
    shows too little to grasp (cloud_clearing.Bin1HasPoints); bin1 is done only when the cloud
    also looks empty there (cloud_clearing.Bin1LooksEmpty)."""
    objects = [robot_model.resolve_object(o) for o in (
        robot_model.objects if objects is None else objects)]
    if ledger is None:
        ledger = ClutterLedger(robot_model, objects)
    if cloud is not None and look_time is None:
        raise ValueError("a clutter tree with a cloud ledger looks before each choice: give "
                         "look_time (s, longer than the perception period)")
    ledger.cloud = cloud
    rim_z = max(v.rim_z for v in ledger.bins.values())
    branches = []
    for o in objects:
        attempt = py_trees.composites.Sequence(f"Move {o}", memory=True, children=[
            ClutterPick(robot_model, o, lift_to=rim_z + LIFT_CLEARANCE),
            BinPlace(robot_model, o, TARGET_BIN)])
        branches.append(py_trees.composites.Sequence(f"If {o}", memory=True, children=[
            IsTarget(o), RecordAttempt(attempt, o, ledger)]))
    look = [] if look_time is None else [LookAtBin1(robot_model, ledger, look_time)]
    choose = [ChooseNext(ledger),
              py_trees.composites.Selector("The chosen one", memory=True, children=branches)]
    done = Bin1Done(ledger, need_look=look_time is not None)
    if cloud is not None:
        from manipulation.tasks.clutter.cloud_clearing import (
            Bin1HasPoints,
            Bin1LooksEmpty,
            MakeStirOrPick,
            ReadBin1Cloud,
        )

        look.append(ReadBin1Cloud(cloud))
        choose = [py_trees.composites.Selector("The cloud, else a known object", memory=True,
                                               children=[
            py_trees.composites.Sequence("What the cloud shows", memory=True, children=[
                Bin1HasPoints(cloud), MakeStirOrPick(robot_model, cloud)]),
            py_trees.composites.Sequence("A known object", memory=True, children=choose)])]
        done = py_trees.composites.Sequence("Bin1 done, and empty?", memory=False, children=[
            done, Bin1LooksEmpty(cloud)])
    move_one = py_trees.composites.Sequence("Move one object", memory=True, children=[
        Recover(robot_model, ledger), *look, *choose])
    keep_going = py_trees.decorators.FailureIsRunning(
        name="Keep going", child=py_trees.decorators.SuccessIsRunning(
            name="Next", child=move_one))
    task = py_trees.composites.Sequence("Clear bin1", memory=True, children=[
        WaitUntilSettled(),
        py_trees.composites.Selector("Until bin1 is done", memory=False, children=[
            done, keep_going]),
        MoveHome(robot_model),
    ])
    # Once: when it is over it stays over (ticked again, the task would start afresh).
    root = py_trees.decorators.OneShot(
        name="Once", child=task, policy=py_trees.common.OneShotPolicy.ON_COMPLETION)
    root.ledger = ledger
    return root


# --- The task run ---------------------------------------------------------------------------------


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
            "seed": self.seed, "perception": self.perception, "objects": list(self.objects),
            "cleared": self.cleared, "cleared_objects": list(self.cleared_objects),
            "locations": dict(self.locations), "finished": self.finished,
            "task_time": round(self.task_time, 6), "failures": dict(self.failures),
            "uncleared": dict(self.uncleared),
            "attempts": [dataclasses.asdict(a) for a in self.attempts],
            "pose_errors": self.pose_errors, "seen_in_bin1": list(self.seen_in_bin1),
        }


def clutter_scenario(seed: int = 0, *, cameras=()):
    """The shipped clutter_bins scenario (thesis fig. 3-4) with `seed` (the objects' drop
    poses), without cameras by default (`cameras=None` keeps the setup's three)."""
    from manipulation.station import LoadScenario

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


def _build(scenario, perception, make_root, meshcat, tick_period):
    """(diagram, station, behavior tree System) of the task's diagram for `perception`."""
    if perception == "ground_truth":
        from manipulation.integration.ground_truth import BuildGroundTruthPlanningDiagram

        built = BuildGroundTruthPlanningDiagram(scenario, make_root, meshcat, tick_period)
    elif perception == "cloud":
        from manipulation.tasks.clutter.cloud_clearing import BuildCloudClearingDiagram

        built = BuildCloudClearingDiagram(scenario, make_root, meshcat, tick_period)
    else:
        try:
            from manipulation.integration.full_stack import BuildFullStackDiagram
        except ImportError as error:
            raise NotImplementedError(
                "perception='full' needs manipulation.integration.full_stack."
                f"BuildFullStackDiagram (the full stack of thesis fig. 6-1): {error}") from None
        from manipulation.tasks.clutter.cloud_clearing import CLOUD_FORCE_LIMIT

        # The tracker looks only while the arm stands still (LookAtBin1 makes it stand still
        # at home before each choice): the pick's views of the pile are mostly the arm's.
        # The tree reads the merged cloud too, and grasps first from it (then on the poses),
        # squeezing as cloud clearing does (a pick on a pose closes with less than 40 N).
        built = BuildFullStackDiagram(scenario, make_root, meshcat, tick_period=tick_period,
                                      perceive_only_when_still=True, tree_point_cloud=True,
                                      wsg_force_limit=CLOUD_FORCE_LIMIT)
    return built.diagram, built.station, built.behavior_tree


def run_clutter_clearing(seed: int = 0, *, perception: str = "ground_truth",
                         max_time: float = MAX_TIME, meshcat=None, tick_period: float = 0.1,
                         check_period: float = 0.1) -> ClutterResult:
    """Runs the clutter-clearing tree (MakeClutterTree) on the clutter_bins scenario dropped
    with `seed`, until the tree ends (then SETTLE_TIME more) or `max_time` s of simulated time.

    `perception`: "ground_truth" (the simulator's poses, thesis fig. 6-3,
    BuildGroundTruthPlanningDiagram), "full" (cameras, pose estimator, refinement and tracker,
    fig. 6-1, BuildFullStackDiagram; the tree also grasps from the merged cloud what it has no
    pose worth a try for, module docstring) or "cloud" (cameras and the merged cloud only,
    cloud_clearing.BuildCloudClearingDiagram; the runner names the objects each attempt moved
    into bin2, from the simulator). With `meshcat`, the run is drawn and recorded there (in
    real time). Every `check_period` the runner looks at the tree's status and, with
    perception, at the pose errors of a newly started attempt."""
    _check_arguments(seed, perception, max_time)
    ground_truth, cloud = perception == "ground_truth", perception == "cloud"
    scenario = clutter_scenario(seed, cameras=() if ground_truth else None)
    made = {}

    def make_root(robot_model):
        if cloud:
            from manipulation.tasks.clutter.cloud_clearing import MakeCloudClearingTree

            robot_model.park_objects()   # nothing is recognised: the cloud stands for them
            made["root"] = MakeCloudClearingTree(robot_model)
            return made["root"]
        if not ground_truth:
            # The scenario's poses are where the objects were dropped from: until perception
            # finds one, it is nowhere in the planning world (not a phantom above the pile).
            robot_model.park_objects()
        if ground_truth:
            made["root"] = MakeClutterTree(robot_model)
        else:
            from manipulation.tasks.clutter.cloud_clearing import CloudLedger

            made["root"] = MakeClutterTree(robot_model, look_time=LOOK_TIME,
                                           cloud=CloudLedger(robot_model))
        return made["root"]

    diagram, station, tree = _build(scenario, perception, make_root, meshcat, tick_period)
    ledger = made["root"].ledger
    simulator = Simulator(diagram)
    root_context = simulator.get_context()
    tree_context = tree.GetMyContextFromRoot(root_context)
    plant = station.plant()
    plant_context = plant.GetMyContextFromRoot(root_context)
    bodies = {n: ledger.robot.object_bodies[n] for n in ledger.objects}

    def truth():
        return {n: plant.EvalBodyPoseInWorld(plant_context, b) for n, b in bodies.items()}

    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
        meshcat.StartRecording()
    start = time.perf_counter()
    simulator.Initialize()
    errors = {} if perception == "full" else None
    status, t_end, t = 1, None, 0.0
    # The attempts on the cloud (perception "cloud", and "full" before it turns to poses):
    # the runner names what each moved into bin2, from the simulator (the tree does not know).
    on_cloud = ledger.attempts if cloud else getattr(ledger.cloud, "attempts", None)
    bin2_at_start, named = {}, 0
    broke, last = "", truth()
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
            logger.warning("clutter run seed %d: the simulation failed after t = %.1f s: %s",
                           seed, t_last, broke)
            break
        last = truth()
        if on_cloud is not None:
            now = {n for n, X in last.items() if where(ledger.bins, X) == TARGET_BIN}
            for i in range(named, len(on_cloud)):
                bin2_at_start.setdefault(i, now)
            while named < len(on_cloud) and on_cloud[named].t_end is not None:
                on_cloud[named].object = ", ".join(sorted(now - bin2_at_start.pop(named)))
                named += 1
        if errors is not None and len(ledger.seen_in_bin1) > len(errors):
            # An object's pose error is taken when the tree first has it in bin1: the tree
            # acts on that estimate (picks, and on the cloud first, may come much later).
            from manipulation.integration.full_stack import pose_errors

            estimated = tree.GetInputPort("pose_bundle").Eval(tree_context)
            for n in ledger.objects:
                if n in ledger.seen_in_bin1 and n not in errors and n in estimated:
                    errors[n] = pose_errors({n: estimated[n]}, {n: last[n]})[n]
        if t_end is None:
            status = int(tree.GetOutputPort("status").Eval(tree_context)[0])
            if status in (SUCCESS, FAILURE):
                t_end = t
        if t_end is not None and t >= t_end + SETTLE_TIME:
            break
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    if broke and ledger.current is not None:
        ledger.current.outcome, ledger.current.reason = "simulation_failed", broke
        ledger.current.t_end = float(t)
    result = _result(seed, perception, ledger, last, t_end, max_time, status, wall, errors,
                     tree.tree_string(), on_cloud if not cloud else None)
    if broke:
        result.uncleared = {n: "simulation_failed" for n in result.uncleared}
        result.task_time = float(t)
        result.message += f"; the simulation failed after t = {t:.1f} s ({broke})"
    return result


def _result(seed, perception, ledger, poses, t_end, max_time, status, wall, errors, tree_text,
            on_cloud=None):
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
            uncleared[n] = ("knocked_out" if locations[n] != SOURCE_BIN else
                            "timeout" if t_end is None else "not_picked")
            continue
        mine = [a for a in attempts if a.object == n]
        if mine and mine[-1].outcome == "running":
            uncleared[n] = "timeout"
        elif mine and mine[-1].outcome == "cleared":
            uncleared[n] = "knocked_out"      # it was put in bin2 and left it
        elif locations[n] != SOURCE_BIN and not (mine and locations[n] == "elsewhere" and
                                                 mine[-1].outcome != "cleared"):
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
    return ClutterResult(int(seed), perception, tuple(ledger.objects), cleared, locations,
                         finished, float(t_end if finished else max_time), failures, uncleared,
                         [dataclasses.replace(a) for a in attempts], wall, errors, text,
                         tree_text, tuple(n for n in ledger.objects if n in ledger.seen_in_bin1))


__all__ = ["ATTEMPT_TIMEOUT", "Attempt", "Bin1Done", "BinPlace", "BinVolume", "ChooseNext",
           "ClutterLedger", "ClutterPick", "ClutterResult", "FAILURE_CAUSES", "IsTarget",
           "MAX_ATTEMPTS", "MAX_TIME", "MakeClutterTree", "PERCEPTIONS", "RecordAttempt", "Recover",
           "WaitUntilSettled", "bin_boxes", "bin_volumes", "clutter_scenario",
           "run_clutter_clearing", "where"]
