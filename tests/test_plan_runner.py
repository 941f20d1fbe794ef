"""PlanData and the RobotPlanRunner: identity and validation, then the runner on the simulated
station (joint- and task-space tracking, switching, holding) and its refusals."""

import copy
import logging

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, PortDataType
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from pydrake.trajectories import PiecewisePolynomial, PiecewiseQuaternionSlerp

from manipulation.planning import (
    MakeJointSpacePlan,
    MakeTaskSpacePlan,
    PlanData,
    PlanState,
    PlanType,
    RobotPlanRunner,
)
from manipulation.station import LoadScenario, MakeManipulationStation, iiwa_initial_position

JOINT_TOLERANCE = 1e-2  # rad, measured vs plan, throughout a joint-space plan
POSITION_TOLERANCE = 5e-3  # m, of the gripper, throughout a task-space plan
HOLD_TOLERANCE = 1e-3  # rad, when holding still
LOG_PERIOD = 0.01  # s

Q0 = np.array([0.0, 0.6, 0.0, -1.75, 0.0, 1.0, 0.0])  # the cabinet setup's start
Q1 = Q0 + [0.4, -0.3, 0.3, 0.4, -0.3, 0.3, 0.5]
Q2 = Q0 + [-0.3, 0.2, -0.2, 0.2, 0.3, -0.3, -0.4]


def make_station():
    return MakeManipulationStation(LoadScenario(data={"setup": "cabinet", "cameras": []}))


class PlanSchedule(LeafSystem):
    """Outputs on `plan_data` the last plan of `schedule` [(time, PlanData), ...] whose time has
    come (None before the first)."""

    def __init__(self, schedule):
        super().__init__()
        self._schedule = sorted(schedule, key=lambda entry: entry[0])
        self.DeclareAbstractOutputPort(
            "plan_data",
            lambda: AbstractValue.Make(None),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output):
        plan = None
        for t, p in self._schedule:
            if context.get_time() >= t - 1e-9:
                plan = p
        output.set_value(plan)


class Rig:
    """The station driven by a RobotPlanRunner, with the measured joints logged."""

    def __init__(self, plan=None, schedule=None):
        self.station = make_station()
        builder = DiagramBuilder()
        builder.AddSystem(self.station)
        self.runner = builder.AddSystem(RobotPlanRunner(self.station.plant()))
        for name in ("iiwa_position_measured", "iiwa_velocity_estimated", "iiwa_torque_external"):
            builder.Connect(self.station.GetOutputPort(name), self.runner.GetInputPort(name))
        builder.Connect(
            self.runner.GetOutputPort("iiwa_position_command"),
            self.station.GetInputPort("iiwa_position"),
        )
        builder.Connect(
            self.runner.GetOutputPort("iiwa_torque_command"),
            self.station.GetInputPort("iiwa_feedforward_torque"),
        )
        for name, value in (("wsg_position", [0.1]), ("wsg_force_limit", [40.0])):
            source = builder.AddSystem(ConstantVectorSource(value))
            builder.Connect(source.get_output_port(), self.station.GetInputPort(name))
        if schedule is not None:
            source = builder.AddSystem(PlanSchedule(schedule))
            builder.Connect(source.get_output_port(), self.runner.GetInputPort("plan_data"))
        self.logger = LogVectorOutput(
            self.station.GetOutputPort("iiwa_position_measured"), builder, LOG_PERIOD
        )
        self.simulator = Simulator(builder.Build())
        self.context = self.runner.GetMyContextFromRoot(self.simulator.get_context())
        if plan is not None:
            self.runner.GetInputPort("plan_data").FixValue(self.context, plan)

    def run(self, duration):
        self.simulator.AdvanceTo(duration)
        log = self.logger.FindLog(self.simulator.get_context())
        return log.sample_times(), log.data()

    def status(self):
        return self.runner.GetOutputPort("plan_status").Eval(self.context)

    def command(self):
        return self.runner.GetOutputPort("iiwa_position_command").Eval(self.context)


def gripper_positions(Q):
    """p_WG of the WSG body frame at each column of Q, by forward kinematics."""
    plant = make_station().plant()
    context = plant.CreateDefaultContext()
    iiwa = plant.GetModelInstanceByName("iiwa")
    G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
    p = []
    for q in Q.T:
        plant.SetPositions(context, iiwa, q)
        p.append(G.CalcPoseInWorld(context).translation())
    return np.array(p).T


