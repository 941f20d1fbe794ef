# ---
# jupyter:
#   autograder:
#     exercise: perception/pnp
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
# # Exercise: keypoints to pose (perspective-n-point)
#
# Chapter 3's pose estimator (thesis section 4.2.3) is a DOPE-style network: for each object it
# knows, it finds nine **keypoints** in one colour image, the eight corners and the centre of the
# object's bounding cuboid. The network stops there. What turns nine pixels into a pose is one
# function, `solve_pose`: given where the object's known 3D points appear in the image and the
# camera's intrinsics, the **perspective-n-point** problem (PnP) gives the pose $X_{CO}$ of the
# object $O$ in the camera frame $C$, and `DopePoseEstimator` then reports
# $X_{WO} = X_{WC} X_{CO}$. In this exercise you write that function and drop it into the
# estimator in place of the course's.
#
# You write `solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5)` in the
# cell under **Your solve_pose**: from the keypoints of object `name`, a (9, 2) array of pixels
# $(u, v)$, NaN where a keypoint was not found, return $X_{CO}$ as a `RigidTransform`, or `None`
# when fewer than `min_keypoints` keypoints are found or fewer than `min_inliers` of them agree
# with one pose. Everything else in this notebook already works. The last cell, the
# **self-check**, scores your function with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your function out of it and calls it on problems of its own: an object at a random pose in
# front of a random camera (three image sizes, random focal lengths and principal points), its
# keypoints projected with pixel noise, some missing, some wrong. It compares your pose with the
# true one, up to the cuboid's symmetries (chapter 3: a box turned half a turn looks the same),
# beside the course's. Then it puts your function into `DopePoseEstimator` (its `pose_solver`)
# on two stored images of the cabinet scene and checks each pose against the network's
# keypoints.
#
# | check | points | what |
# | --- | --- | --- |
# | `signature` | 1 | `solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5)`, returning a `RigidTransform` or `None` |
# | `clean` | 2 | all 9 keypoints, with pixel noise: $X_{CO}$ as close to the truth as the course's (within 5 mm and 1° more) |
# | `missing` | 1.5 | 5 to 7 keypoints found, the others NaN |
# | `outliers` | 2 | one or two keypoints far off, or two corners' keypoints swapped |
# | `too_few` | 1.5 | `None` where fewer than `min_keypoints` are found, or fewer than `min_inliers` agree (a function that returns `None` everywhere earns nothing here) |
# | `estimator` | 2 | inside `DopePoseEstimator` on two images: poses that agree with the network's keypoints as the course's do, `None` where none does |
#
# OpenCV's `cv2.solvePnP` and `cv2.solvePnPRansac` are yours to use: the work is in what goes in
# and what comes out. Your function must be your own: calling the course's `solve_pose`
# (`manipulation.perception.dope.estimator`) scores 0.

# %%
import cv2
import matplotlib.pyplot as plt
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo

from autograder import self_check
from manipulation.perception.dope import ESTIMATOR_CAMERA, MakeDopePoseEstimator
from manipulation.perception.dope.keypoints import (
    cuboid_points,
    intrinsic_matrix,
    project,
    symmetric_rotation_error,
)
from manipulation.station import MakeManipulationStation

# %% [markdown]
# ## The keypoints, the camera and the frames
#
# An object's 9 points in its own frame O are `cuboid_points(name)`: corner $4i + 2j + k$ at
# $(\pm x, \pm y, \pm z)/2$ of its box's size ($-$ for 0, $+$ for 1), then the centroid, the
# origin of O. Keypoint $k$ is where point $k$ appears in the image.
#
# The camera frame C is Drake's and OpenCV's alike: $x$ to the right in the image, $y$ down,
# $z$ along the optical axis. A point $p_C$ appears at the pixel
#
# $$u = f_x \frac{x}{z} + c_x, \qquad v = f_y \frac{y}{z} + c_y,$$
#
# with the focal lengths and the principal point of the camera's `CameraInfo` (`focal_x()`,
# `center_x()`, ...; `intrinsic_matrix(camera_info)` is the $3 \times 3$ matrix $K$ OpenCV takes).
# So $u$ is the **column** and $v$ the **row**: the pixel `(u, v)` is `image[v, u]`, and the
# keypoints are stored as `(u, v)`, which is also the order OpenCV wants. The pose $X_{CO}$ moves
# points of O into C: $p_C = X_{CO}\, p_O = R_{CO}\, p_O + p_{CO}$. That is exactly what
# solvePnP's `rvec` (a rotation vector: `cv2.Rodrigues(rvec)[0]` is $R_{CO}$) and `tvec`
# ($p_{CO}$) describe; its inverse $X_{OC}$ would be where the camera is in the object's frame.
#
# A known case first: the sugar box 80 cm in front of the estimator's camera (640 x 480), turned
# a little, and its 9 keypoints with half a pixel of noise.

