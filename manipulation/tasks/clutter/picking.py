"""Pick and Place for clutter (planning.behaviors): ClutterPick grasps an object from above
where the objects lie close to each other and to the bin's walls, and BinPlace lets it go into
a bin, turning the gripper about the vertical if that helps, and onto the pile once the floor
is full. Both act on the object's pose (ground truth, or the full stack's estimate)."""

from __future__ import annotations

import dataclasses

import numpy as np
from py_trees.common import Status
from pydrake.math import RigidTransform, RotationMatrix

from manipulation.planning import ik
from manipulation.planning.behaviors import (
    MOTION,
    PICK,
    Z_W,
    Pick,
    Place,
    RobotModel,
    down_grasp_candidates,
    footprint_radius,
    object_extent,
)
from manipulation.station import GRIPPER

# The fingers open up to the WSG's full stroke to grasp from above: the sugar box and the potted
# meat can lying flat are 89 and 82 mm wide, too wide for room either side of Pick's 100 mm.
OPENING_MARGIN = 0.008  # m between each open finger and the object, for a pick
PICK_SHIFTS = (0.0, 0.025, -0.025)  # m off the object's centre (down_grasp_candidates)
# The approach's lean (down_grasp_candidates; positive: the palm towards the robot). The steep
# leans reach the far side of bin1, beyond a vertical approach, and keep the palm off the wall
# that an object lies against: with them most objects of a settled pile have a grasp that
# passes the IK screen (not a cracker box lying flat, too wide for the stroke every way: a stir
# tips it on end, stirring.stir_strokes).
PICK_TILTS_DEG = (0.0, 20.0, -20.0, 40.0, 55.0, 70.0)
PICK_MAX_GRASPS = 8  # grasps planned in full, of those that pass the IK screen
PICK_CLOSINGS = 8  # closing directions screened per tilt, the best first
CLUTTER_MIN_DISTANCE = 0.004  # m, robot to everything, at every IK knot of a pick in clutter
# m: a grasp whose fingers would overlap the target's neighbours (never the bins) by up to this
# is still tried, after every grasp that does not: going down, the fingers push them aside.
# In a pile two objects that lie against each other otherwise block each other for good.
NEIGHBOUR_OVERLAP = 0.012
LEVEL_CLOSING = 0.05  # |z| of a closing direction below which the fingers close level
PLACE_TURNS_DEG = (0.0, 90.0, -90.0, 180.0)
PILE_STEP = 0.04  # m between the spots tried on the pile, once bin2's floor is full
PILE_CLEARANCE = 0.01  # m above the pile's top where the object is let go of


def pregrasp(X_WG: RigidTransform) -> RigidTransform:
    """Where a grasp from above starts its insert, PICK.pregrasp_distance from X_WG: straight
    above it when the fingers close level (they come down either side of the object), back
    along the approach when the closing is inclined (across a leaning box: coming straight down,
    the lower finger would meet the box's upper face; along the approach it slides under)."""
    if abs(X_WG.rotation().col(0)[2]) < LEVEL_CLOSING:
        return ik.lift_pose(X_WG, PICK.pregrasp_distance)
    return ik.pregrasp_pose(X_WG, PICK.pregrasp_distance)


