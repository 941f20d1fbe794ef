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
# # Chapter 5: System integration
#
# Chapters 2 to 4 built the pieces one at a time: the station, the perception
# pipeline that finds the objects, the behaviour tree that plans and the runner
# that plays its plans. Thesis chapter 6 puts them together: "Any two Drake
# Systems with a compatible input/output port type pair can be wired together"
# (6.1). This chapter does that, in three diagrams and one task:
#
# 1. the **full stack** (thesis fig. 6-1): cameras to poses to plans to motors;
# 2. its **perception half** on its own, checked against the simulator's ground
#    truth (fig. 6-2), and its **planning half** on ground truth (fig. 6-3,
#    which chapter 4 used);
# 3. the **stowing task with perception in the loop**, replayed in MeshCat;
# 4. **changing modules** (thesis 6.1.2): ground truth in place of the pose
#    estimator, a segmentation of your own in the refinement, and what happens
#    when a replacement does not fit;
# 5. a small **benchmark**: the task on ground truth against the task on
#    perception (thesis 6.2.1).
#
# Notation is monogram: $X_{WO}$ is the pose of object $O$ in the world frame
# $W$, $\hat X_{WO}$ an estimate of it, $X_{WG}$ the gripper's pose, $q$ the
# iiwa's joint angles. A *pose bundle* is a mapping from object names to poses
# $X_{WO}$, on an abstract port.

# %%
import logging
import os
import textwrap
from pathlib import Path

import matplotlib.pyplot as plt
from IPython.display import Markdown, display
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from tqdm.auto import tqdm

from manipulation.integration import (
    BuildFullStackDiagram,
    BuildGroundTruthPlanningDiagram,
    BuildPerceptionDiagram,
    CheckModulePorts,
    GroundTruthPoseBundle,
    MakeStationPoseEstimator,
    MakeStationPoseRefinement,
    ModulePortError,
)
from manipulation.integration.wiring import REFINEMENT_MODEL_POINTS
from manipulation.perception import MakePoseRefinement, segment_box_around_guess
from manipulation.planning import MakeStowingTree
from manipulation.planning.stowing import SOUP
from manipulation.tasks import run_stowing_with_perception
from manipulation.tasks.stowing import stowing_scenario
from manipulation.visualization import StartMeshcat, list_ports, show_port_graph

SHORT = os.environ.get("MANIPULATION_SHORT") == "1"  # the tests run the chapter short
# How many seeds section 6's benchmark runs, each on perception and on ground truth (see there
# for the time five seeds took here). Fewer for a quicker look; the tests run one.
NUM_SEEDS = 1 if SHORT else 5
output_dir = Path.cwd().parent / "output"  # this notebook runs in chapters/
output_dir.mkdir(exist_ok=True)
# The behaviours and the refinement log their set-backs as warnings; the results say what matters.
logging.getLogger("manipulation").setLevel(logging.ERROR)

# %% [markdown]
# One MeshCat for the chapter; open its URL in a tab and keep it open.

# %%
meshcat = StartMeshcat()

# %% [markdown]
# ## 1. The full stack (thesis fig. 6-1)
#
# Thesis 6.1.1 describes the diagram of a complete manipulation task:
#
# - each camera's depth and colour images go to a `DepthImageToPointCloud`, and
#   the three clouds to a `PointCloudConcatenation`, which merges them in the
#   world frame (chapter 3);
# - camera 0's colour image goes to the DOPE-like **pose estimator**, whose pose
#   bundle $\hat X_{WO}$ is the initial guess of **PoseRefinement**, which fits
#   each object's model points to the merged cloud (ICP);
# - the refined poses, with the arm's and the gripper's measured state, go to the
#   **BehaviorTree**, whose plans go to the **RobotPlanRunner**, whose commands
#   go back to the station; the tree sets the fingers directly (chapter 4).
#
# It uses only ports that a real station has too, so the same diagram runs on the
# hardware (`hardware=True`). This course adds one System between perception and
# the tree, the **ObjectPoseTracker**, for three reasons:
#
# - *Perception is slow.* One look (render three cameras, run the network, ICP
#   for six objects) costs about 1.5 s of wall time, and the tree ticks ten
#   times a second. The tracker samples the refined bundle every
#   `PERCEPTION_PERIOD` (1 s of simulated time) and holds it in between.
# - *The cameras see a held object badly* (the fingers hide it and pull ICP
#   towards them). When the fingers close on an object, the tracker fixes its
#   pose in the gripper, $X_{GO}$, and from then on reports
#   $X_{WO} = X_{WG}(q)\,X_{GO}$, as the thesis's `Holding` condition reasons.
# - *Nobody looks at the doors.* The thesis's perception finds objects only;
#   the doors' poses come from the station's measured state (a deliberate
#   simplification; on hardware, from the scenario).
#
# `BuildFullStackDiagram` builds it; every module is an argument (section 5).

