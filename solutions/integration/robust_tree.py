# ---
# jupyter:
#   autograder:
#     exercise: integration/robust_tree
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
# # Exercise: a stowing tree that recovers by itself
#
# Chapter 4's disturbance experiment (section 6) knocked the can out of the gripper on its way
# to the shelf, and the hand-designed tree of thesis fig. 5-1 still stowed it: `Place` failed,
# and "the tree's next tick" found `Holding(soup)?` false and picked the can again. Look at
# what happens in between. `Place`'s FAILURE goes up through the `Pick and place` Sequence to the
# root, which reports FAILURE for one tick; the BehaviorTree System then ticks the root again,
# and that second tick is what recovers. It is a retry from outside the tree, like the
# replanning the feed-forward plan needed.
#
# In this exercise the tree recovers **inside itself**. The autograder runs your tree once, as
# a robot runs a plan (chapter 4's `PlanExecutor`): **the root's first FAILURE is final**. You
# write one function, `MakeRobustStowingTree(robot_model, object, shelf)`, in the cell under
# **Your tree**: it builds the tree from the course's behaviours and py_trees' composites and
# decorators, and returns its root. Everything else in this notebook already works. The last
# cell, the **self-check**, scores your tree with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your function out of it, builds the tree for the soup can and the bottom shelf (and for the
# middle shelf, to see that it uses its arguments), and ticks it every 0.1 s in the ground-truth
# stowing diagram of chapter 4 (thesis fig. 6-3), with the can, the sugar box and the mustard
# bottle, in three scenes of its own:
#
# - **done**: the can already stands on the shelf: nothing to do;
# - **doors shut**: both cabinet doors shut, the can somewhere on the table (this run ends when
#   your tree, the door open, goes on to pick the can: the rest is the knock-out's);
# - **knock-out**: the task starts where `Pick` leaves it (the can lifted, in the gripper, the
#   doors open), and the can is knocked out of the gripper, back onto the table, at one of the
#   stages of `Place` (chapter 4's `KnockOut`).
#
# A scene ends at the root's first FAILURE, 15 s after the reference tree's time, or once it is
# decided (the pick after the door; SUCCESS, and half a second more to see that done stays done). Your scenes (where the can stands,
# when and where it is knocked out) are your own, drawn from your student id.
#
# | check | points | what |
# | --- | --- | --- |
# | `tree` | 1 | your function returns a py_trees tree with a `Pick` of the object and a `Place` of it on the shelf (for another shelf too), each behaviour in one place |
# | `done` | 1 | the can already on the shelf: SUCCESS from the first tick, the arm still |
# | `shut_doors` | 2.5 | both doors shut: a door opened, with the gripper empty, and the can picked after it |
# | `recovers` | 4 | knocked out of the gripper: the can picked again and stowed, the root never reporting FAILURE |
# | `time` | 1.5 | the pick after the door, and the SUCCESS after the knock-out, no more than 2 s after the reference's (none from 12 s later) |
#
# Your tree must be built by your function: the course's tree builders (`MakeStowingTree`,
# `MakePaBtStowingTree`, `MakeFeedForwardStowingTree`, PA-BT's `grow_tree`, STRIPS'
# `feed_forward_tree`) may not be used (a function that does scores 0). The behaviours
# themselves are the course's: use them.

# %%
import logging

import py_trees

from autograder import self_check
from manipulation.planning.behaviors import (
    Holding,
    On,
    OpenDoor,
    Pick,
    Place,
    Reachable,
    RobotModel,
)
from manipulation.planning.stowing import MakeStowingTree
from manipulation.tasks.stowing import stowing_scenario

Selector, Sequence = py_trees.composites.Selector, py_trees.composites.Sequence

