# ---
# jupyter:
#   autograder:
#     exercise: planning/place_behaviour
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
# # Exercise: putting the can on the shelf (the Place behaviour)
#
# Chapter 4's stowing tree (thesis fig. 5-1) ends in an action, `Place(soup, bottom_shelf)`: with
# the can in the gripper, find a free spot on the shelf, carry the can there, set it down, let go
# and back out. In this exercise you write that behaviour yourself and drop it into the same tree,
# in place of the course's, on the ground-truth planning diagram (thesis fig. 6-3).
#
# You write one class, `Place`, in the cell under **Your behaviour**: four of its methods, the
# rest is given. Everything else in this notebook already works. The last cell, the
# **self-check**, scores your behaviour with the autograder's own checks.
#
# **Where it starts.** So that every run is short and the same, the task starts where the
# stowing tree's `Pick` leaves it: the can lifted off the table, in the gripper (a snapshot of
# `run_stowing()` at the moment the course's `Place` took over: the arm's joints, the finger
# width, the can's pose), both cabinet doors open.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your class out of it and builds it as `Place(robot_model, object, surface)`. It ticks it once on
# a blackboard it writes by hand, in three situations (the can in the gripper; the gripper empty;
# the doors reported shut) and calls your `place_poses` for a spot on the shelf, then runs the
# stowing diagram from the snapshot with your `Place` in
# the reactive stowing tree, until the tree's SUCCESS (and half a second more), its FAILURE, or
# 16 s of simulated time:
#
# | check | points | what |
# | --- | --- | --- |
# | `refuses` | 1.5 | FAILURE, and no motion, when the can is not in the gripper, and when the shelf is shut |
# | `first_tick` | 1 | with the can held: RUNNING, a joint-space plan from where the arm is, the fingers closed |
# | `place_poses` | 1 | your `place_poses` for a spot: the can's bottom 5 mm (release) and 20 mm (entry) above the shelf, over the spot, upright, entering from a pre-place clear of the front |
# | `stowed` | 2.5 | the tree's SUCCESS, with the can resting on the bottom shelf, free of the gripper |
# | `release` | 1.5 | the fingers open with the arm still and the can's bottom just above the shelf (-3 mm to 10 mm) |
# | `pose` | 1 | the can's final pose within 1 cm of the reference's spot, upright within 5 degrees |
# | `plans` | 0.5 | the runner takes every plan the tree publishes |
# | `time` | 1 | SUCCESS no more than 1 s after the reference's (about 8 s) |
#
# Your behaviour must be your own: a class written in this notebook that neither derives from nor
# uses the course's `Place` (`manipulation.planning.behaviors.Place`; one that does scores 0).
# Deriving from `Action`, the course's base class of actions, is how it is meant to be done.

# %%
import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator

from autograder import self_check
from autograder.exercises import place_behaviour as grader
from manipulation.integration import BuildGroundTruthPlanningDiagram
from manipulation.planning import behaviors as course
from manipulation.planning import ik
from manipulation.planning.behavior_tree import BehaviorTree
from manipulation.planning.behaviors import (
    MOTION,
    PLACE,
    READ_KEYS,
    WRITE_KEYS,
    Z_W,
    Action,
    Holding,
    On,
    Pick,
    footprint_radius,
    object_extent,
)
from manipulation.planning.stowing import SOUP
from manipulation.station import DEFAULT_IIWA_POSITION, GRIPPER
from manipulation.visualization import show_port_graph

# %% [markdown]
# ## The diagram you will drop your behaviour into
#
# `BuildGroundTruthPlanningDiagram` (thesis fig. 6-3): the simulated station; its bodies' true
# poses as the pose bundle (standing in for perception); a `BehaviorTree` System that ticks a
# py_trees tree every 0.1 s, with the station's state and the poses written to the py_trees
# blackboard; and a `RobotPlanRunner` that plays the plans the tree's actions write. Here it is
# with the course's stowing tree, started from the snapshot (the can in the gripper, so the
# tree's `Holding` holds and its `Place` runs at once):

