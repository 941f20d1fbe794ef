"""A short clutter run on the full stack (thesis fig. 6-1: the three cameras, the pose estimator,
the clutter refinement and the tracker) that clears an object on its estimated pose: the gelatin
box dropped into bin1 (the clutter scenario's seed 0, the other objects left out), the clutter
tree of the full-perception runs with `well_seen` (MakeClutterTree with a cloud ledger: a pose
that bin1's cloud bears out goes before any grasp on the cloud) picks it by its pose and drops
it into bin2. A real simulation with real rendering."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from manipulation.integration.full_stack import BuildFullStackDiagram
from manipulation.models import YCB_OBJECTS
from manipulation.perception import model_point_cloud, pose_error
from manipulation.tasks.clutter import (
    LOOK_TIME,
    CloudLedger,
    MakeClutterTree,
    bin_volumes,
    clutter_scenario,
    where,
)
from manipulation.tasks.clutter.runner import FULL_STACK_OPTIONS

OBJECT = "009_gelatin_box"
MAX_TIME = 40.0  # s simulated: the drop and settling (8 s), a look, the pick and the drop
STEP = 1.0
FALL_TIME = 1.0  # s simulated after the clear: the box falls from over bin2 onto its floor


@pytest.fixture(scope="module")
def run():
    scenario = clutter_scenario(0, cameras=None)
    scenario = dataclasses.replace(
        scenario, manipulands=[m for m in scenario.manipulands if m.model == OBJECT]
    )
    made = {}

    def root(robot_model):
        # As the full-perception runs build it (runner.run_clutter_clearing's default).
        robot_model.park_objects()
        made["root"] = MakeClutterTree(
            robot_model, look_time=LOOK_TIME, cloud=CloudLedger(robot_model), well_seen=True
        )
        return made["root"]

    built = BuildFullStackDiagram(scenario, root, keep_history=True, **FULL_STACK_OPTIONS)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    plant = built.station.plant()
    body = plant.GetBodyByName(YCB_OBJECTS[OBJECT]["body"])
    ledger = made["root"].ledger
    bins = bin_volumes(built.robot_model)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    t, truth = 0.0, {}
    while t < MAX_TIME and not any(a.outcome == "cleared" for a in ledger.attempts):
        t += STEP
        simulator.AdvanceTo(t)
        truth[t] = plant.EvalBodyPoseInWorld(context, body)
    # The box is let go of over bin2: it lands there within a second.
    t += FALL_TIME
    simulator.AdvanceTo(t)
    truth[t] = plant.EvalBodyPoseInWorld(context, body)
    return dict(
        built=built,
        ledger=ledger,
        cloud=ledger.cloud,
        location=where(bins, truth[t]),
        time=t,
        truth=truth,
    )


def test_the_object_is_cleared_on_its_estimated_pose(run):
    attempts = run["ledger"].attempts
    print(f"\n{OBJECT}: {attempts} at t = {run['time']:.0f} s")
    assert run["location"] == "bin2"
    # Nothing was tried on the cloud: the box's pose was borne out from the first look.
    assert run["cloud"].attempts == [] and run["cloud"].last_look is not None
    assert [a.outcome for a in attempts] == ["cleared"], attempts
    (attempt,) = attempts
    assert attempt.object == OBJECT and attempt.kind == "pick" and attempt.on == "pose"
    # The pick's grasp was planned on the pose (a cloud grasp names itself "cloud grasp").
    assert attempt.grasp.startswith("grasp from above"), attempt.grasp


def test_the_pose_it_acted_on_came_from_perception(run):
    """The last pose the tracker sampled before the pick, the one the pick planned on, is the
    refined estimate, not the simulator's pose: within 2 cm ADD-S of where the box lay, and
    not equal to it."""
    (attempt,) = run["ledger"].attempts
    samples = [
        (t, bundle[OBJECT])
        for t, bundle in run["built"].tracker.history
        if t <= attempt.t_start and OBJECT in bundle
    ]
    assert samples, "perception never reported the box before the pick"
    t, X = samples[-1]
    # The box lay still from that look until the pick began: the truth at the step before.
    X_true = run["truth"][max(s for s in run["truth"] if s <= attempt.t_start)]
    error = pose_error(X_true, X, model_point_cloud(OBJECT, 500), symmetric=True)["add_m"]
    print(
        f"\nthe look at t = {t:.1f} s, the pick at {attempt.t_start:.1f} s: "
        f"ADD-S {1000 * error:.1f} mm"
    )
    assert error < 0.02
    assert np.linalg.norm(X.translation() - X_true.translation()) > 1e-5
