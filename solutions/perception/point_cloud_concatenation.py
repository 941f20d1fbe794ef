# ---
# jupyter:
#   autograder:
#     exercise: perception/point_cloud_concatenation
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
# # Exercise: merging the cameras' point clouds
#
# Each of the station's three cameras sees the scene from its own side, and its
# `DepthImageToPointCloud` gives a cloud in the camera's own frame $C_i$. Before perception can
# segment an object or fit its model, the clouds have to be in one frame and in one cloud: that is
# Drake's `PointCloudConcatenation` in the course's pipeline (thesis section 4.2.2). In this
# exercise you write it yourself and drop it into the pipeline in place of Drake's.
#
# You write one class, `PointCloudConcatenation`, in the cell under **Your System**. Everything
# else in this notebook already works. The last cell, the **self-check**, scores your System with
# the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it, checks its ports against Drake's, and runs two seeded scenarios: three
# synthetic clouds (ids `'805212060373'`, `'left'` and `'7'`, the way real cameras are named by
# serial number; some NaN points; one cloud without colours; `default_rgb=[12, 200, 34]`), and
# the station's pipeline on the cabinet scene, with Drake's `DepthImageToPointCloud` feeding your
# System. It compares your merged clouds with Drake's, in any order, within 0.1 mm:
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | `point_cloud_CiSi_{id}` and `X_FCi_{id}` for every id, `point_cloud_FS` |
# | `points` | 3.5 | every cloud moved into frame F and merged |
# | `nan_points` | 1.5 | NaN points dropped |
# | `colors` | 1.5 | colours kept with their points; `default_rgb` for a cloud without colours |
# | `diagram` | 2.5 | the station's merged cloud, your System in the pipeline |
#
# Your System must be your own: a `LeafSystem` written in this notebook, which does not use
# Drake's `PointCloudConcatenation` (a System that wraps Drake's scores 0).

# %%
import matplotlib.pyplot as plt
import numpy as np
import pydrake.systems.perception as drake_perception
from pydrake.common.value import Value
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, DepthImageToPointCloud, Fields, PointCloud
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantValueSource

from autograder import self_check
from manipulation.perception import camera_info, remove_invalid
from manipulation.station import LoadScenario, MakeManipulationStation, scenario_cameras
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The diagram you will drop your System into
#
# The course's point-cloud pipeline (`manipulation.perception.AddPointCloudPipeline`): for each
# camera, Drake's `DepthImageToPointCloud` turns the depth and colour images into a cloud in the
# camera frame $C_i$; a constant source gives the camera's pose $X_{WC_i}$; and one
# concatenation takes every pair, a cloud `point_cloud_CiSi_{id}` and its pose `X_FCi_{id}`, and
# outputs the merged cloud `point_cloud_FS` in the common frame F (here the world W). Here it is
# with the concatenation as a parameter: `make_concatenation` is called with the cameras' ids.
# First with Drake's:

# %%
scenario = LoadScenario(filename="cabinet")
cameras = {c.name: c for c in scenario_cameras(scenario)}
FIELDS = BaseField.kXYZs | BaseField.kRGBs


def build_pipeline(make_concatenation):
    """A station and the point-cloud pipeline with `make_concatenation(ids)` as the
    concatenation; the diagram exports the merged cloud as `point_cloud`. (A System belongs to
    one Diagram, so each pipeline gets a station of its own.)"""
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeManipulationStation(scenario))
    names = station.camera_names()
    concatenation = builder.AddNamedSystem("point_cloud_concatenation", make_concatenation(names))
    for name in names:
        converter = builder.AddNamedSystem(
            f"point_cloud_{name}",
            DepthImageToPointCloud(camera_info(cameras[name].intrinsics), fields=FIELDS),
        )
        builder.Connect(
            station.GetOutputPort(f"camera_{name}_depth_image"), converter.depth_image_input_port()
        )
        builder.Connect(
            station.GetOutputPort(f"camera_{name}_rgb_image"), converter.color_image_input_port()
        )
        builder.Connect(
            converter.point_cloud_output_port(),
            concatenation.GetInputPort(f"point_cloud_CiSi_{name}"),
        )
        X_WC = builder.AddNamedSystem(
            f"X_WC_{name}", ConstantValueSource(Value(station.camera_pose(name)))
        )
        builder.Connect(X_WC.get_output_port(), concatenation.GetInputPort(f"X_FCi_{name}"))
    builder.ExportOutput(concatenation.GetOutputPort("point_cloud_FS"), "point_cloud")
    return builder.Build()


