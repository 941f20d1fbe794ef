"""Tests of the course's own models (manipulation/models), with real Drake.

Published numbers are written out here again, from docs/facts.md, so that a wrong
number in a model file cannot also be "right" in the test.
"""

import filecmp
import math
import os

import numpy as np
import pytest
from pydrake.all import (
    AddMultibodyPlantSceneGraph,
    Box,
    CameraInfo,
    ClippingRange,
    ColorRenderCamera,
    ConstantVectorSource,
    Cylinder,
    DepthRange,
    DepthRenderCamera,
    DiagramBuilder,
    MakeRenderEngineVtk,
    Mesh,
    Parser,
    RenderCameraCore,
    RenderEngineVtkParams,
    RgbdSensor,
    RigidTransform,
    RollPitchYaw,
    RotationMatrix,
    SceneGraph,
    SchunkWsgPositionController,
    Simulator,
    Sphere,
)

import manipulation.models as models
from manipulation.models import YCB_OBJECTS, add_package_paths, generate_ycb

MODELS_DIR = models.models_dir()
PACKAGE_ROOT = os.path.dirname(MODELS_DIR)  # .../manipulation

ALL_MODELS = {
    "package://manipulation/iiwa/iiwa7.sdf": "iiwa7",
    "package://manipulation/wsg/schunk_wsg_50.sdf": "schunk_wsg_50",
    "package://manipulation/station/table.sdf": "table",
    "package://manipulation/station/cabinet.sdf": "cabinet",
    "package://manipulation/station/bin.sdf": "bin",
}
ALL_MODELS.update({f"package://manipulation/ycb/{name}.sdf": name for name in YCB_OBJECTS})

# Published YCB values (docs/facts.md 3a), in the models' x, y, z axes; kg.
PUBLISHED_YCB = {
    "003_cracker_box": ((0.158, 0.210, 0.060), 0.411, "base_link_cracker"),
    "004_sugar_box": ((0.089, 0.175, 0.038), 0.514, "base_link_sugar"),
    "005_tomato_soup_can": ((0.066, 0.101, 0.066), 0.349, "base_link_soup"),
    "006_mustard_bottle": ((0.085, 0.175, 0.050), 0.603, "base_link_mustard"),
    "009_gelatin_box": ((0.085, 0.073, 0.028), 0.097, "base_link_gelatin"),
    "010_potted_meat_can": ((0.097, 0.082, 0.050), 0.370, "base_link_meat"),
}

# docs/facts.md 1b: (name, |position limit|, velocity, effort, drake:acceleration).
IIWA_LIMITS = [
    ("iiwa_joint_1", 2.96706, 1.7104226670, 176, 8.65),
    ("iiwa_joint_2", 2.0944, 1.7104226670, 176, 5.44),
    ("iiwa_joint_3", 2.96706, 1.7453292520, 110, 5.69),
    ("iiwa_joint_4", 2.0944, 2.2689280276, 110, 11.01),
    ("iiwa_joint_5", 2.96706, 2.4434609528, 110, 11.78),
    ("iiwa_joint_6", 2.0944, 3.1415926536, 40, 13.76),
    ("iiwa_joint_7", 3.05433, 3.1415926536, 40, 13.17),
]
# docs/facts.md 1c: mass, COM, (ixx, iyy, izz) about the COM.
IIWA_INERTIA = [
    (3.863, (-0.013, 0, 0.07), (0.0141, 0.0171, 0.0178)),
    (2.7025, (0, -0.0347, 0.113), (0.0171, 0.0163, 0.006)),
    (2.7258, (0, 0.0668, 0.0344), (0.0170, 0.0061, 0.0162)),
    (3.175, (0, 0.0296, 0.1265), (0.025, 0.0238, 0.0076)),
    (2.73, (0, 0.067, 0.034), (0.017, 0.0061, 0.0162)),
    (1.69, (0.0001, 0.021, 0.076), (0.01, 0.0087, 0.00449)),
    (1.8, (0, 0.0026, 0.0005), (0.0051, 0.0049, 0.0035)),
    (0.4, (0, 0, 0.0294), (0.0004, 0.0004, 0.0005)),
]
# KUKA nominal link lengths (docs/facts.md 1f): base->A2, A2->A4, A4->A6, A6->flange.
KUKA_NOMINAL = (0.340, 0.400, 0.400, 0.126)
# Joint-axis points of the model itself at q = 0 (docs/facts.md 1a; flange 1f).
MODEL_HEIGHTS = (0.3405, 0.7400, 1.1395, 1.2650)


