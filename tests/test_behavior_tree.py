"""The BehaviorTree System on small scripted trees: its ports, what it writes to the blackboard
before each tick, what it outputs after, its errors; and the ground-truth pose bundle and
planning diagram (thesis fig. 6-3) it runs in."""

import logging

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from manipulation.integration import BuildGroundTruthPlanningDiagram, GroundTruthPoseBundle
from manipulation.planning import BehaviorTree, MakeJointSpacePlan, PlanType
from manipulation.planning.behaviors import MOVING_SPEED, READ_KEYS, RobotModel
from manipulation.station import LoadScenario

SOUP = "005_tomato_soup_can"
INPUTS = {
    "iiwa_position": 7,
    "iiwa_velocity": 7,
    "iiwa_torque_external": 7,
    "wsg_state": 2,
    "wsg_force": 1,
}
Q = np.array([0.0, 0.6, 0.0, -1.75, 0.0, 1.0, 0.0])


@pytest.fixture(autouse=True)
def fresh_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


@pytest.fixture(scope="module")
def robot():
    return RobotModel(
        LoadScenario(
            data={
                "setup": "cabinet",
                "cameras": [],
                "cabinet_doors_open_deg": [90, 0],
                "manipulands": [
                    {"model": SOUP, "pose": {"xyz": [0.50, -0.05, 0.0385], "rpy_deg": [-90, 0, 0]}}
                ],
            }
        )
    )


class Script(py_trees.behaviour.Behaviour):
    """Records the blackboard at each tick; returns `statuses[i]` and writes `plans[i]` and
    `wsg[i]` (when given) at tick i."""

    def __init__(self, statuses, plans=None, wsg=None, name="Script"):
        super().__init__(name)
        self.statuses, self.plans, self.wsg = list(statuses), plans, wsg
        self.seen = []
        self.bb = self.attach_blackboard_client(name)
        for key in READ_KEYS:
            self.bb.register_key(key, access=Access.READ)
        for key in ("plan", "wsg_command"):
            self.bb.register_key(key, access=Access.WRITE)

    def update(self):
        i = len(self.seen)
        self.seen.append({key: getattr(self.bb, key) for key in READ_KEYS})
        if self.plans is not None and i < len(self.plans) and self.plans[i] != "keep":
            self.bb.plan = self.plans[i]
        if self.wsg is not None and i < len(self.wsg):
            self.bb.wsg_command = self.wsg[i]
        return self.statuses[min(i, len(self.statuses) - 1)]


def rig(
    root, *, v=None, poses=None, wsg=(0.1, 0.0), robot_model=None, names=(SOUP,), tick_period=0.1
):
    """The System with constant inputs; returns (diagram, system)."""
    builder = DiagramBuilder()
    tree = builder.AddSystem(BehaviorTree(root, list(names), tick_period, robot_model))
    values = {
        "iiwa_position": Q,
        "iiwa_velocity": np.zeros(7) if v is None else v,
        "iiwa_torque_external": np.arange(7.0),
        "wsg_state": list(wsg),
        "wsg_force": [3.5],
    }
    for name, value in values.items():
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), tree.GetInputPort(name))
    bundle = builder.AddSystem(
        ConstantValueSource(
            AbstractValue.Make(
                {SOUP: RigidTransform([0.5, -0.05, 0.0385])} if poses is None else poses
            )
        )
    )
    builder.Connect(bundle.get_output_port(), tree.GetInputPort("pose_bundle"))
    return builder.Build(), tree


def run(diagram, tree, t):
    simulator = Simulator(diagram)
    simulator.AdvanceTo(t)
    context = tree.GetMyContextFromRoot(simulator.get_context())
    return simulator, context


def outputs(tree, context):
    return (
        tree.GetOutputPort("plan_data").Eval(context),
        tree.GetOutputPort("status").Eval(context)[0],
        tree.GetOutputPort("wsg_position").Eval(context)[0],
    )


def test_ports_and_docstring():
    tree = BehaviorTree(py_trees.behaviours.Success("s"), [SOUP])
    assert [tree.get_input_port(i).get_name() for i in range(tree.num_input_ports())] == [
        *INPUTS,
        "pose_bundle",
    ]
    for name, size in INPUTS.items():
        assert tree.GetInputPort(name).size() == size
    assert [tree.get_output_port(i).get_name() for i in range(tree.num_output_ports())] == [
        "plan_data",
        "status",
        "wsg_position",
    ]
    assert tree.GetOutputPort("status").size() == 1 == tree.GetOutputPort("wsg_position").size()
    doc = BehaviorTree.__doc__
    block = doc[doc.index(".. pydrake_system::") :]
    for name in [*INPUTS, "pose_bundle", "plan_data", "status", "wsg_position"]:
        assert f"- {name}" in block


