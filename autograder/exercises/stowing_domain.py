"""Exercise planning/stowing_domain: write the stowing task's PDDL actions (thesis 5.1.1).

The student writes `stowing_actions()`, a function returning the PDDL text of the stowing
domain's four actions, `pick`, `place`, `open-door` and `move-home` (their parameters,
preconditions and effects), over the vocabulary the exercise gives: the types, the cabinet's
three shelves as constants and the predicates of the course's domain
(`manipulation/planning/pddl/stowing_domain.pddl`, everything before its first action:
DOMAIN_HEADER). The grader puts the student's actions after that header, and pyperplan plans
with the domain (breadth-first: the shortest plan) on seeded problems it generates
(`problems`): objects on the table and on the shelves, the doors open or shut, the arm at home
or not, the gripper empty or holding something, and goals of one to three objects on their
surfaces. Graded against the course's domain (the reference implementation), whose text the
student's may not be.

Problems, by group (each group one check):
- `open`: a door is open (so every shelf is reachable): one object to move;
- `shut`: both doors shut: a door must be opened from home with the gripper empty (the arm
  away from home, or holding something that must first be put down on the table);
- `several`: two or three objects to move, one at a time;
- `impossible`: problems no plan solves in the stowing task (a goal on a shelf of a cabinet
  whose doors are not in the problem; two objects in the gripper at once; an object on two
  surfaces): the student's domain must not find a plan either.

The probe (kernel side) parses the domain and runs pyperplan's breadth-first search on every
problem, with a time limit each, and records each plan as text. The grader (parent side)
validates every plan in the course's domain, grounded by pyperplan in the grader's process:
each step must be an action of the task whose preconditions hold, and the last state must hold
the goal. A valid plan as short as the course's shortest earns `shortest`. The reference-time
`reduce` also stores the plans of the course's domain with one of the common mistakes each
(MISTAKES), so that feedback names the one a submission makes.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import numpy as np

from autograder.exercise import CheckSpec, Exercise

# The course's domain, by path (the grader's side does not import the library; a test checks it
# is manipulation.planning.strips.STOWING_DOMAIN).
DOMAIN_FILE = (
    Path(__file__).resolve().parents[2]
    / "manipulation"
    / "planning"
    / "pddl"
    / "stowing_domain.pddl"
)
ITEMS = ("soup", "mustard", "meat", "gelatin", "sugar")
SHELVES = ("bottom_shelf", "middle_shelf", "top_shelf")
SURFACES = ("table",) + SHELVES
DOORS = ("left_door", "right_door")
GROUPS = {"open": 3, "shut": 3, "several": 3, "impossible": 3}  # problems per group
SOLVABLE = ("open", "shut", "several")
ACTIONS = {"pick": 2, "place": 2, "open-door": 1, "move-home": 0}  # name: its parameters
PLAN_SECONDS = 10.0  # s of search per problem (the course's domain: well under 0.1 s)
MAX_PLAN = 60  # steps of a plan kept


def _domain_text() -> str:
    return DOMAIN_FILE.read_text()


def _split(text: str) -> tuple[str, str]:
    """(the header: everything before the first action, the actions without the final ')')."""
    body = "\n".join(line.split(";", 1)[0] for line in text.splitlines())
    start = body.index("(:action")
    actions = body[start:].rstrip()
    if not actions.endswith(")"):
        raise ValueError("the domain does not end with ')'")
    return body[:start], actions[:-1]


def domain_header() -> str:
    """The stowing domain's vocabulary: its requirements, types, constants and predicates (the
    course's domain before its first action, comments removed)."""
    return _split(_domain_text())[0]


def course_actions() -> str:
    """The course's four actions (the reference implementation)."""
    return _split(_domain_text())[1]


def domain(actions: str) -> str:
    """The whole domain: the header, the actions, the closing parenthesis."""
    return domain_header() + "\n" + actions.strip() + "\n)\n"


def _normal(text: str) -> str:
    """PDDL without comments, case or whitespace (to tell the course's own text)."""
    text = "\n".join(line.split(";", 1)[0] for line in str(text).splitlines())
    return re.sub(r"\s+", "", text.lower())


# --- The problems ---------------------------------------------------------------------------------


def _problem(name, items, doors, init, goal) -> str:
    objects = [f"    {' '.join(items)} - item", "    table - surface"]
    if doors:
        objects.append(f"    {' '.join(doors)} - door")
    return (
        f"(define (problem {name})\n  (:domain stowing)\n  (:objects\n"
        + "\n".join(objects)
        + "\n  )\n  (:init\n"
        + "\n".join(f"    {fact}" for fact in init)
        + "\n  )\n  (:goal (and "
        + " ".join(goal)
        + "))\n)\n"
    )


