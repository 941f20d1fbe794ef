"""RobotPlanRunner (thesis 5.2.1): turns one PlanData at a time into the iiwa's commands.

A joint-space plan is played as it stands (the iiwa's own controller is a joint-space feedback
controller, so the command is simply q(t)); a task-space plan X_WG(t) is followed with Drake's
differential inverse kinematics, integrated into a position command. The thesis ran only
joint-space plans; this runs both, and guards the robot against plans it should not follow:
a plan that starts far from where the arm is, leaves the joint limits or the joint velocity
limits, or is not finite is rejected and the arm holds still.

Notation (monogram): X_WG is the pose of the gripper frame G in the world W; q is the iiwa's
7 joint positions; t_plan = t - t_start is the plan's own time since it arrived.
"""

from __future__ import annotations

import dataclasses
import enum
import logging

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsStatus,
    DoDifferentialInverseKinematics,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex
from pydrake.systems.framework import LeafSystem

from manipulation.planning.plan_data import (
    DEFAULT_GRIPPER_FRAME,
    DEFAULT_GRIPPER_MODEL_INSTANCE,
    NUM_IIWA_JOINTS,
    PlanData,
    PlanType,
)

logger = logging.getLogger("manipulation.planning")

# A plan must start where the arm is commanded now, or where it stands still (blocked short
# of its command); farther than this from both it is stale or malformed.
MAX_START_JOINT_ERROR = 0.1  # rad, on any joint (joint-space plans)
MAX_START_POSITION_ERROR = 0.02  # m, of G's origin (task-space plans)
MAX_START_ROTATION_ERROR = 0.1  # rad, of G's orientation (task-space plans)
STILL_SPEED = 0.02  # rad/s: an arm slower than this on every joint stands still
# Slack on the limits for round-off in the knots (e.g. a knot placed exactly on a limit).
LIMIT_TOLERANCE = 1e-6


class PlanState(enum.Enum):
    kNoPlan = "no plan"  # holding the start-up position or the last command
    kRunning = "running"
    kFinished = "finished"  # past the plan's end: holding its last command
    kRejected = "rejected"  # never started (stale, outside limits, not finite, ...)
    kAborted = "aborted"  # started, then stopped (differential IK failed)


@dataclasses.dataclass(frozen=True)
class PlanStatus:
    """What the runner is doing: `state` (PlanState), the `plan_id` it concerns (None before
    any plan), the simulation time `start_time` (s) at which that plan started (None unless it
    started), and a `message` saying why (empty when there is nothing to say)."""

    state: PlanState = PlanState.kNoPlan
    plan_id: int | None = None
    start_time: float | None = None
    message: str = ""

    def __deepcopy__(self, memo):  # immutable: Drake's copies may share it
        return self


@dataclasses.dataclass(frozen=True)
class _Run:
    """The runner's bookkeeping (abstract state): whether the start-up position is latched
    (at initialization; `confirmed`: again at the first update), the plan being followed (None
    when holding), when it started, and the id of the last value read on `plan_data` (so a plan
    is judged once, on arrival)."""

    latched: bool = False
    confirmed: bool = False
    plan: PlanData | None = None
    start_time: float = 0.0
    last_seen: object = None

    def __deepcopy__(self, memo):
        return self


