"""Grasps from a point cloud alone, for picking out of a bin without knowing what is in it (the
model-free end of clutter perception, thesis 6.2.1: "recognizing that there is a pile").

`bin_grasp_candidates` samples grasps from above on the cloud of a bin's contents and scores
each against the WSG's box geometry (the model's finger and body boxes, the station's
GRIPPER), in the gripper frame G (x: the fingers close along it, y: the approach, the fingers
pointing +y). The rules a grasp must pass are spelled out in `grasp_rules`, above the
constants that tune them.

The bin's walls and floor are not in the cloud (crop it to the inside, `outside_boxes`): the
planner checks the gripper against them.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy.spatial import cKDTree

from manipulation.perception.grasp_rules import (
    ALONG_PADS,
    ANTIPODAL_MIN,
    CENTER_MIN_HEIGHT,
    CONTACT_BAND,
    CONTACT_SPREAD,
    FACING_UP,
    FINGER_CLEARANCE,
    FLAT_FACE,
    FLAT_RUN,
    FLOOR_CLEARANCE,
    GRASP_DEPTH,
    LEVEL,
    MIN_FACE_POINTS,
    MIN_HOLD,
    MIN_POINTS,
    MIN_TIP_POINTS,
    MIN_WIDTH,
    NEAR_TIPS,
    NEIGHBOURHOOD,
    NUM_CENTERS,
    OPENING,
    OPENINGS,
    RECENTRE,
    RELAXED,
    RIM_COLUMN,
    RUN_GAP,
    SCORE_CENTRING,
    SCORE_HEIGHT,
    SCORE_HOLD,
    SCORE_SQUARE,
    SCORE_UPRIGHT,
    SCORE_WIDTH,
    SEEN_SQUARE,
    SIDEWAYS,
    STRICT,
    TILTS_DEG,
    TOP_HEIGHT_TOLERANCE,
    TOP_RADIUS,
    TOP_TOLERANCE,
    WIDENING,
    WIDTH_MARGIN,
    YAW_STEP_DEG,
    CloudGrasp,
    GraspRules,
)
from manipulation.station import GRIPPER


def grasp_rotation(yaw: float, tilt: float, p_W, base_xy=(0.0, 0.0)) -> RotationMatrix:
    """R_WG of a grasp from above: x level at `yaw` (rad); the approach y straight down, leaned
    by `tilt` (rad) about x, away from the robot's base for a positive tilt (the side of x
    pointing away from `base_xy` seen from p_W)."""
    c, s = np.cos(yaw), np.sin(yaw)
    # The side of x that is level and across it (z_W cross x), away from the base.
    away = -s * (p_W[0] - base_xy[0]) + c * (p_W[1] - base_xy[1]) >= 0
    return _grasp_rotation(float(yaw), float(tilt), bool(away))


@functools.lru_cache(maxsize=4096)
def _grasp_rotation(yaw: float, tilt: float, away: bool) -> RotationMatrix:
    # The selection asks for the same few dozen rotations thousands of times a call.
    c, s = np.cos(yaw), np.sin(yaw)
    x = np.array([c, s, 0.0])
    side = np.array([-s, c, 0.0])  # level, across x (z_W cross x)
    if not away:
        side = -side
    y = np.array([np.sin(tilt) * side[0], np.sin(tilt) * side[1], -np.cos(tilt)])
    z = np.array(
        [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]]
    )  # x cross y
    return RotationMatrix(np.column_stack([x, y, z]))


def bin_grasp_candidates(
    p_W: np.ndarray,
    *,
    floor_z: float,
    normals_W: np.ndarray | None = None,
    obstacles_W: np.ndarray | None = None,
    base_xy=(0.0, 0.0),
    seed: int = 0,
    num_centers: int = NUM_CENTERS,
    tilts_deg=TILTS_DEG,
    yaw_step_deg: float = YAW_STEP_DEG,
    avoid=(),
    avoid_radius: float = 0.03,
    max_candidates: int | None = None,
    rules: GraspRules = STRICT,
) -> list[CloudGrasp]:
    """Grasps from above on the points `p_W` (3 x N, in W: the cloud of a bin's contents, its
    walls and floor cropped away; about 5 mm apart is plenty), best first (the rules in
    `grasp_rules`). `normals_W` (3 x N, unit, any sign; NaN where unknown): the points'
    normals, for the antipodal test; without them, the test is skipped. `obstacles_W` (3 x M):
    points the gripper must not touch that are not to be grasped (the bin's walls, as the
    cameras see them).

    `floor_z`: the bin's floor (m, in W). `base_xy`: the robot's base, which positive tilts
    lean away from. `seed`: the centres are drawn from the points at random, the higher
    ones more often. `avoid`: points (W) near which grasps failed before; centres within
    `avoid_radius` of one are not drawn, though centring may bring a grasp back near one (left
    so on purpose: a grasp a little off one that slipped often holds). `rules`: the
    thresholds (STRICT, or RELAXED)."""
    p_W, normals_W, obstacles = _finite_inputs(p_W, normals_W, obstacles_W)
    if p_W.shape[1] < MIN_POINTS:
        return []
    centers = _draw_centers(p_W, normals_W, floor_z, seed, num_centers, avoid, avoid_radius)
    if centers is None:
        return []
    out = []
    for c_drawn in centers.T:
        # Only the points the gripper can reach from this centre matter (its body leans
        # at most NEIGHBOURHOOD across).
        near = np.hypot(*(p_W[:2] - c_drawn[:2, None])) <= NEIGHBOURHOOD
        p, nrm = p_W[:, near], None if normals_W is None else normals_W[:, near]
        obs = obstacles[:, np.hypot(*(obstacles[:2] - c_drawn[:2, None])) <= NEIGHBOURHOOD]
        for tilt in np.radians(tilts_deg):
            for yaw in np.radians(np.arange(0.0, 180.0, yaw_step_deg)):
                grasp = _grasp_at(p, nrm, obs, c_drawn, yaw, tilt, base_xy, floor_z, rules)
                if grasp is not None:
                    out.append(grasp)
    out.sort(key=lambda g: -g.score)
    return out if max_candidates is None else out[:max_candidates]


def _finite_inputs(p_W, normals_W, obstacles_W):
    """bin_grasp_candidates' clouds, checked, as float arrays without their non-finite
    points: (p_W, normals_W (NaN made 0) or None, obstacles (3 x M))."""
    p_W = np.asarray(p_W, dtype=float)
    if p_W.ndim != 2 or p_W.shape[0] != 3:
        raise ValueError(f"p_W must be 3 x N points, got shape {p_W.shape}")
    if normals_W is not None:
        normals_W = np.asarray(normals_W, dtype=float)
        if normals_W.shape != p_W.shape:
            raise ValueError(
                f"normals_W must be the shape of p_W {p_W.shape}, got {normals_W.shape}"
            )
    finite = np.all(np.isfinite(p_W), axis=0)
    p_W = p_W[:, finite]
    if normals_W is not None:
        normals_W = np.nan_to_num(normals_W[:, finite])
    obstacles = np.zeros((3, 0)) if obstacles_W is None else np.asarray(obstacles_W, float)
    obstacles = obstacles[:, np.all(np.isfinite(obstacles), axis=0)]
    return p_W, normals_W, obstacles


def _draw_centers(p_W, normals_W, floor_z, seed, num_centers, avoid, avoid_radius):
    """The points (3 x count) that grasps are centred on, drawn with `seed` (the higher ones
    more often, none near `avoid`); None if no point may be drawn."""
    rng = np.random.default_rng(seed)
    z = p_W[2]
    weights = np.clip(z - floor_z, CENTER_MIN_HEIGHT, None) ** 2
    if normals_W is not None:
        # Centres on faces that look up: a grasp's centre is the top of what it holds. The
        # top of a thin ridge (a box on its edge) counts too, though its normals, fit over
        # its sides as well, do not look up.
        weights[(np.abs(normals_W[2]) < FACING_UP) & ~_local_tops(p_W)] = 0.0
    for a in avoid:
        near = np.linalg.norm(p_W[:2].T - np.asarray(a, dtype=float)[:2], axis=1) < avoid_radius
        weights[near] = 0.0
    if not weights.sum() > 0:
        return None
    count = min(num_centers, int(np.count_nonzero(weights)))
    return p_W[:, rng.choice(p_W.shape[1], size=count, replace=False, p=weights / weights.sum())]


def _grasp_at(p, nrm, obs, c_drawn, yaw, tilt, base_xy, floor_z, rules) -> CloudGrasp | None:
    """The grasp closing at `yaw` with the approach leaned by `tilt` (rad), centred on the
    drawn point c_drawn, or on the middle of what lies between its fingers, and turned square
    to the faces it touches when that passes `rules`; None if none does (`p`, `nrm`, `obs`:
    the pile's points, their normals and the obstacles' points near c_drawn)."""
    c = c_drawn
    R_WG = grasp_rotation(yaw, tilt, c, base_xy)
    u = _in_g(p, c, R_WG)
    grasp = _fitting(u, c, R_WG, floor_z, nrm, obs, rules)
    off = 0.0
    if grasp is not None:
        off = _along_pads(u)
        grasp.score -= ALONG_PADS * off
    if grasp is None or grasp.centring > RECENTRE or off > RECENTRE:
        # Centred on what lies between the fingers instead: a centre drawn near
        # one end of an object puts a finger on it, or holds it off its middle
        # (it turns about the closing axis, and out).
        c_mid = _recentred(u, c, R_WG)
        if c_mid is not None:
            R_mid = grasp_rotation(yaw, tilt, c_mid, base_xy)
            u_mid = _in_g(p, c_mid, R_mid)
            mid = _fitting(u_mid, c_mid, R_mid, floor_z, nrm, obs, rules)
            if mid is not None:
                mid.score -= ALONG_PADS * _along_pads(u_mid)
                if grasp is None or mid.score > grasp.score:
                    grasp, c = mid, c_mid
    if grasp is not None and grasp.face_yaw is not None:
        # Turned to close square to the faces it touches: a pad at an angle to a
        # face touches it at a corner, and the object turns out of the grip.
        R_turned = grasp_rotation(grasp.face_yaw, tilt, c, base_xy)
        u_turned = _in_g(p, c, R_turned)
        turned = _fitting(u_turned, c, R_turned, floor_z, nrm, obs, rules)
        if turned is not None:
            turned.score -= ALONG_PADS * _along_pads(u_turned)
        if turned is not None and turned.square >= rules.antipodal_min:
            grasp, yaw = turned, grasp.face_yaw
        elif grasp.square < rules.antipodal_min:
            grasp = None  # at a corner or on a slant, and no square grasp there
    if grasp is not None:
        grasp.label = (
            f"cloud grasp at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}), "
            f"closing at {np.degrees(yaw) % 180:.0f} deg, tilt "
            f"{np.degrees(tilt):.0f} deg, width "
            f"{1000 * grasp.width:.0f} mm, opening "
            f"{1000 * grasp.opening:.0f} mm"
        )
        grasp.center = c.copy()
    return grasp


def _local_tops(p_W: np.ndarray) -> np.ndarray:
    """A mask of the points that are the highest (within TOP_HEIGHT_TOLERANCE) of the cloud
    within TOP_RADIUS of them, across."""
    tree = cKDTree(p_W[:2].T)
    z = p_W[2]
    tops = np.zeros(p_W.shape[1], dtype=bool)
    for i, near in enumerate(tree.query_ball_point(p_W[:2].T, TOP_RADIUS)):
        tops[i] = z[i] >= np.max(z[near]) - TOP_HEIGHT_TOLERANCE
    return tops


def _runs_middle(values: np.ndarray) -> float | None:
    """The middle of the run of `values` (no gap wider than RUN_GAP) that holds the one
    nearest 0."""
    if values.size == 0:
        return None
    v = np.sort(values)
    breaks = np.flatnonzero(v[1:] - v[:-1] > RUN_GAP)
    k = int(np.argmin(np.abs(v)))
    run = int(np.searchsorted(breaks, k))  # the runs end at the breaks, and at the last value
    start = 0 if run == 0 else breaks[run - 1] + 1
    end = breaks[run] if run < breaks.size else v.size - 1
    return 0.5 * (v[start] + v[end])


def _in_g(p_W, c_W, R_WG: RotationMatrix) -> np.ndarray:
    """The points p_W in a frame at c_W with G's axes (3 x N)."""
    return R_WG.matrix().T @ (p_W - c_W[:, None])


