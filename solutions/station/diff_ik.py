# ---
# jupyter:
#   autograder:
#     exercise: station/diff_ik
#   jupytext:
#     formats: ipynb,py:percent
#     notebook_metadata_filter: autograder,-jupytext.text_representation.jupytext_version
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Exercise: moving the gripper, not the joints (differential IK)
#
# Chapter 2 moved the arm by hand, one joint slider at a time. That is rarely what we want: we
# think of where the *gripper* should go, "five centimetres up, turning a little", and leave it
# to the arm to work out its joints. The gripper frame $G$ (the frame `body` of the model
# instance `wsg`) moves with a spatial velocity $V_{WG} = [\omega_{WG};\, v_{WG}]$ (Drake's
# order: angular first, then translational, both in the world frame $W$), and its Jacobian
# $J_G(q)$, a 6 x 7 matrix, maps the iiwa's joint velocities to it: $V_{WG} = J_G(q)\,\dot q$.
# Going the other way, from a desired $V_{WG}$ to $\dot q$, is **differential inverse
# kinematics**. With seven joints for six numbers there are many $\dot q$ that do it; the
# Moore-Penrose pseudo-inverse $J_G^+$ picks the shortest, and, where the arm is singular and no
# $\dot q$ does, the one that comes closest.
#
# You write one class, `PseudoInverseController`, in the cell under **Your System**:
# $\dot q = J_G^+(q)\,V_{WG}$. Everything else already works: a task-space plan $X_{WG}(t)$ gives
# the desired velocity (its own velocity, plus a small pull back towards its pose), your System
# turns it into joint velocities, and an `Integrator` turns those into the iiwa's positions. The
# last cell, the **self-check**, scores your System with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it and builds it as `PseudoInverseController(plant)`, `plant` being the
# station's robot alone (`MakeArmPlant()`: the iiwa with the WSG). It checks your ports, then
# evaluates your command at seeded joint positions and desired velocities, and at seeded singular
# poses, and lets your System track three seeded plans of about two seconds each (the same
# diagram as below). Your seeds are your own: they are drawn from your student id.
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | inputs `V_WG_desired` (6), `iiwa_position_measured` (7); output `iiwa_velocity_command` (7) |
# | `achieves` | 3 | the command achieves the desired velocity: $J_G \dot q = V_{WG}$ (within $10^{-4}\,\lvert V\rvert$) |
# | `minimum_norm` | 1.5 | with the shortest $\dot q$: no motion in $J_G$'s null space |
# | `singular` | 1 | at singular poses (the elbow straight), a finite command: the least-squares, minimum-norm one |
# | `tracking` | 3.5 | $G$ along the seeded plans: within 1 mm and 0.01 rad of the plan for full credit |
#
# Your System must be your own: a `LeafSystem` written in this notebook, which does not use the
# course's `PseudoInverseController` (`manipulation/station/diff_ik.py`) or Drake's differential
# IK (`DoDifferentialInverseKinematics`, `DifferentialInverseKinematicsIntegrator`); one that
# wraps or derives from them scores 0.

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose, PiecewiseQuaternionSlerp

from autograder import self_check
from manipulation.station import DEFAULT_IIWA_POSITION
from manipulation.station import diff_ik as course
from manipulation.station.diff_ik import MakeArmPlant, MakeDiffIkTrackingDiagram, gripper_pose
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The diagram you will drop your System into
#
# The plan: from the arm's home pose in the cabinet setup, the gripper rises 10 cm while it
# moves 10 cm towards the cabinet and turns 0.3 rad about the world's vertical, then comes back
# down to the side. A task-space plan is a `PiecewisePose`: a cubic `PiecewisePolynomial` for
# $G$'s position (at rest at both ends) and a `PiecewiseQuaternionSlerp` for its orientation.
# (Chapter 4's task-space `PlanData` holds the same two trajectories, `plan.p_traj` and
# `plan.R_traj`.)

