"""Iterative closest point (ICP): refine an object's pose by moving its model cloud onto the scene.

PoseRefinement (thesis section 4.2.4) segments the object out of the scene cloud and then aligns
the object's model cloud with it; its default alignment is point-to-point ICP from the pose
estimator's guess. The thesis expects real, noisy clouds to need outlier rejection such as
RANSAC. This module holds that ICP and the variants a student meets next:

- `icp_point_to_point`: match each model point to its nearest scene point, fit the rigid
  transform to the matches in closed form (`best_fit_transform`, SVD), repeat.
- `icp_point_to_plane`: minimise the distance along the scene normal instead, so that points
  may slide along flat faces; it converges in fewer iterations.
- `icp_trimmed`: keep only the shortest fraction of the matches each iteration.
- `icp_ransac`: reject matches that no single rigid motion explains (RANSAC), then refine.

Matches run from the moved model points to their nearest scene points, so clutter misleads ICP
only where it is nearer a model point than the object's surface. A model point on the side the
camera cannot see (thesis fig. 4-14) has no true partner, and its wrong match pulls the fit: the
trimmed and RANSAC variants drop such matches.

Notation (monogram): p_M is a (3, N) array of points in the model frame M, X_SM the pose of M in
the scene frame S, so p_S = X_SM @ p_M; every function returns X_SM. Clouds are (3, N) arrays,
the layout of Drake's `PointCloud.xyzs()`.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy.spatial import cKDTree


@dataclass
class IcpResult:
    """What an ICP run found.

    X: X_SM, the pose that maps model points into the scene frame.
    iterations: how many match-and-fit rounds ran.
    rmse: root-mean-square distance (m) of the inlier matches at X.
    converged: whether the error stopped changing before max_iterations.
    inlier_fraction: the fraction of model points whose match counts as an inlier at X.
    """

    X: RigidTransform
    iterations: int
    rmse: float
    converged: bool
    inlier_fraction: float


# ---------------------------------------------------------------------------------------------
# Checking inputs. A student's cloud is often (N, 3) instead of (3, N), or has NaNs where the
# depth camera saw nothing; say so plainly instead of failing deep inside numpy or scipy.
# ---------------------------------------------------------------------------------------------


def _as_cloud(name, p, min_points=3):
    """`p` as a float (3, N) array with N >= min_points and no NaN or inf, or a ValueError."""
    try:
        p = np.asarray(p, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{name} must be a (3, N) array of points, got {type(p).__name__}"
        ) from error
    if p.ndim != 2 or p.shape[0] != 3:
        hint = " (transpose it: points are columns)" if p.ndim == 2 and p.shape[1] == 3 else ""
        raise ValueError(f"{name} must be a (3, N) array of points, got shape {p.shape}{hint}")
    if p.shape[1] < min_points:
        raise ValueError(f"{name} needs at least {min_points} points, got {p.shape[1]}")
    bad = ~np.isfinite(p)
    if bad.any():
        columns = np.flatnonzero(bad.any(axis=0))
        raise ValueError(
            f"{name} has {columns.size} points with NaN or inf coordinates (first at column "
            f"{columns[0]}); drop them first, e.g. p[:, np.isfinite(p).all(axis=0)]"
        )
    return p


def _as_transform(name, X):
    """`X` as a RigidTransform; a 4x4 homogeneous matrix (as open3d uses) is accepted too."""
    if isinstance(X, RigidTransform):
        return X
    try:
        X = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(
            f"{name} must be a RigidTransform or a 4x4 matrix, got {type(X).__name__}"
        ) from error
    if X.shape != (4, 4) or not np.isfinite(X).all():
        raise ValueError(
            f"{name} must be a RigidTransform or a finite 4x4 matrix, got shape {X.shape}"
        )
    R = X[:3, :3]
    if (
        not np.allclose(X[3], [0, 0, 0, 1])
        or not np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        or np.linalg.det(R) < 0
    ):
        raise ValueError(
            f"{name} is not a rigid transform: its top-left 3x3 must be a rotation "
            f"and its last row [0, 0, 0, 1]"
        )
    return RigidTransform(RotationMatrix(R), X[:3, 3])


def _check_count(name, value):
    """A positive integer (an iteration count), or a ValueError naming the argument."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def _check_loop_arguments(max_iterations, tolerance):
    _check_count("max_iterations", max_iterations)
    if not _is_number(tolerance) or not tolerance >= 0:  # `not >=` also catches NaN
        raise ValueError(f"tolerance must be a number >= 0, got {tolerance!r}")


