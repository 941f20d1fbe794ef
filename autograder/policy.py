"""A course's grading policies on Gradescope: the late policy, the visibility of each check, and
what Gradescope tells the autograder about a submission (`/autograder/submission_metadata.json`:
when it was made, the assignment's due dates, who submitted it).

The instructor sets the policies in the zip's `autograder_config.json`
(`python -m autograder gradescope --late-per-day 0.1 --late-cap 0.3 --visibility CHECK=hidden`):

    "late_policy": {"per_day": 0.1, "cap": 0.3}    (or "none", the default)
    "visibility": {"depth_to_point_cloud:points": "after_due_date", "diagram": "hidden"}

- Late: a submission made after the due date loses `per_day` of its score for each day or part
  of a day it is late, at most `cap` (Gradescope itself refuses what comes after the late due
  date). The results' output says how late it was and what it cost.
- Visibility, per check (`exercise:check`, the check's short exercise name, or the check's name
  alone, for every exercise that has it): "visible", "after_due_date", "after_published" or
  "hidden". Gradescope shows a student their total, hidden checks included, so a hidden check
  carries no points here (its score and max_score are 0; its result stays in the JSON for the
  instructor). A check that must count but stay unseen until the due date is "after_due_date".
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
from pathlib import Path

from autograder.results import VISIBILITIES, fmt

DAY = dt.timedelta(days=1)


class PolicyError(ValueError):
    """A malformed autograder_config.json policy or submission metadata file."""


@dataclasses.dataclass(frozen=True)
class LatePolicy:
    """`per_day`: the share of the score lost per day (or part of a day) late; `cap`: the most
    lost. LatePolicy() loses nothing."""

    per_day: float = 0.0
    cap: float = 0.0

    def __post_init__(self):
        for name in ("per_day", "cap"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0 <= value <= 1:
                raise PolicyError(
                    f"late_policy.{name} must be a share of the score between 0 and 1, "
                    f"got {value!r}"
                )

    @classmethod
    def from_config(cls, value) -> "LatePolicy":
        if value in (None, "none"):
            return cls()
        if not isinstance(value, dict) or set(value) - {"per_day", "cap"}:
            raise PolicyError(
                'late_policy must be "none" or {"per_day": share, "cap": share}, got '
                f"{json.dumps(value)}"
            )
        per_day = value.get("per_day", 0.0)
        return cls(per_day=per_day, cap=value.get("cap", 1.0 if per_day else 0.0))

    def to_config(self):
        return "none" if not self.per_day else {"per_day": self.per_day, "cap": self.cap}

    def penalty(self, days_late: int) -> float:
        """The share of the score lost `days_late` days late."""
        return min(self.cap, self.per_day * max(0, days_late))


@dataclasses.dataclass(frozen=True)
class Metadata:
    """What Gradescope says about the submission being graded."""

    created_at: dt.datetime
    due_date: dt.datetime | None
    late_due_date: dt.datetime | None
    user_ids: tuple[str, ...]
    previous_submissions: int

    def days_late(self) -> int:
        """Days (each part of a day counted as a whole) after the due date; 0 if on time."""
        if self.due_date is None or self.created_at <= self.due_date:
            return 0
        return math.ceil((self.created_at - self.due_date) / DAY)


def _time(value, where: str) -> dt.datetime:
    try:
        t = dt.datetime.fromisoformat(str(value))
    except ValueError:
        raise PolicyError(f"{where} is not an ISO 8601 time: {value!r}") from None
    if t.tzinfo is None:
        raise PolicyError(f"{where} has no time zone: {value!r}")
    return t


def read_metadata(path) -> Metadata | None:
    """The submission metadata at `path` (None if there is none); PolicyError, naming what is
    wrong, if it is malformed."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PolicyError(f"{path.name} is not valid JSON ({e})") from None
    if not isinstance(data, dict) or "created_at" not in data:
        raise PolicyError(f"{path.name} has no 'created_at' (the submission's time)")
    assignment = data.get("assignment") or {}
    if not isinstance(assignment, dict):
        raise PolicyError(f"{path.name}: 'assignment' is not an object")
    due = assignment.get("due_date")
    late = assignment.get("late_due_date")
    users = data.get("users") or []
    if not isinstance(users, list) or not all(isinstance(u, dict) for u in users):
        raise PolicyError(f"{path.name}: 'users' is not a list of objects")
    previous = data.get("previous_submissions") or []
    if not isinstance(previous, list):
        raise PolicyError(f"{path.name}: 'previous_submissions' is not a list")
    return Metadata(
        created_at=_time(data["created_at"], f"{path.name}: created_at"),
        due_date=None if due is None else _time(due, f"{path.name}: assignment.due_date"),
        late_due_date=None
        if late is None
        else _time(late, f"{path.name}: assignment.late_due_date"),
        user_ids=tuple(str(u["id"]) for u in users if "id" in u),
        previous_submissions=len(previous),
    )


def visibility_overrides(value) -> dict[str, str]:
    """autograder_config.json's "visibility", checked."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise PolicyError(f'"visibility" must map checks to visibilities, got {value!r}')
    for check, seen in value.items():
        if seen not in VISIBILITIES:
            raise PolicyError(
                f"the visibility of {check!r} must be one of {', '.join(VISIBILITIES)}; "
                f"got {seen!r}"
            )
    return dict(value)


def visibility_of(overrides: dict, exercise: str, check: str, default: str) -> str:
    short = exercise.rsplit("/", 1)[-1]
    for key in (f"{exercise}:{check}", f"{short}:{check}", check):
        if key in overrides:
            return overrides[key]
    return default


def apply(data: dict, late: LatePolicy, metadata: Metadata | None) -> dict:
    """Gradescope's results.json `data` with the hidden checks worth nothing and the late
    policy applied to its score (in place; returned)."""
    notes = []
    hidden = [t for t in data["tests"] if t.get("visibility") == "hidden" and t["max_score"]]
    for test in hidden:
        test["output"] = (
            f"(A hidden check carries no points: {fmt(test['score'])} of "
            f"{fmt(test['max_score'])} here, for the instructor.)\n" + test["output"]
        ).rstrip()
        test["score"], test["max_score"] = 0, 0
    score = round(sum(t["score"] for t in data["tests"]), 3)
    if late.per_day and metadata is None:
        notes.append("No submission metadata: the late policy could not be applied.")
    elif late.per_day and metadata is not None:
        days = metadata.days_late()
        lost = late.penalty(days)
        if days:
            notes.append(
                f"Submitted {days} day{'s' * (days != 1)} after the due date: "
                f"-{100 * lost:g} % ({fmt(round(score * lost, 3))} of {fmt(score)} points; "
                f"{100 * late.per_day:g} % a day, at most {100 * late.cap:g} %)."
            )
            score = round(score * (1 - lost), 3)
            data["tests"].append(
                {
                    "name": "late submission",
                    "score": 0,
                    "max_score": 0,
                    "status": "failed",
                    "output": notes[-1],
                    "visibility": "visible",
                }
            )
    data["score"] = score
    if notes:
        data["output"] = "\n".join(notes + [data.get("output", "")]).rstrip()
    return data


__all__ = [
    "LatePolicy",
    "Metadata",
    "PolicyError",
    "apply",
    "read_metadata",
    "visibility_of",
    "visibility_overrides",
]