# %%
scenario = stowing_scenario(cameras=None)  # the cabinet scenario, with its three cameras
full = BuildFullStackDiagram(scenario, MakeStowingTree)
show_port_graph(full.diagram)


# %% [markdown]
# The picture is large; the same wiring as text, one arrow per connection
# (`source.output -> destination.input`), in the order the Systems were added.
# These arrows are the figure's:


# %%
def print_wiring(diagram):
    """Every connection inside `diagram`, as source.output -> destination.input."""
    order = {system: i for i, system in enumerate(diagram.GetSystems())}
    rows = sorted(
        (
            order[src],
            int(j),
            order[dst],
            int(i),
            f"{src.get_name()}.{src.get_output_port(j).get_name()}",
            f"{dst.get_name()}.{dst.get_input_port(i).get_name()}",
        )
        for (dst, i), (src, j) in diagram.connection_map().items()
    )
    width = max(len(row[4]) for row in rows)
    for row in rows:
        print(f"{row[4]:<{width}} -> {row[5]}")


# %%
# NBVAL_CHECK_OUTPUT
print_wiring(full.diagram)

# %% [markdown]
# The tracker is the one System this chapter adds. Its ports:

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(full.tracker))

# %% [markdown]
# ## 2. Perception on its own (thesis fig. 6-2)
#
# "Sub-sections of Figure 6-1 are also useful on their own" (thesis 6.1.2). The
# perception half, with the arm held still, tests perception against the ground
# truth that only a simulator has. `BuildPerceptionDiagram` builds it from the
# same pieces (the same module arguments) and exports the results as ports: the
# estimator's bundle, the refined one, the merged cloud, the annotated image and
# the true poses.

# %%
perception = BuildPerceptionDiagram(scenario)
show_port_graph(perception.diagram)

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(perception.diagram))

# %% [markdown]
# One look, at $t = 0$: the scene the full stack's tracker sees at its first
# update. The outputs are computed when they are evaluated.

# %%
perception_simulator = Simulator(perception.diagram)
perception_simulator.Initialize()
perception_context = perception_simulator.get_context()
annotated = perception.diagram.GetOutputPort("annotated_image").Eval(perception_context)
errors = perception.errors(perception_context)

plt.figure(figsize=(8, 6))
plt.imshow(annotated.data[..., :3])
plt.title("camera 0, as the estimator sees it: each object found drawn as its cuboid")
plt.axis("off")
plt.show()


# %% [markdown]
# How far each pose is from the truth: the distance between the origins
# $\|p_{WO} - \hat p_{WO}\|$, the tilt between the true and estimated axes
# (the objects' $y$ axes: the can's axis of symmetry), and ADD-S, the mean
# distance from each model point at $\hat X_{WO}$ to the nearest model point at
# $X_{WO}$ (which ignores a turn that maps the shape onto itself; chapter 3).
# Millimetres and degrees, rounded to whole ones:


# %%
# NBVAL_CHECK_OUTPUT
def error_cells(error):
    return (
        f"{1000 * error['translation_m']:.0f} | {error['rotation_deg']:.0f} | "
        f"{1000 * error['add_m']:.0f}"
    )


rows = [
    "| object | estimate: mm | deg | ADD-S mm | refined: mm | deg | ADD-S mm |",
    "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
]
for name, error in errors.items():
    rows.append(f"| {name} | {error_cells(error['estimate'])} | {error_cells(error['refined'])} |")
display(Markdown("\n".join(rows)))

