"""The autograder end to end: real notebooks, executed by a real kernel in the sandbox.

One batch (two workers) grades, once for the module: both solutions (their System cells), the
unmodified depth_to_point_cloud exercise (the grader's handling of a stub; every unmodified
exercise runs inside the student release, tests/test_release.py), plausible wrong submissions of
each exercise, and a submission that tries to read its neighbour. The tests read its CSV and its
per-submission JSON. Then: a rerun of the batch skips everything; Gradescope's run_autograder
in a temporary /autograder; the CLI without isolation; the stored references and exercises/ are
what the code makes.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
import time
import zipfile

import pytest

from autograder import generate, paths, references, sandbox
from autograder.batch import run_batch
from autograder.exercises import all_exercises, get
from autograder.generate import MarkerError, strip_solution
from autograder.results import VISIBILITIES, fmt
from autograder.testing import (
    CONCAT,
    DEPTH,
    EXERCISES,
    SOLUTIONS,
    assert_full_marks,
    assert_unmodified_scores_zero,
    imports_cell,
    load_json,
    mutate,
    notebook,
    small_solution,
    student_cell,
)

# name: (exercise, replacements in the solution's System, check that loses, words of the feedback)
WRONG = {
    "depth_no_scale": (
        DEPTH,
        [("z = self._scale * d", "z = d")],
        "depth_scale",
        "did you use the depth scale?",
    ),
    "depth_half_pixel": (
        DEPTH,
        [("info.center_x()", "(w / 2)"), ("info.center_y()", "(h / 2)")],
        "points",
        "principal point is off by half a pixel",
    ),
    "depth_transposed": (
        DEPTH,
        [("X_PC.rotation().matrix() @ p", "X_PC.rotation().matrix().T @ p")],
        "camera_pose",
        "transpose of camera_pose's rotation",
    ),
    "depth_no_invalid": (
        DEPTH,
        [
            ("        p[:, (d == 0) | (d == self._too_far)] = np.inf\n", ""),
            ("        p[:, np.isnan(d)] = np.nan\n", ""),
        ],
        "invalid_depth",
        "its point must be (+inf, +inf, +inf)",
    ),
    "concat_no_transform": (
        CONCAT,
        [
            (
                "X_FC.rotation().matrix() @ cloud.xyzs().astype(float)\n"
                "                    + X_FC.translation()[:, np.newaxis]",
                "cloud.xyzs().astype(float)",
            )
        ],
        "points",
        "not moved into the common frame",
    ),
    "concat_keeps_nan": (
        CONCAT,
        [("keep = ~np.any(np.isnan(p_F), axis=0)", "keep = np.ones(p_F.shape[1], bool)")],
        "nan_points",
        "drop a point whose coordinates are NaN",
    ),
    "concat_no_default_rgb": (
        CONCAT,
        [
            (
                "rgb = np.tile(self._default_rgb[:, np.newaxis], (1, cloud.size()))",
                "rgb = np.full((3, cloud.size()), 255, np.uint8)",
            )
        ],
        "colors",
        "default_rgb",
    ),
}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("class")
    subs = root / "submissions"
    for name in (DEPTH, CONCAT):
        # The solution's imports and System: the whole solution notebook runs under nbval,
        # whose checked self-check output is its full marks (a notebook is not run twice).
        small_solution(subs / "solution" / f"{name.rsplit('/', 1)[1]}.ipynb", name)
    (subs / "unmodified").mkdir(parents=True, exist_ok=True)
    shutil.copy(EXERCISES / f"{DEPTH}.ipynb", subs / "unmodified" / "depth_to_point_cloud.ipynb")
    for label, (name, replacements, _, _) in WRONG.items():
        system = mutate(student_cell(name), *replacements)
        notebook(
            subs / label / f"{name.rsplit('/', 1)[1]}.ipynb",
            imports_cell(name),
            system,
            exercise=name,
        )
    # Reads a classmate's notebook (the batch folder is hidden from every submission).
    neighbour = subs / "solution" / "depth_to_point_cloud.ipynb"
    small_solution(
        subs / "spy" / "depth_to_point_cloud.ipynb",
        DEPTH,
        f"classmate = open({str(neighbour)!r}).read()",
    )
    out = root / "grades.csv"
    start = time.monotonic()
    rows = run_batch(subs, out, workers=2, progress=False)
    seconds = time.monotonic() - start
    results = {r["submission"]: load_json(out.parent / r["feedback"]) for r in rows}
    return dict(root=root, subs=subs, out=out, rows=rows, results=results, seconds=seconds)


def result(batch, submission):
    return batch["results"][submission]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


@pytest.mark.parametrize("name", [DEPTH, CONCAT])
def test_solutions_score_full_marks(batch, name):
    r = result(batch, f"solution/{name.rsplit('/', 1)[1]}.ipynb")
    assert_full_marks(r)


@pytest.mark.parametrize("name", [DEPTH])
def test_unmodified_exercise_scores_zero_and_says_what_to_implement(batch, name):
    r = result(batch, f"unmodified/{name.rsplit('/', 1)[1]}.ipynb")
    assert_unmodified_scores_zero(r, name)


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_get_partial_credit_and_name_the_mistake(batch, label):
    name, _, lost, words = WRONG[label]
    r = result(batch, f"{label}/{name.rsplit('/', 1)[1]}.ipynb")
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]
    # The other checks (not the diagram, which sees every mistake) keep most of their credit.
    others = [x for x in r["checks"] if x["name"] not in (lost, "diagram")]
    assert sum(x["score"] for x in others) >= 0.5 * sum(x["weight"] for x in others)


@pytest.mark.skipif(sandbox.detect()[0] != "full", reason="needs root and namespaces")
def test_a_submission_cannot_read_its_classmates(batch):
    r = result(batch, "spy/depth_to_point_cloud.ipynb")
    spy = r["cells"][-1]
    assert spy["status"] == "error", r["cells"]
    assert "FileNotFoundError" in spy["error"] or "PermissionError" in spy["error"], spy
    assert r["score"] == 10  # its own work still counts


def test_batch_csv_and_rerun_skips_what_is_done(batch):
    with open(batch["out"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 + len(WRONG) + 1
    columns = list(rows[0])
    for name in (DEPTH, CONCAT):
        for spec in get(name).checks:
            assert f"{name.rsplit('/', 1)[1]}:{spec.name}" in columns
    assert all(r["status"] == "graded" for r in rows), rows
    assert all(r["isolation"] for r in rows)
    # The wrong submissions are the solution with a mistake put in: copies, as far as the
    # similarity report goes, of the solution's notebook (or of one another).
    by_name = {r["submission"]: r for r in rows}
    for label, (name, *_) in WRONG.items():
        row = by_name[f"{label}/{name.rsplit('/', 1)[1]}.ipynb"]
        assert float(row["similarity"]) >= 0.6, row
        assert by_name[row["similar_to"]]["exercise"] == name, row
    before = batch["out"].read_text()
    start = time.monotonic()
    again = run_batch(batch["subs"], batch["out"], workers=2, progress=False)
    assert time.monotonic() - start < 10
    assert len(again) == len(rows)
    assert batch["out"].read_text() == before
    print(f"batch of {len(rows)} notebooks with 2 workers: {batch['seconds']:.0f} s")


def test_a_killed_batch_resumes_and_a_changed_notebook_is_regraded(batch, tmp_path):
    """A copy of the graded batch as a kill would leave it: its last row cut off half-way, one
    row never written; and one notebook changed since. The rerun grades exactly those three."""
    root = tmp_path / "class"
    shutil.copytree(batch["root"], root)
    out, subs = root / "grades.csv", root / "submissions"
    lines = out.read_text().splitlines(keepends=True)
    header, rows = lines[0], lines[1:]
    cut, missing = rows[-1], rows[0]
    out.write_text(header + "".join(rows[1:-1]) + cut[: len(cut) // 2])
    changed = subs / "solution" / "point_cloud_concatenation.ipynb"
    nb = json.loads(changed.read_text())
    nb["cells"].append({"cell_type": "markdown", "id": "added00", "metadata": {}, "source": "x"})
    changed.write_text(json.dumps(nb))
    graded = []
    again = run_batch(subs, out, workers=2, progress=False, log=graded.append)
    expected = {next(csv.reader([line]))[0] for line in (cut, missing)}
    expected.add("solution/point_cloud_concatenation.ipynb")
    assert {r["submission"] for r in graded} == expected
    before = {r["submission"]: r for r in batch["rows"]}
    assert len(again) == len(before)
    for r in again:
        assert r["score"] == before[r["submission"]]["score"] or float(r["score"]) == float(
            before[r["submission"]]["score"]
        ), r
    with open(out, newline="") as f:
        assert len(list(csv.DictReader(f))) == len(before)


def test_a_batch_on_a_local_dask_cluster_gives_the_same_scores(batch, tmp_path):
    subs = tmp_path / "submissions"
    picked = ["solution/depth_to_point_cloud.ipynb", "depth_no_scale/depth_to_point_cloud.ipynb"]
    for rel in picked:
        (subs / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(batch["subs"] / rel, subs / rel)
    rows = run_batch(subs, tmp_path / "grades.csv", workers=2, dask="local", progress=False)
    before = {r["submission"]: r for r in batch["rows"]}
    assert [r["submission"] for r in rows] == sorted(picked)
    for r in rows:
        assert float(r["score"]) == float(before[r["submission"]]["score"]), r
        assert r["isolation"] == before[r["submission"]]["isolation"]
    done = subprocess.run(
        [sys.executable, "-m", "autograder", "batch", str(subs), "--out", str(tmp_path / "x.csv")]
        + ["--dask", "tcp://127.0.0.1:9", "--dask-timeout", "1"],
        capture_output=True,
        text=True,
        cwd=paths.ROOT,
        timeout=120,
    )
    assert done.returncode == 2 and "cannot reach the Dask scheduler" in done.stderr, done.stderr


def test_each_submission_gets_a_standalone_feedback_page(batch):
    for r in batch["rows"]:
        page = (batch["out"].parent / r["feedback"]).with_suffix(".html")
        text = page.read_text()
        assert text.startswith("<!DOCTYPE html>") and "<script" not in text
        assert f"{fmt(float(r['score']))} / {fmt(float(r['max_score']))}" in text
        for check in batch["results"][r["submission"]]["checks"]:
            assert check["name"] in text
    wrong = batch["results"]["depth_no_scale/depth_to_point_cloud.ipynb"]
    page = batch["out"].parent / "grades.results" / "depth_no_scale_depth_to_point_cloud.ipynb.html"
    assert "did you use the depth scale?" in page.read_text(), wrong


def test_the_gradebook_has_a_column_per_exercise_and_a_row_per_student(batch, tmp_path):
    roster = tmp_path / "roster.csv"
    roster.write_text(
        "id,name,sis_id,login,section\n"
        "solution,Sol Ution,1001,sol,A\n"
        "unmodified,Un Modified,1002,unm,B\n"
        "nobody,No Body,1003,nob,B\n"
    )
    out = tmp_path / "gradebook.csv"
    done = subprocess.run(
        [sys.executable, "-m", "autograder", "gradebook", str(batch["out"]), "--out", str(out)]
        + ["--roster", str(roster)],
        capture_output=True,
        text=True,
        cwd=paths.ROOT,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "not in the roster, left out of the gradebook: spy" in done.stdout
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    header, possible, students = rows[0], rows[1], rows[2:]
    assert header[:5] == ["Student", "ID", "SIS User ID", "SIS Login ID", "Section"]
    columns = {h: k for k, h in enumerate(header)}
    depth = next(h for h in header if h.endswith(f"({DEPTH})"))
    concat = next(h for h in header if h.endswith(f"({CONCAT})"))
    assert possible[0] == "Points Possible" and possible[columns[depth]] == "10"
    by_id = {row[1]: row for row in students}
    assert [row[1] for row in students] == ["solution", "unmodified", "nobody"]
    assert by_id["solution"][columns[depth]] == "10" and by_id["solution"][columns[concat]] == "10"
    assert by_id["unmodified"][columns[depth]] == "0" and by_id["unmodified"][columns[concat]] == ""
    assert by_id["nobody"][0] == "No Body" and by_id["nobody"][columns[depth]] == ""
    for content, words in (
        ("id,name\nsolution,A\nsolution,B\n", "is there twice"),
        ("name\nA\n", "has no 'id' column"),
    ):
        roster.write_text(content)
        done = subprocess.run(
            [sys.executable, "-m", "autograder", "gradebook", str(batch["out"])]
            + ["--out", str(out), "--roster", str(roster)],
            capture_output=True,
            text=True,
            cwd=paths.ROOT,
            timeout=120,
        )
        assert done.returncode == 2 and words in done.stderr, done.stderr


def test_gradescope_run_autograder_writes_valid_results(tmp_path):
    zip_path = tmp_path / "autograder.zip"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "autograder",
            "gradescope",
            "--out",
            str(zip_path),
            "--exercise",
            DEPTH,
            "--late-per-day",
            "0.1",
            "--late-cap",
            "0.3",
        ],
        check=True,
        cwd=paths.ROOT,
    )
    root = tmp_path / "autograder"
    with zipfile.ZipFile(zip_path) as z:
        names = z.namelist()
        assert "setup.sh" in names and "run_autograder" in names
        assert not any(n.startswith(("solutions/", "tests/", ".git/")) for n in names)
        assert "autograder/references/perception__depth_to_point_cloud.npz" in names
        z.extractall(root / "source")
    run = root / "source" / "run_autograder"
    run.chmod(0o755)
    small_solution(root / "submission" / "my_work.ipynb", DEPTH)
    (root / "results").mkdir()
    # Gradescope's metadata: submitted a day and a half after the due date.
    (root / "submission_metadata.json").write_text(
        json.dumps(
            {
                "created_at": "2026-03-03T11:00:00.000000-05:00",
                "assignment": {"due_date": "2026-03-01T23:00:00.000000-05:00"},
                "users": [{"id": 1234, "name": "Student User", "email": ""}],
                "previous_submissions": [],
            }
        )
    )
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), AUTOGRADER_PYTHON=sys.executable)
    subprocess.run(["bash", str(run)], check=True, env=env, cwd=root, timeout=300)
    data = load_json(root / "results" / "results.json")
    # Full marks, less the late policy's 10 % a day for two days (a day and a half).
    assert data["score"] == 8, json.dumps(data, indent=1)
    assert "Submitted 2 days after the due date: -20 %" in data["output"]
    assert data["stdout_visibility"] in VISIBILITIES
    assert {"tests", "score", "output", "execution_time"} <= set(data)
    for test in data["tests"]:
        assert set(test) >= {"name", "score", "max_score", "output", "visibility", "status"}
        assert test["visibility"] in VISIBILITIES
        assert 0 <= test["score"] <= test["max_score"]
    assert sum(t["max_score"] for t in data["tests"]) == 10


def test_run_autograder_always_writes_results(tmp_path):
    """Even when the grader cannot start at all, Gradescope gets a results.json."""
    from autograder.gradescope import RUN_AUTOGRADER

    root = tmp_path / "autograder"
    (root / "source").mkdir(parents=True)
    script = root / "source" / "run_autograder"
    script.write_text(RUN_AUTOGRADER)
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), AUTOGRADER_PYTHON="/bin/false")
    subprocess.run(["bash", str(script)], check=True, env=env)
    data = load_json(root / "results" / "results.json")
    assert data["score"] == 0 and "autograder itself failed" in data["output"]


def test_run_autograder_says_when_the_grader_was_killed(tmp_path):
    """Gradescope's memory limit kills with SIGKILL: the results say so, and what to raise."""
    from autograder.gradescope import RUN_AUTOGRADER

    root = tmp_path / "autograder"
    (root / "source").mkdir(parents=True)
    script = root / "source" / "run_autograder"
    script.write_text(RUN_AUTOGRADER)
    killed = tmp_path / "killed_python"
    killed.write_text("#!/bin/sh\nkill -9 $$\n")
    killed.chmod(0o755)
    env = dict(os.environ, AUTOGRADER_ROOT=str(root), AUTOGRADER_PYTHON=str(killed))
    subprocess.run(["bash", str(script)], check=True, env=env)
    data = load_json(root / "results" / "results.json")
    assert data["score"] == 0 and "was killed" in data["output"]
    assert "Autograder Settings" in data["output"] and "768 MB" in data["output"]


