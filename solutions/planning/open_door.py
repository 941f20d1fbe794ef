# ---
# jupyter:
#   autograder:
#     exercise: planning/open_door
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
# # Exercise: opening the cabinet's door (the OpenDoor behaviour)
#
# Chapter 4's stowing tree (thesis fig. 5-1) has one action that moves no object:
# `OpenDoor(door)`, behind `Reachable(shelf)?`. With the gripper empty, it takes the door's handle,
# pulls the door round its hinge until it is well open, lets go and backs away. In this exercise you
# write that behaviour yourself and run it on the ground-truth planning diagram (thesis fig. 6-3),
# as the root of the tree, in place of the course's.
#
# **What you write, and why that part.** The course's `OpenDoor` is long, and most of it is
# checking: that an approach to the handle is clear of the cabinet, that the arm can follow the door
# all the way round and still back out, which of several grasps works. That is given here
# (`plan_grasp`, `approach_knots`, `reach`, and the plans' timing). What makes it *open a door* is
# yours: where the gripper must be to hold the handle (`grasp_pose`), where it must go as the door
# turns (`pull_poses`: the pull's arc, about the door's own hinge), where it goes once it lets go
# (`retreat_pose`), and the order of the stages that use them (`start`, `next_stage`). The given
# planner calls your `grasp_pose`, `pull_poses` and `retreat_pose` to check a grasp before the arm
# moves, so they are used twice: to plan, and to move.
#
# You write five methods of one class, `OpenDoor`, in the cell under **Your behaviour**. The last
# cell, the **self-check**, scores your behaviour with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it and builds it as `OpenDoor(door, robot_model)`. It ticks it once on a
# blackboard it writes by hand in three situations (the left door shut and the gripper empty; the
# door already open; something in the gripper), calls your `grasp_pose` and `pull_poses` for doors
# at a few angles, then runs two scenes in simulation, one per door (each door 10 to 25 degrees
# open at the start, the arm near home; both drawn per student), until your behaviour's SUCCESS
# and 0.5 s more, its FAILURE, or 22 s; a scene whose plan the runner stopped ends 1 s later. The
# course's `OpenDoor` (with the parameters below) is the reference.
#
# | check | points | what |
# | --- | --- | --- |
# | `first_tick` | 1 | door shut: RUNNING, a joint-space plan from where the arm is, the fingers pre-shaped (`grasp_width`); door open: SUCCESS, no plan; gripper not empty: FAILURE, no plan |
# | `grasp_pose` | 1.5 | your `grasp_pose` within 2 mm and 1 degree of the reference's |
# | `pull_arc` | 1.5 | your `pull_poses` within 2 mm and 1 degree of the reference's, at every angle |
# | `stages` | 1 | in simulation: approach, insert, grasp, pull, release, retreat, in that order, then SUCCESS |
# | `grip` | 1 | the fingers on the handle through the whole pull, opened only after it |
# | `opened` | 2 | the door's final angle within 3 degrees of the reference's (about 73: the pull aims for 75), past 60 |
# | `clear` | 1.5 | at the end the gripper is out of the door's swing, 3 cm or more from it; the other door untouched, nothing pressed, every plan taken by the runner |
# | `time` | 0.5 | SUCCESS no more than 1 s after the reference's |
#
# Your behaviour must be your own: a class written in this notebook that neither derives from nor
# uses the course's `OpenDoor` (`manipulation.planning.behaviors.OpenDoor`; one that does scores 0),
# and whose arc is yours (`DoorAngle.about_hinge` computes it: a `pull_poses` that calls it scores 0
# on `pull_arc`). Deriving from `Action`, the course's base class of actions, is how it is meant to
# be done.

# %%
import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from autograder import self_check
from autograder.exercises import open_door as grader
from manipulation.integration import BuildGroundTruthPlanningDiagram
from manipulation.planning import MakeJointSpacePlan, MakeTaskSpacePlan, motion
from manipulation.planning import behaviors as course
from manipulation.planning.behaviors import MOTION, READ_KEYS, WRITE_KEYS, Action
from manipulation.planning.door import DOORS, OPEN_ANGLE
from manipulation.planning.door_world import DoorWorld, resolve_plant
from manipulation.visualization import show_port_graph