def _column(u):
    """The points `u` (in G's axes at the centre) and the mask of those below the centre
    (down to GRASP_DEPTH) within the open fingers' span."""
    x, y, z = u
    below = (y >= -TOP_TOLERANCE) & (y <= GRASP_DEPTH) & (np.abs(x) <= OPENING / 2)
    return x, y, z, below


def _along_pads(u) -> float:
    """How far (m) the middle of what lies under the centre, along the pads' width (G's z),
    is from the centre line (`u`: the points in G's axes at the centre)."""
    x, y, z, below = _column(u)
    run = _runs_middle(z[below & (np.abs(x) <= GRIPPER.finger_half_z)])
    return 0.0 if run is None else abs(run)


def _recentred(u, c_W, R_WG: RotationMatrix) -> np.ndarray | None:
    """The centre moved to the middle of the run of points (no gap wider than RUN_GAP)
    through the centre line along the closing axis (in the slab between the pads) and along
    the pads' width, down to GRASP_DEPTH below the centre; raised along the approach to the
    run's top. None if it moves less than RECENTRE (`u`: the points in G's axes at c_W)."""
    R = R_WG.matrix()
    x, y, z, below = _column(u)
    across = _runs_middle(x[below & (np.abs(z) <= GRIPPER.finger_half_z)])
    along = _runs_middle(z[below & (np.abs(x) <= GRIPPER.finger_half_z)])
    if across is None or along is None:
        return None
    shift = np.array([across, along])
    if np.max(np.abs(shift)) < RECENTRE:
        return None
    x, y, z = x - shift[0], y, z - shift[1]
    slab = below & (np.abs(x) <= GRIPPER.finger_half_z) & (np.abs(z) <= GRIPPER.finger_half_z)
    if not np.any(slab):
        return None
    top = float(np.min(y[slab]))
    return c_W + R[:, 0] * shift[0] + R[:, 2] * shift[1] + R[:, 1] * top


