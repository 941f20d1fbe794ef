"""The refinement's production ICP (open3d's, `registration.py`) is the course's point-to-point ICP
(`icp.py`): on partial, noisy views of every YCB object, from perturbed guesses, both run to
their fixed point give the same pose, with and without a correspondence limit; and the trimmed
ICP on open3d's KD-tree is the course's on scipy's."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from manipulation.models import YCB_OBJECTS
from manipulation.perception import (
    Open3dNearest,
    align_point_to_point,
    icp_point_to_point,
    icp_trimmed,
    model_point_cloud,
    register_point_to_point,
    register_trimmed,
)

CASES_PER_OBJECT = 1
SAME_POSE_M = 1e-9  # translation, and the largest change of a rotation matrix entry


def _views(seed=0):
    """(name, p_S, p_M, X_init, X_true): the half of the object a random viewpoint sees, with
    1 mm of noise, and a guess 1.5 cm and 9 degrees off (standard deviations)."""
    rng = np.random.default_rng(seed)
    for name in YCB_OBJECTS:
        p_M = model_point_cloud(name, 1000)
        dense = model_point_cloud(name, 4000)
        for _ in range(CASES_PER_OBJECT):
            X_true = RigidTransform(RollPitchYaw(*rng.uniform(-3, 3, 3)), rng.uniform(-0.5, 0.5, 3))
            p = X_true @ dense
            view = rng.normal(size=3)
            p_S = p[:, (view / np.linalg.norm(view)) @ (p - X_true.translation()[:, None]) > -0.01]
            p_S = p_S + rng.normal(0, 0.001, p_S.shape)
            X_init = X_true @ RigidTransform(
                RollPitchYaw(*rng.normal(0, 0.15, 3)), rng.normal(0, 0.015, 3)
            )
            yield name, p_S, p_M, X_init, X_true


VIEWS = list(_views())


def _difference(A: RigidTransform, B: RigidTransform) -> float:
    return float(np.abs(A.GetAsMatrix4() - B.GetAsMatrix4()).max())


@pytest.mark.parametrize("limit", [np.inf, 0.01], ids=["every match", "matches under 1 cm"])
def test_open3d_icp_is_the_teaching_icp_at_its_fixed_point(limit):
    for name, p_S, p_M, X_init, _ in VIEWS:
        teaching = icp_point_to_point(
            p_S,
            p_M,
            X_init,
            tolerance=1e-13,
            max_iterations=2000,
            max_correspondence_distance=limit,
        )
        production = register_point_to_point(
            p_S, p_M, X_init, max_iterations=2000, max_correspondence_distance=limit
        )
        assert _difference(teaching.X, production.X) < SAME_POSE_M, name
        assert production.inlier_fraction == pytest.approx(teaching.inlier_fraction, abs=1e-9)
        assert production.rmse == pytest.approx(teaching.rmse, rel=1e-6)


def test_at_the_defaults_open3d_is_nearer_the_fixed_point():
    """The teaching loop's default tolerance stops where the pose still slides; open3d's stops
    at the fixed point, so the refinement's poses are, if anything, the better ones."""
    gaps = []
    for _, p_S, p_M, X_init, _ in VIEWS:
        fixed = icp_point_to_point(p_S, p_M, X_init, tolerance=1e-13, max_iterations=2000).X
        teaching = icp_point_to_point(p_S, p_M, X_init).X
        production = register_point_to_point(p_S, p_M, X_init).X
        gaps.append(
            (
                np.linalg.norm(teaching.translation() - fixed.translation()),
                np.linalg.norm(production.translation() - fixed.translation()),
            )
        )
    gaps = np.array(gaps)
    assert np.median(gaps[:, 1]) <= np.median(gaps[:, 0])
    assert np.median(gaps[:, 1]) < 1e-4


def test_the_refinement_aligns_with_the_production_icp():
    name, p_S, p_M, X_init, X_true = VIEWS[0]
    X = align_point_to_point(p_S, None, p_M, X_init)
    X_fixed = icp_point_to_point(p_S, p_M, X_init, tolerance=1e-13, max_iterations=2000).X
    expected = icp_point_to_point(
        p_S, p_M, X_fixed, tolerance=1e-13, max_iterations=2000, max_correspondence_distance=0.01
    ).X
    assert _difference(X, expected) < 1e-6


def test_bad_input_is_named():
    _, p_S, p_M, X_init, _ = VIEWS[0]
    with pytest.raises(ValueError, match="transpose"):
        register_point_to_point(p_S.T, p_M, X_init)
    with pytest.raises(ValueError, match="max_correspondence_distance"):
        register_point_to_point(p_S, p_M, X_init, max_correspondence_distance=0)
    with pytest.raises(ValueError, match="max_iterations"):
        register_point_to_point(p_S, p_M, X_init, max_iterations=0)


def test_the_trimmed_icp_on_open3ds_tree_is_the_teaching_one():
    """register_trimmed is icp_trimmed with open3d's KD-tree: the same nearest neighbours, so
    the same iterations and the same pose, to round-off."""
    for name, p_S, p_M, X_init, _ in VIEWS:
        teaching = icp_trimmed(p_S, p_M, X_init, inlier_fraction=0.6)
        production = register_trimmed(p_S, p_M, X_init, inlier_fraction=0.6)
        assert production.iterations == teaching.iterations, name
        assert _difference(teaching.X, production.X) < SAME_POSE_M, name
        assert production.rmse == pytest.approx(teaching.rmse, rel=1e-9)
        assert production.inlier_fraction == teaching.inlier_fraction


def test_open3ds_search_finds_the_nearest_points():
    _, p_S, p_M, X_init, _ = VIEWS[0]
    query = X_init @ p_M
    distances, indices = Open3dNearest(p_S)(query)
    expected = np.linalg.norm(query[:, :, None] - p_S[:, None, :], axis=0)
    assert np.array_equal(indices, expected.argmin(axis=1))
    assert np.allclose(distances, expected.min(axis=1), rtol=1e-12, atol=1e-12)
