"""STRIPS planning with pyperplan (thesis 5.1.1): PDDL in, a plan of the behaviours' actions out.

`solve(domain_file, problem_file, heuristic="hff")` parses and grounds the PDDL files with
pyperplan, searches with its A* and the h_FF, h_add or h_max heuristic, and returns the plan as
`GroundAction`s named like the behaviours (`Pick(soup, table)`). `feed_forward_tree` turns a plan
into a py_trees Sequence that runs it open loop, the way a PDDL plan is sent to a robot.

PDDL names are lisp style (`open-door`, `gripper-empty`); the behaviours and conditions are
CamelCase (`OpenDoor`, `GripperEmpty`). `camel_case` is the one rule between the two.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import py_trees
from pyperplan import grounding
from pyperplan import search as pyperplan_search
from pyperplan.heuristics.relaxation import hAddHeuristic, hFFHeuristic, hMaxHeuristic
from pyperplan.pddl.parser import Parser

PDDL_DIR = Path(__file__).parent / "pddl"
STOWING_DOMAIN = PDDL_DIR / "stowing_domain.pddl"
STOWING_PROBLEM = PDDL_DIR / "stowing_problem.pddl"
CLUTTER_DOMAIN = PDDL_DIR / "clutter_domain.pddl"
CLUTTER_PROBLEM = PDDL_DIR / "clutter_problem.pddl"

# The PDDL files use short object names; these are the YCB models they stand for.
YCB_MODELS = {
    "cracker": "003_cracker_box",
    "sugar": "004_sugar_box",
    "soup": "005_tomato_soup_can",
    "mustard": "006_mustard_bottle",
    "gelatin": "009_gelatin_box",
    "meat": "010_potted_meat_can",
}

HEURISTICS = {"hff": hFFHeuristic, "hadd": hAddHeuristic, "hmax": hMaxHeuristic}
SEARCHES = {
    "astar": pyperplan_search.astar_search,
    "gbf": pyperplan_search.greedy_best_first_search,
    "bfs": pyperplan_search.breadth_first_search,  # blind: ignores the heuristic
}


class PlanningError(RuntimeError):
    """A PDDL file that does not parse, a problem with no plan, or a tree that cannot be grown."""


def camel_case(pddl_name: str) -> str:
    """`open-door` -> `OpenDoor`, `gripper-empty` -> `GripperEmpty`, `pick` -> `Pick`."""
    return "".join(part.capitalize() for part in re.split(r"[-_]", pddl_name) if part)


def split_pddl_atom(text: str) -> tuple[str, tuple[str, ...]]:
    """`(pick soup table)` -> (`pick`, (`soup`, `table`)), as pyperplan writes facts and
    operators."""
    words = text.strip().strip("()").split()
    if not words:
        raise ValueError(f"empty PDDL atom: {text!r}")
    return words[0], tuple(words[1:])


@dataclass(frozen=True)
class Literal:
    """A ground predicate, named like its condition behaviour: `On(soup, table)`, `GripperEmpty`."""

    name: str
    args: tuple[str, ...] = ()

    def __str__(self) -> str:
        return f"{self.name}({', '.join(self.args)})" if self.args else self.name

    @classmethod
    def from_pddl(cls, fact: str) -> "Literal":
        """From pyperplan's fact string, e.g. `(on soup table)`."""
        name, args = split_pddl_atom(fact)
        return cls(camel_case(name), args)

    @classmethod
    def parse(cls, text: str) -> "Literal":
        """From the printed form, e.g. `On(soup, table)` or `GripperEmpty`."""
        match = re.fullmatch(r"\s*(\w+)\s*(?:\((.*)\))?\s*", text)
        if match is None:
            raise ValueError(f"not a literal: {text!r} (expected e.g. 'On(soup, table)')")
        args = tuple(a.strip() for a in (match.group(2) or "").split(",") if a.strip())
        return cls(match.group(1), args)


@dataclass(frozen=True)
class GroundAction:
    """One step of a plan, named like its behaviour: `GroundAction("Pick", ("soup", "table"))`."""

    name: str
    args: tuple[str, ...] = ()

    def __str__(self) -> str:
        return f"{self.name}({', '.join(self.args)})" if self.args else self.name

    @classmethod
    def from_pddl(cls, operator_name: str) -> "GroundAction":
        """From pyperplan's operator name, e.g. `(open-door left_door)`."""
        name, args = split_pddl_atom(operator_name)
        return cls(camel_case(name), args)


