"""DopePoseEstimator: the DOPE-like pose estimator as a Drake System (thesis 4.2.3).

One colour image in; out, the poses in the world frame of the objects it finds in that image,
and the image with each found object's cuboid drawn on it. Per image it runs the belief-map
network once (`network.py`), takes the maximum of each belief map above `min_peak` as that
keypoint (refined below the cell size by the belief-weighted offsets around it), and for each
object with at least `min_keypoints` of its 9 keypoints solves the perspective-n-point problem
(OpenCV's EPnP in RANSAC, then Levenberg-Marquardt) between the cuboid's corners and centroid
in the object frame O and their pixels: that gives X_CO, and X_WO = X_WC X_CO with the
camera's calibrated pose X_WC.

Unlike the thesis's DopeSystem, the network runs once per input image (a cache entry that both
outputs read) and the pose bundle holds only the objects found in the current image.

What the pose does not tell: the network finds each cuboid up to its object's shape
symmetries (`keypoints.SHAPE_SYMMETRIES`: a box turned half a turn about one of its axes, the
mustard bottle about its vertical axis, the soup can by any angle about its axis), so X_WO
may be the true pose times one of those turns. The object's shape is in the same place either
way, which is what grasping and the pose refinement (ICP) need; its label's side is not.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import torch
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer
from pydrake.systems.sensors import CameraInfo, ImageRgba8U

from manipulation.perception.dope.keypoints import (
    ESTIMATOR_CAMERA,
    NUM_KEYPOINTS,
    cuboid_points,
    intrinsic_matrix,
    make_camera_info,
)
from manipulation.perception.dope.network import (
    INPUT_SCALE,
    INPUT_SIZE,
    load_weights,
    map_to_image,
    preprocess,
    to_tensor,
)
from manipulation.station import SETUPS, scenario_cameras

DEFAULT_WEIGHTS = Path(__file__).parent / "weights.pt"
# A keypoint is the belief-weighted mean of the cells around its map's maximum that reach
# PEAK_LOBE of it (the peak's own lobe).
PEAK_LOBE = 0.3
# PnP's RANSAC: a keypoint is an outlier more than OUTLIER_FRACTION of the object's size in the
# image (at least MIN_OUTLIER_PIXELS) off the pose the others agree on.
OUTLIER_FRACTION = 0.06
MIN_OUTLIER_PIXELS = 3.0
RANSAC_ITERATIONS = 100
RANSAC_CONFIDENCE = 0.999


def weights_for_setup(setup: str = "cabinet") -> Path:
    """The shipped weights trained on the scenes of station setup `setup`: `weights.pt` for the
    cabinet, `weights_<setup>.pt` for the others (`python -m manipulation.perception.dope.train
    --setup <setup>` writes them)."""
    if setup not in SETUPS:
        raise ValueError(f"unknown setup {setup!r}; the setups are {list(SETUPS)}")
    return (
        DEFAULT_WEIGHTS if setup == "cabinet" else DEFAULT_WEIGHTS.with_name(f"weights_{setup}.pt")
    )


# Cuboid edges between corners (corner 4 i + 2 j + k at (+-x, +-y, +-z)), for drawing.
CUBOID_EDGES = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
]
# One colour (RGB) per object for the annotated image.
_COLOURS = [(0, 255, 0), (255, 128, 0), (255, 0, 255), (0, 200, 255), (255, 255, 0), (255, 60, 60)]


@dataclasses.dataclass
class Detection:
    """One object found in one image."""

    name: str
    X_CO: RigidTransform
    keypoints: np.ndarray  # (9, 2) pixels of the keypoints found; NaN where not found
    beliefs: np.ndarray  # (9,) peak belief of each keypoint
    num_inliers: int  # keypoints that agree with the pose
    reprojection_error: float  # mean over the inliers (pixels)


def find_peaks(
    beliefs: np.ndarray, offsets: np.ndarray | None, min_peak: float
) -> tuple[np.ndarray, np.ndarray]:
    """(K, h, w) belief maps in [0, 1] and their (K, 2, h, w) offsets (cells) -> ((K, 2)
    continuous map coordinates of each keypoint, NaN where the map's maximum is below
    `min_peak`; (K,) the maxima). The keypoint is the belief-weighted mean, over the 3 x 3
    cells around the maximum, of each cell's centre plus its offset (without offsets: of the
    cells' centres, over 5 x 5 cells)."""
    K, h, w = beliefs.shape
    flat = beliefs.reshape(K, -1)
    index = flat.argmax(1)
    peaks = flat[np.arange(K), index]
    uv = np.full((K, 2), np.nan)
    radius = 1 if offsets is not None else 2
    for k in np.flatnonzero(peaks >= min_peak):
        r, c = divmod(int(index[k]), w)
        r0, r1 = max(r - radius, 0), min(r + radius + 1, h)
        c0, c1 = max(c - radius, 0), min(c + radius + 1, w)
        window = beliefs[k, r0:r1, c0:c1]
        # Only the peak's own lobe: cells well below it belong to the background (or to a
        # second, weaker peak).
        weight = np.where(window >= PEAK_LOBE * peaks[k], window, 0.0)
        rows, cols = np.mgrid[r0:r1, c0:c1]
        u, v = cols + 0.5, rows + 0.5
        if offsets is not None:
            u = u + offsets[k, 0, r0:r1, c0:c1]
            v = v + offsets[k, 1, r0:r1, c0:c1]
        uv[k] = [(weight * u).sum() / weight.sum(), (weight * v).sum() / weight.sum()]
    return uv, peaks


