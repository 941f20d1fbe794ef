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
# # Chapter 3: Perception
#
# Before a robot can put a box on a shelf it has to find the box: know which
# object it is looking at and where that object is, its position and
# orientation in space, its **pose**. This chapter follows thesis chapter 4 and
# builds a perception pipeline in four Systems, from camera images to object
# poses:
#
# - **RGB-D cameras.** The station's three cameras (chapter 2) each give a
#   colour image and a depth image, the distance along the optical axis at every
#   pixel.
# - **Point clouds.** With the camera's intrinsics, every depth pixel becomes a
#   3D point. Drake's `DepthImageToPointCloud` does that for one camera, and
#   Drake's `PointCloudConcatenation` moves the clouds of all cameras into the
#   world frame and merges them into one coloured cloud.
# - **Pose estimation.** A deep network in the spirit of NVIDIA's DOPE (Deep
#   Object Pose Estimation) looks at one colour image, finds the eight corners
#   and the centre of each known object's bounding cuboid, and solves for the
#   pose that puts those nine points where it saw them. It needs no depth, and
#   it is fast, but only good to a centimetre or two.
# - **Pose refinement.** `PoseRefinement` cuts each object's points out of the
#   merged cloud (**segmentation**) and moves the object's model cloud onto
#   them with the **iterative closest point** algorithm (ICP), starting from the
#   estimator's guess. That is good to a millimetre or two.
#
# The objects are six from the **YCB object set** (Yale, CMU and Berkeley), a
# set of 75 everyday objects that manipulation researchers share, with their
# sizes, masses and 3D models, so that results in different labs can be
# compared: a cracker box, a sugar box, a tomato soup can, a mustard bottle, a
# gelatin box and a potted meat can. DOPE's authors released trained networks
# for exactly these six. The course's models of them are authored from their
# published sizes and colours (`manipulation/models/ycb/`), and the pose
# estimator here was trained on the course's own renderings of them.

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from manipulation.models import YCB_OBJECTS
from manipulation.perception import (
    BENCHMARK_ADD_THRESHOLD,
    CABINET_SHELF_TOPS_Z,
    AddPointCloudPipeline,
    MakePoseRefinement,
    camera_info,
    downsample,
    estimate_normals_pca,
    icp_point_to_plane,
    icp_point_to_point,
    icp_ransac,
    icp_trimmed,
    is_yellow,
    make_point_cloud,
    model_point_cloud,
    pose_error,
    remove_invalid,
    remove_statistical_outliers,
    segment_box_around_guess,
    segment_mustard_by_colour,
    segment_potted_meat_near_shelf,
)
from manipulation.perception.dope import ESTIMATOR_CAMERA, MakeDopePoseEstimator
from manipulation.perception.dope.data import SHAPE_SYMMETRIES
from manipulation.perception.segmentation import largest_dimension
from manipulation.station import LoadScenario, MakeManipulationStation, scenario_cameras
from manipulation.visualization import (
    PublishPointCloud,
    StartMeshcat,
    list_ports,
    show_port_graph,
)

# %% [markdown]
# One MeshCat for the whole chapter: open its URL in a tab and keep it open.
# The scene, the point clouds and the poses below all appear there.

# %%
meshcat = StartMeshcat()

# %% [markdown]
# ## The scene
#
# The shipped `cabinet` scenario of chapter 2: the soup can, the mustard bottle
# and the cracker box stand on the table; the sugar box is on the cabinet's
# floor, the potted meat can on its lower shelf and the gelatin box on its upper
# shelf, all at fixed poses. Being a simulation, the station also knows where
# each object truly is (`station.manipuland_bodies()`, a simulation-only
# convenience): that ground truth is what every estimate below is scored
# against, and it is never an input of the pipeline.

# %%
scenario = LoadScenario(filename="cabinet")
object_names = [m.instance_name for m in scenario.manipulands]

# %%
# NBVAL_CHECK_OUTPUT
print(f"{'object':<22}{'size (cm)':>18}  {'mass (kg)':>9}  position (m)")
for m in scenario.manipulands:
    dims = " x ".join(f"{100 * d:.1f}" for d in YCB_OBJECTS[m.model]["dims"])
    print(
        f"{m.instance_name:<22}{dims:>18}  {YCB_OBJECTS[m.model]['mass']:9.3f}  "
        f"{np.round(m.pose.xyz, 3).tolist()}"
    )


# %% [markdown]
# ## The Systems and their ports
#
# Thesis section 4.2 describes four Systems; here they are, as they are wired
# below (and in the full stack of chapter 5):
#
# | System | input ports | output ports |
# | --- | --- | --- |
# | `DepthImageToPointCloud` (Drake), one per camera | `depth_image`, `color_image`, `camera_pose` | `point_cloud` |
# | `PointCloudConcatenation` (Drake) | `point_cloud_CiSi_{id}`, `X_FCi_{id}` per camera | `point_cloud_FS` |
# | `DopePoseEstimator` | `rgb_image` | `pose_bundle`, `annotated_image` |
# | `PoseRefinement` | `pose_bundle`, `point_cloud` | `refined_pose_bundle`, `segmented_point_cloud_{name}` per object |
#
# A **pose bundle** is a Python `dict` from object name to `RigidTransform`
# $X_{WO}$, the pose of object $O$ in the world $W$, on an abstract-valued
# port. `AddPointCloudPipeline` adds the first two Systems for every camera of a
# station and returns the merged cloud's port; the camera poses $X_{WC}$ are
# calibration constants (`station.camera_pose(name)`), as on the real station.


# %%
def build_perception_diagram(scenario, meshcat=None):
    """The station; its point-cloud pipeline; the pose estimator on camera ESTIMATOR_CAMERA;
    and a PoseRefinement with the default segmentation and alignment for every object."""
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeManipulationStation(scenario, meshcat=meshcat))
    point_cloud = AddPointCloudPipeline(builder, station)
    estimator = builder.AddSystem(MakeDopePoseEstimator(station, camera_name=ESTIMATOR_CAMERA))
    builder.Connect(
        station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image"),
        estimator.GetInputPort("rgb_image"),
    )
    refinement = builder.AddNamedSystem("pose_refinement", MakePoseRefinement(object_names))
    builder.Connect(point_cloud, refinement.GetInputPort("point_cloud"))
    builder.Connect(estimator.GetOutputPort("pose_bundle"), refinement.GetInputPort("pose_bundle"))
    builder.ExportOutput(point_cloud, "point_cloud")
    builder.ExportOutput(estimator.GetOutputPort("pose_bundle"), "pose_bundle")
    builder.ExportOutput(refinement.GetOutputPort("refined_pose_bundle"), "refined_pose_bundle")
    diagram = builder.Build()
    diagram.set_name("perception")
    return diagram, station, estimator, refinement


