"""The ManipulationStation in simulation: ports, control, cameras, determinism, bad poses."""

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import ConstantVectorSource

from manipulation.station import (
    HARDWARE_INPUT_PORTS,
    HARDWARE_OUTPUT_PORTS,
    SIMULATION_ONLY_OUTPUT_PORTS,
    LoadScenario,
    MakeManipulationStation,
    ScenarioError,
    camera_ports,
    iiwa_initial_position,
)

ONE_CAMERA = [{"name": "top", "pose": {"xyz": [0.4, 0.3, 1.0], "look_at": [0.4, 0.3, 0.0]}}]
SOUP_ON_TABLE = [
    {"model": "005_tomato_soup_can", "pose": {"xyz": [0.55, 0.0, 0.0385], "rpy_deg": [-90, 0, 0]}}
]


def scenario(setup="cabinet", cameras=(), manipulands=(), **kw):
    data = {"setup": setup, "cameras": list(cameras), "manipulands": list(manipulands), **kw}
    return LoadScenario(data=data)


def run_holding(station, duration, iiwa_command=None, wsg_command=0.1):
    """Simulates `station` with constant commands; returns (simulator, station context)."""
    builder = DiagramBuilder()
    builder.AddSystem(station)
    q = iiwa_initial_position(station.scenario) if iiwa_command is None else iiwa_command
    for name, value in (
        ("iiwa_position", q),
        ("iiwa_feedforward_torque", np.zeros(7)),
        ("wsg_position", [wsg_command]),
        ("wsg_force_limit", [40.0]),
    ):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(source.get_output_port(), station.GetInputPort(name))
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    return simulator, station.GetMyContextFromRoot(simulator.get_context())


@pytest.mark.parametrize("setup", ["cabinet", "clutter_bins"])
@pytest.mark.parametrize("n_cameras", [0, 1, 3])
def test_ports(setup, n_cameras):
    cams = {0: [], 1: ONE_CAMERA, 3: None}[n_cameras]
    s = LoadScenario(
        data={"setup": setup, "cameras": cams} if cams is not None else {"setup": setup}
    )
    station = MakeManipulationStation(s)
    inputs = {
        station.get_input_port(i).get_name(): station.get_input_port(i)
        for i in range(station.num_input_ports())
    }
    outputs = {
        station.get_output_port(i).get_name(): station.get_output_port(i)
        for i in range(station.num_output_ports())
    }
    assert set(inputs) == set(HARDWARE_INPUT_PORTS)
    for name, size in HARDWARE_INPUT_PORTS.items():
        assert inputs[name].get_data_type() == PortDataType.kVectorValued
        assert inputs[name].size() == size
    names = station.camera_names()
    assert len(names) == n_cameras
    expected = set(HARDWARE_OUTPUT_PORTS) | set(SIMULATION_ONLY_OUTPUT_PORTS)
    for name in names:
        expected |= set(camera_ports(name))
    assert set(outputs) == expected  # exactly the contract's ports, nothing more
    for name, size in HARDWARE_OUTPUT_PORTS.items():
        assert outputs[name].get_data_type() == PortDataType.kVectorValued
        assert outputs[name].size() == size, name
    for name in names:
        for port in camera_ports(name):
            assert outputs[port].get_data_type() == PortDataType.kAbstractValued
    context = station.CreateDefaultContext()
    for name in names:
        rgb = outputs[f"camera_{name}_rgb_image"].Eval(context)
        depth = outputs[f"camera_{name}_depth_image"].Eval(context)
        assert rgb.width() == 640 and rgb.height() == 480
        assert depth.width() == 640 and depth.height() == 480


def test_holding_the_initial_command_keeps_the_arm_still():
    station = MakeManipulationStation(scenario(manipulands=SOUP_ON_TABLE))
    q0 = iiwa_initial_position(station.scenario)
    simulator, context = run_holding(station, 2.0)
    q = station.GetOutputPort("iiwa_position_measured").Eval(context)
    assert np.max(np.abs(q - q0)) < 1e-3


def test_a_step_on_each_joint_is_reached():
    station = MakeManipulationStation(scenario())
    q_target = iiwa_initial_position(station.scenario) + 0.2
    simulator, context = run_holding(station, 2.0, iiwa_command=q_target)
    q = station.GetOutputPort("iiwa_position_measured").Eval(context)
    assert np.max(np.abs(q - q_target)) < 2e-3, q - q_target
    np.testing.assert_allclose(
        station.GetOutputPort("iiwa_position_commanded").Eval(context), q_target
    )
    state = station.GetOutputPort("iiwa_state_estimated").Eval(context)
    np.testing.assert_allclose(state[:7], q)


