"""The exercise planning/pa_bt_step end to end: real notebooks, executed by a real kernel in the
sandbox, in one batch (two workers): typical wrong steps (the solution's step with one mistake
each: each loses its check, with feedback that names it), and two that use the course's grower
(refused). Then, in this process, the problems vary per student and a step made for the common
problems does not fit another student's.

(tests/test_release.py runs the unmodified exercise to its self-check.) The solution's full
marks: its notebook's checked self-check under nbval (not graded twice).
"""

import json

import numpy as np
import pytest

from autograder.exercises import get
from autograder.testing import (
    grade_all,
    imports_cell,
    notebook,
    student_cell,
    write_mistakes,
)

NAME = "planning/pa_bt_step"
SHORT = "pa_bt_step"
GUARD = "children=[guard] + alternatives"
ACTION = "children=checks + [make_action(action.name, tuple(action.args))]"

# label: (replacements in the solution's step, the check that loses, words of its feedback)
WRONG = {
    # No condition first: an achieved action runs again on every tick.
    "no_condition_first": (
        [(GUARD, "children=alternatives")],
        "reactive",
        "Likely mistake: the Fallback's first child must be the condition itself",
    ),
    # The Sequence holds the action alone.
    "preconditions_left_out": (
        [(ACTION, "children=[make_action(action.name, tuple(action.args))]")],
        "preconditions",
        "Likely mistake: preconditions left out",
    ),
    # Actions that delete the literal taken for ones that achieve it.
    "deleters_achieve": (
        [
            (
                "if literal not in action.effects_add:",
                "if literal not in action.effects_add + action.effects_del:",
            )
        ],
        "achievers",
        "Likely mistake: you count actions that delete the condition as achieving it",
    ),
    # The action before its preconditions.
    "action_first": (
        [(ACTION, "children=[make_action(action.name, tuple(action.args))] + checks")],
        "order",
        "Likely mistake: the action comes before its preconditions",
    ),
}
# Steps that use the course's grower: by name (refused before it runs) and out of sight of the
# static check (caught while it runs).
FORBIDDEN = {
    "grower_by_name": '''
from manipulation.planning import pa_bt


def pa_bt_step(literal, actions, make_condition, make_action):
    """The course's step, through its grower."""
    grower = pa_bt._Grower(actions, make_condition, make_action, None, True)
    grower.tree = pa_bt.GrownTree(root=py_trees.composites.Sequence(name="Goals", memory=True))
    node = grower.condition(literal)
    grower.tree.root.add_child(node)
    grower.expand(node)
    subtree = grower.tree.root.children[0]
    grower.tree.root.remove_child(subtree)
    return subtree
''',
    "grower_hidden": '''
import importlib


def pa_bt_step(literal, actions, make_condition, make_action):
    """The course's step, its grower looked up by a name made at run time."""
    module = importlib.import_module("manipulation.planning." + "pa_bt")
    grower = getattr(module, "_Gro" + "wer")(actions, make_condition, make_action, None, True)
    grower.tree = module.GrownTree(root=py_trees.composites.Sequence(name="Goals", memory=True))
    node = grower.condition(literal)
    grower.tree.root.add_child(node)
    grower.expand(node)
    subtree = grower.tree.root.children[0]
    grower.tree.root.remove_child(subtree)
    return subtree
''',
}


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = tmp_path_factory.mktemp("pa_bt_step")
    subs = root / "submissions"
    # The solution is not graded here: its notebook runs under nbval (solutions/ is a test path),
    # whose checked self-check output is its full marks, and tests/test_autograder.py grades
    # solutions through the sandbox; a solution is not run twice.
    write_mistakes(subs, NAME, f"{SHORT}.ipynb", {k: v[0] for k, v in WRONG.items()})
    for label, cell in FORBIDDEN.items():
        notebook(subs / label / f"{SHORT}.ipynb", imports_cell(NAME), cell, exercise=NAME)
    return grade_all(subs, NAME)


def result(batch, label):
    return batch["results"][f"{label}/{SHORT}.ipynb"]


def checks(r):
    return {c["name"]: c for c in r["checks"]}


