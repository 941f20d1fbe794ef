"""Tasks: what the robot does on the integration's diagrams, and how well.

- `stowing`: `run_stowing`, the stowing trees (planning.stowing, thesis fig. 5-1) on the
  ground-truth planning diagram (fig. 6-3), with the knock-out disturbance and replanning.
- `stowing_perception`: `run_stowing_with_perception`, the stowing task on the full stack
  (fig. 6-1).
- `clutter`: `run_clutter_clearing`, the clutter-clearing task (thesis 6.2.1) on ground truth,
  on the full stack, or from the point cloud alone.
- `benchmark`: the seeded clutter-clearing sweep (`python -m manipulation.tasks.benchmark`);
  `benchmark_results` its tables and files; `provenance` the command, commit and machine every
  benchmark writes beside its numbers.
- `demo`: the headless full-stack stowing demo (`python -m manipulation.tasks.demo`).
"""

import importlib

# Each task is loaded when it is first used (PEP 562): `import manipulation.tasks.stowing`
# does not load clutter clearing, whose behaviours subclass the planning behaviours at import
# (an exercise's grader swaps a student's Place in for the course's before it imports the
# stowing task).
_EXPORTS = {
    "ClutterResult": "manipulation.tasks.clutter",
    "run_clutter_clearing": "manipulation.tasks.clutter",
    "KnockOut": "manipulation.tasks.stowing",
    "StowingResult": "manipulation.tasks.stowing",
    "run_stowing": "manipulation.tasks.stowing",
    "run_stowing_with_perception": "manipulation.tasks.stowing_perception",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'manipulation.tasks' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
