"""Perception: point clouds, pose estimation, pose refinement, ICP (thesis ch. 4).

- `point_clouds`: `AddPointCloudPipeline` (the cameras' depth images to one coloured cloud in
  the world frame, with Drake's DepthImageToPointCloud and PointCloudConcatenation) and helpers
  on Drake's PointCloud (`crop`, `downsample`, `estimate_normals`, `remove_invalid`).
- `models`: model point clouds sampled from the YCB objects' meshes.
- `segmentation`: functions that cut one object's points out of the scene cloud.
- `pose_refinement`: the `PoseRefinement` System (segment, then align), and `pose_error`.
- `dope`: the DOPE-like deep pose estimator, `DopePoseEstimator` and `MakeDopePoseEstimator`
  (exported here too; imported on first use, so `import manipulation.perception` does not load
  torch).
- `grasp_selection`: grasps from above chosen on a point cloud alone (`bin_grasp_candidates`),
  for picking out of a bin without knowing what is in it; `grasp_rules` its thresholds.
- `icp`: iterative closest point and its variants (point-to-point, point-to-plane, trimmed,
  RANSAC), each a function to read in one screen; `registration`, its production path
  (open3d's point-to-point ICP, equal to `icp_point_to_point` run to its fixed point, and
  `icp_trimmed` on open3d's KD-tree), which the refinement runs.
"""

from manipulation.perception.icp import (
    IcpResult,
    best_fit_transform,
    estimate_normals_pca,
    icp_point_to_plane,
    icp_point_to_point,
    icp_ransac,
    icp_trimmed,
    nearest_neighbours,
)
from manipulation.perception.models import model_extent, model_mesh, model_point_cloud
from manipulation.perception.point_clouds import (
    AddPointCloudPipeline,
    camera_info,
    crop,
    downsample,
    estimate_normals,
    make_point_cloud,
    remove_invalid,
)
from manipulation.perception.pose_refinement import (
    BENCHMARK_ADD_THRESHOLD,
    FIT_FRACTION,
    SUPPORT_DISTANCE,
    MakePoseRefinement,
    ObjectModel,
    PoseRefinement,
    align_point_to_point,
    align_trimmed,
    cloud_support,
    fits_the_cloud,
    pose_error,
    snap_if_it_fits,
)
from manipulation.perception.registration import (
    Open3dNearest,
    register_point_to_point,
    register_trimmed,
)
from manipulation.perception.segmentation import (
    CABINET_SHELF_TOPS_Z,
    distance_to_boxes,
    is_yellow,
    remove_statistical_outliers,
    segment_box_around_guess,
    segment_box_off_static,
    segment_mustard_by_colour,
    segment_potted_meat_near_shelf,
    snap_along_ray,
)

__all__ = [
    "IcpResult",
    "best_fit_transform",
    "estimate_normals_pca",
    "icp_point_to_plane",
    "icp_point_to_point",
    "icp_ransac",
    "icp_trimmed",
    "nearest_neighbours",
    "AddPointCloudPipeline",
    "BENCHMARK_ADD_THRESHOLD",
    "FIT_FRACTION",
    "SUPPORT_DISTANCE",
    "CABINET_SHELF_TOPS_Z",
    "MakePoseRefinement",
    "ObjectModel",
    "Open3dNearest",
    "PoseRefinement",
    "align_point_to_point",
    "align_trimmed",
    "cloud_support",
    "fits_the_cloud",
    "camera_info",
    "crop",
    "distance_to_boxes",
    "downsample",
    "estimate_normals",
    "is_yellow",
    "make_point_cloud",
    "model_extent",
    "model_mesh",
    "model_point_cloud",
    "pose_error",
    "register_point_to_point",
    "register_trimmed",
    "remove_invalid",
    "remove_statistical_outliers",
    "segment_box_around_guess",
    "segment_box_off_static",
    "segment_mustard_by_colour",
    "segment_potted_meat_near_shelf",
    "snap_along_ray",
    "snap_if_it_fits",
]

# The estimator needs torch (a second or two to import); load it only when it is asked for.
_LAZY = {"DopePoseEstimator", "MakeDopePoseEstimator", "ESTIMATOR_CAMERA"}
__all__ += sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        from manipulation.perception import dope

        return getattr(dope, name)
    raise AttributeError(f"module 'manipulation.perception' has no attribute {name!r}")
