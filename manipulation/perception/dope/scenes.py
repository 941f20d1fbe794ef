"""Seeded random scenes of a station setup for the DOPE-like estimator, rendered with labels.

Each scene is one image of the workstation (`setup`: "cabinet" or "clutter_bins") from (near)
the estimator's camera, rendered by Drake's VTK RgbdSensor with that camera's intrinsics. In
the cabinet setup the six YCB objects rest on the table, the cabinet floor and its shelves; in
the clutter setup they lie in the bins, dropped on each other in piles, tilted against each
other and against the walls (`_drop_into_bin`; the surfaces and how things lie on them are
`placement.py`). Some float at random poses; the iiwa and WSG stand in random joint
configurations as occluders. Domain randomisation, as in DOPE's training data: distractor
shapes with random colours and generated textures, random lights (number, type, direction,
intensity, colour), a random background colour, and a few cm and degrees of camera jitter.
Every scene's labels are exact (`keypoints.py`): per object its pose X_CO, the 8 corners and the
centroid of its cuboid projected to pixels, and how much of it is visible.
"""

from __future__ import annotations

import dataclasses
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
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import LoadModelDirectivesFromString, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import RgbdSensor

from manipulation.models import YCB_OBJECTS, add_package_paths, ycb_url
from manipulation.perception.dope.keypoints import (
    OBJECT_NAMES,
    keypoints_2d,
    make_camera_info,
    project,
    visibility,
)
from manipulation.perception.dope.placement import (
    _bin_surfaces,
    _dropped_rotation,
    _resting_rotation,
    _support_surfaces,
)
from manipulation.station import DEFAULT_IIWA_POSITION, SETUP_DIR, Camera

# Where the spot lights of the randomised scenes point, in each setup.
_LIGHT_TARGET = {"cabinet": (0.9, 0.0, 0.2), "clutter_bins": (-0.15, -0.63, 0.1)}
# Where objects that are not in a sample wait: far outside the camera's clipping range.
_PARKED = np.array([0.0, 0.0, -50.0])
# How things are placed: tries per object, the free height kept under a level's ceiling (m),
# the gap between footprints (m), how high above its support a thing starts (m), and, in a bin,
# how much footprints must overlap (a fraction of their radii) for one to lie on the other.
PLACEMENT_TRIES = 30
HEADROOM = 0.01
FOOTPRINT_GAP = 0.005
LIFT = 0.0005
PILE_OVERLAP = 0.8
# A floating object: at a pixel within FLOATING_IMAGE_SPAN of the image (fractions of its width
# and height), FLOATING_DEPTH (m) along that pixel's ray.
FLOATING_IMAGE_SPAN = (0.1, 0.9)
FLOATING_DEPTH = (0.35, 1.3)
MIN_VIEW_DEPTH = 0.2  # m: nearer the camera than this, a placement is not in view
# The arm's random configurations span ARM_RANGE of each joint's limits; the WSG's fingers
# are up to WSG_HALF_OPENING (m) each from the centre; "wide open" doors are at WIDE_OPEN_DEG.
ARM_RANGE = 0.8
WSG_HALF_OPENING = 0.055
WIDE_OPEN_DEG = 90.0
# Distractors are visual only (nothing is simulated), but a body needs an inertia (kg, m).
DISTRACTOR_MASS = 0.1
DISTRACTOR_RADIUS = 0.05
# The random lights: a head lamp tinted by up to LIGHT_TINT, tilted by up to HEAD_LAMP_TILT
# (the direction's x and y, z = 1), of HEAD_LAMP_INTENSITY; the others of LIGHT_INTENSITY,
# pointing down by LIGHT_DOWN (-z of the direction), the point and spot lights in the box
# LIGHT_POSITION (m) with a linear attenuation up to LIGHT_ATTENUATION, the spots' cones
# SPOT_CONE_DEG wide.
LIGHT_TINT = 0.35
HEAD_LAMP_TILT = 0.4
HEAD_LAMP_INTENSITY = (0.35, 1.0)
LIGHT_INTENSITY = (0.3, 1.0)
LIGHT_DOWN = (0.2, 1)
LIGHT_POSITION = ((-0.3, 1.2), (-0.8, 0.8), (0.5, 2.0))
LIGHT_ATTENUATION = 0.3
SPOT_CONE_DEG = (25, 70)