def test_gripper_opens_and_closes():
    for command in (0.1, 0.0, 0.06):
        station = MakeManipulationStation(scenario())
        simulator, context = run_holding(station, 1.0, wsg_command=command)
        separation = station.GetOutputPort("wsg_state_measured").Eval(context)[0]
        assert abs(separation - command) < 2e-3, (command, separation)


def test_depth_at_the_centre_pixel_matches_the_camera_pose():
    """A camera 1 m above the table, looking straight down beside the arm: the centre pixel
    sees the table top."""
    station = MakeManipulationStation(scenario(cameras=ONE_CAMERA))
    context = station.CreateDefaultContext()
    depth = station.GetOutputPort("camera_top_depth_image").Eval(context)
    d = depth.data[240, 320, 0]
    X_WC = station.camera_pose("top")
    table_top_z = -0.0127
    # Distance along the optical axis from the camera to the plane z = table_top_z.
    z_axis = X_WC.rotation().col(2)
    expected = (table_top_z - X_WC.translation()[2]) / z_axis[2]
    assert abs(d - expected) < 5e-3, (d, expected)


def test_same_seed_is_bit_identical_and_a_new_seed_moves_objects():
    def final_state(seed):
        s = LoadScenario(filename="clutter_bins")
        s.seed, s.cameras = seed, []
        station = MakeManipulationStation(s)
        simulator, context = run_holding(station, 1.0)
        plant = station.plant()
        return plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(simulator.get_context()))

    def initial_poses(seed):
        s = LoadScenario(filename="clutter_bins")
        s.seed, s.cameras = seed, []
        plant = MakeManipulationStation(s).plant()
        return plant.GetPositions(plant.CreateDefaultContext())

    a, b = final_state(7), final_state(7)
    assert np.array_equal(a, b)
    assert not np.allclose(initial_poses(7), initial_poses(8))


def test_random_objects_start_clear_and_settle_in_the_bin():
    s = LoadScenario(filename="clutter_bins")
    s.cameras = []
    station = MakeManipulationStation(s)
    plant = station.plant()
    simulator, _ = run_holding(station, 1.5)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    for m in s.manipulands:
        body = station.manipuland_bodies()[m.instance_name]
        p = plant.EvalBodyPoseInWorld(plant_context, body).translation()
        # Inside bin 1's footprint, above its floor (x -0.46..0.17, y -0.875..-0.385, floor 0.09).
        assert -0.46 < p[0] < 0.17 and -0.875 < p[1] < -0.385 and 0.09 < p[2] < 0.5, (m.model, p)


def test_an_object_inside_the_table_is_a_clear_error():
    bad = [
        {"model": "005_tomato_soup_can", "pose": {"xyz": [0.55, 0.0, 0.0], "rpy_deg": [-90, 0, 0]}}
    ]
    with pytest.raises(ScenarioError) as e:
        MakeManipulationStation(scenario(manipulands=bad))
    message = str(e.value)
    assert message.startswith("scenario.manipulands[0].pose")
    assert "inside the table" in message and "raise xyz[2]" in message


def test_the_gripper_holds_the_soup_can_against_gravity():
    """Grasp the can from above with the arm, close, and lift: it stays between the fingers."""
    from pydrake.multibody.inverse_kinematics import InverseKinematics
    from pydrake.solvers import Solve

    s = scenario(manipulands=SOUP_ON_TABLE)
    station = MakeManipulationStation(s)
    plant = station.plant()
    G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
    soup = plant.GetBodyByName("base_link_soup")
    X_WO = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), soup)
    iiwa = plant.GetModelInstanceByName("iiwa")

    def context_with(q):
        c = plant.CreateDefaultContext()
        plant.SetPositions(c, q)
        return c

    def ik(p_WG):
        """Gripper pointing down (its +y along world -z), fingers closing along world y."""
        ik = InverseKinematics(plant)
        ik.AddPositionConstraint(G, [0, 0, 0], plant.world_frame(), p_WG - 1e-3, p_WG + 1e-3)
        R_WG = RotationMatrix(np.column_stack([[0, 1, 0], [0, 0, -1], [-1, 0, 0]]))
        ik.AddOrientationConstraint(G, RotationMatrix(), plant.world_frame(), R_WG, 0.01)
        q0 = plant.GetPositions(plant.CreateDefaultContext())
        ik.prog().SetInitialGuess(ik.q(), q0)
        result = Solve(ik.prog())
        assert result.is_success()
        return plant.GetPositions(context_with(result.GetSolution(ik.q())), iiwa)

    top = X_WO.translation()[2] + 0.0505
    q_grasp = ik(X_WO.translation() + [0, 0, 0.095])  # fingers around the can's upper half
    q_pre = ik(X_WO.translation() + [0, 0, 0.25])
    q_lift = ik(X_WO.translation() + [0, 0, 0.30])
    assert top < 0.1

    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    q_start = iiwa_initial_position(s)
    times = [0, 2, 4, 5.5, 8]
    arm = PiecewisePolynomial.FirstOrderHold(
        times, np.column_stack([q_start, q_pre, q_grasp, q_grasp, q_lift])
    )
    hand = PiecewisePolynomial.ZeroOrderHold([0, 4.5, 8], [[0.1, 0.0, 0.0]])
    builder = DiagramBuilder()
    builder.AddSystem(station)
    arm_source = builder.AddSystem(TrajectorySource(arm))
    hand_source = builder.AddSystem(TrajectorySource(hand))
    builder.Connect(arm_source.get_output_port(), station.GetInputPort("iiwa_position"))
    builder.Connect(hand_source.get_output_port(), station.GetInputPort("wsg_position"))
    for name, value in (("iiwa_feedforward_torque", np.zeros(7)), ("wsg_force_limit", [40.0])):
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(value)).get_output_port(),
            station.GetInputPort(name),
        )
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(8.5)
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    p_WO = plant.EvalBodyPoseInWorld(plant_context, soup).translation()
    X_WG = plant.CalcRelativeTransform(plant_context, plant.world_frame(), G)
    assert p_WO[2] > X_WO.translation()[2] + 0.15, p_WO  # lifted off the table
    assert np.linalg.norm(X_WG.inverse() @ p_WO - [0, 0.095, 0]) < 0.03  # still in the hand
    context = station.GetMyContextFromRoot(simulator.get_context())
    assert station.GetOutputPort("wsg_state_measured").Eval(context)[0] > 0.05  # not closed on air