# The exercise's parameters: the course's (behaviors.DOOR), its motions faster (the pull three
# times as fast), so that the scenes are short.
PARAMS = grader.exercise_params()

# %% [markdown]
# ## The diagram you will drop your behaviour into
#
# `BuildGroundTruthPlanningDiagram` (thesis fig. 6-3) with the cabinet, both doors nearly shut and
# nothing on the table: the station; its bodies' true poses (the doors' too) as the pose bundle; a
# `BehaviorTree` System that ticks a py_trees tree every 0.1 s with the station's state and the
# poses written to the blackboard; and the `RobotPlanRunner`, which plays the plans the tree's
# actions write (joint-space plans, and task-space plans of gripper poses, followed by differential
# IK). Here the tree is one action, the course's `OpenDoor`, in the first scene (`run(*courses)`
# simulates it; the self-check below runs it too):

# %%
inputs = grader.EXERCISE.inputs()


def build(make_open_door, k=0):
    """Scene k's ground-truth diagram, `make_open_door(door, robot)` the tree's root."""
    door = grader.scene_door(inputs, k)
    made = {}

    def root(robot):
        made["behaviour"] = make_open_door(door, robot)
        return made["behaviour"]

    built = BuildGroundTruthPlanningDiagram(grader.scene_scenario(inputs, k), root)
    return built, made["behaviour"], door


def run(built, behaviour, door, max_time=22.0):
    """Simulates until the root's SUCCESS (and 0.5 s more), its FAILURE or max_time; returns (the
    time of SUCCESS or None, the stages in the order they ran, the door's final angle in deg)."""
    simulator = Simulator(built.diagram)
    root = simulator.get_context()
    tree_context = built.behavior_tree.GetMyContextFromRoot(root)
    t, t_success, stages = 0.0, None, []
    while t < max_time:
        t = round(t + 0.1, 6)
        simulator.AdvanceTo(t)
        stage = behaviour.stage.name if behaviour.stage is not None else None
        if stage and (not stages or stages[-1] != stage):
            stages.append(stage)
        status = built.behavior_tree.GetOutputPort("status").Eval(tree_context)[0]
        if status == 0 and t_success is None:
            t_success = t
        if status == 2 or (t_success is not None and t >= t_success + 0.5):
            break
    angle = behaviour.world.angles[door]
    X_WD = built.pose_bundle.GetOutputPort("pose_bundle").Eval(
        built.pose_bundle.GetMyContextFromRoot(root)
    )[door]
    return t_success, stages, np.degrees(angle(X_WD))


courses = build(lambda door, robot: course.OpenDoor(door, robot, params=PARAMS))
show_port_graph(courses[0].diagram)