def test_it_writes_the_blackboard_before_every_tick():
    # Moving backwards on every joint: the thesis's signed test missed this; the norm does not.
    v = -np.full(7, 0.02)
    script = Script([Status.RUNNING])
    diagram, tree = rig(script, v=v)
    run(diagram, tree, 0.25)
    assert [s["time"] for s in script.seen] == pytest.approx([0.0, 0.1, 0.2])
    seen = script.seen[-1]
    np.testing.assert_array_equal(seen["q"], Q)
    np.testing.assert_array_equal(seen["v"], v)
    np.testing.assert_array_equal(seen["tau_external"], np.arange(7.0))
    assert seen["wsg_width"] == 0.1 and seen["wsg_force"] == 3.5
    assert np.linalg.norm(v) > MOVING_SPEED and seen["robot_moving"] is True
    assert set(seen["poses"]) == {SOUP}
    # Without a robot model: nothing is held, nothing is known to rest anywhere.
    assert seen["holding"] is None and seen["gripper_empty"] is True
    assert seen["on"] == {SOUP: None} and seen["door_open"] == {}


def test_outputs_follow_what_the_tree_writes():
    q = Q
    plan = MakeJointSpacePlan([q, q + 0.1], [0.0, 0.25])
    script = Script(
        [Status.RUNNING, Status.RUNNING, Status.RUNNING, Status.RUNNING, Status.SUCCESS],
        plans=[plan, "keep", "keep", "keep", None],
        wsg=[0.1, 0.1, 0.02],
    )
    diagram, tree = rig(script)
    simulator = Simulator(diagram)
    context = tree.GetMyContextFromRoot(simulator.get_context())
    simulator.Initialize()
    p, status, wsg = outputs(tree, context)
    assert p.plan_type is PlanType.kNoPlan and status == 1 and wsg == 0.1  # before any tick
    simulator.AdvanceTo(0.05)
    p, status, wsg = outputs(tree, context)
    assert p is plan and status == 1
    simulator.AdvanceTo(0.35)
    assert outputs(tree, context)[0].plan_id == plan.plan_id  # the same plan, not restarted
    assert outputs(tree, context)[2] == 0.02
    # plan_finished: false while the 0.25 s plan runs (published at t = 0), true after.
    assert [s["plan_finished"] for s in script.seen] == [True, False, False, True]
    simulator.AdvanceTo(0.45)
    p, status, wsg = outputs(tree, context)
    assert p.plan_type is PlanType.kNoPlan and status == 0  # None: hold still; SUCCESS


@pytest.mark.parametrize(
    "status, code", [(Status.SUCCESS, 0), (Status.RUNNING, 1), (Status.FAILURE, 2)]
)
def test_status_codes(status, code):
    diagram, tree = rig(Script([status]))
    _, context = run(diagram, tree, 0.0)
    assert outputs(tree, context)[1] == code


def test_a_new_simulation_starts_the_tree_afresh():
    plan = MakeJointSpacePlan([Q, Q], [0.0, 1.0])
    script = Script([Status.RUNNING], plans=[plan], wsg=[0.05])
    diagram, tree = rig(script)
    _, context = run(diagram, tree, 0.15)
    assert outputs(tree, context)[0] is plan
    client = py_trees.blackboard.Client(name="check")
    client.register_key("plan", access=Access.READ)
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = tree.GetMyContextFromRoot(simulator.get_context())
    assert client.plan is None
    assert outputs(tree, context)[0].plan_type is PlanType.kNoPlan


def test_errors_in_the_tree_are_explained():
    class Broken(py_trees.behaviour.Behaviour):
        def update(self):
            raise ZeroDivisionError("boom")

    diagram, tree = rig(Broken("Broken"))
    with pytest.raises(RuntimeError, match=r"t = 0\.000 s \(in behaviour Broken\).*boom"):
        run(diagram, tree, 0.05)
    diagram, tree = rig(Script([Status.RUNNING], plans=["not a plan"]))
    with pytest.raises(TypeError, match="wrote a str to the blackboard's 'plan'"):
        run(diagram, tree, 0.05)


