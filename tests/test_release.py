"""The student release (`python -m course release`): what it holds and what it must not, and,
inside it, a fresh set-up that runs every chapter (under nbval: this is where the suite runs the
chapters), every exercise to its self-check, and a solution pasted into an exercise to full marks
without the reference outputs."""

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from fnmatch import fnmatch
from pathlib import Path

import nbformat
import pytest

from autograder.generate import BEGIN, END
from course.release import build_release, release_files

ROOT = Path(__file__).resolve().parents[1]
SOLUTIONS = sorted(
    p for p in (ROOT / "solutions").rglob("*.ipynb") if ".ipynb_checkpoints" not in p.parts
)
# A run of this many consecutive solution lines anywhere in the release is a leaked solution. The
# library shares short idioms with some solutions (the Systems the exercises re-implement).
MAX_SHARED_RUN = 5


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    out = tmp_path_factory.mktemp("release") / "course"
    build_release(out)
    return out


def files(root: Path) -> dict[str, Path]:
    return {
        p.relative_to(root).as_posix(): p
        for p in root.rglob("*")
        if p.is_file() and ".venv" not in p.relative_to(root).parts
    }


def code_lines(text: str) -> list[str]:
    return [s for s in (ln.strip() for ln in text.splitlines()) if s and not s.startswith("#")]


def solution_blocks() -> list[tuple[str, list[str]]]:
    """(notebook, the code lines of one block between the markers), for every block."""
    blocks = []
    for path in SOLUTIONS:
        for cell in nbformat.read(path, as_version=4).cells:
            inside = None
            for line in cell.source.splitlines():
                if BEGIN.match(line):
                    inside = []
                elif END.match(line):
                    where = path.relative_to(ROOT).as_posix()
                    blocks.append((where, code_lines("\n".join(inside))))
                    inside = None
                elif inside is not None:
                    inside.append(line)
    return blocks


def texts(release: Path) -> dict[str, list[str]]:
    """Each text file of the release as code lines (a notebook: its cells' sources)."""
    out = {}
    for rel, path in files(release).items():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        if rel.endswith(".ipynb"):
            text = "\n".join(c.source for c in nbformat.reads(text, as_version=4).cells)
        out[rel] = code_lines(text)
    return out


def test_the_release_holds_the_course_and_none_of_the_instructors_material(release):
    have = files(release)
    for need in [
        "README.md",
        "lab",
        "Dockerfile",
        ".dockerignore",
        "constraints.txt",
        "pyproject.toml",
        "scripts/setup.sh",
        "manipulation/__init__.py",
        "manipulation/perception/dope/weights.pt",
        "autograder/__init__.py",
        "autograder/selfcheck.py",
        "autograder/exercises/icp.py",
        "autograder/inputs/icp.npz",
    ]:
        assert need in have, need
    chapters = sorted(p.name for p in (ROOT / "chapters").glob("*.ipynb"))
    assert sorted(Path(r).name for r in have if r.startswith("chapters/")) == chapters
    exercises = sorted(p.relative_to(ROOT / "solutions").as_posix() for p in SOLUTIONS)
    assert sorted(r[len("exercises/") :] for r in have if r.startswith("exercises/")) == exercises
    for rel in have:
        assert not rel.startswith(
            ("solutions/", "tests/", "course/", "benchmarks/", "autograder/references/")
        ), rel
        assert not (rel.startswith("chapters/") and rel.endswith(".py")), rel
    for grader_only in [
        "grade.py",
        "batch.py",
        "gradescope.py",
        "sandbox.py",
        "runner.py",
        "references.py",
        "generate.py",
        "testing.py",
    ]:
        assert f"autograder/{grader_only}" not in have
    assert "python -m course" not in (release / "README.md").read_text()
    # Copies, byte for byte, but for the chapters' jupytext pairing.
    for rel, path in have.items():
        if rel.startswith(("manipulation/", "exercises/", "autograder/")):
            assert path.read_bytes() == (ROOT / rel).read_bytes(), rel
        elif rel.startswith("chapters/"):
            ours, theirs = nbformat.read(ROOT / rel, 4), nbformat.read(path, 4)
            assert "jupytext" not in theirs.metadata
            assert [(c.id, c.source, c.get("outputs")) for c in ours.cells] == [
                (c.id, c.source, c.get("outputs")) for c in theirs.cells
            ], rel


