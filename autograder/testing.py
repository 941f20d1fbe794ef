"""Helpers for testing the autograder and its exercises: small submission notebooks (the
solution's imports and System, a mutated System, a stub), written wherever a test wants them."""

import contextlib
import json
import os
import stat
import sys
import tempfile
import time
from pathlib import Path

import nbformat

from autograder.paths import EXERCISES, SOLUTIONS

DEPTH = "perception/depth_to_point_cloud"
CONCAT = "perception/point_cloud_concatenation"


def cells_of(path: Path) -> list:
    return nbformat.read(path, as_version=4).cells


def imports_cell(name: str) -> str:
    """The solution notebook's imports (its first code cell)."""
    return next(c.source for c in cells_of(SOLUTIONS / f"{name}.ipynb") if c.cell_type == "code")


def student_cell(name: str, notebook_dir: Path = SOLUTIONS) -> str:
    """The cell tagged `exercise` (the student's System)."""
    return next(
        c.source
        for c in cells_of(notebook_dir / f"{name}.ipynb")
        if "exercise" in c.metadata.get("tags", [])
    )


def mutate(source: str, *replacements) -> str:
    for old, new in replacements:
        assert old in source, f"{old!r} is not in the solution any more"
        source = source.replace(old, new)
    return source


def notebook(path: Path, *sources: str, exercise: str | None = None) -> Path:
    """Writes a notebook of code cells `sources` to `path`."""
    nb = nbformat.v4.new_notebook()
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    if exercise:
        nb.metadata["autograder"] = {"exercise": exercise}
    nb.cells = [nbformat.v4.new_code_cell(s) for s in sources]
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)
    return path


def small_solution(path: Path, name: str, *extra: str) -> Path:
    """A submission with the solution's imports and System only (and `extra` cells after)."""
    return notebook(path, imports_cell(name), student_cell(name), *extra, exercise=name)


def write_mistakes(subs: Path, name: str, file: str, mistakes: dict) -> None:
    """For each `label: replacements` of `mistakes`, a submission `subs/label/file`: the
    solution's imports and its student cell with the replacements made (one typical mistake)."""
    for label, replacements in mistakes.items():
        notebook(
            subs / label / file,
            imports_cell(name),
            mutate(student_cell(name), *replacements),
            exercise=name,
        )


def grade_all(subs: Path, what: str, **options) -> dict:
    """Grades every notebook under `subs` in one batch of two workers (`options`: run_batch's)
    and prints a line of the scores and the time. Returns `rows` (the CSV's), `results` (each
    submission's feedback JSON, by its path under `subs`) and `seconds`."""
    from autograder.batch import run_batch

    out = subs.parent / "grades.csv"
    start = time.monotonic()
    rows = run_batch(subs, out, workers=2, progress=False, **options)
    seconds = time.monotonic() - start
    results = {r["submission"]: load_json(out.parent / r["feedback"]) for r in rows}
    print(
        f"\n{what}: {len(rows)} notebooks in {seconds:.0f} s: "
        + ", ".join(f"{r['submission']} {r['score']}" for r in rows)
    )
    return dict(rows=rows, results=results, seconds=seconds)


def stub(name: str) -> str:
    """The exercise's imports and its stub System (the unmodified exercise's cells)."""
    return imports_cell(name) + "\n\n" + student_cell(name, EXERCISES)


def load_json(path: Path):
    return json.loads(Path(path).read_text())


# --- The assertions every exercise's tests make on a graded notebook (its JSON result) -------


def assert_full_marks(r: dict):
    """A solution: 10 of 10, and every cell ran."""
    assert r["score"] == r["max_score"] == 10, json.dumps(r, indent=1)
    assert all(c["status"] == "ok" for c in r["cells"]), r["cells"]


def assert_unmodified_scores_zero(r: dict, name: str):
    """An unmodified exercise: 0 of 10, a first message that says what to implement, every
    cell up to the student's part run cleanly, and the stub's NotImplementedError the first
    failure."""
    from autograder.exercises import get

    assert r["score"] == 0 and r["max_score"] == 10, json.dumps(r, indent=1)
    first = r["messages"][0]
    assert "is not implemented yet" in first and get(name).todo in first, first
    nb = nbformat.read(EXERCISES / f"{name}.ipynb", as_version=4)
    student = next(i for i, c in enumerate(nb.cells) if "exercise" in c.metadata.get("tags", []))
    before = [c for c in r["cells"] if c["index"] <= student]
    assert before and all(c["status"] == "ok" for c in before), r["cells"]
    failed = [c for c in r["cells"] if c["status"] != "ok"]
    assert failed and failed[0]["error"].startswith("NotImplementedError"), failed


# Which processes hold the interpreter's folders open (python_for_the_sandbox), and the modes
# to put back when the last lets go: two test workers may need it at the same time.
_HOLDERS = Path(tempfile.gettempdir()) / "autograder-python-for-the-sandbox.json"


@contextlib.contextmanager
def _holders():
    """The holders' record, read and written under a lock (between processes)."""
    import fcntl

    with open(_HOLDERS.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            state = json.loads(_HOLDERS.read_text())
        except (OSError, ValueError):
            state = {"pids": [], "opened": []}
        state["pids"] = [pid for pid in state["pids"] if _alive(pid)]
        yield state
        if state["pids"]:
            _HOLDERS.write_text(json.dumps(state))
        else:
            _HOLDERS.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def python_for_the_sandbox():
    """Lets the sandbox's unprivileged users run this Python while it lasts, which the `uid`
    level needs: where the interpreter lives under a folder only root may enter (pyenv in
    /root), others are let through its folders (not to list them) and shut out again after the
    last process that asked (test workers run side by side) is done."""
    from autograder import sandbox

    with _holders() as state:
        if not state["pids"]:
            for parent, mode in reversed(state["opened"]):  # a holder that died left them open
                os.chmod(parent, mode)
            state["opened"] = []
            for parent in reversed(Path(sys.base_prefix).resolve().parents):
                mode = stat.S_IMODE(parent.stat().st_mode)
                if not mode & stat.S_IXOTH:
                    os.chmod(parent, mode | stat.S_IXOTH)
                    state["opened"].append([str(parent), mode])
        state["pids"].append(os.getpid())
    sandbox._detected.pop("python_as_uid", None)
    try:
        yield
    finally:
        with _holders() as state:
            if os.getpid() in state["pids"]:
                state["pids"].remove(os.getpid())
            if not state["pids"]:
                for parent, mode in reversed(state["opened"]):
                    os.chmod(parent, mode)
                state["opened"] = []
        sandbox._detected.pop("python_as_uid", None)
