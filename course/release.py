"""`python -m course release --out DIR`: writes the course as students get it.

The repository is the instructors'. The student release holds the chapters, the exercises, the
library (`manipulation/`), the public part of the autograder (`self_check`, the exercises'
probes and checks, and their public inputs), `lab`, the set-up files, the students' `Dockerfile`
and a students' README. It leaves out the solutions and their sources, the reference outputs
(which hold the secret seeds and true poses), the grader itself, the tests (which hold solution
code), the benchmarks and these tools. The chapter notebooks lose their jupytext pairing (the
release has no `.py` sources), nothing else.

`RELEASE` lists what goes in; everything else stays out. `.dockerignore` leaves the same material
out of any image built from the repository (tests/test_release.py checks both).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDENT_README = Path(__file__).resolve().parent / "student_README.md"
MARKER = ".course-release.json"

# The autograder's modules a student's self_check needs (what `autograder.selfcheck` and the
# exercises import); the grader, its sandbox, the Gradescope zip and the references stay out.
PUBLIC_AUTOGRADER = [
    "__init__.py",
    "checks.py",
    "exercise.py",
    "paths.py",
    "probe.py",
    "results.py",
    "scenes.py",
    "selfcheck.py",
    "exercises/*.py",
    "inputs/*.npz",
]

# Glob patterns, relative to the repository, of what the release holds.
RELEASE = [
    "lab",
    "Dockerfile",
    ".dockerignore",
    ".gitignore",
    "constraints.txt",
    "pyproject.toml",
    "scripts/**/*",
    "jupyter/**/*",
    "manipulation/**/*",
    "chapters/*.ipynb",
    "exercises/**/*.ipynb",
    *(f"autograder/{p}" for p in PUBLIC_AUTOGRADER),
]
SKIP_PARTS = {"__pycache__", ".ipynb_checkpoints"}


class ReleaseError(RuntimeError):
    pass


def tracked_files(root: Path = ROOT) -> list[str] | None:
    """The files git tracks (so that untracked scratch files never reach students), or None
    outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=root, capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return [f for f in out.decode().split("\0") if f]


def release_files(root: Path = ROOT, out=None) -> list[str]:
    """The repository's files (relative paths) that go into the release, sorted; `out` is told
    of files that match but are not tracked by git (left out)."""
    tracked = tracked_files(root)
    chosen = set()
    for pattern in RELEASE:
        for path in root.glob(pattern):
            rel = path.relative_to(root)
            if path.is_file() and not SKIP_PARTS & set(rel.parts):
                chosen.add(rel.as_posix())
    if tracked is not None:
        untracked = chosen - set(tracked)
        if untracked and out:
            out(f"left out, not tracked by git: {', '.join(sorted(untracked))}")
        chosen -= untracked
    return sorted(chosen)


def strip_pairing(text: str) -> str:
    """A chapter notebook without its jupytext pairing (students get no .py sources)."""
    import nbformat

    nb = nbformat.reads(text, as_version=4)
    nb.metadata.pop("jupytext", None)
    return nbformat.writes(nb) + "\n"


def build_release(out, root: Path = ROOT) -> dict:
    """Writes the release into `out` (absent, empty, or an earlier release, which is replaced);
    returns its file count and size."""
    out = Path(out).resolve()
    if not STUDENT_README.exists():
        raise ReleaseError(f"{STUDENT_README} is missing")
    if out == root or (root in out.parents and not out.is_relative_to(root / "build")):
        raise ReleaseError(f"{out}: write the release outside the repository (or under build/)")
    if out.exists() and not out.is_dir():
        raise ReleaseError(f"{out} is a file; name a folder")
    if out.exists() and any(out.iterdir()):
        if not (out / MARKER).exists():
            raise ReleaseError(
                f"{out} exists and is not an earlier release; choose a new or an empty folder"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    files = release_files(root, out=lambda m: print(f"release: {m}", file=sys.stderr))
    for rel in files:
        target = out / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        if rel.startswith("chapters/") and rel.endswith(".ipynb"):
            target.write_text(strip_pairing((root / rel).read_text()))
        else:
            shutil.copy2(root / rel, target)
    shutil.copy2(STUDENT_README, out / "README.md")
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
    ).stdout.strip()
    (out / MARKER).write_text(json.dumps({"from_commit": commit or None}) + "\n")
    everything = [p for p in out.rglob("*") if p.is_file()]
    return {
        "out": str(out),
        "files": len(everything),
        "bytes": sum(p.stat().st_size for p in everything),
    }


def add_arguments(p):
    p.add_argument(
        "--out", required=True, help="the folder to write (new, empty, or an earlier release)"
    )


def run(args) -> int:
    try:
        summary = build_release(args.out)
    except ReleaseError as e:
        print(f"release: {e}", file=sys.stderr)
        return 1
    print(
        f"wrote the student release to {summary['out']}: {summary['files']} files, "
        f"{summary['bytes'] / 1e6:.1f} MB"
    )
    return 0
