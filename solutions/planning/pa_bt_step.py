# ---
# jupyter:
#   autograder:
#     exercise: planning/pa_bt_step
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
# # Exercise: one PA-BT step
#
# Chapter 4 grew a behaviour tree for the stowing task with PA-BT (Planning and Acting using
# Behavior Trees, thesis fig. 5-3): start from a Sequence of the goal's conditions, tick it,
# and whenever a condition $C$ fails, replace it by a subtree that makes $C$ true, then tick
# again. That replacement is the step at the heart of PA-BT, and you write it here, as
# Colledanchise, Marzinotto and Ögren write it:
#
#     Fallback[ C?,
#               Sequence[ preconditions of A1 ..., A1 ],
#               Sequence[ preconditions of A2 ..., A2 ],
#               ... ]
#
# with one Sequence for **each** action $A_i$ whose effects make $C$ true. The chapter's
# `grow_tree` keeps only the best of them; the paper's step keeps them all, so a tree that
# picked the can from the table can also pick it from a shelf, should it end up there.
#
# A Fallback is py_trees' `Selector`. Read the subtree from the left: if $C$ already holds,
# nothing runs (that first child is what makes the tree *reactive*: an action whose effect
# holds is not run again); else the first alternative whose preconditions all hold runs its
# action.
#
# **What you write.** `pa_bt_step(literal, actions, make_condition, make_action)`, in the cell
# under **Your step**:
#
# - `literal`: the condition that failed, a `Literal` (`literal.name`, `literal.args`), e.g.
#   `Holding(soup)`;
# - `actions`: every ground STRIPS action of the problem, `ActionTemplate`s with
#   `preconditions`, `effects_add` and `effects_del` (lists of `Literal`s), `name` and `args`.
#   PA-BT hands them to you **best first** (those that need nothing being achieved above
#   first, then those with the fewest preconditions false now); keep that order;
# - `make_condition(name, args)`, `make_action(name, args)`: build one new leaf per call (a
#   condition that checks the world, an action that changes it). Build every leaf with them.
#
# It returns the subtree: a `py_trees.composites.Selector` without memory, whose first child is
# the condition `literal`, then one `py_trees.composites.Sequence` per achieving action (memory,
# as the chapter's grower makes them) of a condition for each precondition and, last, the
# action.
#
# **How it is graded.** The autograder runs this notebook in a fresh kernel and calls your
# `pa_bt_step` on problems of its own, in the stowing domain and in a door-and-key world (rooms
# in a row, doors between them, some locked, a key for each somewhere before its door, one key
# in the hand at a time), drawn for you:
#
# | check | points | what |
# | --- | --- | --- |
# | `achievers` | 2.5 | your subtree holds exactly the actions whose effects make the condition true |
# | `preconditions` | 2 | each of their Sequences checks exactly the action's preconditions |
# | `reactive` | 1.5 | a Selector without memory whose first child is the condition itself |
# | `order` | 1 | in each Sequence, the preconditions first and the action last |
# | `loop` | 2 | PA-BT grown with your step (`grow_tree(..., expand=pa_bt_step)`), acting while it grows and disturbed once (the can knocked out of the gripper, the key dropped), reaches the goal, and the tree, ticked once more there, succeeds at once |
# | `ticks_size` | 1 | those runs take about the ticks of the reference's, with a tree of about its size |
#
# The order of the alternatives does not count in the first four checks (PA-BT does not fix
# it), but it does in the runs: keep the order the actions come in. Your step must be your
# own: one that uses the course's grower (`grow_tree`, `_Grower`) scores 0.

# %%
import py_trees

from autograder import self_check
from manipulation.planning.pa_bt import SymbolicWorld, grow_tree, load_pddl, tick_tree
from manipulation.planning.strips import STOWING_DOMAIN, STOWING_PROBLEM, Literal

# %% [markdown]
# ## The actions
#
# The stowing problem of chapter 4 (the soup can on the table, to go onto the bottom shelf;
# both doors shut, the arm away from home), grounded by `load_pddl` into `ActionTemplate`s. One
# of them, with what it needs, adds and deletes:

# %%
# NBVAL_CHECK_OUTPUT
task = load_pddl(STOWING_DOMAIN, STOWING_PROBLEM)
pick = next(a for a in task.actions if str(a) == "Pick(soup, table)")
print(pick)
print("  preconditions:", ", ".join(map(str, pick.preconditions)))
print("  effects_add:  ", ", ".join(map(str, pick.effects_add)))
print("  effects_del:  ", ", ".join(map(str, pick.effects_del)))
print(len(task.actions), "actions in all")

