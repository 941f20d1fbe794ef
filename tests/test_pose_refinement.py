"""PoseRefinement on the rendered cabinet scene: segment, align, score; and its System contract.

One station is rendered for the whole module; the refinement systems share its point cloud, so
each test only re-runs the (cheap) refinement for its pose bundle.
"""

import logging
import re

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from manipulation.models import YCB_OBJECTS
from manipulation.perception import (
    BENCHMARK_ADD_THRESHOLD,
    CABINET_SHELF_TOPS_Z,
    AddPointCloudPipeline,
    MakePoseRefinement,
    ObjectModel,
    PoseRefinement,
    align_point_to_point,
    fits_the_cloud,
    model_extent,
    model_point_cloud,
    pose_error,
    segment_box_around_guess,
    segment_mustard_by_colour,
    segment_potted_meat_near_shelf,
)
from manipulation.station import MakeManipulationStation

pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered in dot:RuntimeWarning")

SOUP, MUSTARD, MEAT = "005_tomato_soup_can", "006_mustard_bottle", "010_potted_meat_can"
OBJECTS = [SOUP, MUSTARD, MEAT]
SYMMETRIC = {SOUP}  # a cylinder: its turn about its axis is invisible to geometry, so ADD-S


class CountingAlignment:
    """The default alignment, counting its calls."""

    def __init__(self):
        self.calls = 0

    def __call__(self, *args):
        self.calls += 1
        return align_point_to_point(*args)


