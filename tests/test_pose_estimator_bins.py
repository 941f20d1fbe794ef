"""The DOPE-like estimator in the clutter setup: its data generator's piles in the bins, and the
shipped clutter weights (`weights_clutter_bins.pt`) with the clutter refinement on clutter scenes
that training never saw: the objects dropped into bin1 by the station's own clutter scenario
(seeded) and settled by a real simulation.

An object counts as unoccluded when at least UNOCCLUDED of its silhouette is visible in camera
0's label image.
"""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from manipulation.integration.wiring import MakeStationPoseRefinement, static_boxes
from manipulation.models import YCB_OBJECTS
from manipulation.perception import AddPointCloudPipeline, pose_error
from manipulation.perception.dope import (
    ESTIMATOR_CAMERA,
    MakeDopePoseEstimator,
    data,
    weights_for_setup,
)
from manipulation.perception.models import model_point_cloud
from manipulation.planning.behaviors import RobotModel
from manipulation.station import MakeManipulationStation
from manipulation.tasks.clutter import bin_volumes, clutter_scenario, where

UNOCCLUDED = 0.6
SEEDS = (100, 101, 102, 103, 104, 105)  # clutter scenario seeds (the benchmark's are 0-19)
SETTLE = 2.5  # s simulated for the drop
# Thresholds from the measured figures (settled clutter seeds 0-5: 12 of the 21 objects at
# least half seen were found, 11 of those 12 refined under 2 cm), with some margin.
MIN_FOUND = 0.4  # of the unoccluded objects
MAX_ACROSS_ERROR = 0.05  # m, the estimator alone, across its camera's line of sight
MIN_REFINED = 0.75  # of the objects found: ADD-S < 2 cm after the refinement
MAX_REFINED_ADDS = 0.02


class SettledScene:
    """A clutter scene after the drop: the station's diagram with the estimator and the
    refinement, the true poses and camera 0's visibility of each object."""

    def __init__(self, seed: int):
        builder = DiagramBuilder()
        station = builder.AddSystem(MakeManipulationStation(clutter_scenario(seed, cameras=None)))
        self.estimator = builder.AddSystem(MakeDopePoseEstimator(station))
        self.refinement = builder.AddSystem(MakeStationPoseRefinement(station))
        cloud = AddPointCloudPipeline(builder, station)
        builder.Connect(
            station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image"),
            self.estimator.GetInputPort("rgb_image"),
        )
        builder.Connect(
            self.estimator.GetOutputPort("pose_bundle"), self.refinement.GetInputPort("pose_bundle")
        )
        builder.Connect(cloud, self.refinement.GetInputPort("point_cloud"))
        for name in ("iiwa_position", "iiwa_feedforward_torque", "wsg_position", "wsg_force_limit"):
            builder.ExportInput(station.GetInputPort(name), name)
        self.diagram = builder.Build()
        self.station = station
        simulator = Simulator(self.diagram)
        self.context = simulator.get_mutable_context()
        for name, value in (
            ("iiwa_position", _q0(station)),
            ("iiwa_feedforward_torque", np.zeros(7)),
            ("wsg_position", [0.1]),
            ("wsg_force_limit", [40.0]),
        ):
            self.diagram.GetInputPort(name).FixValue(self.context, value)
        simulator.AdvanceTo(SETTLE)
        plant = station.plant()
        plant_context = plant.GetMyContextFromRoot(self.context)
        station_context = station.GetMyContextFromRoot(self.context)
        label = station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_label_image").Eval(
            station_context
        )
        info = data.make_camera_info(data.estimator_camera(ESTIMATOR_CAMERA, "clutter_bins"))
        X_CW = station.camera_pose(ESTIMATOR_CAMERA).inverse()
        self.X_WO, self.visible = {}, {}
        for m in station.scenario.manipulands:
            body = plant.GetBodyByName(
                YCB_OBJECTS[m.model]["body"], plant.GetModelInstanceByName(m.instance_name)
            )
            X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
            self.X_WO[m.model] = X_WO
            _, self.visible[m.model] = data.visibility(
                label.data, int(body.index()), m.model, X_CW.multiply(X_WO), info
            )

    def estimated(self):
        return self.estimator.GetOutputPort("pose_bundle").Eval(
            self.estimator.GetMyContextFromRoot(self.context)
        )

    def refined(self):
        return self.refinement.GetOutputPort("refined_pose_bundle").Eval(
            self.refinement.GetMyContextFromRoot(self.context)
        )

    def unoccluded(self):
        return [n for n, v in self.visible.items() if v >= UNOCCLUDED]


def _q0(station):
    from manipulation.station import iiwa_initial_position

    return iiwa_initial_position(station.scenario)


@pytest.fixture(scope="module")
def scenes():
    return [SettledScene(seed) for seed in SEEDS]


