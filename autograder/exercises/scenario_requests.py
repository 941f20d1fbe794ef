"""The requests of exercise station/scenario, and the reference's answer to them.

A request asks for one scene of the station, as data: a setup (with the cabinet's door angles),
YCB objects standing upright on named surfaces at (x, y, yaw) given in the surface's frame or in
the world's, and one camera at a position, looking at a target point. `make_requests(seed)`
draws the three requests of a seed (`REQUESTS`):

- `shelves`: the cabinet, two objects on its shelves, in the shelves' frames (which face the
  robot: turned half a turn from the world's);
- `table`: the cabinet, two objects on the table, in the world's frame;
- `bins`: the clutter setup, two objects in the bins, in the bins' frames (a quarter and half a
  turn from the world's).

Each is stored as JSON text (`request/{kind}`, what the student's function is given), with the
frame X_WS of each object's surface (`X_WS/{kind}`, (n, 4, 4): the grader's, not the
student's). Every drawn request is checked by building the station from the reference's answer:
a request whose objects would start inside something is drawn again.

`reference_scenario(request)` is the reference implementation, a Scenario of the library's
dataclasses (the student's function may not use it).
Trusted side: it imports the library.
"""

from __future__ import annotations

import functools
import json

import numpy as np

REQUESTS = ("shelves", "table", "bins")
# The objects' names in a request (the model instances' names the scenario must give them).
NAMES = {
    "003_cracker_box": "cracker",
    "004_sugar_box": "sugar",
    "005_tomato_soup_can": "soup",
    "006_mustard_bottle": "mustard",
    "009_gelatin_box": "gelatin",
    "010_potted_meat_can": "meat",
}
SHELVES = ("bottom_shelf", "middle_shelf", "top_shelf")
BINS = ("bin1", "bin2")
# Where `table` puts objects' footprints (the world's x, y, m): in front of the robot, clear of
# its base and of the cabinet's doors (closed or wide open), and clear of the open fingers of
# the arm at its start (which reach down to 8 cm above the table there).
TABLE_REGION_W = ((0.36, 0.70), (-0.27, 0.27))
HOME_FINGERS_XY = ((0.45, -0.056), (0.45, 0.056))
# A bin's front wall slopes in (manipulation/models/station/bin.sdf, `slope`): at the bin's
# floor its face is near this x of the bin's surface frame (m).
BIN_SLOPE_X = 0.11
WALL_MARGIN = 0.015  # m between an object's footprint and a shelf's or a bin's walls
GAP = 0.02  # m between two objects' footprints
YAW_DEG = (20.0, 160.0)  # the requested yaw's size, either way: far from 0 and half a turn
DOOR_ANGLES_DEG = (0.0, 45.0, 90.0)
TABLE_DOOR_ANGLES_DEG = (0.0, 90.0)  # a door half open reaches over the table
CLEARANCE = 0.001  # m: the reference stands each object this far above its surface
CAMERA_NAMES = {
    "shelves": ("shelf_view", "front", "cabinet_cam"),
    "table": ("table_view", "side", "overhead"),
    "bins": ("bins_view", "top", "bin_cam"),
}
MAX_DRAWS = 20


# --- The library's geometry (trusted side) --------------------------------------------------------


@functools.lru_cache(maxsize=2)
def surfaces(setup: str) -> dict:
    """The setup's surfaces ({name: manipulation.planning.geometry.Surface}), read from the
    station the library builds for it."""
    from manipulation.planning.geometry import station_surfaces
    from manipulation.station import LoadScenario, MakeManipulationStation

    station = MakeManipulationStation(LoadScenario(data={"setup": setup, "cameras": []}))
    return station_surfaces(station.plant(), station.scene_graph().model_inspector())


def upright_height(model: str) -> float:
    """The object's height standing upright (its y, the YCB models' bottom, down)."""
    from manipulation.models import YCB_OBJECTS

    return float(YCB_OBJECTS[model]["dims"][1])