@pytest.fixture(scope="module")
def scene():
    """The shipped cabinet scenario; two PoseRefinements on its merged cloud, one with the
    defaults ("default") and one with the thesis's custom segmentations ("custom"), both fed
    from the exported input `pose_bundle`."""
    station = MakeManipulationStation("cabinet")
    builder = DiagramBuilder()
    builder.AddSystem(station)
    cloud = AddPointCloudPipeline(builder, station)
    counter = CountingAlignment()
    refinements = {
        "default": MakePoseRefinement(OBJECTS, alignments={SOUP: counter}),
        "custom": MakePoseRefinement(
            OBJECTS,
            segmentations={
                MUSTARD: segment_mustard_by_colour,
                MEAT: segment_potted_meat_near_shelf,
            },
        ),
        "checked": MakePoseRefinement(OBJECTS, checks={n: fits_the_cloud for n in OBJECTS}),
    }
    for name, refinement in refinements.items():
        builder.AddNamedSystem(f"pose_refinement_{name}", refinement)
        builder.Connect(cloud, refinement.GetInputPort("point_cloud"))
        if name == "default":
            builder.ExportInput(refinement.GetInputPort("pose_bundle"), "pose_bundle")
        else:
            builder.ConnectInput("pose_bundle", refinement.GetInputPort("pose_bundle"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant = station.plant()
    plant_context = plant.GetMyContextFromRoot(context)
    truth = {
        name: plant.EvalBodyPoseInWorld(
            plant_context, plant.GetBodyByName(YCB_OBJECTS[name]["body"])
        )
        for name in OBJECTS
    }
    return dict(
        diagram=diagram,
        context=context,
        refinements=refinements,
        truth=truth,
        counter=counter,
        cloud=cloud.Eval(cloud_context(diagram, context, cloud)),
    )


def cloud_context(diagram, context, port):
    return port.get_system().GetMyContextFromRoot(context)


def refine(scene, which, bundle, port="refined_pose_bundle"):
    scene["diagram"].GetInputPort("pose_bundle").FixValue(scene["context"], bundle)
    system = scene["refinements"][which]
    return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(scene["context"]))


def perturbed(X, seed, distance=0.02, angle_deg=10.0):
    """X moved by exactly `distance` (m) and turned by exactly `angle_deg` about its own origin,
    in seeded random directions."""
    rng = np.random.default_rng(seed)
    u, axis = rng.normal(size=(2, 3))
    R = RotationMatrix(AngleAxis(np.radians(angle_deg), axis / np.linalg.norm(axis)))
    return RigidTransform(X.rotation() @ R, X.translation() + distance * u / np.linalg.norm(u))


CASES = [
    ("default", SOUP),
    ("default", MUSTARD),
    ("default", MEAT),
    ("custom", MUSTARD),
    ("custom", MEAT),
]


@pytest.mark.parametrize("which, name", CASES)
def test_refinement_reaches_the_benchmark_accuracy(scene, which, name):
    p_M = model_point_cloud(name)
    X_true = scene["truth"][name]
    for seed in range(3):
        X_init = perturbed(X_true, seed)
        X_refined = refine(scene, which, {name: X_init})[name]
        before = pose_error(X_true, X_init, p_M, symmetric=name in SYMMETRIC)
        after = pose_error(X_true, X_refined, p_M, symmetric=name in SYMMETRIC)
        print(
            f"{which} {name} seed {seed}: ADD{'-S' if name in SYMMETRIC else ''} "
            f"{1000 * before['add_m']:.1f} -> {1000 * after['add_m']:.1f} mm"
        )
        assert after["add_m"] < BENCHMARK_ADD_THRESHOLD
        assert after["add_m"] < 0.5 * before["add_m"]


def test_all_objects_in_one_bundle(scene):
    bundle = {name: perturbed(scene["truth"][name], 7) for name in OBJECTS}
    refined = refine(scene, "custom", bundle)
    assert set(refined) == set(OBJECTS)
    for name in OBJECTS:
        error = pose_error(
            scene["truth"][name],
            refined[name],
            model_point_cloud(name),
            symmetric=name in SYMMETRIC,
        )
        assert error["add_m"] < BENCHMARK_ADD_THRESHOLD


def test_segmented_clouds(scene):
    X_true = scene["truth"]
    bundle = {MUSTARD: perturbed(X_true[MUSTARD], 0), MEAT: perturbed(X_true[MEAT], 0)}
    refine(scene, "custom", bundle)
    system = scene["refinements"]["custom"]
    context = system.GetMyContextFromRoot(scene["context"])
    # The mustard's yellow points: nearly all on the mustard (within 5 mm of its model).
    mustard = system.GetOutputPort(f"segmented_point_cloud_{MUSTARD}").Eval(context)
    assert mustard.size() > 2000 and mustard.has_rgbs()
    p_O = X_true[MUSTARD].inverse() @ mustard.xyzs().astype(float)
    half = np.array(YCB_OBJECTS[MUSTARD]["dims"])[:, None] / 2
    assert np.mean(np.all(np.abs(p_O) <= half + 0.005, axis=0)) > 0.99
    # The potted meat's: nothing on or below the lower shelf's top.
    meat = system.GetOutputPort(f"segmented_point_cloud_{MEAT}").Eval(context)
    assert meat.size() > 1000
    assert meat.xyzs()[2].min() > CABINET_SHELF_TOPS_Z[1]
    # Not in the bundle: an empty cloud.
    soup = system.GetOutputPort(f"segmented_point_cloud_{SOUP}").Eval(context)
    assert soup.size() == 0


def test_empty_segmentation_keeps_the_initial_pose_and_warns(scene, caplog):
    # A guess a metre above the table: nothing of the scene is in the box around it.
    X_init = RigidTransform([0.5, 0.0, 1.5])
    with caplog.at_level(logging.WARNING, logger="manipulation.perception"):
        refined = refine(scene, "default", {MUSTARD: X_init})
    assert refined[MUSTARD].IsExactlyEqualTo(X_init)
    assert any(
        MUSTARD in r.getMessage() and r.name == "manipulation.perception" for r in caplog.records
    )


def test_a_check_leaves_out_a_pose_the_cloud_does_not_bear_out(scene, caplog):
    """fits_the_cloud: the true poses have most of their model points on the merged cloud, a
    pose 10 cm off has few; in PoseRefinement a rejected object is left out, with a warning,
    and a right one is refined as without the check."""
    p_W = scene["cloud"].xyzs().astype(float)
    p_W = p_W[:, np.all(np.isfinite(p_W), axis=0)]
    for name in OBJECTS:
        p_M = model_point_cloud(name, 1000)
        X = scene["truth"][name]
        assert fits_the_cloud(p_W, None, p_M, X) == ""
        off = RigidTransform(X.rotation(), X.translation() + [0.0, 0.1, 0.0])
        assert "of its model points" in fits_the_cloud(p_W, None, p_M, off, min_fraction=0.45)
    assert "no scene point" in fits_the_cloud(
        p_W, None, model_point_cloud(SOUP, 100), RigidTransform([0.5, 0.0, 1.5])
    )
    bundle = {SOUP: perturbed(scene["truth"][SOUP], 0), MUSTARD: RigidTransform([0.5, 0.0, 1.5])}
    with caplog.at_level(logging.WARNING, logger="manipulation.perception"):
        refined = refine(scene, "checked", bundle)
    assert set(refined) == {SOUP}
    assert refined[SOUP].IsNearlyEqualTo(refine(scene, "default", bundle)[SOUP], 1e-9)
    assert any("leaving out '006_mustard_bottle'" in r.getMessage() for r in caplog.records)
    with pytest.raises(ValueError, match="checks for"):
        MakePoseRefinement([SOUP], checks={MUSTARD: fits_the_cloud})


def test_objects_absent_from_the_bundle_are_absent_from_the_output(scene):
    refined = refine(scene, "default", {SOUP: perturbed(scene["truth"][SOUP], 0)})
    assert set(refined) == {SOUP}
    assert refine(scene, "default", {}) == {}


def test_objects_without_a_model_pass_through(scene):
    X = RigidTransform([0.9, 0.1, 0.6])
    refined = refine(scene, "default", {"009_gelatin_box": X})
    assert refined["009_gelatin_box"].IsExactlyEqualTo(X)


def test_refinement_runs_once_per_input_change(scene):
    counter = scene["counter"]
    system = scene["refinements"]["default"]
    context = system.GetMyContextFromRoot(scene["context"])
    refine(scene, "default", {SOUP: perturbed(scene["truth"][SOUP], 1)})
    calls = counter.calls
    system.GetOutputPort("refined_pose_bundle").Eval(context)
    system.GetOutputPort(f"segmented_point_cloud_{SOUP}").Eval(context)
    system.GetOutputPort(f"segmented_point_cloud_{MUSTARD}").Eval(context)
    assert counter.calls == calls  # both outputs read the one cached refinement
    refine(scene, "default", {SOUP: perturbed(scene["truth"][SOUP], 2)})
    system.GetOutputPort(f"segmented_point_cloud_{SOUP}").Eval(context)
    assert counter.calls == calls + 1  # a new bundle: refined once more


def test_docstring_port_block_matches_the_ports():
    system = PoseRefinement(
        {"a": ObjectModel(np.zeros((3, 4))), "b": ObjectModel(np.zeros((3, 4)))}
    )
    block = PoseRefinement.__doc__.split(".. pydrake_system::")[1]
    names = re.findall(r"^\s*-\s*(\S+)\s*$", block.split("output_ports:")[0], re.M)
    assert names == [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
    out_block = block.split("output_ports:")[1].split("\n\n    -")[0]
    patterns = [n for n in re.findall(r"^\s*-\s*(\S+)\s*$", out_block, re.M) if n != "..."]
    outputs = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
    assert outputs == ["refined_pose_bundle", "segmented_point_cloud_a", "segmented_point_cloud_b"]
    regexes = {re.sub(r"\\\{name\d*\\\}", r"\\w+", re.escape(p)) for p in patterns}
    for output in outputs:
        assert any(re.fullmatch(r, output) for r in regexes), output
    assert re.search(r"name:\s*PoseRefinement", block)


def test_pose_error():
    p_M = model_point_cloud(SOUP)
    X = RigidTransform(RotationMatrix.MakeXRotation(0.3), [0.5, 0.1, 0.2])
    assert pose_error(X, X, p_M) == {"translation_m": 0.0, "rotation_deg": 0.0, "add_m": 0.0}
    moved = RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, 0.01])
    error = pose_error(X, moved, p_M)
    assert error["translation_m"] == pytest.approx(0.01)
    assert error["add_m"] == pytest.approx(0.01)
    # A turn about the can's axis (its y): ADD sees it, ADD-S (nearly) does not.
    turned = X @ RigidTransform(RotationMatrix.MakeYRotation(np.radians(30)))
    assert pose_error(X, turned, p_M)["rotation_deg"] == pytest.approx(30)
    assert pose_error(X, turned, p_M)["add_m"] > 0.01
    assert pose_error(X, turned, p_M, symmetric=True)["add_m"] < 0.002