def _check_positive(name, value):
    if not _is_number(value) or not value > 0:  # NaN fails; inf passes and means "no limit"
        raise ValueError(f"{name} must be a number > 0, got {value!r}")


def _is_number(value):
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


# ---------------------------------------------------------------------------------------------
# The two building blocks: the closed-form fit and the nearest-neighbour matches.
# ---------------------------------------------------------------------------------------------


def _nearest_rotation(A):
    """The rotation matrix closest to the 3x3 matrix A (Frobenius norm), via its SVD.

    The plain answer U @ Vt can be a reflection (det -1); flipping the sign of the last
    singular direction gives the closest matrix that is a proper rotation.
    """
    U, _, Vt = np.linalg.svd(A)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def best_fit_transform(p_M, p_S, weights=None):
    """The rigid X_SM minimising sum_k w_k |X_SM @ p_M[:, k] - p_S[:, k]|^2 (Kabsch / Umeyama).

    Column k of p_M corresponds to column k of p_S. Both clouds are centred on their (weighted)
    centroids, which leaves only the rotation to find: the one that best aligns the centred
    clouds is the rotation nearest to their cross-covariance matrix, read off its SVD.
    """
    p_M = _as_cloud("p_M", p_M)
    p_S = _as_cloud("p_S", p_S)
    if p_M.shape != p_S.shape:
        raise ValueError(
            f"p_M and p_S must have the same shape (column k matches column k), "
            f"got {p_M.shape} and {p_S.shape}"
        )
    if weights is None:
        w = np.full(p_M.shape[1], 1.0 / p_M.shape[1])
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (p_M.shape[1],) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise ValueError(
                f"weights must be {p_M.shape[1]} finite non-negative numbers, not all "
                f"zero, got {w.shape} array with min {w.min() if w.size else None}"
            )
        w = w / w.sum()
    centroid_M = p_M @ w
    centroid_S = p_S @ w
    # W = sum_k w_k (p_S,k - c_S)(p_M,k - c_M)^T; the best rotation maximises trace(R^T W).
    W = ((p_S - centroid_S[:, None]) * w) @ (p_M - centroid_M[:, None]).T
    R_SM = _nearest_rotation(W)
    # The fitted transform must carry the model centroid onto the scene centroid.
    p_SMo = centroid_S - R_SM @ centroid_M
    return RigidTransform(RotationMatrix(R_SM), p_SMo)


def nearest_neighbours(tree_or_points, query):
    """For each query point, the distance to and index of its nearest point in the tree.

    tree_or_points: a scipy cKDTree built on points.T, or a (3, N) cloud to build one from.
    Build the tree once and pass it in when you query the same cloud many times (ICP does).
    query: (3, K). Returns distances (K,) and indices (K,) into the tree's points.
    """
    if isinstance(tree_or_points, cKDTree):
        tree = tree_or_points
        if tree.m != 3:
            raise ValueError(f"tree_or_points must be a tree of 3D points, got {tree.m}D")
    else:
        tree = cKDTree(_as_cloud("tree_or_points", tree_or_points, min_points=1).T)
    query = _as_cloud("query", query, min_points=1)
    distances, indices = tree.query(query.T, k=1)
    return distances, indices


# ---------------------------------------------------------------------------------------------
# The ICP loop every variant shares; the variants differ only in which matches they keep and
# how they fit a pose to them.
# ---------------------------------------------------------------------------------------------


def _icp_loop(tree, p_M, X_SM, step, max_iterations, tolerance, match=nearest_neighbours):
    """Match, fit, repeat until the mean error of the kept matches stops changing.

    step(X_SM, p_SM, distances, indices) -> (X_new, error) fits a new X_SM to the matches of the
    moved model points p_SM = X_SM @ p_M and returns the mean length of the matches it kept,
    or (X_SM, None) when too few matches are left to fit. `match(tree, p_SM)` -> (distances,
    indices): nearest_neighbours, or a faster search that gives the same kept matches. Returns
    (X_SM, iterations, converged).
    """
    previous_error = np.inf
    for iteration in range(1, max_iterations + 1):
        p_SM = X_SM @ p_M  # the model points where the current guess puts them in the scene
        distances, indices = match(tree, p_SM)
        X_SM, error = step(X_SM, p_SM, distances, indices)
        if error is None:
            return X_SM, iteration, False
        if abs(previous_error - error) < tolerance:
            return X_SM, iteration, True
        previous_error = error
    return X_SM, max_iterations, False


