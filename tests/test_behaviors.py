"""The behaviours on scripted blackboard states, without a simulation: the test writes the keys the
BehaviorTree System would write, ticks, and checks the status, the plan and the gripper command.
A scripted "robot" moves the arm to the end of each plan (and the can with the gripper once it
is held), so Pick and Place run through all their stages."""

import logging

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status
from pydrake.math import RigidTransform

from manipulation.planning import behaviors
from manipulation.planning.behaviors import (
    MOTION,
    AtHome,
    DoorOpen,
    GripperEmpty,
    Holding,
    MoveHome,
    On,
    Pick,
    Place,
    Reachable,
    RobotModel,
    RobotMoving,
    make_action,
    make_condition,
)
from manipulation.planning.plan_data import PlanData, PlanType
from manipulation.station import LoadScenario

SOUP = "005_tomato_soup_can"
KEYS = behaviors.READ_KEYS + behaviors.WRITE_KEYS


@pytest.fixture(scope="module")
def robot():
    return RobotModel(
        LoadScenario(
            data={
                "setup": "cabinet",
                "cameras": [],
                "cabinet_doors_open_deg": [90, 90],
                "manipulands": [
                    {"model": SOUP, "pose": {"xyz": [0.50, -0.05, 0.0385], "rpy_deg": [-90, 0, 0]}},
                    {
                        "model": "004_sugar_box",
                        "pose": {"xyz": [0.92, 0.14, 0.1113], "rpy_deg": [-90, 0, 90]},
                    },
                ],
            }
        )
    )


@pytest.fixture(autouse=True)
def fresh_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


class World:
    """The blackboard as the BehaviorTree System writes it, scripted by the test."""

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.client = py_trees.blackboard.Client(name="test")
        for key in KEYS:
            self.client.register_key(key, access=Access.WRITE)
        context = robot.plant.CreateDefaultContext()
        self.poses = {
            n: robot.plant.EvalBodyPoseInWorld(context, b) for n, b in robot.object_bodies.items()
        }
        for d in robot.doors:
            self.poses[d] = robot.plant.EvalBodyPoseInWorld(context, robot.plant.GetBodyByName(d))
        self.q = robot.q_home.copy()
        self.t = 0.0
        self.moving = False
        self.holding = None
        self.width = MOTION.wsg_open
        self.door_open = {d: True for d in robot.doors}
        self.on = {SOUP: "table"}
        self.X_GO = None
        self.client.plan = None
        self.client.wsg_command = MOTION.wsg_open
        self.write()

    def write(self):
        c = self.client
        c.q, c.v, c.tau_external = self.q.copy(), np.zeros(7), np.zeros(7)
        c.wsg_width, c.wsg_force = self.width, 0.0
        c.poses, c.time = dict(self.poses), self.t
        c.robot_moving = self.moving
        c.holding, c.gripper_empty = self.holding, self.holding is None
        c.on, c.door_open = dict(self.on), dict(self.door_open)
        c.plan_finished = True

    def finish_plan(self):
        """The robot plays the blackboard's plan to its end; a held can moves with the hand."""
        plan = self.client.plan
        self.q = plan.q(plan.duration())
        self.t += plan.duration() + 0.1
        if self.holding is not None:
            self.poses[self.holding] = self.robot.X_WG(self.q) @ self.X_GO
        self.write()

    def grasp(self, name=SOUP):
        self.holding, self.on[name] = name, None
        self.X_GO = self.robot.X_WG(self.q).inverse() @ self.poses[name]
        self.width = 0.066
        self.write()

    def release(self, surface):
        name, self.holding, self.X_GO = self.holding, None, None
        self.width = MOTION.wsg_open
        self.on[name] = surface
        self.write()


