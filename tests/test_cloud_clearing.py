"""Clutter clearing from the point cloud alone (perception "cloud"): the BehaviorTree's
point-cloud input, the ledger's view of bin1, the tree's stopping rule, and a real run on the
simulated station with its cameras."""

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status
from pydrake.common.value import Value
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from manipulation.integration.modules import CheckModulePorts
from manipulation.perception import make_point_cloud
from manipulation.perception.grasp_selection import bin_grasp_candidates
from manipulation.planning.behavior_tree import CLOUD_KEY, BehaviorTree
from manipulation.planning.behaviors import RobotModel
from manipulation.station import GRIPPER
from manipulation.tasks import benchmark
from manipulation.tasks.clutter import (
    EMPTY_POINTS,
    FAILURE_CAUSES,
    MAX_FAILURES_IN_A_ROW,
    MAX_STIRS,
    OUTSIDE_REACH,
    STIR_AFTER_FAILURES,
    STIR_DEPTH,
    STIR_PRESS,
    STIR_RUN_UP,
    STIR_WALL_MARGIN,
    Attempt,
    Bin1LooksEmpty,
    CloudLedger,
    CloudPick,
    MakeCloudClearingTree,
    ReadBin1Cloud,
    StirCalledFor,
    clutter_scenario,
    run_clutter_clearing,
    stir_strokes,
)
from manipulation.tasks.clutter import cloud as cloud_actions

CLOUD_RUN_TIME = 14.0  # s: the settle, one look and most of a first pick


@pytest.fixture(scope="module")
def robot():
    return RobotModel(clutter_scenario(0))


class _CountPoints(py_trees.behaviour.Behaviour):
    def __init__(self):
        super().__init__("CountPoints")
        self.blackboard = self.attach_blackboard_client(name=self.name)
        self.blackboard.register_key(CLOUD_KEY, access=Access.READ)
        self.counts = []

    def update(self):
        self.counts.append(self.blackboard.get(CLOUD_KEY)().size())
        return Status.RUNNING


def _tree_diagram(tree, cloud):
    builder = DiagramBuilder()
    builder.AddSystem(tree)
    for name, size in (
        ("iiwa_position", 7),
        ("iiwa_velocity", 7),
        ("iiwa_torque_external", 7),
        ("wsg_state", 2),
        ("wsg_force", 1),
    ):
        source = builder.AddSystem(ConstantVectorSource(np.zeros(size)))
        builder.Connect(source.get_output_port(), tree.GetInputPort(name))
    poses = builder.AddSystem(ConstantValueSource(Value({})))
    builder.Connect(poses.get_output_port(), tree.GetInputPort("pose_bundle"))
    if cloud is not None:
        source = builder.AddSystem(ConstantValueSource(Value(cloud)))
        builder.Connect(source.get_output_port(), tree.GetInputPort("point_cloud"))
    return builder.Build()


def test_the_behavior_tree_reads_the_point_cloud_when_an_action_asks():
    counter = _CountPoints()
    tree = BehaviorTree(counter, [], tick_period=0.1, point_cloud=True)
    assert tree.HasInputPort("point_cloud")
    CheckModulePorts("behavior_tree", tree)  # the contract knows the port
    cloud = make_point_cloud(np.random.default_rng(0).uniform(size=(3, 25)))
    simulator = Simulator(_tree_diagram(tree, cloud))
    simulator.AdvanceTo(0.25)
    assert counter.counts == [25, 25, 25]
    # Without the option the port is not there (and the tree reads no cloud).
    assert not BehaviorTree(_CountPoints(), [], point_cloud=False).HasInputPort("point_cloud")


def test_reading_the_cloud_without_the_port_is_a_clear_failure(robot):
    ledger = CloudLedger(robot)
    read = ReadBin1Cloud(ledger)
    tree = BehaviorTree(read, [], tick_period=0.1, robot_model=robot)
    Simulator(_tree_diagram(tree, None)).AdvanceTo(0.05)
    assert read.status == Status.FAILURE
    assert "point_cloud=True" in read.feedback_message


def test_the_ledger_keeps_what_lies_in_bin1_and_its_walls_apart(robot):
    ledger = CloudLedger(robot)
    b = ledger.source
    inside = b.X_WS.multiply(np.array([[0.0, 0.0, 0.05], [0.05, -0.05, 0.1]]).T)
    inside[2] = b.floor_z + np.array([0.05, 0.1])
    # A point on the front wall's top, one on the floor, one far above the rim (the arm).
    wall = np.array([[-0.145, -0.41, b.rim_z - 0.01]]).T
    floor = np.array([[-0.145, -0.63, b.floor_z - 0.002]]).T
    arm = np.array([[-0.145, -0.63, b.rim_z + 0.3]]).T
    pile, walls = ledger.crop(make_point_cloud(np.hstack([inside, wall, floor, arm])))
    assert pile.shape[1] == 2 and np.allclose(np.sort(pile[2]), np.sort(inside[2]), atol=0.003)
    assert walls.shape[1] == 2
    ledger.look(make_point_cloud(inside), 1.0)
    assert ledger.bin1_normals.shape == (3, 2) and ledger.last_look == 1.0


def test_bin1_looks_empty_after_a_fresh_look_or_too_many_failures(robot):
    ledger = CloudLedger(robot)
    empty = Bin1LooksEmpty(ledger)
    assert empty.check()[0] is False  # never looked
    ledger.look(make_point_cloud(np.zeros((3, 0))), 3.0)
    assert empty.check() == (True, "0 points in bin1")
    ledger.start(Attempt("", 4.0))
    assert empty.check()[0] is False  # an attempt is running
    ledger.finish("slipped", "slipped out", 9.0)
    assert empty.check()[0] is False  # not looked since
    for k in range(MAX_FAILURES_IN_A_ROW - 1):
        ledger.start(Attempt("", 10.0 + k))
        ledger.finish("grasp_missed", "", 10.5 + k)
    ok, why = empty.check()
    assert ok and "in a row" in why
    assert EMPTY_POINTS > 0


