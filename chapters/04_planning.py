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
# # Chapter 4: Planning and control
#
# The perception chapter found the soup can; now the robot has to put it on a
# shelf of the cabinet, the **stowing task** of 6.881 (thesis chapter 5). That
# takes decisions at two levels:
#
# - **Motion.** Where must the arm's seven joints be for the gripper to hold the
#   can (inverse kinematics), and how does the arm get there (a *plan*: joint
#   angles, or a gripper pose, as functions of time)? A `RobotPlanRunner` turns
#   one plan at a time into the iiwa's commands (thesis 5.2.1).
# - **Tasks.** In which order to open a door, pick, and place, and what to do when
#   the world does not behave. The course's answer is a **behaviour tree**
#   (thesis 5.1.1, fig. 5-1), ticked by a `BehaviorTree` System that sends plans
#   to the runner (thesis 5.2.2). We compare it with a STRIPS planner's
#   feed-forward plan and with a tree grown by PA-BT (fig. 5-3).
#
# Everything runs on the simulated station of chapter 2, with the objects'
# true poses standing in for perception (thesis fig. 6-3), so that planning can
# be studied on its own. Notation is monogram: $X_{WG}$ is the pose of the
# gripper frame $G$ (the WSG's `body`) in the world $W$, $p_{WO}$ the position of
# an object $O$, $q$ the iiwa's joint angles.

# %%
import logging
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import py_trees
from IPython.display import SVG, Markdown, display
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput
from tqdm.auto import tqdm

from manipulation.integration import BuildGroundTruthPlanningDiagram
from manipulation.planning import (
    MakeFeedForwardStowingTree,
    MakeJointSpacePlan,
    MakePaBtStowingTree,
    MakeStowingTree,
    MakeTaskSpacePlan,
    PlanData,
    RobotModel,
    RobotPlanRunner,
    SolveGraspIK,
    SolvePickIK,
    SymbolicWorld,
    feed_forward_tree,
    grasp_candidates,
    grow_tree,
    load_pddl,
    solve,
    tick_tree,
)
from manipulation.planning.stowing import SOUP
from manipulation.planning.strips import STOWING_DOMAIN, STOWING_PROBLEM, Literal
from manipulation.station import LoadScenario, MakeManipulationStation, iiwa_initial_position
from manipulation.tasks import KnockOut, run_stowing
from manipulation.tasks.stowing import stowing_scenario
from manipulation.visualization import StartMeshcat, show_port_graph

SHORT = os.environ.get("MANIPULATION_SHORT") == "1"  # the tests run the chapter short
# How many seeds the last section's experiment runs, each with four trees (a run is 10-30 s;
# see there for the time five seeds took here). Fewer for a quicker look; the tests run one.
NUM_SEEDS = 1 if SHORT else 5
output_dir = Path.cwd().parent / "output"  # this notebook runs in chapters/
output_dir.mkdir(exist_ok=True)

# %% [markdown]
# One MeshCat for the chapter; open its URL in a tab and keep it open.

# %%
meshcat = StartMeshcat()

# %% [markdown]
# ## 1. Plans: `PlanData`
#
# A plan (thesis 5.2) is one of two things:
#
# - a **joint-space plan**: $q(t)$, the iiwa's 7 joint angles as a Drake
#   `PiecewisePolynomial` (a list of polynomials, one per time segment);
# - a **task-space plan**: the gripper pose $X_{WG}(t)$, as a 3-d
#   `PiecewisePolynomial` for its position $p_{WG}(t)$ and a
#   `PiecewiseQuaternionSlerp` for its orientation $R_{WG}(t)$ (quaternions at the
#   knots, spherically interpolated between them).
#
# `MakeJointSpacePlan` and `MakeTaskSpacePlan` build them through knots at given
# times, cubic with zero velocity at both ends. The arm starts at the cabinet
# scenario's home configuration $q_0$ (for now with the objects taken off the
# table, so that it can swing freely); the task-space plan starts where the
# joint-space plan ends, moves the gripper 15 cm sideways and 10 cm up while
# turning it half a radian about the world's vertical, and comes back.

# %%
scenario = stowing_scenario()  # the cabinet scenario (objects on the table), no cameras
# For sections 1 and 2 the table is cleared, so that the arm can swing freely.
free_scenario = LoadScenario(data={"setup": "cabinet", "cameras": []})
plant = MakeManipulationStation(free_scenario).plant()
iiwa = plant.GetModelInstanceByName("iiwa")
G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
fk_context = plant.CreateDefaultContext()


def X_WG_at(q):
    """Forward kinematics: the gripper pose at arm configuration q."""
    plant.SetPositions(fk_context, iiwa, q)
    return G.CalcPoseInWorld(fk_context)


q0 = iiwa_initial_position(scenario)
q1 = q0 + [0.4, -0.3, 0.3, 0.4, -0.3, 0.3, 0.5]
q2 = q0 + [-0.3, 0.2, -0.2, 0.2, 0.3, -0.3, -0.4]
joint_plan = MakeJointSpacePlan([q0, q1, q2], times=[0.0, 1.5, 3.0])

