"""Per-student variants (Exercise.with_variant), on the ICP exercise: each student's synthetic
scenarios are drawn from the exercise's secret seed and their id, the references of a variant
are computed by the grader and cached, the same id gives the same scenes and score, and a
submission that replays another student's answers scores zero on every check whose scenes
vary. Real grades, in the sandbox."""

from __future__ import annotations

import json

import numpy as np
import pytest

from autograder.batch import run_batch
from autograder.exercises import get
from autograder.exercises.icp import CHECK_SCENARIOS, SYNTHETIC
from autograder.grade import grade_notebook
from autograder.testing import imports_cell, notebook, small_solution

ICP = "perception/icp"
EXERCISE = get(ICP)
VARIED = tuple(CHECK_SCENARIOS)  # every check but the diagram's (the shared cabinet scene)


def test_two_students_get_different_scenes_and_the_same_id_the_same():
    alice, bob = EXERCISE.with_variant("alice"), EXERCISE.with_variant("bob")
    a, b, again = alice.inputs(), bob.inputs(), EXERCISE.with_variant("alice").inputs()
    base = EXERCISE.inputs()
    assert set(a) == set(b) == set(base)
    for name in SYNTHETIC:
        assert not np.array_equal(a[f"{name}/p_S"], b[f"{name}/p_S"])
        assert not np.array_equal(a[f"{name}/p_S"], base[f"{name}/p_S"])
        np.testing.assert_array_equal(a[f"{name}/p_S"], again[f"{name}/p_S"])
    shared = [k for k in base if k.split("/")[0] not in SYNTHETIC]
    assert shared and all(np.array_equal(a[k], base[k]) for k in shared)
    assert alice.variant_file() != bob.variant_file()
    assert EXERCISE.with_variant(None) is EXERCISE
    with pytest.raises(ValueError, match="printable"):
        EXERCISE.with_variant("a\nb")


def _replay(answers: dict) -> str:
    """An icp_point_to_point that ignores its inputs and returns `answers` (another student's
    results, scenario by scenario, in the order the grader calls it), then its guess."""
    table = {k: [np.asarray(v).tolist() for v in pair] for k, pair in answers.items()}
    return f"""
import numpy as np
from pydrake.math import RigidTransform
from manipulation.perception.icp import IcpResult
ANSWERS = {json.dumps(list(table.values()))}
CALLS = []

def icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7,
                       max_correspondence_distance=np.inf):
    k = len(CALLS)
    CALLS.append(k)
    if k < len(ANSWERS):
        X, (iterations, rmse, converged, inlier_fraction) = ANSWERS[k]
        return IcpResult(RigidTransform(np.array(X)), int(iterations), rmse, bool(converged),
                         inlier_fraction)
    return IcpResult(X_init, 0, 0.0, True, 1.0)
"""


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("variants")
    alice_refs = EXERCISE.with_variant("alice").load_references()
    answers = {n: (alice_refs[f"{n}/X"], alice_refs[f"{n}/fields"]) for n in SYNTHETIC}
    replay = notebook(folder / "replay.ipynb", imports_cell(ICP), _replay(answers), exercise=ICP)
    solution = small_solution(folder / "solution.ipynb", ICP)
    # A batch: each student is their folder, and must be in the roster.
    subs = folder / "class"
    for student in ("alice", "carol"):
        (subs / student).mkdir(parents=True)
        (subs / student / "icp.ipynb").write_bytes(replay.read_bytes())
    roster = folder / "roster.csv"
    roster.write_text("id,name\nalice,Alice\nbob,Bob\n")
    rows = run_batch(subs, folder / "grades.csv", variants=True, roster=roster, progress=False)
    return {
        "batch": {r["submission"]: r for r in rows},
        "solution as alice": grade_notebook(solution, student="alice"),
        "solution as alice again": grade_notebook(solution, student="alice"),
        "replay as alice": grade_notebook(replay, student="alice"),
        "replay as bob": grade_notebook(replay, student="bob"),
    }


