"""The stowing trees (thesis fig. 5-1): pick the soup can up from the table and put it on a shelf
of the cabinet, as a hand-designed reactive tree, grown by PA-BT, or planned by pyperplan.

    Selector "Stow"                       (memory=False: checked from the left every tick)
    ├── On(soup, shelf)?
    └── Sequence "Pick and place"         (memory=True: a started action is not interrupted)
        ├── Selector: Reachable(shelf)? | OpenDoor(door)
        ├── Selector: Holding(soup)?    | Pick(soup)
        └── Place(soup, shelf)

The two inner Selectors have memory too, unlike the thesis's: an action they have started
finishes before the condition before it is looked at again. Without it, Holding would cut Pick
off the moment the fingers close (before the lift), and Reachable would cut OpenDoor off as the
door passes 60 degrees, with the gripper still on the handle. If the can falls out of the
gripper, Place fails, and the next tick starts again from the top, where Pick runs again.

The same task from the planners of thesis 5.1 (the stowing PDDL, manipulation/planning/pddl/):
`MakePaBtStowingTree` grows the tree by PA-BT in a symbolic model and rebuilds it from the
robot's behaviours; `MakeFeedForwardStowingTree` runs pyperplan's plan open loop
(`PlanExecutor`). `manipulation.tasks.stowing.run_stowing` runs any of the three in simulation.
"""

from __future__ import annotations

import functools
import logging
import re
import tempfile
from pathlib import Path

import numpy as np
import py_trees
from py_trees.common import OneShotPolicy, Status

from manipulation.planning import strips
from manipulation.planning.behaviors import (
    AT_HOME_TOLERANCE,
    Holding,
    On,
    OpenDoor,
    Pick,
    Place,
    Reachable,
    RobotModel,
    make_action,
    make_condition,
)
from manipulation.planning.pa_bt import SymbolicWorld, grow_tree, load_pddl
from manipulation.planning.strips import STOWING_DOMAIN, YCB_MODELS, GroundAction, Literal

logger = logging.getLogger("manipulation.planning")

SOUP = "005_tomato_soup_can"
# The surfaces the stowing domain knows: the problem's `table` and the domain's shelf constants.
PDDL_SURFACES = ("table", "bottom_shelf", "middle_shelf", "top_shelf")


def MakeStowingTree(
    robot_model: RobotModel,
    object: str = SOUP,
    shelf: str = "bottom_shelf",
    door: str | None = "right_door",
) -> py_trees.behaviour.Behaviour:
    """The tree of thesis fig. 5-1 (module docstring) for `object` and `shelf`. Each condition
    is its own instance (py_trees allows one parent per behaviour). `door` is the door to open
    when the shelf is shut (the right door uncovers the shelves' half on the robot's right);
    None, or a setup without doors, leaves the door branch out."""
    object = robot_model.resolve_object(object)
    robot_model.resolve_surface(shelf)
    pick_and_place = [
        # memory=True: once Pick runs it finishes its lift; without memory, Holding would cut
        # it off the moment the fingers close on the can.
        py_trees.composites.Selector(
            "Holding or pick",
            memory=True,
            children=[Holding(object, robot_model), Pick(robot_model, object, grasp="side")],
        ),
        Place(robot_model, object, shelf),
    ]
    surface = robot_model.surfaces[shelf]
    if door is not None and surface.doors:
        robot_model.resolve_door(door)
        # memory=True for the same reason: OpenDoor lets go of the handle and backs off before
        # the tree moves on, though Reachable holds as soon as the door passes 60 degrees.
        pick_and_place.insert(
            0,
            py_trees.composites.Selector(
                "Reachable or open",
                memory=True,
                children=[Reachable(shelf, robot_model), OpenDoor(door, robot_model)],
            ),
        )
    return py_trees.composites.Selector(
        "Stow",
        memory=False,
        children=[
            On(object, shelf, robot_model),
            py_trees.composites.Sequence("Pick and place", memory=True, children=pick_and_place),
        ],
    )


# --- The planners' trees (thesis 5.1): PA-BT and a feed-forward STRIPS plan ---------------------


