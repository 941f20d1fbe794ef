"""The exercise planning/open_door end to end: real notebooks, executed by a real kernel in the
sandbox, graded on simulated scenes.

One batch (two workers) grades, once for the module: plausible wrong submissions (the solution's
OpenDoor with one mistake each) and one that wraps the course's own OpenDoor. The tests read the
batch's per-submission JSON. (The unmodified exercise runs in tests/test_release.py; the
references and exercises/ are checked in tests/test_autograder.py.) The solution's full marks:
its notebook's checked self-check under nbval (not graded twice).
"""

import json

import numpy as np
import pytest

from autograder.testing import (
    grade_all,
    imports_cell,
    notebook,
    student_cell,
    write_mistakes,
)

NAME = "planning/open_door"
FILE = "open_door.ipynb"

# name: (replacements in the solution's student cell, check that loses, words of its feedback)
WRONG = {
    # The turn's sense without the door's sign: the left door's arc turns it shut.
    "arc_ignores_the_doors_sign": (
        [
            (
                "RotationMatrix(AngleAxis(self.sign * dtheta, self.a_W))",
                "RotationMatrix(AngleAxis(dtheta, self.a_W))",
            )
        ],
        "pull_arc",
        "for the left door your arc turns the door shut",
    ),
    # The arc about the world's vertical through the robot's base, not the hinge line.
    "arc_about_the_base": (
        [
            (
                "p_WG = self.p_WJ + R @ (X_WG0.translation() - self.p_WJ)",
                "p_WG = R @ X_WG0.translation()",
            )
        ],
        "pull_arc",
        "turns about the world's vertical through its origin",
    ),
    # The gripper's origin beyond the handle, inside the door's slab.
    "grasp_behind_the_handle": (
        [("p_WH - self.params.handle_depth * y_G", "p_WH + self.params.handle_depth * y_G")],
        "grasp_pose",
        "Likely mistake: the grasp is on the wrong side of the handle",
    ),
    # The pull issued with the release's finger command: the fingers open as it starts.
    "fingers_open_during_the_pull": (
        [
            (
                'return self.issue("pull", self.pull_plan(self.grasp.theta_target))',
                'return self.issue("pull", self.pull_plan(self.grasp.theta_target), p.grasp_width)',
            )
        ],
        "grip",
        "Likely mistake: the fingers let go of the handle before the pull was over",
    ),
    # SUCCESS straight after the release: the arm stays round the handle.
    "no_retreat": (
        [('if stage.name == "release":', 'if stage.name == "never":')],
        "clear",
        "Likely mistake: no retreat: the arm stays in the door's swing",
    ),
}

WRAPPER = '''
from manipulation.planning import behaviors


class OpenDoor(py_trees.behaviour.Behaviour):
    """The course's OpenDoor, ticked from inside mine."""

    def __init__(self, door, robot_model, name=None):
        super().__init__(name or "OpenDoor")
        self._inner = behaviors.OpenDoor(door, robot_model, params=PARAMS)

    def update(self):
        self._inner.tick_once()
        return self._inner.status
'''


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("open_door")
    subs = root / "submissions"
    # The solution is not graded here: its notebook runs under nbval (solutions/ is a test path),
    # whose checked self-check output is its full marks, and tests/test_autograder.py grades
    # solutions through the sandbox; a solution is not run twice.
    write_mistakes(subs, NAME, FILE, {k: v[0] for k, v in WRONG.items()})
    notebook(subs / "course_wrapper" / FILE, imports_cell(NAME), WRAPPER, exercise=NAME)
    return grade_all(subs, "open_door")


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + 1
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_lose_the_right_check_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = batch["results"][f"{label}/{FILE}"]
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]


def test_the_doors_sign_costs_one_scene_of_two(batch):
    """Partial credit per scene: the arc that ignores the sign opens the right door, not the
    left, so every scene check is worth half."""
    c = checks(batch["results"][f"arc_ignores_the_doors_sign/{FILE}"])
    for name in ("stages", "opened", "clear"):
        assert c[name]["score"] == pytest.approx(c[name]["weight"] / 2), c[name]


def test_wrapping_the_course_gets_no_credit(batch):
    r = batch["results"][f"course_wrapper/{FILE}"]
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]


