"""Opening a cabinet door (thesis fig. 5-1's "open door"): the door's opening angle, and the
OpenDoor behaviour that grasps the handle and pulls the door round its hinge.

Notation (monogram): W world, D a door's body frame, H its handle frame, J its hinge frame (the
joint's frame on the cabinet), G the WSG's `body` frame (+x finger travel, +y approach, +z finger
width). θ is a door's opening angle: 0 closed, positive opening, whichever way its joint turns.

OpenDoor's stages, each one plan that starts where the arm is (blackboard `q`):

1. approach  joint space to a pre-grasp 8 cm back from the handle, fingers pre-shaped to 3 cm
             (by way of straight gripper lines if the direct move would hit a part-open door);
2. insert    task space, straight in until the handle is between the fingers;
3. grasp     hold still while the fingers close on the handle;
4. pull      task space: the grasp pose carried round the hinge axis from the current θ to the
             target (75°), so the gripper turns with the door;
5. release   hold still while the fingers open to 3 cm again;
6. retreat   task space, straight out from the door's face, level, until clear of the handle.

Everything is checked by IK before the arm moves (SolveGraspIK, seeded stage to stage): the
pre-grasp and the approach clear of the cabinet, the table and the objects, the grasp, the
pull every 5° round the arc (continuous, off the joint limits) and the retreat from its end.
The target is cut back to the last angle from which all of that holds, and to where the door
would come within 5 mm of an object on the table.

The approach is pitched 50° down onto the vertical handle: the wrist then sits higher and
farther back, away from the elbow's limit that a level approach runs into at the closed door.
The pre-shape is narrow on purpose: the two handles are 4 cm apart, and wider fingers would put
the neighbouring door's handle between them too.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex, RevoluteJoint
from pydrake.solvers import Solve
from pydrake.systems.framework import Diagram
from pydrake.trajectories import PiecewiseQuaternionSlerp

from manipulation.planning.ik import IkResult, SolveGraspIK
from manipulation.planning.plan_data import MakeJointSpacePlan, MakeTaskSpacePlan, PlanData

logger = logging.getLogger("manipulation.planning")

DOORS = ("left_door", "right_door")
OPEN_ANGLE = np.radians(60.0)        # door_is_open's threshold
# Where the pull aims: well past OPEN_ANGLE, and still short of where backing out from the handle
# would take the wrist (joint 6) to its limit (at about 80° with this grasp).
TARGET_ANGLE = np.radians(75.0)
MIN_DOOR_MOTION = np.radians(5.0)    # less than this during a pull: the door did not move

# The station's cabinet (manipulation/models/station/cabinet.sdf, welded by setups/cabinet.dmd
# .yaml at X_WC = Rz(π), (0.9057, 0, 0.4148)); door_is_open uses these when given no plant.
_X_WC = RigidTransform(RotationMatrix.MakeZRotation(np.pi), [0.9057, 0.0, 0.4148])
_P_CJ = {"left_door": [0.150, -0.284, 0.0], "right_door": [0.150, 0.284, 0.0]}
_OPENING_SIGN = {"left_door": -1.0, "right_door": 1.0}   # the joint turns negative to open

# Grasping the handle (a vertical cylinder of radius 5 mm, 25 mm proud of the slab).
HANDLE_RADIUS = 0.005
HANDLE_DEPTH = 0.095          # handle axis at G y = 0.095: the fingertips (0.118) stop short
                              # of the slab (0.025 behind the axis)
APPROACH_PITCHES = np.radians([50.0, 55.0])   # tried in this order (35° puts the fingertips
                              # on the slab, 65° the palm on the handle)
GRASP_WIDTH = 0.03            # pre-shape: 10 mm each side of the handle, 8 mm from the other one
OPEN_WIDTH = 0.10             # the gripper is left open at the end, clear of the handle
PREGRASP_DISTANCE = 0.08
RETREAT_DISTANCE = 0.08       # out from the door's face; the fingers clear the handle at 0.051
REACH_TOLERANCE = 0.01        # m, between where a line should end and where the gripper is

# Timing.
JOINT_SPEED = 0.5             # rad/s, average, of the largest joint move in the approach
LINE_SPEED = 0.06             # m/s, average, of the insert and retreat lines
DOOR_SPEED = 0.2              # rad/s, average, of the door during the pull
HOLD_TIME = 1.0               # s, for the fingers to close or open
STAGE_SLACK = 10.0            # s past a plan's end before the stage counts as stuck

# IK margins.
PREGRASP_CLEARANCE = 0.01     # m, arm to everything, at the pre-grasp
PATH_CLEARANCE = 0.005        # m, arm to everything, along the approach
DOOR_CLEARANCE = 0.005        # m, the swinging door to any object (the door must not push it)
VIA_RADIUS = 0.35             # m from the base's axis: the approach's waypoint, near the robot
GRASP_CLEARANCE = 0.002       # m: the fingertips come within 6 mm of the slab by design
ARC_STEP = np.radians(5.0)    # the pull's arc is checked by IK at this spacing
MAX_ARC_JOINT_STEP = 0.6      # rad between arc checks: more means the arm would flip
JOINT_LIMIT_MARGIN = 0.1      # rad, kept from every joint limit along the arc and
                              # the retreat (differential IK strays a little from IK)


# --- The door's angle --------------------------------------------------------------------------


def _check_door(door: str):
    if door not in DOORS:
        raise ValueError(f"unknown door '{door}'; the cabinet's doors are {list(DOORS)}")


class DoorAngle:
    """The opening angle θ of `door` from its body pose X_WD: the rotation of D, about the
    hinge axis, away from the closed pose; 0 closed, positive opening.

    With `plant` (the station's), the hinge and the closed pose come from the plant's
    `<door>_hinge` joint; without, from the station's standard cabinet. `from_context` reads the
    joint of a plant context instead of a pose.
    """

    def __init__(self, door: str, plant: MultibodyPlant | None = None):
        _check_door(door)
        self.door = door
        self._joint = None
        if plant is None:
            X_WJ = _X_WC @ RigidTransform(_P_CJ[door])
            # Closed, D has J's orientation (the file gives neither a rotation).
            self.R_WD0 = RotationMatrix(X_WJ.rotation())
            self.a_W = np.array([0.0, 0.0, 1.0])
            self.p_WJ = np.array(X_WJ.translation())
            self.sign = _OPENING_SIGN[door]
            return
        joint = plant.GetJointByName(f"{door}_hinge", plant.GetModelInstanceByName("cabinet"))
        if not isinstance(joint, RevoluteJoint):
            raise ValueError(f"{door}_hinge is not a revolute joint")
        self._joint = joint
        context = plant.CreateDefaultContext()
        joint.set_angle(context, 0.0)
        # Copies: what pydrake returns here may point into the context's cache.
        self.R_WD0 = RotationMatrix(joint.child_body().EvalPoseInWorld(context).rotation())
        X_WJ = RigidTransform(joint.frame_on_parent().CalcPoseInWorld(context))
        self.a_W = np.array(X_WJ.rotation() @ joint.revolute_axis())
        self.p_WJ = np.array(X_WJ.translation())
        # As the station does: a door opens towards whichever of its limits is not zero.
        lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
        self.sign = -1.0 if abs(lo) > abs(hi) else 1.0

    def __call__(self, X_WD: RigidTransform) -> float:
        """θ (rad) of the door at pose X_WD."""
        # R_WD R_WD0⁻¹ is a rotation about a_W by the joint angle (the hinge's frame is fixed).
        q = (X_WD.rotation() @ self.R_WD0.inverse()).ToQuaternion()
        joint_angle = 2.0 * np.arctan2(np.dot([q.x(), q.y(), q.z()], self.a_W), q.w())
        joint_angle = (joint_angle + np.pi) % (2 * np.pi) - np.pi
        return float(self.sign * joint_angle)

    def from_context(self, plant_context) -> float:
        """θ (rad) read from the hinge joint in a context of the plant given at construction."""
        if self._joint is None:
            raise ValueError("from_context needs the DoorAngle built with the plant")
        return float(self.sign * self._joint.get_angle(plant_context))

    def joint_angle(self, theta: float) -> float:
        """The hinge joint's angle (rad) for opening angle θ."""
        return float(self.sign * theta)

    def about_hinge(self, dtheta: float) -> RigidTransform:
        """T_W: the rigid motion of the world that opens the door by dtheta about its hinge, so
        X_WD(θ + dtheta) = T_W X_WD(θ); it carries anything held rigidly to the door too."""
        R = RotationMatrix.MakeFromOneVector(self.a_W, 2)   # any frame with z along the axis
        R_turn = R @ RotationMatrix.MakeZRotation(self.sign * dtheta) @ R.inverse()
        return RigidTransform(R_turn, self.p_WJ - R_turn @ self.p_WJ)


def door_angle(X_WD: RigidTransform, door: str) -> float:
    """θ (rad) of the station's `door` ("left_door" or "right_door") at body pose X_WD."""
    return DoorAngle(door)(X_WD)


def door_is_open(X_WD: RigidTransform, door: str, threshold: float = OPEN_ANGLE) -> bool:
    """Whether the station's `door` at body pose X_WD is open beyond `threshold` (rad, 60°)."""
    return door_angle(X_WD, door) > threshold


# --- Kinematics on a scratch copy of the world -------------------------------------------------


def _resolve(plant, diagram):
    """(the MultibodyPlant, the Diagram holding it and its SceneGraph, or None)."""
    if isinstance(plant, Diagram) and not isinstance(plant, MultibodyPlant):
        plant, diagram = plant.GetSubsystemByName("plant"), plant
    elif not isinstance(plant, MultibodyPlant) and hasattr(plant, "plant"):
        # A RobotModel-like object carrying the plant (and perhaps its diagram).
        holder = plant
        plant = holder.plant() if callable(holder.plant) else holder.plant
        diagram = diagram or getattr(holder, "diagram", None) or getattr(holder, "station", None)
    if not isinstance(plant, MultibodyPlant):
        raise TypeError(f"plant must be the station's MultibodyPlant (or the station); got "
                        f"{type(plant).__name__}")
    return plant, diagram


class _World:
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
        joint = self.angles[door]._joint
        # A simulated door rests a hair past its stop (Drake's joint limits are compliant);
        # the IK fixes the doors where they are and also bounds them by their limits, which
        # would then contradict each other.
        angle = np.clip(self.angles[door].joint_angle(theta), joint.position_lower_limits()[0],
                        joint.position_upper_limits()[0])
        joint.set_angle(self.context, angle)

    def X_WG(self, q) -> RigidTransform:
        self.plant.SetPositions(self.context, self.iiwa, q)
        return self.G.CalcPoseInWorld(self.context)

    def ik(self, X_WG, q_seed, min_distance) -> IkResult:
        if self.diagram is not None:
            return SolveGraspIK(self.plant, X_WG, q_seed, plant_context=self.context,
                                min_distance=min_distance)
        return self._pose_ik(X_WG, q_seed)

    def _pose_ik(self, X_WG, q_seed) -> IkResult:
        """Pose and joint limits only: what can be done without the SceneGraph."""
        plant, context = self.plant, self.context
        q_all = plant.GetPositions(context)
        ik = InverseKinematics(plant, context, with_joint_limits=True)
        columns = plant.GetPositionsFromArray(
            self.iiwa, np.arange(plant.num_positions(), dtype=float)).astype(int)
        others = np.setdiff1d(np.arange(plant.num_positions()), columns)
        ik.prog().AddBoundingBoxConstraint(q_all[others], q_all[others], ik.q()[others])
        p = X_WG.translation()
        ik.AddPositionConstraint(self.G, np.zeros(3), plant.world_frame(), p - 5e-4, p + 5e-4)
        ik.AddOrientationConstraint(plant.world_frame(), X_WG.rotation(), self.G,
                                    RotationMatrix(), np.radians(1.0))
        ik.prog().AddQuadraticErrorCost(np.eye(7), q_seed, ik.q()[columns])
        guess = q_all.copy()
        guess[columns] = q_seed
        result = Solve(ik.prog(), guess)
        if not result.is_success():
            return IkResult(False, None, f"IK infeasible (pose only, no SceneGraph) for "
                            f"p_WG = {np.round(p, 3)}: {result.get_solution_result().name}")
        return IkResult(True, result.GetSolution(ik.q())[columns], "IK solved (pose only)")

    def door_clearance(self, door) -> tuple[float, str]:
        """(smallest distance from `door` to a free object, which object) as the context has
        them; (inf, "") without the SceneGraph or with nothing within 5 cm."""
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
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.05):
            for a, b in ((pair.id_A, pair.id_B), (pair.id_B, pair.id_A)):
                if a in mine and b in objects and pair.distance < best[0]:
                    best = (pair.distance, objects[b])
        return best

    def clearance(self, q) -> tuple[float, str]:
        """(smallest distance from the arm or gripper to anything else, which pair) at q;
        (inf, "") without the SceneGraph or with nothing within 5 cm."""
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
        for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.05):
            if (pair.id_A in self._robot) == (pair.id_B in self._robot):
                continue   # robot-robot (filtered anyway) or environment-environment
            if pair.distance < best[0]:
                best = (pair.distance, f"{inspector.GetName(pair.id_A)} vs "
                                       f"{inspector.GetName(pair.id_B)}")
        return best


