"""Shared test set-up.

MANIPULATION_SHORT=1 is the one switch that makes notebook loops run short; the notebook kernels
that nbval starts inherit it from this process. Single-threaded BLAS keeps the two pytest
workers from fighting over the two cores.
"""

import os

from chromium import chromium  # noqa: F401 (a fixture: a live chromium tab over DevTools)

os.environ.setdefault("MANIPULATION_SHORT", "1")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")


# The modules that take longest (a module runs whole on one worker), longest first, so that the
# two workers end together; everything else follows in collection order.
LONGEST_FIRST = [
    "tests/test_release.py",  # one chain: a fresh set-up, then every chapter and exercise in it
    "tests/test_clutter.py",
    "tests/test_autograder.py",
    "tests/test_exercises_integration_clutter_grasp.py",
    "tests/test_exercises_integration_robust_tree.py",
    "tests/test_exercises_integration.py",
    "tests/test_exercises_perception.py",
    "tests/test_exercises_perception_pnp.py",
    "tests/test_exercises_planning.py",
    "tests/test_exercises_station_scenario.py",
    "tests/test_exercises_station_diff_ik.py",
    "tests/test_exercises_systems_pid_controller.py",
    "tests/test_exercises_planning_open_door.py",
    "tests/test_exercises_planning_pa_bt_step.py",
    "tests/test_exercises_systems_velocity_estimator.py",
    "tests/test_autograder_adversarial.py",
    "tests/test_autograder_isolation.py",
    "tests/test_cloud_clearing.py",
    "tests/test_demo.py",
    "tests/test_stowing_trees.py",
]


def pytest_collection_modifyitems(config, items):
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::", 1)[0], len(rank)))