def test_release_refuses_a_folder_it_would_clobber(tmp_path):
    from course.release import ReleaseError

    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ReleaseError, match="not an earlier release"):
        build_release(tmp_path)
    with pytest.raises(ReleaseError, match="is a file"):
        build_release(tmp_path / "notes.txt")
    with pytest.raises(ReleaseError, match="outside the repository"):
        build_release(ROOT / "chapters")
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_no_reference_output_is_in_the_release(release):
    secret = {
        hashlib.sha256(p.read_bytes()).hexdigest(): p.name
        for p in (ROOT / "autograder" / "references").rglob("*")
        if p.is_file()
    }
    assert secret
    for rel, path in files(release).items():
        assert hashlib.sha256(path.read_bytes()).hexdigest() not in secret, rel
        assert "references" not in Path(rel).parts, rel


def test_no_solution_code_is_in_the_release(release):
    blocks = solution_blocks()
    assert len(blocks) >= len(SOLUTIONS)
    release_text = texts(release)
    for rel, lines in release_text.items():
        assert not any(BEGIN.match(ln) or END.match(ln) for ln in lines), rel
    for notebook, block in blocks:
        # The exercise made from this solution holds none of the block's lines, but for lines the
        # solution also has outside its blocks (what the student is given).
        solution = nbformat.read(ROOT / notebook, as_version=4)
        given = set(
            code_lines(
                "\n".join("\n".join(ln for ln in _outside_blocks(c.source)) for c in solution.cells)
            )
        )
        exercise = release_text["exercises/" + notebook[len("solutions/") :]]
        leaked = [ln for ln in block if ln in set(exercise) and ln not in given]
        assert not leaked, (notebook, leaked)
        # Nowhere else in the release does a run of MAX_SHARED_RUN lines of the block appear.
        for rel, lines in release_text.items():
            run = _longest_common_run(block, lines)
            assert run < MAX_SHARED_RUN, (notebook, rel, run)


def _outside_blocks(source: str):
    inside = False
    for line in source.splitlines():
        if BEGIN.match(line):
            inside = True
        elif END.match(line):
            inside = False
        elif not inside:
            yield line


def _longest_common_run(block: list[str], lines: list[str]) -> int:
    where = {}
    for i, line in enumerate(lines):
        where.setdefault(line, []).append(i)
    best = 0
    for i, line in enumerate(block):
        for j in where.get(line, []):
            k = 0
            while i + k < len(block) and j + k < len(lines) and block[i + k] == lines[j + k]:
                k += 1
            best = max(best, k)
    return best


def _dockerignored(path: str, patterns: list[str]) -> bool:
    parts = path.split("/")
    prefixes = ["/".join(parts[:i]) for i in range(1, len(parts) + 1)]
    ignored = False
    for pattern in patterns:
        negate = pattern.startswith("!")
        pattern = pattern.lstrip("!").strip("/")
        if any(fnmatch(p, pattern) or fnmatch(p, pattern.replace("**/", "")) for p in prefixes):
            ignored = not negate
    return ignored