def test_the_cloud_tree_has_its_parts(robot):
    root = MakeCloudClearingTree(robot)
    names = [b.name for b in root.iterate()]
    for name in (
        "WaitUntil(3 s)",
        "Bin1LooksEmpty?",
        "Recover",
        "LookAtBin1",
        "ReadBin1Cloud",
        "Bin1HasPoints?",
        "RecordCloudAttempt",
        "CloudPick",
        "DropInBin2",
        "StirCalledFor?",
        "RecordStir",
        "StirBin1",
        "MoveHome",
    ):
        assert name in names, names
    assert isinstance(root.ledger, CloudLedger)


def test_clearing_from_the_cloud_picks_on_the_simulated_station_and_repeats_exactly():
    """The real thing: cameras, the merged cloud, grasps chosen from it, planned and run on the
    simulated station. The run is seeded: twice, the same numbers."""
    first = benchmark.run_one(0, "cloud", max_time=CLOUD_RUN_TIME)
    again = benchmark.run_one(0, "cloud", max_time=CLOUD_RUN_TIME)
    print(f"\ncloud, seed 0, {CLOUD_RUN_TIME:.0f} s: {first}")
    assert first["error"] is None, first["error"]
    assert benchmark.deterministic(first) == benchmark.deterministic(again)
    attempts = first["attempts"]
    assert attempts and attempts[0]["t_start"] >= 3.0  # after the objects settled
    chose = [a for a in attempts if a["grasp"]]
    assert chose and chose[0]["grasp"].startswith("cloud grasp at")
    assert first["perception"] == "cloud" and first["pose_errors"] is None
    assert set(first["uncleared"].values()) | set(first["failures"]) <= set(FAILURE_CAUSES) | {
        "knocked_out"
    }
    # Every outcome recorded is a cause (FailureCause's values) or a success.
    assert {a["outcome"] for a in attempts if a["t_end"] is not None} <= set(FAILURE_CAUSES) | {
        "cleared",
        "stirred",
        "stir_failed",
    }


def test_the_benchmark_puts_an_earlier_sweep_beside_its_own(tmp_path, capsys):
    """--include adds an earlier sweep's runs (here its own, relabelled as ground truth: the
    tables, not the runs, are tested) for the variants this sweep does not run."""
    import json

    first = tmp_path / "first"
    argv = ["--seeds", "0", "--perception", "cloud", "--max-time", "1", "--no-progress"]
    assert benchmark.main(argv + ["--out", str(first)]) == 0
    data = json.loads((first / "results.json").read_text())
    # Each run was kept as it ended, as it is in results.json.
    kept = [json.loads(line) for line in (first / benchmark.RUNS_FILE).read_text().splitlines()]
    assert kept == data["runs"]
    data["runs"] = [dict(r, perception="ground_truth") for r in data["runs"]]
    earlier = tmp_path / "earlier.json"
    earlier.write_text(json.dumps(data))
    both = tmp_path / "both"
    assert benchmark.main(argv + ["--out", str(both), "--include", str(earlier)]) == 0
    text = (both / "results.md").read_text()
    assert "## Ground truth and cloud grasps, side by side" in text
    assert f"- included: {earlier}" in text
    runs = json.loads((both / "results.json").read_text())["runs"]
    assert [(r["perception"], r.get("included_from")) for r in runs] == [
        ("ground_truth", str(earlier)),
        ("cloud", None),
    ]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        benchmark.main(argv + ["--out", str(both), "--include", str(tmp_path / "nothing.json")])
    assert "cannot read it" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text(json.dumps({"runs": [{"seed": 0}]}))
    with pytest.raises(SystemExit):
        benchmark.main(argv + ["--out", str(both), "--include", str(tmp_path / "bad.json")])
    assert "not a benchmark's results.json" in capsys.readouterr().err


def test_the_runs_of_a_stopped_sweep_can_be_included(tmp_path):
    """A runs.jsonl whose last line the stop cut short gives the runs before it; a bad line
    before the last is an error that names it."""
    import json

    runs = [{"seed": s, "perception": "cloud", "cleared": s} for s in (3, 4)]
    path = tmp_path / benchmark.RUNS_FILE
    path.write_text("".join(json.dumps(r) + "\n" for r in runs) + '{"seed": 5, "perc')
    got, command, loaded = benchmark.load_runs(path)
    assert got == path and loaded == runs and benchmark.RUNS_FILE in command
    merged = benchmark.merge_runs(
        [{"seed": 4, "perception": "cloud", "cleared": 9}], [(got, command, loaded)]
    )
    assert [(r["seed"], r["cleared"]) for r in merged] == [(3, 3), (4, 9)]
    path.write_text('{"seed": 3\n' + json.dumps(runs[1]) + "\n")
    with pytest.raises(benchmark.BenchmarkError, match="line 1 is not JSON"):
        benchmark.load_runs(path)


def test_a_simulation_that_blows_up_ends_the_run_with_what_it_had(monkeypatch):
    """A contact blow-up (Drake stops on a non-finite pose) ends the run there: the objects
    left are 'simulation_failed', the poses are the last good ones, and nothing is raised."""
    from manipulation.tasks.clutter import runner

    class Blowing(runner.Simulator):
        def AdvanceTo(self, t):
            if t > 3.45:
                raise RuntimeError(
                    "SceneGraph encountered a non-finite value (e.g., NaN or "
                    "infinity) on a pose input port.\nmore"
                )
            return super().AdvanceTo(t)

    monkeypatch.setattr(runner, "Simulator", Blowing)
    r = run_clutter_clearing(0, perception="cloud", max_time=10.0)
    assert not r.finished and r.task_time == pytest.approx(3.4)
    assert set(r.uncleared.values()) == {"simulation_failed"}
    assert "the simulation failed after t = 3.4 s (SceneGraph encountered" in r.message
    assert all(loc == "bin1" for loc in r.locations.values())
    running = [a for a in r.attempts if a.t_end == pytest.approx(3.4)]
    assert all(a.outcome == "simulation_failed" for a in running)


