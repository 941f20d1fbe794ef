# ---
# jupyter:
#   autograder:
#     exercise: systems/pid_controller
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
# # Exercise: a PID controller (the integral as state)
#
# Chapter 1 closed the loop around one joint with a `PdController`,
# $u = k_p\,(q_r - q) - k_d\,v$. Push the joint with a constant torque $d$ (gravity on a
# link, a spring, a cable) and the PD no longer reaches the reference: at rest the motor must
# cancel $d$, and the only term left to do so is $k_p\,(q_r - q)$, so the joint settles at an
# offset of $d / k_p$. A PID adds a term that grows for as long as an error remains, the
# integral of the error:
#
# $$ u = k_p\,(q_r - q) + k_i\,z - k_d\,v, \qquad \dot z = q_r - q, \qquad z(0) = 0. $$
#
# $z$ is the System's **state**: it has a value in the context, and the System says how fast it
# changes (its time derivative); the simulator integrates it. In this exercise you write that
# System and drop it into the chapter's loop in place of the PD.
#
# You write one class, `PidController`, in the cell under **Your System**. Everything else in
# this notebook already works. The last cell, the **self-check**, scores your System with the
# autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it and builds it as `PidController(kp, ki, kd)`, each gain a vector with one
# entry per joint. It checks your ports and your state, then evaluates your System for three
# joints with its own gains on seeded contexts: fresh ones ($z = 0$) and ones whose state it sets
# to an integral of its choosing, each with a reference and a measured state. Finally it drops
# your System, for one joint, into the chapter's loop with a constant disturbance torque, runs
# it twice and compares the joint's motion with the reference run's. The gains, the contexts
# and the loop are drawn for each student.
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | inputs `reference` ($n$) and `measured_state` ($2n$), output `command` ($n$) |
# | `state` | 1 | one continuous state of $n$, the integral, zero in a fresh context; no other state |
# | `command` | 2.5 | the command on the seeded contexts: $k_p\,(q_r - q) + k_i\,z - k_d\,v$ |
# | `derivatives` | 1.5 | the state's derivative on the seeded contexts: $q_r - q$ |
# | `closed_loop` | 3 | the joint's step response under the disturbance, and its steady-state error |
# | `determinism` | 1 | the loop run a second time from a fresh context: the same log, bit for bit |
#
# Your System must be your own: a `LeafSystem` written in this notebook. Drake's
# `PidController`, the course's `MakePidController`, and a System that derives from the
# chapter's `PdController` or holds another System score 0.

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

from autograder import self_check
from manipulation.feedback_loop import MakeJointLoop, MakePidController
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The loop you will drop your System into
#
# The chapter's joint ($J = 1$ kg m², $b = 0.5$ N m s/rad) and its loop, with one more input:
# a constant disturbance torque $d$ added to the command. `MakeJointLoop(controller, q_r,
# disturbance)` builds it around any System with the chapter's controller ports and logs the
# joint's state $[q, v]$ every 10 ms. The controller here is the chapter's PD law, written as
# Drake's `PidController` with $k_i = 0$ (`MakePidController`, behind the chapter's ports).

# %%
kp, ki, kd = 25.0, 20.0, 5.0
q_r, d = 1.0, 5.0  # rad, N m


def step_response(controller, duration=8.0):
    """(t, q) of the joint under `controller`, from rest at q = 0, reference q_r, torque d."""
    diagram, logger = MakeJointLoop(controller, q_r=q_r, disturbance=d)
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    return log.sample_times(), log.data()[0]


pd_diagram, _ = MakeJointLoop(MakePidController([kp], [0.0], [kd]), q_r=q_r, disturbance=d)
show_port_graph(pd_diagram)

# %%
# NBVAL_CHECK_OUTPUT
t, q_pd = step_response(MakePidController([kp], [0.0], [kd]))
print(f"PD: steady-state error {q_r - q_pd[-1]:+.3f} rad (d / kp = {d / kp:.3f} rad)")

# %% [markdown]
# ## Your System
#
# Write `PidController` with the chapter's `PdController` ports and one continuous state:
#
# - **Constructor** `PidController(kp, ki, kd)`: three vectors of $n$ gains (lists or arrays),
#   one entry per joint. Like the PD's gains they are fixed for the life of the System.
# - **Input ports**: `reference`, the desired position $q_r$ ($n$); `measured_state`, the
#   joint state $[q, v]$ ($2n$: all positions, then all velocities).
# - **Output port**: `command`, the torque $u = k_p\,(q_r - q) + k_i\,z - k_d\,v$ ($n$),
#   elementwise per joint.
# - **State**: `self.DeclareContinuousState(n)`, the integral $z$ of the position error; Drake
#   starts it at zero. Read it in a method with
#   `context.get_continuous_state_vector().CopyToVector()`.
# - **Its derivative**: override `DoCalcTimeDerivatives(self, context, derivatives)` and set
#   $\dot z = q_r - q$ with `derivatives.get_mutable_vector().SetFromVector(...)`.
#
# Keep everything that changes in the context: a System's Python attributes are shared by
# every context and every run, so an integral kept in `self` would carry over from one
# simulation to the next.


