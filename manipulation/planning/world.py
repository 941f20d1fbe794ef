"""The planning world of Pick, Place, MoveHome and the conditions: the station's plant as the
behaviours plan on it, on scratch contexts (never the simulator's). RobotModel serves IK, the
clearance of the arm and of a held object, RRT-Connect, and the facts read off poses (held,
resting on a surface, a door open). OpenDoor's world is door_world.DoorWorld.

Notation (monogram): W world, G the WSG's `body` frame (+x finger travel, +y approach, +z finger
width), O an object's body frame, D a door's. q is the iiwa's 7 joint angles; X_GO is the
object in the gripper.
"""

from __future__ import annotations

import dataclasses
import difflib
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.tree import ModelInstanceIndex
from pydrake.systems.framework import Diagram

from manipulation.models import YCB_OBJECTS
from manipulation.planning import ik, motion
from manipulation.planning.door import DOORS, OPEN_ANGLE, DoorAngle
from manipulation.planning.geometry import (
    Z_W,
    footprint_radius,
    object_extent,
    station_surfaces,
    width_between,
)
from manipulation.planning.motion import MOTION, MotionParams
from manipulation.planning.plan_data import PlanData
from manipulation.planning.strips import YCB_MODELS
from manipulation.station import GRIPPER, LoadScenario, MakeManipulationStation, Scenario

NEAR = 0.05  # m: pairs farther apart are not reported by the distance queries
# Whether an object is in the hand (RobotModel.in_hand).
FINGER_GAP = 0.015  # m: the fingers must close to within this of the object's width
CENTRED = 0.02  # m: the object's centre at most this far off the fingers' middle
MIN_OVERLAP = 0.01  # m the object overlaps the fingers along the approach
MIN_GRIP_WIDTH = 0.004  # m: fingers closer than this have closed on nothing
RESTING_TOLERANCE = 0.015  # m: an object whose bottom is this close to a surface rests on it
SAME_CONFIGURATION = 1e-9  # rad: RRT-Connect's nodes this close on every joint are one
PARKING_SPACING = 10.0  # m between parked objects (park_objects)
PARKING_DEPTH = -50.0  # m: parked objects sit this far below the floor


@dataclasses.dataclass
class Clearance:
    """Signed distances (m) at one configuration: `robot` is the arm and gripper to the
    environment, `gripper` the gripper alone to the environment (a collision no arm
    configuration can fix when the gripper's pose is given), `held` the held object to the
    environment (inf when nothing is held or nothing is within NEAR), and the closest pairs
    by name."""

    robot: float = np.inf
    robot_pair: str = ""
    held: float = np.inf
    held_pair: str = ""
    gripper: float = np.inf
    gripper_pair: str = ""


def _as_station(station) -> Diagram:
    """A simulated station Diagram: `station` itself, or one built (without cameras) from a
    Scenario or a scenario file."""
    if not isinstance(station, Diagram):
        scenario = (
            station
            if isinstance(station, Scenario)
            else LoadScenario(filename=Path(station) if isinstance(station, Path) else station)
        )
        station = MakeManipulationStation(dataclasses.replace(scenario, cameras=[]))
    if not station.HasSubsystemNamed("plant") or not station.HasSubsystemNamed("scene_graph"):
        raise TypeError(
            "RobotModel needs a simulated station (a Diagram with a 'plant' and a "
            "'scene_graph'); for a hardware station pass its scenario instead"
        )
    return station


