"""The hardware station over LCM, against the simulated station behind Drake's LCM drivers."""

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from manipulation.station import (
    HARDWARE_INPUT_PORTS,
    HARDWARE_OUTPUT_PORTS,
    LoadScenario,
    MakeManipulationStation,
    MakeSimulatedRobot,
    camera_ports,
    iiwa_initial_position,
)

CAMERA = {
    "name": "top",
    "pose": {"xyz": [0.4, 0.3, 1.0], "look_at": [0.4, 0.3, 0.0]},
    "intrinsics": {"width": 160, "height": 120, "fx": 154, "fy": 154},
    "rate": 10,
}


def test_hardware_station_has_the_hardware_ports_only():
    s = LoadScenario(data={"setup": "cabinet", "cameras": [CAMERA]})
    hw = MakeManipulationStation(s, hardware=True, lcm=DrakeLcm("memq://"), wait_for_robot=0)
    inputs = {hw.get_input_port(i).get_name() for i in range(hw.num_input_ports())}
    outputs = {hw.get_output_port(i).get_name() for i in range(hw.num_output_ports())}
    assert inputs == set(HARDWARE_INPUT_PORTS)
    assert outputs == set(HARDWARE_OUTPUT_PORTS) | set(camera_ports("top", simulation=False))
    sim = MakeManipulationStation(s)
    for name, size in {**HARDWARE_INPUT_PORTS}.items():
        assert hw.GetInputPort(name).size() == sim.GetInputPort(name).size() == size
    for name, size in HARDWARE_OUTPUT_PORTS.items():
        assert hw.GetOutputPort(name).size() == sim.GetOutputPort(name).size() == size


def test_commands_and_status_round_trip_over_memq():
    s = LoadScenario(data={"setup": "cabinet", "cameras": [CAMERA]})
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    # The simulated robot is in this same diagram: it can only answer once the simulation runs.
    hw = builder.AddSystem(MakeManipulationStation(s, hardware=True, lcm=lcm, wait_for_robot=0))
    robot = builder.AddSystem(MakeSimulatedRobot(s, lcm))
    q_command = iiwa_initial_position(s) + np.array([0.1, -0.1, 0.1, 0.1, -0.1, 0.1, 0.2])
    for name, value in (
        ("iiwa_position", q_command),
        ("iiwa_feedforward_torque", np.zeros(7)),
        ("wsg_position", [0.04]),
        ("wsg_force_limit", [40.0]),
    ):
        builder.Connect(
            builder.AddSystem(ConstantVectorSource(np.asarray(value, float))).get_output_port(),
            hw.GetInputPort(name),
        )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(2.5)
    root = simulator.get_context()
    hw_context = hw.GetMyContextFromRoot(root)
    station = robot.GetSubsystemByName("station")
    sim_context = station.GetMyContextFromRoot(root)

    # The command reached the simulated driver ...
    np.testing.assert_allclose(
        station.GetOutputPort("iiwa_position_commanded").Eval(sim_context), q_command, atol=1e-9
    )
    # ... the arm went there ...
    q_sim = station.GetOutputPort("iiwa_position_measured").Eval(sim_context)
    assert np.max(np.abs(q_sim - q_command)) < 2e-3
    # ... and its status came back (one status period old at most).
    q_hw = hw.GetOutputPort("iiwa_position_measured").Eval(hw_context)
    assert np.max(np.abs(q_hw - q_sim)) < 1e-3
    np.testing.assert_allclose(
        hw.GetOutputPort("iiwa_position_commanded").Eval(hw_context), q_command, atol=1e-9
    )
    np.testing.assert_allclose(hw.GetOutputPort("iiwa_state_estimated").Eval(hw_context)[:7], q_hw)
    for name in ("iiwa_velocity_estimated", "iiwa_torque_measured", "iiwa_torque_commanded"):
        np.testing.assert_allclose(
            hw.GetOutputPort(name).Eval(hw_context),
            station.GetOutputPort(name).Eval(sim_context),
            atol=0.5,
        )
    # The gripper: commanded over LCM, its width comes back over LCM.
    width_sim = station.GetOutputPort("wsg_state_measured").Eval(sim_context)[0]
    width_hw = hw.GetOutputPort("wsg_state_measured").Eval(hw_context)[0]
    assert abs(width_sim - 0.04) < 2e-3 and abs(width_hw - width_sim) < 1e-3
    # A camera image arrives decoded, the same size and content as the simulation's.
    rgb_hw = hw.GetOutputPort("camera_top_rgb_image").Eval(hw_context)
    depth_hw = hw.GetOutputPort("camera_top_depth_image").Eval(hw_context)
    depth_sim = station.GetOutputPort("camera_top_depth_image").Eval(sim_context)
    assert (rgb_hw.width(), rgb_hw.height()) == (160, 120)
    centre_hw, centre_sim = depth_hw.data[60, 80, 0], depth_sim.data[60, 80, 0]
    assert abs(centre_hw - centre_sim) < 1e-3 and 0.9 < centre_sim < 1.1


def test_without_a_robot_initialisation_fails_instead_of_reporting_zero_angles():
    """Before the first status message, Drake's receiver reports q = 0; nothing may latch that."""
    import pytest
    from pydrake.systems.analysis import Simulator

    s = LoadScenario(data={"setup": "cabinet", "cameras": []})
    hw = MakeManipulationStation(s, hardware=True, lcm=DrakeLcm("memq://"), wait_for_robot=0.2)
    simulator = Simulator(hw)
    context = simulator.get_mutable_context()
    for name, size in HARDWARE_INPUT_PORTS.items():
        hw.GetInputPort(name).FixValue(hw.GetMyContextFromRoot(context), np.zeros(size))
    with pytest.raises(
        RuntimeError, match="Timed out without receiving any message on channel IIWA_STATUS"
    ):
        simulator.Initialize()
