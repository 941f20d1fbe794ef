"""The labels of the DOPE-like estimator's data: each object's cuboid and its keypoints.

An object's 9 keypoints are the 8 corners and the centroid of its cuboid (the YCB object's
published size, `manipulation.models.YCB_OBJECTS`), projected into the estimator's camera.
Pixel coordinates are "continuous": the pixel in column i and row j covers [i, i + 1) x
[j, j + 1), and a point p_C in the camera frame C projects to u = fx p_x / p_z + cx,
v = fy p_y / p_z + cy (Drake's CameraInfo model, as its renderer draws). The keypoints are those
of `keypoint_pose`: the object's own cuboid, except for the soup can's turn about its axis.
Shapes that look the same turned (SHAPE_SYMMETRIES) make a pose exact only up to those turns.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.sensors import CameraInfo
from scipy.spatial import ConvexHull

from manipulation.models import YCB_OBJECTS, models_dir
from manipulation.station import SETUPS, Camera, default_cameras

# The camera the estimator is trained for, in each setup. In the cabinet setup camera 0 looks
# across the table into the open cabinet and sees the table, the cabinet floor and both shelves
# (camera 1 sees the cabinet past the arm's elbow, and camera 2 looks down on the table only);
# in the clutter setup camera 0 looks down into bin1 from behind the robot and sees all of it.
ESTIMATOR_CAMERA = "0"
# The objects, in the order of the network's belief-map channels.
OBJECT_NAMES = tuple(YCB_OBJECTS)
NUM_KEYPOINTS = 9
# The soup can looks the same turned about its axis (its y axis), so its cuboid's turn about
# that axis is fixed by the view instead (see `keypoint_pose`).
SYMMETRIC_ABOUT_Y = ("005_tomato_soup_can",)
# The half turns (diagonal rotations, in O) that map each object's shape onto itself: a box's
# about each of its axes, the mustard bottle's about its vertical (y) axis. The network is
# trained to find the cuboid in whichever of these equivalent orderings it finds easiest to see
# (see train.py), so its poses are exact up to these turns; textures (the front label) would
# tell them apart, but a network of this size and training budget does not learn that.
_BOX = ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1))
SHAPE_SYMMETRIES = {
    "003_cracker_box": _BOX,
    "004_sugar_box": _BOX,
    "009_gelatin_box": _BOX,
    "010_potted_meat_can": _BOX,
    "006_mustard_bottle": ((1, 1, 1), (-1, 1, -1)),
    "005_tomato_soup_can": ((1, 1, 1),),  # (its turns about y: `keypoint_pose`)
}
# A silhouette is measured only for an object wholly this far (m) in front of the camera.
MIN_SILHOUETTE_DEPTH = 0.01


def estimator_camera(name: str = ESTIMATOR_CAMERA, setup: str = "cabinet") -> Camera:
    """The default camera `name` (pose and intrinsics) of `setup`."""
    if setup not in SETUPS:
        raise ValueError(f"unknown setup {setup!r}; the setups are {list(SETUPS)}")
    for camera in default_cameras(setup):
        if camera.name == name:
            return camera
    raise KeyError(f"the {setup} setup has no camera '{name}'")


def make_camera_info(camera: Camera) -> CameraInfo:
    """Drake's CameraInfo of a scenario camera; the principal point defaults to the image
    centre, (w - 1) / 2 and (h - 1) / 2, as the station renders it."""
    k = camera.intrinsics
    cx = (k.width - 1) / 2 if k.cx is None else k.cx
    cy = (k.height - 1) / 2 if k.cy is None else k.cy
    return CameraInfo(k.width, k.height, k.fx, k.fy, cx, cy)


def intrinsic_matrix(camera_info: CameraInfo) -> np.ndarray:
    return np.array(
        [
            [camera_info.focal_x(), 0, camera_info.center_x()],
            [0, camera_info.focal_y(), camera_info.center_y()],
            [0, 0, 1.0],
        ]
    )


def cuboid_points(name: str) -> np.ndarray:
    """(9, 3): the object's cuboid corners p_O (corner 4 i + 2 j + k at (+-x, +-y, +-z) / 2
    with - for 0 and + for 1), then its centroid, in the object frame O."""
    dx, dy, dz = YCB_OBJECTS[name]["dims"]
    corners = [
        (sx * dx / 2, sy * dy / 2, sz * dz / 2)
        for sx in (-1, 1)
        for sy in (-1, 1)
        for sz in (-1, 1)
    ]
    return np.array(corners + [(0.0, 0.0, 0.0)])


def project(camera_info: CameraInfo, p_C: np.ndarray) -> np.ndarray:
    """(n, 3) points in the camera frame C -> (n, 2) continuous pixel coordinates."""
    p_C = np.atleast_2d(p_C)
    z = p_C[:, 2]
    return np.column_stack(
        [
            camera_info.focal_x() * p_C[:, 0] / z + camera_info.center_x(),
            camera_info.focal_y() * p_C[:, 1] / z + camera_info.center_y(),
        ]
    )


def keypoint_pose(name: str, X_CO: RigidTransform) -> RigidTransform:
    """The pose of the cuboid whose keypoints label object `name` seen at X_CO. It is X_CO,
    except for an object that looks the same turned about its y axis (the soup can): there
    it is turned about y until its +z axis faces the camera as nearly as it can, so the label
    depends only on what the camera can see."""
    if name not in SYMMETRIC_ABOUT_Y:
        return X_CO
    R_CO = X_CO.rotation()
    # The direction from the object to the camera, in O.
    d_O = R_CO.inverse().multiply(-X_CO.translation())
    theta = np.arctan2(d_O[0], d_O[2])
    return X_CO.multiply(RigidTransform(RotationMatrix.MakeYRotation(theta)))


def symmetric_permutations(name: str) -> np.ndarray:
    """(S, 9) keypoint index permutations, one per shape symmetry S_k of object `name`
    (SHAPE_SYMMETRIES): the cuboid at X_CO S_k has keypoint i where the cuboid at X_CO has
    keypoint perm[k, i]."""
    points = cuboid_points(name)
    perms = []
    for signs in SHAPE_SYMMETRIES[name]:
        moved = points * np.asarray(signs, float)
        perms.append([int(np.argmin(np.linalg.norm(points - p, axis=1))) for p in moved])
    return np.array(perms)


def symmetric_rotation_error(name: str, R_est: RotationMatrix, R_true: RotationMatrix) -> float:
    """The angle (deg) between two orientations of object `name`, up to its shape symmetries
    (for the soup can: the angle between the axes)."""
    if name in SYMMETRIC_ABOUT_Y:
        c = R_est.matrix()[:, 1] @ R_true.matrix()[:, 1]
        return float(np.degrees(np.arccos(np.clip(c, -1, 1))))
    angles = []
    for signs in SHAPE_SYMMETRIES[name]:
        R = R_est.matrix() @ np.diag(signs).astype(float)
        angles.append(np.arccos(np.clip((np.trace(R.T @ R_true.matrix()) - 1) / 2, -1, 1)))
    return float(np.degrees(min(angles)))


def keypoints_2d(name: str, X_CO: RigidTransform, camera_info: CameraInfo) -> np.ndarray:
    """(9, 2) pixel coordinates of the cuboid's corners and centroid (see `keypoint_pose`)."""
    X = keypoint_pose(name, X_CO)
    p_C = (X.rotation().matrix() @ cuboid_points(name).T).T + X.translation()
    return project(camera_info, p_C)