# %% [markdown]
# ## What OpenDoor does
#
# Notation (monogram): $W$ the world, $D$ the door's body frame, $H$ its handle's frame (fixed in
# $D$: `self.X_DH`), $G$ the gripper's (the WSG's `body`: $+y$ is the fingers' approach, $+x$ the
# direction they close along, $+z = x \times y$). The door's outward normal, pointing out of the
# cabinet towards the robot, is $D$'s $+x$: `n_W = X_WD.rotation().col(0)`. The door turns about
# its hinge, the line through `self.p_WJ` along the unit vector `self.a_W` (vertical); its opening
# angle $\theta$ (0 shut, positive open) is `self.angle(X_WD)`. A door opens by turning about `a_W`
# by `self.sign * dθ`: the two doors open in opposite senses (`sign` is -1 for the left door, +1
# for the right).
#
# **`grasp_pose(X_WD, pitch, roll)`**, the gripper at the handle. The approach points into the
# door, pitched down by `pitch` from the horizontal: $y_G = -\cos(\text{pitch})\, n_W -
# \sin(\text{pitch})\, a_W$; the fingers close across the handle, horizontally: $x_G =
# \text{roll} \cdot (a_W \times n_W)$ (`roll`, ±1, picks which way up the gripper is); $z_G = x_G
# \times y_G$. The gripper's origin is `params.handle_depth` back from the handle's origin (`X_WD @
# self.X_DH`) along the approach, so that the handle sits between the fingertips.
#
# **`pull_poses(X_WG0, dthetas)`**, the pull's arc: the gripper holds the handle rigidly, so as
# the door turns by $d\theta$ about its hinge, so does the gripper, as if it were part of the door:
# for each `dθ` in `dthetas`, the rotation by `sign * dθ` about `a_W`
# (`RotationMatrix(AngleAxis(angle, axis))`), applied about the hinge line, which does not pass
# through the world's origin: it turns the gripper's orientation, and carries its position round
# the hinge. (The given planner also uses it to carry the door's own pose.)
#
# **`retreat_pose(X_WG, X_WD, distance)`**: the gripper moved `distance` straight out of the door's
# face ($+n_W$, level), its orientation kept: that lies in the fingers' plane, so the handle slides
# out from between them.
#
# **`start()`**, on the first tick: SUCCESS at once if the blackboard's `door_open[self.door]`
# holds (nothing to do); FAILURE (`return self.fail(reason)`, which holds the arm still) if the
# gripper is not empty (`gripper_empty`); else `grasp = self.plan_grasp()` (given: a `Grasp` with
# the handle's pose `X_WG`, the approach's joint-space knots `approach` and how far the pull may go,
# `theta_target`; or why none works, a string), kept in `self.grasp`, and the first stage:
# `return self.issue("approach", self.joint_plan(grasp.approach), self.params.grasp_width)`; the
# fingers are pre-shaped narrow, so that only this door's handle goes between them.
#
# **`next_stage(stage)`**, called when a stage is over (its plan has ended and the arm has stopped):
# approach $\to$ `insert` (a straight line to the grasp pose: `self.line("insert", X_WG)`) $\to$
# `grasp` (the fingers close, the arm still: `self.hold("grasp", MOTION.wsg_closed)`) $\to$ `pull`
# (`self.issue("pull", self.pull_plan(theta_target))`, the fingers still closed) $\to$ `release`
# (`self.hold("release", self.params.grasp_width)`) $\to$ `retreat` (a line to your `retreat_pose`
# of where the gripper is now, `self.world.X_WG(self.q())`, and where the door is now,
# `self.door_pose()`, `params.retreat_distance` out); after the retreat, SUCCESS if the door is open
# (open the fingers fully, `self.blackboard.wsg_command = MOTION.wsg_open`, and set `self.stage =
# None`), else FAILURE.
#
# The helpers of `Action` (`manipulation/planning/behaviors/base.py`): `self.read(key)` (a
# blackboard key: `q`, `poses`, `door_open`, `gripper_empty`, ...), `self.q()`, `self.issue(name,
# plan, wsg_command=None)`, `self.hold(name, wsg_command)`, `self.fail(reason)`; and this class's
# `self.world` (`X_WG(q)`, `ik`), `self.theta()`, `self.door_pose()`, `self.line(...)`,
# `self.joint_plan(knots)`, `self.pull_plan(theta_target)`.


# %% tags=["exercise"]
class Grasp:
    """A grasp planned before the arm moves: the gripper's pose at the handle, the approach's
    joint-space knots (from the arm's q to the pre-grasp), how far the pull may go (rad)."""

    def __init__(self, X_WG, approach, theta_target, label):
        self.X_WG, self.approach = X_WG, approach
        self.theta_target, self.label = theta_target, label


