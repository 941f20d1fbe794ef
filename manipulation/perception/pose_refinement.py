"""PoseRefinement (thesis 4.2.4): improve an estimator's object poses with the scene's point cloud.

For each object in the input pose bundle, PoseRefinement cuts the object's points out of the
scene cloud with a *segmentation* function, then fits the object's model points to them with an
*alignment* function, starting from the estimator's pose. Both are per-object and replaceable:

    segment(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)
    align(p_W_segmented, colors_segmented, p_M, X_WM_init) -> X_WM (a RigidTransform)

The defaults are the thesis's: `segment_box_around_guess` and point-to-point ICP from the guess
(`align_point_to_point`, which adds a second, outlier-rejecting pass; both passes are open3d's
ICP, `registration.py`). An optional per-object *correction* of the guess comes first (e.g.
`snap_if_it_fits`: moved along the camera's line of sight onto the surface seen there), and an
optional per-object *check* of the result leaves out a pose the cloud does not bear out
(`fits_the_cloud`):

    check(p_W, colors, p_M, X_WM) -> "" (keep it) or why not (leave the object out)

`pose_error` scores a pose against the ground truth with the pose estimation benchmarks' ADD
(or ADD-S) metric.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, Fields, PointCloud
from pydrake.systems.framework import LeafSystem, ValueProducer
from scipy.spatial import cKDTree

from manipulation.perception.models import model_point_cloud
from manipulation.perception.registration import register_point_to_point, register_trimmed
from manipulation.perception.segmentation import segment_box_around_guess, snap_along_ray

logger = logging.getLogger("manipulation.perception")

# An object pose is "correct" when its ADD (or ADD-S) is below 2 cm: DOPE's evaluation threshold
# (Tremblay et al. 2018), which the tests and notebooks use as the benchmark's accuracy.
BENCHMARK_ADD_THRESHOLD = 0.02  # m

# ICP needs a few points to fit six degrees of freedom; with fewer, keep the initial guess.
MIN_SEGMENTED_POINTS = 10

# The share of the model's matches align_trimmed fits: about the share of an object in a pile
# that the cameras see.
TRIMMED_INLIER_FRACTION = 0.6

# A model point at a pose is on the cloud when a scene point is this close (`cloud_support`),
# and a pose fits the cloud when this share of its model points is (`fits_the_cloud`).
SUPPORT_DISTANCE = 0.01  # m
FIT_FRACTION = 0.3


def align_point_to_point(
    p_W_segmented, colors_segmented, p_M, X_WM_init, max_correspondence_distance=0.01
) -> RigidTransform:
    """The default alignment: point-to-point ICP from the initial guess, moving the model points
    p_M onto the segmented scene points; returns X_WM.

    It runs twice. The first run (the thesis's, every match counts) brings the model close.
    But the cameras see only part of the object, and each model point on a hidden face is
    matched to the nearest *visible* point, which pulls the model towards the cameras (about
    1 cm for a can seen from the front). The second run, from the first's result, keeps only
    matches shorter than `max_correspondence_distance` (m), so those points stop pulling.

    Both runs are open3d's ICP (`registration.register_point_to_point`), the production path
    of the course's `icp_point_to_point`: the same algorithm, run to the same fixed point."""
    X_WM = register_point_to_point(p_W_segmented, p_M, X_WM_init).X
    return register_point_to_point(
        p_W_segmented, p_M, X_WM, max_correspondence_distance=max_correspondence_distance
    ).X


def align_trimmed(
    p_W_segmented,
    colors_segmented,
    p_M,
    X_WM_init,
    inlier_fraction=TRIMMED_INLIER_FRACTION,
    max_correspondence_distance=0.01,
) -> RigidTransform:
    """The alignment for objects among others (a pile in a bin): trimmed ICP (`icp_trimmed`,
    run on open3d's KD-tree by `registration.register_trimmed`), which fits only the shortest
    `inlier_fraction` of the model's matches, so the neighbours' points in the segmentation do
    not drag the model into them; then, as the default, the matches shorter than
    `max_correspondence_distance` (m) only."""
    X_WM = register_trimmed(p_W_segmented, p_M, X_WM_init, inlier_fraction=inlier_fraction).X
    return register_point_to_point(
        p_W_segmented, p_M, X_WM, max_correspondence_distance=max_correspondence_distance
    ).X


@dataclass
class ObjectModel:
    """What PoseRefinement knows of one object: its model points p_M (3, N) in its body frame M,
    and optionally its own segmentation and alignment functions (None: the defaults), and a
    correction of the initial guess, `correct(p_W, colors, p_M, X_WM_init) -> X_WM_init`,
    applied before both (None: the guess as it is; e.g. `snap_along_ray`, for an estimator that
    is unsure how far away an object is), and a check of the result on the whole scene cloud,
    `check(p_W, colors, p_M, X_WM) -> reason` (None: every result is kept; a non-empty reason
    leaves the object out of the refined bundle, e.g. `fits_the_cloud`)."""

    model_points: np.ndarray
    segment: Callable | None = None
    align: Callable | None = None
    correct: Callable | None = None
    check: Callable | None = None


class PoseRefinement(LeafSystem):
    """Refines the poses of a pose bundle by segmenting each object out of the scene's point
    cloud and aligning its model points with it (thesis 4.2.4, fig. 4-10).

    .. pydrake_system::

        name: PoseRefinement
        input_ports:
        - pose_bundle
        - point_cloud
        output_ports:
        - refined_pose_bundle
        - segmented_point_cloud_{name0}
        - ...
        - segmented_point_cloud_{nameN}

    - `pose_bundle` (abstract, dict[str, RigidTransform]): the initial guesses X_WM.
    - `point_cloud` (abstract, PointCloud): the scene, in the world frame W, with colours.
    - `refined_pose_bundle` (abstract, dict[str, RigidTransform]): a refined pose for every
      object of the input bundle that this system has a model of; objects the estimator did not
      see (absent from the input) are absent here too, and objects without a model pass through
      unchanged. An object whose segmentation is empty keeps its initial pose (with a warning
      on the logger "manipulation.perception"). An object whose model has a `check` that
      rejects its pose (the refined one, or the kept initial one) is left out, with a warning.
    - `segmented_point_cloud_{name}` (abstract, PointCloud), one per object model: the points
      its segmentation kept (empty when the object is not in the input bundle), to inspect.

    The refinement runs once per change of the inputs (a cache entry), however many output
    ports are evaluated.
    """

    def __init__(self, objects: dict[str, ObjectModel]):
        super().__init__()
        self._objects = {}
        for name, model in objects.items():
            p_M = np.asarray(model.model_points, dtype=float)
            if p_M.ndim != 2 or p_M.shape[0] != 3:
                raise ValueError(f"{name}: model_points must be a (3, N) array, got {p_M.shape}")
            self._objects[name] = ObjectModel(
                p_M,
                model.segment or segment_box_around_guess,
                model.align or align_point_to_point,
                model.correct,
                model.check,
            )

        self._pose_bundle = self.DeclareAbstractInputPort("pose_bundle", AbstractValue.Make({}))
        self._point_cloud = self.DeclareAbstractInputPort(
            "point_cloud", AbstractValue.Make(PointCloud(0, Fields(BaseField.kXYZs)))
        )
        # Everything the outputs need, computed together: {"poses": ..., "clouds": ...}.
        self._refinement = self.DeclareCacheEntry(
            "refinement",
            ValueProducer(allocate=lambda: AbstractValue.Make({}), calc=self._calc_refinement),
            prerequisites_of_calc={self._pose_bundle.ticket(), self._point_cloud.ticket()},
        )

        self.DeclareAbstractOutputPort(
            "refined_pose_bundle",
            lambda: AbstractValue.Make({}),
            lambda context, output: output.set_value(dict(self._refinement.Eval(context)["poses"])),
        )
        for name in self._objects:
            self.DeclareAbstractOutputPort(
                f"segmented_point_cloud_{name}",
                lambda: AbstractValue.Make(_empty_cloud()),
                lambda context, output, name=name: output.set_value(
                    self._refinement.Eval(context)["clouds"][name]
                ),
            )

    def object_names(self) -> list[str]:
        return list(self._objects)

    def _calc_refinement(self, context, value):
        X_WM_init = self._pose_bundle.Eval(context)
        cloud = self._point_cloud.Eval(context)
        p_W = cloud.xyzs().astype(float)
        colors = cloud.rgbs() if cloud.has_rgbs() else np.full(p_W.shape, 255, np.uint8)
        finite = np.all(np.isfinite(p_W), axis=0)
        p_W, colors = p_W[:, finite], colors[:, finite]

        poses, clouds = {}, {name: _empty_cloud() for name in self._objects}
        for name, X_init in X_WM_init.items():
            if name not in self._objects:
                poses[name] = X_init  # no model of it: pass it through unchanged
                continue
            X_WM, clouds[name] = self._refine(name, X_init, p_W, colors)
            check = self._objects[name].check
            why = check(p_W, colors, self._objects[name].model_points, X_WM) if check else ""
            if why:
                logger.warning("PoseRefinement: leaving out '%s': %s", name, why)
                continue
            poses[name] = X_WM
        value.set_value({"poses": poses, "clouds": clouds})

    def _refine(self, name, X_WM_init, p_W, colors):
        model = self._objects[name]
        if model.correct is not None and p_W.shape[1]:
            X_WM_init = model.correct(p_W, colors, model.model_points, X_WM_init)
        p_seg, colors_seg = model.segment(p_W, colors, model.model_points, X_WM_init)
        segmented = _cloud(p_seg, colors_seg)
        if p_seg.shape[1] < MIN_SEGMENTED_POINTS:
            logger.warning(
                "PoseRefinement: the segmentation of '%s' kept %d points (fewer than "
                "%d); keeping its initial pose",
                name,
                p_seg.shape[1],
                MIN_SEGMENTED_POINTS,
            )
            return X_WM_init, segmented
        return model.align(p_seg, colors_seg, model.model_points, X_WM_init), segmented


def MakePoseRefinement(
    object_names,
    segmentations=None,
    alignments=None,
    num_points=2000,
    corrections=None,
    checks=None,
) -> PoseRefinement:
    """A PoseRefinement for the YCB objects `object_names`, with model points sampled from their
    meshes (`model_point_cloud`) and, per name, the segmentation, alignment, guess-correction
    and check functions given in the dicts `segmentations`, `alignments`, `corrections` and
    `checks` (the defaults, no correction and no check, for names not in them)."""
    segmentations = segmentations or {}
    alignments = alignments or {}
    corrections = corrections or {}
    checks = checks or {}
    unknown = (set(segmentations) | set(alignments) | set(corrections) | set(checks)) - set(
        object_names
    )
    if unknown:
        raise ValueError(
            f"segmentations, alignments, corrections or checks for "
            f"{sorted(unknown)}, which are not in object_names {list(object_names)}"
        )
    return PoseRefinement(
        {
            name: ObjectModel(
                model_point_cloud(name, num_points),
                segmentations.get(name),
                alignments.get(name),
                corrections.get(name),
                checks.get(name),
            )
            for name in object_names
        }
    )


def cloud_support(
    p_W, p_M, X_WM: RigidTransform, distance: float = SUPPORT_DISTANCE
) -> float | None:
    """The share of the model's points at X_WM that lie within `distance` (m) of a scene point
    of p_W (3, N); None when no scene point is that close to the model's bounding box."""
    p_WM = X_WM @ np.asarray(p_M, dtype=float)
    lo, hi = p_WM.min(axis=1) - distance, p_WM.max(axis=1) + distance
    near = np.all((p_W >= lo[:, None]) & (p_W <= hi[:, None]), axis=0)
    if not near.any():
        return None
    d, _ = cKDTree(p_W[:, near].T).query(p_WM.T, distance_upper_bound=distance)
    return float(np.mean(d <= distance))


def fits_the_cloud(
    p_W,
    colors,
    p_M,
    X_WM: RigidTransform,
    *,
    min_fraction: float = FIT_FRACTION,
    distance: float = SUPPORT_DISTANCE,
) -> str:
    """A check for PoseRefinement: "" when at least `min_fraction` of the model's points at X_WM
    lie within `distance` (m) of a scene point (`cloud_support`), else why not. The cameras see
    about half of an object's surface, so a right pose has a good share of its points on the
    cloud; an estimate that neither segmentation nor ICP could bring onto the object (one the
    estimator put tens of centimetres off along its line of sight) has almost none."""
    fraction = cloud_support(p_W, p_M, X_WM, distance)
    if fraction is None:
        return f"no scene point within {1000 * distance:.0f} mm of it"
    if fraction < min_fraction:
        return (
            f"only {100 * fraction:.0f} % of its model points are within "
            f"{1000 * distance:.0f} mm of the cloud (at least {100 * min_fraction:.0f} % "
            f"needed)"
        )
    return ""


def snap_if_it_fits(
    p_W, colors, p_M, X_WM_init: RigidTransform, p_WC, *, distance: float = SUPPORT_DISTANCE, **snap
) -> RigidTransform:
    """A guess correction: `snap_along_ray`'s guess (the camera at p_WC, `snap` its other
    options) where more of the model's points lie within `distance` (m) of the cloud than at
    the guess itself (`cloud_support`), else the guess. On the shelves the line of sight through
    a guess that is off across it can miss the object and meet another object or the cabinet's
    back behind it; the snapped guess is then worse, and this keeps the estimator's."""
    snapped = snap_along_ray(p_W, colors, p_M, X_WM_init, p_WC, **snap)
    if snapped is X_WM_init:
        return X_WM_init
    before = cloud_support(p_W, p_M, X_WM_init, distance) or 0.0
    after = cloud_support(p_W, p_M, snapped, distance) or 0.0
    return snapped if after > before else X_WM_init


def _empty_cloud() -> PointCloud:
    return PointCloud(0, Fields(BaseField.kXYZs | BaseField.kRGBs))


def _cloud(p_W, colors) -> PointCloud:
    cloud = PointCloud(p_W.shape[1], Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = p_W
    cloud.mutable_rgbs()[:] = colors
    return cloud


# --- Scoring a pose -----------------------------------------------------------------------------


def pose_error(
    X_true: RigidTransform,
    X_est: RigidTransform,
    model_points,
    symmetric=False,
    symmetry_axis=(0.0, 1.0, 0.0),
) -> dict:
    """How far the estimate X_est is from the true pose X_true of an object with model points
    p_M (3, N): `translation_m` (distance between the origins), `rotation_deg` (angle of the
    rotation between them) and `add_m`, the average distance of the model points
    (ADD, Hinterstoisser et al. 2012): mean_i |X_true p_i - X_est p_i|. With `symmetric`, ADD-S:
    the mean distance from each estimated point to the *closest* true point, which does not
    penalize a turn that maps the shape onto itself (a can about its axis); then `rotation_deg`
    is the tilt between the true and estimated symmetry axes (`symmetry_axis` in the object
    frame: the YCB soup can's is its y axis), since the turn about the axis is unobservable."""
    p_M = np.asarray(model_points, dtype=float)
    p_true, p_est = X_true @ p_M, X_est @ p_M
    if symmetric:
        distances, _ = cKDTree(p_true.T).query(p_est.T)
    else:
        distances = np.linalg.norm(p_true - p_est, axis=0)
    if symmetric:
        a = np.asarray(symmetry_axis, dtype=float) / np.linalg.norm(symmetry_axis)
        a_true, a_est = X_true.rotation() @ a, X_est.rotation() @ a
        rotation = np.arccos(np.clip(abs(a_true @ a_est), 0.0, 1.0))  # the axis has no sign
    else:
        rotation = (X_true.rotation().inverse() @ X_est.rotation()).ToAngleAxis().angle()
    return {
        "translation_m": float(np.linalg.norm(X_true.translation() - X_est.translation())),
        "rotation_deg": float(np.degrees(rotation)),
        "add_m": float(distances.mean()),
    }
