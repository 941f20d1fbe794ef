"""The two bins of clutter clearing (thesis fig. 3-4): bin1 (SOURCE_BIN), where the objects lie,
and bin2 (TARGET_BIN), where they go. A BinVolume is a bin's inside, from the robot model's
surfaces and the bins' collision boxes; `where` says which bin an object is in."""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform

from manipulation.planning.behaviors import RobotModel

SOURCE_BIN, TARGET_BIN = "bin1", "bin2"
BIN_MARGIN = 0.05  # m: an object's centre up to this above the rim is still in the bin


@dataclasses.dataclass(frozen=True)
class BinVolume:
    """The inside of a bin: its floor (a Surface of the robot model) up to its rim."""

    name: str
    floor_z: float
    rim_z: float
    X_WS: RigidTransform
    half_x: float
    half_y: float

    def contains(self, p_W) -> bool:
        """Whether a point (an object's centre) is inside the bin, up to BIN_MARGIN above its
        rim (an object lying on others may stick out)."""
        p_S = self.X_WS.inverse() @ np.asarray(p_W, dtype=float)
        return bool(
            abs(p_S[0]) <= self.half_x
            and abs(p_S[1]) <= self.half_y
            and self.floor_z - 0.02 < p_W[2] < self.rim_z + BIN_MARGIN
        )


def bin_volumes(robot_model: RobotModel) -> dict[str, BinVolume]:
    """The bins of the robot model's setup: their floors (`robot_model.surfaces`) and rims (the
    top of their collision geometry)."""
    out = {}
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    for name in (SOURCE_BIN, TARGET_BIN):
        if name not in robot_model.surfaces:
            continue
        rim = max(
            max((X_WB @ (c * half))[2] for c in corners)
            for X_WB, half in bin_boxes(robot_model, name)
        )
        s = robot_model.surfaces[name]
        out[name] = BinVolume(name, s.z, float(rim), s.X_WS, s.half_x, s.half_y)
    if set(out) != {SOURCE_BIN, TARGET_BIN}:
        raise ValueError(
            f"clutter clearing needs the clutter_bins setup (bins {SOURCE_BIN} and "
            f"{TARGET_BIN}); this station's surfaces are "
            f"{list(robot_model.surfaces)}"
        )
    return out


def bin_boxes(robot_model: RobotModel, name: str) -> list:
    """The collision boxes of bin `name`'s walls and floor: [(X_WB, half sizes)]."""
    plant = robot_model.plant
    inspector = robot_model.query().inspector()
    body = plant.GetBodyByName("bin_base", plant.GetModelInstanceByName(name))
    X_WB = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), body)
    out = []
    for g in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(g)
        if hasattr(shape, "width"):
            out.append(
                (
                    X_WB @ inspector.GetPoseInFrame(g),
                    np.array([shape.width(), shape.depth(), shape.height()]) / 2,
                )
            )
    return out


def where(bins: dict[str, BinVolume], X_WO: RigidTransform | None) -> str:
    """ "bin1", "bin2", or "elsewhere" (out of both, or not known)."""
    if X_WO is not None:
        for name, volume in bins.items():
            if volume.contains(X_WO.translation()):
                return name
    return "elsewhere"


__all__ = [
    "BIN_MARGIN",
    "SOURCE_BIN",
    "TARGET_BIN",
    "BinVolume",
    "bin_boxes",
    "bin_volumes",
    "where",
]
