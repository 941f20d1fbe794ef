# ---
# jupyter:
#   autograder:
#     exercise: perception/icp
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
# # Exercise: point-to-point ICP
#
# `PoseRefinement` (thesis section 4.2.4) improves the pose estimator's guess of each object in
# two steps: a segmentation cuts the object's points out of the scene's merged point cloud, and an
# **alignment** moves the object's model points onto them. Its default alignment is the iterative
# closest point algorithm (ICP), point to point, started from the estimator's guess. In this
# exercise you write that ICP yourself and drop it into PoseRefinement in place of the library's.
#
# You write one function, `icp_point_to_point`, in the cell under **Your ICP**. Everything else in
# this notebook already works. The last cell, the **self-check**, scores your function with the
# autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your function out of it, and runs it on model and scene clouds of the YCB objects, with poses
# drawn at random and kept secret and 1 mm of noise, and inside PoseRefinement on a cabinet scene
# with every object nudged (secretly) by a centimetre or two. It compares your
# poses with the library's `icp_point_to_point` and with the truth, by the mean distance of the
# model's points:
#
# | check | points | what |
# | --- | --- | --- |
# | `one_step` | 2.5 | with `max_iterations=1`, one match-and-fit step as the reference's (within 0.05 mm) |
# | `translation` | 1 | a scene shifted but not turned |
# | `converge` | 2 | full views from guesses 2 cm and 10° off: converges where the reference does |
# | `max_distance` | 1.5 | a partial view, matches longer than `max_correspondence_distance` dropped |
# | `clutter` | 1 | a partial view on a table, beside another box |
# | `diagram` | 1.5 | PoseRefinement on the cabinet scene with your ICP: poses as good as the reference's |
# | `result` | 0.5 | the `IcpResult`'s `iterations`, `rmse`, `converged`, `inlier_fraction` |
#
# Your function must be your own: it may not call the library's ICPs or its closed-form fit
# (`manipulation.perception.icp`: `icp_point_to_point`, `best_fit_transform`, ...,
# `align_point_to_point`) nor open3d's registration (a function that does scores 0).
# `scipy.spatial.cKDTree` and `np.linalg.svd` are yours to use, and so is `IcpResult`, the
# dataclass you return.

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial import cKDTree

import manipulation.perception.icp as library
from autograder import self_check
from manipulation.models import YCB_OBJECTS
from manipulation.perception import (
    AddPointCloudPipeline,
    MakePoseRefinement,
    model_point_cloud,
    pose_error,
)
from manipulation.perception.icp import IcpResult
from manipulation.station import MakeManipulationStation
from manipulation.visualization import show_port_graph

# %% [markdown]
# ## The diagram you will drop your ICP into
#
# The station's three cameras, the course's point-cloud pipeline (one merged, coloured cloud in
# the world frame W), and a `PoseRefinement` for four objects of the cabinet scene. Its
# `pose_bundle` input, the guesses a pose estimator would give, is exported, so that we can try
# any guess. PoseRefinement takes one alignment function per object,
# `align(p_W_segmented, colors_segmented, p_M, X_WM_init) -> X_WM`; `align_with(icp)` below is
# the library's default alignment with `icp` as its ICP. It runs ICP twice: the first run (every
# match counts) brings the model close; the second, from there, drops matches longer than 1 cm,
# so that the model points on the side the cameras cannot see stop pulling the model towards
# them.

# %%
OBJECTS = ["003_cracker_box", "004_sugar_box", "005_tomato_soup_can", "009_gelatin_box"]


def align_with(icp):
    """PoseRefinement's default alignment, with `icp` as its ICP."""

    def align(p_W, colors, p_M, X_WM_init):
        X_WM = icp(p_W, p_M, X_WM_init).X
        return icp(p_W, p_M, X_WM, max_correspondence_distance=0.01).X

    return align


def build_diagram(icp):
    """The station, its point-cloud pipeline and a PoseRefinement for OBJECTS whose alignments
    use `icp`."""
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", MakeManipulationStation("cabinet"))
    cloud = AddPointCloudPipeline(builder, station)
    refinement = builder.AddNamedSystem(
        "pose_refinement",
        MakePoseRefinement(OBJECTS, alignments={name: align_with(icp) for name in OBJECTS}),
    )
    builder.Connect(cloud, refinement.GetInputPort("point_cloud"))
    builder.ExportInput(refinement.GetInputPort("pose_bundle"), "pose_bundle")
    builder.ExportOutput(refinement.GetOutputPort("refined_pose_bundle"), "refined_pose_bundle")
    return builder.Build(), station


library_diagram, station = build_diagram(library.icp_point_to_point)
show_port_graph(library_diagram)

