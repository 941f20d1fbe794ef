"""The conditions: each reads a fact the BehaviorTree System derived onto the blackboard (the
arm moving, the object held, resting on a surface, a door open) and returns SUCCESS or FAILURE
at once, the fact as its feedback message."""

from __future__ import annotations

import numpy as np

from manipulation.planning.behaviors.base import Condition
from manipulation.planning.geometry import DOORS, SURFACES
from manipulation.planning.motion import AT_HOME_TOLERANCE
from manipulation.planning.strips import YCB_MODELS
from manipulation.planning.world import RobotModel

MOVING_SPEED = 0.02  # rad/s: |v| above this and the robot is moving


def _object_name(name: str, robot_model: RobotModel | None) -> str:
    if robot_model is not None:
        return robot_model.resolve_object(name)
    if not isinstance(name, str) or not name:
        raise ValueError(f"an object name must be a non-empty string, got {name!r}")
    return YCB_MODELS.get(name, name)


class RobotMoving(Condition):
    """SUCCESS while the arm moves (‖v‖ > MOVING_SPEED, from `robot_moving`)."""

    def __init__(self, name: str = "RobotMoving?"):
        super().__init__(name)

    def check(self):
        moving = bool(self.read("robot_moving"))
        return moving, "moving" if moving else "still"


class Holding(Condition):
    """SUCCESS while `object` is in the gripper (`holding`)."""

    def __init__(self, object: str, robot_model: RobotModel | None = None, name=None):
        self.object = _object_name(object, robot_model)
        super().__init__(name or f"Holding({self.object})?")

    def check(self):
        held = self.read("holding")
        return held == self.object, f"holding {held}"


class GripperEmpty(Condition):
    """SUCCESS while the gripper holds nothing (`gripper_empty`)."""

    def __init__(self, name: str = "GripperEmpty?"):
        super().__init__(name)

    def check(self):
        empty = bool(self.read("gripper_empty"))
        return empty, "empty" if empty else f"holding {self.read('holding')}"


class On(Condition):
    """SUCCESS while `object` rests, free of the gripper, on `surface` (`on`)."""

    def __init__(self, object: str, surface: str, robot_model: RobotModel | None = None, name=None):
        self.object = _object_name(object, robot_model)
        if robot_model is not None:
            robot_model.resolve_surface(surface)
        elif surface not in SURFACES:
            raise ValueError(f"unknown surface '{surface}'; the surfaces are {list(SURFACES)}")
        self.surface = surface
        super().__init__(name or f"On({self.object}, {surface})?")

    def check(self):
        on = self.read("on")
        if self.object not in on:
            return False, f"no pose for '{self.object}' on the blackboard (known: {sorted(on)})"
        return on[self.object] == self.surface, f"on {on[self.object]}"


class DoorOpen(Condition):
    """SUCCESS while `door` is open (`door_open`); FAILURE with a message for a door the pose
    bundle does not have."""

    def __init__(self, door: str, robot_model: RobotModel | None = None, name=None):
        if robot_model is not None:
            robot_model.resolve_door(door)
        elif door not in DOORS:
            raise ValueError(f"unknown door '{door}'; the doors are {list(DOORS)}")
        self.door = door
        super().__init__(name or f"DoorOpen({door})?")

    def check(self):
        doors = self.read("door_open")
        if self.door not in doors:
            return False, f"no pose for '{self.door}' on the blackboard (known: {sorted(doors)})"
        return bool(doors[self.door]), "open" if doors[self.door] else "shut"


class Reachable(Condition):
    """SUCCESS while the arm can get at `surface`: always for open surfaces, and for a shelf
    while a door in front of it is open."""

    def __init__(self, surface: str, robot_model: RobotModel | None = None, name=None):
        if robot_model is not None:
            self.doors = tuple(d for d, _ in robot_model.resolve_surface(surface).doors)
        elif surface in SURFACES:
            self.doors = DOORS if surface.endswith("_shelf") else ()
        else:
            raise ValueError(f"unknown surface '{surface}'; the surfaces are {list(SURFACES)}")
        self.surface = surface
        super().__init__(name or f"Reachable({surface})?")

    def check(self):
        if not self.doors:
            return True, "open above"
        doors = self.read("door_open")
        open_ = [d for d in self.doors if doors.get(d, False)]
        return bool(open_), f"open: {open_}" if open_ else "every door in front of it is shut"


class AtHome(Condition):
    """SUCCESS while the arm is within AT_HOME_TOLERANCE of its home configuration."""

    def __init__(self, robot_model: RobotModel, name: str = "AtHome?"):
        self.q_home = robot_model.q_home.copy()
        super().__init__(name)

    def check(self):
        error = np.max(np.abs(np.asarray(self.read("q"), dtype=float) - self.q_home))
        return error < AT_HOME_TOLERANCE, f"{error:.3f} rad from home"


__all__ = [
    "AT_HOME_TOLERANCE",
    "AtHome",
    "DoorOpen",
    "GripperEmpty",
    "Holding",
    "MOVING_SPEED",
    "On",
    "Reachable",
    "RobotMoving",
]
