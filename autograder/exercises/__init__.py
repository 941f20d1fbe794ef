"""The exercises the autograder knows: one module each, defining `EXERCISE` (an instance of a
subclass of `autograder.exercise.Exercise`). A new exercise is a new module here, a solution
notebook `solutions/<name>.ipynb`, and `python -m autograder references` (see the package
docstring for the checklist)."""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

_REGISTRY: dict | None = None
# The areas, in the order of the chapters they belong to (chapters 1 to 5).
AREAS = ("systems", "station", "perception", "planning", "integration")


def _order(name: str):
    area = name.split("/", 1)[0]
    return (AREAS.index(area) if area in AREAS else len(AREAS), name)


def all_exercises() -> dict:
    """{name: Exercise}, by chapter (AREAS), then by name."""
    global _REGISTRY
    if _REGISTRY is None:
        found = {}
        for module in sorted(
            pkgutil.iter_modules([str(Path(__file__).parent)]), key=lambda m: m.name
        ):
            exercise = getattr(
                importlib.import_module(f"{__name__}.{module.name}"), "EXERCISE", None
            )
            if exercise is not None:
                if exercise.name in found:
                    raise RuntimeError(f"two exercises are named {exercise.name}")
                found[exercise.name] = exercise
        _REGISTRY = {name: found[name] for name in sorted(found, key=_order)}
    return _REGISTRY


def get(name: str):
    """The exercise called `name` ('perception/depth_to_point_cloud'; the part after the last
    '/' alone also works when it is unique)."""
    exercises = all_exercises()
    if name in exercises:
        return exercises[name]
    matches = [e for n, e in exercises.items() if n.rsplit("/", 1)[-1] == name]
    if len(matches) == 1:
        return matches[0]
    raise KeyError(f"no exercise named {name!r}; the exercises are {sorted(exercises)}")
