"""Teleoperation of the simulated station from MeshCat: six sliders (roll, pitch, yaw, x, y, z)
give the gripper's pose, Drake's differential IK turns it into the iiwa's position command, and
a button opens and closes the gripper (chapter 2).

`MakeTeleopDiagram` wires them around a ManipulationStation; `GripperButton` is the button.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource
from pydrake.visualization import MeshcatPoseSliders

from manipulation.station.diff_ik import gripper_frame, gripper_pose
from manipulation.station.scenario import (
    WSG_FORCE_LIMIT,
    WSG_MAX_OPENING,
    iiwa_initial_position,
)
from manipulation.station.station import ManipulationStation

GRIPPER_BUTTON = "Open/Close gripper"
GRIPPER_KEY = "Space"  # the button's keyboard shortcut in MeshCat's page
DIFF_IK_TIME_STEP = 0.005  # s, the integrator's period
# How far the pose sliders reach about the gripper's start (rad for roll/pitch/yaw, m for x/y/z).
SLIDER_REACH = np.array([np.pi, np.pi, np.pi, 0.3, 0.3, 0.3])


class GripperButton(LeafSystem):
    """A MeshCat button that toggles the gripper: its command is open until the first click,
    closed after it, open again after the second, and so on.

    .. pydrake_system::

        name: GripperButton
        output_ports:
        - wsg_position

    ``wsg_position`` (1, m) is the WSG's commanded finger separation. `Delete()` removes the
    button from MeshCat.
    """

    def __init__(self, meshcat, open_width=WSG_MAX_OPENING, closed_width=0.0, name=GRIPPER_BUTTON):
        super().__init__()
        self._meshcat = meshcat
        self._name = name
        self._widths = (float(open_width), float(closed_width))
        meshcat.AddButton(name, GRIPPER_KEY)
        self.DeclareVectorOutputPort("wsg_position", 1, self._calc)

    def clicks(self) -> int:
        return self._meshcat.GetButtonClicks(self._name)

    def _calc(self, context, output):
        output.SetFromVector([self._widths[self.clicks() % 2]])

    def Delete(self):
        self._meshcat.DeleteButton(self._name)


class Teleop(NamedTuple):
    """What MakeTeleopDiagram built: the diagram and the parts a notebook reads or removes."""

    diagram: object
    station: ManipulationStation
    sliders: MeshcatPoseSliders
    button: GripperButton
    X_WG_start: RigidTransform

    def Delete(self):
        """Removes the sliders and the button from MeshCat."""
        self.sliders.Delete()
        self.button.Delete()


def MakeTeleopDiagram(station: ManipulationStation, meshcat) -> Teleop:
    """The station (simulated, drawn in `meshcat`) commanded from MeshCat: the pose sliders'
    X_WG through differential IK (on the iiwa driver's model, G being the gripper) to
    `iiwa_position`, and the GripperButton to `wsg_position`. The sliders start at G's pose at
    the scenario's initial arm position."""
    if station.hardware:
        raise ValueError("MakeTeleopDiagram needs a simulated station (hardware=False)")
    plant = station.controller_plant()
    q0 = iiwa_initial_position(station.scenario)
    X_WG_start = gripper_pose(plant, q0)
    builder = DiagramBuilder()
    builder.AddNamedSystem("station", station)
    start = np.concatenate(
        [X_WG_start.rotation().ToRollPitchYaw().vector(), X_WG_start.translation()]
    )
    sliders = builder.AddNamedSystem(
        "pose_sliders",
        MeshcatPoseSliders(
            meshcat,
            initial_pose=X_WG_start,
            lower_limit=start - SLIDER_REACH,
            upper_limit=start + SLIDER_REACH,
        ),
    )
    parameters = DifferentialInverseKinematicsParameters(
        plant.num_positions(), plant.num_velocities()
    )
    parameters.set_time_step(DIFF_IK_TIME_STEP)
    parameters.set_joint_position_limits(
        (plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits())
    )
    velocity_limits = plant.GetVelocityUpperLimits()
    parameters.set_joint_velocity_limits((-velocity_limits, velocity_limits))
    diff_ik = builder.AddNamedSystem(
        "diff_ik",
        DifferentialInverseKinematicsIntegrator(
            plant,
            plant.world_frame(),
            gripper_frame(plant),
            DIFF_IK_TIME_STEP,
            parameters,
        ),
    )
    builder.Connect(sliders.get_output_port(), diff_ik.GetInputPort("X_AE_desired"))
    builder.Connect(
        station.GetOutputPort("iiwa_state_estimated"), diff_ik.GetInputPort("robot_state")
    )
    builder.Connect(diff_ik.GetOutputPort("joint_positions"), station.GetInputPort("iiwa_position"))
    button = builder.AddNamedSystem("gripper_button", GripperButton(meshcat))
    builder.Connect(button.get_output_port(), station.GetInputPort("wsg_position"))
    for port, value in (
        ("iiwa_feedforward_torque", np.zeros(7)),
        ("wsg_force_limit", [WSG_FORCE_LIMIT]),
    ):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), station.GetInputPort(port))
    diagram = builder.Build()
    diagram.set_name("teleop")
    return Teleop(diagram, station, sliders, button, X_WG_start)


__all__ = ["GRIPPER_BUTTON", "GripperButton", "MakeTeleopDiagram", "Teleop"]
