"""Exercise perception/segmentation: write PoseRefinement's segmentations of the mustard bottle
and of the far potted meat can.

The student writes two functions with the signature every segmentation has (see
`manipulation/perception/segmentation.py`),

    segment_mustard(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)
    segment_potted_meat(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)

and hands them over as the dict PoseRefinement takes, `SEGMENTATIONS = {"006_mustard_bottle":
segment_mustard, "010_potted_meat_can": segment_potted_meat}` (the probe's kind "functions").
They are graded against the thesis's segmentations, the library's `segment_mustard_by_colour`
and `segment_potted_meat_near_shelf`, which the student's may not use (nor the library's
building blocks that would do the exercise: the box, the yellow test, the outlier removal).

Scenes (`cabinet_scenes`, rendered by `references --inputs`, three cameras at 160 x 120 as in
`autograder/scenes.py`): the cabinet scenario with every object nudged (1 to 2 cm in the
horizontal plane, 4 to 12 degrees about the vertical), and the same with the mustard and the
potted meat moved elsewhere. Scenarios: per scene, a near guess (about 2 cm and 10 degrees
from the true pose) and a far one (about 9 cm sideways and 10 degrees: the default box then
holds the wrong points); each off by a secret factor within 15 % of that, so that the guesses
do not pin the true pose down.

The ground truth is secret. The scenes' poses and the guesses' directions are drawn from a
secret seed (`truth/scene_seed`), drawn from the OS's entropy the first time the inputs are
made, and stored only in the references (`autograder/references/`, hidden from the sandbox;
`references --inputs` reads it back from there, so the inputs and references reproduce byte for
byte; delete both perception references, or set AUTOGRADER_NEW_SECRETS=1, to draw a new one).
The public input set holds what the probe hands to the student's code: the depth and colour
images, the cameras' poses and intrinsics, the model points and the guesses. The label images
and the true poses (`truth/...`) are in this exercise's references only, and everything that
needs them is scored in `grade`, in the grader's process. (The perception/icp exercise shares
the scenes and keeps the seed and the true poses in its references too.) Where the references
cannot be read (a self-check inside the sandbox, or without the course's references), the
self-check measures against the reference segmentation's points and refined poses instead of
the truth, and says so.

Per object and scenario the probe calls the student's function on the scene cloud (the
stored images unprojected in numpy, as PoseRefinement receives them: finite points only), and
runs PoseRefinement with it (the library's default alignment) from the guess. The grader maps
the returned points to the scene cloud and scores, against the object's true points (its label
in the secret label images), the recall and precision relative to the reference segmentation's, and
the refined pose's ADD-S relative to the reference's. The reference-time `reduce` also stores
what the common mistakes keep (a box too small, the hue in degrees, no outlier removal, the
shelf kept, the box not enlarged, ...), so that feedback can name the one a submission made.
"""

from __future__ import annotations

import functools

import numpy as np

from autograder.checks import POSITION_TOL, cm, match
from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.secrets import (
    SCENE_SEED,
    SECRET_REFERENCES,
    no_secret_note,
    secret_seed,
    stored_references,
    variant_secret,
)

MUSTARD, MEAT = "006_mustard_bottle", "010_potted_meat_can"
OBJECTS = (MUSTARD, MEAT)
SHORT = {MUSTARD: "mustard", MEAT: "meat"}
LABELS = {MUSTARD: "the mustard bottle", MEAT: "the potted meat can"}
NOUN = {MUSTARD: "bottle", MEAT: "can"}
MODEL_POINTS = 2000  # as MakePoseRefinement samples them

# --- The scenes (shared with perception/icp) ----------------------------------------------------

SCENE_SET = "cabinet_scenes"
SCENES = ("cabinet", "moved")  # every object nudged; the same with the mustard and meat moved
ALL_OBJECTS = (
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "003_cracker_box",
    "004_sugar_box",
    "010_potted_meat_can",
    "009_gelatin_box",
)
WIDTH, HEIGHT, SHRINK = 160, 120, 4
CABINET_SHELF_TOPS_Z = (0.0233, 0.29165, 0.55395)  # as manipulation.perception.segmentation
NUDGE = (0.01, 0.02)  # m: how far every object is moved in the horizontal plane
NUDGE_YAW = (4.0, 12.0)  # degrees: how far it is turned about the vertical, either way
# A student's variant nudges further, so that two students' scenes seldom share a pose.
VARIANT_NUDGE, VARIANT_NUDGE_YAW = (0.025, 0.05), (10.0, 30.0)
# perception/icp's diagram: its objects, and their guesses `guess/diagram/{object}` (m, degrees)
DIAGRAM_OBJECTS = ("003_cracker_box", "004_sugar_box", "005_tomato_soup_can", "009_gelatin_box")
DIAGRAM_GUESS = (0.02, 10.0)
# Each guess is off by its distance and 10 degrees, each times a secret factor within 1 +- this,
# in secret directions: the guesses of an object do not pin its true pose down.
GUESS_SPREAD = 0.15

