"""The exercise integration/clutter_grasp end to end: real notebooks, run by a real kernel in the
sandbox, graded by one batch for the module: typical wrong selections (each loses the check
that names its mistake; those that can hold nothing skip the simulation, and the feedback says
so), and one that reuses the course's selection. The solution is not in the batch: its two
short runs of the clutter-clearing simulation are the exercise's costliest part, and its
notebook runs under nbval (solutions/ is a test path), whose checked self-check output is its
full marks, so it is not simulated twice."""

import json

import numpy as np
import pytest

from autograder.exercises import get
from autograder.testing import (
    grade_all,
    imports_cell,
    mutate,
    notebook,
    student_cell,
)

NAME = "integration/clutter_grasp"
FILE = "clutter_grasp.ipynb"
FINAL = "X_WG = RigidTransform(R, c + Rm[:, 1] * (s - GRIPPER.fingertip_y))"

# name: (replacements in the solution's cell, check that loses, words of its feedback)
WRONG = {
    # The pose built with G's z along the approach (y level).
    "approach_z": (
        [(FINAL, FINAL.replace("(R,", "(R @ RotationMatrix.MakeXRotation(-np.pi / 2),"))],
        "approach",
        "the approach is along G's z",
    ),
    # The pose built with G's y pointing up.
    "from_below": (
        [(FINAL, FINAL.replace("(R,", "(R @ RotationMatrix.MakeZRotation(np.pi),"))],
        "approach",
        "comes from below",
    ),
    # The pads' centre at the cloud's centroid, whatever lies there (simulated: it may hold
    # something).
    "centroid": (
        [
            (
                "    up = np.abs(normals_W[2]) > 0.7\n",
                "    c = p_W.mean(axis=1)\n    R = rotation(0.0, 0.0, c, base_xy)\n"
                "    pad = (GRIPPER.palm_face_y + GRIPPER.fingertip_y) / 2\n"
                "    return RigidTransform(R, c - R.matrix()[:, 1] * pad)\n"
                "    up = np.abs(normals_W[2]) > 0.7\n",
            )
        ],
        "clear",
        "the cloud's centroid",
    ),
}

SKIPPED = ("approach_z", "from_below")  # hopeless on every cloud: not simulated

COURSE = '''
def select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid):
    """The course's selection in a wrapper: not the student's own."""
    from manipulation.perception.grasp_selection import bin_grasp_candidates

    grasps = bin_grasp_candidates(p_W, floor_z=floor_z, normals_W=normals_W, obstacles_W=walls_W)
    return grasps[0].X_WG if grasps else None
'''


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("clutter_grasp")
    subs = root / "submissions"
    # The unmodified exercise runs inside the student release (tests/test_release.py: its
    # self-check scores 0 and says what to implement).
    imports, student = imports_cell(NAME), student_cell(NAME)
    for label, (replacements, _, _) in WRONG.items():
        notebook(subs / label / FILE, imports, mutate(student, *replacements), exercise=NAME)
    notebook(subs / "course" / FILE, imports, COURSE, exercise=NAME)
    return grade_all(subs, "clutter_grasp")["results"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_the_clearing_check_carries_a_leaderboard_measure(batch):
    """Gradescope's leaderboard ranks the selections by the objects they cleared."""
    measure = checks(batch[f"centroid/{FILE}"])["clearing"]["measure"]  # a simulated one
    assert measure["order"] == "desc" and "cleared" in measure["name"]
    assert measure["value"] in (0, 1, 2), measure  # two piles, one pick each
    for label in SKIPPED:
        assert checks(batch[f"{label}/{FILE}"])["clearing"]["measure"]["value"] == 0


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_selections_lose_the_check_that_names_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = batch[f"{label}/{FILE}"]
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)
    assert c[lost]["score"] < c[lost]["weight"], c[lost]
    assert "Likely mistake" in c[lost]["feedback"] and words in c[lost]["feedback"], c[lost]
    assert c["signature"]["score"] == c["signature"]["weight"]  # it runs: only the grasps are wrong


@pytest.mark.parametrize("label", sorted(WRONG))
def test_selections_that_hold_nothing_skip_the_simulation(batch, label):
    c = checks(batch[f"{label}/{FILE}"])["clearing"]
    if label in SKIPPED:
        assert c["score"] == 0 and c["feedback"].startswith("Not simulated"), c
        assert "not from above" in c["feedback"], c
    else:  # grasps that may hold something are simulated
        assert "pile 1:" in c["feedback"] and "pile 2:" in c["feedback"], c


def test_reusing_the_course_selection_scores_zero(batch):
    r = batch[f"course/{FILE}"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any(
        "bin_grasp_candidates" in m and "reference implementation" in m for m in r["messages"]
    ), r["messages"]


def test_the_judge_passes_the_course_grasps_where_it_counts_them():
    """Every stored cloud counts in most geometric checks (the course's own grasp passes them
    there), and the stored piles are ones the course's selection clears an object from."""
    from autograder.exercises import clutter_geometry as geometry
    from autograder.exercises import clutter_grasp as ex

    exercise = get(NAME)
    inputs, refs = exercise.inputs(), exercise.load_references()
    bin_ = geometry.bin_of(inputs)
    course = [
        geometry.passes(
            geometry.judge(refs[f"reference/{k}/X_WG"], *geometry.cloud_of(inputs, k), bin_)
        )
        for k in range(ex.NUM_CLOUDS)
    ]
    for name in ("approach", "in_bin", "holds"):
        assert all(p[name] for p in course), (name, course)
    assert sum(p["clear"] for p in course) >= ex.NUM_CLOUDS // 2, course
    for k in range(ex.SIM_RUNS):
        assert int(inputs[f"sim/{k}/reference_cleared"]) >= 1
        assert int(refs[f"reference/sim_{k}"]) == int(inputs[f"sim/{k}/reference_cleared"])
    assert np.isfinite(inputs["sim/0/x0"]).all()
