"""Exercise planning/pa_bt_step: one PA-BT expansion step (thesis 5.1, fig. 5-3).

The student writes `pa_bt_step(literal, actions, make_condition, make_action)`, the step at the
heart of PA-BT (Colledanchise, Marzinotto, Ögren): given the condition that failed (a `Literal`)
and the ground STRIPS actions (`ActionTemplate`s), the subtree that replaces it, a Fallback
(py_trees Selector, no memory) whose first child is the condition itself and whose other
children are, for each action whose effects make the literal true, a Sequence of the action's
preconditions (as conditions) and then the action, every leaf made with the factories given.
The course's `grow_tree` puts the single best action under the condition; the paper's step, this
one, puts every achieving action there, best first (the order the actions come in).

Two kinds of problems, drawn per student, in two domains: the stowing task's
(`manipulation/planning/pddl/stowing_domain.pddl`, the problems of planning/stowing_domain) and
a door-and-key world written here (KEYS_DOMAIN: rooms in a row, doors between them, some locked,
each locked door's key somewhere before it; one key in the hand at a time):

- `case/...`: a condition and the actions of a problem (in a shuffled order): the student's
  subtree, compared with the reference's: which actions, their preconditions, the structure
  (the order of the alternatives is free);
- `loop/...`: the whole PA-BT loop, `grow_tree(..., expand=pa_bt_step)`, grown while acting in a
  `SymbolicWorld` that disturbs itself once (the held can knocked onto the table; the carried key
  dropped): the goal reached, and the ticks it took and the tree's size, against the reference's.

The probe (kernel side) records each subtree as rows (kind, label, parent, memory) and each
loop's outcome; the grader (parent side) compares them with the reference's, recorded by the
same probe, and names the likely mistake. The student's step may not use the course's grower
(`grow_tree`, `_Grower`): refused by name in its code, and caught if it is called while the
student's step runs.
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from autograder.exercise import CheckSpec, Exercise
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
MAX_ITERATIONS = 40  # expansions of one loop
MAX_TICKS = 600  # ticks of one loop (the reference's: well under 100)
MAX_ROWS = 300  # nodes of one subtree recorded (the reference's are far fewer)
TICKS_SLACK = (1.25, 3)  # a loop's ticks within factor * the reference's + count
SIZE_SLACK = (0.8, 1.25, 3)  # a tree's size within [low * ref - count, high * ref + count]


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


# --- Recording a subtree (kernel side) ------------------------------------------------------------


class Factories:
    """make_condition and make_action over a SymbolicWorld that remember what they made."""

    def __init__(self, world):
        self.world = world
        self.made: dict[int, tuple[str, str]] = {}
        self.keep = []  # the nodes made (so no id is reused while recording)

    def make_condition(self, name, args=()):
        from manipulation.planning.strips import Literal

        node = self.world.make_condition(name, tuple(args))
        self.made[id(node)] = ("condition", str(Literal(str(name), tuple(map(str, args)))))
        self.keep.append(node)
        return node

    def make_action(self, name, args=()):
        from manipulation.planning.strips import GroundAction

        node = self.world.make_action(name, tuple(args))
        self.made[id(node)] = ("action", str(GroundAction(str(name), tuple(map(str, args)))))
        self.keep.append(node)
        return node


def record_tree(root, made: dict) -> list[list]:
    """The subtree as rows [kind, label, parent row, memory (1, 0, or -1 for none)], depth
    first; kind is selector, sequence, condition, action or other."""
    import py_trees

    if not isinstance(root, py_trees.behaviour.Behaviour):
        raise TypeError(
            f"pa_bt_step must return a py_trees behaviour (the Selector), not {type(root).__name__}"
        )
    rows, seen, stack = [], set(), [(root, -1)]
    while stack:
        if len(rows) == MAX_ROWS:
            raise ValueError(f"your subtree has more than {MAX_ROWS} nodes")
        node, parent = stack.pop()
        if id(node) in seen:
            raise ValueError(f"the node {node.name!r} appears twice in your subtree")
        seen.add(id(node))
        if isinstance(node, py_trees.composites.Selector):
            kind, label = "selector", str(node.name)
        elif isinstance(node, py_trees.composites.Sequence):
            kind, label = "sequence", str(node.name)
        elif id(node) in made:
            kind, label = made[id(node)]
        else:
            kind, label = "other", type(node).__name__
        memory = getattr(node, "memory", None)
        rows.append([kind, label[:120], parent, -1 if memory is None else int(bool(memory))])
        index = len(rows) - 1
        stack += [(child, index) for child in reversed(list(getattr(node, "children", [])))]
    return rows


@contextlib.contextmanager
def watching(codes: dict, used: list):
    """Records every call of the code objects `codes` ({code: name}) while it lasts."""
    previous = sys.getprofile()

    def profile(frame, event, arg):
        if event == "call" and frame.f_code in codes:
            used.append(codes[frame.f_code])

    sys.setprofile(profile)
    try:
        yield
    finally:
        sys.setprofile(previous)


def course_grower() -> dict:
    """The course's grower, which the student's step may not use: {label: object}."""
    from manipulation.planning import pa_bt

    return {
        "grow_tree (manipulation.planning.pa_bt)": pa_bt.grow_tree,
        "_Grower (manipulation.planning.pa_bt)": pa_bt._Grower,
        "the grader's reference step": reference_step,
    }


def _codes() -> dict:
    from manipulation.planning import pa_bt

    functions = [pa_bt.grow_tree, reference_step] + [
        getattr(pa_bt._Grower, m) for m in ("__init__", "expand", "choose", "stepped")
    ]
    return {f.__code__: f"it called the course's {f.__qualname__}" for f in functions}


# --- The exercise ---------------------------------------------------------------------------------

MISTAKE_DELETES = (
    "Likely mistake: you count actions that delete the condition as achieving it; only an "
    "action whose effects_add holds the literal makes it true (effects_del makes it false)"
)
MISTAKE_NO_CONDITION = (
    "Likely mistake: the Fallback's first child must be the condition itself: without it the "
    "Fallback runs an action even when its effect already holds (an achieved Pick is run again "
    "every tick), so the tree is not reactive"
)
MISTAKE_NO_PRECONDITIONS = (
    "Likely mistake: preconditions left out: each action's Sequence must check every one of its "
    "preconditions (make_condition for each of action.preconditions) before the action"
)
MISTAKE_REORDERED = (
    "Likely mistake: your alternatives are not in the order the actions come in; PA-BT hands "
    "them best first (those that need nothing being achieved above first), the Fallback tries "
    "them left to right, and PA-BT expands the first that fails"
)
MISTAKE_ACTION_FIRST = (
    "Likely mistake: the action comes before its preconditions in the Sequence: it must be the "
    "last child, after the conditions that say it may run"
)


class PaBtStepExercise(Exercise):
    name = "planning/pa_bt_step"
    title = "One PA-BT step: the subtree that achieves a failed condition"
    student_object = "pa_bt_step"
    kind = "function"
    signature = "pa_bt_step(literal, actions, make_condition, make_action) -> py_trees Selector"
    # The course's grower is checked by the probe itself (see course_grower): trapping it for
    # the whole probe would stop the probe's own PA-BT loop.
    forbidden = ()
    input_sets = ("pa_bt_step",)
    varies = True
    variant_note = (
        "the problems are drawn per student (the stowing problems as in planning/stowing_domain, "
        "the door-and-key worlds' rooms, locked doors and keys), and so are the conditions "
        "expanded; the domains and the disturbances are the same for everyone"
    )
    todo = (
        "write pa_bt_step: a Selector whose first child is the condition, then for each action "
        "whose effects add the literal a Sequence of its preconditions and the action"
    )
    checks = (
        CheckSpec(
            "achievers",
            2.5,
            "the subtree holds exactly the actions whose effects make the condition true",
        ),
        CheckSpec(
            "preconditions",
            2.0,
            "each achieving action's Sequence checks exactly its preconditions",
        ),
        CheckSpec(
            "reactive",
            1.5,
            "a Fallback (Selector without memory) whose first child is the condition itself",
        ),
        CheckSpec(
            "order",
            1.0,
            "in each Sequence the preconditions come first and the action last",
        ),
        CheckSpec(
            "loop",
            2.0,
            "PA-BT grown with your step, while acting and disturbed once, reaches the goal",
        ),
        CheckSpec(
            "ticks_size",
            1.0,
            "those loops take about the reference's ticks and grow a tree of about its size",
        ),
    )
    notebook_timeout = 120.0
    probe_timeout = 10.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"pa_bt_step": lambda: make_problems(4407)}

    def variant_inputs(self):
        from autograder.exercises.segmentation import variant_secret

        return make_problems(self.variant_seed(variant_secret()))

    def reference(self):
        return reference_step

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        from autograder.probe import static_uses

        mine = student is not reference_step
        if mine:
            evidence = static_uses(student, course_grower())
            if evidence:
                report.gate("forbidden", "; ".join(evidence))
                return
        used: list[str] = []
        codes = _codes() if mine else {}

        def guarded(*args):
            with watching(codes, used):
                return student(*args)

        tasks = {}
        for problem in names(inputs, "problem"):
            tasks[problem] = report.step(
                f"load/{problem}", lambda p=problem: load_task(inputs, p), self.probe_timeout
            )
        for case in names(inputs, "case"):
            report.step(
                f"case/{case}",
                lambda c=case: self._case(guarded, inputs, tasks, c, report),
                self.probe_timeout,
                gate_on_not_implemented=True,
            )
            if report.data["gate"] == "not_implemented":
                return
        for problem in names(inputs, "problem"):
            report.step(
                f"loop/{problem}",
                lambda p=problem: self._loop(guarded, inputs, tasks[p], p, report),
                self.probe_timeout,
            )
        if used:
            report.gate("forbidden", "; ".join(sorted(set(used))))

    def _case(self, step, inputs, tasks, case, report):
        from manipulation.planning.pa_bt import SymbolicWorld

        problem, predicate, seed = str(inputs[f"case/{case}"]).split("|")
        task = tasks[problem]
        literal = case_literal(task, predicate, int(seed))
        achievers = {
            str(a): [str(p) for p in a.preconditions]
            for a in task.actions
            if literal in a.effects_add
        }
        deleters = sorted(
            str(a)
            for a in task.actions
            if literal in a.effects_del and literal not in a.effects_add
        )
        actions = list(task.actions)
        np.random.default_rng(int(seed)).shuffle(actions)
        given = [str(a) for a in actions if str(a) in achievers]
        report.info(
            f"truth/{case}",
            {"literal": str(literal), "achievers": achievers, "deleters": deleters, "order": given},
        )
        factories = Factories(SymbolicWorld(task.initial_state, task.actions))
        tree = step(literal, actions, factories.make_condition, factories.make_action)
        report.info(f"tree/{case}", record_tree(tree, factories.made))

    def _loop(self, step, inputs, task, problem, report):
        from manipulation.planning.pa_bt import grow_tree
        from manipulation.planning.strips import PlanningError

        if task is None:
            raise RuntimeError("the problem did not load")
        world = disturbed_world(task, str(inputs[f"domain/{problem}"]))
        outcome = {"reached": False, "ticks": 0, "size": 0, "expansions": 0, "error": ""}
        try:
            grown = grow_tree(
                task.goals,
                task.actions,
                world.make_condition,
                world.make_action,
                world_state_fn=world.literals,
                max_iterations=MAX_ITERATIONS,
                max_ticks=MAX_TICKS,
                expand=step,
            )
            outcome.update(
                reached=set(task.goals) <= world.state,
                ticks=int(grown.ticks),
                size=len(list(grown.root.iterate())),
                expansions=len(grown.expansions),
            )
        except PlanningError as e:
            outcome["error"] = str(e)[:400]
        outcome["disturbed"] = int(world.disturbed)
        report.info(f"loop/{problem}", outcome)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        inputs = self.inputs()
        refs = {}
        for case in names(inputs, "case"):
            refs[f"truth/{case}"] = np.array(json.dumps(outputs.info(f"truth/{case}")))
        for problem in names(inputs, "problem"):
            loop = outputs.info(f"loop/{problem}")
            if not (isinstance(loop, dict) and loop.get("reached")):
                raise RuntimeError(f"the reference does not reach the goal of {problem}: {loop}")
            refs[f"ticks/{problem}"] = np.array(int(loop["ticks"]))
            refs[f"size/{problem}"] = np.array(int(loop["size"]))
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        cases = names(inputs, "case")
        scores = {c: [] for c in ("achievers", "preconditions", "reactive", "order")}
        notes = {c: [] for c in scores}
        mistakes, reordered = [], False
        for case in cases:
            truth = json.loads(str(refs[f"truth/{case}"]))
            step = outputs.step(f"case/{case}")
            rows = _rows(outputs.info(f"tree/{case}"))
            if step["status"] != "ok" or rows is None:
                why = step["error"] or "the probe's record of your subtree is malformed"
                for check in scores:
                    scores[check].append(0.0)
                    notes[check].append(f"{truth['literal']}: your step {step['status']}: {why}")
                continue
            verdict = judge(rows, truth)
            for check in scores:
                fraction, note = verdict[check]
                scores[check].append(fraction)
                if note:
                    notes[check].append(f"{truth['literal']}: {note}")
            mistakes += verdict["mistakes"]
            if verdict["reordered"]:
                reordered = True
        results = []
        for check in scores:
            fraction = float(np.mean(scores[check])) if scores[check] else 0.0
            results.append(self._result(check, fraction, notes[check], mistakes, len(cases)))
        if reordered:
            mistakes.append(MISTAKE_REORDERED)
        results += self._grade_loops(outputs, refs, inputs, mistakes)
        return results

    def _result(self, check, fraction, notes, mistakes, count):
        if fraction >= 1 - 1e-9:
            return self.result(check, 1.0, f"all {count} conditions: as the reference's")
        lines = notes[:3]
        likely = {
            "achievers": [MISTAKE_DELETES],
            "preconditions": [MISTAKE_NO_PRECONDITIONS],
            "reactive": [MISTAKE_NO_CONDITION],
            "order": [MISTAKE_ACTION_FIRST],
        }[check]
        lines += [m + "." for m in dict.fromkeys(mistakes) if m in likely]
        return self.result(check, fraction, "\n".join(lines))

    def _grade_loops(self, outputs, refs, inputs, mistakes):
        problems = names(inputs, "problem")
        reached, close, lines, slow = 0, 0, [], []
        for problem in problems:
            step = outputs.step(f"loop/{problem}")
            loop = outputs.info(f"loop/{problem}")
            if step["status"] != "ok" or not isinstance(loop, dict):
                lines.append(f"{problem}: {step['status']}: {step['error'] or 'no record'}")
                continue
            if loop.get("reached") is not True:
                error = str(loop.get("error") or "the goal does not hold")
                lines.append(f"{problem}: {error[:240]}" + (" ..." if len(error) > 240 else ""))
                continue
            reached += 1
            ticks, size = _int(loop.get("ticks")), _int(loop.get("size"))
            ref_ticks, ref_size = int(refs[f"ticks/{problem}"]), int(refs[f"size/{problem}"])
            low, high, count = SIZE_SLACK
            if (
                0 <= ticks <= TICKS_SLACK[0] * ref_ticks + TICKS_SLACK[1]
                and low * ref_size - count <= size <= high * ref_size + count
            ):
                close += 1
            else:
                slow.append(
                    f"{problem}: {ticks} ticks and {size} nodes, the reference {ref_ticks} "
                    f"ticks and {ref_size} nodes"
                )
        likely = [m + "." for m in dict.fromkeys(mistakes)]
        if reached == len(problems):
            loop_result = self.result(
                "loop", 1.0, f"all {len(problems)} problems: the goal reached"
            )
        else:
            loop_result = self.result(
                "loop",
                reached / len(problems),
                "\n".join(
                    [f"{len(problems) - reached} of {len(problems)} problems not solved:"]
                    + lines[:3]
                    + likely[:2]
                ),
            )
        if close == len(problems):
            size_result = self.result("ticks_size", 1.0, "ticks and tree sizes as the reference's")
        else:
            text = slow[:3] or ["(only the problems whose goal is reached count)"]
            if slow:
                text.append(
                    "more ticks or a bigger tree than the reference's: an alternative that "
                    "cannot help (or one missing) changes what PA-BT expands; keep the actions "
                    "in the order they come (best first)"
                )
            size_result = self.result(
                "ticks_size", close / len(problems), "\n".join(text + likely[:2])
            )
        return [loop_result, size_result]


def _int(value) -> int:
    return int(value) if isinstance(value, int) and not isinstance(value, bool) else -1


def _rows(data) -> list | None:
    """The recorded subtree's rows, validated (None if malformed)."""
    if not isinstance(data, list) or not data or len(data) > MAX_ROWS:
        return None
    rows = []
    for k, row in enumerate(data):
        if not (isinstance(row, list) and len(row) == 4):
            return None
        kind, label, parent, memory = row
        if kind not in ("selector", "sequence", "condition", "action", "other"):
            return None
        if not isinstance(label, str) or not isinstance(parent, int) or not -1 <= parent < k:
            return None
        if (parent == -1) != (k == 0) or memory not in (-1, 0, 1):
            return None
        rows.append((kind, label, parent, memory))
    return rows


