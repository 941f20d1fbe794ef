"""Grasp candidates for Pick: side grasps of an object standing upright (the kind that can go
onto a shelf) and grasps from above of an object at any orientation (as in clutter), each an
X_WG with a label, best first.

Notation (monogram): W world, G the WSG's `body` frame (+x finger travel, +y approach, +z finger
width), O the object's body frame.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from manipulation.models import YCB_OBJECTS
from manipulation.planning import ik
from manipulation.planning.geometry import Z_W, object_extent, object_up_axis, unit
from manipulation.planning.motion import MOTION
from manipulation.station import GRIPPER


@dataclasses.dataclass(frozen=True)
class GraspParams:
    """Where the grasp generators put the gripper on an object."""

    side_tilts_deg: tuple = (45.0, 35.0, 55.0)  # deg: a side approach pitched down, in order
    grip_height: float = 0.02  # m above the object's centre where a side grasp holds it
    grip_top_margin: float = 0.03  # m: a side grasp holds at least this far below the top
    min_reach: float = 0.01  # m of finger past the palm's offset, at least
    yaw_step_deg: float = 30.0  # deg between the approach directions tried round an object
    down_tilts_deg: tuple = (0.0, 20.0, 40.0)  # deg from vertical, leaning away from the robot
    margin: float = ik.GRASP_MARGIN  # m between each open finger and the object, from above
    tip_clearance: float = 0.02  # m: fingertips over the lowest point of the object
    min_hold: float = 0.015  # m of the object between the fingers along the approach
    square_deg: float = 20.0  # deg: fingers this close to a face's normal meet it squarely
    min_level: float = 0.2  # an axis with a shorter level part gives no closing
    yaw_bin_deg: int = 5  # deg: closing directions in one bin are one
    shift_margin: float = 0.005  # m: a shifted grasp's fingers stay this far inside the end
    incline_deg: tuple = (10.0, 70.0)  # deg from level: a box axis a closing is inclined along
    max_lean_deg: float = 70.0  # deg from vertical: the most an inclined closing's approach leans


GRASPS = GraspParams()  # the defaults


def _rotation(x_W, y_W) -> RotationMatrix:
    x_W, y_W = unit(x_W), unit(y_W)
    return RotationMatrix(np.column_stack([x_W, y_W, np.cross(x_W, y_W)]))


def _radial(p_WO) -> np.ndarray:
    """The level direction from the robot's base to p_WO (+x for a point over the base)."""
    return unit(p_WO[:2]) if np.linalg.norm(p_WO[:2]) > 1e-6 else np.array([1.0, 0.0])


def _side_approaches(info, dims, R_WO, k, radial_angle, yaw_step_deg):
    """(horizontal approach d, closing x, yaw relative to the robot's line) of side grasps: a
    round object's every `yaw_step_deg`, a box's along either horizontal axis with the other
    narrow enough for the gripper."""
    approaches = []
    if info["shape"] == "cylinder" and k == 1:
        if dims[0] <= ik.MAX_GRASP_WIDTH:
            for yaw in np.radians(np.arange(0.0, 360.0, yaw_step_deg)):
                d = np.array([np.cos(radial_angle + yaw), np.sin(radial_angle + yaw), 0.0])
                approaches.append((d, np.cross(Z_W, d), yaw))
        return approaches
    horizontal = [i for i in range(3) if i != k]
    for m in horizontal:
        c = horizontal[0] if m == horizontal[1] else horizontal[1]
        if dims[c] > ik.MAX_GRASP_WIDTH:
            continue
        for sign in (1.0, -1.0):
            a = sign * R_WO.col(m)
            d = np.array([a[0], a[1], 0.0])
            if np.linalg.norm(d) < 1e-6:
                continue
            d = unit(d)
            yaw = np.arctan2(d[1], d[0]) - radial_angle
            approaches.append((d, np.cross(Z_W, d), yaw))
    return approaches


