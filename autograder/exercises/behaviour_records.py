"""What the behaviour exercises (planning/place_behaviour, planning/open_door) record of a
behaviour as it ticks: its status and the plan it wrote to the blackboard, as numbers the probe
saves and the grader reads back."""

from __future__ import annotations

import numpy as np

STATUS = {"SUCCESS": 0, "RUNNING": 1, "FAILURE": 2, "INVALID": 3}
STATUS_NAMES = {v: k for k, v in STATUS.items()}
PLAN_KINDS = {
    0: "nothing (None: hold still)",
    1: "PlanData.NoPlan()",
    2: "a joint-space plan",
    3: "a task-space plan",
    4: "something that is not a PlanData",
}


def gate_unless_behaviour_class(student, report, definition: str) -> bool:
    """Whether the student's `student` is a py_trees behaviour class; if not, gates the grade
    ("wrong_kind") with a message that names what it is and the cell's `definition` (e.g.
    "class Place(Action)")."""
    import py_trees

    if isinstance(student, type) and issubclass(student, py_trees.behaviour.Behaviour):
        return True
    what = student.__name__ if isinstance(student, type) else type(student).__name__
    report.gate(
        "wrong_kind",
        f"{what} is not a py_trees behaviour; define `{definition}`, as the notebook's cell does",
    )
    return False


def status_code(status) -> int:
    """A py_trees Status (or its name) as a STATUS code; anything else is INVALID."""
    return STATUS.get(getattr(status, "name", str(status)), STATUS["INVALID"])


def plan_record(plan, with_end: bool = False) -> dict:
    """What a value written to the blackboard's `plan` is (a PLAN_KINDS code), and for a plan
    its duration and, for a joint-space plan, where it starts (and ends, `with_end`)."""
    from manipulation.planning import PlanData, PlanType

    if plan is None:
        return {"plan_kind": np.array(0)}
    if not isinstance(plan, PlanData):
        return {"plan_kind": np.array(4)}
    if plan.plan_type is PlanType.kNoPlan:
        return {"plan_kind": np.array(1)}
    if plan.plan_type is PlanType.kTaskSpace:
        return {"plan_kind": np.array(3), "plan_duration": np.array(plan.duration())}
    record = {
        "plan_kind": np.array(2),
        "plan_duration": np.array(plan.duration()),
        "plan_start": plan.q(0.0),
    }
    if with_end:
        record["plan_end"] = plan.q(plan.duration())
    return record
