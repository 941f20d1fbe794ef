"""Seeded training and test data for the DOPE-like pose estimator: rendered scenes of a
station setup with exact keypoint labels.

Each sample is one image of the workstation (`setup`: "cabinet" or "clutter_bins") from (near)
the estimator's camera, rendered by Drake's VTK RgbdSensor with that camera's intrinsics. In
the cabinet setup the six YCB objects rest on the table, the cabinet floor and its shelves; in
the clutter setup they lie in the bins, dropped on each other in piles, tilted against each
other and against the walls (`_drop_into_bin`). Some float at random poses; the iiwa and WSG
stand in random joint configurations as occluders. Domain randomisation, as in DOPE's
training data: distractor shapes with random colours and generated textures, random lights
(number, type, direction, intensity, colour), a random background colour, and a few cm and
degrees of camera jitter. Every sample's labels are exact: per object its pose X_CO, the 8
corners and the centroid of its cuboid projected to pixels, and how much of it is visible.

    python -m manipulation.perception.dope.data --out /tmp/dope_data --images 100 --seed 1
    python -m manipulation.perception.dope.data --out /tmp/bins --images 100 --setup clutter_bins

The same seed and image count give the same files (on one machine). Pixel coordinates are
"continuous": the pixel in column i and row j covers [i, i + 1) x [j, j + 1), and a point p_C
in the camera frame C projects to u = fx p_x / p_z + cx, v = fy p_y / p_z + cy (Drake's
CameraInfo model, as its renderer draws). The keypoints are those of `keypoint_pose`: the
object's own cuboid, except for the soup can's turn about its axis.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import time
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.eigen_geometry import AngleAxis, Quaternion
from pydrake.geometry import (
    Box,
    Capsule,
    ClippingRange,
    ColorRenderCamera,
    Cylinder,
    DepthRange,
    DepthRenderCamera,
    Ellipsoid,
    GeometryInstance,
    LightParameter,
    MakeRenderEngineVtk,
    PerceptionProperties,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
    Role,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import LoadModelDirectivesFromString, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraInfo, RgbdSensor
from tqdm import tqdm

import manipulation.station
from manipulation.models import YCB_OBJECTS, add_package_paths, models_dir, ycb_url
from manipulation.station.scenario import DEFAULT_IIWA_POSITION, SETUPS, Camera, default_cameras

# The camera the estimator is trained for, in each setup. In the cabinet setup camera 0 looks
# across the table into the open cabinet and sees the table, the cabinet floor and both shelves
# (camera 1 sees the cabinet past the arm's elbow, and camera 2 looks down on the table only);
# in the clutter setup camera 0 looks down into bin1 from behind the robot and sees all of it.
ESTIMATOR_CAMERA = "0"
# Where the spot lights of the randomised scenes point, in each setup.
_LIGHT_TARGET = {"cabinet": (0.9, 0.0, 0.2), "clutter_bins": (-0.15, -0.63, 0.1)}
# The inside of a bin's floor in its frame (bin.sdf: walls 5 cm thick at x = +-0.22 and
# y = +-0.29, the slope in front from x = 0.13 on, the floor's top at z = 0.015), and the
# share of the objects dropped into each bin (the clutter lies in bin1).
_BIN_FLOOR = dict(x=(-0.195, 0.13), y=(-0.265, 0.265), z=0.015)
_BIN_WEIGHTS = {"bin1": 0.8, "bin2": 0.2}
# The objects, in the order of the network's belief-map channels.
OBJECT_NAMES = tuple(YCB_OBJECTS)
NUM_KEYPOINTS = 9
# The soup can looks the same turned about its axis (its y axis), so its cuboid's turn about
# that axis is fixed by the view instead (see `keypoint_pose`).
SYMMETRIC_ABOUT_Y = ("005_tomato_soup_can",)
# The half turns (diagonal rotations, in O) that map each object's shape onto itself: a box's
# about each of its axes, the mustard bottle's about its vertical (y) axis. The network is
# trained to find the cuboid in whichever of these equivalent orderings it finds easiest to see
# (see train.py), so its poses are exact up to these turns; textures (the front label) would
# tell them apart, but a network of this size and training budget does not learn that.
_BOX = ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1))
SHAPE_SYMMETRIES = {
    "003_cracker_box": _BOX, "004_sugar_box": _BOX, "009_gelatin_box": _BOX,
    "010_potted_meat_can": _BOX,
    "006_mustard_bottle": ((1, 1, 1), (-1, 1, -1)),
    "005_tomato_soup_can": ((1, 1, 1),),  # (its turns about y: `keypoint_pose`)
}
# Bumped whenever what the generator writes changes, so stale caches are not reused.
DATA_VERSION = 2
# Where objects that are not in a sample wait: far outside the camera's clipping range.
_PARKED = np.array([0.0, 0.0, -50.0])


@dataclasses.dataclass
class Randomization:
    """The knobs of the scene and appearance randomisation (probabilities and ranges)."""

    p_object_present: float = 0.85
    p_object_floating: float = 0.1          # a random pose in the air instead of resting
    p_default_look: float = 0.3             # the station's own lights and background
    p_default_arm: float = 0.35             # the arm at the cabinet setup's default pose
    p_doors_wide_open: float = 0.7          # both doors at 90 deg, as in the scenario
    door_open_deg: tuple = (40.0, 90.0)
    num_distractors: tuple = (0, 9)         # per scene (a chunk has the maximum)
    p_distractor_floating: float = 0.5
    p_distractor_textured: float = 0.5
    distractor_size: tuple = (0.02, 0.14)   # m
    num_lights: tuple = (1, 3)
    camera_jitter_m: float = 0.03
    camera_jitter_deg: float = 3.0


# --- Geometry of the labels ---------------------------------------------------------------------


def estimator_camera(name: str = ESTIMATOR_CAMERA, setup: str = "cabinet") -> Camera:
    """The default camera `name` (pose and intrinsics) of `setup`."""
    if setup not in SETUPS:
        raise ValueError(f"unknown setup {setup!r}; the setups are {list(SETUPS)}")
    for camera in default_cameras(setup):
        if camera.name == name:
            return camera
    raise KeyError(f"the {setup} setup has no camera '{name}'")


def make_camera_info(camera: Camera) -> CameraInfo:
    """Drake's CameraInfo of a scenario camera; the principal point defaults to the image
    centre, (w - 1) / 2 and (h - 1) / 2, as the station renders it."""
    k = camera.intrinsics
    cx = (k.width - 1) / 2 if k.cx is None else k.cx
    cy = (k.height - 1) / 2 if k.cy is None else k.cy
    return CameraInfo(k.width, k.height, k.fx, k.fy, cx, cy)


def intrinsic_matrix(camera_info: CameraInfo) -> np.ndarray:
    return np.array([[camera_info.focal_x(), 0, camera_info.center_x()],
                     [0, camera_info.focal_y(), camera_info.center_y()],
                     [0, 0, 1.0]])


def cuboid_points(name: str) -> np.ndarray:
    """(9, 3): the object's cuboid corners p_O (corner 4 i + 2 j + k at (+-x, +-y, +-z) / 2
    with - for 0 and + for 1), then its centroid, in the object frame O."""
    dx, dy, dz = YCB_OBJECTS[name]["dims"]
    corners = [(sx * dx / 2, sy * dy / 2, sz * dz / 2)
               for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    return np.array(corners + [(0.0, 0.0, 0.0)])


def project(camera_info: CameraInfo, p_C: np.ndarray) -> np.ndarray:
    """(n, 3) points in the camera frame C -> (n, 2) continuous pixel coordinates."""
    p_C = np.atleast_2d(p_C)
    z = p_C[:, 2]
    return np.column_stack([camera_info.focal_x() * p_C[:, 0] / z + camera_info.center_x(),
                            camera_info.focal_y() * p_C[:, 1] / z + camera_info.center_y()])


def keypoint_pose(name: str, X_CO: RigidTransform) -> RigidTransform:
    """The pose of the cuboid whose keypoints label object `name` seen at X_CO. It is X_CO,
    except for an object that looks the same turned about its y axis (the soup can): there
    it is turned about y until its +z axis faces the camera as nearly as it can, so the label
    depends only on what the camera can see."""
    if name not in SYMMETRIC_ABOUT_Y:
        return X_CO
    R_CO = X_CO.rotation()
    # The direction from the object to the camera, in O.
    d_O = R_CO.inverse().multiply(-X_CO.translation())
    theta = np.arctan2(d_O[0], d_O[2])
    return X_CO.multiply(RigidTransform(RotationMatrix.MakeYRotation(theta)))


def symmetric_permutations(name: str) -> np.ndarray:
    """(S, 9) keypoint index permutations, one per shape symmetry S_k of object `name`
    (SHAPE_SYMMETRIES): the cuboid at X_CO S_k has keypoint i where the cuboid at X_CO has
    keypoint perm[k, i]."""
    points = cuboid_points(name)
    perms = []
    for signs in SHAPE_SYMMETRIES[name]:
        moved = points * np.asarray(signs, float)
        perms.append([int(np.argmin(np.linalg.norm(points - p, axis=1))) for p in moved])
    return np.array(perms)


def symmetric_rotation_error(name: str, R_est: RotationMatrix, R_true: RotationMatrix) -> float:
    """The angle (deg) between two orientations of object `name`, up to its shape symmetries
    (for the soup can: the angle between the axes)."""
    if name in SYMMETRIC_ABOUT_Y:
        c = R_est.matrix()[:, 1] @ R_true.matrix()[:, 1]
        return float(np.degrees(np.arccos(np.clip(c, -1, 1))))
    angles = []
    for signs in SHAPE_SYMMETRIES[name]:
        R = R_est.matrix() @ np.diag(signs).astype(float)
        angles.append(np.arccos(np.clip((np.trace(R.T @ R_true.matrix()) - 1) / 2, -1, 1)))
    return float(np.degrees(min(angles)))


def keypoints_2d(name: str, X_CO: RigidTransform, camera_info: CameraInfo) -> np.ndarray:
    """(9, 2) pixel coordinates of the cuboid's corners and centroid (see `keypoint_pose`)."""
    X = keypoint_pose(name, X_CO)
    p_C = (X.rotation().matrix() @ cuboid_points(name).T).T + X.translation()
    return project(camera_info, p_C)