def table_clearance(robot: RobotModel, plan: PlanData) -> float:
    """The smallest signed distance (m) between the arm or gripper and the table along `plan`,
    from SceneGraph on a context of its own (not the behaviours' bookkeeping)."""
    plant = robot.plant
    root = robot.station.CreateDefaultContext()
    context = plant.GetMyMutableContextFromRoot(root)
    iiwa = plant.GetModelInstanceByName("iiwa")
    table = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("table_top")))
    arm = set()
    for instance in ("iiwa", "wsg"):
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName(instance)):
            if plant.get_body(b).name() != "iiwa_link_0":
                arm.update(plant.GetCollisionGeometriesForBody(plant.get_body(b)))
    best = np.inf
    for t in np.linspace(0.0, plan.duration(), 40):
        plant.SetPositions(context, iiwa, plan.q(t))
        query = plant.get_geometry_query_input_port().Eval(context)
        for a in arm:
            for b in table:
                best = min(best, query.ComputeSignedDistancePairClosestPoints(a, b).distance)
    return best


# --- Conditions ----------------------------------------------------------------------------------


def test_conditions_read_the_blackboard(robot):
    world = World(robot)
    checks = [
        RobotMoving(),
        Holding("soup", robot),
        GripperEmpty(),
        On(SOUP, "table", robot),
        On(SOUP, "bottom_shelf", robot),
        DoorOpen("left_door", robot),
        Reachable("bottom_shelf", robot),
        Reachable("table", robot),
        AtHome(robot),
    ]

    def statuses():
        for c in checks:
            c.tick_once()
        return [c.status for c in checks]

    S, F = Status.SUCCESS, Status.FAILURE
    assert statuses() == [F, F, S, S, F, S, S, S, S]
    world.moving = True
    world.holding, world.on[SOUP] = SOUP, None
    world.door_open = {"left_door": False, "right_door": False}
    world.q = robot.q_home + 0.1
    world.write()
    assert statuses() == [S, S, F, F, F, F, F, S, F]
    assert "every door" in checks[6].feedback_message
    assert "rad from home" in checks[8].feedback_message
    # One door is enough to reach a shelf.
    world.door_open = {"left_door": False, "right_door": True}
    world.write()
    assert statuses()[6] == S


def test_conditions_fail_clearly_on_what_the_blackboard_lacks(robot):
    world = World(robot)
    world.on = {}
    world.door_open = {}
    world.write()
    on, door = On(SOUP, "table", robot), DoorOpen("right_door", robot)
    for c in (on, door):
        c.tick_once()
        assert c.status == Status.FAILURE
    assert "no pose for '005_tomato_soup_can'" in on.feedback_message
    assert "no pose for 'right_door'" in door.feedback_message
    # A key never written: FAILURE that says so, not a KeyError.
    py_trees.blackboard.Blackboard.clear()
    moving = RobotMoving()
    moving.tick_once()
    assert moving.status == Status.FAILURE
    assert "never written" in moving.feedback_message


def test_unknown_names_are_errors_at_construction(robot):
    with pytest.raises(ValueError, match="did you mean '005_tomato_soup_can'"):
        Pick(robot, "005_tomato_soup_cann")
    with pytest.raises(ValueError, match="unknown object 'banana'"):
        Holding("banana", robot)
    with pytest.raises(ValueError, match="unknown surface 'bottom_shelve'.*bottom_shelf"):
        Place(robot, SOUP, "bottom_shelve")
    with pytest.raises(ValueError, match="unknown door"):
        DoorOpen("front_door", robot)
    with pytest.raises(ValueError, match="unknown condition"):
        make_condition(robot, "Clean", ())
    # PDDL short names resolve to the station's instance.
    assert Pick(robot, "soup").object == SOUP
    assert make_action(robot, "Pick", ("soup", "table")).object == SOUP
    assert isinstance(make_condition(robot, "On", ("soup", "bottom_shelf")), On)


def test_every_behaviour_is_a_fresh_instance(robot):
    """py_trees allows one parent per behaviour: the factories never hand out a shared one."""
    a, b = make_condition(robot, "Holding", ("soup",)), make_condition(robot, "Holding", ("soup",))
    assert a is not b
    py_trees.composites.Selector("one", memory=False, children=[a])
    py_trees.composites.Selector("two", memory=False, children=[b])


# --- Pick and Place through their stages --------------------------------------------------------


