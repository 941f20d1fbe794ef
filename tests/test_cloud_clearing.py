"""Clutter clearing from the point cloud alone (perception "cloud"): the BehaviorTree's
point-cloud input, the ledger's view of bin1, the tree's stopping rule, and a real run on the
simulated station with its cameras."""

import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status
from pydrake.perception import PointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.common.value import Value

from manipulation.integration import benchmark
from manipulation.integration.cloud_clearing import (
    EMPTY_POINTS,
    MAX_FAILURES_IN_A_ROW,
    Bin1LooksEmpty,
    CloudLedger,
    MakeCloudClearingTree,
    ReadBin1Cloud,
)
from manipulation.integration.clutter import (
    FAILURE_CAUSES,
    Attempt,
    clutter_scenario,
    run_clutter_clearing,
)
from manipulation.integration.modules import CheckModulePorts
from manipulation.perception import make_point_cloud
from manipulation.planning.behavior_tree import CLOUD_KEY, BehaviorTree
from manipulation.planning.behaviors import RobotModel

CLOUD_RUN_TIME = 14.0    # s: the settle, one look and most of a first pick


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
    for name, size in (("iiwa_position", 7), ("iiwa_velocity", 7), ("iiwa_torque_external", 7),
                       ("wsg_state", 2), ("wsg_force", 1)):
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
    CheckModulePorts("behavior_tree", tree)          # the contract knows the port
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
    assert empty.check()[0] is False                     # never looked
    ledger.look(make_point_cloud(np.zeros((3, 0))), 3.0)
    assert empty.check() == (True, "0 points in bin1")
    ledger.start(Attempt("", 4.0))
    assert empty.check()[0] is False                     # an attempt is running
    ledger.finish("slipped", "slipped out", 9.0)
    assert empty.check()[0] is False                     # not looked since
    for k in range(MAX_FAILURES_IN_A_ROW - 1):
        ledger.start(Attempt("", 10.0 + k))
        ledger.finish("grasp_missed", "", 10.5 + k)
    ok, why = empty.check()
    assert ok and "in a row" in why
    assert EMPTY_POINTS > 0


def test_the_cloud_tree_has_its_parts(robot):
    root = MakeCloudClearingTree(robot)
    names = [b.name for b in root.iterate()]
    for name in ("WaitUntil(3 s)", "Bin1LooksEmpty?", "Recover", "LookAtBin1", "ReadBin1Cloud",
                 "Bin1HasPoints?", "RecordCloudAttempt", "CloudPick", "DropInBin2", "MoveHome"):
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
    assert attempts and attempts[0]["t_start"] >= 3.0          # after the objects settled
    chose = [a for a in attempts if a["grasp"]]
    assert chose and chose[0]["grasp"].startswith("cloud grasp at")
    assert first["perception"] == "cloud" and first["pose_errors"] is None
    assert set(first["uncleared"].values()) | set(first["failures"]) <= set(FAILURE_CAUSES) | {
        "knocked_out"}


def test_the_benchmark_puts_an_earlier_sweep_beside_its_own(tmp_path, capsys):
    """--include adds an earlier sweep's runs (here its own, relabelled as ground truth: the
    tables, not the runs, are tested) for the variants this sweep does not run."""
    import json

    first = tmp_path / "first"
    argv = ["--seeds", "0", "--perception", "cloud", "--max-time", "1", "--no-progress"]
    assert benchmark.main(argv + ["--out", str(first)]) == 0
    data = json.loads((first / "results.json").read_text())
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
        ("ground_truth", str(earlier)), ("cloud", None)]
    capsys.readouterr()
    with pytest.raises(SystemExit):
        benchmark.main(argv + ["--out", str(both), "--include", str(tmp_path / "nothing.json")])
    assert "cannot read it" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text(json.dumps({"runs": [{"seed": 0}]}))
    with pytest.raises(SystemExit):
        benchmark.main(argv + ["--out", str(both), "--include", str(tmp_path / "bad.json")])
    assert "not a benchmark's results.json" in capsys.readouterr().err


def test_a_simulation_that_blows_up_ends_the_run_with_what_it_had(monkeypatch):
    """A contact blow-up (Drake stops on a non-finite pose) ends the run there: the objects
    left are 'simulation_failed', the poses are the last good ones, and nothing is raised."""
    from manipulation.integration import clutter

    class Blowing(clutter.Simulator):
        def AdvanceTo(self, t):
            if t > 3.45:
                raise RuntimeError("SceneGraph encountered a non-finite value (e.g., NaN or "
                                   "infinity) on a pose input port.\nmore")
            return super().AdvanceTo(t)

    monkeypatch.setattr(clutter, "Simulator", Blowing)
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
