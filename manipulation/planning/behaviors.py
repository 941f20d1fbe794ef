"""The behaviours a BehaviorTree System ticks (thesis 5.2.2): conditions that read the blackboard,
the actions Pick (the thesis's PickDrake), Place and MoveHome that plan joint-space motions for
the RobotPlanRunner, and the RobotModel they share (the station's plant as a planning model).

Notation (monogram): W world, G the WSG's `body` frame (+x finger travel, +y approach, +z finger
width), O an object's body frame, S a surface's frame (origin at the centre of its top face, +z
up). X_WG is G's pose in W; q is the iiwa's 7 joint angles; X_GO is the object in the gripper.

Blackboard keys (written by the BehaviorTree System before every tick, see behavior_tree.py):
`q`, `v`, `tau_external` (7 each), `wsg_width` (m), `wsg_force` (N), `poses` (name -> X_WO, the
doors' body poses too), `time` (s), and the derived facts `robot_moving`, `holding` (object name
or None), `gripper_empty`, `on` (object -> surface or None), `door_open` (door -> bool),
`plan_finished`. Actions write `plan` (PlanData, or None to hold still) and `wsg_command` (m).

Conditions return SUCCESS or FAILURE at once. Actions run in stages, one plan each, every plan
starting at the blackboard's `q` (the runner refuses plans that jump); a stage is over when its
plan's duration has passed, the arm has stopped and it is where the plan ends. An action that
cannot go on (no IK, no collision-free path, the object not in the hand) returns FAILURE with
the reason in `feedback_message` (and the log), and leaves the arm holding still.
"""

from __future__ import annotations

import dataclasses
import difflib
import logging
import time
from pathlib import Path

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Diagram
from pydrake.trajectories import PiecewisePolynomial

from manipulation.models import YCB_OBJECTS
from manipulation.planning import ik
from manipulation.planning.door import OPEN_ANGLE, DoorAngle, OpenDoor
from manipulation.planning.failure_causes import FailureCause
from manipulation.planning.plan_data import MakeJointSpacePlan, PlanData
from manipulation.planning.strips import YCB_MODELS
from manipulation.station.gripper import GRIPPER

logger = logging.getLogger("manipulation.planning")

# --- Thresholds and speeds ---------------------------------------------------------------------
MOVING_SPEED = 0.02          # rad/s: |v| above this and the robot is moving
AT_HOME_TOLERANCE = 0.05     # rad, on every joint
REACHED_TOLERANCE = 0.05     # rad: a stage is over only once q is this close to its plan's end
STAGE_TIMEOUT = 5.0          # s past a plan's end before a stage that has not finished fails
JOINT_SPEED = 0.6            # rad/s: the average speed of the largest joint move
LINE_SPEED = 0.06            # m/s: the gripper's average speed on approach and retreat lines
MIN_DURATION = 1.0           # s, of any motion
VELOCITY_MARGIN = 0.8        # plans stay below this fraction of the joint velocity limits
WSG_OPEN = 0.100             # m: finger separation when open
# m: the command that closes the fingers. Drake's WSG controller pushes with 200 N/m times
# the distance to it (capped by the force limit): on an object w wide, 200 w N, well under the
# limit (cloud_clearing.CLOUD_SQUEEZE closes past 0 to squeeze with the whole limit).
WSG_CLOSED = 0.0
WSG_TIME = 1.0               # s for the fingers to open or close

# --- Geometry ----------------------------------------------------------------------------------
IK_MIN_DISTANCE = 0.01       # m, robot to everything, at every IK knot (ik.SolveGraspIK's rule)
LIMIT_MARGIN = 0.002         # rad: every planned knot stays this far inside the joint limits
PATH_CLEARANCE = 0.003       # m, robot to everything, along every commanded path
HELD_CLEARANCE = -0.003      # m, the held object to everything (it starts and ends in contact)
PATH_STEP = 0.03             # rad: the largest joint change between two path checks
LINE_STEP = 0.03             # m between IK knots on a straight gripper line
PREGRASP_DISTANCE = 0.10     # m straight above the grasp, where the approach ends
LIFT_HEIGHT = 0.15           # m up from the grasp
VIA_HEIGHT = 0.12            # m: how far above the start or the goal a detour goes
SIDE_GRASP_TILTS = np.radians([45.0, 35.0, 55.0])   # approach pitched down from level, in order
GRIP_HEIGHT = 0.02           # m above the object's centre where a side grasp holds it
FINGER_GAP = 0.015           # m: the fingers must close to within this of the object's width
DOWN_GRASP_MARGIN = 0.005    # m between each open finger and the object, grasping from above
DOWN_GRASP_TILTS = (0.0, 20.0, 40.0)   # deg from vertical, leaning away from the robot
DOWN_TIP_CLEARANCE = 0.02    # m: fingertips over the lowest point of an object grasped from above
PLACE_ENTRY_HEIGHT = 0.02    # m: the held object's bottom above the surface on the way in
PLACE_RELEASE_HEIGHT = 0.005 # m: ... where the fingers open
PLACE_MARGIN = 0.03          # m between a placed object and walls, edges or other objects
SHELF_DEPTH = 0.04           # m from a shelf's front edge to the placed object's near side
RESTING_TOLERANCE = 0.015    # m: an object whose bottom is this close to a surface rests on it
# A place on the table goes to its front part, in reach and clear of the cabinet and the robot
# (the world's x and y, m; the station's layout).
TABLE_PLACE_REGION_W = ((0.35, 0.68), (-0.30, 0.30))

SURFACES = ("table", "bottom_shelf", "middle_shelf", "top_shelf", "bin1", "bin2")
DOORS = ("left_door", "right_door")
Z_W = np.array([0.0, 0.0, 1.0])


class BlackboardError(RuntimeError):
    """A key a behaviour needs was never written (the tree is not run by a BehaviorTree)."""


# --- Objects: shape helpers ----------------------------------------------------------------------


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def object_extent(model: str, R_WO: RotationMatrix, u_W) -> float:
    """The width (m) of object `model` at orientation R_WO along the unit direction u_W: its
    support in +u plus its support in -u (a cylinder's axis is its y)."""
    info = YCB_OBJECTS[model]
    dims = np.asarray(info["dims"], dtype=float)
    u_O = R_WO.inverse() @ _unit(u_W)
    if info["shape"] == "cylinder":
        along = abs(u_O[1])
        return float(dims[0] * np.sqrt(max(0.0, 1.0 - along**2)) + dims[1] * along)
    return float(np.sum(np.abs(u_O) * dims))


def object_up_axis(X_WO: RigidTransform) -> int:
    """The object's axis (0, 1, 2) closest to the world's vertical: the one it stands on."""
    return int(np.argmax(np.abs(X_WO.rotation().matrix()[2, :])))


def footprint_radius(model: str, X_WO: RigidTransform) -> float:
    """Half the object's largest horizontal size (m): a circle that holds its footprint."""
    info = YCB_OBJECTS[model]
    dims = np.asarray(info["dims"], dtype=float)
    k = object_up_axis(X_WO)
    if info["shape"] == "cylinder" and k == 1:
        return float(dims[0] / 2)
    others = [dims[i] for i in range(3) if i != k]
    return float(np.hypot(*others) / 2)


def joint_spline(knots, times) -> PlanData:
    """A joint-space plan through `knots` at `times`, at rest at both ends, that never leaves
    the range of its knots between them (a shape-preserving cubic: a plain cubic spline
    overshoots, and a knot on a joint limit would then take the command past it)."""
    Q = np.column_stack([np.asarray(k, dtype=float) for k in knots])
    if Q.shape[1] == 2:
        return MakeJointSpacePlan(Q.T, times)   # a single cubic: at rest at both ends, monotone
    return PlanData.JointSpace(PiecewisePolynomial.CubicShapePreserving(
        np.asarray(times, dtype=float), Q, zero_end_point_derivatives=True))


# --- Surfaces ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Surface:
    """A place objects rest on. S is at the centre of its top face, +z up; the usable area is
    |x| <= half_x, |y| <= half_y in S. `ceiling` (m above the top) is the height of the space
    over it, None when open above. `entry_W` is the direction the gripper moves in to reach in
    from the open side (None: from above). `doors` maps each door that uncovers part of the
    surface to the sign of S's y on the half it uncovers. `place_region_W`, if given, limits
    where Place puts things ((x_lo, x_hi), (y_lo, y_hi) in W)."""

    name: str
    X_WS: RigidTransform
    half_x: float
    half_y: float
    ceiling: float | None = None
    entry_W: np.ndarray | None = None
    doors: tuple = ()
    place_region_W: tuple | None = None

    @property
    def z(self) -> float:
        """The height of the top face in W."""
        return float(self.X_WS.translation()[2])

    def front_W(self) -> np.ndarray | None:
        """The middle of the open side's edge (W), for a surface entered from the side."""
        if self.entry_W is None:
            return None
        entry_S = self.X_WS.rotation().inverse() @ self.entry_W
        return self.X_WS @ np.array([-np.sign(entry_S[0]) * self.half_x, 0.0, 0.0])

    def contains_xy(self, p_W, margin: float = 0.0) -> bool:
        p_S = self.X_WS.inverse() @ np.asarray(p_W, dtype=float)
        return abs(p_S[0]) <= self.half_x - margin and abs(p_S[1]) <= self.half_y - margin


def _box(plant, inspector, body, name):
    """(X_BG, half sizes) of the box collision geometry `name` of `body`, or None."""
    for g in plant.GetCollisionGeometriesForBody(body):
        if inspector.GetName(g).split("::")[-1] == name:
            shape = inspector.GetShape(g)
            half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
            return inspector.GetPoseInFrame(g), half
    return None


