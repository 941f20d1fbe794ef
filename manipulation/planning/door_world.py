"""OpenDoor's planning world: a scratch context of the station's plant, set from the blackboard
before each IK (the arm, the doors, the fingers and any free objects where they are). With the
station Diagram it answers IK with the clearance constraint (ik.SolveGraspIK) and clearance
queries; with the plant alone, pose-only IK. `resolve_plant` finds the plant (and the Diagram)
in what OpenDoor is given.

Notation (monogram): W world, G the WSG's `body` frame, D a door's body frame. q is the iiwa's 7
joint angles.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.solvers import Solve
from pydrake.systems.framework import Diagram

from manipulation.planning import ik
from manipulation.planning.door import DOORS, DoorAngle
from manipulation.planning.world import NEAR

# DoorWorld's pose-only IK.
POSE_TOLERANCE = 5e-4  # m, G's origin to the goal, on each axis
ORIENTATION_TOLERANCE = np.radians(1.0)


def resolve_plant(plant, diagram=None):
    """(the MultibodyPlant, the Diagram holding it and its SceneGraph, or None) from the
    station's plant, the station itself, or an object carrying them as `.plant` (and
    `.station` or `.diagram`), such as a RobotModel."""
    if isinstance(plant, Diagram) and not isinstance(plant, MultibodyPlant):
        plant, diagram = plant.GetSubsystemByName("plant"), plant
    elif not isinstance(plant, MultibodyPlant) and hasattr(plant, "plant"):
        # A RobotModel-like object carrying the plant (and perhaps its diagram).
        holder = plant
        plant = holder.plant() if callable(holder.plant) else holder.plant
        diagram = diagram or getattr(holder, "diagram", None) or getattr(holder, "station", None)
    if not isinstance(plant, MultibodyPlant):
        raise TypeError(
            f"plant must be the station's MultibodyPlant (or the station); got "
            f"{type(plant).__name__}"
        )
    return plant, diagram


class DoorWorld:
    """A scratch context of the plant, set from the blackboard before each IK: the arm, the
    doors, the fingers and any free objects where they are. With the Diagram it also answers
    clearance queries (the IK's collision constraint needs the SceneGraph)."""

    def __init__(self, plant: MultibodyPlant, diagram: Diagram | None):
        self.plant, self.diagram = plant, diagram
        if diagram is not None:
            self._root = diagram.CreateDefaultContext()
            self.context = plant.GetMyMutableContextFromRoot(self._root)
        else:
            self.context = plant.CreateDefaultContext()
        self.iiwa = plant.GetModelInstanceByName("iiwa")
        self.wsg = plant.GetModelInstanceByName("wsg")
        self.G = plant.GetFrameByName("body", self.wsg)
        self.angles = {d: DoorAngle(d, plant) for d in DOORS}
        self._robot = None

    def set(self, q, poses, finger_width):
        """The arm at q, the fingers `finger_width` apart, the doors and the free objects at
        their `poses`."""
        plant, context = self.plant, self.context
        plant.SetPositions(context, self.iiwa, q)
        plant.SetPositions(context, self.wsg, [-finger_width / 2, finger_width / 2])
        for name, X in poses.items():
            if name in self.angles:
                self.set_door(name, self.angles[name](X))
            elif plant.HasModelInstanceNamed(name):
                bodies = plant.GetBodyIndices(plant.GetModelInstanceByName(name))
                body = plant.get_body(bodies[0])
                if len(bodies) == 1 and body.is_floating_base_body():
                    plant.SetFreeBodyPose(context, body, X)

    def set_door(self, door, theta):
        """`door` at opening angle θ (rad), clipped to its joint's limits."""
        joint = self.angles[door].joint
        # A simulated door rests a hair past its stop (Drake's joint limits are compliant);
        # the IK fixes the doors where they are and also bounds them by their limits, which
        # would then contradict each other.
        angle = np.clip(
            self.angles[door].joint_angle(theta),
            joint.position_lower_limits()[0],
            joint.position_upper_limits()[0],
        )
        joint.set_angle(self.context, angle)

    def X_WG(self, q) -> RigidTransform:
        """The gripper's pose with the arm at q (which the context keeps)."""
        self.plant.SetPositions(self.context, self.iiwa, q)
        return self.G.CalcPoseInWorld(self.context)

    def ik(self, X_WG, q_seed, min_distance) -> ik.IkResult:
        """SolveGraspIK on the context (clear of everything by `min_distance`, None for no
        clearance constraint); without the Diagram, pose and joint limits only."""
        if self.diagram is not None:
            return ik.SolveGraspIK(
                self.plant, X_WG, q_seed, plant_context=self.context, min_distance=min_distance
            )
        return self._pose_ik(X_WG, q_seed)

    def _pose_ik(self, X_WG, q_seed) -> ik.IkResult:
        """Pose and joint limits only: what can be done without the SceneGraph."""
        plant, context = self.plant, self.context
        q_all = plant.GetPositions(context)
        solver = InverseKinematics(plant, context, with_joint_limits=True)
        columns = plant.GetPositionsFromArray(
            self.iiwa, np.arange(plant.num_positions(), dtype=float)
        ).astype(int)
        others = np.setdiff1d(np.arange(plant.num_positions()), columns)
        solver.prog().AddBoundingBoxConstraint(q_all[others], q_all[others], solver.q()[others])
        p = X_WG.translation()
        solver.AddPositionConstraint(
            self.G, np.zeros(3), plant.world_frame(), p - POSE_TOLERANCE, p + POSE_TOLERANCE
        )
        solver.AddOrientationConstraint(
            plant.world_frame(), X_WG.rotation(), self.G, RotationMatrix(), ORIENTATION_TOLERANCE
        )
        solver.prog().AddQuadraticErrorCost(np.eye(7), q_seed, solver.q()[columns])
        guess = q_all.copy()
        guess[columns] = q_seed
        result = Solve(solver.prog(), guess)
        if not result.is_success():
            return ik.IkResult(
                False,
                None,
                f"IK infeasible (pose only, no SceneGraph) for "
                f"p_WG = {np.round(p, 3)}: {result.get_solution_result().name}",
            )
        return ik.IkResult(True, result.GetSolution(solver.q())[columns], "IK solved (pose only)")

    def door_clearance(self, door) -> tuple[float, str]:
        """(smallest distance from `door` to a free object, which object) as the context has
        them; (inf, "") without the SceneGraph or with nothing within NEAR."""
        if self.diagram is None:
            return np.inf, ""
        plant = self.plant
        query = plant.get_geometry_query_input_port().Eval(self.context)
        mine = set(plant.GetCollisionGeometriesForBody(plant.GetBodyByName(door)))
        objects = {}
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            if body.is_floating_base_body():
                for g in plant.GetCollisionGeometriesForBody(body):
                    objects[g] = plant.GetModelInstanceName(body.model_instance())
        best = (np.inf, "")
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(NEAR):
            for a, b in ((pair.id_A, pair.id_B), (pair.id_B, pair.id_A)):
                if a in mine and b in objects and pair.distance < best[0]:
                    best = (pair.distance, objects[b])
        return best

    def clearance(self, q) -> tuple[float, str]:
        """(smallest distance from the arm or gripper to anything else, which pair) at q;
        (inf, "") without the SceneGraph or with nothing within NEAR."""
        if self.diagram is None:
            return np.inf, ""
        plant = self.plant
        plant.SetPositions(self.context, self.iiwa, q)
        query = plant.get_geometry_query_input_port().Eval(self.context)
        inspector = query.inspector()
        if self._robot is None:
            robot = set()
            for instance in (self.iiwa, self.wsg):
                for b in plant.GetBodyIndices(instance):
                    robot.update(plant.GetCollisionGeometriesForBody(plant.get_body(b)))
            self._robot = robot
        best = (np.inf, "")
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(NEAR):
            if (pair.id_A in self._robot) == (pair.id_B in self._robot):
                continue  # robot-robot (filtered anyway) or environment-environment
            if pair.distance < best[0]:
                best = (
                    pair.distance,
                    f"{inspector.GetName(pair.id_A)} vs {inspector.GetName(pair.id_B)}",
                )
        return best


__all__ = ["DoorWorld", "resolve_plant"]
