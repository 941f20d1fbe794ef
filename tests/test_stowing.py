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


def _pairwise_robot_table_distance(station, station_context, max_distance):
    """The scene's pairwise query, kept to the robot-table pairs: what RobotTableDistance
    measures, the slow way."""
    plant = station.plant()
    query = station.GetOutputPort("query_object").Eval(station_context)
    robot = set()
    for name in ("iiwa", "wsg"):
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName(name)):
            if plant.get_body(b).name() != "iiwa_link_0":
                robot.update(plant.GetCollisionGeometriesForBody(plant.get_body(b)))
    table = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top")))
    best = max_distance
    for pair in query.ComputeSignedDistancePairwiseClosestPoints(max_distance):
        if (pair.id_A in robot and pair.id_B in table) or (
            pair.id_B in robot and pair.id_A in table
        ):
            best = min(best, pair.distance)
    return best


def test_the_robot_table_distance_is_the_pairwise_querys():
    """The runs' table check measures only the robot-table pairs the scene does not filter: the
    same numbers as the scene's pairwise query filtered to them, far, near and in contact."""
    from manipulation.station import MakeManipulationStation
    from manipulation.tasks.stowing import RobotTableDistance

    station = MakeManipulationStation(stowing_scenario())
    context = station.CreateDefaultContext()
    plant = station.plant()
    plant_context = plant.GetMyContextFromRoot(context)
    iiwa = plant.GetModelInstanceByName("iiwa")
    distance = RobotTableDistance(station, context)
    seen = []
    for shoulder in np.linspace(0.0, 2.0, 9):
        plant.SetPositions(plant_context, iiwa, [0.0, shoulder, 0.0, -0.6, 0.0, 0.6, 0.0])
        mine = distance(context)
        assert mine == _pairwise_robot_table_distance(station, context, 0.05), shoulder
        seen.append(mine)
    assert max(seen) == 0.05 and 0.0 < min(s for s in seen if s > 0) < 0.05 and min(seen) < 0
