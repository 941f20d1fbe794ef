"""PA-BT: the grown stowing tree reaches the goal, recovers from a dropped can, and renders."""

import py_trees
import pytest
from py_trees.common import Status

from manipulation.planning.pa_bt import (
    SymbolicWorld,
    grow_tree,
    load_pddl,
    tick_tree,
)
from manipulation.planning.strips import (
    CLUTTER_DOMAIN,
    CLUTTER_PROBLEM,
    STOWING_DOMAIN,
    STOWING_PROBLEM,
    Literal,
    PlanningError,
    feed_forward_tree,
    solve,
)

L = Literal.parse
STOWING_PLAN = ["MoveHome", "OpenDoor(left_door)", "Pick(soup, table)", "Place(soup, bottom_shelf)"]

# The tree PA-BT grows for the stowing goal (thesis fig. 5-3), as py_trees prints it.
STOWING_TREE = """\
{-} Goals
    [o] Achieve On(soup, bottom_shelf)
        --> On(soup, bottom_shelf)?
        {-} Run Place(soup, bottom_shelf)
            [o] Achieve Reachable(bottom_shelf)
                --> Reachable(bottom_shelf)?
                {-} Run OpenDoor(left_door)
                    --> GripperEmpty?
                    [o] Achieve AtHome
                        --> AtHome?
                        {-} Run MoveHome
                            --> MoveHome
                    --> OpenDoor(left_door)
            [o] Achieve Holding(soup)
                --> Holding(soup)?
                {-} Run Pick(soup, table)
                    --> On(soup, table)?
                    --> GripperEmpty?
                    --> Reachable(table)?
                    --> Pick(soup, table)
            --> Place(soup, bottom_shelf)
"""


@pytest.fixture
def stowing():
    return load_pddl(STOWING_DOMAIN, STOWING_PROBLEM)


def grow(task, memory=True, plan_in_model=True):
    """Grow the tree in a symbolic world; return the tree and the world, reset to its start."""
    world = SymbolicWorld(task.initial_state, task.actions)
    grown = grow_tree(
        task.goals,
        task.actions,
        world.make_condition,
        world.make_action,
        world_state_fn=world.literals,
        reset_fn=world.reset if plan_in_model else None,
        memory=memory,
    )
    world.reset()
    return grown, world


def drop_the_can(world, dropped):
    """A disturbance: the first time the can is held, knock it out of the gripper onto the table."""

    def before_tick(i):
        if not dropped and world.holds(L("Holding(soup)")):
            dropped.append(i)
            world.disturb(
                add=[L("On(soup, table)"), L("GripperEmpty")], remove=[L("Holding(soup)")]
            )

    return before_tick


def test_templates_come_from_the_pddl_domain(stowing):
    actions = {str(a): a for a in stowing.actions}
    pick = actions["Pick(soup, table)"]
    assert pick.preconditions == [L("On(soup, table)"), L("GripperEmpty"), L("Reachable(table)")]
    assert pick.effects_add == [L("Holding(soup)")]
    assert set(pick.effects_del) == {L("On(soup, table)"), L("GripperEmpty"), L("AtHome")}
    assert actions["OpenDoor(left_door)"].preconditions == [L("GripperEmpty"), L("AtHome")]
    assert stowing.goals == [L("On(soup, bottom_shelf)")]
    assert stowing.initial_state == {L("On(soup, table)"), L("GripperEmpty"), L("Reachable(table)")}


def test_pa_bt_grows_the_stowing_tree_and_reaches_the_goal(stowing):
    grown, world = grow(stowing)
    assert grown.expansions == [
        "On(soup, bottom_shelf) <- Place(soup, bottom_shelf)",
        "Holding(soup) <- Pick(soup, table)",
        # Moved before Pick: Pick fills the gripper.
        "Reachable(bottom_shelf) <- OpenDoor(left_door)",
        "AtHome <- MoveHome",
    ]
    assert py_trees.display.unicode_tree(grown.root) == STOWING_TREE
    # The finished tree, run again from the start, reaches the goal without growing; the robot
    # does what the STRIPS planner planned.
    statuses = tick_tree(grown.root)
    assert statuses[-1] == Status.SUCCESS and Status.FAILURE not in statuses
    assert set(stowing.goals) <= world.state
    assert world.log == STOWING_PLAN == [str(a) for a in solve(STOWING_DOMAIN, STOWING_PROBLEM)]


def test_pa_bt_grown_while_acting_learns_a_detour(stowing):
    # Acting while planning (the paper's setting), the robot picks the can before it finds the
    # door shut, so the tree learns to put the can down to free the gripper for the handle.
    grown, world = grow(stowing, plan_in_model=False)
    assert "GripperEmpty <- Place(soup, table)" in grown.expansions
    statuses = tick_tree(grown.root)  # from the start, the detour is never taken
    assert statuses[-1] == Status.SUCCESS and world.log == STOWING_PLAN


