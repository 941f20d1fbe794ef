"""Inverse kinematics for picking (thesis 5.1, PickDrake): grasp poses from object poses, and
Drake's InverseKinematics for the iiwa on the station plant.

G is the WSG's `body` frame: +x finger travel, +y approach (palm to fingertips), +z finger width
(docs/facts.md 2d). `grasp_pose_for_object` turns an object pose X_WO into a gripper pose X_WG;
`SolveGraspIK` finds iiwa joint angles that put G there (position and orientation within
tolerance, inside the joint limits, every robot link at least `min_distance` from the table, the
cabinet and the other objects); `SolvePickIK` does pregrasp, grasp and lift in one call.

The grasp rule (`grasp_candidates`). Let u be the object axis closest to world up (the object
rests on that face), h its size along u, and "fits" mean at most 0.10 m (the 0.11 m opening less
5 mm per finger).

* Top grasp: approach along -u, fingers closing across the narrowest horizontal side that fits
  (an upright can: across the line from the robot, like a person reaching forward), palm 9 mm
  above the top, so the fingers hold the top 73 mm of the object; for a low object, the
  fingertips stop 1 cm above its support instead.
* Side grasp: approach horizontally along the object's horizontal axis closest to the line from
  the robot (so a shelf is entered from its open front), fingers closing across the other
  horizontal side if it fits, palm 9 mm short of the near face, fingers at the object's centre
  height, raised until the iiwa's wrist (link 7, just behind the gripper) clears the support by
  1 cm. Offered only while the fingers' full width is still on the object (h >= 0.072 m); a
  lower object is too low to be grasped from the side.
* Order: top grasps first, unless the object is too tall for one to hold it well (with the palm
  above the top, the fingertips would not reach 1 cm past its centre: h > 0.126 m: the mustard
  bottle, and the cracker and sugar boxes standing up); then side grasps first.
* A parallel gripper grasps equally well turned 180 degrees about its approach, so each grasp
  comes as a mirror pair, one after the other.

`SolvePickIK` tries the candidates in that order and returns the first with all three stages
feasible. In the cabinet the top grasp of an object on a shelf fails (the wrist would hit the
shelf above) and a side grasp succeeds.
"""

from __future__ import annotations

import difflib
import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, ModelInstanceIndex
from pydrake.solvers import (
    IpoptSolver,
    MinimumValueLowerBoundConstraint,
    SnoptSolver,
    SolverOptions,
)
from pydrake.systems.framework import Diagram

from manipulation.models import YCB_OBJECTS
from manipulation.station import GRIPPER

# --- The arm's geometry (the gripper's is station.gripper.GRIPPER, read from its model) ---
WRIST_RADIUS = 0.052  # half the iiwa link 7 collision box's width (0.10385 m)

# --- The grasp rule's margins (m) ---
GRASP_MARGIN = 0.005  # between each open finger and the object
MAX_GRASP_WIDTH = GRIPPER.max_opening - 2 * GRASP_MARGIN
PALM_CLEARANCE = 0.009  # palm to the object's near face (the 6.881 soup-can grasp)
SUPPORT_CLEARANCE = 0.010  # gripper to the surface the object stands on
PAST_CENTRE = 0.010  # how far past the object's centre a top grasp's fingertips reach

# Pairs farther apart than min_distance + this do not enter the clearance constraint.
INFLUENCE_OFFSET = 0.01
# m: the clearance check (_Clearance.closest) asks for the pairs this near first.
NEAR_DISTANCE = 0.1
# Cost weights: (1 mm)^2 of position error costs as much as 1 rad^2 of arm motion, so the
# solution sits on the goal, not on the edge of its tolerance box. (Much larger weights make
# the problem stiff, and SNOPT then runs out of iterations from ordinary seeds.)
POSITION_COST = 1e3  # per m^2
ORIENTATION_COST = 1e2  # times (1 - cos(angle))
SEED_COST = 1e-3  # per rad^2, on the iiwa's joints

