"""The base classes of the behaviours: Behavior (a py_trees behaviour with a client for the
BehaviorTree System's blackboard keys), Condition, and Action with its stage machine (one plan
per stage, each starting where the arm is).

Notation (monogram): W world, G the WSG's `body` frame; q is the iiwa's 7 joint angles.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform

from manipulation.planning import motion
from manipulation.planning.failure_causes import FailureCause
from manipulation.planning.motion import MOTION, MotionParams, joint_spline
from manipulation.planning.plan_data import MakeJointSpacePlan, PlanData
from manipulation.planning.world import RobotModel

logger = logging.getLogger("manipulation.planning")

READ_KEYS = (
    "q",
    "v",
    "tau_external",
    "wsg_width",
    "wsg_force",
    "poses",
    "time",
    "robot_moving",
    "holding",
    "gripper_empty",
    "on",
    "door_open",
    "plan_finished",
)
WRITE_KEYS = ("plan", "wsg_command")
END_TOLERANCE = 1e-9  # s: a stage's plan has ended this close to its duration
SAME_PROBLEM_TOLERANCE = 5e-3  # two planning problems this close are the same one


class BlackboardError(RuntimeError):
    """A key a behaviour needs was never written (the tree is not run by a BehaviorTree)."""


class Behavior(py_trees.behaviour.Behaviour):
    """A behaviour with a blackboard client for the System's keys; `read(key)` raises
    BlackboardError (caught into FAILURE by `update`) for a key never written."""

    write_access = False

    def __init__(self, name: str):
        super().__init__(name)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        for key in READ_KEYS:
            self.blackboard.register_key(key, access=Access.READ)
        if self.write_access:
            for key in WRITE_KEYS:
                self.blackboard.register_key(key, access=Access.WRITE)
        self.failure_reason = ""
        self.failure_cause: FailureCause | None = None

    def read(self, key: str):
        try:
            return getattr(self.blackboard, key)
        except KeyError:
            raise BlackboardError(
                f"blackboard key '{key}' was never written: run the tree in a "
                "BehaviorTree System, or write the key first"
            ) from None

    def update(self) -> Status:
        try:
            return self._update()
        except BlackboardError as error:
            return self._fail(str(error))

    def _fail(
        self, reason: str, cause: FailureCause = FailureCause.OTHER, level: int = logging.WARNING
    ) -> Status:
        self.failure_reason = self.feedback_message = reason
        self.failure_cause = FailureCause(cause)
        logger.log(level, "%s: FAILURE: %s", self.name, reason)
        return Status.FAILURE

    def _update(self) -> Status:
        raise NotImplementedError


class Condition(Behavior):
    """SUCCESS or FAILURE at once, by `check()` ((holds, why); why is the feedback)."""

    def _update(self) -> Status:
        holds, why = self.check()
        self.feedback_message = why
        return Status.SUCCESS if holds else Status.FAILURE

    def check(self) -> tuple[bool, str]:
        raise NotImplementedError


@dataclasses.dataclass
class Stage:
    """One motion of an action: its plan, where it ends, when it was issued, and what to
    check along it."""

    name: str
    plan: PlanData
    t_issued: float


def pose_array(X: RigidTransform | None):
    """X as 12 numbers (None for None), for comparing planning problems."""
    return None if X is None else X.GetAsMatrix34().reshape(-1)


def same_problem(a, b, tolerance: float = SAME_PROBLEM_TOLERANCE) -> bool:
    """Whether two planning problems (Action.problem) are the same: equal strings and Nones,
    arrays within `tolerance`."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=False):
        if x is None or y is None:
            if x is not y:
                return False
        elif isinstance(x, str) or isinstance(y, str):
            if x != y:
                return False
        elif (
            np.shape(x) != np.shape(y)
            or np.max(np.abs(np.asarray(x) - np.asarray(y)), initial=0.0) > tolerance
        ):
            return False
    return True


