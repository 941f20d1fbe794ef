"""Pick (the thesis's PickDrake, 5.2.2): pick up an object from where it is, by the first of
its grasp candidates whose approach, insert and lift all plan clear."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from py_trees.common import Status
from pydrake.math import RigidTransform

from manipulation.planning import ik
from manipulation.planning.behaviors.base import Action, Stage, pose_array
from manipulation.planning.behaviors.grasps import (
    GRASPS,
    GraspParams,
    down_grasp_candidates,
    side_grasp_candidates,
)
from manipulation.planning.failure_causes import FailureCause
from manipulation.planning.geometry import object_extent
from manipulation.planning.motion import MOTION, MotionParams
from manipulation.planning.world import RobotModel
from manipulation.station import GRIPPER

logger = logging.getLogger("manipulation.planning")


@dataclasses.dataclass(frozen=True)
class PickParams:
    """How Pick grasps: its motions, its grasp candidates, and how it ranks them."""

    motion: MotionParams = MOTION
    grasps: GraspParams = GRASPS
    pregrasp_distance: float = 0.10  # m straight above the grasp, where the approach ends
    room_cap: float = 0.05  # m: grasps with more arm clearance than this rank equal
    max_grasps: int = 8  # grasps planned in full, at most


PICK = PickParams()  # the defaults


class Pick(Action):
    """PickDrake (thesis 5.2.2): pick up `object` from where it is.

    On its first tick it reads the object's pose from the blackboard and plans, from the
    current q, a pre-grasp (`pregrasp_distance` straight above the grasp), a grasp and a lift
    (`lift_height`) by IK (ik.SolveGraspIK: joint limits, 1 cm clear of the table, the cabinet
    and the other objects), trying grasps in order until all three and the paths between them
    are clear. Then, one stage per plan: `approach` (to the pre-grasp, the fingers opening),
    `insert` (straight down onto the object), `close` (the arm still), `lift` (straight up).
    RUNNING until the last stage is over; SUCCESS when the object is held; FAILURE, with the
    reason, when no grasp is feasible, the object is not between the fingers after closing, or
    it slips out during the lift (checked every tick). SUCCESS at once if it is already held.

    `grasp`: "side" (side_grasp_candidates: the gripper slightly behind the object, as
    PickDrake; the one kind that can later be put on a shelf), "top" (ik.grasp_candidates:
    from above first), "any" (side, then top), or "down" (down_grasp_candidates: from above,
    straight down or leaning, onto an object at any orientation, as in clutter); see
    `candidates` for the order.
    `surface`, where the object is, is only a name (the PDDL action's second argument).
    `max_grasps` (default `params.max_grasps`) bounds how many grasps are planned in full.
    `opening` (m, default `params.motion.wsg_open`) is how far the fingers open for the
    approach (up to the WSG's stroke, GRIPPER.max_opening).
    """

    def __init__(
        self,
        robot_model: RobotModel,
        object: str,
        surface: str | None = None,
        *,
        grasp: str = "any",
        max_grasps: int | None = None,
        name: str | None = None,
        opening: float | None = None,
        params: PickParams = PICK,
    ):
        self.object = robot_model.resolve_object(object)
        if surface is not None:
            robot_model.resolve_surface(surface)
        if grasp not in ("side", "top", "any", "down"):
            raise ValueError(f"grasp must be 'side', 'top', 'any' or 'down', got {grasp!r}")
        self.surface = surface
        self.grasp = grasp
        self.params = params
        self.max_grasps = int(params.max_grasps if max_grasps is None else max_grasps)
        opening = params.motion.wsg_open if opening is None else opening
        if not 0.0 < opening <= GRIPPER.max_opening:
            raise ValueError(f"opening must be in (0, {GRIPPER.max_opening}] m, got {opening!r}")
        self.opening = float(opening)
        self.model = robot_model.objects[self.object]
        super().__init__(robot_model, name or f"Pick({self.object})", params.motion)
        self.chosen = None  # (label, X_WG) of the grasp in use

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
        grasps = self.params.grasps
        side = (
            side_grasp_candidates(self.model, X_WO, support_z, params=grasps)
            if (self.grasp in ("side", "any"))
            else []
        )
        if self.grasp == "down":
            side = down_grasp_candidates(self.model, X_WO, opening=self.opening, params=grasps)
        by_tilt = {}
        for X, label in side:
            tilt = round(float(np.degrees(np.arcsin(-X.rotation().col(1)[2]))))
            by_tilt.setdefault(tilt, []).append((X, label))
        for group in by_tilt.values():
            scored = []
            for i, (X, label) in enumerate(group):
                r = ik.SolveGraspIK(
                    self.robot.plant,
                    X,
                    q,
                    plant_context=self.robot.context,
                    ignore_object=self.object,
                    min_distance=None,
                )
                if not r.success:
                    yield None, label, f"grasp: {r.message}"
                    continue
                room = self.robot.clearance(r.q, ignore=(self.object,)).robot
                scored.append((-round(min(room, self.params.room_cap), 3), i, X, label))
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
        return (
            self.q(),
            pose_array(poses.get(self.object)),
            str(self.read("holding")),
            *[pose_array(poses[n]) for n in sorted(poses) if n != self.object],
        )

    def start(self) -> Status:
        held = self.read("holding")
        if held == self.object:
            self.feedback_message = f"already holding {self.object}"
            return Status.SUCCESS
        if held is not None:
            return self.fail(f"the gripper already holds {held}")
        X_WO = self.pose_of(self.object)
        if X_WO is None:
            return self.fail(
                f"no pose for '{self.object}' on the blackboard (the pose bundle "
                f"has {sorted(self.read('poses'))})",
                FailureCause.NOT_PERCEIVED,
            )
        self.sync_world()
        self.robot.set_fingers(self.opening)  # the fingers open during the approach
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
        return self.fail(
            f"no feasible grasp of {self.object} ({tried} planned, "
            f"{len(failures) - tried} out of the arm's reach): "
            + " | ".join(failures[:4])
            + (" | ..." if len(failures) > 4 else ""),
            FailureCause.BLOCKED if tried == 0 else FailureCause.IK_INFEASIBLE,
        )

    def _plan_grasp(self, q, X_WG: RigidTransform, X_WO: RigidTransform):
        robot, motion = self.robot, self.motion
        # From straight above: for a side grasp, backing off along the approach would swing
        # the wrist out towards the cabinet's open doors; coming down, the open fingers pass
        # either side of the object and the palm closes on it monotonically.
        X_pre = ik.lift_pose(X_WG, self.params.pregrasp_distance)
        pre = robot.solve_ik(X_pre, q)
        if not pre.success:
            return f"pre-grasp: {pre.message}"
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        line = self.line_knots(pre.q, X_pre, X_WG, self.object, motion.ik_min_distance)
        if isinstance(line, ik.IkResult):
            return f"grasp: {line.message}"
        knots, lengths = line
        insert = robot.joint_plan(knots, lengths, params=motion)
        why = robot.check_plan(insert, ignore=(self.object,), params=motion)
        if why:
            return f"insert: {why}"
        X_lift = ik.lift_pose(X_WG, motion.lift_height)
        X_GO = X_WG.inverse() @ X_WO
        robot.set_fingers(object_extent(self.model, X_WO.rotation(), X_WG.rotation().col(0)))
        line = self.line_knots(knots[-1], X_WG, X_lift, self.object, motion.ik_min_distance)
        if isinstance(line, ik.IkResult):
            robot.set_object_pose(self.object, X_WO)
            return f"lift: {line.message}"
        lift = robot.joint_plan(*line, params=motion)
        why = robot.check_plan(lift, held=(self.object, X_GO), params=motion)
        robot.set_object_pose(self.object, X_WO)
        robot.set_fingers(self.opening)
        if why:
            return f"lift: {why}"
        return {"approach": approach, "insert": insert, "lift": lift}

    def holds(self) -> bool:
        """Whether the gripper holds the object now: the blackboard's `holding` names it."""
        return self.read("holding") == self.object

    def during(self, stage: Stage) -> Status | None:
        if stage.name == "lift" and not self.holds():
            return self.fail(
                f"{self.object} slipped out of the gripper during the lift", FailureCause.SLIPPED
            )
        return None

    def next_stage(self, stage: Stage) -> Status:
        if stage.name == "approach":
            return self.issue("insert", self.from_here(self._plans["insert"]))
        if stage.name == "insert":
            return self.hold("close", self.motion.wsg_closed)
        if stage.name == "close":
            if not self.holds():
                width = float(self.read("wsg_width"))
                return self.fail(
                    f"{self.object} is not held after closing: the fingers are "
                    f"{1000 * width:.1f} mm apart (holding "
                    f"{self.read('holding')})",
                    FailureCause.GRASP_MISSED,
                )
            return self.issue("lift", self.from_here(self._plans["lift"]))
        # lift
        if self.holds():
            self.stage = None
            self.feedback_message = f"holding {self.object}"
            logger.info(
                "%s: t = %.2f s: SUCCESS: %s", self.name, self.read("time"), self.feedback_message
            )
            return Status.SUCCESS
        return self.fail(
            f"{self.object} slipped out of the gripper during the lift", FailureCause.SLIPPED
        )


__all__ = ["PICK", "Pick", "PickParams"]
