# ---
# jupyter:
#   autograder:
#     exercise: perception/depth_to_point_cloud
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
# # Exercise: from a depth image to a point cloud
#
# Chapter 3 turned each of the station's depth images into a point cloud with Drake's
# `DepthImageToPointCloud`, and merged the three cameras' clouds with Drake's
# `PointCloudConcatenation` (thesis section 4.2.1). In this exercise you write the first of
# those Systems yourself and drop it into the same diagram, in place of Drake's.
#
# You write one class, `DepthImageToPointCloud`, in the cell under **Your System**. Everything
# else in this notebook already works and stays as it is. The last cell, the **self-check**,
# scores your System with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it, and builds it, as Drake's is built, for the station's cameras at a
# quarter of their resolution (160 x 120 pixels). It checks your ports against Drake's, wires your
# System into the point-cloud pipeline in place of Drake's, runs three seeded scenarios (the
# cabinet in the camera frame; the cabinet in the world frame, with some NaN and zero pixels; the
# clutter bins as 16-bit millimetres) and compares your clouds, pixel by pixel, and the pipeline's
# merged cloud with Drake's:
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | the four ports: names, abstract types |
# | `points` | 3 | camera-frame points within 0.1 mm (within 1 cm: half) |
# | `invalid_depth` | 1.5 | NaN pixels become NaN points, 0 and "too far" become +inf points |
# | `colors` | 1 | each point has its pixel's colour |
# | `camera_pose` | 1.5 | with `camera_pose` connected, points in the parent frame |
# | `depth_scale` | 1 | millimetre images with `scale=0.001` |
# | `diagram` | 1 | the merged cloud of the pipeline with your System in it |
#
# Your System must be your own: a `LeafSystem` written in this notebook, which does not use
# Drake's `DepthImageToPointCloud` (a System that wraps Drake's scores 0).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pydrake.perception as drake_perception
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.perception import PointCloudConcatenation
from pydrake.systems.primitives import ConstantValueSource
from pydrake.systems.sensors import ImageDepth16U, ImageDepth32F, ImageRgba8U, PixelType

from autograder import self_check
from manipulation.perception import camera_info, remove_invalid
from manipulation.station import LoadScenario, MakeManipulationStation, scenario_cameras
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The station's cameras
#
# The cabinet station of chapter 2, with its three RGB-D cameras. Each gives a colour image
# (`ImageRgba8U`: height x width x 4 bytes, red, green, blue, alpha) and a depth image
# (`ImageDepth32F`: height x width x 1 floats, the distance along the camera's optical axis in
# metres). A pixel whose surface is beyond the sensor's range holds `inf`; a real sensor also
# returns 0 where it saw nothing and NaN where it could not decide.

# %%
# NBVAL_CHECK_OUTPUT
scenario = LoadScenario(filename="cabinet")
station = MakeManipulationStation(scenario)
station_context = station.CreateDefaultContext()
cameras = {c.name: c for c in scenario_cameras(scenario)}
images = {}
for name in station.camera_names():
    depth = station.GetOutputPort(f"camera_{name}_depth_image").Eval(station_context)
    rgb = station.GetOutputPort(f"camera_{name}_rgb_image").Eval(station_context)
    images[name] = (depth, rgb)
    d = depth.data[:, :, 0]
    print(
        f"camera {name}: depth {d.shape} {d.dtype}, {np.isinf(d).mean():.1%} of pixels beyond "
        f"range; colour {rgb.data.shape} {rgb.data.dtype}"
    )

# %%
fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
depth, rgb = images["0"]
axes[0].imshow(rgb.data[:, :, :3])
axes[0].set_title("camera 0: colour")
shown = axes[1].imshow(np.minimum(depth.data[:, :, 0], 2.0), cmap="gray")
axes[1].set_title("camera 0: depth (m)")
fig.colorbar(shown, ax=axes[1])
for ax in axes:
    ax.axis("off")
plt.show()

# %% [markdown]
# ## The diagram you will drop your System into
#
# The course's point-cloud pipeline (`manipulation.perception.AddPointCloudPipeline`) gives each
# camera one depth-to-cloud converter, and feeds the three clouds, each in its camera's frame C,
# to a `PointCloudConcatenation`, which moves them into the world frame with the cameras' poses
# X_WC and merges them. Here it is again, with the converter as a parameter: `make_converter` is
# called with each camera's `CameraInfo`. First with Drake's converter:

# %%
POINT_CLOUD_FIELDS = BaseField.kXYZs | BaseField.kRGBs