@pytest.fixture(scope="module")
def pick_and_place(robot):
    """Pick, then Place on the bottom shelf, ticked through every stage by the scripted robot.
    Returns the trace [(behaviour, stage, status, plan, wsg_command, q at the tick)]."""
    py_trees.blackboard.Blackboard.clear()
    world = World(robot)
    pick, place = Pick(robot, SOUP, grasp="side"), Place(robot, SOUP, "bottom_shelf")
    trace = []

    def tick(b):
        q = world.client.q.copy()
        b.tick_once()
        trace.append(
            (
                b.name,
                b.stage.name if b.stage else None,
                b.status,
                world.client.plan,
                world.client.wsg_command,
                q,
                b.feedback_message,
            )
        )
        return b.status

    assert tick(pick) == Status.RUNNING
    stages = 0
    while pick.status == Status.RUNNING and stages < 8:
        # Halfway through the plan: still running, same plan.
        plan = world.client.plan
        world.t += plan.duration() / 2
        world.write()
        assert tick(pick) == Status.RUNNING and world.client.plan is plan
        if pick.stage.name == "close":
            world.finish_plan()
            world.grasp()
        else:
            world.finish_plan()
        tick(pick)
        stages += 1
    assert pick.status == Status.SUCCESS, trace[-1]
    assert tick(place) == Status.RUNNING
    while place.status == Status.RUNNING and stages < 20:
        stage = place.stage.name
        world.finish_plan()
        if stage == "release":
            world.release("bottom_shelf")
        tick(place)
        stages += 1
    py_trees.blackboard.Blackboard.clear()
    return trace


def test_pick_runs_its_stages_and_succeeds_when_holding(pick_and_place):
    picks = [row for row in pick_and_place if row[0].startswith("Pick")]
    stages = [s for _, s, status, *_ in picks if status == Status.RUNNING]
    assert list(dict.fromkeys(stages)) == ["approach", "insert", "close", "lift"]
    assert picks[-1][2] == Status.SUCCESS
    commands = {s: w for _, s, status, _, w, *_ in picks if status == Status.RUNNING}
    assert commands["approach"] == MOTION.wsg_open and commands["close"] == MOTION.wsg_closed


def test_place_runs_its_stages_and_succeeds_on_the_shelf(pick_and_place):
    places = [row for row in pick_and_place if row[0].startswith("Place")]
    stages = [s for _, s, status, *_ in places if status == Status.RUNNING]
    assert stages == ["transit", "enter", "lower", "release", "retreat"]
    assert places[-1][2] == Status.SUCCESS, places[-1]
    assert {s: w for _, s, _, _, w, *_ in places if s}["release"] == MOTION.wsg_open


def test_every_plan_starts_where_the_arm_is(pick_and_place):
    seen = set()
    for name, stage, status, plan, _, q, _ in pick_and_place:
        if status == Status.RUNNING and plan.plan_id not in seen:
            seen.add(plan.plan_id)
            assert plan.plan_type is PlanType.kJointSpace
            np.testing.assert_allclose(plan.q(0.0), q, atol=1e-9, err_msg=f"{name} {stage}")
    assert len(seen) == 9  # four stages of Pick, five of Place


def test_no_plan_goes_near_the_table(robot, pick_and_place):
    plans = {row[3].plan_id: row[3] for row in pick_and_place if isinstance(row[3], PlanData)}
    assert min(table_clearance(robot, p) for p in plans.values()) > 0.005


def test_the_shelf_place_enters_from_the_front_at_shelf_height(robot, pick_and_place):
    """The gripper enters the cabinet moving along +x, below the shelf above."""
    enter = next(row[3] for row in pick_and_place if row[1] == "enter")
    p0 = robot.X_WG(enter.q(0.0)).translation()
    p1 = robot.X_WG(enter.q(enter.duration())).translation()
    shelf = robot.surfaces["bottom_shelf"]
    assert p1[0] - p0[0] > 0.1 and abs(p1[1] - p0[1]) < 0.01 and abs(p1[2] - p0[2]) < 0.01
    assert shelf.z < p1[2] < shelf.z + shelf.ceiling