def test_generator_drops_the_objects_into_the_bins(tmp_path):
    first = data.generate(tmp_path / "a", 4, seed=3, chunk=4, progress=False, setup="clutter_bins")
    data.generate(tmp_path / "b", 4, seed=3, chunk=4, progress=False, setup="clutter_bins")
    assert (tmp_path / "a" / "labels.json").read_bytes() == (
        tmp_path / "b" / "labels.json"
    ).read_bytes()
    assert data.dataset_setup(first) == "clutter_bins"
    robot = RobotModel(clutter_scenario(0))
    bins = bin_volumes(robot)
    camera = data.estimator_camera(ESTIMATOR_CAMERA, "clutter_bins")
    in_bins, stacked = 0, 0
    for sample in first["samples"]:
        X_WC = RigidTransform(np.array(sample["X_WC"]))
        assert X_WC.translation() == pytest.approx(
            camera.pose.to_rigid_transform().translation(), abs=0.06
        )
        for name, o in sample["objects"].items():
            if not o["present"]:
                continue
            X_WO = X_WC @ RigidTransform(np.array(o["X_CO"]))
            in_bins += where(bins, X_WO) in ("bin1", "bin2")
            # Resting on the floor, or on something (a pile): its centre higher than it
            # could be on the floor alone.
            floor = bins["bin1"].floor_z if where(bins, X_WO) == "bin1" else bins["bin2"].floor_z
            stacked += X_WO.translation()[2] - floor > max(YCB_OBJECTS[name]["dims"]) / 2 + 0.01
    assert in_bins >= 12 and stacked >= 1


def test_weights_for_each_setup():
    assert weights_for_setup("cabinet").name == "weights.pt"
    assert weights_for_setup("clutter_bins").name == "weights_clutter_bins.pt"
    assert weights_for_setup("clutter_bins").exists()
    with pytest.raises(ValueError, match="unknown setup"):
        weights_for_setup("kitchen")


def test_the_clutter_segmentation_leaves_out_the_bins():
    """A can lying on bin1's floor against its back wall: the segmentation keeps the can's
    points and none of the floor's or the wall's."""
    from manipulation.perception import distance_to_boxes, segment_box_off_static

    station = MakeManipulationStation(clutter_scenario(0, cameras=()))
    boxes = static_boxes(station, ("bin1", "bin2"))
    assert len(boxes) == 12  # each bin: floor, four walls and the slope
    refinement = MakeStationPoseRefinement(station)
    assert sorted(refinement.object_names()) == sorted(YCB_OBJECTS)
    robot = RobotModel(clutter_scenario(0))
    floor = bin_volumes(robot)["bin1"]
    name = "005_tomato_soup_can"
    radius = YCB_OBJECTS[name]["dims"][0] / 2
    # Lying on its side (its axis, y, along the world's x), against the back wall (y = -0.825).
    X_WO = RigidTransform(
        RotationMatrix.MakeZRotation(np.pi / 2),
        [-0.15, -0.825 + radius + 0.001, floor.floor_z + radius],
    )
    p_M = model_point_cloud(name, 800)
    p_can = X_WO @ p_M
    rng = np.random.default_rng(0)
    p_floor = np.vstack(
        [rng.uniform(-0.3, 0.0, 600), rng.uniform(-0.82, -0.6, 600), np.full(600, floor.floor_z)]
    )
    p_wall = np.vstack(
        [
            rng.uniform(-0.3, 0.0, 400),
            np.full(400, -0.825),
            rng.uniform(floor.floor_z, floor.rim_z, 400),
        ]
    )
    p_W = np.hstack([p_can, p_floor, p_wall])
    colors = np.zeros(p_W.shape, np.uint8)
    kept, _ = segment_box_off_static(p_W, colors, p_M, X_WO, static_boxes=boxes)
    assert np.all(distance_to_boxes(kept, boxes) > 0.004)
    assert kept.shape[1] >= 0.7 * p_can.shape[1]
    own = distance_to_boxes(kept, [(X_WO, np.array(YCB_OBJECTS[name]["dims"]) / 2 + 0.001)])
    assert np.all(own == 0.0)  # every point kept is the can's


def _box_seen_face_on():
    """The sugar box seen face-on through its +z face by a camera 1.2 m up: its model points
    p_M, the camera's position p_WC, its pose X_WO, the points seen and the line of sight
    through its centre (a unit vector)."""
    p_M = model_point_cloud("004_sugar_box", 8000)  # about a camera's density at 1.2 m
    p_WC = np.array([0.0, 0.0, 1.2])
    X_WO = RigidTransform(RotationMatrix.MakeXRotation(np.pi), [0.01, 0.0, 0.1])
    p_W = X_WO @ p_M
    seen = p_W[:, p_W[2] > p_W[2].max() - 0.002]  # its face towards the camera
    ray = (X_WO.translation() - p_WC) / np.linalg.norm(X_WO.translation() - p_WC)
    return p_M, p_WC, X_WO, seen, ray