class ClutterPick(Pick):
    """Pick (grasp="down") for an object in clutter, where the objects lie close to each other
    and to the bin's walls:

    - grasps from above (down_grasp_candidates, leaning by PICK_TILTS_DEG), the fingers opened
      only OPENING_MARGIN wider than the object each side;
    - each grasp screened by IK without clearance at the grasp, at the pre-grasp above it and
      at the lift's end (the far side of a bin is at the edge of the arm's reach, and the
      pre-grasp and the lift are higher still), then tried in order, those with
      CLUTTER_MIN_DISTANCE of room first, then those that lift the object clear of the rims,
      and last those whose fingers push a neighbour aside (they overlap other objects, by
      NEIGHBOUR_OVERLAP at most, and nothing else);
    - planned as Pick plans (approach, insert, close, lift) but from the screened
      configurations, with CLUTTER_MIN_DISTANCE instead of Pick's 1 cm at every IK knot (the
      paths are still checked for PATH_CLEARANCE), and lifted until the object's lowest point
      is at `lift_to` (m, in W: clear above the bins' rims), or where that is out of reach by
      MOTION.lift_height."""

    def __init__(
        self, robot_model: RobotModel, object: str, *, lift_to: float | None = None, **options
    ):
        options.setdefault("opening", GRIPPER.max_opening)
        options.setdefault("max_grasps", PICK_MAX_GRASPS)
        super().__init__(robot_model, object, grasp="down", **options)
        self.max_opening = self.opening
        self.lift_to = lift_to
        self._seeds, self._pushing = {}, {}

    def opening_for(self, X_WG: RigidTransform, X_WO: RigidTransform) -> float:
        """How far to open the fingers for grasp X_WG of the object at X_WO."""
        width = object_extent(self.model, X_WO.rotation(), X_WG.rotation().col(0))
        return float(min(self.max_opening, width + 2 * OPENING_MARGIN))

    def candidates(self, X_WO: RigidTransform, q):
        scored, self._seeds, closings = [], {}, {}
        self._pushing, ready = {}, 0
        for i, (X, label) in enumerate(
            down_grasp_candidates(
                self.model,
                X_WO,
                opening=self.max_opening,
                tilts_deg=PICK_TILTS_DEG,
                shifts=PICK_SHIFTS,
            )
        ):
            # The first few closings of each tilt (a closing, its shifts and turns count as
            # one).
            tilt = label.split(",")[1]
            key = (tilt, label.split(" closing at ")[1].split(" (")[0])
            closings.setdefault(tilt, set()).add(key)
            if len(closings[tilt]) > PICK_CLOSINGS:
                continue
            why, entry = self._screen(i, X, label, X_WO, q)
            if entry is None:
                yield None, label, why
                continue
            scored.append(entry)
            # Pick plans max_grasps at most, the best first: once that many have room, reach
            # and lift (they sort first, in this order), no later candidate would be planned.
            ready += not any(entry[:3])
            if ready >= self.max_grasps:
                break
        for *_, X, label in sorted(scored, key=lambda s: s[:4]):
            yield X, label, ""

    def _screen(self, i: int, X: RigidTransform, label: str, X_WO: RigidTransform, q):
        """Grasp X (candidate `i`) screened by IK at the grasp, the pre-grasp and the lift's end:
        (why not, None), or (None, its entry, sorted on in `candidates`); records its seeds."""
        robot = self.robot
        robot.set_fingers(self.opening_for(X, X_WO))
        grasp = ik.SolveGraspIK(
            robot.plant,
            X,
            q,
            plant_context=robot.context,
            ignore_object=self.object,
            min_distance=None,
        )
        if not grasp.success:
            return f"grasp: {grasp.message}", None
        # The gripper's pose is the grasp's: if the gripper itself is in something there,
        # no arm configuration can help (but a neighbour can be pushed aside a little).
        room = robot.clearance(grasp.q, ignore=(self.object,))
        push = room.gripper < CLUTTER_MIN_DISTANCE
        if push and not self._pushes_only_neighbours(grasp.q, room):
            return (
                f"grasp: the gripper would be {1000 * room.gripper:.1f} mm "
                f"from a collision ({room.gripper_pair})"
            ), None
        pre = ik.SolveGraspIK(
            robot.plant,
            pregrasp(X),
            grasp.q,
            plant_context=robot.context,
            min_distance=None,
        )
        if not pre.success:
            return f"pre-grasp: {pre.message}", None
        above = robot.clearance(pre.q)
        if above.gripper < CLUTTER_MIN_DISTANCE:
            return (
                f"pre-grasp: the gripper would be {1000 * above.gripper:.1f} "
                f"mm from a collision ({above.gripper_pair})"
            ), None
        # And the lift's end: far out in bin1, a vertical gripper cannot reach far above
        # the grasp, and a grasp whose object cannot be lifted out is no use.
        lifted, lift = self._lifted(X, X_WO, pre.q)
        if lifted is None:
            return f"lift: {lift.message}", None
        self._seeds[_key(X)] = (grasp.q, pre.q)
        self._pushing[_key(X)] = push
        return None, (
            push,
            min(room.robot, above.robot) < CLUTTER_MIN_DISTANCE,
            lifted < self._lift_heights(X_WO)[0],
            i,
            X,
            label + (", pushing a neighbour" if push else ""),
        )

    def _lifted(self, X: RigidTransform, X_WO: RigidTransform, q_pre):
        """(The first of `_lift_heights` grasp X lifts to by IK, or None; the last IK result.)"""
        robot = self.robot
        lifted = None
        for height in self._lift_heights(X_WO):
            lift = ik.SolveGraspIK(
                robot.plant,
                ik.lift_pose(X, height),
                q_pre,
                plant_context=robot.context,
                min_distance=None,
            )
            if lift.success:
                lifted = height
                break
        return lifted, lift

    def _others(self) -> tuple:
        return tuple(o for o in self.robot.objects if o != self.object)

    def _pushes_only_neighbours(self, q, room) -> bool:
        """Whether the gripper at q overlaps only other objects (never the bins or the robot's
        surroundings), by NEIGHBOUR_OVERLAP at most."""
        if room.gripper < -NEIGHBOUR_OVERLAP:
            return False
        fixed = self.robot.clearance(q, ignore=self._others() + (self.object,))
        return fixed.gripper >= CLUTTER_MIN_DISTANCE

    def _lift_heights(self, X_WO: RigidTransform) -> list[float]:
        """How far up from the grasp a lift goes (m), in order: until the object clears the
        rims (`lift_to`), or else by MOTION.lift_height."""
        heights = [MOTION.lift_height]
        if self.lift_to is not None:
            bottom = X_WO.translation()[2] - object_extent(self.model, X_WO.rotation(), Z_W) / 2
            if self.lift_to - bottom > MOTION.lift_height:
                heights.insert(0, self.lift_to - bottom)
        return heights

    def _plan_grasp(self, q, X_WG: RigidTransform, X_WO: RigidTransform):
        robot, name = self.robot, self.object
        # Pick opens the fingers to `self.opening` on the approach: this grasp's.
        self.opening = self.opening_for(X_WG, X_WO)
        robot.set_fingers(self.opening)
        q_grasp, q_pre = self._seeds.get(_key(X_WG), (q, q))
        X_pre = pregrasp(X_WG)
        pre = robot.solve_ik(X_pre, q_pre, min_distance=CLUTTER_MIN_DISTANCE)
        if not pre.success:
            return f"pre-grasp: {pre.message}"
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        push = self._pushing.get(_key(X_WG), False)
        # A grasp that pushes a neighbour aside goes down through it: no clearance from the
        # neighbours at the knots, but the path is checked twice, clear of everything else and
        # into the neighbours by NEIGHBOUR_OVERLAP at most.
        line = self.line_knots(pre.q, X_pre, X_WG, name, None if push else CLUTTER_MIN_DISTANCE)
        if isinstance(line, ik.IkResult):
            return f"grasp: {line.message}"
        knots, lengths = line
        insert = robot.joint_plan(knots, lengths)
        why = robot.check_plan(insert, ignore=(name,) + (self._others() if push else ()))
        if not why and push:
            why = robot.check_plan(insert, ignore=(name,), robot_clearance=-NEIGHBOUR_OVERLAP)
        if why:
            return f"insert: {why}"
        # Up until the object clears the rims, or (a tall object, out of reach up there) by
        # MOTION.lift_height, and the transit takes it over the rim.
        heights = self._lift_heights(X_WO)
        X_GO = X_WG.inverse() @ X_WO
        robot.set_fingers(object_extent(self.model, X_WO.rotation(), X_WG.rotation().col(0)))
        why = ""
        try:
            for height in heights:
                line = self.line_knots(
                    knots[-1],
                    X_WG,
                    ik.lift_pose(X_WG, height),
                    name,
                    None if push else CLUTTER_MIN_DISTANCE,
                )
                if isinstance(line, ik.IkResult):
                    why = why or line.message
                    continue
                lift = robot.joint_plan(*line)
                if push:  # it starts among the neighbours it pushed
                    problem = robot.check_plan(
                        lift, ignore=self._others(), held=(name, X_GO)
                    ) or robot.check_plan(
                        lift,
                        held=(name, X_GO),
                        robot_clearance=-NEIGHBOUR_OVERLAP,
                        held_clearance=-NEIGHBOUR_OVERLAP,
                    )
                else:
                    problem = robot.check_plan(lift, held=(name, X_GO))
                if not problem:
                    return {"approach": approach, "insert": insert, "lift": lift}
                why = why or problem
        finally:
            robot.set_object_pose(name, X_WO)
            robot.set_fingers(self.opening)
        return f"lift: {why}"