def footprint(model: str) -> float:
    """The radius (m) of a circle that holds the object's footprint, standing upright."""
    from manipulation.models import YCB_OBJECTS

    dims = YCB_OBJECTS[model]["dims"]
    if YCB_OBJECTS[model]["shape"] == "cylinder":
        return float(dims[0]) / 2
    return float(np.hypot(dims[0], dims[2])) / 2


# --- The reference ----------------------------------------------------------------------------


def requested_pose(obj: dict, X_WS, clearance: float = CLEARANCE):
    """X_WO of a requested object: upright, its bottom `clearance` above its surface (frame
    X_WS), at the request's x, y and yaw in the surface's frame or the world's."""
    from pydrake.math import RigidTransform, RotationMatrix

    half = upright_height(obj["model"]) / 2
    upright = RotationMatrix.MakeXRotation(-np.pi / 2)  # the model's y (its bottom) down
    turn = RotationMatrix.MakeZRotation(float(obj["yaw"]))
    if obj["frame"] == "surface":
        X_SO = RigidTransform(turn @ upright, [obj["x"], obj["y"], half + clearance])
        return X_WS @ X_SO
    z = X_WS.translation()[2] + half + clearance
    return RigidTransform(turn @ upright, [obj["x"], obj["y"], z])


def reference_scenario(request: dict):
    """The reference implementation: the Scenario (LoadScenario's dataclasses) of a request."""
    from pydrake.math import RollPitchYaw

    from manipulation.station import Camera, Manipuland, Pose, Scenario

    frames = surfaces(request["setup"])

    def placed(obj) -> Manipuland:
        X_WO = requested_pose(obj, frames[obj["surface"]].X_WS)
        rpy = RollPitchYaw(X_WO.rotation()).vector()
        pose = Pose(xyz=list(X_WO.translation()), rpy_deg=list(np.degrees(rpy)))
        return Manipuland(model=obj["model"], name=obj["name"], pose=pose)

    camera = request["camera"]
    aim = Pose(xyz=list(camera["position"]), look_at=list(camera["target"]))
    return Scenario(
        setup=request["setup"],
        manipulands=[placed(obj) for obj in request["objects"]],
        cameras=[Camera(name=camera["name"], pose=aim)],
        cabinet_doors_open_deg=list(request.get("cabinet_doors_open_deg", [0.0, 0.0])),
    )


# --- Drawing requests ---------------------------------------------------------------------------


def _mm(v) -> list[float]:
    return [round(float(x), 3) for x in np.atleast_1d(v)]


def _yaw(rng) -> float:
    return round(float(rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(*YAW_DEG))), 3)


def _spot(rng, surface, model, placed, frame) -> tuple[float, float] | None:
    """(x, y) in `frame` ('surface' or 'world') of a spot on `surface` clear of its walls and
    of the objects `placed` ([(surface name, p_W, radius)]), or None."""
    r = footprint(model)
    for _ in range(50):
        if frame == "surface":
            hx, hy = surface.half_x - r - WALL_MARGIN, surface.half_y - r - WALL_MARGIN
            top = min(hx, BIN_SLOPE_X - r - WALL_MARGIN) if surface.name in BINS else hx
            xy = _mm([rng.uniform(-hx, top), rng.uniform(-hy, hy)])
            p_W = surface.X_WS @ np.array([xy[0], xy[1], 0.0])
        else:
            (x0, x1), (y0, y1) = TABLE_REGION_W
            xy = _mm([rng.uniform(x0 + r, x1 - r), rng.uniform(y0 + r, y1 - r)])
            p_W = np.array([xy[0], xy[1], surface.z])
            if any(np.hypot(xy[0] - fx, xy[1] - fy) < r + GAP for fx, fy in HOME_FINGERS_XY):
                continue
        if all(
            name != surface.name or np.linalg.norm(p_W[:2] - q[:2]) > r + s + GAP
            for name, q, s in placed
        ):
            placed.append((surface.name, p_W, r))
            return xy[0], xy[1]
    return None