def test_the_cloud_reader_holds_no_context_after_its_tick():
    """Kept past its tick, the reader would hold a Context that dies with its Simulator (and
    pybind11 may hand that dead object out again for a new one): it refuses instead."""
    counter = _CountPoints()
    tree = BehaviorTree(counter, [], tick_period=0.1, point_cloud=True)
    cloud = make_point_cloud(np.zeros((3, 4)))
    Simulator(_tree_diagram(tree, cloud)).AdvanceTo(0.05)
    assert counter.counts == [4]
    reader = py_trees.blackboard.Blackboard.get("/" + CLOUD_KEY)
    with pytest.raises(RuntimeError, match="only during a tick"):
        reader()


def _pile_at_one_end(source, top=0.1):
    """Points (in W) of a mound in bin1's -x half (its frame S), `top` high in its middle."""
    xs = np.arange(-source.half_x + 0.02, 0.0, 0.01)
    ys = np.arange(-source.half_y + 0.02, source.half_y - 0.02, 0.01)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    middle = np.array([-0.5 * source.half_x, 0.0])
    r = np.hypot(gx - middle[0], gy - middle[1])
    keep = r < 0.09
    p_W = source.X_WS.multiply(np.vstack([gx[keep], gy[keep], np.zeros(keep.sum())]))
    p_W[2] = source.floor_z + top * (1.0 - r[keep] / 0.12)
    return p_W


def test_a_stir_pushes_the_top_of_the_pile_towards_the_empty_part_of_the_bin(robot):
    source = CloudLedger(robot).source
    p_W = _pile_at_one_end(source)
    strokes = stir_strokes(p_W, source)
    assert strokes
    first = strokes[0]
    X_SW = source.X_WS.inverse()
    top = p_W[:, np.argmax(p_W[2])]
    assert np.allclose(first.target, top)
    # At STIR_DEPTH below the top, level, from the pile's side towards the empty +x end.
    assert first.start[2] == pytest.approx(top[2] - STIR_DEPTH)
    assert first.end[2] == pytest.approx(first.start[2])
    u_S = X_SW.rotation().multiply(first.direction)
    assert u_S[0] > 0.9
    for p in (first.start, first.end):
        p_S = X_SW.multiply(p)
        assert abs(p_S[0]) <= source.half_x - STIR_WALL_MARGIN + 1e-9
        assert abs(p_S[1]) <= source.half_y - STIR_WALL_MARGIN + 1e-9
    assert np.linalg.norm(first.end - first.start) > STIR_RUN_UP


def test_a_stir_does_not_come_down_on_what_stands_at_its_start(robot):
    source = CloudLedger(robot).source
    p_W = _pile_at_one_end(source)
    first = stir_strokes(p_W, source)[0]
    # A column where the fingers would come down: that stroke is gone, others are turned.
    column = np.array([first.start]).T + np.array(
        [[0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.03, 0.06, 0.09]]
    )
    strokes = stir_strokes(np.hstack([p_W, column]), source)
    # (A stroke that starts on its own target presses on it and rolls it from a wall.)
    assert strokes and all(
        np.linalg.norm(s.start[:2] - first.start[:2]) > 0.01
        for s in strokes
        if not np.allclose(s.start[:2], s.target[:2])
    )
    assert stir_strokes(np.zeros((3, 0)), source) == []
    with pytest.raises(ValueError, match="3 x N"):
        stir_strokes(np.zeros((2, 5)), source)


def test_a_top_against_a_wall_is_rolled_away_from_it(robot):
    source = CloudLedger(robot).source
    X_SW = source.X_WS.inverse()
    # A can lying along the +x wall (in S), 66 mm across.
    ys = np.arange(-0.05, 0.05, 0.005)
    xs = source.half_x - 0.035 + np.arange(-0.03, 0.031, 0.005)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    p_W = source.X_WS.multiply(np.vstack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]))
    p_W[2] = (
        source.floor_z + 0.033 + np.sqrt(np.clip(0.033**2 - (gx.ravel() - xs[6]) ** 2, 0.0, None))
    )
    first = stir_strokes(p_W, source)[0]
    assert np.allclose(first.start[:2], first.target[:2], atol=1e-9)
    assert first.start[2] == pytest.approx(first.target[2] - STIR_PRESS)
    assert X_SW.rotation().multiply(first.direction)[0] < -0.99  # away from the +x wall


def test_a_stir_is_called_for_after_no_grasp_or_repeated_failures_and_not_twice(robot):
    ledger = CloudLedger(robot)
    called = StirCalledFor(ledger)
    assert called.check()[0] is False  # nothing tried yet
    ledger.start(Attempt("", 4.0))
    ledger.finish("no_grasp", "no grasp fits", 4.0)
    assert called.check()[0] is True
    ledger.start(Attempt("", 5.0, kind="stir"))
    ledger.finish("stirred", "", 12.0)
    assert called.check()[0] is False  # stirred since
    assert ledger.failures_in_a_row() == 1 and len(ledger.picks()) == 1
    for k in range(STIR_AFTER_FAILURES - 1):
        ledger.start(Attempt("", 13.0 + k))
        ledger.finish("slipped", "slipped out", 13.5 + k)
        assert called.check()[0] is (k == STIR_AFTER_FAILURES - 2)
    ledger.start(Attempt("", 20.0))
    ledger.finish("cleared", "", 30.0)
    assert called.check()[0] is False
    for k in range(MAX_STIRS):
        ledger.start(Attempt("", 31.0 + k))
        ledger.finish("no_grasp", "no grasp fits", 31.0 + k)
        ledger.start(Attempt("", 31.5 + k, kind="stir"))
        ledger.finish("stir_failed", "no stir stroke", 31.5 + k)
    ledger.start(Attempt("", 40.0))
    ledger.finish("no_grasp", "no grasp fits", 40.0)
    assert called.check() == (False, f"{MAX_STIRS} stirs made")


