"""OpenDoor's parameters: how it grasps a cabinet door's handle, pulls the door round its hinge
and times its stages (`DoorParams`), and their defaults (`DOOR`). The numbers of the motions it
shares with the other actions are `motion.MotionParams`'.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from manipulation.planning.motion import MOTION, MotionParams


@dataclasses.dataclass(frozen=True)
class DoorParams:
    """How OpenDoor grasps the handle (a vertical cylinder 25 mm proud of the door's slab) and
    pulls. The fingers' commands and hold time, the line speed and the shortest motion are
    `motion`'s. Where its plans differ from the other actions', so do its numbers: its approach
    is paced_joint_plan's cubic, which nothing slows for the joints' velocity limits (the
    actions' joint_plan is), so it moves slower than MotionParams.joint_speed; its clearance
    is sampled `checks_per_segment` times a segment rather than every `path_step` rad, so it
    keeps a wider `path_clearance`; its pre-grasp backs off along the pitched approach, not
    straight up as Pick's does; and a stage ends on `plan_finished`, with `stage_slack` for the
    arm that drags the door round.

    The approach is pitched down onto the handle: the wrist then sits higher and farther back,
    away from the elbow's limit that a level approach runs into at the closed door. The
    pre-shape is narrow: the two handles are 4 cm apart, and wider fingers would put the
    neighbouring door's handle between them too.
    """

    motion: MotionParams = MOTION
    # Where the pull aims: well past OPEN_ANGLE, and short of where backing out from the handle
    # would take the wrist (joint 6) to its limit (at about 80° with this grasp).
    target_angle: float = np.radians(75.0)  # rad
    # The grasp.
    handle_radius: float = 0.005  # m
    # The handle's axis at this G y (m): the fingertips (0.118) stop short of the slab (0.025
    # behind the axis).
    handle_depth: float = 0.095
    # deg, tried in this order: 35 puts the fingertips on the slab, 65 the palm on the handle.
    approach_pitches_deg: tuple = (50.0, 55.0)
    grasp_width: float = 0.03  # m, the pre-shape: 10 mm each side of the handle
    closed_below: float = 0.004  # m: fingers closed this far under the handle's width missed
    closed_above: float = 0.008  # m: ... and this far over it
    pregrasp_distance: float = 0.08  # m back from the grasp along the approach
    retreat_distance: float = 0.08  # m out from the door's face; the fingers clear at 0.051
    reach_tolerance: float = 0.01  # m, between where a line should end and the gripper
    # The pull.
    min_door_motion: float = np.radians(5.0)  # rad: less during a pull, the door did not move
    open_margin: float = np.radians(5.0)  # rad past OPEN_ANGLE a pull must be able to reach
    arc_step: float = np.radians(5.0)  # rad between the pull's knots and arc IK checks
    # Timing.
    joint_speed: float = 0.5  # rad/s, average, of the largest joint move of the approach
    min_segment: float = 0.3  # s, of each segment of the approach
    min_approach: float = 2.0  # s, of the approach in all
    door_speed: float = 0.2  # rad/s, average, of the door during the pull
    min_pull: float = 3.0  # s, of the pull
    task_space_slowdown: float = 1.5  # task-space plans take this much longer than the speeds
    stage_slack: float = 10.0  # s past a plan's end before the stage counts as stuck
    # IK margins.
    pregrasp_clearance: float = 0.01  # m, arm to everything, at the pre-grasp
    path_clearance: float = 0.005  # m, arm to everything, along the approach
    start_slack: float = 1e-3  # m: the approach may start this much closer than it ends
    door_clearance: float = 0.005  # m, the swinging door to any object (it must not push one)
    via_radius: float = 0.35  # m from the base's axis: the approach's waypoint
    grasp_clearance: float = 0.002  # m: the fingertips come within 6 mm of the slab by design
    max_arc_joint_step: float = 0.6  # rad between IK knots: more means the arm would flip
    joint_limit_margin: float = 0.1  # rad kept from every limit along the arc and the retreat
    line_step: float = 0.05  # m between IK knots on a gripper line (and line_turn rad)
    line_turn: float = 0.2  # rad
    checks_per_segment: int = 12  # clearance samples per segment of the approach
    retreat_checks: int = 4  # IK checks along the retreat from the pull's end


DOOR = DoorParams()  # the defaults


__all__ = ["DOOR", "DoorParams"]
