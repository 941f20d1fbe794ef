"""Clutter clearing (thesis 6.2.1, fig. 3-4) and its benchmark: the tree's shape, grasps from
above, a run on ground-truth poses (seed 0), the benchmark's numbers reproduced exactly with 1
and 2 pool workers (its --speedup) and (seed 0) a Dask LocalCluster, the files it writes,
and clear errors for bad options. Real simulation throughout; the runs are cut short
(max_time) to keep the file within a few minutes."""

import contextlib
import dataclasses
import json
import logging

import numpy as np
import py_trees
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from manipulation.models import YCB_OBJECTS
from manipulation.planning.behaviors import (
    PICK,
    RobotModel,
    down_grasp_candidates,
    object_extent,
)
from manipulation.planning.failure_causes import FailureCause, failed_action
from manipulation.station import GRIPPER
from manipulation.tasks import benchmark
from manipulation.tasks.clutter import (
    FAILURE_CAUSES,
    PERCEPTIONS,
    BinPlace,
    ClutterPick,
    IsTarget,
    RecordAttempt,
    bin_volumes,
    clutter_scenario,
    run_clutter_clearing,
    where,
)
from manipulation.tasks.clutter.picking import pregrasp

RUN_TIME = 24.0  # s simulated, seed 0 in this process: the drop and the first object (~20 s)
SWEEP_TIME = 4.0  # s simulated per benchmark run: the drop and the first attempt (~3 s)
SWEEP_SEEDS = [0, 1]
FULL_RUN_TIME = 10.0  # s simulated on the full stack: the drop, the settling, a first choice
TIP_RUN_TIME = 45.0  # s simulated: the flat cracker box tipped on end (~14 s) and cleared


@pytest.fixture(scope="module")
def robot():
    return RobotModel(clutter_scenario(0))


def test_the_tree_has_one_attempt_per_object(robot):
    from manipulation.tasks.clutter import MakeClutterTree

    root = MakeClutterTree(robot)
    ids = [b.id for b in root.iterate()]
    assert len(ids) == len(set(ids))  # one parent per behaviour
    targets = [b.object for b in root.iterate() if isinstance(b, IsTarget)]
    assert sorted(targets) == sorted(robot.objects)
    records = [b for b in root.iterate() if isinstance(b, RecordAttempt)]
    assert len(records) == len(robot.objects)
    for r in records:
        pick, place = r.decorated.children
        assert isinstance(pick, ClutterPick) and pick.object == r.object and pick.grasp == "down"
        assert isinstance(place, BinPlace) and place.surface.name == "bin2"
    text = py_trees.display.unicode_tree(root)
    for name in ("WaitUntilSettled", "Bin1Done?", "Recover", "ChooseNext", "MoveHome"):
        assert name in text
    assert "LookAtBin1" not in text  # ground truth needs no look; perception does
    looking = py_trees.display.unicode_tree(MakeClutterTree(robot, look_time=1.3))
    assert "LookAtBin1" in looking and looking.index("Recover") < looking.index(
        "LookAtBin1"
    ) < looking.index("ChooseNext")


# Seed 0's pile where it settled (roll-pitch-yaw in rad, then p_WO in m): the soup can lies
# against the potted meat can near bin1's back wall, the cracker box flat under the others.
SETTLED_0 = {
    "003_cracker_box": ([-3.1416, 0.0, -0.8133], [-0.1185, -0.6658, 0.12]),
    "004_sugar_box": ([-0.2778, -0.0679, 0.2809], [-0.1478, -0.5732, 0.1899]),
    "005_tomato_soup_can": ([2.2225, -0.3315, -1.7311], [-0.057, -0.7763, 0.1497]),
    "006_mustard_bottle": ([0.0, 0.0, -2.3715], [-0.2813, -0.7245, 0.115]),
    "009_gelatin_box": ([0.0, 0.0001, 2.0844], [-0.1267, -0.6411, 0.164]),
    "010_potted_meat_can": ([-2.9374, -0.8694, 2.6945], [0.0217, -0.769, 0.1482]),
}


def _screened(robot, name, poses):
    from manipulation.tasks.clutter import picking

    q = np.array(robot.q_home)
    robot.set_world(q, 0.107, poses)
    pick = ClutterPick(robot, name, lift_to=0.335)
    found = []
    for X_WG, label, _why in pick.candidates(poses[name], q):
        if X_WG is not None:
            found.append(
                (label, pick._seeds[picking._key(X_WG)][0], pick.opening_for(X_WG, poses[name]))
            )
    return found


def test_a_grasp_may_push_a_neighbour_aside_but_never_a_wall(robot, monkeypatch):
    """In seed 0's settled pile the soup can lies against the potted meat can: with
    NEIGHBOUR_OVERLAP, grasps whose fingers overlap only neighbours, and by that much at most,
    are tried (after the clean ones); without it, none is."""
    from manipulation.tasks.clutter import picking

    poses = {n: RigidTransform(RollPitchYaw(rpy), p) for n, (rpy, p) in SETTLED_0.items()}
    soup = "005_tomato_soup_can"
    found = _screened(robot, soup, poses)
    assert any(f[0].endswith("pushing a neighbour") for f in found), [f[0] for f in found]
    others = tuple(n for n in robot.objects if n != soup)
    for label, q, opening in found:
        robot.set_world(q, 0.107, poses)
        robot.set_fingers(opening)
        clear_of_bins = robot.clearance(q, ignore=others + (soup,))
        assert clear_of_bins.gripper >= picking.CLUTTER_MIN_DISTANCE - 1e-3, label
        near = robot.clearance(q, ignore=(soup,))
        assert near.gripper >= -picking.NEIGHBOUR_OVERLAP - 1e-3, label
    labels = [f[0] for f in found]
    first_push = min(i for i, label in enumerate(labels) if label.endswith("neighbour"))
    assert all(label.endswith("neighbour") for label in labels[first_push:])
    monkeypatch.setattr(picking, "NEIGHBOUR_OVERLAP", -picking.CLUTTER_MIN_DISTANCE)
    assert not any(f[0].endswith("neighbour") for f in _screened(robot, soup, poses))


def test_bin1_is_done_only_after_a_look_since_the_last_attempt(robot):
    """Bin1Done waits for a LookAtBin1 after each attempt (perception may see new objects once
    one is gone); with nothing worth a try and a fresh look, it is done."""
    from manipulation.tasks.clutter import Attempt, Bin1Done, ClutterLedger

    ledger = ClutterLedger(robot, robot.objects)
    done = Bin1Done(ledger)
    board = py_trees.blackboard.Client(name="test_bin1_done")
    for key, value in (("poses", {}), ("holding", None), ("time", 0.0)):
        board.register_key(key, access=py_trees.common.Access.WRITE)
        setattr(board, key, value)
    assert done.check()[0] is False and "not looked" in done.check()[1]
    ledger.last_look = 1.0
    assert done.check() == (True, "nothing left to try")
    ledger.start(Attempt("004_sugar_box", 2.0))
    assert done.check()[0] is False and "moving" in done.check()[1]
    ledger.finish("cleared", "", 20.0, {})
    assert done.check()[0] is False and "not looked" in done.check()[1]
    ledger.last_look = 21.3
    assert done.check()[0] is True
    assert Bin1Done(ledger, need_look=False).check()[0] is True


def _board_for_one_tick(robot, name, poses):
    """A blackboard as the BehaviorTree System would write it: the arm at home, the fingers
    open, nothing held, `poses` perceived."""
    from manipulation.planning.behaviors import MOTION, READ_KEYS

    py_trees.blackboard.Blackboard.clear()
    board = py_trees.blackboard.Client(name=name)
    for key in READ_KEYS + ("plan", "wsg_command"):
        board.register_key(key, access=py_trees.common.Access.WRITE)
    board.q, board.v, board.tau_external = robot.q_home.copy(), np.zeros(7), np.zeros(7)
    board.wsg_width, board.wsg_force, board.time = MOTION.wsg_open, 0.0, 10.0
    board.poses, board.robot_moving, board.on, board.door_open = dict(poses), False, {}, {}
    board.holding, board.gripper_empty = None, True
    board.plan_finished, board.plan, board.wsg_command = True, None, MOTION.wsg_open
    return board