X_WG_start = X_WG_at(q2)
X_WG_turned = RigidTransform(
    RotationMatrix.MakeZRotation(0.5) @ X_WG_start.rotation(),
    X_WG_start.translation() + [0.0, 0.15, 0.10],
)
task_plan = MakeTaskSpacePlan([X_WG_start, X_WG_turned, X_WG_start], times=[0.0, 2.0, 4.0])

# %%
# NBVAL_CHECK_OUTPUT
print(joint_plan.plan_type, f"{joint_plan.duration():g} s")
print(
    "  q_traj:",
    type(joint_plan.q_traj).__name__,
    f"{joint_plan.q_traj.rows()}-d,",
    joint_plan.q_traj.get_number_of_segments(),
    "segments",
)
print(task_plan.plan_type, f"{task_plan.duration():g} s")
print(
    "  p_traj:",
    type(task_plan.p_traj).__name__,
    f"{task_plan.p_traj.rows()}-d;",
    "R_traj:",
    type(task_plan.R_traj).__name__,
)
print("  tracks frame", f"'{task_plan.gripper_frame}' of '{task_plan.gripper_model_instance}'")

# %% [markdown]
# The two plans, sampled: on the left the seven joint angles of the joint-space
# plan (dots at the knots $q_0, q_1, q_2$), on the right the gripper position
# $p_{WG}(t)$ of the task-space plan and the angle its orientation has turned
# from the start. The joint angles and the position are cubic splines, at rest at
# both ends; the orientation is slerped, so it turns at a constant rate between
# two knots, and its rate jumps at a knot (here at 2 s).

# %%
t = np.linspace(0.0, joint_plan.duration(), 200)
Q = joint_plan.q_traj.vector_values(t)
s = np.linspace(0.0, task_plan.duration(), 200)
P = np.column_stack([task_plan.X_WG(si).translation() for si in s])
turned = [
    (X_WG_start.rotation().inverse() @ task_plan.X_WG(si).rotation()).ToAngleAxis().angle()
    for si in s
]

fig, (ax_q, ax_p) = plt.subplots(1, 2, figsize=(12, 3.8))
for i in range(7):
    (line,) = ax_q.plot(t, Q[i], label=f"joint {i + 1}")
    ax_q.plot([0.0, 1.5, 3.0], [q0[i], q1[i], q2[i]], "o", color=line.get_color())
ax_q.set(xlabel="time (s)", ylabel="q (rad)", title="joint-space plan q(t)")
ax_q.legend(fontsize=7, ncol=2)
for i, axis in enumerate("xyz"):
    ax_p.plot(s, P[i], label=f"$p_{{WG}}$ {axis} (m)")
ax_p.plot(s, turned, "k--", label="turned from start (rad)")
ax_p.set(xlabel="time (s)", title="task-space plan $X_{WG}(t)$")
ax_p.legend(fontsize=8)
for ax in (ax_q, ax_p):
    ax.grid(True)
plt.show()

# %% [markdown]
# **A plan has an identity.** The runner starts a plan when a *new* plan arrives
# on its input port. The thesis's `PlanData` had no identity, so sending the
# same motion twice (say, "go home" after the arm was pushed away) did nothing the
# second time. Here every `PlanData` gets a fresh `plan_id` when it is built:
# two plans built from the same trajectory are equal in every value, yet
# different plans, and the second one restarts the motion. A `PlanData` is also
# immutable: to change a plan, build a new one.

# %%
# NBVAL_CHECK_OUTPUT
again = PlanData.JointSpace(joint_plan.q_traj)  # the same trajectory, a new plan
print("same values:", np.array_equal(again.q(1.0), joint_plan.q(1.0)))
print("same plan:", again == joint_plan, "| new id:", again.plan_id != joint_plan.plan_id)
try:
    joint_plan.q_traj = None
except AttributeError as error:
    print("AttributeError:", error)


# %% [markdown]
# ## 2. Following plans: the `RobotPlanRunner`
#
# The `RobotPlanRunner` (thesis fig. 5-4) reads a `PlanData` on its `plan_data`
# port and the arm's measured state, and every 5 ms writes a joint-position
# command for the station's `iiwa_position`. A joint-space plan is played as it
# stands: the iiwa's own driver is the feedback controller. A task-space plan is
# followed with Drake's **differential inverse kinematics**: each step it asks
# for the joint velocities that move $G$ towards $X_{WG}(t)$, within the joint
# position and velocity limits, and integrates them. (The thesis could only run
# joint-space plans from Python; this runner does both.)
#
# A small diagram: the station, a runner, the gripper held open, and two
# loggers, one for the measured joint angles and one for the runner's command.


