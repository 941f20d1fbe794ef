"""ICP (manipulation.perception.icp): every variant recovers a known pose and agrees with open3d;
the robust variants survive clutter and an unseen side; bad input fails with a clear message.

The object is a 0.1 x 0.06 x 0.2 m box with a cylinder beside it, so that no symmetry gives
a second right answer. The scene is the model moved by X_SM_TRUE, with 0.5 mm of depth-sensor
noise; every run starts 10 degrees and 3 cm away from the truth.
"""

import numpy as np
import open3d as o3d
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw
from scipy.spatial import cKDTree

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

# --- The test object and scene ---------------------------------------------------------------


def sample_box(rng, count, size):
    """Points uniform on the surface of a box centred at the origin, and their outward normals."""
    size = np.asarray(size)
    face_areas = np.repeat([size[1] * size[2], size[0] * size[2], size[0] * size[1]], 2)
    face = rng.choice(6, count, p=face_areas / face_areas.sum())  # faces 2a, 2a+1: +a, -a
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p = (rng.random((3, count)) - 0.5) * size[:, None]
    p[axis, np.arange(count)] = sign * size[axis] / 2
    n = np.zeros((3, count))
    n[axis, np.arange(count)] = sign
    return p, n


def sample_cylinder(rng, count, radius, height):
    """Points uniform on the surface of a z-axis cylinder centred at the origin, and normals."""
    areas = np.array([2 * np.pi * radius * height, np.pi * radius**2, np.pi * radius**2])
    part = rng.choice(3, count, p=areas / areas.sum())  # 0: side, 1: top cap, 2: bottom cap
    theta = rng.random(count) * 2 * np.pi
    r = np.where(part == 0, radius, radius * np.sqrt(rng.random(count)))  # sqrt: uniform on a disc
    cap_z = np.where(part == 1, 1.0, -1.0) * height / 2
    z = np.where(part == 0, (rng.random(count) - 0.5) * height, cap_z)
    p = np.vstack([r * np.cos(theta), r * np.sin(theta), z])
    zero = np.zeros(count)
    n = np.where(part == 0, [np.cos(theta), np.sin(theta), zero], [zero, zero, np.sign(z)])
    return p, n