@dataclasses.dataclass
class Randomization:
    """The knobs of the scene and appearance randomisation (probabilities and ranges)."""

    p_object_present: float = 0.85
    p_object_floating: float = 0.1  # a random pose in the air instead of resting
    p_default_look: float = 0.3  # the station's own lights and background
    p_default_arm: float = 0.35  # the arm at the cabinet setup's default pose
    p_doors_wide_open: float = 0.7  # both doors at 90 deg, as in the scenario
    door_open_deg: tuple = (40.0, 90.0)
    num_distractors: tuple = (0, 9)  # per scene (a chunk has the maximum)
    p_distractor_floating: float = 0.5
    p_distractor_textured: float = 0.5
    distractor_size: tuple = (0.02, 0.14)  # m
    num_lights: tuple = (1, 3)
    camera_jitter_m: float = 0.03
    camera_jitter_deg: float = 3.0


def _random_rotation(rng: np.random.Generator) -> RotationMatrix:
    q = rng.normal(size=4)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q)))


def random_textures(
    folder: Path, rng: np.random.Generator, n: int = 24, size: int = 128
) -> list[str]:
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
            img = np.zeros((size, size, 3)) + c1
            for _ in range(int(rng.integers(5, 25))):
                centre = tuple(int(v) for v in rng.integers(0, size, 2))
                cv2.circle(
                    img,
                    centre,
                    int(rng.integers(4, size // 4)),
                    tuple(float(v) for v in rng.uniform(0, 255, 3)),
                    -1,
                )
        path = folder / f"texture_{i:02d}.png"
        cv2.imwrite(str(path), np.clip(img, 0, 255).astype(np.uint8))
        paths.append(str(path))
    return paths


def _random_light_params(
    rng, r: Randomization, target=_LIGHT_TARGET["cabinet"]
) -> RenderEngineVtkParams:
    if rng.random() < r.p_default_look:
        return RenderEngineVtkParams()  # the station's renderer: one head lamp

    # VTK's Phong shading has no ambient light, so a surface that faces no light is black:
    # keep a (dimmer, tinted, tilted) head lamp and add lights around the scene to it.
    def tint():
        return Rgba(*np.clip(1.0 - rng.uniform(0, LIGHT_TINT, 3), 0, 1), 1.0)

    lights = [
        LightParameter(
            type="directional",
            frame="camera",
            color=tint(),
            intensity=float(rng.uniform(*HEAD_LAMP_INTENSITY)),
            direction=np.array([*rng.uniform(-HEAD_LAMP_TILT, HEAD_LAMP_TILT, 2), 1.0]),
        )
    ]
    for _ in range(int(rng.integers(r.num_lights[0], r.num_lights[1] + 1)) - 1):
        kind = str(rng.choice(["directional", "point", "spot"]))
        light = LightParameter(
            type=kind, frame="world", color=tint(), intensity=float(rng.uniform(*LIGHT_INTENSITY))
        )
        # From above, mostly: a direction in the lower hemisphere (the way the light goes).
        light.direction = np.array(
            [rng.uniform(-1, 1), rng.uniform(-1, 1), -rng.uniform(*LIGHT_DOWN)]
        )
        if kind != "directional":
            light.position = np.array(
                [
                    rng.uniform(*LIGHT_POSITION[0]),
                    rng.uniform(*LIGHT_POSITION[1]),
                    rng.uniform(*LIGHT_POSITION[2]),
                ]
            )
            light.attenuation_values = np.array([1.0, rng.uniform(0, LIGHT_ATTENUATION), 0.0])
        if kind == "spot":
            light.direction = np.array(target) - light.position  # at the setup's objects
            light.cone_angle = float(rng.uniform(*SPOT_CONE_DEG))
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


class SceneRenderer:
    """One diagram of the workstation `setup` with a fixed renderer (lights, background) and a
    fixed set of distractors; each `render` call places everything anew."""

    def __init__(
        self, rng, r: Randomization, textures: list[str], camera: Camera, setup: str = "cabinet"
    ):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.0), builder)
        parser = Parser(plant)
        add_package_paths(parser)
        # The station's own setup files, so the table, the cabinet and the bins stand where it
        # has them.
        setups = SETUP_DIR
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
            body = plant.AddRigidBody(
                f"distractor_{i}",
                instance,
                SpatialInertia.SolidSphereWithMass(DISTRACTOR_MASS, DISTRACTOR_RADIUS),
            )
            props = PerceptionProperties()
            props.AddProperty("phong", "diffuse", Rgba(*rng.uniform(0, 1, 3), 1.0))
            if rng.random() < r.p_distractor_textured:
                props.AddProperty(
                    "phong", "diffuse_map", textures[int(rng.integers(len(textures)))]
                )
            geometry = GeometryInstance(RigidTransform(), shape, f"distractor_{i}")
            geometry.set_perception_properties(props)
            plant.RegisterVisualGeometry(body, geometry)
            self.distractors.append((body, (radius, half_height)))
        plant.Finalize()
        scene_graph.AddRenderer(
            "vtk", MakeRenderEngineVtk(_random_light_params(rng, r, _LIGHT_TARGET[setup]))
        )
        self.camera_info = make_camera_info(camera)
        k = camera.intrinsics
        core = RenderCameraCore(
            "vtk", self.camera_info, ClippingRange(*k.clipping), RigidTransform()
        )
        self.X_WC0 = camera.pose.to_rigid_transform()
        self.sensor = builder.AddSystem(
            RgbdSensor(
                scene_graph.world_frame_id(),
                self.X_WC0,
                ColorRenderCamera(core, False),
                DepthRenderCamera(core, DepthRange(*k.depth_range)),
            )
        )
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
            self.doors = [plant.GetJointByName(n) for n in ("left_door_hinge", "right_door_hinge")]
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
        X_C0C = RigidTransform(
            AngleAxis(angle, axis / np.linalg.norm(axis)),
            rng.uniform(-r.camera_jitter_m, r.camera_jitter_m, 3),
        )
        return self.X_WC0.multiply(X_C0C)

    def _in_view(self, X_WC, p_W, margin=0.05) -> bool:
        p_C = X_WC.inverse().multiply(p_W)
        if p_C[2] < MIN_VIEW_DEPTH:
            return False
        ((u, v),) = project(self.camera_info, p_C[None])
        w, h = self.camera_info.width(), self.camera_info.height()
        return -margin * w < u < (1 + margin) * w and -margin * h < v < (1 + margin) * h

    def _floating_pose(self, rng, X_WC) -> RigidTransform:
        """A random pose in front of the camera, along a random pixel's ray."""
        w, h = self.camera_info.width(), self.camera_info.height()
        lo, hi = FLOATING_IMAGE_SPAN
        u, v = rng.uniform(lo * w, hi * w), rng.uniform(lo * h, hi * h)
        z = rng.uniform(*FLOATING_DEPTH)
        p_C = np.array(
            [
                (u - self.camera_info.center_x()) / self.camera_info.focal_x() * z,
                (v - self.camera_info.center_y()) / self.camera_info.focal_y() * z,
                z,
            ]
        )
        return RigidTransform(_random_rotation(rng), X_WC.multiply(p_C))

    def _place_on_surface(self, rng, X_WC, placed, dims=None, extent=None):
        """A resting pose on a random surface, clear of what is `placed` there already
        ([(surface name, x, y, radius)]); None if there is no room after a few tries."""
        weights = np.array([s.weight for s in self.surfaces])
        for _ in range(PLACEMENT_TRIES):
            s = self.surfaces[rng.choice(len(self.surfaces), p=weights / weights.sum())]
            if dims is not None:
                R, half_height, rad = _resting_rotation(rng, dims)
            else:
                R = RotationMatrix.MakeZRotation(rng.uniform(-np.pi, np.pi))
                rad, half_height = extent
            if 2 * half_height > s.clearance - HEADROOM:
                continue
            if s.x[1] - s.x[0] < 2 * rad or s.y[1] - s.y[0] < 2 * rad:
                continue
            x = rng.uniform(s.x[0] + rad, s.x[1] - rad)
            y = rng.uniform(s.y[0] + rad, s.y[1] - rad)
            if any(
                n == s.name and np.hypot(x - px, y - py) < rad + pr + FOOTPRINT_GAP
                for n, px, py, pr, *_ in placed
            ):
                continue
            p = np.array([x, y, s.z + half_height + LIFT])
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
        for _ in range(PLACEMENT_TRIES):
            s = self.surfaces[rng.choice(len(self.surfaces), p=weights / weights.sum())]
            R, half_height, rad = _dropped_rotation(rng, dims)
            # The centre at least the smaller half-side from the walls (a face against one).
            margin = min(0.5 * min(np.delete(np.asarray(dims), np.argmax(dims))), rad)
            x = rng.uniform(s.x[0] + margin, s.x[1] - margin)
            y = rng.uniform(s.y[0] + margin, s.y[1] - margin)
            z = s.z
            for n, px, py, pr, top in placed:
                if n == s.name and np.hypot(x - px, y - py) < PILE_OVERLAP * (rad + pr):
                    z = max(z, top)
            p = np.array([x, y, z + half_height + LIFT])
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
            q = rng.uniform(ARM_RANGE * lo, ARM_RANGE * hi)
        half = rng.uniform(0, WSG_HALF_OPENING)
        doors = []
        if self.doors:
            doors = (
                [WIDE_OPEN_DEG, WIDE_OPEN_DEG]
                if rng.random() < r.p_doors_wide_open
                else list(rng.uniform(*r.door_open_deg, 2))
            )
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
        return dict(
            X_WC=X_WC,
            q_iiwa=q,
            wsg_half=half,
            doors_deg=doors,
            objects=objects,
            distractors=distractors,
        )

    # Rendering --------------------------------------------------------------------------------

    def render(self, scene: dict) -> tuple[np.ndarray, np.ndarray]:
        """(RGB image (H, W, 3) uint8, label image (H, W) int16) of `scene`."""
        plant, ctx = self.plant, self.plant_context
        plant.SetPositions(ctx, self.iiwa, scene["q_iiwa"])
        plant.SetPositions(ctx, self.wsg, [-scene["wsg_half"], scene["wsg_half"]])
        for joint, deg in zip(self.doors, scene["doors_deg"], strict=False):
            assert isinstance(joint, RevoluteJoint)
            lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
            # Each door opens towards whichever of its limits is not zero.
            angle = np.clip((-1 if abs(lo) > abs(hi) else 1) * np.radians(deg), lo, hi)
            joint.set_angle(ctx, angle)
        parked = 0
        bodies = list(self.objects.values()) + [b for b, _ in self.distractors]
        poses = list(scene["objects"].values()) + list(scene["distractors"])
        for body, X in zip(bodies, poses, strict=False):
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
            pixels, fraction = visibility(
                label_image, self.labels[name], name, X_CO, self.camera_info
            )
            out[name] = {
                "present": True,
                "X_CO": X_CO.GetAsMatrix4().tolist(),
                "keypoints": keypoints_2d(name, X_CO, self.camera_info).tolist(),
                "visible_pixels": pixels,
                "visibility": round(fraction, 4),
            }
        return out
