# ---
# jupyter:
#   autograder:
#     exercise: planning/plan_runner
#   jupytext:
#     formats: ipynb,py:percent
#     notebook_metadata_filter: autograder,-jupytext.text_representation.jupytext_version
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Exercise: following joint-space plans (the RobotPlanRunner)
#
# Chapter 4 moved the arm with plans: a `PlanData` holds a joint-space plan $q(t)$ (a 7-d
# `PiecewisePolynomial` of the iiwa's joint angles), and a `RobotPlanRunner` between the
# behaviour tree and the station turns one plan at a time into the iiwa's position command
# (thesis section 5.2.1, fig. 5-4). In this exercise you write the joint-space part of that runner
# yourself and drop it into the same diagram, in place of the course's.
#
# You write one class, `RobotPlanRunner`, in the cell under **Your System**. Everything else in
# this notebook already works. The last cell, the **self-check**, scores your System with the
# autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it and builds it as `RobotPlanRunner(plant, control_period=0.005)`. It checks
# your ports against the contract table's, then runs three seeded scenarios (the plans are stored
# inputs, the same for everyone):
#
# - your runner **on its own**, with a constant measured position: one plan arriving at
#   t = 0.5 s; then three plans in a row, the second arriving while the first still runs, the third
#   after the second has ended. Your command is sampled every 10 ms, half-way between control
#   updates, and compared with the course's runner's;
# - your runner **in the station** (simulated, cameras off), driving the arm along a plan that
#   arrives at t = 0.3 s: the measured joints are compared with the course's runner's run.
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | `plan_data`, `iiwa_position_measured`, `iiwa_velocity_estimated`, `iiwa_torque_external`; `iiwa_position_command`, `iiwa_torque_command` |
# | `before_plan` | 1 | before any plan: hold the position measured at the start |
# | `follows` | 2.5 | a plan from the moment it arrives: $q(t - t_{start})$, within 0.01 rad |
# | `holds_last` | 1.5 | after a plan's end: hold its last position |
# | `new_plans` | 1.5 | a new plan replaces the running one at once; a later plan starts at its own arrival |
# | `closed_loop` | 2.5 | the arm in the station, along the plan, as with the course's runner |
#
# A sample within 0.01 rad of the reference on every joint counts fully, within 0.05 rad half.
# Your System must be your own: a `LeafSystem` written in this notebook, which does not use the
# course's `RobotPlanRunner` (a System that wraps it or derives from it scores 0).

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from autograder import self_check
from manipulation.planning import MakeJointSpacePlan, PlanData, PlanType
from manipulation.planning import plan_runner as course
from manipulation.station import DEFAULT_IIWA_POSITION, LoadScenario, MakeManipulationStation
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The diagram you will drop your System into
#
# The station's arm takes a position command `iiwa_position` and a feed-forward torque
# `iiwa_feedforward_torque` (its driver compensates gravity, so zero is right), and reports
# `iiwa_position_measured`, `iiwa_velocity_estimated` and `iiwa_torque_external`. The runner sits
# between whoever plans (in chapter 4, the behaviour tree) and those ports. Here a small
# `PlanSchedule` stands in for the planner: it puts each plan of a list on `plan_data` at its
# time, and `PlanData.NoPlan()` before the first.
#
# A plan's own time is relative: `plan.q(0)` is its start, `plan.q(plan.duration())` its end,
# and `plan.q(t)` clamps t to that range. The runner decides when a plan starts: at the update
# where it first sees the plan's `plan_id`.


# %%
class PlanSchedule(LeafSystem):
    """Outputs on `plan_data` the last plan of `schedule` [(time, PlanData), ...] whose time
    has come, and PlanData.NoPlan() before the first."""

    def __init__(self, schedule):
        super().__init__()
        self._schedule = sorted(schedule, key=lambda entry: entry[0])
        self._none = PlanData.NoPlan()
        self.DeclareAbstractOutputPort(
            "plan_data",
            lambda: AbstractValue.Make(PlanData.NoPlan()),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output):
        plan = self._none
        for t, p in self._schedule:
            if context.get_time() >= t - 1e-9:
                plan = p
        output.set_value(plan)