class RobotModel:
    """The station as the behaviours plan on it: its plant and SceneGraph (for IK and collision
    checks on a scratch context, never the simulator's), the iiwa and WSG instances, the gripper
    frame G, the home configuration, the objects, the doors and the surfaces.

    `station` is a simulated ManipulationStation (or any Diagram holding the station's plant
    named "plant" and its SceneGraph), or a Scenario or scenario file, from which a station is
    built as the model (without cameras). Attributes: `plant`, `station` (= `diagram`), `iiwa`,
    `wsg`, `G`, `q_home` (default: the scenario's start), `objects` (instance name -> YCB
    model), `object_bodies` (instance name -> body), `doors`, `door_angles` (door ->
    DoorAngle), `surfaces` (name -> Surface), `context` (the scratch plant context).
    """

    def __init__(self, station, q_home=None):
        station = _as_station(station)
        self.station = self.diagram = station
        self.plant = plant = station.GetSubsystemByName("plant")
        self.scenario = getattr(station, "scenario", None)
        self.iiwa = plant.GetModelInstanceByName("iiwa")
        self.wsg = plant.GetModelInstanceByName("wsg")
        self.G = plant.GetFrameByName("body", self.wsg)
        self.q_home = np.asarray(
            plant.GetDefaultPositions(self.iiwa) if q_home is None else q_home, dtype=float
        ).copy()
        if self.q_home.shape != (7,):
            raise ValueError(f"q_home must be 7 joint angles, got shape {self.q_home.shape}")
        self._q_index = plant.GetPositionsFromArray(
            self.iiwa, np.arange(plant.num_positions(), dtype=float)
        ).astype(int)
        self.q_lower = plant.GetPositionLowerLimits()[self._q_index]
        self.q_upper = plant.GetPositionUpperLimits()[self._q_index]
        v_index = plant.GetVelocitiesFromArray(
            self.iiwa, np.arange(plant.num_velocities(), dtype=float)
        ).astype(int)
        self.v_upper = plant.GetVelocityUpperLimits()[v_index]

        self.objects = {}
        if self.scenario is not None:
            self.objects = {m.instance_name: m.model for m in self.scenario.manipulands}
        else:
            for i in range(plant.num_model_instances()):
                name = plant.GetModelInstanceName(ModelInstanceIndex(i))
                if name in YCB_OBJECTS:
                    self.objects[name] = name
        self.object_bodies = {
            n: plant.get_body(plant.GetBodyIndices(plant.GetModelInstanceByName(n))[0])
            for n in self.objects
        }
        self.doors = tuple(d for d in DOORS if plant.HasBodyNamed(d))
        self.door_angles = {d: DoorAngle(d, plant) for d in self.doors}
        self._hinges = {d: plant.GetJointByName(f"{d}_hinge") for d in self.doors}

        # The scratch context: a context of the whole station, so that the plant's geometry
        # port answers queries. It is set from the blackboard before every use.
        self._root = station.CreateDefaultContext()
        self.context = plant.GetMyMutableContextFromRoot(self._root)
        self._fk_context = plant.CreateDefaultContext()
        inspector = self.query().inspector()
        self.surfaces = station_surfaces(plant, inspector)
        self._index_geometries(inspector)

    def _index_geometries(self, inspector):
        """Which model instance each collision geometry belongs to, its name, and which are
        the robot's moving parts (the arm's and the gripper's, not the welded base)."""
        plant = self.plant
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
        known = sorted(self.objects) + sorted(
            k for k, m in YCB_MODELS.items() if m in self.objects.values()
        )
        close = difflib.get_close_matches(str(name), known, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        if len(matches) > 1:
            raise ValueError(f"'{name}' is ambiguous: the station has {matches}; name one")
        raise ValueError(
            f"unknown object '{name}'; {hint}the station's objects are {sorted(self.objects)}"
        )

    def resolve_surface(self, name: str):
        """The Surface called `name`; raises ValueError naming this setup's surfaces."""
        if name in self.surfaces:
            return self.surfaces[name]
        close = difflib.get_close_matches(str(name), list(self.surfaces), n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ValueError(
            f"unknown surface '{name}'; {hint}this setup's surfaces are {list(self.surfaces)}"
        )

    def resolve_door(self, name: str) -> str:
        """`name`, if this setup has that door; else ValueError naming its doors."""
        if name in self.doors:
            return name
        raise ValueError(f"unknown door '{name}'; this setup's doors are {list(self.doors)}")

    def model_of(self, name: str) -> str:
        """The YCB model of object `name` (any name resolve_object takes)."""
        return self.objects[self.resolve_object(name)]

    # --- The scratch world ------------------------------------------------------------------

    def X_WG(self, q) -> RigidTransform:
        """The gripper's pose at arm configuration q."""
        self.plant.SetPositions(self._fk_context, self.iiwa, np.asarray(q, dtype=float))
        return self.G.CalcPoseInWorld(self._fk_context)

    def query(self):
        """The SceneGraph's QueryObject on the scratch context."""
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
                hinge.set_angle(
                    context,
                    float(
                        np.clip(
                            angle.joint_angle(angle(X)),
                            hinge.position_lower_limits()[0],
                            hinge.position_upper_limits()[0],
                        )
                    ),
                )

    def set_object_pose(self, name: str, X_WO: RigidTransform):
        """Puts object `name` at X_WO in the scratch context."""
        self.plant.SetFreeBodyPose(self.context, self.object_bodies[name], X_WO)

    def park_objects(self, names=None):
        """Moves objects (default: every one) out of the scratch world, each far below the floor
        and apart from the others, until set_world gives it a pose: an object the tree has no
        pose for is then no obstacle, instead of one where the scenario put it (in clutter, the
        pose it was dropped from, not where it lies)."""
        spot = {n: i + 1 for i, n in enumerate(self.objects)}  # each object its own spot
        for name in self.objects if names is None else names:
            name = self.resolve_object(name)
            self.set_object_pose(
                name, RigidTransform([PARKING_SPACING * spot[name], 0.0, PARKING_DEPTH])
            )

    def set_fingers(self, width: float):
        """Opens the scratch world's fingers to `width` (m, clipped to the WSG's stroke)."""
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
        query = self.query()
        robot = self._robot_geometries
        return np.array(
            [
                any(d.id_G in robot for d in query.ComputeSignedDistanceToPoint(p, margin))
                for p in p_W.T
            ],
            dtype=bool,
        ).reshape(-1)

    # --- IK and clearance -------------------------------------------------------------------

    def solve_ik(
        self,
        X_WG: RigidTransform,
        q_seed,
        *,
        ignore: str | None = None,
        min_distance: float = MOTION.ik_min_distance,
        extra_seeds: bool = True,
    ) -> ik.IkResult:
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
            result = ik.SolveGraspIK(
                self.plant,
                X_WG,
                seed,
                plant_context=self.context,
                ignore_object=ignore,
                min_distance=min_distance,
            )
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
            plant.SetFreeBodyPose(
                context, self.object_bodies[held_name], self.G.CalcPoseInWorld(context) @ X_GO
            )
        ignored = set(ignore)
        out = Clearance()
        for pair in self.query().ComputeSignedDistancePairwiseClosestPoints(NEAR):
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

    def check_plan(
        self,
        plan: PlanData,
        *,
        ignore=(),
        held=None,
        robot_clearance: float | None = None,
        held_clearance: float | None = None,
        params: MotionParams = MOTION,
    ) -> str:
        """Why the commanded path of joint-space `plan` is unsafe ("" if it is not), on the
        scratch context (set it first): motion.check_plan with this model's limits and
        clearance. The clearances default to `params.path_clearance` and
        `params.held_clearance`."""
        return motion.check_plan(
            plan,
            lambda q: self.clearance(q, ignore=ignore, held=held),
            self.q_lower,
            self.q_upper,
            params=params,
            robot_clearance=params.path_clearance if robot_clearance is None else robot_clearance,
            held_clearance=params.held_clearance if held_clearance is None else held_clearance,
        )

    def segment_clear(
        self, q_a, q_b, *, ignore=(), held=None, params: MotionParams = MOTION
    ) -> bool:
        """Whether the straight joint-space segment q_a -> q_b is clear (checked every
        `params.path_step` rad)."""
        n = int(np.ceil(np.max(np.abs(np.asarray(q_b) - q_a)) / params.path_step))
        return (
            motion.first_collision(
                lambda s: (1 - s) * np.asarray(q_a) + s * np.asarray(q_b),
                np.linspace(0.0, 1.0, n + 1)[1:],
                lambda q: self.clearance(q, ignore=ignore, held=held),
                params.path_clearance,
                params.held_clearance,
            )
            is None
        )

    def rrt_connect(
        self,
        q_start,
        q_goal,
        *,
        ignore=(),
        held=None,
        max_samples: int = 600,
        step: float = 0.25,
        seed: int = 0,
        params: MotionParams = MOTION,
    ):
        """A collision-free joint-space path q_start -> q_goal by RRT-Connect (Kuffner and
        LaValle, 2000) on the scratch context, shortened greedily; a list of knots, or None
        after `max_samples` samples. `step` (rad) is the longest edge. Seeded, so the same
        problem gives the same path. For what straight lines and waypoints cannot do, such as
        getting round an open door."""
        rng = np.random.default_rng(seed)
        q_start, q_goal = np.asarray(q_start, dtype=float), np.asarray(q_goal, dtype=float)

        def clear(a, b):
            return self.segment_clear(a, b, ignore=ignore, held=held, params=params)

        trees = ([q_start], [None]), ([q_goal], [None])  # (nodes, parent indices)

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
                if np.max(np.abs(b[0][j] - a[0][i])) < SAME_CONFIGURATION:
                    path = _branch(a, i)[::-1] + _branch(b, j)[1:]
                    if np.max(np.abs(path[0] - q_start)) > SAME_CONFIGURATION:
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

    def joint_plan(self, knots, line_lengths=None, params: MotionParams = MOTION) -> PlanData:
        """motion.joint_plan within this arm's joint and velocity limits: through `knots` (the
        first is where the arm is), each segment timed by its largest joint move (and, if
        given, its gripper line length)."""
        return motion.joint_plan(
            knots, self.q_lower, self.q_upper, self.v_upper, line_lengths, params
        )

    # --- Facts ------------------------------------------------------------------------------

    def in_hand(
        self, name: str, X_WO: RigidTransform, X_WG: RigidTransform, wsg_width: float
    ) -> tuple[bool, bool]:
        """(between, gripped): whether object `name` at X_WO is between the fingers of the
        gripper at X_WG, and whether the fingers, at `wsg_width`, are closed on it. The fingers
        may close to within FINGER_GAP of the object's width along their travel, or of the
        width of the part of it between them (geometry.width_between: a tilted object)."""
        model = self.objects[name]
        R_WO = X_WO.rotation()
        R_WG = X_WG.rotation()
        p_GO = X_WG.inverse() @ X_WO.translation()
        width = object_extent(model, R_WO, R_WG.col(0))
        depth = object_extent(model, R_WO, R_WG.col(1))
        thickness = object_extent(model, R_WO, R_WG.col(2))
        # Centred between the fingers, overlapping them along the approach by a centimetre and
        # across their width, with the fingers no closer together than the object is wide.
        overlap = min(p_GO[1] + depth / 2, GRIPPER.fingertip_y) - max(
            p_GO[1] - depth / 2, GRIPPER.palm_face_y
        )
        between = (
            abs(p_GO[0]) < CENTRED
            and overlap > MIN_OVERLAP
            and abs(p_GO[2]) < thickness / 2 + GRIPPER.finger_half_z
        )
        if between and wsg_width <= width - FINGER_GAP:
            # Closer than the object is wide: a tilted object is gripped across the part of it
            # between the fingers, which may be narrower.
            part = width_between(
                model,
                X_WG.inverse() @ X_WO,
                (GRIPPER.palm_face_y, GRIPPER.fingertip_y),
                GRIPPER.finger_half_z,
            )
            between = part is not None and wsg_width > part - FINGER_GAP
        gripped = between and MIN_GRIP_WIDTH < wsg_width < width + FINGER_GAP / 2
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

    def drop_height(self, name: str, X_WO: RigidTransform, others: dict | None = None) -> float:
        """How far (m) the bottom of object `name` at X_WO is above what is under it: the
        highest surface, or top of one of the `others` (name -> X_WO of other objects, whose
        footprints overlap its own), that it is not below; the floor, z = 0, if none. How far
        it falls if let go of there: about 0 for an object resting on a surface or on
        another object."""
        model = self.objects[name]
        p = X_WO.translation()
        bottom = p[2] - object_extent(model, X_WO.rotation(), Z_W) / 2
        under = [s.z for s in self.surfaces.values() if s.contains_xy(p)]
        radius = footprint_radius(model, X_WO)
        for other, X in (others or {}).items():
            if other == name or other not in self.objects:
                continue
            m = self.objects[other]
            q = X.translation()
            if np.hypot(*(q[:2] - p[:2])) < radius + footprint_radius(m, X):
                under.append(q[2] + object_extent(m, X.rotation(), Z_W) / 2)
        return float(
            bottom - max((z for z in under if z <= bottom + RESTING_TOLERANCE), default=0.0)
        )

    def door_is_open(self, door: str, X_WD: RigidTransform) -> bool:
        """door.door_is_open's rule: open beyond OPEN_ANGLE (60 deg)."""
        return bool(self.door_angles[door](X_WD) > OPEN_ANGLE)


def _branch(tree, i):
    """The nodes of `tree` ((nodes, parent indices)) from node i back to its root."""
    nodes, parents = tree
    out = []
    while i is not None:
        out.append(nodes[i])
        i = parents[i]
    return out


__all__ = ["Clearance", "RobotModel"]
