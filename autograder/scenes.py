"""The seeded station camera images the perception exercises are graded on.

Two scenes, each seen by the setup's three cameras at a quarter of the RealSense resolution
(160 x 120 pixels, focal lengths scaled to match, so the field of view is the D415's):

- `cabinet`: the shipped cabinet scenario (six YCB objects on the table and the shelves);
- `clutter`: the shipped clutter-bins scenario with seed 7 (the six objects dropped at random).

`python -m autograder references` renders them once and stores them, with the exercises'
other inputs, in `autograder/inputs/` (public: student code may read them). Grading reads
the stored images and never renders, so a grade does not depend on the grading machine's
OpenGL, and the reference outputs computed from them reproduce exactly.
"""

from __future__ import annotations

import numpy as np

SCENES = {"cabinet": ("cabinet", 0), "clutter": ("clutter_bins", 7)}
WIDTH, HEIGHT, SHRINK = 160, 120, 4


def render_station_images() -> dict[str, np.ndarray]:
    """Renders every scene's cameras. Keys: `{scene}/{camera}/depth` (H, W) float32 metres
    (+inf beyond the depth range), `.../rgb` (H, W, 3) uint8, `.../X_WC` (4, 4) float64 and
    `.../intrinsics` [width, height, fx, fy, cx, cy]."""
    from manipulation.perception import camera_info
    from manipulation.station import (
        CameraIntrinsics,
        LoadScenario,
        MakeManipulationStation,
        default_cameras,
    )

    arrays = {}
    for scene, (setup, seed) in SCENES.items():
        scenario = LoadScenario(filename=setup)
        scenario.seed = seed
        cameras = default_cameras(setup)
        for camera in cameras:
            k = camera.intrinsics
            camera.intrinsics = CameraIntrinsics(
                width=WIDTH,
                height=HEIGHT,
                fx=k.fx / SHRINK,
                fy=k.fy / SHRINK,
                clipping=k.clipping,
                depth_range=k.depth_range,
            )
        scenario.cameras = cameras
        station = MakeManipulationStation(scenario)
        context = station.CreateDefaultContext()
        for camera in cameras:
            name = camera.name
            depth = station.GetOutputPort(f"camera_{name}_depth_image").Eval(context)
            rgb = station.GetOutputPort(f"camera_{name}_rgb_image").Eval(context)
            info = camera_info(camera.intrinsics)
            arrays[f"{scene}/{name}/depth"] = np.array(depth.data[:, :, 0], dtype=np.float32)
            arrays[f"{scene}/{name}/rgb"] = np.array(rgb.data[:, :, :3], dtype=np.uint8)
            arrays[f"{scene}/{name}/X_WC"] = station.camera_pose(name).GetAsMatrix4()
            arrays[f"{scene}/{name}/intrinsics"] = np.array(
                [
                    info.width(),
                    info.height(),
                    info.focal_x(),
                    info.focal_y(),
                    info.center_x(),
                    info.center_y(),
                ],
                dtype=np.float64,
            )
    return arrays


def cameras_of(inputs, scene: str) -> list[str]:
    """The camera names of `scene` in `inputs`, in their stored order."""
    names = []
    for key in inputs:
        parts = key.split("/")
        if len(parts) == 3 and parts[0] == scene and parts[2] == "depth" and parts[1] not in names:
            names.append(parts[1])
    return names


def make_camera_info(intrinsics):
    """Drake's CameraInfo from a stored [width, height, fx, fy, cx, cy]."""
    from pydrake.systems.sensors import CameraInfo

    w, h, fx, fy, cx, cy = (float(v) for v in intrinsics)
    return CameraInfo(int(w), int(h), fx, fy, cx, cy)


def to_depth16u(depth_m: np.ndarray) -> np.ndarray:
    """A float32 depth image (m) as a RealSense driver delivers it: uint16 millimetres, with
    65535 beyond the range and 0 where the sensor saw nothing (Drake's ImageDepth16U)."""
    mm = np.where(np.isfinite(depth_m), np.round(depth_m * 1000.0), 65535.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)
