"""The full stack (thesis fig. 6-1), its sub-diagrams (figs. 6-2, 6-3) and module swaps (6.1.2),
on the real station: real simulation, real rendering, the shipped estimator's weights.

- every builder builds in both setups and simulates a short horizon;
- with exact perception (ground truth in place of estimator and refinement) the full stack
  commands the same first plan as the ground-truth stack;
- a replacement whose ports do not match is refused with a message naming them; a right one
  (a custom segmentation in the refinement) runs;
- the stowing task succeeds with perception in the loop on the default scene: that run is the
  headless demo's, checked in tests/test_demo.py;
- on the hardware station (LCM, answered by the simulated robot) the full stack runs: commands
  reach the robot, status and images come back.
"""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

from manipulation.integration import (
    MODULE_PORTS,
    BuildFullStackDiagram,
    BuildGroundTruthPlanningDiagram,
    BuildPerceptionDiagram,
    CheckModulePorts,
    GroundTruthPoseBundle,
    ModulePortError,
    ObjectPoseTracker,
)
from manipulation.integration.full_stack import pose_errors
from manipulation.perception import MakePoseRefinement, segment_box_around_guess
from manipulation.planning.behaviors import MoveHome
from manipulation.planning.stowing import SOUP, MakeStowingTree
from manipulation.station import LoadScenario, MakeSimulatedRobot, default_cameras
from manipulation.tasks.stowing import stowing_scenario

SETUPS = ("cabinet", "clutter_bins")


def _ground_truth(station, root_context) -> dict:
    plant = station.plant()
    context = plant.GetMyContextFromRoot(root_context)
    return {
        n: plant.EvalBodyPoseInWorld(context, b) for n, b in station.manipuland_bodies().items()
    }


def _ports(system, kind):
    n = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return [get(i).get_name() for i in range(n)]


def test_tracker_ports_and_docstring():
    from manipulation.planning.behaviors import RobotModel

    tracker = ObjectPoseTracker(RobotModel(stowing_scenario()))
    assert _ports(tracker, "input") == ["pose_bundle", "iiwa_position", "wsg_state", "door_poses"]
    assert _ports(tracker, "output") == ["pose_bundle"]
    block = ObjectPoseTracker.__doc__.split(".. pydrake_system::")[1]
    for name in _ports(tracker, "input") + _ports(tracker, "output"):
        assert f"- {name}" in block
    with pytest.raises(ValueError, match="perception_period"):
        ObjectPoseTracker(RobotModel(stowing_scenario()), perception_period=0.05)


def _tracker_simulator(robot, bundle, q, wsg_width):
    """An ObjectPoseTracker (perception every 0.5 s, a tick every 0.1 s) in a Simulator, its
    inputs fixed (the perceived `bundle`, the arm at q, the fingers `wsg_width` apart, no
    doors), and fix(name, value), which sets one of them anew."""
    tracker = ObjectPoseTracker(robot, perception_period=0.5, update_period=0.1)
    context = tracker.CreateDefaultContext()
    inputs = {
        "pose_bundle": bundle,
        "iiwa_position": q,
        "wsg_state": [wsg_width, 0.0],
        "door_poses": {},
    }
    for name, value in inputs.items():
        tracker.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(tracker, context)

    def fix(name, value):
        tracker.GetInputPort(name).FixValue(simulator.get_mutable_context(), value)

    return tracker, simulator, fix