# %%
def build_runner_diagram(scenario, meshcat=None):
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeManipulationStation(scenario, meshcat=meshcat))
    runner = builder.AddSystem(RobotPlanRunner(station.plant()))
    for name in ("iiwa_position_measured", "iiwa_velocity_estimated", "iiwa_torque_external"):
        builder.Connect(station.GetOutputPort(name), runner.GetInputPort(name))
    builder.Connect(
        runner.GetOutputPort("iiwa_position_command"), station.GetInputPort("iiwa_position")
    )
    builder.Connect(
        runner.GetOutputPort("iiwa_torque_command"), station.GetInputPort("iiwa_feedforward_torque")
    )
    for name, value in (("wsg_position", [0.1]), ("wsg_force_limit", [40.0])):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station.GetInputPort(name))
    measured = LogVectorOutput(station.GetOutputPort("iiwa_position_measured"), builder, 0.01)
    commanded = LogVectorOutput(runner.GetOutputPort("iiwa_position_command"), builder, 0.01)
    return builder.Build(), runner, measured, commanded


diagram, runner, measured_log, commanded_log = build_runner_diagram(free_scenario, meshcat)
show_port_graph(diagram)

# %% [markdown]
# We put the joint-space plan on the runner's input, simulate 3.5 s, then put
# the task-space plan there (a new `plan_id`: the runner starts it at once) and
# simulate 4.5 s more. MeshCat records the motion; replay it with the animation
# controls.

# %%
simulator = Simulator(diagram)
runner_context = runner.GetMyContextFromRoot(simulator.get_context())
meshcat.DeleteRecording()
meshcat.StartRecording()
runner.GetInputPort("plan_data").FixValue(runner_context, joint_plan)
simulator.AdvanceTo(3.5)
runner.GetInputPort("plan_data").FixValue(runner_context, task_plan)
simulator.AdvanceTo(8.0)
meshcat.StopRecording()
meshcat.PublishRecording()
status = runner.GetOutputPort("plan_status").Eval(runner_context)
task_start = status.start_time  # when the runner started the task-space plan

# %%
log = measured_log.FindLog(simulator.get_context())
T, Q_measured = log.sample_times(), log.data()
Q_commanded = commanded_log.FindLog(simulator.get_context()).data()
joint_part = T <= 3.5
task_part = T >= task_start
Q_plan = np.column_stack([joint_plan.q(ti) for ti in T[joint_part]])

X_measured = [X_WG_at(q) for q in Q_measured[:, task_part].T]
X_planned = [task_plan.X_WG(ti - task_start) for ti in T[task_part]]
P_measured = np.column_stack([X.translation() for X in X_measured])
P_planned = np.column_stack([X.translation() for X in X_planned])
position_errors = np.linalg.norm(P_measured - P_planned, axis=0)
orientation_errors = [
    (b.rotation().inverse() @ a.rotation()).ToAngleAxis().angle()
    for a, b in zip(X_measured, X_planned)
]

fig, (ax_q, ax_p, ax_e) = plt.subplots(1, 3, figsize=(15, 3.8))
for i in range(7):
    (line,) = ax_q.plot(T, Q_commanded[i], "--", linewidth=1)
    ax_q.plot(T, Q_measured[i], color=line.get_color(), linewidth=1)
ax_q.axvline(task_start, color="k", linewidth=0.8)
ax_q.set(xlabel="time (s)", ylabel="q (rad)", title="joints: commanded (dashed), measured")
for i, axis in enumerate("xyz"):
    (line,) = ax_p.plot(T[task_part], P_planned[i], "--")
    ax_p.plot(T[task_part], P_measured[i], color=line.get_color(), linewidth=1, label=axis)
ax_p.set(
    xlabel="time (s)",
    ylabel="$p_{WG}$ (m)",
    title="task-space plan: $X_{WG}(t)$ (dashed), measured",
)
ax_p.legend(loc="center right")
ax_e.plot(
    T[joint_part],
    1000 * np.max(np.abs(Q_measured[:, joint_part] - Q_plan), axis=0),
    label="joint plan: max joint error (mrad)",
)
ax_e.plot(T[task_part], 1000 * position_errors, label="task plan: position error (mm)")
ax_e.plot(
    T[task_part], 1000 * np.array(orientation_errors), label="task plan: orientation error (mrad)"
)
ax_e.set(xlabel="time (s)", title="tracking errors")
ax_e.legend(fontsize=8)
for ax in (ax_q, ax_p, ax_e):
    ax.grid(True)
plt.show()

# %% [markdown]
# The measured curves lie on the commanded and planned ones (the black line
# marks the switch to the task-space plan). In numbers: the largest joint error
# over the joint-space plan, and the largest position and orientation errors of
# $G$ over the task-space plan (measured against $X_{WG}(t)$ at the same time),
# rounded to 1 mrad and 1 mm. The joints lag their command by a few mrad (the
# iiwa's driver is stiff, not perfect). The orientation error spikes exactly
# where the slerp's turning rate jumps: at the start of the task-space plan, 2 s
# into it where the turn reverses, and at its end. A smoother orientation plan
# (more knots) would be tracked better.