# %%
scenario = grader.snapshot_scenario(grader.EXERCISE.inputs())
SHELF = "bottom_shelf"


def stowing_tree(robot, place):
    """The reactive stowing tree (thesis fig. 5-1) with `place` as its Place (both doors are
    open, so its door branch is left out)."""
    return py_trees.composites.Selector(
        "Stow",
        memory=False,
        children=[
            On(SOUP, SHELF, robot),
            py_trees.composites.Sequence(
                "Pick and place",
                memory=True,
                children=[
                    py_trees.composites.Selector(
                        "Holding or pick",
                        memory=True,
                        children=[Holding(SOUP, robot), Pick(robot, SOUP, grasp="side")],
                    ),
                    place,
                ],
            ),
        ],
    )


def build(make_place):
    """The ground-truth stowing diagram from the snapshot, with `make_place(robot)` as the
    tree's Place; the fingers start closed on the can."""

    def make_tree(robot):
        robot.q_home = np.array(DEFAULT_IIWA_POSITION["cabinet"])
        return BehaviorTree(
            stowing_tree(robot, make_place(robot)),
            list(robot.objects),
            0.1,
            robot,
            initial_wsg_position=0.0,
        )

    return BuildGroundTruthPlanningDiagram(scenario, behavior_tree=make_tree)


def run(built, max_time=16.0):
    """Simulates until the tree's SUCCESS (and 0.5 s more), its FAILURE, or max_time; returns
    (the time of SUCCESS or None, the surface the can rests on, the tree as text)."""
    simulator = Simulator(built.diagram)
    root = simulator.get_context()
    tree_context = built.behavior_tree.GetMyContextFromRoot(root)
    t, t_success = 0.0, None
    while t < max_time:
        t = round(t + 0.1, 6)
        simulator.AdvanceTo(t)
        status = built.behavior_tree.GetOutputPort("status").Eval(tree_context)[0]
        if status == 0 and t_success is None:
            t_success = t
        if status == 2 or (t_success is not None and t >= t_success + 0.5):
            break
    poses = built.pose_bundle.GetOutputPort("pose_bundle").Eval(
        built.pose_bundle.GetMyContextFromRoot(root)
    )
    return (
        t_success,
        built.robot_model.resting_on(SOUP, poses[SOUP]),
        built.behavior_tree.tree_string(),
    )


courses = build(lambda robot: course.Place(robot, SOUP, SHELF))
show_port_graph(courses.diagram)

# %%
print(py_trees.display.unicode_tree(courses.behavior_tree.root()))