# A cracker box lying flat in bin1: 158 x 210 mm across, wider than the WSG's stroke every way.
FLAT_CRACKER_BOX = RigidTransform(RollPitchYaw(0, 0, 0.3), [-0.145, -0.63, 0.12])


class _Reworded(ClutterPick):
    """A ClutterPick whose failure messages say something else entirely."""

    def fail(self, reason, cause=FailureCause.OTHER):
        return super().fail("something else entirely went wrong", cause)


def test_failed_action_gives_the_failing_actions_cause(robot):
    """A Pick that finds no grasp for the flat cracker box fails with NO_GRASP, and
    failed_action of the subtree it fails in (its attempt's Sequence) reports that cause and
    its reason; a subtree that did not fail with a reason reports OTHER."""
    cracker = "003_cracker_box"
    _board_for_one_tick(robot, "test_failed_action", {cracker: FLAT_CRACKER_BOX})
    attempt = py_trees.composites.Sequence(
        "Move",
        memory=True,
        children=[ClutterPick(robot, cracker), BinPlace(robot, cracker, "bin2")],
    )
    attempt.tick_once()
    assert attempt.status == py_trees.common.Status.FAILURE
    pick = attempt.children[0]
    assert pick.failure_cause is FailureCause.NO_GRASP
    reason, cause = failed_action(attempt)
    assert cause is FailureCause.NO_GRASP and reason == pick.failure_reason
    assert reason.startswith("no grasp fits")
    assert failed_action(py_trees.behaviours.Failure("bare")) == (
        "failed without a reason",
        FailureCause.OTHER,
    )


def test_a_reworded_failure_keeps_its_cause(robot):
    """The ledger records the cause the action gave, never one read from its message: a Pick
    that fails for want of a grasp is "no_grasp" whatever its text says."""
    from manipulation.tasks.clutter import ClutterLedger

    cracker = "003_cracker_box"
    _board_for_one_tick(robot, "test_reworded", {cracker: FLAT_CRACKER_BOX})
    ledger = ClutterLedger(robot, robot.objects)
    attempt = py_trees.composites.Sequence(
        "Move", memory=True, children=[_Reworded(robot, cracker), BinPlace(robot, cracker, "bin2")]
    )
    record = RecordAttempt(attempt, cracker, ledger)
    record.tick_once()
    assert record.status == py_trees.common.Status.SUCCESS  # the tree goes on
    [a] = ledger.attempts
    assert a.outcome == FailureCause.NO_GRASP == "no_grasp"
    assert a.reason == "something else entirely went wrong"


def test_a_failed_object_waits_until_the_pile_moves_a_rolling_can_aside(robot):
    """An object whose attempt failed is not tried again until something moved: a soup can
    lying on its side that rolls about its own axis has not moved (its grasps are the same),
    one that rolls a centimetre away, or a box turned as far, has."""
    from manipulation.tasks.clutter import Attempt, ClutterLedger

    soup, sugar = "005_tomato_soup_can", "004_sugar_box"
    lying = RollPitchYaw(np.radians(90), 0, 0.3)
    poses = {
        soup: RigidTransform(lying, [-0.3, -0.65, 0.123]),
        sugar: RigidTransform(RollPitchYaw(0, 0, 0.2), [-0.1, -0.6, 0.14]),
    }
    ledger = ClutterLedger(robot, robot.objects)
    ledger.start(Attempt(sugar, 5.0))
    ledger.finish("blocked", "no feasible grasp", 5.0, poses)
    assert ledger.blocked(sugar, poses)

    def moved(name, X):
        return {**poses, name: X}

    # The can turned 30 degrees about its axis (its y), where it lies.
    X = poses[soup]
    rolled = RigidTransform(
        X.rotation() @ RotationMatrix.MakeYRotation(np.radians(30)), X.translation()
    )
    assert ledger.blocked(sugar, moved(soup, rolled))
    assert not ledger.blocked(
        sugar, moved(soup, RigidTransform(rolled.rotation(), X.translation() + [0, 0.012, 0]))
    )
    # Its axis tilted 10 degrees, or the box turned 10 degrees about its vertical: moved.
    tilted = RigidTransform(
        X.rotation() @ RotationMatrix.MakeXRotation(np.radians(10)), X.translation()
    )
    assert not ledger.blocked(sugar, moved(soup, tilted))
    Y = poses[sugar]
    turned = RigidTransform(
        RotationMatrix.MakeZRotation(np.radians(10)) @ Y.rotation(), Y.translation()
    )
    assert not ledger.blocked(sugar, moved(sugar, turned))
    # What moves outside bin1 changes no grasp there: an object falling off the table (one
    # dropped in transit falls for the rest of the run), one in bin2. One that leaves bin1 has.
    mustard = "006_mustard_bottle"
    falling = {**poses, mustard: RigidTransform([-4.0, 1.8, -90.0])}
    ledger.start(Attempt(sugar, 6.0))
    ledger.finish("blocked", "no feasible grasp", 6.0, falling)
    assert ledger.blocked(sugar, {**falling, mustard: RigidTransform([-4.1, 1.9, -95.0])})
    bin2 = ledger.bins["bin2"]
    in_bin2 = RigidTransform(bin2.X_WS.translation() + [0, 0, 0.05])
    assert where(ledger.bins, in_bin2) == "bin2"
    assert not ledger.blocked(sugar, {**falling, soup: in_bin2})


def test_every_outcome_an_attempt_records_is_a_failure_cause_or_a_success(seed0):
    assert FAILURE_CAUSES == tuple(c.value for c in FailureCause)
    done = [a for a in seed0.attempts if a.t_end is not None]
    assert done
    for a in done:
        assert a.outcome in set(FAILURE_CAUSES) | {"cleared", "stirred", "stir_failed"}, a


def test_grasps_from_above_fit_the_object_at_its_orientation():
    # A cracker box lying flat is 158 x 210 mm across: nothing fits between the fingers.
    flat = RigidTransform(RollPitchYaw(0, 0, 0.3), [0.0, -0.6, 0.12])
    assert down_grasp_candidates("003_cracker_box", flat, opening=0.11) == []
    # A soup can lying tilted: the first grasps are straight down, across its axis (66 mm).
    X_WO = RigidTransform(RollPitchYaw(np.radians(80), 0.2, 0.5), [-0.1, -0.6, 0.13])
    candidates = down_grasp_candidates("005_tomato_soup_can", X_WO, opening=0.11)
    assert candidates
    X_WG, label = candidates[0]
    assert np.allclose(X_WG.rotation().col(1), [0, 0, -1], atol=1e-9)  # approach down
    assert abs(X_WG.rotation().col(0)[2]) < 1e-9  # fingers close level
    width = object_extent("005_tomato_soup_can", X_WO.rotation(), X_WG.rotation().col(0))
    assert width == pytest.approx(0.066, abs=0.01) and "tilt 0" in label
    for X, _ in candidates:
        assert (
            object_extent("005_tomato_soup_can", X_WO.rotation(), X.rotation().col(0))
            <= 0.11 - 2 * 0.005 + 1e-9
        )