def test_pick_fails_when_the_object_is_not_held_after_closing(robot, caplog):
    world = World(robot)
    pick = Pick(robot, SOUP, grasp="side")
    pick.tick_once()
    while pick.stage.name != "close":
        world.finish_plan()
        pick.tick_once()
    world.finish_plan()  # closed on nothing: holding stays None
    world.width = 0.0
    world.write()
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        pick.tick_once()
    assert pick.status == Status.FAILURE
    assert "not held after closing" in pick.feedback_message
    assert "not held after closing" in caplog.text
    assert world.client.plan is None  # the arm holds still


def test_pick_of_an_object_out_of_reach_fails_without_moving(robot):
    world = World(robot)
    world.poses[SOUP] = RigidTransform(world.poses[SOUP].rotation(), [1.02, -0.2, 0.6045])
    world.write()
    pick = Pick(robot, SOUP)
    pick.tick_once()
    assert pick.status == Status.FAILURE
    assert "no feasible grasp" in pick.feedback_message and "reach" in pick.feedback_message
    assert world.client.plan is None
    # Ticked again on the same world, it fails at once with the same reason.
    pick.tick_once()
    assert pick.status == Status.FAILURE and "(unchanged)" in pick.feedback_message


def test_pick_without_a_pose_fails_with_a_message(robot):
    world = World(robot)
    del world.poses[SOUP]
    world.write()
    pick = Pick(robot, SOUP)
    pick.tick_once()
    assert pick.status == Status.FAILURE
    assert "no pose for '005_tomato_soup_can'" in pick.feedback_message


def test_a_stage_that_never_finishes_fails(robot):
    """The arm never arrives (say the runner rejected the plan): FAILURE after the timeout."""
    world = World(robot)
    move = MoveHome(robot)
    world.q = robot.q_home + np.array([0.3, -0.2, 0.0, 0.2, 0.0, 0.1, 0.0])
    world.write()
    move.tick_once()
    assert move.status == Status.RUNNING
    world.t += world.client.plan.duration() + MOTION.stage_timeout + 0.1
    world.write()
    move.tick_once()
    assert move.status == Status.FAILURE and "did not finish" in move.feedback_message


def test_move_home(robot):
    world = World(robot)
    move = MoveHome(robot)
    move.tick_once()
    assert move.status == Status.SUCCESS  # already there
    world.q = robot.q_home + np.array([0.3, -0.2, 0.0, 0.2, 0.0, 0.1, 0.0])
    world.write()
    move.tick_once()
    assert move.status == Status.RUNNING
    plan = world.client.plan
    np.testing.assert_allclose(plan.q(0.0), world.q, atol=1e-12)
    np.testing.assert_allclose(plan.q(plan.duration()), robot.q_home, atol=1e-12)
    world.finish_plan()
    move.tick_once()
    assert move.status == Status.SUCCESS


def test_place_refuses_without_the_object_or_behind_shut_doors(robot):
    world = World(robot)
    place = Place(robot, SOUP, "bottom_shelf")
    place.tick_once()
    assert place.status == Status.FAILURE and "not in the gripper" in place.feedback_message
    world.holding = SOUP
    world.door_open = {"left_door": False, "right_door": False}
    world.write()
    place.tick_once()
    assert place.status == Status.FAILURE and "shut" in place.feedback_message


def test_place_fails_at_once_when_the_object_drops(robot):
    """Knocked out of the gripper on the way: FAILURE on that tick, and the arm stops."""
    world = World(robot)
    pick = Pick(robot, SOUP, grasp="side")
    pick.tick_once()
    while pick.status == Status.RUNNING:
        close = pick.stage.name == "close"
        world.finish_plan()
        if close:
            world.grasp()
        pick.tick_once()
    assert pick.status == Status.SUCCESS
    place = Place(robot, SOUP, "bottom_shelf")
    place.tick_once()
    assert place.status == Status.RUNNING and place.stage.name == "transit"
    world.holding, world.X_GO = None, None
    world.t += 0.5
    world.write()
    place.tick_once()
    assert place.status == Status.FAILURE and "left the gripper" in place.feedback_message
    assert world.client.plan is None