diagram, station, estimator, refinement = build_perception_diagram(scenario, meshcat)
context = diagram.CreateDefaultContext()

# The ground truth (simulation only), to score the estimates with.
plant = station.plant()
plant_context = plant.GetMyContextFromRoot(context)
truth = {
    name: plant.EvalBodyPoseInWorld(plant_context, body)
    for name, body in station.manipuland_bodies().items()
}

# %% [markdown]
# The diagram, one level deep: the station is one block (chapter 2 opened it),
# and the perception Systems hang off its camera ports. Each camera's depth and
# colour images feed its `point_cloud_{name}`, a constant source `X_WC_{name}`
# gives the concatenation the camera's pose, and the merged cloud goes to the
# refinement, which also reads the estimator's pose bundle.

# %%
show_port_graph(diagram)

# %% [markdown]
# The refinement's ports, as text (one `segmented_point_cloud_{name}` per
# object, to look at what its segmentation kept):

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(refinement))
print()
print(list_ports(estimator))

# %% [markdown]
# ## RGB-D cameras
#
# An RGB-D camera such as the station's Intel RealSense D415 delivers two images
# of the same scene: colour, and depth. The simulated ones are chapter 2's
# `RgbdSensor`s, rendered when their ports are evaluated. As in thesis
# fig. 4-2, the depth images are drawn in grey, darker closer, and white where
# the surface is beyond the sensor's 2 m range (the image holds `inf` there).
# Cameras 0 and 1 look across the table at the cabinet from the robot's two
# sides (their images come out rolled a quarter turn, as chapter 2 explained);
# camera 2 looks down from above the cabinet.

# %%
station_context = station.GetMyContextFromRoot(context)
images = {}
for name in station.camera_names():
    rgb = station.GetOutputPort(f"camera_{name}_rgb_image").Eval(station_context)
    depth = station.GetOutputPort(f"camera_{name}_depth_image").Eval(station_context)
    images[name] = (rgb.data[:, :, :3], depth.data[:, :, 0])

max_range = scenario_cameras(scenario)[0].intrinsics.depth_range[1]
fig, axes = plt.subplots(2, 3, figsize=(13, 6.5))
for col, (name, (rgb, depth)) in enumerate(images.items()):
    axes[0, col].imshow(rgb)
    axes[0, col].set_title(f"camera {name}: colour")
    shown = axes[1, col].imshow(np.minimum(depth, max_range), cmap="gray", vmin=0, vmax=max_range)
    axes[1, col].set_title(f"camera {name}: depth")
for ax in axes.flat:
    ax.axis("off")
fig.colorbar(shown, ax=axes[1, :], shrink=0.8, label="depth (m)")
plt.show()

# %% [markdown]
# ## Point clouds
#
# A pinhole camera with focal lengths $f_x, f_y$ and principal point
# $(c_x, c_y)$ (in pixels) sees the point $p_C = (x, y, z)$ of its own frame
# $C$ (+z along the optical axis) at pixel $u = f_x x / z + c_x$,
# $v = f_y y / z + c_y$. A depth camera measures $z$ at every pixel, so the map
# can be run backwards: pixel $(u, v)$ with depth $z$ is the point
#
# $$ p_C = \big( (u - c_x)\, z / f_x,\;\; (v - c_y)\, z / f_y,\;\; z \big). $$
#
# That is all `DepthImageToPointCloud` does (thesis 4.2.1), plus copying each
# pixel's colour onto its point. Pixels without a depth (beyond the range) give
# points at infinity, which `remove_invalid` drops. Each camera's cloud is in
# its own frame $C$; the concatenation (4.2.2) moves cloud $i$ into the world
# with its camera's pose, $p_W = X_{WC_i}\, p_{C_i}$, and stacks them.
#
# Here are the three camera clouds, read from the pipeline's
# `point_cloud_{name}` Systems, and the merged cloud.

# %%
camera_clouds = {}
for name in station.camera_names():
    to_cloud = diagram.GetSubsystemByName(f"point_cloud_{name}")
    cloud_C = to_cloud.point_cloud_output_port().Eval(to_cloud.GetMyContextFromRoot(context))
    camera_clouds[name] = remove_invalid(cloud_C)
merged = remove_invalid(diagram.GetOutputPort("point_cloud").Eval(context))
p_W, colors = merged.xyzs().astype(float), merged.rgbs()

# %% [markdown]
# Every finite pixel became a point, and the merged cloud has them all. A first
# check that the geometry is right: the table's top. Take the merged cloud's
# points in a patch of the table where nothing stands (between the robot and
# the objects) and fit a plane to them; the table's model puts its top at
# z = -0.0127 m.

# %%
patch = (p_W[0] > 0.30) & (p_W[0] < 0.42) & (np.abs(p_W[1]) < 0.25) & (np.abs(p_W[2]) < 0.05)
A = np.column_stack([p_W[0, patch], p_W[1, patch], np.ones(patch.sum())])
(a, b, z_table), *_ = np.linalg.lstsq(A, p_W[2, patch], rcond=None)
tilt = np.degrees(np.arctan(np.hypot(a, b)))
print(
    f"the table plane, fitted to {patch.sum()} points: z = {z_table:.4f} m, tilted {tilt:.2f} deg"
)

# %%
# NBVAL_CHECK_OUTPUT
for name, cloud_C in camera_clouds.items():
    height, width = images[name][1].shape
    print(f"camera {name}: {cloud_C.size() / (width * height):.0%} of its pixels have a depth")
print(
    "the merged cloud has all their points:",
    merged.size() == sum(cloud.size() for cloud in camera_clouds.values()),
)
print("the table's top within 2 mm of the model's:", abs(z_table - (-0.0127)) < 0.002)
print("and level within 0.5 deg:", tilt < 0.5)

