"""Joint-space motions for the behaviours: the splines and their timing, IK knots along a
gripper path, the one walk along a path that checks its clearance, and the waypoint search that
gets the arm from one configuration to another.

Notation (monogram): W world, G the WSG's `body` frame; q is the iiwa's 7 joint angles and X_WG
the gripper's pose. The functions here take the planning world as an argument (a RobotModel,
or OpenDoor's DoorWorld): they plan, the world answers IK and distance queries.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.trajectories import PiecewisePolynomial

from manipulation.planning.geometry import Z_W, unit
from manipulation.planning.plan_data import MakeJointSpacePlan, PlanData

AT_HOME_TOLERANCE = 0.05  # rad, on every joint: within it the arm is at home

# Timing a plan (joint_plan).
MIN_SEGMENT_TIME = 1e-3  # s, the shortest segment between two knots
VELOCITY_SAMPLES = 200  # samples of a plan's velocity, checked against the limits
RETIMING_ROUNDS = 5  # times a plan is slowed down to meet the velocity limits
RETIMING_SLACK = 1.05  # each slowing goes this much beyond the violation
# Checking a plan (check_plan).
LIMIT_SAMPLES = 200  # samples of a plan checked against the joint limits
LIMIT_TOLERANCE = 1e-9  # rad past a joint limit still taken as on it
MIN_CHECKS = 5  # a plan's clearance is checked at more samples than this
# The waypoints of path_to.
PULL_IN_MIN_RADIUS = 0.2  # m from the base's axis: nearer, the gripper is not pulled in
SMOOTHING_ROUNDS = 3  # times an RRT-Connect path is made to follow its knots closer


@dataclasses.dataclass(frozen=True)
class MotionParams:
    """How the actions move the arm and the gripper, and how closely their plans are checked.

    `wsg_closed` is the command that closes the fingers: Drake's WSG controller pushes with
    200 N/m times the distance to it (capped by the force limit), so on an object w wide
    200 w N, well under the limit.
    """

    joint_speed: float = 0.6  # rad/s: the average speed of the largest joint move
    line_speed: float = 0.06  # m/s: the gripper's average speed on straight lines
    min_duration: float = 1.0  # s, of any motion
    velocity_margin: float = 0.8  # plans stay below this fraction of the velocity limits
    limit_margin: float = 0.002  # rad: every planned knot stays this far inside the limits
    path_step: float = 0.03  # rad: the largest joint change between two path checks
    line_step: float = 0.03  # m between IK knots on a straight gripper line
    path_clearance: float = 0.003  # m, robot to everything, along every commanded path
    held_clearance: float = -0.003  # m, the held object to everything (it starts in contact)
    ik_min_distance: float = 0.01  # m, robot to everything, at every IK knot (SolveGraspIK's)
    via_height: float = 0.12  # m: how far above the start or the goal a detour goes
    lift_height: float = 0.15  # m: a held object's lift, straight up off its support
    wsg_open: float = 0.100  # m: the command that opens the fingers
    wsg_closed: float = 0.0  # m: the command that closes them (see above)
    wsg_time: float = 1.0  # s for the fingers to open or close, the arm still
    stage_timeout: float = 5.0  # s past a plan's end before an unfinished stage fails
    reached_tolerance: float = 0.05  # rad: a stage is over once q is this close to its end


MOTION = MotionParams()  # the defaults


# --- Splines and their timing ------------------------------------------------------------------


def joint_spline(knots, times) -> PlanData:
    """A joint-space plan through `knots` at `times`, at rest at both ends, that never leaves
    the range of its knots between them (a shape-preserving cubic: a plain cubic spline
    overshoots, and a knot on a joint limit would then take the command past it)."""
    Q = np.column_stack([np.asarray(k, dtype=float) for k in knots])
    if Q.shape[1] == 2:
        return MakeJointSpacePlan(Q.T, times)  # a single cubic: at rest at both ends, monotone
    return PlanData.JointSpace(
        PiecewisePolynomial.CubicShapePreserving(
            np.asarray(times, dtype=float), Q, zero_end_point_derivatives=True
        )
    )


def joint_plan(
    knots, q_lower, q_upper, v_upper, line_lengths=None, params: MotionParams = MOTION
) -> PlanData:
    """A joint-space plan through `knots` (the first is where the arm is): each segment timed
    by its largest joint move at `joint_speed` (and, if given, its gripper line length at
    `line_speed`), at least `min_duration` in all, and slowed as needed to keep every joint
    below `velocity_margin` of its limit `v_upper`."""
    # IK puts knots on a joint limit when it must; the runner refuses any command past one,
    # so every knot is kept a hair inside (a millimetre or so at the gripper).
    knots = [
        np.clip(
            np.asarray(k, dtype=float), q_lower + params.limit_margin, q_upper - params.limit_margin
        )
        for k in knots
    ]
    if len(knots) == 1:
        knots = knots * 2
    dq = [np.max(np.abs(b - a)) for a, b in zip(knots[:-1], knots[1:], strict=False)]
    durations = [max(d / params.joint_speed, MIN_SEGMENT_TIME) for d in dq]
    if line_lengths is not None:
        durations = [
            max(t, length / params.line_speed)
            for t, length in zip(durations, line_lengths, strict=False)
        ]
    total = sum(durations)
    if total < params.min_duration:
        durations = [t * params.min_duration / total for t in durations]
    for _ in range(RETIMING_ROUNDS):
        times = np.concatenate([[0.0], np.cumsum(durations)])
        plan = joint_spline(knots, times)
        qdot = plan.q_traj.derivative(1).vector_values(np.linspace(0, times[-1], VELOCITY_SAMPLES))
        ratio = np.max(np.abs(qdot) / v_upper[:, None]) / params.velocity_margin
        if ratio <= 1.0:
            break
        durations = [t * ratio * RETIMING_SLACK for t in durations]
    return plan


def paced_joint_plan(
    knots, joint_speed: float, min_segment: float, min_duration: float
) -> PlanData:
    """A joint-space plan through `knots`, each segment timed by its largest joint move at
    `joint_speed` (rad/s) but at least `min_segment` (s), stretched to `min_duration` (s) in
    all: OpenDoor's approach, a cubic through knots its IK already keeps off the limits."""
    steps = [np.max(np.abs(b - a)) for a, b in zip(knots[:-1], knots[1:], strict=False)]
    times = np.concatenate([[0.0], np.cumsum([max(min_segment, d / joint_speed) for d in steps])])
    times *= max(1.0, min_duration / times[-1])
    return MakeJointSpacePlan(knots, times)


