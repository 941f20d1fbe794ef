"""Differential inverse kinematics by the Jacobian's pseudo-inverse: moving the gripper frame G
with a spatial velocity instead of the arm with joint positions.

`PseudoInverseController` turns a desired spatial velocity of G in the world, V_WG = [w_WG;
v_WG] (Drake's order: angular first), into the iiwa's joint velocities v = J_G⁺ V_WG, where
J_G is the Jacobian of G's spatial velocity, measured and expressed in W, with respect to the
iiwa's seven joint velocities, and ⁺ the Moore-Penrose pseudo-inverse: of the joint velocities
that achieve V_WG the shortest, and where none does (at a singular pose) the one that comes
closest. An `Integrator` turns the velocities into the position command.

`GripperVelocitySource` makes V_WG from a task-space plan X_WG(t) (a `PiecewisePose`): the
plan's own velocity plus a proportional pull towards the plan's pose, so that the integrated
arm does not drift off it. `MakeDiffIkTrackingDiagram` wires the three, on the arm alone
(`MakeArmPlant`: the iiwa and the WSG, kinematics only, the integrator's output standing in for
the measured joints) or around a station. A PlanData task-space plan is such a plan:
`PiecewisePose(plan.p_traj, plan.R_traj)`.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import LoadModelDirectivesFromString, Parser, ProcessModelDirectives
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, Integrator
from pydrake.trajectories import PiecewisePose

from manipulation.models import add_package_paths
from manipulation.station.station import SETUP_DIR

NUM_IIWA_JOINTS = 7
# The pull towards the plan's pose (1/s): an error decays as exp(-GAIN t).
TRACKING_GAIN = 2.0


def MakeArmPlant() -> MultibodyPlant:
    """The station's robot alone, the iiwa with the WSG on its flange (the station's
    `robot.dmd.yaml`), as a finalized continuous MultibodyPlant for kinematics."""
    plant = MultibodyPlant(time_step=0.0)
    parser = Parser(plant)
    add_package_paths(parser)
    text = (SETUP_DIR / "robot.dmd.yaml").read_text()
    ProcessModelDirectives(LoadModelDirectivesFromString(text), plant, parser)
    plant.Finalize()
    return plant


def gripper_frame(plant: MultibodyPlant):
    """G, the WSG's `body` frame of `plant`: of its "wsg" instance (MakeArmPlant's, the
    station's), or of the iiwa driver's model, whose welded "wsg_payload" has that frame."""
    if plant.HasModelInstanceNamed("wsg"):
        return plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
    return plant.GetFrameByName("wsg_payload")


def iiwa_velocity_columns(plant: MultibodyPlant) -> np.ndarray:
    """The indices of the iiwa's joint velocities in `plant`'s velocity vector."""
    iiwa = plant.GetModelInstanceByName("iiwa")
    index = np.arange(plant.num_velocities(), dtype=float)
    return plant.GetVelocitiesFromArray(iiwa, index).astype(int)


class PseudoInverseController(LeafSystem):
    """The iiwa's joint velocities that move the gripper frame G with a desired spatial
    velocity: v = J_G⁺ V_WG_desired (see the module docstring).

    .. pydrake_system::

        name: PseudoInverseController
        input_ports:
        - V_WG_desired
        - iiwa_position_measured
        output_ports:
        - iiwa_velocity_command

    - `V_WG_desired` (6: rad/s, m/s): [w_WG; v_WG], G's angular then translational velocity in W.
    - `iiwa_position_measured` (7, rad): where the Jacobian is computed.
    - `iiwa_velocity_command` (7, rad/s).

    `plant` is a finalized MultibodyPlant with model instances "iiwa" and "wsg" (the arm plant,
    or a station's plant); its other positions stay at their defaults.
    """

    def __init__(self, plant: MultibodyPlant):
        super().__init__()
        self._plant = plant
        self._iiwa = plant.GetModelInstanceByName("iiwa")
        self._G = gripper_frame(plant)
        self._W = plant.world_frame()
        self._columns = iiwa_velocity_columns(plant)
        # A context of our own for the kinematics (overwritten before every use).
        self._plant_context = plant.CreateDefaultContext()
        self._V = self.DeclareVectorInputPort("V_WG_desired", 6)
        self._q = self.DeclareVectorInputPort("iiwa_position_measured", NUM_IIWA_JOINTS)
        self.DeclareVectorOutputPort("iiwa_velocity_command", NUM_IIWA_JOINTS, self.CalcOutput)

    def CalcOutput(self, context, output):
        J_G = self.Jacobian(self._q.Eval(context))
        output.SetFromVector(np.linalg.pinv(J_G) @ self._V.Eval(context))

    def Jacobian(self, q) -> np.ndarray:
        """J_G at the iiwa's joints q: G's spatial velocity in W per joint velocity (6 x 7)."""
        self._plant.SetPositions(self._plant_context, self._iiwa, q)
        J = self._plant.CalcJacobianSpatialVelocity(
            self._plant_context, JacobianWrtVariable.kV, self._G, np.zeros(3), self._W, self._W
        )
        return J[:, self._columns]


def pose_error(X_WD: RigidTransform, X_WG: RigidTransform) -> np.ndarray:
    """[angle * axis; p_WD - p_WG] in W: the rotation and translation that take G to D."""
    aa = (X_WD.rotation() @ X_WG.rotation().inverse()).ToAngleAxis()
    return np.concatenate([aa.axis() * aa.angle(), X_WD.translation() - X_WG.translation()])


class GripperVelocitySource(LeafSystem):
    """The spatial velocity that follows a task-space plan X_WG(t): the plan's velocity plus
    `gain` times G's pose error (see `pose_error`), from G's pose at the measured joints.
    Before the plan's start and after its end the plan's pose there is held (velocity 0).

    .. pydrake_system::

        name: GripperVelocitySource
        input_ports:
        - iiwa_position_measured
        output_ports:
        - V_WG_desired
    """

    def __init__(self, plant: MultibodyPlant, X_WG: PiecewisePose, gain: float = TRACKING_GAIN):
        super().__init__()
        self._plant = plant
        self._iiwa = plant.GetModelInstanceByName("iiwa")
        self._G = gripper_frame(plant)
        self._X_WG = X_WG
        self._gain = float(gain)
        self._plant_context = plant.CreateDefaultContext()
        self._q = self.DeclareVectorInputPort("iiwa_position_measured", NUM_IIWA_JOINTS)
        self.DeclareVectorOutputPort("V_WG_desired", 6, self.CalcOutput)

    def CalcOutput(self, context, output):
        t = context.get_time()
        start, end = self._X_WG.start_time(), self._X_WG.end_time()
        X_WD = self._X_WG.GetPose(float(np.clip(t, start, end)))
        V_ff = self._X_WG.GetVelocity(t) if start <= t <= end else np.zeros(6)
        self._plant.SetPositions(self._plant_context, self._iiwa, self._q.Eval(context))
        X_now = self._G.CalcPoseInWorld(self._plant_context)
        output.SetFromVector(np.asarray(V_ff).reshape(6) + self._gain * pose_error(X_WD, X_now))


def MakeDiffIkTrackingDiagram(
    controller: LeafSystem,
    X_WG: PiecewisePose,
    q0,
    plant: MultibodyPlant | None = None,
    station=None,
    gain: float = TRACKING_GAIN,
) -> Diagram:
    """A diagram in which `controller` (a PseudoInverseController, or one with its ports)
    follows the plan `X_WG`: a GripperVelocitySource gives `V_WG_desired`, and an Integrator
    (initial value `q0`, 7) integrates `iiwa_velocity_command` into the joint positions.

    Without `station`, the integrator's output is the arm's position (the arm alone, kinematics
    only: `plant`, default MakeArmPlant()), exported as `iiwa_position`. With `station` (a
    ManipulationStation whose arm starts at `q0`), it commands the station's `iiwa_position`,
    the station's `iiwa_position_measured` is what the controller and the source read, and
    the gripper is held open.
    """
    plant = MakeArmPlant() if plant is None else plant
    builder = DiagramBuilder()
    ctrl = builder.AddNamedSystem("controller", controller)
    source = builder.AddNamedSystem("desired_velocity", GripperVelocitySource(plant, X_WG, gain))
    integrator = builder.AddNamedSystem("integrator", Integrator(NUM_IIWA_JOINTS))
    integrator.set_default_integral_value(np.asarray(q0, dtype=float))
    builder.Connect(source.GetOutputPort("V_WG_desired"), ctrl.GetInputPort("V_WG_desired"))
    builder.Connect(ctrl.GetOutputPort("iiwa_velocity_command"), integrator.get_input_port())
    if station is None:
        measured = integrator.get_output_port()
    else:
        builder.AddNamedSystem("station", station)
        builder.Connect(integrator.get_output_port(), station.GetInputPort("iiwa_position"))
        for name, value in (
            ("iiwa_feedforward_torque", np.zeros(NUM_IIWA_JOINTS)),
            ("wsg_position", [0.1]),
            ("wsg_force_limit", [40.0]),
        ):
            constant = builder.AddNamedSystem(name, ConstantVectorSource(value))
            builder.Connect(constant.get_output_port(), station.GetInputPort(name))
        measured = station.GetOutputPort("iiwa_position_measured")
    builder.Connect(measured, ctrl.GetInputPort("iiwa_position_measured"))
    builder.Connect(measured, source.GetInputPort("iiwa_position_measured"))
    builder.ExportOutput(integrator.get_output_port(), "iiwa_position")
    return builder.Build()


def gripper_pose(plant: MultibodyPlant, q, context=None) -> RigidTransform:
    """X_WG at the iiwa's joint positions `q` (7), on MakeArmPlant's plant or the station's
    controller_plant (the driver's model)."""
    context = plant.CreateDefaultContext() if context is None else context
    plant.SetPositions(context, plant.GetModelInstanceByName("iiwa"), np.asarray(q, dtype=float))
    return gripper_frame(plant).CalcPoseInWorld(context)


__all__ = [
    "GripperVelocitySource",
    "MakeArmPlant",
    "MakeDiffIkTrackingDiagram",
    "PseudoInverseController",
    "TRACKING_GAIN",
    "gripper_frame",
    "gripper_pose",
    "iiwa_velocity_columns",
    "pose_error",
]