def _draw(kind: str, rng) -> dict | None:
    """One request of `kind`, drawn with `rng` (None: no room found)."""
    setup = "clutter_bins" if kind == "bins" else "cabinet"
    frames = surfaces(setup)
    models = [str(m) for m in rng.choice(sorted(NAMES), size=2, replace=False)]
    if kind == "shelves":
        where = [str(s) for s in rng.choice(SHELVES, size=2)]
    elif kind == "table":
        where = ["table", "table"]
    else:
        where = [str(s) for s in rng.choice(BINS, size=2)]
    frame = "world" if kind == "table" else "surface"
    objects, placed = [], []
    for model, surface in zip(models, where, strict=True):
        xy = _spot(rng, frames[surface], model, placed, frame)
        if xy is None:
            return None
        objects.append(
            {
                "name": NAMES[model],
                "model": model,
                "surface": surface,
                "frame": frame,
                "x": xy[0],
                "y": xy[1],
                "yaw": _yaw(rng),
            }
        )
    request = {"setup": setup, "objects": objects}
    if setup == "cabinet":
        angles = TABLE_DOOR_ANGLES_DEG if kind == "table" else DOOR_ANGLES_DEG
        request["cabinet_doors_open_deg"] = [float(rng.choice(angles)) for _ in "lr"]
    request["camera"] = _camera(kind, rng, frames, objects, placed)
    return request


def _camera(kind, rng, frames, objects, placed) -> dict:
    """The request's camera: a position and a target point (world, m), never straight above
    its target (a camera's image is upright only when it does not look straight down)."""
    if kind == "shelves":
        X_WS = frames[objects[0]["surface"]].X_WS
        target = X_WS.translation() + [0.0, rng.uniform(-0.1, 0.1), 0.08]
        position = [
            rng.uniform(0.15, 0.35),
            rng.uniform(-0.35, 0.35),
            target[2] + rng.uniform(0.1, 0.3),
        ]
    elif kind == "table":
        centre = np.mean([p for _, p, _ in placed], axis=0)
        target = centre + [0.0, 0.0, 0.05]
        side = rng.choice([-1.0, 1.0])
        position = [rng.uniform(0.3, 0.7), side * rng.uniform(0.35, 0.55), rng.uniform(0.45, 0.7)]
    else:
        target = frames[objects[0]["surface"]].X_WS.translation() + [0.0, 0.0, 0.05]
        angle = rng.uniform(-np.pi, np.pi)
        offset = rng.uniform(0.15, 0.35)
        position = target + [offset * np.cos(angle), offset * np.sin(angle), 0.0]
        position[2] = rng.uniform(0.65, 0.9)
    name = str(rng.choice(CAMERA_NAMES[kind]))
    return {"name": name, "position": _mm(position), "target": _mm(target)}


def fits(request: dict) -> bool:
    """Whether the station builds from the reference's answer (no object starts inside the
    setup, the robot or another object)."""
    from manipulation.station import MakeManipulationStation, ScenarioError

    try:
        MakeManipulationStation(reference_scenario(request))
    except ScenarioError:
        return False
    return True


def make_requests(seed: int) -> dict[str, np.ndarray]:
    """The requests of `seed`: {"request/{kind}": JSON text, "X_WS/{kind}": the frames of its
    objects' surfaces, (n, 4, 4)} for each kind of REQUESTS; every draw from the seed."""
    rng = np.random.default_rng(seed)
    out = {}
    for kind in REQUESTS:
        for _ in range(MAX_DRAWS):
            request = _draw(kind, rng)
            if request is not None and fits(request):
                break
        else:
            raise RuntimeError(f"no {kind} request fits for seed {seed}")
        frames = surfaces(request["setup"])
        out[f"request/{kind}"] = np.array(json.dumps(request))
        out[f"X_WS/{kind}"] = np.array(
            [frames[o["surface"]].X_WS.GetAsMatrix4() for o in request["objects"]]
        )
    return out