# %%
# NBVAL_CHECK_OUTPUT
joint_error = np.max(np.abs(Q_measured[:, joint_part] - Q_plan))
position_error, orientation_error = np.max(position_errors), np.max(orientation_errors)
print(f"joint-space plan: max |q_measured - q(t)| = {1000 * joint_error:.0f} mrad")
print(
    f"task-space plan:  max position error {1000 * position_error:.0f} mm, "
    f"max orientation error {1000 * orientation_error:.0f} mrad"
)
print(
    "runner:", status.state.value, "| started the task-space plan at t =", round(task_start, 3), "s"
)

# %% [markdown]
# The runner also protects the robot. A plan whose first knot is far from where
# the arm is commanded now (stale, or built for another start), that leaves the
# joint limits or their velocity limits, or is not finite, is **rejected**, and
# the arm holds still. (One exception: an arm held back by contact stands still
# short of its command, and a plan that starts where it stands is taken.) Here is a
# plan that starts half a radian away on joint 1 (the runner also logs a warning):

# %%
q_now = runner.GetOutputPort("iiwa_position_command").Eval(runner_context)
stale = MakeJointSpacePlan([q_now + [0.5, 0, 0, 0, 0, 0, 0], q0], [0.0, 3.0])
runner.GetInputPort("plan_data").FixValue(runner_context, stale)
simulator.AdvanceTo(8.5)
rejected = runner.GetOutputPort("plan_status").Eval(runner_context)

# %%
# NBVAL_CHECK_OUTPUT
print(rejected.state.value + ":", rejected.message)

# %% [markdown]
# ## 3. Inverse kinematics: where must the arm be?
#
# To pick the can the planner first needs *grasp poses* $X_{WG}$ (thesis 5.1.2,
# "Forward and Inverse Kinematics"). `grasp_candidates(model, X_WO)` turns the
# can's pose $X_{WO}$ into the gripper poses its grasp rule allows, best first:
# for the upright can, two **top grasps** (approach straight down, fingers
# across the can), then two **side grasps** (approach horizontally); each comes
# as a mirror pair, the gripper turned 180° about its approach.

# %%
ik_station = MakeManipulationStation(scenario, meshcat=meshcat)
ik_plant = ik_station.plant()
ik_context = ik_station.CreateDefaultContext()
ik_plant_context = ik_plant.GetMyMutableContextFromRoot(ik_context)
X_WO = ik_plant.EvalBodyPoseInWorld(ik_plant_context, ik_plant.GetBodyByName("base_link_soup"))
candidates = grasp_candidates(SOUP, X_WO)

# %%
# NBVAL_CHECK_OUTPUT
print("p_WO =", np.round(X_WO.translation(), 3))
for n, X_WG in enumerate(candidates, 1):
    approach = X_WG.rotation().col(1)  # G's +y points from the palm to the fingertips
    kind = "top " if approach[2] < -0.9 else "side"
    print(
        f"{n}: {kind} grasp, p_WG = {np.round(X_WG.translation(), 3)}, "
        f"approach = {np.round(approach, 2) + 0.0}"
    )

# %% [markdown]
# `SolvePickIK` solves three inverse-kinematics problems with Drake's
# `InverseKinematics` (SNOPT): **pregrasp** (10 cm back along the approach),
# **grasp** and **lift** (15 cm up), each seeded from the one before so the arm
# moves little between them. Each one's constraints: $G$'s position within 1 mm
# of the goal, its orientation within 1°, the joint limits, and every link of
# the arm and gripper at least 1 cm from the table, the cabinet and the other
# objects (the can itself is left out at grasp and lift: the fingers must reach
# it). It tries the candidates in order and returns the first whose three stages
# are all feasible.

# %%
pick = SolvePickIK(ik_station, SOUP, X_WO, q_seed=q0)
print(pick.message)
for stage, result in pick.results.items():
    print(f"{stage:>8}: {result.message}")

# %% [markdown]
# The residuals, checked after the solve by forward kinematics and SceneGraph's
# distance queries, not taken from the solver's word for it:

# %%
# NBVAL_CHECK_OUTPUT
print("success:", pick.success)
print(f"{'stage':>8}  {'position error':>14}  {'orientation error':>17}  {'clearance':>9}")
for stage, result in pick.results.items():
    print(
        f"{stage:>8}  {1000 * result.position_error:11.1f} mm  "
        f"{result.orientation_error_deg:13.2f} deg  {1000 * result.clearance:6.0f} mm"
    )

# %% [markdown]
# The station drawn at the solution: MeshCat's animation steps through the
# home configuration, pregrasp, grasp and lift, one second each (press play in
# the Animations panel, or drag its time slider).

# %%
meshcat.Delete()
meshcat.DeleteRecording()
meshcat.StartRecording(frames_per_second=1)
for k, q in enumerate([q0, pick.q_pregrasp, pick.q_grasp, pick.q_lift]):
    ik_context.SetTime(float(k))
    ik_plant.SetPositions(ik_plant_context, ik_plant.GetModelInstanceByName("iiwa"), q)
    ik_station.ForcedPublish(ik_context)