# %%
plant = MakeArmPlant()
q0 = np.array(DEFAULT_IIWA_POSITION["cabinet"])
X_WG0 = gripper_pose(plant, q0)
knots = [
    X_WG0,
    RigidTransform(
        RotationMatrix.MakeZRotation(0.3) @ X_WG0.rotation(),
        X_WG0.translation() + [0.10, 0.0, 0.10],
    ),
    RigidTransform(
        RotationMatrix(RollPitchYaw(0.0, 0.2, -0.2)) @ X_WG0.rotation(),
        X_WG0.translation() + [0.05, 0.10, 0.0],
    ),
]
times = [0.0, 1.5, 3.0]
zero = np.zeros((3, 1))
X_WG_plan = PiecewisePose(
    PiecewisePolynomial.CubicWithContinuousSecondDerivatives(
        times, np.column_stack([X.translation() for X in knots]), zero, zero
    ),
    PiecewiseQuaternionSlerp(times, [X.rotation().ToQuaternion() for X in knots]),
)

# %% [markdown]
# `MakeDiffIkTrackingDiagram` wires the loop: a `GripperVelocitySource` reads the arm's joints
# and outputs `V_WG_desired`, the plan's velocity plus a pull towards the plan's pose (its pose
# error times `TRACKING_GAIN`, per second), the controller turns it into
# `iiwa_velocity_command`, and the `Integrator` (starting at `q0`)
# integrates that into the joint positions. Here the arm is the plant alone, kinematics only:
# the integrator's output *is* where the arm is, so it is also `iiwa_position_measured`. (On the
# station, the integrator's output would go to `iiwa_position` and the measured joints come back
# from the iiwa's driver: the same diagram, with `station=`.)


# %%
def run(make_controller, duration=3.3, period=0.02):
    """G's pose error (position, m; angle, rad) along the plan, sampled every `period`."""
    diagram = MakeDiffIkTrackingDiagram(make_controller(plant), X_WG_plan, q0, plant=plant)
    simulator = Simulator(diagram)
    context = simulator.get_context()
    t = np.arange(0.0, duration, period)
    errors = []
    for ti in t:
        simulator.AdvanceTo(ti)
        X_WG = gripper_pose(plant, diagram.GetOutputPort("iiwa_position").Eval(context))
        X_WD = X_WG_plan.GetPose(min(ti, X_WG_plan.end_time()))
        errors.append(
            [
                np.linalg.norm(X_WD.translation() - X_WG.translation()),
                (X_WD.rotation().inverse() @ X_WG.rotation()).ToAngleAxis().angle(),
            ]
        )
    return diagram, t, np.array(errors)


courses_diagram, t, courses_errors = run(course.PseudoInverseController)
show_port_graph(courses_diagram)

# %% [markdown]
# ## Your System
#
# Write `PseudoInverseController` as a drop-in replacement for the course's:
#
# - **Constructor** `PseudoInverseController(plant)`: `plant` is a finalized `MultibodyPlant` with
#   the model instances `iiwa` and `wsg`. Keep what you need: the plant, the iiwa's model
#   instance (`plant.GetModelInstanceByName("iiwa")`), the gripper frame
#   `G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))`, the world frame, and
#   a plant context of your own (`plant.CreateDefaultContext()`), for the kinematics.
# - **Input ports**: `V_WG_desired` (6: $[\omega_{WG};\, v_{WG}]$, rad/s and m/s, in $W$) and
#   `iiwa_position_measured` (7, rad).
# - **Output port**: `iiwa_velocity_command` (7, rad/s), computed by a method of yours
#   (`self.DeclareVectorOutputPort(name, 7, self.CalcOutput)`).
# - **The command**: put the measured joints in your context
#   (`plant.SetPositions(context, iiwa, q)`), take $G$'s Jacobian there,
#   `plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, G, np.zeros(3), W, W)`
#   (the velocity of $G$'s origin, measured in $W$ and expressed in $W$): its rows are
#   $[\omega; v]$ like $V_{WG}$, and its columns are *all* of the plant's velocities, the iiwa's
#   seven first, then the WSG's two fingers; keep the iiwa's. The command is
#   `np.linalg.pinv(J) @ V`.


