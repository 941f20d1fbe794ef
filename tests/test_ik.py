"""IK helpers on the real station plant: grasp poses, SolveGraspIK and SolvePickIK.

Every solution is checked independently of the solver: forward kinematics on a fresh context,
the joint limits, and SceneGraph's distance between each robot geometry and each table, cabinet
and object geometry.
"""

import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from manipulation.planning import (
    SolveGraspIK,
    SolvePickIK,
    grasp_candidates,
    grasp_pose_for_object,
    lift_pose,
    pregrasp_pose,
)
from manipulation.station import LoadScenario, MakeManipulationStation, iiwa_initial_position

TABLE_TOP_Z = -0.0127
SOUP, MUSTARD, MEAT = "005_tomato_soup_can", "006_mustard_bottle", "010_potted_meat_can"
ON_TABLE = {
    "setup": "cabinet",
    "cameras": [],
    "cabinet_doors_open_deg": [90, 90],
    "manipulands": [
        {"model": SOUP, "pose": {"xyz": [0.50, -0.05, 0.0385], "rpy_deg": [-90, 0, 0]}},
        {"model": MUSTARD, "pose": {"xyz": [0.55, 0.17, 0.0753], "rpy_deg": [-90, 0, 110]}},
        {"model": MEAT, "pose": {"xyz": [0.40, 0.12, 0.0288], "rpy_deg": [-90, 0, 30]}},
    ],
}
# The station test's grasp of an upright can: G's x along world y, approach down, z back.
R_WG_SOUP = RotationMatrix(np.column_stack([[0, 1, 0], [0, 0, -1], [-1, 0, 0]]))


def _build(scenario):
    station = MakeManipulationStation(scenario)
    return station, iiwa_initial_position(scenario)


@pytest.fixture(scope="module")
def table():
    return _build(LoadScenario(data=ON_TABLE))


@pytest.fixture(scope="module")
def cabinet():
    s = LoadScenario(filename="cabinet")  # doors open 90 degrees, potted meat on the shelf
    s.cameras = []
    return _build(s)


def object_pose(station, name):
    plant = station.plant()
    return plant.EvalBodyPoseInWorld(
        plant.CreateDefaultContext(), station.manipuland_bodies()[name]
    )


def verify(station, q, X_WG, min_distance=0.01, ignore=None):
    """Checks q against its constraints on a fresh context; returns the residuals."""
    plant = station.plant()
    root = station.CreateDefaultContext()
    context = plant.GetMyMutableContextFromRoot(root)
    iiwa = plant.GetModelInstanceByName("iiwa")
    plant.SetPositions(context, iiwa, q)
    G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
    X = plant.CalcRelativeTransform(context, plant.world_frame(), G)
    position_error = np.linalg.norm(X.translation() - X_WG.translation())
    angle = np.degrees((X_WG.rotation().inverse() @ X.rotation()).ToAngleAxis().angle())
    assert position_error <= 1e-3, position_error
    assert angle <= 1.0, angle

    lower = plant.GetPositionLowerLimits()[:7]
    upper = plant.GetPositionUpperLimits()[:7]
    assert np.all(lower <= q) and np.all(q <= upper), (lower, q, upper)

    # Robot links that can move (iiwa_link_0 is welded to the world, like the table) against
    # the table, the cabinet and every object but the one being grasped.
    query = plant.get_geometry_query_input_port().Eval(context)
    robot, environment = [], []
    for instance in ("iiwa", "wsg"):
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName(instance)):
            if plant.get_body(b).name() != "iiwa_link_0":
                robot += plant.GetCollisionGeometriesForBody(plant.get_body(b))
    for m in ["table", "cabinet"] + [n for n in station.manipuland_bodies() if n != ignore]:
        for b in plant.GetBodyIndices(plant.GetModelInstanceByName(m)):
            environment += plant.GetCollisionGeometriesForBody(plant.get_body(b))
    clearance = min(
        query.ComputeSignedDistancePairClosestPoints(a, b).distance
        for a in robot
        for b in environment
    )
    assert clearance >= min_distance - 1e-6, clearance
    return position_error, angle, clearance


# --- Grasp poses ------------------------------------------------------------------------------