def test_cli_grade_without_isolation_warns(tmp_path):
    nb = small_solution(tmp_path / "mine.ipynb", CONCAT)
    out = tmp_path / "result.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "autograder",
            "grade",
            str(nb),
            "--isolation",
            "basic",
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=paths.ROOT,
        check=True,
    )
    data = load_json(out)
    assert data["score"] == 10 and data["isolation"] == "basic"
    assert any("isolation 'basic'" in m for m in data["messages"])
    assert done.stdout.startswith("perception/point_cloud_concatenation: 10 / 10")


def test_references_reproduce_exactly():
    """Rendering the seeded inputs again and running Drake's Systems on them gives the stored
    files (floats to within rounding: references.FLOAT_RTOL). An exercise whose inputs take
    minutes to simulate (`costly_inputs`) has its references checked on its stored inputs."""
    costly = [n for n, e in all_exercises().items() if e.costly_inputs]
    assert costly == ["integration/clutter_grasp"]  # the rest are rendered or drawn in seconds
    lines = []
    cheap = [n for n in all_exercises() if n not in costly]
    assert references.run(check=True, names=cheap, inputs=True, out=lines.append) == 0, lines
    assert references.run(check=True, names=costly, out=lines.append) == 0, lines


def test_exercises_are_up_to_date():
    lines = []
    assert generate.run(check=True, out=lines.append) == 0, lines


