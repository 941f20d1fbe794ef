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
# # Chapter 2: The manipulation station
#
# In the fall of 2018, MIT's course 6.881, *Intelligent Robot Manipulation*, built
# its assignments around one workstation, the **Manipulation Station** (thesis
# chapter 3): a KUKA iiwa arm with a Schunk WSG-50 parallel-jaw gripper, facing a
# three-shelf cabinet across a table, inside a cage on which three Intel RealSense
# D415 RGB-D cameras look at the table and the cabinet from different sides.
# Students picked objects up and put them on the shelves, found objects on the
# table and opened the cabinet doors: in simulation for the problem sets, and on
# the real station in the lab, switching between the two with one flag.
#
# The station's software counterpart is a Drake **Diagram**, and so is ours:
# `MakeManipulationStation` returns one System whose ports are the robot's.
# Inside it are a `MultibodyPlant` (the arm, the gripper, the furniture and the
# objects), a `SceneGraph`, the iiwa's and the WSG's controllers, and one
# `RgbdSensor` per camera. Outside there are only ports, and the rest of the
# course talks to the station through them alone, as chapter 1's
# `PdController` talked to its joint.
#
# This chapter builds the station from a scenario file, reads its ports and its
# cameras, moves the arm by hand, and squeezes a soup can.

# %%
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.meshcat import JointSliders
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    LogVectorOutput,
    TrajectorySource,
)
from pydrake.trajectories import PiecewisePolynomial

from manipulation.models import IIWA7_URL, add_package_paths
from manipulation.station import (
    SCENARIO_DIR,
    SIMULATION_ONLY_OUTPUT_PORTS,
    LoadScenario,
    MakeManipulationStation,
    ScenarioError,
    camera_ports,
    iiwa_initial_position,
    scenario_cameras,
)
from manipulation.visualization import (
    StartMeshcat,
    list_ports,
    record_to_html,
    show_port_graph,
)

# %% [markdown]
# MeshCat draws the scene in a browser (thesis section 3.3). `StartMeshcat`
# starts one server for this Python process and prints its URL: open it in a
# tab and keep it open. Every cell below draws into the same one, and running
# this cell again returns the same server.

# %%
meshcat = StartMeshcat()

# %% [markdown]
# ## Scenarios are data
#
# What stands on the table is not code. A **scenario** names the setup
# (`cabinet` or `clutter_bins`), the objects and where they are, the cameras,
# the time step and the random seed, in a YAML file. The two setups of the
# thesis ship in `manipulation/station/scenarios/`; here is the cabinet's.

# %%
print((SCENARIO_DIR / "cabinet.scenario.yaml").read_text())

# %% [markdown]
# `LoadScenario(filename="cabinet")` finds that file by its short name and reads
# it into typed dataclasses (`Scenario`, `Manipuland`, `Pose`, `Camera`, ...);
# `LoadScenario(data=...)` takes the same YAML as text or as a dict. Because
# the file is checked when it is read, a mistake is reported with the field that
# is wrong and how to fix it, not as a crash deep inside the simulation:

# %%
# NBVAL_CHECK_OUTPUT
for bad in ({"setup": "cabnet"}, {"setup": "cabinet", "time_stpe": 0.001}):
    try:
        LoadScenario(data=bad)
    except ScenarioError as e:
        print(e)

# %% [markdown]
# ## The 6.881 station
#
# One call builds the whole Diagram. Nothing is simulated yet: `ForcedPublish`
# asks the visualizers inside the station to draw its default context, which
# is the scenario's initial state. The arm stands in its home pose, the
# cabinet's doors are open, and six YCB objects wait on the table and the
# shelves (thesis fig. 3-1).

# %%
scenario = LoadScenario(filename="cabinet")
station = MakeManipulationStation(scenario, meshcat=meshcat)
context = station.CreateDefaultContext()
station.ForcedPublish(context)

# %% [markdown]
# ## Ports: hardware and simulation
#
# Like the thesis's station (its fig. 3-3), ours has four vector inputs: the
# seven commanded joint positions of the iiwa, seven feed-forward joint torques,
# the commanded finger separation of the WSG, and the gripper's force limit.
# The outputs are the arm's and the gripper's measurements, and for each camera
# a colour image and a depth image. `list_ports` prints the whole contract:

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(station))