def _key(X: RigidTransform) -> tuple:
    return tuple(np.round(X.GetAsMatrix34().reshape(-1), 9))


class BinPlace(Place):
    """Place into a bin: as Place, but at each spot the gripper may also turn about the
    vertical (PLACE_TURNS_DEG, in order) with the object in it (a grasp from above leans away
    from the robot at bin1, which is the wrong way at bin2; in a bin the object's yaw does not
    matter); and when the bin's floor has no free spot left, onto the pile, where it is lowest
    (its top under the object's footprint, PILE_CLEARANCE above it). If the object still reads
    as held once the fingers have opened, they open to the full stroke before the retreat."""

    def spots(self, X_WO: RigidTransform) -> list[np.ndarray]:
        spots = super().spots(X_WO)
        if spots:
            return spots
        s = self.surface
        radius = footprint_radius(self.model, X_WO)
        margin = radius + 0.01  # inside the walls
        out = []
        for x in np.arange(-s.half_x + margin, s.half_x - margin + 1e-9, PILE_STEP):
            for y in np.arange(-s.half_y + margin, s.half_y - margin + 1e-9, PILE_STEP):
                p_W = s.X_WS @ np.array([x, y, 0.0])
                height = self._pile_top(p_W[:2], radius) - s.z
                out.append(
                    (round(height, 2), round(abs(np.linalg.norm(p_W[:2]) - 0.5), 2), p_W[:2])
                )
        out.sort(key=lambda o: o[:2])
        return [o[2] for o in out]

    def _pile_top(self, p_xy, radius: float) -> float:
        """The highest top (z in W) of the other objects in the bin that a circle of `radius`
        at p_xy overlaps; the floor's if none."""
        s, top = self.surface, self.surface.z
        for name, X in self.read("poses").items():
            if name == self.object or name not in self.robot.objects:
                continue
            model = self.robot.objects[name]
            p = X.translation()
            if s.contains_xy(p, margin=-0.1) and np.linalg.norm(p[:2] - p_xy) < (
                radius + footprint_radius(model, X)
            ):
                top = max(top, p[2] + object_extent(model, X.rotation(), Z_W) / 2)
        return float(top)

    def _plan_spot(self, q, X_WG, X_GO, X_WO, p_xy):
        surface = self.surface
        top = self._pile_top(p_xy, footprint_radius(self.model, X_WO))
        if top > surface.z + 1e-6:
            # Place puts the object down on its surface: here, the pile's top.
            raised = surface.X_WS.translation() + [0.0, 0.0, top + PILE_CLEARANCE - surface.z]
            self.surface = dataclasses.replace(
                surface, X_WS=RigidTransform(surface.X_WS.rotation(), raised)
            )
        first = None
        try:
            for turn in PLACE_TURNS_DEG:
                R_WG = RotationMatrix.MakeZRotation(np.radians(turn)) @ X_WG.rotation()
                plans = super()._plan_spot(
                    q, RigidTransform(R_WG, X_WG.translation()), X_GO, X_WO, p_xy
                )
                if not isinstance(plans, str):
                    return plans
                first = first or plans
        finally:
            self.surface = surface
        return f"{first} (and {len(PLACE_TURNS_DEG) - 1} turns of the gripper)"

    def next_stage(self, stage) -> Status:
        # A box gripped skew, across its corners, can span more than the fingers open to let
        # go (MOTION.wsg_open) and still read as held after the release; the full stack's tracker
        # would then carry it away with the hand. The fingers open to the full stroke first.
        if stage.name == "release" and self.read("holding") == self.object:
            return self.hold("release wide", GRIPPER.max_opening)
        if stage.name == "release wide":
            return self.issue("retreat", self.from_here(self._plans["retreat"]))
        return super().next_stage(stage)


__all__ = [
    "CLUTTER_MIN_DISTANCE",
    "NEIGHBOUR_OVERLAP",
    "OPENING_MARGIN",
    "PICK_CLOSINGS",
    "PICK_MAX_GRASPS",
    "PICK_SHIFTS",
    "PICK_TILTS_DEG",
    "PILE_CLEARANCE",
    "PILE_STEP",
    "PLACE_TURNS_DEG",
    "BinPlace",
    "ClutterPick",
]