# %% [markdown]
# In MeshCat, each camera's cloud is drawn in its own frame: the points go to
# `point_clouds/camera_{name}/cloud` in the camera frame $C$, and the camera's
# pose $X_{WC}$ is set on the path above them, so that MeshCat moves them into
# the world just as the concatenation does. Toggle the clouds in MeshCat's
# Controls panel (`point_clouds`) to see which camera saw what: each camera sees
# only the sides of the objects that face it, only cameras 0 and 1 see into the
# cabinet, and the arm hides part of the table from each of them. To keep the
# browser quick, the clouds are downsampled first (`downsample`, Drake's
# `VoxelizedDownSample`: one point per occupied cube, here of 3 mm, at the mean
# of its points and with their mean colour). The merged cloud, at 5 mm, starts
# hidden.

# %%
diagram.ForcedPublish(context)  # draws the scene itself
for name, cloud_C in camera_clouds.items():
    cloud_3mm = downsample(cloud_C, 0.003)
    PublishPointCloud(meshcat, f"point_clouds/camera_{name}/cloud", cloud_3mm, point_size=0.003)
    meshcat.SetTransform(f"point_clouds/camera_{name}", station.camera_pose(name))
    print(f"camera {name}: {cloud_C.size()} points, {cloud_3mm.size()} after downsampling")
merged_5mm = downsample(merged, 0.005)
PublishPointCloud(meshcat, "point_clouds/merged", merged_5mm, point_size=0.005)
meshcat.SetProperty("point_clouds/merged", "visible", False)
print(f"merged: {merged.size()} points, {merged_5mm.size()} after downsampling")

# %% [markdown]
# The same clouds in matplotlib. Left, the merged cloud seen from above, each
# point in its own colour: the table with the three objects on it (and the arm
# reaching over it), the cabinet's top beyond. Right, a 3D view of the
# downsampled cloud coloured by the camera that saw each point.

# %%
fig = plt.figure(figsize=(13, 5.5))
ax = fig.add_subplot(1, 2, 1)
top = merged_5mm.xyzs()
order = np.argsort(top[2])  # draw low points first, so the view from above is right
ax.scatter(top[1, order], top[0, order], c=merged_5mm.rgbs()[:, order].T / 255, s=2, marker="s")
ax.set_xlim(0.5, -0.5)
ax.set_ylim(0.2, 1.2)
ax.set_aspect("equal")
ax.set_xlabel("y (m)")
ax.set_ylabel("x (m)")
ax.set_title("merged cloud from above")

ax = fig.add_subplot(1, 2, 2, projection="3d")
for (name, cloud_C), colour in zip(camera_clouds.items(), ["tab:red", "tab:green", "tab:blue"]):
    cloud_W = downsample(cloud_C, 0.02)
    p = station.camera_pose(name) @ cloud_W.xyzs().astype(float)
    keep = (p[0] > 0.2) & (p[0] < 1.2) & (np.abs(p[1]) < 0.5) & (p[2] > -0.05)
    ax.scatter(*p[:, keep], s=1, color=colour, label=f"camera {name}")
ax.set_xlabel("x (m)")
ax.set_ylabel("y (m)")
ax.set_zlabel("z (m)")
ax.view_init(elev=25, azim=-150)
ax.legend(markerscale=8)
ax.set_title("each camera's cloud, in the world")
plt.show()

# %% [markdown]
# ## Pose estimation: a DOPE-style network
#
# DOPE (Tremblay et al., 2018) turns pose estimation into finding points in an
# image. For each object it knows, a convolutional network outputs nine
# **belief maps**, one for each of the eight corners of the object's bounding
# cuboid and one for its centre: how much it believes that point is at each
# pixel. The peak of each map is a keypoint. Given where nine (or at least six)
# known points of the object appear in the image and the camera's intrinsics,
# the pose $X_{CO}$ of the object in the camera frame follows from the
# **perspective-n-point** problem (OpenCV's `solvePnP`), and the camera's
# calibrated pose gives $X_{WO} = X_{WC} X_{CO}$. The network needs no depth
# image, which is why it can be fast; it can only be as exact as a keypoint is
# placed, and a pixel at a metre away is about 1.6 mm sideways and much more
# along the view.
#
# DOPE's other idea is its training data: synthetic images with **domain
# randomisation** (random lighting, textures, backgrounds and distractor
# objects), so that the network learns the object and not the scene. The
# course's network is trained the same way, on the CPU, on images the project
# renders of its own station (`python -m manipulation.perception.dope.train`;
# the README gives the exact command). The chapter's cabinet scene was not in its
# training data.
#
# The estimator is a System with one input, the colour image of camera
# `ESTIMATOR_CAMERA`, and two outputs: the pose bundle of the objects it found,
# and the image with their cuboids drawn (thesis figs. 4-7, 4-8). The network
# runs once per image, however many of the outputs are read.

# %%
estimator_context = estimator.GetMyContextFromRoot(context)
annotated = estimator.GetOutputPort("annotated_image").Eval(estimator_context).data
estimated = diagram.GetOutputPort("pose_bundle").Eval(context)

fig, ax = plt.subplots(figsize=(8, 6))
ax.imshow(annotated[:, :, :3])
ax.set_title(f"camera {ESTIMATOR_CAMERA}, annotated by the pose estimator")
ax.axis("off")
plt.show()
print("found:", ", ".join(sorted(estimated)))

# %% [markdown]
# ### Estimated versus true poses
#
# To score an estimate, compare it with the ground truth. Three numbers per
# object: the distance between the estimated and true origins, the angle of the
# rotation between them, and the **ADD** (average distance of model points,
# the pose benchmarks' standard score): move the object's model points once with
# the true and once with the estimated pose, and average how far each point
# landed from where it should be. ADD folds translation and rotation into one
# length that is small only when the whole object is in the right place. DOPE's
# authors count a pose as correct when its ADD is below 2 cm
# (`BENCHMARK_ADD_THRESHOLD`).
#
# One caveat decides how to score this estimator. Its keypoints are the corners
# of a cuboid, and a cuboid looks the same turned half a turn about any of its
# axes: from the corners alone, the front of a box cannot be told from its back.
# The course's network is trained to find the corners *up to* those turns
# (`dope.data.SHAPE_SYMMETRIES`), so it may put a box's printed front at the
# back. For a robot that grasps the box by its faces that turn does not matter,
# and refinement cannot undo it (the shape fits equally well both ways). So each
# estimate is scored against the closest of the turned true poses: the rotation
# error is the smallest over the turns, and the ADD is the smallest over them too.
# The soup can is symmetric about its axis, so for it the score is **ADD-S**, the
# mean distance from each estimated point to the *closest* true point, and its
# rotation error is only the tilt of its axis.