# %% [markdown]
# ## A model, a scene and a guess
#
# Before the station, a case where we know the answer. The model cloud $p_M$: points on the
# cracker box's surface, in its own frame M. The scene $p_S$: other points of the same surface,
# moved by a known $X_{SM}$, with 1 mm of noise. The guess $X_{init}$: the truth moved by 2 cm
# and turned by 10°, as a pose estimator's would be.

# %%
rng = np.random.default_rng(7)


def random_rotation(rng):
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q)
    return RotationMatrix(
        AngleAxis(2 * np.arccos(abs(q[0])), np.sign(q[0]) * q[1:] / np.linalg.norm(q[1:]))
    )


def moved(X, distance, angle_deg, rng):
    u, axis = rng.normal(size=(2, 3))
    R = RotationMatrix(AngleAxis(np.radians(angle_deg), axis / np.linalg.norm(axis)))
    return RigidTransform(X.rotation() @ R, X.translation() + distance * u / np.linalg.norm(u))


p_M = model_point_cloud("003_cracker_box", 800, seed=1)
X_SM_true = RigidTransform(random_rotation(rng), [0.7, 0.1, 0.3])
p_S = X_SM_true @ model_point_cloud("003_cracker_box", 800, seed=2)
p_S = p_S + rng.normal(scale=0.001, size=p_S.shape)
X_init = moved(X_SM_true, 0.02, 10.0, rng)


def add(X, X_true=X_SM_true, p=p_M):
    """The mean distance (m) of the model's points at X from the same points at X_true."""
    return np.mean(np.linalg.norm(X @ p - X_true @ p, axis=0))


print(
    f"model {p_M.shape[1]} points, scene {p_S.shape[1]} points; the guess is "
    f"{1000 * add(X_init):.1f} mm off"
)


# %% [markdown]
# ## Your ICP
#
# ICP finds the pose $X_{SM}$ that moves the model points onto the scene, $p_S \approx X_{SM}\,p_M$,
# from a guess. Starting from $X = X_{init}$, each iteration:
#
# 1. **Match**: move the model points, $q_k = X\,p_{M,k}$, and match each to its nearest scene
#    point $s_k$ (build `cKDTree(p_S.T)` once; `tree.query(q.T)` gives the distances and the
#    indices of the nearest scene points). Matches run **from the model to the scene**, so that
#    clutter in the scene misleads ICP only where it is nearer a model point than the object is.
#    Drop the matches longer than `max_correspondence_distance`.
# 2. **Fit** the whole $X_{SM}$ to the kept pairs $(p_{M,k}, s_k)$ in closed form (Kabsch): with
#    the centroids $c_M$, $c_S$ of the kept model points and of their matches, the
#    cross-covariance $W = \sum_k (s_k - c_S)(p_{M,k} - c_M)^T = U \Sigma V^T$ (`np.linalg.svd`)
#    gives the rotation $R = U\,D\,V^T$, with $D = \mathrm{diag}(1, 1, \det(U V^T))$ so that it is
#    a rotation and not a reflection, and the translation $p = c_S - R\,c_M$:
#    `X = RigidTransform(RotationMatrix(R), p)`.
# 3. **Stop** when the mean length of the kept matches (measured in step 1) changes by less than
#    `tolerance` from the previous iteration's (then `converged=True`), or after
#    `max_iterations` iterations (`converged=False`), or when fewer than 3 matches are kept.
#
# Return an `IcpResult(X=X, iterations=..., rmse=..., converged=..., inlier_fraction=...)`:
# `iterations` is the number of match-and-fit rounds that ran; at the final X, `rmse` is the
# root-mean-square length of the matches no longer than `max_correspondence_distance` (their
# *inliers*), and `inlier_fraction` the fraction of the model points whose match is one.


# %% tags=["exercise"]
def icp_point_to_point(
    p_S, p_M, X_init, max_iterations=100, tolerance=1e-7, max_correspondence_distance=np.inf
):
    """Point-to-point ICP: the pose X_SM that moves the model points p_M (3, N) onto the scene
    points p_S (3, K), from the guess X_init (a RigidTransform); returns an IcpResult."""
    # BEGIN SOLUTION: match each moved model point to its nearest scene point, fit X_SM with the SVD, repeat; return an IcpResult
    tree = cKDTree(p_S.T)
    X = X_init
    previous = np.inf
    converged = False
    iterations = 0
    while iterations < max_iterations:
        iterations += 1
        distances, indices = tree.query((X @ p_M).T)
        keep = distances <= max_correspondence_distance
        if keep.sum() < 3:
            break
        m, s = p_M[:, keep], p_S[:, indices[keep]]
        c_M, c_S = m.mean(axis=1), s.mean(axis=1)
        W = (s - c_S[:, np.newaxis]) @ (m - c_M[:, np.newaxis]).T
        U, _, Vt = np.linalg.svd(W)
        D = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
        R = U @ D @ Vt
        X = RigidTransform(RotationMatrix(R), c_S - R @ c_M)
        error = distances[keep].mean()
        if abs(previous - error) < tolerance:
            converged = True
            break
        previous = error
    distances, _ = tree.query((X @ p_M).T)
    inliers = distances <= max_correspondence_distance
    rmse = float(np.sqrt(np.mean(distances[inliers] ** 2))) if inliers.any() else np.inf
    return IcpResult(
        X=X,
        iterations=iterations,
        rmse=rmse,
        converged=converged,
        inlier_fraction=float(inliers.mean()),
    )
    # END SOLUTION