# scenario: (scene, {object: (distance m, horizontal only)})
SCENARIOS = {
    "cabinet_near": ("cabinet", {MUSTARD: (0.02, False), MEAT: (0.02, False)}),
    "cabinet_far": ("cabinet", {MUSTARD: (0.09, True), MEAT: (0.09, True)}),
    "moved_near": ("moved", {MUSTARD: (0.02, False), MEAT: (0.02, False)}),
    "moved_far": ("moved", {MUSTARD: (0.09, True), MEAT: (0.09, True)}),
}


def perturbed(
    X_WM: np.ndarray, distance: float, horizontal: bool, seed, angle_deg: float = 10.0
) -> np.ndarray:
    """The 4x4 pose X_WM moved by exactly `distance` (m; in the horizontal plane if
    `horizontal`) and turned by `angle_deg` about its own origin, in seeded directions."""
    rng = np.random.default_rng(seed)
    u, axis = rng.normal(size=(2, 3))
    if horizontal:
        u[2] = 0.0
    axis = axis / np.linalg.norm(axis)
    a = np.radians(angle_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
    X = np.eye(4)
    X[:3, :3] = X_WM[:3, :3] @ R
    X[:3, 3] = X_WM[:3, 3] + distance * u / np.linalg.norm(u)
    return X


# --- The secret (trusted side only: `references`, and a self-check where it can be read) --------

_rendered: dict[tuple, tuple] = {}  # (seed, variant): (public, secret) rendered in this process


def scene_secret() -> dict | None:
    """The scenes' ground truth (keys `truth/...`: the seed, `truth/{scene}/{object}` X_WO 4x4,
    `truth/{scene}/{camera}/label` label images, `truth/{scene}/label/{object}` the objects'
    labels), or None where it cannot be read. Rendered in this process (`references --inputs`),
    else as stored in the segmentation's references, else rendered again from the seed."""
    seed = secret_seed(SCENE_SEED, SECRET_REFERENCES)
    if seed is None:
        return None
    if (seed, False) in _rendered:
        return _rendered[(seed, False)][1]
    stored = stored_references("perception__segmentation")
    secret = {k: v for k, v in stored.items() if k.startswith("truth/")}
    if (
        SCENE_SEED in secret
        and int(secret[SCENE_SEED]) == seed
        and all(f"truth/{scene}/{name}" in secret for scene in SCENES for name in ALL_OBJECTS)
    ):
        return secret
    return _render(seed)[1]


def _nudged_poses(scenario, rng, moved: bool, nudge=NUDGE, nudge_yaw=NUDGE_YAW):
    from manipulation.station import Pose

    for m in scenario.manipulands:
        x, y, z = m.pose.xyz
        roll, pitch, yaw = m.pose.rpy_deg
        d, a = rng.uniform(*nudge), rng.uniform(-np.pi, np.pi)
        turn = rng.choice([-1.0, 1.0]) * rng.uniform(*nudge_yaw)
        m.pose = Pose(
            xyz=[x + d * np.cos(a), y + d * np.sin(a), z], rpy_deg=[roll, pitch, yaw + turn]
        )
        if moved and m.model == MUSTARD:
            m.pose = Pose(
                xyz=[rng.uniform(0.45, 0.6), rng.uniform(0.1, 0.25), 0.0753],
                rpy_deg=[-90.0, 0.0, rng.uniform(-180, 180)],
            )
        elif moved and m.model == MEAT:
            m.pose = Pose(
                xyz=[rng.uniform(0.86, 0.94), rng.uniform(-0.14, -0.02), 0.3330],
                rpy_deg=[-90.0, 0.0, rng.uniform(-180, 180)],
            )


def render_cabinet_scenes() -> dict[str, np.ndarray]:
    """The public input set `cabinet_scenes` (`references --inputs`): keys
    `{scene}/{camera}/depth|rgb|X_WC|intrinsics` (as scenes.render_station_images),
    `model/{object}` (the model points PoseRefinement uses), `guess/{scenario}/{object}` and
    `guess/diagram/{object}` (4x4 initial guesses). No label image, no true pose."""
    return _render(secret_seed(SCENE_SEED, SECRET_REFERENCES, create=True))[0]


def _render(seed: int, variant: bool = False) -> tuple[dict, dict]:
    """(public, secret) arrays of the scenes of secret seed `seed` (trusted side only); a
    student's `variant` nudges the objects further (VARIANT_NUDGE)."""
    if (seed, variant) in _rendered:
        return _rendered[(seed, variant)]
    nudge = (VARIANT_NUDGE, VARIANT_NUDGE_YAW) if variant else (NUDGE, NUDGE_YAW)
    from manipulation.models import YCB_OBJECTS
    from manipulation.perception import camera_info, model_point_cloud
    from manipulation.station import (
        CameraIntrinsics,
        LoadScenario,
        MakeManipulationStation,
        ScenarioError,
        default_cameras,
    )

    public, secret = {}, {SCENE_SEED: np.array(seed, dtype=np.int64)}
    for k, scene in enumerate(SCENES):
        for attempt in range(100):  # poses drawn again until no object starts inside another
            scenario = LoadScenario(filename="cabinet")
            _nudged_poses(
                scenario, np.random.default_rng((seed, k, attempt)), scene == "moved", *nudge
            )
            cameras = default_cameras("cabinet")
            for camera in cameras:
                c = camera.intrinsics
                camera.intrinsics = CameraIntrinsics(
                    width=WIDTH,
                    height=HEIGHT,
                    fx=c.fx / SHRINK,
                    fy=c.fy / SHRINK,
                    clipping=c.clipping,
                    depth_range=c.depth_range,
                )
            scenario.cameras = cameras
            try:
                station = MakeManipulationStation(scenario)
                break
            except ScenarioError:
                continue
        else:
            raise RuntimeError(f"could not place the objects of scene {scene!r}")
        context = station.CreateDefaultContext()
        for camera in cameras:
            name = camera.name
            port = f"camera_{name}_"
            public[f"{scene}/{name}/depth"] = np.array(
                station.GetOutputPort(port + "depth_image").Eval(context).data[:, :, 0],
                dtype=np.float32,
            )
            public[f"{scene}/{name}/rgb"] = np.array(
                station.GetOutputPort(port + "rgb_image").Eval(context).data[:, :, :3],
                dtype=np.uint8,
            )
            secret[f"truth/{scene}/{name}/label"] = np.array(
                station.GetOutputPort(port + "label_image").Eval(context).data[:, :, 0],
                dtype=np.int16,
            )
            public[f"{scene}/{name}/X_WC"] = station.camera_pose(name).GetAsMatrix4()
            info = camera_info(camera.intrinsics)
            public[f"{scene}/{name}/intrinsics"] = np.array(
                [
                    info.width(),
                    info.height(),
                    info.focal_x(),
                    info.focal_y(),
                    info.center_x(),
                    info.center_y(),
                ],
                dtype=np.float64,
            )
        plant = station.plant()
        plant_context = plant.GetMyContextFromRoot(context)
        for m in scenario.manipulands:
            body = plant.GetBodyByName(YCB_OBJECTS[m.model]["body"])
            secret[f"truth/{scene}/{m.model}"] = plant.EvalBodyPoseInWorld(
                plant_context, body
            ).GetAsMatrix4()
            secret[f"truth/{scene}/label/{m.model}"] = np.array(int(body.index()), dtype=np.int16)
    for name in ALL_OBJECTS:
        public[f"model/{name}"] = model_point_cloud(name, MODEL_POINTS)
    rng = np.random.default_rng((seed, len(SCENES)))

    def guess(X, distance, horizontal, angle):
        d, a = distance * rng.uniform(1 - GUESS_SPREAD, 1 + GUESS_SPREAD, 2)
        return perturbed(X, d, horizontal, int(rng.integers(1 << 62)), angle * a)

    for scenario, (scene, guesses) in SCENARIOS.items():
        for name, (distance, horizontal) in guesses.items():
            public[f"guess/{scenario}/{name}"] = guess(
                secret[f"truth/{scene}/{name}"], distance, horizontal, 10.0
            )
    for name in DIAGRAM_OBJECTS:
        public[f"guess/diagram/{name}"] = guess(
            secret[f"truth/cabinet/{name}"], DIAGRAM_GUESS[0], False, DIAGRAM_GUESS[1]
        )
    _rendered[(seed, variant)] = (public, secret)
    return public, secret


def scene_cameras(inputs, scene: str) -> list[str]:
    names = []
    for key in inputs:
        parts = key.split("/")
        if len(parts) == 3 and parts[0] == scene and parts[2] == "depth":
            names.append(parts[1])
    return names


def scene_cloud(inputs, scene: str, secret: dict | None = None):
    """The scene's points as PoseRefinement receives them: every camera's valid pixels
    unprojected into the world frame (stored as float32, as in a PointCloud), the cameras one
    after the other, row by row: (p_W (3, N) float64, colors (3, N) uint8[, labels (N,), each
    point's label from the secret label images, if `secret` is given])."""
    points, colours, labels = [], [], []
    for camera in scene_cameras(inputs, scene):
        depth = inputs[f"{scene}/{camera}/depth"].reshape(-1).astype(np.float64)
        w, h, fx, fy, cx, cy = (float(v) for v in inputs[f"{scene}/{camera}/intrinsics"])
        i = np.arange(depth.size)
        u, v = (i % int(w)).astype(float), (i // int(w)).astype(float)
        ok = np.isfinite(depth) & (depth > 0)
        p_C = np.vstack([(u - cx) * depth / fx, (v - cy) * depth / fy, depth])[:, ok]
        X = inputs[f"{scene}/{camera}/X_WC"]
        points.append((X[:3, :3] @ p_C + X[:3, 3:4]).astype(np.float32))
        colours.append(inputs[f"{scene}/{camera}/rgb"].reshape(-1, 3).T[:, ok])
        if secret is not None:
            labels.append(secret[f"truth/{scene}/{camera}/label"].reshape(-1)[ok])
    p_W = np.hstack(points).astype(np.float64)
    colors = np.ascontiguousarray(np.hstack(colours), dtype=np.uint8)
    if secret is not None:
        return p_W, colors, np.hstack(labels)
    return p_W, colors


def point_cloud(p_W, colors):
    """A Drake PointCloud with xyzs and rgbs (kernel side)."""
    from pydrake.perception import BaseField, Fields, PointCloud

    cloud = PointCloud(p_W.shape[1], Fields(BaseField.kXYZs | BaseField.kRGBs))
    cloud.mutable_xyzs()[:] = p_W
    cloud.mutable_rgbs()[:] = colors
    return cloud


def add_s(X_true: np.ndarray, X_est: np.ndarray, p_M: np.ndarray) -> float:
    """ADD-S (m): the mean distance from each model point at X_est to the closest model point
    at X_true (numpy and scipy only, for the parent)."""
    from scipy.spatial import cKDTree

    p_true = X_true[:3, :3] @ p_M + X_true[:3, 3:4]
    p_est = X_est[:3, :3] @ p_M + X_est[:3, 3:4]
    distances, _ = cKDTree(p_true.T).query(p_est.T)
    return float(distances.mean())


def refine(segment, align, name, p_W, colors, p_M, X_init):
    """The refined pose (4x4) and the segmented cloud's size from PoseRefinement, with `segment`
    (and `align`; None: the defaults) for object `name`, its point_cloud and pose_bundle inputs
    fed by constant sources (kernel side)."""
    from pydrake.common.value import Value
    from pydrake.math import RigidTransform
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource

    from manipulation.perception import ObjectModel, PoseRefinement

    builder = DiagramBuilder()
    refinement = builder.AddNamedSystem(
        "pose_refinement", PoseRefinement({name: ObjectModel(p_M, segment, align)})
    )
    cloud = builder.AddNamedSystem(
        "point_cloud", ConstantValueSource(Value(point_cloud(p_W, colors)))
    )
    bundle = builder.AddNamedSystem(
        "pose_bundle", ConstantValueSource(Value({name: RigidTransform(X_init)}))
    )
    builder.Connect(cloud.get_output_port(), refinement.GetInputPort("point_cloud"))
    builder.Connect(bundle.get_output_port(), refinement.GetInputPort("pose_bundle"))
    builder.ExportOutput(refinement.GetOutputPort("refined_pose_bundle"), "refined")
    builder.ExportOutput(refinement.GetOutputPort(f"segmented_point_cloud_{name}"), "segmented")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    X = diagram.GetOutputPort("refined").Eval(context)[name]
    segmented = diagram.GetOutputPort("segmented").Eval(context)
    return np.asarray(X.GetAsMatrix4(), dtype=np.float64), segmented.size()


# --- Models of the common mistakes (reference time) ---------------------------------------------

MISTAKES = {
    MUSTARD: {
        "box_only": "you kept everything in the box around the guess: keep only its yellow "
        "points (the table, the cabinet and the door are in the box too)",
        "small_box": "your box is too small: its half-width must be the model's largest "
        "dimension (the longest side of p_M's bounding box), not half of it, or a "
        "far guess cuts the bottle off",
        "hue_degrees": "your hue range is in degrees, but OpenCV's hue is half the angle (0 to "
        "179): yellow is 18 to 32 there, not 36 to 64",
        "no_outliers": "you did not remove the statistical outliers: drop the points whose mean "
        "distance to their 20 nearest neighbours is more than 2 standard "
        "deviations above the average",
    },
    MEAT: {
        "box_only": "you kept everything in the box around the guess: keep only the points "
        "above the shelf the can stands on, and no higher than the can can reach",
        "not_enlarged": "your box is not enlarged: the guess is far off, so take a box 2.5 "
        "times the model's largest dimension around it",
        "shelf_kept": "you kept the shelf: keep only points higher than the shelf's top by the "
        "clearance (3 mm)",
        "no_top": "you kept points high above the shelf: keep only points less than the can's "
        "largest dimension above the shelf's top",
    },
}


def _largest_dimension(p_M):
    return float(np.max(p_M.max(axis=1) - p_M.min(axis=1)))


def _in_box(p_W, center, half_width):
    return np.all(np.abs(p_W - np.reshape(center, (3, 1))) <= half_width, axis=0)


def mistake_mask(name, mistake, p_W, colors, p_M, X_init) -> np.ndarray:
    """Which scene points the segmentation with `mistake` keeps (reference time)."""
    from manipulation.perception.segmentation import (
        is_yellow,
        remove_statistical_outliers,
        shelf_below,
    )

    extent = _largest_dimension(p_M)
    center = X_init[:3, 3]
    if mistake == "box_only":
        return _in_box(p_W, center, extent)
    if name == MUSTARD:
        box = _in_box(p_W, center, extent / 2 if mistake == "small_box" else extent)
        idx = np.flatnonzero(box)
        if mistake == "hue_degrees":
            import cv2

            hsv = cv2.cvtColor(
                np.ascontiguousarray(colors[:, idx].T[None], dtype=np.uint8), cv2.COLOR_RGB2HSV
            )
            hue, saturation, value = hsv[0].T.astype(int)
            yellow = (hue >= 36) & (hue <= 64) & (saturation > 153) & (value > 77)
        else:
            yellow = is_yellow(colors[:, idx])
        idx = idx[yellow]
        if mistake != "no_outliers":
            idx = idx[remove_statistical_outliers(p_W[:, idx])]
        mask = np.zeros(p_W.shape[1], bool)
        mask[idx] = True
        return mask
    shelf = shelf_below(center[2])
    box = _in_box(p_W, center, (1.0 if mistake == "not_enlarged" else 2.5) * extent)
    z = p_W[2]
    low = z > shelf + 0.003 if mistake != "shelf_kept" else np.ones_like(box)
    high = z < shelf + extent if mistake != "no_top" else np.ones_like(box)
    return box & low & high


# --- The exercise -------------------------------------------------------------------------------


class SegmentationExercise(Exercise):
    name = "perception/segmentation"
    title = "Segmenting the mustard bottle and the far potted meat can"
    student_object = "SEGMENTATIONS"
    kind = "functions"
    signature = (
        "SEGMENTATIONS = {'006_mustard_bottle': segment_mustard, "
        "'010_potted_meat_can': segment_potted_meat}, each "
        "f(p_W, colors, p_M, X_WM_init) -> (p_W_segmented, colors_segmented)"
    )
    forbidden = tuple(
        f"manipulation.perception.segmentation.{f}"
        for f in (
            "segment_mustard_by_colour",
            "segment_potted_meat_near_shelf",
            "segment_box_around_guess",
            "in_box",
            "is_yellow",
            "remove_statistical_outliers",
        )
    )
    input_sets = (SCENE_SET,)
    varies = True
    heavy_variant = True  # rendered or simulated: made in a child process
    variant_note = (
        "both scenes (every object's nudge, where the mustard and the potted meat are moved "
        "to) and the guesses are drawn per student; the objects, the cameras and the models "
        "are the same for everyone"
    )

    def _variant_seed(self) -> int:
        return self.variant_seed(variant_secret())

    def variant_inputs(self):
        return _render(self._variant_seed(), variant=True)[0]

    def _scene_secret(self) -> dict | None:
        """The ground truth of this exercise's scenes: the common ones', or the variant's."""
        if self.variant is None:
            return scene_secret()
        return _render(self._variant_seed(), variant=True)[1]

    todo = (
        "write segment_mustard (the box around the guess, its yellow points, without "
        "statistical outliers) and segment_potted_meat (an enlarged box, only the points "
        "just above the shelf the can stands on)"
    )
    checks = (
        CheckSpec(
            "mustard_recall",
            1.5,
            "the mustard's segmentation keeps as many of the bottle's points as the reference's",
        ),
        CheckSpec(
            "mustard_precision",
            1.5,
            "the mustard's segmentation keeps as few points "
            "that are not the bottle's as the reference's",
        ),
        CheckSpec(
            "mustard_pose",
            2.0,
            "PoseRefinement with your segmentation refines the "
            "mustard's pose as well as with the reference's (ADD-S)",
        ),
        CheckSpec(
            "meat_recall",
            1.5,
            "the potted meat's segmentation keeps as many of the can's points as the reference's",
        ),
        CheckSpec(
            "meat_precision",
            1.5,
            "the potted meat's segmentation keeps as few points "
            "that are not the can's as the reference's",
        ),
        CheckSpec(
            "meat_pose",
            2.0,
            "PoseRefinement with your segmentation refines the potted "
            "meat's pose as well as with the reference's (ADD-S)",
        ),
    )
    notebook_timeout = 300.0
    probe_timeout = 30.0

    def make_input_sets(self):
        return {SCENE_SET: render_cabinet_scenes}

    def reference(self):
        from manipulation.perception.segmentation import (
            segment_mustard_by_colour,
            segment_potted_meat_near_shelf,
        )

        return {MUSTARD: segment_mustard_by_colour, MEAT: segment_potted_meat_near_shelf}

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        missing = [n for n in OBJECTS if n not in student]
        if missing:
            report.gate(
                "wrong_kind",
                f"it has no function for {', '.join(map(repr, missing))}; "
                f"it should be {self.signature}",
            )
            return
        clouds = {scene: scene_cloud(inputs, scene) for scene in SCENES}
        implemented = {}
        for name in OBJECTS:
            implemented[name] = True
            for scenario, (scene, _guesses) in SCENARIOS.items():
                p_W, colors = clouds[scene]
                p_M = inputs[f"model/{name}"]
                X_init = inputs[f"guess/{scenario}/{name}"]
                step = f"{scenario}-{SHORT[name]}"
                report.step(
                    step,
                    functools.partial(
                        self._segment, student, name, step, p_W, colors, p_M, X_init, report
                    ),
                    self.probe_timeout,
                )
                if report.data["gate"]:
                    return
                error = report.data["steps"][step]["error"]
                if error.startswith("NotImplementedError"):
                    implemented[name] = False
                    stub_error = error
                    break
                report.step(
                    f"{step}-diagram",
                    functools.partial(
                        self._diagram,
                        student,
                        name,
                        f"{step}-diagram",
                        p_W,
                        colors,
                        p_M,
                        X_init,
                        report,
                    ),
                    self.probe_timeout,
                )
                if report.data["gate"]:
                    return
        if not any(implemented.values()):
            report.gate("not_implemented", stub_error)

    @staticmethod
    def _segment(student, name, step, p_W, colors, p_M, X_init, report):
        """Step `step`: the student's segmentation of `name` (looked up here, so that an error
        in the lookup is the step's)."""
        segment = student[name]
        from pydrake.math import RigidTransform

        out = segment(p_W.copy(), colors.copy(), p_M.copy(), RigidTransform(X_init))
        xyz, rgb = _validate(out, p_W.shape[1])
        report.save(step, {"xyz": xyz, "rgb": rgb})

    @staticmethod
    def _diagram(student, name, step, p_W, colors, p_M, X_init, report):
        """Step `step`: the pose refined from the student's segmentation of `name`."""
        segment = student[name]
        X, size = refine(segment, None, name, p_W, colors, p_M, X_init)
        report.save(step, {"X": X, "size": np.array(size)})

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        inputs = self.inputs()
        secret = self._scene_secret()
        if secret is None:  # a self-check where the references are hidden: the reference's
            no_secret_note(self.name)  # segmentation and pose stand in for the truth
        refs = dict(secret or {})  # the ground truth, stored as is (only here: it is secret)
        for scene in SCENES:
            if secret is None:
                (p_W, colors), labels = scene_cloud(inputs, scene), None
            else:
                p_W, colors, labels = scene_cloud(inputs, scene, secret)
            for scenario, (s, _guesses) in SCENARIOS.items():
                if s != scene:
                    continue
                for name in OBJECTS:
                    key = f"{scenario}-{SHORT[name]}"
                    p_M = inputs[f"model/{name}"]
                    X_init = inputs[f"guess/{scenario}/{name}"]
                    kept = _indices(outputs.arrays(key)["xyz"].astype(float), p_W)
                    refs[f"{key}/ref"] = np.unique(kept[kept >= 0]).astype(np.int32)
                    if labels is None:
                        refs[f"{key}/true"] = refs[f"{key}/ref"]
                    else:
                        truth = labels == int(secret[f"truth/{scene}/label/{name}"])
                        refs[f"{key}/true"] = np.flatnonzero(truth).astype(np.int32)
                    for mistake in MISTAKES[name]:
                        mask = mistake_mask(name, mistake, p_W, colors, p_M, X_init)
                        refs[f"{key}/model/{mistake}"] = np.flatnonzero(mask).astype(np.int32)
                    X = outputs.arrays(f"{key}-diagram")["X"].astype(float)
                    refs[f"{key}/ref_X"] = X
                    refs[f"{key}/ref_add_s"] = np.array(
                        add_s(true_pose(refs, scene, name, key), X, p_M)
                    )
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        clouds = {scene: scene_cloud(inputs, scene) for scene in SCENES}
        results = []
        for name in OBJECTS:
            results += self._grade_object(name, outputs, refs, inputs, clouds)
        return results

    def _grade_object(self, name, outputs, refs, inputs, clouds):
        short = SHORT[name]
        rec, prec, pose, notes, problems = [], [], [], [], []
        jaccards = {m: [] for m in ("right",) + tuple(MISTAKES[name])}
        worst = {"recall": None, "precision": None, "pose": None}
        for scenario, (scene, _) in SCENARIOS.items():
            key = f"{scenario}-{short}"
            p_W, colors = clouds[scene]
            truth = np.zeros(p_W.shape[1], bool)
            truth[refs[f"{key}/true"]] = True
            ref = np.zeros_like(truth)
            ref[refs[f"{key}/ref"]] = True
            mine, problem = self._load_segmentation(outputs, key, p_W, colors)
            if mine is None:
                problems.append(f"{scenario}: {problem}")
                rec.append(0.0)
                prec.append(0.0)
            else:
                kept, foreign, wrong_colours = mine
                n_mine = int(kept.sum()) + foreign
                r_ref, p_ref = _recall(ref, truth), _precision(ref, truth, 0)
                r, p = _recall(kept, truth), _precision(kept, truth, foreign)
                rec.append(_ratio_score(r, r_ref))
                prec.append(_ratio_score(p, p_ref))
                line = (
                    f"{scenario}: you kept {n_mine} points, {100 * r:.0f} % of the "
                    f"{NOUN[name]}'s (reference {100 * r_ref:.0f} %), and "
                    f"{100 * p:.0f} % of yours are its (reference {100 * p_ref:.0f} %)"
                )
                notes.append(line)
                for label, weak in (("recall", rec[-1]), ("precision", prec[-1])):
                    if weak < 1 and (worst[label] is None or weak < worst[label][0]):
                        worst[label] = (weak, line)
                if foreign:
                    problems.append(
                        f"{scenario}: {foreign} of your points are not points of "
                        "the scene cloud p_W: return a subset of p_W's columns, do "
                        "not move, round or make up points"
                    )
                if wrong_colours:
                    problems.append(
                        f"{scenario}: {wrong_colours} of your points do not carry "
                        "their own colour: return colors[:, mask] with the same "
                        "mask as p_W[:, mask]"
                    )
                jaccards["right"].append(_jaccard(kept, ref))
                for m in MISTAKES[name]:
                    model = np.zeros_like(truth)
                    model[refs[f"{key}/model/{m}"]] = True
                    jaccards[m].append(_jaccard(kept, model))
                if name == MEAT:
                    shelf = _on_shelf(p_W[:, kept], inputs[f"guess/{scenario}/{name}"])
                    if shelf > 5:
                        problems.append(
                            f"{scenario}: {shelf} of your points lie on the shelf's top surface "
                            "(within 3 mm of its height): keep only points higher than the "
                            "shelf's top by the clearance"
                        )
            score, line = self._grade_pose(outputs, refs, inputs, name, scenario, key)
            pose.append(score)
            if score < 1 and (worst["pose"] is None or score < worst["pose"][0]):
                worst["pose"] = (score, line)
            if line and score < 1:
                notes.append(line)
        likely = _likely_mistake(jaccards, MISTAKES[name])
        out = []
        for label, values in (("recall", rec), ("precision", prec), ("pose", pose)):
            fraction = float(np.mean(values))
            check = f"{short}_{label}"
            if fraction >= 1.0:
                text = {
                    "recall": f"as many of the {NOUN[name]}'s points as the reference "
                    "keeps, in every scenario",
                    "precision": "as few points of other things as the reference keeps, "
                    "in every scenario",
                    "pose": "PoseRefinement with your segmentation refines the pose as "
                    "well as with the reference's, in every scenario",
                }[label]
                out.append(self.result(check, 1.0, text))
                continue
            lines = []
            if worst[label] is not None:
                lines.append(worst[label][1])
            lines += problems[:3]
            if likely:
                lines.append(f"Likely mistake: {likely}.")
            elif label == "recall":
                lines.append(
                    f"Your segmentation misses points of {LABELS[name]} that the "
                    "reference keeps: is your box large enough, and your colour or "
                    "height test not too strict?"
                )
            elif label == "precision":
                lines.append(
                    "Your segmentation keeps points of other things that the reference "
                    "drops: the table, the shelf, the cabinet's walls, stray specks"
                )
            out.append(self.result(check, fraction, "\n".join(lines)))
        return out

    @staticmethod
    def _load_segmentation(outputs, key, p_W, colors):
        step = outputs.step(key)
        if step["status"] != "ok":
            what = {"timeout": "ran out of time", "missing": "did not run"}.get(
                step["status"], "failed"
            )
            return None, f"your function {what}: {step['error']}"
        try:
            arrays = outputs.arrays(key)
            xyz, rgb = arrays.get("xyz"), arrays.get("rgb")
            if (
                xyz is None
                or rgb is None
                or xyz.ndim != 2
                or xyz.shape[0] != 3
                or rgb.shape != xyz.shape
            ):
                raise OutputError("the probe's output has the wrong shape")
        except OutputError as e:
            return None, f"its output: {e}"
        index = _indices(xyz.astype(float), p_W)
        found = index >= 0
        kept = np.zeros(p_W.shape[1], bool)
        kept[index[found]] = True
        wrong = int(np.sum(np.any(rgb[:, found].astype(int) != colors[:, index[found]], axis=0)))
        return (kept, int(np.sum(~found)), wrong), ""

    def _grade_pose(self, outputs, refs, inputs, name, scenario, key):
        step = outputs.step(f"{key}-diagram")
        if step["status"] != "ok":
            if step["status"] == "missing":
                return 0.0, ""
            return 0.0, f"{scenario}: PoseRefinement with your segmentation failed: {step['error']}"
        try:
            X = outputs.arrays(f"{key}-diagram").get("X")
            if X is None or X.shape != (4, 4) or not np.all(np.isfinite(X)):
                raise OutputError("no refined pose")
        except OutputError as e:
            return 0.0, f"{scenario}: {e}"
        scene = SCENARIOS[scenario][0]
        p_M = inputs[f"model/{name}"]
        X_true = true_pose(refs, scene, name, key)
        error = add_s(X_true, X.astype(float), p_M)
        ref = float(refs[f"{key}/ref_add_s"])
        guess = add_s(X_true, inputs[f"guess/{scenario}/{name}"], p_M)
        score = float(np.clip(1 - (error - ref - POSE_SLACK) / POSE_RANGE, 0, 1))
        return score, (
            f"{scenario}: refined from a guess {cm(guess)} off (ADD-S), the pose "
            f"with your segmentation is {cm(error)} off, with the reference's "
            f"{cm(ref)}"
        )


def true_pose(refs, scene, name, key) -> np.ndarray:
    """X_WO of `name` in `scene`, from the references (secret); without it (a self-check where
    the references are hidden), the reference's refined pose of scenario `key`."""
    X = refs.get(f"truth/{scene}/{name}")
    return (X if X is not None else refs[f"{key}/ref_X"]).astype(float)


POSE_SLACK = 0.002  # m of ADD-S above the reference's that still earn full credit
POSE_RANGE = 0.008  # m beyond that, over which the credit falls to zero
RATIO_FULL, RATIO_ZERO = 0.95, 0.5  # recall or precision relative to the reference's


def _validate(out, n_scene):
    """The student's (points, colours) as float32 (3, K) and uint8 (3, K); raises a ValueError
    that says what is wrong (kernel side)."""
    if not isinstance(out, (tuple, list)) or len(out) != 2:
        raise ValueError(
            f"a segmentation returns two arrays, (p_W_segmented, "
            f"colors_segmented); yours returned a {type(out).__name__}"
        )
    p, c = (np.asarray(v) for v in out)
    if p.ndim != 2 or p.shape[0] != 3:
        hint = " (transpose it: points are columns)" if p.ndim == 2 and p.shape[1] == 3 else ""
        raise ValueError(f"p_W_segmented must be a (3, K) array, got shape {p.shape}{hint}")
    if c.shape != p.shape:
        raise ValueError(
            f"colors_segmented must have the shape of p_W_segmented, {p.shape}, got {c.shape}"
        )
    if p.shape[1] > n_scene:
        raise ValueError(f"you returned {p.shape[1]} points, more than the scene has ({n_scene})")
    if p.dtype.kind not in "fiu" or c.dtype.kind not in "fiu":
        raise ValueError(f"the arrays must be numeric, got {p.dtype} and {c.dtype}")
    return p.astype(np.float32), np.clip(c, 0, 255).astype(np.uint8)


def _indices(xyz, p_W):
    """For each column of xyz, the index of the scene point within 0.1 mm, or -1."""
    if xyz.shape[1] == 0:
        return np.zeros(0, int)
    _, index = match(xyz, p_W, POSITION_TOL)
    return index


def _recall(kept, truth):
    return float(np.sum(kept & truth) / max(int(truth.sum()), 1))


def _precision(kept, truth, foreign):
    n = int(kept.sum()) + foreign
    return float(np.sum(kept & truth) / n) if n else 0.0


def _ratio_score(value, reference):
    if reference <= 0:
        return 1.0
    r = value / reference
    return float(np.clip((r - RATIO_ZERO) / (RATIO_FULL - RATIO_ZERO), 0, 1))


def _jaccard(a, b):
    union = int(np.sum(a | b))
    return float(np.sum(a & b) / union) if union else 1.0


def _likely_mistake(jaccards, mistakes):
    """The mistake whose model's segmentations match the student's best (mean Jaccard), if it
    explains them clearly better than the reference does."""
    if not jaccards["right"]:
        return ""
    right = float(np.mean(jaccards["right"]))
    best = max(mistakes, key=lambda m: float(np.mean(jaccards[m])))
    j = float(np.mean(jaccards[best]))
    return mistakes[best] if j >= 0.9 and j > right + 0.02 else ""


def _on_shelf(p, X_init):
    """How many of the points p (3, K) lie within 3 mm of the top of the shelf below the
    guess."""
    below = [top for top in CABINET_SHELF_TOPS_Z if top <= X_init[2, 3]]
    if not below or p.shape[1] == 0:
        return 0
    return int(np.sum(np.abs(p[2] - max(below)) <= 0.003))


EXERCISE = SegmentationExercise()