def test_the_tracker_carries_the_held_object_with_the_hand():
    """Latch when the fingers close on the can, follow the hand (perception ignored), forget it
    when they let go of it in mid-air (a drop), keep it where the hand let go when they open on
    a place (the cameras' view of it then ignored while the hand is around it), forget it when
    they close past it; sample perception only every perception_period."""
    from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

    from manipulation.integration.tracker import FALL_HEIGHT
    from manipulation.planning.behaviors import RobotModel
    from manipulation.planning.geometry import Z_W, object_extent

    robot = RobotModel(stowing_scenario())
    q = robot.q_home.copy()
    X_WG = robot.X_WG(q)
    # The can between the fingers, 5 mm off centre along their travel (G's x).
    X_GO = RigidTransform(RollPitchYaw(0.1, 0.0, 0.0), [0.005, 0.077, 0.0])
    far = RigidTransform([0.6, 0.2, 0.04])
    tracker, simulator, fix = _tracker_simulator(robot, {SOUP: X_WG @ X_GO}, q, 0.09)

    def bundle():
        return tracker.GetOutputPort("pose_bundle").Eval(simulator.get_context())

    simulator.AdvanceTo(0.05)  # initialization: the first sample; the fingers open
    assert tracker.tracked(simulator.get_context()).held is None
    assert bundle()[SOUP].IsNearlyEqualTo(X_WG @ X_GO, 1e-12)
    fix("wsg_state", [0.068, 0.0])  # closed on the 66 mm can
    fix("pose_bundle", {SOUP: far})  # what the cameras make of a can in the hand: ignored
    simulator.AdvanceTo(0.15)
    held = tracker.tracked(simulator.get_context()).held
    assert held is not None and held[0] == SOUP
    np.testing.assert_allclose(held[1].translation(), [0.0, 0.077, 0.0], atol=1e-12)  # centred
    q_moved = q + 0.2
    fix("iiwa_position", q_moved)  # it follows the hand at once, between updates too
    X_held = robot.X_WG(q_moved) @ held[1]
    assert bundle()[SOUP].IsNearlyEqualTo(X_held, 1e-12)
    simulator.AdvanceTo(0.65)  # a perception sample at 0.5 s: still ignored
    assert tracker.tracked(simulator.get_context()).samples == 2
    assert bundle()[SOUP].IsNearlyEqualTo(X_held, 1e-12)
    # Let go of in mid-air: it falls, nobody saw where; the next sample is believed.
    assert robot.drop_height(SOUP, X_held) > FALL_HEIGHT
    # (On top of another object it would rest: no drop.)
    bottom = X_held.translation()[2] - object_extent(SOUP, X_held.rotation(), Z_W) / 2
    box = "004_sugar_box"
    X_box = RigidTransform(
        [*X_held.translation()[:2], bottom - object_extent(box, RotationMatrix(), Z_W) / 2]
    )
    assert abs(robot.drop_height(SOUP, X_held, {box: X_box})) < 1e-9
    fix("wsg_state", [0.1, 0.0])
    simulator.AdvanceTo(0.75)
    assert tracker.tracked(simulator.get_context()).held is None
    assert SOUP not in bundle()
    simulator.AdvanceTo(1.05)
    assert bundle()[SOUP].IsNearlyEqualTo(far, 1e-12)

    # A place: the hand low over the table, the can upright between the fingers, on the table.
    q_low = q.copy()
    q_low[1] += 0.2
    X_WG_low = robot.X_WG(q_low)
    R_WO = RollPitchYaw(np.pi / 2, 0.0, 0.0).ToRotationMatrix()  # the can's axis is its y
    p_WO = X_WG_low.translation() + 0.077 * X_WG_low.rotation().col(1)
    p_WO[2] = robot.surfaces["table"].z + object_extent(SOUP, R_WO, Z_W) / 2
    X_rest = RigidTransform(R_WO, p_WO)
    assert robot.resting_on(SOUP, X_rest) == "table"
    fix("iiwa_position", q_low)
    fix("pose_bundle", {SOUP: X_rest})
    simulator.AdvanceTo(1.55)  # the 1.5 s sample sees it there
    assert bundle()[SOUP].IsNearlyEqualTo(X_rest, 1e-12)
    fix("wsg_state", [0.064, 0.0])
    simulator.AdvanceTo(1.65)
    held = tracker.tracked(simulator.get_context()).held
    assert held is not None and held[0] == SOUP
    X_placed = X_WG_low @ held[1]
    fix("wsg_state", [0.1, 0.0])  # let go of on the table: where the hand had it ...
    fix("pose_bundle", {SOUP: far})
    simulator.AdvanceTo(1.75)
    assert tracker.tracked(simulator.get_context()).held is None
    assert bundle()[SOUP].IsNearlyEqualTo(X_placed, 1e-12)
    simulator.AdvanceTo(2.05)  # ... and the hand still around it at the 2 s sample
    assert bundle()[SOUP].IsNearlyEqualTo(X_placed, 1e-12)
    fix("iiwa_position", q)  # the hand gone, the next sample is believed
    simulator.AdvanceTo(2.55)
    assert tracker.tracked(simulator.get_context()).samples == 6
    assert bundle()[SOUP].IsNearlyEqualTo(far, 1e-12)

    # Gripped again, then the fingers close past it (knocked out): it is forgotten until seen.
    fix("pose_bundle", {SOUP: X_WG @ X_GO})
    fix("wsg_state", [0.1, 0.0])
    simulator.AdvanceTo(3.05)
    fix("wsg_state", [0.068, 0.0])
    simulator.AdvanceTo(3.15)
    assert tracker.tracked(simulator.get_context()).held is not None
    fix("wsg_state", [0.01, 0.0])
    simulator.AdvanceTo(3.25)
    assert SOUP not in bundle()
    fix("door_poses", {"right_door": far})  # the doors pass through, not held
    assert bundle()["right_door"].IsNearlyEqualTo(far, 1e-12)