meshcat.StopRecording()
meshcat.PublishRecording()

# %% [markdown]
# **When there is no solution, say why.** A goal beyond the arm's reach is
# detected before any solver runs:

# %%
# NBVAL_CHECK_OUTPUT
far = SolveGraspIK(ik_station, RigidTransform(candidates[0].rotation(), [1.5, 0.0, 0.3]), q0)
print(far.success)
print(far.message)

# %% [markdown]
# A goal inside the reach but not reachable cleanly, the gripper 3 cm above the
# table top beside the cracker box, fails with the constraints that the best
# configuration found still violates, and by how much (what the goal pose itself
# would collide with, too):

# %%
blocked = SolveGraspIK(ik_station, RigidTransform(candidates[0].rotation(), [0.45, 0.25, 0.03]), q0)
print(blocked.success)
print(blocked.message)

# %% [markdown]
# ## 4. Behaviour trees, STRIPS and PA-BT
#
# ### The hand-designed tree (thesis fig. 5-1)
#
# A behaviour tree is ticked from its root, every 0.1 s here (thesis 5.1.1):
#
# - a **Selector** (`[o]`, also called a *Fallback*) ticks its children left to
#   right and returns the first SUCCESS or RUNNING; it fails only if all of them
#   fail;
# - a **Sequence** (`[-]`) ticks them left to right and returns the first
#   FAILURE or RUNNING; it succeeds only if all of them succeed;
# - a **condition** (`-->`, ending in `?`) checks the world and returns SUCCESS or
#   FAILURE at once; an **action** (`-->`) starts a motion, returns RUNNING while
#   it runs, then SUCCESS or FAILURE.
#
# Curly braces (`{o}`, `{-}`) mark a composite **with memory**: while a child is
# RUNNING, the next tick resumes at that child instead of starting again from the
# left, so a motion that has started is not cut off by the conditions before it.
#
# `MakeStowingTree` builds fig. 5-1 from the library's behaviours. Read it as:
# *if the can is on the shelf, done; else make the shelf reachable (open a door
# if needed), make sure the can is in the hand (pick it if not), and place it.*
# The root has no memory, so `On(...)?` is checked on every tick. py_trees
# draws the tree as text:

# %%
robot_model = RobotModel(scenario)
stowing_tree = MakeStowingTree(robot_model)

# %%
# NBVAL_CHECK_OUTPUT
print(py_trees.display.unicode_tree(stowing_tree))


# %% [markdown]
# and as a graph (grey ellipses are conditions and actions, cyan octagons
# Selectors, orange boxes Sequences, Ⓜ marks memory):


# %%
def show_tree(root):
    try:
        display(SVG(py_trees.display.dot_tree(root).create_svg()))
    except Exception as error:  # no graphviz: the text rendering above says the same
        print("(graphviz is not available:", error, ")")


show_tree(stowing_tree)

# %% [markdown]
# ### STRIPS: a plan from PDDL (thesis 5.1.1)
#
# A STRIPS problem describes the world by true or false *predicates* and the
# *actions* that change them (preconditions, added and deleted effects). The
# stowing domain's actions are the behaviours' names: `pick`, `place`,
# `open-door`, `move-home`. Its problem starts with both doors shut and the arm
# away from home:

# %%
print(STOWING_PROBLEM.read_text())

# %% [markdown]
# pyperplan grounds the files and searches with A* and a relaxed-plan
# heuristic (h_FF, h_add or h_max; thesis 5.1.1). All three find the same
# four-step plan:

# %%
# NBVAL_CHECK_OUTPUT
for heuristic in ("hff", "hadd", "hmax"):
    plan = solve(STOWING_DOMAIN, STOWING_PROBLEM, heuristic=heuristic)
    print(f"{heuristic:>5}:", " -> ".join(map(str, plan)))

# %% [markdown]
# Sent to a robot the usual way, the plan is **feed-forward**: each action in
# turn, no checks. As a tree that is one Sequence with memory. To run trees
# without Drake, `SymbolicWorld` holds the predicates as a set of literals and
# makes behaviours that read and change it (each action takes two ticks):

# %%
task = load_pddl(STOWING_DOMAIN, STOWING_PROBLEM)
world = SymbolicWorld(task.initial_state, task.actions)
feed_forward = feed_forward_tree(plan, world.make_action)

# %%
# NBVAL_CHECK_OUTPUT
print(py_trees.display.unicode_tree(feed_forward))

# %% [markdown]
# ### PA-BT: a tree grown from the goal (thesis fig. 5-3)
#
# PA-BT (Planning and Acting using Behavior Trees) starts from a Sequence of the
# goal conditions and ticks it. Whenever a condition $C$ fails, it replaces it by
#
#     Selector[ C?, Sequence[ preconditions of A ..., A ] ]
#
# for an action $A$ whose effects make $C$ true, moves the new subtree left if a
# subtree before it would undo what it needs, and ticks again. The actions are
# the same STRIPS actions (one PDDL file serves both planners). Here it is grown
# in the symbolic world, which is reset after each expansion, so the tree is
# planned in a model before the robot acts:

# %%
grown = grow_tree(
    task.goals,
    task.actions,
    world.make_condition,
    world.make_action,
    world_state_fn=world.literals,
    reset_fn=world.reset,
)
world.reset()

# %%
# NBVAL_CHECK_OUTPUT
for n, expansion in enumerate(grown.expansions, 1):
    print(f"expansion {n}: {expansion}")
print()
print(py_trees.display.unicode_tree(grown.root))

# %% [markdown]
# What each expansion did:
#
# 1. `On(soup, bottom_shelf)?` fails at the first tick: the only action that
#    makes it true is `Place(soup, bottom_shelf)`, whose preconditions
#    `Holding(soup)?` and `Reachable(bottom_shelf)?` go before it.
# 2. `Holding(soup)?` fails next: `Pick(soup, table)` achieves it, after its own
#    preconditions (the can on the table, the gripper empty, the table
#    reachable), which all hold.
# 3. `Reachable(bottom_shelf)?` fails (both doors are shut): `OpenDoor(left_door)`
#    achieves it. Its subtree is moved *before* the Pick subtree, because Pick
#    fills the gripper and OpenDoor needs it empty (the conflict test).
# 4. `AtHome?`, OpenDoor's second precondition, fails (the arm starts away from
#    home): `MoveHome` achieves it, and the tree now reaches the goal.
#
# The grown tree does what the STRIPS plan does (MoveHome, OpenDoor, Pick,
# Place), but every step sits under the condition it is for, so the tree checks
# the world as it goes. Compare it with fig. 5-1: same idea, found by an
# algorithm instead of by hand.

# %%
show_tree(grown.root)


# %% [markdown]
# **Reactive or not.** Run both trees in the symbolic world and knock the can
# out of the gripper the first time it is held: the world now says
# `On(soup, table)` and `GripperEmpty` again. The feed-forward plan goes on to
# `Place`, which finds an empty gripper and fails: the plan is over, and only a
# new plan would help. The PA-BT tree fails that one tick too, and on the next
# tick the same tree, unchanged, finds `Holding(soup)?` false and picks the can
# again (thesis 5.1.1: "there is no need to replan").


# %%
def knock_out_once(world):
    done = []

    def before_tick(i):
        if not done and world.holds(Literal.parse("Holding(soup)")):
            done.append(i)
            world.disturb(
                add=[Literal.parse("On(soup, table)"), Literal.parse("GripperEmpty")],
                remove=[Literal.parse("Holding(soup)")],
            )

    return before_tick


def run_symbolic(make_tree, **options):
    world = SymbolicWorld(task.initial_state, task.actions)
    statuses = tick_tree(make_tree(world), before_tick=knock_out_once(world), **options)
    return statuses[-1].value, statuses.count(py_trees.common.Status.FAILURE), world.log


rebuild = lambda w: grown.rebuild(w.make_condition, w.make_action)  # noqa: E731
results = {
    "feed-forward": run_symbolic(lambda w: feed_forward_tree(plan, w.make_action)),
    "PA-BT tree": run_symbolic(rebuild, stop_on_failure=False),
}

# %%
# NBVAL_CHECK_OUTPUT
for name, (status, failed_ticks, log) in results.items():
    print(f"{name}: {status} ({failed_ticks} failed tick); actions done: {', '.join(log)}")

# %% [markdown]
# ### Ticking the tree by hand
#
# A behaviour tree runs by being *ticked*: each tick walks it from the root,
# every node it reaches returns SUCCESS, FAILURE or RUNNING, and the statuses
# decide where the walk goes. Below, the PA-BT tree acts on its own symbolic
# world. **Tick** ticks it once and redraws it with each node's status
# (`✓` success, `✕` failure, `*` running, `-` not reached this tick);
# **Knock out** puts the soup back on the table from the gripper, as the
# disturbance above does; **Reset** starts over.

# %%
import ipywidgets as widgets

by_hand = SymbolicWorld(task.initial_state, task.actions)
by_hand_tree = grown.rebuild(by_hand.make_condition, by_hand.make_action)
tick_button = widgets.Button(description="Tick")
knock_button = widgets.Button(description="Knock out")
reset_button = widgets.Button(description="Reset")
tree_view = widgets.HTML()
ticks_done = []


def redraw_tree(note=""):
    tree = py_trees.display.unicode_tree(by_hand_tree, show_status=True)
    state = ", ".join(sorted(map(str, by_hand.literals())))
    tree_view.value = (
        f"<pre>tick {len(ticks_done)} {note}\n{tree}\nworld: {state}\n"
        f"actions done: {', '.join(by_hand.log) or '-'}</pre>"
    )


def tick_once(button=None):
    by_hand_tree.tick_once()
    ticks_done.append(by_hand_tree.status)
    redraw_tree(f"-> the root returns {by_hand_tree.status.value}")