# %% [markdown]
# ## What Place does
#
# Notation (monogram): $W$ the world, $G$ the gripper's frame (the WSG's `body`: $+y$ is the
# fingers' approach), $O$ the can's frame, $S$ the shelf's (its origin at the centre of its top
# face, $+z$ up). $X_{GO} = X_{WG}^{-1} X_{WO}$ is the can in the hand: it does not change while
# the can is held, so the gripper's pose that puts the can at $X_{WO}$ is $X_{WG} = X_{WO}
# X_{GO}^{-1}$; with the orientation $R_{WG}$ fixed, the gripper's position that puts the can's
# centre at $p$ is $p - R_{WG}\, p_{GO}$.
#
# A shelf is entered from its front, along `surface.entry_W` (a unit vector in $W$, into the
# cabinet). On its first tick, `start()`:
#
# 1. **refuses** when the can is not in the gripper (the blackboard's `holding` is not
#    `self.object`) or the shelf is shut (none of `self.surface.doors` is open in the blackboard's
#    `door_open`): `return self.fail(reason)`, which writes `plan = None` (the arm holds still)
#    and returns FAILURE;
# 2. takes the arm's `q = self.q()`, the gripper's $X_{WG}$ = `self.robot.X_WG(q)`, the can's
#    $X_{WO}$ = `self.pose_of(self.object)`, and $X_{GO}$;
# 3. asks `free_spots(...)` (given) for the free spots on the shelf, best first, sets the
#    planning model to the blackboard's world (`self.sync_world()`), and tries the first
#    `MAX_SPOTS` with `self.plan_place(q, X_WG, X_GO, p_xy)` (given), which returns the four
#    plans, or why not (a string);
# 4. keeps the plans (`self.plans = plans`) and issues the first, `return self.issue("transit",
#    plans["transit"])` (which writes it to the blackboard and returns RUNNING); if no spot works,
#    fails with the reasons.
#
# `plan_place` gets the gripper's three poses from **`place_poses(X_WG, X_GO, p_xy)`**, which you
# write: the gripper turned about the vertical so that its approach $y$ points along `entry_W`
# (the can stays upright: only a turn about $z$); the can's centre over `p_xy` at
# **release**, its bottom `PLACE.release_height` above the shelf (`surface.z` is the shelf's top;
# the can's centre is half its height above its bottom: `object_extent(model, R_WO, Z_W) / 2` is
# its height at orientation $R_{WO}$); at **entry**, `PLACE.entry_height` above the shelf; and the
# **pre-place**, backed out along `entry_W` until the can (its `footprint_radius`) and 3 cm more are
# clear of the shelf's front edge (`surface.front_W()`), at least 5 cm. It refuses a can too tall
# for the space over the shelf (`surface.ceiling`, 1 cm to spare).
#
# Once a stage's plan is over (its duration has passed and the arm has stopped where it ends), the
# base class calls **`next_stage(stage)`**: transit $\to$ `enter` (straight in) $\to$ `lower`
# (straight down) $\to$ `release` (the fingers open, the arm still: `self.hold("release",
# MOTION.wsg_open)`) $\to$ `retreat` (back out the way it came); after the retreat, SUCCESS if the
# blackboard's `on` says the can rests on the shelf, FAILURE otherwise. Start each stage's plan
# where the arm is: `self.from_here(self.plans[name])`. On every tick of a stage, **`during(stage)`**
# may end the action: FAILURE if the can leaves the gripper before the release.
#
# The helpers of `Action` (`manipulation/planning/behaviors/base.py`): `self.read(key)` (a blackboard
# key: `q`, `holding`, `door_open`, `on`, `poses`, ...), `self.q()`, `self.pose_of(name)`,
# `self.issue(name, plan, wsg_command=None)`, `self.hold(name, wsg_command)`, `self.fail(reason)`,
# `self.from_here(plan)`, `self.sync_world()`; and of the robot model `self.robot`: `X_WG(q)`,
# `surfaces`, `objects`, `solve_ik`, `joint_plan`, `check_plan`.

# %% tags=["exercise"]
MAX_SPOTS = 8  # spots planned in full before giving up


def free_spots(robot, surface, name, X_WO, poses, door_open):
    """Free xy positions (W, m) on `surface`, a shelf entered from its front, for the centre of
    object `name` (now at X_WO): PLACE.shelf_depth in from the front edge, PLACE.margin from the walls
    and the other objects, behind an open door, nothing in front of it; nearest the robot
    first. (Given.)"""
    s = surface
    radius = footprint_radius(robot.objects[name], X_WO)
    X_SW = s.X_WS.inverse()
    halves = [sign for door, sign in s.doors if door_open.get(door, False)]
    others = []
    for other, X in poses.items():
        if other == name or other not in robot.objects:
            continue
        p_S = X_SW @ X.translation()
        if (
            -0.05 < p_S[2] < s.ceiling
            and abs(p_S[0]) < s.half_x + 0.1
            and abs(p_S[1]) < s.half_y + 0.1
        ):
            others.append((p_S[:2], footprint_radius(robot.objects[other], X)))
    front = -np.sign((X_SW.rotation() @ s.entry_W)[0]) * s.half_x
    x = front - np.sign(front) * (PLACE.shelf_depth + radius)
    margin = radius + PLACE.margin
    found = []
    for y in np.arange(-s.half_y + margin, s.half_y - margin + 1e-9, 0.02):
        if s.doors and not any(y * h >= 0 for h in halves):
            continue  # behind a shut door
        clear = min(
            (np.linalg.norm(np.array([x, y]) - c) - r - radius for c, r in others), default=np.inf
        )
        if clear < PLACE.margin:
            continue
        if any(abs(c[1] - y) < r + GRIPPER.max_opening / 2 + 0.04 and c[0] > x for c, r in others):
            continue  # something in front of it, in the gripper's way
        p_W = s.X_WS @ np.array([x, y, 0.0])
        found.append((round(np.linalg.norm(p_W[:2]), 2), -min(clear, 0.2), p_W[:2]))
    return [p for *_, p in sorted(found, key=lambda f: f[:2])]


