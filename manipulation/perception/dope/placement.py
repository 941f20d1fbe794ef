"""Where the objects of the randomised DOPE scenes (`scenes.py`) rest, and how they lie.

The cabinet setup's support surfaces (the table's free top, the cabinet's floor and shelves)
and the clutter setup's bin floors are read from the welded models' geometry, so they follow
the setup's files. An object resting on a surface stands on a face of its bounding box
(`_resting_rotation`); one dropped into a bin lies on a face, half the time tilted
(`_dropped_rotation`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import Box, Role
from pydrake.math import RotationMatrix

# The inside of a bin's floor in its frame (bin.sdf: walls 5 cm thick at x = +-0.22 and
# y = +-0.29, the slope in front from x = 0.13 on, the floor's top at z = 0.015), and the
# share of the objects dropped into each bin (the clutter lies in bin1).
_BIN_FLOOR = dict(x=(-0.195, 0.13), y=(-0.265, 0.265), z=0.015)
_BIN_WEIGHTS = {"bin1": 0.8, "bin2": 0.2}
# Where the objects rest in the cabinet setup (`_support_surfaces`): the table's free top from
# TABLE_X_FROM (m, in x) to the cabinet, SURFACE_INSET (m) inside the cabinet's walls and
# TABLE_INSET inside the table's sides, 1 m clear above the table; TABLE_WEIGHT of the objects
# on the table and CABINET_WEIGHT on the cabinet's three levels.
TABLE_X_FROM = 0.25
SURFACE_INSET = 0.01
TABLE_INSET = 0.03
TABLE_CLEARANCE = 1.0
TABLE_WEIGHT = 0.45
CABINET_WEIGHT = 0.55
BIN_CLEARANCE = 0.3  # m free above a bin's floor
# Dropped into a bin, an object lies tilted (on another, against a wall) with probability
# P_TILTED, by up to MAX_TILT_DEG.
P_TILTED = 0.5
MAX_TILT_DEG = 35


# Rotations that put each axis of an object down (-z of the world): object axis -> R_WO.
_DOWN = {
    ("y", 1): RotationMatrix.MakeXRotation(-np.pi / 2),
    ("y", -1): RotationMatrix.MakeXRotation(np.pi / 2),
    ("z", 1): RotationMatrix.MakeXRotation(np.pi),
    ("z", -1): RotationMatrix(),
    ("x", 1): RotationMatrix.MakeYRotation(np.pi / 2),
    ("x", -1): RotationMatrix.MakeYRotation(-np.pi / 2),
}
_AXIS = {"x": 0, "y": 1, "z": 2}


def _resting_rotation(rng, dims) -> tuple[RotationMatrix, float, float]:
    """A resting orientation on a horizontal surface (one face of the bounding box down,
    upright, +y down, most often), with a random yaw. Returns (R_WO, half height, footprint
    radius)."""
    dims = np.asarray(dims)
    keys = list(_DOWN)
    # Upright (+y, the object's bottom, down) half the time, as objects mostly stand in the
    # station; otherwise likelier on a large face.
    area = np.array([np.prod(np.delete(dims, _AXIS[a])) for a, _ in keys])
    weight = area / area.sum() * np.array([0.0 if k == ("y", 1) else 1.0 for k in keys])
    weight = 0.5 * weight / weight.sum() + 0.5 * np.array([k == ("y", 1) for k in keys])
    axis, sign = keys[rng.choice(len(keys), p=weight / weight.sum())]
    R = RotationMatrix.MakeZRotation(rng.uniform(-np.pi, np.pi)).multiply(_DOWN[(axis, sign)])
    horizontal = np.delete(dims, _AXIS[axis])
    return R, dims[_AXIS[axis]] / 2, 0.5 * float(np.hypot(*horizontal))


@dataclasses.dataclass
class _Surface:
    """A horizontal rectangle things rest on: x, y ranges in the world and its height z;
    `clearance` is the free height above it."""

    name: str
    x: tuple
    y: tuple
    z: float
    clearance: float
    weight: float


def _support_surfaces(plant, scene_graph, context) -> list[_Surface]:
    """The table's free top in front of the robot and the cabinet's floor and two shelves,
    read from the welded models' geometry (so they follow the setup's files)."""
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    boxes = {}
    for gid in inspector.GetAllGeometryIds(Role.kPerception):
        name = inspector.GetName(gid)
        if name.startswith(("cabinet::", "table::")) and isinstance(inspector.GetShape(gid), Box):
            shape = inspector.GetShape(gid)
            X_WG = query.GetPoseInWorld(gid)
            corners = np.array(
                [
                    [sx * shape.width(), sy * shape.depth(), sz * shape.height()]
                    for sx in (-0.5, 0.5)
                    for sy in (-0.5, 0.5)
                    for sz in (-0.5, 0.5)
                ]
            )
            p_W = (X_WG.rotation().matrix() @ corners.T).T + X_WG.translation()
            boxes.setdefault(name, []).append((p_W.min(0), p_W.max(0)))
    lo_t, hi_t = boxes["table::tabletop"][0]
    lo_b, hi_b = boxes["cabinet::bottom"][0]
    walls = [b for key in ("cabinet::left_wall", "cabinet::right_wall") for b in boxes[key]]
    y_in = (min(b[1][1] for b in walls), max(b[0][1] for b in walls))
    y_in = (min(y_in), max(y_in))
    x_cab = (lo_b[0], hi_b[0])
    levels = [
        ("cabinet_floor", boxes["cabinet::bottom"][0]),
        ("cabinet_lower_shelf", boxes["cabinet::shelf_lower"][0]),
        ("cabinet_upper_shelf", boxes["cabinet::shelf_upper"][0]),
    ]
    ceilings = [
        boxes["cabinet::shelf_lower"][0][0][2],
        boxes["cabinet::shelf_upper"][0][0][2],
        boxes["cabinet::top"][0][0][2],
    ]
    surfaces = [
        _Surface(
            "table",
            (TABLE_X_FROM, x_cab[0] - SURFACE_INSET),
            (lo_t[1] + TABLE_INSET, hi_t[1] - TABLE_INSET),
            hi_t[2],
            TABLE_CLEARANCE,
            TABLE_WEIGHT,
        )
    ]
    for (name, (_lo, hi)), ceiling in zip(levels, ceilings, strict=False):
        surfaces.append(
            _Surface(
                name,
                (x_cab[0] + SURFACE_INSET, x_cab[1] - SURFACE_INSET),
                y_in,
                hi[2],
                ceiling - hi[2],
                CABINET_WEIGHT / 3,
            )
        )
    return surfaces


def _bin_surfaces(plant, context) -> list[_Surface]:
    """The floors of the clutter setup's bins (their insides, `_BIN_FLOOR`), in the world."""
    surfaces = []
    for name, weight in _BIN_WEIGHTS.items():
        body = plant.GetBodyByName("bin_base", plant.GetModelInstanceByName(name))
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        corners = np.array(
            [[x, y, _BIN_FLOOR["z"]] for x in _BIN_FLOOR["x"] for y in _BIN_FLOOR["y"]]
        )
        p_W = (X_WB.rotation().matrix() @ corners.T).T + X_WB.translation()
        lo, hi = p_W.min(0), p_W.max(0)
        surfaces.append(
            _Surface(name, (lo[0], hi[0]), (lo[1], hi[1]), float(lo[2]), BIN_CLEARANCE, weight)
        )
    return surfaces


def _dropped_rotation(rng, dims) -> tuple[RotationMatrix, float, float]:
    """How an object dropped into a bin lies: on a face (likelier a large one), at a random yaw,
    and half the time tilted by up to 35 degrees (on another object, against a wall). Returns
    (R_WO, half height, footprint radius), those of the untilted face."""
    dims = np.asarray(dims)
    keys = list(_DOWN)
    area = np.array([np.prod(np.delete(dims, _AXIS[a])) for a, _ in keys])
    axis, sign = keys[rng.choice(len(keys), p=area / area.sum())]
    R = RotationMatrix.MakeZRotation(rng.uniform(-np.pi, np.pi)).multiply(_DOWN[(axis, sign)])
    if rng.random() < P_TILTED:
        heading = rng.uniform(0, 2 * np.pi)
        tilt = AngleAxis(
            np.radians(rng.uniform(-MAX_TILT_DEG, MAX_TILT_DEG)),
            np.array([np.cos(heading), np.sin(heading), 0.0]),
        )
        R = RotationMatrix(tilt.rotation()).multiply(R)
    horizontal = np.delete(dims, _AXIS[axis])
    return R, dims[_AXIS[axis]] / 2, 0.5 * float(np.hypot(*horizontal))