def test_top_grasp_of_an_upright_can_is_the_station_tests_grasp():
    X_WO = RigidTransform(RollPitchYaw(-np.pi / 2, 0, 0), [0.5, 0.0, 0.0385])
    X_WG = grasp_pose_for_object(SOUP, X_WO)
    assert np.allclose(X_WG.rotation().matrix(), R_WG_SOUP.matrix(), atol=1e-12)
    # The station test holds the can with G 0.095 m above its centre; the rule puts the palm
    # 9 mm above the lid, 0.0958 m.
    offset = X_WG.translation() - X_WO.translation()
    assert np.allclose(offset[:2], 0, atol=1e-12)
    assert offset[2] == pytest.approx(0.095, abs=1e-3)


def test_grasp_rule_chooses_axis_and_height():
    # Potted meat standing on the table: from above, across its 5 cm side (its z axis).
    X_WO = RigidTransform(RollPitchYaw(-np.pi / 2, 0, np.radians(30)), [0.45, -0.25, 0.0288])
    X_WG = grasp_pose_for_object(MEAT, X_WO)
    R = X_WG.rotation().matrix()
    assert np.allclose(R[:, 1], [0, 0, -1])
    assert abs(np.dot(R[:, 0], X_WO.rotation().matrix()[:, 2])) == pytest.approx(1.0)
    assert X_WG.translation()[2] - 0.118133 >= TABLE_TOP_Z + 0.01 - 1e-9  # fingertips clear

    # The mustard bottle is too tall for a good top grasp: a side grasp comes first, horizontal,
    # closing across a side that fits, with the wrist clear of the table.
    X_WO = RigidTransform(RollPitchYaw(-np.pi / 2, 0, np.radians(110)), [0.55, 0.17, 0.0753])
    X_WG = grasp_pose_for_object(MUSTARD, X_WO)
    R = X_WG.rotation().matrix()
    assert abs(R[2, 1]) < 1e-12 and abs(R[2, 0]) < 1e-12  # approach and closing level
    widths = [0.085, 0.175, 0.050]
    closing = int(np.argmax(np.abs(X_WO.rotation().matrix().T @ R[:, 0])))
    assert widths[closing] <= 0.10
    assert X_WG.translation()[2] - 0.052 >= TABLE_TOP_Z + 0.01 - 1e-9
    # ... and its top grasps are still candidates, after the side ones.
    assert any(
        np.allclose(X.rotation().matrix()[:, 1], [0, 0, -1])
        for X in grasp_candidates(MUSTARD, X_WO)
    )

    # A gelatin box lying flat (2.8 cm high) is too low for a side grasp: only top grasps,
    # with the fingertips 1 cm above the table.
    X_WO = RigidTransform([0.5, 0.2, TABLE_TOP_Z + 0.014])
    for X_WG in grasp_candidates("009_gelatin_box", X_WO):
        assert np.allclose(X_WG.rotation().matrix()[:, 1], [0, 0, -1])
        assert X_WG.translation()[2] - 0.118133 == pytest.approx(TABLE_TOP_Z + 0.01)

    # Each grasp comes with its mirror image, turned 180 degrees about the approach.
    first, second = grasp_candidates(
        SOUP, RigidTransform(RollPitchYaw(-np.pi / 2, 0, 0), [0.5, 0, 0.0385])
    )[:2]
    turn = (first.rotation().inverse() @ second.rotation()).ToAngleAxis()
    assert turn.angle() == pytest.approx(np.pi)
    assert abs(turn.axis()[1]) == pytest.approx(1.0)

    # A cracker box lying flat is wider than the opening every way.
    with pytest.raises(ValueError, match="wider than"):
        grasp_pose_for_object("003_cracker_box", RigidTransform([0.5, 0, 0.02]))


def test_pregrasp_backs_off_along_the_approach_and_lift_goes_straight_up():
    X_WG = RigidTransform(R_WG_SOUP, [0.5, 0.0, 0.13])
    pre = pregrasp_pose(X_WG)
    assert np.allclose(pre.translation(), [0.5, 0.0, 0.23])
    assert np.allclose(pre.rotation().matrix(), X_WG.rotation().matrix())
    assert np.allclose(pregrasp_pose(X_WG, 0.05).translation(), [0.5, 0.0, 0.18])
    lift = lift_pose(X_WG)
    assert np.allclose(lift.translation(), [0.5, 0.0, 0.28])
    assert np.allclose(lift.rotation().matrix(), X_WG.rotation().matrix())