def test_a_leaning_box_is_grasped_across_its_thickness():
    # A cracker box leaning 45 degrees on the pile (turned about its 210 mm axis): every level
    # width is at least 150 mm, so only the closings along its 60 mm axis, inclined 45 degrees,
    # fit; the approach leans with it.
    X_WO = RigidTransform(RollPitchYaw(0, np.radians(45), 0.3), [0.0, -0.6, 0.15])
    R_WO = X_WO.rotation()
    thickness = R_WO.col(2)  # the box's 60 mm axis
    candidates = down_grasp_candidates(
        "003_cracker_box", X_WO, opening=0.11, tilts_deg=(0.0, 20.0, -20.0)
    )
    assert candidates and all("inclined 45 deg (60 mm)" in label for _, label in candidates)
    bottom = X_WO.translation()[2] - object_extent("003_cracker_box", R_WO, [0, 0, 1]) / 2
    leans = set()
    for X_WG, label in candidates:
        x_G, y_G = X_WG.rotation().col(0), X_WG.rotation().col(1)
        assert abs(abs(np.dot(x_G, thickness)) - 1) < 1e-9, label  # closing across 60 mm
        lean = np.degrees(np.arccos(-y_G[2]))
        leans.add(round(lean))
        # The lower finger's tip (half the 60 mm lower) stays over what the box lies on.
        tip = X_WG.translation() + GRIPPER.fingertip_y * y_G
        half = YCB_OBJECTS["003_cracker_box"]["dims"][2] / 2
        assert tip[2] - half * abs(x_G[2]) - GRIPPER.finger_half_z > bottom, label
    # Tilt 0 leans as much as the axis rises; +-20 deg about the closing lean further, each way.
    assert leans == {
        45,
        round(np.degrees(np.arccos(np.cos(np.radians(45)) * np.cos(np.radians(20))))),
    }
    # The insert comes in along the approach (the lower finger slides under the box), not
    # straight down as a level closing's does.
    X_WG = candidates[0][0]
    back = X_WG.translation() - pregrasp(X_WG).translation()
    assert np.allclose(back, PICK.pregrasp_distance * X_WG.rotation().col(1), atol=1e-9)
    level = down_grasp_candidates("005_tomato_soup_can", X_WO, opening=0.11)[0][0]
    up = pregrasp(level).translation() - level.translation()
    assert np.allclose(up, [0, 0, PICK.pregrasp_distance])
    # The box on its side has no inclined axis: no inclined closings.
    side = RigidTransform(RollPitchYaw(np.radians(90), 0, 0.3), [0.0, -0.6, 0.12])
    assert not any(
        "inclined" in label
        for _, label in down_grasp_candidates("003_cracker_box", side, opening=0.11)
    )
    # On end, leaning 11 degrees from upright (tipped against a wall): a level closing fits,
    # but it spans the box's whole slant (98 mm); the one across its thickness follows it.
    steep = RigidTransform(RollPitchYaw(np.radians(79.3), 0, 0.3), [0.0, -0.6, 0.2])
    labels = [label for _, label in down_grasp_candidates("003_cracker_box", steep, opening=0.11)]
    tilt0 = [label for label in labels if "tilt 0 deg" in label]
    across = [i for i, label in enumerate(tilt0) if "inclined 11 deg (60 mm)" in label]
    assert across and "(98 mm)" in tilt0[0]
    assert not any("inclined" in label for label in tilt0[: across[0]])


def test_pick_takes_grasps_from_above_and_a_wider_opening(robot):
    from manipulation.planning.behaviors import Pick

    pick = Pick(robot, "005_tomato_soup_can", grasp="down", opening=0.11)
    assert pick.grasp == "down" and pick.opening == 0.11
    assert Pick(robot, "005_tomato_soup_can").opening == 0.100  # the default: MOTION.wsg_open
    with pytest.raises(ValueError, match="'side', 'top', 'any' or 'down'"):
        Pick(robot, "005_tomato_soup_can", grasp="sideways")
    with pytest.raises(ValueError, match="opening must be in"):
        Pick(robot, "005_tomato_soup_can", opening=0.2)
    clutter = ClutterPick(robot, "005_tomato_soup_can")
    X_WO = RigidTransform(RollPitchYaw(np.radians(90), 0, 0), [-0.1, -0.6, 0.123])
    X_WG, _ = down_grasp_candidates("005_tomato_soup_can", X_WO, opening=0.11)[0]
    # Open only a little wider than the can (66 mm), not the full stroke.
    assert clutter.opening_for(X_WG, X_WO) == pytest.approx(0.066 + 2 * 0.008, abs=1e-3)


def test_clutter_pick_screens_only_until_its_best_grasps_are_found(robot):
    """ClutterPick stops screening once `max_grasps` candidates have room, reach and lift: the
    grasps it offers first are those the whole screen would have ranked first."""
    name = "009_gelatin_box"
    X_WO = _a_gelatin_box_in_bin1(robot)[name]
    with _world_kept(robot):
        robot.park_objects()
        robot.set_object_pose(name, X_WO)
        screened, offered = _screen_twice(robot, name, X_WO)
    assert len(offered[1000]) > 2 and offered[2][:2] == offered[1000][:2], offered
    assert screened[2] < screened[1000], screened


@contextlib.contextmanager
def _world_kept(robot):
    """The module's robot model with its objects back where they were afterwards."""
    plant, context = robot.plant, robot.context
    before = {n: plant.GetFreeBodyPose(context, b) for n, b in robot.object_bodies.items()}
    try:
        yield
    finally:
        for n, X in before.items():
            robot.set_object_pose(n, X)


def _screen_twice(robot, name, X_WO):
    """ClutterPick's candidates with max_grasps 2 and 1000: (screened, offered) per max_grasps."""
    screened, offered = {}, {}
    for max_grasps in (2, 1000):
        pick = ClutterPick(robot, name, max_grasps=max_grasps)
        screen = pick._screen

        def counting(*args, screen=screen, n=max_grasps):
            screened[n] = screened.get(n, 0) + 1
            return screen(*args)

        pick._screen = counting
        robot.set_fingers(GRIPPER.max_opening)
        offered[max_grasps] = [
            label for X, label, _ in pick.candidates(X_WO, robot.q_home) if X is not None
        ]
    return screened, offered


def test_bins_contain_what_lies_in_them(robot):
    bins = bin_volumes(robot)
    assert bins["bin1"].rim_z == pytest.approx(0.285, abs=1e-6)
    assert where(bins, RigidTransform([-0.145, -0.63, 0.12])) == "bin1"
    assert where(bins, RigidTransform([0.5, -0.1, 0.2])) == "bin2"
    assert where(bins, RigidTransform([0.3, 0.4, 0.0])) == "elsewhere"
    assert where(bins, None) == "elsewhere"


@pytest.fixture(scope="module")
def seed0():
    return run_clutter_clearing(0, max_time=RUN_TIME)


def test_clutter_clearing_on_ground_truth_clears_objects_and_says_why_not(seed0):
    r = seed0
    print(
        f"\nclutter seed 0: {r.message}; failed attempts {r.failures}; simulated "
        f"{r.task_time:.1f} s in {r.wall_time:.1f} s wall"
    )
    assert r.perception == "ground_truth" and r.pose_errors is None
    assert r.num_objects == 6 and r.cleared >= 1
    assert set(r.cleared_objects) <= set(r.objects)
    assert all(r.locations[o] == "bin2" for o in r.cleared_objects)
    # Every object not cleared has a cause, every failed attempt too.
    assert set(r.uncleared) == set(r.objects) - set(r.cleared_objects)
    assert set(r.uncleared.values()) | set(r.failures) <= set(FAILURE_CAUSES) | {"knocked_out"}
    assert sum(r.failures.values()) == sum(a.outcome not in ("cleared",) for a in r.attempts)
    assert [a.outcome for a in r.attempts].count("cleared") >= 1
    for a in r.attempts:
        assert a.t_end is None or a.t_end >= a.t_start


def test_a_flat_cracker_box_is_tipped_on_end_against_a_wall_and_cleared(monkeypatch, caplog):
    """On ground truth, the cracker box alone in bin1, lying flat 3 cm from a side wall, its
    length towards it: no grasp fits it (158 x 210 mm, the stroke is 110); the stir on poses
    tips it on end against that wall, and the next pick clears it."""
    from manipulation.station.scenario import Manipuland, Pose
    from manipulation.tasks.clutter import runner

    shipped = runner.clutter_scenario

    def flat_box(seed=0, *, cameras=()):
        flat = Pose(xyz=[-0.3, -0.63, 0.125], rpy_deg=[0.0, 0.0, 90.0])
        box = Manipuland(model="003_cracker_box", pose=flat)
        return dataclasses.replace(shipped(seed, cameras=cameras), manipulands=[box])

    monkeypatch.setattr(runner, "clutter_scenario", flat_box)
    with caplog.at_level(logging.INFO, logger="manipulation.integration"):
        r = run_clutter_clearing(0, max_time=TIP_RUN_TIME)
    print(f"\nthe flat cracker box: {r.message}; simulated {r.task_time:.1f} s")
    assert [(a.kind, a.outcome) for a in r.attempts] == [
        ("pick", "no_grasp"),
        ("stir", "stirred"),
        ("pick", "cleared"),
    ]
    assert sum("StirBin1: tip from" in m for m in caplog.messages) == 1
    assert r.cleared_objects == ["003_cracker_box"]


