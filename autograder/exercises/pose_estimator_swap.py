"""Exercise integration/pose_estimator_swap: write a pose estimator of your own.

The student writes a LeafSystem `MyPoseEstimator(camera_info, X_WC)` with the pose estimator's
ports of the contract table (`manipulation.integration.MODULE_PORTS["pose_estimator"]`):
`rgb_image` (ImageRgba8U, camera 0's colour image) -> `pose_bundle` (dict name ->
RigidTransform X_WO, world frame), by any method, and swaps it into the full stack in place of
the DOPE-like DopePoseEstimator. Any method is allowed, so the grader judges results, not code:
it wires the student's System into the perception stack of `AddPerception` (the estimator,
then PoseRefinement of the scenario's objects on the merged cloud) and compares the poses with
the ground truth. It may not read the simulator's ground truth (`body_poses`: refused, as on
the hardware station) nor use the course's DOPE estimator (`forbidden`).

Scenes (rendered once by `python -m autograder references --inputs`, stored in
`autograder/inputs/pose_estimator_swap.npz`: camera 0's 640 x 480 colour image and the merged
cloud of the three cameras, cropped to the workspace and averaged in 5 mm voxels):
- `cabinet` and `shuffled` (names kept from earlier versions): the six YCB objects of the
  shipped cabinet scenario, each upright on the support it has there (the table, the cabinet's
  floor, its lower or upper shelf: SUPPORTS) at a random spot at least MIN_MOVE (12 cm) from its
  shipped position, clear of the other objects on that support, turned by up to TURN (25
  degrees) about the vertical from its shipped yaw, and with at least MIN_VISIBLE of its
  silhouette visible in camera 0 (so the arm hides little of it). Neither is the notebook's
  training scene; `shuffled` is the robustness check's second scene.

The ground truth is secret. Each scene's poses are drawn from a secret seed (`truth/{scene}_seed`),
drawn from the OS's entropy the first time the inputs are made and stored only in this
exercise's references (`autograder/references/`, hidden from the sandbox); `references --inputs`
reads them back from there, so the inputs and references reproduce byte for byte (delete the
references, or set AUTOGRADER_NEW_SECRETS=1, to draw new ones). A spot that fails the
conditions above is drawn again, and a layout the scenario loader refuses (an object starting
inside something) is drawn again from the same seed, deterministically. So
neither scene can be made again from this source, the shipped scenario or the public inputs.
The reference implementation is the ground truth itself (`GroundTruth`), run through the same
refinement; the true poses (`truth/{scene}/{object}`, `{scene}/truth`) are stored in the
references with the model points that ADD-S is computed on. Where the references cannot be
read (a self-check inside the sandbox), the poses PoseRefinement finds from the shipped
scenario's stand in for the truth, and the self-check says so (a poor stand-in: the objects
are far from their shipped poses).

An estimator that returns the shipped poses without looking (or those of any scene code the
sandbox can read) is at least MIN_MOVE, more than twice ESTIMATE_TOL and beyond the
refinement's basin, from every true position: it earns (almost) only the robustness check's
share for running in time.
"""

from __future__ import annotations

import difflib

import numpy as np

from autograder.checks import cm, vec
from autograder.exercise import CheckSpec, Exercise, OutputError, port_table
from autograder.exercises.secrets import no_secret_note, secret_seed
from autograder.probe import refuse_forbidden_instance

SCENES = ("cabinet", "shuffled")  # the graded scenes (each of a secret seed)
SLUG = "integration__pose_estimator_swap"  # the references that keep the secret seeds
# Where the scenes' objects stand: each on the support it has in the shipped scenario (its top,
# m, and the x and y ranges, world frame, its footprint stays in: the table in front of the
# robot, the cabinet's floor and shelves inside its walls).
SUPPORTS = {
    "table": (-0.0127, (0.36, 0.72), (-0.33, 0.33)),
    "floor": (0.0233, (0.76, 1.05), (-0.28, 0.28)),
    "lower": (0.29165, (0.76, 1.05), (-0.28, 0.28)),
    "upper": (0.55395, (0.76, 1.05), (-0.28, 0.28)),
}
MIN_MOVE = 0.12  # m: every object at least this far from its shipped position
TURN = 25.0  # degrees: every object turned by up to this about the vertical, either way
MIN_VISIBLE = 0.85  # of every object's silhouette visible in camera 0 (not hidden by the arm)
CAMERA = "0"  # the estimator's camera (dope.ESTIMATOR_CAMERA)
# The cabinet scenario's objects, in its order.
OBJECTS = (
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "003_cracker_box",
    "004_sugar_box",
    "010_potted_meat_can",
    "009_gelatin_box",
)
ESTIMATE_TOL = 0.05  # m: an estimate this close to the true position counts, twice as far 1/2
ADD_THRESHOLD = 0.02  # m: = manipulation.perception.BENCHMARK_ADD_THRESHOLD (a test checks)
# Gradescope's leaderboard entry of the `refined` check (refined_accuracy), higher is better.
LEADERBOARD = {"name": "pose accuracy (ADD-S AUC to 10 cm)", "order": "desc"}
ESTIMATE_SECONDS = 10.0  # s: the longest one image may take (the full stack looks every second)
MODEL_POINTS = 1000  # per object, for ADD-S (as the stack's refinement)
VOXEL = 0.005  # m, of the stored cloud
WORKSPACE = ((0.2, 1.15), (-0.5, 0.5), (-0.05, 0.75))  # m, the stored cloud's crop (x, y, z)
MAX_OBJECTS = 64  # entries of a bundle the grader reads