def make_problems(seed: int) -> dict[str, np.ndarray]:
    """The problems of `seed`: {"problem/{group}_{k}": PDDL text} (GROUPS), every draw from the
    seed."""
    rng = np.random.default_rng(seed)
    out = {}

    def pick(options, n=1):
        return [str(x) for x in rng.choice(options, size=n, replace=False)]

    for group, count in GROUPS.items():
        for k in range(count):
            name = f"{group}_{k}"
            n = {"open": 1, "shut": 1, "several": 2 + k % 2}.get(group, 2)
            items = pick(ITEMS, n)
            doors = list(DOORS)
            init, goal = [], []
            opened = pick(DOORS, 1 + int(rng.integers(2))) if group != "shut" else []
            held = None
            if group == "shut" and k == 1:
                held = items[0]  # the can in the gripper: put down first, to open a door
            for item in items:
                if item == held:
                    init.append(f"(holding {item})")
                    continue
                where = "table" if group == "shut" or not opened else pick(SURFACES)[0]
                init.append(f"(on {item} {where})")
                others = [s for s in SURFACES if s != where]
                target = pick(SHELVES if group == "shut" or where == "table" else others)[0]
                goal.append(f"(on {item} {target})")
            if held is not None:
                goal.append(f"(on {held} {pick(SHELVES)[0]})")
            if group == "impossible":
                if k == 0:  # the shelves behind doors the problem does not have
                    doors, opened = [], []
                    init = [f"(on {item} table)" for item in items]
                    goal = [f"(on {items[0]} {pick(SHELVES)[0]})"]
                elif k == 1:  # two objects in the gripper at once
                    goal = [f"(holding {item})" for item in items]
                else:  # one object on two surfaces
                    init = [f"(on {item} table)" for item in items]
                    goal = [f"(on {items[0]} table)", f"(on {items[0]} {pick(SHELVES)[0]})"]
            if held is None:
                init.append("(gripper-empty)")
            init.append("(reachable table)")
            for door in opened:
                init.append(f"(door-open {door})")
            if opened:
                init += [f"(reachable {s})" for s in SHELVES]
            if rng.random() < 0.5:
                init.append("(at-home)")
            out[f"problem/{name}"] = np.array(_problem(name, items, doors, init, goal))
    return out


def problem_names(inputs) -> list[str]:
    return sorted(k.split("/", 1)[1] for k in inputs if k.startswith("problem/"))


def group_of(name: str) -> str:
    return name.rsplit("_", 1)[0]


# --- Planning and validating (pyperplan) ----------------------------------------------------------


class DomainError(ValueError):
    """The domain or a problem does not parse (the message says where)."""


def _parsed(domain_text: str, problem_text: str):
    from pyperplan.pddl.parser import Parser

    with tempfile.TemporaryDirectory(prefix="pddl-") as tmp:
        d, p = Path(tmp) / "domain.pddl", Path(tmp) / "problem.pddl"
        d.write_text(domain_text)
        p.write_text(problem_text)
        parser = Parser(str(d), str(p))
        try:
            parsed = parser.parse_domain()
        except BaseException as e:  # noqa: BLE001 - pyperplan raises anything, even SystemExit
            raise DomainError(f"the domain does not parse: {type(e).__name__}: {e}") from None
        try:
            return parser.parse_problem(parsed)
        except BaseException as e:  # noqa: BLE001
            raise DomainError(
                f"a problem does not parse with your domain: {type(e).__name__}: {e}"
            ) from None


def action_signatures(domain_text: str, problem_text: str) -> dict[str, list[str]]:
    """{action: [its parameters' types]} of the domain."""
    problem = _parsed(domain_text, problem_text)
    return {
        name: [next(iter(types)).name for _, types in action.signature]
        for name, action in problem.domain.actions.items()
    }


def shortest_plan(domain_text: str, problem_text: str) -> list[str] | None:
    """The shortest plan (pyperplan's breadth-first search) as operator names, e.g. `(pick soup
    table)`; None when there is none."""
    from pyperplan import grounding
    from pyperplan.search import breadth_first_search

    task = grounding.ground(_parsed(domain_text, problem_text))
    task.operators = sorted(task.operators, key=lambda op: op.name)  # a deterministic search
    plan = breadth_first_search(task)
    return None if plan is None else [op.name for op in plan]