def test_clutter_clearing_on_the_full_stack_perceives_the_pile():
    """The full stack (cameras, the clutter weights, the clutter refinement) in the bins: within
    the drop and the settling, the tree gets poses of objects in bin1 from perception alone,
    and the run reports their errors."""
    r = run_clutter_clearing(0, perception="full", max_time=FULL_RUN_TIME)
    print(
        f"\nfull perception, seed 0, {FULL_RUN_TIME:.0f} s: {r.message}; pose errors "
        f"{r.pose_errors}"
    )
    assert r.perception == "full" and isinstance(r.pose_errors, dict)
    assert not r.finished and r.task_time == FULL_RUN_TIME
    assert len(r.seen_in_bin1) >= 2, r.seen_in_bin1
    # Each object's error is taken when the tree first has it in bin1, picked or not.
    assert set(r.pose_errors) == set(r.seen_in_bin1), (r.pose_errors, r.seen_in_bin1)
    assert json.loads(json.dumps(r.numbers()))["seen_in_bin1"] == list(r.seen_in_bin1)


@pytest.fixture(scope="module")
def sweeps():
    """A sweep of SWEEP_SEEDS on 2 pool workers. (The same numbers with 1 worker: the speed-up
    test's; with Dask: the Dask test's.)"""
    two = benchmark.run_sweep(SWEEP_SEEDS, workers=2, max_time=SWEEP_TIME, progress=False)
    return None, two


def test_the_sweep_gives_a_record_per_seed_in_order(sweeps):
    _, two = sweeps
    assert [r["seed"] for r in two.records] == SWEEP_SEEDS
    assert all(r["error"] is None for r in two.records), two.records
    print(f"\nsweep of {SWEEP_SEEDS}: {two.wall_time:.1f} s with 2 workers")


def test_the_dask_cluster_gives_the_same_numbers(sweeps):
    pytest.importorskip("dask.distributed")
    _, two = sweeps
    # One seed on a cluster of one worker process: the pool's numbers, from another backend.
    dask = benchmark.run_sweep(
        SWEEP_SEEDS[:1], workers=1, dask="local", max_time=SWEEP_TIME, progress=False
    )
    assert dask.backend == "dask"
    assert [benchmark.deterministic(r) for r in dask.records] == [
        benchmark.deterministic(r) for r in two.records[:1]
    ]