def build_pipeline(make_converter):
    """A station and the point-cloud pipeline, with `make_converter(camera_info)` as each
    camera's converter; the diagram exports the merged cloud as `point_cloud`. (A System
    belongs to one Diagram, so each pipeline gets a station of its own.)"""
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeManipulationStation(scenario))
    names = station.camera_names()
    concatenation = builder.AddNamedSystem(
        "point_cloud_concatenation", PointCloudConcatenation(id_list=names)
    )
    for name in names:
        converter = builder.AddNamedSystem(
            f"point_cloud_{name}", make_converter(camera_info(cameras[name].intrinsics))
        )
        builder.Connect(
            station.GetOutputPort(f"camera_{name}_depth_image"),
            converter.GetInputPort("depth_image"),
        )
        builder.Connect(
            station.GetOutputPort(f"camera_{name}_rgb_image"), converter.GetInputPort("color_image")
        )
        builder.Connect(
            converter.GetOutputPort("point_cloud"),
            concatenation.GetInputPort(f"point_cloud_CiSi_{name}"),
        )
        X_WC = builder.AddNamedSystem(
            f"X_WC_{name}", ConstantValueSource(Value(station.camera_pose(name)))
        )
        builder.Connect(X_WC.get_output_port(), concatenation.GetInputPort(f"X_FCi_{name}"))
    builder.ExportOutput(concatenation.GetOutputPort("point_cloud_FS"), "point_cloud")
    return builder.Build()


drakes_diagram = build_pipeline(
    lambda info: drake_perception.DepthImageToPointCloud(info, fields=POINT_CLOUD_FIELDS)
)
show_port_graph(drakes_diagram)


# %% [markdown]
# ## Your System
#
# A pinhole camera with focal lengths $f_x, f_y$ and principal point $(c_x, c_y)$ (in pixels,
# `camera_info.focal_x()`, `focal_y()`, `center_x()`, `center_y()`) sees the point
# $p_C = (x, y, z)$ of its frame C (+z along the optical axis, +x to the image's right, +y down)
# at the pixel
#
# $$u = c_x + f_x \frac{x}{z}, \qquad v = c_y + f_y \frac{y}{z}.$$
#
# Turned around, the pixel $(u, v)$ (column $u$, row $v$) with depth $z$ is the point
#
# $$p_C = \left(\frac{(u - c_x)\, z}{f_x},\; \frac{(v - c_y)\, z}{f_y},\; z\right).$$
#
# Write `DepthImageToPointCloud` as a drop-in replacement for Drake's:
#
# - **Constructor** `DepthImageToPointCloud(camera_info, pixel_type=PixelType.kDepth32F,
#   scale=1.0, fields=BaseField.kXYZs)`, as Drake's.
# - **Input ports** (abstract, declared with `self.DeclareAbstractInputPort(name, Value(model))`):
#   `depth_image` (an `ImageDepth32F()`, or an `ImageDepth16U()` when `pixel_type` is
#   `kDepth16U`), `color_image` (`ImageRgba8U()`), `camera_pose` (`RigidTransform()`, X_PC).
# - **Output port** `point_cloud` (`self.DeclareAbstractOutputPort(name, lambda:
#   Value(PointCloud(0, Fields(fields))), calc)`).
# - **The cloud**: one point per pixel, row by row (point $i$ is pixel $u = i \bmod w$,
#   $v = \lfloor i / w \rfloor$), with depth $z$ = `scale` times the pixel's value. A 16-bit image
#   holds millimetres, so it comes with `scale=0.001`.
# - **Invalid pixels**, as Drake (and the Point Cloud Library) mark them: a NaN pixel becomes the
#   point (NaN, NaN, NaN); a pixel that is too close (0) or too far (`inf` for 32-bit, 65535 for
#   16-bit) becomes (+inf, +inf, +inf).
# - **Colours**: when `fields` has `BaseField.kRGBs`, point $i$'s colour is its pixel's red,
#   green and blue (`color_image.data[v, u, :3]`).
# - **`camera_pose`** is optional: when it is connected (`port.HasValue(context)`), the points
#   are in the parent frame P, $p_P = X_{PC}\, p_C$; when it is not, they stay in the camera
#   frame.
#
# In the calc method, `self.get_input_port(k).Eval(context)` gives an input's value (an image's
# pixels are its `.data`, a numpy array), and `output.get_mutable_value()` is the `PointCloud` to
# fill: `resize(n)`, then write `mutable_xyzs()` (3 x n float32) and `mutable_rgbs()` (3 x n
# uint8). numpy does the whole image at once: `np.mgrid[0:h, 0:w]` gives every pixel's row and
# column.