# %% [markdown]
# Some of these ports exist only in simulation. A real robot reports its joints
# and its cameras' images, but nobody hands you SceneGraph's geometry queries,
# the contact forces, the true poses of the objects (`body_poses`,
# `plant_continuous_state`) or a per-pixel label of which object each camera
# pixel sees (`camera_*_label_image`). These were the orange ports of the
# thesis's figure; here the names live in one place,
# `manipulation/station/ports.py`: `HARDWARE_INPUT_PORTS`,
# `HARDWARE_OUTPUT_PORTS`, `SIMULATION_ONLY_OUTPUT_PORTS`, and
# `camera_ports(name, simulation)` for each camera.
#
# Use the simulation-only ports in tests and visualizers, never in a controller
# you want to run on the robot. The station built with `hardware=True` (the same
# ports over LCM, as in the lab) simply does not have them, and a Diagram that
# uses only the other ports runs on either station unchanged. Here an in-memory
# LCM (`memq://`) stands in for the lab's network:


# %%
# NBVAL_CHECK_OUTPUT
def port_names(system):
    return (
        [system.get_input_port(i).get_name() for i in range(system.num_input_ports())],
        [system.get_output_port(i).get_name() for i in range(system.num_output_ports())],
    )


simulation_only = set(SIMULATION_ONLY_OUTPUT_PORTS)
for name in station.camera_names():
    simulation_only |= set(camera_ports(name)) - set(camera_ports(name, simulation=False))

inputs, outputs = port_names(station)
print("simulation only:")
for port in outputs:
    if port in simulation_only:
        print("  ", port)

hardware_station = MakeManipulationStation(scenario, hardware=True, lcm=DrakeLcm("memq://"))
hw_inputs, hw_outputs = port_names(hardware_station)
print("the hardware station has the same inputs:", hw_inputs == inputs)
print("and all the other outputs, nothing more:", set(hw_outputs) == set(outputs) - simulation_only)

# %% [markdown]
# Inside, the station is a Diagram like chapter 1's feedback loop, only bigger:
# the plant and SceneGraph, the iiwa's driver, the WSG's controller, the three
# cameras, and the MeshCat visualizers that `meshcat=` added. The station's own
# ports are the two grey boxes: its inputs at the top left, its outputs at the
# bottom right.

# %%
show_port_graph(station)

# %% [markdown]
# ## The cameras
#
# Each camera is an `RgbdSensor` rendered by VTK, with the D415's focal lengths
# on a 640 x 480 image. A simulated image is rendered only when its port is
# evaluated, so a simulation that never looks at a camera pays nothing for it.
# Here we evaluate all six image ports at the default context: a colour image
# and a depth image (metres, 32-bit float) per camera.

# %%
images = {}
for name in station.camera_names():
    rgb = station.GetOutputPort(f"camera_{name}_rgb_image").Eval(context)
    depth = station.GetOutputPort(f"camera_{name}_depth_image").Eval(context)
    images[name] = (rgb.data[:, :, :3], depth.data[:, :, 0])

# %% [markdown]
# As in thesis fig. 4-2, the depth images are drawn in grey: darker is closer,
# and white is beyond the sensor's 2 m range, where the depth image holds
# `inf`. Cameras 0 and 1 keep the 6.881 station's calibrated poses, in which
# each is rolled a quarter turn about its optical axis, so their images come
# out sideways: world up points to the left of camera 0's image and to the
# right of camera 1's. Camera 2 looks down on the table from above.

# %%
max_range = scenario_cameras(scenario)[0].intrinsics.depth_range[1]  # 2 m
fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
for col, (name, (rgb, depth)) in enumerate(images.items()):
    axes[0, col].imshow(rgb)
    axes[0, col].set_title(f"camera {name}: colour")
    shown = axes[1, col].imshow(np.minimum(depth, max_range), cmap="gray", vmin=0.0, vmax=max_range)
    axes[1, col].set_title(f"camera {name}: depth")
for ax in axes.flat:
    ax.axis("off")
fig.colorbar(shown, ax=axes[1, :], shrink=0.8, label="depth (m)")
plt.show()

# %% [markdown]
# A few numbers from the same images: each camera's size, the median depth it
# measures (to the nearest 5 cm, so that a small change to a model's looks does
# not change the printout), and how much of its view is beyond the sensor's
# range.