def scores(result) -> dict:
    return {c.name: c.score / c.weight for c in result.checks}


def test_the_solution_scores_full_marks_on_its_own_variant_every_time(graded):
    first, again = graded["solution as alice"], graded["solution as alice again"]
    assert first.score == first.max_score, first.report()
    assert scores(first) == scores(again)
    assert any("own variant" in m for m in first.messages), first.messages


def test_replaying_another_students_answers_scores_zero_where_the_scenes_vary(graded):
    mine, theirs = scores(graded["replay as alice"]), scores(graded["replay as bob"])
    for check in VARIED:
        assert mine[check] == 1.0, graded["replay as alice"].report()  # right for alice
        assert theirs[check] == 0.0, graded["replay as bob"].report()  # worth nothing to bob


def test_the_self_check_uses_the_students_variant_where_it_can_make_it():
    """In the instructor's checkout the secret seed is readable, so the self-check runs on the
    student's own scenes: alice's answers pass it as alice, not as bob."""
    from autograder import self_check

    refs = EXERCISE.with_variant("alice").load_references()
    namespace = {"__name__": "__main__"}  # as if defined in the notebook
    exec(_replay({n: (refs[f"{n}/X"], refs[f"{n}/fields"]) for n in SYNTHETIC}), namespace)
    for student, expected in (("alice", 1.0), ("bob", 0.0)):
        namespace["CALLS"].clear()
        result = self_check(ICP, namespace["icp_point_to_point"], show=False, student=student)
        assert all(scores(result)[c] == expected for c in VARIED), result.report()


def test_a_batch_grades_each_student_on_their_folders_variant_and_checks_the_roster(graded):
    alice, carol = graded["batch"]["alice/icp.ipynb"], graded["batch"]["carol/icp.ipynb"]
    assert alice["status"] == "graded"
    assert float(alice["score"]) == graded["replay as alice"].score
    assert carol["status"].startswith("error") and "unknown student id 'carol'" in carol["status"]


@pytest.mark.parametrize(
    "name, varied",
    [
        ("perception/point_cloud_concatenation", ("synthetic/",)),
        ("perception/depth_to_point_cloud", ("dropouts/",)),
        ("planning/plan_runner", ("/knots", "q_measured")),  # the plans' times stay
    ],
)
def test_the_other_varied_exercises_vary_what_they_say(name, varied):
    exercise = get(name)
    a = exercise.with_variant("alice").inputs()
    b, base = exercise.with_variant("bob").inputs(), exercise.inputs()
    assert set(a) == set(base) and exercise.variant_note
    for key in base:
        same = np.array_equal(a[key], b[key], equal_nan=True)
        assert same == (not any(v in key for v in varied)), key


def test_a_batch_names_bad_input_before_grading_anything(tmp_path):
    import subprocess
    import sys

    from autograder import paths

    def batch(*args):
        return subprocess.run(
            [sys.executable, "-m", "autograder", "batch", *map(str, args)],
            capture_output=True,
            text=True,
            cwd=paths.ROOT,
            timeout=120,
        )

    empty = tmp_path / "empty"
    empty.mkdir()
    done = batch(empty, "--out", tmp_path / "g.csv")
    assert done.returncode == 2 and "no notebooks (*.ipynb) under" in done.stderr
    done = batch(tmp_path / "nowhere", "--out", tmp_path / "g.csv")
    assert done.returncode == 2 and "is not a folder of submissions" in done.stderr
    subs = tmp_path / "class" / "alice"
    subs.mkdir(parents=True)
    (subs / "icp.ipynb").write_text("{}")
    roster = tmp_path / "roster.csv"
    roster.write_text("id\nalice\nalice\n")
    done = batch(subs.parent, "--out", tmp_path / "g.csv", "--variants", "--roster", roster)
    assert done.returncode == 2 and "is there twice" in done.stderr, done.stderr
