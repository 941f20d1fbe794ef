# ---
# jupyter:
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
# # Chapter 1: The systems view
#
# A robot that picks objects off a shelf is a large system: cameras, a pose
# estimator, a planner, controllers, an arm and a gripper, all running at once.
# Systems theory offers three ways to keep such a thing understandable:
#
# - **Modularity**: split it into modules that each do one or two jobs, so one
#   module can be swapped for another without touching the rest.
# - **Abstraction**: state exactly what goes into and comes out of each module.
#   In Drake those are a System's typed **input ports** and **output ports**.
# - **Hierarchy**: modules made of modules. A Drake **Diagram** is built from
#   Systems wired port to port, and is itself a System with ports of its own.
#
# A common alternative in robotics is asynchronous message passing (ROS nodes
# talking over topics). It is modular too, but nothing guarantees when, or
# whether, a message arrives, so the same program can do different things on two
# runs. Drake's Systems are evaluated by one simulator from one state: given the
# same inputs, a Diagram produces the same outputs, bit for bit. That is what
# makes it testable, and it is what **model-based design** needs: build the whole
# loop from numerical models, test it cheaply in simulation, and only then put it
# on hardware.
#
# This chapter builds the classic feedback loop of control theory as a Drake
# Diagram, looks at its ports, and measures its step response.

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LinearSystem,
    LogVectorOutput,
)

from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The feedback loop
#
# The goal is for the plant's output $y$ to follow a reference $r$. The
# controller reads the error $e = r - y$ and computes a command $u$ for the
# plant, a model of the actuators, the physics and the sensors:
#
# $$ r \;\to\; \bigoplus \;\xrightarrow{\;e\;}\; \text{controller}
# \;\xrightarrow{\;u\;}\; \text{plant} \;\xrightarrow{\;y\;} \text{(back to } \ominus) $$
#
# Our plant is one robot joint: a rotor of inertia $J$ with viscous friction
# $b$, driven by a torque $u$, whose position $q$ and velocity $v$ are measured:
#
# $$ J\,\dot v = u - b\,v, \qquad \dot q = v. $$

# %% [markdown]
# ## A System of our own: a PD controller
#
# A `LeafSystem` declares its ports in its constructor and says how to compute
# each output from the inputs. Its parameters (the gains) are constructor
# arguments, not ports: they are fixed for the life of the System.
#
# The command is $u = k_p\,(q_r - q) - k_d\,v$. The damping acts on the measured
# velocity rather than on the error's derivative, so a step in the reference
# does not kick the motor.


# %%
class PdController(LeafSystem):
    """Proportional-derivative control of n joints.

    .. pydrake_system::

        name: PdController
        input_ports:
        - reference
        - measured_state
        output_ports:
        - command

    ``reference`` is the desired position q_r (n), ``measured_state`` is
    [q, v] (2n), and ``command`` is the torque u (n).
    """

    def __init__(self, kp, kd):
        super().__init__()
        self._kp = np.asarray(kp, dtype=float)
        self._kd = np.asarray(kd, dtype=float)
        n = len(self._kp)
        self.DeclareVectorInputPort("reference", n)
        self.DeclareVectorInputPort("measured_state", 2 * n)
        self.DeclareVectorOutputPort("command", n, self.CalcCommand)

    def CalcCommand(self, context, output):
        q_r = self.get_input_port(0).Eval(context)
        x = self.get_input_port(1).Eval(context)
        n = len(q_r)
        q, v = x[:n], x[n:]
        output.SetFromVector(self._kp * (q_r - q) - self._kd * v)


# %% [markdown]
# The ports are the System's contract with the rest of the world. Later
# chapters lean on this heavily: an exercise replaces one System of a working
# Diagram with yours, and the grader checks your ports before anything else.

# %%
# NBVAL_CHECK_OUTPUT
controller = PdController(kp=[25.0], kd=[5.0])
print(list_ports(controller))

# %% [markdown]
# ## The plant: a LinearSystem
#
# Drake has the plant already: $\dot x = A x + B u,\; y = C x + D u$ with state
# $x = [q, v]$. We measure the whole state, as the robot's
# `iiwa_state_estimated` port will in the next chapter.

# %%
J, b = 1.0, 0.5  # kg m^2, N m s/rad


def MakeJoint(J=J, b=b):
    A = [[0.0, 1.0], [0.0, -b / J]]
    B = [[0.0], [1.0 / J]]
    return LinearSystem(A, B, C=np.eye(2), D=np.zeros((2, 1)))


# %% [markdown]
# ## A Diagram: wiring the loop
#
# A `DiagramBuilder` adds Systems and connects output ports to input ports. The
# reference is a constant: a step to 1 rad at $t=0$. A logger records the
# joint's output every millisecond. Every System gets a name, so that the
# pictures and the printed tables are the same on every run.