# %%
CAMERA = CameraInfo(640, 480, 616.3, 615.8, 319.5, 239.5)  # the estimator camera's intrinsics
NAME = "004_sugar_box"
rng = np.random.default_rng(11)
R_CO_true = RotationMatrix.MakeXRotation(0.4) @ RotationMatrix.MakeYRotation(-0.6)
X_CO_true = RigidTransform(R_CO_true, [0.05, -0.03, 0.8])
p_C = (X_CO_true.rotation().matrix() @ cuboid_points(NAME).T).T + X_CO_true.translation()
keypoints = project(CAMERA, p_C) + rng.normal(scale=0.5, size=(9, 2))

fig, ax = plt.subplots(figsize=(5, 4))
ax.scatter(keypoints[:8, 0], keypoints[:8, 1], color="tab:blue", label="corners")
ax.scatter(keypoints[8, 0], keypoints[8, 1], color="tab:red", label="centroid")
for k, (u, v) in enumerate(keypoints):
    ax.annotate(str(k), (u, v), textcoords="offset points", xytext=(4, 4))
ax.set_xlim(0, CAMERA.width())
ax.set_ylim(CAMERA.height(), 0)  # rows grow downwards, as in the image
ax.set_xlabel("u (column)")
ax.set_ylabel("v (row)")
ax.legend()
plt.show()


# %% [markdown]
# ## Your solve_pose
#
# 1. **Found keypoints.** Keep the rows of `keypoints` that are finite (`np.isfinite`), and the
#    same rows of `cuboid_points(name)`. With fewer than `min_keypoints` of them, return `None`:
#    PnP needs at least 4 points, and a pose from barely enough is a guess.
# 2. **Solve robustly.** The network sometimes puts a keypoint on the wrong corner. Least squares
#    (`cv2.solvePnP`) bends the pose to fit it too; RANSAC (`cv2.solvePnPRansac`) fits poses to
#    small random subsets and keeps the one most keypoints agree with, within a reprojection
#    threshold in pixels (a few pixels; the course uses 6% of the object's size in the image, at
#    least 3 px). `flags=cv2.SOLVEPNP_EPNP` works from 4 points; RANSAC draws at random, so
#    `cv2.setRNGSeed(0)` first makes the same keypoints give the same pose. If RANSAC fails or
#    fewer than `min_inliers` keypoints agree, return `None`.
# 3. **Refine** the pose on the inliers (`cv2.solvePnPRefineLM`: it minimises their reprojection
#    error; EPnP alone is a closed form, centimetres off on noisy keypoints).
# 4. **Return $X_{CO}$**: `RigidTransform(RotationMatrix(R), p)`, with $R$ from `rvec` and $p$
#    from `tvec`.


# %% tags=["exercise"]
def solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5):
    """X_CO of object `name` from its keypoints (9, 2), pixels (u, v) with NaN where not found,
    seen by a camera of intrinsics `camera_info`; None if fewer than `min_keypoints` are found
    or fewer than `min_inliers` agree with one pose."""
    # BEGIN SOLUTION: keep the found keypoints, solve PnP with RANSAC, refine, return X_CO (or None)
    found = np.isfinite(keypoints).all(axis=1)
    if found.sum() < min_keypoints:
        return None
    points = cuboid_points(name)[found]  # (n, 3): the cuboid's points in the object frame O
    pixels = keypoints[found]  # (n, 2): (u, v) = (column, row), as OpenCV takes them
    K = intrinsic_matrix(camera_info)
    threshold = max(3.0, 0.06 * float(np.ptp(pixels, axis=0).max()))  # pixels
    cv2.setRNGSeed(0)
    ok, rvec, tvec, agree = cv2.solvePnPRansac(
        points, pixels, K, None, flags=cv2.SOLVEPNP_EPNP, reprojectionError=threshold
    )
    if not ok or agree is None or len(agree) < min_inliers:
        return None
    agree = agree.ravel()  # the inliers
    rvec, tvec = cv2.solvePnPRefineLM(points[agree], pixels[agree], K, None, rvec, tvec)
    R_CO, _ = cv2.Rodrigues(rvec)  # p_C = R_CO p_O + p_CO: the pose X_CO itself
    return RigidTransform(RotationMatrix(R_CO), tvec.ravel())
    # END SOLUTION


# %% [markdown]
# ## Try it
#
# On the keypoints above; then with three of them missing and one of the others 40 px off (a
# keypoint on the wrong corner); then with only five found. Each pose is scored by how far its
# origin is from the truth and by the angle between the orientations, up to the box's half turns
# (`symmetric_rotation_error`).


# %%
def errors(X):
    """(mm, degrees) from X_CO_true."""
    distance = np.linalg.norm(X.translation() - X_CO_true.translation())
    return 1000 * distance, symmetric_rotation_error(NAME, X.rotation(), X_CO_true.rotation())