def validate(problem_text: str, plan: list[str]) -> tuple[bool, str]:
    """(valid, why not) of `plan` in the course's domain (parent side)."""
    from pyperplan import grounding

    task = grounding.ground(
        _parsed(_domain_text(), problem_text),
        remove_statics_from_initial_state=False,
        remove_irrelevant_operators=False,
    )
    operators = {op.name: op for op in task.operators}
    state = set(task.initial_state)
    for k, step in enumerate(plan, 1):
        op = operators.get(_canonical(step))
        if op is None:
            return False, f"step {k}, {step}, is not an action of the stowing task"
        missing = sorted(op.preconditions - state)
        if missing:
            return False, f"step {k}, {step}, needs {' '.join(missing)}, which does not hold then"
        state = (state - op.del_effects) | op.add_effects
    missing = sorted(set(task.goals) - state)
    if missing:
        return False, f"after the last step the goal's {' '.join(missing)} does not hold"
    return True, ""


def _canonical(step: str) -> str:
    return "(" + " ".join(str(step).strip().strip("()").lower().split()) + ")"


# --- Models of the common mistakes (reference time) ----------------------------------------------

# name: (a replacement in the course's actions, whitespace collapsed: the mistake; its feedback)
MISTAKES = {
    "pick_keeps_on": (
        ("(holding ?o) (not (on ?o ?s))", "(holding ?o)"),
        "your pick leaves the object on the surface it lifted it from: delete (on ?o ?s)",
    ),
    "pick_keeps_empty": (
        ("(not (on ?o ?s)) (not (gripper-empty))", "(not (on ?o ?s))"),
        "your pick leaves the gripper empty, so a second pick can follow: delete (gripper-empty)",
    ),
    "open_door_anywhere": (
        ("(and (gripper-empty) (at-home)) :effect", "(and (gripper-empty)) :effect"),
        "your open-door runs wherever the arm is: the door-opening motion starts from home, "
        "so require (at-home)",
    ),
    "open_door_holding": (
        ("(and (gripper-empty) (at-home)) :effect", "(and (at-home)) :effect"),
        "your open-door runs with something in the gripper: the fingers hold the handle, so "
        "require (gripper-empty)",
    ),
    "place_anywhere": (
        ("(and (holding ?o) (reachable ?s))", "(and (holding ?o))"),
        "your place puts the object on a shelf the arm cannot get at: require (reachable ?s)",
    ),
    "door_opens_nothing": (
        (
            "(door-open ?d) (reachable bottom_shelf) (reachable middle_shelf) "
            "(reachable top_shelf)",
            "(door-open ?d)",
        ),
        "your domain finds no plan wherever a door must be opened: your open-door cannot run "
        "(its precondition: the gripper empty and the arm at home, nothing else) or opens "
        "nothing (its effect must make each of the three shelves reachable)",
    ),
    "door_opens_bottom_only": (
        (
            "(reachable bottom_shelf) (reachable middle_shelf) (reachable top_shelf)",
            "(reachable bottom_shelf)",
        ),
        "your open-door makes only the bottom shelf reachable: each door uncovers one half of "
        "every shelf, so add (reachable ...) for the middle and top shelves too",
    ),
}


def mistake_actions(mistake: str) -> str:
    """The course's actions with `mistake` made (reference time)."""
    text = " ".join(course_actions().split())
    old, new = MISTAKES[mistake][0]
    if text.count(old) != 1:
        raise ValueError(f"mistake {mistake}: {old!r} is not once in the course's actions")
    return text.replace(old, new)


# --- The exercise ---------------------------------------------------------------------------------


