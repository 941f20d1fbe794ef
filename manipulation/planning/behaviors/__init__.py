"""The behaviours a BehaviorTree System ticks (thesis 5.2.2): conditions that read the
blackboard, and the actions Pick (the thesis's PickDrake), Place, MoveHome and OpenDoor that
plan joint-space and task-space motions for the RobotPlanRunner.

Blackboard keys (written by the BehaviorTree System before every tick, see behavior_tree.py):
`q`, `v`, `tau_external` (7 each), `wsg_width` (m), `wsg_force` (N), `poses` (name -> X_WO, the
doors' body poses too), `time` (s), and the derived facts `robot_moving`, `holding` (object name
or None), `gripper_empty`, `on` (object -> surface or None), `door_open` (door -> bool),
`plan_finished`. Actions write `plan` (PlanData, or None to hold still) and `wsg_command` (m).

Conditions return SUCCESS or FAILURE at once. Actions run in stages, one plan each, every plan
starting at the blackboard's `q` (the runner refuses plans that jump); a stage is over when its
plan's duration has passed, the arm has stopped and it is where the plan ends. An action that
cannot go on returns FAILURE with the reason in `feedback_message` and a FailureCause.
Each action takes its tunables as `params=` (MotionParams, PickParams, PlaceParams,
DoorParams).
"""

from manipulation.planning.behaviors.base import (
    READ_KEYS,
    WRITE_KEYS,
    Action,
    Behavior,
    BlackboardError,
    Condition,
    Stage,
)
from manipulation.planning.behaviors.conditions import (
    MOVING_SPEED,
    AtHome,
    DoorOpen,
    GripperEmpty,
    Holding,
    On,
    Reachable,
    RobotMoving,
)
from manipulation.planning.behaviors.door import DOOR, STAGES, DoorParams, OpenDoor
from manipulation.planning.behaviors.factories import make_action, make_condition
from manipulation.planning.behaviors.grasps import (
    GRASPS,
    GraspParams,
    down_grasp_candidates,
    side_grasp_candidates,
)
from manipulation.planning.behaviors.move_home import MoveHome
from manipulation.planning.behaviors.pick import PICK, Pick, PickParams
from manipulation.planning.behaviors.place import PLACE, Place, PlaceParams
from manipulation.planning.geometry import (
    DOORS,
    SURFACES,
    Z_W,
    Surface,
    footprint_radius,
    object_extent,
    object_up_axis,
    station_surfaces,
)
from manipulation.planning.motion import AT_HOME_TOLERANCE, MOTION, MotionParams, joint_spline
from manipulation.planning.world import Clearance, RobotModel

__all__ = [
    "AT_HOME_TOLERANCE",
    "Action",
    "AtHome",
    "Behavior",
    "BlackboardError",
    "Clearance",
    "Condition",
    "DOOR",
    "DOORS",
    "DoorOpen",
    "DoorParams",
    "GRASPS",
    "GraspParams",
    "GripperEmpty",
    "Holding",
    "MOTION",
    "MOVING_SPEED",
    "MotionParams",
    "MoveHome",
    "On",
    "OpenDoor",
    "PICK",
    "PLACE",
    "Pick",
    "PickParams",
    "Place",
    "PlaceParams",
    "READ_KEYS",
    "Reachable",
    "RobotModel",
    "RobotMoving",
    "STAGES",
    "SURFACES",
    "Stage",
    "Surface",
    "WRITE_KEYS",
    "Z_W",
    "down_grasp_candidates",
    "footprint_radius",
    "joint_spline",
    "make_action",
    "make_condition",
    "object_extent",
    "object_up_axis",
    "side_grasp_candidates",
    "station_surfaces",
]
