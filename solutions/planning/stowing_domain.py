# ---
# jupyter:
#   autograder:
#     exercise: planning/stowing_domain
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
# # Exercise: the stowing task as a planning domain (PDDL)
#
# Chapter 4 planned the stowing task with STRIPS (thesis section 5.1.1): a PDDL *domain* says
# which actions there are, when each may run (its precondition) and what it changes (its
# effects); a *problem* says what holds at the start and what must hold at the end; a planner
# (pyperplan) searches for a sequence of actions from one to the other. The plan's actions are
# the behaviours' names (`pick` is `Pick`, `open-door` is `OpenDoor`), so a plan can be run by the
# robot as a feed-forward tree.
#
# You write the domain's four actions, `pick`, `place`, `open-door` and `move-home`, in the cell
# under **Your actions**, over the vocabulary given below. Everything else in this notebook
# already works. The last cell, the **self-check**, scores your actions with the autograder's
# own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, calls
# your `stowing_actions()`, puts its text after the vocabulary and plans with pyperplan's
# breadth-first search (the shortest plan) on problems of its own: objects on the table and on
# the shelves, the doors open or shut, the arm at home or away, the gripper empty or holding
# something. Each plan is then checked in the course's domain: every step must be allowed where
# it comes, and the end must hold the goal.
#
# | check | points | what |
# | --- | --- | --- |
# | `parses` | 1 | the domain parses, with `pick(?o ?s)`, `place(?o ?s)`, `open-door(?d)`, `move-home()` |
# | `open` | 2 | a door open: a valid plan that moves the object |
# | `shut` | 2 | both doors shut: a valid plan, which opens a door from home with the gripper empty |
# | `several` | 2 | two or three objects: a valid plan, one object at a time |
# | `shortest` | 1.5 | each valid plan as short as the shortest in the course's domain |
# | `impossible` | 1.5 | where the task has no plan (the doors not in the problem, two objects held, one object on two surfaces), your domain finds none |
#
# Your actions must be your own: returning the course's `stowing_domain.pddl` scores 0.

# %%
import tempfile
from pathlib import Path

from autograder import self_check
from manipulation.planning.strips import STOWING_DOMAIN, STOWING_PROBLEM, solve

# %% [markdown]
# ## The vocabulary
#
# The types, the cabinet's shelves and the predicates are given: they are the course's domain
# up to its first action. An `item` rests `on` a `surface` (the table, or one of the three
# shelves, which are constants of the domain), or the gripper is `holding` it; the gripper is
# empty or not; a `door` is open or not; a surface is `reachable` when the arm can get at it (the
# table always, the shelves once a door is open: each door uncovers one half of every shelf);
# the arm is `at-home` or not.

# %%
text = STOWING_DOMAIN.read_text()
VOCABULARY = "\n".join(line.split(";")[0] for line in text[: text.index("(:action")].splitlines())
VOCABULARY = "\n".join(line for line in VOCABULARY.splitlines() if line.strip())
print(VOCABULARY)

# %% [markdown]
# ## Your actions
#
# Write each action as `(:action name :parameters (...) :precondition (and ...) :effect (and
# ...))`, a deleted fact as `(not (fact))`:
#
# - **`pick`** `?o - item ?s - surface`: the object is on the surface, the gripper is empty and
#   the surface is reachable. Afterwards the gripper holds the object, which is no longer on the
#   surface; the gripper is not empty, and the arm is no longer at home.
# - **`place`** `?o - item ?s - surface`: the gripper holds the object and the surface is
#   reachable. Afterwards the object is on the surface, the gripper empty and holding nothing,
#   the arm not at home.
# - **`open-door`** `?d - door`: the door-opening motion starts from home and needs the fingers
#   free for the handle. Afterwards the door is open, every shelf reachable, the arm not at home.
# - **`move-home`**, no parameters, no precondition (written `(and)`: pyperplan does not read
#   an empty `()`): afterwards the arm is at home.


# %% tags=["exercise"]
def stowing_actions() -> str:
    """The PDDL of the stowing domain's four actions, over the vocabulary above."""
    # BEGIN SOLUTION: return the PDDL of the actions pick, place, open-door and move-home
    return """
  (:action pick
    :parameters (?obj - item ?from - surface)
    :precondition (and (gripper-empty) (on ?obj ?from) (reachable ?from))
    :effect (and (holding ?obj) (not (gripper-empty)) (not (on ?obj ?from)) (not (at-home))))

  (:action place
    :parameters (?obj - item ?to - surface)
    :precondition (and (reachable ?to) (holding ?obj))
    :effect (and (on ?obj ?to) (not (holding ?obj)) (gripper-empty) (not (at-home))))

  (:action open-door
    :parameters (?door - door)
    :precondition (and (at-home) (gripper-empty))
    :effect (and (door-open ?door) (not (at-home))
                 (reachable bottom_shelf) (reachable middle_shelf) (reachable top_shelf)))

  (:action move-home
    :parameters ()
    :precondition (and)
    :effect (at-home))
"""
    # END SOLUTION


# %% [markdown]
# ## Planning with your domain
#
# The domain is the vocabulary, your actions and a closing parenthesis. The course's stowing
# problem: the soup can on the table, to go onto the bottom shelf, both doors shut, the arm away
# from home. The shortest plan goes home, opens a door, picks the can and places it.


# %%
def plan(problem_text: str) -> list:
    """The shortest plan (breadth-first) for the problem, with your domain."""
    with tempfile.TemporaryDirectory() as folder:
        domain_file = Path(folder) / "domain.pddl"
        domain_file.write_text(VOCABULARY + "\n" + stowing_actions() + "\n)\n")
        problem_file = Path(folder) / "problem.pddl"
        problem_file.write_text(problem_text)
        return solve(domain_file, problem_file, search="bfs")


# %%
# NBVAL_CHECK_OUTPUT
for step in plan(STOWING_PROBLEM.read_text()):
    print(step)

# %% [markdown]
# A harder start: the can already in the gripper, the mustard on the table to go onto the top
# shelf too, both doors shut. The door-opening motion needs the fingers free, so the plan first
# puts the can down on the table.

# %%
# NBVAL_CHECK_OUTPUT
HARDER = """
(define (problem stow-two)
  (:domain stowing)
  (:objects soup mustard - item  table - surface  left_door right_door - door)
  (:init (holding soup) (on mustard table) (reachable table))
  (:goal (and (on soup bottom_shelf) (on mustard top_shelf))))
"""
for step in plan(HARDER):
    print(step)

# %% [markdown]
# ## Self-check
#
# This runs the autograder's checks on your `stowing_actions` (on the problems of the common
# variant; the autograder may draw your own).

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("planning/stowing_domain", stowing_actions)

# %% [markdown]
# ## Going further
#
# - Give `open-door` a door of its own half: `(reachable ...)` for one half of each shelf per
#   door. How many predicates and constants does plain STRIPS need for it, and how much longer
#   do the plans get?
# - The shortest plan is not always the one the robot should run: a `move-home` costs seconds,
#   a `pick` far more. pyperplan's A* takes action costs only in PDDL with `:action-costs`.
# - Chapter 4's PA-BT grows a reactive tree from the same actions: what does it do when the can
#   is knocked out of the gripper, where the plan above would just go on?
