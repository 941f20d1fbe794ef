"""Picks on the poses that bin1's cloud bears out, for the full stack (trees.MakeClutterTree with
a cloud ledger and `well_seen`), before any grasp chosen on the cloud alone.

A pose is well seen when at least POSE_SUPPORT of its model's points lie within 1 cm of the
last look's cloud of bin1 (perception's `cloud_support`). The cameras
see about half of an object in the pile, and over the full stack's looks at seeded piles such
a pose was rarely more than 2 cm off (ADD-S), where the poses with less support were often
several centimetres off. A grasp on a well-seen pose closes across the object's middle; one
chosen on the cloud alone may take an edge or a flank and slip.

ChooseWellSeen chooses among the well-seen objects, and WellSeenPick plans its pick in a world
that leaves out the neighbours whose poses the cloud does not bear out (less than
NEIGHBOUR_SUPPORT): such a pose is likelier wrong than right, and a phantom neighbour
overlapping the target's grasps would block every one of them. It squeezes as the cloud's
picks do, and the tree drops what it holds over bin2 as they do (cloud.DropInBin2)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from manipulation.perception import FIT_FRACTION, cloud_support, model_point_cloud
from manipulation.planning.behaviors import MOTION, PICK, RobotModel
from manipulation.planning.failure_causes import PLANNING_FAILURES
from manipulation.tasks.clutter.behaviors import ChooseNext
from manipulation.tasks.clutter.cloud import CLOUD_SQUEEZE
from manipulation.tasks.clutter.ledger import CloudLedger, ClutterLedger
from manipulation.tasks.clutter.picking import ClutterPick

POSE_SUPPORT = 0.4  # share of the model's points near the cloud: the pose is well seen
# Below this share a neighbour's pose is left out of the pick's planning world: the share the
# refinement's check (perception.fits_the_cloud) asks of a pose.
NEIGHBOUR_SUPPORT = FIT_FRACTION
SUPPORT_POINTS = 500  # model points per object


@functools.cache
def _support_points(model: str) -> np.ndarray:
    return model_point_cloud(model, SUPPORT_POINTS)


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
    """ClutterPick whose planning world leaves out the other objects whose poses the last look
    at bin1's cloud does not bear out (`pose_support` under NEIGHBOUR_SUPPORT), and whose
    fingers squeeze as CloudPick's do (SQUEEZING)."""

    def __init__(self, robot_model: RobotModel, object: str, cloud: CloudLedger, **options):
        options.setdefault("params", SQUEEZING)
        super().__init__(robot_model, object, **options)
        self.cloud = cloud

    def sync_world(self):
        super().sync_world()  # the objects at their poses; then the unsupported ones away
        poses = self.read("poses")
        self.robot.park_objects(
            [
                n
                for n, X in poses.items()
                if n != self.object
                and n in self.robot.objects
                and pose_support(self.robot, self.cloud, n, X) < NEIGHBOUR_SUPPORT
            ]
        )


__all__ = [
    "NEIGHBOUR_SUPPORT",
    "POSE_SUPPORT",
    "SQUEEZING",
    "SUPPORT_POINTS",
    "ChooseWellSeen",
    "WellSeenPick",
    "pose_support",
    "tried_since_the_pile_moved",
]
