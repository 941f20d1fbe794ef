"""The DOPE-like pose estimator: its data generator's labels, and the shipped weights on scenes
rendered by the real station (cabinet setup, the estimator's camera), which training never saw.

The station scenes place the six objects upright at seeded random spots and turns on the table,
the cabinet floor and its two shelves, with the arm at the setup's default pose (so it hides
some of them). An object counts as unoccluded when at least UNOCCLUDED of its silhouette is
visible in the station's label image.
"""

import json

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageRgba8U

from manipulation.models import YCB_OBJECTS
from manipulation.perception.dope import (
    ESTIMATOR_CAMERA,
    OBJECT_NAMES,
    DopePoseEstimator,
    MakeDopePoseEstimator,
    data,
)
from manipulation.station import LoadScenario, MakeManipulationStation

UNOCCLUDED = 0.6
# Before refinement: close enough for the pose refinement (ICP) to converge from. Rotations
# are compared up to each object's shape symmetries (data.SHAPE_SYMMETRIES; for the soup can,
# the angle between the axes), which the estimator does not tell apart.
MAX_POSITION_ERROR = 0.08  # m, every object
MAX_MEDIAN_POSITION_ERROR = 0.04
MAX_ROTATION_ERROR = 30.0  # deg
# After refinement (ADD-S, the refinement's own benchmark threshold).
MAX_REFINED_ADDS = 0.02  # m

# Where objects stand: surface height (m), and the x and y ranges (world frame) that their
# footprints stay in: the table in front of the robot, the cabinet floor and shelves inside its
# walls (cabinet.sdf welded as in setups/cabinet.dmd.yaml).
_TABLE = (-0.0127, (0.36, 0.72), (-0.33, 0.33))
_FLOOR = (0.0233, (0.76, 1.05), (-0.28, 0.28))
_LOWER = (0.29165, (0.76, 1.05), (-0.28, 0.28))
_UPPER = (0.55395, (0.76, 1.05), (-0.28, 0.28))


def _scene(seed: int, iiwa=None) -> dict:
    """A cabinet scenario (YAML data) with the objects upright at seeded spots: two on the
    table, the others one or two per cabinet level, clear of each other."""
    rng = np.random.default_rng(seed)
    names = list(rng.permutation(OBJECT_NAMES))
    surfaces = [_TABLE, _TABLE, _FLOOR, _LOWER, _UPPER, _FLOOR, _LOWER, _UPPER]
    placed, manipulands = [], []
    for name, surface in zip(names, surfaces, strict=False):
        z0, xs, ys = surface
        dx, dy, dz = YCB_OBJECTS[name]["dims"]
        radius = 0.5 * np.hypot(dx, dz)
        for _ in range(200):
            x = rng.uniform(xs[0] + radius, xs[1] - radius)
            y = rng.uniform(ys[0] + radius, ys[1] - radius)
            if all(
                np.hypot(x - px, y - py) > radius + pr + 0.01 or pz != z0
                for px, py, pz, pr in placed
            ):
                break
        placed.append((x, y, z0, radius))
        # Upright (the object's +y, its bottom, down), turned about the vertical to within
        # 70 deg of facing the robot.
        yaw = float(np.degrees(rng.uniform(-1.2, 1.2)))
        manipulands.append(
            {
                "model": name,
                "pose": {
                    "xyz": [float(x), float(y), z0 + dy / 2 + 0.001],
                    "rpy_deg": [-90.0, 0.0, yaw],
                },
            }
        )
    scenario = {"setup": "cabinet", "cabinet_doors_open_deg": [90, 90], "manipulands": manipulands}
    if iiwa is not None:
        scenario["iiwa_initial_position"] = list(iiwa)
    return scenario


def _buildable_scene(seed: int, iiwa=None) -> dict:
    """The first of the seeded scenes seed, seed + 1, ... whose objects start clear of the
    arm (the station refuses the others)."""
    from manipulation.station import ScenarioError

    for attempt in range(seed, seed + 50):
        scenario = _scene(attempt, iiwa)
        try:
            MakeManipulationStation(LoadScenario(data=scenario))
            return scenario
        except ScenarioError:
            continue
    raise RuntimeError("no buildable scene")