class Place(Action):
    """Put the held `object` down on `surface`, a shelf of the cabinet: stages transit, enter,
    lower, release, retreat. FAILURE, the arm held still, when the object is not held, the shelf
    is shut or no spot can be reached."""

    def __init__(self, robot_model, object, surface, name=None):
        self.object = robot_model.resolve_object(object)
        self.surface = robot_model.resolve_surface(surface)
        if self.surface.entry_W is None:
            raise ValueError(f"this Place puts objects on the cabinet's shelves, not on {surface}")
        self.model = robot_model.objects[self.object]
        super().__init__(robot_model, name or f"Place({self.object}, {surface})")
        self.plans = {}

    def start(self):
        # BEGIN SOLUTION: refuse (self.fail) when the object is not held or the shelf is shut; else try the free spots with plan_place and issue the first stage, "transit"
        holding = self.read("holding")
        if holding != self.object:
            return self.fail(f"{self.object} is not in the gripper (holding {holding})")
        s = self.surface
        door_open = self.read("door_open")
        if s.doors and not any(door_open.get(door, False) for door, _ in s.doors):
            return self.fail(f"{s.name} is shut in the cabinet: open a door first")
        X_WO = self.pose_of(self.object)
        q = self.q()
        X_WG = self.robot.X_WG(q)
        X_GO = X_WG.inverse() @ X_WO
        spots = free_spots(self.robot, s, self.object, X_WO, self.read("poses"), door_open)
        if not spots:
            return self.fail(f"no free spot on {s.name} for {self.object}")
        self.sync_world()
        failures = []
        for p_xy in spots[:MAX_SPOTS]:
            plans = self.plan_place(q, X_WG, X_GO, p_xy)
            if isinstance(plans, str):
                failures.append(f"spot ({p_xy[0]:.2f}, {p_xy[1]:.2f}): {plans}")
                continue
            self.plans = plans
            return self.issue("transit", plans["transit"])
        return self.fail(f"no reachable spot on {s.name}: " + " | ".join(failures[:3]))
        # END SOLUTION

    def place_poses(self, X_WG, X_GO, p_xy):
        """The gripper's poses (X_pre, X_entry, X_release) that carry the object, held at X_GO,
        in front of the shelf, into it PLACE.entry_height above p_xy, and down to
        PLACE.release_height; or why not (a str)."""
        # BEGIN SOLUTION: turn the gripper about the vertical to face the shelf; the object's centre over p_xy, its bottom PLACE.release_height (release) and PLACE.entry_height (entry) above the shelf; the pre-place backed out along entry_W
        s = self.surface
        # Turn about the vertical so that the approach (G's y) points into the shelf.
        y = X_WG.rotation().col(1)
        turn = np.arctan2(s.entry_W[1], s.entry_W[0]) - np.arctan2(y[1], y[0])
        R_WG = RotationMatrix.MakeZRotation(turn) @ X_WG.rotation()
        R_WO = R_WG @ X_GO.rotation()
        half_height = object_extent(self.model, R_WO, Z_W) / 2
        if 2 * half_height + PLACE.entry_height > s.ceiling - 0.01:
            return f"{self.object} is too tall for {s.name}"
        p_release = np.array([p_xy[0], p_xy[1], s.z + half_height + PLACE.release_height])
        p_entry = p_release + [0.0, 0.0, PLACE.entry_height - PLACE.release_height]
        # Back out along the entry until the object and 3 cm more are clear of the front edge.
        radius = footprint_radius(self.model, RigidTransform(R_WO, p_release))
        inside = np.dot(p_entry - s.front_W(), s.entry_W) + radius + 0.03
        p_pre = p_entry - max(inside, 0.05) * s.entry_W

        def gripper_at(p_O):  # the gripper's pose that puts the object's centre at p_O
            return RigidTransform(R_WG, p_O - R_WG @ X_GO.translation())

        return gripper_at(p_pre), gripper_at(p_entry), gripper_at(p_release)
        # END SOLUTION

    def plan_place(self, q, X_WG, X_GO, p_xy):
        """The plans "transit", "enter", "lower" and "retreat" that put the held object down at
        p_xy, from q; or why not (a str). (Given: IK and checked paths.)"""
        poses = self.place_poses(X_WG, X_GO, p_xy)
        if isinstance(poses, str):
            return poses
        X_pre, X_entry, X_release = poses
        robot, held = self.robot, (self.object, X_GO)
        entry = robot.solve_ik(X_entry, q, ignore=self.object)
        if not entry.success:
            return f"entry: {entry.message}"
        pre = robot.solve_ik(X_pre, entry.q, ignore=self.object, extra_seeds=False)
        if not pre.success:
            pre = robot.solve_ik(X_pre, q, ignore=self.object)
        if not pre.success:
            return f"pre-place: {pre.message}"
        transit, why = self.path_to(pre.q, q_start=q, held=held)
        if transit is None:
            return f"transit: {why}"
        line = self.line_knots(pre.q, X_pre, X_entry, self.object, MOTION.ik_min_distance)
        if isinstance(line, ik.IkResult):
            return f"enter: {line.message}"
        enter = robot.joint_plan(*line)
        why = robot.check_plan(enter, held=held)
        if why:
            return f"enter: {why}"
        low = robot.solve_ik(X_release, line[0][-1], ignore=self.object, extra_seeds=False)
        if not low.success:
            return f"lower: {low.message}"
        lower = robot.joint_plan([line[0][-1], low.q])
        # Out the way it came, the fingers open and the object left behind.
        robot.set_fingers(MOTION.wsg_open)
        drop = np.linalg.norm(X_entry.translation() - X_release.translation())
        retreat = robot.joint_plan([low.q] + line[0][::-1], [drop] + line[1][::-1])
        why = robot.check_plan(retreat, ignore=(self.object,))
        self.sync_world()
        if why:
            return f"retreat: {why}"
        return {"transit": transit, "enter": enter, "lower": lower, "retreat": retreat}

    def during(self, stage):
        # BEGIN SOLUTION: FAILURE if the object leaves the gripper before the release; else None
        if stage.name in ("transit", "enter", "lower") and self.read("holding") != self.object:
            return self.fail(f"{self.object} left the gripper during '{stage.name}'")
        return None
        # END SOLUTION

    def next_stage(self, stage):
        # BEGIN SOLUTION: transit -> enter -> lower -> release (self.hold with the fingers open) -> retreat -> SUCCESS if the object rests on the surface, else FAILURE
        if stage.name == "transit":
            return self.issue("enter", self.from_here(self.plans["enter"]))
        if stage.name == "enter":
            return self.issue("lower", self.from_here(self.plans["lower"]))
        if stage.name == "lower":
            return self.hold("release", MOTION.wsg_open)
        if stage.name == "release":
            return self.issue("retreat", self.from_here(self.plans["retreat"]))
        on = self.read("on").get(self.object)
        if on == self.surface.name:
            self.stage = None
            self.feedback_message = f"{self.object} on {on}"
            return Status.SUCCESS
        return self.fail(
            f"{self.object} is not on {self.surface.name} after the release (it is on {on})"
        )
        # END SOLUTION