drakes_diagram = build_pipeline(lambda ids: drake_perception.PointCloudConcatenation(ids))
show_port_graph(drakes_diagram)


# %% [markdown]
# ## Your System
#
# A point $p$ given in camera frame $C_i$ is, in the common frame F,
#
# $$p_F = X_{FC_i}\, p_{C_i} = R_{FC_i}\, p_{C_i} + p_{FC_i},$$
#
# with $R_{FC_i}$ = `X_FCi.rotation().matrix()` and $p_{FC_i}$ = `X_FCi.translation()` (or
# simply `X_FCi @ p`, which takes a 3 x N array). Write `PointCloudConcatenation` as a drop-in
# replacement for Drake's:
#
# - **Constructor** `PointCloudConcatenation(id_list, default_rgb=[255.0, 255.0, 255.0])`, as
#   Drake's.
# - **Input ports**, for each `id` in `id_list` (abstract, declared with
#   `self.DeclareAbstractInputPort(name, Value(model))`): `point_cloud_CiSi_{id}` (a
#   `PointCloud(0, Fields(BaseField.kXYZs | BaseField.kRGBs))`) and `X_FCi_{id}` (a
#   `RigidTransform()`).
# - **Output port** `point_cloud_FS`: one cloud with `Fields(BaseField.kXYZs | BaseField.kRGBs)`,
#   every input cloud's points moved into F.
# - **NaN points** (a depth image's NaN pixels) are dropped. (So are the +inf points of pixels out
#   of range, if you like; the grader compares finite points.)
# - **Colours** go with their points; a cloud without colours (`cloud.has_rgbs()` is False) gets
#   `default_rgb` for all its points.
#
# In the calc method, `port.Eval(context)` gives an input's value; a `PointCloud`'s `xyzs()` is a
# 3 x N float32 array and `rgbs()` a 3 x N uint8 array. Fill the output with
# `output.get_mutable_value()`: `resize(n)`, then write `mutable_xyzs()` and `mutable_rgbs()`.


# %% tags=["exercise"]
class PointCloudConcatenation(LeafSystem):
    """Moves N point clouds into a common frame F and merges them.

    .. pydrake_system::

        name: PointCloudConcatenation
        input_ports:
        - point_cloud_CiSi_id0
        - X_FCi_id0
        - ...
        - point_cloud_CiSi_idN
        - X_FCi_idN
        output_ports:
        - point_cloud_FS
    """

    def __init__(self, id_list, default_rgb=[255.0, 255.0, 255.0]):  # noqa: B006 (as Drake's)
        super().__init__()
        # BEGIN SOLUTION: declare the input ports point_cloud_CiSi_{id} and X_FCi_{id} for each id, and the output port point_cloud_FS
        self._ids = list(id_list)
        self._default_rgb = np.asarray(default_rgb, dtype=np.uint8)
        self._fields = Fields(BaseField.kXYZs | BaseField.kRGBs)
        self._clouds, self._poses = {}, {}
        for i in self._ids:
            self._clouds[i] = self.DeclareAbstractInputPort(
                f"point_cloud_CiSi_{i}", Value(PointCloud(0, self._fields))
            )
            self._poses[i] = self.DeclareAbstractInputPort(f"X_FCi_{i}", Value(RigidTransform()))
        self.DeclareAbstractOutputPort(
            "point_cloud_FS", lambda: Value(PointCloud(0, self._fields)), self.CalcPointCloud
        )
        # END SOLUTION

    def CalcPointCloud(self, context, output):
        # BEGIN SOLUTION: move every cloud into frame F, drop NaN points, and merge them with their colours
        xyzs, rgbs = [], []
        for i in self._ids:
            cloud = self._clouds[i].Eval(context)
            X_FC = self._poses[i].Eval(context)
            with np.errstate(invalid="ignore"):  # inf * 0 is NaN: those points are dropped
                p_F = (
                    X_FC.rotation().matrix() @ cloud.xyzs().astype(float)
                    + X_FC.translation()[:, np.newaxis]
                )
            if cloud.has_rgbs():
                rgb = cloud.rgbs()
            else:
                rgb = np.tile(self._default_rgb[:, np.newaxis], (1, cloud.size()))
            keep = ~np.any(np.isnan(p_F), axis=0)
            xyzs.append(p_F[:, keep])
            rgbs.append(rgb[:, keep])
        merged = output.get_mutable_value()
        merged.resize(sum(p.shape[1] for p in xyzs))
        merged.mutable_xyzs()[:] = np.hstack(xyzs)
        merged.mutable_rgbs()[:] = np.hstack(rgbs)
        # END SOLUTION


