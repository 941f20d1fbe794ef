"""The cabinet's doors as the planner sees them: a door's opening angle from its body pose, the
rigid motion that opens it further about its hinge, and whether it counts as open. OpenDoor
(behaviors.door) pulls a door open with them.

Notation (monogram): W world, C the cabinet's body frame, D a door's body frame, J its hinge
frame (the joint's frame on the cabinet). θ is a door's opening angle: 0 closed, positive
opening, whichever way its joint turns. Without a plant, the hinges are those of the station's
standard cabinet, read once from its default scenario.
"""

from __future__ import annotations

import functools

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from manipulation.planning.geometry import DOORS, Z_W
from manipulation.station import MakeManipulationStation, Scenario

OPEN_ANGLE = np.radians(60.0)  # door_is_open's threshold
# The model's lengths are given to the micrometre; sums of them (a joint's frame placed
# relative to its child's) are rounded to this many decimals of a metre, so that they come out
# as the numbers in the model.
MODEL_DIGITS = 9


def _check_door(door: str):
    if door not in DOORS:
        raise ValueError(f"unknown door '{door}'; the cabinet's doors are {list(DOORS)}")


def _hinge(plant: MultibodyPlant, door: str) -> RevoluteJoint:
    joint = plant.GetJointByName(f"{door}_hinge", plant.GetModelInstanceByName("cabinet"))
    if not isinstance(joint, RevoluteJoint):
        raise ValueError(f"{door}_hinge is not a revolute joint")
    return joint


def _opening_sign(joint: RevoluteJoint) -> float:
    """As the station does: a door opens towards whichever of its limits is not zero."""
    lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
    return -1.0 if abs(lo) > abs(hi) else 1.0


@functools.cache
def standard_cabinet() -> tuple[RigidTransform, dict, dict]:
    """(X_WC, {door: p_CJ}, {door: opening sign}) of the station's standard cabinet: its body
    pose and its hinges' positions in it, from the default scenario's plant (built once)."""
    plant = MakeManipulationStation(Scenario(cameras=[])).GetSubsystemByName("plant")
    body = plant.GetBodyByName("cabinet_body", plant.GetModelInstanceByName("cabinet"))
    X_WC = RigidTransform(plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), body))
    p_CJ, signs = {}, {}
    for door in DOORS:
        joint = _hinge(plant, door)
        X_CJ = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        # Closed, D has J's orientation; the hinge turns about C's vertical.
        if (
            joint.frame_on_parent().body().index() != body.index()
            or not X_CJ.rotation().IsExactlyIdentity()
            or not np.array_equal(np.abs(joint.revolute_axis()), Z_W)
        ):
            raise ValueError(
                f"{door}_hinge: expected a vertical hinge on the cabinet's body, in its orientation"
            )
        p_CJ[door] = [round(float(x), MODEL_DIGITS) + 0.0 for x in X_CJ.translation()]  # no -0.0
        signs[door] = _opening_sign(joint)
    return X_WC, p_CJ, signs


class DoorAngle:
    """The opening angle θ of `door` from its body pose X_WD: the rotation of D, about the
    hinge axis, away from the closed pose; 0 closed, positive opening.

    With `plant` (the station's), the hinge and the closed pose come from the plant's
    `<door>_hinge` joint (`joint`); without, from the station's standard cabinet
    (standard_cabinet). `from_context` reads the joint of a plant context instead of a pose.
    """

    def __init__(self, door: str, plant: MultibodyPlant | None = None):
        _check_door(door)
        self.door = door
        self.joint = None
        if plant is None:
            X_WC, p_CJ, signs = standard_cabinet()
            X_WJ = X_WC @ RigidTransform(p_CJ[door])
            self.R_WD0 = RotationMatrix(X_WJ.rotation())
            self.a_W = np.array([0.0, 0.0, 1.0])
            self.p_WJ = np.array(X_WJ.translation())
            self.sign = signs[door]
            return
        joint = _hinge(plant, door)
        self.joint = joint
        context = plant.CreateDefaultContext()
        joint.set_angle(context, 0.0)
        # Copies: what pydrake returns here may point into the context's cache.
        self.R_WD0 = RotationMatrix(joint.child_body().EvalPoseInWorld(context).rotation())
        X_WJ = RigidTransform(joint.frame_on_parent().CalcPoseInWorld(context))
        self.a_W = np.array(X_WJ.rotation() @ joint.revolute_axis())
        self.p_WJ = np.array(X_WJ.translation())
        self.sign = _opening_sign(joint)

    def __call__(self, X_WD: RigidTransform) -> float:
        """θ (rad) of the door at pose X_WD."""
        # R_WD R_WD0⁻¹ is a rotation about a_W by the joint angle (the hinge's frame is fixed).
        q = (X_WD.rotation() @ self.R_WD0.inverse()).ToQuaternion()
        joint_angle = 2.0 * np.arctan2(np.dot([q.x(), q.y(), q.z()], self.a_W), q.w())
        joint_angle = (joint_angle + np.pi) % (2 * np.pi) - np.pi
        return float(self.sign * joint_angle)

    def from_context(self, plant_context) -> float:
        """θ (rad) read from the hinge joint in a context of the plant given at construction."""
        if self.joint is None:
            raise ValueError("from_context needs the DoorAngle built with the plant")
        return float(self.sign * self.joint.get_angle(plant_context))

    def joint_angle(self, theta: float) -> float:
        """The hinge joint's angle (rad) for opening angle θ."""
        return float(self.sign * theta)

    def about_hinge(self, dtheta: float) -> RigidTransform:
        """T_W: the rigid motion of the world that opens the door by dtheta about its hinge, so
        X_WD(θ + dtheta) = T_W X_WD(θ); it carries anything held rigidly to the door too."""
        R = RotationMatrix.MakeFromOneVector(self.a_W, 2)  # any frame with z along the axis
        R_turn = R @ RotationMatrix.MakeZRotation(self.sign * dtheta) @ R.inverse()
        return RigidTransform(R_turn, self.p_WJ - R_turn @ self.p_WJ)


def door_angle(X_WD: RigidTransform, door: str) -> float:
    """θ (rad) of the station's `door` ("left_door" or "right_door") at body pose X_WD."""
    return DoorAngle(door)(X_WD)


def door_is_open(X_WD: RigidTransform, door: str, threshold: float = OPEN_ANGLE) -> bool:
    """Whether the station's `door` at body pose X_WD is open beyond `threshold` (rad, 60°)."""
    return door_angle(X_WD, door) > threshold


__all__ = ["DOORS", "DoorAngle", "OPEN_ANGLE", "door_angle", "door_is_open", "standard_cabinet"]