# %% [markdown]
# The estimator alone is off by centimetres (it finds 2D keypoints in one image
# and solves for the pose, so depth is its weak direction); the refinement, with
# the depth images of three cameras, brings every pose to a few millimetres but
# one. The gelatin box on the top shelf ends up 18 mm too low: the box of points
# kept around its guess holds the shelf's board under it too, and ICP pulls the
# small box down into the board's points (chapter 3's shelf-aware segmentation
# exists for this). The can, which the task is about, is within a millimetre or
# two. Thesis 4.2.4 compares segmentation functions in this diagram; section 5
# does too.

# %% [markdown]
# ## 3. Planning on ground truth (thesis fig. 6-3)
#
# The other half: the simulator's true poses (the station's `body_poses`,
# through a `GroundTruthPoseBundle`) in place of perception and tracker, so that
# a planner can be developed on its own. Chapter 4 ran the stowing task on it.
# It "can only be used in simulation" (thesis 6.1.2): a real station has no
# `body_poses`.

# %%
ground_truth = BuildGroundTruthPlanningDiagram(stowing_scenario(), MakeStowingTree)
show_port_graph(ground_truth.diagram)

# %%
# NBVAL_CHECK_OUTPUT
print_wiring(ground_truth.diagram)

# %% [markdown]
# Its planning half is the full stack's, arrow for arrow (the same code,
# `AddPlanning`, builds both); only the source of the pose bundle differs. The
# Systems each diagram has and the other has not:

# %%
# NBVAL_CHECK_OUTPUT
full_names = {s.get_name() for s in full.diagram.GetSystems()}
ground_truth_names = {s.get_name() for s in ground_truth.diagram.GetSystems()}
print("only in the full stack:  ", sorted(full_names - ground_truth_names))
print("only on ground truth:    ", sorted(ground_truth_names - full_names))
print("in both:                 ", sorted(full_names & ground_truth_names))

# %% [markdown]
# ## 4. Stowing with perception in the loop
#
# Chapter 4's task, pick the soup can off the table and put it on the
# cabinet's bottom shelf, now on the full stack: the tree knows the can only
# from the cameras. `run_stowing_with_perception` builds the diagram of section
# 1 with the stowing tree of thesis fig. 5-1 and simulates until the tree reports
# SUCCESS (or 40 s), and judges the result on the simulator's ground truth
# (which the stack never sees). Seed 0 places the can at the spot chapter 4's
# seed 0 did. This is the chapter's long cell: a minute or two, since every look
# costs more than a second of wall time (a bar follows the simulated time; the
# run ends once the can has settled, long before 40 s). MeshCat records the run;
# the recording is saved as a standalone HTML file too.

# %%
meshcat.Delete()
meshcat.DeleteRecording()
stowed = run_stowing_with_perception(seed=0, meshcat=meshcat, progress=True)
html = output_dir / "05_stowing_with_perception.html"
html.write_text(meshcat.StaticHtml(), encoding="utf-8")
print("recording:", html.resolve())
print(
    f"wall time {stowed.wall_time:.0f} s for {stowed.time:.1f} s simulated; "
    f"{stowed.perception_updates} perception updates, {stowed.perception_wall_time:.0f} s of it"
)
e = stowed.first_pose_error
print(
    f"the can at the first look: {1000 * e['translation_m']:.1f} mm, "
    f"axis {e['rotation_deg']:.1f} deg, ADD-S {1000 * e['add_m']:.1f} mm"
)

# %%
# NBVAL_CHECK_OUTPUT
print("success:", stowed.success, "| the can rests on:", stowed.on)
print(f"done at t = {stowed.time:.0f} s (simulated, to the nearest second)")
print("the robot never touched the table:", stowed.min_table_distance > 0.0)

# %% [markdown]
# The tree at the end (as in chapter 4: `✓` SUCCESS, `-` not ticked since it
# last finished):

# %%
print(stowed.tree)


