"""Chapter 1's feedback loop as library code: one robot joint (a LinearSystem), Drake's PID
controller behind the chapter's controller ports, and the loop that wires a controller to the
joint, with a constant disturbance torque and, optionally, a velocity estimator between the
joint's position and the controller.

The joint is the chapter's rotor, J v' = u - b v, q' = v, with its whole state [q, v] measured.
A controller of this loop has the ports of the chapter's `PdController`: inputs `reference`
(q_r, n) and `measured_state` ([q, v], 2n), output `command` (u, n). A velocity estimator has
input `position` (q, n) and output `velocity` (an estimate of v, n).

It imports Drake only, so that every floor (and the exercises) can use it.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.controllers import PidController
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    Adder,
    ConstantVectorSource,
    LinearSystem,
    LogVectorOutput,
    MatrixGain,
    Multiplexer,
)

JOINT_INERTIA = 1.0  # kg m^2, the chapter's J
JOINT_FRICTION = 0.5  # N m s/rad, the chapter's b


def MakeJoint(J: float = JOINT_INERTIA, b: float = JOINT_FRICTION) -> LinearSystem:
    """The chapter's joint: state x = [q, v], input the torque u, output y = x."""
    A = [[0.0, 1.0], [0.0, -b / J]]
    B = [[0.0], [1.0 / J]]
    return LinearSystem(A, B, C=np.eye(2), D=np.zeros((2, 1)))


def MakePidController(kp, ki, kd):
    """Drake's PidController behind the chapter's controller ports: a Diagram with inputs
    `reference` (q_r, n) and `measured_state` ([q, v], 2n) and output `command`,
    u = kp (q_r - q) + ki z - kd v, whose continuous state z (n) is the integral of the
    position error q_r - q (zero in a fresh context). With ki = 0 it is the chapter's PD law.

    .. pydrake_system::

        name: pid_controller
        input_ports:
        - reference
        - measured_state
        output_ports:
        - command
    """
    kp, ki, kd = (np.asarray(g, dtype=float).reshape(-1) for g in (kp, ki, kd))
    n = kp.size
    builder = DiagramBuilder()
    pid = builder.AddNamedSystem("pid", PidController(kp, ki, kd))
    # The desired state is [q_r, 0]: the damping acts on the measured velocity alone.
    desired = builder.AddNamedSystem(
        "desired_state", MatrixGain(np.vstack([np.eye(n), 0 * np.eye(n)]))
    )
    builder.Connect(desired.get_output_port(), pid.get_input_port_desired_state())
    builder.ExportInput(desired.get_input_port(), "reference")
    builder.ExportInput(pid.get_input_port_estimated_state(), "measured_state")
    builder.ExportOutput(pid.get_output_port_control(), "command")
    diagram = builder.Build()
    diagram.set_name("pid_controller")
    return diagram


class VelocityEstimator(LeafSystem):
    """Estimates n joints' velocities from their positions, sampled every h seconds: the finite
    difference d = (q - q_prev) / h through a first-order low-pass filter of time constant tau,
    v <- v + alpha (d - v), alpha = h / (tau + h) (tau v' + v = d, discretized backward). The
    first update starts from the first position (so its velocity is zero), and the output is
    the filter's state: it changes only at the updates (no direct feedthrough).

    .. pydrake_system::

        name: VelocityEstimator
        input_ports:
        - position
        output_ports:
        - velocity
    """

    def __init__(self, n: int, h: float, tau: float):
        super().__init__()
        self._h = float(h)
        self._alpha = self._h / (float(tau) + self._h)
        self._position = self.DeclareVectorInputPort("position", n)
        self._last = self.DeclareDiscreteState(n)  # the position at the last update
        self._estimate = self.DeclareDiscreteState(n)
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareStateOutputPort("velocity", self._estimate)

    def _start(self, context, state):
        state.get_mutable_vector(self._last).SetFromVector(self._position.Eval(context))
        state.get_mutable_vector(self._estimate).SetZero()

    def _update(self, context, state):
        now = self._position.Eval(context)
        d = (now - context.get_discrete_state(self._last).value()) / self._h
        v = context.get_discrete_state(self._estimate).value()
        state.get_mutable_vector(self._estimate).SetFromVector(v + self._alpha * (d - v))
        state.get_mutable_vector(self._last).SetFromVector(now)


def MakeJointLoop(
    controller,
    q_r: float = 1.0,
    disturbance: float = 0.0,
    estimator=None,
    log_period: float = 0.01,
    J: float = JOINT_INERTIA,
    b: float = JOINT_FRICTION,
):
    """The chapter's loop around `controller` (a System with the controller ports above, for one
    joint): a constant reference q_r (rad), a constant disturbance torque (N m) added to the
    command, and with `estimator` (a System with the estimator ports, for one joint) the
    controller's measured velocity is the estimate from the joint's position alone. Returns
    (diagram, logger), the logger recording the joint's true state [q, v] every `log_period` s.
    """
    builder = DiagramBuilder()
    reference = builder.AddNamedSystem("reference", ConstantVectorSource([float(q_r)]))
    controller = builder.AddNamedSystem("controller", controller)
    joint = builder.AddNamedSystem("joint", MakeJoint(J, b))
    torque = builder.AddNamedSystem("torque", Adder(2, 1))
    load = builder.AddNamedSystem("disturbance", ConstantVectorSource([float(disturbance)]))
    builder.Connect(reference.get_output_port(), controller.GetInputPort("reference"))
    builder.Connect(controller.GetOutputPort("command"), torque.get_input_port(0))
    builder.Connect(load.get_output_port(), torque.get_input_port(1))
    builder.Connect(torque.get_output_port(), joint.get_input_port())
    if estimator is None:
        builder.Connect(joint.get_output_port(), controller.GetInputPort("measured_state"))
    else:
        estimator = builder.AddNamedSystem("velocity_estimator", estimator)
        sensor = builder.AddNamedSystem("position_sensor", MatrixGain(np.array([[1.0, 0.0]])))
        measured = builder.AddNamedSystem("measured_state", Multiplexer([1, 1]))
        builder.Connect(joint.get_output_port(), sensor.get_input_port())
        builder.Connect(sensor.get_output_port(), estimator.GetInputPort("position"))
        builder.Connect(sensor.get_output_port(), measured.get_input_port(0))
        builder.Connect(estimator.GetOutputPort("velocity"), measured.get_input_port(1))
        builder.Connect(measured.get_output_port(), controller.GetInputPort("measured_state"))
    logger = LogVectorOutput(joint.get_output_port(), builder, publish_period=log_period)
    logger.set_name("logger")
    diagram = builder.Build()
    diagram.set_name("joint_loop")
    return diagram, logger