scenario = LoadScenario(data={"setup": "cabinet", "cameras": [], "manipulands": []})
q0 = np.array(DEFAULT_IIWA_POSITION["cabinet"])
q1 = q0 + [0.4, -0.3, 0.3, 0.4, -0.3, 0.3, 0.5]
q2 = q0 + [-0.3, 0.2, -0.2, 0.2, 0.3, -0.3, -0.4]
# A plan q0 -> q1 -> q0 at t = 0.3 s; at t = 2.0 s, while it runs, a new one from where the arm
# is then to q2.
first = MakeJointSpacePlan([q0, q1, q0], [0.0, 1.5, 3.0])
second = MakeJointSpacePlan([first.q(1.7), q2], [0.0, 1.5])
plans = [(0.3, first), (2.0, second)]


def build(make_runner, plans):
    """The station driven by `make_runner(plant)` along `plans`, with the measured joints and
    the runner's command logged every 10 ms."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeManipulationStation(scenario))
    runner = builder.AddNamedSystem("plan_runner", make_runner(station.plant()))
    schedule = builder.AddNamedSystem("plans", PlanSchedule(plans))
    builder.Connect(schedule.get_output_port(), runner.GetInputPort("plan_data"))
    for name in ("iiwa_position_measured", "iiwa_velocity_estimated", "iiwa_torque_external"):
        builder.Connect(station.GetOutputPort(name), runner.GetInputPort(name))
    builder.Connect(
        runner.GetOutputPort("iiwa_position_command"), station.GetInputPort("iiwa_position")
    )
    builder.Connect(
        runner.GetOutputPort("iiwa_torque_command"), station.GetInputPort("iiwa_feedforward_torque")
    )
    for name, value in (("wsg_position", [0.1]), ("wsg_force_limit", [40.0])):
        source = builder.AddNamedSystem(name, ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station.GetInputPort(name))
    measured = LogVectorOutput(station.GetOutputPort("iiwa_position_measured"), builder, 0.01)
    command = LogVectorOutput(runner.GetOutputPort("iiwa_position_command"), builder, 0.01)
    return builder.Build(), measured, command


def run(diagram, loggers, duration):
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    logs = [logger.FindLog(simulator.get_context()) for logger in loggers]
    return logs[0].sample_times(), [log.data() for log in logs]


courses_diagram, *courses_loggers = build(course.RobotPlanRunner, plans)
show_port_graph(courses_diagram)

# %%
t, (measured, command) = run(courses_diagram, courses_loggers, 4.0)
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5), sharey=True)
for ax, data, title in ((axes[0], command, "command"), (axes[1], measured, "measured")):
    ax.plot(t, data.T)
    for when, _ in plans:
        ax.axvline(when, color="grey", linestyle=":")
    ax.set_title(f"the course's runner: {title}")
    ax.set_xlabel("t (s)")
axes[0].set_ylabel("joint angle (rad)")
plt.show()


# %% [markdown]
# ## Your System
#
# Write `RobotPlanRunner` as a drop-in replacement for the course's, for joint-space plans:
#
# - **Constructor** `RobotPlanRunner(plant, control_period=0.005)`: `plant` is the station's
#   `MultibodyPlant` (you need not use it), `control_period` the time between updates (s).
# - **Input ports**: `plan_data` (abstract, a `PlanData`: declare it with
#   `self.DeclareAbstractInputPort("plan_data", AbstractValue.Make(PlanData.NoPlan()))`),
#   `iiwa_position_measured`, `iiwa_velocity_estimated` and `iiwa_torque_external` (vectors of 7).
# - **Output ports**: `iiwa_position_command` (7, rad) and `iiwa_torque_command` (7, N m: zeros,
#   given below).
# - **State**: the command (discrete state, `self.DeclareDiscreteState(7)`; output it with
#   `self.DeclareStateOutputPort(name, index)`), and what the runner is doing (abstract state,
#   `self.DeclareAbstractState(AbstractValue.Make(...))`): the plan being followed, the time it
#   started, the `plan_id` last read.
# - **Initialization** (`self.DeclareInitializationUnrestrictedUpdateEvent(...)`): the command is
#   the measured position, so that the arm holds still before any plan.
# - **Every control period** (`self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, ...)`):
#   read `plan_data`; a value with a `plan_id` you have not seen is a new plan, which starts now
#   (`context.get_time()`), even while another runs (a `NoPlan()` stops the arm where it is).
#   While a plan runs, the command is `plan.q(t - t_start)`; after its end (`plan.duration()`),
#   the command holds its last position.
#
# In an unrestricted update, `state.get_mutable_discrete_state(index).set_value(q)` sets the
# command and `state.get_mutable_abstract_state(index).set_value(x)` the abstract state;
# `context.get_abstract_state(index).get_value()` reads the latter.


# %% tags=["exercise"]
class RobotPlanRunner(LeafSystem):
    """Follows joint-space plans (PlanData) on the iiwa.

    .. pydrake_system::

        name: RobotPlanRunner
        input_ports:
        - plan_data
        - iiwa_position_measured
        - iiwa_velocity_estimated
        - iiwa_torque_external
        output_ports:
        - iiwa_position_command
        - iiwa_torque_command
    """

    def __init__(self, plant, control_period=0.005):
        super().__init__()
        self._period = control_period
        # BEGIN SOLUTION: declare the four input ports, the state (the command; the plan being run, when it started, the last plan_id read), the two output ports, an initialization event and the periodic update
        self._plan_data = self.DeclareAbstractInputPort(
            "plan_data", AbstractValue.Make(PlanData.NoPlan())
        )
        self._q_measured = self.DeclareVectorInputPort("iiwa_position_measured", 7)
        self.DeclareVectorInputPort("iiwa_velocity_estimated", 7)
        self.DeclareVectorInputPort("iiwa_torque_external", 7)
        self._q_command = self.DeclareDiscreteState(7)
        # (the plan being followed or None, the time it started, the plan_id last read)
        self._run = self.DeclareAbstractState(AbstractValue.Make((None, 0.0, None)))
        self.DeclareStateOutputPort("iiwa_position_command", self._q_command)
        self.DeclareVectorOutputPort("iiwa_torque_command", 7, self.CalcTorqueCommand)
        self.DeclareInitializationUnrestrictedUpdateEvent(self.Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(control_period, 0.0, self.Update)
        # END SOLUTION

    def CalcTorqueCommand(self, context, output):
        # The station's driver compensates gravity: no feed-forward torque.
        output.SetFromVector(np.zeros(7))

    def Initialize(self, context, state):
        # BEGIN SOLUTION: the command is the measured position until a plan arrives
        q = self._q_measured.Eval(context)
        state.get_mutable_discrete_state(self._q_command).set_value(q)
        # END SOLUTION

    def Update(self, context, state):
        # BEGIN SOLUTION: start a new plan (a new plan_id) now; follow the running plan at its own time; hold its last position after its end
        t = context.get_time()
        plan, start, last_id = context.get_abstract_state(self._run).get_value()
        value = self._plan_data.Eval(context)
        if value.plan_id != last_id:
            # A new value: a joint-space plan starts now; anything else stops the arm here.
            plan = value if value.plan_type == PlanType.kJointSpace else None
            start, last_id = t, value.plan_id
            state.get_mutable_abstract_state(self._run).set_value((plan, start, last_id))
        if plan is not None:
            t_plan = t - start
            if t_plan <= plan.duration():
                q = plan.q(t_plan)
            else:
                q = plan.q(plan.duration())  # the plan is over: hold its last position
            state.get_mutable_discrete_state(self._q_command).set_value(q)
        # END SOLUTION


# %% [markdown]
# Your System's ports, as the autograder will compare them with the contract table's:

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(RobotPlanRunner(MakeManipulationStation(scenario).plant())))

# %% [markdown]
# ## On its own
#
# Your runner and the course's side by side, each alone: the measured position is held constant
# at a pose that is not the plant's default, and one plan arrives at t = 0.5 s. Before it, the
# command must stay where the arm is; from 0.5 s it follows the plan (from its own start, not
# from the plan's value at 0.5 s); after the plan's end, at 2.5 s, it holds the last position.

# %%
q_measured = q0 + [0.1, -0.1, 0.1, 0.1, -0.1, 0.1, 0.1]
alone_plan = MakeJointSpacePlan([q_measured, q1, q2], [0.0, 1.0, 2.0])


def alone(make_runner, duration=3.5):
    builder = DiagramBuilder()
    plant = MakeManipulationStation(scenario).plant()
    runner = builder.AddSystem(make_runner(plant))
    schedule = builder.AddSystem(PlanSchedule([(0.5, alone_plan)]))
    builder.Connect(schedule.get_output_port(), runner.GetInputPort("plan_data"))
    for name, value in (
        ("iiwa_position_measured", q_measured),
        ("iiwa_velocity_estimated", np.zeros(7)),
        ("iiwa_torque_external", np.zeros(7)),
    ):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), runner.GetInputPort(name))
    logger = LogVectorOutput(runner.GetOutputPort("iiwa_position_command"), builder, 0.01)
    t, (command,) = run(builder.Build(), [logger], duration)
    return t, command


t, mine = alone(RobotPlanRunner)
_, courses = alone(course.RobotPlanRunner)

# %%
# NBVAL_CHECK_OUTPUT
worst = np.max(np.abs(mine - courses))
print(
    f"largest difference from the course's runner: "
    f"{'under 0.01 rad' if worst < 0.01 else f'{worst:.3f} rad'}"
)

# %%
fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(t, courses.T, color="lightgrey", linewidth=4)
ax.plot(t, mine.T)
ax.axvline(0.5, color="grey", linestyle=":")
ax.axvline(0.5 + alone_plan.duration(), color="grey", linestyle=":")
ax.set_xlabel("t (s)")
ax.set_ylabel("command (rad)")
ax.set_title("your command (colours) over the course's (grey)")
plt.show()

# %% [markdown]
# ## Drop it in
#
# The station of the first diagram with your runner in place of the course's, along the same two
# plans. The measured joints should be those of the course's run, within a few milliradians.

# %%
# NBVAL_CHECK_OUTPUT
my_diagram, *my_loggers = build(RobotPlanRunner, plans)
t, (my_measured, _) = run(my_diagram, my_loggers, 4.0)
worst = np.max(np.abs(my_measured - measured))
print(
    f"measured joints, largest difference from the course's run: "
    f"{'under 0.01 rad' if worst < 0.01 else f'{worst:.3f} rad'}"
)
print(
    f"final position, largest joint error from the second plan's end: "
    f"{'under 0.01 rad' if np.max(np.abs(my_measured[:, -1] - q2)) < 0.01 else 'over 0.01 rad'}"
)

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System and the course's on the grader's own seeded
# plans (`autograder/inputs/plan_runner.npz`), compared as the autograder compares them. The score
# is the one the autograder will give; a line that is not full marks says what differs and, for
# the mistakes it recognises (the plan at the simulation's time instead of its own, the measured
# position or the plan's start after its end, zeros or the plant's default before any plan, a new
# plan that waits for the old one to end), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("planning/plan_runner", RobotPlanRunner)

# %% [markdown]
# ## Going further
#
# - The course's runner refuses plans it should not follow: one that starts more than 0.1 rad
#   from the current command, leaves the joint limits, or moves a joint faster than its velocity
#   limit (`manipulation/planning/plan_runner.py`, `_Check`). Add those checks to yours. What does
#   your runner do, without them, with a plan that starts 1 rad from where the arm is?
# - Task-space plans (`MakeTaskSpacePlan`) give the gripper's pose $X_{WG}(t)$ instead of $q(t)$.
#   Follow one with Drake's differential inverse kinematics (`DoDifferentialInverseKinematics`),
#   integrating the joint velocity it returns into the command, as the course's runner does.
