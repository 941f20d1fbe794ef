"""A scenario is data: which setup, which objects where, which cameras, the time step and the seed.

It is written in YAML and loaded into the typed dataclasses below by `LoadScenario`. Every
mistake a student can make in the file (an unknown setup or object, a typo in a key, a wrong
type, a non-positive time step, a duplicate camera name, ...) raises one `ScenarioError` that
names the field, says what was wrong, and how to fix it. Geometric mistakes that need the
models (an object placed inside the table) are caught when the station is built.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from manipulation.models import YCB_OBJECTS
from manipulation.station.depth_noise import DepthNoise

SETUPS = ("cabinet", "clutter_bins")
SCENARIO_DIR = Path(__file__).parent / "scenarios"
# The WSG's widest finger separation (m): the range of `wsg_initial_position`.
WSG_MAX_OPENING = 0.11
WSG_FORCE_LIMIT = 40.0  # N: the grip force the 6.881 station's grasps used


class ScenarioError(ValueError):
    """A scenario that cannot be built; the message names the field and the fix."""


@dataclass
class Pose:
    """A fixed pose in the world frame: position `xyz` (m) and either `rpy_deg`
    (roll, pitch, yaw in degrees) or `look_at` (a point the frame's +z axis points to,
    with +x horizontal: the natural way to aim a camera)."""

    xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] | None = None
    look_at: list[float] | None = None

    def to_rigid_transform(self) -> RigidTransform:
        p = np.asarray(self.xyz, dtype=float)
        if self.look_at is not None:
            return RigidTransform(_look_at_rotation(p, np.asarray(self.look_at, float)), p)
        rpy = np.radians(self.rpy_deg if self.rpy_deg is not None else [0.0, 0.0, 0.0])
        return RigidTransform(RollPitchYaw(rpy), p)


@dataclass
class RandomPose:
    """A pose drawn with the scenario's seed: position uniform in the box `x`, `y`, `z`
    (each [low, high], m), rotation uniform over all rotations (`rotation: uniform`) or about
    the vertical only (`rotation: yaw`). An object that would overlap the setup or an object
    placed before it is raised until it is clear, as if dropped from above."""

    x: list[float] = field(default_factory=lambda: [0.0, 0.0])
    y: list[float] = field(default_factory=lambda: [0.0, 0.0])
    z: list[float] = field(default_factory=lambda: [0.0, 0.0])
    rotation: str = "uniform"


@dataclass
class Manipuland:
    """One YCB object: `model` is its YCB name (e.g. `005_tomato_soup_can`); `name` is the
    model-instance name in the plant (default: the model name; needed when one model is
    used twice); exactly one of `pose` and `random_pose`."""

    model: str = ""
    name: str | None = None
    pose: Pose | None = None
    random_pose: RandomPose | None = None

    @property
    def instance_name(self) -> str:
        return self.name or self.model


@dataclass
class CameraIntrinsics:
    """A pinhole camera: image size in pixels, focal lengths in pixels (`fx`, `fy`), the
    principal point (`cx`, `cy`; default: the image centre), the renderer's clipping planes
    and the depth sensor's valid range (m). The defaults are the RealSense D415's focal
    lengths, on a 640 x 480 image."""

    width: int = 640
    height: int = 480
    fx: float = 616.285
    fy: float = 615.778
    cx: float | None = None
    cy: float | None = None
    clipping: list[float] = field(default_factory=lambda: [0.01, 3.0])
    depth_range: list[float] = field(default_factory=lambda: [0.1, 2.0])


@dataclass
class Camera:
    """An RGB-D camera fixed in the world. `pose` is X_WC of the camera's optical frame C
    (+z along the optical axis, +x to the image's right, +y down). `rate` (Hz) is how often
    the real camera delivers an image; downstream Systems and the LCM camera driver sample
    at it. In simulation an image is rendered only when its port is evaluated."""

    name: str = ""
    pose: Pose = field(default_factory=Pose)
    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    rate: float = 10.0


@dataclass
class Scenario:
    """Everything the ManipulationStation is built from."""

    setup: str = "cabinet"
    time_step: float = 0.002
    seed: int = 0
    manipulands: list[Manipuland] = field(default_factory=list)
    # None means the setup's three default cameras; [] means no cameras.
    cameras: list[Camera] | None = None
    # None means the setup's default arm configuration (rad).
    iiwa_initial_position: list[float] | None = None
    # Finger separation at the start (m), 0 (closed) to 0.11 (open).
    wsg_initial_position: float = 0.1
    # Opening angle of each cabinet door (deg); 0 is closed.
    cabinet_doors_open_deg: list[float] = field(default_factory=lambda: [0.0, 0.0])
    # RealSense-like noise on every camera's depth image (`depth_noise: {}` for the defaults);
    # None means the renderer's exact depth.
    depth_noise: DepthNoise | None = None


# --- Defaults of each setup -------------------------------------------------------------------

DEFAULT_IIWA_POSITION = {
    "cabinet": [0.0, 0.6, 0.0, -1.75, 0.0, 1.0, 0.0],
    "clutter_bins": [-1.57, 0.1, 0.0, -1.2, 0.0, 1.6, 0.0],
}


# The cabinet setup's cameras, the 6.881 station's (on its 80/20 frame, two looking across the
# table at the cabinet, one overhead): (name, xyz (m), roll-pitch-yaw (rad)).
CABINET_CAMERAS = (
    ("0", (-0.228895, -0.452176, 0.486308), (2.549607, 1.357609, 2.971679)),
    ("1", (-0.201813, 0.469259, 0.417045), (2.617427, -1.336404, -0.170522)),
    ("2", (0.786258, -0.048422, 1.043315), (-2.608978, 0.022298, 1.538460)),
)
# The clutter setup's cameras, looking down into the two bins from three sides: (name, xyz (m),
# the point it looks at (m)).
_BETWEEN_BINS = (0.15, -0.4, 0.1)
CLUTTER_BINS_CAMERAS = (
    ("0", (-0.3, 0.25, 0.9), (-0.15, -0.63, 0.1)),
    ("1", (0.75, -0.85, 0.9), _BETWEEN_BINS),
    ("2", (0.5, 0.55, 0.9), (0.5, -0.1, 0.1)),
)


def default_cameras(setup: str) -> list[Camera]:
    """The three cameras of each setup (CABINET_CAMERAS, CLUTTER_BINS_CAMERAS), new objects on
    every call."""
    if setup == "cabinet":
        return [
            Camera(name=n, pose=Pose(xyz=list(xyz), rpy_deg=list(np.degrees(rpy))))
            for n, xyz, rpy in CABINET_CAMERAS
        ]
    return [
        Camera(name=n, pose=Pose(xyz=list(xyz), look_at=list(target)))
        for n, xyz, target in CLUTTER_BINS_CAMERAS
    ]


def _look_at_rotation(p_WC: np.ndarray, p_WT: np.ndarray) -> RotationMatrix:
    """R_WC with +z from the camera towards the target and +x horizontal (image upright)."""
    z = p_WT - p_WC
    if np.linalg.norm(z) < 1e-9:
        raise ScenarioError("a pose's look_at equals its xyz; aim it at a different point")
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:  # looking straight down or up: pick world +y as image-up
        x = np.cross(z, [0.0, 1.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return RotationMatrix(np.column_stack([x, y, z]))


# --- Loading: YAML -> dataclasses with errors that name the field ------------------------------


def LoadScenario(filename: str | Path | None = None, data: str | dict | None = None) -> Scenario:
    """Loads a scenario from a YAML file (`filename`; a bare name like `cabinet` means the
    shipped `manipulation/station/scenarios/cabinet.scenario.yaml`) or from YAML text or a
    dict (`data`). Raises ScenarioError naming the field and the fix."""
    if (filename is None) == (data is None):
        raise ScenarioError("LoadScenario takes exactly one of filename=... or data=...")
    where = "scenario"
    if filename is not None:
        path = Path(filename)
        if not path.exists():  # a shipped scenario, by its bare name or its file's name
            for shipped_path in (
                SCENARIO_DIR / f"{filename}.scenario.yaml",
                SCENARIO_DIR / str(filename),
            ):
                if shipped_path.is_file():
                    path = shipped_path
                    break
        if not path.exists():
            shipped = ", ".join(sorted(p.name for p in SCENARIO_DIR.glob("*.scenario.yaml")))
            raise ScenarioError(
                f"scenario file {filename} does not exist (from {Path.cwd()}); the shipped "
                f"scenarios are {shipped} in {SCENARIO_DIR}, by file name or by the part "
                "before .scenario.yaml"
            )
        where = path.name
        data = path.read_text()
    if isinstance(data, str):
        try:
            data = yaml.safe_load(data)
        except yaml.YAMLError as e:
            raise ScenarioError(f"{where}: not valid YAML: {e}") from None
    if data is None:
        data = {}
    scenario = _convert(data, Scenario, where)
    _validate(scenario, where)
    return scenario


def _convert(value, tp, path: str):
    """Converts plain YAML data to the annotated type `tp`, naming `path` on any mismatch."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if value is None:
            return None
        return _convert(value, non_none[0], path)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ScenarioError(
                f"{path}: expected a mapping with keys "
                f"{[f.name for f in dataclasses.fields(tp)]}, got {value!r}"
            )
        hints = typing.get_type_hints(tp)
        names = [f.name for f in dataclasses.fields(tp)]
        kwargs = {}
        for key, v in value.items():
            if key not in names:
                close = difflib.get_close_matches(str(key), names, n=1)
                hint = f"did you mean '{close[0]}'?" if close else f"the keys are {names}"
                raise ScenarioError(f"{path}.{key}: unknown key; {hint}")
            kwargs[key] = _convert(v, hints[key], f"{path}.{key}")
        return tp(**kwargs)
    if origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{path}: expected a list, got {value!r}")
        return [_convert(v, args[0], f"{path}[{i}]") for i, v in enumerate(value)]
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{path}: expected a whole number, got {value!r}")
        return value
    if tp is str:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return str(value)  # camera names like 0 are fine unquoted
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected text, got {value!r}")
        return value
    raise TypeError(f"unsupported annotation {tp} at {path}")


def _check_vector(path: str, v, n: int):
    if v is not None and len(v) != n:
        raise ScenarioError(f"{path}: expected {n} numbers, got {len(v)}: {v}")


def _check_range(path: str, r):
    _check_vector(path, r, 2)
    if r[0] > r[1]:
        raise ScenarioError(f"{path}: [low, high] has low > high ({r}); swap them")


def _validate(s: Scenario, where: str):
    if s.setup not in SETUPS:
        close = difflib.get_close_matches(s.setup, SETUPS, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ScenarioError(
            f"{where}.setup: unknown setup '{s.setup}'{hint}; use one of {list(SETUPS)}"
        )
    if not s.time_step > 0:
        raise ScenarioError(
            f"{where}.time_step: must be positive (got {s.time_step}); "
            "0.002 s is a good value for this station"
        )
    if s.seed < 0:
        raise ScenarioError(f"{where}.seed: must be a non-negative integer (got {s.seed})")
    if s.iiwa_initial_position is not None:
        _check_vector(f"{where}.iiwa_initial_position", s.iiwa_initial_position, 7)
    if not 0.0 <= s.wsg_initial_position <= WSG_MAX_OPENING:
        raise ScenarioError(
            f"{where}.wsg_initial_position: the WSG opens 0 to 0.11 m; got {s.wsg_initial_position}"
        )
    _check_vector(f"{where}.cabinet_doors_open_deg", s.cabinet_doors_open_deg, 2)
    if s.depth_noise is not None:
        for key, problem in s.depth_noise.problems():
            raise ScenarioError(f"{where}.depth_noise.{key}: {problem}")

    names = set()
    for i, m in enumerate(s.manipulands):
        p = f"{where}.manipulands[{i}]"
        if m.model not in YCB_OBJECTS:
            close = difflib.get_close_matches(m.model, list(YCB_OBJECTS), n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise ScenarioError(
                f"{p}.model: unknown object '{m.model}'; {hint}"
                f"the objects are {sorted(YCB_OBJECTS)}"
            )
        if (m.pose is None) == (m.random_pose is None):
            raise ScenarioError(f"{p}: give exactly one of 'pose' (fixed) and 'random_pose'")
        if m.instance_name in names:
            raise ScenarioError(
                f"{p}.name: '{m.instance_name}' is used twice; give each manipuland a unique 'name'"
            )
        names.add(m.instance_name)
        if m.pose is not None:
            _validate_pose(f"{p}.pose", m.pose)
        else:
            r = m.random_pose
            for axis in "xyz":
                _check_range(f"{p}.random_pose.{axis}", getattr(r, axis))
            if r.rotation not in ("uniform", "yaw"):
                raise ScenarioError(
                    f"{p}.random_pose.rotation: '{r.rotation}' is neither 'uniform' nor 'yaw'"
                )

    cams = set()
    for i, c in enumerate(s.cameras or []):
        p = f"{where}.cameras[{i}]"
        if not c.name:
            raise ScenarioError(f"{p}.name: every camera needs a name")
        if c.name in cams:
            raise ScenarioError(
                f"{p}.name: duplicate camera name '{c.name}'; camera names "
                "become port names (camera_<name>_rgb_image), so make each unique"
            )
        cams.add(c.name)
        _validate_pose(f"{p}.pose", c.pose)
        if not c.rate > 0:
            raise ScenarioError(f"{p}.rate: must be positive (Hz), got {c.rate}")
        k = c.intrinsics
        if k.width <= 0 or k.height <= 0 or k.fx <= 0 or k.fy <= 0:
            raise ScenarioError(f"{p}.intrinsics: width, height, fx and fy must be positive")
        _check_range(f"{p}.intrinsics.clipping", k.clipping)
        _check_range(f"{p}.intrinsics.depth_range", k.depth_range)
        if not (0 < k.clipping[0] <= k.depth_range[0] and k.depth_range[1] <= k.clipping[1]):
            raise ScenarioError(
                f"{p}.intrinsics: need 0 < clipping[0] <= depth_range[0] and "
                f"depth_range[1] <= clipping[1]; got clipping {k.clipping}, "
                f"depth_range {k.depth_range}"
            )


def _validate_pose(path: str, pose: Pose):
    _check_vector(f"{path}.xyz", pose.xyz, 3)
    _check_vector(f"{path}.rpy_deg", pose.rpy_deg, 3)
    _check_vector(f"{path}.look_at", pose.look_at, 3)
    if pose.rpy_deg is not None and pose.look_at is not None:
        raise ScenarioError(f"{path}: give rpy_deg or look_at, not both")
    if pose.look_at is not None:
        pose.to_rigid_transform()  # raises if look_at == xyz


def scenario_cameras(scenario: Scenario) -> list[Camera]:
    """The cameras the station will have: the scenario's, or the setup's defaults."""
    return default_cameras(scenario.setup) if scenario.cameras is None else scenario.cameras


def iiwa_initial_position(scenario: Scenario) -> np.ndarray:
    q = scenario.iiwa_initial_position
    return np.array(DEFAULT_IIWA_POSITION[scenario.setup] if q is None else q, dtype=float)