@functools.cache
def _mesh_vertices(name: str) -> np.ndarray:
    """The vertices of the object's visual mesh, in O (the SDFs place it at the origin)."""
    path = Path(models_dir()) / "ycb" / "meshes" / f"{name}.obj"
    verts = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
    points = np.array(verts, dtype=float)
    # Only the convex hull's points shape the silhouette of a convex-ish object.
    return points[ConvexHull(points).vertices]


def silhouette_area(name: str, X_CO: RigidTransform, camera_info: CameraInfo) -> float:
    """The object's projected area (pixels) as if nothing hid it and the image had no border:
    the area of the convex hull of its projected mesh (exact for the boxes and the can,
    slightly more than the mustard bottle's). 0 if it is not wholly in front of the camera."""
    p_C = (X_CO.rotation().matrix() @ _mesh_vertices(name).T).T + X_CO.translation()
    if np.any(p_C[:, 2] < MIN_SILHOUETTE_DEPTH):
        return 0.0
    uv = project(camera_info, p_C).astype(np.float32)
    return float(cv2.contourArea(cv2.convexHull(uv)))


def visibility(
    label_image: np.ndarray, label: int, name: str, X_CO: RigidTransform, camera_info: CameraInfo
) -> tuple[int, float]:
    """(visible pixels, visible fraction) of object `name` (render label `label`): its pixels
    in the label image over its unoccluded, unclipped silhouette area."""
    pixels = int(np.count_nonzero(np.asarray(label_image).squeeze() == label))
    area = silhouette_area(name, X_CO, camera_info)
    return pixels, (min(1.0, pixels / area) if area > 0 else 0.0)