def _fitting(u, c_W, R_WG, floor_z, normals_W, obstacles_W, rules) -> CloudGrasp | None:
    """_evaluate with the widest of OPENINGS that gives a grasp (`u`: the points in G's axes
    at c_W, _in_g)."""
    # The points in a frame at c_W with G's axes, the pile's and the obstacles', and what
    # does not depend on the opening, once for all the openings (this is the inner loop of
    # the selection: it runs some 30 000 times a call).
    # Only the points in the strip the fingers and the body sweep matter.
    R = R_WG.matrix()
    keep = (np.abs(u[0]) <= GRIPPER.body_half_x + FINGER_CLEARANCE) & (
        np.abs(u[2]) <= GRIPPER.body_half_z + FINGER_CLEARANCE
    )
    u = u.take(np.flatnonzero(keep), axis=1)  # (take: cheaper here than a mask)
    v = np.zeros((3, 0))
    if obstacles_W is not None and obstacles_W.shape[1]:
        v = R.T @ (obstacles_W - c_W[:, None])
        v = v.take(
            np.flatnonzero(
                (np.abs(v[0]) <= GRIPPER.body_half_x + FINGER_CLEARANCE)
                & (np.abs(v[2]) <= GRIPPER.body_half_z + FINGER_CLEARANCE)
            ),
            axis=1,
        )
    if u.shape[1] == 0:
        return None
    strip = _Strip(u, v, R, normals_W, keep)
    for opening in OPENINGS:
        grasp = _evaluate(strip, c_W, R_WG, floor_z, opening, rules)
        if grasp is not None:
            return grasp
    return None


