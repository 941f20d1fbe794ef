"""The systems/pid_controller exercise end to end: real notebooks, executed by a real kernel in the
sandbox.

One batch (two workers) grades, once for the module: wrong submissions (the solution's System
with one typical mistake each) and submissions that reuse Drake's PidController or the chapter's
PdController. The solution and a System tuned to the common variant's gains, self-checked on a
student's own variant, check the per-student scenes. (The unmodified exercise runs to its self-
check in tests/test_release.py.) The solution's full marks: its notebook's checked self-check
under nbval (not graded twice).
"""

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
    write_mistakes,
)

NAME = "systems/pid_controller"
FILE = "pid_controller.ipynb"

# label: (replacements in the solution's student cell, {check that loses}, words of its feedback)
WRONG = {
    # No integral term: the chapter's PD, with its offset d / kp under the disturbance.
    "pd": (
        [("self._kp * error + self._ki * z - self._kd * v", "self._kp * error - self._kd * v")],
        {"command", "closed_loop"},
        "Likely mistake: your command has no integral term",
    ),
    # The integral of q - q_r: it pushes the joint away from the reference.
    "integral_sign": (
        [("SetFromVector(error)", "SetFromVector(-error)")],
        {"derivatives", "closed_loop"},
        "Likely mistake: the integral acts with the wrong sign",
    ),
    # The derivative term taken as + kd v (the error's derivative is -v): the loop diverges.
    "damping_sign": (
        [("- self._kd * v)", "+ self._kd * v)")],
        {"command", "closed_loop"},
        "Likely mistake: your derivative term is + kd v",
    ),
    # The integral kept in Python attributes, integrated at the output's evaluations: no state,
    # and a second run starts where the first ended.
    "python_integral": (
        [
            ("self.DeclareContinuousState(n)\n", "self._z = np.zeros(n)\n        self._t = 0.0\n"),
            (
                "        error, _ = self._error_and_velocity(context)\n"
                "        derivatives.get_mutable_vector().SetFromVector(error)\n",
                "        pass\n",
            ),
            (
                "z = context.get_continuous_state_vector().CopyToVector()",
                "t = context.get_time()\n        self._z = self._z + (t - self._t) * error\n"
                "        self._t = t\n        z = self._z",
            ),
        ],
        {"state", "command", "derivatives", "closed_loop", "determinism"},
        "Likely mistake: your System keeps something between runs outside the context",
    ),
    # The state declared as [z, 0] (2n values) instead of the integral alone.
    "state_wrong_size": (
        [
            ("self.DeclareContinuousState(n)", "self.DeclareContinuousState(2 * n)"),
            ("SetFromVector(error)", "SetFromVector(np.concatenate([error, 0 * error]))"),
            (
                "z = context.get_continuous_state_vector().CopyToVector()",
                "z = context.get_continuous_state_vector().CopyToVector()[: len(error)]",
            ),
        ],
        {"state", "command", "derivatives"},
        "your continuous state has 6 values for 3 joints",
    ),
}

# label: the student's cell, reusing the reference or the chapter's controller
FORBIDDEN = {
    "drake_subclass": '''
from pydrake.systems import controllers


class PidController(controllers.PidController):
    """Drake's, under my name."""

    def __init__(self, kp, ki, kd):
        super().__init__(kp, ki, kd)
''',
    "chapter_pd_subclass": '''
class PdController(LeafSystem):
    """The chapter's PD (copied), to build on."""

    def __init__(self, kp, kd):
        super().__init__()
        self._kp, self._kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
        n = len(self._kp)
        self.DeclareVectorInputPort("reference", n)
        self.DeclareVectorInputPort("measured_state", 2 * n)
        self.DeclareVectorOutputPort("command", n, self.CalcCommand)

    def CalcCommand(self, context, output):
        q_r = self.get_input_port(0).Eval(context)
        x = self.get_input_port(1).Eval(context)
        n = len(q_r)
        output.SetFromVector(self._kp * (q_r - x[:n]) - self._kd * x[n:])


class PidController(PdController):
    def __init__(self, kp, ki, kd):
        super().__init__(kp, kd)
''',
}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("systems_pid")
    subs = root / "submissions"
    # The solution is not graded here: its notebook runs under nbval (solutions/ is a test path),
    # whose checked self-check output is its full marks, and tests/test_autograder.py grades
    # solutions through the sandbox; a solution is not run twice.
    write_mistakes(subs, NAME, FILE, {k: v[0] for k, v in WRONG.items()})
    for label, cell in FORBIDDEN.items():
        notebook(subs / label / FILE, imports_cell(NAME), cell, exercise=NAME)
    return grade_all(subs, NAME)


