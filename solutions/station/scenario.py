# ---
# jupyter:
#   autograder:
#     exercise: station/scenario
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
# # Exercise: a scene of the station, as data
#
# Chapter 2 built the station from a scenario: what stands on the table is not code but data,
# a YAML file (or a dict) that `LoadScenario` reads into typed dataclasses (`Scenario`,
# `Manipuland`, `Pose`, `Camera`) and `MakeManipulationStation` turns into the Diagram. Here you
# write the scenario of a scene someone asks for: "the potted meat can on the top shelf, 5 cm
# towards the back, turned 40 degrees; the gelatin box beside it; a camera over there, looking
# at the shelf".
#
# You write one function, `make_scenario(request)`, in the cell under **Your function**. It
# takes a **request** (a dict, below) and returns the **scenario** of that scene, as YAML text or
# as a dict in `LoadScenario`'s format. Everything else in this notebook already works. The last
# cell, the **self-check**, scores your function with the autograder's own checks.
#
# **The request.**
#
# | key | what |
# | --- | --- |
# | `setup` | `cabinet` or `clutter_bins` |
# | `cabinet_doors_open_deg` | (the cabinet only) each door's opening, in degrees, left then right |
# | `objects` | a list; each object has a `name` (the name its model instance must have), a `model` (a YCB name), a `surface` it stands on (`table`, `bottom_shelf`, `middle_shelf`, `top_shelf`, `bin1`, `bin2`), a `frame` (`surface` or `world`), and `x`, `y` (m) and `yaw` (rad) in that frame |
# | `camera` | its `name`, its `position` and the `target` point it looks at (world frame, m) |
#
# Each object **stands upright** on its surface: its bottom down and on the surface's top, its
# centre at (`x`, `y`) in the frame `frame`, either the surface's frame $S$ (origin at the
# centre of the surface's top face, $+z$ up) or the world frame $W$. `yaw` is the turn about
# the vertical from that frame's $x$ axis to the object's $x$ axis. The camera is the scene's
# only camera: at `position`, its optical axis through `target`, its image upright.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel and
# calls your `make_scenario` on three requests of its own (drawn for you: which objects, where,
# which doors open, which camera): objects on the cabinet's shelves in the shelves' frames,
# objects on the table in the world frame, and objects in the two bins in the bins' frames. For
# each it loads your scenario with `LoadScenario`, builds the station with
# `MakeManipulationStation`, and simulates 0.4 s with the arm held still (nothing is rendered).
#
# | check | points | what |
# | --- | --- | --- |
# | `loads` | 1.5 | each scenario loads and the station builds from it (no object starts inside something); a `ScenarioError`'s message is your feedback |
# | `models` | 1 | the request's setup and door angles; its objects, each model under its name, nothing more |
# | `rests` | 2 | each object placed on its surface (not dropped from above it), and after 0.4 s upright, at rest, standing on it (not fallen, not pushed away) |
# | `position` | 2 | each object's (x, y) after settling within 5 mm of the requested (none beyond 3 cm) |
# | `yaw` | 1.5 | each object's yaw after settling within 2 degrees of the requested (none beyond 10) |
# | `camera` | 1.5 | the camera's pose $X_{WC}$: at the position, its optical axis ($+z$) at the target, its image upright |
# | `ports` | 0.5 | the station's ports: the robot's and the camera's images, no other camera's |
#
# Your function must be your own: returning the autograder's reference scenario scores 0.

# %%
import numpy as np
import yaml
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from autograder import self_check
from manipulation.models import YCB_OBJECTS
from manipulation.planning.geometry import station_surfaces
from manipulation.station import (
    SETUPS,
    LoadScenario,
    MakeManipulationStation,
    ScenarioError,
    iiwa_initial_position,
)

# %% [markdown]
# ## The surfaces and their frames
#
# A surface's frame $S$ sits at the centre of its top face, $+z$ up; its $x$ and $y$ are the
# surface's own. The library reads them from the setup's collision boxes
# (`station_surfaces`); here they are for both setups, each as the pose $X_{WS}$. The cabinet
# faces the robot, so its shelves' frames are turned half a turn about the vertical from the
# world's ($S$'s $+x$ points out of the cabinet, towards the robot), and each bin is turned too.


