"""What a class's grades become: a standalone HTML feedback page per submission, and a gradebook
CSV for the course's LMS.

- `feedback_page(result)`: one HTML file, no scripts or outside files, that a student can open
  anywhere: the exercise, the total, the notebook's messages, then each check's score and
  feedback. A check that is not "visible" shows its score only once published (its feedback is
  left out, as on Gradescope). `batch` writes one beside each result's JSON.
- `python -m autograder gradebook grades.csv --out gradebook.csv [--roster roster.csv]`: one
  row per student and one column per exercise, in Canvas's import layout (Student, ID, SIS User
  ID, SIS Login ID, Section, then "<exercise> (<points>)" columns, after a "Points Possible"
  row). A submission's student is the first folder of its path in the batch (`alice/icp.ipynb`),
  or the file's stem when it has no folder; the roster (a CSV with an `id` column, and
  optionally `name`, `sis_id`, `login`, `section`) names them and lists the students without a
  submission. A student with several submissions of one exercise gets the highest score.
"""

from __future__ import annotations

import csv
import html
from pathlib import Path

from autograder.results import GradeResult, fmt

ROSTER_COLUMNS = ("id", "name", "sis_id", "login", "section")
CANVAS_FIXED = ["Student", "ID", "SIS User ID", "SIS Login ID", "Section"]

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 50rem; margin: 2rem auto; color: #222; }
h1 { font-size: 1.4rem; } .total { font-size: 1.2rem; }
table { border-collapse: collapse; width: 100%; } td, th { padding: .4rem; vertical-align: top;
  border-bottom: 1px solid #ddd; text-align: left; }
.ok { color: #17702f; } .lost { color: #a33; } pre { white-space: pre-wrap; margin: 0; }
.message { background: #fff4e0; padding: .5rem; margin: .3rem 0; }
"""


class GradebookError(ValueError):
    """A malformed grades CSV or roster."""


def feedback_page(result: GradeResult, title: str = "") -> str:
    """The standalone HTML page of one graded submission."""
    e = html.escape
    rows = []
    for c in result.checks:
        mark = "ok" if c.passed else "lost"
        if c.visibility == "visible":
            feedback = f"<pre>{e(c.feedback)}</pre>"
        else:
            feedback = "<em>shown when your instructor publishes the grades</em>"
        rows.append(
            f'<tr><td>{e(c.name)}</td><td class="{mark}">{fmt(c.score)} / {fmt(c.weight)}</td>'
            f"<td>{feedback}</td></tr>"
        )
    messages = "".join(f'<div class="message">{e(m)}</div>' for m in result.messages)
    heading = e(title or result.exercise)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{heading}: {fmt(result.score)} / {fmt(result.max_score)}</title>"
        f"<style>{_STYLE}</style></head><body>"
        f"<h1>{heading}</h1><p>{e(result.submission)}</p>"
        f'<p class="total">{fmt(result.score)} / {fmt(result.max_score)}</p>{messages}'
        "<table><tr><th>check</th><th>score</th><th>feedback</th></tr>"
        + "".join(rows)
        + "</table></body></html>\n"
    )


def student_of(submission: str) -> str:
    """The student a batch submission id belongs to: its first folder, else its file stem."""
    parts = Path(submission).parts
    return parts[0] if len(parts) > 1 else Path(submission).stem


def read_roster(path) -> dict[str, dict]:
    """The roster's students by id, in its order; GradebookError naming what is wrong."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            if reader.fieldnames is None or "id" not in reader.fieldnames:
                raise GradebookError(
                    f"{path.name} has no 'id' column (its columns: "
                    f"{', '.join(reader.fieldnames or []) or 'none'}); the roster needs an id "
                    f"per student, and may have {', '.join(ROSTER_COLUMNS[1:])}"
                )
            students = {}
            for line, row in enumerate(reader, start=2):
                sid = (row.get("id") or "").strip()
                if not sid:
                    raise GradebookError(f"{path.name}, line {line}: no id")
                if sid in students:
                    raise GradebookError(
                        f"{path.name}, line {line}: the id {sid!r} is there twice "
                        f"(first on line {students[sid]['_line']}); each student once"
                    )
                students[sid] = {k: (row.get(k) or "").strip() for k in ROSTER_COLUMNS} | {
                    "_line": line
                }
    except OSError as e:
        raise GradebookError(f"cannot read the roster {path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise GradebookError(f"the roster {path.name} is not UTF-8 text") from None
    return students


def read_grades(path) -> list[dict]:
    """The rows of a batch's CSV that were graded."""
    from autograder.batch import read_rows

    path = Path(path)
    if not path.exists():
        raise GradebookError(f"no grades CSV at {path} (write one with `autograder batch`)")
    rows = read_rows(path)
    if not rows:
        raise GradebookError(f"{path.name} holds no graded submission")
    return rows


def gradebook(grades_csv, out, roster=None, say=print) -> list[dict]:
    """Writes the Canvas-style gradebook of `grades_csv` to `out`; returns its student rows.
    Submissions of students missing from the roster are left out, each named by `say`."""
    from autograder.exercises import get

    rows = read_grades(grades_csv)
    students = read_roster(roster) if roster is not None else {}
    best: dict[tuple[str, str], float] = {}
    exercises: dict[str, float] = {}
    for row in rows:
        try:
            score, max_score = float(row["score"]), float(row["max_score"])
        except (TypeError, ValueError):
            raise GradebookError(
                f"{Path(grades_csv).name}: the row of {row['submission']} has no numeric score"
            ) from None
        exercises[row["exercise"]] = max(exercises.get(row["exercise"], 0.0), max_score)
        sid = student_of(row["submission"])
        key = (sid, row["exercise"])
        best[key] = max(best.get(key, 0.0), score)
    order = list(students) if students else []
    for sid, _ in best:
        if sid not in order:
            if students:
                say(f"not in the roster, left out of the gradebook: {sid}")
                continue
            order.append(sid)
    names = sorted(exercises)
    headers = []
    for name in names:
        try:
            title = get(name).title or name
        except Exception:  # noqa: BLE001 - an exercise this checkout does not have
            title = name
        headers.append(f"{title} ({name})")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    written = []
    with open(out, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CANVAS_FIXED + headers)
        writer.writerow(["Points Possible", "", "", "", ""] + [fmt(exercises[n]) for n in names])
        for sid in order:
            info = students.get(sid, {})
            scores = [best.get((sid, n)) for n in names]
            line = [info.get("name") or sid, sid, info.get("sis_id", ""), info.get("login", "")]
            line += [info.get("section", "")] + ["" if s is None else fmt(s) for s in scores]
            writer.writerow(line)
            written.append(dict(zip(CANVAS_FIXED + headers, line)))
    say(f"wrote {out}: {len(written)} students, {len(names)} exercises")
    return written


__all__ = [
    "CANVAS_FIXED",
    "GradebookError",
    "feedback_page",
    "gradebook",
    "read_roster",
    "student_of",
]
