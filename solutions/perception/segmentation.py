# ---
# jupyter:
#   autograder:
#     exercise: perception/segmentation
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
# # Exercise: segmenting the mustard bottle and the far potted meat can
#
# `PoseRefinement` (thesis section 4.2.4) improves the pose estimator's guess of each object in
# two steps: a **segmentation** cuts the object's points out of the scene's merged point cloud,
# and ICP moves the object's model points onto them. Its default segmentation keeps every point
# in a box around the guess. On the cabinet scene that is not good enough for two objects
# (thesis figs. 4-12 and 4-13): the **mustard bottle**, whose box also holds the table, the
# cabinet and the door, and the **potted meat can** on the lower shelf, far from the estimator's
# camera, whose guess can be so far off that the default box misses most of the can.
#
# In this exercise you write both segmentations and drop them into PoseRefinement. You write two
# functions in the cell under **Your segmentations**; everything else in this notebook already
# works. The last cell, the **self-check**, scores them with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your `SEGMENTATIONS` out of it and calls each function on two cabinet scenes this notebook never
# sees (the shipped one with every object nudged by a centimetre or two, and one with the two
# objects moved elsewhere, at poses drawn at random and kept secret), from a near guess (about
# 2 cm and 10° off) and a far one (about 9 cm sideways and 10° off). It compares the points you keep with the
# object's true points (the simulator's label images say which pixel shows which object; only the
# grader has them), relative to the reference segmentation's, and runs PoseRefinement with your
# function to compare the refined pose with the truth (ADD-S), relative to the pose the reference
# segmentation gives:
#
# | check | points | what |
# | --- | --- | --- |
# | `mustard_recall` | 1.5 | you keep as many of the bottle's points as the reference |
# | `mustard_precision` | 1.5 | as few points of other things as the reference |
# | `mustard_pose` | 2 | PoseRefinement with yours refines the bottle's pose as well |
# | `meat_recall` | 1.5 | as many of the can's points as the reference |
# | `meat_precision` | 1.5 | as few points of other things as the reference |
# | `meat_pose` | 2 | PoseRefinement with yours refines the can's pose as well |
#
# Your functions must be your own: they may not call the library's segmentations or the building
# blocks that would do the exercise for you (`segment_mustard_by_colour`,
# `segment_potted_meat_near_shelf`, `segment_box_around_guess`, `in_box`, `is_yellow`,
# `remove_statistical_outliers`; a function that does scores 0). NumPy, OpenCV (`cv2`) and
# `scipy.spatial.cKDTree` are yours to use.

# %%
import cv2
import matplotlib.pyplot as plt
import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial import cKDTree

from autograder import self_check
from manipulation.models import YCB_OBJECTS
from manipulation.perception import (
    AddPointCloudPipeline,
    MakePoseRefinement,
    model_point_cloud,
    pose_error,
)
from manipulation.perception.segmentation import CABINET_SHELF_TOPS_Z
from manipulation.station import MakeManipulationStation
from manipulation.visualization import show_port_graph

MUSTARD, MEAT = "006_mustard_bottle", "010_potted_meat_can"


# %% [markdown]
# ## The diagram you will drop your functions into
#
# The station's three cameras, the course's point-cloud pipeline (one merged, coloured cloud in
# the world frame W), and a `PoseRefinement` for the two objects. Its `pose_bundle` input, the
# guesses $X_{WM}$ a pose estimator would give, is exported, so that we can try any guess.
# `PoseRefinement` takes one segmentation function per object, in a dict
# `{object name: function}`; an object without one gets the default box.