# A wrong pose bundle explained from the truth: (name, p_W of the estimate given the true p_W
# and X_WC = (R, t)), and what to tell the student.
FRAME_MISTAKES = {
    "camera_frame": (
        lambda p, R, t: R.T @ (p - t),
        "your positions are in the camera frame C: the bundle holds X_WO, in the "
        "world frame; multiply by the camera's pose: X_WO = X_WC @ X_CO",
    ),
    "transposed": (
        lambda p, R, t: R.T @ (R.T @ (p - t)) + t,
        "you rotated by the transpose of X_WC's rotation: p_W = R_WC p_C + p_WC, "
        "with R_WC = X_WC.rotation().matrix(), not its transpose",
    ),
    "no_translation": (
        lambda p, R, t: p - t,
        "you rotated into the world frame but did not translate: add "
        "X_WC.translation() (p_W = R_WC p_C + p_WC)",
    ),
    "no_rotation": (
        lambda p, R, t: R.T @ (p - t) + t,
        "you translated into the world frame but did not rotate: p_W = R_WC p_C + p_WC",
    ),
}


# --- The scenes (trusted: `references --inputs`, the reference probe) ------------------------


def scene_seed(scene: str, create: bool = False) -> int | None:
    """The secret seed of `scene` (`truth/{scene}_seed`), or None where it cannot be read (in
    the sandbox); with `create` (`references --inputs`) a new one if there is none."""
    return secret_seed(f"truth/{scene}_seed", (SLUG,), create=create)


_scenarios: dict[tuple, object] = {}  # (scene, seed): its Scenario, made in this process


def _support(x: float, z: float) -> str:
    """The support an object of the shipped scenario at (x, z) stands on."""
    if x < 0.75:
        return "table"
    return max(
        (k for k, (top, _, _) in SUPPORTS.items() if k != "table" and top < z),
        key=lambda k: SUPPORTS[k][0],
    )


def scene_scenario(scene: str, seed: int | None = None):
    """The Scenario of `scene` of secret seed `seed` (None: the shipped cabinet scenario, as
    it is): every object upright on its shipped support (SUPPORTS) at a random spot, at least
    MIN_MOVE from its shipped position, clear of the objects on the same support, turned by up
    to TURN about the vertical from its shipped yaw, and at least MIN_VISIBLE of it in camera
    0's view (its label image, the objects placed so far in the scene); the layout drawn
    again (from the same seed) if the scenario loader refuses it (an object inside something)."""
    from pydrake.math import RigidTransform

    from manipulation.models import YCB_OBJECTS
    from manipulation.perception import camera_info
    from manipulation.perception.dope import data
    from manipulation.station import (
        LoadScenario,
        MakeManipulationStation,
        Pose,
        ScenarioError,
        scenario_cameras,
    )

    if seed is None:
        return LoadScenario(filename="cabinet")
    if (scene, seed) in _scenarios:
        return _scenarios[(scene, seed)]
    shipped = LoadScenario(filename="cabinet")
    station = MakeManipulationStation(shipped)
    context = station.CreateDefaultContext()
    plant = station.plant()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    info = camera_info({c.name: c for c in scenario_cameras(shipped)}[CAMERA].intrinsics)
    X_CW = station.camera_pose(CAMERA).inverse()
    bodies = {
        m.model: plant.GetBodyByName(YCB_OBJECTS[m.model]["body"]) for m in shipped.manipulands
    }
    away = {n: RigidTransform([5.0 + i, 5.0, -5.0]) for i, n in enumerate(bodies)}
    labels = station.GetOutputPort(f"camera_{CAMERA}_label_image")

    def visible(poses):
        for n, body in bodies.items():
            plant.SetFreeBodyPose(plant_context, body, poses.get(n, away[n]))
        image = labels.Eval(context).data
        return min(
            data.visibility(image, int(bodies[n].index()), n, X_CW @ X, info)[1]
            for n, X in poses.items()
        )

    for attempt in range(20):
        rng = np.random.default_rng((seed, SCENES.index(scene), attempt))
        scenario = LoadScenario(filename="cabinet")
        placed, poses = [], {}
        for m in scenario.manipulands:
            x0, y0, z = m.pose.xyz
            roll, pitch, yaw = m.pose.rpy_deg
            top, xs, ys = SUPPORTS[_support(x0, z)]
            dx, _, dz = YCB_OBJECTS[m.model]["dims"]
            radius = 0.5 * np.hypot(dx, dz)
            for _ in range(200):
                x = rng.uniform(xs[0] + radius, xs[1] - radius)
                y = rng.uniform(ys[0] + radius, ys[1] - radius)
                pose = Pose(
                    xyz=[float(x), float(y), z],
                    rpy_deg=[roll, pitch, float(yaw + rng.uniform(-TURN, TURN))],
                )
                if np.hypot(x - x0, y - y0) < MIN_MOVE or any(
                    np.hypot(x - px, y - py) < radius + pr + 0.01
                    for px, py, pt, pr in placed
                    if pt == top
                ):
                    continue
                if visible(poses | {m.model: pose.to_rigid_transform()}) >= MIN_VISIBLE:
                    break
            else:
                break
            m.pose = pose
            placed.append((x, y, top, radius))
            poses[m.model] = pose.to_rigid_transform()
        if len(poses) < len(OBJECTS):
            continue
        try:
            MakeManipulationStation(scenario)
        except ScenarioError:
            continue
        break
    else:
        raise RuntimeError(f"could not place the objects of scene {scene!r}")
    assert tuple(m.model for m in scenario.manipulands) == OBJECTS
    _scenarios[(scene, seed)] = scenario
    return scenario


