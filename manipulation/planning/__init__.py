"""Planning and control: PlanData, RobotPlanRunner, IK, the BehaviorTree System, behaviours, STRIPS and PA-BT (thesis ch. 5)."""

from manipulation.planning.plan_data import (
    MakeJointSpacePlan,
    MakeTaskSpacePlan,
    PlanData,
    PlanType,
)
from manipulation.planning.plan_runner import PlanState, PlanStatus, RobotPlanRunner

__all__ = [
    "MakeJointSpacePlan", "MakeTaskSpacePlan", "PlanData", "PlanState", "PlanStatus", "PlanType",
    "RobotPlanRunner",
]