def test_every_exercise_has_its_notebooks_and_references():
    for name, exercise in all_exercises().items():
        assert (SOLUTIONS / exercise.notebook).exists(), name
        assert (EXERCISES / exercise.notebook).exists(), name
        assert (paths.REFERENCES / f"{exercise.slug}.npz").exists(), name
        assert abs(exercise.max_score - 10) < 1e-9
        assert len({c.name for c in exercise.checks}) == len(exercise.checks)


def test_gradescope_schema_and_hidden_checks():
    from autograder.results import CheckResult, GradeResult, gradescope_results

    r = GradeResult(
        "perception/x",
        "s.ipynb",
        [
            CheckResult("shown", 2, 1.5, "half"),
            CheckResult("secret", 1, 7, "", "hidden"),
            CheckResult("later", 1, float("nan"), "", "after_due_date"),
        ],
        messages=["a cell failed"],
    )
    data = gradescope_results([r])
    tests = {t["name"]: t for t in data["tests"]}
    assert tests["secret"]["visibility"] == "hidden" and tests["secret"]["score"] == 1
    assert tests["later"]["score"] == 0 and tests["later"]["visibility"] == "after_due_date"
    assert tests["notebook"]["output"] == "a cell failed"
    assert data["score"] == 2.5
    with pytest.raises(ValueError):
        CheckResult("x", 1, 1, "", "secret")