def pddl_object_name(robot_model: RobotModel, object: str) -> str:
    """`object`'s name in the stowing PDDL: its YCB short name (`soup`) when it is the station's
    only object of its model, else its instance name (PDDL names are lower case)."""
    instance = robot_model.resolve_object(object)
    model = robot_model.objects[instance]
    short = [k for k, m in YCB_MODELS.items() if m == model]
    if short and list(robot_model.objects.values()).count(model) == 1:
        return short[0]
    if re.fullmatch(r"[a-z][a-z0-9_-]*", instance):
        return instance
    raise ValueError(
        f"object '{instance}' has no PDDL name: name it in lower case letters, "
        "digits, '_' and '-', starting with a letter"
    )


def _check_pddl_surface(robot_model: RobotModel, shelf: str) -> None:
    robot_model.resolve_surface(shelf)
    if shelf not in PDDL_SURFACES:
        raise ValueError(
            f"the stowing domain has no surface '{shelf}'; it knows {list(PDDL_SURFACES)}"
        )


def _pddl_atom(literal: Literal) -> str:
    # `GripperEmpty` -> `(gripper-empty)`: strips.camel_case the other way round.
    name = re.sub(r"(?<!^)(?=[A-Z])", "-", literal.name).lower()
    return "(" + " ".join([name, *literal.args]) + ")"


def stowing_problem(
    robot_model: RobotModel, object: str = SOUP, shelf: str = "bottom_shelf", state=None
) -> str:
    """The stowing problem for `object` and `shelf` as PDDL text, for stowing_domain.pddl.

    `state`: the literals true at the start (PDDL names, `On(soup, table)`); default the shipped
    problem's (stowing_problem.pddl): the object on the table, the gripper empty, the table
    reachable, the doors shut and the arm not at home. The doors are the station's."""
    name = pddl_object_name(robot_model, object)
    _check_pddl_surface(robot_model, shelf)
    if state is None:
        state = [
            Literal("On", (name, "table")),
            Literal("GripperEmpty"),
            Literal("Reachable", ("table",)),
        ]
    state = [Literal.parse(x) if isinstance(x, str) else x for x in state]
    doors = " ".join(robot_model.doors)
    init = "\n    ".join(_pddl_atom(x) for x in sorted(state, key=str))
    return (
        f"; written by manipulation.planning.stowing.stowing_problem\n"
        f"(define (problem stow-{name})\n"
        f"  (:domain stowing)\n"
        f"  (:objects {name} - item table - surface"
        + (f" {doors} - door" if doors else "")
        + f")\n  (:init\n    {init})\n"
        f"  (:goal (and {_pddl_atom(Literal('On', (name, shelf)))})))\n"
    )


def _with_problem_file(text: str, use):
    # pyperplan reads files only.
    with tempfile.TemporaryDirectory(prefix="stowing_") as folder:
        path = Path(folder) / "problem.pddl"
        path.write_text(text)
        return use(path)


def solve_stowing(
    robot_model: RobotModel, object: str = SOUP, shelf: str = "bottom_shelf", state=None
) -> list[GroundAction]:
    """pyperplan's plan (strips.solve: A*, h_FF) for `stowing_problem(robot_model, object,
    shelf, state)`. Raises strips.PlanningError if the goal cannot be reached from `state`."""
    text = stowing_problem(robot_model, object, shelf, state)
    return _with_problem_file(text, lambda path: strips.solve(STOWING_DOMAIN, path))


def _robot_factories(robot_model: RobotModel):
    # Side grasps: the kind of grasp that can be put on a shelf (as MakeStowingTree's Pick).
    return (
        functools.partial(make_condition, robot_model),
        functools.partial(make_action, robot_model, grasp="side"),
    )


def MakePaBtStowingTree(
    robot_model: RobotModel, object: str = SOUP, shelf: str = "bottom_shelf"
) -> py_trees.behaviour.Behaviour:
    """The tree PA-BT grows for the goal On(object, shelf) (pa_bt.grow_tree on the stowing
    domain, in a symbolic model of the shipped problem's start, planning before acting),
    rebuilt with the robot's behaviours (behaviors.make_condition and make_action; Pick with
    side grasps). Every Selector of the rebuilt tree has memory (GrownTree.rebuild's
    selector_memory), for the reason MakeStowingTree's inner Selectors have it."""
    text = stowing_problem(robot_model, object, shelf)
    task = _with_problem_file(text, lambda path: load_pddl(STOWING_DOMAIN, path))
    world = SymbolicWorld(task.initial_state, task.actions)
    grown = grow_tree(
        task.goals,
        task.actions,
        world.make_condition,
        world.make_action,
        world_state_fn=world.literals,
        reset_fn=world.reset,
    )
    make_condition_, make_action_ = _robot_factories(robot_model)
    return grown.rebuild(make_condition_, make_action_, selector_memory=True)


