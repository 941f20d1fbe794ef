"""What a grade is: checks with a name, a weight, a score and feedback; and how it is written
(the JSON of `grade --json`, a row of `batch`'s CSV, and Gradescope's results.json).

Gradescope's schema (https://gradescope-autograders.readthedocs.io/en/latest/specs/):
top-level `score`, `output`, `visibility`, `stdout_visibility`, `execution_time` and `tests`,
each test with `name`, `score`, `max_score`, `status` ("passed"/"failed"), `output` and
`visibility` ("visible", "hidden", "after_due_date" or "after_published").
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

VISIBILITIES = ("visible", "hidden", "after_due_date", "after_published")


@dataclass
class CheckResult:
    """One check: `score` out of `weight` (partial credit allowed), and feedback a student can
    act on. `visibility` is Gradescope's: a hidden check still counts, but a student sees it only
    when the instructor publishes it."""

    name: str
    weight: float
    score: float
    feedback: str = ""
    visibility: str = "visible"
    # A continuous measure behind the score, for a leaderboard: {"name", "value", "order"
    # ("desc": higher ranks higher, or "asc")}, or None.
    measure: dict | None = None

    def __post_init__(self):
        if self.visibility not in VISIBILITIES:
            raise ValueError(f"visibility {self.visibility!r} is not one of {VISIBILITIES}")
        if self.measure is not None:
            value = float(self.measure["value"])
            order = self.measure.get("order", "desc")
            if order not in ("asc", "desc"):
                raise ValueError(f"a measure's order is 'asc' or 'desc', not {order!r}")
            self.measure = {
                "name": str(self.measure["name"]),
                "value": round(value, 6) if math.isfinite(value) else 0.0,
                "order": order,
            }
        # Scores are the grader's own arithmetic, but clamp anyway: a NaN or a score above the
        # weight must never reach a grade book.
        s = float(self.score)
        self.score = round(min(max(s if math.isfinite(s) else 0.0, 0.0), self.weight), 3)

    @property
    def passed(self) -> bool:
        return self.score >= self.weight - 1e-9


@dataclass
class GradeResult:
    """A graded submission."""

    exercise: str
    submission: str
    checks: list[CheckResult] = field(default_factory=list)
    # Notebook-level feedback: cells that failed or timed out, what to implement, warnings.
    messages: list[str] = field(default_factory=list)
    isolation: str = ""
    seconds: float = 0.0
    sha256: str = ""
    # Each code cell's fate, as the sandboxed runner reported it ({index, status, error}):
    # for feedback and for instructors; never part of the score.
    cells: list = field(default_factory=list)

    @property
    def score(self) -> float:
        return round(sum(c.score for c in self.checks), 3)

    @property
    def max_score(self) -> float:
        return round(sum(c.weight for c in self.checks), 3)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["score"], d["max_score"] = self.score, self.max_score
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "GradeResult":
        checks = [CheckResult(**c) for c in d.get("checks", [])]
        return cls(
            exercise=d["exercise"],
            submission=d["submission"],
            checks=checks,
            messages=list(d.get("messages", [])),
            isolation=d.get("isolation", ""),
            seconds=d.get("seconds", 0.0),
            sha256=d.get("sha256", ""),
            cells=list(d.get("cells", [])),
        )

    def report(self) -> str:
        """The text a student reads: the total, then one line per check and its feedback."""
        lines = [f"{self.exercise}: {fmt(self.score)} / {fmt(self.max_score)}"]
        lines += [f"  ! {m}" for m in self.messages]
        width = max((len(c.name) for c in self.checks), default=0)
        for c in self.checks:
            mark = "ok " if c.passed else "-- "
            hidden = " (hidden)" if c.visibility != "visible" else ""
            lines.append(f"  {mark}{c.name.ljust(width)}  {fmt(c.score)} / {fmt(c.weight)}{hidden}")
            for line in c.feedback.splitlines():
                lines.append(f"       {line}")
        return "\n".join(lines)

    def to_gradescope_tests(self, prefix: str = "") -> list[dict]:
        tests = []
        for c in self.checks:
            tests.append(
                {
                    "name": f"{prefix}{c.name}",
                    "score": c.score,
                    "max_score": c.weight,
                    "status": "passed" if c.passed else "failed",
                    "output": c.feedback,
                    "visibility": c.visibility,
                }
            )
        return tests


def fmt(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".") if x != int(x) else str(int(x))


def gradescope_results(
    results: list[GradeResult], messages: list[str] = (), seconds: float = 0.0
) -> dict:
    """Gradescope's results.json for one submission (one or more graded notebooks)."""
    tests = []
    for r in results:
        prefix = f"{r.exercise}: " if len(results) > 1 else ""
        if r.messages:
            tests.append(
                {
                    "name": f"{prefix}notebook",
                    "score": 0,
                    "max_score": 0,
                    "status": "passed",
                    "output": "\n".join(r.messages),
                    "visibility": "visible",
                }
            )
        tests.extend(r.to_gradescope_tests(prefix))
    output = "\n".join(
        list(messages) + [f"{r.exercise}: {fmt(r.score)} / {fmt(r.max_score)}" for r in results]
    )
    data = {
        "score": round(sum(r.score for r in results), 3),
        "output": output,
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "execution_time": round(seconds, 1),
        "tests": tests,
    }
    board = [
        {**c.measure, "name": (f"{r.exercise}: " if len(results) > 1 else "") + c.measure["name"]}
        for r in results
        for c in r.checks
        if c.measure is not None
    ]
    if board:
        data["leaderboard"] = board
    return data


def write_json_atomic(path: str | os.PathLike, data) -> None:
    """Writes JSON to `path` through a temporary file and a rename, so a reader never sees half
    a file (and a file someone put there before is replaced, not appended to)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