# --- The behaviour -----------------------------------------------------------------------------


def _joint_plan(knots) -> PlanData:
    """A joint-space plan through `knots`, each segment timed by its largest joint move."""
    steps = [np.max(np.abs(b - a)) for a, b in zip(knots[:-1], knots[1:])]
    times = np.concatenate([[0.0], np.cumsum([max(0.3, d / JOINT_SPEED) for d in steps])])
    times *= max(1.0, 2.0 / times[-1])     # at least 2 s in all
    return MakeJointSpacePlan(knots, times)


@dataclasses.dataclass
class _Grasp:
    """One attempt's plan, checked by IK before the arm moves."""

    X_WG: RigidTransform      # at the handle
    approach: list            # the approach's joint-space knots, from q to the pre-grasp
    theta_target: float       # as far as the pull and the retreat stay reachable
    label: str                # which grasp: pitch and roll


STAGES = ("approach", "insert", "grasp", "pull", "release", "retreat")


class OpenDoor(py_trees.behaviour.Behaviour):
    """Opens `door` ("left_door" or "right_door") of the station's cabinet: grasp the handle,
    pull it round the hinge, let go and back away (stages in the module docstring).

    `plant` is the station's MultibodyPlant, or the station itself, or an object carrying them
    as `.plant` (and `.station` or `.diagram`). With the station (`diagram`), IK keeps the arm
    clear of the cabinet, the table and the objects (SolveGraspIK), and the approach is checked
    for clearance; with the plant alone, IK checks only the pose and the joint limits.

    Blackboard: reads `q`, `time`, `poses` (the doors' body poses by name, and any objects'),
    `door_open`, `plan_finished`, `wsg_width`, `gripper_empty`; writes `plan` and
    `wsg_command`. Returns RUNNING while a stage runs (a stage ends when `plan_finished` and
    its plan's duration has elapsed since it was written), SUCCESS when the arm has backed away
    and `door_open[door]` holds (at once if it holds at the start), FAILURE when IK finds no
    way to grasp or pull, an object stands in the door's swing before it is open, the gripper
    is not empty at the start, the gripper stops short of the handle, the fingers close on
    nothing, the door did not move, or a stage is stuck (its plan not finished STAGE_SLACK
    after its end). Each failure's reason is logged (warning, on "manipulation.planning", once
    per distinct reason) and kept in `failure_reason` and `feedback_message`. Except for a
    stuck stage, a failure found once the arm is at the handle is reported only after the
    fingers have let go and the arm has backed away. A pull that moves the door but leaves it
    short of open is tried again from where the door is, `max_attempts` times in all. If a
    parent interrupts it with the fingers on the handle, it opens them (`wsg_command`).
    """

    def __init__(self, door: str, plant, name: str | None = None, *, diagram=None,
                 target_angle: float = TARGET_ANGLE, max_attempts: int = 2):
        _check_door(door)
        super().__init__(name or f"OpenDoor({door})")
        self.door = door
        self.plant, diagram = _resolve(plant, diagram)
        if not self.plant.HasBodyNamed(door):
            raise ValueError(f"the plant has no body '{door}': is this the cabinet setup?")
        self.world = _World(self.plant, diagram)
        self.angle = self.world.angles[door]
        self.X_DH = self.plant.GetFrameByName(f"{door}_handle").GetFixedPoseInBodyFrame()
        self.target_angle = float(target_angle)
        self.max_attempts = int(max_attempts)
        if diagram is None:
            logger.warning("%s: no station Diagram given: IK checks pose and joint limits only, "
                           "not clearance", self.name)
        self._last_failure = None
        self.blackboard = self.attach_blackboard_client(self.name)
        for key in ("q", "time", "poses", "door_open", "plan_finished", "wsg_width",
                    "gripper_empty"):
            self.blackboard.register_key(key, access=Access.READ)
        for key in ("plan", "wsg_command"):
            self.blackboard.register_key(key, access=Access.WRITE)
        self._reset()

    # --- py_trees hooks -------------------------------------------------------------------

    def _reset(self):
        self.stage = None            # the running stage's name, None before the first
        self.failure_reason = ""
        self._pending_failure = ""   # found mid-way; reported once the arm has backed away
        self._plan = None
        self._t_issued = 0.0
        self._attempt = 0
        self._grasp = None
        self._theta_pull_start = None
        self._free_swing = self.target_angle

    def initialise(self):
        self._reset()

    def terminate(self, new_status):
        if new_status != Status.INVALID or self.stage is None:
            return
        if self.stage in ("grasp", "pull"):
            # Interrupted (a higher-priority branch took over, e.g. a Selector without memory
            # whose DoorOpen check came true mid-pull) with the fingers on the handle: at least
            # let go, so the next plan does not drag the door along.
            self.blackboard.wsg_command = GRASP_WIDTH
            logger.warning("%s: interrupted during '%s' with the gripper on the handle; "
                           "opening the fingers", self.name, self.stage)
        else:
            logger.info("%s: interrupted during '%s'", self.name, self.stage)
        self.stage = None

    def update(self) -> Status:
        bb = self.blackboard
        if self.door not in bb.poses:
            return self._fail(f"the blackboard's poses have no '{self.door}' (they have "
                              f"{sorted(bb.poses)})")
        if self.stage is None:
            if bb.door_open[self.door]:
                self.feedback_message = f"{self.door} is already open"
                return Status.SUCCESS
            if not bb.gripper_empty:
                return self._fail("the gripper is not empty; it needs to be free to take the "
                                  "handle")
            return self._start_attempt()
        if not self._stage_done():
            if bb.time > self._t_issued + self._plan.duration() + STAGE_SLACK:
                return self._fail(f"stage '{self.stage}' is stuck: its plan should have ended "
                                  f"{STAGE_SLACK:.0f} s ago and the robot is still moving or "
                                  "the plan did not finish")
            return Status.RUNNING
        return self._after_stage()

    # --- The stages -----------------------------------------------------------------------

    def _theta(self) -> float:
        return self.angle(self.blackboard.poses[self.door])

    def _stage_done(self) -> bool:
        bb = self.blackboard
        # plan_finished alone may still describe the previous plan on the tick after a new
        # one is written; the time since it was written guards against that.
        return bool(bb.plan_finished) and bb.time >= self._t_issued + self._plan.duration() - 1e-9

    def _issue(self, stage, plan: PlanData, wsg_command=None) -> Status:
        self.stage, self._plan, self._t_issued = stage, plan, float(self.blackboard.time)
        self.blackboard.plan = plan
        if wsg_command is not None:
            self.blackboard.wsg_command = float(wsg_command)
        self.feedback_message = f"{stage} (attempt {self._attempt}), {plan.duration():.1f} s"
        logger.info("%s: t = %.2f s: %s", self.name, self._t_issued, self.feedback_message)
        return Status.RUNNING

    def _fail(self, reason: str) -> Status:
        self.failure_reason = self.feedback_message = reason
        # A tree ticks a failed action again at once; say the same thing only once.
        level = logging.DEBUG if reason == self._last_failure else logging.WARNING
        logger.log(level, "%s: FAILURE: %s", self.name, reason)
        self._last_failure = reason
        self.stage = None
        return Status.FAILURE

    def _q(self) -> np.ndarray:
        return np.asarray(self.blackboard.q, dtype=float).reshape(7)

    def _shortfall(self) -> float:
        """How far (m) the gripper is from the end of the running task-space plan."""
        X_end = self._plan.X_WG(self._plan.duration())
        return float(np.linalg.norm(self.world.X_WG(self._q()).translation()
                                    - X_end.translation()))

    def _hold(self, stage, wsg_command) -> Status:
        q = self._q()
        return self._issue(stage, MakeJointSpacePlan([q, q], [0.0, HOLD_TIME], "linear"),
                           wsg_command)

    def _line(self, stage, X_end: RigidTransform, wsg_command=None) -> Status:
        X_start = self.world.X_WG(self._q())
        distance = np.linalg.norm(X_end.translation() - X_start.translation())
        T = max(1.0, 1.5 * distance / LINE_SPEED)
        return self._issue(stage, MakeTaskSpacePlan([X_start, X_end], [0.0, T]), wsg_command)

    def _start_attempt(self) -> Status:
        self._attempt += 1
        grasp = self._plan_grasp()
        if isinstance(grasp, str):
            return self._fail(grasp)
        self._grasp = grasp
        logger.info("%s: grasp %s; the pull aims for %.0f deg", self.name, grasp.label,
                    np.degrees(grasp.theta_target))
        return self._issue("approach", _joint_plan(grasp.approach), GRASP_WIDTH)

    def _after_stage(self) -> Status:
        bb = self.blackboard
        stage = self.stage
        if stage == "approach":
            return self._line("insert", self._grasp.X_WG)
        if stage == "insert":
            short = self._shortfall()
            if short > REACH_TOLERANCE:
                # The runner stopped the line (differential IK failed): do not close there.
                self._pending_failure = (f"the gripper stopped {1000 * short:.0f} mm short of "
                                         "the handle")
                return self._line("retreat", self._grasp.X_WG @ RigidTransform(
                    [0.0, -PREGRASP_DISTANCE, 0.0]))
            return self._hold("grasp", 0.0)
        if stage == "grasp":
            width = float(bb.wsg_width)
            if not 2 * HANDLE_RADIUS - 0.004 < width < 2 * HANDLE_RADIUS + 0.008:
                self._pending_failure = (f"the fingers closed to {1000 * width:.1f} mm, not on "
                                         f"the {2000 * HANDLE_RADIUS:.0f} mm handle: missed it")
                return self._hold("release", GRASP_WIDTH)
            return self._pull()
        if stage == "pull":
            moved = self._theta() - self._theta_pull_start
            if moved < MIN_DOOR_MOTION:
                self._pending_failure = (
                    f"the door did not move: {np.degrees(moved):.1f} deg during the pull (from "
                    f"{np.degrees(self._theta_pull_start):.1f} deg towards "
                    f"{np.degrees(self._grasp.theta_target):.1f} deg)")
            return self._hold("release", GRASP_WIDTH)
        if stage == "release":
            return self._line("retreat", self._retreat_pose(self.world.X_WG(self._q()),
                                                            bb.poses[self.door]))
        # retreat: done, one way or the other.
        short = self._shortfall()
        if short > 2 * REACH_TOLERANCE:
            return self._fail(f"the arm stopped {1000 * short:.0f} mm short of its retreat from "
                              "the handle; the fingers may still be round it"
                              + (f" (and before: {self._pending_failure})"
                                 if self._pending_failure else ""))
        if self._pending_failure:
            return self._fail(self._pending_failure)
        theta = self._theta()
        if bb.door_open[self.door]:
            bb.wsg_command = OPEN_WIDTH
            self.stage = None
            self._last_failure = None
            self.feedback_message = f"{self.door} open at {np.degrees(theta):.1f} deg"
            logger.info("%s: t = %.2f s: %s", self.name, bb.time, self.feedback_message)
            return Status.SUCCESS
        if self._attempt < self.max_attempts:
            logger.info("%s: the door is at %.1f deg, short of open; trying again", self.name,
                        np.degrees(theta))
            return self._start_attempt()
        return self._fail(f"the door reached only {np.degrees(theta):.1f} deg after "
                          f"{self._attempt} attempts")

    def _pull(self) -> Status:
        """The grasp pose carried round the hinge, from the door's angle now to the target."""
        theta0 = self._theta()
        self._theta_pull_start = theta0
        dtheta = self._grasp.theta_target - theta0
        if dtheta <= 0:
            return self._hold("pull", None)   # already there: nothing to pull
        X_WG0 = self.world.X_WG(self._q())
        T = max(3.0, 1.5 * dtheta / DOOR_SPEED)
        n = int(np.ceil(dtheta / np.radians(5.0))) + 1
        times = np.linspace(0.0, T, n)
        tau = times / T
        s = 3 * tau**2 - 2 * tau**3          # starts and stops smoothly
        knots = [self.angle.about_hinge(dtheta * sk) @ X_WG0 for sk in s]
        return self._issue("pull", MakeTaskSpacePlan(knots, times))

    # --- Planning an attempt ----------------------------------------------------------------

    def _grasp_pose(self, X_WD: RigidTransform, pitch: float, roll: float) -> RigidTransform:
        """G at the handle: approach into the door, pitched down by `pitch`, fingers closing
        across the handle horizontally; `roll` (±1) picks which way up the gripper is."""
        X_WH = X_WD @ self.X_DH
        n_W = X_WD.rotation().matrix()[:, 0]  # the door's outward normal (D's +x)
        a_W = self.angle.a_W                 # the hinge axis, along the handle
        y_G = -np.cos(pitch) * n_W - np.sin(pitch) * a_W
        x_G = roll * np.cross(a_W, n_W)
        R_WG = RotationMatrix(np.column_stack([x_G, y_G, np.cross(x_G, y_G)]))
        return RigidTransform(R_WG, X_WH.translation() - HANDLE_DEPTH * y_G)

    @staticmethod
    def _retreat_pose(X_WG, X_WD, distance=RETREAT_DISTANCE) -> RigidTransform:
        """X_WG moved straight out from the door's face (along its outward normal, level):
        that motion lies in the fingers' plane, so the handle slides out between them, and it
        bends the wrist less than backing out along the pitched approach."""
        n_W = X_WD.rotation().matrix()[:, 0]
        return RigidTransform(X_WG.rotation(), X_WG.translation() + distance * n_W)

    def _plan_grasp(self) -> _Grasp | str:
        """The first grasp (pitch, roll) whose pre-grasp, grasp, pull and retreat are all
        reachable, or why there is none. A grasp whose pull (with the retreat after it) reaches
        short of the target but past the open angle is kept as a fallback."""
        bb = self.blackboard
        q = self._q()
        X_WD = bb.poses[self.door]
        theta0 = self.angle(X_WD)
        # Objects in the door's way limit the swing, whatever the arm can do.
        self.world.set(q, bb.poses, GRASP_WIDTH)
        self._free_swing, blocker = self._swing(theta0)
        if blocker and self._free_swing < OPEN_ANGLE + np.radians(5.0):
            return (f"the {self.door} would hit {blocker} just past "
                    f"{np.degrees(self._free_swing):.0f} deg, before it is open "
                    f"({np.degrees(OPEN_ANGLE):.0f} deg): move the object first")
        failures, partial = [], None
        for pitch in APPROACH_PITCHES:
            for roll in (-1.0, 1.0):
                self.world.set(q, bb.poses, GRASP_WIDTH)
                X_WG = self._grasp_pose(X_WD, pitch, roll)
                label = f"pitch {np.degrees(pitch):.0f} deg, roll {roll:+.0f}"
                approach = self._approach(q, X_WG @ RigidTransform([0.0, -PREGRASP_DISTANCE,
                                                                     0.0]))
                if isinstance(approach, str):
                    failures.append(f"{label}: {approach}")
                    continue
                at = self.world.ik(X_WG, approach[-1], GRASP_CLEARANCE)
                if not at.success:
                    failures.append(f"{label}: grasp: {at.message}")
                    continue
                reach = self._reach(X_WG, at.q, theta0)
                grasp = _Grasp(X_WG, approach, reach, label)
                if reach >= self._free_swing - 1e-9:
                    return grasp
                failures.append(f"{label}: the pull and the retreat after it stay reachable "
                                f"only to {np.degrees(reach):.0f} deg")
                if partial is None or reach > partial.theta_target:
                    partial = grasp
        self.world.set(q, bb.poses, GRASP_WIDTH)
        if partial is not None and partial.theta_target >= OPEN_ANGLE + np.radians(5.0):
            return partial
        return (f"IK: no reachable grasp on the {self.door}'s handle (door at "
                f"{np.degrees(theta0):.1f} deg): " + " | ".join(failures))

    def _approach(self, q, X_pre: RigidTransform) -> list | str:
        """Joint-space knots from q to a configuration at X_pre, clear of everything on the
        way, or why there are none. Tried in turn: the direct joint-space move; the gripper's
        straight line to X_pre; and, for a door standing part open between the arm and its
        handle, straight lines by a waypoint near the robot (the pre-grasp pulled in to
        VIA_RADIUS from the base's axis), the last route rising there first, orientation kept."""
        # Starting close to something (just after letting go of it, say) is allowed; getting
        # closer is not.
        floor = min(PATH_CLEARANCE, self.world.clearance(q)[0] - 1e-3)
        pre = self.world.ik(X_pre, q, PREGRASP_CLEARANCE)
        if not pre.success:
            # The routes below avoid sweeping through things; they cannot make the pre-grasp
            # itself reachable.
            return f"pre-grasp: {pre.message}"
        d, where = self._path_clearance([q, pre.q])
        if d >= floor:
            return [q, pre.q]
        whys = [f"the direct move passes {1000 * d:.1f} mm from {where}"]
        p = X_pre.translation()
        radial = np.linalg.norm(p[:2])
        X_via = RigidTransform(X_pre.rotation(),
                               [p[0] * VIA_RADIUS / radial, p[1] * VIA_RADIUS / radial, p[2]])
        X0 = self.world.X_WG(q)
        p0 = X0.translation()
        radial0 = max(np.linalg.norm(p0[:2]), 1e-6)
        X_lift = RigidTransform(X0.rotation(), [p0[0] * VIA_RADIUS / radial0,
                                                p0[1] * VIA_RADIUS / radial0, p[2]])
        for route in ([X_pre], [X_via, X_pre], [X_lift, X_via, X_pre]):
            knots = [q]
            for X in route:
                more = self._line_knots(knots[-1], X, X is X_pre)
                if isinstance(more, str):
                    knots = more
                    break
                knots += more
            name = ["a straight line", "a line by the waypoint",
                    "lines up, to the waypoint and out"][len(route) - 1]
            if isinstance(knots, str):
                whys.append(f"{name}: {knots}")
                continue
            d, where = self._path_clearance(knots)
            if d >= floor:
                return knots
            whys.append(f"{name} passes {1000 * d:.1f} mm from {where}")
        return "no clear approach: " + "; ".join(whys)

    def _line_knots(self, q, X1: RigidTransform, last: bool) -> list | str:
        """IK every 5 cm (and 0.2 rad) along the gripper's straight line from its pose at q to
        X1, each seeded from the last: the configurations after q, or why not."""
        X0 = self.world.X_WG(q)
        R = PiecewiseQuaternionSlerp([0.0, 1.0], [X0.rotation(), X1.rotation()])
        distance = np.linalg.norm(X1.translation() - X0.translation())
        angle = (X0.rotation().inverse() @ X1.rotation()).ToAngleAxis().angle()
        n = int(max(2, np.ceil(distance / 0.05), np.ceil(angle / 0.2)))
        knots = [q]
        for s in np.linspace(0.0, 1.0, n + 1)[1:]:
            X = RigidTransform(RotationMatrix(R.orientation(s)),
                               (1 - s) * X0.translation() + s * X1.translation())
            r = self.world.ik(X, knots[-1],
                              PREGRASP_CLEARANCE if (last and s == 1.0) else PATH_CLEARANCE)
            if not r.success:
                return f"IK fails at {100 * s:.0f} %: {r.message}"
            if np.max(np.abs(r.q - knots[-1])) > MAX_ARC_JOINT_STEP:
                return f"the arm would flip at {100 * s:.0f} %"
            knots.append(r.q)
        return knots[1:]

    def _path_clearance(self, knots) -> tuple[float, str]:
        """The smallest clearance along the joint-space plan through `knots`, and where."""
        plan = _joint_plan(knots)
        samples = np.linspace(0.0, plan.duration(), 12 * (len(knots) - 1) + 1)
        return min((self.world.clearance(plan.q(t)) for t in samples), key=lambda c: c[0])

    def _chain(self, poses, q, door_angle=None):
        """IK through `poses` in turn, each seeded from the last, the arm continuous and off
        its limits and clear of everything: the configurations reached, stopping at the first
        pose that is not."""
        plant = self.plant
        lower = plant.GetPositionsFromArray(self.world.iiwa, plant.GetPositionLowerLimits())
        upper = plant.GetPositionsFromArray(self.world.iiwa, plant.GetPositionUpperLimits())
        reached = []
        for k, X in enumerate(poses):
            if door_angle is not None:
                self.world.set_door(self.door, door_angle[k])
            r = self.world.ik(X, q, None)
            if (not r.success or np.max(np.abs(r.q - q)) > MAX_ARC_JOINT_STEP
                    or np.min(np.minimum(r.q - lower, upper - r.q)) < JOINT_LIMIT_MARGIN
                    or self.world.clearance(r.q)[0] < GRASP_CLEARANCE):
                break
            q = r.q
            reached.append(q)
        return reached

    def _swing(self, theta0: float) -> tuple[float, str]:
        """How far (θ, rad, at most the target) the door swings before it would come within
        DOOR_CLEARANCE of an object, and which object stops it ("" if none)."""
        steps = max(1, int(np.ceil((self.target_angle - theta0) / ARC_STEP)))
        free = theta0
        for theta in np.linspace(theta0, self.target_angle, steps + 1)[1:]:
            self.world.set_door(self.door, theta)
            d, what = self.world.door_clearance(self.door)
            if d < DOOR_CLEARANCE:
                return free, what
            free = theta
        return free, ""

    def _reach(self, X_WG: RigidTransform, q_grasp: np.ndarray, theta0: float) -> float:
        """How far round the hinge (θ, rad, at most the target) the grasp stays reachable, with
        the retreat from there reachable too."""
        steps = max(1, int(np.ceil((self.target_angle - theta0) / ARC_STEP)))
        thetas = np.linspace(theta0, self.target_angle, steps + 1)[1:]
        thetas = thetas[thetas <= self._free_swing + 1e-9]
        arc = self._chain([self.angle.about_hinge(th - theta0) @ X_WG for th in thetas],
                          q_grasp, thetas)
        # From the far end back: the first angle from which the gripper can also back away.
        for k in range(len(arc) - 1, -1, -1):
            if thetas[k] < OPEN_ANGLE:
                break
            turn = self.angle.about_hinge(thetas[k] - theta0)
            self.world.set_door(self.door, thetas[k])
            back = [self._retreat_pose(turn @ X_WG, turn @ self.blackboard.poses[self.door], d)
                    for d in np.linspace(0.0, RETREAT_DISTANCE, 5)[1:]]
            if len(self._chain(back, arc[k])) == len(back):
                return float(thetas[k])
        return float(theta0)


__all__ = ["DOORS", "DoorAngle", "OPEN_ANGLE", "OpenDoor", "STAGES", "door_angle", "door_is_open"]
