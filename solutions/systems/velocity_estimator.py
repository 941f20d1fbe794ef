# ---
# jupyter:
#   autograder:
#     exercise: systems/velocity_estimator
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
# # Exercise: a discrete-time velocity estimator
#
# Chapter 1's plant measured the joint's whole state $[q, v]$. A real joint has an encoder: it
# measures the position, sampled by the controller's clock every $h$ seconds, and the velocity
# the PD damps with must be estimated from it. The simplest estimate is the finite difference
# of two samples, $d_k = (q_k - q_{k-1}) / h$; it amplifies the encoder's noise by $1/h$, so it
# is smoothed by a first-order low-pass filter of time constant $\tau$ ($\tau \dot v + v = d$),
# which, stepped once per sample, reads
#
# $$ v_k = v_{k-1} + \alpha\,(d_k - v_{k-1}), \qquad \alpha = \frac{h}{\tau + h}. $$
#
# This is a **discrete-time** System: its state changes only at its periodic updates, and its
# output is that state, held between them. In this exercise you write it and put it between
# the joint's position and the chapter's PD.
#
# You write one class, `VelocityEstimator`, in the cell under **Your System**. Everything else
# in this notebook already works. The last cell, the **self-check**, scores your System with
# the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it and builds it as `VelocityEstimator(n, h, tau)`. It checks your ports,
# that the output has no direct feedthrough from the input, and your update's period; then it
# feeds your System, for two joints, seeded noisy sinusoids sampled every $h$ (each signal with
# its own $h$ and $\tau$) and reads your velocity half-way between updates; finally it runs the
# chapter's loop, from a seeded start, with the PD's velocity taken from your estimator. The
# signals and the loop are drawn for each student.
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | input `position` ($n$), output `velocity` ($n$) |
# | `feedthrough` | 1 | the velocity is the discrete state: no direct feedthrough from `position` |
# | `period` | 1 | one periodic discrete update, every $h$ from $t = 0$ |
# | `start` | 1.5 | the first $3\tau$ of each signal: the first update starts from the first position |
# | `signals` | 2.5 | the velocity on the rest of the signals, against the reference's |
# | `closed_loop` | 3 | the joint in the chapter's loop with your estimator, against the reference run |
#
# Your System must be your own: a `LeafSystem` written in this notebook, which does not use the
# course's `VelocityEstimator` (`manipulation.feedback_loop`; a System that wraps it or
# derives from it scores 0).

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from autograder import self_check
from manipulation.feedback_loop import MakeJointLoop, MakePidController
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The loop you will drop your System into
#
# The chapter's joint and PD ($k_p = 25$, $k_d = 5$), written as Drake's `PidController` with
# $k_i = 0$ behind the chapter's ports (`MakePidController`). `MakeJointLoop(controller,
# q_r, estimator=...)` measures only the joint's position, feeds it to the estimator, and gives
# the PD $[q, \hat v]$. Without an estimator the PD gets the true velocity: that run is the one
# to match.

# %%
kp, kd, q_r = 25.0, 5.0, 1.0
h, tau = 0.005, 0.02  # s


def step_response(estimator=None, duration=3.0):
    """(t, q) of the joint from rest at q = 0, the PD's velocity from `estimator` (or true)."""
    diagram, logger = MakeJointLoop(
        MakePidController([kp], [0.0], [kd]), q_r=q_r, estimator=estimator
    )
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    return log.sample_times(), log.data()[0]


t, q_true = step_response()

# %% [markdown]
# ## Your System
#
# Write `VelocityEstimator`:
#
# - **Constructor** `VelocityEstimator(n, h, tau)`: $n$ joints, the update period $h$ and the
#   filter's time constant $\tau$ (s).
# - **Input port** `position`, $q$ ($n$); **output port** `velocity`, $\hat v$ ($n$).
# - **State**: a discrete state holding the last sampled position and the estimate, e.g. one
#   group of $2n$, $[q_{k-1}, v_{k-1}]$ (`self.DeclareDiscreteState(2 * n)`).
# - **Every $h$ from $t = 0$** (`self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, update)`):
#   sample $q$, take $d = (q - q_{k-1}) / h$, filter it, and store the new position and
#   estimate. In `update(self, context, discrete_state)`, read the state with
#   `context.get_discrete_state(0).value()` and write it with
#   `discrete_state.get_mutable_vector(0).SetFromVector(...)`.
# - **The first sample**: before the first update the last position must be the first
#   position, so that the first estimate is zero and not $q / h$: set it in an initialization
#   event (`self.DeclareInitializationDiscreteUpdateEvent(...)`, the same signature), with
#   $v = 0$.
# - **Output**: the estimate in the state, never computed from the current input: the output
#   must not depend on `position` directly (no direct feedthrough). With a group of its own,
#   `self.DeclareStateOutputPort("velocity", index)` outputs it; with one group
#   $[q_{k-1}, v_{k-1}]$, declare a vector output port whose method copies the second half, and
#   tell Drake it reads the discrete state only, `prerequisites_of_calc={self.xd_ticket()}`
#   (otherwise Drake assumes an output may depend on every input).