# %% [markdown]
# ## Your step
#
# Only the literals in `effects_add` become true when an action runs; those in `effects_del`
# become false (Pick deletes `On(soup, table)`: it does not achieve it).


# %% tags=["exercise"]
def pa_bt_step(literal, actions, make_condition, make_action):
    """The PA-BT subtree that replaces the failed condition `literal`: a Selector of the
    condition, then a Sequence[preconditions..., action] for each action that achieves it."""
    # BEGIN SOLUTION: return Selector[condition, Sequence[preconditions..., action] per achiever]
    alternatives = []
    for action in actions:  # best first: keep their order
        if literal not in action.effects_add:
            continue
        checks = [make_condition(p.name, tuple(p.args)) for p in action.preconditions]
        alternatives.append(
            py_trees.composites.Sequence(
                name=f"Run {action}",
                memory=True,
                children=checks + [make_action(action.name, tuple(action.args))],
            )
        )
    guard = make_condition(literal.name, tuple(literal.args))
    return py_trees.composites.Selector(
        name=f"Achieve {literal}", memory=False, children=[guard] + alternatives
    )
    # END SOLUTION


# %% [markdown]
# ## Your step on one condition
#
# `Holding(soup)`: the can may be picked from any surface it could be on, so four
# alternatives, each checking where the can is, that the gripper is empty and the surface
# reachable.

# %%
# NBVAL_CHECK_OUTPUT
world = SymbolicWorld(task.initial_state, task.actions)
subtree = pa_bt_step(
    Literal.parse("Holding(soup)"), task.actions, world.make_condition, world.make_action
)
print(py_trees.display.unicode_tree(subtree))

# %% [markdown]
# ## The whole of PA-BT with your step
#
# `grow_tree(..., expand=pa_bt_step)` is the chapter's PA-BT loop with your step in place of
# the course's. Grown in the symbolic world, reset after each expansion (planned in a model
# before acting), it opens a door from home, then picks and places the can:

# %%
# NBVAL_CHECK_OUTPUT
grown = grow_tree(
    task.goals,
    task.actions,
    world.make_condition,
    world.make_action,
    world_state_fn=world.literals,
    reset_fn=world.reset,
    expand=pa_bt_step,
)
for n, expansion in enumerate(grown.expansions, 1):
    print(f"expansion {n}: {expansion}")
world.reset()
print("actions done:", ", ".join(world.log) or "none yet")

# %% [markdown]
# Run the grown tree from the start and knock the can out of the gripper the first time it is
# held: `Holding(soup)?` fails again on the next tick, and the same tree picks the can again,
# with no new expansion (thesis 5.1.1: "there is no need to replan").


# %%
# NBVAL_CHECK_OUTPUT
def knock_out_once(world, done):
    def before_tick(i):
        if not done and world.holds(Literal.parse("Holding(soup)")):
            done.append(i)
            world.disturb(
                add=[Literal.parse("On(soup, table)"), Literal.parse("GripperEmpty")],
                remove=[Literal.parse("Holding(soup)")],
            )

    return before_tick


knocked = []
statuses = tick_tree(grown.root, stop_on_failure=False, before_tick=knock_out_once(world, knocked))
print(f"{statuses[-1].name} after {len(statuses)} ticks, the can knocked out at tick {knocked}")
print("actions done:", ", ".join(world.log))

# %% [markdown]
# ## Self-check
#
# This runs the autograder's checks on your `pa_bt_step` (on the problems of the common
# variant; the autograder draws your own).

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("planning/pa_bt_step", pa_bt_step)

# %% [markdown]
# ## Going further
#
# - Print the tree `grown.root`: with every achiever in it, how much bigger is it than the
#   chapter's? Knock the can onto the middle shelf instead of the table: which of the two trees
#   still recovers without growing?
# - Hand your step the actions in the reverse order (`list(reversed(actions))`) and grow the
#   tree again: the Fallback tries its alternatives left to right, and PA-BT expands the first
#   one that fails.
# - Where two alternatives need opposite things (a key in the hand, the hand empty), PA-BT's
#   conflict test moves subtrees left; read `_Grower.conflict` in
#   `manipulation/planning/pa_bt.py`.