def outlier_threshold(uv: np.ndarray) -> float:
    """The reprojection error (pixels) beyond which a keypoint of the found keypoints `uv`
    (n, 2) is an outlier: OUTLIER_FRACTION of the object's size in the image (the keypoints'
    larger extent), at least MIN_OUTLIER_PIXELS. An outlier is a keypoint placed on the wrong
    corner, or a hidden corner guessed badly; looser thresholds let such corners pull the
    depth."""
    size = float(np.ptp(uv, axis=0).max())
    return max(MIN_OUTLIER_PIXELS, OUTLIER_FRACTION * size)


def reprojection_fit(
    name: str, X_CO: RigidTransform, keypoints: np.ndarray, camera_info: CameraInfo
) -> tuple[int, float]:
    """(how many of the found keypoints (9, 2; NaN where not found) of object `name` lie within
    `outlier_threshold` of their cuboid point projected at X_CO, their mean reprojection error
    in pixels): how well a pose agrees with the keypoints, as solve_pose counts its inliers."""
    found = np.isfinite(keypoints).all(axis=1)
    if not found.any():
        return 0, np.inf
    uv = project_cuboid(name, X_CO, camera_info)[found]
    error = np.linalg.norm(uv - keypoints[found], axis=1)
    inliers = error <= outlier_threshold(keypoints[found])
    return int(inliers.sum()), (float(error[inliers].mean()) if inliers.any() else np.inf)