def test_facts_from_the_robot_model(robot):
    """The can resting on the table, then in the hand; the left door open, the right one shut."""
    context = robot.plant.CreateDefaultContext()
    doors = {
        d: robot.plant.EvalBodyPoseInWorld(context, robot.plant.GetBodyByName(d))
        for d in robot.doors
    }
    X_on_table = robot.plant.EvalBodyPoseInWorld(context, robot.object_bodies[SOUP])
    script = Script([Status.RUNNING])
    diagram, tree = rig(script, poses={SOUP: X_on_table, **doors}, robot_model=robot)
    run(diagram, tree, 0.0)
    seen = script.seen[-1]
    assert seen["on"] == {SOUP: "table"} and seen["holding"] is None
    assert seen["door_open"] == {"left_door": True, "right_door": False}

    # The can between the fingers of the arm at Q, its axis along G's z, closed on it.
    X_GO = RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [0.0, 0.08, 0.0])
    py_trees.blackboard.Blackboard.clear()
    script = Script([Status.RUNNING])
    diagram, tree = rig(
        script, poses={SOUP: robot.X_WG(Q) @ X_GO, **doors}, wsg=(0.065, 0.0), robot_model=robot
    )
    run(diagram, tree, 0.0)
    seen = script.seen[-1]
    assert seen["holding"] == SOUP and seen["gripper_empty"] is False and seen["on"][SOUP] is None
    # Fingers wide open around it: between them, but not held.
    py_trees.blackboard.Blackboard.clear()
    script = Script([Status.RUNNING])
    diagram, tree = rig(
        script, poses={SOUP: robot.X_WG(Q) @ X_GO}, wsg=(0.1, 0.0), robot_model=robot
    )
    run(diagram, tree, 0.0)
    assert script.seen[-1]["holding"] is None and script.seen[-1]["on"][SOUP] is None


def test_unknown_object_names(robot, caplog):
    with pytest.raises(ValueError, match="unknown object 'tomato_soup'.*005_tomato_soup_can"):
        BehaviorTree(py_trees.behaviours.Success("s"), ["tomato_soup"], robot_model=robot)
    # PDDL names resolve.
    assert BehaviorTree(
        py_trees.behaviours.Success("s"), ["soup"], robot_model=robot
    ).object_names() == (SOUP,)
    # Known, but missing from the bundle at run time: a warning, once, and no facts.
    script = Script([Status.RUNNING])
    diagram, tree = rig(script, poses={}, robot_model=robot)
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        run(diagram, tree, 0.25)
    assert caplog.text.count("no pose for '005_tomato_soup_can'") == 1
    assert script.seen[-1]["on"] == {SOUP: None} and script.seen[-1]["holding"] is None


def test_ground_truth_pose_bundle(robot):
    plant = robot.plant
    bundle = GroundTruthPoseBundle(plant)
    assert bundle.names() == [SOUP, "left_door", "right_door"]
    context = bundle.CreateDefaultContext()
    plant_context = plant.CreateDefaultContext()
    bundle.GetInputPort("body_poses").FixValue(
        context, plant.get_body_poses_output_port().Eval(plant_context)
    )
    poses = bundle.GetOutputPort("pose_bundle").Eval(context)
    for name, body in (
        (SOUP, robot.object_bodies[SOUP]),
        ("left_door", plant.GetBodyByName("left_door")),
    ):
        np.testing.assert_allclose(
            poses[name].GetAsMatrix34(),
            plant.EvalBodyPoseInWorld(plant_context, body).GetAsMatrix34(),
        )
    with pytest.raises(ValueError, match="no object or body 'soup_can'"):
        GroundTruthPoseBundle(plant, ["soup_can"])


def test_ground_truth_planning_diagram_wiring():
    """Thesis fig. 6-3 with a tree that holds still: every port is wired, the arm stays put."""
    scenario = LoadScenario(
        data={
            "setup": "cabinet",
            "cameras": [],
            "cabinet_doors_open_deg": [90, 90],
            "manipulands": [
                {"model": SOUP, "pose": {"xyz": [0.50, -0.05, 0.0385], "rpy_deg": [-90, 0, 0]}}
            ],
        }
    )
    built = BuildGroundTruthPlanningDiagram(
        scenario, lambda robot_model: Script([Status.SUCCESS]), tick_period=0.1
    )
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(0.3)
    root = simulator.get_context()
    tree_context = built.behavior_tree.GetMyContextFromRoot(root)
    assert built.behavior_tree.GetOutputPort("status").Eval(tree_context)[0] == 0
    station_context, _ = built.subcontexts(root)
    q = built.station.GetOutputPort("iiwa_position_measured").Eval(station_context)
    np.testing.assert_allclose(q, built.robot_model.q_home, atol=2e-3)
    seen = built.behavior_tree.root().seen[-1]
    assert set(seen["poses"]) == {SOUP, "left_door", "right_door"}
    assert seen["on"] == {SOUP: "table"}
    assert seen["door_open"] == {"left_door": True, "right_door": True}