def test_an_arm_that_falls_behind_its_plan_is_blocked_and_one_that_lags_is_not():
    """Caught at BLOCKED_ERROR, before the runner's 0.1 rad limit on a plan's start: the next
    plan, from where the arm is, is still taken."""
    from manipulation.planning.behaviors import Stage
    from manipulation.planning.plan_data import MakeJointSpacePlan
    from manipulation.tasks.clutter.cloud import BLOCKED_ERROR, arm_blocked

    assert BLOCKED_ERROR < 0.1
    q0 = np.zeros(7)
    q1 = q0.copy()
    q1[1] = 0.6
    plan = MakeJointSpacePlan([q0, q1], [0.0, 2.0], "linear")  # 0.3 rad/s
    stage = Stage("push", plan, t_issued=10.0)

    class Arm:
        def __init__(self, t, q):
            self.t, self.at = t, q

        def read(self, key):
            assert key == "time"
            return self.t

        def q(self):
            return self.at

    assert not arm_blocked(Arm(11.0, plan.q(1.0)), stage)  # on the plan
    assert not arm_blocked(Arm(11.0, plan.q(0.8)), stage)  # a tick or two behind
    assert arm_blocked(Arm(11.0, plan.q(0.4)), stage)  # 0.18 rad behind
    # A tip presses on the box it stands up: the arm lags further and is not blocked.
    from manipulation.tasks.clutter import TIP_BLOCKED_ERROR

    assert not arm_blocked(Arm(11.0, plan.q(0.4)), stage, TIP_BLOCKED_ERROR)
    assert arm_blocked(Arm(12.5, plan.q(1.7)), stage)  # stopped short of its end
    assert not arm_blocked(Arm(12.5, q1), stage)  # there


def test_closing_on_cloud_squeeze_grips_with_the_force_limit_and_closing_on_zero_does_not():
    """Drake's WSG controller pushes with its gain times the distance to the command, capped by
    the force limit. Closed on 0, it hardly squeezes once the fingers get there (nor does it
    squeeze an object a few centimetres wide much); closed on CLOUD_SQUEEZE, it squeezes with
    the whole limit, CLOUD_FORCE_LIMIT (the WSG 50's rated 80 N, which the finger model's effort
    limit lets through), and the cloud run's gripper has that limit."""
    from manipulation.integration.cloud_diagram import (
        CLOUD_FORCE_LIMIT,
        BuildCloudClearingDiagram,
    )
    from manipulation.integration.wiring import WSG_FORCE_LIMIT
    from manipulation.station import MakeManipulationStation, iiwa_initial_position
    from manipulation.tasks.clutter.cloud import CLOUD_SQUEEZE

    def closed_on(command, limit):
        scenario = clutter_scenario(0, cameras=None)
        station = MakeManipulationStation(scenario)
        builder = DiagramBuilder()
        builder.AddSystem(station)
        for name, value in (
            ("iiwa_position", iiwa_initial_position(scenario)),
            ("iiwa_feedforward_torque", np.zeros(7)),
            ("wsg_position", [command]),
            ("wsg_force_limit", [limit]),
        ):
            builder.Connect(
                builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
                station.GetInputPort(name),
            )
        simulator = Simulator(builder.Build())
        simulator.AdvanceTo(1.0)
        context = station.GetMyContextFromRoot(simulator.get_context())
        return (
            station.GetOutputPort("wsg_state_measured").Eval(context)[0],
            abs(station.GetOutputPort("wsg_force_measured").Eval(context)[0]),
        )

    assert CLOUD_FORCE_LIMIT == 80.0 and WSG_FORCE_LIMIT == 40.0
    width, weak = closed_on(0.0, CLOUD_FORCE_LIMIT)
    print(f"\nclosed on 0: {1000 * width:.1f} mm, {weak:.1f} N")
    assert width < 0.002 and weak < 0.1 * CLOUD_FORCE_LIMIT
    for limit in (WSG_FORCE_LIMIT, CLOUD_FORCE_LIMIT):
        width, full = closed_on(CLOUD_SQUEEZE, limit)
        print(
            f"closed on {CLOUD_SQUEEZE} m, limit {limit:.0f} N: {1000 * width:.1f} mm, {full:.1f} N"
        )
        assert width < 0.002 and full == pytest.approx(limit, rel=0.05)

    built = BuildCloudClearingDiagram(
        clutter_scenario(0, cameras=None), lambda robot_model: py_trees.behaviours.Running()
    )
    source = next(s for s in built.diagram.GetSystems() if s.get_name() == "wsg_force_limit")
    assert source.get_output_port().Eval(source.CreateDefaultContext())[0] == CLOUD_FORCE_LIMIT


def test_a_grasp_whose_arm_is_blocked_on_the_way_is_avoided_next(robot, monkeypatch):
    """Blocked in the approach as well as in the insert: the planning world does not hold
    what the arm ran into, so the next plan to the same place would meet it again."""
    from manipulation.planning.behaviors import Stage
    from manipulation.planning.plan_data import MakeJointSpacePlan

    monkeypatch.setattr(cloud_actions, "arm_blocked", lambda action, stage: True)
    plan = MakeJointSpacePlan([np.zeros(7), np.ones(7)], [0.0, 2.0], "linear")
    for name in ("approach", "insert"):
        ledger = CloudLedger(robot)
        pick = CloudPick(robot, ledger)
        center = np.array([0.1, -0.6, 0.2])
        pick.chosen = ("a grasp", None, center)
        assert pick.during(Stage(name, plan, t_issued=0.0)) == Status.FAILURE
        assert "blocked" in pick.feedback_message
        assert len(ledger.avoid) == 1 and np.array_equal(ledger.avoid[0], center)
        assert len(ledger.no_go) == 1 and np.array_equal(ledger.no_go[0], center)
        assert ledger.near_no_go(center + [0.02, 0.0, 0.1])
        assert not ledger.near_no_go(center + [0.04, 0.0, 0.0])