IIWA = "iiwa"
WSG = "wsg"
GRIPPER_FRAME = "body"


def _check_object_name(model_name: str):
    if model_name not in YCB_OBJECTS:
        close = difflib.get_close_matches(str(model_name), list(YCB_OBJECTS), n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ValueError(
            f"unknown object '{model_name}'; {hint}the objects are {sorted(YCB_OBJECTS)}"
        )


def _unit(v):
    return v / np.linalg.norm(v)


def _pose(x_G, y_G, p_WG) -> RigidTransform:
    """X_WG from G's x (finger travel) and y (approach) axes in W."""
    x_G, y_G = _unit(x_G), _unit(y_G)
    return RigidTransform(RotationMatrix(np.column_stack([x_G, y_G, np.cross(x_G, y_G)])), p_WG)


def _mirror_pair(x_G, y_G, p_WG, prefer_z):
    """The grasp and its 180-degree turn about the approach, the one whose z points along
    `prefer_z` first (a fixed order keeps SolvePickIK deterministic)."""
    first = x_G if np.dot(np.cross(x_G, y_G), prefer_z) >= 0 else -x_G
    return [_pose(first, y_G, p_WG), _pose(-first, y_G, p_WG)]


def grasp_candidates(model_name: str, X_WO: RigidTransform) -> list[RigidTransform]:
    """Every gripper pose X_WG that the grasp rule (module docstring) allows for object
    `model_name` (a YCB name, e.g. '005_tomato_soup_can') at pose X_WO, best first.
    Raises ValueError for an unknown object, or one too wide for the gripper every way."""
    _check_object_name(model_name)
    info = YCB_OBJECTS[model_name]
    dims = np.asarray(info["dims"], dtype=float)
    R_WO = X_WO.rotation().matrix()
    p_WO = X_WO.translation()

    # The object axis closest to vertical, signed to point up; the object rests on that face.
    k = int(np.argmax(np.abs(R_WO[2, :])))
    u_W = R_WO[:, k] * np.sign(R_WO[2, k])
    h = dims[k]
    horizontal = [i for i in range(3) if i != k]
    # Horizontal direction from the robot (its base is the world origin) to the object.
    radial = p_WO - np.dot(p_WO, u_W) * u_W
    radial = _unit(radial) if np.linalg.norm(radial) > 1e-6 else _unit(np.cross(u_W, [0, 1, 0]))
    # An upright can is round in the horizontal plane: any closing direction is across it.
    round_about_u = info["shape"] == "cylinder" and k == 1

    top, side = [], []
    # Top grasp: approach down the object's up axis, palm just above the top; the fingers hold
    # the upper finger length less PALM_CLEARANCE (73 mm) of the object, and stop
    # SUPPORT_CLEARANCE above what it stands on.
    y_G = -u_W
    centre_y = max(
        GRIPPER.palm_face_y + h / 2 + PALM_CLEARANCE,
        GRIPPER.fingertip_y + SUPPORT_CLEARANCE - h / 2,
    )
    p_WG = p_WO - centre_y * y_G
    if round_about_u:
        closings = [np.cross(u_W, radial)] if dims[0] <= MAX_GRASP_WIDTH else []
    else:
        fits = [i for i in horizontal if dims[i] <= MAX_GRASP_WIDTH]
        # Narrowest first; between equal sides, the one across the line from the robot.
        fits.sort(key=lambda i: (round(dims[i], 3), abs(np.dot(R_WO[:, i], radial))))
        closings = [R_WO[:, i] for i in fits]
    for x_G in closings:
        # z towards the robot, as in the station's own soup-can grasp test.
        top += _mirror_pair(x_G, y_G, p_WG, prefer_z=-radial)

    # Side grasp: approach horizontally at the object's centre height, raised until the iiwa's
    # wrist (link 7, just behind the gripper) clears the support by SUPPORT_CLEARANCE; offered
    # only while the fingers' full width is still on the object.
    lift = max(0.0, WRIST_RADIUS + SUPPORT_CLEARANCE - h / 2)
    if lift + GRIPPER.finger_half_z <= h / 2:
        sides = []
        if round_about_u:
            if dims[0] <= MAX_GRASP_WIDTH:
                sides.append((radial, np.cross(u_W, radial), dims[0] / 2))
        else:
            for m in horizontal:  # m: the approach axis; c: the closing axis
                c = horizontal[0] if m == horizontal[1] else horizontal[1]
                if dims[c] <= MAX_GRASP_WIDTH:
                    a = R_WO[:, m] * (1.0 if np.dot(R_WO[:, m], radial) >= 0 else -1.0)
                    sides.append((a, R_WO[:, c], dims[m] / 2))
            # Most nearly along the line from the robot first.
            sides.sort(key=lambda s: -np.dot(s[0], radial))
        for y_G, x_G, depth in sides:
            centre_y = GRIPPER.palm_face_y + depth + PALM_CLEARANCE
            p_WG = p_WO + lift * u_W - centre_y * y_G
            side += _mirror_pair(x_G, y_G, p_WG, prefer_z=u_W)

    # A top grasp whose fingertips do not reach past the centre holds a tall object by its top:
    # possible, but a side grasp is better when there is one.
    tall = GRIPPER.palm_face_y + h / 2 + PALM_CLEARANCE > GRIPPER.fingertip_y - PAST_CENTRE
    candidates = side + top if tall else top + side
    if not candidates:
        raise ValueError(
            f"no grasp for {model_name} resting on its {'xyz'[k]} axis: every horizontal side "
            f"({', '.join(f'{dims[i]:.3f}' for i in horizontal)} m) is wider than the "
            f"{MAX_GRASP_WIDTH:.2f} m the WSG can close around"
        )
    return candidates


def grasp_pose_for_object(model_name: str, X_WO: RigidTransform) -> RigidTransform:
    """The gripper pose X_WG that grasps object `model_name` at X_WO: the first of
    `grasp_candidates` (see the rule in the module docstring)."""
    return grasp_candidates(model_name, X_WO)[0]


def pregrasp_pose(X_WG: RigidTransform, distance: float = 0.10) -> RigidTransform:
    """X_WG backed off by `distance` along -approach (G's -y), from where the gripper moves
    straight in."""
    return X_WG @ RigidTransform([0.0, -distance, 0.0])


def lift_pose(X_WG: RigidTransform, height: float = 0.15) -> RigidTransform:
    """X_WG raised by `height` along world +z, orientation unchanged."""
    return RigidTransform(X_WG.rotation(), X_WG.translation() + [0.0, 0.0, height])


# --- Inverse kinematics -----------------------------------------------------------------------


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


def _iiwa_position_indices(plant) -> np.ndarray:
    iiwa = plant.GetModelInstanceByName(IIWA)
    return np.array(
        [
            plant.get_joint(j).position_start()
            for j in plant.GetJointIndices(iiwa)
            if plant.get_joint(j).num_positions() == 1
        ]
    )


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


class _Clearance:
    """Signed distances between the moving robot (iiwa and WSG links) and the environment
    (every other body's collision geometry, except the ignored object's), with their gradients
    with respect to the iiwa's joint angles.

    Why not Drake's MinimumDistanceLowerBoundConstraint: it bounds every unfiltered pair in the
    scene, and the objects resting on the table and shelves (at distance ~0) would make every
    configuration infeasible; filtering them needs SceneGraph's context, which a plant context
    cannot reach, and must not touch the station's own filters. So these robot-environment
    distances feed Drake's MinimumValueLowerBoundConstraint, the smoothed min(d) >= lb
    formulation that MinimumDistanceLowerBoundConstraint is built on."""

    def __init__(self, plant, context, ignore_instance=None):
        self.plant, self.context = plant, context
        self.iiwa = plant.GetModelInstanceByName(IIWA)
        self.columns = _iiwa_position_indices(plant)
        wsg = plant.GetModelInstanceByName(WSG)
        robot_instances = {self.iiwa, wsg}
        fixed = {b.index() for b in plant.GetBodiesWeldedTo(plant.world_body())}
        inspector = self._query().inspector()
        self.robot, self.environment, self.body_of = set(), set(), {}
        self.gripper = set()  # the WSG's geometries: IK fixes their poses with X_WG
        for g in inspector.GetAllGeometryIds(Role.kProximity):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
            if body is None:
                continue
            self.body_of[g] = (body, inspector.GetPoseInFrame(g))
            if body.model_instance() in robot_instances:
                if body.index() not in fixed:  # iiwa_link_0 cannot move
                    self.robot.add(g)
                if body.model_instance() == wsg:
                    self.gripper.add(g)
            elif ignore_instance is None or body.model_instance() != ignore_instance:
                self.environment.add(g)
        self.names = {
            g: f"{plant.GetModelInstanceName(self.body_of[g][0].model_instance())}::"
            f"{self.body_of[g][0].name()}/{inspector.GetName(g).split('::')[-1]}"
            for g in self.body_of
        }

    def _query(self):
        return self.plant.get_geometry_query_input_port().Eval(self.context)

    def pairs(self, q_iiwa, max_distance):
        """[(distance, robot geometry, witness point on it in its geometry frame, unit normal
        from the environment to the robot in W, environment geometry)] within max_distance."""
        self.plant.SetPositions(self.context, self.iiwa, q_iiwa)
        out = []
        for p in self._query().ComputeSignedDistancePairwiseClosestPoints(max_distance):
            if p.id_A in self.robot and p.id_B in self.environment:
                out.append((p.distance, p.id_A, p.p_ACa, p.nhat_BA_W, p.id_B))
            elif p.id_B in self.robot and p.id_A in self.environment:
                out.append((p.distance, p.id_B, p.p_BCb, -p.nhat_BA_W, p.id_A))
        return out

    def values(self, x, influence):
        return np.array([d for d, *_ in self.pairs(np.asarray(x, dtype=float), influence)])

    def autodiff_values(self, x, influence):
        q, dq = ExtractValue(x).reshape(-1), ExtractGradient(x)
        out = []
        for d, g, p_GC, n_W, _ in self.pairs(q, influence):
            body, X_BG = self.body_of[g]
            J = self.plant.CalcJacobianTranslationalVelocity(
                self.context,
                JacobianWrtVariable.kQDot,
                body.body_frame(),
                X_BG @ p_GC,
                self.plant.world_frame(),
                self.plant.world_frame(),
            )[:, self.columns]
            # Moving the robot's witness point along n (away from the environment) adds to d;
            # the environment is welded or fixed, so only the robot's side contributes.
            gradient = n_W @ J if np.all(np.isfinite(n_W)) else np.zeros(len(q))
            out.append(AutoDiffXd(d, gradient @ dq))
        return np.array(out, dtype=object)

    def closest(self, q_iiwa, max_distance=1.0, gripper_only=False):
        """(distance, 'robot geometry vs environment geometry') of the closest pair; with
        `gripper_only`, of the closest pair with a geometry of the gripper."""
        # Asked for the pairs within 1 m, SceneGraph returns thousands (every pair of the
        # objects' contact spheres, which are no concern of the robot's), and sorting them
        # out took half of an IK's time. The closest pair is almost always within
        # NEAR_DISTANCE, and then it is among the few pairs that near.
        bounds = (NEAR_DISTANCE, max_distance) if max_distance > NEAR_DISTANCE else (max_distance,)
        for bound in bounds:
            pairs = self.pairs(q_iiwa, bound)
            if gripper_only:
                pairs = [p for p in pairs if p[1] in self.gripper]
            if pairs:
                d, g, _, _, e = min(pairs, key=lambda p: p[0])
                return d, f"{self.names[g]} vs {self.names[e]}"
        return np.inf, f"nothing within {max_distance:g} m"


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