class StowingDomainExercise(Exercise):
    name = "planning/stowing_domain"
    title = "The stowing task's PDDL actions"
    student_object = "stowing_actions"
    kind = "function"
    signature = (
        "stowing_actions() -> str (the PDDL of the actions pick, place, open-door, move-home)"
    )
    # The course's domain is a text file, not an object to trap: the grader refuses its text.
    forbidden = ()
    input_sets = ("stowing_domain",)
    varies = True
    variant_note = (
        "the problems are drawn per student (which objects, where they stand, which doors are "
        "open, where they go); the groups and the vocabulary are the same for everyone"
    )
    todo = (
        "write the PDDL of the four actions (pick, place, open-door, move-home): their "
        "parameters, preconditions and effects"
    )
    checks = (
        CheckSpec(
            "parses",
            1.0,
            "the domain parses, with the actions pick(?o ?s), place(?o ?s), open-door(?d) "
            "and move-home()",
        ),
        CheckSpec("open", 2.0, "a door open: a plan that moves the object, valid in the task"),
        CheckSpec(
            "shut",
            2.0,
            "both doors shut: a valid plan that opens one from home with the gripper empty",
        ),
        CheckSpec("several", 2.0, "two or three objects: a valid plan, one object at a time"),
        CheckSpec("shortest", 1.5, "each valid plan as short as the course's shortest"),
        CheckSpec(
            "impossible",
            1.5,
            "where the task has no plan (the doors missing, two objects held, one object on two "
            "surfaces), your domain finds none either",
        ),
    )
    notebook_timeout = 120.0
    probe_timeout = PLAN_SECONDS + 5.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"stowing_domain": lambda: make_problems(5119)}

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return make_problems(self.variant_seed(variant_secret()))

    def reference(self):
        def stowing_actions():
            return course_actions()

        return stowing_actions

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        names = problem_names(inputs)

        def actions():
            text = student()
            if not isinstance(text, str):
                raise TypeError(
                    f"stowing_actions() must return the actions' PDDL as a str, not a "
                    f"{type(text).__name__}"
                )
            return text

        text = report.step("actions", actions, self.probe_timeout, gate_on_not_implemented=True)
        if text is None or report.data["gate"]:
            return
        text = text[:20000]
        report.info("actions_text", text)
        full = domain(text)

        def parse():
            signatures = action_signatures(full, str(inputs[f"problem/{names[0]}"]))
            report.info("signatures", signatures)

        report.step("parse", parse, self.probe_timeout)
        if report.data["steps"]["parse"]["status"] != "ok":
            return
        for name in names:

            def plan(name=name):
                found = shortest_plan(full, str(inputs[f"problem/{name}"]))
                report.info(f"plan/{name}", None if found is None else found[:MAX_PLAN])

            report.step(f"plan/{name}", plan, PLAN_SECONDS)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        inputs = self.inputs()
        refs = {}
        for name in problem_names(inputs):
            problem = str(inputs[f"problem/{name}"])
            plan = outputs.info(f"plan/{name}")
            refs[f"length/{name}"] = np.array(-1 if plan is None else len(plan))
            for mistake in MISTAKES:
                found = shortest_plan(domain(mistake_actions(mistake)), problem)
                refs[f"mistake/{mistake}/{name}"] = np.array(
                    "none" if found is None else " ".join(found)
                )
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        names = problem_names(inputs)
        text = outputs.info("actions_text")
        if isinstance(text, str) and _normal(text) == _normal(course_actions()):
            return self.zero(
                "Not graded: your stowing_actions returns the course's own actions "
                "(manipulation/planning/pddl/stowing_domain.pddl). The exercise is to write "
                "them yourself."
            )
        step = outputs.step("parse")
        if step["status"] != "ok":
            text = f"Not graded: {step['error'] or 'your domain was not parsed'}"
            if "parse" in step["error"]:
                text += "\n" + _syntax_hint(outputs.info("actions_text"))
            return [self.result(c.name, 0.0, text) for c in self.checks]
        results = [self._grade_parses(outputs.info("signatures"))]
        plans, notes = {}, {}
        for name in names:
            plans[name], notes[name] = self._plan(outputs, name)
        verdicts = {}
        for name in names:
            problem = str(inputs[f"problem/{name}"])
            if plans[name] is None:
                verdicts[name] = (False, notes[name] or "your domain finds no plan")
            else:
                verdicts[name] = validate(problem, plans[name])
        likely = _likely_mistake(plans, refs, names)
        for group in SOLVABLE:
            mine = [n for n in names if group_of(n) == group]
            bad = [n for n in mine if not verdicts[n][0]]
            fraction = 1 - len(bad) / len(mine)
            if not bad:
                results.append(self.result(group, 1.0, f"all {len(mine)} problems: a valid plan"))
                continue
            lines = [f"{len(bad)} of the {len(mine)} problems have no valid plan:"]
            for n in bad[:2]:
                lines.append(f"  {n}: {verdicts[n][1]}" + _shown(plans[n]))
            if likely:
                lines.append(f"Likely mistake: {likely}.")
            elif any(plans[n] is None for n in bad):
                lines.append(
                    "Where your domain finds no plan, one of your actions needs something no "
                    "action makes true, or lacks an effect the task's has (pick adds (holding "
                    "?o), place (on ?o ?s) and (gripper-empty), open-door the shelves' "
                    "(reachable ...))"
                )
            results.append(self.result(group, fraction, "\n".join(lines)))
        results.append(self._grade_shortest(names, plans, verdicts, refs))
        results.append(self._grade_impossible(names, plans, likely))
        return results

    def _plan(self, outputs, name):
        step = outputs.step(f"plan/{name}")
        if step["status"] != "ok":
            return None, f"planning with your domain {step['status']}: {step['error']}"
        plan = outputs.info(f"plan/{name}")
        if plan is None:
            return None, ""
        if not isinstance(plan, list) or not all(isinstance(s, str) for s in plan):
            return None, "the probe's record of the plan is malformed"
        return [s[:200] for s in plan[:MAX_PLAN]], ""

    def _grade_parses(self, signatures):
        if not isinstance(signatures, dict):
            return self.result("parses", 0.0, "the probe did not record your actions")
        lines = []
        for action, count in ACTIONS.items():
            mine = signatures.get(action)
            if mine is None:
                lines.append(f"there is no action {action}")
            elif not isinstance(mine, list) or len(mine) != count:
                lines.append(f"{action} takes {count} parameter(s), yours {len(mine or [])}")
        extra = sorted(set(signatures) - set(ACTIONS))
        if extra:
            lines.append(f"the task has no actions {', '.join(map(str, extra))[:200]}")
        if not lines:
            return self.result("parses", 1.0, "the domain parses, with the task's four actions")
        return self.result("parses", max(0.0, 1 - 0.25 * len(lines)), "\n".join(lines))

    def _grade_shortest(self, names, plans, verdicts, refs):
        solvable = [n for n in names if group_of(n) in SOLVABLE]
        longer = []
        for n in solvable:
            shortest = int(refs[f"length/{n}"])
            if not verdicts[n][0] or len(plans[n]) != shortest:
                longer.append((n, shortest))
        if not longer:
            return self.result("shortest", 1.0, "every plan valid and as short as the course's")
        lines = []
        for n, shortest in longer[:2]:
            if verdicts[n][0]:
                lines.append(
                    f"{n}: your plan has {len(plans[n])} steps, the shortest {shortest}"
                    + _shown(plans[n])
                    + ": an action of yours requires more than the task's (e.g. the arm at "
                    "home to pick or place)"
                )
            else:
                lines.append(f"{n}: no valid plan (see the groups' checks)")
        return self.result("shortest", 1 - len(longer) / len(solvable), "\n".join(lines))

    def _grade_impossible(self, names, plans, likely):
        mine = [n for n in names if group_of(n) == "impossible"]
        found = [n for n in mine if plans[n] is not None]
        if not found:
            return self.result("impossible", 1.0, "no plan where the task has none")
        lines = [
            f"your domain finds a plan for {len(found)} of the {len(mine)} problems the task "
            "cannot solve:"
        ]
        for n in found[:2]:
            lines.append(f"  {n}: {_shown(plans[n]).strip(' :')}")
        lines.append(
            f"Likely mistake: {likely}."
            if likely
            else "an action of yours requires less, or does more, than the task's"
        )
        return self.result("impossible", 1 - len(found) / len(mine), "\n".join(lines))