def knock_out(button=None):
    if by_hand.holds(Literal.parse("Holding(soup)")):
        by_hand.disturb(
            add=[Literal.parse("On(soup, table)"), Literal.parse("GripperEmpty")],
            remove=[Literal.parse("Holding(soup)")],
        )
        redraw_tree("(the soup was knocked out of the gripper)")
    else:
        redraw_tree("(nothing to knock out: the gripper holds no soup)")


def reset(button=None):
    by_hand.reset()
    by_hand_tree.stop(py_trees.common.Status.INVALID)
    ticks_done.clear()
    redraw_tree("(reset)")


tick_button.on_click(tick_once)
knock_button.on_click(knock_out)
reset_button.on_click(reset)
redraw_tree()
display(widgets.VBox([widgets.HBox([tick_button, knock_button, reset_button]), tree_view]))

# %% [markdown]
# Clicking from code does what a click does (this is how the tests check the
# buttons): tick until the soup is held, knock it out, and tick on. The tree
# notices on the next tick and picks it up again.

# %%
# NBVAL_CHECK_OUTPUT
reset_button.click()
while len(ticks_done) < 50 and not by_hand.holds(Literal.parse("Holding(soup)")):
    tick_button.click()
print(tree_view.value.split("world:")[0].replace("<pre>", ""))
knock_button.click()
while len(ticks_done) < 50 and ticks_done[-1] != py_trees.common.Status.SUCCESS:
    tick_button.click()
print(tree_view.value.replace("<pre>", "").replace("</pre>", ""))

# %% [markdown]
# ## 5. Stowing the can on ground-truth poses (thesis fig. 6-3)
#
# Now the same tree on the robot. Thesis fig. 6-3 is the planning stack with the
# simulator's true object poses in place of perception: the station's
# `body_poses` go through a `GroundTruthPoseBundle` to the `BehaviorTree`
# System (thesis fig. 5-5), which writes the facts (the can's pose, what the
# gripper holds, which doors are open, ...) to the py_trees blackboard, ticks
# the tree, and sends the plan its actions wrote to the `RobotPlanRunner`, and
# the finger command straight to the station. `BuildGroundTruthPlanningDiagram`
# builds it:

# %%
built = BuildGroundTruthPlanningDiagram(scenario, MakeStowingTree)
show_port_graph(built.diagram)

# %% [markdown]
# Each action plans its own motions when it starts. `Pick` is the thesis's
# **PickDrake** (fig. 5-6): IK for a side grasp of the can, with the gripper
# slightly behind it (as in section 3, and the paths between the IK solutions
# checked for collisions too), then one joint-space plan per stage: to the
# pregrasp, straight in, the fingers closing with the arm still, the lift. `Place` carries the can to the shelf's
# open front, slides it in, lets go and backs out. The cabinet's doors are open in
# this scenario, so `Reachable(bottom_shelf)?` holds and `OpenDoor` never runs.
#
# `run_stowing` builds this diagram, simulates until the tree reports SUCCESS
# (or 40 s), and checks that the can really rests on the shelf. With `meshcat`
# it runs in real time and records; the recording is saved as a standalone
# HTML file too.

# %%
meshcat.Delete()
meshcat.DeleteRecording()
stowed = run_stowing(meshcat=meshcat)
html = output_dir / "04_stowing.html"
html.write_text(meshcat.StaticHtml(), encoding="utf-8")
print("recording:", html.resolve())
print(
    f"wall time {stowed.wall_time:.1f} s; planning (wall) per action:",
    {name: round(t, 2) for name, t in stowed.planning_time.items()},
)

# %%
# NBVAL_CHECK_OUTPUT
print("success:", stowed.success, "| the can rests on:", stowed.on)
print(f"done at t = {stowed.time:.0f} s (simulated, to the nearest second)")
print("the robot never touched the table:", stowed.min_table_distance > 0.0)
axis = stowed.final_pose.rotation().col(1)  # the can's axis is its y
print(
    "the can stands upright (its axis within 5 degrees of vertical):",
    abs(axis[2]) > np.cos(np.radians(5)),
)

# %% [markdown]
# The tree at the end, with each node's status (`✓` SUCCESS, `✕` FAILURE,
# `*` RUNNING, `-` not ticked since it last finished) and feedback message: the root's first
# child, `On(...)?`, now succeeds, so the rest is no longer ticked.

# %%
print(stowed.tree)

# %% [markdown]
# ## 6. The disturbance experiment: reactive trees against a feed-forward plan
#
# Thesis 5.1.1 claims that a behaviour tree needs no replanning when the world
# changes unexpectedly, "such as if the robot accidentally drops the soup can",
# where a feed-forward plan has to be planned again. Here is the experiment.
# `KnockOut("transit")` knocks the can out of the gripper, back onto the table,
# as soon as `Place` starts carrying it to the shelf. Four ways to run the task:
#
# - **reactive**: the hand-designed tree of fig. 5-1;
# - **pa_bt**: the tree PA-BT grows for the stowing goal (fig. 5-3), made of the
#   robot's behaviours;
# - **feed_forward**: the STRIPS plan as a Sequence, run once;
# - **feed_forward + replan**: the same, but when the plan fails, pyperplan plans
#   again from the facts as they are now, and the new plan is run.
#
# The two planners' trees, built from the robot's behaviours
# (`MakePaBtStowingTree` grows the tree of section 4 in the symbolic model and
# rebuilds it with `Pick`, `Place`, ...; `MakeFeedForwardStowingTree` turns
# pyperplan's plan into a Sequence):