def side_grasp_candidates(
    model: str,
    X_WO: RigidTransform,
    support_z: float | None = None,
    tilts=None,
    yaw_step_deg: float | None = None,
    params: GraspParams = GRASPS,
):
    """Side grasps of object `model` standing at X_WO: G approaching horizontally-ish (pitched
    down by a tilt, rad; default `side_tilts_deg`), fingers closing level across the object,
    palm ik.PALM_CLEARANCE short of it, holding it `grip_height` above its centre. The held
    object stays upright whatever the approach's direction, so a shelf can be entered from its
    front with any of them.

    A round object may be approached from any direction (every `yaw_step_deg`), a box along
    either horizontal axis with the other narrow enough for the gripper. Ordered best first:
    by tilt, then from the side of the line from the robot (the arm's wrist then has room;
    straight from the robot the elbow runs out of range), then from beyond, then from in front.
    Returns [(X_WG, label)]."""
    tilts = np.radians(params.side_tilts_deg) if tilts is None else tilts
    yaw_step_deg = params.yaw_step_deg if yaw_step_deg is None else yaw_step_deg
    info = YCB_OBJECTS[model]
    dims = np.asarray(info["dims"], dtype=float)
    R_WO = X_WO.rotation()
    p_WO = X_WO.translation()
    k = object_up_axis(X_WO)
    height = dims[k]
    support_z = p_WO[2] - height / 2 if support_z is None else support_z
    radial = _radial(p_WO)
    radial_angle = np.arctan2(radial[1], radial[0])
    approaches = _side_approaches(info, dims, R_WO, k, radial_angle, yaw_step_deg)

    def preference(yaw):
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        return abs(abs(yaw) - np.pi / 2), abs(yaw) < np.pi / 2  # sideways, then beyond

    candidates = []
    grip = min(params.grip_height, max(0.0, height / 2 - params.grip_top_margin))
    for tilt in tilts:
        for d, x_G, yaw in sorted(approaches, key=lambda a: preference(a[2])):
            y_G = np.cos(tilt) * d - np.sin(tilt) * Z_W
            p_grip = p_WO + grip * Z_W
            # Back the palm off the object's near side along the approach.
            reach = object_extent(model, R_WO, y_G) / 2 - grip * np.sin(tilt)
            offset = GRIPPER.palm_face_y + ik.PALM_CLEARANCE + reach
            if GRIPPER.fingertip_y - offset < params.min_reach:
                continue  # the fingers would not reach the grip point
            p_WG = p_grip - offset * y_G
            tip_z = (p_WG + GRIPPER.fingertip_y * y_G)[2] - GRIPPER.finger_half_z
            if tip_z < support_z + ik.SUPPORT_CLEARANCE:
                continue  # the fingertips would scrape the support
            for sign in (1.0, -1.0):
                X_WG = RigidTransform(_rotation(sign * x_G, y_G), p_WG)
                label = (
                    f"side grasp, tilt {np.degrees(tilt):.0f} deg, approach "
                    f"{np.degrees(yaw) % 360:.0f} deg from the robot's line, "
                    f"{'up' if sign > 0 else 'down'}"
                )
                candidates.append((X_WG, label))
    return candidates


