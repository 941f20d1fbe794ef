"""The door helpers and the OpenDoor behaviour: the angle from a pose, the status sequence on
scripted blackboard states, and the left door pulled open on the simulated station."""

import logging
import time

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from manipulation.planning import PlanData, PlanState, PlanType, RobotPlanRunner
from manipulation.planning.behaviors import STAGES, OpenDoor
from manipulation.planning.door import DOORS, DoorAngle, door_angle, door_is_open
from manipulation.planning.ik import SolveGraspIK
from manipulation.station import LoadScenario, MakeManipulationStation

KEYS = (
    "q",
    "v",
    "wsg_width",
    "wsg_force",
    "poses",
    "time",
    "robot_moving",
    "holding",
    "gripper_empty",
    "door_open",
    "plan_finished",
    "plan",
    "wsg_command",
)
MOVING_SPEED = 0.02  # rad/s (norm of v): above this the robot counts as moving
START_TOLERANCE = 1e-9  # a plan starts exactly at the blackboard's q


def make_station(doors_deg=(0.0, 0.0)):
    return MakeManipulationStation(
        LoadScenario(
            data={"setup": "cabinet", "cameras": [], "cabinet_doors_open_deg": list(doors_deg)}
        )
    )


@pytest.fixture(autouse=True)
def fresh_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def writer():
    client = py_trees.blackboard.Client(name="test")
    for key in KEYS:
        client.register_key(key, access=Access.WRITE)
    return client


def X_WG_of(station, q):
    plant = station.plant()
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, plant.GetModelInstanceByName("iiwa"), q)
    return plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg")).CalcPoseInWorld(
        context
    )


def stage_of(behaviour):
    """The name of the running stage, or None."""
    return None if behaviour.stage is None else behaviour.stage.name


def assert_starts_at(station, plan, q):
    if plan.plan_type is PlanType.kJointSpace:
        np.testing.assert_allclose(plan.q(0.0), q, atol=START_TOLERANCE)
    else:
        assert plan.X_WG(0.0).IsNearlyEqualTo(X_WG_of(station, q), 1e-9)


# --- The angle -----------------------------------------------------------------------------------


def test_door_angle_from_the_pose_agrees_with_the_joint():
    station = make_station((30.0, 45.0))
    plant = station.plant()
    context = plant.CreateDefaultContext()
    for door, deg in zip(DOORS, (30.0, 45.0), strict=False):
        X_WD = plant.GetBodyByName(door).EvalPoseInWorld(context)
        angle = DoorAngle(door, plant)
        assert np.degrees(angle(X_WD)) == pytest.approx(deg, abs=1e-9)
        assert np.degrees(angle.from_context(context)) == pytest.approx(deg, abs=1e-9)
        # Without the plant: the station's standard cabinet, the same answer.
        assert np.degrees(door_angle(X_WD, door)) == pytest.approx(deg, abs=1e-9)
        np.testing.assert_allclose(DoorAngle(door).p_WJ, angle.p_WJ, atol=1e-12)
        # about_hinge opens the door further, about its hinge.
        X_WD_more = angle.about_hinge(np.radians(20.0)) @ X_WD
        assert np.degrees(angle(X_WD_more)) == pytest.approx(deg + 20.0, abs=1e-9)
        plant.GetJointByName(f"{door}_hinge").set_angle(
            context, angle.joint_angle(np.radians(deg + 20))
        )
        assert plant.GetBodyByName(door).EvalPoseInWorld(context).IsNearlyEqualTo(X_WD_more, 1e-12)
    # The left door ends up at world +y and opens towards the robot (world -x) and +y.
    X_WD = plant.GetBodyByName("left_door").EvalPoseInWorld(context)
    assert X_WD.translation()[1] > 0 and X_WD.translation()[0] < 0.7477
    assert not door_is_open(X_WD, "left_door", threshold=np.radians(60))
    assert door_is_open(X_WD, "left_door", threshold=np.radians(45))
    with pytest.raises(ValueError, match="unknown door"):
        door_angle(X_WD, "front_door")


