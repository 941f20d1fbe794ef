"""Planning and control: PlanData, RobotPlanRunner, IK, the BehaviorTree System, behaviours,
STRIPS and PA-BT (thesis ch. 5)."""

from manipulation.planning.behavior_tree import BehaviorTree
from manipulation.planning.behaviors import (
    AtHome,
    DoorOpen,
    GripperEmpty,
    Holding,
    MoveHome,
    On,
    Pick,
    Place,
    Reachable,
    RobotModel,
    RobotMoving,
)
from manipulation.planning.ik import (
    IkResult,
    PickIkResult,
    SolveGraspIK,
    SolvePickIK,
    grasp_candidates,
    grasp_pose_for_object,
    lift_pose,
    pregrasp_pose,
)
from manipulation.planning.pa_bt import (
    ActionTemplate,
    GrownTree,
    SymbolicAction,
    SymbolicCondition,
    SymbolicWorld,
    grow_tree,
    load_pddl,
    tick_tree,
)
from manipulation.planning.plan_data import (
    MakeJointSpacePlan,
    MakeTaskSpacePlan,
    PlanData,
    PlanType,
)
from manipulation.planning.plan_runner import PlanState, PlanStatus, RobotPlanRunner
from manipulation.planning.stowing import (
    MakeFeedForwardStowingTree,
    MakePaBtStowingTree,
    MakeStowingTree,
)
from manipulation.planning.strips import (
    GroundAction,
    Literal,
    PlanningError,
    feed_forward_tree,
    solve,
)

__all__ = [
    "MakeJointSpacePlan",
    "MakeTaskSpacePlan",
    "PlanData",
    "PlanState",
    "PlanStatus",
    "PlanType",
    "RobotPlanRunner",
    "IkResult",
    "PickIkResult",
    "SolveGraspIK",
    "SolvePickIK",
    "grasp_candidates",
    "grasp_pose_for_object",
    "lift_pose",
    "pregrasp_pose",
    "GroundAction",
    "Literal",
    "PlanningError",
    "feed_forward_tree",
    "solve",
    "ActionTemplate",
    "GrownTree",
    "SymbolicAction",
    "SymbolicCondition",
    "SymbolicWorld",
    "grow_tree",
    "load_pddl",
    "tick_tree",
]
__all__ += [
    "AtHome",
    "BehaviorTree",
    "DoorOpen",
    "GripperEmpty",
    "Holding",
    "MakeFeedForwardStowingTree",
    "MakePaBtStowingTree",
    "MakeStowingTree",
    "MoveHome",
    "On",
    "Pick",
    "Place",
    "Reachable",
    "RobotModel",
    "RobotMoving",
]