@functools.cache
def _mesh_vertices(name: str) -> np.ndarray:
    """The vertices of the object's visual mesh, in O (the SDFs place it at the origin)."""
    path = Path(models_dir()) / "ycb" / "meshes" / f"{name}.obj"
    verts = [line.split()[1:4] for line in path.read_text().splitlines()
             if line.startswith("v ")]
    points = np.array(verts, dtype=float)
    # Only the convex hull's points shape the silhouette of a convex-ish object.
    from scipy.spatial import ConvexHull

    return points[ConvexHull(points).vertices]


def silhouette_area(name: str, X_CO: RigidTransform, camera_info: CameraInfo) -> float:
    """The object's projected area (pixels) as if nothing hid it and the image had no border:
    the area of the convex hull of its projected mesh (exact for the boxes and the can,
    slightly more than the mustard bottle's). 0 if it is not wholly in front of the camera."""
    p_C = (X_CO.rotation().matrix() @ _mesh_vertices(name).T).T + X_CO.translation()
    if np.any(p_C[:, 2] < 0.01):
        return 0.0
    uv = project(camera_info, p_C).astype(np.float32)
    return float(cv2.contourArea(cv2.convexHull(uv)))


def visibility(label_image: np.ndarray, label: int, name: str, X_CO: RigidTransform,
               camera_info: CameraInfo) -> tuple[int, float]:
    """(visible pixels, visible fraction) of object `name` (render label `label`): its pixels
    in the label image over its unoccluded, unclipped silhouette area."""
    pixels = int(np.count_nonzero(np.asarray(label_image).squeeze() == label))
    area = silhouette_area(name, X_CO, camera_info)
    return pixels, (min(1.0, pixels / area) if area > 0 else 0.0)