def test_the_standard_cabinet_is_the_scenarios():
    """Without a plant, the hinges are read from the default scenario's cabinet: the same
    numbers, to the last bit, as the setup's weld (setups/cabinet.dmd.yaml: Rz(π), (0.9057, 0,
    0.4148)) and the hinges in cabinet.sdf."""
    X_WC = RigidTransform(RotationMatrix.MakeZRotation(np.pi), [0.9057, 0.0, 0.4148])
    p_CJ = {"left_door": [0.150, -0.284, 0.0], "right_door": [0.150, 0.284, 0.0]}
    signs = {"left_door": -1.0, "right_door": 1.0}
    for door in DOORS:
        X_WJ = X_WC @ RigidTransform(p_CJ[door])
        angle = DoorAngle(door)
        assert angle.R_WD0.matrix().tobytes() == X_WJ.rotation().matrix().tobytes()
        assert angle.p_WJ.tobytes() == np.asarray(X_WJ.translation()).tobytes()
        assert angle.a_W.tobytes() == np.array([0.0, 0.0, 1.0]).tobytes()
        assert angle.sign == signs[door]


# --- Scripted blackboard states ------------------------------------------------------------


class Script:
    """A blackboard a test edits by hand, with a "robot" that jumps to the end of each plan."""

    def __init__(self, station, door="left_door"):
        self.station = station
        plant = station.plant()
        context = plant.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(station.CreateDefaultContext())
        self.bb = writer()
        bb = self.bb
        bb.q = plant.GetPositions(context, plant.GetModelInstanceByName("iiwa"))
        bb.v = np.zeros(7)
        bb.poses = {d: plant.GetBodyByName(d).EvalPoseInWorld(context) for d in DOORS}
        bb.time = 0.0
        bb.wsg_width, bb.wsg_force = 0.1, 0.0
        bb.robot_moving, bb.holding, bb.gripper_empty = False, False, True
        bb.door_open = {d: False for d in DOORS}
        bb.plan_finished, bb.plan, bb.wsg_command = True, None, 0.1
        self.door = door
        self.behaviour = OpenDoor(door, station)
        self.plans = []

    def tick(self, dt=0.1):
        self.bb.time += dt
        self.behaviour.tick_once()
        plan = self.bb.plan
        if plan is not None and (not self.plans or plan.plan_id != self.plans[-1].plan_id):
            assert_starts_at(self.station, plan, self.bb.q)  # every plan starts at q
            self.plans.append(plan)
            self.bb.plan_finished = False
        return self.behaviour.status

    def finish_plan(self, door_follows=False):
        """The robot reaches the end of the current plan (and with `door_follows`, the door
        turns as the gripper does)."""
        plan = self.plans[-1]
        self.bb.time += plan.duration()
        if plan.plan_type is PlanType.kJointSpace:
            self.bb.q = plan.q(plan.duration())
        else:
            r = SolveGraspIK(
                self.station.plant(),
                plan.X_WG(plan.duration()),
                self.bb.q,
                plant_context=self.plant_context,
                min_distance=None,
            )
            assert r.success, r.message
            self.bb.q = r.q
            if door_follows:
                angle = DoorAngle(self.door)
                R = plan.X_WG(plan.duration()).rotation() @ plan.X_WG(0).rotation().inverse()
                turn = abs(R.ToAngleAxis().angle())
                poses = dict(self.bb.poses)
                poses[self.door] = angle.about_hinge(turn) @ poses[self.door]
                self.bb.poses = poses
                self.bb.door_open = {d: door_is_open(X, d) for d, X in poses.items()}
        self.bb.plan_finished = True


