"""The station/diff_ik exercise end to end: real notebooks, executed by a real kernel in the
sandbox, and its per-student variants.

One batch (two workers) grades, once for the module: wrong submissions (the solution's System
with one typical mistake each) and one that derives from the course's own
PseudoInverseController. The tests read the batch's per-submission JSON. (tests/test_release.py
runs the unmodified exercise to its self-check.) The solution's full marks: its notebook's
checked self-check under nbval (not graded twice).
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

NAME = "station/diff_ik"
SHORT = "diff_ik"

# name: (replacements in the solution's student cell, the checks that lose, words of the
# feedback of the first)
WRONG = {
    # The Jacobian expressed in G, not in W.
    "expressed_in_G": (
        [
            (
                "            self._W,\n            self._W,\n",
                "            self._W,\n            self._G,\n",
            )
        ],
        ("achieves", "tracking"),
        "Likely mistake: your Jacobian is expressed in G",
    ),
    # V read as [v; w].
    "swapped": (
        [
            (
                "np.linalg.pinv(J_G) @ self._V.Eval(context)",
                "np.linalg.pinv(J_G) @ np.roll(self._V.Eval(context), 3)",
            )
        ],
        ("achieves", "tracking"),
        "Likely mistake: your command reads V_WG_desired as [v; w]",
    ),
    # The transpose for the pseudo-inverse.
    "transpose": (
        [("np.linalg.pinv(J_G) @", "J_G.T @")],
        ("achieves", "tracking"),
        "Likely mistake: your command is J^T V",
    ),
    # The Jacobian of link 7 (the flange), not of G.
    "link7": (
        [
            (
                'plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))',
                'plant.GetFrameByName("iiwa_link_7")',
            )
        ],
        ("achieves", "tracking"),
        "Likely mistake: your Jacobian is that of the iiwa's link 7",
    ),
    # Six joints solved square: achieves V, not the shortest, and blows up where J loses rank.
    "square": (
        [
            (
                "np.linalg.pinv(J_G) @ self._V.Eval(context)",
                "np.append(np.linalg.solve(J_G[:, :6], self._V.Eval(context)), 0.0)",
            )
        ],
        ("minimum_norm", "singular"),
        "Likely mistake: your command moves six of the seven joints",
    ),
}

FORBIDDEN = '''
from manipulation.station.diff_ik import PseudoInverseController as CoursesController


class PseudoInverseController(CoursesController):
    """The course's controller, under my name."""
'''


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("diff_ik")
    subs = root / "submissions"
    # The solution is not graded here: its notebook runs under nbval (solutions/ is a test path),
    # whose checked self-check output is its full marks, and tests/test_autograder.py grades
    # solutions through the sandbox; a solution is not run twice.
    write_mistakes(subs, NAME, f"{SHORT}.ipynb", {k: v[0] for k, v in WRONG.items()})
    notebook(subs / "subclass" / f"{SHORT}.ipynb", imports_cell(NAME), FORBIDDEN, exercise=NAME)
    return grade_all(subs, NAME)


def result(batch, label):
    return batch["results"][f"{label}/{SHORT}.ipynb"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + 1
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_lose_the_right_checks_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = result(batch, label)
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)
    for name in lost:
        assert c[name]["score"] < c[name]["weight"], c[name]
    assert words in c[lost[0]]["feedback"], c[lost[0]]["feedback"]
    assert c["ports"]["score"] == c["ports"]["weight"], c["ports"]


def test_deriving_from_the_courses_controller_gets_no_credit(batch):
    r = result(batch, "subclass")
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]


# --- Variants: each student's own seeds --------------------------------------------------------

REPLAY = """
import numpy as np
from pydrake.systems.framework import LeafSystem

Q, COMMANDS = np.array(ANSWERS["q"]), np.array(ANSWERS["v"])


class PseudoInverseController(LeafSystem):
    \"\"\"Another student's commands, looked up by the nearest of their joints.\"\"\"

    def __init__(self, plant):
        super().__init__()
        self.DeclareVectorInputPort("V_WG_desired", 6)
        self.DeclareVectorInputPort("iiwa_position_measured", 7)
        self.DeclareVectorOutputPort("iiwa_velocity_command", 7, self.CalcOutput)

    def CalcOutput(self, context, output):
        q = self.get_input_port(1).Eval(context)
        output.SetFromVector(COMMANDS[np.argmin(np.linalg.norm(Q - q, axis=1))])
"""


def _grade(exercise, system, inputs, tmp_path):
    """`system` graded on `exercise`'s variant as the grader grades it (its probe in this
    process; the variant's references computed by the grader and cached)."""
    from autograder.selfcheck import probe_student

    outputs = probe_student(exercise, system, tmp_path, inputs=inputs)
    checks, _ = exercise.grade_all(outputs, exercise.load_references(), inputs)
    return {c.name: c.score for c in checks}


def test_each_student_has_own_seeds_the_solution_passes_and_a_replay_does_not(tmp_path):
    """Alice's and Bob's inputs differ everywhere; the solution scores full marks on Alice's;
    Alice's reference commands, replayed, score nothing on Bob's commands."""
    from autograder.exercises import get

    exercise = get(NAME)
    alice, bob = exercise.with_variant("alice"), exercise.with_variant("bob")
    a, b, base = alice.inputs(), bob.inputs(), exercise.inputs()
    assert set(a) == set(b) == set(base) and exercise.variant_note
    assert all(not np.array_equal(a[key], b[key]) for key in base)

    namespace = {"__name__": "__main__"}
    exec(imports_cell(NAME) + "\n" + student_cell(NAME), namespace)
    solution = _grade(alice, namespace["PseudoInverseController"], a, tmp_path / "alice")
    assert sum(solution.values()) == 10, solution

    refs = alice.load_references()
    q = np.concatenate([a["commands/q"], a["singular/q"]])
    v = np.concatenate([refs["commands/command"], refs["singular/command"]])
    replay = {"__name__": "__main__", "ANSWERS": {"q": q.tolist(), "v": v.tolist()}}
    exec(REPLAY, replay)
    scores = _grade(bob, replay["PseudoInverseController"], b, tmp_path / "bob")
    assert scores["achieves"] == scores["minimum_norm"] == 0, scores
    assert scores["singular"] < 1 and scores["tracking"] < 3.5, scores


def test_the_graders_mistakes_are_mistakes():
    """Every mistake model's command differs from the reference's at every seeded sample (else
    its feedback could be given to a right answer)."""
    from autograder.exercises import diff_ik as grader
    from autograder.exercises import get

    refs = get(NAME).load_references()
    for scenario in ("commands", "singular"):
        right = refs[f"{scenario}/command"]
        for mistake in grader.MISTAKES:
            model = refs[f"{scenario}/model/{mistake}"]
            d = np.linalg.norm(model - right, axis=1) / np.linalg.norm(right, axis=1)
            assert np.all(d > 10 * grader.MODEL_TOL), (scenario, mistake, d)