def X_WG_start():
    plant = make_station().plant()
    G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
    return G.CalcPoseInWorld(plant.CreateDefaultContext())


# --- PlanData ----------------------------------------------------------------------------------


def test_every_plan_has_its_own_identity_even_when_equal():
    a = MakeJointSpacePlan([Q0, Q1], [0, 1])
    b = PlanData.JointSpace(a.q_traj)
    assert a.plan_type is PlanType.kJointSpace and a.duration() == 1.0
    assert a.plan_id != b.plan_id and b.plan_id > a.plan_id
    assert a != b
    np.testing.assert_array_equal(a.q(0.3), b.q(0.3))
    # Drake copies port and state values; a copy is the same plan.
    assert copy.deepcopy(a) is a
    assert AbstractValue.Make(a).Clone().get_value().plan_id == a.plan_id
    assert PlanData.NoPlan().plan_type is PlanType.kNoPlan


def test_plan_data_is_immutable_and_keeps_its_own_copies():
    q_traj = PiecewisePolynomial.FirstOrderHold([0, 2], np.column_stack([Q0, Q1]))
    plan = PlanData.JointSpace(q_traj)
    with pytest.raises(AttributeError):
        plan.plan_id = 3
    q_traj.shiftRight(5.0)  # the caller's trajectory, not the plan's
    plan.q_traj.shiftRight(5.0)  # a copy
    assert plan.duration() == 2.0
    np.testing.assert_allclose(plan.q(1.0), (Q0 + Q1) / 2)
    np.testing.assert_allclose(plan.q(10.0), Q1)  # clamped to the end


def test_plans_are_shifted_to_start_at_zero():
    q_traj = PiecewisePolynomial.FirstOrderHold([3, 5], np.column_stack([Q0, Q1]))
    plan = PlanData.JointSpace(q_traj)
    assert plan.q_traj.start_time() == 0.0 and plan.duration() == 2.0
    X0 = X_WG_start()
    X1 = RigidTransform(RotationMatrix.MakeZRotation(0.3) @ X0.rotation(), X0.translation() + 0.1)
    p = PiecewisePolynomial.FirstOrderHold(
        [2, 4], np.column_stack([X0.translation(), X1.translation()])
    )
    R = PiecewiseQuaternionSlerp([2, 4], [X0.rotation(), X1.rotation()])
    task = PlanData.TaskSpace(p, R)
    assert task.plan_type is PlanType.kTaskSpace and task.duration() == 2.0
    assert (task.gripper_model_instance, task.gripper_frame) == ("wsg", "body")
    assert task.X_WG(2.0).IsNearlyEqualTo(X1, 1e-12)
    assert task.X_WG(0.0).IsNearlyEqualTo(X0, 1e-12)


def test_bad_plans_are_clear_value_errors():
    six = PiecewisePolynomial.FirstOrderHold([0, 1], np.zeros((6, 2)))
    with pytest.raises(ValueError, match="7-d"):
        PlanData.JointSpace(six)
    nan = np.column_stack([Q0, Q1])
    nan[2, 1] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        PlanData.JointSpace(PiecewisePolynomial.FirstOrderHold([0, 1], nan))
    with pytest.raises(ValueError, match="NaN"):
        MakeJointSpacePlan(nan.T, [0, 1])
    with pytest.raises(ValueError, match=r"q_knots\.T"):
        MakeJointSpacePlan(np.column_stack([Q0, Q1, Q2]), [0, 1, 2])
    with pytest.raises(ValueError, match="strictly increasing"):
        MakeJointSpacePlan([Q0, Q1], [1, 1])
    with pytest.raises(TypeError):
        PlanData.JointSpace(np.zeros(7))
    p = PiecewisePolynomial.FirstOrderHold([0, 1], np.zeros((3, 2)))
    R = PiecewiseQuaternionSlerp([0, 2], [RotationMatrix(), RotationMatrix()])
    with pytest.raises(ValueError, match="same start and end"):
        PlanData.TaskSpace(p, R)


