"""`python -m autograder batch DIR --out grades.csv --workers N`: a whole class.

Every notebook under DIR (a submission's id is its path relative to DIR) is graded in its own
sandbox, N at a time, with a progress bar. Each result is written as soon as it is known: a row
appended to the CSV (flushed to disk), and the full feedback in `grades.results/` beside it, as
JSON and as a standalone HTML page for the student (`gradebook.feedback_page`). A rerun skips
every submission whose row is there, whole, with the same SHA-256: a re-submitted notebook is
graded again, and a batch killed half-way resumes where it stopped (a row cut off by the kill is
graded again); the CSV is rewritten at the end with one row per submission, sorted.

The CSV's columns: submission, exercise, score, max_score, one column per check (the checks of
the exercises in the batch), status ("graded", "not graded" or "error: ..."), seconds,
isolation, sha256, similarity and similar_to (the largest share of this submission's code found
in another's or in the library's, and whose: `autograder/similarity.py`, computed over the whole
folder once every notebook is graded), feedback (the JSON file).
"""

from __future__ import annotations

import csv
import hashlib
import os
import re
import sys
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from autograder import paths
from autograder.exercises import all_exercises, get
from autograder.grade import SubmissionError, grade_notebook, read_notebook, which_exercise
from autograder.gradebook import feedback_page, student_of
from autograder.results import GradeResult, write_json_atomic

FIXED = ["submission", "exercise", "score", "max_score"]
TRAILING = ["status", "seconds", "isolation", "sha256", "similarity", "similar_to", "feedback"]
SHA = re.compile(r"^[0-9a-f]{64}$")


def find_submissions(directory: Path) -> list[Path]:
    return sorted(
        p for p in directory.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts and p.is_file()
    )