# --- Along a path --------------------------------------------------------------------------------


def clearances_along(q_of, samples, clearance):
    """(s, clearance(q_of(s))) for each s of `samples`, one at a time: the walk along a path
    (a plan's q(t), a straight joint segment) that every clearance check takes. `clearance` is
    the world's query at a configuration (RobotModel.clearance, DoorWorld.clearance); it
    sets the world's scratch context, so a caller that stops early leaves it at that sample."""
    for s in samples:
        yield s, clearance(q_of(s))


def first_collision(q_of, samples, clearance, robot_clearance: float, held_clearance: float):
    """The first (s, Clearance) along the path where the robot is closer than
    `robot_clearance` (m) to the environment or the held object closer than `held_clearance`;
    None when there is none."""
    for s, c in clearances_along(q_of, samples, clearance):
        if c.robot < robot_clearance or c.held < held_clearance:
            return s, c
    return None


def check_plan(
    plan: PlanData,
    clearance,
    q_lower,
    q_upper,
    *,
    robot_clearance: float,
    held_clearance: float,
    params: MotionParams = MOTION,
) -> str:
    """Why the commanded path of joint-space `plan` is unsafe ("" if it is not): a joint past
    its limits, or a sample (every `path_step` rad of joint motion) where
    first_collision finds the robot or the held object too close."""
    Q = plan.q_traj.vector_values(np.linspace(0.0, plan.duration(), LIMIT_SAMPLES))
    beyond = (Q < q_lower[:, None] - LIMIT_TOLERANCE) | (Q > q_upper[:, None] + LIMIT_TOLERANCE)
    if np.any(beyond):
        joint = int(np.argmax(np.any(beyond, axis=1)))
        return f"the path takes joint {joint + 1} past its limits"
    travel = np.sum(np.max(np.abs(np.diff(Q, axis=1)), axis=0))
    n = int(max(MIN_CHECKS, np.ceil(travel / params.path_step))) + 1
    found = first_collision(
        plan.q, np.linspace(0.0, plan.duration(), n), clearance, robot_clearance, held_clearance
    )
    if found is None:
        return ""
    t, c = found
    if c.robot < robot_clearance:
        return (
            f"the path comes within {1000 * c.robot:.1f} mm of a collision "
            f"({c.robot_pair}) at t = {t:.2f} s of {plan.duration():.2f} s"
        )
    return (
        f"the held object hits something on the way ({c.held_pair}, "
        f"{1000 * c.held:.1f} mm) at t = {t:.2f} s of {plan.duration():.2f} s"
    )


def straight_line(X_start: RigidTransform, X_end: RigidTransform, n: int):
    """The n gripper poses after X_start on the straight line to X_end, evenly spaced: the
    position interpolated, the orientation slerped."""
    for k in range(1, n + 1):
        s = k / n
        R = RotationMatrix(
            X_start.rotation().ToQuaternion().slerp(s, X_end.rotation().ToQuaternion())
        )
        yield RigidTransform(R, (1 - s) * X_start.translation() + s * X_end.translation())