# %%
# NBVAL_CHECK_OUTPUT
print("camera  size       median depth  out of range")
for name, (_rgb, depth) in images.items():
    height, width = depth.shape
    median = np.median(depth[np.isfinite(depth)])
    print(
        f"{name:>6}  {width} x {height}  {0.05 * round(median / 0.05):10.2f} m"
        f"  {np.isinf(depth).mean():12.0%}"
    )

# %% [markdown]
# ## The clutter-clearing setup
#
# The same function builds the second setup of the thesis (its fig. 3-4): the
# robot between two bins, and the six YCB objects of the thesis dropped into the
# first bin. Their poses are random, drawn from the scenario's seed, so a
# scenario file fixes the layout exactly; change `seed` for another one. Only
# the scenario changed: the station has the same ports.

# %%
clutter = LoadScenario(filename="clutter_bins")
clutter_station = MakeManipulationStation(clutter, meshcat=meshcat)
print("same ports as the cabinet station:", port_names(clutter_station) == port_names(station))
meshcat.Delete()  # clear the cabinet
clutter_context = clutter_station.CreateDefaultContext()
clutter_station.ForcedPublish(clutter_context)


# %% [markdown]
# The objects start above the bin, clear of each other. To let them fall we
# simulate the station on its own, with its inputs fixed in the context: the arm
# told to stay where it is and the gripper open. At a target real-time rate of
# 1 you can watch them land in MeshCat.


# %%
def fix_inputs(station, context, q_iiwa, wsg_position=0.1, wsg_force_limit=40.0):
    station.GetInputPort("iiwa_position").FixValue(context, q_iiwa)
    station.GetInputPort("iiwa_feedforward_torque").FixValue(context, np.zeros(7))
    station.GetInputPort("wsg_position").FixValue(context, [wsg_position])
    station.GetInputPort("wsg_force_limit").FixValue(context, [wsg_force_limit])


fix_inputs(clutter_station, clutter_context, iiwa_initial_position(clutter))
simulator = Simulator(clutter_station, clutter_context)
simulator.set_target_realtime_rate(1.0)
simulator.AdvanceTo(1.5)
# %% [markdown]
# ## Moving the arm by hand
#
# Now a Diagram around the station, as every later chapter builds one. Drake's
# `JointSliders` is a System that puts one MeshCat slider per joint of a plant
# in the Controls panel and outputs the sliders' values. We give it a plant
# with just the arm, so that its output is exactly the seven joint positions
# that the station's `iiwa_position` input expects; the gripper is held open.

# %%
builder = DiagramBuilder()
arm_station = builder.AddSystem(MakeManipulationStation(scenario, meshcat=meshcat))

arm = MultibodyPlant(time_step=0.0)
parser = Parser(arm)
add_package_paths(parser)
parser.AddModelsFromUrl(IIWA7_URL)
arm.WeldFrames(arm.world_frame(), arm.GetFrameByName("iiwa_link_0"))
arm.Finalize()

meshcat.Delete()  # clear the bins
sliders = builder.AddSystem(
    JointSliders(meshcat, arm, initial_value=iiwa_initial_position(scenario))
)
builder.Connect(sliders.get_output_port(), arm_station.GetInputPort("iiwa_position"))
for port, value in (
    ("iiwa_feedforward_torque", np.zeros(7)),
    ("wsg_position", [0.1]),
    ("wsg_force_limit", [40.0]),
):
    source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
    builder.Connect(source.get_output_port(), arm_station.GetInputPort(port))
teleop = builder.Build()

# %% [markdown]
# The simulator runs in real time, a tenth of a second per step, until you press
# **Stop** in MeshCat's Controls panel. Drag the sliders: the sliders are the
# *commanded* positions, and the iiwa's driver (inverse dynamics plus joint
# stiffness, as the real arm's driver behaves) follows them, so the arm lags a
# little and pushes on whatever it touches. (The tests run this cell with
# `MANIPULATION_SHORT=1`, for one simulated second.)

# %%
duration = 1.0 if os.environ.get("MANIPULATION_SHORT") == "1" else np.inf
simulator = Simulator(teleop)
simulator.set_target_realtime_rate(1.0)
meshcat.AddButton("Stop")
print("Move the arm with the sliders in MeshCat; press Stop when you are done.")
while simulator.get_context().get_time() < duration and meshcat.GetButtonClicks("Stop") == 0:
    simulator.AdvanceTo(min(simulator.get_context().get_time() + 0.1, duration))