def _closings(model, R_WO, opening, margin, yaw_step_deg, params):
    """The level closing directions x of a grasp from above where the object leaves `margin`
    to each finger open to `opening`, one per `yaw_bin_deg`, best first (see
    down_grasp_candidates): [(yaw bin, skew, width rounded, x, width)]."""
    round_ = YCB_OBJECTS[model]["shape"] == "cylinder"
    directions = []
    for i in range(3):
        a = R_WO.col(i)
        level = np.array([a[0], a[1], 0.0])
        if np.linalg.norm(level) > params.min_level:
            level = unit(level)
            directions += [level, np.cross(Z_W, level)]
    for yaw in np.radians(np.arange(0.0, 180.0, yaw_step_deg)):
        directions.append(np.array([np.cos(yaw), np.sin(yaw), 0.0]))

    def square(x):
        """Whether fingers closing along x meet the object squarely."""
        x_O = np.abs(R_WO.inverse() @ x)
        if round_:
            return x_O[1] < np.sin(np.radians(params.square_deg))  # across the can's axis (y)
        return np.max(x_O) > np.cos(np.radians(params.square_deg))  # along a face's normal

    found = []
    bins = 180 // params.yaw_bin_deg
    for x in directions:
        width = object_extent(model, R_WO, x)
        if width > opening - 2 * margin:
            continue
        # One direction per bin (x and -x are the same closing).
        yaw = round(float(np.degrees(np.arctan2(x[1], x[0])) % 180.0) / params.yaw_bin_deg) % bins
        if any(f[0] == yaw for f in found):
            continue
        found.append((yaw, not square(x), round(width, 3), x, width))
    found.sort(key=lambda f: f[1:3])
    return found


def _inclined_closings(model, R_WO, opening, margin, params):
    """The closing directions of a grasp from above along a box's axis that is inclined (by
    `incline_deg`, from level) and narrow enough for the fingers open to `opening` less
    `margin` each side: a box tilted against its neighbours, whose every level width is too
    wide (a cracker box leaning on the pile), is held across its thickness, the approach
    leaning as much as the axis rises. Narrowest first: [(incline, x, width)]."""
    if YCB_OBJECTS[model]["shape"] == "cylinder":
        return []  # a can always has a level direction across its axis (_closings)
    dims = YCB_OBJECTS[model]["dims"]
    low, high = np.sin(np.radians(params.incline_deg))
    found = []
    for i in range(3):
        x = R_WO.col(i)
        if low <= abs(x[2]) <= high and dims[i] <= opening - 2 * margin:
            found.append((float(np.degrees(np.arcsin(abs(x[2])))), x, float(dims[i])))
    return sorted(found, key=lambda f: f[2])