class _Strip:
    """The points of the pile (`u`) and of the obstacles (`v`) in the strip a grasp sweeps,
    in G's axes at its centre, with what _evaluate needs of them at every opening."""

    def __init__(self, u, v, R, normals_W, keep):
        self.x, self.y, self.z = u
        self.ax, self.az = np.abs(self.x), np.abs(self.z)
        self.in_z = self.az <= GRIPPER.finger_half_z + FINGER_CLEARANCE
        self.between_z = self.az <= GRIPPER.finger_half_z
        self.obstacle_x, self.obstacle_y = np.abs(v[0]), v[1]
        self.obstacle_in_z = np.abs(v[2]) <= GRIPPER.finger_half_z + FINGER_CLEARANCE
        self.obstacle_between_z = np.abs(v[2]) <= GRIPPER.finger_half_z
        # Every point of the strip is in the body's way (it is the body's strip).
        self.body_limit = (
            float(min(self.y.min(), v[1].min() if v.shape[1] else np.inf))
            + GRIPPER.finger_length
            - FINGER_CLEARANCE
        )
        self.has_normals = normals_W is not None
        self.R = R  # R_WG's matrix
        self._all_normals, self._keep = normals_W, keep

    @functools.cached_property
    def normals_W(self):
        """The normals of the strip's points (taken when a grasp gets as far as its faces: few
        do)."""
        return self._all_normals[:, self._keep]

    @functools.cached_property
    def n_x(self):
        """|cos| of the angle between each point's normal and G's x."""
        return np.abs(self.R[:, 0] @ self.normals_W)