@pytest.mark.parametrize("name", ["cabinet", "clutter_bins"])
def test_shipped_scenarios_build_and_rest(name):
    """The shipped scenarios build, and after 1 s nothing has fallen or flown off."""
    s = LoadScenario(filename=name)
    s.cameras = []
    station = MakeManipulationStation(s)
    plant = station.plant()
    start = plant.CreateDefaultContext()
    simulator, _ = run_holding(station, 1.0)
    end = plant.GetMyContextFromRoot(simulator.get_context())
    for m in s.manipulands:
        body = station.manipuland_bodies()[m.instance_name]
        p0 = plant.EvalBodyPoseInWorld(start, body).translation()
        p1 = plant.EvalBodyPoseInWorld(end, body).translation()
        assert p1[2] > 0.0, (m.model, p1)
        if name == "cabinet":  # placed at rest: they stay put
            assert np.linalg.norm(p1 - p0) < 0.01, (m.model, p0, p1)


def test_a_missing_model_file_is_a_clear_error(tmp_path, monkeypatch):
    import manipulation.station.station as station_module

    monkeypatch.setattr(station_module, "models_dir", lambda: str(tmp_path))
    with pytest.raises(FileNotFoundError, match="package://manipulation/iiwa/iiwa7.sdf is missing"):
        MakeManipulationStation(scenario())


def test_cameras_render_only_when_their_ports_are_evaluated():
    """Cameras add no state and no events: nothing samples (renders) an image unless one of
    their ports is evaluated, so a simulation with unread cameras steps exactly as one without."""

    def run(cameras):
        data = {"setup": "cabinet"} if cameras is None else {"setup": "cabinet", "cameras": cameras}
        station = MakeManipulationStation(LoadScenario(data=data))
        assert len(station.camera_names()) == (3 if cameras is None else 0)
        context = station.CreateDefaultContext()
        shape = (
            context.num_discrete_state_groups(),
            context.num_abstract_states(),
            context.num_continuous_states(),
        )
        simulator, _ = run_holding(station, 0.5)
        plant = station.plant()
        state = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(simulator.get_context()))
        return shape, simulator.get_num_steps_taken(), state

    (shape3, steps3, state3), (shape0, steps0, state0) = run(None), run([])
    assert shape3 == shape0 and steps3 == steps0
    assert np.array_equal(state3, state0)


def test_the_controller_plant_is_the_arm_with_the_gripper_as_payload():
    station = MakeManipulationStation(scenario())
    cp = station.controller_plant()
    assert cp.num_positions() == 7 and cp.HasModelInstanceNamed("iiwa")
    plant = station.plant()
    q = iiwa_initial_position(station.scenario)
    c, cc = plant.CreateDefaultContext(), cp.CreateDefaultContext()
    cp.SetPositions(cc, q)
    X_WG = plant.CalcRelativeTransform(c, plant.world_frame(), plant.GetFrameByName("body"))
    X_WP = cp.CalcRelativeTransform(
        cc, cp.world_frame(), cp.GetBodyByName("wsg_payload").body_frame()
    )
    assert X_WG.IsNearlyEqualTo(X_WP, 1e-12)