def make_model(count=2000, seed=0):
    """The model cloud p_M and its normals n_M: a box and, 1 cm beside it, a lower cylinder."""
    rng = np.random.default_rng(seed)
    p_box, n_box = sample_box(rng, count * 3 // 4, [0.1, 0.06, 0.2])
    p_cylinder, n_cylinder = sample_cylinder(rng, count - count * 3 // 4, 0.03, 0.08)
    p_cylinder += np.array([[0.09], [0.0], [-0.06]])
    return np.hstack([p_box, p_cylinder]), np.hstack([n_box, n_cylinder])


P_M, N_M = make_model()
X_SM_TRUE = RigidTransform(RollPitchYaw(0.3, -0.2, 1.0), [0.5, 0.1, 0.3])
# The initial guess: the truth moved by 10 degrees about an arbitrary axis and 3 cm along an
# arbitrary direction, both in the model frame (chosen once, not tuned to the results).
_axis, _direction = np.array([1.0, 2.0, 3.0]), np.array([2.0, -1.0, 1.0])
X_SM_INIT = X_SM_TRUE @ RigidTransform(
    AngleAxis(np.radians(10), _axis / np.linalg.norm(_axis)),
    0.03 * _direction / np.linalg.norm(_direction),
)
P_S = X_SM_TRUE @ P_M + np.random.default_rng(1).normal(scale=0.0005, size=P_M.shape)
N_S = X_SM_TRUE.rotation().matrix() @ N_M
CAMERA_S = X_SM_TRUE.translation() + np.array([0.4, -0.3, 0.3])  # a camera ~0.6 m away


def pose_error(X_A, X_B=X_SM_TRUE):
    """(translation in mm, rotation in degrees) between two poses."""
    X_BA = X_B.inverse() @ X_A
    degrees = np.degrees(X_BA.rotation().ToAngleAxis().angle())
    return 1000 * np.linalg.norm(X_BA.translation()), degrees


def add_clutter(p_S, fraction, seed, margin=0.03):
    """p_S plus uniform random points in a box `margin` around it, `fraction` of the result."""
    rng = np.random.default_rng(seed)
    low, high = p_S.min(axis=1) - margin, p_S.max(axis=1) + margin
    count = int(round(fraction / (1 - fraction) * p_S.shape[1]))
    clutter = low[:, None] + (high - low)[:, None] * rng.random((3, count))
    return np.hstack([p_S, clutter])


def facing_camera(p_S, n_S, camera_S):
    """Which points face the camera: a camera sees only those (back faces are hidden)."""
    return np.sum(n_S * (camera_S[:, None] - p_S), axis=0) > 0


VARIANTS = {
    "point_to_point": lambda p_S: icp_point_to_point(p_S, P_M, X_SM_INIT),
    "point_to_plane": lambda p_S: icp_point_to_plane(p_S, N_S, P_M, X_SM_INIT),
    "trimmed": lambda p_S: icp_trimmed(p_S, P_M, X_SM_INIT),
    "ransac": lambda p_S: icp_ransac(p_S, P_M, X_SM_INIT),
}


# --- Recovering the pose -----------------------------------------------------------------------


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_recovers_the_pose(variant):
    result = VARIANTS[variant](P_S)
    assert isinstance(result, IcpResult) and isinstance(result.X, RigidTransform)
    millimetres, degrees = pose_error(result.X)
    assert millimetres < 1.0 and degrees < 0.2, (millimetres, degrees)
    assert result.converged
    assert result.rmse < 0.002  # the sensor noise, not a misalignment
    assert result.inlier_fraction > 0.65


def _open3d_icp(p_S, estimation, n_S=None):
    model, scene = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    model.points = o3d.utility.Vector3dVector(P_M.T)
    scene.points = o3d.utility.Vector3dVector(p_S.T)
    if n_S is not None:
        scene.normals = o3d.utility.Vector3dVector(n_S.T)
    # open3d needs a finite match distance; 0.1 m is longer than any match here, as our inf.
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=1e-10, relative_rmse=1e-10, max_iteration=100
    )
    result = o3d.pipelines.registration.registration_icp(
        model, scene, 0.1, X_SM_INIT.GetAsMatrix4(), estimation, criteria
    )
    return RigidTransform(result.transformation)  # open3d's source is our model: X_SM


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_variant_agrees_with_open3d(variant):
    registration = o3d.pipelines.registration
    if variant == "point_to_plane":
        X_open3d = _open3d_icp(P_S, registration.TransformationEstimationPointToPlane(), N_S)
    else:
        X_open3d = _open3d_icp(P_S, registration.TransformationEstimationPointToPoint())
    millimetres, degrees = pose_error(VARIANTS[variant](P_S).X, X_open3d)
    assert millimetres < 1.0 and degrees < 0.2, (millimetres, degrees)


def test_point_to_plane_needs_fewer_iterations_than_point_to_point():
    point = icp_point_to_point(P_S, P_M, X_SM_INIT)
    plane = icp_point_to_plane(P_S, N_S, P_M, X_SM_INIT)
    assert plane.converged and point.converged
    assert plane.iterations < point.iterations, (plane.iterations, point.iterations)


def test_point_to_plane_with_estimated_normals():
    n_S = estimate_normals_pca(P_S, k=12, viewpoint=CAMERA_S)
    millimetres, degrees = pose_error(icp_point_to_plane(P_S, n_S, P_M, X_SM_INIT).X)
    assert millimetres < 1.0 and degrees < 0.2, (millimetres, degrees)


def test_estimate_normals_match_the_surface_and_face_the_viewpoint():
    n_S = estimate_normals_pca(P_S, k=12, viewpoint=CAMERA_S)
    np.testing.assert_allclose(np.linalg.norm(n_S, axis=0), 1.0)
    # Away from edges the k neighbours lie on one face, and the normal is that face's up to the
    # tilt the 0.5 mm noise gives a ~1 cm patch (median 3.4 degrees; edges blend two faces).
    angle = np.degrees(np.arccos(np.clip(np.abs(np.sum(n_S * N_S, axis=0)), 0, 1)))
    assert np.median(angle) < 5.0, np.median(angle)
    # Every normal faces the viewpoint, so on the faces the camera sees it points outwards.
    assert (np.sum(n_S * (CAMERA_S[:, None] - P_S), axis=0) >= 0).all()
    seen = facing_camera(P_S, N_S, CAMERA_S)
    assert np.mean(np.sum(n_S[:, seen] * N_S[:, seen], axis=0) > 0) > 0.95


# --- Outliers ---------------------------------------------------------------------------------
#
# The matches run from model points to scene points, so a clutter point does harm only when it
# is nearer a model point than the object's surface is. Near the truth every model point has
# its own surface point within the noise, so clutter alone hardly misleads even plain ICP
# (first test). What does mislead it is a model point with no partner at all: the side the
# camera cannot see (thesis fig. 4-14). That point is matched to clutter or to the nearest seen
# point, and every such wrong match pulls in least squares (second test).


def test_clutter_alone_is_survived_by_every_variant():
    p_S = add_clutter(P_S, 0.3, seed=2)  # 30 % of the scene is clutter
    for variant in ("point_to_point", "trimmed", "ransac"):
        millimetres, degrees = pose_error(VARIANTS[variant](p_S).X)
        assert millimetres < 2.0 and degrees < 0.5, (variant, millimetres, degrees)


def test_clutter_and_a_hidden_side_need_trimmed_or_ransac():
    seen = facing_camera(P_S, N_S, CAMERA_S)  # the camera sees ~40 % of the model
    p_S = add_clutter(P_S[:, seen], 0.3, seed=2)

    plain = icp_point_to_point(p_S, P_M, X_SM_INIT)
    millimetres, degrees = pose_error(plain.X)
    assert millimetres > 5.0 or degrees > 2.0, (millimetres, degrees)

    # Keep a little more than the seen share: the rest is the hidden side.
    trimmed = icp_trimmed(p_S, P_M, X_SM_INIT, inlier_fraction=0.45)
    ransac = icp_ransac(p_S, P_M, X_SM_INIT, inlier_threshold=0.005, seed=0)
    for name, result in (("trimmed", trimmed), ("ransac", ransac)):
        millimetres, degrees = pose_error(result.X)
        assert millimetres < 2.0 and degrees < 0.5, (name, millimetres, degrees)
    # RANSAC's inliers are about the seen share of the model.
    assert ransac.converged and 0.3 < ransac.inlier_fraction < 0.6, ransac.inlier_fraction


def test_same_inputs_give_the_same_outputs():
    p_S = add_clutter(P_S, 0.3, seed=2)
    for run in (
        lambda: icp_ransac(p_S, P_M, X_SM_INIT, seed=7),
        lambda: icp_trimmed(p_S, P_M, X_SM_INIT),
        lambda: icp_point_to_plane(P_S, N_S, P_M, X_SM_INIT),
    ):
        first, second = run(), run()
        np.testing.assert_array_equal(first.X.GetAsMatrix4(), second.X.GetAsMatrix4())
        assert (first.iterations, first.rmse) == (second.iterations, second.rmse)


# --- The building blocks ------------------------------------------------------------------------


def test_best_fit_transform_recovers_an_exact_transform():
    p_M = np.random.default_rng(3).normal(size=(3, 50))
    X_SM = RigidTransform(RollPitchYaw(2.0, -0.7, 0.4), [1.0, -2.0, 0.5])
    X_fit = best_fit_transform(p_M, X_SM @ p_M)
    np.testing.assert_allclose(X_fit.GetAsMatrix4(), X_SM.GetAsMatrix4(), atol=1e-9)


def test_best_fit_transform_with_weights_ignores_zero_weight_pairs():
    p_M = np.random.default_rng(4).normal(size=(3, 40))
    X_SM = RigidTransform(RollPitchYaw(0.1, 0.2, 0.3), [0.3, 0.2, 0.1])
    p_S = X_SM @ p_M
    p_S[:, :10] += 5.0  # ten wrong matches, given zero weight
    weights = np.r_[np.zeros(10), np.ones(30)]
    X_fit = best_fit_transform(p_M, p_S, weights=weights)
    np.testing.assert_allclose(X_fit.GetAsMatrix4(), X_SM.GetAsMatrix4(), atol=1e-9)


def _naive_rotation(p_M, p_S):
    """Kabsch without the reflection fix: U @ Vt of the cross-covariance."""
    W = (p_S - p_S.mean(axis=1, keepdims=True)) @ (p_M - p_M.mean(axis=1, keepdims=True)).T
    U, _, Vt = np.linalg.svd(W)
    return U @ Vt


def test_best_fit_transform_fixes_a_reflection():
    # Three points, RANSAC's minimal set, always lie in a plane. The SVD then cannot tell the
    # plane's normal direction from its opposite: its singular vectors for it come out with
    # arbitrary signs, and about half the time U @ Vt is a reflection. Find such a case
    # (deterministic for a given LAPACK) and check that the fit is exact anyway.
    X_SM = RigidTransform(RollPitchYaw(0.5, 0.4, -1.2), [0.1, 0.2, 0.3])
    for seed in range(50):
        p_M = np.random.default_rng(seed).normal(size=(3, 3))
        if np.linalg.det(_naive_rotation(p_M, X_SM @ p_M)) < 0:
            break
    else:
        pytest.fail("no 3-point case gave a reflection without the fix")
    X_fit = best_fit_transform(p_M, X_SM @ p_M)
    np.testing.assert_allclose(X_fit.GetAsMatrix4(), X_SM.GetAsMatrix4(), atol=1e-9)


def test_best_fit_transform_of_a_mirror_image_is_still_a_rotation():
    # A mirrored cloud is best matched by a reflection; the fit must return a rotation anyway.
    p_M = np.random.default_rng(5).normal(size=(3, 30))
    p_S = np.diag([1.0, 1.0, -1.0]) @ p_M
    assert np.linalg.det(_naive_rotation(p_M, p_S)) < 0
    R = best_fit_transform(p_M, p_S).rotation().matrix()
    assert np.isclose(np.linalg.det(R), 1.0) and np.allclose(R.T @ R, np.eye(3))


def test_nearest_neighbours_matches_brute_force():
    rng = np.random.default_rng(6)
    points, query = rng.random((3, 300)), rng.random((3, 40))
    brute = np.linalg.norm(query.T[:, None, :] - points.T[None, :, :], axis=2)
    for tree_or_points in (points, cKDTree(points.T)):
        distances, indices = nearest_neighbours(tree_or_points, query)
        np.testing.assert_array_equal(indices, brute.argmin(axis=1))
        np.testing.assert_allclose(distances, brute.min(axis=1))


def test_trimmed_icp_keeps_the_matches_an_unbounded_search_keeps(monkeypatch):
    """icp_trimmed stops its nearest-neighbour search at a bound; the shortest matches it keeps
    are, bit for bit, those of the plain search, so the pose is the same."""
    import manipulation.perception.icp as icp

    seen = facing_camera(P_S, N_S, CAMERA_S)
    p_S = add_clutter(P_S[:, seen], 0.3, seed=2)
    bounded = icp_trimmed(p_S, P_M, X_SM_INIT, inlier_fraction=0.45)
    searches = []

    def plain(tree, query):
        searches.append(query.shape[1])
        return nearest_neighbours(tree, query)

    monkeypatch.setattr(icp, "_ShortestMatches", lambda count: plain)
    unbounded = icp_trimmed(p_S, P_M, X_SM_INIT, inlier_fraction=0.45)
    assert len(searches) == bounded.iterations + 1  # the plain search ran, once an iteration
    np.testing.assert_array_equal(bounded.X.GetAsMatrix4(), unbounded.X.GetAsMatrix4())
    assert (bounded.iterations, bounded.rmse) == (unbounded.iterations, unbounded.rmse)


# --- Bad input ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: icp_point_to_point(P_S.T, P_M, X_SM_INIT), r"p_S must be a \(3, N\).*transpose"),
        (lambda: icp_point_to_point(P_S, P_M[:, :2], X_SM_INIT), r"p_M needs at least 3 points"),
        (
            lambda: icp_point_to_point(np.where(P_S > 0.45, np.nan, P_S), P_M, X_SM_INIT),
            r"p_S has \d+ points with NaN",
        ),
        (lambda: icp_point_to_point(P_S, P_M, np.eye(3)), r"X_init must be a RigidTransform"),
        (lambda: icp_point_to_point(P_S, P_M, 2 * np.eye(4)), r"X_init is not a rigid transform"),
        (lambda: icp_point_to_point(P_S, P_M, X_SM_INIT, max_iterations=0), r"max_iterations"),
        (
            lambda: icp_point_to_point(P_S, P_M, X_SM_INIT, max_correspondence_distance=-1),
            r"max_correspondence_distance must be a number > 0, got -1",
        ),
        (
            lambda: icp_point_to_plane(P_S, N_S[:, :10], P_M, X_SM_INIT),
            r"n_S must have one normal per",
        ),
        (
            lambda: icp_point_to_plane(P_S, 0 * N_S, P_M, X_SM_INIT),
            r"n_S has 2000 zero-length normals",
        ),
        (
            lambda: icp_trimmed(P_S, P_M, X_SM_INIT, inlier_fraction=0),
            r"inlier_fraction must be in \(0, 1\]",
        ),
        (lambda: icp_ransac(P_S, P_M, X_SM_INIT, inlier_threshold=0), r"inlier_threshold must be"),
        (
            lambda: icp_ransac(P_S, P_M, X_SM_INIT, ransac_iterations=2.5),
            r"ransac_iterations must be",
        ),
        (lambda: best_fit_transform(P_M, P_S[:, :-1]), r"p_M and p_S must have the same shape"),
        (lambda: best_fit_transform(P_M, P_S, weights=-np.ones(2000)), r"weights must be"),
        (
            lambda: nearest_neighbours(P_S, [1.0, 2.0, 3.0]),
            r"query must be a \(3, N\).*got shape \(3,\)",
        ),
        (lambda: estimate_normals_pca(P_S, k=2), r"k must be an integer between 3"),
        (
            lambda: estimate_normals_pca(P_S, viewpoint=[0, 0]),
            r"viewpoint must be a finite 3-vector",
        ),
    ],
)
def test_bad_input_raises_a_helpful_value_error(call, message):
    with pytest.raises(ValueError, match=message):
        call()
