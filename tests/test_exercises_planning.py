"""The planning exercises (planning/plan_runner, planning/place_behaviour,
planning/stowing_domain) end to end: real notebooks, executed by a real kernel in the sandbox.

One batch (two workers) grades, once for the module: plausible wrong
submissions of each exercise (the solution's System, behaviour or actions with one mistake), and
one submission of each that uses the course's own implementation. The tests read the batch's
per-submission JSON.
(tests/test_autograder.py checks, for every exercise, that the notebooks and references exist,
that the references reproduce exactly and that exercises/ is up to date.)
"""

import json

import pytest

from autograder.testing import (
    grade_all,
    imports_cell,
    mutate,
    notebook,
    student_cell,
)

RUNNER = "planning/plan_runner"
PLACE = "planning/place_behaviour"
DOMAIN = "planning/stowing_domain"
EXERCISES = (RUNNER, PLACE, DOMAIN)

# name: (exercise, replacements in the solution's student cell, check that loses, words of its
# feedback)
WRONG = {
    # The plan played at the simulation's time, not from its arrival.
    "runner_ignores_start_time": (
        RUNNER,
        [("t_plan = t - start", "t_plan = t")],
        "follows",
        "a plan's own time starts when it arrives",
    ),
    # After the plan's end, the command follows the measured position instead of holding.
    "runner_no_hold_after_end": (
        RUNNER,
        [
            (
                "q = plan.q(plan.duration())  # the plan is over: hold its last position",
                "q = self._q_measured.Eval(context)",
            )
        ],
        "holds_last",
        "goes back to the measured position",
    ),
    # The fingers open straight after the entry, 2 cm above the shelf: the can drops.
    "place_releases_before_down": (
        PLACE,
        [
            (
                'if stage.name == "enter":\n'
                '            return self.issue("lower", self.from_here(self.plans["lower"]))',
                'if stage.name == "enter":\n'
                '            return self.hold("release", MOTION.wsg_open)',
            )
        ],
        "release",
        "the fingers opened before the 'lower' stage",
    ),
    # The can's centre a whole can height above the shelf: the gripper no longer fits in.
    "place_wrong_height": (
        PLACE,
        [
            (
                "s.z + half_height + PLACE.release_height])",
                "s.z + 2 * half_height + PLACE.release_height])",
            )
        ],
        "place_poses",
        "a whole can height above",
    ),
    # open-door without (at-home): the plans open a door wherever the arm is.
    "domain_door_anywhere": (
        DOMAIN,
        [(":precondition (and (at-home) (gripper-empty))", ":precondition (and (gripper-empty))")],
        "shut",
        "Likely mistake: your open-door runs wherever the arm is",
    ),
    # pick keeps the gripper empty: two objects in the gripper at once.
    "domain_pick_keeps_empty": (
        DOMAIN,
        [("(holding ?obj) (not (gripper-empty))", "(holding ?obj)")],
        "several",
        "Likely mistake: your pick leaves the gripper empty",
    ),
    # place on any surface, reachable or not: the shelves behind shut doors too.
    "domain_place_anywhere": (
        DOMAIN,
        [("(and (reachable ?to) (holding ?obj))", "(and (holding ?obj))")],
        "impossible",
        "Likely mistake: your place puts the object on a shelf the arm cannot get at",
    ),
    # open-door opens the door and nothing else: no shelf ever becomes reachable.
    "domain_door_opens_nothing": (
        DOMAIN,
        [
            (
                "\n                 (reachable bottom_shelf) (reachable middle_shelf) "
                "(reachable top_shelf)",
                "",
            )
        ],
        "shut",
        "finds no plan wherever a door must be opened",
    ),
}

# name: (exercise, the student's cell: a wrapper or a subclass of the course's implementation)
FORBIDDEN = {
    "runner_subclass": (
        RUNNER,
        '''
from manipulation.planning import plan_runner as course_runner


class RobotPlanRunner(course_runner.RobotPlanRunner):
    """The course's runner, under my name."""
''',
    ),
    "place_wrapper": (
        PLACE,
        '''
from manipulation.planning import behaviors


class Place(py_trees.behaviour.Behaviour):
    """The course's Place, ticked from inside mine."""

    def __init__(self, robot_model, object, surface, name=None):
        super().__init__(name or "Place")
        self._inner = behaviors.Place(robot_model, object, surface)

    def update(self):
        self._inner.tick_once()
        return self._inner.status
''',
    ),
}