class OpenDoor(Action):
    """Opens `door` ("left_door" or "right_door") of the cabinet: approach, insert, grasp, pull,
    release, retreat. SUCCESS at once if it is open; FAILURE, the arm held still, if the gripper
    is not empty or no grasp can be planned."""

    world_type = DoorWorld
    time_planning = False

    def __init__(self, door, robot_model, name=None, params=PARAMS):
        if door not in DOORS:
            raise ValueError(f"unknown door '{door}'; the cabinet's doors are {list(DOORS)}")
        plant, diagram = resolve_plant(robot_model)
        super().__init__(DoorWorld(plant, diagram), name or f"OpenDoor({door})", params.motion)
        self.door, self.params, self.world = door, params, self.robot
        self.angle = self.world.angles[door]  # θ (rad) of the door at a pose: self.angle(X_WD)
        self.p_WJ, self.a_W, self.sign = self.angle.p_WJ, self.angle.a_W, self.angle.sign
        self.X_DH = plant.GetFrameByName(f"{door}_handle").GetFixedPoseInBodyFrame()
        self.grasp = None

    def start(self):
        # BEGIN SOLUTION: SUCCESS if the door is open; FAILURE (self.fail) if the gripper is not empty; else plan_grasp and issue "approach" with the fingers pre-shaped
        if self.read("door_open")[self.door]:
            self.feedback_message = f"{self.door} is already open"
            return Status.SUCCESS
        if not self.read("gripper_empty"):
            return self.fail("the gripper is not empty: it must be free to take the handle")
        grasp = self.plan_grasp()
        if isinstance(grasp, str):
            return self.fail(grasp)
        self.grasp = grasp
        return self.issue("approach", self.joint_plan(grasp.approach), self.params.grasp_width)
        # END SOLUTION

    def grasp_pose(self, X_WD, pitch, roll):
        """The gripper's pose X_WG holding the handle of the door at X_WD: approaching into the
        door pitched down by `pitch` (rad), the fingers closing horizontally, `roll` (±1) which
        way up."""
        # BEGIN SOLUTION: y_G into the door pitched down, x_G = roll * (a_W x n_W), the origin handle_depth back from the handle along y_G
        n_W = X_WD.rotation().col(0)  # the door's outward normal
        y_G = -np.cos(pitch) * n_W - np.sin(pitch) * self.a_W
        x_G = roll * np.cross(self.a_W, n_W)
        R_WG = RotationMatrix(np.column_stack([x_G, y_G, np.cross(x_G, y_G)]))
        p_WH = (X_WD @ self.X_DH).translation()
        return RigidTransform(R_WG, p_WH - self.params.handle_depth * y_G)
        # END SOLUTION

    def pull_poses(self, X_WG0, dthetas):
        """The gripper's poses, held rigidly to the door, as the door opens by each of `dthetas`
        (rad) from where it is when the gripper is at X_WG0."""
        # BEGIN SOLUTION: for each dθ, the rotation by sign * dθ about a_W, applied about the hinge line through p_WJ
        poses = []
        for dtheta in dthetas:
            R = RotationMatrix(AngleAxis(self.sign * dtheta, self.a_W))
            p_WG = self.p_WJ + R @ (X_WG0.translation() - self.p_WJ)
            poses.append(RigidTransform(R @ X_WG0.rotation(), p_WG))
        return poses
        # END SOLUTION

    def retreat_pose(self, X_WG, X_WD, distance):
        """X_WG moved `distance` straight out of the face of the door at X_WD, orientation kept."""
        # BEGIN SOLUTION: along the door's outward normal n_W
        n_W = X_WD.rotation().col(0)
        return RigidTransform(X_WG.rotation(), X_WG.translation() + distance * n_W)
        # END SOLUTION

    def next_stage(self, stage):
        # BEGIN SOLUTION: approach -> insert -> grasp (fingers closed) -> pull -> release (fingers to grasp_width) -> retreat -> SUCCESS if the door is open, else FAILURE
        p = self.params
        if stage.name == "approach":
            return self.line("insert", self.grasp.X_WG)
        if stage.name == "insert":
            return self.hold("grasp", MOTION.wsg_closed)
        if stage.name == "grasp":
            return self.issue("pull", self.pull_plan(self.grasp.theta_target))
        if stage.name == "pull":
            return self.hold("release", p.grasp_width)
        if stage.name == "release":
            X_WG = self.world.X_WG(self.q())
            return self.line(
                "retreat", self.retreat_pose(X_WG, self.door_pose(), p.retreat_distance)
            )
        theta = np.degrees(self.theta())
        if self.read("door_open")[self.door]:
            self.blackboard.wsg_command = MOTION.wsg_open
            self.stage = None
            self.feedback_message = f"{self.door} open at {theta:.1f} deg"
            return Status.SUCCESS
        return self.fail(f"the {self.door} is at {theta:.1f} deg after the pull: not open")
        # END SOLUTION

    # --- Given: the stage machine's timing, the plans, and the planning ------------------------

    def during(self, stage):
        if self.door not in self.read("poses"):
            return self.fail(f"the blackboard's poses have no '{self.door}'")
        return None

    def stage_over(self, stage):
        """A stage is over once its plan has ended (the runner says so: `plan_finished`)."""
        end = stage.t_issued + stage.plan.duration() - 1e-9
        return bool(self.read("plan_finished")) and self.read("time") >= end

    def overdue(self, stage):
        if self.read("time") > stage.t_issued + stage.plan.duration() + self.params.stage_slack:
            return self.fail(f"stage '{stage.name}' is stuck: its plan should have ended")
        return None

    def door_pose(self):
        return self.read("poses")[self.door]

    def theta(self):
        return self.angle(self.door_pose())

    def joint_plan(self, knots):
        p = self.params
        return motion.paced_joint_plan(knots, p.joint_speed, p.min_segment, p.min_approach)

    def line(self, name, X_end, wsg_command=None):
        """Stage `name`: the gripper along a straight line from where it is to X_end."""
        X_start = self.world.X_WG(self.q())
        distance = np.linalg.norm(X_end.translation() - X_start.translation())
        T = max(MOTION.min_duration, self.params.task_space_slowdown * distance / MOTION.line_speed)
        return self.issue(name, MakeTaskSpacePlan([X_start, X_end], [0.0, T]), wsg_command)

    def pull_plan(self, theta_target):
        """The pull: the gripper carried (pull_poses) from where it is as the door turns from
        its angle now to theta_target, starting and stopping smoothly."""
        p = self.params
        dtheta = theta_target - self.theta()
        if dtheta <= 0:  # already there: hold still
            return MakeJointSpacePlan([self.q(), self.q()], [0.0, MOTION.wsg_time], "linear")
        T = max(p.min_pull, p.task_space_slowdown * dtheta / p.door_speed)
        times = np.linspace(0.0, T, int(np.ceil(dtheta / p.arc_step)) + 1)
        s = 3 * (times / T) ** 2 - 2 * (times / T) ** 3
        return MakeTaskSpacePlan(
            list(self.pull_poses(self.world.X_WG(self.q()), dtheta * s)), times
        )

    def plan_grasp(self):
        """The first grasp (pitch, roll) whose pre-grasp, grasp, pull and retreat IK all hold,
        checked before the arm moves; or why there is none (a str)."""
        p = self.params
        q, poses = self.q(), self.read("poses")
        X_WD = poses[self.door]
        theta0 = self.angle(X_WD)
        failures, partial = [], None
        for pitch in np.radians(p.approach_pitches_deg):
            for roll in (-1.0, 1.0):
                label = f"pitch {np.degrees(pitch):.0f} deg, roll {roll:+.0f}"
                self.world.set(q, poses, p.grasp_width)
                X_WG = self.grasp_pose(X_WD, pitch, roll)
                approach = self.approach_knots(
                    q, X_WG @ RigidTransform([0, -p.pregrasp_distance, 0])
                )
                if isinstance(approach, str):
                    failures.append(f"{label}: {approach}")
                    continue
                at = self.world.ik(X_WG, approach[-1], p.grasp_clearance)
                if not at.success:
                    failures.append(f"{label}: grasp: {at.message}")
                    continue
                grasp = Grasp(X_WG, approach, self.reach(X_WG, at.q, theta0), label)
                if grasp.theta_target >= p.target_angle - 1e-9:
                    self.world.set(q, poses, p.grasp_width)
                    return grasp
                failures.append(
                    f"{label}: the pull and the retreat after it stay reachable only to "
                    f"{np.degrees(grasp.theta_target):.0f} deg"
                )
                if partial is None or grasp.theta_target > partial.theta_target:
                    partial = grasp
        self.world.set(q, poses, p.grasp_width)
        if partial is not None and partial.theta_target >= OPEN_ANGLE + p.open_margin:
            return partial
        return f"no reachable grasp on the {self.door}'s handle: " + " | ".join(failures)

    def approach_knots(self, q, X_pre):
        """Joint-space knots from q to the pre-grasp X_pre, clear of everything: the direct
        move, else the gripper's straight line; or why not."""
        p = self.params
        pre = self.world.ik(X_pre, q, p.pregrasp_clearance)
        if not pre.success:
            return f"pre-grasp: {pre.message}"
        floor = min(p.path_clearance, self.world.clearance(q)[0] - p.start_slack)
        for knots in ([q, pre.q], self.line_knots(q, X_pre)):
            if isinstance(knots, str):
                return f"no clear approach: {knots}"
            plan = self.joint_plan(knots)
            times = np.linspace(0, plan.duration(), p.checks_per_segment * (len(knots) - 1) + 1)
            if min(self.world.clearance(plan.q(t))[0] for t in times) >= floor:
                return knots
        return "no clear approach to the pre-grasp"

    def line_knots(self, q, X_end):
        """IK along the gripper's straight line from its pose at q to X_end: [q, ...], or why
        not."""
        p = self.params
        X0 = self.world.X_WG(q)
        n = int(
            max(2, np.ceil(np.linalg.norm(X_end.translation() - X0.translation()) / p.line_step))
        )
        knots = [q]
        for s in np.linspace(0.0, 1.0, n + 1)[1:]:
            X = RigidTransform(
                X0.rotation() if s < 1 else X_end.rotation(),
                (1 - s) * X0.translation() + s * X_end.translation(),
            )
            r = self.world.ik(X, knots[-1], p.path_clearance)
            if not r.success or np.max(np.abs(r.q - knots[-1])) > p.max_arc_joint_step:
                return f"IK fails at {100 * s:.0f} % of the line"
            knots.append(r.q)
        return knots

    def chain(self, poses, q, thetas=None):
        """IK through `poses` in turn, each seeded from the last (the door at `thetas` as the
        arm reaches each), continuous, off the joint limits and clear: the configurations
        reached, up to the first pose that is not."""
        p, plant = self.params, self.world.plant
        lower = plant.GetPositionsFromArray(self.world.iiwa, plant.GetPositionLowerLimits())
        upper = plant.GetPositionsFromArray(self.world.iiwa, plant.GetPositionUpperLimits())
        reached = []
        for k, X in enumerate(poses):
            if thetas is not None:
                self.world.set_door(self.door, thetas[k])
            seed = reached[-1] if reached else q
            r = self.world.ik(X, seed, None)
            if (
                not r.success
                or np.max(np.abs(r.q - seed)) > p.max_arc_joint_step
                or np.min(np.minimum(r.q - lower, upper - r.q)) < p.joint_limit_margin
                or self.world.clearance(r.q)[0] < p.grasp_clearance
            ):
                break
            reached.append(r.q)
        return reached

    def reach(self, X_WG, q_grasp, theta0):
        """How far round the hinge (θ, rad, at most target_angle) the grasp at X_WG stays
        reachable along your pull_poses, with your retreat_pose from there reachable too."""
        p = self.params
        steps = max(1, int(np.ceil((p.target_angle - theta0) / p.arc_step)))
        thetas = np.linspace(theta0, p.target_angle, steps + 1)[1:]
        arc = self.chain(self.pull_poses(X_WG, thetas - theta0), q_grasp, thetas)
        X_WD = self.door_pose()
        for k in range(len(arc) - 1, -1, -1):
            if thetas[k] < OPEN_ANGLE:
                break
            # The door turns as the gripper does: pull_poses carries its pose too.
            X_k = self.pull_poses(X_WG, [thetas[k] - theta0])[0]
            X_WD_k = self.pull_poses(X_WD, [thetas[k] - theta0])[0]
            self.world.set_door(self.door, thetas[k])
            back = [
                self.retreat_pose(X_k, X_WD_k, d)
                for d in np.linspace(0.0, p.retreat_distance, p.retreat_checks + 1)[1:]
            ]
            if len(self.chain(back, arc[k])) == len(back):
                return float(thetas[k])
        return float(theta0)