def _evaluate(
    strip: _Strip,
    c_W,
    R_WG: RotationMatrix,
    floor_z: float,
    opening: float = OPENING,
    rules: GraspRules = STRICT,
) -> CloudGrasp | None:
    """The grasp whose centre line (G's y through x = z = 0) goes through c_W, with the
    rotation R_WG, as deep as the cloud lets it go; None if it holds nothing."""
    R = strip.R
    # The points in a frame at c_W with G's axes: the fingertips at y = s after a descent s.
    x, y = strip.x, strip.y
    half = opening / 2
    between = strip.between_z & (strip.ax < half)
    y_between = y[between]
    if y_between.size == 0:
        return None
    top = float(y_between.min())  # the first point between the fingers
    if top < -rules.top_tolerance:
        # Something between the fingers lies higher than the centre: grasp that instead (a
        # grasp on two objects, one above the other, holds neither).
        return None
    s, down = _descent(strip, c_W, R, floor_z, half, top, rules)
    held = between & (y <= s) & (y >= s - GRIPPER.finger_length)
    hold = s - top
    if hold < MIN_HOLD or np.count_nonzero(held) < MIN_POINTS:
        return None
    x_held = x[held]
    lo, hi = float(x_held.min()), float(x_held.max())
    width = hi - lo
    if width > opening - 2 * WIDTH_MARGIN or width < MIN_WIDTH:
        return None
    centring = abs(lo + hi) / 2
    face_yaw = None
    if _widens(x, y, held, s, hold):
        return None
    square = 1.0
    if strip.has_normals:
        faces = _touched_faces(strip, R, held, lo, hi, top, hold, width, rules)
        if faces is None:
            return None
        square, face_yaw = faces
    p_tip = c_W + R @ np.array([0.0, s, 0.0])
    X_WG = RigidTransform(R_WG, p_tip - R[:, 1] * GRIPPER.fingertip_y)
    height = float(c_W[2] + R[2, 1] * top)  # of the first point between the fingers
    score = (
        SCORE_HEIGHT * (height - floor_z)
        + SCORE_HOLD * min(hold, GRASP_DEPTH)
        - SCORE_CENTRING * centring
        + SCORE_SQUARE * square
        - SCORE_WIDTH * width
        + SCORE_UPRIGHT * down
    )
    return CloudGrasp(
        X_WG,
        float(score),
        width,
        float(hold),
        "",
        float(opening),
        face_yaw,
        square,
        centring=float(centring),
    )