def test_the_results_are_written_as_csv_markdown_json_and_a_plot(sweeps, tmp_path):
    _, two = sweeps
    paths = benchmark.write_results(two.records, tmp_path, {"seeds": "0-1"})
    assert {p.name for p in tmp_path.iterdir()} == {
        "results.csv",
        "results.md",
        "results.json",
        "cleared.png",
    }
    rows = paths["csv"].read_text().splitlines()
    assert rows[0].startswith("seed,perception,num_objects,cleared,cleared_fraction")
    assert len(rows) == 1 + len(SWEEP_SEEDS)
    text = paths["markdown"].read_text()
    assert "## Summary" in text and "mean cleared %" in text and "| 1 | ground_truth |" in text
    data = json.loads(paths["json"].read_text())
    assert data["summary"]["ground_truth"]["runs"] == len(SWEEP_SEEDS)
    assert paths["plot"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Both variants side by side (the records relabelled: the table, not the runs, is tested).
    full = [dict(r, perception="full") for r in two.records]
    assert "side by side" in benchmark.markdown(two.records + full, {})


def test_picks_count_as_executed_unless_no_grasp_was_planned():
    """pick_counts: stirs are not picks; a pick that failed before any motion (a
    PLANNING_FAILURES cause) was not executed; the clears planned on a pose are counted apart
    from those on the cloud; the summary adds them up and the table shows the shares."""
    from manipulation.planning.failure_causes import PLANNING_FAILURES
    from manipulation.tasks.benchmark_results import pick_counts, summary

    outcomes = ["cleared", "slipped", "grasp_missed", "cleared", *PLANNING_FAILURES]
    record = {
        "seed": 0,
        "perception": "ground_truth",
        "num_objects": 6,
        "cleared": 2,
        "cleared_fraction": 2 / 6,
        "finished": True,
        "failures": {},
        "uncleared": {},
        "task_time": 1.0,
        "wall_time": 1.0,
        "attempts": [{"outcome": o, "kind": "pick", "on": "pose"} for o in outcomes]
        + [{"outcome": "stirred", "kind": "stir", "on": "cloud"}],
    }
    # The second clear was planned on the cloud; a record without `on` names it by its grasp.
    record["attempts"][3]["on"] = "cloud"
    counts = {"picks": len(outcomes), "executed": 4, "cleared": 2, "cleared_on_poses": 1}
    assert pick_counts(record) == counts
    old = dict(record, attempts=[dict(a) for a in record["attempts"]])
    for a in old["attempts"]:
        del a["on"]
    old["attempts"][3]["grasp"] = "cloud grasp at (0.1, -0.6, 0.2), closing at 90 deg"
    assert pick_counts(old) == counts
    assert summary([record, record])["ground_truth"]["picks"] == {
        k: 2 * n for k, n in counts.items()
    }
    text = benchmark.markdown([record], {})
    assert f"| 25 % (2/{len(outcomes)}) | 50 % (2/4) | 50 % (1/2) |" in text


def test_the_command_runs_and_writes_its_files(tmp_path, capsys):
    assert (
        benchmark.main(
            [
                "--seeds",
                "2",
                "--max-time",
                "2",
                "--depth-noise",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "ground_truth: " in out and "results.csv" in out
    assert (tmp_path / "results.md").exists() and (tmp_path / "cleared.png").exists()
    text = (tmp_path / "results.md").read_text()
    assert "- depth_noise: True" in text and "- well_seen: False" in text


def test_the_speedup_on_a_subset_then_the_rest_of_the_sweep(tmp_path, capsys):
    """--speedup-seeds times 1 and 2 workers on a subset, then runs the other seeds: one table
    of every seed, in order, with the speed-up in its header."""
    assert (
        benchmark.main(
            [
                "--seeds",
                "2-3",
                "--max-time",
                "1",
                "--speedup",
                "--speedup-seeds",
                "3",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    # The seeds timed on 1 and then 2 workers gave the same numbers.
    assert "wall time of seeds 3: " in out and "same numbers: True" in out
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["sweep"]["same_numbers_with_1_and_2_workers"] is True
    assert [r["seed"] for r in data["runs"]] == [2, 3]
    assert data["sweep"]["speedup_seeds"] == "3" and "speedup_2_over_1" in data["sweep"]
    assert "- speedup_2_over_1: " in (tmp_path / "results.md").read_text()


def test_the_well_seen_branch_reaches_the_full_stack_only():
    """The well-seen branch, on by default: with --perception all the full stack's runs have
    it, the others run as they are (run_clutter_clearing would refuse it); --no-well-seen
    turns it off."""
    options = benchmark.RunOptions()
    assert options.arguments("full") == {"depth_noise": False, "well_seen": True}
    assert options.arguments("cloud") == options.arguments("ground_truth")
    assert options.arguments("cloud") == {"depth_noise": False, "well_seen": False}
    parser = benchmark._parser()
    assert benchmark._options(parser.parse_args([])).well_seen
    assert benchmark._options(parser.parse_args(["--well-seen"])).well_seen
    off = benchmark._options(parser.parse_args(["--no-well-seen"]))
    assert off.arguments("full") == {"depth_noise": False, "well_seen": False}


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--seeds", "3-1"], "runs backwards"),
        (["--seeds", "a"], "is not a seed"),
        (["--num-seeds", "0"], "at least 1"),
        (["--workers", "0"], "positive whole number"),
        (["--max-time", "-5"], "must be positive"),
        (["--perception", "lidar"], "invalid choice"),
        (["--seeds", "0", "--num-seeds", "3"], "not allowed with"),
        (["--speedup", "--dask"], "without --dask"),
        (["--speedup-seeds", "0-1"], "needs --speedup"),
        (["--seeds", "0-3", "--speedup", "--speedup-seeds", "2-5"], "must be among the seeds"),
        (["--perception", "cloud", "--well-seen"], "--well-seen chooses a branch of the full"),
        (["--perception", "ground_truth", "--no-well-seen"], "--no-well-seen chooses a branch"),
    ],
)
def test_bad_options_are_clear_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_:
        benchmark.main(argv + ["--no-progress"])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_arguments_to_the_runner_are_clear_errors():
    with pytest.raises(ValueError, match="perception must be one of"):
        run_clutter_clearing(0, perception="lidar")
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        run_clutter_clearing(-1)
    with pytest.raises(ValueError, match="max_time must be a positive"):
        run_clutter_clearing(0, max_time=0)
    with pytest.raises(ValueError, match="well_seen is for perception 'full' only"):
        run_clutter_clearing(0, perception="cloud", well_seen=True)
    assert PERCEPTIONS == ("ground_truth", "full", "cloud")


def test_objects_without_a_pose_are_parked_out_of_the_planning_world():
    """With perception the scenario's poses are the drop poses above bin1: parked, an object
    is no obstacle until set_world gives it a pose."""
    robot = RobotModel(clutter_scenario(0))
    plant = robot.plant
    soup = "005_tomato_soup_can"
    dropped = plant.EvalBodyPoseInWorld(robot.context, robot.object_bodies[soup]).translation()
    assert dropped[2] > bin_volumes(robot)["bin1"].floor_z + 0.1  # in the air above bin1
    robot.park_objects()
    parked = {
        n: plant.EvalBodyPoseInWorld(robot.context, robot.object_bodies[n]).translation()
        for n in robot.objects
    }
    assert all(p[2] < -10 for p in parked.values())
    assert len({tuple(np.round(p, 3)) for p in parked.values()}) == len(parked)  # apart
    X = RigidTransform([-0.145, -0.63, 0.14])
    robot.set_world(robot.q_home, 0.1, {soup: X})
    assert plant.EvalBodyPoseInWorld(robot.context, robot.object_bodies[soup]).IsNearlyEqualTo(
        X, 1e-12
    )
    assert (
        plant.EvalBodyPoseInWorld(
            robot.context, robot.object_bodies["004_sugar_box"]
        ).translation()[2]
        < -10
    )


def test_what_still_reads_as_held_once_the_fingers_open_gets_the_full_stroke(robot):
    """A box gripped skew, across its corners, can span more than the fingers open to let go
    (MOTION.wsg_open) and so still read as held: on the full stack the tracker would then carry the
    sugar box's pose away in the hand, and every pick after would fail ("the gripper already
    holds"). BinPlace's release and Recover then open the fingers to the full stroke; what no
    longer reads as held goes on as it would."""
    from manipulation.planning import MakeJointSpacePlan
    from manipulation.planning.behaviors import MOTION, READ_KEYS, Stage
    from manipulation.tasks.clutter import ClutterLedger, Recover

    py_trees.blackboard.Blackboard.clear()
    board = py_trees.blackboard.Client(name="test_release")
    for key in READ_KEYS + ("plan", "wsg_command"):
        board.register_key(key, access=py_trees.common.Access.WRITE)
    q = robot.q_home.copy()
    board.q, board.v, board.tau_external = q, np.zeros(7), np.zeros(7)
    board.wsg_width, board.wsg_force, board.time = MOTION.wsg_open, 0.0, 10.0
    board.poses, board.robot_moving, board.on, board.door_open = {}, False, {}, {}
    board.plan_finished, board.plan, board.wsg_command = True, None, MOTION.wsg_open
    sugar = "004_sugar_box"

    place = BinPlace(robot, sugar, "bin2")
    place._plans = {"retreat": MakeJointSpacePlan([q, q + 0.1], [0.0, 2.0])}
    released = Stage("release", MakeJointSpacePlan([q, q], [0.0, 1.0]), 9.0)
    board.holding = sugar
    assert place.next_stage(released) == py_trees.common.Status.RUNNING
    assert place.stage.name == "release wide" and board.wsg_command == GRIPPER.max_opening
    assert place.next_stage(place.stage) == py_trees.common.Status.RUNNING
    assert place.stage.name == "retreat"
    board.holding = None
    place.next_stage(released)
    assert place.stage.name == "retreat"

    recover = Recover(robot, ClutterLedger(robot, robot.objects))
    robot.set_world(q, MOTION.wsg_open, {})
    assert robot.X_WG(q).translation()[2] > recover.rim_z + 0.25  # home: no lift first
    board.wsg_command = MOTION.wsg_open
    board.holding = sugar
    assert recover.start() == py_trees.common.Status.RUNNING
    assert recover.stage.name == "open" and board.wsg_command == GRIPPER.max_opening
    board.wsg_width = GRIPPER.max_opening
    assert recover.start() == py_trees.common.Status.SUCCESS  # nothing wider to open to
    board.holding, board.wsg_width = None, MOTION.wsg_open
    assert recover.start() == py_trees.common.Status.SUCCESS
    board.wsg_width = 0.05
    assert (
        recover.start() == py_trees.common.Status.RUNNING and board.wsg_command == MOTION.wsg_open
    )


def _box_cloud(robot, size=(0.05, 0.08, 0.06), spacing=0.005):
    """The visible faces (top and sides) of a box standing in bin1's middle, as the merged
    cloud would show it (in W)."""
    from manipulation.perception import make_point_cloud

    b = bin_volumes(robot)["bin1"]
    hx, hy, hz = np.asarray(size) / 2
    xs, ys, zs = (np.arange(-h, h + 1e-9, spacing) for h in (hx, hy, hz))
    faces = [[(x, y, hz) for x in xs for y in ys]]
    faces += [[(s * hx, y, z) for y in ys for z in zs] for s in (-1, 1)]
    faces += [[(x, s * hy, z) for x in xs for z in zs] for s in (-1, 1)]
    p_S = np.array([p for f in faces for p in f]).T
    p_W = b.X_WS.multiply(p_S)
    p_W[2] = b.floor_z + hz + p_S[2]
    return make_point_cloud(p_W)


def _run_tree(robot, root, cloud, seconds, poses=None):
    from pydrake.common.value import Value
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

    from manipulation.planning.behavior_tree import BehaviorTree
    from manipulation.planning.behaviors import MOTION

    tree = BehaviorTree(
        root, list(robot.objects), tick_period=0.1, robot_model=robot, point_cloud=True
    )
    builder = DiagramBuilder()
    builder.AddSystem(tree)
    # The arm stands at home, the fingers open; perception sees `poses` (default: nothing).
    for name, value in (
        ("iiwa_position", robot.q_home),
        ("iiwa_velocity", np.zeros(7)),
        ("iiwa_torque_external", np.zeros(7)),
        ("wsg_state", [MOTION.wsg_open, 0.0]),
        ("wsg_force", [0.0]),
    ):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), tree.GetInputPort(name))
    for name, value in (("pose_bundle", poses or {}), ("point_cloud", cloud)):
        source = builder.AddSystem(ConstantValueSource(Value(value)))
        builder.Connect(source.get_output_port(), tree.GetInputPort(name))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(seconds)
    return tree, simulator


def _a_gelatin_box_in_bin1(robot):
    """A pose bundle with the gelatin box lying flat in bin1's middle."""
    from pydrake.math import RotationMatrix

    b = bin_volumes(robot)["bin1"]
    p_WO = b.X_WS.translation().copy()
    p_WO[2] = (
        b.floor_z
        + object_extent("009_gelatin_box", RotationMatrix(), np.array([0.0, 0.0, 1.0])) / 2
        + 0.002
    )
    return {"009_gelatin_box": RigidTransform(p_WO)}


def test_on_the_full_stack_the_cloud_goes_first_then_the_poses(robot):
    """Full perception: the tree grasps what bin1's cloud shows (cloud.CloudPick) before
    any object by its estimated pose, turns to the poses when the cloud shows too little to
    grasp, and is done only when that cloud looks empty too. With `well_seen`, an object whose
    pose the cloud bears out (ChooseWellSeen) is picked by its pose before the cloud."""
    from manipulation.perception import make_point_cloud
    from manipulation.planning.behavior_tree import SUCCESS
    from manipulation.tasks.clutter import LOOK_TIME, CloudLedger, MakeClutterTree, pose_cloud

    text = py_trees.display.unicode_tree(
        MakeClutterTree(robot, look_time=LOOK_TIME, cloud=CloudLedger(robot))
    )
    assert (
        text.index("LookAtBin1")
        < text.index("ReadBin1Cloud")
        < text.index("What the cloud shows")
        < text.index("CloudPick")
        < text.index("A known object")
        < text.index("ChooseNext")
    )
    assert "Bin1LooksEmpty?" in text and "ChooseWellSeen" not in text
    text = py_trees.display.unicode_tree(
        MakeClutterTree(robot, look_time=LOOK_TIME, cloud=CloudLedger(robot), well_seen=True)
    )
    assert (
        text.index("ReadBin1Cloud")
        < text.index("ChooseWellSeen")
        < text.index("The well-seen one")
        < text.index("What the cloud shows")
    )
    with pytest.raises(ValueError, match="look_time"):
        MakeClutterTree(robot, cloud=CloudLedger(robot))
    with pytest.raises(ValueError, match="cloud ledger"):
        MakeClutterTree(robot, look_time=LOOK_TIME, well_seen=True)

    # The gelatin box's pose, and the cloud shows the box there: with well_seen it is picked
    # by its pose first; without, the cloud goes first.
    box = _a_gelatin_box_in_bin1(robot)
    for well_seen in (True, False):
        cloud = CloudLedger(robot)
        root = MakeClutterTree(robot, look_time=LOOK_TIME, cloud=cloud, well_seen=well_seen)
        _run_tree(robot, root, pose_cloud(robot, box), 12.0, poses=box)
        (first, *_) = sorted(root.ledger.attempts + cloud.attempts, key=lambda a: a.t_start)
        assert (first.on == "pose") == well_seen, (well_seen, first)
        if well_seen:
            assert first.object == "009_gelatin_box", first

    # A box in bin1's cloud, and a gelatin box with a pose that the cloud does not show: the
    # cloud pick is planned and started, not the pick on the pose.
    cloud = CloudLedger(robot)
    root = MakeClutterTree(robot, look_time=LOOK_TIME, cloud=cloud)
    tree, simulator = _run_tree(
        robot, root, _box_cloud(robot), 12.0, poses=_a_gelatin_box_in_bin1(robot)
    )
    # (The arm does not follow the plans here: the attempts end "blocked" one after another.)
    assert root.ledger.attempts == [] and cloud.attempts, "no attempt from the cloud"
    assert cloud.attempts[0].grasp.startswith("cloud grasp at"), cloud.attempts[0]
    assert cloud.bin1_points.shape[1] > 100
    context = tree.GetMyContextFromRoot(simulator.get_context())
    assert int(tree.GetOutputPort("status").Eval(context)[0]) != SUCCESS

    # An empty cloud and the gelatin box's pose: the tree picks it by its pose.
    cloud = CloudLedger(robot)
    root = MakeClutterTree(robot, look_time=LOOK_TIME, cloud=cloud)
    tree, simulator = _run_tree(
        robot, root, make_point_cloud(np.zeros((3, 0))), 12.0, poses=_a_gelatin_box_in_bin1(robot)
    )
    assert cloud.attempts == [], "a cloud attempt on an empty cloud"
    assert [a.object for a in root.ledger.attempts] == ["009_gelatin_box"]

    # Nothing with a pose and an empty cloud: the tree ends after one look, with no attempt.
    cloud = CloudLedger(robot)
    root = MakeClutterTree(robot, look_time=LOOK_TIME, cloud=cloud)
    tree, simulator = _run_tree(robot, root, make_point_cloud(np.zeros((3, 0))), 12.0)
    context = tree.GetMyContextFromRoot(simulator.get_context())
    assert int(tree.GetOutputPort("status").Eval(context)[0]) == SUCCESS
    assert cloud.attempts == [] and root.ledger.attempts == [] and cloud.last_look is not None


def test_a_well_seen_pose_that_plans_no_grasp_waits_until_the_arm_moves_something(robot):
    """ChooseWellSeen chooses an object whose pose bin1's cloud bears out, and not one the
    cloud does not show there; once a pick on it planned no grasp, not again (though its
    estimate turns by more than ClutterLedger.blocked allows) until an attempt moved the arm
    into the pile. WellSeenPick leaves every other object out of its planning world, even one
    the cloud bears out."""
    from manipulation.tasks.clutter import (
        POSE_SUPPORT,
        Attempt,
        ChooseWellSeen,
        CloudLedger,
        ClutterLedger,
        WellSeenPick,
        pose_cloud,
        pose_support,
    )

    name = "009_gelatin_box"
    box = _a_gelatin_box_in_bin1(robot)
    X = box[name]
    ledger, cloud = ClutterLedger(robot, list(robot.objects)), CloudLedger(robot)
    cloud.look(pose_cloud(robot, box), 1.0)
    choose = ChooseWellSeen(ledger, cloud)
    assert pose_support(robot, cloud, name, X) >= POSE_SUPPORT
    # While the gripper holds something, nothing is chosen here (ChooseNext sends it to its
    # Place, which counts its failures).
    choose.read = {"holding": "005_tomato_soup_can"}.get
    assert choose.candidates(box) == []
    choose.read = {"holding": None}.get
    assert choose.candidates(box) == [name]
    away = RigidTransform(X.rotation(), X.translation() + [0.1, 0.0, 0.0])
    assert pose_support(robot, cloud, name, away) < POSE_SUPPORT
    assert choose.candidates({name: away}) == []

    ledger.start(Attempt(name, 2.0))
    ledger.finish(FailureCause.BLOCKED, "no feasible grasp", 2.0, box)
    turned = {name: X @ RigidTransform(RotationMatrix.MakeZRotation(np.radians(6.0)))}
    assert not ledger.blocked(name, turned) and ledger.order(turned) == [name]
    assert choose.candidates(turned) == []
    cloud.attempts.append(Attempt("", 3.0, 10.0, "stirred", kind="stir"))
    assert choose.candidates(turned) == [name]

    # Neither the soup can (where the cloud shows nothing) nor the gelatin box (borne out) is
    # in the world of a pick of the other: the cloud stands for the neighbours.
    can = "005_tomato_soup_can"
    poses = {name: X, can: RigidTransform(X.rotation(), X.translation() + [0.12, 0.0, 0.0])}

    def where_is(n):
        return robot.plant.GetFreeBodyPose(robot.context, robot.object_bodies[n]).translation()

    with _world_kept(robot):
        for target, other in ((name, can), (can, name)):
            pick = WellSeenPick(robot, target, cloud)
            pick.read = {"poses": poses, "wsg_width": 0.1, "q": robot.q_home}.get
            pick.sync_world()
            assert np.allclose(where_is(target), poses[target].translation())
            assert where_is(other)[2] < -1.0, f"{other} is in the pick's world"


def test_the_gripper_overlap_is_how_far_it_goes_past_the_points_on_the_way_down():
    """gripper_overlap: for a point under a finger or the palm, how far the box's leading face
    goes past it along the approach, at the grasp or anywhere on the straight way down from
    the pre-grasp; minus the distance for a point beside the boxes, between the fingers or
    beyond their tips; of the OVERLAP_POINTS-th deepest point; -inf with too few near."""
    from manipulation.tasks.clutter import gripper_overlap
    from manipulation.tasks.clutter.well_seen import OVERLAP_POINTS

    g = GRIPPER
    # From above: G's y (the approach) points down; the pre-grasp 0.1 m above the grasp.
    X_WG = RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [0.5, 0.0, 0.2])
    X_WPre = RigidTransform(X_WG.rotation(), [0.5, 0.0, 0.3])
    opening = 0.08
    inner = opening / 2  # the right finger's inner face
    mid_y = (g.palm_face_y + g.fingertip_y) / 2  # a finger's middle along the approach

    def overlap(x_G, y_G, n=OVERLAP_POINTS):
        p_W = np.repeat((X_WG @ np.array([x_G, y_G, 0.0]))[:, None], n, axis=1)
        return gripper_overlap(p_W, X_WG, X_WPre, opening)

    # Under the right finger, half-way up it: the fingertip goes that far past it.
    assert np.isclose(overlap(inner + 0.003, mid_y), g.fingertip_y - mid_y)
    # Between the fingers, 5 mm from the inner face: not in the way, by 5 mm.
    assert np.isclose(overlap(inner - 0.005, mid_y), -0.005)
    # 5 cm below the fingertips at the grasp: the fingers stop 5 cm short of it.
    assert np.isclose(overlap(inner + 0.003, g.fingertip_y + 0.05), -0.05)
    # 5 cm above the palm's top at the grasp: the palm came down through it from the
    # pre-grasp, and its face is the palm's depth and 5 cm past it.
    assert np.isclose(overlap(0.0, -g.palm_face_y - 0.05), 2 * g.palm_face_y + 0.05)
    # 15 cm above: 5 cm above the palm even at the pre-grasp.
    assert np.isclose(overlap(0.0, -g.palm_face_y - 0.15), -0.05)
    # One point fewer than OVERLAP_POINTS under the finger, and one beside it.
    p_W = np.hstack(
        [
            np.repeat((X_WG @ np.array([inner + 0.003, mid_y, 0.0]))[:, None], n, axis=1)
            for n in (OVERLAP_POINTS - 1,)
        ]
        + [(X_WG @ np.array([inner - 0.005, mid_y, 0.0]))[:, None]]
    )
    assert np.isclose(gripper_overlap(p_W, X_WG, X_WPre, opening), -0.005)
    assert overlap(inner, mid_y, OVERLAP_POINTS - 1) == -np.inf
    assert overlap(1.0, 1.0) == -np.inf  # nothing near


def test_a_well_seen_pick_keeps_its_fingers_out_of_the_neighbours_points(robot):
    """split_at parts bin1's cloud into the target's points (within TARGET_RADIUS of its
    model at its pose) and its neighbours'; WellSeenPick offers no grasp whose gripper would
    go into the neighbours' by more than NEIGHBOUR_OVERLAP, and offers grasps that do when the
    cloud shows no neighbour there (its planning world holds no other object either way); and
    none with fewer than HELD_POINTS of the target's points between the fingers (the cloud
    shows the box 10 cm away from its pose)."""
    from manipulation.tasks.clutter import (
        HELD_POINTS,
        NEIGHBOUR_OVERLAP,
        CloudLedger,
        WellSeenPick,
        between_fingers,
        gripper_overlap,
        pose_cloud,
        split_at,
    )
    from manipulation.tasks.clutter.picking import pregrasp

    name, can = "009_gelatin_box", "005_tomato_soup_can"
    X = _a_gelatin_box_in_bin1(robot)[name]
    # The can standing 5 mm beside the box, along W's y (the box is 73 mm wide that way, the
    # can 66 mm across and 101 mm tall, its axis along its model's y).
    p_can = X.translation() + [0.0, 0.0365 + 0.005 + 0.033, 0.1010 / 2 - 0.028 / 2]
    poses = {name: X, can: RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), p_can)}
    elsewhere = RigidTransform(X.rotation(), X.translation() + [0.1, 0.0, 0.0])
    alone, beside, off = CloudLedger(robot), CloudLedger(robot), CloudLedger(robot)
    alone.look(pose_cloud(robot, {name: X}), 1.0)
    beside.look(pose_cloud(robot, poses), 1.0)
    off.look(pose_cloud(robot, {name: elsewhere}), 1.0)
    box, none = split_at(robot, alone, name, X)
    assert none.shape[1] == 0 and box.shape[1] == alone.bin1_points.shape[1]
    box, others = split_at(robot, beside, name, X)
    assert box.shape[1] + others.shape[1] == beside.bin1_points.shape[1]
    assert 0 < others.shape[1] < beside.bin1_points.shape[1]
    assert np.all(np.abs(others[1] - p_can[1]) < 0.06), "a point of the box is left in"

    offered = {}
    with _world_kept(robot):
        for cloud in (alone, beside, off):
            pick = WellSeenPick(robot, name, cloud, max_grasps=1000)
            pick.read = {"poses": poses, "wsg_width": 0.1, "q": robot.q_home}.get
            pick.sync_world()
            grasps = [(X_WG, label) for X_WG, label, _ in pick.candidates(X, robot.q_home)]
            offered[cloud] = [(X_WG, label) for X_WG, label in grasps if X_WG is not None]
            refused = [label for X_WG, label in grasps if X_WG is None]
            overlaps = [
                gripper_overlap(others, X_WG, pregrasp(X_WG), pick.opening_for(X_WG, X))
                for X_WG, _ in offered[cloud]
            ]
            if cloud is beside:
                assert offered[cloud] and max(overlaps) <= NEIGHBOUR_OVERLAP
                assert refused
            target = split_at(robot, cloud, name, X)[0]
            assert all(
                between_fingers(target, X_WG, pick.opening_for(X_WG, X)) >= HELD_POINTS
                for X_WG, _ in offered[cloud]
            )
    assert offered[off] == []
    into_the_can = [
        label
        for X_WG, label in offered[alone]
        if gripper_overlap(others, X_WG, pregrasp(X_WG), 0.1) > NEIGHBOUR_OVERLAP
    ]
    assert into_the_can, "no grasp of the box alone would have gone into the can"
    assert len(offered[beside]) < len(offered[alone])