def test_an_unknown_object_name_raises_a_clear_error(table):
    station, q0 = table
    with pytest.raises(ValueError, match="did you mean '006_mustard_bottle'"):
        grasp_pose_for_object("006_mustard", RigidTransform())
    with pytest.raises(ValueError, match="unknown object 'spam'"):
        SolvePickIK(station, "spam", RigidTransform([0.5, 0, 0.05]), q0)
    with pytest.raises(ValueError, match="no model instance '005_soup'"):
        SolveGraspIK(
            station, RigidTransform(R_WG_SOUP, [0.5, 0, 0.3]), q0, ignore_object="005_soup"
        )


# --- SolveGraspIK -----------------------------------------------------------------------------


def test_grasp_ik_satisfies_its_constraints(table):
    station, q0 = table
    plant = station.plant()
    root = station.CreateDefaultContext()
    context = plant.GetMyMutableContextFromRoot(root)
    before = plant.GetPositions(context)
    X_WG = grasp_pose_for_object(SOUP, object_pose(station, SOUP))
    start = time.perf_counter()
    r = SolveGraspIK(plant, X_WG, q0, ignore_object=SOUP, plant_context=context)
    elapsed = time.perf_counter() - start
    assert r.success, r.message
    assert r.q.shape == (7,)
    position_error, angle, clearance = verify(station, r.q, X_WG, ignore=SOUP)
    # The solver aims at the goal itself, well inside the tolerance.
    assert position_error < 1e-4 and angle < 0.1
    assert r.position_error == pytest.approx(position_error, abs=1e-9)
    assert r.clearance == pytest.approx(clearance, abs=1e-6)
    assert "IK solved" in r.message and r.solver == "SNOPT"
    assert elapsed < 2.0
    assert np.array_equal(plant.GetPositions(context), before)  # the context is restored


def test_a_plant_without_its_scene_graph_context_is_refused(table):
    station, q0 = table
    with pytest.raises(ValueError, match="plant_context"):
        SolveGraspIK(station.plant(), RigidTransform(R_WG_SOUP, [0.5, 0, 0.3]), q0)


@pytest.mark.parametrize("name", [SOUP, MUSTARD, MEAT])
def test_pick_on_the_table(table, name):
    station, q0 = table
    r = SolvePickIK(station, name, object_pose(station, name), q0)
    assert r.success, r.message
    assert r.stage is None
    # The pregrasp keeps clear of the object too; grasp and lift may touch it.
    verify(station, r.q_pregrasp, r.X_WG["pregrasp"])
    verify(station, r.q_grasp, r.X_WG["grasp"], ignore=name)
    verify(station, r.q_lift, r.X_WG["lift"], ignore=name)
    assert r.X_WG["lift"].translation()[2] == pytest.approx(r.X_WG["grasp"].translation()[2] + 0.15)
    # Seeded stage to stage, the arm moves little between them.
    assert np.max(np.abs(r.q_grasp - r.q_pregrasp)) < 1.0
    assert np.max(np.abs(r.q_lift - r.q_grasp)) < 1.0


def test_pick_of_the_potted_meat_on_the_lower_shelf(cabinet):
    station, q0 = cabinet
    X_WO = object_pose(station, MEAT)
    assert 0.29 < X_WO.translation()[2] - 0.041 < 0.30  # standing on the lower shelf
    r = SolvePickIK(station, MEAT, X_WO, q0)
    assert r.success, r.message
    # The wrist cannot come down from above between the shelves: a side grasp through the open
    # front, approaching along +x.
    approach = r.X_WG["grasp"].rotation().matrix()[:, 1]
    assert np.allclose(approach, [1, 0, 0], atol=1e-9)
    verify(station, r.q_pregrasp, r.X_WG["pregrasp"])
    verify(station, r.q_grasp, r.X_WG["grasp"], ignore=MEAT)
    verify(station, r.q_lift, r.X_WG["lift"], ignore=MEAT)
    # The full 0.15 m lift does not fit under the upper shelf; a lower one does.
    lift = r.X_WG["lift"].translation()[2] - r.X_WG["grasp"].translation()[2]
    assert 0 < lift < 0.15


