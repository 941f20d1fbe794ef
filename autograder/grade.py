"""Grading one notebook: the grader's (parent) side. It never imports student code.

1. Read the submission as data: JSON, at most 20 MB, only its cells' sources (outputs,
   attachments and metadata other than tags are dropped). A file that is not a notebook gets a
   grade of 0 and a message saying so.
2. Copy it into a fresh scratch folder and run `runner.py` in the sandbox (sandbox.py): the
   notebook, then the probe, which writes raw numbers.
3. Read the probe's numbers defensively (exercise.Outputs) and let the exercise compare them
   with the stored references, which only this process can read.
4. Return a GradeResult: the checks, and notebook-level messages (cells that failed or ran out
   of time, what to implement, the isolation level when it is not full).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import sys
import time
import traceback
from pathlib import Path

from autograder import paths, sandbox
from autograder.exercise import Outputs
from autograder.exercises import all_exercises, get
from autograder.results import GradeResult

MAX_NOTEBOOK_BYTES = 20 << 20
STARTUP_SLACK = 60.0  # s: the kernel's start and the runner's own work, beyond the notebook


class SubmissionError(Exception):
    """A submission that cannot be run at all (not a notebook, unknown exercise)."""


def read_notebook(path: Path) -> dict:
    """The sanitised notebook (a plain nbformat-4 dict: cells' sources and tags only), or
    SubmissionError with a message for the student. Plain JSON, not nbformat: importing nbformat
    costs the grader seconds (see runner.py)."""
    try:
        size = path.stat().st_size
    except OSError as e:
        raise SubmissionError(f"cannot read {path.name}: {e.strerror}") from None
    if size > MAX_NOTEBOOK_BYTES:
        raise SubmissionError(
            f"{path.name} is {size >> 20} MB; a notebook with its outputs "
            f"cleared is far smaller (the limit is "
            f"{MAX_NOTEBOOK_BYTES >> 20} MB)"
        )
    raw = path.read_bytes()
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise SubmissionError(f"{path.name} is not a notebook: it is not UTF-8 text") from None
    except json.JSONDecodeError as e:
        raise SubmissionError(
            f"{path.name} is not a valid notebook: its JSON is broken at line "
            f"{e.lineno}, column {e.colno} ({e.msg}). Open it in Jupyter and "
            "save it again, or download it again from JupyterLab "
            "(File > Download)"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("cells"), list):
        raise SubmissionError(f"{path.name} is JSON but not a notebook (it has no list of cells)")
    meta = data.get("metadata") if isinstance(data.get("metadata"), dict) else {}
    nb = {
        "nbformat": 4,
        "nbformat_minor": 4,
        "cells": [],
        "metadata": {
            "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}
        },
    }
    if isinstance(meta.get("autograder"), dict) and isinstance(
        meta["autograder"].get("exercise"), str
    ):
        nb["metadata"]["autograder"] = {"exercise": meta["autograder"]["exercise"]}
    for cell in data["cells"]:
        if not isinstance(cell, dict) or cell.get("cell_type") not in ("code", "markdown", "raw"):
            continue
        source = cell.get("source", "")
        if isinstance(source, list):
            source = "".join(s for s in source if isinstance(s, str))
        if not isinstance(source, str):
            continue
        new = {"cell_type": cell["cell_type"], "metadata": {}, "source": source}
        metadata = cell.get("metadata") if isinstance(cell.get("metadata"), dict) else {}
        tags = metadata.get("tags")
        if isinstance(tags, list) and all(isinstance(t, str) for t in tags):
            new["metadata"]["tags"] = tags
        if cell["cell_type"] == "code":
            new.update(outputs=[], execution_count=None)
        nb["cells"].append(new)
    return nb


def which_exercise(path: Path, nb, name: str | None):
    """The exercise: `name` if given, else the notebook's metadata, else its file name."""
    if name:
        return get(name)
    meta = nb["metadata"].get("autograder", {}).get("exercise") if nb is not None else None
    exercises = all_exercises()
    if meta in exercises:
        return exercises[meta]
    stem = path.stem
    for exercise in exercises.values():
        if stem == exercise.name.rsplit("/", 1)[-1] or stem.startswith(
            exercise.name.rsplit("/", 1)[-1]
        ):
            return exercise
    raise SubmissionError(
        f"cannot tell which exercise {path.name} is (its metadata does not "
        f"say and its name matches none of {sorted(exercises)}); pass "
        "--exercise NAME"
    )


def _sandbox_env(scratch: sandbox.Scratch) -> dict:
    home = scratch.work
    venv_bin = str(Path(sys.executable).parent)
    env = {
        "PATH": f"{venv_bin}:/usr/local/bin:/usr/bin:/bin",
        "HOME": str(home),
        "USER": "student",
        "LOGNAME": "student",
        "LANG": "C.UTF-8",
        "LC_ALL": "C.UTF-8",
        "TMPDIR": str(home / ".tmp"),
        "PYTHONPATH": str(paths.ROOT),
        "PYTHONDONTWRITEBYTECODE": "1",
        "JUPYTER_RUNTIME_DIR": str(home / ".jupyter" / "runtime"),
        "JUPYTER_CONFIG_DIR": str(home / ".jupyter"),
        "JUPYTER_PLATFORM_DIRS": "1",
        "IPYTHONDIR": str(home / ".ipython"),
        "MPLCONFIGDIR": str(home / ".matplotlib"),
        "XDG_CACHE_HOME": str(home / ".cache"),
        "MPLBACKEND": "Agg",
        "PYDEVD_DISABLE_FILE_VALIDATION": "1",
        # Exercise notebooks run their long loops short under the grader, as in the tests.
        "MANIPULATION_SHORT": "1",
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    return env


def _seed_matplotlib(home: Path, uid: int | None) -> None:
    """Copies the grader's own matplotlib font cache into the sandbox's HOME, so that a notebook
    that plots does not spend a second rebuilding it (the file lists font paths only)."""
    candidates = [
        os.environ.get("MPLCONFIGDIR"),
        os.path.join(os.environ.get("XDG_CACHE_HOME", "~/.cache"), "matplotlib"),
        "~/.matplotlib",
    ]
    for folder in filter(None, candidates):
        fonts = sorted(Path(folder).expanduser().glob("fontlist-v*.json"))
        if fonts:
            target = home / ".matplotlib"
            target.mkdir(exist_ok=True)
            for f in fonts:
                shutil.copyfile(f, target / f.name)
            if uid is not None:
                for p in [target, *target.iterdir()]:
                    os.chown(p, uid, uid)
            return


def _keep_paths() -> list[Path]:
    keep = {paths.ROOT, Path(sys.prefix), Path(sys.base_prefix)}
    spec = importlib.util.find_spec("manipulation")
    if spec and spec.origin:
        keep.add(Path(spec.origin).resolve().parents[1])
    return sorted(keep)


def _first_line(nb, index: int) -> str:
    try:
        line = next(
            (
                ln
                for ln in nb["cells"][index]["source"].splitlines()
                if ln.strip() and not ln.startswith("# NBVAL")
            ),
            "",
        )
    except (IndexError, KeyError, TypeError):
        return ""
    return line.strip()[:70]


def _messages(
    status: dict | None, nb, run: sandbox.RunInfo, limits: sandbox.Limits, outputs: Outputs
) -> list[str]:
    messages = []
    if run.killed == "time":
        messages.append(
            f"The notebook and the grader's checks did not finish within "
            f"{limits.wall:.0f} s and were stopped; only what finished is graded."
        )
    elif run.killed == "disk":
        messages.append(f"The notebook wrote more than {limits.disk >> 20} MB and was stopped.")
    if not isinstance(status, dict):
        if not run.killed:
            messages.append(
                "The notebook could not be run (the grader's runner reported "
                "nothing). Its last words: " + run.stderr[-800:]
            )
        return messages
    cells = status.get("cells") if isinstance(status.get("cells"), list) else []
    shown = 0
    for c in cells:
        if not isinstance(c, dict) or c.get("status") == "ok":
            continue
        index = c.get("index") if isinstance(c.get("index"), int) else -1
        where = f"The cell that starts `{_first_line(nb, index)}`" if index >= 0 else "A cell"
        error = str(c.get("error", ""))[:300]
        if c.get("status") == "timeout" and "did not respond" in error:
            messages.append(
                f"{where} {error.split(';')[0]} and did not respond to the "
                "interrupt; nothing after it could run, and nothing was graded."
            )
        elif c.get("status") == "timeout":
            messages.append(f"{where} {error} and was interrupted.")
        elif c.get("status") == "kernel_died":
            messages.append(
                f"The kernel died while running {where[0].lower() + where[1:]} "
                "(os._exit, a crash, or the "
                f"memory limit of {limits.memory / 2**30:.0g} GB); the cells after "
                "it did not run."
            )
        elif c.get("status") == "skipped":
            messages.append(f"{where} was not run: the notebook ran out of time.")
        else:
            messages.append(f"{where} raised {error}")
        shown += 1
        if shown == 5:
            messages.append("(more cells failed)")
            break
    kernel = str(status.get("kernel", ""))
    if kernel.startswith("failed"):
        messages.append(f"The notebook's kernel could not run: {kernel[7:300]}")
    probe = str(status.get("probe", ""))
    if probe not in ("ok", "not run: the kernel died") and not run.killed:
        if probe == "kernel_died":
            messages.append(
                "The kernel died while the grader ran your code (os._exit, a crash, "
                "or the memory limit); only the steps before it are graded."
            )
        elif probe == "timeout":
            messages.append("The grader's checks of your code ran out of time.")
    if outputs.probe is None and not run.killed and probe == "ok":
        messages.append(f"The grader could not read its probe's results ({outputs.problem}).")
    return messages


def grade_notebook(
    path: str | os.PathLike,
    exercise: str | None = None,
    isolation: str = "auto",
    timeout: float | None = None,
    hide: list = (),
    limits: sandbox.Limits | None = None,
    probe_timeout: float | None = None,
    student: str | None = None,
) -> GradeResult:
    """Grades the notebook at `path`. `timeout` overrides the exercise's time limit for the
    whole notebook, `probe_timeout` its limit for each probe step; `hide` adds paths the
    student's code must not see (a batch's folder, the results). `student`: an id whose own
    variant of the exercise's scenes is graded (an exercise that `varies`; see Exercise)."""
    path = Path(path)
    start = time.monotonic()
    try:
        raw_hash = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        raw_hash = ""
    nb = None
    try:
        nb = read_notebook(path)
        ex = which_exercise(path, nb, exercise)
    except SubmissionError as e:
        try:
            ex = which_exercise(path, None, exercise)
        except SubmissionError:
            return GradeResult(
                exercise=exercise or "?",
                submission=str(path),
                messages=[str(e)],
                sha256=raw_hash,
                seconds=time.monotonic() - start,
            )
        return GradeResult(
            exercise=ex.name,
            submission=str(path),
            checks=ex.zero(f"Not graded: {e}"),
            messages=[str(e)],
            sha256=raw_hash,
            seconds=time.monotonic() - start,
        )

    ex = ex.with_variant(student)
    notebook_timeout = float(timeout) if timeout else ex.notebook_timeout
    cell_timeout = min(ex.cell_timeout, notebook_timeout)
    probe_timeout = float(probe_timeout or ex.probe_timeout)
    probe_steps = 12
    limits = limits or sandbox.Limits()
    # The probe stops at its first step that runs out of time, so it needs about one step's
    # limit beyond its normal time (a second or two).
    limits.wall = notebook_timeout + 3 * probe_timeout + STARTUP_SLACK
    level, warnings = sandbox.detect(isolation)
    if level == "uid":
        exposed = sandbox.exposed_secrets(
            [Path(p).resolve() for p in list(paths.hidden_paths()) + list(hide)]
        )
        if exposed:
            raise sandbox.SandboxError(
                "refusing to grade at isolation 'uid' (no namespaces here): student code would "
                "run as a user who can read "
                + "; ".join(f"{p} ({found})" for p, found in exposed)
                + ". Grade as root where namespaces work (isolation 'full'), or make them "
                "unreadable to others first: chmod -R go-rwx "
                + " ".join(str(p) for p, _ in exposed)
                + " (the Gradescope zip's setup.sh does this for the references)"
            )

    def run_in(uid):
        scratch = sandbox.Scratch.create(uid)
        try:
            _seed_matplotlib(scratch.work, uid)
            notebook = scratch.work / "submission.ipynb"
            notebook.write_text(json.dumps(nb))
            config = {
                "notebook": str(notebook),
                "out_dir": str(scratch.out),
                "work_dir": str(scratch.work),
                "exercise": ex.name,
                "notebook_timeout": notebook_timeout,
                "cell_timeout": cell_timeout,
                "probe_timeout": probe_timeout,
                "probe_steps": probe_steps,
            }
            if ex.variant is not None:
                # The student's own scenes: read-only for the sandbox (the grader's folder).
                inputs_file = scratch.root / "inputs.npz"
                from autograder.references import npz_bytes

                inputs_file.write_bytes(npz_bytes(ex.inputs()))
                os.chmod(inputs_file, 0o644)
                config["inputs_file"] = str(inputs_file)
            argv = [sys.executable, "-m", "autograder.runner", json.dumps(config)]
            hidden = [Path(p).resolve() for p in list(paths.hidden_paths()) + list(hide)]
            run = sandbox.run(
                argv,
                _sandbox_env(scratch),
                limits,
                level,
                scratch,
                uid,
                hide=hidden,
                keep=_keep_paths(),
            )
            owner = uid if level in ("full", "uid") else None
            outputs = Outputs(scratch.out / "probe", owner=owner)
            status = None
            try:
                from autograder.exercise import read_untrusted

                status = json.loads(read_untrusted(scratch.out / "status.json", 1 << 20, owner))
            except Exception:  # noqa: BLE001 - a missing or forged status only loses messages
                status = None
            try:
                checks, gate_messages = ex.grade_all(outputs, ex.load_references(), ex.inputs())
            except Exception:  # noqa: BLE001 - the grader's own bug: say so, grade nothing
                checks = ex.zero(
                    "Not graded: the autograder failed (its own error, not yours); "
                    "tell your instructor."
                )
                gate_messages = [
                    "internal error in the autograder:\n" + traceback.format_exc(limit=5)
                ]
            cells = status.get("cells", []) if isinstance(status, dict) else []
            cells = [c for c in cells if isinstance(c, dict)][:500]
            return (checks, gate_messages + _messages(status, nb, run, limits, outputs), run, cells)
        finally:
            if os.environ.get("AUTOGRADER_KEEP_SCRATCH"):
                print(f"autograder: kept the scratch folder {scratch.root}", file=sys.stderr)
            else:
                scratch.remove()

    if level in ("full", "uid"):
        with sandbox.sandbox_uid() as (uid, _):
            checks, messages, run, cells = run_in(uid)
    else:
        checks, messages, run, cells = run_in(None)
    if ex.variant is not None:
        messages.append(f"Graded on the scenes of your own variant ({ex.variant_note}).")
    return GradeResult(
        exercise=ex.name,
        submission=str(path),
        checks=checks,
        messages=messages + warnings + run.warnings,
        isolation=level,
        sha256=raw_hash,
        seconds=round(time.monotonic() - start, 2),
        cells=cells,
    )