# %% [markdown]
# ## One tick, by hand
#
# Before the diagram, your behaviour on its own: a blackboard written by hand (the arm at home, both
# doors shut, the gripper empty), one tick. It should return RUNNING and have written its first
# plan, the approach, starting where the arm is, the fingers pre-shaped to 3 cm.

# %%
robot = course.RobotModel(grader.scene_scenario(inputs, 0))  # the station as a planning model
plant = robot.plant
context = plant.CreateDefaultContext()
q = np.asarray(robot.q_home, dtype=float)

blackboard = py_trees.blackboard.Client(name="notebook")
for key in dict.fromkeys(READ_KEYS + WRITE_KEYS):
    blackboard.register_key(key, access=Access.WRITE)
blackboard.q, blackboard.v, blackboard.tau_external = q, np.zeros(7), np.zeros(7)
blackboard.wsg_width, blackboard.wsg_force = 0.1, 0.0
blackboard.poses = {d: plant.GetBodyByName(d).EvalPoseInWorld(context) for d in DOORS}
blackboard.time, blackboard.robot_moving, blackboard.plan_finished = 0.0, False, True
blackboard.holding, blackboard.gripper_empty, blackboard.on = None, True, {}
blackboard.door_open = {d: False for d in DOORS}
blackboard.plan, blackboard.wsg_command = None, 0.1