# Two scenes with the arm at its default pose, two with it turned aside.
_ASIDE = [-1.4, 0.3, 0, -1.8, 0, 1.2, 0]
SCENE_SPECS = [(1100, None), (1200, None), (1300, _ASIDE), (1400, _ASIDE)]


class StationView:
    """One scene rendered by the station's camera, with its ground truth."""

    def __init__(self, scenario_data: dict):
        self.station = MakeManipulationStation(LoadScenario(data=scenario_data))
        self.context = self.station.CreateDefaultContext()
        self.rgb = self.station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image").Eval(
            self.context
        )
        label = self.station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_label_image").Eval(
            self.context
        )
        plant = self.station.plant()
        plant_context = plant.GetMyContextFromRoot(self.context)
        self.camera_info = data.make_camera_info(data.estimator_camera())
        X_CW = self.station.camera_pose(ESTIMATOR_CAMERA).inverse()
        self.X_WO, self.visible = {}, {}
        for m in scenario_data["manipulands"]:
            body = plant.GetBodyByName(YCB_OBJECTS[m["model"]]["body"])
            X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
            self.X_WO[m["model"]] = X_WO
            # The station's render labels are the bodies' indices.
            _, self.visible[m["model"]] = data.visibility(
                label.data, int(body.index()), m["model"], X_CW.multiply(X_WO), self.camera_info
            )

    def unoccluded(self) -> list[str]:
        return [n for n, v in self.visible.items() if v >= UNOCCLUDED]


@pytest.fixture(scope="module")
def scenes():
    return [_buildable_scene(seed, iiwa) for seed, iiwa in SCENE_SPECS]


@pytest.fixture(scope="module")
def views(scenes):
    return [StationView(s) for s in scenes]


@pytest.fixture(scope="module")
def estimator(views):
    return MakeDopePoseEstimator(views[0].station)


def _estimate(estimator, rgb):
    context = estimator.CreateDefaultContext()
    estimator.get_input_port(0).FixValue(context, rgb)
    return estimator.GetOutputPort("pose_bundle").Eval(context), context


def _errors(name, X_est: RigidTransform, X_true: RigidTransform) -> tuple[float, float]:
    position = float(np.linalg.norm(X_est.translation() - X_true.translation()))
    return position, data.symmetric_rotation_error(name, X_est.rotation(), X_true.rotation())


# --- The data generator ----------------------------------------------------------------------


def test_generator_labels_and_determinism(tmp_path):
    first = data.generate(tmp_path / "a", 3, seed=5, chunk=3, progress=False)
    second = data.generate(tmp_path / "b", 3, seed=5, chunk=3, progress=False)
    assert (tmp_path / "a" / "labels.json").read_bytes() == (
        tmp_path / "b" / "labels.json"
    ).read_bytes()
    for i in range(3):
        name = f"images/{i:06d}.png"
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert first["samples"] == second["samples"]

    import cv2

    info = data.make_camera_info(data.estimator_camera())
    checked = 0
    for sample in first["samples"]:
        label = cv2.imread(str(tmp_path / "a" / sample["label_image"]), cv2.IMREAD_UNCHANGED)
        X_WC = RigidTransform(np.array(sample["X_WC"]))
        for name, o in sample["objects"].items():
            if not o["present"]:
                continue
            X_CO = RigidTransform(np.array(o["X_CO"]))
            keypoints = np.array(o["keypoints"])
            # The labels agree with the pose (the centroid is the object frame's origin).
            np.testing.assert_allclose(
                keypoints[8], data.project(info, X_CO.translation())[0], atol=1e-6
            )
            assert o["visible_pixels"] == np.count_nonzero(
                label == first["meta"]["render_labels"][name]
            )
            u, v = np.floor(keypoints[8]).astype(int)
            if o["visibility"] >= 0.95 and 0 <= u < 640 and 0 <= v < 480:
                # A wholly visible object's centroid lands on its own pixels.
                assert label[v, u] == first["meta"]["render_labels"][name], name
                checked += 1
        assert X_WC.translation() == pytest.approx(
            data.estimator_camera().pose.to_rigid_transform().translation(), abs=0.06
        )
    assert checked >= 2
    json.dumps(first["meta"])  # the metadata is plain data