# %%
def MakeFeedbackLoop(kp=25.0, kd=5.0, q_r=1.0):
    builder = DiagramBuilder()
    reference = builder.AddNamedSystem("reference", ConstantVectorSource([q_r]))
    controller = builder.AddNamedSystem("controller", PdController([kp], [kd]))
    joint = builder.AddNamedSystem("joint", MakeJoint())
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    builder.Connect(joint.get_output_port(), controller.GetInputPort("measured_state"))
    builder.Connect(controller.GetOutputPort("command"), joint.get_input_port())
    logger = LogVectorOutput(joint.get_output_port(), builder, publish_period=0.001)
    logger.set_name("logger")
    diagram = builder.Build()
    diagram.set_name("feedback_loop")
    return diagram, logger


diagram, logger = MakeFeedbackLoop()

# %% [markdown]
# Drake draws the Diagram for us. It looks like the block diagram above: the
# loop from `joint` back into `controller` is the feedback.

# %%
show_port_graph(diagram)


# %% [markdown]
# ## Simulating the step response


# %%
def SimulateStep(diagram, logger, duration=5.0):
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    return log.sample_times(), log.data()


t, x = SimulateStep(diagram, logger)
q = x[0]

fig, ax = plt.subplots(figsize=(7, 3.5))
ax.plot(t, q, label="joint position $q$")
ax.axhline(1.0, color="k", linestyle="--", linewidth=1, label="reference $q_r$")
ax.set_xlabel("time (s)")
ax.set_ylabel("position (rad)")
ax.legend()
ax.grid(True)
plt.show()


# %% [markdown]
# Three numbers describe the response: where it ends up, how far it
# overshoots, and when it stays within 2% of the reference for good.
#
# With the PD law the closed loop is a second-order system,
# $J\ddot q + (b + k_d)\dot q + k_p q = k_p q_r$, with natural frequency
# $\omega_n = \sqrt{k_p/J}$ and damping ratio
# $\zeta = (b + k_d)/(2\sqrt{k_p J})$, whose overshoot is
# $e^{-\pi\zeta/\sqrt{1-\zeta^2}}$. The simulation should agree.


# %%
# NBVAL_CHECK_OUTPUT
def StepMetrics(t, q, q_r=1.0, band=0.02):
    outside = np.flatnonzero(np.abs(q - q_r) > band * abs(q_r))
    if len(outside) == 0:
        settling_time = t[0]
    elif outside[-1] + 1 < len(t):
        settling_time = t[outside[-1] + 1]
    else:  # still outside the band when the log ends
        settling_time = np.nan
    return dict(
        final_value=q[-1], overshoot=max(q.max() - q_r, 0.0) / q_r, settling_time=settling_time
    )


kp, kd = 25.0, 5.0
zeta = (b + kd) / (2 * np.sqrt(kp * J))
predicted_overshoot = np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))

for name, value in StepMetrics(t, q).items():
    print(f"{name:>20}: {value:.3f}")
print(f"{'predicted overshoot':>20}: {predicted_overshoot:.3f}")

# %% [markdown]
# ## Determinism
#
# Build and simulate the same Diagram again: the log is identical, not merely
# close. This is why the course's tests compare numbers, and why a chapter can
# print numbers that a test checks.

# %%
# NBVAL_CHECK_OUTPUT
t_again, x_again = SimulateStep(*MakeFeedbackLoop())
print("bit-identical:", np.array_equal(t, t_again) and np.array_equal(x, x_again))

# %% [markdown]
# ## Model-based design: change one System, re-run
#
# Because the loop is a model, trying a design costs a second. Here is the
# same loop with three derivative gains; more damping trades overshoot for a
# slower rise.

# %%
# NBVAL_CHECK_OUTPUT
responses = {}
print(f"{'kd':>5} {'overshoot':>10} {'settling_time':>14}")
for kd in [2.0, 5.0, 10.0]:
    t_kd, x_kd = SimulateStep(*MakeFeedbackLoop(kd=kd))
    responses[kd] = (t_kd, x_kd[0])
    metrics = StepMetrics(t_kd, x_kd[0])
    print(f"{kd:5.1f} {metrics['overshoot']:10.3f} {metrics['settling_time']:14.3f}")

# %%
fig, ax = plt.subplots(figsize=(7, 3.5))
for kd, (t_kd, q_kd) in responses.items():
    ax.plot(t_kd, q_kd, label=f"$k_d = {kd:g}$")
ax.axhline(1.0, color="k", linestyle="--", linewidth=1)
ax.set_xlabel("time (s)")
ax.set_ylabel("position (rad)")
ax.legend()
ax.grid(True)
plt.show()

# %% [markdown]
# ## Tuning by hand: a slider per gain
#
# A design loop this cheap invites playing with it. `ipywidgets` puts sliders
# in the notebook; each time one moves, the loop is rebuilt with the new gain,
# simulated again and the plot redrawn. Drag $k_p$ up and the response gets
# faster and rings more; drag $k_d$ up and it calms down.

# %%
import io