# %%
model_points = {name: model_point_cloud(name) for name in object_names}
SYMMETRIC = {"005_tomato_soup_can"}  # about its axis, its y axis: scored by ADD-S


def errors(name, X_est):
    """(translation mm, rotation deg, ADD or ADD-S mm) of the estimate X_est of object `name`,
    up to the half turns of its cuboid (SHAPE_SYMMETRIES: sign flips of two of its axes)."""
    if name in SYMMETRIC:
        e = pose_error(truth[name], X_est, model_points[name], symmetric=True)
        return 1000 * e["translation_m"], e["rotation_deg"], 1000 * e["add_m"]
    turned = [
        X_est @ RigidTransform(RotationMatrix(np.diag(np.asarray(signs, float))), [0, 0, 0])
        for signs in SHAPE_SYMMETRIES[name]
    ]
    e = min(
        (pose_error(truth[name], X, model_points[name]) for X in turned), key=lambda e: e["add_m"]
    )
    return 1000 * e["translation_m"], e["rotation_deg"], 1000 * e["add_m"]


def print_errors(bundle, names=object_names):
    print(f"{'object':<22}{'translation':>12}{'rotation':>10}{'ADD(-S)':>10}")
    for name in names:
        if name not in bundle:
            print(f"{name:<22}{'not found':>12}")
            continue
        t, r, add = errors(name, bundle[name])
        print(f"{name:<22}{t:9.1f} mm{r:6.1f} deg{add:7.1f} mm")


# %%
print_errors(estimated)


# %% [markdown]
# The estimator finds all six. Its rotations are within about 25° (up to the
# cuboid's turns), and its positions are off by a few millimetres to about 5 cm,
# almost all of it along the camera's line of sight: from a single image, an
# object's distance is read from its apparent size, and a keypoint one pixel
# off at a metre changes that size by a percent or so. Sideways, the
# estimates are within a few millimetres. That is the kind of error refinement
# is for: the depth images measure exactly the distance that the colour image
# cannot.

# %% [markdown]
# In MeshCat, each object's model points are drawn at its true pose (green) and
# at the estimated pose (orange); the refined poses of the next section will
# join them in blue (the point clouds are switched off; switch them back on in
# the Controls panel). Below, the same model points projected into the image of
# camera `ESTIMATOR_CAMERA` (thesis fig. 4-9), and seen
# from above, with that camera's lines of sight to the objects.


# %%
def show_model_points(path, bundle, rgba):
    for name, X_WO in bundle.items():
        cloud = make_point_cloud(X_WO @ model_points[name])
        PublishPointCloud(meshcat, f"poses/{path}/{name}", cloud, point_size=0.003, rgba=rgba)


meshcat.SetProperty("point_clouds", "visible", False)
show_model_points("true", truth, Rgba(0.1, 0.8, 0.1, 1))
show_model_points("estimated", estimated, Rgba(1.0, 0.5, 0.0, 1))


def project(camera_name, p_W):
    """Pixels (2, N) of the world points p_W (3, N) in camera `camera_name`'s image."""
    K = camera_info(scenario_cameras(scenario)[int(camera_name)].intrinsics).intrinsic_matrix()
    p_C = station.camera_pose(camera_name).inverse() @ p_W
    return (K @ p_C)[:2] / p_C[2]


rgb = images[ESTIMATOR_CAMERA][0]
p_WC = station.camera_pose(ESTIMATOR_CAMERA).translation()
fig, (ax_image, ax_top) = plt.subplots(1, 2, figsize=(14, 5.5), width_ratios=[4, 3])
ax_image.imshow(rgb)
for bundle, colour, label in ((truth, "limegreen", "true"), (estimated, "darkorange", "estimated")):
    for i, (name, X_WO) in enumerate(bundle.items()):
        p = X_WO @ model_points[name][:, ::4]
        ax_image.scatter(
            *project(ESTIMATOR_CAMERA, p), s=0.5, color=colour, label=label if i == 0 else None
        )
        ax_top.scatter(p[1], p[0], s=0.5, color=colour, label=label if i == 0 else None)
for X_WO in truth.values():  # the lines of sight from the camera to the true objects
    ax_top.plot(
        [p_WC[1], X_WO.translation()[1]],
        [p_WC[0], X_WO.translation()[0]],
        color="grey",
        linewidth=0.5,
    )
ax_top.plot(p_WC[1], p_WC[0], "k^")
ax_top.annotate(
    f"camera {ESTIMATOR_CAMERA}", (p_WC[1], p_WC[0]), xytext=(-8, 4), textcoords="offset points"
)
ax_image.set_xlim(0, rgb.shape[1])
ax_image.set_ylim(rgb.shape[0], 0)
ax_image.axis("off")
ax_image.set_title(f"seen by camera {ESTIMATOR_CAMERA}")
ax_top.invert_xaxis()
ax_top.set_aspect("equal")
ax_top.set_xlabel("y (m)")
ax_top.set_ylabel("x (m)")
ax_top.set_title("seen from above")
ax_top.legend(markerscale=10, loc="upper left")
plt.show()

# %% [markdown]
# ## Pose refinement
#
# `PoseRefinement` (thesis 4.2.4) improves each pose of the bundle in two steps,
# each a plain Python function that you can replace, per object:
#
# ```
# segment(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)
# align(p_W_segmented, colors_segmented, p_M, X_WM_init) -> X_WM
# ```
#
# `p_W` (3 x N) and `colors` (3 x N, uint8) are the scene cloud, `p_M` the
# object's model points in its own frame, and `X_WM_init` the estimator's guess.
# The defaults are the thesis's: `segment_box_around_guess` keeps the scene
# points in an axis-aligned box centred on the guess, as wide as the object's
# largest dimension each way (so the table under the object and a neighbour
# come along); `align_point_to_point` runs point-to-point ICP from the guess,
# then a second pass that ignores matches longer than 1 cm (the model's far
# side, which no camera saw, would otherwise pull it towards the cameras).
# An object whose segmentation keeps fewer than 10 points keeps its guess, and
# says so in a warning.
#
# The diagram's refinement reads the estimator's bundle and the merged cloud:

