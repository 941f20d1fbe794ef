"""PlanData (thesis 5.2): one plan for the iiwa, in joint space or in task space, with an identity.

A joint-space plan is a 7-d PiecewisePolynomial q(t) of the iiwa's joint positions. A task-space
plan is the pose X_WG(t) of the gripper frame G in the world W: a 3-d PiecewisePolynomial for
its position p_WG(t) and a PiecewiseQuaternionSlerp for its orientation R_WG(t). Trajectory time
is relative: t = 0 is the moment the plan reaches the RobotPlanRunner.

Every PlanData gets a fresh `plan_id` when it is built, so a receiver can tell a new plan from
the one it is already running even when the two are equal (the thesis's PlanData had no
identity, and a repeated plan never restarted). A PlanData never changes after construction:
it keeps its own copies of the trajectories and hands out copies.
"""

from __future__ import annotations

import enum
import itertools
import threading

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial, PiecewiseQuaternionSlerp

NUM_IIWA_JOINTS = 7
# The gripper frame G that task-space plans track unless told otherwise: the WSG's `body`.
DEFAULT_GRIPPER_MODEL_INSTANCE = "wsg"
DEFAULT_GRIPPER_FRAME = "body"

# Process-wide, so that two plans built anywhere in one process never share an identity.
_plan_ids = itertools.count(1)
_plan_ids_lock = threading.Lock()


def _next_plan_id() -> int:
    with _plan_ids_lock:
        return next(_plan_ids)


class PlanType(enum.Enum):
    kNoPlan = "no plan"
    kJointSpace = "joint space"
    kTaskSpace = "task space"


def _sample_times(traj, n_per_segment: int = 4) -> np.ndarray:
    """The breaks and a few points inside each segment: where a bad coefficient would show."""
    breaks = np.asarray(traj.get_segment_times())
    inner = [
        breaks[:-1] + (breaks[1:] - breaks[:-1]) * k / n_per_segment
        for k in range(1, n_per_segment)
    ]
    return np.sort(np.concatenate([breaks, *inner]))


def _check_polynomial(name: str, traj, rows: int) -> PiecewisePolynomial:
    if not isinstance(traj, PiecewisePolynomial):
        raise TypeError(f"{name} must be a pydrake PiecewisePolynomial, got {type(traj).__name__}")
    if traj.rows() != rows or traj.cols() != 1:
        raise ValueError(
            f"{name} must be a {rows}-d column trajectory ({rows} x 1), got "
            f"{traj.rows()} x {traj.cols()}"
        )
    if traj.get_number_of_segments() < 1 or not traj.end_time() > traj.start_time():
        raise ValueError(
            f"{name} must span a positive duration; it runs from "
            f"{traj.start_time()} to {traj.end_time()} s"
        )
    values = traj.vector_values(_sample_times(traj))
    if not np.all(np.isfinite(values)):
        bad = _sample_times(traj)[~np.all(np.isfinite(values), axis=0)]
        raise ValueError(f"{name} is not finite (NaN or inf) at t = {bad[0]:g} s; check its knots")
    copy = traj.Clone()
    # Plans run on relative time: a trajectory that starts at t0 is moved to start at 0.
    copy.shiftRight(-copy.start_time())
    return copy


def _check_slerp(name: str, traj, start_time: float) -> PiecewiseQuaternionSlerp:
    if not isinstance(traj, PiecewiseQuaternionSlerp):
        raise TypeError(
            f"{name} must be a pydrake PiecewiseQuaternionSlerp, got {type(traj).__name__}"
        )
    breaks = list(traj.get_segment_times())
    if len(breaks) < 2:
        raise ValueError(f"{name} is empty; it needs at least two knots")
    quaternions = [traj.orientation(t) for t in breaks]
    if not all(np.all(np.isfinite(q.wxyz())) for q in quaternions):
        raise ValueError(f"{name} is not finite (NaN or inf); check its knot orientations")
    # PiecewiseQuaternionSlerp cannot shift in time; rebuild it on shifted breaks instead (the
    # same knots, so the same slerp between them).
    return PiecewiseQuaternionSlerp([t - start_time for t in breaks], quaternions)