# %% [markdown]
# ## 5. Changing modules (thesis 6.1.2)
#
# "A big advantage of using Drake Systems is being able to replace any
# individual System within a Diagram with a new System simply by rewiring the
# ports." Every module of the builders is an argument: a System, or a function
# that makes one from the station. The builder wires it in by its port names,
# after checking them against the contract table (`MODULE_PORTS`, docs/design.md's
# table of Systems and ports).
#
# ### Ground truth in place of the pose estimator
#
# A `GroundTruthPoseBundle` has a `pose_bundle` output like the estimator's, and
# reads the station's `body_poses` instead of an image: exact poses, at no cost.
# Without a refinement (`refinement=None`) nothing needs the point clouds, and
# the builder leaves them out:


# %%
def exact_poses(station):
    return GroundTruthPoseBundle(station.plant())


exact = BuildFullStackDiagram(
    scenario, MakeStowingTree, pose_estimator=exact_poses, refinement=None
)

# %%
# NBVAL_CHECK_OUTPUT
exact_names = {s.get_name() for s in exact.diagram.GetSystems()}
print("left out:", sorted(full_names - exact_names))
print("swapped in:", sorted(exact_names - full_names))
print_wiring(exact.diagram)

# %% [markdown]
# Everything after the estimator is unchanged: the tracker, the tree, the
# runner.
#
# ### Modules from a menu
#
# Pick a pose estimator and a refinement from the menus, and a seed (where the
# can starts), then press **Build and run**: the builder wires the modules you
# picked (the systems it swapped in and left out are listed), and the stowing
# task runs on that diagram. A run on the DOPE-style network with ICP renders
# the three cameras every perception period and takes a few minutes here; ground
# truth without refinement renders nothing and takes well under a minute.

# %%
import ipywidgets as widgets

ESTIMATORS = {"DOPE-style network": MakeStationPoseEstimator, "ground truth": exact_poses}
REFINEMENTS = {"ICP (PoseRefinement)": MakeStationPoseRefinement, "none": None}
estimator_menu = widgets.Dropdown(options=list(ESTIMATORS), description="estimator")
refinement_menu = widgets.Dropdown(options=list(REFINEMENTS), description="refinement")
seed_box = widgets.BoundedIntText(value=0, min=0, max=999, description="seed")
run_button = widgets.Button(description="Build and run")
run_view = widgets.Output()
menu_runs = []  # (the modules' names, the systems swapped in, left out, the run's result)


def build_and_run(button=None):
    """Builds the full stack with the menus' modules, runs the task, lists what changed."""
    modules = dict(
        pose_estimator=ESTIMATORS[estimator_menu.value],
        refinement=REFINEMENTS[refinement_menu.value],
    )
    with run_view:
        run_view.clear_output()
        print(f"{estimator_menu.value} + {refinement_menu.value}, seed {seed_box.value}")
        result = run_stowing_with_perception(seed=seed_box.value, progress=True, **modules)
        names = set(result.systems)
        swapped_in, left_out = sorted(names - full_names), sorted(full_names - names)
        print("swapped in:", swapped_in, "| left out:", left_out)
        print(f"success: {result.success}; the can rests on {result.on}")
        print(f"wall time {result.wall_time:.0f} s for {result.time:.1f} s simulated")
    menu_runs.append(((estimator_menu.value, refinement_menu.value), swapped_in, left_out, result))


run_button.on_click(build_and_run)
display(widgets.VBox([estimator_menu, refinement_menu, seed_box, run_button, run_view]))

# %% [markdown]
# The tests pick ground truth and no refinement, seed 0, and press the button
# from code (a click from code does what a click does):

# %%
estimator_menu.value, refinement_menu.value, seed_box.value = "ground truth", "none", 0
run_button.click()
(picked, swapped_in, left_out, exact_run) = menu_runs[-1]
print(f"wall time {exact_run.wall_time:.0f} s for {exact_run.time:.1f} s simulated")

# %%
# NBVAL_CHECK_OUTPUT
print("picked:", picked, "| swapped in:", swapped_in, "| left out:", left_out)
print("success:", exact_run.success, "| the can rests on:", exact_run.on)
print(f"done at t = {exact_run.time:.0f} s (simulated, to the nearest second)")