# %%
refined = diagram.GetOutputPort("refined_pose_bundle").Eval(context)
print_errors(refined)
show_model_points("refined", refined, Rgba(0.2, 0.4, 1.0, 1))

# %% [markdown]
# Four of the six come within 2 mm. The two boxes in the cabinet do
# worse, and for the reason of thesis fig. 4-14: only cameras 0 and 1 see into
# the cabinet, from below the shelves and in front, so the clouds hold little
# more than the boxes' front faces. The model's hidden faces still find
# partners, on the front face's edges and on the shelf, and pull the model
# towards them; the sugar box ends up 4 mm off. The thin gelatin box on the
# upper shelf, which shows the cameras little besides its front face, slides
# down that face by almost 2 cm: nothing in its cloud holds it up. A
# segmentation or alignment that knows it stands on its shelf would, which is
# the idea of the potted meat can's segmentation below.
#
# What each default segmentation kept, from the refinement's
# `segmented_point_cloud_{name}` ports, in MeshCat under `segmented/default`
# (switch `poses` off in the Controls panel to see them).

# %%
refinement_context = refinement.GetMyContextFromRoot(context)
for name in refined:
    segmented = refinement.GetOutputPort(f"segmented_point_cloud_{name}").Eval(refinement_context)
    PublishPointCloud(meshcat, f"segmented/default/{name}", segmented, point_size=0.003)
    print(f"{name:<22}{segmented.size():7d} points")


# %% [markdown]
# ## Custom segmentations: two worked examples
#
# The default segmentation assumes two things: that the guess is close enough
# for the box around it to contain the object, and that ICP can ignore whatever
# else the box holds. Thesis figs. 4-12 and 4-13 show a case for each, and a
# custom segmentation function for it. Both are in the library
# (`segment_mustard_by_colour`, `segment_potted_meat_near_shelf`), and both are
# written out again below with the library's building blocks, so that you can
# change them and run the cells again.
#
# A stand-alone `PoseRefinement` does the refining here: the same System as in
# the diagram, with its two input ports fixed to the merged cloud and a pose
# bundle, so that one cell can try any segmentation on any guess.


# %%
def initial_guess(name):
    """The pose of `name` in the bundle `estimated`; if the estimator did not find the object,
    its true pose moved by 2 cm and turned by 10 degrees, so that the examples still run."""
    if name in estimated:
        return estimated[name]
    print(
        f"The estimator did not find {name}; starting from its true pose moved 2 cm and "
        "turned 10 deg instead."
    )
    return truth[name] @ RigidTransform(AngleAxis(np.radians(10), [0, 0, 1]), [0.02, 0, 0])


def refine(name, guess, segment=None):
    """The refined pose of `name` from the initial pose `guess` with the segmentation function
    `segment` (None: the default), and the segmented points, from a PoseRefinement System."""
    system = MakePoseRefinement([name], segmentations={name: segment} if segment else None)
    system_context = system.CreateDefaultContext()
    system.GetInputPort("point_cloud").FixValue(system_context, merged)
    system.GetInputPort("pose_bundle").FixValue(system_context, {name: guess})
    X = system.GetOutputPort("refined_pose_bundle").Eval(system_context)[name]
    segmented = system.GetOutputPort(f"segmented_point_cloud_{name}").Eval(system_context)
    return X, segmented


def compare_segmentations(name, guess, segmentations, window=0.15):
    """Refines `name` from `guess` with each segmentation; prints the errors and shows the
    segmented points in MeshCat, and in matplotlib from above and from the front (the robot's
    side), within `window` (m) of the true position."""
    fig, axes = plt.subplots(
        2, len(segmentations), figsize=(4.5 * len(segmentations), 8), squeeze=False
    )
    print(f"{name}, initial guess: ADD {errors(name, guess)[2]:.1f} mm")
    print(f"{'segmentation':<22}{'points':>7}{'translation':>13}{'rotation':>10}{'ADD':>9}")
    results = {}
    centre = truth[name].translation()
    for col, (label, segment) in enumerate(segmentations.items()):
        X, segmented = refine(name, guess, segment)
        results[label] = X
        t, r, add = errors(name, X)
        print(f"{label:<22}{segmented.size():7d}{t:10.1f} mm{r:6.1f} deg{add:6.1f} mm")
        PublishPointCloud(meshcat, f"segmented/{name}/{label}", segmented, point_size=0.003)
        shown = downsample(segmented, 0.002)
        for row, (i, j) in enumerate(((1, 0), (1, 2))):  # (y, x) from above, (y, z) from the front
            ax = axes[row, col]
            ax.scatter(shown.xyzs()[i], shown.xyzs()[j], c=shown.rgbs().T / 255, s=1)
            for X_WO, colour, what in (
                (truth[name], "limegreen", "true"),
                (guess, "darkorange", "guess"),
                (X, "royalblue", "refined"),
            ):
                p = X_WO @ model_points[name][:, ::4]
                ax.scatter(p[i], p[j], s=0.3, color=colour, label=what)
            ax.set_xlim(
                centre[i] + window, centre[i] - window
            )  # +y to the left, as seen from the robot
            ax.set_ylim(centre[j] - window, centre[j] + window)
            ax.set_aspect("equal")
            ax.set_xlabel("y (m)")
            ax.set_ylabel("xz"[row] + " (m)")
        axes[0, col].set_title(f"{label}: ADD {add:.1f} mm")
    axes[0, 0].legend(markerscale=10, loc="upper left")
    plt.show()
    return results


# %% [markdown]
# ### The mustard bottle: by colour
#
# The mustard bottle is bright yellow, and nothing near it is. So (thesis
# fig. 4-12, right): take the default box, keep only its yellow points, then
# drop the yellow specks that are not near many other yellow points
# (statistical outlier removal: a point whose mean distance to its 20 nearest
# neighbours is more than two standard deviations above the average). Colour is
# judged in HSV, where shading changes a colour's value far more than its hue.


