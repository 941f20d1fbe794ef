"""The stowing task with the planners' trees (thesis 5.1) on the ground-truth planning diagram:
the PA-BT tree rebuilt from the robot's behaviours and pyperplan's feed-forward plan. The
hand-designed tree's own runs are in test_stowing.py.

What each tree does when the can is knocked out of the gripper on its way to the shelf is
chapter 4's experiment, and its checked outputs are the test (they are not run again here):
for each of the four trees (reactive, PA-BT, feed-forward, feed-forward replanned) the run's
success, its replans, where the can ends and the run's message (the feed-forward plan's
failure, and the replanned plan's recovery)."""

import py_trees
import pytest

from manipulation.planning.behaviors import (
    AtHome,
    GripperEmpty,
    Holding,
    MoveHome,
    On,
    OpenDoor,
    Pick,
    Place,
    Reachable,
    RobotModel,
)
from manipulation.planning.stowing import (
    SOUP,
    MakeFeedForwardStowingTree,
    MakePaBtStowingTree,
    stowing_state,
)
from manipulation.planning.strips import STOWING_DOMAIN, STOWING_PROBLEM, Literal, solve
from manipulation.tasks.stowing import PLACE_STAGES, KnockOut, run_stowing, stowing_scenario

MAX_TIME = 40.0  # s of simulated time


@pytest.fixture(scope="module")
def robot():
    return RobotModel(stowing_scenario())


def assert_stowed(result, robot):
    assert result.success, result.message + "\n" + result.tree
    assert result.status == 0 and result.on == "bottom_shelf"
    assert robot.surfaces["bottom_shelf"].contains_xy(result.final_pose.translation(), margin=0.033)
    assert result.min_table_distance > -1e-3


def test_the_pa_bt_tree_is_rebuilt_from_the_robots_behaviours(robot):
    root = MakePaBtStowingTree(robot)
    nodes = list(root.iterate())
    assert len({id(n) for n in nodes}) == len(nodes)  # one parent per behaviour
    kinds = {type(n) for n in nodes}
    assert {On, Reachable, GripperEmpty, AtHome, Holding, MoveHome, OpenDoor, Pick, Place} <= kinds
    selectors = [n for n in nodes if isinstance(n, py_trees.composites.Selector)]
    assert len(selectors) == 4 and all(s.memory for s in selectors)
    pick = next(n for n in nodes if isinstance(n, Pick))
    assert pick.object == SOUP and pick.grasp == "side"  # the grasp a shelf takes
    place = next(n for n in nodes if isinstance(n, Place))
    assert place.surface.name == "bottom_shelf"


def test_the_feed_forward_tree_is_pyperplans_plan(robot):
    root = MakeFeedForwardStowingTree(robot)
    assert isinstance(root, py_trees.composites.Sequence) and root.memory
    plan = solve(STOWING_DOMAIN, STOWING_PROBLEM)
    made = {"MoveHome": MoveHome, "OpenDoor": OpenDoor, "Pick": Pick, "Place": Place}
    assert [type(c) for c in root.children] == [made[a.name] for a in plan]
    assert all(c.children == [] for c in root.children)  # actions only, no conditions


def test_the_state_read_from_the_world_is_the_domains(robot):
    facts = {
        "q": robot.q_home + 0.2,
        "holding": None,
        "on": {SOUP: "table"},
        "door_open": {"left_door": True, "right_door": False},
    }
    state = stowing_state(robot, SOUP, facts)
    assert state == {
        Literal.parse(x)
        for x in (
            "On(soup, table)",
            "GripperEmpty",
            "DoorOpen(left_door)",
            "Reachable(table)",
            "Reachable(bottom_shelf)",
            "Reachable(middle_shelf)",
            "Reachable(top_shelf)",
        )
    }
    facts.update(q=robot.q_home, holding=SOUP, on={SOUP: None}, door_open={})
    assert stowing_state(robot, SOUP, facts) == {
        Literal.parse(x) for x in ("Holding(soup)", "Reachable(table)", "AtHome")
    }
    # Holding the can with the doors shut: the gripper must be free for the handle first.
    plan = MakeFeedForwardStowingTree(robot, state=stowing_state(robot, SOUP, facts))
    assert [c.name for c in plan.children] == [
        "Place(005_tomato_soup_can, table)",
        "MoveHome",
        "OpenDoor(left_door)",
        "Pick(005_tomato_soup_can)",
        "Place(005_tomato_soup_can, bottom_shelf)",
    ]


def test_the_feed_forward_plan_stows_the_can(robot):
    result = run_stowing(tree="feed_forward", max_time=MAX_TIME)
    print(
        f"\nfeed forward: {result.message}; {result.simulated_time:.1f} s in "
        f"{result.wall_time:.1f} s wall"
    )
    assert_stowed(result, robot)
    assert result.tree_kind == "feed_forward" and not result.disturbed and result.replans == 0
    for action in (
        "MoveHome",
        "OpenDoor(left_door)",
        "Pick(005_tomato_soup_can)",
        "Place(005_tomato_soup_can, bottom_shelf)",
    ):
        assert action + " [✓]" in result.tree


def test_bad_inputs_are_clear_errors():
    with pytest.raises(
        ValueError,
        match=r"unknown tree kind 'greedy'.*'reactive', 'pa_bt', "
        r"'feed_forward'",
    ):
        run_stowing(tree="greedy")
    with pytest.raises(ValueError, match="unknown stage 'carry'; Place's stages are") as error:
        KnockOut(stage="carry")
    assert all(stage in str(error.value) for stage in PLACE_STAGES)
    with pytest.raises(ValueError, match="xy must be"):
        KnockOut(xy=(0.5,))
    with pytest.raises(TypeError, match="must be a KnockOut"):
        run_stowing(disturbance="transit")
    with pytest.raises(ValueError, match="not on the table"):
        run_stowing(disturbance=KnockOut(xy=(2.0, 0.0)), max_time=0.1)