def line_knots(q_start, poses, solve, accept=None):
    """Joint configurations that carry G through `poses` in turn (a line's, an arc's), each
    from `solve(k, X, q)` (an IkResult for pose k, seeded from q, the configuration before it);
    `accept(k, result, q)`, if given, may still refuse a solution by saying why.

    Returns (knots, failure): the configurations reached, after q_start; and None if every
    pose was, else (k, result, why) for the first that was not (why "" when the IK failed).
    """
    knots, q = [], np.asarray(q_start, dtype=float)
    for k, X in enumerate(poses):
        r = solve(k, X, q)
        if not r.success:
            return knots, (k, r, "")
        why = accept(k, r, q) if accept is not None else ""
        if why:
            return knots, (k, r, why)
        q = r.q
        knots.append(q)
    return knots, None


# --- From one configuration to another -----------------------------------------------------------


def moved(robot, q, offset_W, ignore: str | None = None):
    """The arm's configuration with the gripper moved by `offset_W` (m, in W), its
    orientation kept (IK seeded from q), or None."""
    X = robot.X_WG(q)
    X = RigidTransform(X.rotation(), X.translation() + np.asarray(offset_W, dtype=float))
    r = robot.solve_ik(X, q, ignore=ignore)
    return r.q if r.success else None


def path_to(
    robot, q, q_goal, *, ignore=(), held=None, via_home: bool = True, params: MotionParams = MOTION
):
    """A checked joint-space plan from q to q_goal on `robot` (a RobotModel, its scratch
    world set): straight in joint space if that is clear; else through waypoints (each one IK
    from the configuration it starts from), tried in this order: above the goal; above the
    start, then above the goal; above the start; the gripper pulled in towards the robot's
    base, then above the goal; home; pulled in, then home; above the start, then home; and
    last a path found by RRT-Connect. Returns (plan, "") or (None, why the straight path is
    not clear)."""
    q, q_goal = np.asarray(q, dtype=float), np.asarray(q_goal, dtype=float)
    plan = robot.joint_plan([q, q_goal], params=params)
    why = robot.check_plan(plan, ignore=ignore, held=held, params=params)
    if not why:
        return plan, ""
    skip = None if held is None else held[0]
    cache = {}

    def via(name):
        if name not in cache:
            if name == "above goal":
                cache[name] = moved(robot, q_goal, params.via_height * Z_W, skip)
            elif name == "above start":
                cache[name] = moved(robot, q, params.via_height * Z_W, skip)
            elif name == "pulled in":
                p = robot.X_WG(q).translation()
                radial = np.array([p[0], p[1], 0.0])
                cache[name] = (
                    moved(robot, q, -params.via_height * unit(radial), skip)
                    if (np.linalg.norm(radial) > PULL_IN_MIN_RADIUS)
                    else None
                )
            else:
                away = np.max(np.abs(q - robot.q_home)) > AT_HOME_TOLERANCE
                cache[name] = robot.q_home if via_home and away else None
        return cache[name]

    for names in (
        ["above goal"],
        ["above start", "above goal"],
        ["above start"],
        ["pulled in", "above goal"],
        ["home"],
        ["pulled in", "home"],
        ["above start", "home"],
    ):
        knots = [via(n) for n in names]
        if any(k is None for k in knots):
            continue
        plan = robot.joint_plan([q, *knots, q_goal], params=params)
        if not robot.check_plan(plan, ignore=ignore, held=held, params=params):
            return plan, ""
    return _sampled_path(robot, q, q_goal, why, ignore, held, params)


def _sampled_path(robot, q, q_goal, why, ignore, held, params):
    """path_to's last resort: RRT-Connect's knots, the smooth plan through them checked again,
    and made to follow the knots' straight segments more closely if it strays."""
    knots = robot.rrt_connect(q, q_goal, ignore=ignore, held=held, params=params)
    if knots is None:
        return None, why + "; and RRT-Connect found no way round"
    for _ in range(SMOOTHING_ROUNDS):
        plan = robot.joint_plan(knots, params=params)
        if not robot.check_plan(plan, ignore=ignore, held=held, params=params):
            return plan, ""
        knots = [
            k for a, b in zip(knots[:-1], knots[1:], strict=False) for k in (a, (a + b) / 2)
        ] + [knots[-1]]
    return None, why + "; and the smoothed RRT-Connect path is not clear either"


__all__ = [
    "AT_HOME_TOLERANCE",
    "MOTION",
    "MotionParams",
    "check_plan",
    "clearances_along",
    "first_collision",
    "joint_plan",
    "joint_spline",
    "line_knots",
    "moved",
    "paced_joint_plan",
    "path_to",
    "straight_line",
]