def solve_pose(
    name: str,
    keypoints: np.ndarray,
    camera_info: CameraInfo,
    min_keypoints: int = 6,
    min_inliers: int = 5,
) -> tuple[RigidTransform, int, float] | None:
    """X_CO of object `name` from its keypoints (9, 2) in full-resolution pixels (NaN where
    not found): EPnP inside RANSAC (a keypoint can be wrong), then Levenberg-Marquardt on
    the inliers. None if fewer than `min_keypoints` keypoints are found or fewer than
    `min_inliers` of them agree with one pose."""
    found = np.flatnonzero(np.isfinite(keypoints[:, 0]))
    if len(found) < min_keypoints:
        return None
    p_O = cuboid_points(name)[found].astype(np.float64)
    uv = keypoints[found].astype(np.float64)
    K = intrinsic_matrix(camera_info)
    threshold = outlier_threshold(uv)
    # RANSAC draws from OpenCV's per-thread generator: reset it, so an image always gives
    # the same pose.
    cv2.setRNGSeed(0)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(
        p_O,
        uv,
        K,
        None,
        flags=cv2.SOLVEPNP_EPNP,
        reprojectionError=threshold,
        iterationsCount=RANSAC_ITERATIONS,
        confidence=RANSAC_CONFIDENCE,
    )
    if not ok or inliers is None or len(inliers) < min_inliers:
        return None
    inliers = inliers.ravel()
    rvec, tvec = cv2.solvePnPRefineLM(p_O[inliers], uv[inliers], K, None, rvec, tvec)
    if tvec[2, 0] <= 0:
        return None
    projected, _ = cv2.projectPoints(p_O[inliers], rvec, tvec, K, None)
    error = float(np.linalg.norm(projected.reshape(-1, 2) - uv[inliers], axis=1).mean())
    R, _ = cv2.Rodrigues(rvec)
    X_CO = RigidTransform(RotationMatrix(R), tvec.ravel())
    return X_CO, len(inliers), error


def draw_cuboid(rgb: np.ndarray, keypoints: np.ndarray, colour, label: str | None = None):
    """Draws the cuboid through `keypoints` (9, 2) (its 8 corners and centroid, full-resolution
    pixels) into `rgb` (H, W, 3 or 4) in place."""
    colour = tuple(int(c) for c in colour) + ((255,) if rgb.shape[2] == 4 else ())
    pts = np.round(keypoints).astype(int)
    for a, b in CUBOID_EDGES:
        cv2.line(rgb, tuple(pts[a]), tuple(pts[b]), colour, 2, cv2.LINE_AA)
    cv2.circle(rgb, tuple(pts[8]), 4, colour, -1, cv2.LINE_AA)
    if label:
        cv2.putText(
            rgb,
            label,
            tuple(pts[8] + [6, -6]),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.45,
            colour,
            1,
            cv2.LINE_AA,
        )