def test_what_lies_over_bin1s_rim_stops_the_fingers_but_is_not_grasped(robot):
    """A box dropped across bin1's corner, most of it outside: the crop keeps the part over the
    bin as pile, and the rest (on or above the rim, within OUTSIDE_REACH) as what the gripper
    must not touch, so no grasp closes on the sliver by the wall with a finger coming down on
    the unseen rest. Things outside below the rim, or farther out, are neither."""
    ledger = CloudLedger(robot)
    b = ledger.source
    # bin1's inside reaches x = 0.12 and y = -0.435 at this corner; the box, 6 cm thick, lies
    # from inside it to 15 cm outside, its top and its inner end seen.
    xs, ys = np.meshgrid(np.arange(0.06, 0.2701, 0.005), np.arange(-0.55, -0.3799, 0.005))
    top = np.vstack([xs.ravel(), ys.ravel(), np.full(xs.size, b.rim_z + 0.06)])
    zs, ys = np.meshgrid(
        np.arange(b.rim_z, b.rim_z + 0.06, 0.005), np.arange(-0.55, -0.3799, 0.005)
    )
    end = np.vstack([np.full(zs.size, 0.06), ys.ravel(), zs.ravel()])
    low = np.array([[0.2, -0.6, b.floor_z + 0.05]]).T  # outside, below the rim
    far = np.array([[0.12 + OUTSIDE_REACH + 0.03, -0.45, b.rim_z + 0.04]]).T
    pile, walls = ledger.crop(make_point_cloud(np.hstack([top, end, low, far])))
    assert pile.shape[1] > 0 and pile[0].max() < 0.12 + 0.031
    assert walls[0].max() > 0.25 and walls[0].max() < 0.12 + OUTSIDE_REACH
    assert walls[2].min() > b.rim_z - 0.021
    kept = bin_grasp_candidates(pile, floor_z=b.floor_z, obstacles_W=walls, base_xy=ledger.base_xy)
    unseen = bin_grasp_candidates(
        pile,
        floor_z=b.floor_z,
        obstacles_W=walls[:, walls[0] < 0.12 + 0.031],
        base_xy=ledger.base_xy,
    )
    # Without the outside part, grasps close on the sliver by (and over) the rim; with it,
    # every grasp keeps 4 cm from the crop's edge there (x = 0.15, y = -0.405).
    assert any(g.center[0] > 0.12 or g.center[1] > -0.435 for g in unseen)
    assert kept and all(g.center[0] < 0.11 and g.center[1] < -0.445 for g in kept)


def test_a_look_with_the_arm_over_bin1_leaves_the_robot_out_of_the_pile(robot):
    """When the arm cannot go home, the look is taken from where it is: the points the cameras
    see of the gripper are the robot's, not the pile's (a grasp of the fingers holds nothing).
    From home nothing is left out."""
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    ledger = CloudLedger(robot)
    b = ledger.source
    p_tip = np.array([-0.05, -0.6, b.rim_z + 0.1])  # the fingertips, over bin1
    R_WG = RotationMatrix(RollPitchYaw(-np.pi / 2, 0.0, 0.0))  # y, the approach, down
    assert np.allclose(R_WG.col(1), [0, 0, -1])
    robot.set_world(robot.q_home, 0.05, {})
    reached = robot.solve_ik(
        RigidTransform(R_WG, p_tip - R_WG.col(1) * GRIPPER.fingertip_y),
        robot.q_home,
        min_distance=None,
    )
    assert reached.success, reached.message
    X_WG = robot.X_WG(reached.q)
    # The fingers' outer faces, 5 cm apart inside, around the tip; the pile on bin1's floor.
    fingers = np.array(
        [
            X_WG.multiply([sx * 0.034, GRIPPER.fingertip_y - dy, 0.0])
            for sx in (-1, 1)
            for dy in (0.005, 0.02, 0.04)
        ]
    ).T
    xs, ys = np.meshgrid(np.arange(-0.2, -0.1, 0.01), np.arange(-0.7, -0.6, 0.01))
    pile = np.vstack([xs.ravel(), ys.ravel(), np.full(xs.size, b.floor_z + 0.05)])
    cloud = make_point_cloud(np.hstack([pile, fingers]))
    ledger.look(cloud, 1.0)
    assert ledger.bin1_points[2].max() > b.rim_z + 0.05  # the fingers, taken for the pile
    ledger.look(cloud, 2.0, q=reached.q, wsg_width=0.05)
    assert ledger.bin1_points.shape[1] == pile.shape[1]
    assert ledger.bin1_points[2].max() < b.floor_z + 0.051
    ledger.look(cloud, 3.0, q=robot.q_home, wsg_width=0.05)
    assert ledger.bin1_points[2].max() > b.rim_z + 0.05  # from home the arm is elsewhere


def test_a_stir_along_bin1s_far_wall_is_planned_with_the_fingers_closed_and_leaned(robot):
    """A stroke 4.5 cm from bin1's wall, in its corner farthest from the robot: straight down
    the arm does not reach it, and planned with the fingers open (as they are after Recover)
    an open finger goes into the wall. The stir pushes with them closed, leaned away from the
    robot, and that plan is found."""
    from manipulation.planning.behaviors import MOTION
    from manipulation.tasks.clutter import STIR_TILTS_DEG, StirBin1, StirStroke

    robot.park_objects()
    ledger = CloudLedger(robot)
    b = ledger.source
    x = -0.41 + 0.045  # bin1's inside starts at x = -0.41
    z = b.floor_z + 0.05
    stroke = StirStroke(
        np.array([x, -0.55, z]), np.array([x, -0.69, z]), np.array([x, -0.62, z + 0.03])
    )
    stir = StirBin1(robot, ledger)
    stir.q = lambda: robot.q_home  # what the blackboard would say
    turns = np.radians([0.0, 90.0, 180.0, 270.0])
    robot.set_world(robot.q_home, MOTION.wsg_open, {})
    assert all(
        isinstance(stir._plan(robot.q_home, stroke, turn, np.radians(tilt)), str)
        for tilt in STIR_TILTS_DEG
        for turn in turns
    )
    robot.set_fingers(0.0)
    assert all(isinstance(stir._plan(robot.q_home, stroke, turn), str) for turn in turns)
    robot.set_world(robot.q_home, MOTION.wsg_open, {})
    found = stir.plan_stroke(robot.q_home, [stroke])
    assert not isinstance(found, str), found
    chosen, plans = found
    assert chosen is stroke and list(plans) == ["approach", "descend", "push", "rise"]
    X_WG = robot.X_WG(plans["push"].q(plans["push"].duration()))
    assert X_WG.rotation().col(1)[2] > -np.cos(np.radians(10.0))  # leaned
    # The push carries the gripper along the stroke.
    assert (
        np.linalg.norm(
            robot.X_WG(plans["push"].q(0.0)).translation()
            - X_WG.translation()
            - (stroke.start - stroke.end)
        )
        < 0.01
    )


