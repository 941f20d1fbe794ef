"""The stowing task (thesis fig. 5-1) on the ground-truth planning diagram (fig. 6-3): the tree's
shape and a pick that cannot be done failing without a motion.

The full runs are chapter 4's, and its checked outputs are their test (they are not run again
here): on the shipped cabinet scenario, SUCCESS with the can upright on the bottom shelf and the
robot never in the table; and, the can knocked out of the gripper on its way to the shelf, the
same tree picking it up again and stowing it without a replan."""

import numpy as np
import py_trees
import pytest
from py_trees.common import Status
from pydrake.systems.analysis import Simulator

from manipulation.integration import BuildGroundTruthPlanningDiagram
from manipulation.planning.behaviors import (
    Holding,
    On,
    OpenDoor,
    Pick,
    Place,
    Reachable,
    RobotModel,
)
from manipulation.planning.stowing import SOUP, MakeStowingTree
from manipulation.station import LoadScenario
from manipulation.tasks.stowing import stowing_scenario

MAX_TIME = 40.0  # s of simulated time


@pytest.fixture(scope="module")
def robot():
    return RobotModel(stowing_scenario())


def test_the_tree_is_fig_5_1(robot):
    root = MakeStowingTree(robot)
    assert isinstance(root, py_trees.composites.Selector) and not root.memory
    on, sequence = root.children
    assert isinstance(on, On) and (on.object, on.surface) == (SOUP, "bottom_shelf")
    assert isinstance(sequence, py_trees.composites.Sequence) and sequence.memory
    door, pick, place = sequence.children
    assert [type(c) for c in door.children] == [Reachable, OpenDoor]
    assert [type(c) for c in pick.children] == [Holding, Pick]
    assert isinstance(place, Place) and place.surface.name == "bottom_shelf"
    ids = [b.id for b in root.iterate()]
    assert len(ids) == len(set(ids))  # one parent per behaviour
    text = py_trees.display.unicode_tree(root)
    assert "On(005_tomato_soup_can, bottom_shelf)?" in text and "Place" in text


def test_unknown_names_are_clear_errors(robot):
    with pytest.raises(ValueError, match="did you mean '005_tomato_soup_can'"):
        MakeStowingTree(robot, object="005_tomato_soup")
    with pytest.raises(ValueError, match="unknown surface 'shelf'"):
        MakeStowingTree(robot, shelf="shelf")
    with pytest.raises(ValueError, match="unknown door"):
        MakeStowingTree(robot, door="front_door")


def test_a_pick_out_of_reach_fails_without_moving_the_arm():
    """The can at the back of the top shelf is beyond the arm's reach: FAILURE, arm still."""
    scenario = LoadScenario(
        data={
            "setup": "cabinet",
            "cameras": [],
            "cabinet_doors_open_deg": [90, 90],
            "manipulands": [
                {"model": SOUP, "pose": {"xyz": [1.02, -0.2, 0.6045], "rpy_deg": [-90, 0, 0]}}
            ],
        }
    )
    built = BuildGroundTruthPlanningDiagram(scenario, lambda robot_model: Pick(robot_model, SOUP))
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(1.0)
    root = simulator.get_context()
    tree_context = built.behavior_tree.GetMyContextFromRoot(root)
    assert built.behavior_tree.GetOutputPort("status").Eval(tree_context)[0] == 2
    pick = built.behavior_tree.root()
    assert pick.status == Status.FAILURE and "reach" in pick.failure_reason
    station_context, _ = built.subcontexts(root)
    q = built.station.GetOutputPort("iiwa_position_measured").Eval(station_context)
    np.testing.assert_allclose(q, built.robot_model.q_home, atol=5e-3)