def test_the_tracker_latches_only_as_the_fingers_close():
    """Fingers opening after a drop pass through the width of what lies between them: a can
    lying along their travel reads as gripped at 100 mm (RobotModel.in_hand) as they open
    past it, but they are not closing on it, so it is not latched (seed 5 of the full-stack
    clutter sweep at c552a34 held a box in bin2 so from 166 s on). Closing onto it from the
    full stroke latches it."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from manipulation.planning.behaviors import RobotModel

    robot = RobotModel(stowing_scenario())
    q = robot.q_home.copy()
    X_WG = robot.X_WG(q)
    # The can lying with its axis along the fingers' travel (G's x), centred between them.
    X_WO = X_WG @ RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 2), [0.0, 0.077, 0.0])
    stroke, open_past = 0.110, 0.100
    assert robot.in_hand(SOUP, X_WO, X_WG, open_past)[1]  # the rule alone would grip it
    assert not robot.in_hand(SOUP, X_WO, X_WG, stroke)[1]
    tracker, simulator, fix = _tracker_simulator(robot, {SOUP: X_WO}, q, 0.060)

    def held():
        return tracker.tracked(simulator.get_context()).held

    simulator.AdvanceTo(0.05)
    for t, width in [(0.15, 0.080), (0.25, 0.095), (0.35, open_past), (0.45, open_past)]:
        fix("wsg_state", [width, 0.0])  # opening past it, then standing open
        simulator.AdvanceTo(t)
        assert held() is None
    fix("wsg_state", [stroke, 0.0])
    simulator.AdvanceTo(0.55)
    assert held() is None
    fix("wsg_state", [open_past, 0.0])  # closing from the full stroke onto it
    simulator.AdvanceTo(0.65)
    assert held() is not None and held()[0] == SOUP


def _samples_of_a_moving_arm(robot, moves, steps: int, **tracker_options) -> list[int]:
    """A tracker (perception period 0.5 s, updates every 0.1 s) on fixed inputs but the arm's
    position, which `moves(k)` (rad, every joint) changes before step k = 1..`steps` (to
    0.1 k + 0.05 s): the tracker's sample count after each step."""
    from pydrake.math import RigidTransform

    tracker = ObjectPoseTracker(robot, perception_period=0.5, update_period=0.1, **tracker_options)
    context = tracker.CreateDefaultContext()
    q = robot.q_home.copy()
    for name, value in {
        "pose_bundle": {SOUP: RigidTransform([0.6, 0.2, 0.04])},
        "iiwa_position": q,
        "wsg_state": [0.1, 0.0],
        "door_poses": {},
    }.items():
        tracker.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(tracker, context)
    samples = []
    for k in range(1, steps + 1):
        if moves(k):
            q = q + moves(k)
            tracker.GetInputPort("iiwa_position").FixValue(simulator.get_mutable_context(), q)
        simulator.AdvanceTo(0.1 * k + 0.05)
        samples.append(tracker.tracked(simulator.get_context()).samples)
    return samples


def test_the_tracker_can_look_only_while_the_arm_stands_still():
    """With only_when_still, a sample due while the arm moves waits until it stands still (the
    later ones keep to the period); without, samples keep to the period."""
    from manipulation.planning.behaviors import RobotModel

    robot = RobotModel(stowing_scenario())

    def moves(k):  # the arm moves from 0.3 s to 1.2 s, then stands still
        return 0.01 if 3 <= k <= 12 else 0.0

    runs = {
        still_only: _samples_of_a_moving_arm(robot, moves, 20, only_when_still=still_only)
        for still_only in (False, True)
    }
    # Samples at 0 (initialization), 0.5, 1.0, 1.5 and 2.0 s, moving or not.
    assert runs[False][-1] == 5 and runs[False][5] == 2
    # At 0 s, then not until the arm has stood still for a tick (at 1.3 s), then 1.5 and 2.0 s.
    assert runs[True][:12] == [1] * 12 and runs[True][12:15] == [2, 2, 3]
    assert runs[True][-1] == 4