def _result(tree, p_M, X_SM, iterations, converged, is_inlier, match=nearest_neighbours):
    """Package the final pose with the rmse and the fraction of its inlier matches."""
    distances, _ = match(tree, X_SM @ p_M)
    inliers = is_inlier(distances)
    rmse = float(np.sqrt(np.mean(distances[inliers] ** 2))) if inliers.any() else np.inf
    return IcpResult(
        X=X_SM,
        iterations=int(iterations),
        rmse=rmse,
        converged=bool(converged),
        inlier_fraction=float(inliers.mean()),
    )


def icp_point_to_point(
    p_S, p_M, X_init, max_iterations=100, tolerance=1e-7, max_correspondence_distance=np.inf
):
    """Point-to-point ICP: find X_SM that moves the model cloud p_M onto the scene cloud p_S.

    Each iteration matches every moved model point to its nearest scene point, drops matches
    longer than max_correspondence_distance (m), and fits X_SM to the rest in closed form.
    It stops when the mean match length changes by less than tolerance (m). ICP finds the
    nearest local minimum, so X_init must already be roughly right (PoseRefinement gets it
    from the pose estimator).
    """
    p_S, p_M = _as_cloud("p_S", p_S), _as_cloud("p_M", p_M)
    X_init = _as_transform("X_init", X_init)
    _check_loop_arguments(max_iterations, tolerance)
    _check_positive("max_correspondence_distance", max_correspondence_distance)
    tree = cKDTree(p_S.T)

    def step(X_SM, p_SM, distances, indices):
        keep = distances <= max_correspondence_distance
        if keep.sum() < 3:
            return X_SM, None
        # Fit the whole X_SM from the original model points rather than composing increments,
        # so round-off cannot accumulate over the iterations.
        return best_fit_transform(p_M[:, keep], p_S[:, indices[keep]]), distances[keep].mean()

    X_SM, iterations, converged = _icp_loop(tree, p_M, X_init, step, max_iterations, tolerance)
    return _result(
        tree, p_M, X_SM, iterations, converged, lambda d: d <= max_correspondence_distance
    )