mine = OpenDoor("left_door", robot)
mine.tick_once()
plan = blackboard.plan

# %%
# NBVAL_CHECK_OUTPUT
print(f"status {mine.status.name}; stage {mine.stage.name if mine.stage else None}")
print(
    f"plan: {plan.plan_type.name}, starts {np.max(np.abs(plan.q(0.0) - q)):.3f} rad from the arm; "
    f"fingers {blackboard.wsg_command:.3f} m"
)

# %% [markdown]
# ## Drop it in
#
# The first scene again, with your `OpenDoor` as the tree's root: it should run the six stages in
# order and leave the door at about 73 degrees (the pull aims for 75; the door lags a little).

# %%
# NBVAL_CHECK_OUTPUT
t_success, stages, theta = run(*build(lambda door, robot: OpenDoor(door, robot)))
print(f"SUCCESS: {t_success is not None}; stages: {' -> '.join(stages)}")
print(f"the door ends past 70 deg: {theta > 70}")

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your behaviour and the course's, ticked by hand and in the
# two scenes, compared as the autograder compares them. The score is the one the autograder will
# give; a line that is not full marks says what differs and, for the mistakes it recognises (an arc
# about the wrong hinge or turning the door shut, a grasp on the wrong side of the handle, fingers
# that let go before the pull is over, an arm left in the door's swing), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
# The checks make OpenDoor refuse on purpose; keep the warnings it logs then out of the report.
logging.getLogger("manipulation.planning").setLevel(logging.ERROR)
result = self_check("planning/open_door", OpenDoor)

# %% [markdown]
# ## Going further
#
# - Start a scene with the door at 50 degrees: the arm now reaches the handle round the door's
#   edge. What does the course's `OpenDoor` do that the given `approach_knots` does not?
# - Make the fingers let go halfway through the pull, then grasp again and finish: the course's
#   `OpenDoor` does something like it when a pull falls short (`max_attempts`).
# - Put the stowing tree's `Reachable(bottom_shelf)? | OpenDoor(right_door)` in front of `Pick` and
#   `Place` (chapter 4's `MakeStowingTree` with the doors shut) with your `OpenDoor` in it.