def test_the_carry_to_bin2_goes_straight_over_at_carry_speed(robot):
    """From where a lift out of bin1 ends, DropInBin2 plans the line over to bin2's middle (the
    fingertips CARRY_HEIGHT above the rims, pointing down) at CARRY_SPEED: above the rims
    nothing is near, and the carry takes a third of the time it took at the pile's line speed
    (MOTION.line_speed). The joints stay within MOTION.velocity_margin of their limits."""
    from pydrake.math import RigidTransform, RotationMatrix

    from manipulation.planning.behaviors import MOTION
    from manipulation.tasks.clutter import CARRY_HEIGHT, CARRY_SPEED, DropInBin2

    robot.park_objects()
    ledger = CloudLedger(robot)
    drop = DropInBin2(robot, ledger)

    def tip(q):
        X = robot.X_WG(q)
        return X.translation() + X.rotation().col(1) * GRIPPER.fingertip_y

    # Over bin1's middle, 8 cm above the rims, pointing down.
    R = RotationMatrix(np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]))
    p_tip = ledger.source.X_WS.translation().copy()
    p_tip[2] = drop.rim_z + 0.08
    lifted = robot.solve_ik(RigidTransform(R, p_tip - R.col(1) * GRIPPER.fingertip_y), robot.q_home)
    assert lifted.success, lifted.message
    robot.set_world(lifted.q, 0.05, {})
    plan, why = drop.plan_carry(lifted.q)
    assert plan is not None and why == "", why

    T = plan.duration()
    tips = np.array([tip(plan.q(t)) for t in np.linspace(0.0, T, 40)])
    goal = drop.target.X_WS.translation()
    assert np.allclose(tips[0], p_tip, atol=1e-3)
    assert np.allclose(tips[-1], [goal[0], goal[1], drop.rim_z + CARRY_HEIGHT], atol=5e-3)
    length = np.linalg.norm(tips[-1] - tips[0])
    along = (tips[-1] - tips[0]) / length
    off = tips - tips[0] - np.outer((tips - tips[0]) @ along, along)
    assert np.max(np.linalg.norm(off, axis=1)) < 0.005  # a straight line
    print(
        f"\ncarry of {length:.2f} m in {T:.1f} s "
        f"(at MOTION.line_speed: {length / MOTION.line_speed:.1f} s)"
    )
    assert length / CARRY_SPEED - 1e-6 <= T < length / MOTION.line_speed / 3
    qdot = plan.q_traj.derivative(1).vector_values(np.linspace(0.0, T, 200))
    assert np.all(np.abs(qdot) <= MOTION.velocity_margin * robot.v_upper[:, None] + 1e-9)


def _corner_box_top(source):
    """Points (in W) of the top of a box lying flat (87 x 170 mm, 39 mm high) along bin1's
    back wall (-x in S; the front one, +x, is sloped), 1.5 cm from its +y wall, a little
    higher in that corner."""
    xs = np.arange(-source.half_x + 0.003, -source.half_x + 0.09, 0.005)
    ys = np.arange(source.half_y - 0.185, source.half_y - 0.014, 0.005)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    p_W = source.X_WS.multiply(np.vstack([gx.ravel(), gy.ravel(), np.zeros(gx.size)]))
    p_W[2] = (
        source.floor_z
        + 0.039
        + 0.002 * (gy.ravel() - ys[0]) / (ys[-1] - ys[0])
        + 0.001 * (xs[-1] - gx.ravel()) / (xs[-1] - xs[0])
    )
    return p_W


def test_a_top_in_a_corner_is_also_rolled_from_where_the_gripper_fits(robot):
    """A box in the corner of bin1's back wall and its side: pressed on where it is highest,
    the gripper's body (146 mm across the stroke) meets the side wall. The same roll away from
    the back wall is also offered pressed STIR_CORNER_ROOM from the side wall, where the box's
    top reaches, right after the first; a stroke there is planned."""
    from manipulation.tasks.clutter import STIR_CORNER_ROOM

    source = CloudLedger(robot).source
    X_SW = source.X_WS.inverse()
    p_W = _corner_box_top(source)
    strokes = stir_strokes(p_W, source)
    first, second = strokes[0], strokes[1]
    for stroke in (first, second):
        assert np.allclose(stroke.target, p_W[:, np.argmax(p_W[2])])
        assert X_SW.rotation().multiply(stroke.direction)[0] > 0.99  # from the back wall
        assert stroke.start[2] == pytest.approx(stroke.target[2] - STIR_PRESS)
    hy = source.half_y - STIR_WALL_MARGIN
    assert X_SW.multiply(first.start)[1] == pytest.approx(hy)
    assert X_SW.multiply(second.start)[1] == pytest.approx(source.half_y - STIR_CORNER_ROOM)
    # Not where the top does not reach: without its far half, only the corner's roll.
    near = X_SW.multiply(p_W)[1] > source.half_y - STIR_CORNER_ROOM + 0.03
    rolls = [s for s in stir_strokes(p_W[:, near], source) if np.allclose(s.target, first.target)]
    assert len(rolls) == 1 + sum(1 for s in strokes[2:] if np.allclose(s.target, first.target))
    # Pressed in the corner, no way of holding the gripper fits; farther out, one does.
    from manipulation.planning.behaviors import MOTION
    from manipulation.tasks.clutter import StirBin1

    robot.park_objects()
    stir = StirBin1(robot, CloudLedger(robot))
    stir.q = lambda: robot.q_home  # what the blackboard would say
    robot.set_world(robot.q_home, MOTION.wsg_open, {})
    assert isinstance(stir.plan_stroke(robot.q_home, [first]), str)
    found = stir.plan_stroke(robot.q_home, [second])
    assert not isinstance(found, str), found


