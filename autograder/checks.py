"""Numeric helpers the exercises' checks share (parent side: numpy and scipy only).

Tolerances are stated where they are used, in metres, and printed in the feedback.
"""

from __future__ import annotations

import numpy as np

# Drake's DepthImageToPointCloud computes in float32 and stores float32; a float64 solution
# differs by ~1e-7 m at 2 m. 0.1 mm is far below any mistake and far above rounding.
POSITION_TOL = 1e-4


def cm(d: float) -> str:
    """A distance for a student: '4.1 cm', '0.3 mm', '12 m'."""
    if not np.isfinite(d):
        return "infinitely far"
    if d >= 1.0:
        return f"{d:.3g} m"
    if d >= 0.01:
        return f"{d * 100:.2g} cm" if d < 0.1 else f"{d * 100:.0f} cm"
    return f"{d * 1000:.2g} mm"


def vec(p) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in np.asarray(p, float).ravel()) + ")"


def distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-column distances of two (3, N) arrays; a pair of identical non-finite points (both
    +inf, both NaN) is at distance 0, any other pair with a non-finite entry at +inf."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(a - b, axis=0)
    same = np.all((a == b) | (np.isnan(a) & np.isnan(b)), axis=0)
    d = np.where(same, 0.0, d)
    return np.where(np.isfinite(d), d, np.inf)


def match(points: np.ndarray, cloud: np.ndarray, radius: float = POSITION_TOL):
    """For each column of `points` (3, k): (distance, index) of the nearest finite point of
    `cloud` (3, N) within `radius`, or (inf, -1) if there is none. Hashes the cloud into cubes
    of edge `radius` and looks in the 27 around each point (numpy only: the grader does not
    pay scipy's import time for it)."""
    points = np.asarray(points, float)
    cloud = np.asarray(cloud, float)
    k = points.shape[1]
    best_d, best_i = np.full(k, np.inf), np.full(k, -1)
    finite = np.flatnonzero(
        np.all(np.isfinite(cloud), axis=0) & np.all(np.abs(cloud) < 1e4, axis=0)
    )
    ok = np.all(np.isfinite(points), axis=0) & np.all(np.abs(points) < 1e4, axis=0)
    if finite.size == 0 or not ok.any():
        return best_d, best_i
    cells = np.floor(cloud[:, finite] / radius)
    order = np.argsort(_keys(cells), kind="stable")
    keys = _keys(cells)[order]
    members = finite[order]
    q = np.flatnonzero(ok)
    qcells = np.floor(points[:, q] / radius).astype(np.int64)
    for offset in _OFFSETS.T:
        qk = _keys(qcells + offset[:, None])
        lo = np.searchsorted(keys, qk, "left")
        hi = np.searchsorted(keys, qk, "right")
        for j in range(int((hi - lo).max(initial=0))):
            has = lo + j < hi
            idx = members[np.minimum(lo + j, keys.size - 1)]
            d = np.linalg.norm(cloud[:, idx] - points[:, q], axis=0)
            better = has & (d <= radius) & (d < best_d[q])
            best_d[q[better]] = d[better]
            best_i[q[better]] = idx[better]
    return best_d, best_i


def nearest(points: np.ndarray, cloud: np.ndarray, radius: float = POSITION_TOL) -> np.ndarray:
    """For each column of `points`, the distance to the nearest finite point of `cloud` if it
    is within `radius`, else inf."""
    return match(points, cloud, radius)[0]


def voxels(points: np.ndarray, size: float) -> np.ndarray:
    """The distinct voxels of the finite points of (3, N) `points`, as sorted int64 keys."""
    p = np.asarray(points, float)
    p = p[:, np.all(np.isfinite(p), axis=0) & np.all(np.abs(p) < 1e4, axis=0)]
    return np.unique(_keys(np.floor(p / size)))


def _keys(v: np.ndarray) -> np.ndarray:
    """One int64 per column of integer (3, N) cells (each coordinate within +-2^20)."""
    v = np.clip(v.astype(np.int64), -(1 << 20) + 2, (1 << 20) - 2) + (1 << 20)
    return (v[0] << 42) | (v[1] << 21) | v[2]


_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]).T


def voxel_precision(student: np.ndarray, reference: np.ndarray) -> float:
    """The fraction of the student's voxels (keys from `voxels`) within one voxel of a
    reference voxel."""
    if student.size == 0:
        return 0.0
    reference = np.sort(reference)
    cells = _cells(student)
    hit = np.zeros(student.size, bool)
    for offset in _OFFSETS.T:
        k = _keys(cells + offset[:, None])
        at = np.minimum(np.searchsorted(reference, k), max(reference.size - 1, 0))
        hit |= reference.size > 0 and reference[at] == k
    return float(np.mean(hit))


def _cells(keys: np.ndarray) -> np.ndarray:
    m = (1 << 21) - 1
    return np.vstack([(keys >> 42) & m, (keys >> 21) & m, keys & m]) - (1 << 20)


def point_codes(xyz: np.ndarray) -> np.ndarray:
    """Per point: 0 finite, 1 +inf in all three coordinates, 2 NaN in all three, 3 anything
    else (a mix, or -inf)."""
    xyz = np.asarray(xyz, float)
    finite = np.all(np.isfinite(xyz), axis=0)
    inf = np.all(xyz == np.inf, axis=0)
    nan = np.all(np.isnan(xyz), axis=0)
    return np.select([finite, inf, nan], [0, 1, 2], 3).astype(np.uint8)


CODE_NAMES = {
    0: "a finite point",
    1: "(+inf, +inf, +inf)",
    2: "(NaN, NaN, NaN)",
    3: "a mix of finite and non-finite coordinates",
}