class PlanData:
    """A plan for the iiwa: joint space, task space, or "no plan" (build with `JointSpace`,
    `TaskSpace` or `NoPlan`).

    - `plan_id` (int): unique in this process, fresh for every construction.
    - `plan_type` (PlanType): kJointSpace, kTaskSpace or kNoPlan.
    - `duration()` (s): the plan runs over t in [0, duration()].
    - joint space: `q_traj` (a copy of the 7-d PiecewisePolynomial) and `q(t)`.
    - task space: `p_traj` (a copy of the 3-d PiecewisePolynomial p_WG), `R_traj` (a copy of
      the PiecewiseQuaternionSlerp R_WG), `X_WG(t)`, and the gripper frame G by name:
      `gripper_model_instance` and `gripper_frame` (default: the WSG's `body` frame).

    Equality is identity: two plans built from the same trajectory are different plans.
    """

    __slots__ = (
        "_plan_id",
        "_plan_type",
        "_q_traj",
        "_p_traj",
        "_R_traj",
        "_gripper_model_instance",
        "_gripper_frame",
        "_frozen",
    )

    def __init__(
        self,
        *,
        _plan_type=PlanType.kNoPlan,
        _q_traj=None,
        _p_traj=None,
        _R_traj=None,
        _gripper_model_instance=None,
        _gripper_frame=None,
    ):
        """Use the named constructors; this one trusts its (already checked) arguments."""
        set_ = object.__setattr__
        set_(self, "_plan_id", _next_plan_id())
        set_(self, "_plan_type", _plan_type)
        set_(self, "_q_traj", _q_traj)
        set_(self, "_p_traj", _p_traj)
        set_(self, "_R_traj", _R_traj)
        set_(self, "_gripper_model_instance", _gripper_model_instance)
        set_(self, "_gripper_frame", _gripper_frame)
        set_(self, "_frozen", True)

    # --- Construction ---------------------------------------------------------------------

    @classmethod
    def JointSpace(cls, q_traj: PiecewisePolynomial) -> PlanData:
        """A joint-space plan from a 7-d PiecewisePolynomial q(t) (rad). A trajectory that does
        not start at t = 0 is shifted to start there."""
        return cls(
            _plan_type=PlanType.kJointSpace,
            _q_traj=_check_polynomial("q_traj", q_traj, NUM_IIWA_JOINTS),
        )

    @classmethod
    def TaskSpace(
        cls,
        p_traj: PiecewisePolynomial,
        R_traj: PiecewiseQuaternionSlerp,
        gripper_frame: str = DEFAULT_GRIPPER_FRAME,
        gripper_model_instance: str = DEFAULT_GRIPPER_MODEL_INSTANCE,
    ) -> PlanData:
        """A task-space plan for the gripper frame G: its position p_WG(t) (m, a 3-d
        PiecewisePolynomial) and orientation R_WG(t) (a PiecewiseQuaternionSlerp), both over
        the same time span (shifted together to start at t = 0)."""
        if not isinstance(R_traj, PiecewiseQuaternionSlerp):
            raise TypeError(
                f"R_traj must be a pydrake PiecewiseQuaternionSlerp, got {type(R_traj).__name__}"
            )
        if isinstance(p_traj, PiecewisePolynomial):
            span_p = (p_traj.start_time(), p_traj.end_time())
            span_R = (R_traj.start_time(), R_traj.end_time())
            if not np.allclose(span_p, span_R, atol=1e-9):
                raise ValueError(
                    f"p_traj runs over {span_p} s but R_traj over {span_R} s; "
                    "give both the same start and end times"
                )
        start_time = p_traj.start_time() if isinstance(p_traj, PiecewisePolynomial) else 0.0
        p = _check_polynomial("p_traj", p_traj, 3)
        R = _check_slerp("R_traj", R_traj, start_time)
        if not (isinstance(gripper_frame, str) and isinstance(gripper_model_instance, str)):
            raise TypeError("gripper_frame and gripper_model_instance are names (str)")
        return cls(
            _plan_type=PlanType.kTaskSpace,
            _p_traj=p,
            _R_traj=R,
            _gripper_model_instance=gripper_model_instance,
            _gripper_frame=gripper_frame,
        )

    @classmethod
    def NoPlan(cls) -> PlanData:
        """The "no plan" value: a runner that receives it stops and holds its last command."""
        return cls()

    # --- Reading ----------------------------------------------------------------------------

    @property
    def plan_id(self) -> int:
        return self._plan_id

    @property
    def plan_type(self) -> PlanType:
        return self._plan_type

    def duration(self) -> float:
        if self._plan_type is PlanType.kJointSpace:
            return self._q_traj.end_time()
        if self._plan_type is PlanType.kTaskSpace:
            return self._p_traj.end_time()
        return 0.0

    def _require(self, plan_type: PlanType, what: str):
        if self._plan_type is not plan_type:
            raise ValueError(
                f"{what} belongs to a {plan_type.value} plan; this plan "
                f"(id {self._plan_id}) is {self._plan_type.value}"
            )

    @property
    def q_traj(self) -> PiecewisePolynomial:
        self._require(PlanType.kJointSpace, "q_traj")
        return self._q_traj.Clone()

    @property
    def p_traj(self) -> PiecewisePolynomial:
        self._require(PlanType.kTaskSpace, "p_traj")
        return self._p_traj.Clone()

    @property
    def R_traj(self) -> PiecewiseQuaternionSlerp:
        self._require(PlanType.kTaskSpace, "R_traj")
        return self._R_traj.Clone()

    @property
    def gripper_frame(self) -> str | None:
        return self._gripper_frame

    @property
    def gripper_model_instance(self) -> str | None:
        return self._gripper_model_instance

    def q(self, t: float) -> np.ndarray:
        """q(t) (rad) of a joint-space plan; t is clamped to [0, duration()]."""
        self._require(PlanType.kJointSpace, "q(t)")
        return self._q_traj.value(float(np.clip(t, 0.0, self.duration())))[:, 0]

    def X_WG(self, t: float) -> RigidTransform:
        """X_WG(t) of a task-space plan; t is clamped to [0, duration()]."""
        self._require(PlanType.kTaskSpace, "X_WG(t)")
        t = float(np.clip(t, 0.0, self.duration()))
        return RigidTransform(
            RotationMatrix(self._R_traj.orientation(t)), self._p_traj.value(t)[:, 0]
        )

    # --- Immutability and identity ----------------------------------------------------------

    def __setattr__(self, name, value):
        raise AttributeError("PlanData is immutable; build a new plan instead")

    def __delattr__(self, name):
        raise AttributeError("PlanData is immutable")

    # Drake copies abstract values (port values, state) with deepcopy; an immutable plan can be
    # shared, and sharing keeps its plan_id.
    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):
        raise TypeError(
            "PlanData is not picklable: an unpickled copy could not keep its process-wide identity"
        )

    def __repr__(self):
        if self._plan_type is PlanType.kNoPlan:
            return f"PlanData(no plan, id={self._plan_id})"
        return (
            f"PlanData({self._plan_type.value}, id={self._plan_id}, "
            f"duration={self.duration():.3g} s)"
        )