def test_status_sequence_on_scripted_states():
    s = Script(make_station())
    stages = []
    assert s.tick() is Status.RUNNING
    stages.append(stage_of(s.behaviour))
    assert s.bb.wsg_command == pytest.approx(0.03)  # pre-shaped for the handle
    # While a plan runs: RUNNING, and no new plan.
    for _ in range(3):
        assert s.tick() is Status.RUNNING
    assert len(s.plans) == 1
    # plan_finished still true from an earlier plan does not end a fresh stage early.
    s.bb.plan_finished = True
    assert s.tick() is Status.RUNNING and len(s.plans) == 1
    for _ in range(5):
        s.finish_plan(door_follows=True)
        if stage_of(s.behaviour) == "grasp":
            s.bb.wsg_width, s.bb.gripper_empty = 0.0098, False  # closed on the handle
        assert s.tick() is Status.RUNNING
        stages.append(stage_of(s.behaviour))
    assert stages == list(STAGES)
    kinds = [p.plan_type for p in s.plans]
    assert kinds == [
        PlanType.kJointSpace,
        PlanType.kTaskSpace,
        PlanType.kJointSpace,
        PlanType.kTaskSpace,
        PlanType.kJointSpace,
        PlanType.kTaskSpace,
    ]
    # The pull turns the gripper with the door, about the hinge: 75 degrees.
    pull = s.plans[3]
    turn = (
        pull.X_WG(pull.duration()).rotation() @ pull.X_WG(0.0).rotation().inverse()
    ).ToAngleAxis()
    assert np.degrees(turn.angle()) == pytest.approx(75.0, abs=0.5)
    np.testing.assert_allclose(np.abs(turn.axis()), [0, 0, 1], atol=1e-6)
    hinge = DoorAngle("left_door").p_WJ
    radii = [
        np.linalg.norm((pull.X_WG(t).translation() - hinge)[:2])
        for t in np.linspace(0, pull.duration(), 30)
    ]
    assert np.ptp(radii) < 1e-3  # on a circle about the hinge
    assert s.bb.door_open["left_door"]
    s.finish_plan()
    assert s.tick() is Status.SUCCESS
    assert s.bb.wsg_command == pytest.approx(0.10)  # let go of the door at the end


def test_success_at_once_when_the_door_is_already_open():
    s = Script(make_station((70.0, 0.0)))
    s.bb.door_open = {"left_door": True, "right_door": False}
    assert s.tick() is Status.SUCCESS and not s.plans


def test_failure_when_ik_fails(caplog):
    s = Script(make_station())
    # The door (as the blackboard has it) 1.5 m farther away: beyond the arm's reach.
    poses = dict(s.bb.poses)
    poses["left_door"] = RigidTransform([1.5, 0, 0]) @ poses["left_door"]
    s.bb.poses = poses
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        assert s.tick() is Status.FAILURE
    assert not s.plans
    assert "IK" in s.behaviour.failure_reason and "reach" in s.behaviour.failure_reason
    assert any("FAILURE" in r.getMessage() for r in caplog.records)


def test_failure_when_the_door_does_not_move(caplog):
    s = Script(make_station())
    assert s.tick() is Status.RUNNING
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        for _ in range(5):
            s.finish_plan(door_follows=False)  # the arm moves, the door stays shut
            if stage_of(s.behaviour) == "grasp":
                s.bb.wsg_width, s.bb.gripper_empty = 0.0098, False
            assert s.tick() is Status.RUNNING
        assert stage_of(s.behaviour) == "retreat"  # it lets go and backs away first
        s.finish_plan()
        assert s.tick() is Status.FAILURE
    assert "did not move" in s.behaviour.failure_reason
    assert any("did not move" in r.getMessage() for r in caplog.records)


def test_failure_when_the_fingers_miss_the_handle():
    s = Script(make_station())
    assert s.tick() is Status.RUNNING
    for _ in range(2):
        s.finish_plan()
        assert s.tick() is Status.RUNNING
    assert stage_of(s.behaviour) == "grasp"
    s.finish_plan()
    s.bb.wsg_width = 0.0005  # closed on nothing
    assert s.tick() is Status.RUNNING and stage_of(s.behaviour) == "release"
    assert s.bb.wsg_command == pytest.approx(0.03)
    s.finish_plan()
    assert s.tick() is Status.RUNNING and stage_of(s.behaviour) == "retreat"
    s.finish_plan()
    assert s.tick() is Status.FAILURE and "missed" in s.behaviour.failure_reason


def test_with_the_plant_alone_ik_is_pose_only(caplog):
    station = make_station()
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        s = Script(station)
        s.behaviour = OpenDoor("left_door", station.plant(), name="OpenDoor plant only")
    assert any("not clearance" in r.getMessage() for r in caplog.records)
    assert s.tick() is Status.RUNNING and stage_of(s.behaviour) == "approach"


def test_interrupted_on_the_handle_it_lets_go(caplog):
    s = Script(make_station())
    assert s.tick() is Status.RUNNING
    for _ in range(3):
        s.finish_plan(door_follows=True)
        s.bb.wsg_width = 0.0098
        assert s.tick() is Status.RUNNING
    assert stage_of(s.behaviour) == "pull" and s.bb.wsg_command == 0.0
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        s.behaviour.stop(Status.INVALID)  # what a parent does when it switches branch
    assert s.bb.wsg_command == pytest.approx(0.03)
    assert any("interrupted" in r.getMessage() for r in caplog.records)