def test_joint_space_helper_is_cubic_with_zero_end_velocities_or_linear():
    cubic = MakeJointSpacePlan([Q0, Q1, Q2], [0, 1, 2])
    qdot = cubic.q_traj.MakeDerivative()
    np.testing.assert_allclose(qdot.value(0)[:, 0], 0, atol=1e-12)
    np.testing.assert_allclose(qdot.value(2)[:, 0], 0, atol=1e-12)
    np.testing.assert_allclose(cubic.q(1), Q1)
    linear = MakeJointSpacePlan([Q0, Q1], [0, 2], interpolation="linear")
    np.testing.assert_allclose(linear.q(1), (Q0 + Q1) / 2)


# --- The runner's interface ---------------------------------------------------------------------


def test_ports_match_the_contract_and_the_docstring():
    runner = RobotPlanRunner(make_station().plant())
    inputs = [runner.get_input_port(i) for i in range(runner.num_input_ports())]
    outputs = [runner.get_output_port(i) for i in range(runner.num_output_ports())]
    assert [p.get_name() for p in inputs] == [
        "plan_data",
        "iiwa_position_measured",
        "iiwa_velocity_estimated",
        "iiwa_torque_external",
    ]
    assert [p.get_name() for p in outputs] == [
        "iiwa_position_command",
        "iiwa_torque_command",
        "plan_status",
    ]
    assert inputs[0].get_data_type() == PortDataType.kAbstractValued
    assert all(p.size() == 7 for p in inputs[1:] + outputs[:2])
    block = RobotPlanRunner.__doc__.split(".. pydrake_system::")[1].split("\n\n")[1]
    assert all(p.get_name() in block for p in inputs + outputs)
    assert runner.control_period() == 0.005


# --- On the simulated station -------------------------------------------------------------------


def test_tracks_a_joint_space_plan_and_holds_at_its_end():
    plan = MakeJointSpacePlan([Q0, Q1, Q2], [0, 1.5, 3.0])
    rig = Rig(plan)
    T, Q = rig.run(4.0)
    error = np.max(np.abs(Q - np.column_stack([plan.q(t) for t in T])), axis=0)
    assert np.max(error) < JOINT_TOLERANCE, np.max(error)
    holding = T >= 3.5
    assert np.max(np.abs(Q[:, holding] - Q2[:, None])) < HOLD_TOLERANCE
    status = rig.status()
    assert status.state is PlanState.kFinished and status.plan_id == plan.plan_id
    np.testing.assert_allclose(rig.command(), Q2, atol=1e-12)


def test_tracks_a_task_space_line_with_constant_orientation():
    X0 = X_WG_start()
    X1 = RigidTransform(X0.rotation(), X0.translation() + [0.0, 0.12, 0.0])
    plan = MakeTaskSpacePlan([X0, X1], [0, 3.0])
    rig = Rig(plan)
    T, Q = rig.run(3.5)
    p_WG = gripper_positions(Q)
    p_plan = np.column_stack([plan.X_WG(t).translation() for t in T])
    error = np.linalg.norm(p_WG - p_plan, axis=0)
    assert np.max(error) < POSITION_TOLERANCE, np.max(error)
    assert np.linalg.norm(p_WG[:, -1] - X1.translation()) < 1e-3
    assert rig.status().state is PlanState.kFinished


def test_switches_plans_on_arrival_and_restarts_an_equal_plan():
    out_and_back = MakeJointSpacePlan([Q0, Q1, Q0], [0, 1, 2])
    again = PlanData.JointSpace(out_and_back.q_traj)  # equal, but a new plan
    # The third plan arrives mid-way through the second, starting where that one will be and
    # with its velocity (a jump in the plan's velocity would be a jerk no arm tracks to 1e-2).
    qdot = again.q_traj.MakeDerivative().value(1.5)
    onwards = PlanData.JointSpace(
        PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
            [0, 1.5], np.column_stack([again.q(1.5), Q2]), qdot, np.zeros((7, 1))
        )
    )
    schedule = [(0.0, out_and_back), (2.5, again), (4.0, onwards)]
    rig = Rig(schedule=schedule)
    T, Q = rig.run(6.0)

    def expected(t):
        if t < 2.5:
            return out_and_back.q(t)
        return again.q(t - 2.5) if t < 4.0 else onwards.q(t - 4.0)

    error = np.max(np.abs(Q - np.column_stack([expected(t) for t in T])), axis=0)
    assert np.max(error) < JOINT_TOLERANCE, np.max(error)
    # Had the equal plan not restarted, the arm would have stayed at Q0 after t = 2.
    at = lambda t: Q[:, np.argmin(np.abs(T - t))]  # noqa: E731
    assert np.max(np.abs(at(3.5) - Q1)) < JOINT_TOLERANCE
    status = rig.status()
    assert status.plan_id == onwards.plan_id and status.state is PlanState.kFinished
    assert abs(status.start_time - 4.0) < 1e-6


