"""Grasps from a point cloud alone (manipulation.perception.grasp_selection), on synthetic clouds
whose right answers are known."""

import numpy as np
import pytest
from pydrake.math import RigidTransform

from manipulation.perception.grasp_selection import (
    FLOOR_CLEARANCE,
    MIN_HOLD,
    OPENING,
    RELAXED,
    STRICT,
    bin_grasp_candidates,
    grasp_rotation,
    outside_boxes,
)
from manipulation.station import GRIPPER

FLOOR_Z = 0.10
STEP = 0.005


def box_cloud(size, center_xy=(0.0, 0.0), yaw=0.0, floor_z=FLOOR_Z, faces=("top", "sides")):
    """Points and outward normals on the visible faces of a box standing on the floor."""
    sx, sy, sz = size
    pts, nrm = [], []

    def grid(a, b):
        return np.arange(-a / 2, a / 2 + 1e-9, STEP), np.arange(-b / 2, b / 2 + 1e-9, STEP)

    if "top" in faces:
        xs, ys = grid(sx, sy)
        for x in xs:
            for y in ys:
                pts.append([x, y, sz]), nrm.append([0, 0, 1])
    if "sides" in faces:
        for sign in (-1, 1):
            ys, zs = grid(sy, sz)
            for y in ys:
                for z in zs + sz / 2:
                    pts.append([sign * sx / 2, y, z]), nrm.append([sign, 0, 0])
            xs, zs = grid(sx, sz)
            for x in xs:
                for z in zs + sz / 2:
                    pts.append([x, sign * sy / 2, z]), nrm.append([0, sign, 0])
    p, n = np.array(pts, dtype=float).T, np.array(nrm, dtype=float).T
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p = R @ p + np.array([center_xy[0], center_xy[1], floor_z])[:, None]
    return p, R @ n


def test_a_standing_box_is_grasped_across_its_narrow_side_from_above():
    p, n = box_cloud((0.04, 0.09, 0.12), center_xy=(0.0, -0.6), yaw=0.3)
    grasps = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, seed=1)
    assert grasps, "no grasp of a plain standing box"
    best = grasps[0]
    x_W = best.X_WG.rotation().col(0)
    narrow = np.array([np.cos(0.3), np.sin(0.3), 0.0])
    # The fingers close across the 40 mm side, square to its faces.
    assert abs(x_W @ narrow) > 0.95, x_W
    assert best.width == pytest.approx(0.04, abs=0.01)  # yaws every 15 degrees
    # From above: the approach points down; the pads hold at least MIN_HOLD of it, below its top.
    assert best.X_WG.rotation().col(1)[2] < -0.7
    tip = best.X_WG.translation() + best.X_WG.rotation().col(1) * GRIPPER.fingertip_y
    assert FLOOR_Z < tip[2] < FLOOR_Z + 0.12 - MIN_HOLD
    assert all(a.score >= b.score for a, b in zip(grasps, grasps[1:], strict=False))


def test_a_box_wider_than_the_opening_every_way_has_no_grasp():
    p, n = box_cloud((0.16, 0.21, 0.06))  # the cracker box lying flat
    assert bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n) == []


def test_a_thin_box_lying_flat_is_grasped_across_it():
    # The gelatin box lying flat (83 x 67 x 29 mm): the band of points each pad touches holds
    # more of the top face's rim than of the low sides, and the pads reach little below its
    # top before the fingertips near the floor.
    p, n = box_cloud((0.083, 0.067, 0.029), center_xy=(0.0, -0.6), yaw=0.3)
    grasps = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, seed=1)
    assert grasps, "no grasp of a thin box lying flat"
    best = grasps[0]
    x_W = best.X_WG.rotation().col(0)
    sides = (np.array([np.cos(0.3), np.sin(0.3), 0.0]), np.array([-np.sin(0.3), np.cos(0.3), 0.0]))
    assert max(abs(x_W @ a) for a in sides) > 0.95, x_W  # square to a pair of faces
    assert best.square > 0.95
    assert best.hold >= MIN_HOLD
    tip = best.X_WG.translation() + best.X_WG.rotation().col(1) * GRIPPER.fingertip_y
    assert tip[2] >= FLOOR_Z + FLOOR_CLEARANCE - 1e-6