def _descent(strip: _Strip, c_W, R, floor_z: float, half: float, top: float, rules: GraspRules):
    """(s, down): how far the open fingers go down (the nearest limit), how much y_W points down."""
    y = strip.y
    limits = [top + GRASP_DEPTH, strip.body_limit]
    # The fingers may push into a neighbour by FINGER_PUSH (it gives way), never into a
    # wall (nor into one between them).
    pile = (
        strip.in_z
        & (strip.ax >= half - 1e-9)
        & (strip.ax <= half + GRIPPER.finger_thickness + FINGER_CLEARANCE)
    )
    y_pile = y[pile]
    if y_pile.size:
        limits.append(float(y_pile.min()) - FINGER_CLEARANCE + rules.finger_push)
    ox = strip.obstacle_x
    walls = (
        strip.obstacle_in_z
        & (ox >= half - 1e-9)
        & (ox <= half + GRIPPER.finger_thickness + FINGER_CLEARANCE)
    ) | (strip.obstacle_between_z & (ox < half))
    y_walls = strip.obstacle_y[walls]
    if y_walls.size:
        limits.append(float(y_walls.min()) - FINGER_CLEARANCE)
    # The floor: the lower fingertip corner stays FLOOR_CLEARANCE above it.
    y_W = R[:, 1]
    down = -y_W[2]
    corner = GRIPPER.finger_half_z * abs(R[2, 2]) + (half + GRIPPER.finger_thickness) * abs(R[2, 0])
    limits.append((c_W[2] - floor_z - FLOOR_CLEARANCE - corner) / max(down, 1e-6))
    s = min(limits)
    return s, down


def _widens(x, y, held, s: float, hold: float) -> bool:
    """Whether what is `held` widens towards the fingertips by more than WIDENING."""
    near_tips = held & (y > s - hold / NEAR_TIPS)
    if (
        np.count_nonzero(near_tips) >= MIN_TIP_POINTS
        and np.count_nonzero(held & ~near_tips) >= MIN_TIP_POINTS
    ):

        def extent(mask):
            return float(np.max(x[mask]) - np.min(x[mask]))

        if extent(near_tips) > extent(held & ~near_tips) + WIDENING:
            return True
    return False