def MakeFeedForwardStowingTree(
    robot_model: RobotModel, object: str = SOUP, shelf: str = "bottom_shelf", *, state=None
) -> py_trees.behaviour.Behaviour:
    """pyperplan's plan for the stowing problem (`solve_stowing`, from `state`, default the
    shipped problem's start) as a feed-forward Sequence(memory=True) of the robot's actions
    (strips.feed_forward_tree): each action in turn, no condition checked. Ticked again after
    it has finished, a Sequence starts over; `PlanExecutor` runs it once."""
    plan = solve_stowing(robot_model, object, shelf, state)
    _, make_action_ = _robot_factories(robot_model)
    return strips.feed_forward_tree(plan, make_action_, name="Feed-forward plan")


class PlanExecutor(py_trees.decorators.OneShot):
    """Runs a feed-forward plan once, the way a plan is sent to a robot: its child's status
    while it runs, then its final SUCCESS or FAILURE for good, however often it is ticked.
    `swap(plan)` puts a new plan in its place, run from its first action (a replan). A stop
    with INVALID (the BehaviorTree System's initialization) arms it to run its plan again."""

    def __init__(self, plan: py_trees.behaviour.Behaviour, name: str = "Run the plan once"):
        super().__init__(name, plan, OneShotPolicy.ON_COMPLETION)

    @property
    def plan(self) -> py_trees.behaviour.Behaviour:
        return self.decorated

    def swap(self, plan: py_trees.behaviour.Behaviour) -> None:
        if plan.parent is not None:
            raise ValueError(f"the new plan '{plan.name}' is already in a tree")
        old = self.decorated
        old.stop(Status.INVALID)
        old.parent = None
        plan.parent = self
        self.decorated = plan
        self.children = [plan]
        self.stop(Status.INVALID)

    def terminate(self, new_status: Status) -> None:
        if new_status == Status.INVALID:
            self.final_status = None
        super().terminate(new_status)


def stowing_state(robot_model: RobotModel, object: str, facts) -> frozenset[Literal]:
    """The stowing domain's literals (PDDL names) that hold in the world `facts` describes:
    a mapping with the BehaviorTree System's blackboard keys `q`, `holding`, `on` and
    `door_open`. A shelf is reachable while a door in front of it is open, the table always;
    the arm is at home within AT_HOME_TOLERANCE on every joint."""
    instance = robot_model.resolve_object(object)
    name = pddl_object_name(robot_model, object)
    state = set()
    holding = facts["holding"]
    if holding is None:
        state.add(Literal("GripperEmpty"))
    elif holding == instance:
        state.add(Literal("Holding", (name,)))
    on = facts["on"].get(instance)
    if on in PDDL_SURFACES:
        state.add(Literal("On", (name, on)))
    open_doors = {
        d for d, is_open in facts["door_open"].items() if is_open and d in robot_model.doors
    }
    state.update(Literal("DoorOpen", (d,)) for d in open_doors)
    for s in PDDL_SURFACES:
        surface = robot_model.surfaces.get(s)
        if surface is not None and (
            not surface.doors or any(d in open_doors for d, _ in surface.doors)
        ):
            state.add(Literal("Reachable", (s,)))
    q = np.asarray(facts["q"], dtype=float)
    if np.max(np.abs(q - robot_model.q_home)) < AT_HOME_TOLERANCE:
        state.add(Literal("AtHome"))
    return frozenset(state)


TREES = {
    "reactive": MakeStowingTree,
    "pa_bt": MakePaBtStowingTree,
    "feed_forward": MakeFeedForwardStowingTree,
}


__all__ = [
    "MakeFeedForwardStowingTree",
    "MakePaBtStowingTree",
    "MakeStowingTree",
    "PDDL_SURFACES",
    "PlanExecutor",
    "SOUP",
    "TREES",
    "pddl_object_name",
    "solve_stowing",
    "stowing_problem",
    "stowing_state",
]
