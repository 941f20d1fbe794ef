"""The planning stack on ground-truth poses (thesis fig. 6-3): the simulated station's body poses
stand in for perception, so that a planner can be developed and tested on its own.

    station.body_poses -> GroundTruthPoseBundle -> BehaviorTree -> RobotPlanRunner -> station

Simulation only: a real station has no `body_poses`.
"""

from __future__ import annotations

import dataclasses
import difflib

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem, System

from manipulation.integration.wiring import WSG_FORCE_LIMIT, AddPlanning, AddStation
from manipulation.planning.behaviors import DOORS, RobotModel


class GroundTruthPoseBundle(LeafSystem):
    """The poses of named bodies, read from the plant's body poses: a pose bundle.

    .. pydrake_system::

        name: GroundTruthPoseBundle
        input_ports:
        - body_poses
        output_ports:
        - pose_bundle

    - `body_poses` (abstract, the plant's `get_body_poses_output_port()`; the station exports
      it as `body_poses`).
    - `pose_bundle` (abstract, dict name -> RigidTransform X_WB).

    `names`: model instance names with a single body (the manipulands), or body names (the
    doors, `left_door` and `right_door`). Default: every manipuland-like instance (one free
    body) and the doors the plant has. An unknown name raises ValueError here.
    """

    def __init__(self, plant: MultibodyPlant, names=None):
        super().__init__()
        if not isinstance(plant, MultibodyPlant) or not plant.is_finalized():
            raise TypeError("plant must be the station's finalized MultibodyPlant")
        if names is None:
            names = _default_names(plant)
        self._indices = {}
        for name in names:
            self._indices[name] = _body_for(plant, name).index()
        self.DeclareAbstractInputPort("body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclareAbstractOutputPort("pose_bundle", lambda: AbstractValue.Make({}), self._Calc)

    def names(self) -> list[str]:
        return list(self._indices)

    def _Calc(self, context, output):
        poses = self.get_input_port(0).Eval(context)
        output.set_value({name: RigidTransform(poses[int(i)]) for name, i in self._indices.items()})


def _default_names(plant) -> list[str]:
    from pydrake.multibody.tree import ModelInstanceIndex

    names = []
    for i in range(plant.num_model_instances()):
        instance = ModelInstanceIndex(i)
        bodies = plant.GetBodyIndices(instance)
        if len(bodies) == 1 and plant.get_body(bodies[0]).is_floating_base_body():
            names.append(plant.GetModelInstanceName(instance))
    return names + [d for d in DOORS if plant.HasBodyNamed(d)]


def _body_for(plant, name: str):
    if plant.HasModelInstanceNamed(name):
        bodies = plant.GetBodyIndices(plant.GetModelInstanceByName(name))
        if len(bodies) == 1:
            return plant.get_body(bodies[0])
        raise ValueError(f"model instance '{name}' has {len(bodies)} bodies; name one body")
    if plant.HasBodyNamed(name):
        return plant.GetBodyByName(name)
    known = _default_names(plant)
    close = difflib.get_close_matches(str(name), known, n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    raise ValueError(
        f"GroundTruthPoseBundle: the plant has no object or body '{name}'; {hint}it has {known}"
    )


@dataclasses.dataclass
class GroundTruthPlanningDiagram:
    """The built diagram of thesis fig. 6-3 and handles to its parts."""

    diagram: Diagram
    station: Diagram
    robot_model: RobotModel
    pose_bundle: GroundTruthPoseBundle
    behavior_tree: System
    plan_runner: System

    def subcontexts(self, root_context):
        """(station context, plant context) inside a root context of `diagram`."""
        station_context = self.station.GetMyContextFromRoot(root_context)
        return station_context, self.station.plant().GetMyContextFromRoot(root_context)


def BuildGroundTruthPlanningDiagram(
    scenario,
    root=None,
    meshcat=None,
    tick_period: float = 0.1,
    *,
    object_names=None,
    control_period: float = 0.005,
    wsg_force_limit: float = WSG_FORCE_LIMIT,
    behavior_tree=None,
    plan_runner=None,
) -> GroundTruthPlanningDiagram:
    """Thesis fig. 6-3: the simulated station, its ground-truth poses (GroundTruthPoseBundle on
    `body_poses`), a BehaviorTree and a RobotPlanRunner.

    `scenario`: a Scenario or a scenario file name (`cabinet`, a path, ...). `root`: the tree's
    root Behaviour, or a function robot_model -> root (to build the tree's actions on this
    station's RobotModel). `object_names`: the objects the tree's facts are about (default:
    the scenario's manipulands); the bundle has their poses and the doors'. The plan goes to
    the runner; the runner's commands to the station's `iiwa_position` and
    `iiwa_feedforward_torque`; the tree's `wsg_position` to the station's; `wsg_force_limit`
    (N) is fixed. With `meshcat`, the station draws there. `behavior_tree` and
    `plan_runner` replace the defaults (a System, or a function robot_model -> System, checked
    against the contract table: see `AddPlanning`). The planning stack is the full stack's
    (`BuildFullStackDiagram`), on ground truth instead of perception.
    """
    builder = DiagramBuilder()
    station, robot_model = AddStation(builder, scenario, meshcat)
    names = list(robot_model.objects) if object_names is None else list(object_names)
    bundle = builder.AddNamedSystem(
        "pose_bundle",
        GroundTruthPoseBundle(
            station.plant(),
            [robot_model.resolve_object(n) for n in names] + list(robot_model.doors),
        ),
    )
    builder.Connect(station.GetOutputPort("body_poses"), bundle.GetInputPort("body_poses"))
    planning = AddPlanning(
        builder,
        station,
        robot_model,
        bundle.GetOutputPort("pose_bundle"),
        root,
        object_names=names,
        tick_period=tick_period,
        behavior_tree=behavior_tree,
        plan_runner=plan_runner,
        control_period=control_period,
        wsg_force_limit=wsg_force_limit,
    )
    diagram = builder.Build()
    diagram.set_name("ground_truth_planning")
    return GroundTruthPlanningDiagram(
        diagram, station, robot_model, bundle, planning.behavior_tree, planning.plan_runner
    )


__all__ = [
    "BuildGroundTruthPlanningDiagram",
    "GroundTruthPlanningDiagram",
    "GroundTruthPoseBundle",
    "WSG_FORCE_LIMIT",
]