def test_failure_when_an_object_stands_in_the_doors_way():
    # The shipped cabinet scenario's table objects, with the doors shut: the cracker box
    # stands in the right door's swing.
    station = MakeManipulationStation(
        LoadScenario(
            data={
                "setup": "cabinet",
                "cameras": [],
                "cabinet_doors_open_deg": [0, 0],
                "manipulands": [
                    {
                        "model": "003_cracker_box",
                        "pose": {"xyz": [0.62, -0.19, 0.0928], "rpy_deg": [-90, 0, 0]},
                    }
                ],
            }
        )
    )
    s = Script(station, door="right_door")
    plant = station.plant()
    body = plant.get_body(plant.GetBodyIndices(plant.GetModelInstanceByName("003_cracker_box"))[0])
    s.bb.poses = {
        **s.bb.poses,
        "003_cracker_box": body.EvalPoseInWorld(plant.CreateDefaultContext()),
    }
    assert s.tick() is Status.FAILURE and not s.plans
    assert "would hit 003_cracker_box" in s.behaviour.failure_reason


def test_failure_when_the_gripper_is_not_empty():
    s = Script(make_station())
    s.bb.gripper_empty = False
    assert s.tick() is Status.FAILURE and "not empty" in s.behaviour.failure_reason


# --- In simulation -------------------------------------------------------------------------------


class TickHarness(LeafSystem):
    """Every `period`: writes the blackboard from the station's outputs (the arm, the gripper,
    the doors' poses from `body_poses`), ticks `behaviour`, and outputs its `plan` (for the
    RobotPlanRunner) and `wsg_command` (for the station's `wsg_position`)."""

    def __init__(self, station, behaviour, period=0.1):
        super().__init__()
        self._behaviour = behaviour
        plant = station.plant()
        self._door_bodies = {d: plant.GetBodyByName(d).index() for d in DOORS}
        self._q = self.DeclareVectorInputPort("iiwa_position_measured", 7)
        self._v = self.DeclareVectorInputPort("iiwa_velocity_estimated", 7)
        self._wsg = self.DeclareVectorInputPort("wsg_state_measured", 2)
        self._force = self.DeclareVectorInputPort("wsg_force_measured", 1)
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", station.GetOutputPort("body_poses").Allocate()
        )
        self._plan = self.DeclareAbstractState(AbstractValue.Make(PlanData.NoPlan()))
        self._wsg_command = self.DeclareDiscreteState([0.1])
        self.DeclareStateOutputPort("plan_data", self._plan)
        self.DeclareStateOutputPort("wsg_position", self._wsg_command)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._tick)
        self.bb = writer()
        self.bb.plan, self.bb.wsg_command = None, 0.1
        self._plan_id, self._plan_start = None, 0.0
        self.log = []  # (t, status, stage, left angle, right angle, finger width)

    def _tick(self, context, state):
        t = context.get_time()
        bb = self.bb
        body_poses = self._poses.Eval(context)
        v = np.asarray(self._v.Eval(context))
        width, force = self._wsg.Eval(context)[0], self._force.Eval(context)[0]
        bb.q, bb.v, bb.time = np.asarray(self._q.Eval(context)).copy(), v.copy(), t
        bb.wsg_width, bb.wsg_force = width, force
        # Copies: the port's values live in the simulator's cache and change under us.
        bb.poses = {d: RigidTransform(body_poses[i]) for d, i in self._door_bodies.items()}
        bb.robot_moving = bool(np.linalg.norm(v) > MOVING_SPEED)
        bb.holding = bool(width > 0.002 and abs(force) > 2.0)
        bb.gripper_empty = not bb.holding
        bb.door_open = {d: door_is_open(X, d) for d, X in bb.poses.items()}
        plan = bb.plan
        bb.plan_finished = bool(
            plan is not None and t - self._plan_start >= plan.duration() and not bb.robot_moving
        )
        self._behaviour.tick_once()
        plan = bb.plan
        if plan is not None and plan.plan_id != self._plan_id:
            self._plan_id, self._plan_start = plan.plan_id, t
            state.get_mutable_abstract_state(self._plan).set_value(plan)
        state.get_mutable_discrete_state(self._wsg_command).set_value([bb.wsg_command])
        self.log.append(
            (
                t,
                self._behaviour.status,
                stage_of(self._behaviour),
                *(np.degrees(door_angle(bb.poses[d], d)) for d in DOORS),
                width,
            )
        )