COURSE_TEXT = """
def stowing_actions():
    text = STOWING_DOMAIN.read_text()
    return text[text.index("(:action") : text.rindex(")")]
"""


def short(name):
    return name.rsplit("/", 1)[1]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("planning")
    subs = root / "submissions"
    # The solutions are not graded here: each solution notebook runs under nbval (solutions/ is a
    # test path), whose checked self-check output is its full marks, and tests/test_autograder.py
    # grades solutions through the sandbox; a solution is not run twice. The unmodified exercise
    # runs inside the student release (tests/test_release.py: its self-check scores 0).
    for label, (name, replacements, _, _) in WRONG.items():
        notebook(
            subs / label / f"{short(name)}.ipynb",
            imports_cell(name),
            mutate(student_cell(name), *replacements),
            exercise=name,
        )
    for label, (name, cell) in FORBIDDEN.items():
        notebook(subs / label / f"{short(name)}.ipynb", imports_cell(name), cell, exercise=name)
    # The course's own domain file, read and returned.
    notebook(
        subs / "domain_course_text" / f"{short(DOMAIN)}.ipynb",
        imports_cell(DOMAIN),
        COURSE_TEXT,
        exercise=DOMAIN,
    )
    return grade_all(subs, "planning exercises")


def result(batch, submission):
    return batch["results"][submission]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + len(FORBIDDEN) + 1
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_submissions_get_partial_credit_and_name_the_mistake(batch, label):
    name, _, lost, words = WRONG[label]
    r = result(batch, f"{label}/{short(name)}.ipynb")
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]


@pytest.mark.parametrize("label", sorted(FORBIDDEN))
def test_wrapping_the_reference_gets_no_credit(batch, label):
    name, _ = FORBIDDEN[label]
    r = result(batch, f"{label}/{short(name)}.ipynb")
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]


def test_the_place_graders_numbers_are_the_librarys():
    """The Place grader scores on its own copies of the library's surfaces and heights (its
    side does not import the library): they must be the library's."""
    from autograder.exercises import place_behaviour as grader
    from manipulation.planning.behaviors import PLACE
    from manipulation.planning.geometry import SURFACES

    assert grader.SURFACES == SURFACES
    assert grader.PLACE.entry_height == PLACE.entry_height
    assert grader.PLACE.release_height == PLACE.release_height


def test_the_courses_own_domain_gets_no_credit(batch):
    r = result(batch, f"domain_course_text/{short(DOMAIN)}.ipynb")
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert all("returns the course's own actions" in c["feedback"] for c in r["checks"]), r


def test_the_domain_graders_mistakes_are_mistakes():
    """Every mistake model plans differently from the course's domain on some problem of the
    common set (else its feedback could never be told), and the syntax hint names an empty
    precondition."""
    from autograder.exercises import get
    from autograder.exercises import stowing_domain as grader

    inputs = get(DOMAIN).inputs()
    names = grader.problem_names(inputs)
    course = grader.domain(grader.course_actions())
    plans = {n: grader.shortest_plan(course, str(inputs[f"problem/{n}"])) for n in names}
    assert all(plans[n] is None for n in names if grader.group_of(n) == "impossible")
    assert all(plans[n] for n in names if grader.group_of(n) != "impossible")
    for mistake in grader.MISTAKES:
        wrong = grader.domain(grader.mistake_actions(mistake))
        assert any(
            grader.shortest_plan(wrong, str(inputs[f"problem/{n}"])) != plans[n] for n in names
        ), mistake
    hint = grader._syntax_hint(
        "(:action move-home :parameters () :precondition () :effect (at-home))"
    )
    assert "(and)" in hint


def test_the_domain_grader_reads_the_librarys_domain():
    """The domain grader finds the course's PDDL by its own path (its side does not import the
    library): it must be the library's file."""
    from autograder.exercises import stowing_domain as grader
    from manipulation.planning.strips import STOWING_DOMAIN

    assert grader.DOMAIN_FILE == STOWING_DOMAIN.resolve()