def _skew(w):
    """The matrix [w]x with [w]x @ v == np.cross(w, v)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _point_to_plane_increment(p_SM, q_S, n_S):
    """The rigid motion (in S) that best moves the points p_SM onto the planes (q_S, n_S).

    A small rotation is R ~ I + [w]x, so the distance of a moved point to its plane,
    n . (R p + t - q), becomes linear in the twist (w, t): n.(p - q) + (p x n).w + n.t.
    Least squares gives (w, t); I + [w]x is then re-orthonormalised into a true rotation.
    """
    # Rotate about the points' centroid rather than the scene origin: an object 1 m away
    # would otherwise couple w and t strongly and make the 6x6 system badly conditioned.
    c = p_SM.mean(axis=1)
    p, q = p_SM - c[:, None], q_S - c[:, None]
    A = np.vstack([np.cross(p, n_S, axis=0), n_S]).T  # one row (p x n, n) per match
    b = -np.sum(n_S * (p - q), axis=0)
    twist = np.linalg.lstsq(A, b, rcond=None)[0]
    w, t = twist[:3], twist[3:]
    R = _nearest_rotation(np.eye(3) + _skew(w))
    # The increment maps x -> R (x - c) + c + t.
    return RigidTransform(RotationMatrix(R), c + t - R @ c)


def icp_point_to_plane(
    p_S, n_S, p_M, X_init, max_iterations=100, tolerance=1e-7, max_correspondence_distance=np.inf
):
    """Point-to-plane ICP: like point-to-point, but minimise the distance along the scene normal.

    n_S holds the scene's unit normals (3, N), column k belonging to p_S[:, k]; use
    `estimate_normals_pca` when the cloud has none. Measuring only the distance across the surface
    lets a model point slide freely along a flat face instead of being held back by its
    (arbitrary) nearest neighbour, so it needs fewer iterations than point-to-point.
    """
    p_S, p_M = _as_cloud("p_S", p_S), _as_cloud("p_M", p_M)
    n_S = _as_cloud("n_S", n_S)
    if n_S.shape != p_S.shape:
        raise ValueError(
            f"n_S must have one normal per scene point, shape {p_S.shape}, got {n_S.shape}"
        )
    lengths = np.linalg.norm(n_S, axis=0)
    if (lengths < 1e-12).any():
        raise ValueError(f"n_S has {int((lengths < 1e-12).sum())} zero-length normals")
    n_S = n_S / lengths  # the residual is a distance only along a unit normal
    X_init = _as_transform("X_init", X_init)
    _check_loop_arguments(max_iterations, tolerance)
    _check_positive("max_correspondence_distance", max_correspondence_distance)
    tree = cKDTree(p_S.T)

    def step(X_SM, p_SM, distances, indices):
        keep = distances <= max_correspondence_distance
        if keep.sum() < 6:  # six unknowns in the twist
            return X_SM, None
        matched = indices[keep]
        increment = _point_to_plane_increment(p_SM[:, keep], p_S[:, matched], n_S[:, matched])
        return increment @ X_SM, distances[keep].mean()

    X_SM, iterations, converged = _icp_loop(tree, p_M, X_init, step, max_iterations, tolerance)
    return _result(
        tree, p_M, X_SM, iterations, converged, lambda d: d <= max_correspondence_distance
    )


def icp_trimmed(
    p_S, p_M, X_init, inlier_fraction=0.7, max_iterations=100, tolerance=1e-7, *, nearest=None
):
    """Trimmed ICP: like point-to-point, but fit only the shortest inlier_fraction of the matches.

    The longest matches are the likeliest to be wrong: a model point on the side of the object
    the camera did not see has no true partner in the scene. Set inlier_fraction to about the
    share of the model you expect the scene to show. The price: trimming also drops the long
    matches that would pull the model back after it slid along a face, so from a poor X_init
    it can settle shifted along its longest face, which plain ICP would have corrected.

    `nearest`: None, scipy's KD-tree; or another implementation of the same exact search,
    `nearest(p_S)` -> `search`, `search(query)` -> (distances, indices) of each query point's
    nearest scene point (registration.Open3dNearest, the production path's).
    """
    p_S, p_M = _as_cloud("p_S", p_S), _as_cloud("p_M", p_M)
    X_init = _as_transform("X_init", X_init)
    _check_loop_arguments(max_iterations, tolerance)
    if not _is_number(inlier_fraction) or not 0 < inlier_fraction <= 1:
        raise ValueError(f"inlier_fraction must be in (0, 1], got {inlier_fraction!r}")
    keep_count = max(3, int(np.ceil(inlier_fraction * p_M.shape[1])))
    if nearest is None:
        tree, match = cKDTree(p_S.T), _ShortestMatches(keep_count)
    else:
        tree, match = nearest(p_S), _search

    def shortest(distances):
        keep = np.zeros(distances.size, dtype=bool)
        # A stable sort breaks ties the same way every run, so the result is repeatable.
        keep[np.argsort(distances, kind="stable")[:keep_count]] = True
        return keep

    def step(X_SM, p_SM, distances, indices):
        keep = shortest(distances)
        return best_fit_transform(p_M[:, keep], p_S[:, indices[keep]]), distances[keep].mean()

    X_SM, iterations, converged = _icp_loop(
        tree, p_M, X_init, step, max_iterations, tolerance, match
    )
    return _result(tree, p_M, X_SM, iterations, converged, shortest, match)


def _search(search, query):
    """The `match` of _icp_loop for a search given to icp_trimmed as `nearest`."""
    return search(query)


class _ShortestMatches:
    """nearest_neighbours for trimmed ICP, which keeps only the `count` shortest matches: the
    search stops at a bound (the matches beyond it come back as inf), 1.2 times the longest
    kept match of the last call and a millimetre, and is repeated without one when fewer than
    `count` fall within. The kept matches are nearest_neighbours' own, found faster: much of a
    model's unseen side is far from every scene point, and that is where an unbounded search
    spends its time."""

    def __init__(self, count: int):
        self.count = count
        self.bound = np.inf

    def __call__(self, tree, query):
        distances, indices = tree.query(query.T, k=1, distance_upper_bound=self.bound)
        if np.count_nonzero(np.isfinite(distances)) < self.count:
            distances, indices = tree.query(query.T, k=1)
        kth = np.partition(distances, self.count - 1)[self.count - 1]
        self.bound = 1.2 * kth + 1e-3
        return distances, indices


def _ransac_inliers(p_SM, q_S, threshold, iterations, rng):
    """The matches p_SM[:, k] -> q_S[:, k] that the best-supported rigid motion explains.

    Three matches fix a rigid motion (the minimal set). Each draw fits one to 3 random
    matches and counts the matches it carries to within `threshold`; the draw with the most
    support wins, and its supporters are the inliers. Wrong matches point every which way,
    so no single motion explains many of them. With an inlier share w, a draw is all-inlier
    with probability w^3: 100 draws at w = 0.4 all miss with probability (1 - 0.064)^100 ~ 0.1%.
    """
    count = p_SM.shape[1]
    best = np.zeros(count, dtype=bool)
    for _ in range(iterations):
        sample = rng.choice(count, size=3, replace=False)
        X = best_fit_transform(p_SM[:, sample], q_S[:, sample])
        supporters = np.linalg.norm(X @ p_SM - q_S, axis=0) < threshold
        if supporters.sum() > best.sum():
            best = supporters
    if best.sum() < 3:
        return best
    # Three noisy points give a noisy motion, so some true matches miss the threshold. Refit
    # the motion to all the supporters and count again (the usual last step of RANSAC).
    X = best_fit_transform(p_SM[:, best], q_S[:, best])
    return np.linalg.norm(X @ p_SM - q_S, axis=0) < threshold


def icp_ransac(
    p_S,
    p_M,
    X_init,
    inlier_threshold=0.005,
    ransac_iterations=100,
    seed=0,
    max_iterations=100,
    tolerance=1e-7,
    max_rounds=10,
):
    """ICP with RANSAC outlier rejection, for scenes with clutter and unseen faces.

    1. Get close with point-to-point ICP on all points. RANSAC can only pick the right
       matches out if many are right; at a guess that is centimetres off, none are.
    2. RANSAC on the nearest-neighbour matches: keep those one rigid motion explains to
       within inlier_threshold (m), and drop the rest (clutter, the object's hidden side).
    3. Refine with point-to-point ICP on the inlier model points only.
    Steps 2 and 3 repeat until the inlier set stops changing (at most max_rounds times);
    `converged` says it did and the last refinement converged. If step 1 ends in a wrong local
    minimum, RANSAC cannot repair that. The draws come from np.random.default_rng(seed): the
    same seed gives the same result.
    """
    p_S, p_M = _as_cloud("p_S", p_S), _as_cloud("p_M", p_M)
    X_init = _as_transform("X_init", X_init)
    _check_loop_arguments(max_iterations, tolerance)
    _check_positive("inlier_threshold", inlier_threshold)
    _check_count("ransac_iterations", ransac_iterations)
    _check_count("max_rounds", max_rounds)
    rng = np.random.default_rng(seed)
    tree = cKDTree(p_S.T)

    coarse = icp_point_to_point(p_S, p_M, X_init, max_iterations, tolerance)
    X_SM, iterations = coarse.X, coarse.iterations
    inliers, settled, refined = None, False, False
    for _ in range(max_rounds):
        p_SM = X_SM @ p_M
        _, indices = nearest_neighbours(tree, p_SM)
        new_inliers = _ransac_inliers(
            p_SM, p_S[:, indices], inlier_threshold, ransac_iterations, rng
        )
        if new_inliers.sum() < 3:
            break  # no motion explains even 3 matches: report the pose so far, not converged
        if inliers is not None and np.array_equal(new_inliers, inliers):
            settled = True
            break
        inliers = new_inliers
        fine = icp_point_to_point(
            p_S,
            p_M[:, inliers],
            X_SM,
            max_iterations,
            tolerance,
            max_correspondence_distance=inlier_threshold,
        )
        X_SM, iterations, refined = fine.X, iterations + fine.iterations, fine.converged
    return _result(
        tree, p_M, X_SM, iterations, settled and refined, lambda d: d <= inlier_threshold
    )


def estimate_normals_pca(p, k=12, viewpoint=(0.0, 0.0, 0.0)):
    """Unit normals of a (3, N) cloud by PCA of each point's k nearest neighbours.

    Near a smooth surface the k neighbours lie close to a plane; the direction in which they
    spread least (the covariance's smallest eigenvector) is the normal. PCA cannot tell +n
    from -n, so each normal is flipped to face `viewpoint`, e.g. the camera that took the
    cloud (point-to-plane ICP itself does not care about the sign).
    """
    p = _as_cloud("p", p)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 3 <= k <= p.shape[1]:
        raise ValueError(
            f"k must be an integer between 3 and the number of points ({p.shape[1]}), got {k!r}"
        )
    viewpoint = np.asarray(viewpoint, dtype=float)
    if viewpoint.shape != (3,) or not np.isfinite(viewpoint).all():
        raise ValueError(f"viewpoint must be a finite 3-vector, got {viewpoint!r}")
    _, neighbours = cKDTree(p.T).query(p.T, k=int(k))
    patches = p.T[neighbours]  # (N, k, 3)
    centred = patches - patches.mean(axis=1, keepdims=True)
    covariances = np.einsum("nki,nkj->nij", centred, centred)
    _, eigenvectors = np.linalg.eigh(covariances)  # eigenvalues ascending
    n = eigenvectors[:, :, 0].T  # (3, N)
    flip = np.sum(n * (viewpoint[:, None] - p), axis=0) < 0
    n[:, flip] *= -1
    return n