# %% tags=["exercise"]
class PidController(LeafSystem):
    """Proportional-integral-derivative control of n joints.

    .. pydrake_system::

        name: PidController
        input_ports:
        - reference
        - measured_state
        output_ports:
        - command

    ``reference`` is the desired position q_r (n), ``measured_state`` is [q, v] (2n), and
    ``command`` is the torque u (n). The continuous state z (n) integrates q_r - q.
    """

    def __init__(self, kp, ki, kd):
        super().__init__()
        # BEGIN SOLUTION: keep the gains; declare the input ports reference and measured_state, the continuous state (n) and the output port command
        self._kp = np.asarray(kp, dtype=float)
        self._ki = np.asarray(ki, dtype=float)
        self._kd = np.asarray(kd, dtype=float)
        n = len(self._kp)
        self._reference = self.DeclareVectorInputPort("reference", n)
        self._measured = self.DeclareVectorInputPort("measured_state", 2 * n)
        self.DeclareContinuousState(n)
        self.DeclareVectorOutputPort("command", n, self.CalcCommand)
        # END SOLUTION

    def DoCalcTimeDerivatives(self, context, derivatives):
        # BEGIN SOLUTION: the integral's derivative is the position error q_r - q
        error, _ = self._error_and_velocity(context)
        derivatives.get_mutable_vector().SetFromVector(error)
        # END SOLUTION

    def CalcCommand(self, context, output):
        # BEGIN SOLUTION: u = kp (q_r - q) + ki z - kd v, z the continuous state
        error, v = self._error_and_velocity(context)
        z = context.get_continuous_state_vector().CopyToVector()
        output.SetFromVector(self._kp * error + self._ki * z - self._kd * v)
        # END SOLUTION

    def _error_and_velocity(self, context):
        # BEGIN SOLUTION: (q_r - q, v) from the two input ports
        q_r = self._reference.Eval(context)
        x = self._measured.Eval(context)
        n = len(q_r)
        return q_r - x[:n], x[n:]
        # END SOLUTION


# %% [markdown]
# Your System's ports, as the autograder will compare them:

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(PidController([kp], [ki], [kd])))

# %% [markdown]
# ## Drop it in
#
# The same loop with your PID in place of the PD. The joint should now reach the reference
# despite the torque: where the PD settled $d / k_p$ short, the integral grows until $k_i z$
# cancels $d$. For comparison, the course's PID (Drake's, behind the same ports) with the same
# gains.

# %%
# NBVAL_CHECK_OUTPUT
_, q_mine = step_response(PidController([kp], [ki], [kd]))
_, q_course = step_response(MakePidController([kp], [ki], [kd]))
print(f"your PID: steady-state error {abs(q_r - q_mine[-1]):.4f} rad")
worst = np.max(np.abs(q_mine - q_course))
print(
    "largest difference from the course's PID: "
    f"{'under 0.001 rad' if worst < 1e-3 else f'{worst:.4f} rad'}"
)

# %%
fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(t, q_pd, label="PD")
ax.plot(t, q_course, color="lightgrey", linewidth=4, label="the course's PID")
ax.plot(t, q_mine, label="your PID")
ax.axhline(q_r, color="k", linestyle="--", linewidth=1, label="reference $q_r$")
ax.set_xlabel("time (s)")
ax.set_ylabel("position (rad)")
ax.legend()
ax.grid(True)
plt.show()

# %% [markdown]
# ## Determinism
#
# The chapter's promise: the same Diagram simulated again gives the same log, bit for bit.
# That holds for your System only if everything that changes lives in the context.

# %%
# NBVAL_CHECK_OUTPUT
diagram, logger = MakeJointLoop(PidController([kp], [ki], [kd]), q_r=q_r, disturbance=d)
logs = []
for _ in range(2):
    simulator = Simulator(diagram)
    simulator.AdvanceTo(4.0)
    logs.append(logger.FindLog(simulator.get_context()).data())
print("bit-identical:", np.array_equal(logs[0], logs[1]))

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System and the course's on the grader's own seeded
# contexts and loop (`autograder/inputs/pid_controller.npz`), compared as the autograder
# compares them. The score is the one the autograder will give; a line that is not full marks
# says what differs and, for the mistakes it recognises (no integral term, the integral's sign,
# $+k_d v$, the integral of $k_i e$, the integral kept outside the context), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("systems/pid_controller", PidController)

# %% [markdown]
# ## Going further
#
# - Raise $k_i$ until the loop oscillates. The closed loop is
#   $J\dddot q + (b + k_d)\ddot q + k_p\dot q + k_i q = \dots$; by the Routh criterion it is
#   stable while $(b + k_d)\,k_p > J\,k_i$. Does the simulation agree?
# - Give the motor a torque limit (Drake's `Saturation` between the controller and the
#   joint) and step the reference far: the integral keeps growing while the motor is saturated
#   and the joint overshoots ("wind-up"). Stop integrating while the command saturates.