# %%
# NBVAL_CHECK_OUTPUT
def setup_surfaces(setup: str) -> dict:
    """{surface name: X_WS} of a setup, read from the station's collision geometry."""
    station = MakeManipulationStation(LoadScenario(data={"setup": setup, "cameras": []}))
    found = station_surfaces(station.plant(), station.scene_graph().model_inspector())
    return {name: s.X_WS for name, s in found.items()}


SURFACE_FRAMES = {setup: setup_surfaces(setup) for setup in SETUPS}
print("setup         surface        p_WS (m)                   yaw of S (deg)")
for setup, frames in SURFACE_FRAMES.items():
    for name, X_WS in frames.items():
        p = np.round(X_WS.translation(), 4) + 0.0
        yaw = np.degrees(RollPitchYaw(X_WS.rotation()).yaw_angle())
        print(f"{setup:12s}  {name:13s}  {str(p):25s}  {round(yaw) + 0:5d}")

# %% [markdown]
# ## The objects, standing upright
#
# A YCB model's frame $O$ is at the centre of its bounding box, and its $+y$ axis points to
# its **bottom** (`manipulation/models/__init__.py`). So an object stands upright when $O$'s
# $y$ points straight down: rolled $-90$ degrees about $x$, `rpy_deg: [-90, 0, yaw]` as in the
# shipped `cabinet.scenario.yaml`, where the yaw (in degrees: a `Pose` takes `rpy_deg`) turns
# the object about the vertical afterwards. Standing so, an object is `dims[1]` tall, and its
# centre is half that above the surface it stands on. `LoadScenario` refuses an object that
# starts more than 1 mm inside something, so leave a millimetre under it: it drops onto its
# surface when the simulation starts.

# %%
# NBVAL_CHECK_OUTPUT
for model, info in YCB_OBJECTS.items():
    print(f"{model:22s} standing upright: {info['dims'][1]:.3f} m tall")


# %% [markdown]
# ## Your function
#
# Build the scenario from the request: the setup (and the cabinet's doors), one manipuland per
# object (its `model`, its `name`, and its `pose`: `xyz` and `rpy_deg` in the world frame), and
# the one camera (`pose` with `xyz` and `look_at`, the point its $+z$ looks at; the image then
# stays upright). For an object in the surface's frame, $p_{WO} = X_{WS}\,p_{SO}$, and its yaw
# in the world adds the surface's own.


# %% tags=["exercise"]
def make_scenario(request: dict) -> dict:
    """The scenario (a dict in LoadScenario's format, or YAML text) of a request."""
    # BEGIN SOLUTION: return the scenario of the request (a dict or YAML text)
    frames = SURFACE_FRAMES[request["setup"]]
    manipulands = []
    for obj in request["objects"]:
        X_WS = frames[obj["surface"]]
        half_height = YCB_OBJECTS[obj["model"]]["dims"][1] / 2  # upright, its y is vertical
        if obj["frame"] == "surface":
            p_WO = X_WS @ np.array([obj["x"], obj["y"], half_height + 0.001])
            yaw_W = obj["yaw"] + RollPitchYaw(X_WS.rotation()).yaw_angle()
        else:
            p_WO = np.array([obj["x"], obj["y"], X_WS.translation()[2] + half_height + 0.001])
            yaw_W = obj["yaw"]
        manipulands.append(
            {
                "model": obj["model"],
                "name": obj["name"],
                # Upright: rolled -90 degrees about x (the model's y, its bottom, down), then
                # turned about the vertical.
                "pose": {"xyz": p_WO.tolist(), "rpy_deg": [-90.0, 0.0, float(np.degrees(yaw_W))]},
            }
        )
    camera = request["camera"]
    scenario = {
        "setup": request["setup"],
        "manipulands": manipulands,
        "cameras": [
            {
                "name": camera["name"],
                "pose": {"xyz": camera["position"], "look_at": camera["target"]},
            }
        ],
    }
    if "cabinet_doors_open_deg" in request:
        scenario["cabinet_doors_open_deg"] = request["cabinet_doors_open_deg"]
    return scenario
    # END SOLUTION