def _touched_faces(
    strip: _Strip, R, held, lo, hi, top, hold, width, rules: GraspRules
) -> tuple[float, float | None] | None:
    """_evaluate's test of the faces the pads press on, by the points' normals: (how square
    to x the less square of the two is, the yaw that closes square to them or None), or None
    if the grasp is refused (a pad on an edge, or not past the widest part of a face that is
    not seen flat). `held`: the mask of the points between the pads, from `lo` to `hi` along
    x; `top`: the first of them along the approach; `hold`: how deep the pads hold."""
    x, y, zz, normals_W = strip.x, strip.y, strip.z, strip.normals_W
    face_yaw = None
    n_x = strip.n_x
    touched = [held & (x <= lo + CONTACT_BAND), held & (x >= hi - CONTACT_BAND)]
    for t in touched:
        # A face against the pad, not an edge or a corner at the pad's rim.
        if np.ptp(zz[t]) < CONTACT_SPREAD:
            return None
    # How square to x, and whether seen flat down the pads, each face the pads press on.
    squares, flat = [], []
    for t, outward in zip(touched, (-1.0, 1.0), strict=False):
        # The faces that look sideways (within 30 degrees of level), not the rim of a top
        # face that lies within CONTACT_BAND of the edge (on a thin box lying flat, most
        # of the band), whose normals, fit over the edge, lean up.
        sideways = t & (np.abs(normals_W[2]) < SIDEWAYS)
        # The face is not seen (the cameras look down past it) if that leaves too few:
        # then it is square if the flat top of what is held runs out to a straight edge
        # square to x (not the top of a lower neighbour, which the pad would squeeze in
        # too), and otherwise judged on all the points there (a can's rounded top).
        seen = np.count_nonzero(sideways & (n_x >= SEEN_SQUARE)) >= MIN_FACE_POINTS
        rim = None
        if not seen and np.max(y[t]) - top <= CONTACT_BAND:
            rim = _rim_squareness(x[t], zz[t], np.abs(normals_W[2][t]), outward)
        if rim is not None:
            squares.append(rim)
            flat.append(True)
        else:
            face = sideways if seen else t
            squares.append(float(np.mean(n_x[face])))
            flat.append(np.ptp(y[face]) >= FLAT_RUN * hold)
    # Not refused here when low: bin_grasp_candidates turns the grasp square first.
    square = min(squares)
    # The turn about the vertical that brings x square to the faces touched: the median
    # level angle of their normals from x, among the larger group of one sign (at a
    # corner two faces are touched, at opposite angles: the one more seen wins).
    n_t = normals_W[:, touched[0] | touched[1]]
    x_W = np.array([R[0, 0], R[1, 0], 0.0])
    x_W /= max(np.linalg.norm(x_W), 1e-9)
    across = np.cross([0.0, 0.0, 1.0], x_W)
    a, b = x_W @ n_t, across @ n_t
    level = np.hypot(a, b) > LEVEL  # steeper than 30 deg: normals within 60 of level
    if np.any(level):
        phi = np.arctan2(b * np.sign(a), np.abs(a))[level]
        side = phi[phi >= 0] if np.count_nonzero(phi >= 0) >= phi.size / 2 else phi[phi < 0]
        face_yaw = float(np.arctan2(x_W[1], x_W[0]) + np.median(side))
    # Past the widest part (a can's middle, which the cameras above do not see), unless
    # both faces are seen flat and square down the pads' length (or are a flat top's
    # square edges).
    faces = square >= FLAT_FACE and all(flat)
    if hold < min(rules.past_widest * width, GRASP_DEPTH) and not faces:
        return None
    return square, face_yaw


def _rim_squareness(x, z, n_up, outward: float) -> float | None:
    """How square to G's x (the cosine of its angle) the edge is that the points `x`, `z`
    (G's axes; `n_up`: |n_z| of their normals) end at on the side `outward` (+1 or -1): the
    outermost point of each column RIM_COLUMN wide across the pads, fit by a line. None if
    they are no flat top's rim: not all of them look up (FLAT_FACE; the rounded top of a can
    lying on its side looks less up), or they are too few."""
    if x.size < 3 or np.min(n_up) < FLAT_FACE:
        return None
    columns = np.floor(z / RIM_COLUMN)
    zs, xs = [], []
    for k in np.unique(columns):
        m = columns == k
        zs.append(float(np.mean(z[m])))
        xs.append(float(np.max(outward * x[m])))
    if len(zs) < 3:
        return None
    slope = np.polyfit(zs, xs, 1)[0]
    return float(1.0 / np.hypot(1.0, slope))


__all__ = [
    "ANTIPODAL_MIN",
    "CloudGrasp",
    "FLOOR_CLEARANCE",
    "GRASP_DEPTH",
    "GraspRules",
    "MIN_HOLD",
    "MIN_POINTS",
    "OPENING",
    "OPENINGS",
    "RELAXED",
    "STRICT",
    "bin_grasp_candidates",
    "grasp_rotation",
    "outside_boxes",
]


def outside_boxes(p_W: np.ndarray, boxes, margin: float = 0.0) -> np.ndarray:
    """A mask of the points `p_W` (3 x N) that are outside every box (X_WB, half sizes),
    each box grown by `margin` (m): to crop a bin's walls and floor out of a cloud."""
    p_W = np.asarray(p_W, dtype=float)
    keep = np.ones(p_W.shape[1], dtype=bool)
    for X_WB, half in boxes:
        p_B = X_WB.inverse().multiply(p_W)
        inside = np.all(np.abs(p_B) <= (np.asarray(half, dtype=float) + margin)[:, None], axis=0)
        keep &= ~inside
    return keep