def test_with_no_plan_it_holds_the_initial_position():
    rig = Rig()  # plan_data left unconnected
    T, Q = rig.run(2.0)
    q0 = iiwa_initial_position(rig.station.scenario)
    assert np.max(np.abs(Q - q0[:, None])) < HOLD_TOLERANCE
    np.testing.assert_array_equal(rig.command(), q0)  # latched, not drifting
    assert rig.status().state is PlanState.kNoPlan


def test_a_stale_plan_is_rejected_without_moving(caplog):
    stale = MakeJointSpacePlan([Q0 + [0.5, 0, 0, 0, 0, 0, 0], Q1], [0, 2])
    rig = Rig(stale)
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        T, Q = rig.run(1.0)
    assert np.max(np.abs(Q - Q0[:, None])) < HOLD_TOLERANCE
    status = rig.status()
    assert status.state is PlanState.kRejected and status.plan_id == stale.plan_id
    assert all(word in status.message for word in ("stale", "0.500 rad", "joint 1"))
    assert sum("rejected plan" in r.getMessage() for r in caplog.records) == 1  # once, not per step


# --- The runner alone, on fixed inputs (its refusals need no physics) ---------------------------


def run_alone(plan, duration=0.1, q_measured=Q0):
    plant = make_station().plant()
    builder = DiagramBuilder()
    runner = builder.AddSystem(RobotPlanRunner(plant))
    logger = LogVectorOutput(runner.GetOutputPort("iiwa_position_command"), builder, 0.005)
    simulator = Simulator(builder.Build())
    context = runner.GetMyContextFromRoot(simulator.get_context())
    runner.GetInputPort("iiwa_position_measured").FixValue(context, q_measured)
    runner.GetInputPort("iiwa_velocity_estimated").FixValue(context, np.zeros(7))
    runner.GetInputPort("iiwa_torque_external").FixValue(context, np.zeros(7))
    if plan is not None:
        runner.GetInputPort("plan_data").FixValue(context, plan)
    simulator.AdvanceTo(duration)
    status = runner.GetOutputPort("plan_status").Eval(context)
    return status, logger.FindLog(simulator.get_context()).data()


def test_plans_outside_the_limits_or_malformed_are_rejected():
    beyond = Q0.copy()
    beyond[1] = 2.3  # joint 2's limit is 2.0944 rad
    too_fast = Q0 + [1.0, 0, 0, 0, 0, 0, 0]
    steps = PiecewisePolynomial.ZeroOrderHold([0, 1, 2], np.column_stack([Q0, Q1, Q1]))
    X0 = X_WG_start()
    X_away = RigidTransform(X0.rotation(), X0.translation() + [0, 0, 0.05])
    cases = [
        (MakeJointSpacePlan([Q0, beyond], [0, 2]), "joint 2 leaves its limits"),
        (MakeJointSpacePlan([Q0, too_fast], [0, 0.2]), "velocity limit"),
        (PlanData.JointSpace(steps), "velocity limit"),  # a jump mid-plan
        (PiecewisePolynomial.FirstOrderHold([0, 1], np.column_stack([Q0, Q1])), "PlanData"),
        (
            PlanData.TaskSpace(
                PiecewisePolynomial.FirstOrderHold([0, 1], np.zeros((3, 2))),
                PiecewiseQuaternionSlerp([0, 1], [RotationMatrix()] * 2),
                gripper_frame="tool",
            ),
            "frame 'tool'",
        ),
        (MakeTaskSpacePlan([X_away, X0], [0, 1]), "stale or malformed: its first pose is 50.0 mm"),
    ]
    for plan, reason in cases:
        status, commands = run_alone(plan)
        assert status.state is PlanState.kRejected, (reason, status)
        assert reason in status.message, status.message
        assert np.max(np.abs(commands - Q0[:, None])) == 0.0