class Action(Behavior):
    """An action that runs as a sequence of stages (one plan each). Subclasses implement
    `start()` (plan, then return `self.issue(...)` or a failure) and `next_stage(stage)` (called
    when a stage is over: issue the next, or return SUCCESS/FAILURE); `during(stage)` checks a
    running stage on every tick.

    The stage machine: a stage is over when `stage_over` says so (its plan's duration has
    passed, the arm has stopped and it is where the plan ends); `overdue` fails one that has
    run too long past its plan's end. `robot` is the planning world (`world_type`), `motion`
    the MotionParams; `planning_times` the wall time (s) of each planning step, kept when
    `time_planning`.
    """

    write_access = True
    world_type: type = RobotModel
    time_planning = True

    def __init__(self, robot_model, name: str, motion: MotionParams = MOTION):
        if not isinstance(robot_model, self.world_type):
            raise TypeError(
                f"{type(self).__name__} needs a {self.world_type.__name__}, got "
                f"{type(robot_model).__name__}"
            )
        super().__init__(name)
        self.robot = robot_model
        self.motion = motion
        self.stage: Stage | None = None
        if self.time_planning:
            self.planning_times: list[float] = []  # wall time (s) of each planning step
        self._failed_problem = None  # (problem, reason, cause) of the last failure

    def initialise(self):
        self.stage = None
        self.failure_reason = ""
        self.failure_cause = None

    def terminate(self, new_status):
        if new_status == Status.INVALID and self.stage is not None:
            logger.info("%s: interrupted during %s", self.name, self.stage.name)
        self.stage = None

    def problem(self):
        """What planning depends on, as arrays (the arm's q, the objects' poses); a start on
        the same problem as the last failed one fails at once with the same reason (the tree
        ticks a failed action again every tick)."""
        return None

    def _planning(self, step):
        """step(), timed into `planning_times`."""
        if not self.time_planning:
            return step()
        start = time.perf_counter()
        try:
            return step()
        finally:
            self.planning_times.append(time.perf_counter() - start)

    def _update(self) -> Status:
        if self.stage is None:
            problem = self.problem()
            if (
                problem is not None
                and self._failed_problem is not None
                and same_problem(problem, self._failed_problem[0])
            ):
                return self._fail(f"(unchanged) {self._failed_problem[1]}", self._failed_problem[2])
            status = self._planning(self.start)
            if status == Status.FAILURE and self.stage is None and problem is not None:
                self._failed_problem = (problem, self.failure_reason, self.failure_cause)
            elif status != Status.FAILURE:
                self._failed_problem = None
            return status
        stage = self.stage
        status = self.during(stage)
        if status is not None:
            return status
        if self.stage_over(stage):
            return self._planning(lambda: self.next_stage(stage))
        status = self.overdue(stage)
        return Status.RUNNING if status is None else status

    def stage_over(self, stage: Stage) -> bool:
        """Whether `stage` is over: its plan's duration has passed since it was issued, the
        arm has stopped, and it is within `reached_tolerance` of the plan's end."""
        elapsed = float(self.read("time")) - stage.t_issued
        q_end = stage.plan.q(stage.plan.duration())
        error = np.max(np.abs(self.q() - q_end))
        return (
            elapsed >= stage.plan.duration() - END_TOLERANCE
            and not self.read("robot_moving")
            and error < self.motion.reached_tolerance
        )

    def overdue(self, stage: Stage) -> Status | None:
        """The failure of a stage not over `stage_timeout` past its plan's end, else None."""
        elapsed = float(self.read("time")) - stage.t_issued
        if elapsed > stage.plan.duration() + self.motion.stage_timeout:
            error = np.max(np.abs(self.q() - stage.plan.q(stage.plan.duration())))
            return self.fail(
                f"stage '{stage.name}' did not finish: {elapsed:.1f} s after it "
                f"was issued (plan {stage.plan.duration():.1f} s) the arm is "
                f"{error:.3f} rad from the plan's end (the runner may have rejected "
                "the plan, or the arm is blocked)",
                FailureCause.STAGE_TIMEOUT,
            )
        return None

    def during(self, stage: Stage) -> Status | None:
        """Checked on every tick while `stage` runs: a status to end the action with, or None."""
        return None

    # --- Helpers ----------------------------------------------------------------------------

    def q(self) -> np.ndarray:
        q = np.asarray(self.read("q"), dtype=float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise BlackboardError(f"blackboard 'q' must be 7 finite joint angles, got {q}")
        return q

    def stage_message(self, name: str, plan: PlanData) -> str:
        """The feedback message of a stage just issued."""
        return f"{name} ({plan.duration():.1f} s)"

    def issue(self, name: str, plan: PlanData, wsg_command: float | None = None) -> Status:
        """Starts stage `name`: writes `plan` (and the gripper's command) to the blackboard."""
        self.stage = Stage(name, plan, float(self.read("time")))
        self.blackboard.plan = plan
        if wsg_command is not None:
            self.blackboard.wsg_command = float(wsg_command)
        self.feedback_message = self.stage_message(name, plan)
        logger.info("%s: t = %.2f s: %s", self.name, self.stage.t_issued, self.feedback_message)
        return Status.RUNNING

    def hold(self, name: str, wsg_command: float | None) -> Status:
        """Keep the arm still for `wsg_time` while the fingers move."""
        q = self.q()
        return self.issue(
            name, MakeJointSpacePlan([q, q], [0.0, self.motion.wsg_time], "linear"), wsg_command
        )

    def fail(self, reason: str, cause: FailureCause = FailureCause.OTHER) -> Status:
        """Ends the action with FAILURE for `reason` (a message) and `cause` (what reports
        count), the arm holding still where it is."""
        # Stop where the arm is: a failed action must not leave a motion running.
        self.blackboard.plan = None
        self.stage = None
        return self._fail(reason, cause)

    def sync_world(self):
        self.robot.set_world(self.q(), float(self.read("wsg_width")), self.read("poses"))

    def pose_of(self, name: str) -> RigidTransform | None:
        return self.read("poses").get(name)

    def line_knots(
        self,
        q_start,
        X_start: RigidTransform,
        X_end: RigidTransform,
        ignore: str | None,
        min_distance: float | None,
    ):
        """Joint configurations that carry G along the straight line X_start -> X_end (one IK
        knot every `line_step`, each seeded from the last), with the line's length per
        segment; or the IkResult that failed."""
        distance = np.linalg.norm(X_end.translation() - X_start.translation())
        n = max(1, int(np.ceil(distance / self.motion.line_step)))

        def solve(k, X, q):
            return self.robot.solve_ik(
                X, q, ignore=ignore, min_distance=min_distance, extra_seeds=False
            )

        knots, failure = motion.line_knots(q_start, motion.straight_line(X_start, X_end, n), solve)
        if failure is not None:
            return failure[1]
        return [np.asarray(q_start, dtype=float), *knots], [distance / n] * n

    def from_here(self, plan: PlanData) -> PlanData:
        """A planned motion, started exactly where the arm is now (it settles within a few
        milliradians of the last plan's end; the runner wants a plan that starts there)."""
        q_traj = plan.q_traj
        times = np.asarray(q_traj.get_segment_times())
        knots = [q_traj.value(t)[:, 0] for t in times]
        knots[0] = np.clip(
            self.q(),
            self.robot.q_lower + self.motion.limit_margin,
            self.robot.q_upper - self.motion.limit_margin,
        )
        return joint_spline(knots, times)

    def moved(self, q, offset_W, ignore: str | None = None):
        """motion.moved on this action's robot."""
        return motion.moved(self.robot, q, offset_W, ignore)

    def path_to(self, q_goal, *, q_start=None, ignore=(), held=None, via_home: bool = True):
        """motion.path_to from q_start (default: the arm's q) to q_goal: (plan, "") or (None,
        why not)."""
        q = self.q() if q_start is None else np.asarray(q_start, dtype=float)
        return motion.path_to(
            self.robot, q, q_goal, ignore=ignore, held=held, via_home=via_home, params=self.motion
        )


__all__ = [
    "Action",
    "Behavior",
    "BlackboardError",
    "Condition",
    "READ_KEYS",
    "Stage",
    "WRITE_KEYS",
    "pose_array",
    "same_problem",
]