# --- Random scenes --------------------------------------------------------------------------------


def _random_rotation(rng: np.random.Generator) -> RotationMatrix:
    q = rng.normal(size=4)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q)))


# Rotations that put each axis of an object down (-z of the world): object axis -> R_WO.
_DOWN = {("y", 1): RotationMatrix.MakeXRotation(-np.pi / 2),
         ("y", -1): RotationMatrix.MakeXRotation(np.pi / 2),
         ("z", 1): RotationMatrix.MakeXRotation(np.pi),
         ("z", -1): RotationMatrix(),
         ("x", 1): RotationMatrix.MakeYRotation(np.pi / 2),
         ("x", -1): RotationMatrix.MakeYRotation(-np.pi / 2)}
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
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    boxes = {}
    for gid in inspector.GetAllGeometryIds(Role.kPerception):
        name = inspector.GetName(gid)
        if name.startswith(("cabinet::", "table::")) and isinstance(inspector.GetShape(gid), Box):
            shape = inspector.GetShape(gid)
            X_WG = query.GetPoseInWorld(gid)
            corners = np.array([[sx * shape.width(), sy * shape.depth(), sz * shape.height()]
                                for sx in (-.5, .5) for sy in (-.5, .5) for sz in (-.5, .5)])
            p_W = (X_WG.rotation().matrix() @ corners.T).T + X_WG.translation()
            boxes.setdefault(name, []).append((p_W.min(0), p_W.max(0)))
    lo_t, hi_t = boxes["table::tabletop"][0]
    lo_b, hi_b = boxes["cabinet::bottom"][0]
    walls = [b for key in ("cabinet::left_wall", "cabinet::right_wall") for b in boxes[key]]
    y_in = (min(b[1][1] for b in walls), max(b[0][1] for b in walls))
    y_in = (min(y_in), max(y_in))
    x_cab = (lo_b[0], hi_b[0])
    levels = [("cabinet_floor", boxes["cabinet::bottom"][0]),
              ("cabinet_lower_shelf", boxes["cabinet::shelf_lower"][0]),
              ("cabinet_upper_shelf", boxes["cabinet::shelf_upper"][0])]
    ceilings = [boxes["cabinet::shelf_lower"][0][0][2], boxes["cabinet::shelf_upper"][0][0][2],
                boxes["cabinet::top"][0][0][2]]
    surfaces = [_Surface("table", (0.25, x_cab[0] - 0.01), (lo_t[1] + 0.03, hi_t[1] - 0.03),
                         hi_t[2], 1.0, 0.45)]
    for (name, (lo, hi)), ceiling in zip(levels, ceilings):
        surfaces.append(_Surface(name, (x_cab[0] + 0.01, x_cab[1] - 0.01), y_in, hi[2],
                                 ceiling - hi[2], 0.55 / 3))
    return surfaces