meshcat.DeleteButton("Stop")
sliders.Delete()
station_context = arm_station.GetMyContextFromRoot(simulator.get_context())
print(
    "joint positions (rad):",
    np.round(arm_station.GetOutputPort("iiwa_position_measured").Eval(station_context), 2) + 0.0,
)

# %% [markdown]
# ## Teleoperating the gripper
#
# Joint sliders move one joint at a time; what an operator wants is to say where
# the *gripper* goes. `MakeTeleopDiagram` (in `manipulation.station.teleop`)
# wires three Systems around the station:
#
# - Drake's `MeshcatPoseSliders`: six sliders (roll, pitch, yaw, x, y, z) for
#   the gripper's desired pose $X_{WG}$, also driven from the keyboard (the
#   letters are in the sliders' tooltips);
# - Drake's `DifferentialInverseKinematicsIntegrator`: every 5 ms, the joint
#   velocities that move $G$ toward that pose (within the joints' position and
#   velocity limits), integrated into the `iiwa_position` command. Chapter 4
#   and the exercise `station/diff_ik` look inside it;
# - `GripperButton`: a MeshCat button (or the space bar) that opens and closes
#   the gripper.
#
# Pick up the soup can: move the gripper over it, lower it, close the fingers,
# lift. (In the tests this cell runs for two simulated seconds, with the `x`
# slider moved 5 cm from code, as a hand would drag it.)

# %%
from manipulation.station.diff_ik import gripper_pose
from manipulation.station.teleop import MakeTeleopDiagram

meshcat.Delete()
teleop = MakeTeleopDiagram(MakeManipulationStation(scenario, meshcat=meshcat), meshcat)
x_start = teleop.X_WG_start.translation()[0]
if os.environ.get("MANIPULATION_SHORT") == "1":
    meshcat.SetSliderValue("x", x_start + 0.05)
    duration = 2.0
else:
    duration = np.inf
simulator = Simulator(teleop.diagram)
simulator.set_target_realtime_rate(1.0)
meshcat.AddButton("Stop")
print("Drive the gripper with the sliders; press Stop when you are done.")
while simulator.get_context().get_time() < duration and meshcat.GetButtonClicks("Stop") == 0:
    simulator.AdvanceTo(min(simulator.get_context().get_time() + 0.1, duration))
meshcat.DeleteButton("Stop")
teleop_context = teleop.station.GetMyContextFromRoot(simulator.get_context())
q_now = teleop.station.GetOutputPort("iiwa_position_measured").Eval(teleop_context)
p_now = gripper_pose(teleop.station.controller_plant(), q_now).translation()
width_now = teleop.station.GetOutputPort("wsg_state_measured").Eval(teleop_context)[0]
clicks = teleop.button.clicks()
teleop.Delete()

# %% [markdown]
# Where the gripper went (the test moved the `x` slider by 5 cm; the gripper's
# height and the fingers stayed):

# %%
# NBVAL_CHECK_OUTPUT
moved = p_now - teleop.X_WG_start.translation()
print("gripper moved (cm):", np.round(100 * moved, 0) + 0.0)
print(f"gripper button clicks: {clicks}; finger separation {100 * width_now:.0f} cm")

# %% [markdown]
# ## Browsing the station's models
#
# Every model the station loads is a file in `manipulation/models/` (SDFormat or
# URDF, with meshes). Drake's `ModelVisualizer` shows one model on its own in
# MeshCat, with a slider per joint; the dropdown below picks which.

# %%
import ipywidgets as widgets
from IPython.display import display
from pydrake.visualization import ModelVisualizer

from manipulation.models import (
    BIN_URL,
    CABINET_URL,
    WSG_URL,
    YCB_OBJECTS,
    ycb_url,
)

station_models = {
    "iiwa": IIWA7_URL,
    "wsg": WSG_URL,
    "cabinet": CABINET_URL,
    "bin": BIN_URL,
    **{name: ycb_url(name) for name in YCB_OBJECTS},
}
model_picker = widgets.Dropdown(options=list(station_models), description="model")


