"""MoveHome: drive the arm to its home configuration."""

from __future__ import annotations

import numpy as np
from py_trees.common import Status

from manipulation.planning.behaviors.base import Action, Stage
from manipulation.planning.motion import AT_HOME_TOLERANCE, MOTION, MotionParams
from manipulation.planning.world import RobotModel


class MoveHome(Action):
    """Drive the arm to its home configuration (a joint-space plan, checked for clearance, the
    held object included). SUCCESS at once if it is there; FAILURE if the path is not clear."""

    def __init__(
        self, robot_model: RobotModel, name: str = "MoveHome", *, params: MotionParams = MOTION
    ):
        super().__init__(robot_model, name, params)

    def start(self) -> Status:
        q = self.q()
        if np.max(np.abs(q - self.robot.q_home)) < AT_HOME_TOLERANCE and not self.read(
            "robot_moving"
        ):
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


__all__ = ["MoveHome"]