# %%
def my_mustard_segmentation(p_W, colors, p_M, X_WM_init, std_ratio=2.0):
    p_W, colors = segment_box_around_guess(p_W, colors, p_M, X_WM_init)
    yellow = is_yellow(colors)
    p_W, colors = p_W[:, yellow], colors[:, yellow]
    keep = remove_statistical_outliers(p_W, num_neighbors=20, std_ratio=std_ratio)
    return p_W[:, keep], colors[:, keep]


MUSTARD = "006_mustard_bottle"
mustard = compare_segmentations(
    MUSTARD,
    initial_guess(MUSTARD),
    {
        "default (box)": None,
        "by colour (library)": segment_mustard_by_colour,
        "by colour (yours)": my_mustard_segmentation,
    },
)


# %% [markdown]
# Top row from above, bottom row from the robot's side: the segmented points in
# their own colours, and the model at the true pose in green, at the guess in
# orange and refined in blue. The colour segmentation is much cleaner: the
# table, the cabinet's side and the door are gone. And yet, as in the thesis,
# it is not the better one for ICP. The bottle's label is red and white, so the
# yellow cloud has a hole where the label is: it is a smaller part of the
# bottle, and the model has less to hold on to. The box keeps all of the
# bottle, and the table and the door around it do not mislead ICP, whose
# matches run from each model point to its nearest scene point. Change
# `my_mustard_segmentation` and run the cell again: keep the label's colours
# too, or drop the outlier removal (`std_ratio=np.inf`), and watch the points
# and the error.

# %% [markdown]
# ### The potted meat can: an enlarged box on its shelf
#
# The potted meat can stands on the lower shelf, far from the estimator's
# camera, where a pixel covers more and the estimate is worse. When the guess is
# far off, the default box around it holds the wrong points, or none at all,
# and ICP cannot recover (thesis fig. 4-13). The thesis's fix uses what the
# robot knows: the can is on the lower shelf, where the robot itself put it. So
# take a box 2.5 times the default size around the guess, then keep only the
# points above the shelf's top and below the can's height above it.


# %%
def my_potted_meat_segmentation(p_W, colors, p_M, X_WM_init, scale=2.5, clearance=0.003):
    extent = np.max(p_M.max(axis=1) - p_M.min(axis=1))
    p_W, colors = segment_box_around_guess(p_W, colors, p_M, X_WM_init, half_width=scale * extent)
    shelf_z = max(z for z in CABINET_SHELF_TOPS_Z if z <= X_WM_init.translation()[2])
    on_shelf = (p_W[2] > shelf_z + clearance) & (p_W[2] < shelf_z + extent)
    return p_W[:, on_shelf], colors[:, on_shelf]


MEAT = "010_potted_meat_can"
meat = compare_segmentations(
    MEAT,
    initial_guess(MEAT),
    {
        "default (box)": None,
        "near shelf (library)": segment_potted_meat_near_shelf,
        "near shelf (yours)": my_potted_meat_segmentation,
    },
)

# %% [markdown]
# From a guess as good as the estimator's,
# both work. The difference shows when the guess is worse, as the thesis's was
# after the robot had moved the can deeper into the cabinet. Here is the same
# can from a guess 12 cm off (the guess above, moved 10 cm towards the robot,
# 6 cm sideways and 3 cm up): the default box now holds mostly the front of the
# shelf and only a corner of the can, and ICP fits the model to that. The shelf
# segmentation still finds the can; it also keeps a few points of the arm,
# which reaches in at the can's height, but they are too far from the model to
# pull it.

# %%
far_guess = RigidTransform(
    initial_guess(MEAT).rotation(), initial_guess(MEAT).translation() + [-0.10, 0.06, 0.03]
)
meat_far = compare_segmentations(
    MEAT,
    far_guess,
    {
        "default (box)": None,
        "near shelf (library)": segment_potted_meat_near_shelf,
    },
)

# %% [markdown]
# ## How good is each stage?
#
# All poses together, per object: the estimator alone,
# then refined with the default segmentations, then with the two custom
# segmentations (the other four objects keep the default): translation (mm),
# rotation (degrees) and ADD(-S) (mm).

# %%
custom_refinement = MakePoseRefinement(
    object_names,
    segmentations={MUSTARD: segment_mustard_by_colour, MEAT: segment_potted_meat_near_shelf},
)
custom_context = custom_refinement.CreateDefaultContext()
custom_refinement.GetInputPort("point_cloud").FixValue(custom_context, merged)
custom_refinement.GetInputPort("pose_bundle").FixValue(custom_context, estimated)
custom = custom_refinement.GetOutputPort("refined_pose_bundle").Eval(custom_context)

stages = {"estimator": estimated, "+ refinement": refined, "+ custom segm.": custom}
table = {
    stage: {name: errors(name, bundle[name]) for name in bundle} for stage, bundle in stages.items()
}

print(f"{'':<22}" + "".join(f"{stage:>21}" for stage in stages))
print(f"{'':<22}" + f"{'mm':>9}{'deg':>6}{'ADD':>6}" * len(stages))
for name in object_names:
    row = [
        f"{'not found':>21}"
        if name not in table[stage]
        else "{:9.1f}{:6.1f}{:6.1f}".format(*table[stage][name])
        for stage in stages
    ]
    print(f"{name:<22}" + "".join(row))

# %% [markdown]
# The numbers depend on the rendering and on the floating-point details of
# this machine, in the last digit. The facts below do not, and the tests check
# them: how many poses are within DOPE's 2 cm threshold at each stage, and how
# much refinement helps.

# %%
# NBVAL_CHECK_OUTPUT
threshold_mm = 1000 * BENCHMARK_ADD_THRESHOLD
print(f"{'within 2 cm ADD(-S)':<22}" + "".join(f"{stage:>16}" for stage in stages))
for name in object_names:
    print(
        f"{name:<22}"
        + "".join(
            f"{'not found' if name not in table[stage] else ('yes' if table[stage][name][2] < threshold_mm else 'no'):>16}"
            for stage in stages
        )
    )
refined_adds = [table["+ refinement"][name][2] for name in table["+ refinement"]]
print("median refined ADD(-S) below 5 mm:", bool(np.median(refined_adds) < 5.0))
print(
    "refinement improves every pose:",
    all(
        table["+ refinement"][name][2] < table[next(iter(stages))][name][2]
        for name in table["+ refinement"]
    ),
)

