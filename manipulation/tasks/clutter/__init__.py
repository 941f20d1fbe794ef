"""Clutter clearing (thesis 6.2.1, fig. 3-4): the six YCB objects lie where they fell in bin1;
the robot moves them into bin2, one at a time, on ground-truth poses, on the full perception
stack, or from the point cloud alone."""

from manipulation.tasks.clutter.clutter import (
    FAILURE_CAUSES,
    MAX_TIME,
    PERCEPTIONS,
    ClutterResult,
    MakeClutterTree,
    clutter_scenario,
    run_clutter_clearing,
)
from manipulation.tasks.clutter.cloud_clearing import MakeCloudClearingTree

__all__ = ["FAILURE_CAUSES", "MAX_TIME", "PERCEPTIONS", "ClutterResult", "MakeClutterTree",
           "MakeCloudClearingTree", "clutter_scenario", "run_clutter_clearing"]