def down_grasp_candidates(
    model: str,
    X_WO: RigidTransform,
    *,
    opening: float = MOTION.wsg_open,
    tilts_deg=None,
    yaw_step_deg: float | None = None,
    margin: float | None = None,
    shifts=(0.0,),
    params: GraspParams = GRASPS,
):
    """Grasps from above of object `model` at X_WO, whatever its orientation (a tilted object in
    clutter): the fingers closing level along a direction x where the object's width (its
    extent along x) leaves `margin` between it and each finger open to `opening`; G's approach
    (+y) straight down, or leaning by a tilt about x, away from the robot for a positive tilt
    (the wrist then stays nearer the robot: the far side of a bin is beyond the reach of a
    vertical approach), towards it for a negative one; the palm ik.PALM_CLEARANCE short of the
    object along the approach, raised until the fingertips are `tip_clearance` above the
    object's lowest point (what it lies on), while they still hold `min_hold` of it. `shifts`
    (m) move the grasp off the object's centre, level and across x (along the fingers' width),
    where the object is long enough for the fingers to stay on it: past a neighbour or a wall
    at one end. `tilts_deg`, `yaw_step_deg` and `margin` default to `params`'.

    Closing directions: the level projections of the object's axes and the level directions
    across them (a box's faces, a can's side), then every `yaw_step_deg`. Ordered best first:
    by tilt (`tilts_deg`, in order), then those whose fingers meet flat faces or a can's side
    squarely (within `square_deg`), then by width, narrowest first; each with its turn by 180
    degrees about the approach after it; after those of each tilt, the closings along a box's
    inclined axis (`_inclined_closings`): the approach is then the most nearly vertical
    direction across that axis, turned about it by the tilt, and kept while it leans at most
    `max_lean_deg`. Returns [(X_WG, label)]; empty when the object is too wide every way for
    the gripper."""
    tilts_deg = params.down_tilts_deg if tilts_deg is None else tilts_deg
    yaw_step_deg = params.yaw_step_deg if yaw_step_deg is None else yaw_step_deg
    margin = params.margin if margin is None else margin
    R_WO = X_WO.rotation()
    p_WO = X_WO.translation()
    closings = [
        (
            -Z_W,
            x,
            f"{params.yaw_bin_deg * yaw} deg ({1000 * width:.0f} mm{', skew' if skew else ''})",
        )
        for yaw, skew, _, x, width in _closings(model, R_WO, opening, margin, yaw_step_deg, params)
    ]
    # After the level ones, which are the better grasps where they fit; but a level closing
    # across a box that leans steeply spans its whole slant, and near a wall only the closing
    # across its thickness keeps the fingers off the wall.
    inclined = _inclined_closings(model, R_WO, opening, margin, params)
    for incline, x, width in inclined:
        yaw = round(float(np.degrees(np.arctan2(x[1], x[0])) % 180.0))
        label = f"{yaw} deg inclined {incline:.0f} deg ({1000 * width:.0f} mm)"
        closings.append((unit(-Z_W + x[2] * x), x, label))
    bottom = p_WO[2] - object_extent(model, R_WO, Z_W) / 2
    radial = _radial(p_WO)
    candidates = []
    for tilt in np.radians(np.asarray(tilts_deg, dtype=float)):
        for y_0, x, closing in closings:
            across = unit(np.cross(Z_W, x))  # level, across x
            away = across if np.dot(across[:2], radial) >= 0 else -across  # the way it leans
            y_G = np.cos(tilt) * y_0 + np.sin(tilt) * away
            lean = np.degrees(np.arccos(np.clip(-y_G[2], -1.0, 1.0)))
            if lean > params.max_lean_deg + 1e-9:
                continue
            offset = _down_offset(model, R_WO, p_WO, x, y_G, bottom, params)
            if offset is None:
                continue
            room = object_extent(model, R_WO, across) / 2 - GRIPPER.finger_half_z
            for shift in shifts:
                if abs(shift) > max(room - params.shift_margin, 0.0):
                    continue
                p_WG = p_WO - offset * y_G + shift * across
                for sign in (1.0, -1.0):
                    X_WG = RigidTransform(_rotation(sign * x, y_G), p_WG)
                    label = (
                        f"grasp from above, tilt {np.degrees(tilt):.0f} deg, closing at {closing}"
                        + (f", {1000 * shift:+.0f} mm off centre" if shift else "")
                        + (", turned" if sign < 0 else "")
                    )
                    candidates.append((X_WG, label))
    return candidates


def _down_offset(model, R_WO, p_WO, x, y_G, bottom, params) -> float | None:
    """How far back from the object's centre along the approach y_G the gripper's origin is,
    for a grasp from above closing along x: the palm ik.PALM_CLEARANCE short of the object's
    near side, backed off until the fingertips' lowest corner is `tip_clearance` above the
    object's lowest point (`bottom`, m in W); None if the fingers then hold less than
    `min_hold` of it."""
    depth = object_extent(model, R_WO, y_G)
    offset = depth / 2 + ik.PALM_CLEARANCE + GRIPPER.palm_face_y
    tip = p_WO + (GRIPPER.fingertip_y - offset) * y_G
    z_G = np.cross(x, y_G)
    # The lower finger of an inclined closing is lower still, by half the object's width.
    lowest = (
        tip[2] - GRIPPER.finger_half_z * abs(z_G[2]) - object_extent(model, R_WO, x) / 2 * abs(x[2])
    )
    offset += max(0.0, bottom + params.tip_clearance - lowest) / -y_G[2]
    # The fingers (palm_face_y to fingertip_y along y) on the object (offset +- depth / 2).
    held = min(GRIPPER.fingertip_y, offset + depth / 2) - max(
        GRIPPER.palm_face_y, offset - depth / 2
    )
    return None if held < params.min_hold else offset


__all__ = ["GRASPS", "GraspParams", "down_grasp_candidates", "side_grasp_candidates"]