def show_model(change=None):
    """Shows the picked model alone in MeshCat (its joints get sliders)."""
    meshcat.Delete()
    meshcat.DeleteAddedControls()
    visualizer = ModelVisualizer(meshcat=meshcat)
    add_package_paths(visualizer.parser())
    visualizer.AddModels(url=station_models[model_picker.value])
    visualizer.Run(loop_once=True)
    show_model.shown = model_picker.value


model_picker.observe(show_model, names="value")
show_model()
display(model_picker)

# %%
# NBVAL_CHECK_OUTPUT
model_picker.value = "cabinet"
print("showing:", show_model.shown, meshcat.HasPath("/drake/illustration"))

# %% [markdown]
# ## Contact forces: squeezing a soup can
#
# Last, the gripper closes on something. The scenario is written inline: the
# cabinet setup with only the tomato soup can, standing on the table in front of
# the robot, and no cameras (we don't look at them).

# %%
soup_scenario = LoadScenario(
    data="""
setup: cabinet
cameras: []
manipulands:
  - model: 005_tomato_soup_can
    pose: {xyz: [0.55, 0.0, 0.0385], rpy_deg: [-90, 0, 0]}
"""
)
soup_station = MakeManipulationStation(soup_scenario, meshcat=meshcat)
plant = soup_station.plant()
iiwa = plant.GetModelInstanceByName("iiwa")
G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
soup = plant.GetBodyByName("base_link_soup")
p_WO = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), soup).translation()

# %% [markdown]
# Where should the arm go? Drake's `InverseKinematics` finds joint angles that
# put the gripper's frame $G$ (the frame `body` of the model instance `wsg`) at
# a position, pointing down: its $y$ axis along world $-z$ and its fingers
# closing along world $y$, that is
# $R_{WG} = [\,G_x\; G_y\; G_z\,]$ with $G_x = (0, 1, 0)$, $G_y = (0, 0, -1)$,
# $G_z = (-1, 0, 0)$. Three poses: above the can, around it (the gripper frame
# 0.095 m above the can's centre, so the fingers close on its upper half), and
# lifted.

# %%
R_WG = RotationMatrix(np.column_stack([[0, 1, 0], [0, 0, -1], [-1, 0, 0]]))


def solve_ik(p_WG):
    ik = InverseKinematics(plant)
    ik.AddPositionConstraint(G, [0, 0, 0], plant.world_frame(), p_WG - 1e-3, p_WG + 1e-3)
    ik.AddOrientationConstraint(G, RotationMatrix(), plant.world_frame(), R_WG, 0.01)
    ik.prog().SetInitialGuess(ik.q(), plant.GetPositions(plant.CreateDefaultContext()))
    result = Solve(ik.prog())
    assert result.is_success(), p_WG
    ik_context = plant.CreateDefaultContext()
    plant.SetPositions(ik_context, result.GetSolution(ik.q()))
    return plant.GetPositions(ik_context, iiwa)


q_pre = solve_ik(p_WO + [0, 0, 0.25])
q_grasp = solve_ik(p_WO + [0, 0, 0.095])
q_lift = solve_ik(p_WO + [0, 0, 0.30])

# %% [markdown]
# Two `TrajectorySource`s play the plan into the station: the arm goes through
# the three poses (straight lines in joint space), and the gripper, open at
# first, is commanded closed at 4.5 s, while the arm waits around the can, then
# the arm lifts. Two loggers record the gripper's measured force and finger
# separation.

# %%
times = [0.0, 2.0, 4.0, 5.5, 8.0]
arm_plan = PiecewisePolynomial.FirstOrderHold(
    times, np.column_stack([iiwa_initial_position(soup_scenario), q_pre, q_grasp, q_grasp, q_lift])
)
hand_plan = PiecewisePolynomial.ZeroOrderHold([0.0, 4.5, 8.0], [[0.1, 0.0, 0.0]])

builder = DiagramBuilder()
builder.AddSystem(soup_station)
arm_source = builder.AddSystem(TrajectorySource(arm_plan))
hand_source = builder.AddSystem(TrajectorySource(hand_plan))
builder.Connect(arm_source.get_output_port(), soup_station.GetInputPort("iiwa_position"))
builder.Connect(hand_source.get_output_port(), soup_station.GetInputPort("wsg_position"))
for port, value in (("iiwa_feedforward_torque", np.zeros(7)), ("wsg_force_limit", [40.0])):
    source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
    builder.Connect(source.get_output_port(), soup_station.GetInputPort(port))
