"""The geometry the behaviours reason with: the YCB objects' sizes along a direction and their
footprints, and the station's surfaces (the table, the cabinet's shelves, the bins) read from
the setup's collision boxes.

Notation (monogram): W world, O an object's body frame, S a surface's frame (origin at the
centre of its top face, +z up). X_WO is O's pose in W; u_W a direction in W.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from manipulation.models import YCB_OBJECTS

SURFACES = ("table", "bottom_shelf", "middle_shelf", "top_shelf", "bin1", "bin2")
DOORS = ("left_door", "right_door")
Z_W = np.array([0.0, 0.0, 1.0])

# A place on the table goes to its front part, in reach and clear of the cabinet and the robot
# (the world's x and y, m; the station's layout).
TABLE_PLACE_REGION_W = ((0.35, 0.68), (-0.30, 0.30))


def unit(v) -> np.ndarray:
    """`v` scaled to length 1."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


# --- Objects -------------------------------------------------------------------------------------


def object_extent(model: str, R_WO: RotationMatrix, u_W) -> float:
    """The width (m) of object `model` at orientation R_WO along the unit direction u_W: its
    support in +u plus its support in -u (a cylinder's axis is its y)."""
    info = YCB_OBJECTS[model]
    dims = np.asarray(info["dims"], dtype=float)
    u_O = R_WO.inverse() @ unit(u_W)
    if info["shape"] == "cylinder":
        along = abs(u_O[1])
        return float(dims[0] * np.sqrt(max(0.0, 1.0 - along**2)) + dims[1] * along)
    return float(np.sum(np.abs(u_O) * dims))


INTERIOR_STEP = 0.005  # m between the points of an object's interior grid (width_between)


@functools.lru_cache(maxsize=None)
def _interior(model: str) -> np.ndarray:
    """Points (3, N) on a grid filling object `model`'s shape (its box, or its cylinder about y),
    in its body frame, INTERIOR_STEP apart."""
    info = YCB_OBJECTS[model]
    half = np.asarray(info["dims"], dtype=float) / 2
    axes = [np.arange(-h + INTERIOR_STEP / 2, h, INTERIOR_STEP) for h in half]
    p = np.stack(np.meshgrid(*axes, indexing="ij")).reshape(3, -1)
    if info["shape"] == "cylinder":
        p = p[:, p[0] ** 2 + p[2] ** 2 <= half[0] ** 2]
    p.flags.writeable = False
    return p


def width_between(model: str, X_GO: RigidTransform, y_range, half_z: float) -> float | None:
    """The width (m) along G's x of the part of object `model` (at X_GO in the gripper's frame
    G) that lies between the fingers: within `y_range` (m, along the approach) and `half_z` (m)
    of G's x-y plane; None when no part of it does. A tilted object in a pile is gripped across
    that part, which can be much narrower than its whole extent (object_extent)."""
    p = X_GO.multiply(_interior(model))
    inside = (p[1] >= y_range[0]) & (p[1] <= y_range[1]) & (np.abs(p[2]) <= half_z)
    if not inside.any():
        return None
    x = p[0, inside]
    return float(x.max() - x.min() + INTERIOR_STEP)


def object_up_axis(X_WO: RigidTransform) -> int:
    """The object's axis (0, 1, 2) closest to the world's vertical: the one it stands on."""
    return int(np.argmax(np.abs(X_WO.rotation().matrix()[2, :])))


def footprint_radius(model: str, X_WO: RigidTransform) -> float:
    """Half the object's largest horizontal size (m): a circle that holds its footprint."""
    info = YCB_OBJECTS[model]
    dims = np.asarray(info["dims"], dtype=float)
    k = object_up_axis(X_WO)
    if info["shape"] == "cylinder" and k == 1:
        return float(dims[0] / 2)
    others = [dims[i] for i in range(3) if i != k]
    return float(np.hypot(*others) / 2)


# --- Surfaces ------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Surface:
    """A place objects rest on. S is at the centre of its top face, +z up; the usable area is
    |x| <= half_x, |y| <= half_y in S. `ceiling` (m above the top) is the height of the space
    over it, None when open above. `entry_W` is the direction the gripper moves in to reach in
    from the open side (None: from above). `doors` maps each door that uncovers part of the
    surface to the sign of S's y on the half it uncovers. `place_region_W`, if given, limits
    where Place puts things ((x_lo, x_hi), (y_lo, y_hi) in W)."""

    name: str
    X_WS: RigidTransform
    half_x: float
    half_y: float
    ceiling: float | None = None
    entry_W: np.ndarray | None = None
    doors: tuple = ()
    place_region_W: tuple | None = None

    @property
    def z(self) -> float:
        """The height of the top face in W."""
        return float(self.X_WS.translation()[2])

    def front_W(self) -> np.ndarray | None:
        """The middle of the open side's edge (W), for a surface entered from the side."""
        if self.entry_W is None:
            return None
        entry_S = self.X_WS.rotation().inverse() @ self.entry_W
        return self.X_WS @ np.array([-np.sign(entry_S[0]) * self.half_x, 0.0, 0.0])

    def contains_xy(self, p_W, margin: float = 0.0) -> bool:
        """Whether p_W lies over the usable area, `margin` (m) in from its edges."""
        p_S = self.X_WS.inverse() @ np.asarray(p_W, dtype=float)
        return abs(p_S[0]) <= self.half_x - margin and abs(p_S[1]) <= self.half_y - margin