def test_a_plan_from_where_a_blocked_arm_stands_is_taken_and_a_stale_one_is_not():
    """The arm held still by contact (its measurement fixed) while the command ran 0.3 rad
    ahead of it: a plan from where the arm stands is taken, the command stepping back to it;
    the same plan is refused while the arm moves, and so is one from nowhere near either."""
    ahead = Q0 + [0, 0, 0, 0.3, 0, 0, 0]
    back = Q0 + [0, 0, 0, -0.2, 0, 0, 0]
    pushing = MakeJointSpacePlan([Q0, ahead], [0, 1.0])
    for speed, elsewhere, taken in ((0.0, False, True), (0.3, False, False), (0.0, True, False)):
        start = Q0 + ([0.5, 0, 0, 0, 0, 0, 0] if elsewhere else 0.0)
        retreat = MakeJointSpacePlan([start, back], [0, 1.0])
        plant = make_station().plant()
        builder = DiagramBuilder()
        runner = builder.AddSystem(RobotPlanRunner(plant))
        schedule = builder.AddSystem(PlanSchedule([(0.0, pushing), (1.5, retreat)]))
        builder.Connect(schedule.get_output_port(), runner.GetInputPort("plan_data"))
        simulator = Simulator(builder.Build())
        context = runner.GetMyContextFromRoot(simulator.get_context())
        runner.GetInputPort("iiwa_position_measured").FixValue(context, Q0)
        runner.GetInputPort("iiwa_velocity_estimated").FixValue(context, np.full(7, speed))
        runner.GetInputPort("iiwa_torque_external").FixValue(context, np.zeros(7))
        simulator.AdvanceTo(1.4)
        assert np.allclose(runner.GetOutputPort("iiwa_position_command").Eval(context), ahead)
        simulator.AdvanceTo(3.0)
        status = runner.GetOutputPort("plan_status").Eval(context)
        command = runner.GetOutputPort("iiwa_position_command").Eval(context)
        assert status.plan_id == retreat.plan_id
        if taken:
            assert status.state is PlanState.kFinished
            assert np.allclose(command, back)
        else:
            assert status.state is PlanState.kRejected and "stale" in status.message
            assert np.allclose(command, ahead)  # holding, no jump


def test_the_start_up_position_is_latched_from_the_measurement():
    q_elsewhere = Q0 + 0.05
    status, commands = run_alone(None, q_measured=q_elsewhere)
    assert status.state is PlanState.kNoPlan
    np.testing.assert_array_equal(commands, np.tile(q_elsewhere[:, None], commands.shape[1]))


def test_when_differential_ik_fails_it_holds_without_jumping(caplog):
    """A line 1.5 m out of reach: the arm stretches at its velocity limits until diff IK is
    stuck, then holds."""
    X0 = X_WG_start()
    plan = MakeTaskSpacePlan(
        [X0, RigidTransform(X0.rotation(), X0.translation() + [1.5, 0, 0])], [0, 3.0]
    )
    with caplog.at_level(logging.WARNING, logger="manipulation.planning"):
        status, commands = run_alone(plan, duration=3.5)
    assert status.state is PlanState.kAborted and "differential IK" in status.message
    assert any("aborted plan" in r.getMessage() for r in caplog.records)
    plant = make_station().plant()
    iiwa = plant.GetModelInstanceByName("iiwa")
    v_max = plant.GetVelocitiesFromArray(iiwa, plant.GetVelocityUpperLimits())
    q_max = plant.GetPositionsFromArray(iiwa, plant.GetPositionUpperLimits())
    steps = np.abs(np.diff(commands, axis=1))
    assert np.all(steps <= v_max[:, None] * 0.005 * (1 + 1e-6))
    assert np.all(np.abs(commands) <= q_max[:, None] + 1e-9)
    assert np.all(steps[:, -50:] == 0.0)  # holding at the end