# %% [markdown]
# ## ICP and its variants
#
# ICP (Besl and McKay, 1992) alternates two steps: match every model point to
# its nearest scene point (a KD-tree finds them), then find the rigid motion
# that best maps the model points onto their matches, in closed form (centre
# both sets, and the rotation is read off the SVD of their cross-covariance).
# It converges to the nearest local minimum, which is why it needs a good
# initial guess. `manipulation/perception/icp.py` has four variants, each a
# function to read in one screen:
#
# - `icp_point_to_point`: the plain algorithm.
# - `icp_point_to_plane`: minimise each match's distance along the scene's
#   surface normal, so that points may slide along a flat face; it converges in
#   far fewer iterations. The normals come from `estimate_normals_pca`.
# - `icp_trimmed`: fit only the shortest `inlier_fraction` of the matches.
# - `icp_ransac`: keep only the matches that one rigid motion explains
#   (RANSAC), then refine on them.
#
# A clean test: the mustard bottle's model cloud, sampled a second time (other
# points on the same surface) and moved to a known pose, from a start 10° and
# 3 cm off.

# %%
p_M = model_points[MUSTARD]
X_SM = RigidTransform(
    AngleAxis(1.0, [0.2, -0.3, 0.9] / np.linalg.norm([0.2, -0.3, 0.9])), [0.5, 0.1, 0.3]
)
axis, direction = np.array([1.0, 2.0, 3.0]), np.array([2.0, -1.0, 1.0])
X_init = X_SM @ RigidTransform(
    AngleAxis(np.radians(10), axis / np.linalg.norm(axis)),
    0.03 * direction / np.linalg.norm(direction),
)
p_S = X_SM @ model_point_cloud(MUSTARD, seed=1)
camera_S = X_SM.translation() + [0.4, -0.3, 0.3]  # a viewpoint, to orient the normals
n_S = estimate_normals_pca(p_S, k=12, viewpoint=camera_S)


def print_icp(results):
    print(f"{'variant':<16}{'iterations':>11}{'translation':>14}{'rotation':>11}")
    for label, result in results.items():
        X_err = X_SM.inverse() @ result.X
        print(
            f"{label:<16}{result.iterations:11d}"
            f"{1000 * np.linalg.norm(X_err.translation()):11.1f} mm"
            f"{np.degrees(X_err.rotation().ToAngleAxis().angle()):7.1f} deg"
        )


# %%
# NBVAL_CHECK_OUTPUT
print_icp(
    {
        "point-to-point": icp_point_to_point(p_S, p_M, X_init),
        "point-to-plane": icp_point_to_plane(p_S, n_S, p_M, X_init),
        "trimmed": icp_trimmed(p_S, p_M, X_init),
        "RANSAC": icp_ransac(p_S, p_M, X_init),
    }
)

# %% [markdown]
# All four land within half a millimetre and a degree; point-to-plane gets
# there in a fraction of the iterations. The remaining error is the sampling:
# 2000 points over the bottle are a few millimetres apart.
#
# A real scene is harder in two ways. The camera sees only the side of the
# object that faces it (thesis fig. 4-14), so the model's far half has no true
# partner, and there is clutter around it. Below, only the half of the bottle
# that faces `camera_S` is kept, and 30 % of the scene is random points around
# it. Plain ICP is dragged off; trimming to a little more than the seen share
# of the model (45 %), or RANSAC, ignore the unmatched half.

# %%
# NBVAL_CHECK_OUTPUT
centre = X_SM.translation()[:, None]
seen = np.sum((p_S - centre) * (camera_S[:, None] - centre), axis=0) > 0
rng = np.random.default_rng(2)
low, high = p_S.min(axis=1) - 0.03, p_S.max(axis=1) + 0.03
clutter = low[:, None] + (high - low)[:, None] * rng.random((3, int(0.3 / 0.7 * seen.sum())))
p_S_hard = np.hstack([p_S[:, seen], clutter])
print(f"scene: {seen.sum()} points on the seen half, {clutter.shape[1]} of clutter")
print_icp(
    {
        "point-to-point": icp_point_to_point(p_S_hard, p_M, X_init),
        "trimmed (45 %)": icp_trimmed(p_S_hard, p_M, X_init, inlier_fraction=0.45),
        "RANSAC": icp_ransac(p_S_hard, p_M, X_init, inlier_threshold=0.005, seed=0),
    }
)

# %% [markdown]
# PoseRefinement's default alignment does something in between: plain ICP, then
# a second pass that drops matches longer than 1 cm. To try another variant on
# the station's clouds, wrap it in the alignment signature and pass it to
# `MakePoseRefinement`, for one object or several:
#
# ```python
# def align_ransac(p_W, colors, p_M, X_WM_init):
#     return icp_ransac(p_W, p_M, X_WM_init).X
#
# MakePoseRefinement(object_names, alignments={"009_gelatin_box": align_ransac})
# ```
#
# The gelatin box is a good one to try: which variant, or which segmentation,
# stops it sliding down its front face?

# %% [markdown]
# ## Playing with the pipeline: three sliders
#
# Each stage above has a knob worth turning by hand. The sliders below redraw
# MeshCat (under `playground/` in its scene tree) each time one moves.
#
# **The camera's pose.** Camera 0 swings about the vertical line through the
# objects' centre (yaw) and slides along its optical axis (distance). Its depth
# image is rendered again and its point cloud redrawn: watch which faces the
# camera stops seeing, and how the cloud thins out with distance.

# %%
import ipywidgets as widgets
from IPython.display import display

camera_name = station.camera_names()[0]
sensor = station.GetSubsystemByName(f"camera_{camera_name}")
sensor_context = sensor.GetMyContextFromRoot(context)
X_WC_start = station.camera_pose(camera_name)
p_WT = np.mean([X.translation() for X in truth.values()], axis=0)  # what it swings about
to_cloud_0 = diagram.GetSubsystemByName(f"point_cloud_{camera_name}")
yaw_slider = widgets.FloatSlider(value=0.0, min=-60, max=60, step=5, description="yaw (deg)")
distance_slider = widgets.FloatSlider(
    value=0.0, min=-0.3, max=0.3, step=0.05, description="closer (m)"
)
camera_readout = widgets.Label()


