"""The production path of the refinement's ICP: open3d's point-to-point registration (C++).

`icp.icp_point_to_point` is the course's ICP, written to be read. PoseRefinement runs ICP for
every object at every perception update, so the full stack uses open3d's implementation of the
same algorithm instead: each moved model point is matched to its nearest scene point, matches
longer than `max_correspondence_distance` are dropped, and the rigid transform is fitted to the
rest in closed form (open3d's `TransformationEstimationPointToPoint`, the same SVD fit), until
the fit stops changing. The tests check that both give the same pose on the same clouds.

The stopping rules differ: the teaching loop stops when the mean match length changes by less
than its `tolerance` (m), which can leave a pose sliding slowly along a face a millimetre or so
short of where the iterations lead; open3d stops when the share of matched points and their RMS
length change by less than `relative_tolerance`, here so small that it runs to that fixed point.
Run to it, the two give the same pose to round-off (`icp_point_to_point` with `tolerance` near
zero and enough iterations); at their defaults open3d's is the nearer one to it, and the faster
(`benchmarks/perception.py` measures both on the same clouds).

open3d has no trimmed ICP, so `register_trimmed` is the course's `icp.icp_trimmed` loop with
open3d's KD-tree search (`Open3dNearest`, C++) in place of scipy's: the same exact nearest
neighbours, so the same matches and the same pose, found faster.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform

from manipulation.perception.icp import (
    IcpResult,
    _as_cloud,
    _as_transform,
    _check_loop_arguments,
    _check_positive,
    icp_trimmed,
)

# open3d needs a finite correspondence distance: this many metres is "no limit" on a table top.
UNLIMITED_DISTANCE = 1.0e3
# open3d's relative change of fitness and RMS that ends the iterations: at the fixed point.
RELATIVE_TOLERANCE = 1e-10


def _o3d():
    """open3d's registration module, imported on first use (it is slow to import)."""
    import os

    # Importing open3d in a Jupyter kernel would otherwise start its web visualizer.
    os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")
    import open3d as o3d

    return o3d


def _cloud(o3d, p):
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(p.T)))


def register_point_to_point(
    p_S,
    p_M,
    X_init,
    max_iterations=100,
    relative_tolerance=RELATIVE_TOLERANCE,
    max_correspondence_distance=np.inf,
) -> IcpResult:
    """Point-to-point ICP by open3d: X_SM that moves the model cloud p_M (3, N) onto the scene
    cloud p_S (3, M), from X_init, matches longer than `max_correspondence_distance` (m)
    dropped, run to its fixed point (module docstring) or `max_iterations`. The result is an
    `icp.IcpResult`, but `iterations` is -1 (open3d does not report it) and `converged` says
    only that some matches were left."""
    p_S, p_M = _as_cloud("p_S", p_S), _as_cloud("p_M", p_M)
    X_init = _as_transform("X_init", X_init)
    _check_loop_arguments(max_iterations, relative_tolerance)
    _check_positive("max_correspondence_distance", max_correspondence_distance)
    o3d = _o3d()
    registration = o3d.pipelines.registration
    distance = min(float(max_correspondence_distance), UNLIMITED_DISTANCE)
    relative = float(relative_tolerance)
    result = registration.registration_icp(
        _cloud(o3d, p_M),
        _cloud(o3d, p_S),
        distance,
        X_init.GetAsMatrix4(),
        registration.TransformationEstimationPointToPoint(),
        registration.ICPConvergenceCriteria(
            relative_fitness=relative, relative_rmse=relative, max_iteration=int(max_iterations)
        ),
    )
    X_SM = RigidTransform(np.asarray(result.transformation))
    return IcpResult(
        X=X_SM,
        iterations=-1,  # open3d does not say how many rounds it ran
        rmse=float(result.inlier_rmse) if result.fitness > 0 else np.inf,
        converged=bool(result.fitness > 0),  # only whether any match was left
        inlier_fraction=float(result.fitness),
    )


class Open3dNearest:
    """Exact nearest-neighbour search in the scene points p_S (3, M) by open3d's KD-tree (the
    `nearest` of icp.icp_trimmed): `search(query)` (3, K) -> (distances (K,), indices (K,))."""

    def __init__(self, p_S):
        o3c = _o3d().core
        self._search = o3c.nns.NearestNeighborSearch(o3c.Tensor(np.ascontiguousarray(p_S.T)))
        if not self._search.knn_index():
            raise RuntimeError("open3d could not build a KD-tree of the scene points")
        self._tensor = o3c.Tensor

    def __call__(self, query):
        indices, squared = self._search.knn_search(self._tensor(np.ascontiguousarray(query.T)), 1)
        return np.sqrt(squared.numpy()[:, 0]), indices.numpy()[:, 0].astype(np.intp)


def register_trimmed(p_S, p_M, X_init, **options) -> IcpResult:
    """Trimmed ICP (icp.icp_trimmed: the same `options`, inlier_fraction, max_iterations and
    tolerance, and the same result) on open3d's KD-tree."""
    return icp_trimmed(p_S, p_M, X_init, nearest=Open3dNearest, **options)
