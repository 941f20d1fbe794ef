"""Gradescope: `python -m autograder gradescope --out autograder.zip [--exercise NAME ...]`.

The zip holds what Gradescope needs at its top level, which it unpacks into /autograder/source:
- `setup.sh`: run once when the image is built: the course's own set-up (`scripts/setup.sh`:
  Debian packages, a venv, the pinned Python packages), then the reference outputs made
  readable by root only (in case the container cannot create namespaces, see sandbox.py);
- `run_autograder`: run (as root) for each submission: `python -m autograder gradescope-run`,
  which grades the notebooks in /autograder/submission and writes
  /autograder/results/results.json; if that fails, a results.json that says so is written
  anyway, so a student never sees a bare "autograder failed";
- `autograder_config.json`: the exercises this assignment grades, its late policy and the
  visibility of its checks (`autograder/policy.py`);
- the course itself: `manipulation/`, `autograder/` (with its inputs and reference outputs),
  `pyproject.toml`, `constraints.txt`, `scripts/setup.sh`, `README.md`. Not the solutions, the
  tests, the chapters or the git history.

Gradescope's image must have Python 3.11.5 to 3.13, where every version pinned in
constraints.txt has a wheel; its Ubuntu 24.04 base (Python 3.12) is the tested choice. Set the
autograder's timeout above the exercises' `notebook_timeout` plus a minute.
"""

from __future__ import annotations

import json
import os
import stat
import time
import zipfile
from pathlib import Path

from autograder import paths
from autograder.exercises import all_exercises, get
from autograder.policy import (
    LatePolicy,
    PolicyError,
    apply,
    read_metadata,
    visibility_of,
    visibility_overrides,
)
from autograder.results import GradeResult, gradescope_results, write_json_atomic

INCLUDE = [
    "manipulation",
    "autograder",
    "pyproject.toml",
    "constraints.txt",
    "scripts/setup.sh",
    "README.md",
]
SKIP_PARTS = {"__pycache__", ".ipynb_checkpoints", ".pytest_cache"}
SKIP_DIRS = ("autograder/references/variants",)  # a grader's cache, made again where needed

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, in /autograder/source, to build the grading image.
set -euo pipefail
ROOT="${AUTOGRADER_ROOT:-/autograder}"  # (another root: a test's scratch layout)
cd "$ROOT/source"
export DEBIAN_FRONTEND=noninteractive
# The first Python the pinned packages fit (scripts/setup.sh says the same range).
PYTHON=""
for candidate in python3.13 python3.12 python3.11 python3; do
  if command -v "$candidate" >/dev/null && "$candidate" -c \
      'import sys; assert (3, 11, 5) <= sys.version_info[:3] < (3, 14)' 2>/dev/null; then
    PYTHON="$(command -v "$candidate")"; break
  fi
done
if [ -z "$PYTHON" ]; then
  echo "setup.sh: no Python 3.11.5 to 3.13 on this image; choose Gradescope's Ubuntu 24.04 base" >&2
  exit 1
fi
if ! "$PYTHON" -c 'import venv, ensurepip' 2>/dev/null; then
  apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
fi
PYTHON="$PYTHON" bash scripts/setup.sh  # (bash: an unzip may drop its mode)
# Everything readable by the sandbox's unprivileged users, except the reference outputs.
chmod -R a+rX "$ROOT/source"
chmod -R go-rwx "$ROOT/source/autograder/references"
"""

# The assignment's Autograder Settings on Gradescope that every exercise's grade fits in
# (`benchmarks/autograder.py --footprint-only`, benchmarks/results/autograder/: a grade's
# whole process tree peaks at 0.4 to 1.4 GB; at half a CPU it takes under a minute).
RECOMMENDED_SETTINGS = {"memory_gb": 2.0, "cpus": 0.5, "timeout_minutes": 10}
# What a grade tells when the container's memory ran out (Gradescope kills the biggest
# process: the notebook's kernel, or the grader itself).
MEMORY_ADVICE = (
    "On Gradescope this is most often the autograder's memory limit (768 MB by default; a "
    f"grade needs up to about 1.5 GB): your instructor raises it to "
    f"{RECOMMENDED_SETTINGS['memory_gb']:g} GB under the assignment's Autograder Settings "
    "(autograder/README.md). Resubmit once it is raised."
)

# The results.json that run_autograder writes when the grader was killed (exit status 137:
# SIGKILL, which is what Gradescope's memory limit sends).
_KILLED_RESULTS = json.dumps(
    {
        "score": 0,
        "output": "The autograder was killed while grading (not your code's fault). "
        + MEMORY_ADVICE,
        "tests": [],
        "visibility": "visible",
        "stdout_visibility": "visible",
    }
)

# The results.json that run_autograder writes when the autograder itself fails.
_FAILED_RESULTS = json.dumps(
    {
        "score": 0,
        "output": "The autograder itself failed (not your code). Your instructor has been told; "
        "resubmit later or contact them.",
        "tests": [],
        "visibility": "visible",
        "stdout_visibility": "visible",
    }
)

RUN_AUTOGRADER = (
    """#!/usr/bin/env bash
# Gradescope runs this, as root, for every submission. It must always leave a results.json.
ROOT="${AUTOGRADER_ROOT:-/autograder}"
PY="${AUTOGRADER_PYTHON:-$ROOT/source/.venv/bin/python}"
mkdir -p "$ROOT/results"
cd "$ROOT/source" && "$PY" -m autograder gradescope-run --root "$ROOT"
status=$?
if [ "$status" -eq 137 ]; then
  cat > "$ROOT/results/results.json" <<'JSON'
"""
    + _KILLED_RESULTS
    + """
