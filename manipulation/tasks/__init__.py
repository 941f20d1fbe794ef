"""Tasks: what the robot does on the integration's diagrams, and how well.

- `stowing`: `run_stowing`, the stowing trees (planning.stowing, thesis fig. 5-1) on the
  ground-truth planning diagram (fig. 6-3), with the knock-out disturbance and replanning.
- `stowing_perception`: `run_stowing_with_perception`, the stowing task on the full stack
  (fig. 6-1).
- `clutter`: `run_clutter_clearing`, the clutter-clearing task (thesis 6.2.1) on ground truth,
  on the full stack, or from the point cloud alone.
- `benchmark`: the seeded clutter-clearing sweep (`python -m manipulation.tasks.benchmark`).
- `demo`: the headless full-stack stowing demo (`python -m manipulation.tasks.demo`).
"""

from manipulation.tasks.clutter import ClutterResult, run_clutter_clearing
from manipulation.tasks.stowing import KnockOut, StowingResult, run_stowing
from manipulation.tasks.stowing_perception import run_stowing_with_perception

__all__ = [
    "ClutterResult",
    "KnockOut",
    "StowingResult",
    "run_clutter_clearing",
    "run_stowing",
    "run_stowing_with_perception",
]