def test_solution_markers():
    source = (
        "def f(x):\n    # BEGIN SOLUTION: return twice x\n    return 2 * x\n    # END SOLUTION\n"
    )
    assert strip_solution(source) == (
        'def f(x):\n    # YOUR CODE HERE\n    raise NotImplementedError("return twice x")'
    )
    assert "NotImplementedError()" in strip_solution("# BEGIN SOLUTION\nx = 1\n# END SOLUTION")
    for bad in (
        "# BEGIN SOLUTION\nx = 1",
        "x = 1\n# END SOLUTION",
        "# BEGIN SOLUTION\n# BEGIN SOLUTION\n# END SOLUTION",
    ):
        with pytest.raises(MarkerError):
            strip_solution(bad)


def test_references_tolerate_the_last_bits_of_another_cpu_and_nothing_more():
    """Another CPU moves the last bits of a float (numpy's and Eigen's SIMD code paths): that
    is no difference; a change a grade could see is, and integers compare exactly."""
    import numpy as np

    X = np.array([[1.0, 0.2], [0.0, 54.0]])
    assert references.differences({"X": X}, {"X": X + 4e-16}) == []
    assert references.differences({"X": X}, {"X": X + 1e-7}) == ["X: values differ"]
    assert references.differences({"n": np.arange(3)}, {"n": np.arange(3) + 1}) == [
        "n: values differ"
    ]
    assert references.differences({"X": X}, {"X": X.astype(np.float32)}) == [
        "X: float64(2, 2) -> float32(2, 2)"
    ]