# %%
def build_diagram(segmentations=None):
    """The station, its point-cloud pipeline and a PoseRefinement for the mustard and the potted
    meat with `segmentations` ({name: function}; None: the default box for both)."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeManipulationStation("cabinet"))
    cloud = AddPointCloudPipeline(builder, station)
    refinement = builder.AddNamedSystem(
        "pose_refinement", MakePoseRefinement([MUSTARD, MEAT], segmentations=segmentations)
    )
    builder.Connect(cloud, refinement.GetInputPort("point_cloud"))
    builder.ExportInput(refinement.GetInputPort("pose_bundle"), "pose_bundle")
    builder.ExportOutput(refinement.GetOutputPort("refined_pose_bundle"), "refined_pose_bundle")
    for name in (MUSTARD, MEAT):
        builder.ExportOutput(
            refinement.GetOutputPort(f"segmented_point_cloud_{name}"), f"segmented_{name}"
        )
    builder.ExportOutput(cloud, "point_cloud")
    return builder.Build(), station


default_diagram, station = build_diagram()
show_port_graph(default_diagram)

# %% [markdown]
# The simulator knows the true poses (a real robot does not); the guesses below are the truth
# moved and turned, as a pose estimator's errors would be: a *near* guess 2 cm and 10° off, and a
# *far* one 9 cm sideways. Refining from each with the default box shows the problem: around the
# mustard's far guess the box holds mostly the table, the cabinet and the door, and ICP settles on
# them.

# %%
contexts = {id(default_diagram): default_diagram.CreateDefaultContext()}
plant = station.plant()
plant_context = plant.GetMyContextFromRoot(contexts[id(default_diagram)])
truth = {
    name: plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(YCB_OBJECTS[name]["body"]))
    for name in (MUSTARD, MEAT)
}
model_points = {name: model_point_cloud(name) for name in (MUSTARD, MEAT)}


def moved(X, distance, horizontal, seed, angle_deg=10.0):
    """X moved by `distance` (m; sideways only if `horizontal`) and turned by `angle_deg`, in
    seeded random directions."""
    rng = np.random.default_rng(seed)
    u, axis = rng.normal(size=(2, 3))
    if horizontal:
        u[2] = 0.0
    R = RotationMatrix(AngleAxis(np.radians(angle_deg), axis / np.linalg.norm(axis)))
    return RigidTransform(X.rotation() @ R, X.translation() + distance * u / np.linalg.norm(u))


guesses = {
    "near": {
        MUSTARD: moved(truth[MUSTARD], 0.02, False, 0),
        MEAT: moved(truth[MEAT], 0.02, False, 0),
    },
    "far": {MUSTARD: moved(truth[MUSTARD], 0.09, True, 1), MEAT: moved(truth[MEAT], 0.09, True, 0)},
}


def refine(diagram, bundle):
    """The refined poses and the segmented clouds of `diagram` from the guesses `bundle`. (One
    context per diagram: a new bundle invalidates the refinement only, not the cameras' images
    and the point cloud, which Drake keeps in the context's cache.)"""
    if id(diagram) not in contexts:
        contexts[id(diagram)] = diagram.CreateDefaultContext()
    context = contexts[id(diagram)]
    diagram.GetInputPort("pose_bundle").FixValue(context, bundle)
    refined = diagram.GetOutputPort("refined_pose_bundle").Eval(context)
    segmented = {name: diagram.GetOutputPort(f"segmented_{name}").Eval(context) for name in bundle}
    return refined, segmented


def add_s(name, X):
    return pose_error(truth[name], X, model_points[name], symmetric=True)["add_m"]


def report(diagram, label):
    """Prints the ADD-S of the guesses and of the refined poses (mm), and returns the segmented
    clouds."""
    clouds = {}
    for kind, bundle in guesses.items():
        refined, segmented = refine(diagram, bundle)
        for name in bundle:
            print(
                f"{label:<10}{kind:<6}{name:<22}guess {1000 * add_s(name, bundle[name]):5.1f} mm"
                f"  refined {1000 * add_s(name, refined[name]):5.1f} mm"
                f"  ({segmented[name].size()} points)"
            )
            clouds[kind, name] = segmented[name]
    return clouds


default_clouds = report(default_diagram, "box")


# %% [markdown]
# ## Your segmentations
#
# Every segmentation has the signature PoseRefinement calls:
#
# ```
# segment(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)
# ```
#
# `p_W` is the scene's points in the world frame, a (3, N) float array (one point per column, the
# layout of a `PointCloud`'s `xyzs()`); `colors` their RGB colours, (3, N) uint8; `p_M` the
# object's model points in its own frame M, (3, M); `X_WM_init` the guess, a `RigidTransform`.
# Return the columns of `p_W` and of `colors` you keep, with one boolean mask: `p_W[:, keep]`,
# `colors[:, keep]`. The thesis's two segmentations:
#
# **The mustard bottle, by colour** (fig. 4-12). The bottle is bright yellow, and nothing near it
# is.
# 1. The box: the points within a half-width $h$ of the guess's position in x, y and z, where $h$
#    is the model's largest dimension (the longest side of `p_M`'s bounding box).
# 2. Only the yellow ones, judged in HSV, where shading changes a colour's value far more than its
#    hue: `cv2.cvtColor(colors.T[None], cv2.COLOR_RGB2HSV)` (an image of one row; the array must
#    be contiguous uint8). OpenCV's hue is **half** the angle in degrees (0 to 179); saturation and
#    value are 0 to 255. Yellow: hue 18 to 32 (36° to 64°), saturation above 153 (60 %), value
#    above 77 (30 %).
# 3. Without statistical outliers, yellow specks that are not near many other yellow points: for
#    each point, the mean distance to its 20 nearest neighbours (`cKDTree(p.T).query(p.T, k=21)`:
#    the first neighbour is the point itself); drop the points whose mean distance is more than
#    2 standard deviations above the average of those means. (With 20 points or fewer, keep
#    them all.)
#
# **The potted meat can, near its shelf** (fig. 4-13). Far from the camera the guess is worse,
# but the can stands on a shelf, and the robot knows where the shelves are
# (`CABINET_SHELF_TOPS_Z`, the heights of their tops).
# 1. An enlarged box: half-width 2.5 times the model's largest dimension $e$.
# 2. Only the points on the shelf the can stands on: the highest shelf top $z_s$ at or below the
#    guess's height; keep the points with $z_s + 0.003 < z < z_s + e$ (above the shelf by a
#    clearance of 3 mm, and no higher than the can can reach).


# %% tags=["exercise"]
def segment_mustard(p_W, colors, p_M, X_WM_init):
    """The mustard bottle's points: the box around the guess, its yellow points, without
    statistical outliers."""
    # BEGIN SOLUTION: the box around the guess, then its yellow points (HSV), then drop the statistical outliers
    extent = np.max(p_M.max(axis=1) - p_M.min(axis=1))
    in_box = np.all(np.abs(p_W - X_WM_init.translation()[:, np.newaxis]) <= extent, axis=0)
    p_W, colors = p_W[:, in_box], colors[:, in_box]
    hsv = cv2.cvtColor(
        np.ascontiguousarray(colors.T[np.newaxis], dtype=np.uint8), cv2.COLOR_RGB2HSV
    )[0].T.astype(int)
    hue, saturation, value = hsv
    yellow = (hue >= 18) & (hue <= 32) & (saturation > 153) & (value > 77)
    p_W, colors = p_W[:, yellow], colors[:, yellow]
    if p_W.shape[1] > 20:
        distances, _ = cKDTree(p_W.T).query(p_W.T, k=21)
        mean = distances[:, 1:].mean(axis=1)
        keep = mean <= mean.mean() + 2.0 * mean.std()
        p_W, colors = p_W[:, keep], colors[:, keep]
    return p_W, colors
    # END SOLUTION


def segment_potted_meat(p_W, colors, p_M, X_WM_init):
    """The potted meat can's points: an enlarged box around the guess, only the points just
    above the shelf the can stands on."""
    # BEGIN SOLUTION: an enlarged box (2.5 times), then only the points just above the shelf the guess is on
    extent = np.max(p_M.max(axis=1) - p_M.min(axis=1))
    center = X_WM_init.translation()
    in_box = np.all(np.abs(p_W - center[:, np.newaxis]) <= 2.5 * extent, axis=0)
    p_W, colors = p_W[:, in_box], colors[:, in_box]
    shelf_z = max(z for z in CABINET_SHELF_TOPS_Z if z <= center[2])
    on_shelf = (p_W[2] > shelf_z + 0.003) & (p_W[2] < shelf_z + extent)
    return p_W[:, on_shelf], colors[:, on_shelf]
    # END SOLUTION


SEGMENTATIONS = {MUSTARD: segment_mustard, MEAT: segment_potted_meat}

# %% [markdown]
# ## Drop them in
#
# The same diagram with your segmentations, from the same guesses. Each refined pose should now be
# within a few millimetres of the truth (ADD-S), from the far guesses too.

# %%
diagram, _ = build_diagram(SEGMENTATIONS)
clouds = report(diagram, "yours")

# %%
# NBVAL_CHECK_OUTPUT
for kind, bundle in guesses.items():
    refined, _ = refine(diagram, bundle)
    for name in bundle:
        print(
            f"{kind} guess, {name}: refined within 1 cm of the truth: "
            f"{add_s(name, refined[name]) < 0.01}"
        )

# %%
# What the default box and your segmentation kept from the far guesses, from above: the kept
# points in their own colours, the model at the true pose in green.
fig, axes = plt.subplots(2, 2, figsize=(9, 9))
for row, name in enumerate((MUSTARD, MEAT)):
    centre = truth[name].translation()
    for col, (label, kept) in enumerate((("default box", default_clouds), ("yours", clouds))):
        ax = axes[row, col]
        cloud = kept["far", name]
        ax.scatter(cloud.xyzs()[1], cloud.xyzs()[0], c=cloud.rgbs().T / 255, s=2)
        p = truth[name] @ model_points[name][:, ::4]
        ax.scatter(p[1], p[0], s=0.3, color="limegreen")
        ax.set_xlim(centre[1] + 0.25, centre[1] - 0.25)
        ax.set_ylim(centre[0] - 0.25, centre[0] + 0.25)
        ax.set_aspect("equal")
        ax.set_title(f"{name[4:]}, {label}: {cloud.size()} points", fontsize=10)
        ax.set_xlabel("y (m)")
        ax.set_ylabel("x (m)")
plt.show()

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your functions and the reference segmentations on the
# grader's own scenes (`autograder/inputs/`), compared as the autograder compares them. The
# ground truth (label images, true poses) is kept with the grader's secret reference outputs; where
# those cannot be read, the self-check says so and measures your points and poses against the
# reference segmentation's instead of the truth (a score that can differ a little from the
# autograder's). Otherwise the score is the one the autograder will give; a line that is not full marks says what differs and,
# for the mistakes it recognises (a box too small or not enlarged, the hue in degrees, the shelf
# kept, everything in the box kept), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("perception/segmentation", SEGMENTATIONS)

# %% [markdown]
# ## Going further
#
# - As in the thesis, the colour segmentation is much cleaner than the box, and yet not much
#   better for ICP: the bottle's label is red and white, so the yellow points have a hole there.
#   Keep the label's colours too (red: hue near 0 or 179) and compare the refined poses.
# - The shelf segmentation also keeps the cabinet's walls at the can's height. Drop them with the
#   cabinet's geometry, or keep only the largest cluster of points (e.g. with a radius search in
#   `cKDTree`): do the far guess's poses improve?