def station_surfaces(plant, inspector) -> dict[str, Surface]:
    """The surfaces of the station's setup, read from the table's, the cabinet's and the bins'
    collision boxes (their names in manipulation/models/station/*.sdf)."""
    context = plant.CreateDefaultContext()
    surfaces = {}
    if plant.HasModelInstanceNamed("table"):
        body = plant.GetBodyByName("table_top", plant.GetModelInstanceByName("table"))
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        X_BT, half = _box(plant, inspector, body, "tabletop")
        X_WS = X_WB @ X_BT @ RigidTransform([0.0, 0.0, half[2]])
        surfaces["table"] = Surface("table", X_WS, half[0], half[1],
                                    place_region_W=TABLE_PLACE_REGION_W)
    if plant.HasModelInstanceNamed("cabinet"):
        cabinet = plant.GetModelInstanceByName("cabinet")
        body = plant.GetBodyByName("cabinet_body", cabinet)
        X_WC = plant.EvalBodyPoseInWorld(context, body)
        plates = [_box(plant, inspector, body, n) for n in ("bottom", "shelf_lower",
                                                             "shelf_upper", "top")]
        X_CL, wall = _box(plant, inspector, body, "left_wall")
        half_y = abs(X_CL.translation()[1]) - wall[1]    # between the walls' inner faces
        # The cabinet's front is its +x; the gripper reaches in along its -x. Its left door
        # (hinged at C's -y) uncovers C's y < 0, the right door C's y > 0.
        entry_W = X_WC.rotation() @ np.array([-1.0, 0.0, 0.0])
        doors = {"left_door": -1.0, "right_door": 1.0}
        doors = tuple((d, s) for d, s in doors.items() if plant.HasBodyNamed(d, cabinet))
        for name, (X_CP, half), (X_CQ, half_above) in zip(
                ("bottom_shelf", "middle_shelf", "top_shelf"), plates[:-1], plates[1:]):
            top = X_CP.translation()[2] + half[2]
            ceiling = X_CQ.translation()[2] - half_above[2] - top
            X_WS = X_WC @ RigidTransform([X_CP.translation()[0], 0.0, top])
            surfaces[name] = Surface(name, X_WS, half[0], half_y, ceiling, entry_W, doors)
    for name in ("bin1", "bin2"):
        if plant.HasModelInstanceNamed(name):
            body = plant.GetBodyByName("bin_base", plant.GetModelInstanceByName(name))
            X_WB = plant.EvalBodyPoseInWorld(context, body)
            X_BF, half = _box(plant, inspector, body, "bottom")
            _, front = _box(plant, inspector, body, "front")
            _, side = _box(plant, inspector, body, "left")
            X_WS = X_WB @ X_BF @ RigidTransform([0.0, 0.0, half[2]])
            # Inside the walls (each 2 * front[0] thick).
            surfaces[name] = Surface(name, X_WS, half[0] - 2 * front[0], half[1] - 2 * side[1])
    return surfaces


# --- The robot model -----------------------------------------------------------------------------


@dataclasses.dataclass
class Clearance:
    """Signed distances (m) at one configuration: `robot` is the arm and gripper to the
    environment, `gripper` the gripper alone to the environment (a collision no arm
    configuration can fix when the gripper's pose is given), `held` the held object to the
    environment (inf when nothing is held or nothing is within 5 cm), and the closest pairs by
    name."""

    robot: float = np.inf
    robot_pair: str = ""
    held: float = np.inf
    held_pair: str = ""
    gripper: float = np.inf
    gripper_pair: str = ""


