"""Picks on the poses that bin1's cloud bears out, for the full stack (trees.MakeClutterTree with
a cloud ledger and `well_seen`), before any grasp chosen on the cloud alone.

A pose is well seen when at least POSE_SUPPORT of its model's points lie within 1 cm of the
last look's cloud of bin1 (perception's `cloud_support`). The cameras
see about half of an object in the pile, and over the full stack's looks at seeded piles such
a pose was rarely more than 2 cm off (ADD-S), where the poses with less support were often
several centimetres off. A grasp on a well-seen pose closes across the object's middle; one
chosen on the cloud alone may take an edge or a flank and slip.

ChooseWellSeen chooses among the well-seen objects, and WellSeenPick plans its pick with no
other object in its planning world: its grasps are screened against the cloud instead
(`split_at`): the target's points must lie between the fingers (`between_fingers`), and the
others, its neighbours' points, out of the gripper's way (`gripper_overlap`). The neighbours'
estimated poses are often centimetres off in a pile, and a phantom neighbour overlapping the
target's grasps blocked every one of them. It squeezes as the cloud's picks do, and the tree
drops what it holds over bin2 as they do (cloud.DropInBin2)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.math import RigidTransform
from scipy.spatial import cKDTree

from manipulation.perception import cloud_support, model_point_cloud
from manipulation.perception.grasp_rules import MIN_POINTS
from manipulation.planning.behaviors import MOTION, PICK, RobotModel
from manipulation.planning.failure_causes import PLANNING_FAILURES
from manipulation.station import GRIPPER
from manipulation.tasks.clutter.behaviors import ChooseNext
from manipulation.tasks.clutter.cloud import CLOUD_SQUEEZE, HELD_WIDTH
from manipulation.tasks.clutter.ledger import CloudLedger, ClutterLedger
from manipulation.tasks.clutter.picking import (
    CLUTTER_MIN_DISTANCE,
    NEIGHBOUR_OVERLAP,
    ClutterPick,
    pregrasp,
)

POSE_SUPPORT = 0.4  # share of the model's points near the cloud: the pose is well seen
SUPPORT_POINTS = 500  # model points per object
# m: the cloud's points this close to the target's model at its pose are the target's (its
# pose is seldom more than 2 cm off when well seen, and the fingers open 8 mm from it).
TARGET_RADIUS = 0.015
TARGET_POINTS = 2000  # model points per object, 7 mm apart on the cracker box
OVERLAP_POINTS = 3  # gripper_overlap's depth is that of this deepest point
OVERLAP_STEP = 0.01  # m between the gripper's poses checked on the way down
OVERLAP_REACH = 0.2  # m: the gripper's boxes lie within this of G's origin
# The target's points of the cloud between the fingers at a grasp, at least (as many as a
# grasp on the cloud asks): fewer, and the pose is off where the fingers would close.
HELD_POINTS = MIN_POINTS


@functools.cache
def _support_points(model: str) -> np.ndarray:
    return model_point_cloud(model, SUPPORT_POINTS)


@functools.cache
def _target_points(model: str) -> np.ndarray:
    return model_point_cloud(model, TARGET_POINTS)


def pose_support(robot_model: RobotModel, cloud: CloudLedger, name: str, X_WO) -> float:
    """The share of object `name`'s model points at X_WO near the last look's cloud of bin1
    (`cloud.bin1_points`; perception's `cloud_support`); 0 before a look or when nothing is
    near."""
    points = cloud.bin1_points
    if points is None or not points.shape[1]:
        return 0.0
    return cloud_support(points, _support_points(robot_model.objects[name]), X_WO) or 0.0


class ChooseWellSeen(ChooseNext):
    """ChooseNext among the objects whose pose the last look at bin1's cloud bears out
    (`pose_support` at least POSE_SUPPORT) and that were not tried since the robot last moved
    something (`tried_since_the_pile_moved`): SUCCESS; FAILURE (and None) when none is, or
    while the gripper holds something (the tree's other branches deal with that: ChooseNext
    sends it to its Place, and counts its failures there)."""

    held_first = False

    def __init__(self, ledger: ClutterLedger, cloud: CloudLedger, name: str = "ChooseWellSeen"):
        super().__init__(ledger, name)
        self.cloud = cloud

    def candidates(self, poses: dict) -> list[str]:
        if self.read("holding") is not None:
            return []
        robot, tried = self.ledger.robot, tried_since_the_pile_moved(self.ledger, self.cloud)
        return [
            n
            for n in self.ledger.order(poses)
            if n not in tried and pose_support(robot, self.cloud, n, poses[n]) >= POSE_SUPPORT
        ]


def tried_since_the_pile_moved(ledger: ClutterLedger, cloud: CloudLedger) -> set[str]:
    """The objects with an attempt on their pose since the last attempt (on a pose or on the
    cloud, a pick or a stir) that moved the arm into the pile: one that planned no grasp
    (PLANNING_FAILURES) plans none again until then. The estimates shift from look to look by
    more than ClutterLedger.blocked allows (1 cm or 5 degrees), and each try costs a look."""
    attempts = [a for a in ledger.attempts + cloud.attempts if a.outcome != "running"]
    moved = [a.t_end for a in attempts if a.outcome not in PLANNING_FAILURES]
    since = max(moved, default=-np.inf)
    return {a.object for a in ledger.attempts if a.t_start >= since}


# A pick on a well-seen pose squeezes as CloudPick does, with the whole force limit: closing to
# 0 squeezes an object 90 mm wide with 18 N, and a sugar box slid out of it on the carry.
SQUEEZING = dataclasses.replace(PICK, motion=dataclasses.replace(MOTION, wsg_closed=CLOUD_SQUEEZE))


class WellSeenPick(ClutterPick):
    """ClutterPick of an object at its well-seen pose whose planning world holds no other
    object, and whose grasps are screened against bin1's cloud of the last look instead. Its
    points within TARGET_RADIUS of the target's model at its pose are the target's: a grasp
    with fewer than HELD_POINTS of them between the fingers (`between_fingers`) is not tried,
    the pose being off where they would close. The other points are the neighbours', as the
    cameras saw them. A grasp whose fingers or palm would go into those points
    (`gripper_overlap`, at the grasp and all the way down from the pre-grasp) by more than
    NEIGHBOUR_OVERLAP is not tried; one that goes into them by less is tried after those that
    keep CLUTTER_MIN_DISTANCE from them (the fingers push the neighbour aside). The
    neighbours' estimated poses are often centimetres off in a pile, and a phantom neighbour
    overlapping the target's grasps blocked every one of them. The fingers squeeze as
    CloudPick's do (SQUEEZING), and the pick holds what they hold (`holds`)."""

    def __init__(self, robot_model: RobotModel, object: str, cloud: CloudLedger, **options):
        options.setdefault("params", SQUEEZING)
        super().__init__(robot_model, object, **options)
        self.cloud = cloud
        self._target = self._neighbours = np.zeros((3, 0))

    def holds(self) -> bool:
        """Whether the gripper holds the target (the blackboard's `holding`) or, holding no
        object the tracker knows of, stands more than HELD_WIDTH open on something: the target
        at a pose the tracker had not caught up with where the fingers closed. DropInBin2
        carries whatever the gripper holds, as after a pick on the cloud."""
        holding = self.read("holding")
        return holding == self.object or (
            holding is None and float(self.read("wsg_width")) > HELD_WIDTH
        )

    def sync_world(self):
        super().sync_world()  # the objects at their poses; then all but the target away
        self.robot.park_objects([n for n in self.robot.objects if n != self.object])

    def candidates(self, X_WO: RigidTransform, q):
        self._target, self._neighbours = split_at(self.robot, self.cloud, self.object, X_WO)
        yield from super().candidates(X_WO, q)

    def _screen(self, i: int, X: RigidTransform, label: str, X_WO: RigidTransform, q):
        opening = self.opening_for(X, X_WO)
        held = between_fingers(self._target, X, opening)
        if held < HELD_POINTS:
            return f"grasp: the cloud shows {held} points of it between the fingers", None
        overlap = gripper_overlap(self._neighbours, X, pregrasp(X), opening)
        if overlap > NEIGHBOUR_OVERLAP:
            return (
                f"grasp: the gripper would go {1000 * overlap:.0f} mm into the cloud's neighbours"
            ), None
        why, entry = super()._screen(i, X, label, X_WO, q)
        if entry is None or overlap < -CLUTTER_MIN_DISTANCE:
            return why, entry
        _, *rest, label = entry
        return why, (True, *rest, label + ", pushing a neighbour's points")


def split_at(
    robot_model: RobotModel, cloud: CloudLedger, name: str, X_WO: RigidTransform
) -> tuple[np.ndarray, np.ndarray]:
    """The points (3, N) of the last look's cloud of bin1 within TARGET_RADIUS of object
    `name`'s model at X_WO, and the others: (the target's, its neighbours'), as the cameras
    saw them."""
    points = cloud.bin1_points
    if points is None or not points.shape[1]:
        return np.zeros((3, 0)), np.zeros((3, 0))
    p_WM = X_WO @ _target_points(robot_model.objects[name])
    d, _ = cKDTree(p_WM.T).query(points.T, distance_upper_bound=TARGET_RADIUS)
    near = d <= TARGET_RADIUS
    return points[:, near], points[:, ~near]


def between_fingers(p_W: np.ndarray, X_WG: RigidTransform, opening: float) -> int:
    """How many of the points p_W (3, N) lie between the fingers of the gripper at X_WG, open
    `opening` apart (from the palm's face to the fingertips, across the fingers' width)."""
    g = GRIPPER
    x, y, z = X_WG.inverse() @ np.asarray(p_W, dtype=float).reshape(3, -1)
    inside = (
        (np.abs(x) < opening / 2)
        & (y >= g.palm_face_y)
        & (y <= g.fingertip_y)
        & (np.abs(z) <= g.finger_half_z)
    )
    return int(np.count_nonzero(inside))


def gripper_overlap(
    p_W: np.ndarray, X_WG: RigidTransform, X_WPre: RigidTransform, opening: float
) -> float:
    """How far (m) the gripper (its fingers `opening` apart, and its palm) goes past the points
    p_W (3, N) on the straight way down from X_WPre to X_WG, in the OVERLAP_POINTS-th deepest
    point; -inf with fewer points near. A point that a finger or the palm passes on the way is
    as deep as that box's leading face is past it at the grasp, along the approach: the
    cameras see the neighbours' tops, and their solid is below. A point no box passes is as
    deep as minus its least distance to one (along one axis) on the way. A stray point or two
    of a noisy cloud does not block a grasp."""
    reach = np.linalg.norm(X_WPre.translation() - X_WG.translation()) + OVERLAP_REACH
    p_W = p_W[:, np.linalg.norm(p_W - X_WG.translation()[:, None], axis=0) < reach]
    if p_W.shape[1] < OVERLAP_POINTS:
        return -np.inf
    p_G = X_WG.inverse() @ p_W
    along = X_WG.rotation().inverse() @ (X_WPre.translation() - X_WG.translation())
    steps = max(1, int(np.ceil(np.linalg.norm(along) / OVERLAP_STEP)))
    deepest = np.full(p_G.shape[1], -np.inf)
    for centre, half in _gripper_boxes(opening):
        passed = np.zeros(p_G.shape[1], dtype=bool)
        nearest = np.full(p_G.shape[1], -np.inf)
        for t in np.linspace(0.0, 1.0, steps + 1):
            d = p_G - t * along[:, None] - centre[:, None]  # seen from the box on its way down
            inside = np.min(half[:, None] - np.abs(d), axis=0)
            passed |= inside >= 0
            np.maximum(nearest, inside, out=nearest)
        past = half[1] - (p_G[1] - centre[1])  # the leading face past the point, at the grasp
        np.maximum(deepest, np.where(passed, past, nearest), out=deepest)
    return float(np.sort(deepest)[-OVERLAP_POINTS])


def _gripper_boxes(opening: float) -> list:
    """The gripper's boxes in G, (centre, half sizes), with its fingers `opening` apart: the
    two fingers and the palm."""
    g = GRIPPER
    half_y = g.finger_length / 2
    finger = np.array([g.finger_thickness / 2, half_y, g.finger_half_z])
    x = opening / 2 + g.finger_thickness / 2
    return [
        (np.array([x, g.palm_face_y + half_y, 0.0]), finger),
        (np.array([-x, g.palm_face_y + half_y, 0.0]), finger),
        (np.zeros(3), np.array([g.body_half_x, g.palm_face_y, g.body_half_z])),
    ]


__all__ = [
    "HELD_POINTS",
    "OVERLAP_POINTS",
    "OVERLAP_REACH",
    "OVERLAP_STEP",
    "POSE_SUPPORT",
    "SQUEEZING",
    "SUPPORT_POINTS",
    "TARGET_POINTS",
    "TARGET_RADIUS",
    "ChooseWellSeen",
    "WellSeenPick",
    "between_fingers",
    "gripper_overlap",
    "split_at",
    "pose_support",
    "tried_since_the_pile_moved",
]