def test_dockerignore_keeps_what_the_release_leaves_out_out_of_any_image():
    patterns = [
        ln.strip()
        for ln in (ROOT / ".dockerignore").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    released = set(release_files())
    # README.md: the release writes the students' own; an image built from the repository has the
    # instructors' (which holds no solution).
    left_out = [f for f in tracked if f not in released and f != "README.md"]
    assert any(f.startswith("solutions/") for f in left_out)
    not_ignored = [f for f in left_out if not _dockerignored(f, patterns)]
    assert not not_ignored, not_ignored
    assert not any(_dockerignored(f, patterns) for f in released)


def test_the_students_dockerfile_builds_from_the_release(release):
    dockerfile = (release / "Dockerfile").read_text()
    assert "COPY . /course" in dockerfile and "scripts/setup.sh" in dockerfile
    assert (release / "scripts" / "setup.sh").exists() and (release / "lab").exists()


# --- inside the release: a fresh set-up, the chapters, the exercises -------------------------

RUN_NOTEBOOKS = textwrap.dedent("""
    # Runs each notebook named in its own fresh kernel of this Python (errors allowed, as a
    # student's "Run All"), and prints, a line per notebook, each code cell's text output as JSON.
    import json, os, sys
    import nbformat
    from nbclient import NotebookClient
    for path in sys.argv[1:]:
        nb = nbformat.read(path, as_version=4)
        nb.cells.insert(0, nbformat.v4.new_code_cell(
            "import sys, manipulation, autograder\\n"
            "print('where:', sys.prefix, manipulation.__file__, autograder.__file__)"))
        NotebookClient(nb, timeout=300, kernel_name="python3", allow_errors=True,
                       resources={"metadata": {"path": os.path.dirname(path)}}).execute()
        out = []
        for c in nb.cells:
            if c.cell_type == "code":
                text = "".join(o.get("text", "") + o.get("evalue", "") + str(o.get("data", {}).get(
                    "text/plain", "")) for o in c.outputs)
                out.append({"source": c.source, "output": text})
        print(json.dumps(out), flush=True)
""")


def student_env() -> dict:
    """This environment as a student's machine has it: no PYTHONPATH or virtualenv of the
    suite's, and Python writing its bytecode caches (a machine that sets PYTHONDONTWRITEBYTECODE
    would have every kernel in the release, whose set-up does not compile, compile everything it
    imports again)."""
    drop = ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONDONTWRITEBYTECODE")
    return {k: v for k, v in os.environ.items() if k not in drop}


def _run_in_release(release: Path, *notebooks: Path) -> list[list[dict]]:
    """Each notebook's code cells (source and text output), run in the release's Python, in one
    process that gives each notebook a fresh kernel."""
    env = student_env()
    env.update(MANIPULATION_SHORT="1", OMP_NUM_THREADS="1")
    result = subprocess.run(
        [str(release / ".venv" / "bin" / "python"), "-c", RUN_NOTEBOOKS]
        + [str(n) for n in notebooks],
        cwd=release,
        env=env,
        capture_output=True,
        text=True,
        timeout=300 * len(notebooks),
    )
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.strip().splitlines()[-len(notebooks) :]
    runs = []
    for notebook, line in zip(notebooks, lines, strict=True):
        cells = json.loads(line)
        where = cells[0]["output"]
        assert (
            f"{release}/.venv" in where
            and f"{release}/manipulation" in where
            and f"{release}/autograder" in where
        ), (notebook, where)
        runs.append(cells[1:])
    return runs


def _self_check(cells: list[dict]) -> str:
    return next(c["output"] for c in reversed(cells) if "self_check(" in c["source"])


@pytest.fixture(scope="module")
def set_up(release):
    """The release's own set-up, from nothing (its `.venv` made by its `scripts/setup.sh`)."""
    env = student_env()
    env["PYTHON"] = sys.executable  # the interpreter of this suite; a venv of its base Python
    # pip's own switch (inverted: "0" means --no-compile), half the install's time. A release has
    # no sandbox: its kernels run as this user and compile what they import, once.
    env["PIP_NO_COMPILE"] = "0"
    result = subprocess.run(
        [str(release / "scripts" / "setup.sh"), "--test"],
        cwd=release,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "setup: ready" in result.stdout
    return release


def test_inside_the_release_every_chapter_runs_under_nbval(set_up):
    env = student_env()
    env.update(
        MANIPULATION_SHORT="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1"
    )
    result = subprocess.run(
        [
            str(set_up / ".venv" / "bin" / "python"),
            "-m",
            "pytest",
            "-rA",
            "-p",
            "no:cacheprovider",
            "-n",
            "0",
            "chapters",
        ],
        cwd=set_up,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-2000:]
    passed = [ln for ln in result.stdout.splitlines() if ln.startswith("PASSED chapters/")]
    for chapter in sorted((ROOT / "chapters").glob("*.ipynb")):
        assert any(f"chapters/{chapter.stem}" in ln for ln in passed), (chapter.name, passed)
    assert "FAILED" not in result.stdout and "ERROR" not in result.stdout


def test_inside_the_release_every_exercise_runs_to_its_self_check(set_up):
    """Each unmodified exercise, run top to bottom as a student would first run it: its
    self-check scores 0 and says what is not implemented yet."""
    from autograder.exercises import get

    notebooks = sorted((set_up / "exercises").rglob("*.ipynb"))
    assert len(notebooks) == len(SOLUTIONS)
    for notebook, cells in zip(notebooks, _run_in_release(set_up, *notebooks), strict=True):
        name = notebook.relative_to(set_up / "exercises").with_suffix("").as_posix()
        report = _self_check(cells)
        assert f"{name}: 0 / 10" in report, (name, report)
        assert "is not implemented yet" in report and get(name).todo in report, (name, report)


def test_inside_the_release_a_pasted_solution_gets_full_marks_without_the_references(set_up):
    assert not (set_up / "autograder" / "references").exists()
    # The cheapest exercise to run: the point is the self-check without the references.
    exercise = set_up / "exercises" / "planning" / "stowing_domain.ipynb"
    solution = nbformat.read(ROOT / "solutions" / "planning" / "stowing_domain.ipynb", as_version=4)
    nb = nbformat.read(exercise, as_version=4)
    by_id = {c.id: c for c in solution.cells}
    pasted = 0
    for cell in nb.cells:
        if "exercise" in cell.metadata.get("tags", []):
            cell.source = by_id[cell.id].source
            pasted += 1
    assert pasted
    submission = exercise.with_name("submission.ipynb")
    nbformat.write(nb, submission)
    (cells,) = _run_in_release(set_up, submission)
    report = _self_check(cells)
    assert "planning/stowing_domain: 10 / 10" in report, report
