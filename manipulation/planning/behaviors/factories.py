"""The behaviours by name, for STRIPS plans and PA-BT: the PDDL-derived names of the
conditions and actions (On(o, s), Pick(o, s), ...) to new behaviours on one RobotModel."""

from __future__ import annotations

import py_trees

from manipulation.planning.behaviors.conditions import (
    AtHome,
    DoorOpen,
    GripperEmpty,
    Holding,
    On,
    Reachable,
    RobotMoving,
)
from manipulation.planning.behaviors.door import OpenDoor
from manipulation.planning.behaviors.move_home import MoveHome
from manipulation.planning.behaviors.pick import Pick
from manipulation.planning.behaviors.place import Place
from manipulation.planning.world import RobotModel


def make_condition(robot_model: RobotModel, name: str, args=()) -> py_trees.behaviour.Behaviour:
    """A new condition behaviour by its PDDL-derived name: On(o, s), Holding(o), GripperEmpty,
    DoorOpen(d), Reachable(s), AtHome, RobotMoving."""
    args = tuple(args)
    makers = {
        "On": lambda o, s: On(o, s, robot_model),
        "Holding": lambda o: Holding(o, robot_model),
        "GripperEmpty": lambda: GripperEmpty(),
        "DoorOpen": lambda d: DoorOpen(d, robot_model),
        "Reachable": lambda s: Reachable(s, robot_model),
        "AtHome": lambda: AtHome(robot_model),
        "RobotMoving": lambda: RobotMoving(),
    }
    if name not in makers:
        raise ValueError(f"unknown condition '{name}'; the conditions are {sorted(makers)}")
    return makers[name](*args)


def make_action(
    robot_model: RobotModel, name: str, args=(), **options
) -> py_trees.behaviour.Behaviour:
    """A new action behaviour by its PDDL-derived name: Pick(o, s), Place(o, s), OpenDoor(d),
    MoveHome. `options` go to Pick (e.g. grasp="side")."""
    args = tuple(args)
    makers = {
        "Pick": lambda o, s=None: Pick(robot_model, o, s, **options),
        "Place": lambda o, s: Place(robot_model, o, s),
        "OpenDoor": lambda d: OpenDoor(d, robot_model),
        "MoveHome": lambda: MoveHome(robot_model),
    }
    if name not in makers:
        raise ValueError(f"unknown action '{name}'; the actions are {sorted(makers)}")
    return makers[name](*args)


__all__ = ["make_action", "make_condition"]