def _make(time_step=0.0):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    parser = Parser(plant)
    parser.SetStrictParsing()
    add_package_paths(parser)
    return builder, plant, scene_graph, parser


def _load(url, time_step=0.0, weld=None):
    """Loads one model; ``weld`` names a frame to weld to the world."""
    builder, plant, scene_graph, parser = _make(time_step)
    (instance,) = parser.AddModels(url=url)
    if weld:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(weld, instance))
    plant.Finalize()
    return builder, plant, scene_graph, instance


# ---------------------------------------------------------------------------
# Loading and hygiene.


@pytest.mark.parametrize("url", sorted(ALL_MODELS))
def test_model_loads_strictly(url):
    # Strict parsing turns every parser warning into an error.
    _, plant, _, instance = _load(url)
    assert plant.GetModelInstanceName(instance) == ALL_MODELS[url]
    assert plant.is_finalized()


def test_package_paths():
    assert os.path.isfile(models.package_xml())
    _, _, _, parser = _make()
    add_package_paths(parser)
    add_package_paths(parser)  # idempotent
    assert os.path.samefile(parser.package_map().GetPath("manipulation"), MODELS_DIR)


def test_nothing_refers_to_drake_models_or_the_network():
    offenders = []
    for root, _, files in os.walk(PACKAGE_ROOT):
        if "__pycache__" in root:
            continue
        for f in files:
            path = os.path.join(root, f)
            with open(path, "rb") as fh:
                data = fh.read()
            if b"drake_models" in data:
                offenders.append(path)
            if root.startswith(MODELS_DIR) and f.endswith(
                (".sdf", ".urdf", ".obj", ".mtl", ".xml")
            ):
                # The drake: XML namespace is a name, not an address anything fetches.
                data = data.replace(b'xmlns:drake="http://drake.mit.edu"', b"")
                if b"http://" in data or b"https://" in data:
                    offenders.append(path)
    assert offenders == []


# ---------------------------------------------------------------------------
# iiwa.


