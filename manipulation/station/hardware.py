"""The station's hardware interface over LCM, and a simulated robot that answers it.

`MakeHardwareStation` builds a Diagram with exactly the hardware ports of the simulated station
(`ports.py`), made of Drake's iiwa and WSG command senders and status receivers and Drake's
camera-image decoder, talking LCM. On the lab's robot those messages come from the real drivers.

`MakeSimulatedRobot` is the other end: the simulated station behind Drake's LCM command
receivers and status senders, as the real drivers would be. Run both over an in-memory LCM
(`DrakeLcm("memq://")`) to test a full-stack diagram against the real interface.
"""

from __future__ import annotations

from drake import (
    lcmt_iiwa_command,
    lcmt_iiwa_status,
    lcmt_image_array,
    lcmt_schunk_wsg_command,
    lcmt_schunk_wsg_status,
)
from pydrake.lcm import DrakeLcm
from pydrake.manipulation import (
    IiwaCommandReceiver,
    IiwaCommandSender,
    IiwaStatusReceiver,
    IiwaStatusSender,
    SchunkWsgCommandReceiver,
    SchunkWsgCommandSender,
    SchunkWsgStatusReceiver,
    SchunkWsgStatusSender,
    kIiwaLcmStatusPeriod,
)
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer
from pydrake.systems.sensors import ImageToLcmImageArrayT, LcmImageArrayToImages, PixelType

from manipulation.station import ports
from manipulation.station.scenario import Scenario, scenario_cameras
from manipulation.station.station import MakeSimulatedStation, ManipulationStation

IIWA_COMMAND, IIWA_STATUS = "IIWA_COMMAND", "IIWA_STATUS"
WSG_COMMAND, WSG_STATUS = "SCHUNK_WSG_COMMAND", "SCHUNK_WSG_STATUS"
WSG_STATUS_PERIOD = 0.05  # the WSG firmware's status rate


def _publisher(channel, lcm_type, lcm, period):
    # The C++ serializer, because Drake's senders and receivers are C++ Systems.
    return LcmPublisherSystem.Make(
        channel, lcm_type, lcm, publish_period=period, use_cpp_serializer=True
    )


def _subscriber(channel, lcm_type, lcm, wait=0.0):
    return LcmSubscriberSystem.Make(
        channel,
        lcm_type,
        lcm,
        use_cpp_serializer=True,
        wait_for_message_on_initialization_timeout=wait,
    )


def camera_channel(name: str) -> str:
    return f"DRAKE_RGBD_CAMERA_IMAGES_{name}"


def MakeHardwareStation(scenario: Scenario, meshcat=None, lcm=None, wait_for_robot=10.0):
    """The hardware ports of the station, over LCM. `meshcat` is not drawn on: a real station
    has no simulated scene to show.

    Until the first IIWA_STATUS arrives, Drake's status receiver reports all-zero joint angles,
    and a controller that latched those would drive the arm straight up. So initialising a
    simulation of this diagram waits up to `wait_for_robot` seconds (wall clock) for the first
    iiwa and WSG status messages and raises if none comes. Pass 0 only when the robot's
    messages can arrive later in the same simulation (an in-process simulated robot)."""
    lcm = lcm or DrakeLcm()
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))

    # iiwa: commands out, status in.
    command_sender = builder.AddNamedSystem("iiwa_command_sender", IiwaCommandSender())
    command_pub = builder.AddNamedSystem(
        "iiwa_command_publisher",
        _publisher(IIWA_COMMAND, lcmt_iiwa_command, lcm, period=kIiwaLcmStatusPeriod),
    )
    builder.Connect(command_sender.get_output_port(), command_pub.get_input_port())
    builder.ExportInput(command_sender.get_position_input_port(), "iiwa_position")
    builder.ExportInput(command_sender.get_torque_input_port(), "iiwa_feedforward_torque")
    status_sub = builder.AddNamedSystem(
        "iiwa_status_subscriber",
        _subscriber(IIWA_STATUS, lcmt_iiwa_status, lcm, wait=wait_for_robot),
    )
    status = builder.AddNamedSystem("iiwa_status_receiver", IiwaStatusReceiver())
    builder.Connect(status_sub.get_output_port(), status.get_input_port())
    for name in (
        "position_commanded",
        "position_measured",
        "velocity_estimated",
        "torque_commanded",
        "torque_measured",
        "torque_external",
    ):
        builder.ExportOutput(status.GetOutputPort(name), f"iiwa_{name}")
    mux = builder.AddNamedSystem("iiwa_state", Multiplexer([7, 7]))
    builder.Connect(status.get_position_measured_output_port(), mux.get_input_port(0))
    builder.Connect(status.get_velocity_estimated_output_port(), mux.get_input_port(1))
    builder.ExportOutput(mux.get_output_port(), "iiwa_state_estimated")

    # WSG: commands out, status in.
    wsg_sender = builder.AddNamedSystem("wsg_command_sender", SchunkWsgCommandSender())
    wsg_pub = builder.AddNamedSystem(
        "wsg_command_publisher",
        _publisher(WSG_COMMAND, lcmt_schunk_wsg_command, lcm, period=WSG_STATUS_PERIOD),
    )
    builder.Connect(wsg_sender.get_output_port(), wsg_pub.get_input_port())
    builder.ExportInput(wsg_sender.get_position_input_port(), "wsg_position")
    builder.ExportInput(wsg_sender.get_force_limit_input_port(), "wsg_force_limit")
    wsg_sub = builder.AddNamedSystem(
        "wsg_status_subscriber",
        _subscriber(WSG_STATUS, lcmt_schunk_wsg_status, lcm, wait=wait_for_robot),
    )
    wsg_status = builder.AddNamedSystem("wsg_status_receiver", SchunkWsgStatusReceiver())
    builder.Connect(wsg_sub.get_output_port(), wsg_status.get_input_port(0))
    builder.ExportOutput(wsg_status.get_state_output_port(), "wsg_state_measured")
    builder.ExportOutput(wsg_status.get_force_output_port(), "wsg_force_measured")

    # Cameras: image arrays in, decoded to the same image ports as the simulation's.
    for camera in scenario_cameras(scenario):
        sub = builder.AddNamedSystem(
            f"camera_{camera.name}_subscriber",
            _subscriber(camera_channel(camera.name), lcmt_image_array, lcm),
        )
        decode = builder.AddNamedSystem(f"camera_{camera.name}_decoder", LcmImageArrayToImages())
        builder.Connect(sub.get_output_port(), decode.image_array_t_input_port())
        rgb, depth = ports.camera_ports(camera.name, simulation=False)
        builder.ExportOutput(decode.color_image_output_port(), rgb)
        builder.ExportOutput(decode.depth_image_output_port(), depth)

    station = ManipulationStation(builder, scenario, hardware=True, keep_alive=(lcm,))
    station.set_name("hardware_station")
    return station