# %%
# NBVAL_CHECK_OUTPUT
print(py_trees.display.unicode_tree(MakePaBtStowingTree(robot_model)))
print(py_trees.display.unicode_tree(MakeFeedForwardStowingTree(robot_model)))

# %% [markdown]
# pyperplan's plan is for the shipped PDDL problem (doors shut, the arm away from
# home). In the simulated cabinet the doors are open and the arm starts at home,
# so `MoveHome` and `OpenDoor(left_door)` succeed at once.
#
# Each run draws the can's starting spot on the table from its seed. `NUM_SEEDS`,
# at the top of the chapter, says how many seeds: five by default, 20 runs of
# 10-30 s each, which took 343 s here; the tests run one.

# %%
seeds = list(range(NUM_SEEDS))
variants = {
    "reactive": dict(tree="reactive"),
    "pa_bt": dict(tree="pa_bt"),
    "feed_forward": dict(tree="feed_forward"),
    "feed_forward + replan": dict(tree="feed_forward", replan=True),
}
# The behaviours log every failure as a warning; the table below says what matters.
logging.getLogger("manipulation.planning").setLevel(logging.ERROR)
runs = {}
for seed, name in tqdm([(s, n) for s in seeds for n in variants], desc="stowing runs"):
    runs[seed, name] = run_stowing(seed=seed, disturbance=KnockOut("transit"), **variants[name])
logging.getLogger("manipulation.planning").setLevel(logging.NOTSET)
print("wall time per run (s):", {f"{s}, {n}": round(r.wall_time, 1) for (s, n), r in runs.items()})

# %% [markdown]
# The results (times are simulated, to the nearest second, until the tree
# reported SUCCESS, or the end of the run):

# %%
# NBVAL_CHECK_OUTPUT
rows = [
    "| seed | tree | knocked out | success | time (s) | replans | can ends on |",
    "| --- | --- | --- | --- | --- | --- | --- |",
]
for (seed, name), r in runs.items():
    rows.append(
        f"| {seed} | {name} | {r.disturbed} | {r.success} | {r.time:.0f} | {r.replans} | {r.on} |"
    )
display(Markdown("\n".join(rows)))

# %%
# NBVAL_CHECK_OUTPUT
for (seed, name), r in runs.items():
    print(f"seed {seed}, {name}: {r.message}")

# %% [markdown]
# Both trees recover on their own: after the knock-out `Place` fails, the
# tree's next tick finds `Holding(soup)?` false, picks the can from where it
# fell and carries on, with the same tree and no planner in the loop. The
# feed-forward plan has no such check: its `Place` fails and so does the plan.
# It reaches the shelf only if something outside it notices the failure and
# plans again, which is what the replanning variant does (`replans` counts
# how often).
#
# The price of reactivity is the tree's design (by hand, or by PA-BT from a
# model of the actions); the price of feed-forward plans is a planner in the
# loop that must be called whenever the world and the plan disagree.
#
# ## Things to try
#
# - A later disturbance: `KnockOut("enter")`, as the can goes into the cabinet
#   (the stages of `Place` are `transit`, `enter`, `lower`, `release`,
#   `retreat`), or `KnockOut(xy=(0.48, -0.08))` to choose where the can lands.
# - Another shelf: `run_stowing(shelf="middle_shelf")`, and the trees
#   `MakeStowingTree(robot_model, shelf="middle_shelf")`.
# - Grow the PA-BT tree while acting (`reset_fn=None` in `grow_tree`): it learns a
#   detour, putting the can down to free the gripper for the door handle.
#
# ## Exercises
#
# Each exercise is a notebook in `exercises/`: a working diagram with one part
# left for you to write, and a last cell, `self_check`, that grades yours on the
# spot with the autograder's own checks. This chapter's:
#
# - `exercises/planning/plan_runner.ipynb`: the RobotPlanRunner that follows
#   joint-space plans;
# - `exercises/planning/stowing_domain.ipynb`: the stowing task's PDDL actions,
#   planned by pyperplan;
# - `exercises/planning/pa_bt_step.ipynb`: one PA-BT step: the subtree that
#   achieves a failed condition;
# - `exercises/planning/open_door.ipynb`: the OpenDoor behaviour;
# - `exercises/planning/place_behaviour.ipynb`: the Place behaviour that puts
#   the can on its shelf.
#
# ## What comes next
#
# The next chapter (thesis chapter 6) replaces the ground-truth poses with
# chapter 3's perception pipeline: the full stack of thesis fig. 6-1.