class DopeDetector:
    """The estimator without Drake: one RGB image (numpy) -> its detections. Loads the network
    once; `detect` runs it once."""

    def __init__(
        self,
        camera_info: CameraInfo,
        object_names=None,
        weights=None,
        min_peak: float = 0.3,
        min_keypoints: int = 6,
        *,
        network=None,
        pose_solver=None,
    ):
        """`network`: (BeliefNet, the object names of its channels) instead of `weights`.
        `pose_solver`: a function of solve_pose's arguments that returns only X_CO (or None),
        used instead of solve_pose (the detection's inliers are then those `reprojection_fit`
        counts)."""
        self.camera_info = camera_info
        self.pose_solver = pose_solver
        if network is None:
            weights = Path(weights or DEFAULT_WEIGHTS)
            if not weights.exists():
                setup = (
                    weights.stem.removeprefix("weights_")
                    if weights.stem != "weights"
                    else "cabinet"
                )
                raise FileNotFoundError(
                    f"no weights at {weights}; the shipped ones are {DEFAULT_WEIGHTS} (cabinet) "
                    f"and {weights_for_setup('clutter_bins').name} (clutter_bins), which "
                    "`python -m manipulation.perception.dope.train --setup "
                    f"{setup if setup in ('cabinet', 'clutter_bins') else '<setup>'}` writes"
                )
            self.net, trained_names, self.weights_info = load_weights(weights)
        else:
            (self.net, trained_names), self.weights_info = network, {}
        self.trained_names = trained_names = list(trained_names)
        names = list(trained_names if object_names is None else object_names)
        unknown = [n for n in names if n not in trained_names]
        if unknown:
            raise ValueError(
                f"the weights know no object named {unknown}; they were trained for {trained_names}"
            )
        self.object_names = names
        self.min_peak, self.min_keypoints = min_peak, min_keypoints
        expected = (INPUT_SIZE[0] * INPUT_SCALE, INPUT_SIZE[1] * INPUT_SCALE)
        if (camera_info.width(), camera_info.height()) != expected:
            raise ValueError(
                f"the network was trained on {expected[0]} x {expected[1]} images; "
                f"this camera's are {camera_info.width()} x "
                f"{camera_info.height()}"
            )

    def beliefs(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(num trained objects * 9, h, w) belief maps of one full-resolution image, and their
        (num trained objects * 9, 2, h, w) offsets."""
        with torch.inference_mode():
            logits, offsets = self.net(to_tensor(preprocess(rgb)))
        return torch.sigmoid(logits)[0].numpy(), offsets[0].numpy()

    def detect(self, rgb: np.ndarray) -> list[Detection]:
        beliefs, offsets = self.beliefs(rgb)
        detections = []
        for name in self.object_names:
            i = self.trained_names.index(name)
            channels = slice(NUM_KEYPOINTS * i, NUM_KEYPOINTS * (i + 1))
            uv_map, peaks = find_peaks(beliefs[channels], offsets[channels], self.min_peak)
            keypoints = map_to_image(uv_map)
            solution = self._solve(name, keypoints)
            if solution is not None:
                detections.append(
                    Detection(name, solution[0], keypoints, peaks, solution[1], solution[2])
                )
        return detections

    def _solve(self, name: str, keypoints: np.ndarray):
        if self.pose_solver is None:
            return solve_pose(name, keypoints, self.camera_info, self.min_keypoints)
        X_CO = self.pose_solver(
            name, keypoints.copy(), self.camera_info, min_keypoints=self.min_keypoints
        )
        if X_CO is None:
            return None
        if not isinstance(X_CO, RigidTransform):
            raise TypeError(
                f"the pose solver must return X_CO, a RigidTransform (or None), not a "
                f"{type(X_CO).__name__}"
            )
        return (X_CO, *reprojection_fit(name, X_CO, keypoints, self.camera_info))


class DopePoseEstimator(LeafSystem):
    """
    .. pydrake_system::

        name: DopePoseEstimator
        input_ports:
        - rgb_image
        output_ports:
        - pose_bundle
        - annotated_image

    Estimates the poses of the YCB objects in one camera's colour image (thesis 4.2.3).

    - ``rgb_image``: ImageRgba8U of the camera described by ``camera_info``.
    - ``pose_bundle``: dict[str, RigidTransform], object name -> X_WO, with only the objects
      found in the current image.
    - ``annotated_image``: ImageRgba8U, the input with each found object's cuboid drawn.

    Both outputs read one cache entry that runs the network once per input image.
    ``camera_info`` and ``X_WC`` are the camera's intrinsics and calibrated pose in the
    world; ``object_names`` defaults to every object the weights know; ``min_peak`` is the
    belief a keypoint needs, and ``min_keypoints`` (of 9) how many an object needs;
    ``pose_solver`` replaces `solve_pose` (see DopeDetector). Poses are exact up to each
    object's shape symmetries (see the module's docstring).
    """

    def __init__(
        self,
        camera_info: CameraInfo,
        X_WC: RigidTransform,
        object_names=None,
        weights: str | Path | None = None,
        min_peak: float = 0.3,
        min_keypoints: int = 6,
        pose_solver=None,
    ):
        super().__init__()
        self._detector = DopeDetector(
            camera_info, object_names, weights, min_peak, min_keypoints, pose_solver=pose_solver
        )
        self._camera_info = camera_info
        self._X_WC = RigidTransform(X_WC)
        # How often the network ran (for tests: once per image, not once per output).
        self.num_inferences = 0
        w, h = camera_info.width(), camera_info.height()
        self._rgb = self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(w, h)))
        self._detections = self.DeclareCacheEntry(
            "detections",
            ValueProducer(allocate=lambda: AbstractValue.Make([]), calc=self._calc_detections),
            prerequisites_of_calc={self._rgb.ticket()},
        )
        ticket = {self._detections.ticket()}
        self.DeclareAbstractOutputPort(
            "pose_bundle",
            lambda: AbstractValue.Make({}),
            self._calc_pose_bundle,
            prerequisites_of_calc=ticket,
        )
        self.DeclareAbstractOutputPort(
            "annotated_image",
            lambda: Value(ImageRgba8U(w, h)),
            self._calc_annotated_image,
            prerequisites_of_calc=ticket,
        )

    @property
    def object_names(self) -> list[str]:
        return list(self._detector.object_names)

    def X_WC(self) -> RigidTransform:
        return self._X_WC

    def _input_image(self, context) -> np.ndarray:
        if not self._rgb.HasValue(context):
            raise RuntimeError(
                f"{self.get_name() or 'DopePoseEstimator'}: input port 'rgb_image' is not "
                "connected; connect a camera's ImageRgba8U colour image to it (e.g. the "
                "station's camera_<name>_rgb_image) or fix a value"
            )
        image = self._rgb.Eval(context)
        w, h = self._camera_info.width(), self._camera_info.height()
        if (image.width(), image.height()) != (w, h):
            raise ValueError(
                f"{self.get_name() or 'DopePoseEstimator'}: input port 'rgb_image' expects a "
                f"{w} x {h} ImageRgba8U (the size of its camera_info); got "
                f"{image.width()} x {image.height()}"
            )
        return image.data

    def _calc_detections(self, context, value):
        rgb = self._input_image(context)
        self.num_inferences += 1
        value.set_value(self._detector.detect(rgb))

    def _calc_pose_bundle(self, context, output):
        detections = self._detections.Eval(context)
        # A fresh dict each time: nothing from an earlier image survives.
        output.set_value({d.name: self._X_WC.multiply(d.X_CO) for d in detections})

    def _calc_annotated_image(self, context, output):
        detections = self._detections.Eval(context)
        rgba = np.array(self._input_image(context), copy=True)
        for d in detections:
            colour = _COLOURS[self._detector.trained_names.index(d.name) % len(_COLOURS)]
            draw_cuboid(rgba, project_cuboid(d.name, d.X_CO, self._camera_info), colour, d.name)
        image = output.get_mutable_value()
        image.mutable_data[:] = rgba


def project_cuboid(name: str, X_CO: RigidTransform, camera_info: CameraInfo) -> np.ndarray:
    """(9, 2) pixels of the cuboid of object `name` at X_CO (corners, then centroid)."""
    p_C = (X_CO.rotation().matrix() @ cuboid_points(name).T).T + X_CO.translation()
    K = intrinsic_matrix(camera_info)
    uvw = (K @ p_C.T).T
    return uvw[:, :2] / uvw[:, 2:]


def MakeDopePoseEstimator(
    station, camera_name: str = ESTIMATOR_CAMERA, object_names=None, weights=None, **kwargs
) -> DopePoseEstimator:
    """A DopePoseEstimator for camera `camera_name` of `station`, with the intrinsics of the
    station's scenario and the camera's calibrated pose `station.camera_pose(camera_name)`,
    and by default the weights trained on the station's setup (`weights_for_setup`).
    Connect `station.GetOutputPort(f"camera_{camera_name}_rgb_image")` to its `rgb_image`."""
    if weights is None:
        weights = weights_for_setup(station.scenario.setup)

    cameras = {c.name: c for c in scenario_cameras(station.scenario)}
    if camera_name not in cameras:
        raise KeyError(f"no camera named '{camera_name}'; this station has {sorted(cameras)}")
    estimator = DopePoseEstimator(
        make_camera_info(cameras[camera_name]),
        station.camera_pose(camera_name),
        object_names,
        weights,
        **kwargs,
    )
    estimator.set_name(f"dope_pose_estimator_{camera_name}")
    return estimator