force_log = LogVectorOutput(
    soup_station.GetOutputPort("wsg_force_measured"), builder, publish_period=0.01
)
width_log = LogVectorOutput(
    soup_station.GetOutputPort("wsg_state_measured"), builder, publish_period=0.01
)
grasp = builder.Build()

# %% [markdown]
# The station's `ContactVisualizer` (added by `meshcat=`) draws every contact
# force as an arrow: the can's weight on the table at first, then the fingers'
# squeeze, then only the fingers once the can is off the table.
# `record_to_html` simulates while MeshCat records, and saves the recording as
# a standalone HTML file that plays in any browser, after this notebook is
# closed too. It goes to the repository's `output/` folder, which git ignores;
# MeshCat's own animation controls replay it as well.

# %%
output_dir = Path.cwd().parent / "output"  # this notebook runs in chapters/
output_dir.mkdir(exist_ok=True)
meshcat.Delete()  # clear the teleoperation scene
simulator = Simulator(grasp)
html = record_to_html(simulator, meshcat, 8.5, output_dir / "02_soup_can_grasp.html")
print("recording:", html.resolve())

# %% [markdown]
# What happened, in numbers:

# %%
# NBVAL_CHECK_OUTPUT
grasp_context = simulator.get_context()
plant_context = plant.GetMyContextFromRoot(grasp_context)
soup_context = soup_station.GetMyContextFromRoot(grasp_context)
p_WO_end = plant.EvalBodyPoseInWorld(plant_context, soup).translation()
X_WG = plant.CalcRelativeTransform(plant_context, plant.world_frame(), G)
force = soup_station.GetOutputPort("wsg_force_measured").Eval(soup_context)[0]
separation = soup_station.GetOutputPort("wsg_state_measured").Eval(soup_context)[0]

print("can lifted by more than 15 cm:", bool(p_WO_end[2] > p_WO[2] + 0.15))
print(
    "can still between the fingers:",
    bool(np.linalg.norm(X_WG.inverse() @ p_WO_end - [0, 0.095, 0]) < 0.03),
)
print(f"grip force (N, to the nearest 5): {5 * round(force / 5)}")
print(f"finger separation (m): {separation:.3f}")

# %%
force_data = force_log.FindLog(grasp_context)
width_data = width_log.FindLog(grasp_context)
fig, (ax_force, ax_width) = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5))
ax_force.plot(force_data.sample_times(), force_data.data()[0])
ax_force.set_ylabel("grip force (N)")
ax_width.plot(width_data.sample_times(), width_data.data()[0])
ax_width.set_ylabel("finger separation (m)")
ax_width.set_xlabel("time (s)")
for ax in (ax_force, ax_width):
    ax.axvline(4.5, color="k", linestyle="--", linewidth=1)
    ax.grid(True)
plt.show()

# %% [markdown]
# The fingers stop at 0.066 m, the can's diameter, and stay there while the arm
# lifts. The grip force is not the 40 N of `wsg_force_limit`: the WSG's position
# controller pulls the fingers towards the commanded separation like a spring of
# 200 N/m, so with the fingers held 0.066 m short of the command it squeezes
# with about 200 x 0.066 = 13 N; the limit only caps it. That is plenty:
# with a friction coefficient near 1 on each of two fingers, friction can
# carry roughly 25 N, seven times the can's weight (0.35 kg, 3.4 N).
#
# ## Exercises
#
# Each exercise is a notebook in `exercises/`: a working diagram with one part
# left for you to write, and a last cell, `self_check`, that grades yours on the
# spot with the autograder's own checks. This chapter's:
#
# - `exercises/station/scenario.ipynb`: a scenario written as data: the setup,
#   objects placed on the shelves, the table or the bins, and a camera looking
#   at a given point;
# - `exercises/station/diff_ik.ipynb`: the pseudo-inverse controller inside the
#   teleoperation above: a task-space plan of the gripper tracked through
#   differential IK.
#
# ## What comes next
#
# The cameras' depth images are the raw material of perception. The next
# chapter (thesis chapter 4) turns them into point clouds, merges the three cameras'
# views, and finds an object's pose in them.