def test_an_unreachable_goal_is_reported_infeasible(table):
    station, q0 = table
    start = time.perf_counter()
    r = SolveGraspIK(station, RigidTransform(R_WG_SOUP, [2.0, 0.0, 0.3]), q0)
    assert not r.success and r.q is None
    assert "IK infeasible" in r.message and "reach" in r.message and "2.000 m" in r.message
    assert time.perf_counter() - start < 0.5

    # The gripper pointing down with its body 1.3 cm above the table top: fingers in the table.
    r = SolveGraspIK(station, RigidTransform(R_WG_SOUP, [0.35, 0.2, 0.0]), q0)
    assert not r.success and r.q is None
    assert "IK infeasible" in r.message
    assert "clearance" in r.message and "table::table_top" in r.message
    assert "needs >= 10.0 mm" in r.message

    # A pick of an object out of reach names the stage that failed.
    far = RigidTransform(RollPitchYaw(-np.pi / 2, 0, 0), [1.6, 0.0, 0.0385])
    r = SolvePickIK(station, SOUP, far, q0)
    assert not r.success and r.q_grasp is None
    assert r.stage == "pregrasp" and "pregrasp failed" in r.message


def test_solutions_are_deterministic(table):
    station, q0 = table
    X_WO = object_pose(station, MUSTARD)
    plant = station.plant()
    root = station.CreateDefaultContext()
    a = SolvePickIK(plant, MUSTARD, X_WO, q0, plant_context=plant.GetMyMutableContextFromRoot(root))
    b = SolvePickIK(station, MUSTARD, X_WO, q0)
    assert a.success and b.success
    for qa, qb in ((a.q_pregrasp, b.q_pregrasp), (a.q_grasp, b.q_grasp), (a.q_lift, b.q_lift)):
        assert np.array_equal(qa, qb)


def test_the_clearance_check_finds_the_closest_pair_near_or_far(table):
    """_Clearance.closest asks SceneGraph for the pairs within NEAR_DISTANCE first (a fast
    path): near the table or far above it, its answer is the closest of all the pairs."""
    from manipulation.planning import ik_clearance

    station, q0 = table
    plant = station.plant()
    context = plant.GetMyMutableContextFromRoot(station.CreateDefaultContext())
    clearance = ik_clearance._Clearance(plant, context)
    lower, upper = plant.GetPositionLowerLimits()[:7], plant.GetPositionUpperLimits()[:7]
    rng = np.random.default_rng(0)
    near = far = 0
    for q in [q0] + [rng.uniform(lower, upper) for _ in range(40)]:
        for gripper_only in (False, True):
            pairs = [
                p
                for p in clearance.pairs(q, np.inf)
                if not gripper_only or p[1] in clearance.gripper
            ]
            d, g, _, _, e = min(pairs, key=lambda p: p[0])
            assert clearance.closest(q, gripper_only=gripper_only) == (
                d,
                f"{clearance.names[g]} vs {clearance.names[e]}",
            )
            near += d <= ik_clearance.NEAR_DISTANCE
            far += d > ik_clearance.NEAR_DISTANCE
    assert near >= 5 and far >= 5, (near, far)


def test_a_door_resting_a_hair_past_its_limit_does_not_make_ik_infeasible():
    from manipulation.planning.ik import SolveGraspIK, grasp_pose_for_object
    from manipulation.station import LoadScenario, MakeManipulationStation

    station = MakeManipulationStation(LoadScenario(filename="cabinet"))
    plant = station.plant()
    context = station.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    door = plant.GetJointByName("left_door_hinge")
    door.set_angle(plant_context, door.position_lower_limits()[0] - 1e-4)  # against its stop
    soup = station.manipuland_bodies()["005_tomato_soup_can"]
    X_WG = grasp_pose_for_object(
        "005_tomato_soup_can", plant.EvalBodyPoseInWorld(plant_context, soup)
    )
    q_seed = plant.GetPositions(plant_context, plant.GetModelInstanceByName("iiwa"))
    result = SolveGraspIK(
        plant, X_WG, q_seed, plant_context=plant_context, ignore_object="005_tomato_soup_can"
    )
    assert result.success, result.message