def test_a_top_stirred_since_the_last_cleared_pick_is_stirred_after_the_others(robot):
    """Stirred again, the same top mostly stays put (a box too wide to grasp, a bottle the
    fingertips slide over): the strokes of other tops are tried first, until a pick clears
    something."""
    from manipulation.tasks.clutter import StirBin1

    ledger = CloudLedger(robot)
    ledger.bin1_points = _pile_at_one_end(ledger.source)
    strokes = stir_strokes(ledger.bin1_points, ledger.source)
    assert len({tuple(s.target) for s in strokes}) > 1
    stir = StirBin1(robot, ledger)
    stir.sync_world = lambda: None
    stir.q = lambda: robot.q_home
    tried = []

    def plan_stroke(q, offered):
        tried.append(offered)
        return offered[0], {"approach": None}

    stir.plan_stroke = plan_stroke
    stir.issue = lambda name, plan, wsg=None: Status.RUNNING
    assert stir.start() == Status.RUNNING

    def key(s):
        return tuple(np.concatenate([s.start, s.end]))

    assert [key(s) for s in tried[0]] == [key(s) for s in strokes]
    assert key(stir.chosen) == key(strokes[0])
    assert len(ledger.stirred) == 1 and ledger.stirred_before(strokes[0].target)
    again = [key(s) for s in strokes if ledger.stirred_before(s.target)]
    assert 0 < len(again) < len(strokes)
    assert stir.start() == Status.RUNNING
    assert [key(s) for s in tried[1]] == [key(s) for s in strokes if key(s) not in again] + again
    ledger.cleared()
    assert ledger.stirred == [] and ledger.avoid == [] and ledger.no_go == []


def test_no_grasp_is_tried_where_the_arm_was_blocked_until_a_pick_clears(robot, monkeypatch):
    """Centring may bring a grasp back to an avoided point (a slipped grasp's neighbour often
    holds), but not within NO_GO_RADIUS of where the arm was blocked on the way, or the
    fingers closed on nothing."""
    from manipulation.tasks.clutter import NO_GO_RADIUS

    class Grasp:
        def __init__(self, center):
            self.center, self.label = np.asarray(center, float), f"at {center}"
            self.X_WG = center

    blocked = np.array([0.0, -0.62, 0.14])
    offered = [
        Grasp(blocked + [0.5 * NO_GO_RADIUS, 0.0, 0.0]),
        Grasp(blocked + [2.0 * NO_GO_RADIUS, 0.0, 0.0]),
    ]
    monkeypatch.setattr(cloud_actions, "bin_grasp_candidates", lambda *a, **k: list(offered))
    ledger = CloudLedger(robot)
    ledger.bin1_points = np.zeros((3, 100))
    pick = CloudPick(robot, ledger)
    pick.sync_world = lambda: None
    pick.q = lambda: robot.q_home
    planned = []
    pick._plan = lambda q, X_WG: planned.append(X_WG) or "screen: not here"
    pick.start()
    assert [tuple(p) for p in planned] == [tuple(g.center) for g in offered]
    ledger.no_go.append(blocked)
    planned.clear()
    pick.start()
    assert [tuple(p) for p in planned] == [tuple(offered[1].center)]
    ledger.cleared()
    planned.clear()
    pick.start()
    assert len(planned) == 2
    # Closed on nothing: no grasp there either.
    from manipulation.planning.behaviors import Stage
    from manipulation.planning.plan_data import MakeJointSpacePlan

    pick.chosen = ("a grasp", None, blocked)
    pick.read = lambda key: 0.0  # the fingers closed all the way
    plan = MakeJointSpacePlan([np.zeros(7), np.zeros(7)], [0.0, 1.0], "linear")
    assert pick.next_stage(Stage("close", plan, t_issued=0.0)) == Status.FAILURE
    assert "nothing is held" in pick.feedback_message
    assert len(ledger.no_go) == 1 and np.array_equal(ledger.no_go[0], blocked)


def test_a_wide_flat_top_is_one_stir_target_and_what_lies_beside_it_is_the_next(robot):
    """A box too wide to grasp lying flat (207 x 158 mm, 66 mm high) and a can beside it, its
    top 16 mm lower: the box's top is one target, not four points of it; the can is
    another."""
    source = CloudLedger(robot).source
    gx, gy = np.meshgrid(
        np.arange(-0.15, 0.055, 0.005), np.arange(-0.1, 0.06, 0.005), indexing="ij"
    )
    box = np.vstack([gx.ravel(), gy.ravel(), np.full(gx.size, 0.066)])
    box[2] += 0.0005 * np.sin(40 * box[0]) * np.cos(30 * box[1])  # a little uneven
    cx, cy = np.meshgrid(np.arange(0.09, 0.15, 0.005), np.arange(-0.05, 0.05, 0.005), indexing="ij")
    can = np.vstack(
        [
            cx.ravel(),
            cy.ravel(),
            0.017 + np.sqrt(np.clip(0.033**2 - (cx.ravel() - 0.12) ** 2, 0, None)),
        ]
    )
    p_S = np.hstack([box, can])
    p_S[2] += source.floor_z - source.X_WS.translation()[2]
    p_W = source.X_WS.multiply(p_S)
    strokes = stir_strokes(p_W, source)
    X_SW = source.X_WS.inverse()
    on_box = [s for s in strokes if X_SW.multiply(s.target)[0] < 0.06]
    on_can = [s for s in strokes if X_SW.multiply(s.target)[0] > 0.085]
    # The can is a target though four points of the box, 6 cm apart, are higher.
    assert on_can and len(on_box) + len(on_can) == len(strokes)
    assert len({tuple(s.target) for s in on_box}) <= 1
    from manipulation.tasks.clutter.stirring import _top_of

    highest = int(np.argmax(p_W[2]))
    top = _top_of(p_W, highest)
    assert top[: box.shape[1]].all() and not top[box.shape[1] :].any()  # the box's whole top
    ledger = CloudLedger(robot)
    ledger.stirred.append(p_W[:, top])
    assert ledger.stirred_before(p_W[:, 0])  # another corner of it
    assert not ledger.stirred_before(on_can[0].target)


