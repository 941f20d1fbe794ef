"""Stirring the pile on the objects' poses: the tree on poses (trees.MakeClutterTree without a
cloud, as on ground truth) stirs bin1 as the cloud trees do when nothing it knows of can be
picked: every object left in bin1 blocked by its neighbours or the walls, or too wide for the
gripper every way. The stir (stirring.StirBin1) needs the tops of the pile; here they come from
`pose_cloud`, the objects' model surfaces at their poses, in place of the cameras' cloud.

A stir on poses is called for (`pose_stir_called_for`) when no object in bin1 is worth a try
(ClutterLedger.order is empty) but some there have attempts left (MAX_ATTEMPTS), at most
STIRS_PER_CLEAR times since the last cleared object and MAX_STIRS in a run. A stir moves the
pile, and the objects it blocked are worth a try again (ClutterLedger.blocked)."""

from __future__ import annotations

import functools

import numpy as np
from py_trees.common import Status
from pydrake.perception import PointCloud

from manipulation.perception import make_point_cloud
from manipulation.perception.models import model_point_cloud
from manipulation.planning.behaviors import Behavior, Condition, RobotModel
from manipulation.tasks.clutter.bins import SOURCE_BIN, where
from manipulation.tasks.clutter.ledger import MAX_ATTEMPTS, CloudLedger, ClutterLedger
from manipulation.tasks.clutter.stirring import MAX_STIRS

POSE_CLOUD_POINTS = 3000  # points drawn on each object's surface (a few mm apart)
STIRS_PER_CLEAR = 3  # stirs on poses since the last cleared object, at most


@functools.lru_cache(maxsize=None)
def _model_points(model: str) -> np.ndarray:
    return model_point_cloud(model, POSE_CLOUD_POINTS)


def pose_cloud(robot_model: RobotModel, poses: dict) -> PointCloud:
    """The surfaces of the objects at `poses` (instance name -> X_WO; names that are not the
    robot model's objects are left out) as one Drake PointCloud in W."""
    parts = [
        X.multiply(_model_points(robot_model.objects[n]))
        for n, X in sorted(poses.items())
        if n in robot_model.objects
    ]
    return make_point_cloud(np.hstack(parts) if parts else np.zeros((3, 0)))


def pose_stir_called_for(ledger: ClutterLedger, stirs: CloudLedger, poses: dict):
    """(Whether the pile should be stirred now, why): see the module docstring. A stir that is
    running is called for until it ends."""
    if stirs.current is not None:
        return True, "a stir is running"
    if ledger.current is not None:
        return False, f"moving {ledger.current.object}"
    made = stirs.stirs()
    if len(made) >= MAX_STIRS:
        return False, f"{MAX_STIRS} stirs made"
    clears = [a.t_end for a in ledger.attempts if a.outcome == "cleared"]
    since = [s for s in made if not clears or s.t_start >= max(clears)]
    if len(since) >= STIRS_PER_CLEAR:
        return False, f"{len(since)} stirs since the last cleared object"
    order = ledger.order(poses)
    if order:
        return False, f"worth a try: {order}"
    left = sorted(
        n
        for n in ledger.objects
        if n in poses
        and where(ledger.bins, poses[n]) == SOURCE_BIN
        and ledger.failures(n) < MAX_ATTEMPTS
    )
    if not left:
        return False, "nothing in bin1 that a stir could help"
    return True, f"nothing can be picked, and a stir may free {left}"


class PoseStirCalledFor(Condition):
    """SUCCESS when a stir on poses is called for (pose_stir_called_for)."""

    def __init__(self, ledger: ClutterLedger, stirs: CloudLedger, name="PoseStirCalledFor?"):
        super().__init__(name)
        self.ledger, self.stirs = ledger, stirs

    def check(self):
        return pose_stir_called_for(self.ledger, self.stirs, self.read("poses"))


class NothingToStir(Condition):
    """SUCCESS when no stir runs and none is called for (pose_stir_called_for): with Bin1Done,
    the tree on poses is done."""

    def __init__(self, ledger: ClutterLedger, stirs: CloudLedger, name="NothingToStir?"):
        super().__init__(name)
        self.ledger, self.stirs = ledger, stirs

    def check(self):
        called, why = pose_stir_called_for(self.ledger, self.stirs, self.read("poses"))
        return not called, why


class ReadBin1FromPoses(Behavior):
    """Takes the look a stir needs from the objects' poses (pose_cloud; no camera, no arm in
    it) into the stirs' ledger (CloudLedger.look): SUCCESS."""

    def __init__(self, robot_model: RobotModel, stirs: CloudLedger, name="ReadBin1FromPoses"):
        super().__init__(name)
        self.robot, self.stirs = robot_model, stirs

    def _update(self):
        self.stirs.look(pose_cloud(self.robot, self.read("poses")), float(self.read("time")))
        self.feedback_message = f"{self.stirs.bin1_points.shape[1]} points in bin1"
        return Status.SUCCESS


__all__ = [
    "POSE_CLOUD_POINTS",
    "STIRS_PER_CLEAR",
    "NothingToStir",
    "PoseStirCalledFor",
    "ReadBin1FromPoses",
    "pose_cloud",
    "pose_stir_called_for",
]