# %% [markdown]
# ## One tick, by hand
#
# Before the diagram, your behaviour on its own: a blackboard written by hand with the snapshot
# (the can in the gripper, both doors open), one tick. It should return RUNNING and have written
# its first plan, the transit, starting where the arm is; the fingers stay closed (0).

# %%
robot = courses.robot_model  # the station's plant as a planning model (its own scratch context)
plant = robot.plant
context = plant.CreateDefaultContext()
poses = {n: plant.EvalBodyPoseInWorld(context, robot.object_bodies[n]) for n in robot.objects}
poses.update({d: plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(d)) for d in robot.doors})
q = np.array(scenario.iiwa_initial_position)

blackboard = py_trees.blackboard.Client(name="notebook")
for key in dict.fromkeys(READ_KEYS + WRITE_KEYS):
    blackboard.register_key(key, access=Access.WRITE)
blackboard.q, blackboard.v, blackboard.tau_external = q, np.zeros(7), np.zeros(7)
blackboard.wsg_width, blackboard.wsg_force = scenario.wsg_initial_position, 30.0
blackboard.poses, blackboard.time = poses, 0.0
blackboard.robot_moving, blackboard.plan_finished = False, True
blackboard.holding, blackboard.gripper_empty = SOUP, False
blackboard.on = {
    n: None if n == SOUP else robot.resting_on(n, X) for n, X in poses.items() if n in robot.objects
}
blackboard.door_open = {d: True for d in robot.doors}
blackboard.plan, blackboard.wsg_command = None, 0.0