def _bin_surfaces(plant, context) -> list[_Surface]:
    """The floors of the clutter setup's bins (their insides, `_BIN_FLOOR`), in the world."""
    surfaces = []
    for name, weight in _BIN_WEIGHTS.items():
        body = plant.GetBodyByName("bin_base", plant.GetModelInstanceByName(name))
        X_WB = plant.EvalBodyPoseInWorld(context, body)
        corners = np.array([[x, y, _BIN_FLOOR["z"]] for x in _BIN_FLOOR["x"]
                            for y in _BIN_FLOOR["y"]])
        p_W = (X_WB.rotation().matrix() @ corners.T).T + X_WB.translation()
        lo, hi = p_W.min(0), p_W.max(0)
        surfaces.append(_Surface(name, (lo[0], hi[0]), (lo[1], hi[1]), float(lo[2]), 0.3,
                                 weight))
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
    if rng.random() < 0.5:
        heading = rng.uniform(0, 2 * np.pi)
        tilt = AngleAxis(np.radians(rng.uniform(-35, 35)),
                         np.array([np.cos(heading), np.sin(heading), 0.0]))
        R = RotationMatrix(tilt.rotation()).multiply(R)
    horizontal = np.delete(dims, _AXIS[axis])
    return R, dims[_AXIS[axis]] / 2, 0.5 * float(np.hypot(*horizontal))