def test_keypoint_pose_of_the_can_faces_the_camera():
    X_CO = RigidTransform([0.1, -0.05, 0.8])
    X = data.keypoint_pose("005_tomato_soup_can", X_CO)
    # Turned about the can's axis only, until its +z points at the camera as best it can.
    np.testing.assert_allclose(
        X.rotation().matrix()[:, 1], X_CO.rotation().matrix()[:, 1], atol=1e-12
    )
    to_camera = -X.translation() / np.linalg.norm(X.translation())
    z = X.rotation().matrix()[:, 2]
    assert z @ to_camera == pytest.approx(np.sqrt(1 - to_camera[1] ** 2), abs=1e-9)
    box = data.keypoint_pose("003_cracker_box", X_CO)
    assert box.IsExactlyEqualTo(X_CO)


# --- The estimator on the station's images ---------------------------------------------------


def test_ports_and_docstring(estimator):
    assert "pydrake_system::" in DopePoseEstimator.__doc__
    assert [estimator.get_input_port(i).get_name() for i in range(estimator.num_input_ports())] == [
        "rgb_image"
    ]
    assert [
        estimator.get_output_port(i).get_name() for i in range(estimator.num_output_ports())
    ] == ["pose_bundle", "annotated_image"]
    assert estimator.object_names == list(OBJECT_NAMES)


def test_finds_every_unoccluded_object(views, estimator):
    """Detection, and the error of each estimate before refinement."""
    errors = []
    unoccluded = 0
    for view in views:
        bundle, _ = _estimate(estimator, view.rgb)
        for name in view.unoccluded():
            unoccluded += 1
            assert name in bundle, (
                f"{name} ({view.visible[name]:.0%} visible) not found; found {sorted(bundle)}"
            )
            position, angle = _errors(name, bundle[name], view.X_WO[name])
            errors.append((name, position, angle))
        for name in bundle:
            assert name in view.X_WO, f"{name} found but not in the scene"
    assert unoccluded >= 10  # the scenes test something
    print("\n".join(f"{n}: {100 * p:.1f} cm, {a:.1f} deg" for n, p, a in errors))
    for name, position, angle in errors:
        assert position < MAX_POSITION_ERROR, (name, position)
        assert angle < MAX_ROTATION_ERROR, (name, angle)
    assert np.median([p for _, p, _ in errors]) < MAX_MEDIAN_POSITION_ERROR


def test_refined_estimates_are_within_2cm(scenes, views, estimator):
    """The estimates are close enough for the pose refinement (ICP on the station's cloud)
    to converge: ADD-S below 2 cm after it."""
    from manipulation.perception import AddPointCloudPipeline, MakePoseRefinement, pose_error
    from manipulation.perception.models import model_point_cloud

    for scenario_data, view in zip(scenes, views, strict=False):
        builder = DiagramBuilder()
        station = builder.AddSystem(MakeManipulationStation(LoadScenario(data=scenario_data)))
        dope = builder.AddSystem(MakeDopePoseEstimator(station))
        refinement = builder.AddSystem(MakePoseRefinement(OBJECT_NAMES))
        cloud = AddPointCloudPipeline(builder, station)
        builder.Connect(
            station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image"),
            dope.GetInputPort("rgb_image"),
        )
        builder.Connect(dope.GetOutputPort("pose_bundle"), refinement.GetInputPort("pose_bundle"))
        builder.Connect(cloud, refinement.GetInputPort("point_cloud"))
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        refined = refinement.GetOutputPort("refined_pose_bundle").Eval(
            refinement.GetMyContextFromRoot(context)
        )
        for name in view.unoccluded():
            error = pose_error(
                view.X_WO[name], refined[name], model_point_cloud(name, 500), symmetric=True
            )
            print(f"{name}: ADD-S {100 * error['add_m']:.2f} cm after refinement")
            assert error["add_m"] < MAX_REFINED_ADDS, (name, error)


def test_inference_runs_once_per_image(views, estimator):
    context = estimator.CreateDefaultContext()
    estimator.GetInputPort("rgb_image").FixValue(context, views[0].rgb)
    before = estimator.num_inferences
    estimator.GetOutputPort("pose_bundle").Eval(context)
    estimator.GetOutputPort("annotated_image").Eval(context)
    estimator.GetOutputPort("pose_bundle").Eval(context)
    assert estimator.num_inferences == before + 1
    estimator.GetInputPort("rgb_image").FixValue(context, views[1].rgb)
    estimator.GetOutputPort("annotated_image").Eval(context)
    estimator.GetOutputPort("pose_bundle").Eval(context)
    assert estimator.num_inferences == before + 2