def test_every_submission_was_graded(batch):
    assert len(batch["rows"]) == len(WRONG) + len(FORBIDDEN)
    assert all(r["status"] == "graded" for r in batch["rows"]), batch["rows"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_wrong_steps_get_partial_credit_and_name_the_mistake(batch, label):
    _, lost, words = WRONG[label]
    r = result(batch, label)
    assert 0 < r["score"] < r["max_score"], json.dumps(r, indent=1)
    c = checks(r)[lost]
    assert c["score"] < c["weight"], c
    assert words in c["feedback"], c["feedback"]


@pytest.mark.parametrize("label", sorted(WRONG))
def test_a_wrong_step_keeps_the_checks_it_does_not_break(batch, label):
    _, lost, _ = WRONG[label]
    c = checks(result(batch, label))
    kept = {"achievers", "preconditions", "reactive", "order"} - {lost}
    assert all(c[k]["score"] == c[k]["weight"] for k in kept), c


def test_steps_that_break_the_tree_do_not_reach_the_goal(batch):
    # Without the condition first, preconditions or the action last, PA-BT never gets there;
    # counting deleters only grows a bigger tree.
    for label in ("no_condition_first", "preconditions_left_out", "action_first"):
        assert checks(result(batch, label))["loop"]["score"] == 0, label
    c = checks(result(batch, "deleters_achieve"))
    assert c["loop"]["score"] == c["loop"]["weight"]
    assert c["ticks_size"]["score"] < c["ticks_size"]["weight"], c["ticks_size"]


@pytest.mark.parametrize("label", sorted(FORBIDDEN))
def test_using_the_courses_grower_gets_no_credit(batch, label):
    r = result(batch, label)
    assert r["score"] == 0, json.dumps(r, indent=1)
    assert any("uses the reference implementation" in m for m in r["messages"]), r["messages"]
    assert any("_Grower" in m for m in r["messages"]), r["messages"]


# --- Per-student problems (in this process) ---------------------------------------------------


def _step(source: str):
    namespace = {"__name__": "__main__"}  # as if defined in the notebook
    exec(imports_cell(NAME) + "\n" + source, namespace)
    return namespace["pa_bt_step"]


def _replay_source(exercise) -> str:
    """A step that builds, for each condition of `exercise`'s cases, the reference's subtree
    from a table (what the self-check showed for them), and nothing else."""
    from autograder.exercises import pa_bt_step as grader

    inputs = exercise.inputs()
    table = {}
    for case in grader.names(inputs, "case"):
        problem, predicate, seed = str(inputs[f"case/{case}"]).split("|")
        task = grader.load_task(inputs, problem)
        literal = grader.case_literal(task, predicate, int(seed))
        table[str(literal)] = [
            [a.name, list(a.args), [[p.name, list(p.args)] for p in a.preconditions]]
            for a in task.actions
            if literal in a.effects_add
        ]
    return f'''
TABLE = {json.dumps(table)}


def pa_bt_step(literal, actions, make_condition, make_action):
    """The table's subtree for the condition, whatever the actions."""
    children = [make_condition(literal.name, tuple(literal.args))]
    for name, args, pre in TABLE.get(str(literal), []):
        leaves = [make_condition(n, tuple(a)) for n, a in pre] + [make_action(name, tuple(args))]
        children.append(py_trees.composites.Sequence(name=name, memory=True, children=leaves))
    return py_trees.composites.Selector(name=str(literal), memory=False, children=children)
'''


def test_the_problems_vary_per_student():
    exercise = get(NAME)
    a, b = exercise.with_variant("alice").inputs(), exercise.with_variant("bob").inputs()
    base = exercise.inputs()
    assert set(a) == set(b) == set(base)
    for key in base:
        if key.startswith("domain/"):
            assert a[key] == b[key] == base[key]
    varied = [k for k in base if k.startswith(("problem/", "case/"))]
    assert any(not np.array_equal(a[k], b[k]) for k in varied)
    assert any(not np.array_equal(a[k], base[k]) for k in varied)


def test_a_step_made_for_the_common_problems_does_not_fit_another_students():
    from autograder import self_check

    solution = _step(student_cell(NAME))
    mine = self_check(NAME, solution, show=False, student="alice")
    assert mine.score == mine.max_score, mine.report()
    replay = _step(_replay_source(get(NAME)))
    common = {c.name: c for c in self_check(NAME, replay, show=False).checks}
    assert common["achievers"].passed and common["preconditions"].passed
    theirs = {c.name: c for c in self_check(NAME, replay, show=False, student="alice").checks}
    assert not theirs["achievers"].passed, theirs["achievers"].feedback


# --- The library's hook: grow_tree(..., expand=step) ------------------------------------------


def test_grow_tree_takes_a_step_of_ones_own():
    """With `expand`, grow_tree grows with the step it is given (here the grader's reference,
    every achiever under the condition), hands it the actions best first, and still reaches
    the goal; a step that returns no behaviour is told so."""
    from autograder.exercises.pa_bt_step import reference_step
    from manipulation.planning.pa_bt import SymbolicWorld, grow_tree, load_pddl, tick_tree
    from manipulation.planning.strips import STOWING_DOMAIN, STOWING_PROBLEM

    task = load_pddl(STOWING_DOMAIN, STOWING_PROBLEM)
    world = SymbolicWorld(task.initial_state, task.actions)
    given = []

    def step(literal, actions, make_condition, make_action):
        given.append([str(a) for a in actions if literal in a.effects_add])
        return reference_step(literal, actions, make_condition, make_action)

    grown = grow_tree(
        task.goals,
        task.actions,
        world.make_condition,
        world.make_action,
        world_state_fn=world.literals,
        reset_fn=world.reset,
        expand=step,
    )
    assert grown.expansions[1] == (
        "Holding(soup) <- Pick(soup, table) | Pick(soup, middle_shelf) | Pick(soup, top_shelf) "
        "| Pick(soup, bottom_shelf)"
    )
    assert given[1][0] == "Pick(soup, table)"  # the one whose preconditions hold: first
    assert "Reachable(bottom_shelf) <- OpenDoor(left_door) | OpenDoor(right_door)" in (
        grown.expansions
    )
    world.reset()
    assert tick_tree(grown.root)[-1].name == "SUCCESS"
    assert world.log == [
        "MoveHome",
        "OpenDoor(left_door)",
        "Pick(soup, table)",
        "Place(soup, bottom_shelf)",
    ]
    world = SymbolicWorld(task.initial_state, task.actions)
    with pytest.raises(TypeError, match="must return a new behaviour tree"):
        grow_tree(
            task.goals,
            task.actions,
            world.make_condition,
            world.make_action,
            expand=lambda *args: None,
        )