def judge(rows: list, truth: dict) -> dict:
    """{check: (fraction, note)} and "mistakes" for one subtree against the truth (the
    achievers and their preconditions, the actions that delete the literal)."""
    literal, achievers = truth["literal"], truth["achievers"]
    deleters = set(truth["deleters"])
    children = {k: [] for k in range(len(rows))}
    for k, (_, _, parent, _) in enumerate(rows):
        if parent >= 0:
            children[parent].append(k)
    actions = {}
    for k, (kind, label, _, _) in enumerate(rows):
        if kind == "action":
            actions.setdefault(label, k)
    out, mistakes = {}, []

    # achievers
    mine, want = set(actions), set(achievers)
    missing, extra = sorted(want - mine), sorted(mine - want)
    notes = []
    if missing:
        notes.append(f"missing {', '.join(missing[:4])}, whose effects make it true")
    if extra:
        notes.append(f"{', '.join(extra[:4])} do(es) not make it true")
        if set(extra) & deleters:
            mistakes.append(MISTAKE_DELETES)
    fraction = len(mine & want) / len(mine | want) if mine | want else 1.0
    out["achievers"] = (fraction, "; ".join(notes))

    # preconditions, order
    good_pre, good_order, pre_notes, order_notes = 0, 0, [], []
    found = sorted(mine & want)
    for action in found:
        k = actions[action]
        parent = rows[k][2]
        siblings = children[parent] if rows[parent][0] == "sequence" else []
        conditions = {rows[s][1] for s in siblings if rows[s][0] == "condition"}
        need = set(achievers[action])
        if conditions == need:
            good_pre += 1
        else:
            lacking = sorted(need - conditions)
            text = f"{action}'s Sequence"
            if lacking:
                text += f" lacks {', '.join(lacking[:3])}"
                mistakes.append(MISTAKE_NO_PRECONDITIONS)
            if conditions - need:
                text += f" checks {', '.join(sorted(conditions - need)[:3])}, not a precondition"
            pre_notes.append(text)
        if siblings and siblings[-1] == k and all(rows[s][0] == "condition" for s in siblings[:-1]):
            good_order += 1
        else:
            if siblings and siblings[-1] != k:
                mistakes.append(MISTAKE_ACTION_FIRST)
                order_notes.append(f"{action} is not the last child of its Sequence")
            else:
                order_notes.append(f"{action} is not last in a Sequence of its conditions")
    out["preconditions"] = (good_pre / len(want) if want else 1.0, "; ".join(pre_notes[:2]))
    out["order"] = (good_order / len(want) if want else 1.0, "; ".join(order_notes[:2]))

    # reactive
    kind, _, _, memory = rows[0]
    first = children[0][0] if children[0] else None
    notes = []
    score = 0.0
    if kind != "selector":
        notes.append(f"your subtree's root is a {kind}, not a Selector (Fallback)")
    elif first is None or rows[first][:2] != ("condition", literal):
        notes.append(f"the Fallback's first child is not the condition {literal}?")
        mistakes.append(MISTAKE_NO_CONDITION)
    elif memory == 1:
        score = 0.5
        notes.append(
            "the Selector has memory: while an alternative runs, the condition is not checked "
            "again (memory=False)"
        )
    else:
        score = 1.0
    out["reactive"] = (score, "; ".join(notes))
    out["mistakes"] = mistakes
    mine_order = [label for label in sorted(actions, key=actions.get) if label in want]
    given = [a for a in truth.get("order", []) if a in mine]
    out["reordered"] = mine_order != given
    return out


EXERCISE = PaBtStepExercise()
