"""The clutter-clearing tree's behaviours around the attempts: waiting for the dropped objects to
settle, whether bin1 is done, choosing the next object and branching on it, leaving the gripper
clear after an attempt, and the still look at the pile that perception needs. The picks and
places are picking.py's (on poses) and cloud.py's (on the cloud); trees.py puts them together."""

from __future__ import annotations

import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform

from manipulation.planning.behaviors import (
    MOTION,
    Action,
    Behavior,
    Condition,
    MoveHome,
    RobotModel,
)
from manipulation.station import GRIPPER
from manipulation.tasks.clutter.ledger import MAX_ATTEMPTS, ClutterLedger

logger = logging.getLogger("manipulation.integration")

TARGET_KEY = "clutter_target"
# The objects are at rest when none moved more than this between two ticks for SETTLE_WINDOW
# (or after SETTLE_LIMIT s, whatever they do).
SETTLE_MOTION = (0.001, np.radians(1.0))  # m, rad
SETTLE_WINDOW = 1.5  # s: longer than the full stack's perception period (1 s)
SETTLE_LIMIT = 8.0  # s
RECOVER_CLEARANCE = 0.01  # m: nearer than this to anything, Recover lifts the gripper first
RECOVER_HEIGHT = 0.25  # m: ... until G is this far above the highest bin rim
RECOVER_LOWER_LIFTS = (0.15, 0.10, 0.05)  # m straight up, where RECOVER_HEIGHT is out of reach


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
        if (
            last is None
            or set(last) != set(poses)
            or any(
                np.linalg.norm(X.translation() - last[n].translation()) > SETTLE_MOTION[0]
                or (X.rotation().inverse() @ last[n].rotation()).ToAngleAxis().angle()
                > SETTLE_MOTION[1]
                for n, X in poses.items()
            )
        ):
            self._moved_at = t
        self._last = dict(poses)
        if (poses and t - self._moved_at >= SETTLE_WINDOW - 1e-9) or t >= SETTLE_LIMIT:
            self.feedback_message = f"settled at t = {t:.1f} s"
            return Status.SUCCESS
        self.feedback_message = "the objects are still moving" if poses else "no poses yet"
        return Status.RUNNING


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

    held_first = True  # an object still held goes first

    def __init__(self, ledger: ClutterLedger, name: str = "ChooseNext"):
        super().__init__(name)
        self.ledger = ledger
        self.blackboard.register_key(TARGET_KEY, access=Access.WRITE)

    def candidates(self, poses: dict) -> list[str]:
        """The objects to choose from, best first."""
        return self.ledger.order(poses)

    def _update(self) -> Status:
        order = self.candidates(self.read("poses"))
        held = self.read("holding")
        if (
            self.held_first
            and held in self.ledger.objects
            and self.ledger.failures(held) < MAX_ATTEMPTS
        ):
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
    above the highest bin rim (IK without clearance: it starts in contact), or where that is
    out of reach (far out in bin1, with the gripper's orientation) by the highest of
    RECOVER_LOWER_LIFTS that is not, so that the next plan starts clear; then, if the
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
        z = X_WG.translation()[2]
        if (near or self.read("holding") is not None) and z < z_goal:
            for rise in [z_goal - z] + [h for h in RECOVER_LOWER_LIFTS if h < z_goal - z]:
                X_up = RigidTransform(X_WG.rotation(), X_WG.translation() + [0.0, 0.0, rise])
                line = self.line_knots(q, X_WG, X_up, None, None)
                if isinstance(line, tuple):
                    return self.issue("lift", self.robot.joint_plan(*line))
            logger.warning("%s: cannot lift the gripper out: %s", self.name, line.message)
        return self._open_or_done()

    def _open_or_done(self) -> Status:
        width, held = float(self.read("wsg_width")), self.read("holding")
        if width < MOTION.wsg_open - 0.01:
            return self.hold("open", MOTION.wsg_open)
        if held is not None and width < GRIPPER.max_opening - 0.005:
            # Open and still holding: a box gripped skew, across its corners, spans more than
            # MOTION.wsg_open. The full stroke lets it go.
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
    """Stands still for `wait` s (long enough for the full stack's tracker, which samples only
    while the arm stands still, to look and the tree to read it), then notes the look in the
    ledger: SUCCESS."""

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


def LookAtBin1(
    robot_model: RobotModel, ledger: ClutterLedger, wait: float
) -> py_trees.behaviour.Behaviour:
    """A fresh look at the pile before the next choice: the arm goes home (its home pose is clear
    of the cameras' view of bin1), then Look. A home that cannot be reached (no clear path) is
    skipped, and the look taken from where the arm is, so that the task goes on."""
    home = py_trees.decorators.FailureIsSuccess(name="Home, if it can", child=MoveHome(robot_model))
    return py_trees.composites.Sequence(
        "LookAtBin1", memory=True, children=[home, Look(ledger, wait)]
    )


__all__ = [
    "RECOVER_CLEARANCE",
    "RECOVER_HEIGHT",
    "RECOVER_LOWER_LIFTS",
    "SETTLE_LIMIT",
    "SETTLE_MOTION",
    "SETTLE_WINDOW",
    "TARGET_KEY",
    "Bin1Done",
    "ChooseNext",
    "IsTarget",
    "Look",
    "LookAtBin1",
    "Recover",
    "WaitUntil",
    "WaitUntilSettled",
]