def read_rows(path: Path) -> list[dict]:
    """The CSV's complete rows: a row cut off by a crash (it ends before its feedback file's
    name, the last column, is whole) is dropped, and its submission graded again."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return [
        r
        for r in rows
        if r.get("submission")
        and SHA.match(r.get("sha256") or "")
        and (r.get("feedback") or "").endswith(".json")
        and None not in r  # a row with more fields than the header is not one of ours
    ]


def _columns(exercises) -> list[str]:
    checks = []
    for exercise in exercises:
        for spec in exercise.checks:
            short = exercise.name.rsplit("/", 1)[-1]
            column = spec.name if len(exercises) == 1 else f"{short}:{spec.name}"
            if column not in checks:
                checks.append(column)
    return FIXED + checks + TRAILING


def _row(result: GradeResult, submission: str, columns, feedback: Path, status: str) -> dict:
    row = {c: "" for c in columns}
    row.update(
        submission=submission,
        exercise=result.exercise,
        score=result.score,
        max_score=result.max_score,
        status=status,
        seconds=round(result.seconds, 1),
        isolation=result.isolation,
        sha256=result.sha256,
        feedback=str(feedback),
    )
    short = result.exercise.rsplit("/", 1)[-1]
    for c in result.checks:
        for key in (c.name, f"{short}:{c.name}"):
            if key in row:
                row[key] = c.score
    return row


def _guard_hide(candidates) -> list[Path]:
    """Paths to hide from student code, minus any that holds the course itself."""
    needed = [paths.ROOT.resolve(), Path(sys.prefix).resolve()]
    out = []
    for p in candidates:
        p = Path(p).resolve()
        if not any(n == p or p in n.parents for n in needed):
            out.append(p)
    return out


# s: how long a batch tries to reach a Dask scheduler's address before it gives up.
DASK_TIMEOUT = 20.0


def run_batch(
    directory,
    out_csv,
    workers: int = 1,
    exercise: str | None = None,
    isolation: str = "auto",
    timeout: float | None = None,
    progress: bool = True,
    log=None,
    probe_timeout: float | None = None,
    dask=None,
    variants: bool = False,
    roster=None,
    dask_timeout: float | None = None,
) -> list[dict]:
    """Grades every notebook under `directory`; returns the CSV's rows. `dask`: None (a pool
    of `workers` threads here, each grade in its own sandbox process), or a Dask cluster
    (`_run_dask`; `dask_timeout`: how long (s) to try to reach a scheduler's address, by
    default DASK_TIMEOUT)."""
    from tqdm import tqdm

    directory, out_csv = Path(directory).resolve(), Path(out_csv).resolve()
    results_dir = out_csv.with_suffix(".results")
    results_dir.mkdir(parents=True, exist_ok=True)
    if not directory.is_dir():
        raise BatchError(f"{directory} is not a folder of submissions")
    submissions = find_submissions(directory)
    if not submissions:
        raise BatchError(f"no notebooks (*.ipynb) under {directory}")
    done = {r["submission"]: r for r in read_rows(out_csv)}

    # The exercise of each submission, decided up front (it fixes the CSV's columns).
    which = {}
    for path in submissions:
        try:
            which[path] = which_exercise(path, read_notebook(path), exercise)
        except SubmissionError:
            try:
                which[path] = which_exercise(path, None, exercise)
            except SubmissionError:
                which[path] = None
    used = sorted({e.name for e in which.values() if e is not None}) or sorted(all_exercises())
    columns = _columns([get(n) for n in used])
    previous = list(done.values())
    # Rewrite the CSV with this batch's columns, keeping the rows already done.
    _rewrite(out_csv, columns, previous)

    todo = []
    for path in submissions:
        rel = path.relative_to(directory).as_posix()
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
        if done.get(rel, {}).get("sha256") == sha:
            continue
        todo.append((path, rel))
    lock = threading.Lock()
    hide = _guard_hide([directory, results_dir, out_csv])
    students = None
    if roster is not None:
        from autograder.gradebook import read_roster

        students = read_roster(roster)  # GradebookError (a ValueError) names what is wrong

    def record(path: Path, rel: str, graded: tuple[dict, str]) -> dict:
        """Writes one grade (grade_one's) to its JSON, its page and a row of the CSV."""
        data, status = graded
        result = GradeResult.from_dict(data)
        ex = which[path]
        feedback = results_dir / (re.sub(r"[^A-Za-z0-9._-]+", "_", rel) + ".json")
        result.submission = rel
        write_json_atomic(feedback, result.to_dict())
        _write_text_atomic(
            feedback.with_suffix(".html"), feedback_page(result, ex.title if ex else "")
        )
        row = _row(result, rel, columns, feedback.relative_to(out_csv.parent), status)
        with lock:
            with open(out_csv, "a", newline="") as f:
                csv.DictWriter(f, columns).writerow(row)
                f.flush()
                os.fsync(f.fileno())
        return row

    def arguments(path: Path, rel: str) -> tuple:
        ex = which[path]
        student = student_of(rel) if variants else None
        return (
            path,
            rel,
            ex.name if ex else exercise,
            isolation,
            timeout,
            hide,
            probe_timeout,
            student,
            None if students is None else sorted(students),
        )

    rows = {r["submission"]: r for r in previous}
    bar = tqdm(
        total=len(todo),
        desc="grading",
        unit="notebook",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    if len(submissions) - len(todo):
        bar.write(
            f"{len(submissions) - len(todo)} of {len(submissions)} submissions already "
            f"graded in {out_csv.name}; grading {len(todo)}"
        )

    def done_one(row: dict) -> None:
        rows[row["submission"]] = row
        bar.set_postfix_str(f"{row['submission']}: {row['score']}/{row['max_score']}")
        bar.update(1)
        if log:
            log(row)

    if dask is not None:
        _run_dask(todo, arguments, record, done_one, dask, workers, dask_timeout)
    else:
        with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
            futures = {pool.submit(grade_one, *arguments(p, rel)): (p, rel) for p, rel in todo}
            for future in as_completed(futures):
                done_one(record(*futures[future], future.result()))
    bar.close()
    final = [rows[k] for k in sorted(rows)]
    if students is not None:
        handed_in = {student_of(r["submission"]) for r in final}
        missing = [sid for sid in students if sid not in handed_in]
        if missing:
            bar.write(
                f"no notebook from {len(missing)} of the roster's {len(students)} students: "
                + ", ".join(missing[:20])
                + (" ..." if len(missing) > 20 else "")
            )
    _add_similarity(final, directory, exercise, bar.write)
    _rewrite(out_csv, columns, final)
    return final


def grade_one(
    path, rel, exercise, isolation, timeout, hide, probe_timeout, student=None, roster=None
) -> tuple[dict, str]:
    """Grades one submission where it is called (a thread of the batch, or a Dask worker, whose
    sandbox then runs on that worker): (its GradeResult as a dict, its status). `student`: its
    variant's id; `roster`: the ids a student must be among. A failure of the grader is that
    submission's result, never the batch's."""
    path = Path(path)
    try:
        if roster is not None and student is not None and student not in roster:
            raise SubmissionError(
                f"unknown student id {student!r}: not in the roster (its ids: "
                f"{', '.join(roster[:5])}{', ...' if len(roster) > 5 else ''}); a submission "
                "is graded as its first folder's name, or its file's stem"
            )
        result = grade_notebook(
            path,
            exercise=exercise,
            isolation=isolation,
            timeout=timeout,
            hide=hide,
            probe_timeout=probe_timeout,
            student=student,
        )
        status = "graded" if result.checks else "not graded"
    except Exception as e:  # noqa: BLE001 - one submission's failure is not the batch's
        result = GradeResult(
            exercise=exercise or "?",
            submission=rel,
            messages=[f"the grader failed: {type(e).__name__}: {e}"],
            sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
        )
        if exercise:
            result.checks = get(exercise).zero("not graded: the grader failed")
        status = f"error: {type(e).__name__}: {e}"[:200]
    return result.to_dict(), status


def _run_dask(todo, arguments, record, done_one, dask, workers, timeout=None) -> None:
    """Grades `todo` on a Dask cluster: `dask` is "local" (a LocalCluster of `workers`
    processes, one thread each), a scheduler's address, or a Client. The workers must see the
    batch's folder and the course at the same paths (one machine, or a shared filesystem)."""
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError as e:
        raise BatchError(f"--dask needs dask[distributed] ({e})") from None
    cluster = None
    if isinstance(dask, Client):
        client, close = dask, False
    elif dask == "local":
        cluster = LocalCluster(
            n_workers=max(1, workers), threads_per_worker=1, processes=True, dashboard_address=None
        )
        client, close = Client(cluster), True
    else:
        try:
            client, close = Client(str(dask), timeout=f"{timeout or DASK_TIMEOUT}s"), True
        except OSError as e:
            raise BatchError(f"--dask: cannot reach the Dask scheduler at {dask}: {e}") from None
    try:
        futures = {
            client.submit(grade_one, *arguments(p, rel), pure=False, key=f"grade-{rel}"): (p, rel)
            for p, rel in todo
        }
        for future in dask_completed(futures):
            done_one(record(*futures[future], future.result()))
    finally:
        if close:
            client.close()
        if cluster is not None:
            cluster.close()


class BatchError(RuntimeError):
    """A batch that cannot start (a Dask cluster out of reach)."""


def _add_similarity(rows: list[dict], directory: Path, exercise: str | None, say) -> None:
    """Fills in each row's similarity and similar_to (left empty, with a message, if the
    comparison fails: it never costs a batch its grades)."""
    from autograder.similarity import reports

    try:
        found = reports(directory, exercise)
    except Exception as e:  # noqa: BLE001
        say(f"similarity not computed: {type(e).__name__}: {e}")
        return
    for row in rows:
        report = found.get(row.get("exercise", ""))
        best = report.most_similar(row["submission"]) if report is not None else None
        if best is None:
            row.update(similarity="", similar_to="")
            continue
        mine = best.share_a if best.a == row["submission"] else best.share_b
        row.update(
            similarity=f"{mine:.2f}", similar_to=best.b if best.a == row["submission"] else best.a
        )


def _write_text_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _rewrite(path: Path, columns, rows) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, columns, extrasaction="ignore")
        writer.writeheader()
        for r in rows:
            writer.writerow({c: r.get(c, "") for c in columns})
    tmp.replace(path)
