"""The decorators that run one attempt of the clutter-clearing tree and record it in its ledger:
RecordAttempt (a pick and place of an object, on its pose) and RecordCloudAttempt (a pick and
drop, or a stir, on the cloud). Each records the outcome, a failure by the failing action's
cause (planning.failure_causes.failed_action: the cause, never the message's text), and turns
it into SUCCESS: the tree moves on to the next attempt instead of stopping. An attempt that
takes longer than ATTEMPT_TIMEOUT is cut off, the arm holding still."""

from __future__ import annotations

import py_trees
from py_trees.common import Access, Status

from manipulation.planning.behaviors import Pick
from manipulation.planning.failure_causes import PLANNING_FAILURES, failed_action
from manipulation.tasks.clutter.bins import TARGET_BIN, where
from manipulation.tasks.clutter.cloud import CloudPick
from manipulation.tasks.clutter.ledger import Attempt, CloudLedger, ClutterLedger
from manipulation.tasks.clutter.stirring import StirBin1

ATTEMPT_TIMEOUT = 90.0  # s of simulated time for one pick and place


class RecordAttempt(py_trees.decorators.Decorator):
    """Runs one attempt on `object` (its child: Pick, then Place) and records it in the ledger:
    "cleared" on SUCCESS, and on FAILURE the failing action's cause (failed_action; a Place
    that ends with the object in bin2, on top of another, is "cleared"). It
    returns SUCCESS either way, so that the tree goes on to the next object; an attempt still
    running after `timeout` s is stopped (the arm holds still) and recorded as
    "attempt_timeout". With `fail_unplanned`, an attempt that planned nothing (its cause one of
    PLANNING_FAILURES: nothing moved) returns FAILURE instead, so that a Selector above it
    tries its next child on the same look."""

    def __init__(
        self,
        child,
        object: str,
        ledger: ClutterLedger,
        timeout: float = ATTEMPT_TIMEOUT,
        name: str | None = None,
        fail_unplanned: bool = False,
    ):
        super().__init__(name or f"RecordAttempt({object})", child)
        self.object, self.ledger, self.timeout = object, ledger, float(timeout)
        self.fail_unplanned = fail_unplanned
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
            self.blackboard.plan = None  # stop where it is; the child is stopped on return
            self.ledger.finish("attempt_timeout", f"not done after {self.timeout:.0f} s", t, poses)
            return Status.SUCCESS
        if status == Status.SUCCESS:
            self.ledger.finish("cleared", "", t, poses)
            return Status.SUCCESS
        reason, cause = failed_action(self.decorated)
        if where(self.ledger.bins, poses.get(self.object)) == TARGET_BIN and (
            self.blackboard.holding != self.object
        ):
            # Let go of in bin2 all the same (it slipped on the way down, or it lies on
            # another object and not on the floor, as Place wants).
            cause, reason = "cleared", f"in {TARGET_BIN}, though: {reason}"
        self.ledger.finish(cause, reason, t, poses)
        if self.fail_unplanned and cause in PLANNING_FAILURES:
            return Status.FAILURE
        return Status.SUCCESS


class RecordCloudAttempt(py_trees.decorators.Decorator):
    """Runs one pick and drop (its child) and records it in the ledger: "cleared" on SUCCESS
    (the runner checks what really went into bin2), else the failing action's cause
    (failed_action); with `kind` "stir", "stirred" or "stir_failed". SUCCESS either way; an
    attempt running longer than `timeout` s (default ATTEMPT_TIMEOUT) is stopped and recorded
    as "attempt_timeout"."""

    def __init__(
        self,
        child,
        ledger: CloudLedger,
        timeout: float | None = None,
        name: str = "RecordCloudAttempt",
        kind: str = "pick",
    ):
        super().__init__(name, child)
        self.ledger = ledger
        self.kind = kind
        self.timeout = float(ATTEMPT_TIMEOUT if timeout is None else timeout)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        self.blackboard.register_key("time", access=Access.READ)
        self.blackboard.register_key("plan", access=Access.WRITE)

    def initialise(self):
        self.ledger.start(Attempt("", float(self.blackboard.time), kind=self.kind, on="cloud"))

    def update(self) -> Status:
        t = float(self.blackboard.time)
        attempt = self.ledger.current
        pick = next((b for b in self.decorated.iterate() if isinstance(b, CloudPick)), None)
        if pick is not None and pick.chosen is not None:
            attempt.grasp = pick.chosen[0]
        stir = next((b for b in self.decorated.iterate() if isinstance(b, StirBin1)), None)
        if stir is not None and stir.chosen is not None:
            attempt.grasp = stir.chosen.describe()
        status = self.decorated.status
        if self.kind == "stir" and status != Status.RUNNING:
            reason = "" if status == Status.SUCCESS else failed_action(self.decorated)[0]
            self.ledger.finish("stirred" if status == Status.SUCCESS else "stir_failed", reason, t)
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


__all__ = ["ATTEMPT_TIMEOUT", "RecordAttempt", "RecordCloudAttempt"]