import ipywidgets as widgets
from IPython.display import display

kp_slider = widgets.FloatSlider(value=25.0, min=1.0, max=100.0, step=1.0, description="kp")
kd_slider = widgets.FloatSlider(value=5.0, min=0.0, max=20.0, step=0.5, description="kd")
plot = widgets.Image(format="png")  # the figure, drawn to PNG bytes at every change
readout = widgets.Label()
fig, ax = plt.subplots(figsize=(7, 3.0))
plt.close(fig)  # drawn into the widget only
(line,) = ax.plot([], [])
ax.axhline(1.0, color="k", linestyle="--", linewidth=1)
ax.set(xlabel="time (s)", ylabel="position (rad)", xlim=(0, 5), ylim=(-0.1, 2.0))
ax.grid(True)


def redraw(change=None):
    """Simulates the loop with the sliders' gains and redraws the step response."""
    t_s, x_s = SimulateStep(*MakeFeedbackLoop(kp=kp_slider.value, kd=kd_slider.value))
    metrics = StepMetrics(t_s, x_s[0])
    readout.value = (
        f"overshoot {metrics['overshoot']:.3f}, settling time {metrics['settling_time']:.3f} s"
    )
    line.set_data(t_s, x_s[0])
    ax.set_title(f"$k_p = {kp_slider.value:g}$, $k_d = {kd_slider.value:g}$")
    png = io.BytesIO()
    fig.savefig(png, format="png")
    plot.value = png.getvalue()


kp_slider.observe(redraw, names="value")
kd_slider.observe(redraw, names="value")
redraw()
display(widgets.VBox([kp_slider, kd_slider, readout, plot]))

# %% [markdown]
# Moving a slider from code does what dragging it does (this is how the tests
# check the widget): here $k_d$ goes to 10, and the plotted response is the
# one the table above gave for $k_d = 10$.

# %%
# NBVAL_CHECK_OUTPUT
kd_slider.value = 10.0
print(readout.value)
print("plotted = table's kd = 10:", np.array_equal(line.get_ydata(), responses[10.0][1]))
kd_slider.value = 5.0

# %% [markdown]
# ## Watching it in MeshCat
#
# Plots are one view of a simulation; the other is to watch it. **MeshCat** is
# the 3-D viewer every later chapter uses: a web page (its address is printed
# below; open it in a browser tab) whose scene is a tree of named paths, each
# with a shape and a pose. Here the joint becomes a rotor with an arm, and the
# step response is played as an animation: press **Play** under *Animations*
# in MeshCat's Controls panel.

# %%
from pydrake.geometry import Box, Cylinder, MeshcatAnimation, Rgba
from pydrake.math import RigidTransform, RollPitchYaw

from manipulation.visualization import StartMeshcat

meshcat = StartMeshcat()
meshcat.Delete()
meshcat.SetObject("joint/rotor", Cylinder(0.05, 0.04), Rgba(0.3, 0.3, 0.3, 1))
meshcat.SetObject("joint/arm/link", Box(0.3, 0.03, 0.02), Rgba(0.9, 0.4, 0.1, 1))
meshcat.SetTransform("joint/arm/link", RigidTransform([0.15, 0.0, 0.03]))

frames_per_second = 30
animation = MeshcatAnimation(frames_per_second)
samples = range(0, len(t), 1000 // frames_per_second)  # the log has one sample per ms
for frame, k in enumerate(samples):
    animation.SetTransform(frame, "joint/arm", RigidTransform(RollPitchYaw(0, 0, q[k]), [0, 0, 0]))
meshcat.SetAnimation(animation)

# %% [markdown]
# The scene now holds the two paths, and the animation has a frame for every
# 1/30 s of the five simulated seconds, ending at the step response's final
# angle:

# %%
# NBVAL_CHECK_OUTPUT
print("paths:", meshcat.HasPath("joint/rotor"), meshcat.HasPath("joint/arm/link"))
print(f"{len(samples)} frames; last angle {q[samples[-1]]:.3f} rad")

# %% [markdown]
# ## Exercises
#
# Each exercise is a notebook in `exercises/`: a working diagram with one part
# left for you to write, and a last cell, `self_check`, that grades yours on the
# spot with the autograder's own checks. This chapter's:
#
# - `exercises/systems/pid_controller.ipynb`: a PID controller, its integral as
#   a continuous state, that removes the offset a constant disturbance torque
#   leaves under the PD above;
# - `exercises/systems/velocity_estimator.ipynb`: a discrete-time System that
#   estimates the joint's velocity from its measured position, so that the loop
#   runs without a velocity sensor.
#
# ## What comes next
#
# In the thesis's version of this picture (its figure 2-3) the plant is the
# whole manipulation station, a Diagram with an arm, a gripper and cameras, and
# the controller is a plan runner. Chapter 2 builds that station. Its ports
# have names and types just like `PdController`'s, and every later chapter is
# another System wired to them.