def test_the_graders_numbers_are_the_librarys():
    """The grader's side does not import the library: its copies must be the library's."""
    from autograder.exercises import open_door as grader
    from manipulation.planning.behaviors import DOOR, STAGES
    from manipulation.planning.door import DOORS, OPEN_ANGLE

    assert grader.STAGES == STAGES and grader.DOORS == DOORS
    assert grader.OPEN_ANGLE_DEG == pytest.approx(np.degrees(OPEN_ANGLE))
    assert grader.HANDLE_WIDTH == pytest.approx(2 * DOOR.handle_radius)
    assert (grader.GRIP_BELOW, grader.GRIP_ABOVE) == (DOOR.closed_below, DOOR.closed_above)
    assert grader.GRASP_WIDTH == DOOR.grasp_width


def test_students_get_their_own_scenes():
    """Variants: two students' doors, angles and arm starts differ, the same id gives the
    same, and the refusals' situations are everyone's."""
    from autograder.exercises import get

    exercise = get(NAME)
    # (variant_inputs, not inputs: the latter makes the variant's references too, in simulation)
    a = exercise.with_variant("alice").variant_inputs()
    b = exercise.with_variant("bob").variant_inputs()
    again = exercise.with_variant("alice").variant_inputs()
    base = exercise.inputs()
    assert set(a) == set(b) == set(base)
    for key in ("scene/theta_deg", "scene/q_offset", "grasp/theta_deg", "arc/dtheta_deg"):
        assert not np.array_equal(a[key], b[key]) and not np.array_equal(a[key], base[key])
        np.testing.assert_array_equal(a[key], again[key])


def _reference_units(exercise, student, folder):
    """The reference's unit outputs on `student`'s cases: ({step: (arrays, "")}, references)."""
    from autograder.exercise import Outputs, ProbeReport
    from autograder.exercises.open_door import scene_scenario
    from manipulation.planning.behaviors import OpenDoor, RobotModel

    inputs = exercise.with_variant(student).variant_inputs()
    report = ProbeReport(folder, NAME)
    report.forbidden = {}
    robot = RobotModel(scene_scenario(inputs, 0))
    report.step("construct", lambda: True, 60)
    report.step("unit_grasp", lambda: exercise._grasp_poses(OpenDoor, robot, inputs, report), 60)
    report.step("unit_arc", lambda: exercise._arc(OpenDoor, robot, inputs, report), 60)
    outputs = Outputs(folder)
    steps = ("unit_grasp", "unit_arc")
    refs = {f"{s}/{k}": v for s in steps for k, v in outputs.arrays(s).items()}
    return {s: exercise._load(outputs, s) for s in steps}, refs, outputs


def test_another_students_grasps_and_arcs_score_nothing(tmp_path):
    """The unit cases vary per student: the reference's own grasp poses and arcs, computed on
    bob's cases, are worth full marks against bob's references and little (the grasps: a case
    whose door angle happens to be near alice's earns a little) or nothing (the arcs) against
    alice's."""
    from autograder.exercises import get
    from autograder.exercises import open_door_grading as grading

    exercise = get(NAME)
    _, alice, _ = _reference_units(exercise, "alice", tmp_path / "alice")
    bob_units, bob, outputs = _reference_units(exercise, "bob", tmp_path / "bob")
    on_alice = grading.grasp_pose(exercise, bob_units["unit_grasp"], alice)
    on_bob = grading.grasp_pose(exercise, bob_units["unit_grasp"], bob)
    assert on_alice.score < 0.3 * on_alice.weight, on_alice.feedback
    assert on_bob.score == on_bob.weight, on_bob.feedback
    arc = grading.pull_arc(exercise, bob_units["unit_arc"], alice, outputs)
    assert arc.score == 0, arc.feedback
    arc = grading.pull_arc(exercise, bob_units["unit_arc"], bob, outputs)
    assert arc.score == arc.weight, arc.feedback


def test_an_arc_from_the_courses_about_hinge_is_spotted():
    """pull_arc scores 0 for an arc made by DoorAngle.about_hinge (the probe looks for it in
    the student's methods); the solution's own arc is not flagged."""
    from autograder.exercises.open_door import _uses_about_hinge

    namespace = {"__name__": "__main__"}  # as if defined in the notebook
    exec(imports_cell(NAME) + "\n" + student_cell(NAME), namespace)
    assert not _uses_about_hinge(namespace["OpenDoor"])
    exec(
        "class Borrowed(OpenDoor):\n"
        "    def pull_poses(self, X_WG0, dthetas):\n"
        "        return [self.angle.about_hinge(d) @ X_WG0 for d in dthetas]\n",
        namespace,
    )
    assert _uses_about_hinge(namespace["Borrowed"])