def _flat_box_top(source, middle_S, length=0.21, width=0.158, height=0.06, yaw=0.0):
    """Points (in W) of the top of a box lying flat in bin1: `length` along S's x turned by
    `yaw` (rad) about the vertical, centred at `middle_S` (x, y in S), `height` above the
    floor."""
    a, b = np.meshgrid(
        np.arange(-length / 2, length / 2 + 1e-9, 0.005),
        np.arange(-width / 2, width / 2 + 1e-9, 0.005),
        indexing="ij",
    )
    c, s_ = np.cos(yaw), np.sin(yaw)
    p_S = np.vstack(
        [
            middle_S[0] + c * a.ravel() - s_ * b.ravel(),
            middle_S[1] + s_ * a.ravel() + c * b.ravel(),
            np.zeros(a.size),
        ]
    )
    p_W = source.X_WS.multiply(p_S)
    p_W[2] = source.floor_z + height
    return p_W


def test_a_flat_box_too_wide_to_grasp_is_tipped_on_end_against_a_wall(robot):
    """The cracker box lying flat, its length along bin1's side walls (y in S), 25 mm from the
    -y one: the first stroke tips it towards that wall. It pushes it to the wall, then up its
    far end, to TIP_END_FROM_WALL from the wall and TIP_OVER higher than the box is long, and
    the arm can follow it. A box turned off the walls is tipped too; one that is not flat and
    wide, or that something lies on, is not."""
    from manipulation.planning.behaviors import MOTION
    from manipulation.tasks.clutter import (
        TIP_BACK,
        TIP_END_FROM_WALL,
        TIP_LOW,
        TIP_OVER,
        StirBin1,
    )

    source = CloudLedger(robot).source
    X_SW = source.X_WS.inverse()
    middle = (0.0, -source.half_y + 0.105 + 0.025)
    p_W = _flat_box_top(source, middle, yaw=np.pi / 2)
    strokes = stir_strokes(p_W, source)
    # (Behind its other end, the fingertips have no room: no tip towards the +y wall.)
    assert strokes[0].tip and not any(s.tip for s in strokes[1:])
    tip = strokes[0]
    assert X_SW.rotation().multiply(tip.direction)[1] == pytest.approx(-1.0)
    start, via, end = (X_SW.multiply(p) for p in tip.points)
    floor = source.floor_z - source.X_WS.translation()[2]
    assert start == pytest.approx([0.0, middle[1] + 0.105 + TIP_BACK, floor + TIP_LOW], abs=2e-3)
    assert via == pytest.approx(start - [0.0, 0.025, 0.0], abs=2e-3)  # the box at the wall
    assert end == pytest.approx(
        [0.0, -source.half_y + TIP_END_FROM_WALL, floor + TIP_LOW + 0.21 + TIP_OVER], abs=2e-3
    )
    # The arm follows it: the push passes through every point of the stroke.
    robot.park_objects()
    stir = StirBin1(robot, CloudLedger(robot))
    stir.q = lambda: robot.q_home  # what the blackboard would say
    robot.set_world(robot.q_home, MOTION.wsg_open, {})
    found = stir.plan_stroke(robot.q_home, [tip])
    assert not isinstance(found, str), found
    push = found[1]["push"].q_traj
    tips = []
    for t in np.linspace(push.start_time(), push.end_time(), 200):
        X_WG = robot.X_WG(push.value(t)[:, 0])
        tips.append(X_WG.translation() + GRIPPER.fingertip_y * X_WG.rotation().col(1))
    for p in tip.points:
        assert min(np.linalg.norm(np.array(tips) - p, axis=1)) < 0.003
    # In the middle of the bin, a little nearer the front wall: towards it first, then the
    # back one; with something between the box and the front wall, only towards the back one.
    centre = _flat_box_top(source, (0.02, 0.0))
    tips = [s for s in stir_strokes(centre, source) if s.tip]
    assert [X_SW.rotation().multiply(s.direction)[0] for s in tips] == pytest.approx([1, -1])
    column = source.X_WS.multiply(np.full((3, 3), [[source.half_x - 0.012], [0.0], [0.0]]))
    column[2] = source.floor_z + np.array([0.02, 0.05, 0.08])
    tips = [s for s in stir_strokes(np.hstack([centre, column]), source) if s.tip]
    assert len(tips) == 1 and X_SW.rotation().multiply(tips[0].direction)[0] < -0.99
    # Turned 30 degrees off the side walls, it is pushed along them all the same (at the wall
    # it turns square with it), and the stroke rises by its own length.
    turned = stir_strokes(_flat_box_top(source, (0, 0), yaw=np.radians(60)), source)
    assert turned[0].tip
    assert abs(X_SW.rotation().multiply(turned[0].direction)[1]) == pytest.approx(1.0)
    assert turned[0].end[2] == pytest.approx(source.floor_z + TIP_LOW + 0.21 + TIP_OVER, abs=2e-3)
    # Not a box narrow enough to grasp one way, nor a higher one, nor one that something lies
    # on (a can standing on it).
    can = source.X_WS.multiply(np.array([[middle[0]], [middle[1]], [0.0]]))
    can[2] = source.floor_z + 0.16
    for other in (
        _flat_box_top(source, middle, width=0.09, yaw=np.pi / 2),
        _flat_box_top(source, middle, height=0.1, yaw=np.pi / 2),
        np.hstack([p_W, can]),
    ):
        assert not any(s.tip for s in stir_strokes(other, source))