class RobotModel:
    """The station as the behaviours plan on it: its plant and SceneGraph (for IK and collision
    checks on a scratch context, never the simulator's), the iiwa and WSG instances, the gripper
    frame G, the home configuration, the objects, the doors and the surfaces.

    `station` is a simulated ManipulationStation (or any Diagram holding the station's plant
    named "plant" and its SceneGraph), or a Scenario or scenario file, from which a station is
    built as the model (without cameras). Attributes: `plant`, `station` (= `diagram`), `iiwa`,
    `wsg`, `G`, `q_home` (default: the scenario's start), `objects` (instance name -> YCB
    model), `doors`, `surfaces` (name -> Surface).
    """

    def __init__(self, station, q_home=None):
        if not isinstance(station, Diagram):
            from manipulation.station import LoadScenario, MakeManipulationStation, Scenario

            scenario = station if isinstance(station, Scenario) else LoadScenario(
                filename=Path(station) if isinstance(station, Path) else station)
            station = MakeManipulationStation(dataclasses.replace(scenario, cameras=[]))
        if not station.HasSubsystemNamed("plant") or not station.HasSubsystemNamed(
                "scene_graph"):
            raise TypeError("RobotModel needs a simulated station (a Diagram with a 'plant' and a "
                            "'scene_graph'); for a hardware station pass its scenario instead")
        self.station = self.diagram = station
        self.plant = plant = station.GetSubsystemByName("plant")
        self.scenario = getattr(station, "scenario", None)
        self.iiwa = plant.GetModelInstanceByName("iiwa")
        self.wsg = plant.GetModelInstanceByName("wsg")
        self.G = plant.GetFrameByName("body", self.wsg)
        self.q_home = np.asarray(plant.GetDefaultPositions(self.iiwa) if q_home is None
                                 else q_home, dtype=float).copy()
        if self.q_home.shape != (7,):
            raise ValueError(f"q_home must be 7 joint angles, got shape {self.q_home.shape}")
        self._q_index = plant.GetPositionsFromArray(
            self.iiwa, np.arange(plant.num_positions(), dtype=float)).astype(int)
        self.q_lower = plant.GetPositionLowerLimits()[self._q_index]
        self.q_upper = plant.GetPositionUpperLimits()[self._q_index]
        v_index = plant.GetVelocitiesFromArray(
            self.iiwa, np.arange(plant.num_velocities(), dtype=float)).astype(int)
        self.v_upper = plant.GetVelocityUpperLimits()[v_index]

        self.objects = {}
        if self.scenario is not None:
            self.objects = {m.instance_name: m.model for m in self.scenario.manipulands}
        else:
            for i in range(plant.num_model_instances()):
                name = plant.GetModelInstanceName(ModelInstanceIndex(i))
                if name in YCB_OBJECTS:
                    self.objects[name] = name
        self.object_bodies = {n: plant.get_body(plant.GetBodyIndices(
            plant.GetModelInstanceByName(n))[0]) for n in self.objects}
        self.doors = tuple(d for d in DOORS if plant.HasBodyNamed(d))
        self.door_angles = {d: DoorAngle(d, plant) for d in self.doors}
        self._hinges = {d: plant.GetJointByName(f"{d}_hinge") for d in self.doors}

        # The scratch context: a context of the whole station, so that the plant's geometry
        # port answers queries. It is set from the blackboard before every use.
        self._root = station.CreateDefaultContext()
        self.context = plant.GetMyMutableContextFromRoot(self._root)
        self._fk_context = plant.CreateDefaultContext()
        inspector = self._query().inspector()
        self.surfaces = station_surfaces(plant, inspector)
        fixed = {b.index() for b in plant.GetBodiesWeldedTo(plant.world_body())}
        self._robot_geometries, self._geometry_instance = set(), {}
        for i in range(plant.num_model_instances()):
            instance = ModelInstanceIndex(i)
            for b in plant.GetBodyIndices(instance):
                for g in plant.GetCollisionGeometriesForBody(plant.get_body(b)):
                    self._geometry_instance[g] = plant.GetModelInstanceName(instance)
                    if instance in (self.iiwa, self.wsg) and b not in fixed:
                        self._robot_geometries.add(g)
        self._names = {g: inspector.GetName(g) for g in self._geometry_instance}

    # --- Names ------------------------------------------------------------------------------

    def resolve_object(self, name: str) -> str:
        """The instance name of object `name`: an instance name, a YCB model name, or a PDDL
        short name (`soup`). Raises ValueError naming the objects there are."""
        if name in self.objects:
            return name
        model = YCB_MODELS.get(name, name)
        matches = [n for n, m in self.objects.items() if m == model]
        if len(matches) == 1:
            return matches[0]
        known = sorted(self.objects) + sorted(k for k, m in YCB_MODELS.items()
                                              if m in self.objects.values())
        close = difflib.get_close_matches(str(name), known, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        if len(matches) > 1:
            raise ValueError(f"'{name}' is ambiguous: the station has {matches}; name one")
        raise ValueError(f"unknown object '{name}'; {hint}the station's objects are "
                         f"{sorted(self.objects)}")

    def resolve_surface(self, name: str) -> Surface:
        if name in self.surfaces:
            return self.surfaces[name]
        close = difflib.get_close_matches(str(name), list(self.surfaces), n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ValueError(f"unknown surface '{name}'; {hint}this setup's surfaces are "
                         f"{list(self.surfaces)}")

    def resolve_door(self, name: str) -> str:
        if name in self.doors:
            return name
        raise ValueError(f"unknown door '{name}'; this setup's doors are {list(self.doors)}")

    def model_of(self, name: str) -> str:
        return self.objects[self.resolve_object(name)]

    # --- Kinematics -------------------------------------------------------------------------

    def X_WG(self, q) -> RigidTransform:
        """The gripper's pose at arm configuration q."""
        self.plant.SetPositions(self._fk_context, self.iiwa, np.asarray(q, dtype=float))
        return self.G.CalcPoseInWorld(self._fk_context)

    def _query(self):
        return self.plant.get_geometry_query_input_port().Eval(self.context)

    def set_world(self, q, wsg_width: float, poses: dict):
        """Sets the scratch context to the blackboard's world: the arm at q, the fingers at
        `wsg_width`, the objects and the doors at their poses (entries it does not know, and
        objects missing from `poses`, keep their last value)."""
        plant, context = self.plant, self.context
        plant.SetPositions(context, self.iiwa, np.clip(q, self.q_lower, self.q_upper))
        self.set_fingers(wsg_width)
        for name, X in poses.items():
            if name in self.object_bodies:
                plant.SetFreeBodyPose(context, self.object_bodies[name], X)
            elif name in self.door_angles:
                # A door on its stop reads a hair past its limit in simulation; the IK holds
                # every joint but the arm's inside its limits, so clip it.
                angle, hinge = self.door_angles[name], self._hinges[name]
                hinge.set_angle(context, float(np.clip(
                    angle.joint_angle(angle(X)), hinge.position_lower_limits()[0],
                    hinge.position_upper_limits()[0])))

    def set_object_pose(self, name: str, X_WO: RigidTransform):
        self.plant.SetFreeBodyPose(self.context, self.object_bodies[name], X_WO)

    def park_objects(self, names=None):
        """Moves objects (default: every one) out of the scratch world, each far below the floor
        and apart from the others, until set_world gives it a pose: an object the tree has no
        pose for is then no obstacle, instead of one where the scenario put it (in clutter, the
        pose it was dropped from, not where it lies)."""
        for i, name in enumerate(self.objects if names is None else names):
            self.set_object_pose(self.resolve_object(name),
                                 RigidTransform([10.0 * (i + 1), 0.0, -50.0]))

    def set_fingers(self, width: float):
        half = float(np.clip(width, 0.0, GRIPPER.max_opening)) / 2
        self.plant.SetPositions(self.context, self.wsg, [-half, half])

    def near_robot(self, p_W, q, wsg_width: float, margin: float) -> np.ndarray:
        """A mask of the points `p_W` (3 x N, in W) within `margin` (m) of the arm's or the
        gripper's collision geometry, the arm at q and the fingers `wsg_width` apart: the robot
        itself, as a camera sees it (its collision shapes are a little off its visual ones,
        which `margin` covers). Uses the scratch context."""
        p_W = np.asarray(p_W, dtype=float)
        self.plant.SetPositions(self.context, self.iiwa, np.clip(q, self.q_lower, self.q_upper))
        self.set_fingers(wsg_width)
        query = self._query()
        robot = self._robot_geometries
        return np.array([any(d.id_G in robot for d in query.ComputeSignedDistanceToPoint(p, margin))
                         for p in p_W.T], dtype=bool).reshape(-1)

    def solve_ik(self, X_WG: RigidTransform, q_seed, *, ignore: str | None = None,
                 min_distance: float = IK_MIN_DISTANCE, extra_seeds: bool = True) -> ik.IkResult:
        """ik.SolveGraspIK on the scratch context (set it first with `set_world`), from q_seed;
        if that fails, from the home configuration turned towards the goal. The first success,
        else the first failure (its message says why)."""
        seeds = [np.asarray(q_seed, dtype=float)]
        if extra_seeds:
            q = self.q_home.copy()
            p = X_WG.translation()
            q[0] = np.clip(np.arctan2(p[1], p[0]), self.q_lower[0], self.q_upper[0])
            seeds.append(q)
        first = None
        for seed in seeds:
            result = ik.SolveGraspIK(self.plant, X_WG, seed, plant_context=self.context,
                                     ignore_object=ignore, min_distance=min_distance)
            if result.success:
                return result
            first = first or result
        return first

    def clearance(self, q, *, ignore=(), held: tuple | None = None) -> Clearance:
        """Signed distances at arm configuration q (scratch context). `ignore`: object names left
        out entirely; `held`: (name, X_GO), an object carried rigidly by the gripper."""
        plant, context = self.plant, self.context
        plant.SetPositions(context, self.iiwa, np.asarray(q, dtype=float))
        held_name = None
        if held is not None:
            held_name, X_GO = held
            plant.SetFreeBodyPose(context, self.object_bodies[held_name],
                                  self.G.CalcPoseInWorld(context) @ X_GO)
        ignored = set(ignore)
        out = Clearance()
        for pair in self._query().ComputeSignedDistancePairwiseClosestPoints(0.05):
            a, b = pair.id_A, pair.id_B
            ia, ib = self._geometry_instance.get(a), self._geometry_instance.get(b)
            if ia in ignored or ib in ignored:
                continue
            ra, rb = a in self._robot_geometries, b in self._robot_geometries
            ha, hb = ia == held_name, ib == held_name
            names = f"{self._names[a]} vs {self._names[b]}"
            if ra != rb and not (ha or hb):
                if pair.distance < out.robot:
                    out.robot, out.robot_pair = pair.distance, names
                if (ia if ra else ib) == "wsg" and pair.distance < out.gripper:
                    out.gripper, out.gripper_pair = pair.distance, names
            elif (ha != hb) and not (ra or rb):
                if pair.distance < out.held:
                    out.held, out.held_pair = pair.distance, names
        return out

    def check_plan(self, plan: PlanData, *, ignore=(), held=None, robot_clearance=PATH_CLEARANCE,
                   held_clearance=HELD_CLEARANCE) -> str:
        """Why the commanded path of joint-space `plan` is unsafe ("" if it is not): checked
        every PATH_STEP rad of joint motion, on the scratch context (set it first)."""
        Q = plan.q_traj.vector_values(np.linspace(0.0, plan.duration(), 200))
        beyond = (Q < self.q_lower[:, None] - 1e-9) | (Q > self.q_upper[:, None] + 1e-9)
        if np.any(beyond):
            joint = int(np.argmax(np.any(beyond, axis=1)))
            return f"the path takes joint {joint + 1} past its limits"
        travel = np.sum(np.max(np.abs(np.diff(Q, axis=1)), axis=0))
        n = int(max(5, np.ceil(travel / PATH_STEP))) + 1
        for t in np.linspace(0.0, plan.duration(), n):
            c = self.clearance(plan.q(t), ignore=ignore, held=held)
            if c.robot < robot_clearance:
                return (f"the path comes within {1000 * c.robot:.1f} mm of a collision "
                        f"({c.robot_pair}) at t = {t:.2f} s of {plan.duration():.2f} s")
            if c.held < held_clearance:
                return (f"the held object hits something on the way ({c.held_pair}, "
                        f"{1000 * c.held:.1f} mm) at t = {t:.2f} s of {plan.duration():.2f} s")
        return ""

    def segment_clear(self, q_a, q_b, *, ignore=(), held=None) -> bool:
        """Whether the straight joint-space segment q_a -> q_b is clear (checked every
        PATH_STEP rad)."""
        n = int(np.ceil(np.max(np.abs(np.asarray(q_b) - q_a)) / PATH_STEP))
        for s in np.linspace(0.0, 1.0, n + 1)[1:]:
            c = self.clearance((1 - s) * np.asarray(q_a) + s * np.asarray(q_b), ignore=ignore,
                               held=held)
            if c.robot < PATH_CLEARANCE or c.held < HELD_CLEARANCE:
                return False
        return True

    def rrt_connect(self, q_start, q_goal, *, ignore=(), held=None, max_samples: int = 600,
                    step: float = 0.25, seed: int = 0):
        """A collision-free joint-space path q_start -> q_goal by RRT-Connect (Kuffner and
        LaValle, 2000) on the scratch context, shortened greedily; a list of knots, or None
        after `max_samples` samples. Seeded, so the same problem gives the same path. For
        what straight lines and waypoints cannot do, such as getting round an open door."""
        rng = np.random.default_rng(seed)
        q_start, q_goal = np.asarray(q_start, dtype=float), np.asarray(q_goal, dtype=float)
        clear = lambda a, b: self.segment_clear(a, b, ignore=ignore, held=held)  # noqa: E731
        trees = ([q_start], [None]), ([q_goal], [None])   # (nodes, parent indices)

        def extend(tree, target):
            nodes, parents = tree
            i = int(np.argmin([np.max(np.abs(n - target)) for n in nodes]))
            d = target - nodes[i]
            far = np.max(np.abs(d))
            new = target if far <= step else nodes[i] + d * step / far
            if not clear(nodes[i], new):
                return None
            nodes.append(new)
            parents.append(i)
            return len(nodes) - 1

        def branch(tree, i):
            nodes, parents = tree
            out = []
            while i is not None:
                out.append(nodes[i])
                i = parents[i]
            return out

        for k in range(max_samples):
            a, b = trees if k % 2 == 0 else trees[::-1]
            sample = rng.uniform(self.q_lower, self.q_upper)
            i = extend(a, sample)
            if i is None:
                continue
            # Connect: grow the other tree towards the new node until it arrives or is blocked.
            while True:
                j = extend(b, a[0][i])
                if j is None:
                    break
                if np.max(np.abs(b[0][j] - a[0][i])) < 1e-9:
                    path = branch(a, i)[::-1] + branch(b, j)[1:]
                    if np.max(np.abs(path[0] - q_start)) > 1e-9:
                        path = path[::-1]
                    return self._shortcut(path, clear)
        return None

    @staticmethod
    def _shortcut(path, clear):
        """Drop every knot that a straight segment can skip (greedy, from the start)."""
        out, i = [path[0]], 0
        while i < len(path) - 1:
            j = len(path) - 1
            while j > i + 1 and not clear(path[i], path[j]):
                j -= 1
            out.append(path[j])
            i = j
        return out

    def joint_plan(self, knots, line_lengths=None) -> PlanData:
        """A joint-space plan through `knots` (the first is where the arm is): each segment
        timed by its largest joint move at JOINT_SPEED (and, if given, its gripper line length
        at LINE_SPEED), at least MIN_DURATION in all, and slowed as needed to keep every joint
        below VELOCITY_MARGIN of its limit."""
        # IK puts knots on a joint limit when it must; the runner refuses any command past one,
        # so every knot is kept a hair inside (a millimetre or so at the gripper).
        knots = [np.clip(np.asarray(k, dtype=float), self.q_lower + LIMIT_MARGIN,
                         self.q_upper - LIMIT_MARGIN) for k in knots]
        if len(knots) == 1:
            knots = knots * 2
        dq = [np.max(np.abs(b - a)) for a, b in zip(knots[:-1], knots[1:])]
        durations = [max(d / JOINT_SPEED, 1e-3) for d in dq]
        if line_lengths is not None:
            durations = [max(t, length / LINE_SPEED) for t, length in zip(durations,
                                                                           line_lengths)]
        total = sum(durations)
        if total < MIN_DURATION:
            durations = [t * MIN_DURATION / total for t in durations]
        for _ in range(5):
            times = np.concatenate([[0.0], np.cumsum(durations)])
            plan = joint_spline(knots, times)
            qdot = plan.q_traj.derivative(1).vector_values(np.linspace(0, times[-1], 200))
            ratio = np.max(np.abs(qdot) / self.v_upper[:, None]) / VELOCITY_MARGIN
            if ratio <= 1.0:
                break
            durations = [t * ratio * 1.05 for t in durations]
        return plan

    # --- Facts ------------------------------------------------------------------------------

    def in_hand(self, name: str, X_WO: RigidTransform, X_WG: RigidTransform,
                wsg_width: float) -> tuple[bool, bool]:
        """(between, gripped): whether object `name` at X_WO is between the fingers of the
        gripper at X_WG, and whether the fingers, at `wsg_width`, are closed on it."""
        model = self.objects[name]
        R_WO = X_WO.rotation()
        R_WG = X_WG.rotation()
        p_GO = X_WG.inverse() @ X_WO.translation()
        width = object_extent(model, R_WO, R_WG.col(0))
        depth = object_extent(model, R_WO, R_WG.col(1))
        thickness = object_extent(model, R_WO, R_WG.col(2))
        # Centred between the fingers, overlapping them along the approach by a centimetre and
        # across their width, with the fingers no closer together than the object is wide.
        overlap = (min(p_GO[1] + depth / 2, GRIPPER.fingertip_y)
                   - max(p_GO[1] - depth / 2, GRIPPER.palm_face_y))
        between = (abs(p_GO[0]) < 0.02 and overlap > 0.01
                   and abs(p_GO[2]) < thickness / 2 + GRIPPER.finger_half_z
                   and wsg_width > width - FINGER_GAP)
        gripped = between and 0.004 < wsg_width < width + FINGER_GAP / 2
        return bool(between), bool(gripped)

    def resting_on(self, name: str, X_WO: RigidTransform) -> str | None:
        """The surface object `name` at X_WO rests on (its bottom at the surface's top, inside
        its area), or None."""
        model = self.objects[name]
        p = X_WO.translation()
        bottom = p[2] - object_extent(model, X_WO.rotation(), Z_W) / 2
        for s in self.surfaces.values():
            if abs(bottom - s.z) < RESTING_TOLERANCE and s.contains_xy(p):
                return s.name
        return None

    def door_is_open(self, door: str, X_WD: RigidTransform) -> bool:
        """door.py's rule: open beyond OPEN_ANGLE (60 deg)."""
        return bool(self.door_angles[door](X_WD) > OPEN_ANGLE)


# --- Blackboard access ---------------------------------------------------------------------------

READ_KEYS = ("q", "v", "tau_external", "wsg_width", "wsg_force", "poses", "time", "robot_moving",
             "holding", "gripper_empty", "on", "door_open", "plan_finished")
WRITE_KEYS = ("plan", "wsg_command")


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
            raise BlackboardError(f"blackboard key '{key}' was never written: run the tree in a "
                                  "BehaviorTree System, or write the key first") from None

    def update(self) -> Status:
        try:
            return self._update()
        except BlackboardError as error:
            return self._fail(str(error))

    def _fail(self, reason: str, cause: FailureCause = FailureCause.OTHER) -> Status:
        self.failure_reason = self.feedback_message = reason
        self.failure_cause = FailureCause(cause)
        logger.warning("%s: FAILURE: %s", self.name, reason)
        return Status.FAILURE

    def _update(self) -> Status:
        raise NotImplementedError


# --- Conditions ----------------------------------------------------------------------------------


class Condition(Behavior):
    def _update(self) -> Status:
        holds, why = self.check()
        self.feedback_message = why
        return Status.SUCCESS if holds else Status.FAILURE

    def check(self) -> tuple[bool, str]:
        raise NotImplementedError


def _object_name(name: str, robot_model: RobotModel | None) -> str:
    if robot_model is not None:
        return robot_model.resolve_object(name)
    if not isinstance(name, str) or not name:
        raise ValueError(f"an object name must be a non-empty string, got {name!r}")
    return YCB_MODELS.get(name, name)


class RobotMoving(Condition):
    """SUCCESS while the arm moves (‖v‖ > MOVING_SPEED, from `robot_moving`)."""

    def __init__(self, name: str = "RobotMoving?"):
        super().__init__(name)

    def check(self):
        moving = bool(self.read("robot_moving"))
        return moving, "moving" if moving else "still"


class Holding(Condition):
    """SUCCESS while `object` is in the gripper (`holding`)."""

    def __init__(self, object: str, robot_model: RobotModel | None = None, name=None):
        self.object = _object_name(object, robot_model)
        super().__init__(name or f"Holding({self.object})?")

    def check(self):
        held = self.read("holding")
        return held == self.object, f"holding {held}"


class GripperEmpty(Condition):
    """SUCCESS while the gripper holds nothing (`gripper_empty`)."""

    def __init__(self, name: str = "GripperEmpty?"):
        super().__init__(name)

    def check(self):
        empty = bool(self.read("gripper_empty"))
        return empty, "empty" if empty else f"holding {self.read('holding')}"


class On(Condition):
    """SUCCESS while `object` rests, free of the gripper, on `surface` (`on`)."""

    def __init__(self, object: str, surface: str, robot_model: RobotModel | None = None,
                 name=None):
        self.object = _object_name(object, robot_model)
        if robot_model is not None:
            robot_model.resolve_surface(surface)
        elif surface not in SURFACES:
            raise ValueError(f"unknown surface '{surface}'; the surfaces are {list(SURFACES)}")
        self.surface = surface
        super().__init__(name or f"On({self.object}, {surface})?")

    def check(self):
        on = self.read("on")
        if self.object not in on:
            return False, f"no pose for '{self.object}' on the blackboard (known: {sorted(on)})"
        return on[self.object] == self.surface, f"on {on[self.object]}"


class DoorOpen(Condition):
    """SUCCESS while `door` is open (`door_open`); FAILURE with a message for a door the pose
    bundle does not have."""

    def __init__(self, door: str, robot_model: RobotModel | None = None, name=None):
        if robot_model is not None:
            robot_model.resolve_door(door)
        elif door not in DOORS:
            raise ValueError(f"unknown door '{door}'; the doors are {list(DOORS)}")
        self.door = door
        super().__init__(name or f"DoorOpen({door})?")

    def check(self):
        doors = self.read("door_open")
        if self.door not in doors:
            return False, f"no pose for '{self.door}' on the blackboard (known: {sorted(doors)})"
        return bool(doors[self.door]), "open" if doors[self.door] else "shut"


class Reachable(Condition):
    """SUCCESS while the arm can get at `surface`: always for open surfaces, and for a shelf
    while a door in front of it is open."""

    def __init__(self, surface: str, robot_model: RobotModel | None = None, name=None):
        if robot_model is not None:
            self.doors = tuple(d for d, _ in robot_model.resolve_surface(surface).doors)
        elif surface in SURFACES:
            self.doors = DOORS if surface.endswith("_shelf") else ()
        else:
            raise ValueError(f"unknown surface '{surface}'; the surfaces are {list(SURFACES)}")
        self.surface = surface
        super().__init__(name or f"Reachable({surface})?")

    def check(self):
        if not self.doors:
            return True, "open above"
        doors = self.read("door_open")
        open_ = [d for d in self.doors if doors.get(d, False)]
        return bool(open_), f"open: {open_}" if open_ else "every door in front of it is shut"


class AtHome(Condition):
    """SUCCESS while the arm is within AT_HOME_TOLERANCE of its home configuration."""

    def __init__(self, robot_model: RobotModel, name: str = "AtHome?"):
        self.q_home = robot_model.q_home.copy()
        super().__init__(name)

    def check(self):
        error = np.max(np.abs(np.asarray(self.read("q"), dtype=float) - self.q_home))
        return error < AT_HOME_TOLERANCE, f"{error:.3f} rad from home"


# --- Actions -------------------------------------------------------------------------------------


@dataclasses.dataclass
class Stage:
    """One motion of an action: its plan, where it ends, when it was issued, and what to
    check along it."""

    name: str
    plan: PlanData
    t_issued: float


class Action(Behavior):
    """An action that runs as a sequence of stages (one plan each). Subclasses implement
    `start()` (plan, then return `self.issue(...)` or a failure) and `next_stage(stage)` (called
    when a stage is over: issue the next, or return SUCCESS/FAILURE)."""

    write_access = True

    def __init__(self, robot_model: RobotModel, name: str):
        if not isinstance(robot_model, RobotModel):
            raise TypeError(f"{type(self).__name__} needs a RobotModel, got "
                            f"{type(robot_model).__name__}")
        super().__init__(name)
        self.robot = robot_model
        self.stage: Stage | None = None
        self.planning_times: list[float] = []   # wall time (s) of each planning step
        self._failed_problem = None             # (problem, reason, cause) of the last failure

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

    def _update(self) -> Status:
        if self.stage is None:
            problem = self.problem()
            if (problem is not None and self._failed_problem is not None and
                    _same_problem(problem, self._failed_problem[0])):
                return self._fail(f"(unchanged) {self._failed_problem[1]}",
                                  self._failed_problem[2])
            start = time.perf_counter()
            try:
                status = self.start()
            finally:
                self.planning_times.append(time.perf_counter() - start)
            if status == Status.FAILURE and self.stage is None and problem is not None:
                self._failed_problem = (problem, self.failure_reason, self.failure_cause)
            elif status != Status.FAILURE:
                self._failed_problem = None
            return status
        stage = self.stage
        status = self.during(stage)
        if status is not None:
            return status
        elapsed = float(self.read("time")) - stage.t_issued
        q_end = stage.plan.q(stage.plan.duration())
        error = np.max(np.abs(self.q() - q_end))
        if (elapsed >= stage.plan.duration() - 1e-9 and not self.read("robot_moving")
                and error < REACHED_TOLERANCE):
            start = time.perf_counter()
            try:
                return self.next_stage(stage)
            finally:
                self.planning_times.append(time.perf_counter() - start)
        if elapsed > stage.plan.duration() + STAGE_TIMEOUT:
            return self.fail(f"stage '{stage.name}' did not finish: {elapsed:.1f} s after it "
                             f"was issued (plan {stage.plan.duration():.1f} s) the arm is "
                             f"{error:.3f} rad from the plan's end (the runner may have rejected "
                             "the plan, or the arm is blocked)", FailureCause.STAGE_TIMEOUT)
        return Status.RUNNING

    def during(self, stage: Stage) -> Status | None:
        """Checked on every tick while `stage` runs: a status to end the action with, or None."""
        return None

    # --- Helpers ----------------------------------------------------------------------------

    def q(self) -> np.ndarray:
        q = np.asarray(self.read("q"), dtype=float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise BlackboardError(f"blackboard 'q' must be 7 finite joint angles, got {q}")
        return q

    def issue(self, name: str, plan: PlanData, wsg_command: float | None = None) -> Status:
        self.stage = Stage(name, plan, float(self.read("time")))
        self.blackboard.plan = plan
        if wsg_command is not None:
            self.blackboard.wsg_command = float(wsg_command)
        self.feedback_message = f"{name} ({plan.duration():.1f} s)"
        logger.info("%s: t = %.2f s: %s", self.name, self.stage.t_issued, self.feedback_message)
        return Status.RUNNING

    def hold(self, name: str, wsg_command: float) -> Status:
        """Keep the arm still for WSG_TIME while the fingers move."""
        q = self.q()
        return self.issue(name, MakeJointSpacePlan([q, q], [0.0, WSG_TIME], "linear"),
                          wsg_command)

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

    def line_knots(self, q_start, X_start: RigidTransform, X_end: RigidTransform,
                   ignore: str | None, min_distance: float):
        """Joint configurations that carry G along the straight line X_start -> X_end (one IK
        knot every LINE_STEP, each seeded from the last), or an IkResult that failed."""
        distance = np.linalg.norm(X_end.translation() - X_start.translation())
        n = max(1, int(np.ceil(distance / LINE_STEP)))
        knots, q = [np.asarray(q_start, dtype=float)], np.asarray(q_start, dtype=float)
        for k in range(1, n + 1):
            s = k / n
            R = RotationMatrix(X_start.rotation().ToQuaternion().slerp(
                s, X_end.rotation().ToQuaternion()))
            X = RigidTransform(R, (1 - s) * X_start.translation() + s * X_end.translation())
            r = self.robot.solve_ik(X, q, ignore=ignore, min_distance=min_distance,
                                    extra_seeds=False)
            if not r.success:
                return r
            q = r.q
            knots.append(q)
        return knots, [distance / n] * n

    def from_here(self, plan: PlanData) -> PlanData:
        """A planned motion, started exactly where the arm is now (it settles within a few
        milliradians of the last plan's end; the runner wants a plan that starts there)."""
        q_traj = plan.q_traj
        times = np.asarray(q_traj.get_segment_times())
        knots = [q_traj.value(t)[:, 0] for t in times]
        knots[0] = np.clip(self.q(), self.robot.q_lower + LIMIT_MARGIN,
                           self.robot.q_upper - LIMIT_MARGIN)
        return joint_spline(knots, times)

    def moved(self, q, offset_W, ignore: str | None = None):
        """The arm's configuration with the gripper moved by `offset_W` (m, in W), its
        orientation kept (IK seeded from q), or None."""
        X = self.robot.X_WG(q)
        X = RigidTransform(X.rotation(), X.translation() + np.asarray(offset_W, dtype=float))
        r = self.robot.solve_ik(X, q, ignore=ignore)
        return r.q if r.success else None

    def path_to(self, q_goal, *, q_start=None, ignore=(), held=None, via_home: bool = True):
        """A checked joint-space plan from q_start (default: the arm's q) to q_goal: straight
        in joint space if that is clear; else through waypoints (each one IK from the
        configuration it starts from), tried in this order: above the goal; above the start,
        then above the goal; above the start; the gripper pulled in towards the robot's base,
        then above the goal; home; pulled in, then home; above the start, then home; and last
        a path found by RRT-Connect. Returns (plan, "") or (None, why the straight path is not
        clear)."""
        q = self.q() if q_start is None else np.asarray(q_start, dtype=float)
        q_goal = np.asarray(q_goal, dtype=float)
        plan = self.robot.joint_plan([q, q_goal])
        why = self.robot.check_plan(plan, ignore=ignore, held=held)
        if not why:
            return plan, ""
        skip = None if held is None else held[0]
        cache = {}

        def via(name):
            if name not in cache:
                if name == "above goal":
                    cache[name] = self.moved(q_goal, VIA_HEIGHT * Z_W, skip)
                elif name == "above start":
                    cache[name] = self.moved(q, VIA_HEIGHT * Z_W, skip)
                elif name == "pulled in":
                    p = self.robot.X_WG(q).translation()
                    radial = np.array([p[0], p[1], 0.0])
                    cache[name] = self.moved(q, -VIA_HEIGHT * _unit(radial), skip) if (
                        np.linalg.norm(radial) > 0.2) else None
                else:
                    away = np.max(np.abs(q - self.robot.q_home)) > AT_HOME_TOLERANCE
                    cache[name] = self.robot.q_home if via_home and away else None
            return cache[name]

        for names in (["above goal"], ["above start", "above goal"], ["above start"],
                      ["pulled in", "above goal"], ["home"], ["pulled in", "home"],
                      ["above start", "home"]):
            knots = [via(n) for n in names]
            if any(k is None for k in knots):
                continue
            plan = self.robot.joint_plan([q, *knots, q_goal])
            if not self.robot.check_plan(plan, ignore=ignore, held=held):
                return plan, ""
        # Last, a sampling planner; the smooth plan through its knots is checked again, and
        # made to follow the knots' straight segments more closely if it strays.
        knots = self.robot.rrt_connect(q, q_goal, ignore=ignore, held=held)
        if knots is None:
            return None, why + "; and RRT-Connect found no way round"
        for _ in range(3):
            plan = self.robot.joint_plan(knots)
            if not self.robot.check_plan(plan, ignore=ignore, held=held):
                return plan, ""
            knots = [k for a, b in zip(knots[:-1], knots[1:]) for k in (a, (a + b) / 2)] + [
                knots[-1]]
        return None, why + "; and the smoothed RRT-Connect path is not clear either"


def _same_problem(a, b, tolerance: float = 5e-3) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if x is None or y is None:
            if x is not y:
                return False
        elif isinstance(x, str) or isinstance(y, str):
            if x != y:
                return False
        elif np.shape(x) != np.shape(y) or np.max(np.abs(np.asarray(x) - np.asarray(y)),
                                                   initial=0.0) > tolerance:
            return False
    return True


def _pose_array(X: RigidTransform | None):
    return None if X is None else X.GetAsMatrix34().reshape(-1)


def _rotation(x_W, y_W) -> RotationMatrix:
    x_W, y_W = _unit(x_W), _unit(y_W)
    return RotationMatrix(np.column_stack([x_W, y_W, np.cross(x_W, y_W)]))


def side_grasp_candidates(model: str, X_WO: RigidTransform, support_z: float | None = None,
                          tilts=SIDE_GRASP_TILTS, yaw_step_deg: float = 30.0):
    """Side grasps of object `model` standing at X_WO: G approaching horizontally-ish (pitched
    down by a tilt), fingers closing level across the object, palm PALM_CLEARANCE short of it,
    holding it GRIP_HEIGHT above its centre. The held object stays upright whatever the
    approach's direction, so a shelf can be entered from its front with any of them.

    A round object may be approached from any direction (every `yaw_step_deg`), a box along
    either horizontal axis with the other narrow enough for the gripper. Ordered best first:
    by tilt, then from the side of the line from the robot (the arm's wrist then has room;
    straight from the robot the elbow runs out of range), then from beyond, then from in front.
    Returns [(X_WG, label)]."""
    info = YCB_OBJECTS[model]
    dims = np.asarray(info["dims"], dtype=float)
    R_WO = X_WO.rotation()
    p_WO = X_WO.translation()
    k = object_up_axis(X_WO)
    height = dims[k]
    support_z = p_WO[2] - height / 2 if support_z is None else support_z
    radial = _unit(p_WO[:2]) if np.linalg.norm(p_WO[:2]) > 1e-6 else np.array([1.0, 0.0])
    radial_angle = np.arctan2(radial[1], radial[0])

    approaches = []   # (horizontal approach d, closing x, relative yaw)
    if info["shape"] == "cylinder" and k == 1:
        if dims[0] <= ik.MAX_GRASP_WIDTH:
            for yaw in np.radians(np.arange(0.0, 360.0, yaw_step_deg)):
                d = np.array([np.cos(radial_angle + yaw), np.sin(radial_angle + yaw), 0.0])
                approaches.append((d, np.cross(Z_W, d), yaw))
    else:
        horizontal = [i for i in range(3) if i != k]
        for m in horizontal:
            c = horizontal[0] if m == horizontal[1] else horizontal[1]
            if dims[c] > ik.MAX_GRASP_WIDTH:
                continue
            for sign in (1.0, -1.0):
                a = sign * R_WO.col(m)
                d = np.array([a[0], a[1], 0.0])
                if np.linalg.norm(d) < 1e-6:
                    continue
                d = _unit(d)
                yaw = np.arctan2(d[1], d[0]) - radial_angle
                approaches.append((d, np.cross(Z_W, d), yaw))

    def preference(yaw):
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        return abs(abs(yaw) - np.pi / 2), abs(yaw) < np.pi / 2   # sideways, then beyond

    candidates = []
    grip = min(GRIP_HEIGHT, max(0.0, height / 2 - 0.03))
    for tilt in tilts:
        for d, x_G, yaw in sorted(approaches, key=lambda a: preference(a[2])):
            y_G = np.cos(tilt) * d - np.sin(tilt) * Z_W
            p_grip = p_WO + grip * Z_W
            # Back the palm off the object's near side along the approach.
            reach = object_extent(model, R_WO, y_G) / 2 - grip * np.sin(tilt)
            offset = GRIPPER.palm_face_y + ik.PALM_CLEARANCE + reach
            if GRIPPER.fingertip_y - offset < 0.01:
                continue   # the fingers would not reach the grip point
            p_WG = p_grip - offset * y_G
            tip_z = (p_WG + GRIPPER.fingertip_y * y_G)[2] - GRIPPER.finger_half_z
            if tip_z < support_z + ik.SUPPORT_CLEARANCE:
                continue   # the fingertips would scrape the support
            for sign in (1.0, -1.0):
                X_WG = RigidTransform(_rotation(sign * x_G, y_G), p_WG)
                label = (f"side grasp, tilt {np.degrees(tilt):.0f} deg, approach "
                         f"{np.degrees(yaw) % 360:.0f} deg from the robot's line, "
                         f"{'up' if sign > 0 else 'down'}")
                candidates.append((X_WG, label))
    return candidates


def down_grasp_candidates(model: str, X_WO: RigidTransform, *, opening: float = WSG_OPEN,
                          tilts_deg=DOWN_GRASP_TILTS, yaw_step_deg: float = 30.0,
                          margin: float = DOWN_GRASP_MARGIN, shifts=(0.0,)):
    """Grasps from above of object `model` at X_WO, whatever its orientation (a tilted object in
    clutter): the fingers closing level along a direction x where the object's width (its
    extent along x) leaves `margin` between it and each finger open to `opening`; G's approach
    (+y) straight down, or leaning by a tilt about x, away from the robot for a positive tilt
    (the wrist then stays nearer the robot: the far side of a bin is beyond the reach of a
    vertical approach), towards it for a negative one; the palm ik.PALM_CLEARANCE short of the
    object along the approach, raised until the fingertips are DOWN_TIP_CLEARANCE above the
    object's lowest point (what it lies on), while they still hold 15 mm of it. `shifts` (m)
    move the grasp off the object's centre, level and across x (along the fingers' width),
    where the object is long enough for the fingers to stay on it: past a neighbour or a wall
    at one end.

    Closing directions: the level projections of the object's axes and the level directions
    across them (a box's faces, a can's side), then every `yaw_step_deg`. Ordered best first:
    by tilt (`tilts_deg`, in order), then those whose fingers meet flat faces or a can's side
    squarely (within 20 degrees), then by width, narrowest first; each with its turn by 180
    degrees about the approach after it. Returns [(X_WG, label)]; empty when the object is too
    wide every way for the gripper."""
    R_WO = X_WO.rotation()
    p_WO = X_WO.translation()
    round_ = YCB_OBJECTS[model]["shape"] == "cylinder"
    directions = []
    for i in range(3):
        a = R_WO.col(i)
        level = np.array([a[0], a[1], 0.0])
        if np.linalg.norm(level) > 0.2:
            level = _unit(level)
            directions += [level, np.cross(Z_W, level)]
    for yaw in np.radians(np.arange(0.0, 180.0, yaw_step_deg)):
        directions.append(np.array([np.cos(yaw), np.sin(yaw), 0.0]))

    def square(x):
        """Whether fingers closing along x meet the object squarely."""
        x_O = np.abs(R_WO.inverse() @ x)
        if round_:
            return x_O[1] < np.sin(np.radians(20.0))    # across the can's axis (its y)
        return np.max(x_O) > np.cos(np.radians(20.0))   # along a face's normal

    found = []
    for x in directions:
        width = object_extent(model, R_WO, x)
        if width > opening - 2 * margin:
            continue
        # One direction per 5 degrees (x and -x are the same closing).
        yaw = round(float(np.degrees(np.arctan2(x[1], x[0])) % 180.0) / 5.0) % 36
        if any(f[0] == yaw for f in found):
            continue
        found.append((yaw, not square(x), round(width, 3), x, width))
    found.sort(key=lambda f: f[1:3])

    bottom = p_WO[2] - object_extent(model, R_WO, Z_W) / 2
    radial = _unit(p_WO[:2]) if np.linalg.norm(p_WO[:2]) > 1e-6 else np.array([1.0, 0.0])
    candidates = []
    for tilt in np.radians(np.asarray(tilts_deg, dtype=float)):
        for yaw, skew, _, x, width in found:
            away = np.cross(Z_W, x)     # level, across x: the way the approach leans
            if np.dot(away[:2], radial) < 0:
                away = -away
            y_G = np.cos(tilt) * -Z_W + np.sin(tilt) * away
            depth = object_extent(model, R_WO, y_G)
            # Palm short of the object's near side; back off until the fingertips' lowest
            # corner is clear of what the object lies on.
            offset = depth / 2 + ik.PALM_CLEARANCE + GRIPPER.palm_face_y
            tip = p_WO + (GRIPPER.fingertip_y - offset) * y_G
            lowest = tip[2] - GRIPPER.finger_half_z * abs(np.sin(tilt))
            offset += max(0.0, bottom + DOWN_TIP_CLEARANCE - lowest) / np.cos(tilt)
            # The fingers (PALM_FACE_Y to FINGERTIP_Y along y) on the object (offset +-
            # depth / 2).
            held = min(GRIPPER.fingertip_y, offset + depth / 2) - max(GRIPPER.palm_face_y,
                                                                 offset - depth / 2)
            if held < 0.015:
                continue
            across = np.cross(Z_W, x)
            room = object_extent(model, R_WO, across) / 2 - GRIPPER.finger_half_z - 0.005
            for shift in shifts:
                if abs(shift) > max(room, 0.0):
                    continue
                p_WG = p_WO - offset * y_G + shift * across
                for sign in (1.0, -1.0):
                    X_WG = RigidTransform(_rotation(sign * x, y_G), p_WG)
                    label = (f"grasp from above, tilt {np.degrees(tilt):.0f} deg, closing at "
                             f"{5 * yaw} deg ({1000 * width:.0f} mm{', skew' if skew else ''})"
                             + (f", {1000 * shift:+.0f} mm off centre" if shift else "")
                             + (", turned" if sign < 0 else ""))
                    candidates.append((X_WG, label))
    return candidates


class Pick(Action):
    """PickDrake (thesis 5.2.2): pick up `object` from where it is.

    On its first tick it reads the object's pose from the blackboard and plans, from the
    current q, a pre-grasp (PREGRASP_DISTANCE straight above the grasp), a grasp and a lift by
    IK (ik.SolveGraspIK: joint limits, 1 cm clear of the table, the cabinet and the other
    objects), trying grasps in order until all three and the paths between them are clear.
    Then, one stage per plan: `approach` (to the pre-grasp, the fingers opening), `insert`
    (straight down onto the object), `close` (the arm still), `lift` (straight up). RUNNING
    until the last stage is over; SUCCESS when the object is held; FAILURE, with the reason,
    when no grasp is feasible, the object is not between the fingers after closing, or it
    slips out during the lift (checked every tick). SUCCESS at once if it is already held.

    `grasp`: "side" (side_grasp_candidates: the gripper slightly behind the object, as
    PickDrake; the one kind that can later be put on a shelf), "top" (ik.grasp_candidates:
    from above first), "any" (side, then top), or "down" (down_grasp_candidates: from above,
    straight down or leaning, onto an object at any orientation, as in clutter); see
    `candidates` for the order.
    `surface`, where the object is, is only a name (the PDDL action's second argument).
    `max_grasps` bounds how many grasps are planned in full. `opening` (m) is how far the
    fingers open for the approach (up to the WSG's stroke, GRIPPER.max_opening).
    """

    def __init__(self, robot_model: RobotModel, object: str, surface: str | None = None, *,
                 grasp: str = "any", max_grasps: int = 8, name: str | None = None,
                 opening: float = WSG_OPEN):
        self.object = robot_model.resolve_object(object)
        if surface is not None:
            robot_model.resolve_surface(surface)
        if grasp not in ("side", "top", "any", "down"):
            raise ValueError(f"grasp must be 'side', 'top', 'any' or 'down', got {grasp!r}")
        self.surface = surface
        self.grasp = grasp
        self.max_grasps = int(max_grasps)
        if not 0.0 < opening <= GRIPPER.max_opening:
            raise ValueError(f"opening must be in (0, {GRIPPER.max_opening}] m, got {opening!r}")
        self.opening = float(opening)
        self.model = robot_model.objects[self.object]
        super().__init__(robot_model, name or f"Pick({self.object})")
        self.chosen = None   # (label, X_WG) of the grasp in use

    def candidates(self, X_WO: RigidTransform, q):
        """The grasps to plan, best first, with a reason for each one dropped unplanned.

        Side grasps go tilt by tilt (a shelf takes the first tilt best). Within a tilt, each
        grasp pose is first solved without the clearance constraint (fast), and the grasps are
        tried in order of the clearance that solution has: the open doors and the cabinet
        crowd a wrist that reaches past the can, and this finds out which without the slow
        constrained solves. A grasp the arm cannot take even so is dropped. Top grasps
        (ik.grasp_candidates) come last, for grasp="any". Grasps from above (grasp="down")
        are scored like one tilt of side grasps."""
        support = self.robot.resting_on(self.object, X_WO)
        support_z = self.robot.surfaces[support].z if support else None
        side = side_grasp_candidates(self.model, X_WO, support_z) if self.grasp in (
            "side", "any") else []
        if self.grasp == "down":
            side = down_grasp_candidates(self.model, X_WO, opening=self.opening)
        by_tilt = {}
        for X, label in side:
            tilt = round(float(np.degrees(np.arcsin(-X.rotation().col(1)[2]))))
            by_tilt.setdefault(tilt, []).append((X, label))
        for group in by_tilt.values():
            scored = []
            for i, (X, label) in enumerate(group):
                r = ik.SolveGraspIK(self.robot.plant, X, q, plant_context=self.robot.context,
                                    ignore_object=self.object, min_distance=None)
                if not r.success:
                    yield None, label, f"grasp: {r.message}"
                    continue
                room = self.robot.clearance(r.q, ignore=(self.object,)).robot
                scored.append((-round(min(room, 0.05), 3), i, X, label))
            for *_, X, label in sorted(scored, key=lambda s: s[:2]):
                yield X, label, ""
        if self.grasp in ("top", "any"):
            try:
                for i, X in enumerate(ik.grasp_candidates(self.model, X_WO)):
                    yield X, f"top grasp {i + 1}", ""
            except ValueError as error:
                yield None, "top grasp", str(error)

    def problem(self):
        poses = self.read("poses")
        return (self.q(), _pose_array(poses.get(self.object)), str(self.read("holding")),
                *[_pose_array(poses[n]) for n in sorted(poses) if n != self.object])

    def start(self) -> Status:
        held = self.read("holding")
        if held == self.object:
            self.feedback_message = f"already holding {self.object}"
            return Status.SUCCESS
        if held is not None:
            return self.fail(f"the gripper already holds {held}")
        X_WO = self.pose_of(self.object)
        if X_WO is None:
            return self.fail(f"no pose for '{self.object}' on the blackboard (the pose bundle "
                             f"has {sorted(self.read('poses'))})", FailureCause.NOT_PERCEIVED)
        self.sync_world()
        self.robot.set_fingers(self.opening)   # the fingers open during the approach
        q = self.q()
        failures, tried = [], 0
        for X_WG, label, why in self.candidates(X_WO, q):
            if X_WG is None:
                failures.append(f"{label}: {why}")
                continue
            if tried >= self.max_grasps:
                break
            tried += 1
            plans = self._plan_grasp(q, X_WG, X_WO)
            if isinstance(plans, str):
                failures.append(f"{label}: {plans}")
                continue
            self.chosen = (label, X_WG)
            self._plans = plans
            logger.info("%s: %s", self.name, label)
            return self.issue("approach", plans["approach"], self.opening)
        if not failures:
            return self.fail(f"no grasp fits {self.object} ({self.model})", FailureCause.NO_GRASP)
        # The planned ones first: they say more than "the arm cannot take this pose".
        failures.sort(key=lambda f: "grasp: IK infeasible even without" in f)
        return self.fail(f"no feasible grasp of {self.object} ({tried} planned, "
                         f"{len(failures) - tried} out of the arm's reach): "
                         + " | ".join(failures[:4]) + (" | ..." if len(failures) > 4 else ""),
                         FailureCause.BLOCKED if tried == 0 else FailureCause.IK_INFEASIBLE)

    def _plan_grasp(self, q, X_WG: RigidTransform, X_WO: RigidTransform):
        robot = self.robot
        # From straight above: for a side grasp, backing off along the approach would swing
        # the wrist out towards the cabinet's open doors; coming down, the open fingers pass
        # either side of the object and the palm closes on it monotonically.
        X_pre = ik.lift_pose(X_WG, PREGRASP_DISTANCE)
        pre = robot.solve_ik(X_pre, q)
        if not pre.success:
            return f"pre-grasp: {pre.message}"
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        line = self.line_knots(pre.q, X_pre, X_WG, self.object, IK_MIN_DISTANCE)
        if isinstance(line, ik.IkResult):
            return f"grasp: {line.message}"
        knots, lengths = line
        insert = robot.joint_plan(knots, lengths)
        why = robot.check_plan(insert, ignore=(self.object,))
        if why:
            return f"insert: {why}"
        X_lift = ik.lift_pose(X_WG, LIFT_HEIGHT)
        X_GO = X_WG.inverse() @ X_WO
        robot.set_fingers(object_extent(self.model, X_WO.rotation(), X_WG.rotation().col(0)))
        line = self.line_knots(knots[-1], X_WG, X_lift, self.object, IK_MIN_DISTANCE)
        if isinstance(line, ik.IkResult):
            robot.set_object_pose(self.object, X_WO)
            return f"lift: {line.message}"
        lift = robot.joint_plan(*line)
        why = robot.check_plan(lift, held=(self.object, X_GO))
        robot.set_object_pose(self.object, X_WO)
        robot.set_fingers(self.opening)
        if why:
            return f"lift: {why}"
        return {"approach": approach, "insert": insert, "lift": lift}

    def during(self, stage: Stage) -> Status | None:
        if stage.name == "lift" and self.read("holding") != self.object:
            return self.fail(f"{self.object} slipped out of the gripper during the lift", FailureCause.SLIPPED)
        return None

    def next_stage(self, stage: Stage) -> Status:
        if stage.name == "approach":
            return self.issue("insert", self.from_here(self._plans["insert"]))
        if stage.name == "insert":
            return self.hold("close", WSG_CLOSED)
        if stage.name == "close":
            if self.read("holding") != self.object:
                width = float(self.read("wsg_width"))
                return self.fail(f"{self.object} is not held after closing: the fingers are "
                                 f"{1000 * width:.1f} mm apart (holding "
                                 f"{self.read('holding')})", FailureCause.GRASP_MISSED)
            return self.issue("lift", self.from_here(self._plans["lift"]))
        # lift
        if self.read("holding") == self.object:
            self.stage = None
            self.feedback_message = f"holding {self.object}"
            logger.info("%s: t = %.2f s: SUCCESS: %s", self.name, self.read("time"),
                        self.feedback_message)
            return Status.SUCCESS
        return self.fail(f"{self.object} slipped out of the gripper during the lift", FailureCause.SLIPPED)


class Place(Action):
    """Put the held `object` down on `surface`.

    A free spot on the surface (PLACE_MARGIN from its edges and from the other objects there;
    on a shelf, behind an open door, SHELF_DEPTH in from the front), the held object kept as it
    is in the hand (X_GO) and turned about the vertical so that the gripper enters a shelf from
    its front (an open surface is entered from above). Stages: `transit` (to the pre-place,
    in front of the shelf or above the spot), `enter` (straight in, the object PLACE_ENTRY_HEIGHT
    above the surface), `lower` (to PLACE_RELEASE_HEIGHT), `release` (the fingers open),
    `retreat` (back out the way it came). SUCCESS when the object rests on the surface, free of
    the gripper; FAILURE, with the reason, when the object is not held at the start or is lost
    on the way (checked every tick), the surface is shut or full, or no spot is reachable. If
    the object is still down on its support (a Pick cut short after closing), a `lift` stage
    comes first.
    """

    def __init__(self, robot_model: RobotModel, object: str, surface: str, *,
                 max_spots: int = 8, name: str | None = None):
        self.object = robot_model.resolve_object(object)
        self.surface = robot_model.resolve_surface(surface)
        self.model = robot_model.objects[self.object]
        self.max_spots = int(max_spots)
        super().__init__(robot_model, name or f"Place({self.object}, {surface})")

    # --- Where ------------------------------------------------------------------------------

    def spots(self, X_WO: RigidTransform) -> list[np.ndarray]:
        """Free xy positions (W) for the object's centre on the surface, best first."""
        s = self.surface
        radius = footprint_radius(self.model, X_WO)
        door_open = self.read("door_open") if s.doors else {}
        halves = [sign for door, sign in s.doors if door_open.get(door, False)]
        X_SW = s.X_WS.inverse()
        others = []
        for name, X in self.read("poses").items():
            if name == self.object or name not in self.robot.objects:
                continue
            p_S = X_SW @ X.translation()
            if -0.05 < p_S[2] < (s.ceiling or 0.5) and abs(p_S[0]) < s.half_x + 0.1 and abs(
                    p_S[1]) < s.half_y + 0.1:
                others.append((p_S[:2], footprint_radius(self.robot.objects[name], X)))
        margin = radius + PLACE_MARGIN
        xs = np.arange(-s.half_x + margin, s.half_x - margin + 1e-9, 0.02)
        ys = np.arange(-s.half_y + margin, s.half_y - margin + 1e-9, 0.02)
        if s.entry_W is not None:
            # Near the front, so the arm reaches in no further than it must.
            front = -np.sign((X_SW.rotation() @ s.entry_W)[0]) * s.half_x
            xs = np.array([front - np.sign(front) * (SHELF_DEPTH + radius)])
        out = []
        for x in xs:
            for y in ys:
                if s.doors and not any(y * h >= 0 for h in halves):
                    continue   # behind a shut door
                p_W = s.X_WS @ np.array([x, y, 0.0])
                if s.place_region_W is not None:
                    (x0, x1), (y0, y1) = s.place_region_W
                    if not (x0 <= p_W[0] <= x1 and y0 <= p_W[1] <= y1):
                        continue
                clear = min((np.linalg.norm(np.array([x, y]) - c) - r - radius
                             for c, r in others), default=np.inf)
                if clear < PLACE_MARGIN:
                    continue
                if s.entry_W is not None and any(
                        abs(c[1] - y) < r + GRIPPER.max_opening / 2 + 0.04 and c[0] > x
                        for c, r in others):
                    continue   # something in front of it, in the gripper's way
                out.append((p_W[:2], x, y, clear))
        if not out:
            return []
        # Prefer, on a shelf, the spot nearest the robot (the arm reaches in least), elsewhere
        # the one nearest the arm's easy reach (0.5 m out); among equals, the most room.
        if s.entry_W is not None:
            out.sort(key=lambda o: (round(np.linalg.norm(o[0]), 2), -min(o[3], 0.2)))
        else:
            out.sort(key=lambda o: (round(abs(np.linalg.norm(o[0]) - 0.5), 2), -min(o[3], 0.2)))
        return [o[0] for o in out]

    def problem(self):
        poses = self.read("poses")
        return (self.q(), str(self.read("holding")), str(sorted(self.read("door_open").items())),
                *[_pose_array(poses[n]) for n in sorted(poses)])

    def start(self) -> Status:
        if self.read("holding") != self.object:
            return self.fail(f"{self.object} is not in the gripper (holding "
                             f"{self.read('holding')})", FailureCause.DROPPED_IN_TRANSIT)
        s = self.surface
        if s.doors and not any(self.read("door_open").get(d, False) for d, _ in s.doors):
            return self.fail(f"{s.name} is shut in the cabinet: open a door first")
        X_WO = self.pose_of(self.object)
        if X_WO is None:
            return self.fail(f"no pose for '{self.object}' on the blackboard", FailureCause.NOT_PERCEIVED)
        q = self.q()
        X_WG = self.robot.X_WG(q)
        X_GO = X_WG.inverse() @ X_WO
        spots = self.spots(X_WO)
        if not spots:
            return self.fail(f"no free spot on {s.name} for {self.object}", FailureCause.PLACE_INFEASIBLE)
        self.sync_world()
        held = (self.object, X_GO)
        lift = None
        if self._near_support(X_WO):
            # Still down where it was picked (a Pick cut short after closing): up first.
            line = self.line_knots(q, X_WG, ik.lift_pose(X_WG, LIFT_HEIGHT), self.object,
                                   IK_MIN_DISTANCE)
            if isinstance(line, ik.IkResult):
                return self.fail(f"cannot lift {self.object} off its support: {line.message}", FailureCause.PLACE_INFEASIBLE)
            lift = self.robot.joint_plan(*line)
            why = self.robot.check_plan(lift, held=held)
            if why:
                return self.fail(f"cannot lift {self.object} off its support: {why}", FailureCause.PLACE_INFEASIBLE)
            q = line[0][-1]
            X_WG = self.robot.X_WG(q)
        failures = []
        for p_xy in spots[: self.max_spots]:
            plans = self._plan_spot(q, X_WG, X_GO, X_WO, p_xy)
            if isinstance(plans, str):
                failures.append(f"spot ({p_xy[0]:.2f}, {p_xy[1]:.2f}): {plans}")
                continue
            self._plans = plans
            if lift is not None:
                return self.issue("lift", lift)
            return self.issue("transit", plans["transit"])
        return self.fail(f"no reachable spot on {s.name}: " + " | ".join(failures[:3])
                         + (f" | ... ({len(failures)} spots tried)" if len(failures) > 3 else ""), FailureCause.PLACE_INFEASIBLE)

    def _near_support(self, X_WO: RigidTransform) -> bool:
        """Whether the held object's bottom is within 3 cm above a surface under it."""
        p = X_WO.translation()
        bottom = p[2] - object_extent(self.model, X_WO.rotation(), Z_W) / 2
        return any(s.contains_xy(p) and -0.01 < bottom - s.z < 0.03
                   for s in self.robot.surfaces.values())

    def _plan_spot(self, q, X_WG, X_GO, X_WO, p_xy):
        robot, s = self.robot, self.surface
        R_WG = X_WG.rotation()
        if s.entry_W is not None:
            # Turn about the vertical so the approach's level part points into the shelf.
            y = R_WG.col(1)
            turn = np.arctan2(s.entry_W[1], s.entry_W[0]) - np.arctan2(y[1], y[0])
            R_WG = RotationMatrix.MakeZRotation(turn) @ R_WG
        R_WO = R_WG @ X_GO.rotation()
        half_height = object_extent(self.model, R_WO, Z_W) / 2
        if s.ceiling is not None and 2 * half_height + PLACE_ENTRY_HEIGHT > s.ceiling - 0.01:
            return f"{self.object} is too tall for {s.name}"

        def gripper_at(p_O):
            return RigidTransform(R_WG, p_O - R_WG @ X_GO.translation())

        p_low = np.array([p_xy[0], p_xy[1], s.z + half_height + PLACE_RELEASE_HEIGHT])
        p_high = p_low + [0.0, 0.0, PLACE_ENTRY_HEIGHT - PLACE_RELEASE_HEIGHT]
        if s.entry_W is not None:
            # Back out along the entry until the object and the gripper are clear of the front.
            radius = footprint_radius(self.model, RigidTransform(R_WO, p_low))
            inside = np.dot(p_high - s.front_W(), s.entry_W) + radius + 0.03
            p_pre = p_high - max(inside, 0.05) * s.entry_W
        else:
            p_pre = p_high + [0.0, 0.0, 0.12]
        X_low, X_high, X_pre = gripper_at(p_low), gripper_at(p_high), gripper_at(p_pre)
        held = (self.object, X_GO)
        high = robot.solve_ik(X_high, q, ignore=self.object)
        if not high.success:
            return f"entry: {high.message}"
        # The pre-place in the same arm posture as the entry (seeded from it), else nearest
        # the arm's.
        pre = robot.solve_ik(X_pre, high.q, ignore=self.object, extra_seeds=False)
        if not pre.success:
            pre = robot.solve_ik(X_pre, q, ignore=self.object)
        if not pre.success:
            return f"pre-place: {pre.message}"
        transit, why = self.path_to(pre.q, q_start=q, held=held)
        if transit is None:
            return f"transit: {why}"
        line = self.line_knots(pre.q, X_pre, X_high, self.object, IK_MIN_DISTANCE)
        if isinstance(line, ik.IkResult):
            return f"enter: {line.message}"
        enter = robot.joint_plan(*line)
        why = robot.check_plan(enter, held=held)
        if why:
            return f"enter: {why}"
        low = robot.solve_ik(X_low, line[0][-1], ignore=self.object, extra_seeds=False)
        if not low.success:
            return f"lower: {low.message}"
        lower = robot.joint_plan([line[0][-1], low.q])
        # Out the way it came, the fingers open and the object left behind.
        robot.set_fingers(WSG_OPEN)
        back = [low.q] + line[0][::-1]
        retreat = robot.joint_plan(back, [np.linalg.norm(p_low - p_high)] + line[1][::-1])
        why = robot.check_plan(retreat, ignore=(self.object,))
        robot.set_world(self.q(), float(self.read("wsg_width")), self.read("poses"))
        if why:
            return f"retreat: {why}"
        return {"transit": transit, "enter": enter, "lower": lower, "retreat": retreat}

    def during(self, stage: Stage) -> Status | None:
        if stage.name in ("lift", "transit", "enter", "lower") and (
                self.read("holding") != self.object):
            return self.fail(f"{self.object} left the gripper during '{stage.name}'", FailureCause.DROPPED_IN_TRANSIT)
        return None

    def next_stage(self, stage: Stage) -> Status:
        follow = {"lift": "transit", "transit": "enter", "enter": "lower", "release": "retreat"}
        if stage.name in follow:
            return self.issue(follow[stage.name], self.from_here(self._plans[follow[stage.name]]))
        if stage.name == "lower":
            return self.hold("release", WSG_OPEN)
        # retreat
        on = self.read("on").get(self.object)
        if on == self.surface.name:
            self.stage = None
            self.feedback_message = f"{self.object} on {on}"
            logger.info("%s: t = %.2f s: SUCCESS: %s", self.name, self.read("time"),
                        self.feedback_message)
            return Status.SUCCESS
        return self.fail(f"{self.object} is not on {self.surface.name} after the release "
                         f"(it is on {on})", FailureCause.PLACED_OFF_TARGET)


class MoveHome(Action):
    """Drive the arm to its home configuration (a joint-space plan, checked for clearance, the
    held object included). SUCCESS at once if it is there; FAILURE if the path is not clear."""

    def __init__(self, robot_model: RobotModel, name: str = "MoveHome"):
        super().__init__(robot_model, name)

    def start(self) -> Status:
        q = self.q()
        if np.max(np.abs(q - self.robot.q_home)) < AT_HOME_TOLERANCE and not self.read(
                "robot_moving"):
            self.feedback_message = "at home"
            return Status.SUCCESS
        self.sync_world()
        held = self.read("holding")
        held_spec = None
        if held is not None and held in self.robot.objects:
            X_WO = self.pose_of(held)
            if X_WO is not None:
                held_spec = (held, self.robot.X_WG(q).inverse() @ X_WO)
        plan, why = self.path_to(self.robot.q_home, held=held_spec, via_home=False)
        if plan is None:
            return self.fail(f"no clear path home: {why}")
        return self.issue("home", plan)

    def next_stage(self, stage: Stage) -> Status:
        self.stage = None
        self.feedback_message = "at home"
        return Status.SUCCESS


# --- Factories by name (for STRIPS plans and PA-BT); OpenDoor is door.py's ------------------------


def make_condition(robot_model: RobotModel, name: str, args=()) -> py_trees.behaviour.Behaviour:
    """A new condition behaviour by its PDDL-derived name: On(o, s), Holding(o), GripperEmpty,
    DoorOpen(d), Reachable(s), AtHome, RobotMoving."""
    args = tuple(args)
    makers = {
        "On": lambda o, s: On(o, s, robot_model),
        "Holding": lambda o: Holding(o, robot_model),
        "GripperEmpty": lambda: GripperEmpty(),
        "DoorOpen": lambda d: DoorOpen(d, robot_model),
        "Reachable": lambda s: Reachable(s, robot_model),
        "AtHome": lambda: AtHome(robot_model),
        "RobotMoving": lambda: RobotMoving(),
    }
    if name not in makers:
        raise ValueError(f"unknown condition '{name}'; the conditions are {sorted(makers)}")
    return makers[name](*args)


def make_action(robot_model: RobotModel, name: str, args=(),
                **options) -> py_trees.behaviour.Behaviour:
    """A new action behaviour by its PDDL-derived name: Pick(o, s), Place(o, s), OpenDoor(d),
    MoveHome. `options` go to Pick (e.g. grasp="side")."""
    args = tuple(args)
    makers = {
        "Pick": lambda o, s=None: Pick(robot_model, o, s, **options),
        "Place": lambda o, s: Place(robot_model, o, s),
        "OpenDoor": lambda d: OpenDoor(d, robot_model),
        "MoveHome": lambda: MoveHome(robot_model),
    }
    if name not in makers:
        raise ValueError(f"unknown action '{name}'; the actions are {sorted(makers)}")
    return makers[name](*args)


__all__ = [
    "AtHome", "BlackboardError", "Clearance", "DoorOpen", "GripperEmpty", "Holding", "MoveHome",
    "On", "OpenDoor", "Pick", "Place", "Reachable", "RobotModel", "RobotMoving", "Surface",
    "make_action", "make_condition", "side_grasp_candidates", "station_surfaces",
    "down_grasp_candidates",
]