# %% [markdown]
# ### A segmentation of your own in the refinement
#
# PoseRefinement cuts each object's points out of the scene cloud with a
# *segmentation* function, then aligns the model with them (thesis 4.2.4). Both
# functions are per object and replaceable; a segmentation has the signature
#
#     segment(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)
#
# (the scene's points in $W$ and their colours, the object's model points in its
# frame $M$, the estimator's guess $\hat X_{WM}$). The default keeps the points in
# a box around the guess, the table's top included, and leaves ICP to ignore
# them. Ours drops every point within 2 mm of the table's top ($z = 0$ in $W$),
# for the can only. As the thesis does, we compare it in the perception diagram
# of section 2, with the same number of model points as the default:

# %%
kept = {}


def above_the_table(p_W, colors, p_M, X_WM_init):
    p, c = segment_box_around_guess(p_W, colors, p_M, X_WM_init)
    keep = p[2] > 0.002
    kept["box"], kept["above the table"] = p.shape[1], int(keep.sum())
    return p[:, keep], c[:, keep]


def refined_can(diagram, simulator):
    # p_WO - p_WO_true of the refined can (m), and its pose errors.
    context = diagram.diagram.GetMyContextFromRoot(simulator.get_context())
    X_true = diagram.diagram.GetOutputPort("ground_truth_pose_bundle").Eval(context)[SOUP]
    X_refined = diagram.diagram.GetOutputPort("refined_pose_bundle").Eval(context)[SOUP]
    return X_refined.translation() - X_true.translation(), diagram.errors(context)[SOUP]["refined"]


objects = list(dict.fromkeys(m.model for m in scenario.manipulands))
custom = BuildPerceptionDiagram(
    scenario,
    refinement=lambda station: MakePoseRefinement(
        objects, segmentations={SOUP: above_the_table}, num_points=REFINEMENT_MODEL_POINTS
    ),
)
custom_simulator = Simulator(custom.diagram)
custom_simulator.Initialize()
cans = {
    "default segmentation": refined_can(perception, perception_simulator),
    "above the table": refined_can(custom, custom_simulator),
}

# %%
# NBVAL_CHECK_OUTPUT
print(
    f"the box around the guess holds {kept['box']} points; "
    f"{kept['above the table']} of them are above the table"
)
for label, (offset, e) in cans.items():
    print(
        f"{label:>22}: the can {1000 * e['translation_m']:.1f} mm from the truth "
        f"(height {1000 * offset[2]:+.1f} mm), ADD-S {1000 * e['add_m']:.1f} mm"
    )


# %% [markdown]
# Three quarters of the box's points were the table's, and yet the can comes
# out *worse* without them, about 3 mm too high. The table's points were not only
# clutter: ICP pairs model points of the can's bottom with them, and that
# fixes the can's height. Without them the height rests on the lid alone. This
# is what the perception diagram is for: measure a module against the truth
# before it goes into the stack. (The other objects kept the default
# segmentation, and the same poses.) Once it is good, the same argument runs the
# task on it: `run_stowing_with_perception(refinement=...)`, or
# `BuildFullStackDiagram(..., refinement=...)`.
#
# ### A replacement that does not fit
#
# A System whose ports do not match is refused before anything is wired, with a
# message that names each port, what the builder expected and what it got. Here
# an estimator written the wrong way round, a 3-vector where the image goes and a
# vector where the pose bundle comes out:


# %%
class VectorImageEstimator(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("rgb_image", 3)
        self.DeclareVectorOutputPort("pose_bundle", 1, lambda context, output: None)


# %%
# NBVAL_CHECK_OUTPUT
try:
    BuildFullStackDiagram(scenario, MakeStowingTree, pose_estimator=VectorImageEstimator())
except ModulePortError as error:
    print(textwrap.fill(f"ModulePortError: {error}", 96))

# %% [markdown]
# The same check guards the hardware: ground truth fits the simulated station,
# and the check refuses it for a real one, which has no `body_poses`
# (`simulation=False`, as `BuildFullStackDiagram(..., hardware=True)` checks):

# %%
# NBVAL_CHECK_OUTPUT
truth = GroundTruthPoseBundle(full.station.plant())
CheckModulePorts("pose_estimator", truth)
print("in simulation: fits")
try:
    CheckModulePorts("pose_estimator", truth, simulation=False)
except ModulePortError as error:
    print(textwrap.fill(f"on hardware: {error}", 96))

# %% [markdown]
# ## 6. A small benchmark: ground truth against perception
#
# How much does perception cost the task? The stowing task on the full stack,
# once with the perception of section 1 and once with exact poses in its place
# (section 5), both with the same tracker, tree and runner, over seeded spots of
# the can on the table. The runs of sections 4 and 5 are seed 0's rows.
# `NUM_SEEDS`, at the top of the chapter, says how many seeds: five by default,
# 208 s here for the eight runs beyond seed 0's; the tests run one.

# %%
seeds = list(range(NUM_SEEDS))
stacks = {"perception": dict(), "ground truth": dict(pose_estimator=exact_poses, refinement=None)}
runs = {(0, "perception"): stowed, (0, "ground truth"): exact_run}
for seed, name in tqdm(
    [(s, n) for s in seeds for n in stacks if (s, n) not in runs], desc="stowing runs"
):
    runs[seed, name] = run_stowing_with_perception(seed=seed, **stacks[name])
print("wall time per run (s):", {f"{s}, {n}": round(r.wall_time) for (s, n), r in runs.items()})
print(
    "realtime factor:", {f"{s}, {n}": round(r.time / r.wall_time, 2) for (s, n), r in runs.items()}
)

# %% [markdown]
# Success, and the simulated time until the tree reported it, to the nearest
# second:

# %%
# NBVAL_CHECK_OUTPUT
rows = ["| seed | poses | success | time (s) | can ends on |", "| --- | --- | --- | --- | --- |"]
for seed in seeds:
    for name in stacks:
        r = runs[seed, name]
        rows.append(f"| {seed} | {name} | {r.success} | {r.time:.0f} | {r.on} |")
display(Markdown("\n".join(rows)))

# %% [markdown]
# On this scene, perception costs the task no simulated time worth mentioning:
# the can's refined pose is within a millimetre or two, and once the can is in
# the hand the tracker follows it from the hand, so the tree's plans are nearly
# the ones it makes on exact poses. It costs a lot of *wall* time: the stack
# looks once a second, and each look takes longer than the second it covers.
#
# **The clutter-clearing benchmark.** Thesis 6.2.1 proposes the station as a
# benchmark platform, with clutter clearing as the task: move every object from
# one bin into the other. It runs from the command line, over many seeds in
# parallel worker processes (or a Dask cluster, thesis 6.2.2: cloud simulation),
# with ground truth, full perception or both:
#
#     .venv/bin/python -m manipulation.tasks.benchmark --num-seeds 20 --workers 2 --perception both
#
# It writes a CSV file, a Markdown table and a plot of the cleared fraction per
# seed (`--help` lists the options). A run takes minutes, so it is not run here.
#
# **The headless demo.** `.venv/bin/python -m manipulation.tasks.demo`
# runs section 4's task on the shipped scene without a display, with a progress
# bar, and leaves the MeshCat replay, the estimator's annotated first look and a
# summary in `output/demo/`.
#
# ## Things to try
#
# - Look less often: `run_stowing_with_perception(perception_period=2.0)`. How
#   much wall time does it save, and when does the task start to fail?
# - Run the task with section 5's segmentation:
#   `run_stowing_with_perception(seed=0, refinement=lambda station: MakePoseRefinement(objects, segmentations={SOUP: above_the_table}))`.
# - The estimator without the refinement (`refinement=None`): centimetre
#   errors. Does the grasp still work?
# - `BuildPerceptionDiagram(scenario, show_point_cloud=True, meshcat=meshcat)`
#   draws the merged cloud in MeshCat.
#
# ## Exercises
#
# Each exercise is a notebook in `exercises/`: a working diagram with one part
# left for you to write, and a last cell, `self_check`, that grades yours on the
# spot with the autograder's own checks. As in section 5, yours
# replaces one System of a working diagram. This chapter's:
#
# - `exercises/integration/pose_estimator_swap.ipynb`: a pose estimator of your
#   own in the full stack;
# - `exercises/integration/robust_tree.ipynb`: a stowing tree that recovers from
#   the knock-out, graded in simulation;
# - `exercises/integration/clutter_grasp.ipynb`: grasp selection from the point
#   cloud in the clutter bins, graded by the objects cleared (a leaderboard).
#
# ## What comes next
#
# The course ends here; the exercises above, and the things to try, go on.
