"""OpenDoor (thesis fig. 5-1's "open door"): grasp a cabinet door's handle and pull the door
round its hinge, on Action's stage machine. Its stages, each one plan from where the arm is:

1. approach  joint space to a pre-grasp back from the handle, fingers pre-shaped narrow (by
             way of straight gripper lines if the direct move would hit a part-open door);
2. insert    task space, straight in until the handle is between the fingers;
3. grasp     hold still while the fingers close on the handle;
4. pull      task space: the grasp pose carried round the hinge axis from the current θ to the
             target, so the gripper turns with the door;
5. release   hold still while the fingers open to the pre-shape again;
6. retreat   task space, straight out from the door's face, level, until clear of the handle.

Everything is checked by IK before the arm moves (SolveGraspIK, seeded stage to stage), and the
target is cut back to the last angle from which all of it holds, and to where the door would
come too close to an object. Notation: W world, D a door's body frame, H its handle frame, G the
WSG's `body` frame (+x finger travel, +y approach, +z finger width).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from py_trees.common import Status
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewiseQuaternionSlerp

from manipulation.planning import motion
from manipulation.planning.behaviors.base import Action, Stage
from manipulation.planning.behaviors.door_params import DOOR, DoorParams
from manipulation.planning.door import DOORS, OPEN_ANGLE
from manipulation.planning.door_world import DoorWorld, resolve_plant
from manipulation.planning.failure_causes import FailureCause
from manipulation.planning.motion import paced_joint_plan
from manipulation.planning.plan_data import MakeTaskSpacePlan, PlanData

logger = logging.getLogger("manipulation.planning")

STAGES = ("approach", "insert", "grasp", "pull", "release", "retreat")
END_TOLERANCE = 1e-9  # s: a stage's plan has ended this close to its duration
ANGLE_TOLERANCE = 1e-9  # rad: door angles this close are the same


@dataclasses.dataclass
class _Grasp:
    """One attempt's plan, checked by IK before the arm moves."""

    X_WG: RigidTransform  # at the handle
    approach: list  # the approach's joint-space knots, from q to the pre-grasp
    theta_target: float  # as far as the pull and the retreat stay reachable
    label: str  # which grasp: pitch and roll