# %% [markdown]
# ## The building blocks
#
# The behaviours are all in `manipulation.planning.behaviors` (the cell above imports the ones
# chapter 4's tree uses; import the others as you need them). The conditions (each returns
# SUCCESS or FAILURE at once, from the facts the BehaviorTree System writes to the blackboard):
#
# - `On(object, surface, robot_model)`: the object rests on the surface, free of the gripper;
# - `Holding(object, robot_model)`: the object is in the gripper; `GripperEmpty()`;
# - `Reachable(surface, robot_model)`: the arm can get at the surface (a shelf: a door in
#   front of it is open); `DoorOpen(door, robot_model)`; `AtHome(robot_model)`.
#
# The actions (RUNNING while their motions run, then SUCCESS or FAILURE):
#
# - `Pick(robot_model, object, grasp="side")`: grasp the object and lift it (a side grasp is
#   the kind a shelf takes); SUCCESS at once if it is already in the gripper;
# - `Place(robot_model, object, shelf)`: carry the held object to the shelf and put it down;
#   FAILURE when the object is not in the gripper, when the shelf is behind shut doors, and
#   when the object leaves the gripper on the way;
# - `OpenDoor(door, robot_model)`: open `"right_door"` or `"left_door"` (the left one's swing
#   is blocked here by the mustard bottle on the table); it needs the gripper empty, and
#   succeeds at once if the door is already open;
# - `MoveHome(robot_model)`.
#
# Composites, as in chapter 4: `Selector(name, memory, children)` (a fallback: the first child
# that does not fail) and `Sequence(name, memory, children)`; with `memory=True` a composite
# resumes at its running child instead of starting again from the left. Decorators
# (`py_trees.decorators`) change one child's status: `Retry(name, child, num_failures)` turns
# the child's first `num_failures - 1` failures into RUNNING (the child starts again at the next
# tick), `FailureIsRunning(name, child)` all of them, `Inverter(name, child)` swaps SUCCESS and
# FAILURE. A behaviour has one parent: make a new one for each place in the tree.
#
# Chapter 4's tree, for reference (with its inner Selectors' memory): after the knock-out its
# root fails for a tick, which ends a run here.

# %%
# NBVAL_CHECK_OUTPUT
robot_model = RobotModel(stowing_scenario())
print(py_trees.display.unicode_tree(MakeStowingTree(robot_model)))

# %% [markdown]
# ## Your tree
#
# Write `MakeRobustStowingTree(robot_model, object, shelf)`: the stowing tree for `object`
# (a name of the scenario's, `"005_tomato_soup_can"`) and `shelf` (`"bottom_shelf"`), its root
# returned. It should stow the can when it is done already (nothing to do), when the doors are
# shut (open one first, with the gripper empty), and when the can is knocked out of the gripper
# on the way (pick it again), without its root ever reporting FAILURE while the task can still
# be done.


# %% tags=["exercise"]
def MakeRobustStowingTree(robot_model, object, shelf):
    """The stowing tree for `object` and `shelf` that recovers inside itself; returns its root."""
    # BEGIN SOLUTION: build the tree (conditions, actions, composites) and return its root
    # Each attempt makes the shelf reachable (opens the door, unless a door in front of the
    # shelf is open already), makes sure the can is in the hand (picks it, unless it is held
    # already) and places it. With memory, so that an action that has started finishes before
    # the condition before it is looked at again (Holding would cut Pick off as the fingers close).
    door = Selector(
        "Reachable or open",
        memory=True,
        children=[Reachable(shelf, robot_model), OpenDoor("right_door", robot_model)],
    )
    hand = Selector(
        "Holding or pick",
        memory=True,
        children=[Holding(object, robot_model), Pick(robot_model, object, grasp="side")],
    )
    attempt = Sequence(
        "Pick and place", memory=True, children=[door, hand, Place(robot_model, object, shelf)]
    )
    # A failed attempt (the can knocked out of the gripper) is tried again from the top of the
    # branch at the next tick, where Holding? is false again and Pick runs: the failure never
    # reaches the root. After three failed attempts the tree gives up.
    retry = py_trees.decorators.Retry("Try again", attempt, num_failures=3)
    # The root has no memory: On? is checked first on every tick, so a stowed can is left alone.
    return Selector("Stow", memory=False, children=[On(object, shelf, robot_model), retry])
    # END SOLUTION


# %% [markdown]
# Your tree, as py_trees draws it (`{o}` and `{-}` mark memory, `-^-` a decorator):

# %%
# NBVAL_CHECK_OUTPUT
print(
    py_trees.display.unicode_tree(
        MakeRobustStowingTree(robot_model, "005_tomato_soup_can", "bottom_shelf")
    )
)

# %% [markdown]
# ## Self-check
#
# This runs the autograder's checks on your tree: its probe, in this kernel, on the common
# scenes (yours are drawn by the grader), scored against the reference tree's times. It
# simulates two stowing runs, a minute or so. A line that is not full marks says what happened
# and, for the mistakes it recognises (nothing that tries again, a retry of Place alone, no
# door branch, the door opened after the pick, no check that the task is done), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
# The knock-out makes Place fail on purpose; keep the warnings it logs then out of the report.
logging.getLogger("manipulation.planning").setLevel(logging.ERROR)
result = self_check("integration/robust_tree", MakeRobustStowingTree)

# %% [markdown]
# ## Going further
#
# - Run your tree with `run_stowing`'s loop of chapter 4, where a failed root is ticked again,
#   and compare: which of the trees the grader refuses recover there anyway, and why?
# - `Retry` gives up after a number of failures, `FailureIsRunning` never does. Which would you
#   want on a real robot, and what should the tree do once it gives up (put the can down? go
#   home?)?
# - Knock the can off twice: does your tree still stow it? How many failures should it allow?