def _random_textures(folder: Path, rng: np.random.Generator, n: int = 24,
                     size: int = 128) -> list[str]:
    """Writes `n` random textures (smooth noise, stripes, checkers, blobs) as PNG files."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    yy, xx = np.mgrid[0:size, 0:size] / size
    for i in range(n):
        c0, c1 = rng.uniform(0, 255, 3), rng.uniform(0, 255, 3)
        kind = i % 4
        if kind == 0:
            low = rng.uniform(0, 255, (int(rng.integers(3, 12)),) * 2 + (3,)).astype(np.float32)
            img = cv2.resize(low, (size, size), interpolation=cv2.INTER_CUBIC)
            img += rng.normal(0, 12, img.shape)
        elif kind == 1:
            a = rng.uniform(0, np.pi)
            f = rng.uniform(3, 16)
            t = 0.5 + 0.5 * np.sign(np.sin(2 * np.pi * f * (np.cos(a) * xx + np.sin(a) * yy)))
            img = t[..., None] * c0 + (1 - t[..., None]) * c1
        elif kind == 2:
            k = int(rng.integers(2, 10))
            t = ((np.floor(xx * k) + np.floor(yy * k)) % 2)[..., None]
            img = t * c0 + (1 - t) * c1
        else:
            img = np.empty((size, size, 3)) + c1
            for _ in range(int(rng.integers(5, 25))):
                centre = tuple(int(v) for v in rng.integers(0, size, 2))
                cv2.circle(img, centre, int(rng.integers(4, size // 4)),
                           tuple(float(v) for v in rng.uniform(0, 255, 3)), -1)
        path = folder / f"texture_{i:02d}.png"
        cv2.imwrite(str(path), np.clip(img, 0, 255).astype(np.uint8))
        paths.append(str(path))
    return paths


def _random_light_params(rng, r: Randomization, target=_LIGHT_TARGET["cabinet"]
                         ) -> RenderEngineVtkParams:
    if rng.random() < r.p_default_look:
        return RenderEngineVtkParams()  # the station's renderer: one head lamp
    # VTK's Phong shading has no ambient light, so a surface that faces no light is black:
    # keep a (dimmer, tinted, tilted) head lamp and add lights around the scene to it.
    def tint():
        return Rgba(*np.clip(1.0 - rng.uniform(0, 0.35, 3), 0, 1), 1.0)

    lights = [LightParameter(type="directional", frame="camera", color=tint(),
                             intensity=float(rng.uniform(0.35, 1.0)),
                             direction=np.array([*rng.uniform(-0.4, 0.4, 2), 1.0]))]
    for _ in range(int(rng.integers(r.num_lights[0], r.num_lights[1] + 1)) - 1):
        kind = str(rng.choice(["directional", "point", "spot"]))
        light = LightParameter(type=kind, frame="world", color=tint(),
                               intensity=float(rng.uniform(0.3, 1.0)))
        # From above, mostly: a direction in the lower hemisphere (the way the light goes).
        light.direction = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1),
                                    -rng.uniform(0.2, 1)])
        if kind != "directional":
            light.position = np.array([rng.uniform(-0.3, 1.2), rng.uniform(-0.8, 0.8),
                                       rng.uniform(0.5, 2.0)])
            light.attenuation_values = np.array([1.0, rng.uniform(0, 0.3), 0.0])
        if kind == "spot":
            light.direction = np.array(target) - light.position  # at the setup's objects
            light.cone_angle = float(rng.uniform(25, 70))
        lights.append(light)
    return RenderEngineVtkParams(lights=lights, default_clear_color=list(rng.uniform(0, 1, 3)))


def _distractor_shape(rng, r: Randomization):
    lo, hi = r.distractor_size
    s = rng.uniform(lo, hi, 3)
    kind = int(rng.integers(5))
    # (shape, footprint radius, half height when resting on its -z side)
    if kind == 0:
        return Box(*s), 0.5 * float(np.hypot(s[0], s[1])), s[2] / 2
    if kind == 1:
        return Sphere(s[0] / 2), s[0] / 2, s[0] / 2
    if kind == 2:
        return Cylinder(s[0] / 2, s[1]), s[0] / 2, s[1] / 2
    if kind == 3:
        return Capsule(s[0] / 3, s[1]), s[0] / 3, s[0] / 3 + s[1] / 2
    return Ellipsoid(*(s / 2)), float(max(s[0], s[1]) / 2), s[2] / 2


class _SceneRenderer:
    """One diagram of the workstation `setup` with a fixed renderer (lights, background) and a
    fixed set of distractors; each `render` call places everything anew."""

    def __init__(self, rng, r: Randomization, textures: list[str], camera: Camera,
                 setup: str = "cabinet"):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
        parser = Parser(plant)
        add_package_paths(parser)
        # The station's own setup files, so the table, the cabinet and the bins stand where it
        # has them.
        setups = Path(manipulation.station.__file__).parent / "setups"
        text = (setups / "robot.dmd.yaml").read_text() + (setups / f"{setup}.dmd.yaml").read_text()
        ProcessModelDirectives(LoadModelDirectivesFromString(text), plant, parser)
        self.objects = {}
        for name in OBJECT_NAMES:
            (instance,) = parser.AddModelsFromUrl(ycb_url(name))
            self.objects[name] = plant.GetBodyByName(YCB_OBJECTS[name]["body"], instance)
        self.distractors = []
        instance = plant.AddModelInstance("distractors")
        for i in range(r.num_distractors[1]):
            shape, radius, half_height = _distractor_shape(rng, r)
            body = plant.AddRigidBody(f"distractor_{i}", instance,
                                      SpatialInertia.SolidSphereWithMass(0.1, 0.05))
            props = PerceptionProperties()
            props.AddProperty("phong", "diffuse", Rgba(*rng.uniform(0, 1, 3), 1.0))
            if rng.random() < r.p_distractor_textured:
                props.AddProperty("phong", "diffuse_map",
                                  textures[int(rng.integers(len(textures)))])
            geometry = GeometryInstance(RigidTransform(), shape, f"distractor_{i}")
            geometry.set_perception_properties(props)
            plant.RegisterVisualGeometry(body, geometry)
            self.distractors.append((body, (radius, half_height)))
        plant.Finalize()
        scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(
            _random_light_params(rng, r, _LIGHT_TARGET[setup])))
        self.camera_info = make_camera_info(camera)
        k = camera.intrinsics
        core = RenderCameraCore("vtk", self.camera_info, ClippingRange(*k.clipping),
                                RigidTransform())
        self.X_WC0 = camera.pose.to_rigid_transform()
        self.sensor = builder.AddSystem(RgbdSensor(
            scene_graph.world_frame_id(), self.X_WC0, ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(*k.depth_range))))
        builder.Connect(scene_graph.get_query_output_port(), self.sensor.query_object_input_port())
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant, self.r = plant, r
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        self.sensor_context = self.sensor.GetMyMutableContextFromRoot(self.context)
        self.iiwa = plant.GetModelInstanceByName("iiwa")
        self.wsg = plant.GetModelInstanceByName("wsg")
        self.setup = setup
        if setup == "cabinet":
            self.q_iiwa_default = plant.GetPositions(self.plant_context, self.iiwa)
            self.doors = [plant.GetJointByName(n) for n in ("left_door_hinge",
                                                            "right_door_hinge")]
            self.surfaces = _support_surfaces(plant, scene_graph, self.context)
        else:
            self.q_iiwa_default = np.array(DEFAULT_IIWA_POSITION[setup])
            self.doors = []
            self.surfaces = _bin_surfaces(plant, self.plant_context)
        self.labels = {name: int(body.index()) for name, body in self.objects.items()}

    # Sampling ---------------------------------------------------------------------------------

    def _jittered_camera(self, rng) -> RigidTransform:
        r = self.r
        axis = rng.normal(size=3)
        angle = np.radians(rng.uniform(0, r.camera_jitter_deg))
        X_C0C = RigidTransform(AngleAxis(angle, axis / np.linalg.norm(axis)),
                               rng.uniform(-r.camera_jitter_m, r.camera_jitter_m, 3))
        return self.X_WC0.multiply(X_C0C)

    def _in_view(self, X_WC, p_W, margin=0.05) -> bool:
        p_C = X_WC.inverse().multiply(p_W)
        if p_C[2] < 0.2:
            return False
        (u, v), = project(self.camera_info, p_C[None])
        w, h = self.camera_info.width(), self.camera_info.height()
        return -margin * w < u < (1 + margin) * w and -margin * h < v < (1 + margin) * h

    def _floating_pose(self, rng, X_WC) -> RigidTransform:
        """A random pose in front of the camera, along a random pixel's ray."""
        w, h = self.camera_info.width(), self.camera_info.height()
        u, v = rng.uniform(0.1 * w, 0.9 * w), rng.uniform(0.1 * h, 0.9 * h)
        z = rng.uniform(0.35, 1.3)
        p_C = np.array([(u - self.camera_info.center_x()) / self.camera_info.focal_x() * z,
                        (v - self.camera_info.center_y()) / self.camera_info.focal_y() * z, z])
        return RigidTransform(_random_rotation(rng), X_WC.multiply(p_C))

    def _place_on_surface(self, rng, X_WC, placed, dims=None, extent=None):
        """A resting pose on a random surface, clear of what is `placed` there already
        ([(surface name, x, y, radius)]); None if there is no room after a few tries."""
        weights = np.array([s.weight for s in self.surfaces])
        for _ in range(30):
            s = self.surfaces[rng.choice(len(self.surfaces), p=weights / weights.sum())]
            if dims is not None:
                R, half_height, rad = _resting_rotation(rng, dims)
            else:
                R = RotationMatrix.MakeZRotation(rng.uniform(-np.pi, np.pi))
                rad, half_height = extent
            if 2 * half_height > s.clearance - 0.01:
                continue
            if s.x[1] - s.x[0] < 2 * rad or s.y[1] - s.y[0] < 2 * rad:
                continue
            x = rng.uniform(s.x[0] + rad, s.x[1] - rad)
            y = rng.uniform(s.y[0] + rad, s.y[1] - rad)
            if any(n == s.name and np.hypot(x - px, y - py) < rad + pr + 0.005
                   for n, px, py, pr, *_ in placed):
                continue
            p = np.array([x, y, s.z + half_height + 0.0005])
            if not self._in_view(X_WC, p):
                continue
            placed.append((s.name, x, y, rad, p[2] + half_height))
            return RigidTransform(R, p)
        return None

    def _drop_into_bin(self, rng, X_WC, placed, dims):
        """A pose in a bin as if dropped there (`_dropped_rotation`): anywhere on the floor up
        to the walls, and on top of what lies there already (its top, where the footprints
        overlap); None if nothing fits in view after a few tries."""
        weights = np.array([s.weight for s in self.surfaces])
        for _ in range(30):
            s = self.surfaces[rng.choice(len(self.surfaces), p=weights / weights.sum())]
            R, half_height, rad = _dropped_rotation(rng, dims)
            # The centre at least the smaller half-side from the walls (a face against one).
            margin = min(0.5 * min(np.delete(np.asarray(dims), np.argmax(dims))), rad)
            x = rng.uniform(s.x[0] + margin, s.x[1] - margin)
            y = rng.uniform(s.y[0] + margin, s.y[1] - margin)
            z = s.z
            for n, px, py, pr, top in placed:
                if n == s.name and np.hypot(x - px, y - py) < 0.8 * (rad + pr):
                    z = max(z, top)
            p = np.array([x, y, z + half_height + 0.0005])
            if z + 2 * half_height > s.z + s.clearance or not self._in_view(X_WC, p):
                continue
            placed.append((s.name, x, y, rad, p[2] + half_height))
            return RigidTransform(R, p)
        return None

    def sample(self, rng) -> dict:
        """Draws a scene: camera pose, arm, doors, object and distractor poses."""
        r = self.r
        X_WC = self._jittered_camera(rng)
        if rng.random() < r.p_default_arm:
            q = self.q_iiwa_default.copy()
        else:
            lo = self.plant.GetPositionsFromArray(self.iiwa, self.plant.GetPositionLowerLimits())
            hi = self.plant.GetPositionsFromArray(self.iiwa, self.plant.GetPositionUpperLimits())
            q = rng.uniform(0.8 * lo, 0.8 * hi)
        half = rng.uniform(0, 0.055)
        doors = []
        if self.doors:
            doors = ([90.0, 90.0] if rng.random() < r.p_doors_wide_open
                     else list(rng.uniform(*r.door_open_deg, 2)))
        placed, objects = [], {}
        for name in OBJECT_NAMES:
            X_WO = None
            if rng.random() < r.p_object_present:
                if rng.random() < r.p_object_floating:
                    X_WO = self._floating_pose(rng, X_WC)
                elif self.setup == "cabinet":
                    X_WO = self._place_on_surface(rng, X_WC, placed, dims=YCB_OBJECTS[name]["dims"])
                else:
                    X_WO = self._drop_into_bin(rng, X_WC, placed, YCB_OBJECTS[name]["dims"])
            objects[name] = X_WO
        distractors = []
        n = int(rng.integers(r.num_distractors[0], r.num_distractors[1] + 1))
        shown = set(rng.choice(len(self.distractors), size=n, replace=False).tolist())
        for i, (_, extent) in enumerate(self.distractors):
            X = None
            if i in shown:
                if rng.random() < r.p_distractor_floating:
                    X = self._floating_pose(rng, X_WC)
                else:
                    X = self._place_on_surface(rng, X_WC, placed, extent=extent)
            distractors.append(X)
        return dict(X_WC=X_WC, q_iiwa=q, wsg_half=half, doors_deg=doors, objects=objects,
                    distractors=distractors)

    # Rendering --------------------------------------------------------------------------------

    def render(self, scene: dict) -> tuple[np.ndarray, np.ndarray]:
        """(RGB image (H, W, 3) uint8, label image (H, W) int16) of `scene`."""
        plant, ctx = self.plant, self.plant_context
        plant.SetPositions(ctx, self.iiwa, scene["q_iiwa"])
        plant.SetPositions(ctx, self.wsg, [-scene["wsg_half"], scene["wsg_half"]])
        for joint, deg in zip(self.doors, scene["doors_deg"]):
            assert isinstance(joint, RevoluteJoint)
            lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
            # Each door opens towards whichever of its limits is not zero.
            angle = np.clip((-1 if abs(lo) > abs(hi) else 1) * np.radians(deg), lo, hi)
            joint.set_angle(ctx, angle)
        parked = 0
        bodies = list(self.objects.values()) + [b for b, _ in self.distractors]
        poses = list(scene["objects"].values()) + list(scene["distractors"])
        for body, X in zip(bodies, poses):
            if X is None:
                X = RigidTransform(_PARKED + [parked, 0, 0])
                parked += 1
            plant.SetFreeBodyPose(ctx, body, X)
        self.sensor.SetX_PB(self.sensor_context, scene["X_WC"])
        rgba = self.sensor.color_image_output_port().Eval(self.sensor_context)
        label = self.sensor.label_image_output_port().Eval(self.sensor_context)
        return (np.array(rgba.data)[:, :, :3].copy(), np.array(label.data)[:, :, 0].copy())

    def labels_of(self, scene: dict, label_image: np.ndarray) -> dict:
        X_CW = scene["X_WC"].inverse()
        out = {}
        for name in OBJECT_NAMES:
            X_WO = scene["objects"][name]
            if X_WO is None:
                out[name] = {"present": False}
                continue
            X_CO = X_CW.multiply(X_WO)
            pixels, fraction = visibility(label_image, self.labels[name], name, X_CO,
                                          self.camera_info)
            out[name] = {"present": True, "X_CO": X_CO.GetAsMatrix4().tolist(),
                         "keypoints": keypoints_2d(name, X_CO, self.camera_info).tolist(),
                         "visible_pixels": pixels, "visibility": round(fraction, 4)}
        return out