def result(batch, label):
    return batch["results"][f"{label}/{FILE}"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + len(FORBIDDEN)
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_lose_the_right_checks_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = result(batch, label)
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)
    assert {n for n, x in c.items() if x["score"] < x["weight"]} == lost, json.dumps(r, indent=1)
    assert any(words in c[n]["feedback"] for n in lost), json.dumps(r, indent=1)


@pytest.mark.parametrize("label", sorted(FORBIDDEN))
def test_reusing_the_reference_or_the_chapters_pd_gets_no_credit(batch, label):
    r = result(batch, label)
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]
    word = "PidController" if label == "drake_subclass" else "derives from PdController"
    assert any(word in m for m in r["messages"]), r["messages"]


def test_a_system_tuned_to_the_common_gains_fails_a_students_variant():
    """Each student's gains, contexts and loop are their own: the solution scores full marks on
    alice's scenes (the self-check on her variant, in this trusted checkout), and a System that
    ignores the gains it is given and uses the common variant's scores full marks there, not on
    alice's."""
    from autograder import self_check

    exercise = get(NAME)
    common, alice = exercise.inputs(), exercise.with_variant("alice").inputs()
    assert set(common) == set(alice)
    assert all(not np.array_equal(common[k], alice[k]) for k in common)
    gains = {
        n: [common[f"{scope}/{g}"].tolist() for g in ("kp", "ki", "kd")]
        for n, scope in ((3, "contexts"), (1, "loop"))
    }
    cell = f"GAINS = {gains!r}\n" + mutate(
        student_cell(NAME),
        (
            "self._kp = np.asarray(kp, dtype=float)\n"
            "        self._ki = np.asarray(ki, dtype=float)\n"
            "        self._kd = np.asarray(kd, dtype=float)",
            "self._kp, self._ki, self._kd = (np.asarray(g) for g in GAINS[len(kp)])",
        ),
    )
    solution, namespace = {"__name__": "__main__"}, {"__name__": "__main__"}
    exec(imports_cell(NAME) + "\n" + student_cell(NAME), solution)
    result = self_check(NAME, solution["PidController"], show=False, student="alice")
    assert result.score == 10 and result.exercise == NAME, result.report()
    exec(imports_cell(NAME) + "\n" + cell, namespace)
    tuned = namespace["PidController"]
    assert self_check(NAME, tuned, show=False).score == 10
    theirs = {c.name: c.score / c.weight for c in self_check(NAME, tuned, False, "alice").checks}
    assert theirs["command"] == 0 and theirs["closed_loop"] <= 0.5, theirs


def test_the_loops_joint_is_the_chapters():
    """The exercises' loop (manipulation.feedback_loop) runs chapter 1's joint: the chapter's
    own MakeJoint cell, executed, builds the same LinearSystem."""
    from pathlib import Path

    from pydrake.systems.primitives import LinearSystem

    from manipulation.feedback_loop import MakeJoint

    source = (Path(__file__).resolve().parents[1] / "chapters" / "01_systems.py").read_text()
    start = source.index("J, b = ")
    namespace = {"np": np, "LinearSystem": LinearSystem}
    exec(source[start : source.index("# %%", start)], namespace)
    chapters, ours = namespace["MakeJoint"](), MakeJoint()
    for matrix in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(chapters, matrix)(), getattr(ours, matrix)())
