"""Why an action failed, as a name a report can count: every Action that fails says which cause
(`Action.fail(reason, cause)`), and the clutter-clearing ledger and benchmark read the cause,
never the message text, so rewording a message moves nothing between categories."""

import enum

import py_trees
from py_trees.common import Status


class FailureCause(enum.StrEnum):
    """The causes of a failed action or attempt. The values are the names the task reports and
    the benchmark's tables use."""

    NO_GRASP = "no_grasp"  # no grasp fits the object's shape or the cloud
    BLOCKED = "blocked"  # grasps fit, but none could be planned in reach
    IK_INFEASIBLE = "ik_infeasible"  # the planned grasps failed (IK, or no clear path)
    GRASP_MISSED = "grasp_missed"  # not held after closing
    SLIPPED = "slipped"  # lost during the lift
    DROPPED_IN_TRANSIT = "dropped_in_transit"  # lost on the way to the target
    PLACE_INFEASIBLE = "place_infeasible"  # no spot on the target could be planned
    PLACED_OFF_TARGET = "placed_off_target"  # let go of, and not on the target surface
    STAGE_TIMEOUT = "stage_timeout"  # a motion did not finish (the arm blocked)
    ATTEMPT_TIMEOUT = "attempt_timeout"  # an attempt ran past its time limit
    NOT_PERCEIVED = "not_perceived"  # no pose for the object
    NOT_PICKED = "not_picked"  # (from the cloud) still in the bin at the end
    OTHER = "other"  # anything else (a bad blackboard, a shut door)
    TIMEOUT = "timeout"  # the whole task's time ran out during it
    SIMULATION_FAILED = "simulation_failed"  # the simulation stopped on a non-finite state


# The failures of an attempt that never moved the arm: no grasp (or path to one) was planned.
# Every other attempt was executed: the gripper went in, whatever came of it.
PLANNING_FAILURES = (
    FailureCause.NO_GRASP,
    FailureCause.BLOCKED,
    FailureCause.IK_INFEASIBLE,
    FailureCause.NOT_PERCEIVED,
)


def failed_action(behaviour: py_trees.behaviour.Behaviour) -> tuple[str, FailureCause]:
    """(reason, cause) of the failed action in `behaviour`'s subtree: the deepest behaviour that
    failed with a reason. A repeated failure's "(unchanged) " prefix is left out of the reason."""
    failed = [
        b
        for b in behaviour.iterate()
        if b.status == Status.FAILURE and getattr(b, "failure_reason", "")
    ]
    if not failed:
        return "failed without a reason", FailureCause.OTHER
    reason = failed[-1].failure_reason.removeprefix("(unchanged) ")
    return reason, FailureCause(getattr(failed[-1], "failure_cause", None) or FailureCause.OTHER)


__all__ = ["PLANNING_FAILURES", "FailureCause", "failed_action"]