def test_model_point_clouds():
    for name, info in YCB_OBJECTS.items():
        p_M = model_point_cloud(name, 500, seed=3)
        assert p_M.shape == (3, 500)
        np.testing.assert_array_equal(p_M, model_point_cloud(name, 500, seed=3))
        half = np.array(info["dims"])[:, None] / 2
        assert np.all(np.abs(p_M) <= half + 1e-9)
        assert model_extent(name) == pytest.approx(max(info["dims"]))
    # The soup can's points are on its surface: on the side (radius 33 mm) or an end.
    p = model_point_cloud(SOUP)
    on_side = np.isclose(np.hypot(p[0], p[2]), 0.033, atol=1e-4)
    on_end = np.isclose(np.abs(p[1]), 0.0505, atol=1e-9)
    assert np.all(on_side | on_end)
    # Area-weighted: the side is pi D h, the ends 2 pi R^2 -> 75 % of points on the side.
    assert np.mean(on_side & ~on_end) == pytest.approx(0.754, abs=0.03)


def test_segmentation_signature_on_synthetic_points():
    p_M = model_point_cloud(MEAT, 300)
    X = RigidTransform([0.9, -0.1, 0.333])
    p_W = np.hstack([X @ p_M, [[0.9], [-0.1], [0.29]], [[3.0], [3.0], [3.0]]])
    colors = np.full(p_W.shape, 128, np.uint8)
    for segment in (segment_box_around_guess, segment_potted_meat_near_shelf):
        p, c = segment(p_W, colors, p_M, X)
        assert p.shape[0] == 3 and c.shape == p.shape and c.dtype == np.uint8
        assert not np.any(p[0] == 3.0)
    p, _ = segment_potted_meat_near_shelf(p_W, colors, p_M, X)
    assert p[2].min() > CABINET_SHELF_TOPS_Z[1]
    p, _ = segment_mustard_by_colour(p_W, colors, p_M, X)  # grey: nothing is yellow
    assert p.shape == (3, 0)


def test_pose_error_of_a_symmetric_object_ignores_the_turn_about_its_axis():
    from pydrake.math import RigidTransform, RollPitchYaw

    p_M = model_point_cloud("005_tomato_soup_can", num_points=500)
    X_true = RigidTransform(RollPitchYaw(-np.pi / 2, 0, 0), [0.5, 0, 0.05])
    turned = X_true @ RigidTransform(RollPitchYaw(0, 2.0, 0), [0, 0, 0])  # 115° about the can's y
    e = pose_error(X_true, turned, p_M, symmetric=True)
    assert e["rotation_deg"] < 1e-6 and e["add_m"] < 0.004
    tilted = X_true @ RigidTransform(RollPitchYaw(np.radians(10), 0, 0), [0, 0, 0])
    assert abs(pose_error(X_true, tilted, p_M, symmetric=True)["rotation_deg"] - 10) < 1e-6
    assert abs(pose_error(X_true, turned, p_M)["rotation_deg"] - np.degrees(2.0)) < 1e-6