def test_a_well_seen_pick_holds_what_its_fingers_hold(robot):
    """WellSeenPick holds the target when the tracker says so, and when the tracker says the
    gripper holds nothing but the fingers stand more than HELD_WIDTH apart (the target where
    its estimate had not caught up); not when they closed on nothing, nor on another object
    the tracker knows. ClutterPick holds the target only when the tracker says so."""
    from manipulation.tasks.clutter import CloudLedger, WellSeenPick
    from manipulation.tasks.clutter.cloud import HELD_WIDTH

    name, other = "009_gelatin_box", "005_tomato_soup_can"
    pick, plain = WellSeenPick(robot, name, CloudLedger(robot)), ClutterPick(robot, name)
    cases = [
        (name, 0.07, True, True),
        (None, 0.05, True, False),
        (None, HELD_WIDTH / 2, False, False),
        (other, 0.05, False, False),
    ]
    for holding, width, well_seen_holds, plain_holds in cases:
        for behaviour in (pick, plain):
            behaviour.read = {"holding": holding, "wsg_width": width}.get
        assert pick.holds() is well_seen_holds, (holding, width)
        assert plain.holds() is plain_holds, (holding, width)


def test_the_pose_cloud_is_the_objects_surfaces_at_their_poses(robot):
    """pose_cloud: POSE_CLOUD_POINTS points per object, each on its model's surface where its
    pose puts it (within the object's box), and nothing for a name the robot does not know."""
    from manipulation.tasks.clutter import POSE_CLOUD_POINTS, pose_cloud

    poses = {n: RigidTransform(RollPitchYaw(rpy), p) for n, (rpy, p) in SETTLED_0.items()}
    p_W = pose_cloud(robot, {**poses, "not_an_object": RigidTransform()}).xyzs()
    assert p_W.shape == (3, POSE_CLOUD_POINTS * len(poses))
    for i, name in enumerate(sorted(poses)):
        p_O = (
            poses[name]
            .inverse()
            .multiply(p_W[:, i * POSE_CLOUD_POINTS : (i + 1) * POSE_CLOUD_POINTS].astype(float))
        )
        half = np.asarray(YCB_OBJECTS[robot.objects[name]]["dims"]) / 2
        inside = np.abs(p_O) <= half[:, None] + 0.004
        assert inside.all(), name
        # Spread over the whole object: the points span its longest side.
        assert np.ptp(p_O, axis=1).max() > 0.9 * half.max() * 2, name
    assert pose_cloud(robot, {}).size() == 0