def test_a_thin_box_lying_flat_whose_side_the_cameras_miss_is_grasped_across_it():
    # The gelatin box flat again, its -y face not in the cloud (the cameras look down past
    # it): across y, that pad's face is only the straight rim of the flat top, square to it.
    p, n = box_cloud((0.083, 0.067, 0.029), center_xy=(0.0, -0.6))
    seen = n[1] > -0.5
    grasps = bin_grasp_candidates(p[:, seen], floor_z=FLOOR_Z, normals_W=n[:, seen], seed=1)
    across = [g for g in grasps if abs(g.X_WG.rotation().col(0)[1]) > 0.95]
    assert across, "no grasp across the side the cameras miss"
    assert across[0].width == pytest.approx(0.067, abs=0.003)
    assert all(g.square > 0.95 for g in across)


def can_cloud(radius, length, lowest_deg, center_xy=(0.0, -0.6), floor_z=FLOOR_Z):
    """Points and outward normals on the part of a can lying on its side (its axis along W's
    y) that cameras above see: its surface from the top down to `lowest_deg` above the
    level of its axis, each side."""
    pts, nrm = [], []
    for a in np.radians(np.arange(lowest_deg, 180.0 - lowest_deg + 1e-9, 5.0)):
        for y in np.arange(-length / 2, length / 2 + 1e-9, STEP):
            n = np.array([np.cos(a), 0.0, np.sin(a)])
            pts.append(np.array([center_xy[0], center_xy[1] + y, floor_z + radius]) + radius * n)
            nrm.append(n)
    return np.array(pts).T, np.array(nrm).T


def test_a_can_lying_on_its_side_is_held_past_its_widest_when_its_flanks_are_unseen():
    # The soup can lying, seen only down to 40 degrees above its widest: the outermost points
    # seen are on its rounded top, not a flat top's rim, so no grasp across it may stop above
    # the widest part (it would squeeze the can down and out).
    p, n = can_cloud(0.033, 0.10, 40.0)
    across = [
        g
        for g in bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, seed=2, rules=RELAXED)
        if abs(g.X_WG.rotation().col(0)[0]) > 0.9
    ]
    assert across, "no grasp across the can"
    for g in across:
        tip = g.X_WG.translation() + g.X_WG.rotation().col(1) * GRIPPER.fingertip_y
        assert tip[2] <= FLOOR_Z + 0.033 + 0.003, g.label


def test_a_wall_beside_the_box_keeps_the_fingers_off_it():
    """Wall points 15 mm from the box's wide face: no finger fits between them, so the fingers
    must close along the wall (across the box's 40 mm side the fingers would be in it)."""
    p, n = box_cloud((0.04, 0.09, 0.12))
    ys, zs = np.arange(-0.15, 0.15, STEP), np.arange(FLOOR_Z, FLOOR_Z + 0.2, STEP)
    wall = np.array([[0.02 + 0.015, y, z] for y in ys for z in zs]).T
    free = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n)
    walled = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, obstacles_W=wall)
    assert any(abs(g.X_WG.rotation().col(0)[0]) > 0.9 for g in free)
    for g in walled:
        assert abs(g.X_WG.rotation().col(0)[0]) < 0.5, g.label
        # Nothing of the wall is inside the open fingers' span at the grasp.
        p_G = g.X_WG.inverse().multiply(wall)
        inside = (
            (np.abs(p_G[0]) < OPENING / 2 + 0.012)
            & (np.abs(p_G[2]) < 0.01)
            & (p_G[1] > 0.036)
            & (p_G[1] < GRIPPER.fingertip_y)
        )
        assert not np.any(inside)


def test_a_grasp_at_a_corner_is_turned_square_to_the_faces():
    """A box turned 45 degrees and closings tried only along W's x and y, which meet its
    corners: the grasps found close square to its faces instead (a pad at an angle to a face
    touches it at a corner, and the object turns out of the grip)."""
    p, n = box_cloud((0.05, 0.05, 0.10), yaw=np.pi / 4)
    grasps = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, yaw_step_deg=90.0)
    assert grasps
    face = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0])
    for g in grasps:
        x = g.X_WG.rotation().col(0)
        assert max(abs(x @ face), abs(x @ np.cross([0, 0, 1], face))) > 0.99, g.label


def test_the_same_seed_gives_the_same_grasps():
    p, n = box_cloud((0.04, 0.09, 0.12))
    a = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, seed=3)
    b = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, seed=3)
    assert [g.label for g in a] == [g.label for g in b]