def _box(plant, inspector, body, name):
    """(X_BG, half sizes) of the box collision geometry `name` of `body`, or None."""
    for g in plant.GetCollisionGeometriesForBody(body):
        if inspector.GetName(g).split("::")[-1] == name:
            shape = inspector.GetShape(g)
            half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
            return inspector.GetPoseInFrame(g), half
    return None


def _cabinet_shelves(plant, inspector, cabinet, context) -> dict[str, Surface]:
    """The cabinet's three shelves: each plate's top, up to the plate above it."""
    body = plant.GetBodyByName("cabinet_body", cabinet)
    X_WC = plant.EvalBodyPoseInWorld(context, body)
    plates = [
        _box(plant, inspector, body, n) for n in ("bottom", "shelf_lower", "shelf_upper", "top")
    ]
    X_CL, wall = _box(plant, inspector, body, "left_wall")
    half_y = abs(X_CL.translation()[1]) - wall[1]  # between the walls' inner faces
    # The cabinet's front is its +x; the gripper reaches in along its -x. Its left door
    # (hinged at C's -y) uncovers C's y < 0, the right door C's y > 0.
    entry_W = X_WC.rotation() @ np.array([-1.0, 0.0, 0.0])
    doors = {"left_door": -1.0, "right_door": 1.0}
    doors = tuple((d, s) for d, s in doors.items() if plant.HasBodyNamed(d, cabinet))
    surfaces = {}
    names = ("bottom_shelf", "middle_shelf", "top_shelf")
    for name, (X_CP, half), (X_CQ, half_above) in zip(names, plates[:-1], plates[1:], strict=False):
        top = X_CP.translation()[2] + half[2]
        ceiling = X_CQ.translation()[2] - half_above[2] - top
        X_WS = X_WC @ RigidTransform([X_CP.translation()[0], 0.0, top])
        surfaces[name] = Surface(name, X_WS, half[0], half_y, ceiling, entry_W, doors)
    return surfaces


def station_surfaces(plant, inspector) -> dict[str, Surface]:
    """The surfaces of the station's setup, read from the table's, the cabinet's and the bins'
    collision boxes (their names in manipulation/models/station/*.sdf)."""
    context = plant.CreateDefaultContext()
    surfaces = {}
    if plant.HasModelInstanceNamed("table"):
        body = plant.GetBodyByName("table_top", plant.GetModelInstanceByName("table"))
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        X_BT, half = _box(plant, inspector, body, "tabletop")
        X_WS = X_WB @ X_BT @ RigidTransform([0.0, 0.0, half[2]])
        surfaces["table"] = Surface(
            "table", X_WS, half[0], half[1], place_region_W=TABLE_PLACE_REGION_W
        )
    if plant.HasModelInstanceNamed("cabinet"):
        surfaces.update(
            _cabinet_shelves(plant, inspector, plant.GetModelInstanceByName("cabinet"), context)
        )
    for name in ("bin1", "bin2"):
        if plant.HasModelInstanceNamed(name):
            body = plant.GetBodyByName("bin_base", plant.GetModelInstanceByName(name))
            X_WB = plant.EvalBodyPoseInWorld(context, body)
            X_BF, half = _box(plant, inspector, body, "bottom")
            _, front = _box(plant, inspector, body, "front")
            _, side = _box(plant, inspector, body, "left")
            X_WS = X_WB @ X_BF @ RigidTransform([0.0, 0.0, half[2]])
            # Inside the walls (each 2 * front[0] thick).
            surfaces[name] = Surface(name, X_WS, half[0] - 2 * front[0], half[1] - 2 * side[1])
    return surfaces


__all__ = [
    "DOORS",
    "SURFACES",
    "Surface",
    "TABLE_PLACE_REGION_W",
    "Z_W",
    "footprint_radius",
    "object_extent",
    "object_up_axis",
    "station_surfaces",
    "unit",
]