def _rot(axis, angle):
    axis = np.asarray(axis, dtype=float)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _iiwa_analytic(q, heights):
    """Hand-written forward kinematics (product of exponentials).

    At q = 0 the arm is straight up; the axes in the base frame are
    z, y, z, -y, z, y, z and J2, J4, J6 cross the base z axis at
    heights[0..2]; the flange is at heights[3] with the base's orientation.
    Returns the joint centres J2, J4, J6, the flange position and the flange
    rotation, in the base frame."""
    axes = [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
    points = [
        (0, 0, 0),
        (0, 0, heights[0]),
        (0, 0, 0),
        (0, 0, heights[1]),
        (0, 0, 0),
        (0, 0, heights[2]),
        (0, 0, 0),
    ]
    R = np.eye(3)
    p = np.zeros(3)
    transforms = []
    for w, c, qi in zip(axes, points, q, strict=False):
        Ri = _rot(w, qi)
        c = np.asarray(c, dtype=float)
        pi = c - Ri @ c  # rotation about the axis through c
        p = p + R @ pi
        R = R @ Ri
        transforms.append((R.copy(), p.copy()))

    def apply(i, x):
        Ri, pi = transforms[i]
        return Ri @ np.asarray(x, dtype=float) + pi

    J2 = apply(0, (0, 0, heights[0]))
    J4 = apply(2, (0, 0, heights[1]))
    J6 = apply(4, (0, 0, heights[2]))
    flange = apply(6, (0, 0, heights[3]))
    return J2, J4, J6, flange, transforms[6][0]


IIWA_CONFIGS = [
    np.zeros(7),
    np.array([0, math.pi / 2, 0, 0, 0, 0, 0]),
    np.array([0.3, -0.7, 0.5, -1.4, 0.8, 1.1, -0.6]),
    np.array([-1.57, 0.1, 0, -1.2, 0, 1.6, 0]),  # the clutter start pose
]


@pytest.fixture(scope="module")
def iiwa():
    builder, plant, scene_graph, parser = _make()
    (instance,) = parser.AddModels(url=models.IIWA7_URL)
    # The file must not weld the base itself: before this weld link_0 is free.
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", instance))
    plant.Finalize()
    diagram = builder.Build()
    return plant, scene_graph, instance, diagram


def test_iiwa_is_not_welded_in_the_file():
    _, plant, _, instance = _load(models.IIWA7_URL)
    assert plant.num_positions() == 7 + 7  # floating base quaternion + xyz
    assert plant.GetBodyByName("iiwa_link_0", instance).is_floating_base_body()


def test_iiwa_names_and_limits(iiwa):
    plant, _, instance, _ = iiwa
    assert plant.num_positions(instance) == 7
    for i in range(8):
        plant.GetBodyByName(f"iiwa_link_{i}", instance)
    plant.GetFrameByName("iiwa_link_ee", instance)
    for name, pos, vel, effort, acc in IIWA_LIMITS:
        joint = plant.GetJointByName(name, instance)
        assert joint.type_name() == "revolute"
        np.testing.assert_allclose(joint.position_lower_limits(), [-pos], atol=1e-9)
        np.testing.assert_allclose(joint.position_upper_limits(), [pos], atol=1e-9)
        np.testing.assert_allclose(joint.velocity_upper_limits(), [vel], atol=1e-9)
        np.testing.assert_allclose(joint.velocity_lower_limits(), [-vel], atol=1e-9)
        np.testing.assert_allclose(joint.acceleration_upper_limits(), [acc], atol=1e-9)
        np.testing.assert_allclose(joint.default_damping_vector(), [0.0])
        actuator = plant.GetJointActuatorByName(name, instance)
        assert actuator.effort_limit() == pytest.approx(effort)
        assert actuator.default_gear_ratio() == pytest.approx(160)


def test_iiwa_inertias(iiwa):
    plant, _, instance, _ = iiwa
    context = plant.CreateDefaultContext()
    total = 0.0
    for i, (mass, com, moments) in enumerate(IIWA_INERTIA):
        body = plant.GetBodyByName(f"iiwa_link_{i}", instance)
        M = body.CalcSpatialInertiaInBodyFrame(context)
        assert M.get_mass() == pytest.approx(mass)
        np.testing.assert_allclose(M.get_com(), com, atol=1e-12)
        assert M.IsPhysicallyValid()
        I_com = M.Shift(M.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
        np.testing.assert_allclose(I_com, np.diag(moments), atol=1e-10)
        total += mass
    assert total == pytest.approx(19.086, abs=1e-3)


def test_iiwa_forward_kinematics(iiwa):
    plant, _, instance, _ = iiwa
    context = plant.CreateDefaultContext()
    W = plant.world_frame()
    for q in IIWA_CONFIGS:
        plant.SetPositions(context, instance, q)

        def p(frame_name):
            return plant.GetFrameByName(frame_name, instance).CalcPoseInWorld(context).translation()

        base = p("iiwa_link_0")
        J2, J4, J6 = p("iiwa_link_2"), p("iiwa_link_4"), p("iiwa_link_6")
        X_WE = plant.GetFrameByName("iiwa_link_ee", instance).CalcPose(context, W)
        flange = X_WE.translation()

        # 1. Exactly the analytic chain with the model's own numbers.
        a2, a4, a6, af, aR = _iiwa_analytic(q, MODEL_HEIGHTS)
        for got, want in ((J2, a2), (J4, a4), (J6, a6), (flange, af)):
            np.testing.assert_allclose(got, want, atol=1e-5)
        np.testing.assert_allclose(X_WE.rotation().matrix(), aR, atol=1e-5)

        # 2. The published (KUKA nominal) link lengths, within 1 mm each.
        lengths = [
            np.linalg.norm(J2 - base),
            np.linalg.norm(J4 - J2),
            np.linalg.norm(J6 - J4),
            np.linalg.norm(flange - J6),
        ]
        np.testing.assert_allclose(lengths, KUKA_NOMINAL, atol=1e-3)

        # 3. Against the nominal chain, positions agree within the sum of the
        #    per-link differences (4 x 0.5 mm).
        n2, n4, n6, nf, nR = _iiwa_analytic(q, np.cumsum(KUKA_NOMINAL))
        np.testing.assert_allclose(J2, n2, atol=0.6e-3)
        np.testing.assert_allclose(J4, n4, atol=1.1e-3)
        np.testing.assert_allclose(J6, n6, atol=1.6e-3)
        np.testing.assert_allclose(flange, nf, atol=2.0e-3)
        np.testing.assert_allclose(X_WE.rotation().matrix(), nR, atol=1e-6)

    # Spot values: straight up, and bent forward at J2.
    plant.SetPositions(context, instance, np.zeros(7))
    assert plant.GetFrameByName("iiwa_link_ee", instance).CalcPoseInWorld(
        context
    ).translation() == pytest.approx([0, 0, 1.265], abs=1e-6)
    plant.SetPositions(context, instance, IIWA_CONFIGS[1])
    assert plant.GetFrameByName("iiwa_link_ee", instance).CalcPoseInWorld(
        context
    ).translation() == pytest.approx([0.9245, 0, 0.3405], abs=1e-5)


def test_iiwa_does_not_self_collide(iiwa):
    plant, scene_graph, instance, _ = iiwa
    inspector = scene_graph.model_inspector()
    ids = []
    for i in range(8):
        body = plant.GetBodyByName(f"iiwa_link_{i}", instance)
        ids += plant.GetCollisionGeometriesForBody(body)
    assert len(ids) == 8
    for a in ids:
        for b in ids:
            if a != b:
                assert inspector.CollisionFiltered(a, b)


def test_iiwa_with_wsg_as_the_station_mounts_it():
    builder, plant, scene_graph, parser = _make(time_step=0.002)
    (iiwa,) = parser.AddModels(url=models.IIWA7_URL)
    (wsg,) = parser.AddModels(url=models.WSG_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", iiwa))
    # docs/facts.md 1f: X_7G = rpy (pi/2, 0, pi/2), xyz (0, 0, 0.114).
    plant.WeldFrames(
        plant.GetFrameByName("iiwa_link_7", iiwa),
        plant.GetFrameByName("body", wsg),
        RigidTransform(RollPitchYaw(math.pi / 2, 0, math.pi / 2), [0, 0, 0.114]),
    )
    plant.Finalize()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    X_7G = plant.GetFrameByName("grasp_frame", wsg).CalcPose(
        plant_context, plant.GetFrameByName("iiwa_link_7", iiwa)
    )
    np.testing.assert_allclose(X_7G.translation(), [0, 0, 0.224], atol=1e-9)
    # The class start pose, gripper open: nothing touches.
    plant.SetPositions(plant_context, iiwa, [0, 0.6, 0, -1.75, 0, 1.0, 0])
    plant.SetPositions(plant_context, wsg, [-0.05, 0.05])
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    assert query.ComputePointPairPenetration() == []


# ---------------------------------------------------------------------------
# WSG.


def test_wsg_joints_and_travel():
    _, plant, scene_graph, wsg = _load(models.WSG_URL, weld="body")
    assert plant.GetPositionNames(wsg, add_model_instance_prefix=False) == [
        "left_finger_sliding_joint_x",
        "right_finger_sliding_joint_x",
    ]
    assert plant.num_actuators(wsg) == 2
    left = plant.GetJointByName("left_finger_sliding_joint", wsg)
    right = plant.GetJointByName("right_finger_sliding_joint", wsg)
    assert left.type_name() == right.type_name() == "prismatic"
    assert left.position_lower_limits()[0] == pytest.approx(-0.055)
    assert left.position_upper_limits()[0] == pytest.approx(0.0)
    assert right.position_lower_limits()[0] == pytest.approx(0.0)
    assert right.position_upper_limits()[0] == pytest.approx(0.055)
    for name in ("left_finger_sliding_joint", "right_finger_sliding_joint"):
        assert plant.GetJointActuatorByName(name, wsg).effort_limit() == 80
    # Total travel of the two fingers: 110 mm.
    travel = (
        right.position_upper_limits()[0]
        - right.position_lower_limits()[0]
        + left.position_upper_limits()[0]
        - left.position_lower_limits()[0]
    )
    assert travel == pytest.approx(0.110)

    context = plant.CreateDefaultContext()
    body = plant.GetFrameByName("body", wsg)
    inspector = scene_graph.model_inspector()

    def finger_box_x(finger):
        """Inner-face x of the finger's box, in the body frame."""
        link = plant.GetBodyByName(finger, wsg)
        X_BF = link.body_frame().CalcPose(context, body)
        for gid in plant.GetCollisionGeometriesForBody(link):
            shape = inspector.GetShape(gid)
            if isinstance(shape, Box):
                X_BG = X_BF @ inspector.GetPoseInFrame(gid)
                half = shape.width() / 2
                x = X_BG.translation()[0]
                return x + half if finger == "left_finger" else x - half
        raise AssertionError("no finger box")

    # At q = 0 the inner faces touch at x = 0; both fingers move along +x.
    plant.SetPositions(context, wsg, [0.0, 0.0])
    assert finger_box_x("left_finger") == pytest.approx(0.0, abs=1e-9)
    assert finger_box_x("right_finger") == pytest.approx(0.0, abs=1e-9)
    plant.SetPositions(context, wsg, [-0.055, 0.055])
    assert finger_box_x("left_finger") == pytest.approx(-0.055, abs=1e-9)
    assert finger_box_x("right_finger") == pytest.approx(0.055, abs=1e-9)
    # separation = q_right - q_left
    assert finger_box_x("right_finger") - finger_box_x("left_finger") == pytest.approx(0.110)

    X_BG = plant.GetFrameByName("grasp_frame", wsg).CalcPose(context, body)
    np.testing.assert_allclose(X_BG.translation(), [0, 0.11, 0], atol=1e-12)

    for finger in ("left_finger", "right_finger"):
        link = plant.GetBodyByName(finger, wsg)
        assert link.default_mass() == pytest.approx(0.05)
        for gid in plant.GetCollisionGeometriesForBody(link):
            props = inspector.GetProximityProperties(gid)
            mu = props.GetProperty("material", "coulomb_friction")
            assert mu.static_friction() >= 0.9 and mu.dynamic_friction() >= 0.9


def test_wsg_position_controller_drives_it():
    builder, plant, _, parser = _make(time_step=0.002)
    (wsg,) = parser.AddModels(url=models.WSG_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("body", wsg))
    plant.Finalize()
    controller = builder.AddSystem(SchunkWsgPositionController())
    builder.Connect(plant.get_state_output_port(wsg), controller.get_state_input_port())
    builder.Connect(
        controller.get_generalized_force_output_port(), plant.get_actuation_input_port(wsg)
    )
    command = builder.AddSystem(ConstantVectorSource([0.08]))
    builder.Connect(command.get_output_port(), controller.get_desired_position_input_port())
    force = builder.AddSystem(ConstantVectorSource([40.0]))
    builder.Connect(force.get_output_port(), controller.get_force_limit_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.5)
    q = plant.GetPositions(plant.GetMyContextFromRoot(simulator.get_context()), wsg)
    assert q[1] - q[0] == pytest.approx(0.08, abs=1e-4)
    assert q[0] == pytest.approx(-0.04, abs=1e-4)


# ---------------------------------------------------------------------------
# Station pieces.


def _collision_shapes(plant, scene_graph, body, frame, context):
    """[(name, shape, X_FG)] for ``body``'s collision geometries, posed in
    ``frame``."""
    inspector = scene_graph.model_inspector()
    X_FB = body.body_frame().CalcPose(context, frame)
    out = []
    for gid in plant.GetCollisionGeometriesForBody(body):
        shape = inspector.GetShape(gid)
        out.append((inspector.GetName(gid), shape, X_FB @ inspector.GetPoseInFrame(gid)))
    return out


def test_table():
    _, plant, scene_graph, table = _load(models.TABLE_URL)
    context = plant.CreateDefaultContext()
    top = plant.GetBodyByName("table_top", table)
    parts = _collision_shapes(plant, scene_graph, top, top.body_frame(), context)
    names = [n.split("::")[-1] for n, _, _ in parts]
    assert len(parts) == 1 + 4 + 5
    (shape, X) = [(s, X) for n, s, X in parts if n.endswith("tabletop")][0]
    assert (shape.width(), shape.depth(), shape.height()) == pytest.approx((1.22, 0.762, 0.02))
    assert X.translation()[2] + shape.height() / 2 == pytest.approx(0.0)  # top face
    assert sum("post" in n for n in names) == 4


def test_bin():
    _, plant, _, bin_ = _load(models.BIN_URL)
    context = plant.CreateDefaultContext()
    base = plant.GetBodyByName("bin_base", bin_)
    assert base.default_mass() == pytest.approx(18.70)
    X = plant.GetFrameByName("bin_front_top_center", bin_).CalcPose(context, base.body_frame())
    np.testing.assert_allclose(X.translation(), [0.22, 0, 0.21])
    assert len(plant.GetCollisionGeometriesForBody(base)) == 6


def test_cabinet_doors():
    _, plant, scene_graph, cab = _load(models.CABINET_URL, weld="cabinet_body")
    assert plant.num_actuators() == 0
    context = plant.CreateDefaultContext()
    body = plant.GetBodyByName("cabinet_body", cab)
    C = body.body_frame()
    carcass = _collision_shapes(plant, scene_graph, body, C, context)
    assert len(carcass) == 6  # two walls, bottom, top, two shelves

    def inside_carcass(p, tol=1e-6):
        for _, shape, X_CG in carcass:
            local = X_CG.inverse() @ p
            half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
            if np.all(np.abs(local) < half - tol):
                return True
        return False

    for door, hinge_y, sign in (("left_door", -0.284, -1), ("right_door", 0.284, 1)):
        joint = plant.GetJointByName(f"{door}_hinge", cab)
        assert joint.type_name() == "revolute"
        assert joint.default_damping() == pytest.approx(1.0)
        lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        opening = hi if sign > 0 else -lo
        assert (lo, hi)[0 if sign > 0 else 1] == 0.0
        assert math.radians(89) <= opening <= math.radians(120)
        link = plant.GetBodyByName(door, cab)
        assert link.default_mass() == pytest.approx(1.0)
        plant.GetFrameByName(f"{door}_handle", cab)
        # The hinge axis: vertical line through (0.150, hinge_y).
        X_CJ = joint.frame_on_parent().CalcPose(context, C)
        np.testing.assert_allclose(X_CJ.translation()[:2], [0.150, hinge_y], atol=1e-9)
        shape, X_DG = [
            (s, X)
            for _, s, X in _collision_shapes(plant, scene_graph, link, link.body_frame(), context)
            if isinstance(s, Box)
        ][0]
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        grid = np.linspace(-1, 1, 5)
        slab_points = [
            X_DG @ (half * np.array([a, b, c])) for a in grid for b in grid for c in grid
        ]
        # Over the whole range of the hinge no part of the slab enters the
        # carcass.
        for angle in np.linspace(0, opening, 13):
            plant.SetPositions(context, cab, [0.0, 0.0])
            joint.set_angle(context, sign * angle)
            X_CD = link.body_frame().CalcPose(context, C)
            for point in slab_points:
                assert not inside_carcass(X_CD @ point), (door, angle)
        # Opening swings the door out of the front (cabinet +x).
        centre = link.body_frame().CalcPose(context, C).translation()
        assert centre[0] > 0.25
        joint.set_angle(context, 0.0)
        centre0 = link.body_frame().CalcPose(context, C).translation()
        np.testing.assert_allclose(centre0, [0.158, np.sign(hinge_y) * 0.1445, 0], atol=1e-9)


# ---------------------------------------------------------------------------
# YCB.


def _obj_vertices(path):
    verts = []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
    return np.array(verts)


def _shape_extent(shape, X_BG):
    """Axis-aligned bounds, in frame B, of a Box / Cylinder / Sphere."""
    R = X_BG.rotation().matrix()
    p = X_BG.translation()
    if isinstance(shape, Box):
        half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
        e = np.abs(R) @ half
    elif isinstance(shape, Cylinder):
        a = R[:, 2]
        e = np.abs(a) * shape.length() / 2 + shape.radius() * np.sqrt(np.clip(1 - a * a, 0, 1))
    elif isinstance(shape, Sphere):
        e = np.full(3, shape.radius())
    else:
        raise AssertionError(f"unexpected collision shape {shape}")
    return p - e, p + e


@pytest.mark.parametrize("name", sorted(PUBLISHED_YCB))
def test_ycb_object(name):
    dims, mass, link_name = PUBLISHED_YCB[name]
    assert YCB_OBJECTS[name]["dims"] == pytest.approx(dims)
    assert YCB_OBJECTS[name]["mass"] == pytest.approx(mass)
    assert YCB_OBJECTS[name]["body"] == link_name
    _, plant, scene_graph, instance = _load(models.ycb_url(name))
    assert plant.GetModelInstanceName(instance) == name
    bodies = plant.GetBodyIndices(instance)
    assert len(bodies) == 1
    body = plant.GetBodyByName(link_name, instance)
    context = plant.CreateDefaultContext()
    M = body.CalcSpatialInertiaInBodyFrame(context)
    assert M.get_mass() == pytest.approx(mass, rel=0.05)
    assert M.IsPhysicallyValid()
    inspector = scene_graph.model_inspector()

    # Visual: the mesh vertices, in the link frame.
    (vid,) = plant.GetVisualGeometriesForBody(body)
    shape = inspector.GetShape(vid)
    assert isinstance(shape, Mesh)
    assert shape.extension() == ".obj"
    mesh_path = shape.source().path()
    assert os.path.isfile(mesh_path)
    assert os.path.samefile(mesh_path, os.path.join(MODELS_DIR, "ycb", "meshes", f"{name}.obj"))
    X_BV = inspector.GetPoseInFrame(vid)
    V = _obj_vertices(mesh_path) * shape.scale3()
    V = (X_BV.rotation().matrix() @ V.T).T + X_BV.translation()
    lo, hi = V.min(axis=0), V.max(axis=0)
    np.testing.assert_allclose(hi - lo, dims, rtol=0.05)
    np.testing.assert_allclose((hi + lo) / 2, 0, atol=2e-3)

    # Collision: the union of the primitives, in the link frame.
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    ids = plant.GetCollisionGeometriesForBody(body)
    assert len(ids) >= 2
    for gid in ids:
        glo, ghi = _shape_extent(inspector.GetShape(gid), inspector.GetPoseInFrame(gid))
        lo, hi = np.minimum(lo, glo), np.maximum(hi, ghi)
        mu = inspector.GetProximityProperties(gid).GetProperty("material", "coulomb_friction")
        assert 0.8 <= mu.dynamic_friction() <= mu.static_friction() <= 1.0
    np.testing.assert_allclose(hi - lo, dims, rtol=0.05)
    np.testing.assert_allclose((hi + lo) / 2, 0, atol=2e-3)

    # The mesh's material and texture are in the package and small.
    folder = os.path.dirname(mesh_path)
    from PIL import Image

    png = os.path.join(folder, f"{name}.png")
    with open(mesh_path) as f:
        assert f"mtllib {name}.mtl" in f.read()
    with open(os.path.join(folder, f"{name}.mtl")) as f:
        assert f"map_Kd {name}.png" in f.read()
    with Image.open(png) as im:
        assert max(im.size) <= 512
    assert os.path.getsize(png) <= 150_000


def test_ycb_objects_come_to_rest_on_a_table():
    builder, plant, _, parser = _make(time_step=0.002)
    (table,) = parser.AddModels(url=models.TABLE_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_top", table))
    upright = RotationMatrix.MakeXRotation(-math.pi / 2)  # +y (bottom) down
    cases = [
        (name, RotationMatrix()) for name in PUBLISHED_YCB if name != "005_tomato_soup_can"
    ]  # lying on the front face
    cases += [("005_tomato_soup_can", upright), ("006_mustard_bottle", upright)]
    parser.SetAutoRenaming(True)
    bodies = []
    for name, _ in cases:
        (instance,) = parser.AddModels(url=models.ycb_url(name))
        bodies.append(plant.GetBodyByName(PUBLISHED_YCB[name][2], instance))
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    tilt = RotationMatrix(RollPitchYaw(0.04, -0.03, 0.5))
    rest_height = []
    for i, ((name, R), body) in enumerate(zip(cases, bodies, strict=False)):
        dims = np.array(PUBLISHED_YCB[name][0])
        h = (R.matrix() @ dims)[2]  # extent along world z
        h = abs(h) / 2
        rest_height.append(h)
        x = -0.54 + 0.18 * i
        plant.SetFreeBodyPose(context, body, RigidTransform(tilt @ R, [x, 0.0, h + 0.01]))
    simulator.AdvanceTo(1.0)
    for (name, _), body, h in zip(cases, bodies, rest_height, strict=False):
        V = plant.EvalBodySpatialVelocityInWorld(context, body)
        z = plant.EvalBodyPoseInWorld(context, body).translation()[2]
        assert np.linalg.norm(V.translational()) < 1e-2, name
        assert z == pytest.approx(h, abs=2e-3), name  # resting on the top


def test_ycb_textures_render_in_vtk():
    """Renders each object's front with Drake's VTK renderer and checks that
    its label colours (not a default grey) are what the camera sees."""
    # The main colours of each front (docs/facts.md 3a); each of the first two
    # must cover >= 5 % of the object's pixels, all together > 60 %.
    white = (248, 248, 244)
    expected = {
        "003_cracker_box": [(200, 22, 28), (255, 204, 0), (240, 128, 24)],
        "004_sugar_box": [(255, 204, 0), (24, 64, 168), white],
        "005_tomato_soup_can": [(200, 22, 28), white],
        "006_mustard_bottle": [(255, 204, 0), (200, 22, 28), white],
        "009_gelatin_box": [(226, 38, 72), (24, 64, 168), white],
        "010_potted_meat_can": [(24, 64, 168), (255, 204, 0), (236, 140, 130)],
    }
    builder, plant, scene_graph, parser = _make()
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    names = sorted(PUBLISHED_YCB)
    bodies = {}
    # Camera at the world origin looking along +z, far away with a narrow
    # view (so the side faces hardly show); each object's front (+z) faces
    # it, +y down, +x to the image left.
    R_front = RotationMatrix.MakeYRotation(math.pi)
    for i, name in enumerate(names):
        (instance,) = parser.AddModels(url=models.ycb_url(name))
        body = plant.GetBodyByName(PUBLISHED_YCB[name][2], instance)
        plant.WeldFrames(
            plant.world_frame(),
            body.body_frame(),
            RigidTransform(R_front, [(i - 2.5) * 0.2, 0, 4.0]),
        )
        bodies[name] = body
    plant.Finalize()
    core = RenderCameraCore(
        "vtk", CameraInfo(960, 240, 0.075), ClippingRange(1, 6), RigidTransform()
    )
    camera = builder.AddSystem(
        RgbdSensor(
            SceneGraph.world_frame_id(),
            RigidTransform(),
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(1.5, 5)),
        )
    )
    builder.Connect(scene_graph.get_query_output_port(), camera.query_object_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    cam_context = camera.GetMyContextFromRoot(context)
    rgb = np.array(camera.color_image_output_port().Eval(cam_context).data)[:, :, :3]
    label = np.array(camera.label_image_output_port().Eval(cam_context).data)[:, :, 0]
    rgb = rgb.astype(float)
    for name in names:
        mask = label == int(bodies[name].index())
        assert mask.sum() > 500, name
        pixels = rgb[mask]
        matched = np.zeros(len(pixels), dtype=bool)
        for k, colour in enumerate(expected[name]):
            c = np.array(colour, dtype=float)
            # Allow for shading on curved surfaces: compare with a scaled c.
            s = np.clip(pixels @ c / (c @ c), 0.5, 1.05)
            near = np.linalg.norm(pixels - s[:, None] * c, axis=1) < 30
            if k < 2:
                assert near.mean() > 0.05, (name, colour, near.mean())
            matched |= near
        assert matched.mean() > 0.6, (name, matched.mean())


# ---------------------------------------------------------------------------
# The generator.


def test_generator_is_deterministic_and_matches_the_committed_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    files_a = generate_ycb.generate(str(a))
    files_b = generate_ycb.generate(str(b))
    assert files_a == files_b
    committed = os.path.join(MODELS_DIR, "ycb")
    for rel in files_a:
        assert filecmp.cmp(a / rel, b / rel, shallow=False), rel
        assert filecmp.cmp(a / rel, os.path.join(committed, rel), shallow=False), (
            f"{rel} is out of date: run python -m manipulation.models.generate_ycb"
        )
    on_disk = set()
    for root, _, fs in os.walk(committed):
        for f in fs:
            on_disk.add(os.path.relpath(os.path.join(root, f), committed))
    assert on_disk == set(files_a)
    for name in PUBLISHED_YCB:
        for ext in ("obj", "mtl", "png"):
            assert os.path.join("meshes", f"{name}.{ext}") in files_a
        assert f"{name}.sdf" in files_a


def test_png_encoder_round_trips():
    import io

    from PIL import Image

    rng = np.random.default_rng(0)
    palette = [(i, 255 - i, (7 * i) % 256) for i in range(5)]
    img = rng.integers(0, 5, size=(37, 53)).astype(np.uint8)
    img[10:20] = 3  # long runs too
    data = generate_ycb.encode_png(img, palette)
    with Image.open(io.BytesIO(data)) as im:
        assert im.mode == "P"
        np.testing.assert_array_equal(np.array(im), img)
        assert im.getpalette()[:15] == [c for p in palette for c in p]
