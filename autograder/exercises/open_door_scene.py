"""One simulated scene of planning/open_door (kernel side): the ground-truth planning diagram
(thesis fig. 6-3) with an OpenDoor as its tree's root, run until the behaviour ends, and what the
checks read of it. The exercise is in open_door.py."""

from __future__ import annotations

import numpy as np

from autograder.exercises.behaviour_records import STATUS
from autograder.exercises.open_door import (
    CHECK,
    DOORS,
    LOG,
    MAX_TIME,
    SETTLE,
    STAGES,
    STALL,
)


def run_scene(make_behaviour, scenario, door: str):
    """Simulates `scenario` with `make_behaviour(robot_model)` (an OpenDoor for `door`) as the
    tree's root, every CHECK s, until the root's SUCCESS (and SETTLE s more), its FAILURE, a
    tick that raised, a plan the runner stopped with nothing after it for STALL s, or MAX_TIME.
    Returns (arrays, info): the log (LOG's columns), the end, the gripper's distance to the door
    at the end, the deepest the robot went into the cabinet or the other door; and the
    behaviour's failure and the runner's refusals, as text."""
    from pydrake.systems.analysis import Simulator

    from manipulation.integration import BuildGroundTruthPlanningDiagram
    from manipulation.planning.door import DoorAngle

    made = {}

    def root(robot):
        made["behaviour"] = make_behaviour(robot)
        return made["behaviour"]

    built = BuildGroundTruthPlanningDiagram(scenario, root)
    plant = built.station.plant()
    simulator = Simulator(built.diagram)
    watch = _Watch(built, made["behaviour"], door, simulator.get_context())
    angles = [DoorAngle(d, plant) for d in (door, DOORS[1 - DOORS.index(door)])]
    simulator.Initialize()
    t, t_end, failure = 0.0, None, ""
    while t < MAX_TIME - 1e-9:
        t = round(t + CHECK, 6)
        try:
            simulator.AdvanceTo(t)
        except Exception as e:  # noqa: BLE001 - the student's behaviour raised in a tick
            failure = f"it raised: {type(e).__name__}: {e}"
            watch.status, t_end = STATUS["FAILURE"], t
            break
        watch.look(t, angles)
        if watch.status in (STATUS["SUCCESS"], STATUS["FAILURE"]) and t_end is None:
            t_end = t
            if watch.status == STATUS["FAILURE"]:
                failure = str(getattr(made["behaviour"], "feedback_message", ""))
        if (
            watch.status == STATUS["FAILURE"]
            or (t_end is not None and t >= t_end + SETTLE - 1e-9)
            or (watch.t_stopped is not None and t >= watch.t_stopped + STALL - 1e-9)
        ):
            break
    arrays = {
        "log": np.array(watch.log, dtype=float).reshape(-1, len(LOG)),
        "status": np.array(watch.status),
        "t_status": np.array(np.nan if t_end is None else t_end),
        "clearance": np.array(watch.clearance()),
        "pressed": np.array(watch.deepest),
        "n_stopped": np.array(len(watch.stopped)),
        "n_plans": np.array(len(watch.published)),
        "door": np.array(DOORS.index(door)),
    }
    return arrays, {"failure": failure, "stopped": watch.stopped}


class _Watch:
    """What the probe sees of the diagram at each look: the root's status, the behaviour's
    stage, the doors' angles, the fingers, the plans published and stopped, and how close the
    robot comes to the cabinet's fixed parts and the other door."""

    def __init__(self, built, behaviour, door, root_context):
        from pydrake.multibody.tree import BodyIndex

        self.built, self.behaviour = built, behaviour
        station, plant = built.station, built.station.plant()
        self.station_context = station.GetMyContextFromRoot(root_context)
        self.plant_context = plant.GetMyContextFromRoot(root_context)
        self.tree_context = built.behavior_tree.GetMyContextFromRoot(root_context)
        self.runner_context = built.plan_runner.GetMyContextFromRoot(root_context)

        def geometries(instance_names=(), bodies=()):
            found = set()
            for name in instance_names:
                for b in plant.GetBodyIndices(plant.GetModelInstanceByName(name)):
                    found.update(plant.GetCollisionGeometriesForBody(plant.get_body(b)))
            for body in bodies:
                found.update(plant.GetCollisionGeometriesForBody(body))
            return found

        cabinet = plant.GetModelInstanceByName("cabinet")
        self.robot = geometries(("iiwa", "wsg"))
        self.wsg = geometries(("wsg",))
        self.door = geometries(bodies=[plant.GetBodyByName(door)])
        self.fixed = geometries(
            bodies=[
                plant.get_body(BodyIndex(i))
                for i in range(plant.num_bodies())
                if plant.get_body(BodyIndex(i)).model_instance() == cabinet
                and plant.get_body(BodyIndex(i)).name() != door
            ]
        )
        self.deepest = 0.0  # m: no pair closer than touching yet
        self.status = STATUS["RUNNING"]
        self.log, self.published, self.stopped = [], set(), []
        self.t_stopped, self._plan, self._runner = None, None, None

    def look(self, t, angles):
        from manipulation.planning import PlanData, PlanState

        built = self.built
        self.status = int(built.behavior_tree.GetOutputPort("status").Eval(self.tree_context)[0])
        name = getattr(getattr(self.behaviour, "stage", None), "name", None)
        code = STAGES.index(name) if name in STAGES else (-1 if name is None else -2)
        wsg = built.station.GetOutputPort("wsg_state_measured").Eval(self.station_context)
        self.log.append(
            (t, code, *(a.from_context(self.plant_context) for a in angles), wsg[0], self.status)
        )
        for pair in self._pairs(0.0):
            if self._between(pair, self.robot, self.fixed):
                self.deepest = min(self.deepest, float(pair.distance))
        plan = built.behavior_tree.GetOutputPort("plan_data").Eval(self.tree_context)
        if isinstance(plan, PlanData) and plan.plan_id != self._plan:
            self._plan = plan.plan_id
            if plan.plan_type.name != "kNoPlan":
                self.published.add(plan.plan_id)
                self.t_stopped = None
        runner = built.plan_runner.GetOutputPort("plan_status").Eval(self.runner_context)
        if (runner.plan_id, runner.state) != self._runner:
            self._runner = (runner.plan_id, runner.state)
            if runner.state in (PlanState.kRejected, PlanState.kAborted):
                self.stopped.append(f"{runner.state.value}: {runner.message}"[:300])
                self.t_stopped = t

    def _pairs(self, max_distance):
        query = self.built.station.GetOutputPort("query_object").Eval(self.station_context)
        return query.ComputeSignedDistancePairwiseClosestPoints(max_distance)

    @staticmethod
    def _between(pair, a, b) -> bool:
        return (pair.id_A in a and pair.id_B in b) or (pair.id_B in a and pair.id_A in b)

    def clearance(self, max_distance=0.2) -> float:
        """The gripper's distance (m) to the door it opens, max_distance if farther."""
        return min(
            [max_distance]
            + [
                float(p.distance)
                for p in self._pairs(max_distance)
                if self._between(p, self.wsg, self.door)
            ]
        )