def test_points_near_a_failed_grasp_are_avoided():
    p, n = box_cloud((0.04, 0.09, 0.12))
    assert (
        bin_grasp_candidates(
            p, floor_z=FLOOR_Z, normals_W=n, avoid=[[0.0, 0.0, 0.2]], avoid_radius=0.2
        )
        == []
    )


def test_tilted_grasps_lean_away_from_the_robot():
    R = grasp_rotation(0.0, np.radians(30), p_W=[0.0, -0.6, 0.2], base_xy=(0.0, 0.0))
    y = R.col(1)
    assert y[2] == pytest.approx(-np.cos(np.radians(30)))
    assert y[1] < 0  # towards -y: away from the base at the origin, seen from y = -0.6
    assert np.allclose(R.matrix().T @ R.matrix(), np.eye(3))


def test_outside_boxes_crops_a_box_with_a_margin():
    p = np.array([[0.0, 0.0, 0.0], [0.11, 0.0, 0.0], [0.2, 0.0, 0.0]]).T
    box = (RigidTransform([0.0, 0.0, 0.0]), np.array([0.1, 0.1, 0.1]))
    assert outside_boxes(p, [box]).tolist() == [False, False, True][:1] + [True, True]
    assert outside_boxes(p, [box], margin=0.02).tolist() == [False, False, True]


def test_bad_input_is_a_clear_error():
    with pytest.raises(ValueError, match="3 x N"):
        bin_grasp_candidates(np.zeros((5, 2)), floor_z=0.0)
    p, n = box_cloud((0.04, 0.09, 0.12))
    with pytest.raises(ValueError, match="normals_W must be the shape"):
        bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n[:, :5])
    assert bin_grasp_candidates(np.zeros((3, 0)), floor_z=0.0) == []


def test_the_relaxed_rules_push_deeper_into_a_tight_pile():
    """A 36 mm box with neighbours all round it, 12 mm away (less than a finger and its
    clearance) and their tops 10 mm under its top: the strict rules' fingers cannot get down
    beside it far enough; the relaxed ones push into the neighbours."""
    p, n = box_cloud((0.036, 0.09, 0.12))
    xs = np.arange(-0.12, 0.12 + 1e-9, STEP)
    ring = np.array(
        [
            [x, y, FLOOR_Z + 0.11]
            for x in xs
            for y in xs
            if abs(x) >= 0.018 + 0.012 or abs(y) >= 0.045 + 0.012
        ]
    ).T
    around = np.hstack([p, ring])
    normals = np.hstack([n, np.tile([[0.0], [0.0], [1.0]], ring.shape[1])])
    assert bin_grasp_candidates(around, floor_z=FLOOR_Z, normals_W=normals, rules=STRICT) == []
    relaxed = bin_grasp_candidates(around, floor_z=FLOOR_Z, normals_W=normals, rules=RELAXED)
    # Across the box or along it (its end faces are seen flat): the box alone, never with
    # a neighbour.
    assert relaxed and all(g.hold >= MIN_HOLD for g in relaxed)
    assert all(min(abs(g.width - 0.036), abs(g.width - 0.09)) < 0.002 for g in relaxed)


def test_a_thin_box_on_its_edge_is_grasped_across_from_its_ridge():
    """A 28 x 90 x 74 mm box standing on its long edge: its top is a 28 mm ridge whose
    normals (fit over a neighbourhood that takes in the sides too) do not look up. Its top
    points are still centres (the highest around), and the best grasp is across the 28 mm,
    in the middle of the box's length."""
    p, n = box_cloud((0.028, 0.09, 0.074), center_xy=(0.0, -0.6))
    top = p[2] > FLOOR_Z + 0.073
    n[:, top] = np.array([[1.0], [0.0], [0.0]])
    grasps = bin_grasp_candidates(p, floor_z=FLOOR_Z, normals_W=n, seed=0)
    assert grasps, "no grasp of a box on its edge"
    best = grasps[0]
    assert abs(best.X_WG.rotation().col(0)[0]) > 0.95  # across the 28 mm
    assert best.width == pytest.approx(0.028, abs=0.006)
    # The box's middle lies between the pads, not off their ends.
    p_G = best.X_WG.inverse().multiply(np.array([0.0, -0.6, FLOOR_Z + 0.037]))
    assert abs(p_G[0]) < 0.005 and abs(p_G[2]) < 0.03