def test_stale_detections_are_cleared(scenes, views, estimator):
    view = views[2]
    name = view.unoccluded()[0]
    context = estimator.CreateDefaultContext()
    port = estimator.GetInputPort("rgb_image")
    port.FixValue(context, view.rgb)
    assert name in estimator.GetOutputPort("pose_bundle").Eval(context)
    # The same scene without that object: the bundle must not keep its old pose.
    without = StationView(
        dict(scenes[2], manipulands=[m for m in scenes[2]["manipulands"] if m["model"] != name])
    )
    port.FixValue(context, without.rgb)
    assert name not in estimator.GetOutputPort("pose_bundle").Eval(context)
    # And an image with nothing in it gives an empty bundle, and the image unchanged.
    blank = ImageRgba8U(640, 480)
    blank.mutable_data[:] = 128
    port.FixValue(context, blank)
    assert estimator.GetOutputPort("pose_bundle").Eval(context) == {}
    np.testing.assert_array_equal(
        estimator.GetOutputPort("annotated_image").Eval(context).data, blank.data
    )


def test_annotated_image_draws_the_cuboids(views, estimator):
    from manipulation.perception.dope.estimator import project_cuboid

    view = views[2]
    bundle, context = _estimate(estimator, view.rgb)
    annotated = np.asarray(estimator.GetOutputPort("annotated_image").Eval(context).data)
    original = np.asarray(view.rgb.data)
    assert annotated.shape == original.shape
    changed = np.any(annotated != original, axis=2)
    assert changed.any()
    X_CW = estimator.X_WC().inverse()
    for name, X_WO in bundle.items():
        corners = project_cuboid(name, X_CW.multiply(X_WO), view.camera_info)
        u, v = np.round(corners[8]).astype(int)  # the centroid's dot
        assert changed[v, u], name
    # Away from every drawn cuboid (and its label), the image is the input.
    mask = np.zeros_like(changed)
    for name, X_WO in bundle.items():
        uv = project_cuboid(name, X_CW.multiply(X_WO), view.camera_info)
        u0, v0 = np.floor(uv.min(0)).astype(int) - 4
        u1, v1 = np.ceil(uv.max(0)).astype(int) + 4
        mask[max(v0 - 20, 0) : v1, max(u0, 0) : u1 + 160] = True
    assert not changed[~mask].any()


def test_clear_errors_for_wrong_input(estimator):
    context = estimator.CreateDefaultContext()
    with pytest.raises(RuntimeError, match=r"'rgb_image' is not connected.*ImageRgba8U"):
        estimator.GetOutputPort("pose_bundle").Eval(context)
    estimator.GetInputPort("rgb_image").FixValue(context, ImageRgba8U(320, 240))
    with pytest.raises(
        ValueError,
        match=r"'rgb_image' expects a 640 x 480 ImageRgba8U.*"
        r"got 320 x 240",
    ):
        estimator.GetOutputPort("annotated_image").Eval(context)


def test_unknown_object_and_camera_names(views):
    with pytest.raises(ValueError, match="no object named"):
        MakeDopePoseEstimator(views[0].station, object_names=["011_banana"])
    with pytest.raises(KeyError, match="no camera named 'x'"):
        MakeDopePoseEstimator(views[0].station, camera_name="x")
    only_two = MakeDopePoseEstimator(
        views[0].station, object_names=["003_cracker_box", "009_gelatin_box"]
    )
    bundle, _ = _estimate(only_two, views[0].rgb)
    assert set(bundle) <= {"003_cracker_box", "009_gelatin_box"}


def test_the_estimator_is_exported_from_perception_without_loading_torch_early():
    import subprocess
    import sys

    code = (
        "import sys, manipulation.perception as p; assert 'torch' not in sys.modules; "
        "from manipulation.perception import DopePoseEstimator, MakeDopePoseEstimator; "
        "from manipulation.perception.dope import estimator; "
        "assert DopePoseEstimator is estimator.DopePoseEstimator; "
        "assert 'DopePoseEstimator' in p.__all__"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