def run_open_door(door, t_max=40.0, doors_deg=(0.0, 0.0), linger=1.0):
    """Simulates OpenDoor on the station until it ends (or t_max), then `linger` s more."""
    station = make_station(doors_deg)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    runner = builder.AddSystem(RobotPlanRunner(station.plant()))
    for name in ("iiwa_position_measured", "iiwa_velocity_estimated", "iiwa_torque_external"):
        builder.Connect(station.GetOutputPort(name), runner.GetInputPort(name))
    builder.Connect(
        runner.GetOutputPort("iiwa_position_command"), station.GetInputPort("iiwa_position")
    )
    builder.Connect(
        runner.GetOutputPort("iiwa_torque_command"), station.GetInputPort("iiwa_feedforward_torque")
    )
    behaviour = OpenDoor(door, station.plant(), diagram=station)
    harness = builder.AddSystem(TickHarness(station, behaviour))
    for name in (
        "iiwa_position_measured",
        "iiwa_velocity_estimated",
        "wsg_state_measured",
        "wsg_force_measured",
        "body_poses",
    ):
        builder.Connect(station.GetOutputPort(name), harness.GetInputPort(name))
    builder.Connect(harness.GetOutputPort("plan_data"), runner.GetInputPort("plan_data"))
    builder.Connect(harness.GetOutputPort("wsg_position"), station.GetInputPort("wsg_position"))
    force = builder.AddSystem(ConstantVectorSource([40.0]))
    builder.Connect(force.get_output_port(), station.GetInputPort("wsg_force_limit"))
    simulator = Simulator(builder.Build())
    context = simulator.get_context()
    runner_context = runner.GetMyContextFromRoot(context)
    start = time.perf_counter()
    while context.get_time() < t_max:
        simulator.AdvanceTo(context.get_time() + 0.5)
        if harness.log and harness.log[-1][1] in (Status.SUCCESS, Status.FAILURE):
            break
    wall = time.perf_counter() - start
    simulator.AdvanceTo(context.get_time() + linger)
    return dict(
        log=harness.log,
        behaviour=behaviour,
        wall=wall,
        t=context.get_time(),
        status=runner.GetOutputPort("plan_status").Eval(runner_context),
    )


def test_opens_the_left_door_in_simulation(caplog):
    """The left door (world +y); the right one is its mirror image and opens the same way (74.9
    deg at 18.1 s, checked by hand): the arm reaches both equally well."""
    with caplog.at_level(logging.INFO, logger="manipulation.planning"):
        out = run_open_door("left_door")
    log, behaviour = out["log"], out["behaviour"]
    end = next(k for k, entry in enumerate(log) if entry[1] is not Status.RUNNING)
    t, status, _, left, right, _ = log[end]
    print(
        f"\nleft door: {status} at t = {t:.1f} s simulated, {out['wall']:.1f} s wall; left "
        f"{left:.1f} deg, right {right:.1f} deg; then {log[-1][3]:.1f} deg at t = "
        f"{log[-1][0]:.1f} s"
    )
    assert status is Status.SUCCESS, behaviour.failure_reason
    assert left >= 60.0 and t <= 40.0
    # RUNNING until then, through every stage in order.
    assert all(s is Status.RUNNING for _, s, *_ in log[:end])
    seen = [stage for _, _, stage, *_ in log[:end] if stage is not None]
    assert list(dict.fromkeys(seen)) == list(STAGES)
    # The fingers closed on the 10 mm handle, and the door followed the gripper to the pull's
    # target (75 deg) without slipping out of it.
    closed = [w for _, _, stage, *_, w in log if stage == "pull"]
    assert 0.008 < min(closed) and max(closed) < 0.012, (min(closed), max(closed))
    assert abs(left - 75.0) < 2.0
    # The door stays where it was left, and the other door was never touched.
    assert abs(log[-1][3] - left) < 0.5
    assert max(abs(entry[4]) for entry in log) < 0.5
    # The runner followed every plan: none rejected as stale, none aborted by differential IK.
    messages = [r.getMessage() for r in caplog.records]
    assert not any("rejected plan" in m or "aborted plan" in m for m in messages), messages
    assert out["status"].state is PlanState.kFinished