JSON
elif [ ! -s "$ROOT/results/results.json" ]; then
  cat > "$ROOT/results/results.json" <<'JSON'
"""
    + _FAILED_RESULTS
    + """
JSON
fi
exit 0
"""
)


def _files(root: Path):
    for entry in INCLUDE:
        p = root / entry
        if p.is_file():
            yield p
        elif p.is_dir():
            for f in sorted(p.rglob("*")):
                rel = f.relative_to(root).as_posix()
                if any(rel.startswith(d + "/") for d in SKIP_DIRS):
                    continue
                if f.is_file() and not (SKIP_PARTS & set(f.parts)) and f.suffix != ".pyc":
                    yield f


def build_zip(
    out,
    exercises=None,
    out_fn=print,
    late: LatePolicy | None = None,
    visibility=None,
    variants: bool = False,
) -> Path:
    """Writes the Gradescope zip for `exercises` (names; default all), with the late policy
    and the checks' visibility (`autograder/policy.py`) in its autograder_config.json, and
    with `variants`, each student graded on their own variant of the scenes (their Gradescope
    user id's)."""
    names = [get(n).name for n in exercises] if exercises else list(all_exercises())
    out = Path(out)
    config = {
        "exercises": names,
        # Not read by Gradescope: what to set in the assignment's Autograder Settings.
        "recommended_settings": RECOMMENDED_SETTINGS,
        "late_policy": (late or LatePolicy()).to_config(),
        "visibility": visibility_overrides(visibility),
        "variants": bool(variants),
    }
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, text in (("setup.sh", SETUP_SH), ("run_autograder", RUN_AUTOGRADER)):
            info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
            info.external_attr = (stat.S_IFREG | 0o755) << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, text)
        z.writestr("autograder_config.json", json.dumps(config, indent=2) + "\n")
        count = 0
        for f in _files(paths.ROOT):
            z.write(f, f.relative_to(paths.ROOT).as_posix())
            count += 1
    out_fn(f"wrote {out} ({out.stat().st_size >> 20} MB, {count} files) for {', '.join(names)}")
    out_fn(
        "in the assignment's Autograder Settings on Gradescope, set the memory to "
        f"{RECOMMENDED_SETTINGS['memory_gb']:g} GB (the default 768 MB is too little for most "
        f"exercises), and keep {RECOMMENDED_SETTINGS['cpus']:g} CPU and a "
        f"{RECOMMENDED_SETTINGS['timeout_minutes']} minute timeout"
    )
    return out


def _match(submission_dir: Path, names: list[str]) -> dict:
    """{exercise name: notebook path or None} for the notebooks the student submitted."""
    from autograder.grade import SubmissionError, read_notebook, which_exercise

    notebooks = sorted(
        p for p in submission_dir.rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts
    )
    found = {n: None for n in names}
    for nb in notebooks:
        try:
            ex = which_exercise(nb, read_notebook(nb), None)
        except SubmissionError:
            try:
                ex = which_exercise(nb, None, None)
            except SubmissionError:
                continue
        if ex.name in found and found[ex.name] is None:
            found[ex.name] = nb
    # One exercise and one notebook: that is it, whatever the student called it.
    if len(names) == 1 and found[names[0]] is None and len(notebooks) == 1:
        found[names[0]] = notebooks[0]
    return found


def run(root="/autograder") -> dict:
    """Grades /autograder/submission and writes /autograder/results/results.json."""
    from autograder.grade import grade_notebook

    root = Path(root)
    start = time.monotonic()
    config_path = paths.ROOT / "autograder_config.json"
    config = json.loads(config_path.read_text()) if config_path.exists() else {}
    names = config.get("exercises") or list(all_exercises())
    results, messages = [], []
    try:
        late = LatePolicy.from_config(config.get("late_policy"))
        overrides = visibility_overrides(config.get("visibility"))
    except PolicyError as e:
        late, overrides = LatePolicy(), {}
        messages.append(
            f"The course's autograder_config.json is malformed ({e}); graded without it."
        )
    try:
        metadata = read_metadata(root / "submission_metadata.json")
    except PolicyError as e:
        metadata = None
        messages.append(f"Gradescope's submission metadata could not be read: {e}")
    student = None
    if config.get("variants"):
        if metadata is None or not metadata.user_ids:
            messages.append(
                "No Gradescope user id in the submission metadata: graded on the common "
                "scenes, not your own variant."
            )
        else:
            student = "+".join(sorted(metadata.user_ids))  # a group's: its members' ids
    results_dir = root / "results"
    # Gradescope reads the results as root: nobody else needs this folder (at the uid level
    # the grader refuses to grade while a student's code could read it).
    results_dir.mkdir(parents=True, exist_ok=True)
    os.chmod(results_dir, 0o700)
    hide = [results_dir]
    for name, notebook in _match(root / "submission", names).items():
        exercise = get(name)
        if notebook is None:
            msg = (
                f"No notebook for {name} in your submission: upload "
                f"{exercise.notebook.rsplit('/', 1)[-1]} (the exercise notebook, with your "
                "code in it)."
            )
            results.append(
                GradeResult(
                    exercise=name,
                    submission="",
                    checks=exercise.zero("not submitted"),
                    messages=[msg],
                )
            )
            continue
        results.append(grade_notebook(notebook, exercise=name, hide=hide, student=student))
    for r in results:
        for c in r.checks:
            c.visibility = visibility_of(overrides, r.exercise, c.name, c.visibility)
        if any("kernel died" in m for m in r.messages):
            r.messages.append(MEMORY_ADVICE)
    data = apply(gradescope_results(results, messages, time.monotonic() - start), late, metadata)
    write_json_atomic(results_dir / "results.json", data)
    return data