def test_the_tracker_can_look_only_from_home():
    """With look_from (home), a sample due waits until the arm stands still there; where it
    stands still elsewhere, until it has done so for STILL_ELSEWHERE periods. The next sample
    is due a period after each."""
    from manipulation.integration.tracker import STILL_ELSEWHERE
    from manipulation.planning.behaviors import RobotModel

    robot = RobotModel(stowing_scenario())

    def moves(k):  # away from home from 0.3 s to 1.2 s, still there to 3.4 s, home by 3.8 s
        return 0.01 if 3 <= k <= 12 else -0.02 if 34 <= k <= 38 else 0.0

    samples = _samples_of_a_moving_arm(robot, moves, 45, look_from=robot.q_home)
    assert STILL_ELSEWHERE * 0.5 == pytest.approx(1.5)
    # At 0 s (initialization); still elsewhere from 1.3 s: at 2.8 and 3.3 s; home at 3.9 s,
    # and a period later.
    expected = [1] * 27 + [2] * 5 + [3] * 6 + [4] * 5 + [5] * 2
    assert samples == expected
    with pytest.raises(ValueError, match="look_from must be an arm configuration"):
        ObjectPoseTracker(robot, look_from=[0.0, 1.0])


@pytest.mark.parametrize("setup", SETUPS)
def test_each_builder_builds_and_simulates(setup):
    scenario = LoadScenario(filename=setup)
    # Fig. 6-1, the default modules: DOPE on camera 0, PoseRefinement on the merged cloud.
    full = BuildFullStackDiagram(scenario, lambda robot_model: MoveHome(robot_model))
    names = {s.get_name() for s in full.diagram.GetSystems()}
    assert {
        "station",
        "dope_pose_estimator_0",
        "pose_refinement",
        "point_cloud_concatenation",
        "point_cloud_0",
        "point_cloud_1",
        "point_cloud_2",
        "object_pose_tracker",
        "behavior_tree",
        "plan_runner",
    } <= names
    assert ("door_poses" in names) == (setup == "cabinet")
    for module in ("pose_estimator", "refinement", "behavior_tree", "plan_runner"):
        CheckModulePorts(module, getattr(full, module))
    simulator = Simulator(full.diagram)
    simulator.AdvanceTo(0.25)  # one perception sample (at initialization), three ticks
    root = simulator.get_context()
    tracker_state = full.tracker.tracked(full.tracker.GetMyContextFromRoot(root))
    assert tracker_state.samples == 1 and tracker_state.next_sample == pytest.approx(1.0)
    bundle = full.pose_bundle(root)
    assert set(full.robot_model.doors) <= set(bundle)
    if setup == "cabinet":
        # The estimator's weights are for this setup's camera 0: the can is found and refined.
        error = pose_errors(bundle, _ground_truth(full.station, root))[SOUP]
        assert error["translation_m"] < 0.005, error

    # Fig. 6-2: the same perception, no planning; the arm holds still.
    perception = BuildPerceptionDiagram(scenario)
    outputs = _ports(perception.diagram, "output")
    assert outputs == [
        "pose_bundle",
        "refined_pose_bundle",
        "point_cloud",
        "annotated_image",
        "ground_truth_pose_bundle",
    ]
    simulator = Simulator(perception.diagram)
    simulator.AdvanceTo(0.1)
    errors = perception.errors(simulator.get_context())
    if setup == "cabinet":
        assert errors[SOUP]["refined"]["translation_m"] < 0.005, errors[SOUP]
        assert errors[SOUP]["estimate"]["translation_m"] < 0.05, errors[SOUP]
    station_context = perception.station.GetMyContextFromRoot(simulator.get_context())
    q = perception.station.GetOutputPort("iiwa_position_measured").Eval(station_context)
    np.testing.assert_allclose(
        q, scenario.iiwa_initial_position or full.robot_model.q_home, atol=2e-3
    )

    # Fig. 6-3: the planning half on ground truth.
    ground_truth = BuildGroundTruthPlanningDiagram(scenario, MoveHome)
    simulator = Simulator(ground_truth.diagram)
    simulator.AdvanceTo(0.25)
    tree_context = ground_truth.behavior_tree.GetMyContextFromRoot(simulator.get_context())
    assert ground_truth.behavior_tree.GetOutputPort("status").Eval(tree_context)[0] == 0