# %% tags=["exercise"]
class DepthImageToPointCloud(LeafSystem):
    """Converts a depth image (and a colour image) into a point cloud.

    .. pydrake_system::

        name: DepthImageToPointCloud
        input_ports:
        - depth_image
        - color_image (optional)
        - camera_pose (optional)
        output_ports:
        - point_cloud
    """

    def __init__(
        self, camera_info, pixel_type=PixelType.kDepth32F, scale=1.0, fields=BaseField.kXYZs
    ):
        super().__init__()
        # BEGIN SOLUTION: declare the input ports depth_image, color_image, camera_pose and the output port point_cloud
        self._info = camera_info
        self._scale = scale
        self._fields = Fields(fields)
        if pixel_type == PixelType.kDepth32F:
            model, self._too_far = ImageDepth32F(), np.inf
        elif pixel_type == PixelType.kDepth16U:
            model, self._too_far = ImageDepth16U(), 65535
        else:
            raise ValueError(f"pixel_type must be kDepth32F or kDepth16U, not {pixel_type}")
        self._depth = self.DeclareAbstractInputPort("depth_image", Value(model))
        self._color = self.DeclareAbstractInputPort("color_image", Value(ImageRgba8U()))
        self._pose = self.DeclareAbstractInputPort("camera_pose", Value(RigidTransform()))
        self.DeclareAbstractOutputPort(
            "point_cloud", lambda: Value(PointCloud(0, self._fields)), self.CalcPointCloud
        )
        # END SOLUTION

    def CalcPointCloud(self, context, output):
        # BEGIN SOLUTION: compute the point cloud from the depth image (and the colour image and camera_pose)
        depth = self._depth.Eval(context).data[:, :, 0]
        h, w = depth.shape
        v, u = np.mgrid[0:h, 0:w]
        d = depth.astype(np.float64).ravel()
        z = self._scale * d
        info = self._info
        p = np.vstack(
            [
                (u.ravel() - info.center_x()) * z / info.focal_x(),
                (v.ravel() - info.center_y()) * z / info.focal_y(),
                z,
            ]
        )
        if self._pose.HasValue(context):
            X_PC = self._pose.Eval(context)
            p = X_PC.rotation().matrix() @ p + X_PC.translation()[:, np.newaxis]
        p[:, (d == 0) | (d == self._too_far)] = np.inf
        p[:, np.isnan(d)] = np.nan
        cloud = output.get_mutable_value()
        cloud.resize(h * w)
        cloud.mutable_xyzs()[:] = p
        if cloud.has_rgbs() and self._color.HasValue(context):
            rgb = self._color.Eval(context).data[:, :, :3]
            cloud.mutable_rgbs()[:] = rgb.reshape(-1, 3).T
        # END SOLUTION


# %% [markdown]
# Your System's ports, as the autograder will compare them with Drake's:

# %%
# NBVAL_CHECK_OUTPUT
print(
    list_ports(
        DepthImageToPointCloud(camera_info(cameras["0"].intrinsics), fields=POINT_CLOUD_FIELDS)
    )
)

# %% [markdown]
# ## Drop it in
#
# The same pipeline with your System in place of Drake's, and the two merged clouds side by side.
# They should agree to a fraction of a millimetre (your arithmetic is float64, Drake's float32).

# %%
# NBVAL_CHECK_OUTPUT
diagram = build_pipeline(lambda info: DepthImageToPointCloud(info, fields=POINT_CLOUD_FIELDS))
mine = diagram.GetOutputPort("point_cloud").Eval(diagram.CreateDefaultContext())
drakes = drakes_diagram.GetOutputPort("point_cloud").Eval(drakes_diagram.CreateDefaultContext())
mine, drakes = remove_invalid(mine), remove_invalid(drakes)
print(f"merged cloud: {mine.size()} valid points (Drake's: {drakes.size()})")
if mine.size() == drakes.size():
    worst = np.abs(mine.xyzs() - drakes.xyzs()).max()
    print(
        f"largest difference from Drake's: {'under 0.1 mm' if worst < 1e-4 else f'{worst * 1000:.1f} mm'}"
    )
    print(f"colours equal to Drake's: {np.array_equal(mine.rgbs(), drakes.rgbs())}")

# %%
show_port_graph(diagram)

# %%
# The merged cloud from above (every 20th point), in its colours.
p, colors = mine.xyzs()[:, ::20], mine.rgbs()[:, ::20]
keep = (p[2] > -0.05) & (p[2] < 1.0) & (np.abs(p[1]) < 0.8) & (p[0] > -0.3) & (p[0] < 1.3)
plt.figure(figsize=(6, 5))
plt.scatter(p[0, keep], p[1, keep], c=colors[:, keep].T / 255.0, s=1)
plt.gca().set_aspect("equal")
plt.xlabel("x (m)")
plt.ylabel("y (m)")
plt.title("your merged cloud, seen from above")
plt.show()

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System and Drake's on the grader's own seeded images
# (`autograder/inputs/`), compared as the autograder compares them. The score is the one the
# autograder will give. Each line that is not full marks says what differs and, for the mistakes
# it recognises (a missing depth scale, swapped or shifted intrinsics, a transposed rotation,
# unhandled invalid pixels, BGR colours), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("perception/depth_to_point_cloud", DepthImageToPointCloud)

# %% [markdown]
# ## Going further
#
# - Time your System against Drake's on the full 640 x 480 images (`%timeit`). Where does the
#   time go?
# - The RealSense D415's depth stream is 16-bit millimetres. Build your System with
#   `pixel_type=PixelType.kDepth16U, scale=0.001` and feed it
#   `ImageDepth16U` images made from the station's (`np.round(depth * 1000)`): what happens to the
#   precision of far points?
