"""The geometry of integration/clutter_grasp's grasps, judged on a stored cloud of bin1 by the
gripper's box geometry (the station's GRIPPER, in G: x closing, y the approach, the fingers
pointing +y), and the feedback on the grasps that fail a check. Both sides use it: the probe
decides with it whether a selection is worth simulating, the grader scores with it."""

from __future__ import annotations

import numpy as np

from autograder.checks import cm

APPROACH_MIN = 0.5  # cos(60 deg): G's y (the approach) at most 60 degrees from straight down
SWEEP = 0.08  # m: the fingers come down this far along y to the grasp (the pre-grasp's)
BODY_DEPTH = 0.05  # m of the gripper's body behind the palm's face (along -y) that must be clear
SHRINK = 0.001  # m each side the fingers' and body's boxes are shrunk by (the cloud's noise)
MAX_HITS = 2  # points of the cloud or of the walls in the gripper's volume, and it is clear
HOLD_MIN = 0.015  # m below the top of what lies between the pads that they reach
FLOOR_TOLERANCE = 0.002  # m the fingertips may be below the bin's floor (the cloud's noise)
RIM_ABOVE = 0.05  # m above the rim the pads' centre may be (bins.BIN_MARGIN)
SIDEWAYS = 0.5  # |n_z| below it a normal looks sideways (grasp_rules.SIDEWAYS)
ANTIPODAL = 0.6  # mean |cos| of a touched face's sideways normals to G's x (the RELAXED rules)
MIN_FACE = 3  # sideways points that show a face a pad touches
Z_APPROACH = 0.7  # |cos| of G's z to the vertical past which z is taken for the approach
CENTROID_NEAR = 0.02  # m across: a grasp this close to the cloud's centroid is "at" it


