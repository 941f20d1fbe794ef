"""Tasks on the full stack: the stowing task (thesis fig. 5-1) with perception in the loop.

`run_stowing_with_perception` is `tasks.stowing.run_stowing` on the full-stack diagram
(fig. 6-1) instead of the ground-truth one (fig. 6-3): the same tree (`MakeStowingTree`), the
same scenario (`stowing_scenario`, here with the setup's three cameras) and the same
measures (`StowingResult`, judged on the simulator's ground truth), plus how well the stack
saw the object at its first perception update.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from manipulation.integration.full_stack import (
    PERCEPTION_PERIOD,
    BuildFullStackDiagram,
    pose_errors,
)
from manipulation.planning.behavior_tree import SUCCESS
from manipulation.planning.stowing import SOUP, MakeStowingTree
from manipulation.tasks.stowing import (
    SETTLE_TIME,
    RobotTableDistance,
    StowingResult,
    stowing_outcome,
    stowing_scenario,
)


@dataclasses.dataclass
class PerceptionStowingResult(StowingResult):
    """StowingResult, and: `first_pose_error`, the object's pose_error (ADD-S) at the first
    perception update against the ground truth (None if it was not found);
    `perception_updates`, how many samples the tracker took; `perception_wall_time` (s) they
    cost; `systems`, the names of the diagram's systems (which modules it was built with)."""

    first_pose_error: dict | None = None
    perception_updates: int = 0
    perception_wall_time: float = 0.0
    systems: tuple[str, ...] = ()


def run_stowing_with_perception(
    scenario=None,
    seed: int | None = None,
    meshcat=None,
    max_time: float = 40.0,
    *,
    object: str = SOUP,
    shelf: str = "bottom_shelf",
    tick_period: float = 0.1,
    perception_period: float = PERCEPTION_PERIOD,
    check_period: float = 0.02,
    progress: bool = False,
    **modules,
) -> PerceptionStowingResult:
    """Runs the stowing tree on the full stack (perception in the loop) until the tree reports
    SUCCESS (then SETTLE_TIME more) or `max_time` (s) of simulated time.

    `scenario`, `seed`, `object`, `shelf`, `tick_period`, `check_period`: as `run_stowing`
    (the scenario keeps the setup's cameras). `modules`: BuildFullStackDiagram's module
    arguments (`pose_estimator`, `refinement`, ...). `progress`: a tqdm bar over simulated time
    (a widget in a notebook), for a run that takes a minute or more. Success means the tree's
    SUCCESS and the object resting on the shelf, free of the gripper, at the end (the
    simulator's ground truth; the stack never sees it)."""
    scenario = stowing_scenario(scenario, seed, cameras=None)
    built = BuildFullStackDiagram(
        scenario,
        lambda robot_model: MakeStowingTree(robot_model, object, shelf),
        meshcat,
        perception_period=perception_period,
        tick_period=tick_period,
        **modules,
    )
    station, tree, robot = built.station, built.behavior_tree, built.robot_model
    name = robot.resolve_object(object)
    plant = station.plant()
    body = station.manipuland_bodies()[name]

    simulator = Simulator(built.diagram)
    root_context = simulator.get_context()
    station_context, plant_context = built.subcontexts(root_context)
    tree_context = tree.GetMyContextFromRoot(root_context)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
        meshcat.StartRecording()
    start = time.perf_counter()
    simulator.Initialize()
    first_error = pose_errors(
        built.pose_bundle(root_context), {name: plant.EvalBodyPoseInWorld(plant_context, body)}
    ).get(name)
    with _progress_bar(max_time, progress) as bar:
        status, t_success, t, min_distance = _advance(
            simulator, tree, tree_context, station, station_context, max_time, check_period, bar
        )
    wall = time.perf_counter() - start
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()

    X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
    success, on, message = stowing_outcome(
        robot, tree.root(), name, X_WO, shelf, t_success, status, max_time
    )
    planning = _planning_times(tree)
    samples = built.tracker.tracked(built.tracker.GetMyContextFromRoot(root_context)).samples
    return PerceptionStowingResult(
        success=success,
        time=float(t_success if t_success is not None else t),
        final_pose=X_WO,
        on=on,
        status=status,
        message=message,
        wall_time=wall,
        min_table_distance=min_distance,
        planning_time=planning,
        tree=tree.tree_string(),
        simulated_time=float(t),
        first_pose_error=first_error,
        perception_updates=samples,
        perception_wall_time=built.tracker.perception_wall_time,
        systems=tuple(sorted(system.get_name() for system in built.diagram.GetSystems())),
    )


@contextlib.contextmanager
def _progress_bar(max_time: float, enabled: bool):
    """A tqdm bar over simulated seconds (None when not `enabled`)."""
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm

    with tqdm(total=max_time, desc="simulated", unit="s", bar_format=_BAR) as bar:
        yield bar


_BAR = "{desc} {n:.1f}/{total:.0f} s |{bar}| {elapsed} wall"


def _advance(
    simulator, tree, tree_context, station, station_context, max_time, check_period, bar=None
):
    """Simulates check by check to SETTLE_TIME after the tree's SUCCESS, or to `max_time`;
    `bar` (a tqdm bar or None) follows the simulated time.

    Returns (status, t_success, t, min_distance): the tree's last status, the time of its
    first SUCCESS (None if none), the simulated time reached, and the closest robot-table
    distance at the start and at every check."""
    table_distance = RobotTableDistance(station, station_context)
    min_distance = table_distance(station_context)
    status, t_success, t = 1, None, 0.0
    while t < max_time - 1e-9:
        t = min(t + check_period, max_time)
        simulator.AdvanceTo(t)
        if bar is not None:
            bar.update(t - bar.n)
        min_distance = min(min_distance, table_distance(station_context))
        status = int(tree.GetOutputPort("status").Eval(tree_context)[0])
        if status == SUCCESS and t_success is None:
            t_success = t
        if t_success is not None and t >= t_success + SETTLE_TIME:
            break
    return status, t_success, t, min_distance


def _planning_times(tree) -> dict:
    """The planning wall time (s) of each behaviour of the tree that plans, by its name."""
    return {
        b.name: float(np.sum(b.planning_times))
        for b in tree.root().iterate()
        if hasattr(b, "planning_times")
    }


__all__ = ["PerceptionStowingResult", "run_stowing_with_perception"]