def _first_plan(built, t=0.15):
    """The first PlanData the tree published, and when."""
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(t)
    context = built.behavior_tree.GetMyContextFromRoot(simulator.get_context())
    return built.behavior_tree.GetOutputPort("plan_data").Eval(context)


def test_exact_perception_commands_the_ground_truth_first_plan():
    """Ground truth in place of estimator and refinement: the full stack's tree sees what the
    ground-truth stack's sees, and plans the same first motion (Pick's approach)."""
    scenario = stowing_scenario()
    exact = BuildFullStackDiagram(
        scenario,
        MakeStowingTree,
        pose_estimator=lambda station: GroundTruthPoseBundle(station.plant()),
        refinement=None,
    )
    reference = BuildGroundTruthPlanningDiagram(scenario, MakeStowingTree)
    plan, expected = _first_plan(exact), _first_plan(reference)
    assert expected.plan_type.value == "joint space" and expected.duration() > 1.0
    assert plan.plan_type == expected.plan_type
    assert plan.duration() == pytest.approx(expected.duration(), abs=1e-9)
    for t in np.linspace(0.0, expected.duration(), 25):
        np.testing.assert_allclose(plan.q(t), expected.q(t), atol=1e-9)


class _VectorImageEstimator(LeafSystem):
    """An estimator wired the wrong way round: a 3-vector where the image goes, a vector out."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("rgb_image", 3)
        self.DeclareVectorOutputPort("pose_bundle", 1, lambda context, output: None)


def test_a_replacement_that_does_not_fit_is_refused_naming_its_ports():
    with pytest.raises(ModulePortError) as error:
        BuildFullStackDiagram(
            stowing_scenario(), MakeStowingTree, pose_estimator=_VectorImageEstimator()
        )
    message = str(error.value)
    assert message.startswith(
        "pose_estimator: input port 'rgb_image' expected abstract Value[ImageRgba8U], got a "
        "vector port of size 3; output port 'pose_bundle' expected abstract "
        "Value[dict[str, RigidTransform]], got a vector port of size 1"
    )
    assert "_VectorImageEstimator" in message

    # The same checker for every module: a runner without its plan, an unknown input, and
    # ground truth on the hardware station.
    class Runner(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorInputPort("iiwa_position_measured", 7)
            self.DeclareVectorInputPort("joystick", 2)
            self.DeclareVectorOutputPort("iiwa_position_command", 6, lambda c, o: None)

    with pytest.raises(ModulePortError) as error:
        CheckModulePorts("plan_runner", Runner())
    message = str(error.value)
    assert (
        "input port 'joystick' (a vector port of size 2) is not one the builder can "
        "connect" in message
    )
    assert "input port 'plan_data' is missing (expected abstract Value[PlanData])" in message
    assert (
        "output port 'iiwa_position_command' expected a vector port of size 7, got a "
        "vector port of size 6" in message
    )
    from manipulation.station import MakeManipulationStation

    truth = GroundTruthPoseBundle(MakeManipulationStation(stowing_scenario()).plant())
    CheckModulePorts("pose_estimator", truth)
    with pytest.raises(
        ModulePortError, match="'body_poses' needs the simulated station's ground truth"
    ):
        CheckModulePorts("pose_estimator", truth, simulation=False)
    assert set(MODULE_PORTS) == {
        "pose_estimator",
        "refinement",
        "behavior_tree",
        "plan_runner",
        "door_poses",
    }


def test_a_custom_segmentation_runs_in_the_refinement():
    """Thesis 4.2.4 / 6.1.2: PoseRefinement with the student's segmentation for the can (here:
    the default box, without the table's points), swapped in by argument."""
    calls = []

    def above_the_table(p_W, colors, p_M, X_WM_init):
        p, c = segment_box_around_guess(p_W, colors, p_M, X_WM_init)
        keep = p[2] > 0.002
        calls.append(int(keep.sum()))
        return p[:, keep], c[:, keep]

    built = BuildFullStackDiagram(
        stowing_scenario(cameras=None),
        lambda robot_model: MoveHome(robot_model),
        refinement=MakePoseRefinement([SOUP], segmentations={SOUP: above_the_table}),
    )
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(1.05)  # samples at initialization and at t = 1 s
    assert len(calls) == 2 and min(calls) > 500
    root = simulator.get_context()
    error = pose_errors(built.pose_bundle(root), _ground_truth(built.station, root))[SOUP]
    assert error["translation_m"] < 0.005, error