def scene_truth(scene: str, seed: int | None = None) -> dict | None:
    """{object: X_WO (4, 4)} of `scene` (of secret seed `seed`; None: the common scene's): its
    scenario's poses, where the station puts them; None where its secret seed cannot be read
    (trusted side only)."""
    seed = scene_seed(scene) if seed is None else seed
    if seed is None:
        return None
    return {
        m.model: m.pose.to_rigid_transform().GetAsMatrix4()
        for m in scene_scenario(scene, seed).manipulands
    }


def shipped_poses() -> dict:
    """{object: X_WO (4, 4)} of the shipped cabinet scenario (public)."""
    return {
        m.model: m.pose.to_rigid_transform().GetAsMatrix4()
        for m in scene_scenario("cabinet").manipulands
    }


def voxel_average(xyz: np.ndarray, rgb: np.ndarray, size: float):
    """The points (and colours) averaged per voxel of edge `size`, in voxel order."""
    key = np.floor(xyz / size).astype(np.int64)
    _, inverse, counts = np.unique(key, axis=1, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    p = np.zeros((3, counts.size))
    np.add.at(p.T, inverse, xyz.T)
    c = np.zeros((3, counts.size))
    np.add.at(c.T, inverse, rgb.T.astype(float))
    return (p / counts).astype(np.float32), np.round(c / counts).astype(np.uint8)


def render_scenes(seeds: dict | None = None) -> dict:
    """The scenes of secret seeds `seeds` ({scene: seed}; None: the common ones'). Keys:
    `{scene}/rgb` (480, 640, 3) uint8 (camera 0), `{scene}/xyz` (3, N) float32 and
    `{scene}/cloud_rgb` (3, N) uint8 (the merged cloud of the three cameras, as the course's
    point-cloud pipeline makes it, cropped and voxel-averaged), `camera/X_WC` (4, 4) and
    `camera/intrinsics` [width, height, fx, fy, cx, cy]."""
    from pydrake.systems.framework import DiagramBuilder

    from manipulation.perception import AddPointCloudPipeline, camera_info, remove_invalid
    from manipulation.station import MakeManipulationStation, scenario_cameras

    arrays = {}
    for scene in SCENES:
        seed = scene_seed(scene, create=True) if seeds is None else seeds[scene]
        scenario = scene_scenario(scene, seed)
        builder = DiagramBuilder()
        station = builder.AddSystem(MakeManipulationStation(scenario))
        builder.ExportOutput(AddPointCloudPipeline(builder, station), "point_cloud")
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        rgb = station.GetOutputPort(f"camera_{CAMERA}_rgb_image").Eval(
            station.GetMyContextFromRoot(context)
        )
        cloud = remove_invalid(diagram.GetOutputPort("point_cloud").Eval(context))
        xyz, colours = cloud.xyzs().astype(np.float64), cloud.rgbs()
        keep = np.all(
            [(xyz[i] > lo) & (xyz[i] < hi) for i, (lo, hi) in enumerate(WORKSPACE)], axis=0
        )
        xyz, colours = voxel_average(xyz[:, keep], colours[:, keep], VOXEL)
        arrays[f"{scene}/rgb"] = np.array(rgb.data[:, :, :3], dtype=np.uint8)
        arrays[f"{scene}/xyz"] = xyz
        arrays[f"{scene}/cloud_rgb"] = colours
        camera = {c.name: c for c in scenario_cameras(scenario)}[CAMERA]
        info = camera_info(camera.intrinsics)
        arrays["camera/X_WC"] = station.camera_pose(CAMERA).GetAsMatrix4()
        arrays["camera/intrinsics"] = np.array(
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
    return arrays


class GroundTruth:
    """The reference implementation: the scenes' true poses (only the trusted reference probe
    runs it; it is not a System and reads nothing from the image)."""


# --- The exercise -------------------------------------------------------------------------------


class PoseEstimatorSwapExercise(Exercise):
    name = "integration/pose_estimator_swap"
    title = "A pose estimator of your own in the full stack"
    student_object = "MyPoseEstimator"
    kind = "system"
    signature = "MyPoseEstimator(camera_info, X_WC)"
    forbidden = (
        "manipulation.perception.dope.estimator.DopePoseEstimator",
        "manipulation.perception.dope.estimator.MakeDopePoseEstimator",
        "manipulation.perception.dope.estimator.DopeDetector",
        "manipulation.integration.wiring.MakeStationPoseEstimator",
    )
    input_sets = ("pose_estimator_swap",)
    varies = True
    heavy_variant = True  # rendered or simulated: made in a child process
    variant_note = (
        "both scenes (where every object stands on its support, and how it is turned) are "
        "drawn per student; the objects, their supports and the camera are the same for "
        "everyone"
    )

    def scene_seeds(self) -> dict:
        """{scene: its secret seed}: the common scenes', or this student's variant's (drawn
        from them); a RuntimeError for a variant where the secret seeds cannot be read."""
        seeds = {scene: scene_seed(scene) for scene in SCENES}
        if self.variant is None:
            return seeds
        if any(seed is None for seed in seeds.values()):
            raise RuntimeError(
                "a student's variant is made from the exercise's secret seeds, which only the "
                "grader can read (autograder/references/)"
            )
        return {scene: self.variant_seed(seed) for scene, seed in seeds.items()}

    def variant_inputs(self):
        return render_scenes(self.scene_seeds())

    todo = (
        "write MyPoseEstimator's __init__ (declare the input port rgb_image, an "
        "ImageRgba8U, and the output port pose_bundle, a dict of RigidTransforms) and the "
        "method that computes pose_bundle: the world-frame pose X_WO of every object you "
        "find in the image, by a method of your own"
    )
    checks = (
        CheckSpec(
            "ports",
            1.0,
            "the pose estimator's ports of the contract table: input "
            "rgb_image (ImageRgba8U) only - not the simulator's body_poses; "
            "output pose_bundle (dict[str, RigidTransform])",
        ),
        CheckSpec(
            "estimate",
            3.0,
            "your pose_bundle on the first secret scene (the objects at "
            "random spots): per object, its position within 5 cm of the "
            "truth (1/2 within 10 cm)",
        ),
        CheckSpec(
            "refined",
            4.0,
            "PoseRefinement started from your poses on the first secret "
            "scene: per object, ADD-S under the benchmark's 2 cm",
        ),
        CheckSpec(
            "robustness",
            2.0,
            "a second secret scene (the objects elsewhere again): it "
            "runs within the time limit, and its estimates and refined "
            "poses",
        ),
    )
    notebook_timeout = 300.0
    probe_timeout = 30.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"pose_estimator_swap": render_scenes}

    def reference(self):
        return GroundTruth

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        import logging

        # PoseRefinement warns for every object without points near its guess; the checks say it.
        logging.getLogger("manipulation.perception").setLevel(logging.ERROR)
        if student is GroundTruth:
            if any(seed is None for seed in self.scene_seeds().values()):
                no_secret_note(self.name)  # hidden: refined shipped poses stand in for the truth
            for scene in SCENES:
                report.step(
                    scene,
                    lambda scene=scene: self._run(None, inputs, scene, report),
                    self.probe_timeout,
                )
            report.step("model_points", lambda: self._model_points(report), self.probe_timeout)
            return
        ports = report.step(
            "construct",
            lambda: self._construct(student, inputs, report),
            self.probe_timeout,
            gate_on_not_implemented=True,
        )
        if ports is None or report.data["gate"]:
            return
        report.info("ports", ports)
        if ports["ground_truth"]:
            return  # refused: nothing is run on the simulator's ground truth
        for scene in SCENES:
            report.step(
                scene,
                lambda scene=scene: self._run(student, inputs, scene, report),
                self.probe_timeout,
            )

    @staticmethod
    def _camera(inputs):
        from pydrake.math import RigidTransform

        from autograder.scenes import make_camera_info

        return make_camera_info(inputs["camera/intrinsics"]), RigidTransform(inputs["camera/X_WC"])

    def _construct(self, student, inputs, report):
        from manipulation.integration.modules import CheckModulePorts, ModulePortError

        system = student(*self._camera(inputs))
        refuse_forbidden_instance(system, report)
        contract = ""
        try:
            CheckModulePorts("pose_estimator", system, simulation=False)
        except (ModulePortError, TypeError) as e:
            contract = str(e)[:1500]
        has_input = getattr(system, "HasInputPort", lambda name: False)
        return {
            "table": port_table(system),
            "contract": contract,
            "ground_truth": bool(has_input("body_poses")),
        }

    def _run(self, student, inputs, scene, report):
        import time

        from pydrake.common.value import AbstractValue, Value
        from pydrake.math import RigidTransform
        from pydrake.perception import BaseField, Fields, PointCloud
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantValueSource
        from pydrake.systems.sensors import ImageRgba8U

        from manipulation.integration.modules import ConnectModule, MakeModule
        from manipulation.integration.wiring import REFINEMENT_MODEL_POINTS
        from manipulation.perception import MakePoseRefinement

        rgb = inputs[f"{scene}/rgb"]
        h, w = rgb.shape[:2]
        image = ImageRgba8U(w, h)
        image.mutable_data[:, :, :3] = rgb
        image.mutable_data[:, :, 3] = 255
        xyz = inputs[f"{scene}/xyz"]
        cloud = PointCloud(xyz.shape[1], Fields(BaseField.kXYZs | BaseField.kRGBs))
        cloud.mutable_xyzs()[:] = xyz
        cloud.mutable_rgbs()[:] = inputs[f"{scene}/cloud_rgb"]

        # AddPerception's wiring, on the stored images: the estimator (checked against the
        # contract table as for the hardware station, where there is no ground truth) on camera
        # 0's image, PoseRefinement of the scenario's objects on the merged cloud.
        builder = DiagramBuilder()
        if student is None:
            truth = (
                scene_truth(scene, self.scene_seeds()[scene]) or shipped_poses()
            )  # (the stand-in: see the docstring)
            truth = {n: RigidTransform(X) for n, X in truth.items()}
            system = ConstantValueSource(AbstractValue.Make(truth))
            estimate = system.get_output_port()
            builder.AddSystem(system)
        else:
            system = MakeModule(
                "pose_estimator", student(*self._camera(inputs)), None, simulation=False
            )
            builder.AddNamedSystem("pose_estimator", system)
            rgb_source = builder.AddNamedSystem(
                "camera_0_rgb_image", ConstantValueSource(Value(image))
            )
            ConnectModule(
                builder, "pose_estimator", system, {"rgb_image": rgb_source.get_output_port()}
            )
            estimate = system.GetOutputPort("pose_bundle")
        refinement = builder.AddNamedSystem(
            "pose_refinement", MakePoseRefinement(list(OBJECTS), num_points=REFINEMENT_MODEL_POINTS)
        )
        cloud_source = builder.AddNamedSystem("point_cloud", ConstantValueSource(Value(cloud)))
        builder.Connect(estimate, refinement.GetInputPort("pose_bundle"))
        builder.Connect(cloud_source.get_output_port(), refinement.GetInputPort("point_cloud"))
        builder.ExportOutput(estimate, "pose_bundle")
        builder.ExportOutput(refinement.GetOutputPort("refined_pose_bundle"), "refined_pose_bundle")
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        start = time.monotonic()
        bundle = diagram.GetOutputPort("pose_bundle").Eval(context)
        seconds = time.monotonic() - start
        names, poses = _bundle_arrays(bundle, "pose_bundle")
        report.info(f"{scene}/names", names)
        arrays = {"estimate": poses, "seconds": np.array(seconds)}
        report.save(f"{scene}_estimate", arrays)
        refined = diagram.GetOutputPort("refined_pose_bundle").Eval(context)
        names, poses = _bundle_arrays(refined, "refined_pose_bundle")
        report.info(f"{scene}/refined_names", names)
        report.save(f"{scene}_refined", {"refined": poses})

    @staticmethod
    def _model_points(report):
        from manipulation.perception import model_point_cloud

        report.save(
            "model_points",
            {name: model_point_cloud(name, MODEL_POINTS).astype(np.float32) for name in OBJECTS},
        )

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        refs = {}
        points = outputs.arrays("model_points")
        for name in OBJECTS:
            refs[f"model_points/{name}"] = points[name]
        seeds = self.scene_seeds()
        for scene in SCENES:
            refined = scene_poses(outputs, scene, "refined")
            seed = seeds[scene]
            if seed is None:  # a self-check where the references are hidden: the stand-in
                truth = refined
            else:  # the ground truth, stored as is (only here: it is secret)
                truth = scene_poses(outputs, scene, "estimate")
                refs[f"truth/{scene}_seed"] = np.array(seed, dtype=np.int64)
                for n in OBJECTS:
                    refs[f"truth/{scene}/{n}"] = truth[n]
            refs[f"{scene}/truth"] = np.stack([truth[n] for n in OBJECTS])
            refs[f"{scene}/reference_adds"] = np.array(
                [adds(truth[n], refined[n], refs[f"model_points/{n}"]) for n in OBJECTS]
            )
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        ports = outputs.info("ports")
        if isinstance(ports, dict) and ports.get("ground_truth"):
            text = (
                "Refused: your System has the input port 'body_poses', the simulator's "
                "ground truth. An estimator must find the objects in the camera image "
                "(`rgb_image`), as it must on the real station, which has no ground truth; "
                "remove the port. No pose check is scored while it reads the ground truth."
            )
            return [self.result("ports", 0.0, text)] + [
                self.result(
                    c.name,
                    0.0,
                    "Not graded: your System reads the ground truth (body_poses); see `ports`.",
                )
                for c in self.checks[1:]
            ]
        results = [self._grade_ports(outputs, ports)]
        model_points = {n: refs[f"model_points/{n}"].astype(float) for n in OBJECTS}
        X_WC = inputs["camera/X_WC"]
        scenes = {}
        for scene in SCENES:
            scenes[scene] = self._load(outputs, scene)
        cabinet, problem = scenes["cabinet"]
        if cabinet is None:
            results.append(self.result("estimate", 0.0, f"Not graded: {problem}"))
            results.append(self.result("refined", 0.0, f"Not graded: {problem}"))
        else:
            fraction, lines = grade_estimate(cabinet, refs["cabinet/truth"], X_WC)
            results.append(self.result("estimate", fraction, "\n".join(lines)))
            fraction, lines = grade_refined(
                cabinet, refs["cabinet/truth"], refs["cabinet/reference_adds"], model_points
            )
            accuracy = refined_accuracy(cabinet, refs["cabinet/truth"], model_points)
            results.append(
                self.result(
                    "refined", fraction, "\n".join(lines), {**LEADERBOARD, "value": accuracy}
                )
            )
        results.append(self._grade_robustness(scenes["shuffled"], refs, model_points, X_WC))
        return results

    def _load(self, outputs, scene):
        """({"estimate": {name: X}, "refined": {name: X}, "seconds": s, "unknown": [...]},
        problem) of one scene, validated."""
        step = outputs.step(scene)
        construct = outputs.step("construct")
        if step["status"] == "missing" and construct["status"] != "ok":
            return None, (
                f"the {scene} scene did not run, because constructing your System "
                f"failed: {construct['error']}"
            )
        if step["status"] == "timeout":
            return None, (
                f"your System on the {scene} scene {step['error']} (the limit is "
                f"{self.probe_timeout:g} s for one image, refinement included)"
            )
        if step["status"] != "ok":
            return None, f"running your System on the {scene} scene raised {_hint(step['error'])}"
        try:
            estimate = _read_bundle(
                outputs, f"{scene}_estimate", "estimate", outputs.info(f"{scene}/names")
            )
            refined = _read_bundle(
                outputs, f"{scene}_refined", "refined", outputs.info(f"{scene}/refined_names")
            )
            seconds = float(outputs.arrays(f"{scene}_estimate").get("seconds", np.inf))
        except OutputError as e:
            return None, f"the {scene} scene's output: {e}"
        return {"estimate": estimate, "refined": refined, "seconds": seconds}, ""

    def _grade_ports(self, outputs, ports):
        if not isinstance(ports, dict) or not isinstance(ports.get("table"), list):
            return self.result(
                "ports",
                0.0,
                "Not graded: constructing your System failed: "
                + outputs.step("construct")["error"],
            )
        table = {r.get("name"): r for r in ports["table"] if isinstance(r, dict)}
        rgb = table.get("rgb_image", {})
        out = table.get("pose_bundle", {})
        rgb_ok = rgb.get("direction") == "input" and rgb.get("type") == "ImageRgba8U"
        out_ok = out.get("direction") == "output" and out.get("kind") == "abstract"
        contract = str(ports.get("contract", ""))
        if not contract and rgb_ok and out_ok:
            return self.result("ports", 1.0, "the pose estimator's ports of the contract table")
        fraction = 0.5 * rgb_ok + 0.5 * out_ok
        if contract:
            fraction = min(fraction, 0.5)
        lines = []
        if not rgb_ok:
            lines.append(
                "declare the input port 'rgb_image' as the station's camera image: "
                "self.DeclareAbstractInputPort('rgb_image', Value(ImageRgba8U(width, "
                "height)))"
            )
        if not out_ok:
            lines.append(
                "declare the output port 'pose_bundle' with a dict: "
                "self.DeclareAbstractOutputPort('pose_bundle', lambda: "
                "AbstractValue.Make({}), self.CalcPoseBundle)"
            )
        if contract:
            lines.append("the builders refuse it (CheckModulePorts): " + contract)
        return self.result("ports", fraction, "\n".join(lines))

    def _grade_robustness(self, loaded, refs, model_points, X_WC):
        scene, problem = loaded
        if scene is None:
            return self.result("robustness", 0.0, f"Not graded: {problem}")
        lines = []
        ran = 1.0 if scene["seconds"] <= ESTIMATE_SECONDS else 0.0
        if not ran:
            lines.append(
                f"your System took {scene['seconds']:.0f} s for one image; the full "
                f"stack looks every second, so keep it under {ESTIMATE_SECONDS:g} s"
            )
        estimate, est_lines = grade_estimate(scene, refs["shuffled/truth"], X_WC)
        refined, ref_lines = grade_refined(
            scene, refs["shuffled/truth"], refs["shuffled/reference_adds"], model_points
        )
        fraction = 0.4 * ran + 0.3 * estimate + 0.3 * refined
        if fraction >= 1.0:
            return self.result(
                "robustness", 1.0, "on the second scene: every object found and refined, in time"
            )
        lines.append("on the second scene (the objects at other random spots):")
        lines += [f"  {x}" for x in est_lines + ref_lines]
        return self.result("robustness", fraction, "\n".join(lines))


# --- Reading and judging bundles (parent side) -----------------------------------------------


def _bundle_arrays(bundle, port):
    """(names, (k, 4, 4) poses) of a pose bundle (kernel side); raises TypeError for the
    student when it is not a dict of RigidTransforms."""
    from collections.abc import Mapping

    from pydrake.math import RigidTransform

    if not isinstance(bundle, Mapping):
        raise TypeError(
            f"{port} must be a dict {{object name: RigidTransform}}, not a {type(bundle).__name__}"
        )
    names, poses = [], []
    for name, X in list(bundle.items())[:MAX_OBJECTS]:
        if not isinstance(name, str):
            raise TypeError(
                f"{port}'s keys must be the objects' names (str), not {type(name).__name__}"
            )
        if not isinstance(X, RigidTransform):
            raise TypeError(
                f"{port}['{name}'] must be a RigidTransform X_WO, not a {type(X).__name__}"
            )
        names.append(name[:200])
        poses.append(X.GetAsMatrix4())
    return names, np.array(poses, dtype=np.float64).reshape(-1, 4, 4)


def _read_bundle(outputs, step, key, names) -> dict:
    poses = outputs.arrays(step).get(key)
    if poses is None or not isinstance(names, list):
        raise OutputError(f"no {key} poses were recorded")
    if (
        poses.ndim != 3
        or poses.shape[1:] != (4, 4)
        or poses.shape[0] != len(names)
        or len(names) > MAX_OBJECTS
    ):
        raise OutputError(f"the {key} poses have shape {poses.shape}")
    return {
        str(n): poses[i].astype(float)
        for i, n in enumerate(names)
        if isinstance(n, str) and np.all(np.isfinite(poses[i]))
    }


def scene_poses(outputs, scene, key) -> dict:
    """The reference probe's bundle of `scene` (reduce)."""
    step = f"{scene}_{key}"
    names = outputs.info(f"{scene}/{'names' if key == 'estimate' else 'refined_names'}")
    return _read_bundle(outputs, step, key, names)


def adds(X_true, X_est, p_M) -> float:
    """ADD-S (m): the mean distance from each model point at X_est to the nearest model point
    at X_true (pose_error(..., symmetric=True)'s `add_m`)."""
    from scipy.spatial import cKDTree

    p_true = X_true[:3, :3] @ p_M + X_true[:3, 3:4]
    p_est = X_est[:3, :3] @ p_M + X_est[:3, 3:4]
    distances, _ = cKDTree(p_true.T).query(p_est.T)
    return float(distances.mean())


def _names_feedback(bundle: dict) -> list[str]:
    """What is wrong with the bundle's names: unknown ones (with the name meant), missing
    objects."""
    lines = []
    unknown = [n for n in bundle if n not in OBJECTS]
    missing = [n for n in OBJECTS if n not in bundle]
    if unknown:
        guesses = []
        for n in unknown[:6]:
            meant = [o for o in OBJECTS if n.lower() and (n.lower() in o or o in n.lower())]
            meant = meant or difflib.get_close_matches(n, OBJECTS, n=1, cutoff=0.4)
            guesses.append(f"'{n}'" + (f" (did you mean '{meant[0]}'?)" if meant else ""))
        lines.append(
            "names the grader does not know: " + ", ".join(guesses) + ". The bundle's "
            "keys must be the objects' YCB names, as the scenario and the refinement "
            "call them: " + ", ".join(f"'{o}'" for o in OBJECTS)
        )
    if missing and len(missing) < len(OBJECTS):
        lines.append(
            f"your bundle has {len(OBJECTS) - len(missing)} of the {len(OBJECTS)} "
            "objects; missing: "
            + ", ".join(missing)
            + " (report every object you find, in one dict)"
        )
    elif missing and not unknown:
        lines.append("your bundle is empty: it must hold X_WO of every object you find")
    return lines


def _frame_mistake(bundle, truth, X_WC) -> str:
    """The frame mistake (FRAME_MISTAKES) that explains the wrong positions, or ''."""
    R, t = X_WC[:3, :3], X_WC[:3, 3]
    names = [n for n in OBJECTS if n in bundle]
    if not names:
        return ""
    mine = np.array([bundle[n][:3, 3] for n in names])
    true = np.array([truth[OBJECTS.index(n)][:3, 3] for n in names])
    right = np.mean(np.linalg.norm(mine - true, axis=1) <= 2 * ESTIMATE_TOL)
    best, best_fit = "", right
    for label, (model, _) in FRAME_MISTAKES.items():
        predicted = np.array([model(p, R, t) for p in true])
        fit = np.mean(np.linalg.norm(mine - predicted, axis=1) <= 2 * ESTIMATE_TOL)
        if fit >= 0.5 and fit > best_fit:
            best, best_fit = label, fit
    return FRAME_MISTAKES[best][1] if best else ""


def grade_estimate(scene: dict, truth: np.ndarray, X_WC: np.ndarray):
    """(fraction, feedback lines) of the estimator's bundle: per object, 1 within
    ESTIMATE_TOL of the true position, 1/2 within twice that."""
    bundle = scene["estimate"]
    scores, far = [], []
    for i, name in enumerate(OBJECTS):
        if name not in bundle:
            scores.append(0.0)
            continue
        d = float(np.linalg.norm(bundle[name][:3, 3] - truth[i][:3, 3]))
        scores.append(1.0 if d <= ESTIMATE_TOL else 0.5 if d <= 2 * ESTIMATE_TOL else 0.0)
        if d > ESTIMATE_TOL:
            far.append(
                f"{name}: {cm(d)} from the truth (yours {vec(bundle[name][:3, 3])}, "
                f"true {vec(truth[i][:3, 3])})"
            )
    fraction = float(np.mean(scores))
    if fraction >= 1.0:
        return 1.0, [
            f"all {len(OBJECTS)} objects found, each within {cm(ESTIMATE_TOL)} of the truth"
        ]
    found = sum(n in bundle for n in OBJECTS)
    lines = [
        f"{found} of the {len(OBJECTS)} objects found, "
        f"{sum(s == 1.0 for s in scores)} within {cm(ESTIMATE_TOL)} of the truth "
        f"(1/2 within {cm(2 * ESTIMATE_TOL)})"
    ]
    lines += _names_feedback(bundle)
    mistake = _frame_mistake(bundle, truth, X_WC) if len(far) >= 2 else ""
    if mistake:
        lines.append("Likely mistake: " + mistake + ".")
    lines += far[:3]
    return fraction, lines


def refined_accuracy(scene: dict, truth: np.ndarray, model_points) -> float:
    """The leaderboard's measure: the area under the accuracy-threshold curve of the refined
    poses' ADD-S, to 10 cm (the YCB-Video convention; an object missing from the bundle counts
    as a miss), over every object of the scene."""
    from manipulation.perception.metrics import accuracy_auc

    refined = scene["refined"]
    errors = [
        adds(truth[i], refined[name], model_points[name]) if name in refined else np.inf
        for i, name in enumerate(OBJECTS)
    ]
    return accuracy_auc(errors)


def grade_refined(scene: dict, truth: np.ndarray, reference_adds: np.ndarray, model_points):
    """(fraction, feedback lines) of the refined bundle: per object that the refinement gets
    right from the true pose, 1 if its ADD-S is under ADD_THRESHOLD."""
    refined, estimate = scene["refined"], scene["estimate"]
    counted = [i for i, _ in enumerate(OBJECTS) if reference_adds[i] < ADD_THRESHOLD]
    scores, lines = [], []
    for i in counted:
        name = OBJECTS[i]
        if name not in refined:
            scores.append(0.0)
            lines.append(f"{name}: not refined, because your bundle does not have it")
            continue
        e = adds(truth[i], refined[name], model_points[name])
        scores.append(1.0 if e < ADD_THRESHOLD else 0.0)
        if e >= ADD_THRESHOLD:
            why = ""
            if name in estimate:
                d = float(np.linalg.norm(estimate[name][:3, 3] - truth[i][:3, 3]))
                X = np.array(estimate[name])
                X[:3, 3] = truth[i][:3, 3]
                turned = adds(truth[i], X, model_points[name]) >= ADD_THRESHOLD
                why = f" (your estimate was {cm(d)} off"
                why += (
                    ", and its orientation is off: at the true position it alone gives "
                    "an ADD-S of " + cm(adds(truth[i], X, model_points[name])) + ")"
                    if turned
                    else ")"
                )
            lines.append(f"{name}: ADD-S {cm(e)} after the refinement{why}")
    fraction = float(np.mean(scores)) if scores else 0.0
    if fraction >= 1.0:
        return 1.0, [f"every object refined to an ADD-S under {cm(ADD_THRESHOLD)}"]
    head = (
        f"{int(sum(scores))} of {len(counted)} objects refined to an ADD-S under "
        f"{cm(ADD_THRESHOLD)}. The refinement (ICP on the merged cloud) starts from your "
        "poses and finds an object from within about 3-5 cm and 15 degrees of its pose"
    )
    return fraction, [head] + lines[:6]


def _hint(error: str) -> str:
    hint = ""
    if "ModulePortError" in error:
        hint = " - the builders check an estimator's ports against the contract table first"
    elif "not connected" in error:
        hint = " - the grader connects rgb_image only"
    return error + hint


EXERCISE = PoseEstimatorSwapExercise()