# --- The dataset ---------------------------------------------------------------------------------


def _render_chunk(args) -> list[dict]:
    """Renders samples [first, last) of chunk `c` into `out` (one process's share)."""
    out, seed, c, first, last, r, textures, camera_name, setup = args
    rng = np.random.default_rng([seed, c])
    # One renderer (lights, background, distractor set) per chunk: building it is the slow
    # part, placing things is not.
    renderer = _SceneRenderer(rng, r, textures, estimator_camera(camera_name, setup), setup)
    samples = []
    for i in range(first, last):
        scene = renderer.sample(rng)
        rgb, label = renderer.render(scene)
        cv2.imwrite(str(out / "images" / f"{i:06d}.png"), rgb[:, :, ::-1])
        cv2.imwrite(str(out / "labels" / f"{i:06d}.png"), label.astype(np.uint16))
        samples.append({"image": f"images/{i:06d}.png", "label_image": f"labels/{i:06d}.png",
                        "X_WC": scene["X_WC"].GetAsMatrix4().tolist(),
                        "objects": renderer.labels_of(scene, label)})
    return samples, renderer.labels


def generate(out: str | Path, num_images: int, seed: int = 0, *,
             camera_name: str = ESTIMATOR_CAMERA, chunk: int = 16,
             randomization: Randomization | None = None, workers: int = 1,
             progress: bool = True, setup: str = "cabinet") -> dict:
    """Renders `num_images` samples into `out`: `images/{i:06d}.png` (RGB),
    `labels/{i:06d}.png` (the label image, 16-bit) and `labels.json` (camera, object order,
    per sample X_WC and per object its labels). Sample i depends only on `seed`, `chunk` and
    i (not on `workers`), so a larger dataset starts with a smaller one. Returns the labels."""
    out = Path(out)
    r = randomization or Randomization()
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    textures = _random_textures(out / "textures", np.random.default_rng([seed, 1 << 30]))
    jobs = [(out, seed, c, c * chunk, min(num_images, (c + 1) * chunk), r, textures,
             camera_name, setup) for c in range((num_images + chunk - 1) // chunk)]
    start = time.perf_counter()
    samples, labels = [], None
    with tqdm(total=num_images, desc="rendering scenes", unit="img",
              disable=not progress) as bar:
        if workers > 1:
            import multiprocessing

            # Fresh processes: a forked VTK/EGL context is not safe to reuse.
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for chunk_samples, labels in pool.imap(_render_chunk, jobs):
                    samples += chunk_samples
                    bar.update(len(chunk_samples))
        else:
            for job in jobs:
                chunk_samples, labels = _render_chunk(job)
                samples += chunk_samples
                bar.update(len(chunk_samples))
    info = make_camera_info(estimator_camera(camera_name, setup))
    data = {"meta": {"version": DATA_VERSION, "seed": seed, "num_images": num_images,
                     "chunk": chunk, "camera_name": camera_name,
                     "camera_info": [info.width(), info.height(), info.focal_x(),
                                     info.focal_y(), info.center_x(), info.center_y()],
                     "object_names": list(OBJECT_NAMES), "render_labels": labels,
                     "randomization": dataclasses.asdict(r)},
            "samples": samples}
    if setup != "cabinet":
        # (Only then: the cabinet's labels, and its cache, stay as they were before setups.)
        data["meta"]["setup"] = setup
    (out / "labels.json").write_text(json.dumps(data))
    # Kept out of labels.json, which is the same for the same seed.
    data["seconds"] = round(time.perf_counter() - start, 1)
    return data


def dataset_setup(data: dict) -> str:
    """The setup a dataset (`generate`'s labels) was rendered in."""
    return data["meta"].get("setup", "cabinet")


def load(folder: str | Path) -> dict:
    """Reads a dataset written by `generate`."""
    return json.loads((Path(folder) / "labels.json").read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--setup", choices=SETUPS, default="cabinet")
    args = parser.parse_args()
    data = generate(args.out, args.images, args.seed, workers=args.workers, setup=args.setup)
    print(f"wrote {args.images} samples to {args.out} in {data['seconds']} s")


if __name__ == "__main__":
    main()
