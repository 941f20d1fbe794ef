"""Grasp poses from object poses (thesis 5.1, PickDrake): the gripper poses X_WG that grasp an
object at X_WO (`grasp_candidates`, whose docstring states the grasp rule, best first), and the
pregrasp and lift poses around a grasp, which `ik.SolvePickIK` solves for in turn.

G is the WSG's `body` frame: +x finger travel, +y approach (palm to fingertips), +z finger width
(docs/facts.md 2d).
"""

from __future__ import annotations

import difflib

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from manipulation.models import YCB_OBJECTS
from manipulation.station import GRIPPER

# --- The arm's geometry (the gripper's is station.gripper.GRIPPER, read from its model) ---
WRIST_RADIUS = 0.052  # half the iiwa link 7 collision box's width (0.10385 m)

# --- The grasp rule's margins (m) ---
GRASP_MARGIN = 0.005  # between each open finger and the object
MAX_GRASP_WIDTH = GRIPPER.max_opening - 2 * GRASP_MARGIN
PALM_CLEARANCE = 0.009  # palm to the object's near face (the 6.881 soup-can grasp)
SUPPORT_CLEARANCE = 0.010  # gripper to the surface the object stands on
PAST_CENTRE = 0.010  # how far past the object's centre a top grasp's fingertips reach


