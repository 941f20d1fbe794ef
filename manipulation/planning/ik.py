"""Inverse kinematics for picking (thesis 5.1, PickDrake): Drake's InverseKinematics for the
iiwa on the station plant.

G is the WSG's `body` frame: +x finger travel, +y approach (palm to fingertips), +z finger width
(docs/facts.md 2d). `SolveGraspIK` finds iiwa joint angles that put G at a gripper pose X_WG
(position and orientation within tolerance, inside the joint limits, every robot link at least
`min_distance` from the table, the cabinet and the other objects, by `ik_clearance`'s
distances); `SolvePickIK` does pregrasp, grasp and lift in one call. The grasp poses are
`grasp_poses`' (the grasp rule: `grasp_candidates`), whose names this module re-exports.

`SolvePickIK` tries the grasp candidates in the rule's order and returns the first with all
three stages feasible. In the cabinet the top grasp of an object on a shelf fails (the wrist
would hit the shelf above) and a side grasp succeeds.
"""

from __future__ import annotations

import difflib
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.solvers import (
    IpoptSolver,
    MinimumValueLowerBoundConstraint,
    SnoptSolver,
    SolverOptions,
)
from pydrake.systems.framework import Diagram

from manipulation.planning.grasp_poses import (
    GRASP_MARGIN,
    MAX_GRASP_WIDTH,
    PALM_CLEARANCE,
    PAST_CENTRE,
    SUPPORT_CLEARANCE,
    WRIST_RADIUS,
    grasp_candidates,
    grasp_pose_for_object,
    lift_pose,
    pregrasp_pose,
)
from manipulation.planning.ik_clearance import (
    GRIPPER_FRAME,
    IIWA,
    WSG,
    _Clearance,
    _iiwa_position_indices,
)

# Pairs farther apart than min_distance + this do not enter the clearance constraint.
INFLUENCE_OFFSET = 0.01

# Cost weights: (1 mm)^2 of position error costs as much as 1 rad^2 of arm motion, so the
# solution sits on the goal, not on the edge of its tolerance box. (Much larger weights make
# the problem stiff, and SNOPT then runs out of iterations from ordinary seeds.)
POSITION_COST = 1e3  # per m^2
ORIENTATION_COST = 1e2  # times (1 - cos(angle))
SEED_COST = 1e-3  # per rad^2, on the iiwa's joints


@dataclass
class IkResult:
    """The outcome of SolveGraspIK. `q` is the iiwa's 7 joint angles (None on failure);
    `message` says what was achieved or which constraints are violated and by how much. The
    residuals are those of `q` (or of the solver's best attempt), checked by forward
    kinematics and SceneGraph after the solve."""

    success: bool
    q: np.ndarray | None
    message: str
    position_error: float = np.nan  # m
    orientation_error_deg: float = np.nan
    clearance: float = np.nan  # smallest robot-to-environment distance, m
    closest_pair: str = ""  # the geometries at that distance
    solve_time: float = 0.0  # s
    solver: str = ""


@dataclass
class PickIkResult:
    """The outcome of SolvePickIK: the iiwa's configurations at pregrasp, grasp and lift, the
    gripper poses they reach, and on failure the stage that failed (`stage`) and why."""

    success: bool
    q_pregrasp: np.ndarray | None
    q_grasp: np.ndarray | None
    q_lift: np.ndarray | None
    message: str
    X_WG: dict = field(default_factory=dict)  # stage name -> RigidTransform
    stage: str | None = None  # the failing stage, or None
    results: dict = field(default_factory=dict)  # stage name -> IkResult


def _find_plant(system) -> MultibodyPlant:
    if isinstance(system, MultibodyPlant):
        return system
    if isinstance(system, Diagram):
        plants = [s for s in system.GetSystems() if isinstance(s, MultibodyPlant)]
        if len(plants) == 1:
            return plants[0]
    raise TypeError(
        f"expected the station's MultibodyPlant or a Diagram with one MultibodyPlant "
        f"(e.g. the ManipulationStation); got {type(system).__name__}"
    )


def _scratch_context(plant_or_diagram, plant_context):
    """(plant, its context, a keep-alive root context or None). The minimum-distance constraint
    queries SceneGraph through the plant's geometry input port, so the context must belong to
    a Diagram context that holds the SceneGraph too."""
    plant = _find_plant(plant_or_diagram)
    if plant_context is not None:
        return plant, plant_context, None
    if not isinstance(plant_or_diagram, Diagram):
        raise ValueError(
            "SolveGraspIK needs the plant's SceneGraph for its collision constraint: pass "
            "plant_context=plant.GetMyMutableContextFromRoot(station.CreateDefaultContext()) "
            "(with the objects and doors where they are), or pass the station instead of its "
            "plant to use the default configuration"
        )
    root = plant_or_diagram.CreateDefaultContext()
    return plant, plant.GetMyMutableContextFromRoot(root), root