# %% tags=["exercise"]
class PseudoInverseController(LeafSystem):
    """The iiwa's joint velocities that move the gripper frame G with the desired spatial
    velocity V_WG: v = pinv(J_G(q)) V_WG.

    .. pydrake_system::

        name: PseudoInverseController
        input_ports:
        - V_WG_desired
        - iiwa_position_measured
        output_ports:
        - iiwa_velocity_command
    """

    def __init__(self, plant):
        super().__init__()
        # BEGIN SOLUTION: keep the plant, the iiwa's model instance, the frames G and W and a plant context of your own; declare the input ports V_WG_desired (6) and iiwa_position_measured (7) and the output port iiwa_velocity_command (7, computed by CalcOutput)
        self._plant = plant
        self._iiwa = plant.GetModelInstanceByName("iiwa")
        self._G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
        self._W = plant.world_frame()
        self._plant_context = plant.CreateDefaultContext()
        # The iiwa's joint velocities are seven consecutive entries of the plant's.
        self._v_start = plant.GetJointByName("iiwa_joint_1", self._iiwa).velocity_start()
        self._V = self.DeclareVectorInputPort("V_WG_desired", 6)
        self._q = self.DeclareVectorInputPort("iiwa_position_measured", 7)
        self.DeclareVectorOutputPort("iiwa_velocity_command", 7, self.CalcOutput)
        # END SOLUTION

    def CalcOutput(self, context, output):
        # BEGIN SOLUTION: G's Jacobian (in W, the iiwa's 7 columns) at the measured joints; the command is its pseudo-inverse times V_WG_desired
        q = self._q.Eval(context)
        self._plant.SetPositions(self._plant_context, self._iiwa, q)
        J_G = self._plant.CalcJacobianSpatialVelocity(
            self._plant_context,
            JacobianWrtVariable.kV,
            self._G,
            np.zeros(3),
            self._W,
            self._W,
        )[:, self._v_start : self._v_start + 7]
        output.SetFromVector(np.linalg.pinv(J_G) @ self._V.Eval(context))
        # END SOLUTION


# %% [markdown]
# Your System's ports, as the autograder will compare them with the course's:

# %%
# NBVAL_CHECK_OUTPUT
print(list_ports(PseudoInverseController(plant)))

# %% [markdown]
# ## On its own
#
# At a pose of the arm and a desired velocity (turning at 0.2 rad/s about the world's vertical
# while moving 5 cm/s forward and 2 cm/s down), your command should achieve the velocity,
# $J_G \dot q = V$, and be as short as the course's: the arm has one joint more than the six
# numbers need, and any joint velocity in $J_G$'s null space could be added without moving $G$.


# %%
def command(system, q, V):
    context = system.CreateDefaultContext()
    system.GetInputPort("V_WG_desired").FixValue(context, V)
    system.GetInputPort("iiwa_position_measured").FixValue(context, q)
    return system.GetOutputPort("iiwa_velocity_command").Eval(context)


def jacobian(q):
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, plant.GetModelInstanceByName("iiwa"), q)
    G = plant.GetFrameByName("body", plant.GetModelInstanceByName("wsg"))
    W = plant.world_frame()
    return plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, G, np.zeros(3), W, W)[
        :, :7
    ]


q = q0 + [0.2, -0.1, 0.3, 0.2, -0.2, 0.1, 0.3]
V = np.array([0.0, 0.0, 0.2, 0.05, 0.0, -0.02])
mine = command(PseudoInverseController(plant), q, V)
courses = command(course.PseudoInverseController(plant), q, V)

