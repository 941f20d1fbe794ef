"""The stowing task (thesis fig. 5-1) on the ground-truth planning diagram (fig. 6-3): the tree's
shape, a full run on the shipped cabinet scenario (SUCCESS, the can resting on the bottom
shelf, the robot never in the table), and a pick that cannot be done failing without a motion."""

import logging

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
from manipulation.tasks.stowing import run_stowing, stowing_scenario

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


def test_stowing_reaches_success_with_the_can_on_the_bottom_shelf(robot):
    result = run_stowing(max_time=MAX_TIME)
    print(
        f"\nstowing: {result.message}; simulated {result.time:.2f} s in {result.wall_time:.1f} s"
        f" wall; planning {result.planning_time}; closest robot-table "
        f"{1000 * result.min_table_distance:.1f} mm"
    )
    assert result.success, result.message + "\n" + result.tree
    assert result.status == 0 and result.on == "bottom_shelf"
    assert result.time < MAX_TIME
    shelf = robot.surfaces["bottom_shelf"]
    p = result.final_pose.translation()
    assert shelf.contains_xy(p, margin=0.033)  # all of it inside the cabinet
    assert p[2] == pytest.approx(shelf.z + 0.101 / 2, abs=3e-3)  # resting on the shelf
    axis = result.final_pose.rotation().col(1)  # the can's axis is its y
    assert abs(axis[2]) > np.cos(np.radians(5))  # upright
    # Never into the table (signed distance robot-table over the whole run, every 20 ms).
    assert result.min_table_distance > -1e-3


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


def test_the_tree_recovers_when_the_can_is_knocked_out_of_the_gripper(caplog):
    """Mid-transit the can is put back on the table (knocked out of the hand): Place fails at
    once, and the same tree, ticked on, picks it up again and stows it; nothing is replanned
    from outside."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialVelocity

    built = BuildGroundTruthPlanningDiagram(stowing_scenario(), lambda rm: MakeStowingTree(rm))
    simulator = Simulator(built.diagram)
    root = simulator.get_context()
    plant = built.station.plant()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    tree_context = built.behavior_tree.GetMyContextFromRoot(root)
    can = built.robot_model.object_bodies[SOUP]
    place = next(b for b in built.behavior_tree.root().iterate() if isinstance(b, Place))
    t = 0.0
    while not (place.stage is not None and place.stage.name == "transit") and t < 15.0:
        t += 0.1
        simulator.AdvanceTo(t)
    assert place.stage is not None and place.stage.name == "transit"
    X_WO = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), can)
    plant.SetFreeBodyPose(plant_context, can, RigidTransform(X_WO.rotation(), [0.55, 0.02, 0.0385]))
    plant.SetFreeBodySpatialVelocity(plant_context, can, SpatialVelocity(np.zeros(6)))
    status = 1
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        while t < MAX_TIME and status != 0:
            t += 0.1
            simulator.AdvanceTo(t)
            status = built.behavior_tree.GetOutputPort("status").Eval(tree_context)[0]
    assert "left the gripper during 'transit'" in caplog.text
    assert status == 0, built.behavior_tree.tree_string()
    assert built.robot_model.resting_on(SOUP, plant.EvalBodyPoseInWorld(plant_context, can)) == (
        "bottom_shelf"
    )