def test_a_stir_on_poses_is_called_for_only_when_nothing_can_be_picked(robot):
    """pose_stir_called_for: not while an object is worth a try; once every object in bin1
    is blocked (a failure that planned nothing, which does not use up an attempt), yes,
    STIRS_PER_CLEAR times since the last cleared object (a cleared one starts the count
    again), and never for objects that used up their attempts; a running stir is called for
    until it ends."""
    from manipulation.tasks.clutter import (
        MAX_ATTEMPTS,
        STIRS_PER_CLEAR,
        Attempt,
        CloudLedger,
        ClutterLedger,
        pose_stir_called_for,
    )

    poses = {n: RigidTransform(RollPitchYaw(rpy), p) for n, (rpy, p) in SETTLED_0.items()}
    ledger, stirs = ClutterLedger(robot, robot.objects), CloudLedger(robot)
    called, why = pose_stir_called_for(ledger, stirs, poses)
    assert not called and why.startswith("worth a try"), why
    t = 0.0
    for name in robot.objects:  # each tried once, and nothing moved since: all blocked
        ledger.start(Attempt(name, t))
        ledger.finish("blocked", "", t + 0.1, poses)
        t += 1.0
    assert pose_stir_called_for(ledger, stirs, poses)[0]
    # A pick that planned nothing moved nothing: it does not count towards MAX_ATTEMPTS.
    assert all(ledger.failures(n) == 0 for n in robot.objects)
    for k in range(STIRS_PER_CLEAR):
        stirs.start(Attempt("", t, kind="stir"))
        assert pose_stir_called_for(ledger, stirs, poses) == (True, "a stir is running")
        stirs.finish("stirred", "", t + 5.0)
        t += 6.0
        called, why = pose_stir_called_for(ledger, stirs, poses)
        assert called == (k + 1 < STIRS_PER_CLEAR), why
    assert "since the last cleared object" in why
    # One object cleared: the others are worth a try again, and once they are blocked in
    # the new world, stirring may go on.
    cleared = "009_gelatin_box"
    ledger.start(Attempt(cleared, t))
    left = {**poses, cleared: RigidTransform([0.5, -0.1, 0.2])}  # in bin2
    ledger.finish("cleared", "", t + 1.0, left)
    assert pose_stir_called_for(ledger, stirs, left)[1].startswith("worth a try")
    for name in robot.objects:
        if name != cleared:
            ledger.start(Attempt(name, t))
            ledger.finish("blocked", "", t + 0.1, left)
    assert pose_stir_called_for(ledger, stirs, left)[0]
    # Every object left has used its attempts: a stir cannot help.
    for name in left:
        for _ in range(MAX_ATTEMPTS):
            ledger.start(Attempt(name, t))
            ledger.finish("grasp_missed", "", t + 0.1, left)
    assert pose_stir_called_for(ledger, stirs, left) == (
        False,
        "nothing in bin1 that a stir could help",
    )