def _parse(domain_file, problem_file):
    """Parse both files with pyperplan; a missing file or a parse error names the file."""
    domain_file, problem_file = Path(domain_file), Path(problem_file)
    for kind, path in (("domain", domain_file), ("problem", problem_file)):
        if not path.is_file():
            raise FileNotFoundError(f"PDDL {kind} file not found: {path}")
    parser = Parser(str(domain_file), str(problem_file))
    # pyperplan raises ParseError, SemanticError or plain ValueErrors; say which file failed.
    try:
        domain = parser.parse_domain()
    except Exception as error:
        raise PlanningError(f"cannot parse PDDL domain {domain_file}: {error}") from error
    try:
        problem = parser.parse_problem(domain)
    except Exception as error:
        raise PlanningError(f"cannot parse PDDL problem {problem_file}: {error}") from error
    return problem


def ground(domain_file, problem_file, keep_all_operators: bool = False):
    """Parse and ground the files into a pyperplan `Task` (facts, initial state, goals, operators).

    Returns `(task, problem)`: the parsed `problem` keeps what grounding loses, the order of the
    goals and of each action's preconditions. `keep_all_operators=False` lets pyperplan drop the
    operators that cannot help reach the goal (right for search, wrong for PA-BT, whose goals
    may differ from the problem's).
    """
    problem = _parse(domain_file, problem_file)
    task = grounding.ground(problem, remove_irrelevant_operators=not keep_all_operators)
    # Grounding iterates over sets, so the operators' order changes from run to run; search
    # breaks ties by that order. Sorting makes every run find the same plan.
    task.operators = sorted(task.operators, key=lambda op: op.name)
    return task, problem


def _pddl_goal(problem) -> list[str]:
    return [f"({p.name}{''.join(' ' + name for name, _ in p.signature)})" for p in problem.goal]


def solve(
    domain_file, problem_file, search: str = "astar", heuristic: str = "hff"
) -> list[GroundAction]:
    """Plan with pyperplan: the shortest plan (A* is optimal with h_max; h_add and h_FF are not
    admissible, but find the optimum on these small problems) as a list of `GroundAction`s.

    Raises FileNotFoundError for a missing file, PlanningError for a file that does not parse
    or a problem whose goal cannot be reached, ValueError for an unknown search or heuristic.
    """
    if search not in SEARCHES:
        raise ValueError(f"unknown search {search!r}; choose one of {sorted(SEARCHES)}")
    if heuristic.lower() not in HEURISTICS:
        raise ValueError(f"unknown heuristic {heuristic!r}; choose one of {sorted(HEURISTICS)}")
    task, problem = ground(domain_file, problem_file)
    if search == "bfs":
        solution = SEARCHES[search](task)
    else:
        solution = SEARCHES[search](task, HEURISTICS[heuristic.lower()](task))
    if solution is None:
        raise PlanningError(
            f"no plan solves problem '{problem.name}' (domain '{problem.domain.name}'): "
            f"goal {' '.join(_pddl_goal(problem))} cannot be reached from the initial state "
            f"(search {search}, heuristic {heuristic})"
        )
    return [GroundAction.from_pddl(op.name) for op in solution]


def feed_forward_tree(
    plan: Sequence[GroundAction],
    make_action: Callable[[str, tuple[str, ...]], py_trees.behaviour.Behaviour],
    name: str = "Plan",
) -> py_trees.composites.Sequence:
    """The plan as a feed-forward py_trees Sequence(memory=True): each action in turn, no checks.

    `make_action(name, args)` builds one behaviour (`make_action("Pick", ("soup", "table"))`),
    so the robot's own behaviour classes, or the symbolic ones of `pa_bt`, run the plan.

    A plan runs once. Ticked again after it has finished, a py_trees Sequence starts over from
    its first action: that is running the whole plan again, not reacting. To run it exactly
    once under a System that keeps ticking, wrap it in
    `py_trees.decorators.OneShot(name, child, py_trees.common.OneShotPolicy.ON_COMPLETION)`.
    """
    children = []
    for action in plan:
        behaviour = make_action(action.name, tuple(action.args))
        # py_trees allows one parent per behaviour; a factory must not hand out shared ones.
        if behaviour.parent is not None or any(behaviour is c for c in children):
            raise ValueError(
                f"make_action returned a behaviour already in a tree for {action}; "
                "return a new instance on every call"
            )
        children.append(behaviour)
    return py_trees.composites.Sequence(name=name, memory=True, children=children)