def _as_times(times, n: int) -> np.ndarray:
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or len(times) != n:
        raise ValueError(f"times must hold one time per knot ({n}), got shape {times.shape}")
    if n < 2:
        raise ValueError("a plan needs at least two knots (a start and an end)")
    if not np.all(np.isfinite(times)) or not np.all(np.diff(times) > 0):
        raise ValueError(f"times must be finite and strictly increasing, got {times}")
    return times


def MakeJointSpacePlan(q_knots, times, interpolation: str = "cubic") -> PlanData:
    """A joint-space plan through `q_knots` (a sequence of N configurations of 7 joints, shape
    (N, 7)) at `times` (N, s; shifted to start at 0). `interpolation` is "cubic" (continuous
    acceleration, zero velocity at both ends) or "linear" (first-order hold)."""
    Q = np.asarray(q_knots, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != NUM_IIWA_JOINTS:
        hint = " (pass q_knots.T: one row per knot)" if Q.ndim == 2 and Q.shape[0] == 7 else ""
        raise ValueError(
            f"q_knots must be N configurations of {NUM_IIWA_JOINTS} joints, shape "
            f"(N, {NUM_IIWA_JOINTS}); got {Q.shape}{hint}"
        )
    times = _as_times(times, Q.shape[0])
    if not np.all(np.isfinite(Q)):
        raise ValueError(f"q_knots contain NaN or inf (knot {np.argwhere(~np.isfinite(Q))[0, 0]})")
    if interpolation == "cubic":
        zero = np.zeros((NUM_IIWA_JOINTS, 1))
        q_traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, Q.T, zero, zero)
    elif interpolation == "linear":
        q_traj = PiecewisePolynomial.FirstOrderHold(times, Q.T)
    else:
        raise ValueError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
    return PlanData.JointSpace(q_traj)


def MakeTaskSpacePlan(
    X_WG_knots,
    times,
    interpolation: str = "cubic",
    gripper_frame: str = DEFAULT_GRIPPER_FRAME,
    gripper_model_instance: str = DEFAULT_GRIPPER_MODEL_INSTANCE,
) -> PlanData:
    """A task-space plan through the gripper poses `X_WG_knots` (N RigidTransforms) at `times`
    (N, s). The position is "cubic" (zero velocity at both ends) or "linear"; the orientation is
    slerped between the knots."""
    knots = list(X_WG_knots)
    if not all(isinstance(X, RigidTransform) for X in knots):
        raise TypeError("X_WG_knots must be a sequence of pydrake RigidTransforms")
    times = _as_times(times, len(knots))
    P = np.column_stack([X.translation() for X in knots])
    if not np.all(np.isfinite(P)) or not all(
        np.all(np.isfinite(X.rotation().matrix())) for X in knots
    ):
        raise ValueError("X_WG_knots contain NaN or inf")
    if interpolation == "cubic":
        zero = np.zeros((3, 1))
        p_traj = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, P, zero, zero)
    elif interpolation == "linear":
        p_traj = PiecewisePolynomial.FirstOrderHold(times, P)
    else:
        raise ValueError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
    R_traj = PiecewiseQuaternionSlerp(list(times), [X.rotation().ToQuaternion() for X in knots])
    return PlanData.TaskSpace(p_traj, R_traj, gripper_frame, gripper_model_instance)


__all__ = ["MakeJointSpacePlan", "MakeTaskSpacePlan", "PlanData", "PlanType"]