# %% tags=["exercise"]
class VelocityEstimator(LeafSystem):
    """Estimates the velocity of n joints from their sampled positions.

    .. pydrake_system::

        name: VelocityEstimator
        input_ports:
        - position
        output_ports:
        - velocity

    Every h seconds, the finite difference of the last two positions through a first-order
    low-pass filter of time constant tau; ``velocity`` is the estimate, held between updates.
    """

    def __init__(self, n, h, tau):
        super().__init__()
        # BEGIN SOLUTION: declare the input port position, the discrete state [q_prev, v], the initialization and periodic (h) updates, and the output port velocity
        self._n, self._h = n, h
        self._alpha = h / (tau + h)
        self._q = self.DeclareVectorInputPort("position", n)
        self._state = self.DeclareDiscreteState(2 * n)  # [the last position, the estimate]
        self.DeclareInitializationDiscreteUpdateEvent(self.Initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self.Update)
        self.DeclareVectorOutputPort(
            "velocity", n, self.CalcVelocity, prerequisites_of_calc={self.xd_ticket()}
        )
        # END SOLUTION

    def Initialize(self, context, discrete_state):
        # BEGIN SOLUTION: the last position is the first position; the estimate zero
        first = self._q.Eval(context)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            np.concatenate([first, np.zeros(self._n)])
        )
        # END SOLUTION

    def Update(self, context, discrete_state):
        # BEGIN SOLUTION: the finite difference (q - q_prev) / h through the low-pass filter
        previous = context.get_discrete_state(self._state).value()
        q_prev, v_prev = previous[: self._n], previous[self._n :]
        q = self._q.Eval(context)
        difference = (q - q_prev) / self._h
        estimate = v_prev + self._alpha * (difference - v_prev)
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([q, estimate]))
        # END SOLUTION

    def CalcVelocity(self, context, output):
        # BEGIN SOLUTION: the estimate held in the state
        output.SetFromVector(context.get_discrete_state(self._state).value()[self._n :])
        # END SOLUTION


# %% [markdown]
# Your System's ports, and whether its output depends directly on its input (it must not):

# %%
# NBVAL_CHECK_OUTPUT
estimator = VelocityEstimator(1, h, tau)
print(list_ports(estimator))
print("direct feedthrough:", estimator.HasDirectFeedthrough(0, 0))

# %% [markdown]
# ## On its own: a noisy sinusoid
#
# An encoder's reading of $q(t) = \sin(2\pi t)$ with 0.5 mrad of noise, sampled every $h$, fed
# to your estimator; its output against the true velocity $2\pi \cos(2\pi t)$. The raw finite
# difference would jump by $\pm 0.1$ rad/s from one sample to the next; the filter smooths that
# out, at the price of a lag of about $\tau$.

# %%
rng = np.random.default_rng(0)
samples = np.arange(0.0, 2.0, h)
readings = np.sin(2 * np.pi * samples) + 5e-4 * rng.standard_normal(samples.size)
builder = DiagramBuilder()
encoder = builder.AddNamedSystem(
    "encoder",
    TrajectorySource(PiecewisePolynomial.ZeroOrderHold(samples - h / 2, readings[None, :])),
)
mine = builder.AddNamedSystem("velocity_estimator", VelocityEstimator(1, h, tau))
builder.Connect(encoder.get_output_port(), mine.GetInputPort("position"))
velocity_log = LogVectorOutput(mine.GetOutputPort("velocity"), builder, publish_period=h / 2)
simulator = Simulator(builder.Build())
simulator.AdvanceTo(samples[-1])
log = velocity_log.FindLog(simulator.get_context())

fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(log.sample_times(), 2 * np.pi * np.cos(2 * np.pi * log.sample_times()), "k--", label="true")
ax.step(log.sample_times(), log.data()[0], where="post", label="your estimate")
ax.set_xlabel("time (s)")
ax.set_ylabel("velocity (rad/s)")
ax.legend()
ax.grid(True)
plt.show()

# %% [markdown]
# ## Drop it in
#
# The chapter's step response with the PD's velocity from your estimator. With $h$ and $\tau$
# small against the loop's own time scale (a few tenths of a second) it is close to the run with
# the true velocity.

# %%
diagram, _ = MakeJointLoop(
    MakePidController([kp], [0.0], [kd]), q_r=q_r, estimator=VelocityEstimator(1, h, tau)
)
show_port_graph(diagram)

# %%
# NBVAL_CHECK_OUTPUT
_, q_estimated = step_response(VelocityEstimator(1, h, tau))
worst = np.max(np.abs(q_estimated - q_true))
print(f"largest difference from the run with the true velocity: {worst:.2f} rad")
print(f"final position: {q_estimated[-1]:.3f} rad")

# %%
fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(t, q_true, label="true velocity")
ax.plot(t, q_estimated, label="your estimate")
ax.axhline(q_r, color="k", linestyle="--", linewidth=1, label="reference $q_r$")
ax.set_xlabel("time (s)")
ax.set_ylabel("position (rad)")
ax.legend()
ax.grid(True)
plt.show()

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System and the course's on the grader's own seeded
# signals and loop (`autograder/inputs/velocity_estimator.npz`), compared as the autograder
# compares them. The score is the one the autograder will give; a line that is not full marks
# says what differs and, for the mistakes it recognises (no division by $h$, the filter's
# coefficient inverted, the first sample not initialised, the velocity computed in the output),
# which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("systems/velocity_estimator", VelocityEstimator)

# %% [markdown]
# ## Going further
#
# - Raise $\tau$ until the loop overshoots more than with the true velocity, then until it
#   oscillates: the filter's lag is a delay inside the loop, and the PD's damping arrives late.
# - Quantise the encoder (round $q$ to $2\pi / 4096$ rad) and compare the finite difference
#   with and without the filter. What $\tau$ does a 1 kHz loop need for a 12-bit encoder?