def _model_instance(plant, which) -> ModelInstanceIndex:
    if isinstance(which, ModelInstanceIndex):
        return which
    if not plant.HasModelInstanceNamed(which):
        names = [
            plant.GetModelInstanceName(ModelInstanceIndex(i))
            for i in range(plant.num_model_instances())
        ]
        close = difflib.get_close_matches(str(which), names, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ValueError(
            f"ignore_object: the plant has no model instance '{which}'{hint}; it has {names}"
        )
    return plant.GetModelInstanceByName(which)


def _solver():
    """SNOPT when the wheel has it (it does on PyPI), else IPOPT."""
    snopt = SnoptSolver()
    if snopt.available() and snopt.enabled():
        options = SolverOptions()
        # An infeasible goal should fail in well under a second, not iterate on.
        options.SetOption(SnoptSolver.id(), "Major iterations limit", 100)
        return snopt, options
    options = SolverOptions()
    options.SetOption(IpoptSolver.id(), "max_iter", 500)
    return IpoptSolver(), options


def _describe_pose(X: RigidTransform) -> str:
    p = X.translation()
    rpy = np.degrees(RollPitchYaw(X.rotation()).vector())
    return (
        f"p_WG = ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, "
        f"rpy = ({rpy[0]:.1f}, {rpy[1]:.1f}, {rpy[2]:.1f}) deg"
    )


def _reach(plant, context):
    """(p_W of the iiwa's shoulder, the farthest the WSG body origin gets from it): at q = 0 the
    arm is straight, and the shoulder is where the first two joint axes meet (link 2's
    origin)."""
    iiwa = plant.GetModelInstanceByName(IIWA)
    q = plant.GetPositions(context, iiwa)
    plant.SetPositions(context, iiwa, np.zeros(7))
    p_shoulder = plant.EvalBodyPoseInWorld(
        context, plant.GetBodyByName("iiwa_link_2", iiwa)
    ).translation()
    G = plant.GetFrameByName(GRIPPER_FRAME, plant.GetModelInstanceByName(WSG))
    p_G = plant.CalcPointsPositions(context, G, np.zeros(3), plant.world_frame()).reshape(-1)
    plant.SetPositions(context, iiwa, q)
    return p_shoulder, float(np.linalg.norm(p_G - p_shoulder))


def SolveGraspIK(
    plant,
    X_WG_desired: RigidTransform,
    q_seed,
    *,
    position_tolerance=1e-3,
    orientation_tolerance_deg=1.0,
    min_distance=0.01,
    ignore_object=None,
    plant_context=None,
) -> IkResult:
    """Joint angles of the iiwa that put the WSG's body frame G at X_WG_desired.

    Drake's InverseKinematics on the station plant, with only the iiwa's 7 joints free (the
    fingers, the cabinet doors and the objects stay where `plant_context` has them):
    G's origin within `position_tolerance` (m, Euclidean) of the goal and its orientation within
    `orientation_tolerance_deg`; the joint limits; every iiwa and WSG link at least
    `min_distance` (m) from the table, the cabinet and every object except `ignore_object` (a
    model instance name or index: the object being grasped, which the fingers must reach);
    a cost pulling towards `q_seed` (the current configuration), which is also the initial
    guess. The result is checked afterwards by forward kinematics and SceneGraph distances.

    `min_distance=None` drops the clearance constraint.

    `plant` is the station's MultibodyPlant (with `plant_context`, a context of it inside a
    Diagram context that holds its SceneGraph), or the station Diagram itself (then its default
    configuration is used). `plant_context` is scratch during the solve and its positions are
    restored after; use one from a context of your own (`station.CreateDefaultContext()`), never
    a running simulator's.
    """
    plant, context, _root = _scratch_context(plant, plant_context)
    q_seed = np.asarray(q_seed, dtype=float).reshape(-1)
    if q_seed.shape != (7,):
        raise ValueError(f"q_seed must be the iiwa's 7 joint angles; got shape {q_seed.shape}")
    ignore = None if ignore_object is None else _model_instance(plant, ignore_object)
    q_saved = plant.GetPositions(context)
    try:
        return _solve(
            plant,
            context,
            X_WG_desired,
            q_seed,
            position_tolerance,
            np.radians(orientation_tolerance_deg),
            min_distance,
            ignore,
        )
    finally:
        plant.SetPositions(context, q_saved)


def _solve(plant, context, X_WG, q_seed, position_tolerance, theta_bound, min_distance, ignore):
    goal = _describe_pose(X_WG)
    # Beyond the straight arm's reach no solver can help; say so without solving.
    p_shoulder, reach = _reach(plant, context)
    distance = np.linalg.norm(X_WG.translation() - p_shoulder)
    if distance > reach + position_tolerance:
        return IkResult(
            False,
            None,
            f"IK infeasible for {goal}: the goal is {distance:.3f} m from the iiwa's "
            f"shoulder, beyond the arm's reach of {reach:.3f} m (position constraint "
            f"violated by at least {distance - reach:.3f} m)",
        )

    clearance = _Clearance(plant, context, ignore)

    def attempt(guess, with_clearance):
        result, q_iiwa, solve_time = _solve_program(
            plant,
            context,
            X_WG,
            guess,
            q_seed,
            position_tolerance,
            theta_bound,
            min_distance if with_clearance else None,
            clearance,
        )
        return _check(
            plant,
            context,
            clearance,
            X_WG,
            q_iiwa,
            position_tolerance,
            theta_bound,
            min_distance if with_clearance else None,
            goal,
            result,
            solve_time,
        )

    # The pose alone is an easy, fast problem; the clearance constraint is slow to evaluate and
    # can trap the solver far from the goal. So: the pose first; if that configuration is
    # already clear, done; else restore clearance starting from it, and failing that, from the
    # seed.
    for guess in _guesses(plant, context, X_WG, q_seed):
        free = attempt(guess, False)
        if free.success:
            break
    else:
        free.message = free.message.replace(
            "IK infeasible", "IK infeasible even without the clearance constraint", 1
        )
        return free
    if min_distance is None:
        return free
    spent = free.solve_time
    if free.clearance >= min_distance:
        return _check(
            plant,
            context,
            clearance,
            X_WG,
            free.q,
            position_tolerance,
            theta_bound,
            min_distance,
            goal,
            free.solver,
            spent,
        )
    return _solve_with_clearance(free, attempt, clearance, q_seed, min_distance, goal, spent)


def _solve_with_clearance(free, attempt, clearance, q_seed, min_distance, goal, spent):
    """Restores clearance to `free`, the pose-only solution, which is too close to something:
    by the solves with the clearance constraint from `free.q` and from the seed (`attempt`),
    unless the gripper itself is too close at the goal pose."""
    # The gripper's pose is the goal itself (its fingers do not move in IK): if the gripper is
    # too close to something there, no arm configuration can help, and the slow solves with
    # the clearance constraint can be skipped.
    d_gripper, pair = clearance.closest(free.q, gripper_only=True)
    if d_gripper < min_distance - 1e-5:
        free.success, free.q = False, None
        free.message = (
            f"IK infeasible for {goal}: at the goal pose the gripper itself has "
            f"clearance {1000 * d_gripper:.1f} mm to the environment ({pair}; needs "
            f">= {1000 * min_distance:.1f} mm), whatever the arm does"
        )
        return free
    tries = []
    for guess in (free.q, q_seed):
        r = attempt(guess, True)
        spent += r.solve_time
        r.solve_time = spent
        if r.success:
            return r
        tries.append(r)
    # Report the attempt that came closest to the goal, and what reaching the goal would cost.
    best = min(tries, key=lambda r: r.position_error + np.radians(r.orientation_error_deg))
    best.message += (
        f"; at the goal pose itself the clearance is {1000 * free.clearance:.1f} mm "
        f"between {free.closest_pair} (needs >= {1000 * min_distance:.1f} mm)"
    )
    return best


def _guesses(plant, context, X_WG, q_seed):
    """Initial guesses, tried in turn until one reaches the pose: the seed; the seed with the
    base turned to face the goal; the seed with the wrist turned a quarter each way (a
    gripper's yaw is what a far seed most often gets wrong)."""
    yield q_seed
    p = X_WG.translation()
    aimed = q_seed.copy()
    aimed[0] = np.arctan2(p[1], p[0])
    yield aimed
    j7 = _iiwa_position_indices(plant)[6]
    lower, upper = plant.GetPositionLowerLimits()[j7], plant.GetPositionUpperLimits()[j7]
    for turn in (np.pi / 2, -np.pi / 2):
        q = aimed.copy()
        q[6] = np.clip(q[6] + turn, lower, upper)
        yield q


def _solve_program(
    plant,
    context,
    X_WG,
    guess_iiwa,
    q_seed,
    position_tolerance,
    theta_bound,
    min_distance,
    clearance,
):
    """Builds and solves one InverseKinematics program; returns (result, the iiwa's q, time)."""
    W = plant.world_frame()
    G = plant.GetFrameByName(GRIPPER_FRAME, plant.GetModelInstanceByName(WSG))
    columns = _iiwa_position_indices(plant)
    ik = InverseKinematics(plant, context, with_joint_limits=True)
    q, prog = ik.q(), ik.prog()
    # A simulated joint can rest a hair past its limit (a door against its stop); pinned there,
    # it would contradict the joint-limit constraint and make every program infeasible.
    q_all = np.clip(
        plant.GetPositions(context), plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    )
    others = np.setdiff1d(np.arange(plant.num_positions()), columns)
    # Only the arm moves: everything else keeps its value in the context.
    prog.AddBoundingBoxConstraint(q_all[others], q_all[others], q[others])
    # A box of half-width tol/sqrt(3) keeps the Euclidean error within tol.
    half = position_tolerance / np.sqrt(3)
    p_WG = X_WG.translation()
    ik.AddPositionConstraint(G, np.zeros(3), W, p_WG - half, p_WG + half)
    ik.AddOrientationConstraint(W, X_WG.rotation(), G, RotationMatrix(), theta_bound)
    # Costs: aim at the goal itself, not the edge of its tolerance, and among the arm's
    # redundant solutions take the one nearest the seed.
    ik.AddPositionCost(W, p_WG, G, np.zeros(3), POSITION_COST * np.eye(3))
    ik.AddOrientationCost(W, X_WG.rotation(), G, RotationMatrix(), ORIENTATION_COST)
    prog.AddQuadraticErrorCost(SEED_COST * np.eye(7), q_seed, q[columns])
    if min_distance is not None:
        constraint = MinimumValueLowerBoundConstraint(
            7,
            min_distance,
            INFLUENCE_OFFSET,
            max(1, len(clearance.robot) * len(clearance.environment)),
            clearance.autodiff_values,
            clearance.values,
        )
        prog.AddConstraint(constraint, q[columns])
    guess = q_all.copy()
    guess[columns] = guess_iiwa
    solver, options = _solver()
    start = time.perf_counter()
    result = solver.Solve(prog, guess, options)
    return result, result.GetSolution(q)[columns], time.perf_counter() - start


def _check(
    plant,
    context,
    clearance,
    X_WG,
    q_iiwa,
    position_tolerance,
    theta_bound,
    min_distance,
    goal,
    result,
    solve_time,
) -> IkResult:
    """Checks q_iiwa independently of the solver: forward kinematics, joint limits, SceneGraph
    distances. Success means every constraint holds, whatever the solver's own status."""
    iiwa = plant.GetModelInstanceByName(IIWA)
    plant.SetPositions(context, iiwa, q_iiwa)
    G = plant.GetFrameByName(GRIPPER_FRAME, plant.GetModelInstanceByName(WSG))
    X_WG_actual = plant.CalcRelativeTransform(context, plant.world_frame(), G)
    position_error = float(np.linalg.norm(X_WG_actual.translation() - X_WG.translation()))
    angle = (X_WG.rotation().inverse() @ X_WG_actual.rotation()).ToAngleAxis().angle()
    d, pair = clearance.closest(q_iiwa)

    violations = []
    if position_error > position_tolerance + 1e-6:
        violations.append(
            f"position off by {1000 * position_error:.1f} mm "
            f"(tolerance {1000 * position_tolerance:.1f} mm)"
        )
    if angle > theta_bound + 1e-6:
        violations.append(
            f"orientation off by {np.degrees(angle):.2f} deg "
            f"(tolerance {np.degrees(theta_bound):.2f} deg)"
        )
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for i, c in enumerate(_iiwa_position_indices(plant)):
        beyond = max(lower[c] - q_iiwa[i], q_iiwa[i] - upper[c])
        if beyond > 1e-6:
            violations.append(
                f"iiwa_joint_{i + 1} at {q_iiwa[i]:.3f} rad, {beyond:.3f} rad "
                f"beyond its limits [{lower[c]:.3f}, {upper[c]:.3f}]"
            )
    if min_distance is not None and d < min_distance - 1e-5:
        violations.append(
            f"clearance {1000 * d:.1f} mm between {pair} (needs >= {1000 * min_distance:.1f} mm)"
        )

    if isinstance(result, str):  # the pose-only solution, already clear
        solver, status = result, f"{result}, pose only: already clear"
    else:
        solver = result.get_solver_id().name()
        status = f"{solver}: {result.get_solution_result().name}"
    common = dict(
        position_error=position_error,
        orientation_error_deg=float(np.degrees(angle)),
        clearance=float(d),
        closest_pair=pair,
        solve_time=solve_time,
        solver=solver,
    )
    if violations:
        return IkResult(
            False,
            None,
            f"IK infeasible for {goal}: the best configuration found "
            f"has {'; '.join(violations)} ({status})",
            **common,
        )
    return IkResult(
        True,
        q_iiwa.copy(),
        f"IK solved for {goal}: position error {1000 * position_error:.3f} mm, "
        f"orientation error {np.degrees(angle):.3f} deg, clearance "
        f"{1000 * d:.1f} mm ({pair}) in {solve_time:.2f} s ({status})",
        **common,
    )


def SolvePickIK(
    plant,
    model_name: str,
    X_WO: RigidTransform,
    q_seed,
    *,
    pregrasp_distance=0.10,
    lift_height=0.15,
    instance_name=None,
    plant_context=None,
    **ik_options,
) -> PickIkResult:
    """The iiwa's configurations to pick object `model_name` (a YCB name) at X_WO.

    Pregrasp (`pregrasp_pose`, seeded from q_seed, keeping clear of the object too), grasp and
    lift (each seeded from the stage before, so the arm moves little between them; the object
    itself is left out of the clearance constraint). The lift goes up `lift_height`, or, where
    that does not fit (a shelf below another), a half or a quarter of it. Tries
    `grasp_candidates` in order and returns the first grasp with all three stages feasible;
    otherwise a failure that names, for each grasp, the stage that failed and why (`stage` is
    the first grasp's failing stage). `instance_name` is the object's model instance in the
    plant (default `model_name`; if the plant has no such instance there is nothing to leave
    out). `ik_options` go to SolveGraspIK (tolerances, min_distance); `plant` and
    `plant_context` are as there.
    """
    candidates = grasp_candidates(model_name, X_WO)  # raises for an unknown object
    plant_, context, _root = _scratch_context(plant, plant_context)
    instance = instance_name or model_name
    ignore = instance if plant_.HasModelInstanceNamed(instance) else None

    def solve(X, seed, stage):
        return SolveGraspIK(
            plant_,
            X,
            seed,
            plant_context=context,
            ignore_object=None if stage == "pregrasp" else ignore,
            **ik_options,
        )

    failures, first_failure = [], None
    for n, X_WG in enumerate(candidates):
        poses, results, height = _pick_stages(solve, X_WG, q_seed, pregrasp_distance, lift_height)
        if height is not None:
            return PickIkResult(
                True,
                results["pregrasp"].q,
                results["grasp"].q,
                results["lift"].q,
                f"pick of {model_name} solved with grasp {n + 1} of {len(candidates)} "
                f"({_describe_pose(X_WG)}), lifting {height:.3f} m",
                X_WG=poses,
                results=results,
            )
        stage = list(results)[-1]
        failures.append(
            f"grasp {n + 1} of {len(candidates)}: {stage} failed: {results[stage].message}"
        )
        if first_failure is None:
            first_failure = (stage, results, poses)
    stage, results, poses = first_failure
    return PickIkResult(
        False,
        None,
        None,
        None,
        f"no feasible pick for {model_name}; " + " | ".join(failures),
        X_WG=poses,
        stage=stage,
        results=results,
    )


def _pick_stages(solve, X_WG, q_seed, pregrasp_distance, lift_height):
    """Solves pregrasp, grasp and lift for grasp X_WG, each stage seeded from the one before, the
    lift as high as fits: (the poses, the stages' IkResults up to the first failure, the lift's
    height, or None if a stage failed)."""
    poses = {"pregrasp": pregrasp_pose(X_WG, pregrasp_distance), "grasp": X_WG}
    results, seed = {}, q_seed
    for stage in ("pregrasp", "grasp"):
        results[stage] = solve(poses[stage], seed, stage)
        if not results[stage].success:
            break
        seed = results[stage].q
    else:
        for height in (lift_height, lift_height / 2, lift_height / 4):
            poses["lift"] = lift_pose(X_WG, height)
            results["lift"] = solve(poses["lift"], seed, "lift")
            if results["lift"].success:
                return poses, results, height
    return poses, results, None


__all__ = [
    "GRASP_MARGIN",
    "IkResult",
    "MAX_GRASP_WIDTH",
    "PALM_CLEARANCE",
    "PAST_CENTRE",
    "PickIkResult",
    "SUPPORT_CLEARANCE",
    "SolveGraspIK",
    "SolvePickIK",
    "WRIST_RADIUS",
    "grasp_candidates",
    "grasp_pose_for_object",
    "lift_pose",
    "pregrasp_pose",
]
