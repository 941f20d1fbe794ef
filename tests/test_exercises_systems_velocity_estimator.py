"""The systems/velocity_estimator exercise end to end: real notebooks, executed by a real kernel in
the sandbox.

One batch (two workers) grades, once for the module: wrong submissions (the solution's System
with one typical mistake each) and one that wraps the course's estimator. A System tuned to the
common variant's period checks the per-student scenes. (The unmodified exercise runs to its
self-check in tests/test_release.py.) The solution's full marks: its notebook's checked self-
check under nbval (not graded twice).
"""

import json

import numpy as np
import pytest

from autograder.exercises import get
from autograder.exercises import velocity_estimator as grader
from autograder.testing import (
    grade_all,
    imports_cell,
    mutate,
    notebook,
    student_cell,
    write_mistakes,
)

NAME = "systems/velocity_estimator"
FILE = "velocity_estimator.ipynb"

# label: (replacements in the solution's student cell, {checks that lose}, words of the feedback)
WRONG = {
    # The finite difference in rad per update, not rad/s.
    "no_division": (
        [("difference = (q - q_prev) / self._h", "difference = q - q_prev")],
        {"start", "signals", "closed_loop"},
        "Likely mistake: your finite difference is not divided by the period",
    ),
    # The filter's coefficient inverted: tau / (tau + h) instead of h / (tau + h).
    "inverted_coefficient": (
        [("self._alpha = h / (tau + h)", "self._alpha = tau / (tau + h)")],
        {"start", "signals", "closed_loop"},
        "Likely mistake: your filter's coefficient is inverted",
    ),
    # No initialization: the first update differences the first position against zero.
    "no_initialization": (
        [("        self.DeclareInitializationDiscreteUpdateEvent(self.Initialize)\n", "")],
        {"start", "signals", "closed_loop"},
        "Likely mistake: your first update starts from q_prev = 0",
    ),
    # The update only keeps the last position; the filter step is taken in the output, from the
    # current position (direct feedthrough).
    "in_the_output": (
        [
            ("estimate = v_prev + self._alpha * (difference - v_prev)", "estimate = v_prev"),
            (
                "prerequisites_of_calc={self.xd_ticket()}",
                "prerequisites_of_calc={self.all_sources_ticket()}",
            ),
            (
                "        output.SetFromVector(context.get_discrete_state(self._state).value()"
                "[self._n :])\n",
                "        previous = context.get_discrete_state(self._state).value()\n"
                "        q_prev, v_prev = previous[: self._n], previous[self._n :]\n"
                "        difference = (self._q.Eval(context) - q_prev) / self._h\n"
                "        output.SetFromVector(v_prev + self._alpha * (difference - v_prev))\n",
            ),
        ],
        {"feedthrough", "start", "signals", "closed_loop"},
        "Likely mistake: the velocity is computed in the output from the current position",
    ),
}

WRAPPER = '''
from manipulation import feedback_loop


class VelocityEstimator(feedback_loop.VelocityEstimator):
    """The course's estimator, under my name."""
'''


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("systems_velocity")
    subs = root / "submissions"
    # The solution is not graded here: its notebook runs under nbval (solutions/ is a test path),
    # whose checked self-check output is its full marks, and tests/test_autograder.py grades
    # solutions through the sandbox; a solution is not run twice.
    write_mistakes(subs, NAME, FILE, {k: v[0] for k, v in WRONG.items()})
    notebook(subs / "wrapper" / FILE, imports_cell(NAME), WRAPPER, exercise=NAME)
    return grade_all(subs, NAME)


def result(batch, label):
    return batch["results"][f"{label}/{FILE}"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == 1 + len(WRONG)
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_lose_the_right_checks_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = result(batch, label)
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)
    assert {n for n, x in c.items() if x["score"] < x["weight"]} == lost, json.dumps(r, indent=1)
    assert all(words in c[n]["feedback"] for n in lost - {"closed_loop"}), json.dumps(r, indent=1)


def test_wrapping_the_courses_estimator_gets_no_credit(batch):
    r = result(batch, "wrapper")
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]


def test_the_mistake_models_are_the_references_recursion():
    """The models of the mistakes, without a mistake, give the reference System's stored
    outputs; each mistake's model differs from them."""
    exercise = get(NAME)
    inputs, refs = exercise.inputs(), exercise.load_references()
    for k in range(grader.SIGNALS):
        q = inputs[f"signal{k}/q"]
        h, tau = float(inputs[f"signal{k}/h"]), float(inputs[f"signal{k}/tau"])
        right = grader.model_velocity(q, h, tau, None)
        assert grader._close(right, refs[f"signal{k}/v"]).all()
        for mistake in grader.MISTAKES:
            assert not grader._close(refs[f"model/{mistake}/signal{k}"], right).all(), mistake


def test_a_system_tuned_to_the_common_periods_fails_a_students_variant():
    """Each student's signals and loop are their own: an estimator that ignores the h and tau
    it is given and uses the common variant's scores full marks there, not on alice's."""
    from autograder import self_check

    exercise = get(NAME)
    common, alice = exercise.inputs(), exercise.with_variant("alice").inputs()
    assert set(common) == set(alice)
    assert all(not np.array_equal(common[k], alice[k]) for k in common)
    # The common variant's (h, tau) of the System built for two joints, and of the loop's.
    timing = {
        2: (float(common["signal0/h"]), float(common["signal0/tau"])),
        1: (float(common["loop/h"]), float(common["loop/tau"])),
    }
    # (The probe builds one estimator per signal: its h and tau are the signal's, so this one
    # is right on the first signal and the loop of the common variant only.)
    cell = f"TIMING = {timing!r}\n" + mutate(
        student_cell(NAME),
        ("super().__init__()\n", "super().__init__()\n        h, tau = TIMING[n]\n"),
    )
    namespace = {"__name__": "__main__"}
    exec(imports_cell(NAME) + "\n" + cell, namespace)
    tuned = namespace["VelocityEstimator"]
    mine = {c.name: c.score / c.weight for c in self_check(NAME, tuned, show=False).checks}
    theirs = {c.name: c.score / c.weight for c in self_check(NAME, tuned, False, "alice").checks}
    assert mine["period"] == mine["closed_loop"] == 1.0, mine
    assert theirs["period"] == theirs["closed_loop"] == 0.0, theirs
    assert theirs["signals"] < mine["signals"], (mine, theirs)
