"""The distances behind the IK's clearance constraint: signed distances between the moving robot
(the iiwa's and the WSG's links) and the rest of the station, with their gradients with respect
to the iiwa's joint angles (`_Clearance`, which `ik.SolveGraspIK` feeds to Drake's
MinimumValueLowerBoundConstraint and checks its answers with), and the station plant's names for
the robot.
"""

from __future__ import annotations

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue
from pydrake.geometry import Role
from pydrake.multibody.tree import JacobianWrtVariable

# m: the clearance check (_Clearance.closest) asks for the pairs this near first.
NEAR_DISTANCE = 0.1

# The station plant's names: the arm's and the gripper's model instances, the gripper frame G.
IIWA = "iiwa"
WSG = "wsg"
GRIPPER_FRAME = "body"


def _iiwa_position_indices(plant) -> np.ndarray:
    iiwa = plant.GetModelInstanceByName(IIWA)
    return np.array(
        [
            plant.get_joint(j).position_start()
            for j in plant.GetJointIndices(iiwa)
            if plant.get_joint(j).num_positions() == 1
        ]
    )


class _Clearance:
    """Signed distances between the moving robot (iiwa and WSG links) and the environment
    (every other body's collision geometry, except the ignored object's), with their gradients
    with respect to the iiwa's joint angles.

    Why not Drake's MinimumDistanceLowerBoundConstraint: it bounds every unfiltered pair in the
    scene, and the objects resting on the table and shelves (at distance ~0) would make every
    configuration infeasible; filtering them needs SceneGraph's context, which a plant context
    cannot reach, and must not touch the station's own filters. So these robot-environment
    distances feed Drake's MinimumValueLowerBoundConstraint, the smoothed min(d) >= lb
    formulation that MinimumDistanceLowerBoundConstraint is built on."""

    def __init__(self, plant, context, ignore_instance=None):
        self.plant, self.context = plant, context
        self.iiwa = plant.GetModelInstanceByName(IIWA)
        self.columns = _iiwa_position_indices(plant)
        wsg = plant.GetModelInstanceByName(WSG)
        robot_instances = {self.iiwa, wsg}
        fixed = {b.index() for b in plant.GetBodiesWeldedTo(plant.world_body())}
        inspector = self._query().inspector()
        self.robot, self.environment, self.body_of = set(), set(), {}
        self.gripper = set()  # the WSG's geometries: IK fixes their poses with X_WG
        for g in inspector.GetAllGeometryIds(Role.kProximity):
            body = plant.GetBodyFromFrameId(inspector.GetFrameId(g))
            if body is None:
                continue
            self.body_of[g] = (body, inspector.GetPoseInFrame(g))
            if body.model_instance() in robot_instances:
                if body.index() not in fixed:  # iiwa_link_0 cannot move
                    self.robot.add(g)
                if body.model_instance() == wsg:
                    self.gripper.add(g)
            elif ignore_instance is None or body.model_instance() != ignore_instance:
                self.environment.add(g)
        self.names = {
            g: f"{plant.GetModelInstanceName(self.body_of[g][0].model_instance())}::"
            f"{self.body_of[g][0].name()}/{inspector.GetName(g).split('::')[-1]}"
            for g in self.body_of
        }

    def _query(self):
        return self.plant.get_geometry_query_input_port().Eval(self.context)

    def pairs(self, q_iiwa, max_distance):
        """[(distance, robot geometry, witness point on it in its geometry frame, unit normal
        from the environment to the robot in W, environment geometry)] within max_distance."""
        self.plant.SetPositions(self.context, self.iiwa, q_iiwa)
        out = []
        for p in self._query().ComputeSignedDistancePairwiseClosestPoints(max_distance):
            if p.id_A in self.robot and p.id_B in self.environment:
                out.append((p.distance, p.id_A, p.p_ACa, p.nhat_BA_W, p.id_B))
            elif p.id_B in self.robot and p.id_A in self.environment:
                out.append((p.distance, p.id_B, p.p_BCb, -p.nhat_BA_W, p.id_A))
        return out

    def values(self, x, influence):
        return np.array([d for d, *_ in self.pairs(np.asarray(x, dtype=float), influence)])

    def autodiff_values(self, x, influence):
        q, dq = ExtractValue(x).reshape(-1), ExtractGradient(x)
        out = []
        for d, g, p_GC, n_W, _ in self.pairs(q, influence):
            body, X_BG = self.body_of[g]
            J = self.plant.CalcJacobianTranslationalVelocity(
                self.context,
                JacobianWrtVariable.kQDot,
                body.body_frame(),
                X_BG @ p_GC,
                self.plant.world_frame(),
                self.plant.world_frame(),
            )[:, self.columns]
            # Moving the robot's witness point along n (away from the environment) adds to d;
            # the environment is welded or fixed, so only the robot's side contributes.
            gradient = n_W @ J if np.all(np.isfinite(n_W)) else np.zeros(len(q))
            out.append(AutoDiffXd(d, gradient @ dq))
        return np.array(out, dtype=object)

    def closest(self, q_iiwa, max_distance=1.0, gripper_only=False):
        """(distance, 'robot geometry vs environment geometry') of the closest pair; with
        `gripper_only`, of the closest pair with a geometry of the gripper."""
        # Asked for the pairs within 1 m, SceneGraph returns thousands (every pair of the
        # objects' contact spheres, which are no concern of the robot's), and sorting them
        # out took half of an IK's time. The closest pair is almost always within
        # NEAR_DISTANCE, and then it is among the few pairs that near.
        bounds = (NEAR_DISTANCE, max_distance) if max_distance > NEAR_DISTANCE else (max_distance,)
        for bound in bounds:
            pairs = self.pairs(q_iiwa, bound)
            if gripper_only:
                pairs = [p for p in pairs if p[1] in self.gripper]
            if pairs:
                d, g, _, _, e = min(pairs, key=lambda p: p[0])
                return d, f"{self.names[g]} vs {self.names[e]}"
        return np.inf, f"nothing within {max_distance:g} m"
