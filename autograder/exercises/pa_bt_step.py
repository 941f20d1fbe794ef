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
a door-and-key world (pa_bt_problems.KEYS_DOMAIN: rooms in a row, doors between them, some
locked, each locked door's key somewhere before it; one key in the hand at a time), the
problems and the reference step in pa_bt_problems.py:

- `case/...`: a condition and the actions of a problem (in a shuffled order): the student's
  subtree, compared with the reference's: which actions, their preconditions, the structure
  (the order of the alternatives is free);
- `loop/...`: the whole PA-BT loop, `grow_tree(..., expand=pa_bt_step)`, grown while acting in a
  `SymbolicWorld` that disturbs itself once (the held can knocked onto the table; the carried key
  dropped): the goal reached (and the grown tree, ticked once more there, succeeding at once,
  which a tree whose Fallbacks do not check their condition first does not), and the ticks it
  took and the tree's size, against the reference's.

The probe (kernel side) records each subtree as rows (kind, label, parent, memory) and each
loop's outcome; the grader (parent side) compares them with the reference's, recorded by the
same probe, and names the likely mistake. The student's step may not use the course's grower
(`grow_tree`, `_Grower`): refused by name in its code, and caught if it is called while the
student's step runs.
"""

from __future__ import annotations

import contextlib
import copy
import json
import sys

import numpy as np

from autograder.exercise import CheckSpec, Exercise
from autograder.exercises.pa_bt_problems import (
    case_literal,
    disturbed_world,
    load_task,
    make_problems,
    names,
    reference_step,
)

MAX_ITERATIONS = 40  # expansions of one loop
MAX_TICKS = 600  # ticks of one loop (the reference's: well under 100)
MAX_ROWS = 300  # nodes of one subtree recorded (the reference's are far fewer)
TICKS_SLACK = (1.25, 3)  # a loop's ticks within factor * the reference's + count
SIZE_SLACK = (0.8, 1.25, 3)  # a tree's size within [low * ref - count, high * ref + count]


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
            "PA-BT grown with your step, while acting and disturbed once, reaches the goal, "
            "where the tree, ticked again, succeeds at once",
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
        from autograder.exercises.secrets import variant_secret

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
        task = copy.deepcopy(tasks[problem])  # a step that changes the actions changes no other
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
        task = copy.deepcopy(task)
        world = disturbed_world(task, str(inputs[f"domain/{problem}"]))
        outcome = {"reached": False, "ticks": 0, "size": 0, "expansions": 0, "error": ""}
        outcome["idle"] = False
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
            # Ticked once more at the goal, a reactive tree succeeds at once, running nothing.
            grown.root.tick_once()
            outcome["idle"] = grown.root.status.name == "SUCCESS"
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
            if not (isinstance(loop, dict) and loop.get("reached") and loop.get("idle")):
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
                verb = {"error": "raised", "timeout": "ran out of time:"}.get(step["status"], "")
                for check in scores:
                    scores[check].append(0.0)
                    notes[check].append(f"{truth['literal']}: your step {verb} {why}".strip())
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
            if loop.get("idle") is not True:
                lines.append(
                    f"{problem}: the goal reached, but the grown tree, ticked once more at the "
                    "goal, does not succeed at once: it runs an action again"
                )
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
    """{check: (fraction, note)}, the "mistakes" recognised and whether the alternatives are
    "reordered", for one subtree against the truth (the achievers and their preconditions, the
    actions that delete the literal, the order the actions were given in)."""
    children = {k: [] for k in range(len(rows))}
    for k, (_, _, parent, _) in enumerate(rows):
        if parent >= 0:
            children[parent].append(k)
    actions = {}
    for k, (kind, label, _, _) in enumerate(rows):
        if kind == "action":
            actions.setdefault(label, k)
    mistakes = []
    out = {
        "achievers": _judge_achievers(set(actions), truth, mistakes),
        "reactive": _judge_reactive(rows, children, truth["literal"], mistakes),
    }
    out["preconditions"], out["order"] = _judge_sequences(
        rows, children, actions, truth["achievers"], mistakes
    )
    out["mistakes"] = mistakes
    want = set(truth["achievers"])
    mine_order = [label for label in sorted(actions, key=actions.get) if label in want]
    out["reordered"] = mine_order != [a for a in truth.get("order", []) if a in actions]
    return out


def _judge_achievers(mine: set, truth: dict, mistakes: list) -> tuple[float, str]:
    want = set(truth["achievers"])
    missing, extra = sorted(want - mine), sorted(mine - want)
    notes = []
    if missing:
        notes.append(f"missing {', '.join(missing[:4])}, whose effects make it true")
    if extra:
        notes.append(f"{', '.join(extra[:4])} do(es) not make it true")
        if set(extra) & set(truth["deleters"]):
            mistakes.append(MISTAKE_DELETES)
    fraction = len(mine & want) / len(mine | want) if mine | want else 1.0
    return fraction, "; ".join(notes)


def _judge_sequences(rows, children, actions, achievers, mistakes):
    """(preconditions, order) of the achievers found: each one's Sequence checks exactly its
    preconditions, and it comes last, after them (an action that needs nothing may stand alone
    under the Fallback)."""
    good_pre, good_order, pre_notes, order_notes = 0, 0, [], []
    for action in sorted(set(actions) & set(achievers)):
        k = actions[action]
        parent = rows[k][2]
        siblings = children[parent] if rows[parent][0] == "sequence" else []
        conditions = {rows[s][1] for s in siblings if rows[s][0] == "condition"}
        need = set(achievers[action])
        if conditions == need:
            good_pre += 1
        else:
            text = f"{action}'s Sequence"
            if need - conditions:
                text += f" lacks {', '.join(sorted(need - conditions)[:3])}"
                mistakes.append(MISTAKE_NO_PRECONDITIONS)
            if conditions - need:
                text += f" checks {', '.join(sorted(conditions - need)[:3])}, not a precondition"
            pre_notes.append(text)
        alone = not siblings and not need and parent == 0
        if alone or (
            siblings and siblings[-1] == k and all(rows[s][0] == "condition" for s in siblings[:-1])
        ):
            good_order += 1
        elif siblings and siblings[-1] != k:
            mistakes.append(MISTAKE_ACTION_FIRST)
            order_notes.append(f"{action} is not the last child of its Sequence")
        else:
            order_notes.append(f"{action} is not last in a Sequence of its conditions")
    count = len(achievers)
    return (
        (good_pre / count if count else 1.0, "; ".join(pre_notes[:2])),
        (good_order / count if count else 1.0, "; ".join(order_notes[:2])),
    )


def _judge_reactive(rows, children, literal, mistakes) -> tuple[float, str]:
    kind, _, _, memory = rows[0]
    first = children[0][0] if children[0] else None
    if kind != "selector":
        return 0.0, f"your subtree's root is a {kind}, not a Selector (Fallback)"
    if first is None or rows[first][:2] != ("condition", literal):
        mistakes.append(MISTAKE_NO_CONDITION)
        return 0.0, f"the Fallback's first child is not the condition {literal}?"
    if memory == 1:
        return 0.5, (
            "the Selector has memory: while an alternative runs, the condition is not checked "
            "again (memory=False)"
        )
    return 1.0, ""


EXERCISE = PaBtStepExercise()