partial = keypoints.copy()
partial[[1, 4, 6]] = np.nan
partial[7] += [40.0, 0.0]
few = keypoints.copy()
few[[0, 2, 5, 8]] = np.nan
for label, kp in (("all nine", keypoints), ("3 missing, 1 wrong", partial), ("five", few)):
    X = solve_pose(NAME, kp, CAMERA)
    text = "None" if X is None else "{:.1f} mm, {:.2f} deg from the truth".format(*errors(X))
    print(f"{label:<20}{text}")

# %%
# NBVAL_CHECK_OUTPUT
X = solve_pose(NAME, partial, CAMERA)
print("within 1 cm and 2 degrees with a keypoint wrong:", errors(X)[0] < 10 and errors(X)[1] < 2)
print("None from five keypoints:", solve_pose(NAME, few, CAMERA) is None)
print("a pose from five with min_keypoints=5:", solve_pose(NAME, few, CAMERA, 5) is not None)

# %% [markdown]
# ## Drop it in
#
# `DopePoseEstimator` takes the function it solves each object's pose with as its `pose_solver`
# (the course's `solve_pose` when none is given). Two estimators on camera
# `ESTIMATOR_CAMERA` of the cabinet scene, the course's and one with yours; the station's ground
# truth (simulation only) scores both. The network's keypoints are noisier than the ones above
# and some are wrong, so the errors are larger: centimetres, mostly along the camera's line of
# sight, as chapter 3 showed.

# %%
builder = DiagramBuilder()
station = builder.AddNamedSystem("station", MakeManipulationStation("cabinet"))
rgb = station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image")
estimators = {
    "course's": MakeDopePoseEstimator(station),
    "yours": MakeDopePoseEstimator(station, pose_solver=solve_pose),
}
for label, estimator in estimators.items():
    builder.AddNamedSystem(f"estimator ({label})", estimator)
    builder.Connect(rgb, estimator.GetInputPort("rgb_image"))
diagram = builder.Build()
context = diagram.CreateDefaultContext()
plant = station.plant()
plant_context = plant.GetMyContextFromRoot(context)
truth = {
    name: plant.EvalBodyPoseInWorld(plant_context, body)
    for name, body in station.manipuland_bodies().items()
}
bundles = {
    label: estimator.GetOutputPort("pose_bundle").Eval(estimator.GetMyContextFromRoot(context))
    for label, estimator in estimators.items()
}
print(f"{'object':<22}" + "".join(f"{label:>22}" for label in bundles))
for name in sorted(truth):
    cells = []
    for bundle in bundles.values():
        if name not in bundle:
            cells.append(f"{'not found':>22}")
            continue
        X = bundle[name]
        mm = 1000 * np.linalg.norm(X.translation() - truth[name].translation())
        deg = symmetric_rotation_error(name, X.rotation(), truth[name].rotation())
        cells.append(f"{mm:9.1f} mm {deg:6.1f} deg")
    print(f"{name:<22}" + "".join(cells))

# %% [markdown]
# Where the network's keypoints leave two poses that about as many keypoints agree with (here
# the gelatin box, whose keypoints are a few pixels off on a small box), RANSAC's settings (its
# threshold, its number of iterations, its confidence) decide which one it keeps, and yours may
# differ from the course's by centimetres. The refinement on the depth images (chapter 3's ICP)
# is what settles it.

# %%
# NBVAL_CHECK_OUTPUT
print(
    "the same objects found as by the course's:",
    sorted(bundles["yours"]) == sorted(bundles["course's"]),
)

# %%
annotated = (
    estimators["yours"]
    .GetOutputPort("annotated_image")
    .Eval(estimators["yours"].GetMyContextFromRoot(context))
)
fig, ax = plt.subplots(figsize=(8, 6))
ax.imshow(annotated.data[:, :, :3])
ax.set_title("camera 0, the cuboids of your poses")
ax.axis("off")
plt.show()

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your function and the course's on the grader's own problems
# and images (`autograder/inputs/`), compared as the autograder compares them. The score is the
# one the autograder will give on the common problems (the autograder draws your own); a line
# that is not full marks says what differs and, for the mistakes it recognises (pixels as (row,
# column), $X_{OC}$ for $X_{CO}$, a transposed rotation, no outlier rejection, NaN keypoints
# passed to OpenCV, `min_keypoints` or `min_inliers` ignored), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("perception/pnp", solve_pose)

# %% [markdown]
# ## Going further
#
# - Add noise of 1, 2 and 5 px to the keypoints above: how fast does the depth error grow,
#   compared with the sideways one? Why does a bigger object (the cracker box) do better?
# - Compare `SOLVEPNP_EPNP`, `SOLVEPNP_SQPNP` and `SOLVEPNP_ITERATIVE` inside RANSAC, with and
#   without the refinement, on the network's keypoints of the two images.
# - The estimator's threshold scales with the object's size in the image. Try a fixed 8 px
#   (OpenCV's default): which objects of the cabinet scene change?