# %% [markdown]
# ## Trying it
#
# A request of our own: the soup can on the middle shelf, 4 cm towards the shelf's front and
# turned 30 degrees in the shelf's frame, and the mustard bottle on the table, in the world's,
# both doors wide open, and a camera in front of the cabinet looking at the middle shelf.
# Your scenario, as `LoadScenario` reads it back:

# %%
EXAMPLE = {
    "setup": "cabinet",
    "cabinet_doors_open_deg": [90.0, 90.0],
    "objects": [
        {
            "name": "soup",
            "model": "005_tomato_soup_can",
            "surface": "middle_shelf",
            "frame": "surface",
            "x": 0.04,
            "y": 0.0,
            "yaw": 0.524,
        },
        {
            "name": "mustard",
            "model": "006_mustard_bottle",
            "surface": "table",
            "frame": "world",
            "x": 0.55,
            "y": 0.15,
            "yaw": -1.2,
        },
    ],
    "camera": {"name": "shelf_view", "position": [0.3, -0.25, 0.6], "target": [0.86, 0.0, 0.34]},
}
answer = make_scenario(EXAMPLE)
print(answer if isinstance(answer, str) else yaml.safe_dump(answer, sort_keys=False))
try:
    scenario = LoadScenario(data=answer)
    station = MakeManipulationStation(scenario)
except ScenarioError as e:
    print("ScenarioError:", e)
    raise

# %% [markdown]
# The station, simulated for 0.4 s with the arm held where it starts, as the grader does: each
# object should have dropped its millimetre onto its surface and stay where it was asked to.


# %%
# NBVAL_CHECK_OUTPUT
def settle(station, scenario, duration=0.4):
    """Simulates the station `duration` s, the arm held where it starts; the simulator."""
    context = station.CreateDefaultContext()
    station.GetInputPort("iiwa_position").FixValue(context, iiwa_initial_position(scenario))
    station.GetInputPort("iiwa_feedforward_torque").FixValue(context, np.zeros(7))
    station.GetInputPort("wsg_position").FixValue(context, [scenario.wsg_initial_position])
    station.GetInputPort("wsg_force_limit").FixValue(context, [40.0])
    simulator = Simulator(station, context)
    simulator.AdvanceTo(duration)
    return simulator


simulator = settle(station, scenario)
plant = station.plant()
plant_context = plant.GetMyContextFromRoot(simulator.get_context())
for name, body in station.manipuland_bodies().items():
    X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
    yaw = np.degrees(np.arctan2(X_WO.rotation().matrix()[1, 0], X_WO.rotation().matrix()[0, 0]))
    print(f"{name:8s} at {np.round(X_WO.translation(), 3) + 0.0} m, yaw {round(yaw) + 0} deg")
X_WC = station.camera_pose(EXAMPLE["camera"]["name"])
print("camera at", np.round(X_WC.translation(), 3) + 0.0, "m, looking along", end=" ")
print(np.round(X_WC.rotation().matrix()[:, 2], 3) + 0.0)

# %% [markdown]
# ## Self-check
#
# This runs the autograder's checks on your `make_scenario` (on the requests of the common
# variant; the autograder draws your own).

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("station/scenario", make_scenario)

# %% [markdown]
# ## Going further
#
# - The clutter scenario drops its objects at `random_pose`s drawn from the scenario's seed.
#   Write a request format for "any three objects somewhere in bin 1" and turn it into a
#   scenario with `random_pose`: which of the checks above could still be graded?
# - A camera on the real station is where its calibration says it is. How far must
#   `position` be off for the perception chapter's point clouds of two cameras to stop lining up
#   on the shelf's edge?
# - The cabinet's doors at 45 degrees reach over the table: which spots of the table does a
#   half-open door rule out, and how would `LoadScenario` tell you?
