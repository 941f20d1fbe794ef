"""The PnP exercise (perception/pnp) end to end: real notebooks, executed by a real kernel in the
sandbox, graded by one batch (two workers) for the module: plausible wrong functions (the
solution with one mistake each), and one that calls the course's solve_pose. Then, in this
process, the per-student variants: the solution scores full marks on a student's own problems,
and another student's answers do not. The unmodified exercise runs in tests/test_release.py. The
solution's full marks: its notebook's checked self-check under nbval (not graded twice).
"""

import json

import numpy as np
import pytest

from autograder.exercises import get
from autograder.exercises import pnp_problems as grader
from autograder.testing import (
    grade_all,
    imports_cell,
    notebook,
    student_cell,
    write_mistakes,
)

PNP = "perception/pnp"
FILE = "pnp.ipynb"

# name: (replacements in the solution's function, check that loses, words of its feedback)
WRONG = {
    # The keypoints passed to OpenCV as (row, column).
    "swapped": (
        [("pixels = keypoints[found]  #", "pixels = keypoints[found][:, ::-1].copy()  #")],
        "clean",
        "Likely mistake: your keypoints are in (row, column) order",
    ),
    # X_OC returned for X_CO.
    "inverse": (
        [
            (
                "return RigidTransform(RotationMatrix(R_CO), tvec.ravel())",
                "return RigidTransform(RotationMatrix(R_CO), tvec.ravel()).inverse()",
            )
        ],
        "clean",
        "Likely mistake: you return X_OC",
    ),
    # Least squares on every keypoint: the wrong ones pull the pose.
    "no_ransac": (
        [
            (
                "ok, rvec, tvec, agree = cv2.solvePnPRansac(\n        points, pixels, K, None, "
                "flags=cv2.SOLVEPNP_EPNP, reprojectionError=threshold\n    )",
                "agree = np.arange(len(pixels))\n    ok, rvec, tvec = cv2.solvePnP(points, "
                "pixels, K, None, flags=cv2.SOLVEPNP_EPNP)",
            )
        ],
        "outliers",
        "Likely mistake: no outlier rejection",
    ),
    # A pose from 4 keypoints or more, whatever min_keypoints says.
    "four_is_enough": (
        [("if found.sum() < min_keypoints:", "if found.sum() < 4:")],
        "too_few",
        "Likely mistake: you return a pose from fewer keypoints than min_keypoints",
    ),
}

# The course's solve_pose, called from inside the student's.
FORBIDDEN = '''
from manipulation.perception.dope import estimator


def solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5):
    """The course's, under my name."""
    found = estimator.solve_pose(name, keypoints, camera_info, min_keypoints, min_inliers)
    return None if found is None else found[0]
'''


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("pnp")
    subs = root / "submissions"
    # The solution is not graded here: its notebook runs under nbval (solutions/ is a test path),
    # whose checked self-check output is its full marks, and tests/test_autograder.py grades
    # solutions through the sandbox; a solution is not run twice.
    write_mistakes(subs, PNP, FILE, {k: v[0] for k, v in WRONG.items()})
    notebook(subs / "course_solve_pose" / FILE, imports_cell(PNP), FORBIDDEN, exercise=PNP)
    return grade_all(subs, "pnp exercise")


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == 1 + len(WRONG)
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_functions_get_partial_credit_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = batch["results"][f"{label}/{FILE}"]
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]


def test_calling_the_courses_solve_pose_scores_zero(batch):
    r = batch["results"][f"course_solve_pose/{FILE}"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]


# --- In this process: the grader's numbers and the variants ----------------------------------


def test_the_graders_objects_defaults_and_rotation_error_are_the_librarys():
    """The grader's side computes with numpy only: its objects, its defaults and its rotation
    error up to the shape symmetries must be the library's."""
    import inspect

    from pydrake.math import RotationMatrix

    from manipulation.perception.dope.estimator import solve_pose
    from manipulation.perception.dope.keypoints import OBJECT_NAMES, symmetric_rotation_error

    assert grader.OBJECTS == OBJECT_NAMES
    parameters = inspect.signature(solve_pose).parameters
    assert {k: parameters[k].default for k in grader.DEFAULTS} == grader.DEFAULTS
    rng = np.random.default_rng(0)
    for name in grader.OBJECTS:
        signs, about_y = grader.symmetries(name)
        for _ in range(5):
            R, R_true = grader._random_rotation(rng), grader._random_rotation(rng)
            expected = symmetric_rotation_error(name, RotationMatrix(R), RotationMatrix(R_true))
            assert grader.rotation_error(R, R_true, signs, about_y) == pytest.approx(expected)


def test_no_public_input_holds_the_truth_and_every_problem_is_as_drawn():
    exercise = get(PNP)
    inputs, refs = exercise.inputs(), exercise.load_references()
    assert not any(k.startswith("truth/") for k in inputs)
    for name in grader.problem_names():
        none = bool(np.isnan(refs[f"reference/{name}"]).all())
        assert none == (grader.spec_of(name)[3] == "none"), name


def test_a_function_that_always_returns_none_earns_only_its_signature():
    from autograder import self_check

    namespace = {"__name__": "__main__"}
    exec(
        "def solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5):\n"
        "    return None\n",
        namespace,
    )
    result = self_check(PNP, namespace["solve_pose"], show=False)
    assert result.score == get(PNP).spec("signature").weight, result.report()
    assert "a None counts only" in {c.name: c for c in result.checks}["too_few"].feedback


def _replay(answers: list) -> str:
    """A solve_pose that ignores its keypoints and returns `answers` (another student's poses,
    problem by problem, in the order the grader calls it), then None."""
    return f"""
import numpy as np
from pydrake.math import RigidTransform
ANSWERS = {answers!r}
CALLS = []

def solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5):
    k = len(CALLS)
    CALLS.append(k)
    if k < len(ANSWERS) and ANSWERS[k] is not None:
        return RigidTransform(np.array(ANSWERS[k]))
    return None
"""


def test_each_student_gets_their_own_problems():
    """The solution scores full marks on alice's problems; alice's answers (her references) score
    nothing on bob's problems where a pose is expected (the problems where None is expected are
    None for everyone)."""
    from autograder import self_check

    exercise = get(PNP)
    alice, bob = exercise.with_variant("alice"), exercise.with_variant("bob")
    a, b = alice.inputs(), bob.inputs()
    assert not np.array_equal(a["problem/clean_0/keypoints"], b["problem/clean_0/keypoints"])
    solution = {"__name__": "__main__"}  # as if defined in the notebook
    exec(imports_cell(PNP) + "\n" + student_cell(PNP), solution)
    mine = self_check(PNP, solution["solve_pose"], show=False, student="alice")
    assert mine.score == mine.max_score, mine.report()
    refs = alice.load_references()
    answers = []
    for name in grader.problem_names():
        X = refs[f"reference/{name}"]
        answers.append(None if np.isnan(X).all() else X.tolist())
    replay = {"__name__": "__main__"}
    exec(_replay(answers), replay)
    # The replay gives alice's answers, in the grader's order (her references: full marks)...
    for answer in answers:
        X = replay["solve_pose"](None, None, None)
        assert (X is None) == (answer is None) and (
            X is None or np.allclose(X.GetAsMatrix4(), answer)
        )
    # ...which are worth nothing on bob's problems.
    replay["CALLS"].clear()
    result = self_check(PNP, replay["solve_pose"], show=False, student="bob")
    scores = {c.name: c.score / c.weight for c in result.checks}
    assert all(scores[g] == 0.0 for g in grader.POSE_GROUPS), result.report()
