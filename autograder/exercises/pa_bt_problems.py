"""The problems of the exercise planning/pa_bt_step: the door-and-key world, the seeded
problems in it and in the stowing domain, the conditions expanded, the world that disturbs
itself, and the reference step (see pa_bt_step.py)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from autograder.exercises.stowing_domain import DOMAIN_FILE as STOWING_DOMAIN_FILE
from autograder.exercises.stowing_domain import make_problems as stowing_problems

# The door-and-key world: `go` through an unlocked door, `take` a key (one at a time), `drop`
# it, `unlock` a door with its key from either side, `lock` it again (which no goal needs: it
# deletes `unlocked` and adds nothing). `joins` and `fits` never change (statics).
KEYS_DOMAIN = """\
(define (domain keys)
  (:requirements :strips :typing)
  (:types room door key)
  (:predicates
    (in ?r - room)
    (key-in ?k - key ?r - room)
    (carrying ?k - key)
    (hand-empty)
    (unlocked ?d - door)
    (joins ?d - door ?a - room ?b - room)
    (fits ?k - key ?d - door))
  (:action go
    :parameters (?d - door ?from - room ?to - room)
    :precondition (and (in ?from) (unlocked ?d) (joins ?d ?from ?to))
    :effect (and (in ?to) (not (in ?from))))
  (:action take
    :parameters (?k - key ?r - room)
    :precondition (and (in ?r) (key-in ?k ?r) (hand-empty))
    :effect (and (carrying ?k) (not (key-in ?k ?r)) (not (hand-empty))))
  (:action drop
    :parameters (?k - key ?r - room)
    :precondition (and (in ?r) (carrying ?k))
    :effect (and (key-in ?k ?r) (hand-empty) (not (carrying ?k))))
  (:action unlock
    :parameters (?d - door ?k - key ?r - room ?other - room)
    :precondition (and (in ?r) (carrying ?k) (fits ?k ?d) (joins ?d ?r ?other))
    :effect (and (unlocked ?d)))
  (:action lock
    :parameters (?d - door ?k - key ?r - room ?other - room)
    :precondition (and (in ?r) (carrying ?k) (fits ?k ?d) (joins ?d ?r ?other) (unlocked ?d))
    :effect (and (not (unlocked ?d)))))