def MakeSimulatedRobot(scenario: Scenario, lcm, meshcat=None) -> Diagram:
    """The simulated station as a robot on LCM: it obeys IIWA_COMMAND and SCHUNK_WSG_COMMAND and
    publishes IIWA_STATUS, SCHUNK_WSG_STATUS and each camera's images, like the real drivers."""
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeSimulatedStation(scenario, meshcat=meshcat))
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))

    command_sub = builder.AddNamedSystem(
        "iiwa_command_subscriber", _subscriber(IIWA_COMMAND, lcmt_iiwa_command, lcm)
    )
    command = builder.AddNamedSystem("iiwa_command_receiver", IiwaCommandReceiver())
    builder.Connect(command_sub.get_output_port(), command.get_message_input_port())
    # Until the first command arrives the driver holds the arm where it is.
    builder.Connect(
        station.GetOutputPort("iiwa_position_measured"), command.get_position_measured_input_port()
    )
    builder.Connect(
        command.get_commanded_position_output_port(), station.GetInputPort("iiwa_position")
    )
    builder.Connect(
        command.get_commanded_torque_output_port(), station.GetInputPort("iiwa_feedforward_torque")
    )
    status = builder.AddNamedSystem("iiwa_status_sender", IiwaStatusSender())
    for name in (
        "position_commanded",
        "position_measured",
        "velocity_estimated",
        "torque_commanded",
        "torque_measured",
        "torque_external",
    ):
        builder.Connect(station.GetOutputPort(f"iiwa_{name}"), status.GetInputPort(name))
    status_pub = builder.AddNamedSystem(
        "iiwa_status_publisher",
        _publisher(IIWA_STATUS, lcmt_iiwa_status, lcm, period=kIiwaLcmStatusPeriod),
    )
    builder.Connect(status.get_output_port(), status_pub.get_input_port())

    wsg_sub = builder.AddNamedSystem(
        "wsg_command_subscriber", _subscriber(WSG_COMMAND, lcmt_schunk_wsg_command, lcm)
    )
    wsg_command = builder.AddNamedSystem(
        "wsg_command_receiver",
        SchunkWsgCommandReceiver(initial_position=scenario.wsg_initial_position),
    )
    builder.Connect(wsg_sub.get_output_port(), wsg_command.GetInputPort("command_message"))
    builder.Connect(wsg_command.get_position_output_port(), station.GetInputPort("wsg_position"))
    builder.Connect(
        wsg_command.get_force_limit_output_port(), station.GetInputPort("wsg_force_limit")
    )
    wsg_status = builder.AddNamedSystem("wsg_status_sender", SchunkWsgStatusSender())
    builder.Connect(station.GetOutputPort("wsg_state_measured"), wsg_status.get_state_input_port())
    builder.Connect(station.GetOutputPort("wsg_force_measured"), wsg_status.get_force_input_port())
    wsg_pub = builder.AddNamedSystem(
        "wsg_status_publisher",
        _publisher(WSG_STATUS, lcmt_schunk_wsg_status, lcm, period=WSG_STATUS_PERIOD),
    )
    builder.Connect(wsg_status.get_output_port(), wsg_pub.get_input_port())

    _AddCameraPublishers(builder, station, scenario, lcm)

    diagram = builder.Build()
    diagram.set_name("simulated_robot")
    return diagram


def _AddCameraPublishers(builder: DiagramBuilder, station, scenario: Scenario, lcm) -> None:
    """Adds an encoder and an LCM publisher of each of the scenario's cameras' images."""
    for camera in scenario_cameras(scenario):
        # Compressed, as real camera drivers send them; Drake 1.51's decoder also restores only
        # a quarter of an uncompressed float depth image (tests/test_hardware.py checks it).
        encode = builder.AddNamedSystem(
            f"camera_{camera.name}_encoder", ImageToLcmImageArrayT(do_compress=True)
        )
        rgb, depth, _ = ports.camera_ports(camera.name)
        color_in = encode.DeclareImageInputPort[PixelType.kRgba8U]("color")
        depth_in = encode.DeclareImageInputPort[PixelType.kDepth32F]("depth")
        builder.Connect(station.GetOutputPort(rgb), color_in)
        builder.Connect(station.GetOutputPort(depth), depth_in)
        # The camera's rate is the rate at which a real camera driver publishes.
        pub = builder.AddNamedSystem(
            f"camera_{camera.name}_publisher",
            _publisher(
                camera_channel(camera.name), lcmt_image_array, lcm, period=1.0 / camera.rate
            ),
        )
        builder.Connect(encode.image_array_t_msg_output_port(), pub.get_input_port())