def test_full_stack_on_the_hardware_station_exchanges_messages():
    """The full stack on the LCM interface, and the simulated robot at the other end in a
    simulator of its own, as a real robot would be (stepped in lockstep, over an in-memory
    LCM): the stack waits for the robot's first status, perceives the images that come over
    LCM, plans on them, its commands reach the robot's driver and the arm moves, and the
    robot's status comes back."""
    cameras = default_cameras("cabinet")
    for camera in cameras:
        camera.rate = 4.0  # Hz: the images the robot publishes (fewer renders in the test)
    scenario = stowing_scenario(cameras=cameras)
    lcm = DrakeLcm("memq://test_integration")
    full = BuildFullStackDiagram(
        scenario, MakeStowingTree, hardware=True, lcm=lcm, wait_for_robot=5.0
    )
    assert full.station.hardware and full.door_poses is not None
    robot = MakeSimulatedRobot(scenario, lcm)
    robot_simulator = Simulator(robot)
    robot_simulator.AdvanceTo(0.06)  # its first iiwa and WSG status are out
    simulator = Simulator(full.diagram)
    simulator.Initialize()  # waits for them (wait_for_robot)
    for t in np.arange(0.01, 2.0 + 1e-9, 0.01):
        robot_simulator.AdvanceTo(t + 0.06)
        simulator.AdvanceTo(t)
    root, robot_context = simulator.get_context(), robot_simulator.get_context()
    robot_station = robot.GetSubsystemByName("station")
    sim_context = robot_station.GetMyContextFromRoot(robot_context)
    hw_context = full.station.GetMyContextFromRoot(root)

    # Perception ran on the images that came over LCM (its first sample at t = 1 s).
    bundle = full.pose_bundle(root)
    error = pose_errors(bundle, _ground_truth(robot_station, robot_context))[SOUP]
    assert error["translation_m"] < 0.01, error
    # The tree planned Pick's approach on them, and the runner plays it ...
    tree_context = full.behavior_tree.GetMyContextFromRoot(root)
    plan = full.behavior_tree.GetOutputPort("plan_data").Eval(tree_context)
    assert plan.plan_type.value == "joint space", full.behavior_tree.tree_string()
    # (It starts where the arm stood: the runner held the arm's real position until then, not
    # the q = 0 that the status receiver reports before the first message.)
    np.testing.assert_allclose(plan.q(0.0), full.robot_model.q_home, atol=5e-3)
    runner_context = full.plan_runner.GetMyContextFromRoot(root)
    status = full.plan_runner.GetOutputPort("plan_status").Eval(runner_context)
    assert status.state.value == "running" and status.plan_id == plan.plan_id
    q_command = full.plan_runner.GetOutputPort("iiwa_position_command").Eval(runner_context)
    np.testing.assert_allclose(q_command, plan.q(2.0 - status.start_time), atol=0.01)
    # ... its commands reached the robot's driver (an LCM period or two old) ...
    q_driver = robot_station.GetOutputPort("iiwa_position_commanded").Eval(sim_context)
    assert np.max(np.abs(q_driver - q_command)) < 0.01
    # ... the arm moved ...
    q_robot = robot_station.GetOutputPort("iiwa_position_measured").Eval(sim_context)
    assert np.max(np.abs(q_robot - full.robot_model.q_home)) > 0.05
    # ... and its status came back.
    q_status = full.station.GetOutputPort("iiwa_position_measured").Eval(hw_context)
    assert np.max(np.abs(q_status - q_robot)) < 0.01
    width = full.station.GetOutputPort("wsg_state_measured").Eval(hw_context)[0]
    assert (
        abs(width - robot_station.GetOutputPort("wsg_state_measured").Eval(sim_context)[0]) < 1e-3
    )