mine = Place(robot, SOUP, SHELF)
mine.tick_once()
plan = blackboard.plan

# %%
# NBVAL_CHECK_OUTPUT
print(f"status {mine.status.name}; feedback: {mine.feedback_message.split(' (')[0]}")
print(
    f"plan: {plan.plan_type.name}, starts {np.max(np.abs(plan.q(0.0) - q)):.3f} rad from the arm; "
    f"fingers {blackboard.wsg_command:.3f} m"
)

# %% [markdown]
# ## Drop it in
#
# The stowing diagram from the snapshot with your `Place` in the tree, run until the tree's
# SUCCESS: the can should end on the bottom shelf. (It takes about 8 s of simulated time; the
# tree's last state is printed.)

# %%
# NBVAL_CHECK_OUTPUT
mine_built = build(lambda robot: Place(robot, SOUP, SHELF))
t_success, on, tree = run(mine_built)
print(f"SUCCESS: {t_success is not None}; the can rests on: {on}")

# %%
print(f"SUCCESS at t = {t_success} s\n{tree}")

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your behaviour and the course's from the same snapshot,
# ticked by hand and in the stowing diagram, compared as the autograder compares them. The score
# is the one the autograder will give; a line that is not full marks says what differs and, for the
# mistakes it recognises (a release before the can is down, a can released at the wrong height,
# a refusal that is not one), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
# The checks make Place refuse on purpose; keep the warnings it logs then out of the report.
logging.getLogger("manipulation.planning").setLevel(logging.ERROR)
result = self_check("planning/place_behaviour", Place)

# %% [markdown]
# ## Going further
#
# - Knock the can out of the gripper on the way (`stowing.KnockOut`, in chapter 4): does your
#   `during` notice, and does the tree recover by picking it up again?
# - Put the can on the table instead: an open surface is entered from above, not from the front.
#   What changes in `place_poses` and in the choice of spots? (The course's `Place` does both.)
# - The spot nearest the robot is not always the best: a spot further in leaves room for the next
#   object. Change `free_spots`' order and watch the time it costs.
