"""STRIPS planning with pyperplan: the stowing and clutter plans, clear errors, feed-forward
trees."""

import pytest
from py_trees.common import Status

from manipulation.planning.pa_bt import SymbolicWorld, load_pddl, tick_tree
from manipulation.planning.strips import (
    CLUTTER_DOMAIN,
    CLUTTER_PROBLEM,
    STOWING_DOMAIN,
    STOWING_PROBLEM,
    GroundAction,
    Literal,
    PlanningError,
    camel_case,
    feed_forward_tree,
    solve,
)

STOWING_PLAN = ["MoveHome", "OpenDoor(left_door)", "Pick(soup, table)", "Place(soup, bottom_shelf)"]
OBJECTS = ["cracker", "sugar", "soup", "mustard", "gelatin", "meat"]


def stowing_problem(
    init: str, goal: str = "(on soup bottom_shelf)", doors: str = "left_door right_door - door"
) -> str:
    return f"""(define (problem stow-variant) (:domain stowing)
      (:objects soup - item table - surface {doors})
      (:init {init})
      (:goal (and {goal})))"""


@pytest.mark.parametrize("heuristic", ["hff", "hadd", "hmax"])
def test_stowing_plan_with_each_heuristic(heuristic):
    plan = solve(STOWING_DOMAIN, STOWING_PROBLEM, search="astar", heuristic=heuristic)
    assert [str(a) for a in plan] == STOWING_PLAN
    assert plan[2] == GroundAction("Pick", ("soup", "table"))


def test_door_and_home_only_when_needed(tmp_path):
    # Door open and arm at home: the plan is just pick and place.
    problem = tmp_path / "open.pddl"
    problem.write_text(
        stowing_problem(
            "(on soup table) (gripper-empty) (reachable table) (at-home) (door-open left_door)"
            " (reachable bottom_shelf) (reachable middle_shelf) (reachable top_shelf)"
        )
    )
    assert [str(a) for a in solve(STOWING_DOMAIN, problem)] == STOWING_PLAN[2:]
    # Door shut but arm at home: open the door first, no MoveHome.
    problem.write_text(
        stowing_problem("(on soup table) (gripper-empty) (reachable table) (at-home)")
    )
    assert [str(a) for a in solve(STOWING_DOMAIN, problem, heuristic="hmax")] == STOWING_PLAN[1:]


@pytest.mark.parametrize("heuristic", ["hff", "hadd", "hmax"])
def test_clutter_plan_moves_each_object_once(heuristic):
    plan = solve(CLUTTER_DOMAIN, CLUTTER_PROBLEM, heuristic=heuristic)
    assert len(plan) == 12
    picks, places = plan[0::2], plan[1::2]
    assert all(p.name == "Pick" and p.args[1] == "bin1" for p in picks)
    assert all(p.name == "Place" and p.args[1] == "bin2" for p in places)
    assert [p.args[0] for p in picks] == [p.args[0] for p in places]  # place what was picked
    assert sorted(p.args[0] for p in picks) == sorted(OBJECTS)


@pytest.mark.parametrize(
    "files", [(STOWING_DOMAIN, STOWING_PROBLEM), (CLUTTER_DOMAIN, CLUTTER_PROBLEM)]
)
def test_plans_are_valid_step_by_step(files):
    # Check pyperplan's plan with our own reading of the domain: each step applicable, goal met.
    task = load_pddl(*files)
    actions = {(a.name, a.args): a for a in task.actions}
    state = set(task.initial_state)
    for step in solve(*files):
        action = actions[(step.name, step.args)]
        assert action.applicable(state), step
        state = action.apply(state)
    assert set(task.goals) <= state


def test_unsolvable_problem_names_problem_and_goal(tmp_path):
    # No doors at all: the shelves can never become reachable.
    problem = tmp_path / "no_doors.pddl"
    problem.write_text(
        stowing_problem("(on soup table) (gripper-empty) (reachable table)", doors="")
    )
    with pytest.raises(PlanningError, match=r"stow-variant.*\(on soup bottom_shelf\)"):
        solve(STOWING_DOMAIN, problem)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="domain file not found: .*nowhere.pddl"):
        solve(tmp_path / "nowhere.pddl", STOWING_PROBLEM)
    with pytest.raises(FileNotFoundError, match="problem file not found: .*nowhere.pddl"):
        solve(STOWING_DOMAIN, tmp_path / "nowhere.pddl")


def test_parse_errors_name_the_file(tmp_path):
    broken = tmp_path / "broken_domain.pddl"
    broken.write_text(STOWING_DOMAIN.read_text().replace("(:action pick", "(:action pick (", 1))
    with pytest.raises(PlanningError, match="cannot parse PDDL domain .*broken_domain.pddl"):
        solve(broken, STOWING_PROBLEM)
    problem = tmp_path / "broken_problem.pddl"
    problem.write_text(STOWING_PROBLEM.read_text().replace("(:init", "(:init (", 1))
    with pytest.raises(PlanningError, match="cannot parse PDDL problem .*broken_problem.pddl"):
        solve(STOWING_DOMAIN, problem)


def test_unknown_search_or_heuristic():
    with pytest.raises(ValueError, match="hff"):
        solve(STOWING_DOMAIN, STOWING_PROBLEM, heuristic="lmcut")
    with pytest.raises(ValueError, match="astar"):
        solve(STOWING_DOMAIN, STOWING_PROBLEM, search="dijkstra")


def test_names_follow_the_behaviours():
    assert camel_case("open-door") == "OpenDoor" and camel_case("gripper-empty") == "GripperEmpty"
    assert GroundAction.from_pddl("(open-door left_door)") == GroundAction(
        "OpenDoor", ("left_door",)
    )
    assert str(GroundAction.from_pddl("(move-home)")) == "MoveHome"
    assert Literal.from_pddl("(on soup table)") == Literal("On", ("soup", "table"))
    assert Literal.parse("On(soup, table)") == Literal("On", ("soup", "table"))
    assert Literal.parse(str(Literal("GripperEmpty"))) == Literal("GripperEmpty")


def test_feed_forward_tree_reaches_the_goal():
    task = load_pddl(STOWING_DOMAIN, STOWING_PROBLEM)
    world = SymbolicWorld(task.initial_state, task.actions)
    plan = solve(STOWING_DOMAIN, STOWING_PROBLEM)
    tree = feed_forward_tree(plan, world.make_action)
    assert tree.memory and [c.name for c in tree.children] == STOWING_PLAN
    statuses = tick_tree(tree)
    assert statuses[-1] == Status.SUCCESS and Status.RUNNING in statuses
    assert world.log == STOWING_PLAN and set(task.goals) <= world.state


def test_feed_forward_tree_refuses_shared_behaviours():
    task = load_pddl(STOWING_DOMAIN, STOWING_PROBLEM)
    world = SymbolicWorld(task.initial_state, task.actions)
    shared = world.make_action("Pick", ("soup", "table"))
    with pytest.raises(ValueError, match="new instance"):
        feed_forward_tree([GroundAction("Pick", ("soup", "table"))] * 2, lambda name, args: shared)