# %%
# NBVAL_CHECK_OUTPUT
print(
    "J v - V, largest entry:",
    "under 1e-9" if np.max(np.abs(jacobian(q) @ mine - V)) < 1e-9 else "too large",
)
print(
    "|v| against the course's:",
    "the same" if abs(np.linalg.norm(mine) - np.linalg.norm(courses)) < 1e-9 else "different",
)

# %% [markdown]
# ## At a singular pose
#
# With the elbow straight (joint 4 at zero) the arm cannot stretch any further: $J_G$ loses a
# rank, and no joint velocity moves $G$ straight away from the shoulder. Inverting $J_G J_G^T$
# there fails or blows up; the pseudo-inverse drops the vanishing singular value and returns the
# joint velocity that comes closest, finite and the shortest of those.

# %%
# NBVAL_CHECK_OUTPUT
q_straight = q.copy()
q_straight[3] = 0.0
print(
    "singular values of J_G:",
    np.round(np.linalg.svd(jacobian(q_straight), compute_uv=False), 3) + 0.0,
)
mine = command(PseudoInverseController(plant), q_straight, V)
courses = command(course.PseudoInverseController(plant), q_straight, V)
print("finite:", bool(np.all(np.isfinite(mine))))
print("the course's least-squares command:", bool(np.allclose(mine, courses, atol=1e-9)))

# %% [markdown]
# ## Drop it in
#
# Your controller in the tracking diagram, along the plan: $G$'s distance from the plan's pose
# should stay as small as with the course's, well under a millimetre.

# %%
# NBVAL_CHECK_OUTPUT
_, t, my_errors = run(PseudoInverseController)
print(
    "largest position error:",
    "under 1 mm" if np.max(my_errors[:, 0]) < 1e-3 else f"{1000 * np.max(my_errors[:, 0]):.1f} mm",
)
print(
    "largest rotation error:",
    "under 0.01 rad" if np.max(my_errors[:, 1]) < 0.01 else f"{np.max(my_errors[:, 1]):.3f} rad",
)

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
for ax, k, label in ((axes[0], 0, "position error (mm)"), (axes[1], 1, "rotation error (mrad)")):
    ax.plot(t, 1000 * courses_errors[:, k], color="lightgrey", linewidth=4, label="course's")
    ax.plot(t, 1000 * my_errors[:, k], label="yours")
    for when in times:
        ax.axvline(when, color="grey", linestyle=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(label)
axes[0].legend()
plt.show()

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System and the course's on the grader's own seeded
# joints, velocities, singular poses and plans (`autograder/inputs/diff_ik.npz`), compared as
# the autograder compares them. The score is the one the autograder will give; a line that is not
# full marks says what differs and, for the mistakes it recognises (the Jacobian expressed in
# $G$, $[v; \omega]$ read for $[\omega; v]$, the transpose for the pseudo-inverse, the Jacobian of
# link 7 or of the WSG's `grasp_frame`, six joints solved square, a matrix inverted where it is
# singular), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("station/diff_ik", PseudoInverseController)

# %% [markdown]
# ## Going further
#
# - Without the pull towards the plan's pose (`MakeDiffIkTrackingDiagram(..., gain=0)`), the
#   arm integrates the plan's velocity alone. How far does $G$ drift along the plan, and why so
#   little here? Try a controller with a small mistake (the Jacobian of link 7, say) with and
#   without the pull.
# - Near (not at) a singular pose the pseudo-inverse's command grows without bound. Replace it
#   by the damped least-squares $J^T (J J^T + \lambda^2 I)^{-1} V$ and watch the command along a
#   plan that stretches the arm out: what does $\lambda$ trade?
# - Drop your controller into the station: `MakeDiffIkTrackingDiagram(PseudoInverseController(
#   plant), X_WG_plan, q0, plant=plant, station=station)`, with the cabinet station of chapter 2
#   (`MakeManipulationStation(LoadScenario(data={"setup": "cabinet", "cameras": []}))`, whose arm
#   starts at `q0`). The iiwa's driver now lags behind the command: how much does that cost in
#   tracking? (The station's physics makes a few seconds of it take a few more.)