def test_every_node_has_exactly_one_parent(stowing):
    for grown, _ in (grow(stowing), grow(stowing, plan_in_model=False)):
        nodes = list(grown.root.iterate())
        assert len({id(n) for n in nodes}) == len(nodes)  # no behaviour appears twice
        assert grown.root.parent is None
        for node in nodes:
            for child in node.children:
                assert child.parent is node


def test_pa_bt_is_reactive_where_the_feed_forward_plan_is_not(stowing):
    # The PA-BT tree: when the can is knocked out of the gripper during Place, Place fails once,
    # and on the next tick the same tree picks the can again, with no new expansion.
    grown, world = grow(stowing)
    shape = py_trees.display.unicode_tree(grown.root)
    ids = {n.id for n in grown.root.iterate()}
    dropped = []
    statuses = tick_tree(
        grown.root, stop_on_failure=False, before_tick=drop_the_can(world, dropped)
    )
    assert dropped and statuses[-1] == Status.SUCCESS and set(stowing.goals) <= world.state
    assert statuses.count(Status.FAILURE) == 1
    assert world.log == [
        "MoveHome",
        "OpenDoor(left_door)",
        "Pick(soup, table)",
        "Pick(soup, table)",
        "Place(soup, bottom_shelf)",
    ]
    assert py_trees.display.unicode_tree(grown.root) == shape
    assert {n.id for n in grown.root.iterate()} == ids

    # The feed-forward plan under the same disturbance: Place finds an empty gripper; the plan
    # fails.
    world = SymbolicWorld(stowing.initial_state, stowing.actions)
    plan = feed_forward_tree(solve(STOWING_DOMAIN, STOWING_PROBLEM), world.make_action)
    dropped = []
    statuses = tick_tree(plan, before_tick=drop_the_can(world, dropped))
    assert dropped and statuses[-1] == Status.FAILURE
    assert not set(stowing.goals) <= world.state


def test_without_memory_the_tree_never_fails(stowing):
    # memory=False Sequences check every precondition on every tick: the drop stops Place at once
    # and Pick takes over within the same tick.
    grown, world = grow(stowing, memory=False)
    dropped = []
    statuses = tick_tree(grown.root, before_tick=drop_the_can(world, dropped))
    assert dropped and statuses[-1] == Status.SUCCESS and Status.FAILURE not in statuses
    assert set(stowing.goals) <= world.state


def test_rebuild_makes_the_same_tree_from_other_behaviours(stowing):
    grown, _ = grow(stowing)
    other = SymbolicWorld(stowing.initial_state, stowing.actions)
    rebuilt = grown.rebuild(other.make_condition, other.make_action)
    assert py_trees.display.unicode_tree(rebuilt) == STOWING_TREE
    assert tick_tree(rebuilt)[-1] == Status.SUCCESS and other.log == STOWING_PLAN


def test_renderings_list_the_nodes(stowing):
    grown, _ = grow(stowing)
    ascii_text = py_trees.display.ascii_tree(grown.root)
    for name in [
        "Goals",
        "Achieve Holding(soup)",
        "Holding(soup)?",
        "Pick(soup, table)",
        "OpenDoor(left_door)",
        "MoveHome",
        "Place(soup, bottom_shelf)",
    ]:
        assert name in ascii_text
    dot = py_trees.display.dot_tree(grown.root)
    behaviours = [n for n in dot.get_nodes() if n.get_name() not in ("graph", "node", "edge")]
    assert len(behaviours) == len(list(grown.root.iterate()))  # a repeated name gets its own node


def test_pa_bt_clears_the_clutter():
    task = load_pddl(CLUTTER_DOMAIN, CLUTTER_PROBLEM)
    grown, world = grow(task)
    assert len(grown.expansions) == 12
    assert tick_tree(grown.root, max_ticks=500)[-1] == Status.SUCCESS
    assert set(task.goals) <= world.state and len(world.log) == 12


def test_pa_bt_reports_what_it_cannot_achieve(stowing):
    world = SymbolicWorld(stowing.initial_state, stowing.actions)
    with pytest.raises(PlanningError, match="no action makes On\\(soup, floor\\) true"):
        grow_tree(["On(soup, floor)"], stowing.actions, world.make_condition, world.make_action)
    with pytest.raises(PlanningError, match="not reached after 1 expansions"):
        grow_tree(
            stowing.goals,
            stowing.actions,
            world.make_condition,
            world.make_action,
            reset_fn=world.reset,
            max_iterations=1,
        )


def test_pa_bt_refuses_shared_behaviours(stowing):
    world = SymbolicWorld(stowing.initial_state, stowing.actions)
    shared = world.make_condition("GripperEmpty")
    with pytest.raises(ValueError, match="new instance"):
        grow_tree(
            ["GripperEmpty", "GripperEmpty"],
            stowing.actions,
            lambda name, args: shared,
            world.make_action,
        )