def judge(X, p_W, normals_W, walls_W, bin_) -> dict:
    """What the grasp X (4 x 4, X_WG) does on a cloud (`bin_`: {"X_WS", "half", "floor_z",
    "rim_z"}): numbers, by key; "pose" 0 if X is not a pose."""
    from manipulation.perception.grasp_rules import (
        CONTACT_BAND,
        MIN_POINTS,
        OPENING,
        RELAXED,
        WIDTH_MARGIN,
    )
    from manipulation.station import GRIPPER as G

    out = {"pose": 0.0}
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not np.all(np.isfinite(X)):
        return out
    R, p = X[:3, :3], X[:3, 3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-5 or np.linalg.det(R) < 0:
        return out
    out.update(pose=1.0, down=float(-R[2, 1]), z_down=float(-R[2, 2]))
    c = p + R[:, 1] * (G.palm_face_y + G.fingertip_y) / 2  # the pads' centre
    X_WS = np.asarray(bin_["X_WS"], float)
    c_S = X_WS[:3, :3].T @ (c - X_WS[:3, 3])
    half = np.asarray(bin_["half"], float)
    floor_z, rim_z = float(bin_["floor_z"]), float(bin_["rim_z"])
    out["inside"] = float(
        abs(c_S[0]) <= half[0] and abs(c_S[1]) <= half[1] and floor_z < c[2] < rim_z + RIM_ABOVE
    )
    reach = G.max_opening / 2 + G.finger_thickness
    tips = [
        p + R @ np.array([sx * reach, G.fingertip_y, sz * G.finger_half_z])
        for sx in (-1, 1)
        for sz in (-1, 1)
    ]
    out["tip_above_floor"] = float(min(q[2] for q in tips) - floor_z)
    centroid = np.asarray(p_W, float).reshape(3, -1).mean(axis=1)
    out["from_centroid"] = float(np.hypot(*(c[:2] - centroid[:2])))

    def in_g(q):
        return R.T @ (np.asarray(q, float).reshape(3, -1) - p[:, None])

    def gripper(a, push):
        # The open fingers swept down from SWEEP back (their tips may push `push` into what
        # they come down on: a neighbour gives way), and the body behind them.
        x, y, z = np.abs(a[0]), a[1], np.abs(a[2])
        fingers = (
            (x > G.max_opening / 2 + SHRINK)
            & (x < reach - SHRINK)
            & (z < G.finger_half_z - SHRINK)
            & (y > G.palm_face_y - SWEEP)
            & (y < G.fingertip_y - push - SHRINK)
        )
        body = (
            (x < G.body_half_x - SHRINK)
            & (z < G.body_half_z - SHRINK)
            & (y > G.palm_face_y - SWEEP - BODY_DEPTH)
            & (y < G.palm_face_y - SHRINK)
        )
        return int(np.count_nonzero(fingers | body))

    u = in_g(p_W)
    out["cloud_hits"] = float(gripper(u, RELAXED.finger_push))
    out["wall_hits"] = float(gripper(in_g(walls_W), 0.0))
    x, y, z = u
    between = (
        (np.abs(x) < G.max_opening / 2)
        & (np.abs(z) < G.finger_half_z)
        & (y > G.palm_face_y)
        & (y < G.fingertip_y)
    )
    n = int(np.count_nonzero(between))
    out["between"] = float(n)
    out["width"] = float(np.ptp(x[between])) if n else 0.0
    out["hold"] = float(G.fingertip_y - y[between].min()) if n else 0.0
    out["holds"] = float(
        n >= MIN_POINTS and out["width"] <= OPENING - 2 * WIDTH_MARGIN and out["hold"] >= HOLD_MIN
    )
    out["wide"] = float(n >= MIN_POINTS and out["width"] > OPENING - 2 * WIDTH_MARGIN)
    out["antipodal"] = 0.0
    if n >= MIN_POINTS:
        nrm = np.asarray(normals_W, float).reshape(3, -1)
        n_x = np.abs(R[:, 0] @ nrm)
        lo, hi = x[between].min(), x[between].max()
        worst = 1.0
        for touched in (between & (x < lo + CONTACT_BAND), between & (x > hi - CONTACT_BAND)):
            sideways = touched & (np.abs(nrm[2]) < SIDEWAYS)
            if np.count_nonzero(sideways) >= MIN_FACE:
                worst = min(worst, float(n_x[sideways].mean()))
        out["antipodal"] = worst
    return out


def passes(j: dict | None) -> dict:
    """{check: whether the judged grasp `j` (None: no grasp) passes it}."""
    if not j or not j.get("pose"):
        return {k: False for k in ("approach", "in_bin", "clear", "holds", "antipodal")}
    return {
        "approach": j["down"] >= APPROACH_MIN,
        "in_bin": bool(j["inside"]) and j["tip_above_floor"] >= -FLOOR_TOLERANCE,
        "clear": j["cloud_hits"] <= MAX_HITS and j["wall_hits"] <= MAX_HITS,
        "holds": bool(j["holds"]),
        "antipodal": bool(j["holds"]) and j["antipodal"] >= ANTIPODAL,
    }


def hopeless(j: dict | None) -> str:
    """Why the judged grasp `j` can hold nothing in the simulation, or ''."""
    if not j:
        return "no grasp"
    if not j.get("pose"):
        return "not a pose"
    if j["down"] < APPROACH_MIN:
        return "not from above"
    from manipulation.perception.grasp_rules import MIN_POINTS

    if j["between"] < MIN_POINTS:
        return "nothing between the pads"
    return ""


def bin_of(inputs) -> dict:
    return {k: inputs[f"bin/{k}"] for k in ("X_WS", "half", "floor_z", "rim_z")}


def cloud_of(inputs, k):
    """(p_W, normals_W, walls_W) of stored cloud k, float64."""
    return tuple(
        np.array(inputs[f"cloud/{k}/{n}"], dtype=np.float64)
        for n in ("p_W", "normals_W", "walls_W")
    )


def geometry_results(exercise, judged, reference) -> list:
    """The exercise's checks approach, in_bin, clear, holds and antipodal of the judged grasps
    (None: no grasp), one a cloud: a cloud counts where the course's grasp (`reference`, judged)
    passes (approach and in_bin: every cloud)."""
    n_clouds = len(judged)
    mine = [passes(j) for j in judged]
    course = [passes(j) for j in reference]
    results = []
    centroid = sum(
        1 for j in judged if j and j.get("pose") and j["from_centroid"] <= CENTROID_NEAR
    ) >= max(1, n_clouds // 2)
    for name in ("approach", "in_bin", "clear", "holds", "antipodal"):
        counted = [k for k in range(n_clouds) if name in ("approach", "in_bin") or course[k][name]]
        good = [k for k in counted if mine[k][name]]
        fraction = len(good) / len(counted) if counted else 1.0
        if fraction >= 1.0:
            results.append(exercise.result(name, 1.0, f"on all {len(counted)} clouds"))
            continue
        bad = [k for k in counted if not mine[k][name]]
        lines = [f"{len(good)} of {len(counted)} clouds pass"]
        if centroid and name in ("clear", "holds", "antipodal"):
            lines.append(
                "Likely mistake: the grasp is at the cloud's centroid, whatever lies there "
                "(inside the pile, or in empty space): choose it from the points, on the top "
                "of something that fits between the fingers"
            )
        lines += why(name, [judged[k] for k in bad])
        results.append(exercise.result(name, fraction, "\n".join(lines)))
    return results


def why(name, bad) -> list[str]:
    """Feedback for the grasps `bad` (judged, or None) failing check `name`."""
    from manipulation.perception.grasp_rules import OPENING, WIDTH_MARGIN

    lines = []
    none = sum(j is None for j in bad)
    if none:
        lines.append(f"{none} cloud(s): no grasp (None), though objects lie in bin1")
    bad = [j for j in bad if j is not None]
    if not bad:
        return lines
    if any(not j.get("pose") for j in bad):
        lines.append("a grasp that is not a rigid transform (a rotation of determinant +1)")
        bad = [j for j in bad if j.get("pose")]
        if not bad:
            return lines
    if name == "approach":
        if any(abs(j["z_down"]) >= Z_APPROACH for j in bad):
            lines.append(
                "Likely mistake: the approach is along G's z: in G, x is the closing axis and y "
                "the approach (the fingers point +y); make y point down"
            )
        elif any(j["down"] <= -APPROACH_MIN for j in bad):
            lines.append(
                "Likely mistake: the grasp comes from below: G's y (the approach, the fingers "
                "point +y) must point down, into the bin"
            )
        else:
            lines.append(
                "the approach (G's y) is more than 60 degrees from straight down: the arm comes "
                "in from above"
            )
    elif name == "in_bin":
        if any(not j["inside"] for j in bad):
            lines.append("the pads' centre is outside bin1 (or above its rim): grasp inside it")
        if any(j["tip_above_floor"] < -FLOOR_TOLERANCE for j in bad):
            worst = min(j["tip_above_floor"] for j in bad)
            lines.append(
                f"the fingertips go {cm(-worst)} below the bin's floor (floor_z): stop them "
                "above it"
            )
    elif name == "clear":
        walls = [j for j in bad if j["wall_hits"] > MAX_HITS]
        pile = [j for j in bad if j["cloud_hits"] > MAX_HITS]
        if walls:
            lines.append(
                "Likely mistake: the bin's walls are ignored: the gripper comes down on "
                f"walls_W ({int(max(j['wall_hits'] for j in walls))} of its points in the "
                "fingers' or the body's volume); check the gripper's volume against the walls' "
                "points too"
            )
        if pile and any(j["width"] > OPENING - 2 * WIDTH_MARGIN - 0.01 for j in pile):
            lines.append(
                "Likely mistake: the object is wider than the opening: a finger comes down on "
                "it; check the width of what lies between the pads (along x) against the "
                "opening"
            )
        elif pile:
            lines.append(
                "a finger or the gripper's body comes down on the pile: check the fingers' "
                "volume, swept down along the approach, against the cloud"
            )
    elif name == "holds":
        empty = [j for j in bad if j["between"] < 12]
        wide = [j for j in bad if j["wide"]]
        shallow = [j for j in bad if j not in empty and j not in wide]
        if empty:
            lines.append(
                "nothing (fewer than 12 points) lies between the pads: the grasp is in empty "
                "space; the pads span 2 cm across (G's z), the fingers close along x"
            )
        if wide:
            lines.append(
                "Likely mistake: what lies between the pads is wider than the opening "
                f"({cm(max(j['width'] for j in wide))} across, the opening "
                f"{cm(OPENING)} less {cm(2 * WIDTH_MARGIN)} of margin): check its width"
            )
        if shallow:
            lines.append(
                f"the pads reach less than {cm(HOLD_MIN)} below the top of what they hold: go "
                "deeper"
            )
    elif name == "antipodal":
        lines.append(
            "where the pads touch, the faces are slanted to the closing axis (G's x): the "
            "object turns out of the grip; close square to them (turn the grasp about the "
            "approach)"
        )
    return lines