def _check_object_name(model_name: str):
    if model_name not in YCB_OBJECTS:
        close = difflib.get_close_matches(str(model_name), list(YCB_OBJECTS), n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise ValueError(
            f"unknown object '{model_name}'; {hint}the objects are {sorted(YCB_OBJECTS)}"
        )


def _unit(v):
    return v / np.linalg.norm(v)


def _pose(x_G, y_G, p_WG) -> RigidTransform:
    """X_WG from G's x (finger travel) and y (approach) axes in W."""
    x_G, y_G = _unit(x_G), _unit(y_G)
    return RigidTransform(RotationMatrix(np.column_stack([x_G, y_G, np.cross(x_G, y_G)])), p_WG)


def _mirror_pair(x_G, y_G, p_WG, prefer_z):
    """The grasp and its 180-degree turn about the approach, the one whose z points along
    `prefer_z` first (a fixed order keeps SolvePickIK deterministic)."""
    first = x_G if np.dot(np.cross(x_G, y_G), prefer_z) >= 0 else -x_G
    return [_pose(first, y_G, p_WG), _pose(-first, y_G, p_WG)]


def grasp_candidates(model_name: str, X_WO: RigidTransform) -> list[RigidTransform]:
    """Every gripper pose X_WG that the grasp rule allows for object `model_name` (a YCB name,
    e.g. '005_tomato_soup_can') at pose X_WO, best first. Raises ValueError for an unknown
    object, or one too wide for the gripper every way.

    The rule. Let u be the object axis closest to world up (the object rests on that face), h its
    size along u, and "fits" mean at most 0.10 m (the 0.11 m opening less 5 mm per finger).

    * Top grasp: approach along -u, fingers closing across the narrowest horizontal side that
      fits (an upright can: across the line from the robot, like a person reaching forward),
      palm 9 mm above the top, so the fingers hold the top 73 mm of the object; for a low
      object, the fingertips stop 1 cm above its support instead.
    * Side grasp: approach horizontally along the object's horizontal axis closest to the line
      from the robot (so a shelf is entered from its open front), fingers closing across the
      other horizontal side if it fits, palm 9 mm short of the near face, fingers at the
      object's centre height, raised until the iiwa's wrist (link 7, just behind the gripper)
      clears the support by 1 cm. Offered only while the fingers' full width is still on the
      object (h >= 0.072 m); a lower object is too low to be grasped from the side.
    * Order: top grasps first, unless the object is too tall for one to hold it well (with the
      palm above the top, the fingertips would not reach 1 cm past its centre: h > 0.126 m: the
      mustard bottle, and the cracker and sugar boxes standing up); then side grasps first.
    * A parallel gripper grasps equally well turned 180 degrees about its approach, so each
      grasp comes as a mirror pair, one after the other.
    """
    _check_object_name(model_name)
    info = YCB_OBJECTS[model_name]
    dims = np.asarray(info["dims"], dtype=float)
    R_WO = X_WO.rotation().matrix()
    p_WO = X_WO.translation()

    # The object axis closest to vertical, signed to point up; the object rests on that face.
    k = int(np.argmax(np.abs(R_WO[2, :])))
    u_W = R_WO[:, k] * np.sign(R_WO[2, k])
    h = dims[k]
    horizontal = [i for i in range(3) if i != k]
    # Horizontal direction from the robot (its base is the world origin) to the object.
    radial = p_WO - np.dot(p_WO, u_W) * u_W
    radial = _unit(radial) if np.linalg.norm(radial) > 1e-6 else _unit(np.cross(u_W, [0, 1, 0]))
    # An upright can is round in the horizontal plane: any closing direction is across it.
    round_about_u = info["shape"] == "cylinder" and k == 1

    top, side = [], []
    # Top grasp: approach down the object's up axis, palm just above the top; the fingers hold
    # the upper finger length less PALM_CLEARANCE (73 mm) of the object, and stop
    # SUPPORT_CLEARANCE above what it stands on.
    y_G = -u_W
    centre_y = max(
        GRIPPER.palm_face_y + h / 2 + PALM_CLEARANCE,
        GRIPPER.fingertip_y + SUPPORT_CLEARANCE - h / 2,
    )
    p_WG = p_WO - centre_y * y_G
    if round_about_u:
        closings = [np.cross(u_W, radial)] if dims[0] <= MAX_GRASP_WIDTH else []
    else:
        fits = [i for i in horizontal if dims[i] <= MAX_GRASP_WIDTH]
        # Narrowest first; between equal sides, the one across the line from the robot.
        fits.sort(key=lambda i: (round(dims[i], 3), abs(np.dot(R_WO[:, i], radial))))
        closings = [R_WO[:, i] for i in fits]
    for x_G in closings:
        # z towards the robot, as in the station's own soup-can grasp test.
        top += _mirror_pair(x_G, y_G, p_WG, prefer_z=-radial)

    # Side grasp: approach horizontally at the object's centre height, raised until the iiwa's
    # wrist (link 7, just behind the gripper) clears the support by SUPPORT_CLEARANCE; offered
    # only while the fingers' full width is still on the object.
    lift = max(0.0, WRIST_RADIUS + SUPPORT_CLEARANCE - h / 2)
    if lift + GRIPPER.finger_half_z <= h / 2:
        sides = []
        if round_about_u:
            if dims[0] <= MAX_GRASP_WIDTH:
                sides.append((radial, np.cross(u_W, radial), dims[0] / 2))
        else:
            for m in horizontal:  # m: the approach axis; c: the closing axis
                c = horizontal[0] if m == horizontal[1] else horizontal[1]
                if dims[c] <= MAX_GRASP_WIDTH:
                    a = R_WO[:, m] * (1.0 if np.dot(R_WO[:, m], radial) >= 0 else -1.0)
                    sides.append((a, R_WO[:, c], dims[m] / 2))
            # Most nearly along the line from the robot first.
            sides.sort(key=lambda s: -np.dot(s[0], radial))
        for y_G, x_G, depth in sides:
            centre_y = GRIPPER.palm_face_y + depth + PALM_CLEARANCE
            p_WG = p_WO + lift * u_W - centre_y * y_G
            side += _mirror_pair(x_G, y_G, p_WG, prefer_z=u_W)

    # A top grasp whose fingertips do not reach past the centre holds a tall object by its top:
    # possible, but a side grasp is better when there is one.
    tall = GRIPPER.palm_face_y + h / 2 + PALM_CLEARANCE > GRIPPER.fingertip_y - PAST_CENTRE
    candidates = side + top if tall else top + side
    if not candidates:
        raise ValueError(
            f"no grasp for {model_name} resting on its {'xyz'[k]} axis: every horizontal side "
            f"({', '.join(f'{dims[i]:.3f}' for i in horizontal)} m) is wider than the "
            f"{MAX_GRASP_WIDTH:.2f} m the WSG can close around"
        )
    return candidates


def grasp_pose_for_object(model_name: str, X_WO: RigidTransform) -> RigidTransform:
    """The gripper pose X_WG that grasps object `model_name` at X_WO: the first of
    `grasp_candidates` (see the rule there)."""
    return grasp_candidates(model_name, X_WO)[0]


def pregrasp_pose(X_WG: RigidTransform, distance: float = 0.10) -> RigidTransform:
    """X_WG backed off by `distance` along -approach (G's -y), from where the gripper moves
    straight in."""
    return X_WG @ RigidTransform([0.0, -distance, 0.0])


def lift_pose(X_WG: RigidTransform, height: float = 0.15) -> RigidTransform:
    """X_WG raised by `height` along world +z, orientation unchanged."""
    return RigidTransform(X_WG.rotation(), X_WG.translation() + [0.0, 0.0, height])