def _syntax_hint(text) -> str:
    """What is likely wrong with actions that do not parse."""
    text = text if isinstance(text, str) else ""
    if re.search(r":precondition\s*\(\s*\)", text):
        return "an empty precondition is written (and): pyperplan does not read ()"
    if text.count("(") != text.count(")"):
        return (
            f"your actions have {text.count('(')} '(' and {text.count(')')} ')': every "
            "parenthesis must be closed (and no action may close the domain: the grader does)"
        )
    return (
        "your actions go after the vocabulary: each (:action name :parameters (...) "
        ":precondition (and ...) :effect (and ...)), with the predicates and types it declares"
    )


def _shown(plan) -> str:
    if not plan:
        return ""
    text = " ".join(plan[:8]) + (" ..." if len(plan) > 8 else "")
    return f" (your plan: {text})"


def _likely_mistake(plans, refs, names) -> str:
    """The mistake whose model plans exactly as the student's domain does on every problem
    (and differs from the course's somewhere), or ''."""
    for mistake, (_, feedback) in MISTAKES.items():
        same = all(
            str(refs[f"mistake/{mistake}/{n}"])
            == ("none" if plans[n] is None else " ".join(plans[n]))
            for n in names
        )
        if same:
            return feedback
    return ""


EXERCISE = StowingDomainExercise()
