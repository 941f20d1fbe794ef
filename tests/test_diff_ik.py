"""manipulation.station.diff_ik: the pseudo-inverse controller and its tracking diagram, on the
arm alone and around the simulated station."""

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose, PiecewiseQuaternionSlerp

from manipulation.station import DEFAULT_IIWA_POSITION, LoadScenario, MakeManipulationStation
from manipulation.station.diff_ik import (
    MakeArmPlant,
    MakeDiffIkTrackingDiagram,
    PseudoInverseController,
    gripper_pose,
)

Q0 = np.array(DEFAULT_IIWA_POSITION["cabinet"])


def command(system, q, V):
    context = system.CreateDefaultContext()
    system.GetInputPort("V_WG_desired").FixValue(context, V)
    system.GetInputPort("iiwa_position_measured").FixValue(context, q)
    return np.array(system.GetOutputPort("iiwa_velocity_command").Eval(context))


def plan(plant, duration):
    """G up 5 cm and turned 0.2 rad about W's z over `duration`, from its pose at Q0."""
    X0 = gripper_pose(plant, Q0)
    X1 = RigidTransform(
        RotationMatrix.MakeZRotation(0.2) @ X0.rotation(), X0.translation() + [0, 0, 0.05]
    )
    times, zero = [0.0, duration], np.zeros((3, 1))
    p = np.column_stack([X0.translation(), X1.translation()])
    return PiecewisePose(
        PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, p, zero, zero),
        PiecewiseQuaternionSlerp(
            times, [X0.rotation().ToQuaternion(), X1.rotation().ToQuaternion()]
        ),
    )


def test_the_command_achieves_the_velocity_with_the_shortest_joint_velocity():
    plant = MakeArmPlant()
    controller = PseudoInverseController(plant)
    rng = np.random.default_rng(0)
    q, V = Q0 + rng.uniform(-0.3, 0.3, 7), rng.normal(size=6)
    v = command(controller, q, V)
    J = controller.Jacobian(q)
    np.testing.assert_allclose(J @ v, V, atol=1e-9)
    null = np.linalg.svd(J)[2][-1]  # J's null space (rank 6: one direction)
    assert abs(null @ v) < 1e-9
    # On a station's plant (the cabinet's doors too) the same command.
    station = MakeManipulationStation(
        LoadScenario(data={"setup": "cabinet", "cameras": [], "manipulands": []})
    )
    np.testing.assert_allclose(
        command(PseudoInverseController(station.plant()), q, V), v, atol=1e-9
    )


def test_the_station_follows_a_plan_through_the_controller():
    """Around the station, the integrator drives iiwa_position and the driver lags a little."""
    station = MakeManipulationStation(
        LoadScenario(data={"setup": "cabinet", "cameras": [], "manipulands": []})
    )
    plant = MakeArmPlant()
    X_WG = plan(plant, 0.6)
    diagram = MakeDiffIkTrackingDiagram(
        PseudoInverseController(plant), X_WG, Q0, plant=plant, station=station
    )
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.8)
    context = station.GetMyContextFromRoot(simulator.get_context())
    X = gripper_pose(plant, station.GetOutputPort("iiwa_position_measured").Eval(context))
    X_end = X_WG.GetPose(X_WG.end_time())
    assert np.linalg.norm(X.translation() - X_end.translation()) < 0.005
    assert (X.rotation().inverse() @ X_end.rotation()).ToAngleAxis().angle() < 0.02