def test_snap_along_ray_puts_the_guess_on_the_seen_surface():
    """A box seen face-on through its +z face, guessed 30 cm too far along the line of sight
    (and 1 cm across it): the snapped guess is back within a few millimetres along the ray."""
    from manipulation.perception import snap_along_ray

    p_M, p_WC, X_WO, seen, ray = _box_seen_face_on()
    guess = RigidTransform(X_WO.rotation(), X_WO.translation() + 0.3 * ray + [0.01, 0, 0])
    snapped = snap_along_ray(seen, None, p_M, guess, p_WC)
    error = snapped.translation() - X_WO.translation()
    assert abs(error @ ray) < 0.005
    assert np.linalg.norm(error) < 0.015
    # Nothing near the ray: the guess stays as it is.
    assert snap_along_ray(seen + [[1.0], [0.0], [0.0]], None, p_M, guess, p_WC) is guess


def test_snap_if_it_fits_keeps_the_snap_only_where_the_cloud_bears_it_out():
    """A box seen face-on through its +z face: a guess 30 cm too far along the line of sight is
    snapped back (more of the model on the cloud there); a right guess behind something thin
    on the line of sight stays where it is (snapped onto that, less of the model would be)."""
    from manipulation.perception import cloud_support, snap_along_ray, snap_if_it_fits

    p_M, p_WC, X_WO, seen, ray = _box_seen_face_on()
    far = RigidTransform(X_WO.rotation(), X_WO.translation() + 0.3 * ray)
    snapped = snap_if_it_fits(seen, None, p_M, far, p_WC)
    assert snapped.IsExactlyEqualTo(snap_along_ray(seen, None, p_M, far, p_WC))
    assert abs((snapped.translation() - X_WO.translation()) @ ray) < 0.005
    assert cloud_support(seen, p_M, snapped) > 0.1 and cloud_support(seen, p_M, far) is None
    # A thin plate 10 cm nearer the camera, across the line of sight: the first surface there.
    u, v = np.meshgrid(np.linspace(-0.03, 0.03, 31), np.linspace(-0.03, 0.03, 31))
    plate = (X_WO.translation() - 0.1 / abs(ray[2]) * ray)[:, None] + np.vstack(
        [u.ravel(), v.ravel(), np.zeros(u.size)]
    )
    scene = np.hstack([seen, plate])
    onto_strip = snap_along_ray(scene, None, p_M, X_WO, p_WC)
    assert np.linalg.norm(onto_strip.translation() - X_WO.translation()) > 0.05
    assert snap_if_it_fits(scene, None, p_M, X_WO, p_WC) is X_WO
    # Nothing near the ray: the guess stays as it is.
    assert snap_if_it_fits(seen + [[1.0], [0.0], [0.0]], None, p_M, far, p_WC) is far
    assert cloud_support(seen, p_M, RigidTransform([5.0, 0.0, 0.0])) is None


def test_finds_objects_in_the_pile(scenes):
    """The estimator in the pile: it finds fewer of the unoccluded objects than on the cabinet's
    shelves (the validation scenes of its training: 69 % of the objects at least half seen),
    and places those it finds well across its line of sight and badly along it."""
    found, total, lines = 0, 0, []
    for scene in scenes:
        bundle = scene.estimated()
        p_WC = scene.station.camera_pose(ESTIMATOR_CAMERA).translation()
        for name in scene.unoccluded():
            total += 1
            if name not in bundle:
                continue
            found += 1
            error = bundle[name].translation() - scene.X_WO[name].translation()
            ray = scene.X_WO[name].translation() - p_WC
            ray /= np.linalg.norm(ray)
            across = float(np.linalg.norm(error - (error @ ray) * ray))
            lines.append(
                f"{name[4:]} {100 * np.linalg.norm(error):.1f} (across {100 * across:.1f})"
            )
            assert across < MAX_ACROSS_ERROR, (name, across)
    print(
        f"\nfound {found} of {total} unoccluded objects; position errors (cm): " + ", ".join(lines)
    )
    assert total >= 8
    assert found >= MIN_FOUND * total


def test_refined_poses_in_the_pile(scenes):
    """Each object the estimator finds is refined (along its line of sight onto the cloud, then
    trimmed ICP without the bins' points) to within the benchmark's 2 cm."""
    good, total, lines = 0, 0, []
    for scene in scenes:
        refined, found = scene.refined(), scene.estimated()
        for name in scene.unoccluded():
            if name not in found:
                continue
            total += 1
            error = pose_error(
                scene.X_WO[name], refined[name], model_point_cloud(name, 500), symmetric=True
            )["add_m"]
            good += error < MAX_REFINED_ADDS
            lines.append(f"{name[4:]} {100 * error:.1f}")
    print(f"\nrefined ADD-S (cm): {', '.join(lines)}; {good} of {total} under 2 cm")
    assert total >= 4
    assert good >= MIN_REFINED * total