def test_gradescope_setup_picks_the_first_python_the_pins_fit(tmp_path):
    """setup.sh of the zip takes a Python in 3.11.5 to 3.13 (python3.11 on Ubuntu 22.04's
    deadsnakes may be too old) and says what to do when there is none."""
    from autograder.gradescope import SETUP_SH

    start, end = SETUP_SH.index('PYTHON=""\n'), SETUP_SH.index('if ! "$PYTHON" -c \'import venv')
    choose = SETUP_SH[start:end]
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, fits in (("python3.13", False), ("python3.12", True), ("python3.11", True)):
        (bin_dir / name).write_text(f"#!/bin/sh\nexit {0 if fits else 1}\n")
        (bin_dir / name).chmod(0o755)
    env = {"PATH": f"{bin_dir}:/usr/bin:/bin"}
    script = choose + 'echo "chose $PYTHON"\n'
    done = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True)
    assert done.stdout.strip() == f"chose {bin_dir / 'python3.12'}", done.stdout + done.stderr
    for name in ("python3.12", "python3.11"):
        (bin_dir / name).write_text("#!/bin/sh\nexit 1\n")
    env["PATH"] = str(bin_dir)  # no fitting python3 either
    done = subprocess.run(["/bin/bash", "-c", script], env=env, capture_output=True, text=True)
    assert done.returncode == 1 and "no Python 3.11.5 to 3.13" in done.stderr, done.stderr
