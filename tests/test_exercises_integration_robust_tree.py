"""The exercise integration/robust_tree end to end: real notebooks, executed by a real kernel in
the sandbox, the trees ticked in the real stowing simulation.

One batch (two workers) grades, once for the module: typical wrong trees (the solution's
function with one mistake each), and one submission that returns the course's own tree. The
tests read the batch's per-submission JSON. The solution is not in the batch: its three scenes
are the exercise's costliest part, and its notebook runs under nbval (solutions/ is a test
path), whose checked self-check output is its full marks, so it is not simulated twice. (The
unmodified exercise runs in tests/test_release.py; the references' reproduction in
tests/test_autograder.py.)
"""

import json

import numpy as np
import pytest

from autograder.exercises import get
from autograder.testing import (
    grade_all,
    imports_cell,
    notebook,
    write_mistakes,
)

NAME = "integration/robust_tree"
SHORT = "robust_tree"

CHILDREN = "children=[door, hand, Place(robot_model, object, shelf)]"
RETRY = 'retry = py_trees.decorators.Retry("Try again", attempt, num_failures=3)'
ROOT = 'return Selector("Stow", memory=False, children=[On(object, shelf, robot_model), retry])'

# name: (replacements in the solution's function, the checks that lose (the first names the
# mistake), words of its feedback)
WRONG = {
    # The STRIPS plan's shape: the actions in a row, no condition, nothing that tries again.
    # After the knock-out Place fails, and so does the root; with the can on the shelf, the
    # Sequence starts over and Pick tries to take it off again.
    "feed_forward": (
        [
            (
                ROOT,
                'return Sequence("Plan", memory=True, children=[OpenDoor("right_door", '
                'robot_model), Pick(robot_model, object, grasp="side"), Place(robot_model, '
                "object, shelf)])",
            )
        ],
        ("recovers", "done"),
        "Likely mistake: nothing in your tree tries again when Place fails",
    ),
    # The retry around Place alone: the next attempt finds the gripper empty and never picks.
    "retry_place_only": (
        [
            (CHILDREN, "children=[door, hand, place_again]"),
            (
                "    attempt = Sequence(",
                '    place_again = py_trees.decorators.Retry("Place again", '
                "Place(robot_model, object, shelf), num_failures=3)\n    attempt = Sequence(",
            ),
            (RETRY, "retry = attempt"),
        ],
        ("recovers",),
        "Likely mistake: your tree tried Place again, but not Pick",
    ),
    # No door branch: Place refuses the shelf behind the shut doors, every attempt.
    "no_door": (
        [(CHILDREN, "children=[hand, Place(robot_model, object, shelf)]")],
        ("shut_doors",),
        "Likely mistake: no branch of your tree opens a door",
    ),
}

COURSE_TREE = '''
from manipulation.planning import stowing


def MakeRobustStowingTree(robot_model, object, shelf):
    """The course's tree of fig. 5-1, under my name."""
    return stowing.MakeStowingTree(robot_model, object, shelf)
'''


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("robust_tree")
    subs = root / "submissions"
    write_mistakes(subs, NAME, f"{SHORT}.ipynb", {k: v[0] for k, v in WRONG.items()})
    notebook(
        subs / "course_tree" / f"{SHORT}.ipynb", imports_cell(NAME), COURSE_TREE, exercise=NAME
    )
    return grade_all(subs, "robust_tree")


def result(batch, label):
    return batch["results"][f"{label}/{SHORT}.ipynb"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + 1
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_trees_get_partial_credit_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = result(batch, label)
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)
    assert all(c[name]["score"] < c[name]["weight"] for name in lost), r["checks"]
    assert words in c[lost[0]]["feedback"], c[lost[0]]["feedback"]
    # The mistake costs only what it breaks: the checks it does not touch are full marks.
    for name in ("tree", "done", "shut_doors", "recovers"):
        if name not in lost:
            assert c[name]["score"] == c[name]["weight"], (name, c[name])


def test_the_feed_forward_tree_picks_a_stowed_can_again(batch):
    feedback = checks(result(batch, "feed_forward"))["done"]["feedback"]
    assert "does not check first whether the task is done" in feedback, feedback


def test_the_courses_own_tree_gets_no_credit(batch):
    r = result(batch, "course_tree")
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]
    assert any("MakeStowingTree" in m for m in r["messages"]), r["messages"]


def test_the_graders_numbers_are_the_librarys():
    """The grader's copies of the library's names and numbers (its side does not import the
    library) are the library's."""
    from autograder.exercises import robust_tree_scenes as grader
    from manipulation.planning.geometry import SURFACES
    from manipulation.tasks.stowing import PLACE_STAGES, SETTLE_TIME

    assert grader.SURFACES == SURFACES
    assert grader.PLACE_STAGES == PLACE_STAGES
    assert grader.SETTLE == SETTLE_TIME


def test_students_scenes_differ_and_the_same_seed_draws_the_same():
    """A variant's draw (cheap; its reference times are simulated when a grade first needs them):
    other seeds, other scenes, each knock-out at a stage of Place on a spot of the table."""
    from autograder.exercises import robust_tree_scenes as grader

    a, b, again = grader.draw_scenes(1), grader.draw_scenes(2), grader.draw_scenes(1)
    assert all(np.array_equal(a[k], again[k]) for k in a)
    assert any(not np.array_equal(a[k], b[k]) for k in a)
    assert set(a) | {"reference/shut", "reference/knock"} == set(get(NAME).inputs())
    for scenes in (a, b):
        assert grader.PLACE_STAGES[int(scenes["knock/stage"])] in grader.VARIANT_STAGES
        for v, (lo, hi) in zip(scenes["knock/xy"], grader.VARIANT_KNOCK_REGION, strict=True):
            assert lo <= v <= hi