def move_camera(change=None):
    """Puts camera 0 at the sliders' pose, renders it, and redraws its cloud in MeshCat."""
    R = RotationMatrix.MakeZRotation(np.radians(yaw_slider.value))
    X_WC = RigidTransform(R, p_WT) @ RigidTransform(p_WT).inverse() @ X_WC_start
    X_WC = X_WC @ RigidTransform([0, 0, distance_slider.value])  # along C's z, its optical axis
    sensor.SetX_PB(sensor_context, X_WC)
    cloud_C = remove_invalid(
        to_cloud_0.point_cloud_output_port().Eval(to_cloud_0.GetMyContextFromRoot(context))
    )
    PublishPointCloud(meshcat, "playground/camera/cloud", downsample(cloud_C, 0.004))
    meshcat.SetTransform("playground/camera", X_WC)
    depth = station.GetOutputPort(f"camera_{camera_name}_depth_image").Eval(station_context)
    seen = np.isfinite(depth.data).mean()
    camera_readout.value = f"{cloud_C.size()} points; {seen:.0%} of the pixels have a depth"


yaw_slider.observe(move_camera, names="value")
distance_slider.observe(move_camera, names="value")
move_camera()
display(widgets.VBox([yaw_slider, distance_slider, camera_readout]))

# %% [markdown]
# What the test sets: the camera turned 30 degrees and 20 cm closer, then put
# back where the scenario has it.

# %%
# NBVAL_CHECK_OUTPUT
print("as in the scenario:", camera_readout.value)
yaw_slider.value, distance_slider.value = 30.0, 0.2
print("turned and closer:", camera_readout.value)
yaw_slider.value, distance_slider.value = 0.0, 0.0
sensor.SetX_PB(sensor_context, X_WC_start)

# %% [markdown]
# **The segmentation's box.** The default segmentation keeps the scene points
# in a box around the guess. Too small a box cuts the object; too large a box
# takes in the shelf and the neighbours, and ICP has more to ignore. The slider
# sets the gelatin box's half-width; its points and its refined model are
# redrawn.

# %%
GELATIN = "009_gelatin_box"
box_slider = widgets.FloatSlider(
    value=100 * largest_dimension(model_points[GELATIN]),
    min=2.0,
    max=25.0,
    step=1.0,
    description="half (cm)",
)
box_readout = widgets.Label()


def resegment(change=None):
    half_width = box_slider.value / 100

    def box(p_W, colors, p_M, X_WM_init):
        return segment_box_around_guess(p_W, colors, p_M, X_WM_init, half_width=half_width)

    X, segmented = refine(GELATIN, initial_guess(GELATIN), box)
    PublishPointCloud(meshcat, "playground/segmented", segmented, point_size=0.003)
    model_W = make_point_cloud(X @ model_points[GELATIN])
    PublishPointCloud(meshcat, "playground/refined_model", model_W, rgba=Rgba(0.1, 0.3, 1, 1))
    box_readout.value = (
        f"{segmented.size()} points in the box; refined ADD {errors(GELATIN, X)[2]:.1f} mm"
    )


box_slider.observe(resegment, names="value")
resegment()
display(widgets.VBox([box_slider, box_readout]))

# %%
# NBVAL_CHECK_OUTPUT
for half in (4.0, 12.0, 20.0):
    box_slider.value = half
    print(f"half-width {half:4.1f} cm: {box_readout.value}")

# %% [markdown]
# **ICP, one iteration at a time.** The hard case above (half the bottle seen,
# 30 % clutter), with plain point-to-point ICP stopped after $k$ iterations:
# the slider steps $k$, and MeshCat shows the scene (grey) and the model where
# iteration $k$ put it (blue). Step through and watch the clutter drag it.

# %%
ICP_STEPS = 30
iterates = [X_init]
for _ in range(ICP_STEPS):  # one iteration at a time, each from the pose the last one left
    step = icp_point_to_point(p_S_hard, p_M, iterates[-1], max_iterations=1, tolerance=0.0)
    iterates.append(step.X)
PublishPointCloud(
    meshcat, "playground/icp/scene", make_point_cloud(p_S_hard), rgba=Rgba(0.5, 0.5, 0.5, 1)
)
icp_slider = widgets.IntSlider(value=0, min=0, max=ICP_STEPS, description="iteration")
icp_readout = widgets.Label()


def show_iterate(change=None):
    X = iterates[icp_slider.value]
    PublishPointCloud(
        meshcat, "playground/icp/model", make_point_cloud(X @ p_M), rgba=Rgba(0.1, 0.3, 1, 1)
    )
    X_err = X_SM.inverse() @ X
    icp_readout.value = (
        f"{1000 * np.linalg.norm(X_err.translation()):.1f} mm, "
        f"{np.degrees(X_err.rotation().ToAngleAxis().angle()):.1f} deg from the truth"
    )


icp_slider.observe(show_iterate, names="value")
show_iterate()
display(widgets.VBox([icp_slider, icp_readout]))

# %%
# NBVAL_CHECK_OUTPUT
for k in (0, 1, 5, ICP_STEPS):
    icp_slider.value = k
    print(f"iteration {k:2d}: {icp_readout.value}")

# %% [markdown]
# ## Exercises
#
# Each exercise is a notebook in `exercises/`: a working diagram with one part
# left for you to write, and a last cell, `self_check`, that grades yours on the
# spot with the autograder's own checks. This chapter's:
#
# - `exercises/perception/depth_to_point_cloud.ipynb`: from a depth image to a
#   point cloud in the world;
# - `exercises/perception/point_cloud_concatenation.ipynb`: merging the three
#   cameras' clouds;
# - `exercises/perception/pnp.ipynb`: the pose estimator's last step: from the
#   network's 2-D keypoints to the object's pose (PnP), with missing and wrong
#   keypoints;
# - `exercises/perception/segmentation.ipynb`: segmentations of your own for the
#   mustard bottle and the far potted meat can;
# - `exercises/perception/icp.ipynb`: point-to-point ICP.
#
# ## What comes next
#
# The refined pose bundle is what a planner needs: chapter 4 plans grasps and
# motions to the poses found here, and chapter 5 wires the whole stack (thesis
# fig. 6-2), with this chapter's diagram between the station's cameras and the
# behaviour tree.