# %% [markdown]
# Your System's ports for the station's three cameras, as the autograder will compare them with
# Drake's:

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(PointCloudConcatenation(["0", "1", "2"])))

# %% [markdown]
# ## Drop it in
#
# The same pipeline with your System in place of Drake's, and the two merged clouds compared.
# The order of the points may differ (Drake's puts the last camera's first), so both are sorted
# first.

# %%
# NBVAL_CHECK_OUTPUT
diagram = build_pipeline(PointCloudConcatenation)
mine = diagram.GetOutputPort("point_cloud").Eval(diagram.CreateDefaultContext())
drakes = drakes_diagram.GetOutputPort("point_cloud").Eval(drakes_diagram.CreateDefaultContext())
mine, drakes = remove_invalid(mine), remove_invalid(drakes)
print(f"merged cloud: {mine.size()} valid points (Drake's: {drakes.size()})")


def sorted_cloud(cloud):
    order = np.lexsort(cloud.xyzs())
    return cloud.xyzs()[:, order], cloud.rgbs()[:, order]


if mine.size() == drakes.size():
    (p, c), (q, d) = sorted_cloud(mine), sorted_cloud(drakes)
    worst = np.abs(p - q).max()
    print(
        f"largest difference from Drake's: {'under 0.1 mm' if worst < 1e-4 else f'{worst * 1000:.1f} mm'}"
    )
    print(f"colours equal to Drake's: {np.array_equal(c, d)}")

# %%
show_port_graph(diagram)

# %%
# The merged cloud from above (every 20th point), coloured by the camera each point came from.
names = list(cameras)
clouds = [
    diagram.GetSubsystemByName(f"point_cloud_{n}")
    .point_cloud_output_port()
    .Eval(
        diagram.GetSubsystemByName(f"point_cloud_{n}").GetMyContextFromRoot(
            diagram.CreateDefaultContext()
        )
    )
    for n in names
]
plt.figure(figsize=(6, 5))
for name, cloud in zip(names, clouds):
    X_WC = scenario_cameras(scenario)[names.index(name)].pose.to_rigid_transform()
    p = X_WC @ remove_invalid(cloud).xyzs()[:, ::20].astype(float)
    keep = (p[2] > -0.05) & (p[2] < 1.0) & (np.abs(p[1]) < 0.8) & (p[0] > -0.3) & (p[0] < 1.3)
    plt.scatter(p[0, keep], p[1, keep], s=1, label=f"camera {name}")
plt.gca().set_aspect("equal")
plt.legend(markerscale=8)
plt.xlabel("x (m)")
plt.ylabel("y (m)")
plt.title("the three cameras' clouds in the world frame")
plt.show()

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System and Drake's on the grader's own seeded inputs
# (`autograder/inputs/`), compared as the autograder compares them. The score is the one the
# autograder will give; a line that is not full marks says what differs and, for the mistakes it
# recognises (no transform, the inverse or transposed transform, only one cloud, NaN points kept,
# colours that lose their points or a missing `default_rgb`), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("perception/point_cloud_concatenation", PointCloudConcatenation)

# %% [markdown]
# ## Going further
#
# - The merged cloud has about 700 000 points, far more than segmentation and ICP need. Add an
#   optional voxel size to your System and downsample the output (`PointCloud.VoxelizedDownSample`).
#   How does the time of the whole pipeline change?
# - A real camera's pose X_WC comes from a calibration, and is never exact. Perturb one camera's
#   pose by a degree: how far apart are the cameras' views of the same surface?