# %% [markdown]
# ## Try it
#
# Your ICP and the library's on the model and scene above: one step, then until they converge.
# The scene shows the whole box, so ICP should end within about a millimetre of the truth (the
# noise, and scene points that are not exactly where the model's are). A camera sees only half of
# an object: cut `p_S` to the points facing one direction and run it again. The model points on
# the hidden half have no true partner, their matches pull the model towards the visible half,
# and the result is centimetres off; that is what `max_correspondence_distance` is for, once the
# model is close.

# %%
# NBVAL_CHECK_OUTPUT
for kwargs in ({"max_iterations": 1}, {}):
    mine = icp_point_to_point(p_S, p_M, X_init, **kwargs)
    reference = library.icp_point_to_point(p_S, p_M, X_init, **kwargs)
    print(
        f"{kwargs or 'to convergence'}: your pose is within 0.1 mm of the library's: "
        f"{add(mine.X, reference.X) < 1e-4}; iterations as the library's: "
        f"{mine.iterations == reference.iterations}"
    )
print(f"within 3 mm of the truth: {add(mine.X) < 0.003}")

# %%
for label, X in (("guess", X_init), ("your ICP", mine.X), ("the library's", reference.X)):
    print(f"{label:<15}{1000 * add(X):6.2f} mm from the truth")
fig, ax = plt.subplots(figsize=(5, 5))
for label, points, colour in (
    ("scene", p_S, "black"),
    ("model at the guess", X_init @ p_M, "darkorange"),
    ("model at your pose", mine.X @ p_M, "royalblue"),
):
    ax.scatter(points[0], points[1], s=2, color=colour, label=label)
ax.set_aspect("equal")
ax.legend(markerscale=5)
ax.set_xlabel("x (m)")
ax.set_ylabel("y (m)")
plt.show()

# %% [markdown]
# ## Drop it in
#
# The same diagram with your ICP in the alignment, from guesses 2 cm and 10° off the true poses:
# the refined poses' errors (ADD-S, mm) with the library's ICP and with yours.

# %%
diagram, _ = build_diagram(icp_point_to_point)
plant = station.plant()
plant_context = plant.GetMyContextFromRoot(library_diagram.CreateDefaultContext())
truth = {
    name: plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName(YCB_OBJECTS[name]["body"]))
    for name in OBJECTS
}
rng = np.random.default_rng(3)
guesses = {name: moved(truth[name], 0.02, 10.0, rng) for name in OBJECTS}
model_points = {name: model_point_cloud(name) for name in OBJECTS}


def refined(diagram):
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("pose_bundle").FixValue(context, guesses)
    return diagram.GetOutputPort("refined_pose_bundle").Eval(context)


def add_s(name, X):
    return pose_error(truth[name], X, model_points[name], symmetric=True)["add_m"]


library_poses, my_poses = refined(library_diagram), refined(diagram)
for name in OBJECTS:
    print(
        f"{name:<22}guess {1000 * add_s(name, guesses[name]):5.1f}   library's "
        f"{1000 * add_s(name, library_poses[name]):5.1f}   yours {1000 * add_s(name, my_poses[name]):5.1f}"
    )

# %%
# NBVAL_CHECK_OUTPUT
print(
    "every pose as good as with the library's ICP (within 1 mm):",
    all(add_s(name, my_poses[name]) < add_s(name, library_poses[name]) + 0.001 for name in OBJECTS),
)

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your function and the library's on the grader's own inputs
# (`autograder/inputs/`), compared as the autograder compares them. The true poses are kept with
# the grader's secret reference outputs; where those cannot be read, the self-check says so and
# measures your poses against the library's instead of the truth (a score that can differ a
# little from the autograder's). Otherwise the score is the one the autograder will give; a line that is not full marks says what differs and, for the mistakes it
# recognises (a transposed rotation, no centroids, matches from the scene to the model, the
# inverse transform, a single iteration, `max_correspondence_distance` ignored), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("perception/icp", icp_point_to_point)

# %% [markdown]
# ## Going further
#
# - Count the iterations from guesses 1, 2, 5 and 10 cm off. When does ICP stop finding the
#   truth? `icp_point_to_plane` in the library converges in far fewer iterations: compare.
# - Replace the second pass by trimming: fit only the shortest 70 % of the matches each iteration
#   (the library's `icp_trimmed`). Which is closer to the truth on the partial view above?