class OpenDoor(Action):
    """Opens `door` ("left_door" or "right_door") of the station's cabinet: grasp the handle,
    pull it round the hinge, let go and back away (stages in the module docstring).

    `plant` is the station's MultibodyPlant, or the station itself, or an object carrying them
    as `.plant` (and `.station` or `.diagram`), such as a RobotModel. With the station
    (`diagram`), IK keeps the arm clear of the cabinet, the table and the objects
    (SolveGraspIK), and the approach is checked for clearance; with the plant alone, IK checks
    only the pose and the joint limits. `world` (= `robot`) is its DoorWorld.

    Reads `q`, `time`, `poses` (the doors' body poses by name, and any objects'), `door_open`,
    `plan_finished`, `wsg_width`, `gripper_empty`; writes `plan` and `wsg_command`. A stage
    ends when `plan_finished` and its plan's duration has elapsed since it was written.
    SUCCESS when the arm has backed away and `door_open[door]` holds (at once if it holds at
    the start); FAILURE when IK finds no way to grasp or pull, an object stands in the door's
    swing before it is open, the gripper is not empty at the start, the gripper stops short of
    the handle, the fingers close on nothing, the door did not move, or a stage is stuck (its
    plan not finished `stage_slack` after its end; STAGE_TIMEOUT). A failure's reason is logged
    once per distinct reason; except for a stuck stage, one found once the arm is at the handle
    is reported only after the fingers have let go and the arm has backed away, and the last
    plan is left to end. A pull that leaves the door short of open is tried again from where
    the door is, `max_attempts` times in all. Interrupted with the fingers on the handle, it
    opens them (`wsg_command`).
    """

    world_type = DoorWorld
    # The task reports' planning times are those of the object actions.
    time_planning = False

    def __init__(
        self,
        door: str,
        plant,
        name: str | None = None,
        *,
        diagram=None,
        target_angle: float | None = None,
        max_attempts: int = 2,
        params: DoorParams = DOOR,
    ):
        if door not in DOORS:
            raise ValueError(f"unknown door '{door}'; the cabinet's doors are {list(DOORS)}")
        self.door = door
        self.plant, diagram = resolve_plant(plant, diagram)
        if not self.plant.HasBodyNamed(door):
            raise ValueError(f"the plant has no body '{door}': is this the cabinet setup?")
        super().__init__(DoorWorld(self.plant, diagram), name or f"OpenDoor({door})", params.motion)
        self.params = params
        self.world = self.robot
        self.angle = self.world.angles[door]
        self.X_DH = self.plant.GetFrameByName(f"{door}_handle").GetFixedPoseInBodyFrame()
        self.target_angle = float(params.target_angle if target_angle is None else target_angle)
        self.max_attempts = int(max_attempts)
        if diagram is None:
            logger.warning(
                "%s: no station Diagram given: IK checks pose and joint limits only, not clearance",
                self.name,
            )
        self._last_failure = None
        self._reset()

    # --- py_trees hooks and the stage machine's -----------------------------------------------

    def _reset(self):
        self.stage = None
        self.failure_reason = ""
        self._pending_failure = ""  # found mid-way; reported once the arm has backed away
        self._attempt = 0
        self._grasp = None
        self._theta_pull_start = None
        self._free_swing = self.target_angle

    def initialise(self):
        super().initialise()
        self._reset()

    def terminate(self, new_status):
        if new_status != Status.INVALID or self.stage is None:
            return
        if self.stage.name in ("grasp", "pull"):
            # Interrupted (a higher-priority branch took over, e.g. a Selector without memory
            # whose DoorOpen check came true mid-pull) with the fingers on the handle: at least
            # let go, so the next plan does not drag the door along.
            self.blackboard.wsg_command = self.params.grasp_width
            logger.warning(
                "%s: interrupted during '%s' with the gripper on the handle; opening the fingers",
                self.name,
                self.stage.name,
            )
        else:
            logger.info("%s: interrupted during '%s'", self.name, self.stage.name)
        self.stage = None

    def start(self) -> Status:
        bb = self.blackboard
        failed = self._door_missing()
        if failed is not None:
            return failed
        if bb.door_open[self.door]:
            self.feedback_message = f"{self.door} is already open"
            return Status.SUCCESS
        if not bb.gripper_empty:
            return self.fail("the gripper is not empty; it needs to be free to take the handle")
        return self._start_attempt()

    def during(self, stage: Stage) -> Status | None:
        return self._door_missing()

    def _door_missing(self) -> Status | None:
        poses = self.blackboard.poses
        if self.door not in poses:
            return self.fail(
                f"the blackboard's poses have no '{self.door}' (they have {sorted(poses)})"
            )
        return None

    def stage_over(self, stage: Stage) -> bool:
        bb = self.blackboard
        # plan_finished alone may still describe the previous plan on the tick after a new
        # one is written; the time since it was written guards against that.
        return bool(bb.plan_finished) and bb.time >= (
            stage.t_issued + stage.plan.duration() - END_TOLERANCE
        )

    def overdue(self, stage: Stage) -> Status | None:
        slack = self.params.stage_slack
        if self.blackboard.time > stage.t_issued + stage.plan.duration() + slack:
            return self.fail(
                f"stage '{stage.name}' is stuck: its plan should have ended "
                f"{slack:.0f} s ago and the robot is still moving or the plan did "
                "not finish",
                FailureCause.STAGE_TIMEOUT,
            )
        return None

    def stage_message(self, name: str, plan: PlanData) -> str:
        return f"{name} (attempt {self._attempt}), {plan.duration():.1f} s"

    def fail(self, reason: str, cause: FailureCause = FailureCause.OTHER) -> Status:
        """FAILURE for `reason` and `cause`; the last plan is left as it is (the arm has backed
        away, or is stuck). A tree ticks a failed action again at once: a repeated reason is
        logged at DEBUG."""
        level = logging.DEBUG if reason == self._last_failure else logging.WARNING
        self._last_failure = reason
        self.stage = None
        return self._fail(reason, cause, level)

    # --- The stages -----------------------------------------------------------------------

    def _theta(self) -> float:
        return self.angle(self.blackboard.poses[self.door])

    def _shortfall(self) -> float:
        """How far (m) the gripper is from the end of the running task-space plan."""
        plan = self.stage.plan
        X_end = plan.X_WG(plan.duration())
        return float(np.linalg.norm(self.world.X_WG(self.q()).translation() - X_end.translation()))

    def _line(self, stage, X_end: RigidTransform, wsg_command=None) -> Status:
        X_start = self.world.X_WG(self.q())
        distance = np.linalg.norm(X_end.translation() - X_start.translation())
        T = max(
            self.motion.min_duration,
            self.params.task_space_slowdown * distance / self.motion.line_speed,
        )
        return self.issue(stage, MakeTaskSpacePlan([X_start, X_end], [0.0, T]), wsg_command)

    def _back_off(self) -> RigidTransform:
        return self._grasp.X_WG @ RigidTransform([0.0, -self.params.pregrasp_distance, 0.0])

    def _start_attempt(self) -> Status:
        self._attempt += 1
        grasp = self._plan_grasp()
        if isinstance(grasp, str):
            return self.fail(grasp)
        self._grasp = grasp
        logger.info(
            "%s: grasp %s; the pull aims for %.0f deg",
            self.name,
            grasp.label,
            np.degrees(grasp.theta_target),
        )
        return self.issue("approach", self._joint_plan(grasp.approach), self.params.grasp_width)

    def _joint_plan(self, knots) -> PlanData:
        p = self.params
        return paced_joint_plan(knots, p.joint_speed, p.min_segment, p.min_approach)

    def next_stage(self, stage: Stage) -> Status:
        bb, p = self.blackboard, self.params
        if stage.name == "approach":
            return self._line("insert", self._grasp.X_WG)
        if stage.name == "insert":
            short = self._shortfall()
            if short > p.reach_tolerance:
                # The runner stopped the line (differential IK failed): do not close there.
                self._pending_failure = (
                    f"the gripper stopped {1000 * short:.0f} mm short of the handle"
                )
                return self._line("retreat", self._back_off())
            return self.hold("grasp", self.motion.wsg_closed)
        if stage.name == "grasp":
            width = float(bb.wsg_width)
            if not (
                2 * p.handle_radius - p.closed_below < width < 2 * p.handle_radius + p.closed_above
            ):
                self._pending_failure = (
                    f"the fingers closed to {1000 * width:.1f} mm, not on "
                    f"the {2000 * p.handle_radius:.0f} mm handle: missed it"
                )
                return self.hold("release", p.grasp_width)
            return self._pull()
        if stage.name == "pull":
            moved = self._theta() - self._theta_pull_start
            if moved < p.min_door_motion:
                self._pending_failure = (
                    f"the door did not move: {np.degrees(moved):.1f} deg during the pull (from "
                    f"{np.degrees(self._theta_pull_start):.1f} deg towards "
                    f"{np.degrees(self._grasp.theta_target):.1f} deg)"
                )
            return self.hold("release", p.grasp_width)
        if stage.name == "release":
            return self._line(
                "retreat",
                self._retreat_pose(
                    self.world.X_WG(self.q()), bb.poses[self.door], p.retreat_distance
                ),
            )
        return self._after_retreat()

    def _after_retreat(self) -> Status:
        """Done, one way or the other: SUCCESS if the door is open, else another attempt or
        the failure found on the way."""
        bb = self.blackboard
        short = self._shortfall()
        if short > 2 * self.params.reach_tolerance:
            return self.fail(
                f"the arm stopped {1000 * short:.0f} mm short of its retreat from "
                "the handle; the fingers may still be round it"
                + (f" (and before: {self._pending_failure})" if self._pending_failure else "")
            )
        if self._pending_failure:
            return self.fail(self._pending_failure)
        theta = self._theta()
        if bb.door_open[self.door]:
            bb.wsg_command = self.motion.wsg_open
            self.stage = None
            self._last_failure = None
            self.feedback_message = f"{self.door} open at {np.degrees(theta):.1f} deg"
            logger.info("%s: t = %.2f s: %s", self.name, bb.time, self.feedback_message)
            return Status.SUCCESS
        if self._attempt < self.max_attempts:
            logger.info(
                "%s: the door is at %.1f deg, short of open; trying again",
                self.name,
                np.degrees(theta),
            )
            return self._start_attempt()
        return self.fail(
            f"the door reached only {np.degrees(theta):.1f} deg after {self._attempt} attempts"
        )

    def _pull(self) -> Status:
        """The grasp pose carried round the hinge, from the door's angle now to the target."""
        p = self.params
        theta0 = self._theta()
        self._theta_pull_start = theta0
        dtheta = self._grasp.theta_target - theta0
        if dtheta <= 0:
            return self.hold("pull", None)  # already there: nothing to pull
        X_WG0 = self.world.X_WG(self.q())
        T = max(p.min_pull, p.task_space_slowdown * dtheta / p.door_speed)
        n = int(np.ceil(dtheta / p.arc_step)) + 1
        times = np.linspace(0.0, T, n)
        tau = times / T
        s = 3 * tau**2 - 2 * tau**3  # starts and stops smoothly
        knots = [self.angle.about_hinge(dtheta * sk) @ X_WG0 for sk in s]
        return self.issue("pull", MakeTaskSpacePlan(knots, times))

    # --- Planning an attempt ----------------------------------------------------------------

    def _grasp_pose(self, X_WD: RigidTransform, pitch: float, roll: float) -> RigidTransform:
        """G at the handle: approach into the door, pitched down by `pitch`, fingers closing
        across the handle horizontally; `roll` (±1) picks which way up the gripper is."""
        X_WH = X_WD @ self.X_DH
        n_W = X_WD.rotation().matrix()[:, 0]  # the door's outward normal (D's +x)
        a_W = self.angle.a_W  # the hinge axis, along the handle
        y_G = -np.cos(pitch) * n_W - np.sin(pitch) * a_W
        x_G = roll * np.cross(a_W, n_W)
        R_WG = RotationMatrix(np.column_stack([x_G, y_G, np.cross(x_G, y_G)]))
        return RigidTransform(R_WG, X_WH.translation() - self.params.handle_depth * y_G)

    @staticmethod
    def _retreat_pose(X_WG, X_WD, distance) -> RigidTransform:
        """X_WG moved `distance` straight out from the door's face (along its outward normal,
        level): that motion lies in the fingers' plane, so the handle slides out between them,
        and it bends the wrist less than backing out along the pitched approach."""
        n_W = X_WD.rotation().matrix()[:, 0]
        return RigidTransform(X_WG.rotation(), X_WG.translation() + distance * n_W)

    def _plan_grasp(self) -> _Grasp | str:
        """The first grasp (pitch, roll) whose pre-grasp, grasp, pull and retreat are all
        reachable, or why there is none. A grasp whose pull (with the retreat after it) reaches
        short of the target but past the open angle is kept as a fallback."""
        bb, p = self.blackboard, self.params
        q = self.q()
        X_WD = bb.poses[self.door]
        theta0 = self.angle(X_WD)
        # Objects in the door's way limit the swing, whatever the arm can do.
        self.world.set(q, bb.poses, p.grasp_width)
        self._free_swing, blocker = self._swing(theta0)
        if blocker and self._free_swing < OPEN_ANGLE + p.open_margin:
            return (
                f"the {self.door} would hit {blocker} just past "
                f"{np.degrees(self._free_swing):.0f} deg, before it is open "
                f"({np.degrees(OPEN_ANGLE):.0f} deg): move the object first"
            )
        failures, partial = [], None
        for pitch in np.radians(p.approach_pitches_deg):
            for roll in (-1.0, 1.0):
                self.world.set(q, bb.poses, p.grasp_width)
                X_WG = self._grasp_pose(X_WD, pitch, roll)
                label = f"pitch {np.degrees(pitch):.0f} deg, roll {roll:+.0f}"
                approach = self._approach(
                    q, X_WG @ RigidTransform([0.0, -p.pregrasp_distance, 0.0])
                )
                if isinstance(approach, str):
                    failures.append(f"{label}: {approach}")
                    continue
                at = self.world.ik(X_WG, approach[-1], p.grasp_clearance)
                if not at.success:
                    failures.append(f"{label}: grasp: {at.message}")
                    continue
                reach = self._reach(X_WG, at.q, theta0)
                grasp = _Grasp(X_WG, approach, reach, label)
                if reach >= self._free_swing - ANGLE_TOLERANCE:
                    return grasp
                failures.append(
                    f"{label}: the pull and the retreat after it stay reachable "
                    f"only to {np.degrees(reach):.0f} deg"
                )
                if partial is None or reach > partial.theta_target:
                    partial = grasp
        self.world.set(q, bb.poses, p.grasp_width)
        if partial is not None and partial.theta_target >= OPEN_ANGLE + p.open_margin:
            return partial
        return (
            f"IK: no reachable grasp on the {self.door}'s handle (door at "
            f"{np.degrees(theta0):.1f} deg): " + " | ".join(failures)
        )

    def _approach(self, q, X_pre: RigidTransform) -> list | str:
        """Joint-space knots from q to a configuration at X_pre, clear of everything on the
        way, or why there are none. Tried in turn: the direct joint-space move; the gripper's
        straight line to X_pre; and, for a door standing part open between the arm and its
        handle, straight lines by a waypoint near the robot (the pre-grasp pulled in to
        `via_radius` from the base's axis), the last route rising there first, orientation
        kept."""
        p = self.params
        # Starting close to something (just after letting go of it, say) is allowed; getting
        # closer is not.
        floor = min(p.path_clearance, self.world.clearance(q)[0] - p.start_slack)
        pre = self.world.ik(X_pre, q, p.pregrasp_clearance)
        if not pre.success:
            # The routes below avoid sweeping through things; they cannot make the pre-grasp
            # itself reachable.
            return f"pre-grasp: {pre.message}"
        d, where = self._path_clearance([q, pre.q])
        if d >= floor:
            return [q, pre.q]
        whys = [f"the direct move passes {1000 * d:.1f} mm from {where}"]
        names = ("a straight line", "a line by the waypoint", "lines up, to the waypoint and out")
        for route, name in zip(self._routes(q, X_pre), names, strict=False):
            knots = [q]
            for X in route:
                more = self._line_knots(knots[-1], X, X is X_pre)
                if isinstance(more, str):
                    knots = more
                    break
                knots += more
            if isinstance(knots, str):
                whys.append(f"{name}: {knots}")
                continue
            d, where = self._path_clearance(knots)
            if d >= floor:
                return knots
            whys.append(f"{name} passes {1000 * d:.1f} mm from {where}")
        return "no clear approach: " + "; ".join(whys)

    def _routes(self, q, X_pre: RigidTransform):
        """The approach's gripper routes to X_pre: straight; by the waypoint (X_pre pulled in
        to `via_radius`); up at the start's radius, to the waypoint and out."""
        radius = self.params.via_radius
        p = X_pre.translation()
        radial = np.linalg.norm(p[:2])
        X_via = RigidTransform(
            X_pre.rotation(), [p[0] * radius / radial, p[1] * radius / radial, p[2]]
        )
        X0 = self.world.X_WG(q)
        p0 = X0.translation()
        radial0 = max(np.linalg.norm(p0[:2]), 1e-6)
        X_lift = RigidTransform(
            X0.rotation(), [p0[0] * radius / radial0, p0[1] * radius / radial0, p[2]]
        )
        return [X_pre], [X_via, X_pre], [X_lift, X_via, X_pre]

    def _line_knots(self, q, X1: RigidTransform, last: bool) -> list | str:
        """IK every `line_step` m (and `line_turn` rad) along the gripper's straight line from
        its pose at q to X1, each seeded from the last: the configurations after q, or why
        not."""
        p = self.params
        X0 = self.world.X_WG(q)
        R = PiecewiseQuaternionSlerp([0.0, 1.0], [X0.rotation(), X1.rotation()])
        distance = np.linalg.norm(X1.translation() - X0.translation())
        angle = (X0.rotation().inverse() @ X1.rotation()).ToAngleAxis().angle()
        n = int(max(2, np.ceil(distance / p.line_step), np.ceil(angle / p.line_turn)))
        fractions = np.linspace(0.0, 1.0, n + 1)[1:]
        poses = (
            RigidTransform(
                RotationMatrix(R.orientation(s)), (1 - s) * X0.translation() + s * X1.translation()
            )
            for s in fractions
        )

        def solve(k, X, q_seed):
            s = fractions[k]
            return self.world.ik(
                X, q_seed, p.pregrasp_clearance if (last and s == 1.0) else p.path_clearance
            )

        def accept(k, r, q_seed):
            if np.max(np.abs(r.q - q_seed)) > p.max_arc_joint_step:
                return f"the arm would flip at {100 * fractions[k]:.0f} %"
            return ""

        knots, failure = motion.line_knots(q, poses, solve, accept)
        if failure is None:
            return knots
        k, r, why = failure
        return why or f"IK fails at {100 * fractions[k]:.0f} %: {r.message}"

    def _path_clearance(self, knots) -> tuple[float, str]:
        """The smallest clearance along the joint-space plan through `knots`, and where."""
        plan = self._joint_plan(knots)
        samples = np.linspace(
            0.0, plan.duration(), self.params.checks_per_segment * (len(knots) - 1) + 1
        )
        return min(
            (c for _, c in motion.clearances_along(plan.q, samples, self.world.clearance)),
            key=lambda c: c[0],
        )

    def _chain(self, poses, q, door_angle=None):
        """IK through `poses` in turn, each seeded from the last, the arm continuous and off
        its limits and clear of everything: the configurations reached, stopping at the first
        pose that is not."""
        p, plant = self.params, self.plant
        lower = plant.GetPositionsFromArray(self.world.iiwa, plant.GetPositionLowerLimits())
        upper = plant.GetPositionsFromArray(self.world.iiwa, plant.GetPositionUpperLimits())

        def solve(k, X, q_seed):
            if door_angle is not None:
                self.world.set_door(self.door, door_angle[k])
            return self.world.ik(X, q_seed, None)

        def accept(k, r, q_seed):
            if (
                np.max(np.abs(r.q - q_seed)) > p.max_arc_joint_step
                or np.min(np.minimum(r.q - lower, upper - r.q)) < p.joint_limit_margin
                or self.world.clearance(r.q)[0] < p.grasp_clearance
            ):
                return "not continuous, off the limits and clear"
            return ""

        reached, _ = motion.line_knots(q, poses, solve, accept)
        return reached

    def _swing(self, theta0: float) -> tuple[float, str]:
        """How far (θ, rad, at most the target) the door swings before it would come within
        `door_clearance` of an object, and which object stops it ("" if none)."""
        steps = max(1, int(np.ceil((self.target_angle - theta0) / self.params.arc_step)))
        free = theta0
        for theta in np.linspace(theta0, self.target_angle, steps + 1)[1:]:
            self.world.set_door(self.door, theta)
            d, what = self.world.door_clearance(self.door)
            if d < self.params.door_clearance:
                return free, what
            free = theta
        return free, ""

    def _reach(self, X_WG: RigidTransform, q_grasp: np.ndarray, theta0: float) -> float:
        """How far round the hinge (θ, rad, at most the target) the grasp stays reachable, with
        the retreat from there reachable too."""
        p = self.params
        steps = max(1, int(np.ceil((self.target_angle - theta0) / p.arc_step)))
        thetas = np.linspace(theta0, self.target_angle, steps + 1)[1:]
        thetas = thetas[thetas <= self._free_swing + ANGLE_TOLERANCE]
        arc = self._chain(
            [self.angle.about_hinge(th - theta0) @ X_WG for th in thetas], q_grasp, thetas
        )
        # From the far end back: the first angle from which the gripper can also back away.
        for k in range(len(arc) - 1, -1, -1):
            if thetas[k] < OPEN_ANGLE:
                break
            turn = self.angle.about_hinge(thetas[k] - theta0)
            self.world.set_door(self.door, thetas[k])
            back = [
                self._retreat_pose(turn @ X_WG, turn @ self.blackboard.poses[self.door], d)
                for d in np.linspace(0.0, p.retreat_distance, p.retreat_checks + 1)[1:]
            ]
            if len(self._chain(back, arc[k])) == len(back):
                return float(thetas[k])
        return float(theta0)


__all__ = ["DOOR", "DoorParams", "OpenDoor", "STAGES"]