class RobotPlanRunner(LeafSystem):
    """Plays PlanData on the iiwa: joint-space plans directly, task-space plans through
    differential inverse kinematics.

    .. pydrake_system::

        name: RobotPlanRunner
        input_ports:
        - plan_data
        - iiwa_position_measured
        - iiwa_velocity_estimated
        - iiwa_torque_external
        output_ports:
        - iiwa_position_command
        - iiwa_torque_command
        - plan_status

    - `plan_data` (abstract, PlanData): the plan to follow. It may be left unconnected, or hold
      None or `PlanData.NoPlan()`: the arm then holds still. A value with a new `plan_id` is a
      new plan and starts at once, with its t = 0 at the update where it is first read, even
      when it equals the plan already running (then the plan restarts).
    - `iiwa_position_measured` (7, rad): latched at initialization and again at the first
      update as the command to hold before any plan arrives.
    - `iiwa_velocity_estimated` (7, rad/s): the current velocity handed to differential IK.
    - `iiwa_torque_external` (7, N m): read by no computation yet; it is on the interface
      because the hardware provides it (thesis fig. 5-4).
    - `iiwa_position_command` (7, rad): for the station's `iiwa_position`.
    - `iiwa_torque_command` (7, N m): zeros, for `iiwa_feedforward_torque` (the station's
      driver compensates gravity itself).
    - `plan_status` (abstract, PlanStatus): running, finished, rejected (and why), ...

    Every `control_period` the runner updates its command (discrete state):

    - joint space: q_cmd = q(t_plan), clamped to the plan's end;
    - task space: differential IK (Drake's `DoDifferentialInverseKinematics`, with the iiwa's
      joint position and velocity limits, time step `control_period`) finds the joint velocity
      v that moves G from its pose at q_cmd towards X_WG(t_plan), and q_cmd += v
      control_period. The pose is computed from the command, not the measurement, so the
      robot's own tracking lag does not feed back into the plan.

    After a plan's end, and whenever there is no plan, the command holds. A new plan is
    rejected, and the arm holds its current command, when it is not finite, leaves the joint
    position or velocity limits anywhere (joint space, checked every control period of the
    plan), names a frame the plant lacks, or starts farther than `max_start_joint_error` from
    the current command (joint space; `max_start_position_error` and
    `max_start_rotation_error` for G's pose in task space): such a plan is stale or malformed,
    and following it would make the arm jump. A plan may also start where the arm stands still
    (every joint slower than STILL_SPEED): held by contact, the arm stops short of its command,
    and a plan from where it is (away from what blocks it) would otherwise never be taken; the
    command then steps back to the arm, which is already there. If differential IK fails (no
    solution, or stuck at a singularity or a limit), the plan is aborted and the command
    holds. Rejections and aborts are logged as warnings on the logger "manipulation.planning".
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        control_period: float = 0.005,
        gripper_frame=None,
        *,
        model_instance=None,
        max_start_joint_error: float = MAX_START_JOINT_ERROR,
        max_start_position_error: float = MAX_START_POSITION_ERROR,
        max_start_rotation_error: float = MAX_START_ROTATION_ERROR,
    ):
        """`plant`: a finalized MultibodyPlant with the iiwa, e.g. `station.plant()` or a
        controller plant; only the iiwa's joints (`model_instance`, default the instance named
        "iiwa", else the plant's one 7-joint instance) and the gripper frame are used.
        `gripper_frame`: the frame that task-space plans naming the default gripper (the WSG's
        "body") mean, default that frame of `plant`; pass it for a plant without a "wsg"
        instance, e.g. a controller plant whose gripper is a welded payload body."""
        super().__init__()
        if not isinstance(plant, MultibodyPlant) or not plant.is_finalized():
            raise ValueError("plant must be a finalized MultibodyPlant")
        if not control_period > 0:
            raise ValueError(f"control_period must be positive (s), got {control_period}")
        self._plant = plant
        self._period = float(control_period)
        self._iiwa = self._find_iiwa(plant, model_instance)
        self._max_start_joint_error = float(max_start_joint_error)
        self._max_start_position_error = float(max_start_position_error)
        self._max_start_rotation_error = float(max_start_rotation_error)

        # Where the iiwa's positions and velocities sit in the plant's vectors.
        self._q_index = plant.GetPositionsFromArray(
            self._iiwa, np.arange(plant.num_positions(), dtype=float)
        ).astype(int)
        self._v_index = plant.GetVelocitiesFromArray(
            self._iiwa, np.arange(plant.num_velocities(), dtype=float)
        ).astype(int)
        self._q_lower = plant.GetPositionLowerLimits()[self._q_index]
        self._q_upper = plant.GetPositionUpperLimits()[self._q_index]
        self._v_lower = plant.GetVelocityLowerLimits()[self._v_index]
        self._v_upper = plant.GetVelocityUpperLimits()[self._v_index]

        if gripper_frame is None:
            gripper_frame = self._default_gripper_frame(plant)
        self._gripper_frame = gripper_frame  # may stay None: task-space plans are then rejected

        self._diff_ik_parameters = self._make_diff_ik_parameters()
        # A scratch context for kinematics (not state: it is overwritten before every use).
        self._plant_context = plant.CreateDefaultContext()

        self._plan_input = self.DeclareAbstractInputPort(
            "plan_data", AbstractValue.Make(PlanData.NoPlan())
        )
        self._q_measured = self.DeclareVectorInputPort("iiwa_position_measured", NUM_IIWA_JOINTS)
        self._v_estimated = self.DeclareVectorInputPort("iiwa_velocity_estimated", NUM_IIWA_JOINTS)
        self.DeclareVectorInputPort("iiwa_torque_external", NUM_IIWA_JOINTS)

        # Before the first update the command is the plant's default arm configuration (the
        # scenario's start in a station); the first update replaces it with the measurement.
        q_default = plant.GetDefaultPositions(self._iiwa)
        self._q_command = self.DeclareDiscreteState(q_default)
        self._run = self.DeclareAbstractState(AbstractValue.Make(_Run()))
        self._status = self.DeclareAbstractState(AbstractValue.Make(PlanStatus()))

        self.DeclareStateOutputPort("iiwa_position_command", self._q_command)
        self.DeclareVectorOutputPort(
            "iiwa_torque_command",
            NUM_IIWA_JOINTS,
            lambda context, output: output.SetFromVector(np.zeros(NUM_IIWA_JOINTS)),
            prerequisites_of_calc={self.nothing_ticket()},
        )
        self.DeclareStateOutputPort("plan_status", self._status)

        # The start-up position is latched at initialization and again at the first periodic
        # update (t = 0): Drake runs a diagram's initialization events on one context, so on
        # the hardware station the LCM status receiver may still hold its empty value (q = 0)
        # during the runner's, and the arm would be driven towards it. In simulation both
        # latches read the same measurement.
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._Update)

    # --- Construction helpers ---------------------------------------------------------------

    @staticmethod
    def _default_gripper_frame(plant):
        """The WSG's "body" frame of `plant`, or None where it has none."""
        if plant.HasFrameNamed(DEFAULT_GRIPPER_FRAME) and plant.HasModelInstanceNamed(
            DEFAULT_GRIPPER_MODEL_INSTANCE
        ):
            return plant.GetFrameByName(
                DEFAULT_GRIPPER_FRAME,
                plant.GetModelInstanceByName(DEFAULT_GRIPPER_MODEL_INSTANCE),
            )
        return None

    def _make_diff_ik_parameters(self):
        """Differential IK's parameters: one control period per step, the iiwa's joint
        position and velocity limits."""
        parameters = DifferentialInverseKinematicsParameters(NUM_IIWA_JOINTS, NUM_IIWA_JOINTS)
        parameters.set_time_step(self._period)
        parameters.set_joint_position_limits((self._q_lower, self._q_upper))
        parameters.set_joint_velocity_limits((self._v_lower, self._v_upper))
        return parameters

    @staticmethod
    def _find_iiwa(plant, model_instance):
        if model_instance is not None:
            if isinstance(model_instance, str):
                model_instance = plant.GetModelInstanceByName(model_instance)
        elif plant.HasModelInstanceNamed("iiwa"):
            model_instance = plant.GetModelInstanceByName("iiwa")
        else:
            candidates = [
                ModelInstanceIndex(i)
                for i in range(plant.num_model_instances())
                if plant.num_positions(ModelInstanceIndex(i)) == NUM_IIWA_JOINTS
            ]
            if len(candidates) != 1:
                raise ValueError(
                    "cannot tell which model instance is the iiwa: the plant has "
                    "no instance named 'iiwa'; pass model_instance="
                )
            model_instance = candidates[0]
        if plant.num_positions(model_instance) != NUM_IIWA_JOINTS:
            raise ValueError(
                f"model instance '{plant.GetModelInstanceName(model_instance)}' "
                f"has {plant.num_positions(model_instance)} positions, not 7"
            )
        return model_instance

    def control_period(self) -> float:
        return self._period

    # --- Events -----------------------------------------------------------------------------

    def _Initialize(self, context, state):
        self._Latch(context, state, context.get_abstract_state(self._run).get_value(), "latched")

    def _Latch(self, context, state, run: _Run, flag: str) -> _Run:
        q = np.asarray(self._q_measured.Eval(context), dtype=float).copy()
        if not np.all(np.isfinite(q)):
            # Nothing sane to hold yet: keep the default and try again at the next update.
            return run
        state.get_mutable_discrete_state(self._q_command).set_value(q)
        run = dataclasses.replace(run, **{"latched": True, flag: True})
        state.get_mutable_abstract_state(self._run).set_value(run)
        return run

    def _Update(self, context, state):
        t = context.get_time()
        run = context.get_abstract_state(self._run).get_value()
        status = context.get_abstract_state(self._status).get_value()
        if not run.confirmed and run.plan is None:
            run = self._Latch(context, state, run, "confirmed")
        q_cmd = np.array(state.get_mutable_discrete_state(self._q_command).get_value())

        value = self._plan_input.Eval(context) if self._plan_input.HasValue(context) else None
        seen = (
            value.plan_id
            if isinstance(value, PlanData)
            else (None if value is None else ("not a PlanData", type(value).__name__))
        )
        if seen != run.last_seen:
            run, status = self._Arrive(value, t, q_cmd, run, status, context)
            run = dataclasses.replace(run, last_seen=seen)

        if run.plan is not None and status.state is PlanState.kRunning:
            q_next, status = self._Step(run, t, q_cmd, context, status)
            if status.state is PlanState.kAborted:
                run = dataclasses.replace(run, plan=None)
            else:
                q_cmd = q_next
        state.get_mutable_discrete_state(self._q_command).set_value(q_cmd)
        state.get_mutable_abstract_state(self._run).set_value(run)
        state.get_mutable_abstract_state(self._status).set_value(status)

    def _Arrive(self, value, t, q_cmd, run, status, context):
        """A new value on `plan_data`: judge it once, and start it or hold."""
        if value is None or (isinstance(value, PlanData) and value.plan_type is PlanType.kNoPlan):
            message = "" if run.plan is None else f"plan {run.plan.plan_id} cleared"
            return (
                dataclasses.replace(run, plan=None),
                PlanStatus(PlanState.kNoPlan, getattr(value, "plan_id", None), None, message),
            )
        if not isinstance(value, PlanData):
            return self._Reject(
                run,
                None,
                t,
                f"plan_data must hold a PlanData (or None), got a {type(value).__name__}",
            )
        v = np.asarray(self._v_estimated.Eval(context), dtype=float)
        q = np.asarray(self._q_measured.Eval(context), dtype=float)
        still = (
            np.all(np.isfinite(v)) and np.all(np.abs(v) < STILL_SPEED) and np.all(np.isfinite(q))
        )
        reason = self._Check(value, q_cmd, q if still else None)
        if reason:
            return self._Reject(run, value.plan_id, t, reason)
        return (
            dataclasses.replace(run, plan=value, start_time=t),
            PlanStatus(PlanState.kRunning, value.plan_id, t, ""),
        )

    def _Reject(self, run, plan_id, t, reason):
        logger.warning(
            "RobotPlanRunner: t = %.3f s: rejected plan %s: %s; holding the current command",
            t,
            plan_id,
            reason,
        )
        return (
            dataclasses.replace(run, plan=None),
            PlanStatus(PlanState.kRejected, plan_id, None, reason),
        )

    def _Step(self, run, t, q_cmd, context, status):
        """The command for plan time t - start_time; (q_cmd, status)."""
        plan = run.plan
        t_plan = t - run.start_time
        finished = t_plan >= plan.duration()
        if plan.plan_type is PlanType.kJointSpace:
            q_next = plan.q(t_plan)
        else:
            q_next, failure = self._DiffIkStep(plan, t_plan, q_cmd, context)
            if failure:
                logger.warning(
                    "RobotPlanRunner: t = %.3f s: aborted plan %d at t_plan = %.3f "
                    "s: %s; holding the last command",
                    t,
                    plan.plan_id,
                    t_plan,
                    failure,
                )
                return q_cmd, dataclasses.replace(status, state=PlanState.kAborted, message=failure)
        if finished:
            status = dataclasses.replace(status, state=PlanState.kFinished)
        return q_next, status

    # --- Checks and kinematics --------------------------------------------------------------

    def _Check(self, plan: PlanData, q_cmd: np.ndarray, q_still=None) -> str:
        """Why `plan` must not run from q_cmd, or "" if it may; it may also start at `q_still`
        (where the arm stands still, or None)."""
        starts = [q_cmd] if q_still is None else [q_cmd, q_still]
        if plan.plan_type is PlanType.kJointSpace:
            q_traj = plan.q_traj
            # Every command the plan would produce: one per control period, and the knots.
            times = np.union1d(
                np.arange(0.0, plan.duration(), self._period), q_traj.get_segment_times()
            )
            Q = q_traj.vector_values(times)
            if not np.all(np.isfinite(Q)):
                return "the plan is not finite (NaN or inf)"
            for i in range(NUM_IIWA_JOINTS):
                low = Q[i] < self._q_lower[i] - LIMIT_TOLERANCE
                high = Q[i] > self._q_upper[i] + LIMIT_TOLERANCE
                if np.any(low | high):
                    k = np.argmax(low | high)
                    return (
                        f"joint {i + 1} leaves its limits [{self._q_lower[i]:.3f}, "
                        f"{self._q_upper[i]:.3f}] rad: {Q[i, k]:.3f} at t = {times[k]:.3f} s"
                    )
            # Velocity between consecutive commands: this also catches jumps (a zero-order
            # hold's steps) that the trajectory's derivative would not show. The 1e-9 rad of
            # slack is for round-off where a knot falls just beside a sample.
            dt = np.diff(times)
            dQ = np.diff(Q, axis=1)
            for i in range(NUM_IIWA_JOINTS):
                too_fast = (dQ[i] < self._v_lower[i] * dt * (1 + LIMIT_TOLERANCE) - 1e-9) | (
                    dQ[i] > self._v_upper[i] * dt * (1 + LIMIT_TOLERANCE) + 1e-9
                )
                if np.any(too_fast):
                    k = np.argmax(too_fast)
                    return (
                        f"joint {i + 1} exceeds its velocity limit {self._v_upper[i]:.3f} "
                        f"rad/s: {dQ[i, k] / dt[k]:.3f} rad/s near t = {times[k]:.3f} s; "
                        "slow the plan down"
                    )
            errors = [np.abs(Q[:, 0] - q) for q in starts]
            if min(np.max(e) for e in errors) > self._max_start_joint_error:
                error = errors[0]  # the message gives the error from the command
                i = int(np.argmax(error))
                return (
                    f"stale or malformed: its first knot is {error[i]:.3f} rad from the "
                    f"current command on joint {i + 1} (at most "
                    f"{self._max_start_joint_error} rad); start the plan where the arm is"
                )
            return ""

        frame = self._ResolveFrame(plan)
        if isinstance(frame, str):
            return frame
        X_WG_start = plan.X_WG(0.0)
        if not (np.all(np.isfinite(X_WG_start.GetAsMatrix4()))):
            return "the plan is not finite (NaN or inf)"

        def off(q):  # (m, rad) of the plan's first pose from G's pose at q
            X_WG_now = self._Pose(q, frame)
            return (
                np.linalg.norm(X_WG_start.translation() - X_WG_now.translation()),
                (X_WG_now.rotation().inverse() @ X_WG_start.rotation()).ToAngleAxis().angle(),
            )

        if not any(
            d <= self._max_start_position_error and a <= self._max_start_rotation_error
            for d, a in map(off, starts)
        ):
            distance, angle = off(q_cmd)
            return (
                f"stale or malformed: its first pose is {1000 * distance:.1f} mm and "
                f"{angle:.3f} rad from the gripper's commanded pose (at most "
                f"{1000 * self._max_start_position_error:.0f} mm and "
                f"{self._max_start_rotation_error} rad); start the plan where the "
                "gripper is"
            )
        return ""

    def _ResolveFrame(self, plan: PlanData):
        """The plant frame a task-space plan tracks, or a reason why there is none."""
        default = (
            plan.gripper_model_instance == DEFAULT_GRIPPER_MODEL_INSTANCE
            and plan.gripper_frame == DEFAULT_GRIPPER_FRAME
        )
        if default and self._gripper_frame is not None:
            return self._gripper_frame
        plant = self._plant
        if plant.HasModelInstanceNamed(plan.gripper_model_instance) and plant.HasFrameNamed(
            plan.gripper_frame, plant.GetModelInstanceByName(plan.gripper_model_instance)
        ):
            return plant.GetFrameByName(
                plan.gripper_frame, plant.GetModelInstanceByName(plan.gripper_model_instance)
            )
        return (
            f"the plan tracks frame '{plan.gripper_frame}' of model instance "
            f"'{plan.gripper_model_instance}', which the runner's plant does not have"
        )

    def _SetArm(self, q: np.ndarray, v: np.ndarray | None = None):
        self._plant.SetPositions(self._plant_context, self._iiwa, q)
        if v is not None:
            self._plant.SetVelocities(self._plant_context, self._iiwa, v)

    def _Pose(self, q: np.ndarray, frame) -> RigidTransform:
        self._SetArm(q)
        return frame.CalcPoseInWorld(self._plant_context)

    def _DiffIkStep(self, plan, t_plan, q_cmd, context):
        """One differential IK step from q_cmd towards X_WG(t_plan); (q_next, failure)."""
        frame = self._ResolveFrame(plan)
        v_now = np.asarray(self._v_estimated.Eval(context), dtype=float)
        self._SetArm(q_cmd, v_now)
        X_WG = frame.CalcPoseInWorld(self._plant_context)
        X_WG_desired = plan.X_WG(t_plan)
        # The spatial velocity that would bring G to X_WG_desired in one control period.
        w = (X_WG_desired.rotation() @ X_WG.rotation().inverse()).ToAngleAxis()
        V_WG = (
            np.concatenate([w.axis() * w.angle(), X_WG_desired.translation() - X_WG.translation()])
            / self._period
        )
        J_WG = self._plant.CalcJacobianSpatialVelocity(
            self._plant_context,
            JacobianWrtVariable.kV,
            frame,
            np.zeros(3),
            self._plant.world_frame(),
            self._plant.world_frame(),
        )[:, self._v_index]
        result = DoDifferentialInverseKinematics(q_cmd, v_now, V_WG, J_WG, self._diff_ik_parameters)
        if result.status != DifferentialInverseKinematicsStatus.kSolutionFound:
            why = {
                DifferentialInverseKinematicsStatus.kNoSolutionFound: "no solution",
                DifferentialInverseKinematicsStatus.kStuck: (
                    "stuck (near a singularity or a joint limit)"
                ),
            }.get(result.status, str(result.status))
            return q_cmd, f"differential IK failed: {why}"
        v = np.asarray(result.joint_velocities, dtype=float).reshape(-1)
        if not np.all(np.isfinite(v)):
            return q_cmd, "differential IK returned a non-finite velocity"
        return q_cmd + v * self._period, ""


__all__ = ["PlanState", "PlanStatus", "RobotPlanRunner"]