def test_on_poses_the_tree_stirs_when_nothing_can_be_picked(robot):
    """Ground truth, a flat cracker box alone in bin1 (no grasp fits it): the tree tries it,
    then stirs (here the arm never moves, so each stir ends blocked) STIRS_PER_CLEAR times, and
    is done. Without `stir` it is done after the one attempt."""
    from manipulation.perception import make_point_cloud
    from manipulation.planning.behavior_tree import SUCCESS
    from manipulation.tasks.clutter import STIRS_PER_CLEAR, MakeClutterTree

    text = py_trees.display.unicode_tree(MakeClutterTree(robot))
    assert text.index("ChooseNext") < text.index("PoseStirCalledFor?") < text.index("StirBin1")
    assert "NothingToStir?" in text
    assert "StirBin1" not in py_trees.display.unicode_tree(MakeClutterTree(robot, stir=False))
    empty = make_point_cloud(np.zeros((3, 0)))
    poses = {"003_cracker_box": FLAT_CRACKER_BOX}
    for stir, stirs in ((True, STIRS_PER_CLEAR), (False, 0)):
        root = MakeClutterTree(robot, stir=stir)
        tree, simulator = _run_tree(robot, root, empty, 30.0, poses=poses)
        context = tree.GetMyContextFromRoot(simulator.get_context())
        assert int(tree.GetOutputPort("status").Eval(context)[0]) == SUCCESS
        assert [a.outcome for a in root.ledger.attempts] == ["no_grasp"]
        made = [] if root.ledger.cloud is None else root.ledger.cloud.stirs()
        assert len(made) == stirs, made
        assert all(s.outcome in ("stirred", "stir_failed") for s in made)


def test_a_tilted_object_is_held_across_the_part_between_the_fingers(robot):
    """RobotModel.in_hand: a sugar box tilted 60 degrees about the approach, between the
    fingers, is gripped across the band of it that lies between them (width_between), much
    narrower than its whole extent along the closing: held. The same fingers with the box
    beyond the fingertips, or closed well inside that band, hold nothing; upright, the rule is
    the box's width, as before."""
    from pydrake.math import RotationMatrix

    from manipulation.planning.geometry import width_between
    from manipulation.planning.world import FINGER_GAP

    sugar = "004_sugar_box"
    X_WG = RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [-0.15, -0.6, 0.3])
    between = (GRIPPER.palm_face_y, GRIPPER.fingertip_y)
    middle = (between[0] + between[1]) / 2
    X_GO = RigidTransform(RotationMatrix.MakeYRotation(np.radians(60)), [0.0, middle, 0.0])
    X_WO = X_WG @ X_GO
    whole = object_extent(sugar, X_WO.rotation(), X_WG.rotation().col(0))
    part = width_between(sugar, X_GO, between, GRIPPER.finger_half_z)
    assert part < whole - FINGER_GAP - 0.005, (part, whole)
    assert robot.in_hand(sugar, X_WO, X_WG, part - 0.003) == (True, True)
    assert robot.in_hand(sugar, X_WO, X_WG, part - FINGER_GAP - 0.003) == (False, False)
    beyond = X_WG @ RigidTransform(X_GO.rotation(), [0.0, GRIPPER.fingertip_y + 0.1, 0.0])
    assert robot.in_hand(sugar, beyond, X_WG, part - 0.003) == (False, False)
    upright = X_WG @ RigidTransform([0.0, middle, 0.0])
    width = object_extent(sugar, upright.rotation(), X_WG.rotation().col(0))
    assert robot.in_hand(sugar, upright, X_WG, width - 0.002) == (True, True)
    assert robot.in_hand(sugar, upright, X_WG, width - FINGER_GAP - 0.002)[0] is False


def test_recover_lifts_as_high_as_the_arm_reaches(robot):
    """Recover, holding something with the gripper low and far out over bin1, where the arm
    cannot take it up to RECOVER_HEIGHT over the rims with its orientation: it lifts straight
    up by the highest of RECOVER_LOWER_LIFTS that it can instead (the next plan then starts
    clear of the pile), rather than leaving the gripper where it is."""
    from pydrake.math import RotationMatrix

    from manipulation.tasks.clutter import ClutterLedger
    from manipulation.tasks.clutter.behaviors import (
        RECOVER_HEIGHT,
        RECOVER_LOWER_LIFTS,
        Recover,
    )

    X_WG = RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [-0.1, -0.75, 0.25])
    low = robot.solve_ik(X_WG, robot.q_home, min_distance=None)
    assert low.success, low.message
    ledger = ClutterLedger(robot, robot.objects)
    board = _board_for_one_tick(robot, "test_recover_lifts", {})
    board.q, board.holding = low.q, "009_gelatin_box"
    recover = Recover(robot, ledger)
    recover.tick_once()
    assert recover.stage is not None and recover.stage.name == "lift"
    plan = recover.stage.plan
    z_end = robot.X_WG(plan.q(plan.duration())).translation()[2]
    rise = z_end - X_WG.translation()[2]
    assert z_end < recover.rim_z + RECOVER_HEIGHT - 0.01  # out of reach, not taken
    assert any(abs(rise - h) < 2e-3 for h in RECOVER_LOWER_LIFTS), rise