"""
# Which stowing_domain problems the loops use (solvable ones), and the keys problems' key counts.
STOWING_LOOPS = ("open_0", "shut_1", "several_1")
KEYS_LOOPS = (1, 2, 2)
# The conditions the `case` problems expand, by predicate (each case one, drawn per student).
STOWING_CASES = ("Holding", "GripperEmpty", "Reachable", "AtHome", "On")
KEYS_CASES = ("In", "Carrying", "HandEmpty", "Unlocked", "KeyIn")
CASES_PER_DOMAIN = 4


# --- The reference step ---------------------------------------------------------------------------


def reference_step(literal, actions, make_condition, make_action):
    """The PA-BT step: Fallback[condition, Sequence[preconditions..., action] per achiever]."""
    import py_trees

    children = [make_condition(literal.name, tuple(literal.args))]
    for action in actions:
        if literal in action.effects_add:
            steps = [make_condition(p.name, tuple(p.args)) for p in action.preconditions]
            steps.append(make_action(action.name, tuple(action.args)))
            children.append(
                py_trees.composites.Sequence(name=f"Run {action}", memory=True, children=steps)
            )
    return py_trees.composites.Selector(name=f"Achieve {literal}", memory=False, children=children)


# --- The problems ---------------------------------------------------------------------------------


def keys_problem(rng, keys: int, name: str) -> str:
    """A door-and-key problem: rooms room0..room{n-1} in a row, the robot in room0 with its hand
    empty, the goal to be in the last room; `keys` of the doors locked, each key in a room before
    its door."""
    n = keys + 1 + int(rng.integers(0, 2))
    doors = [f"door{i}" for i in range(1, n)]
    locked = sorted(int(i) for i in rng.choice(np.arange(1, n), size=keys, replace=False))
    init = ["(in room0)", "(hand-empty)"]
    for i, door in enumerate(doors, 1):
        init += [f"(joins {door} room{i - 1} room{i})", f"(joins {door} room{i} room{i - 1})"]
        if i in locked:
            init += [f"(fits key{i} {door})", f"(key-in key{i} room{int(rng.integers(0, i))})"]
        else:
            init.append(f"(unlocked {door})")
    objects = [" ".join(f"room{i}" for i in range(n)) + " - room", " ".join(doors) + " - door"]
    if locked:
        objects.append(" ".join(f"key{i}" for i in locked) + " - key")
    return (
        f"(define (problem {name})\n  (:domain keys)\n  (:objects\n    "
        + "\n    ".join(objects)
        + "\n  )\n  (:init\n    "
        + "\n    ".join(init)
        + f"\n  )\n  (:goal (and (in room{n - 1}))))\n"
    )


def make_problems(seed: int) -> dict[str, np.ndarray]:
    """The problems of `seed`: `problem/{name}` (PDDL), `domain/{name}` ("stowing" or "keys"),
    `case/{k}` ("{problem}|{predicate}|{seed}": the condition is drawn from the problem's
    facts), every draw from the seed."""
    rng = np.random.default_rng(seed)
    out = {}
    stowing = stowing_problems(int(rng.integers(1 << 31)))
    for k, name in enumerate(STOWING_LOOPS):
        out[f"problem/stowing_{k}"] = np.array(str(stowing[f"problem/{name}"]))
        out[f"domain/stowing_{k}"] = np.array("stowing")
    for k, keys in enumerate(KEYS_LOOPS):
        out[f"problem/keys_{k}"] = np.array(keys_problem(rng, keys, f"keys_{k}"))
        out[f"domain/keys_{k}"] = np.array("keys")
    for domain, predicates, count in (
        ("stowing", STOWING_CASES, len(STOWING_LOOPS)),
        ("keys", KEYS_CASES, len(KEYS_LOOPS)),
    ):
        chosen = rng.choice(predicates, size=CASES_PER_DOMAIN, replace=False)
        for k, predicate in enumerate(chosen):
            problem = f"{domain}_{int(rng.integers(count))}"
            out[f"case/{domain}_{k}"] = np.array(
                f"{problem}|{predicate}|{int(rng.integers(1 << 31))}"
            )
    return out


def names(inputs, kind: str) -> list[str]:
    return sorted(k.split("/", 1)[1] for k in inputs if k.startswith(f"{kind}/"))


def domain_text(domain: str) -> str:
    return STOWING_DOMAIN_FILE.read_text() if domain == "stowing" else KEYS_DOMAIN


def load_task(inputs, problem: str):
    """The grounded problem (manipulation.planning.pa_bt.load_pddl; kernel side)."""
    from manipulation.planning.pa_bt import load_pddl

    with tempfile.TemporaryDirectory(prefix="pa-bt-") as tmp:
        d, p = Path(tmp) / "domain.pddl", Path(tmp) / "problem.pddl"
        d.write_text(domain_text(str(inputs[f"domain/{problem}"])))
        p.write_text(str(inputs[f"problem/{problem}"]))
        return load_pddl(d, p)


def case_literal(task, predicate: str, seed: int):
    """The condition a case expands: a fact of `predicate` that some action makes true, drawn
    by `seed` (sorted first, so the draw does not depend on grounding's order)."""
    facts = sorted(
        {lit for a in task.actions for lit in a.effects_add if lit.name == predicate}, key=str
    )
    if not facts:
        raise ValueError(f"no action makes a {predicate} true")
    return facts[int(np.random.default_rng(seed).integers(len(facts)))]


# --- A world that disturbs itself -----------------------------------------------------------------


def disturbed_world(task, domain: str):
    """A SymbolicWorld that, the first time the can is held (stowing) or a key carried (keys),
    undoes it at once: the can falls onto the table, the key onto the floor of the room."""
    from manipulation.planning.pa_bt import SymbolicWorld
    from manipulation.planning.strips import Literal

    held = "Holding" if domain == "stowing" else "Carrying"

    class DisturbedWorld(SymbolicWorld):
        disturbed = 0

        def apply(self, action):
            super().apply(action)
            grip = next((lit for lit in sorted(self.state, key=str) if lit.name == held), None)
            if self.disturbed or grip is None:
                return
            self.disturbed = len(self.log)
            if domain == "stowing":
                dropped = Literal("On", (grip.args[0], "table"))
                self.disturb(add=[dropped, Literal("GripperEmpty")], remove=[grip])
            else:
                room = next(lit for lit in self.state if lit.name == "In").args[0]
                dropped = Literal("KeyIn", (grip.args[0], room))
                self.disturb(add=[dropped, Literal("HandEmpty")], remove=[grip])

    return DisturbedWorld(task.initial_state, task.actions)
