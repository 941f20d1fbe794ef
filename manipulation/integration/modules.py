"""The modules of the full-stack diagram and their ports (thesis 6.1.2, "Changing Modules").

Every module of the diagrams in this package is a constructor argument, and a replacement is
wired in by its port names. What the builders connect is the port contract (docs/ports.md,
generated from this table), written down once here as `MODULE_PORTS`; `CheckModulePorts`
compares a replacement with it before anything is connected, so a System that does not fit is
refused with a message that names the port, what the builder expected and what it got::

    pose_estimator: input port 'rgb_image' expected abstract Value[ImageRgba8U], got a vector
    port of size 3

The rules, the same for every module:

- every input port of the replacement must be one the builder knows how to feed (its name in
  the table), of the table's kind and type (a vector port of the same size, or an abstract port
  whose value has the table's type); a port that only the simulated station can feed (the
  ground truth `body_poses`) is refused on the hardware station;
- the outputs that the diagram reads (`required_outputs`) must be there, of the table's type;
  other outputs in the table must have its type too; outputs not in the table are allowed and
  left unconnected (PoseRefinement's `segmented_point_cloud_{name}`);
- the inputs the module cannot work without (`required_inputs`) must be there.
"""

from __future__ import annotations

import collections.abc
import dataclasses
from typing import Callable

from pydrake.common import pretty_class_name
from pydrake.perception import PointCloud
from pydrake.systems.framework import DiagramBuilder, OutputPort, PortDataType, System
from pydrake.systems.sensors import ImageRgba8U

from manipulation.planning.plan_data import PlanData


class ModulePortError(TypeError):
    """A module's ports do not match what the builder connects (the message says which)."""


@dataclasses.dataclass(frozen=True)
class PortSpec:
    """One port of the contract: a vector port of `size`, or an abstract port whose value is a
    `value_type` (described as `type_name` in messages)."""

    size: int | None = None
    value_type: type | None = None
    type_name: str = ""

    @property
    def is_vector(self) -> bool:
        return self.size is not None

    def describe(self) -> str:
        if self.is_vector:
            return f"a vector port of size {self.size}"
        return f"abstract Value[{self.type_name}]"

    def matches(self, port) -> bool:
        if self.is_vector:
            return port.get_data_type() == PortDataType.kVectorValued and port.size() == self.size
        if port.get_data_type() != PortDataType.kAbstractValued:
            return False
        value = _model_value(port)
        return value is not None and isinstance(value, self.value_type)


def Vector(size: int) -> PortSpec:
    return PortSpec(size=size)


IMAGE_RGBA = PortSpec(value_type=ImageRgba8U, type_name="ImageRgba8U")
POSE_BUNDLE = PortSpec(value_type=collections.abc.Mapping, type_name="dict[str, RigidTransform]")
POINT_CLOUD = PortSpec(value_type=PointCloud, type_name="PointCloud")
BODY_POSES = PortSpec(value_type=list, type_name="list[RigidTransform]")
PLAN_DATA = PortSpec(value_type=PlanData, type_name="PlanData")


@dataclasses.dataclass(frozen=True)
class ModuleSpec:
    """The ports of one module: those the builder connects (`inputs`) or reads (`outputs`)."""

    inputs: dict[str, PortSpec]
    outputs: dict[str, PortSpec]
    required_inputs: tuple[str, ...] = ()
    required_outputs: tuple[str, ...] = ()
    # Inputs only the simulated station can feed (ground truth).
    simulation_only_inputs: tuple[str, ...] = ()


# The port contract (docs/ports.md), by module (the names of the builders' arguments). The
# estimator may read the station's ground truth instead of an image (GroundTruthPoseBundle in
# its place); the door-pose module reads only that.
MODULE_PORTS: dict[str, ModuleSpec] = {
    "pose_estimator": ModuleSpec(
        inputs={"rgb_image": IMAGE_RGBA, "body_poses": BODY_POSES},
        outputs={"pose_bundle": POSE_BUNDLE, "annotated_image": IMAGE_RGBA},
        required_outputs=("pose_bundle",),
        simulation_only_inputs=("body_poses",),
    ),
    "refinement": ModuleSpec(
        inputs={"pose_bundle": POSE_BUNDLE, "point_cloud": POINT_CLOUD},
        outputs={"refined_pose_bundle": POSE_BUNDLE},
        required_inputs=("pose_bundle",),
        required_outputs=("refined_pose_bundle",),
    ),
    "behavior_tree": ModuleSpec(
        inputs={
            "iiwa_position": Vector(7),
            "iiwa_velocity": Vector(7),
            "iiwa_torque_external": Vector(7),
            "wsg_state": Vector(2),
            "wsg_force": Vector(1),
            "pose_bundle": POSE_BUNDLE,
            "point_cloud": POINT_CLOUD,
        },
        outputs={"plan_data": PLAN_DATA, "status": Vector(1), "wsg_position": Vector(1)},
        required_outputs=("plan_data", "wsg_position"),
    ),
    "plan_runner": ModuleSpec(
        inputs={
            "plan_data": PLAN_DATA,
            "iiwa_position_measured": Vector(7),
            "iiwa_velocity_estimated": Vector(7),
            "iiwa_torque_external": Vector(7),
        },
        outputs={"iiwa_position_command": Vector(7), "iiwa_torque_command": Vector(7)},
        required_inputs=("plan_data",),
        required_outputs=("iiwa_position_command",),
    ),
    "door_poses": ModuleSpec(
        inputs={"body_poses": BODY_POSES},
        outputs={"pose_bundle": POSE_BUNDLE},
        required_outputs=("pose_bundle",),
        simulation_only_inputs=("body_poses",),
    ),
}


def _model_value(port):
    """The value a port allocates (its model value), or None if it cannot allocate one."""
    try:
        return port.Allocate().get_value()
    except Exception:  # some ports cannot allocate out of a context
        return None


def describe_port(port) -> str:
    """What a port is, as the messages say it: 'a vector port of size 3', 'abstract
    Value[PointCloud]', 'abstract Value[object] holding a list'."""
    if port.get_data_type() == PortDataType.kVectorValued:
        return f"a vector port of size {port.size()}"
    try:
        allocated = port.Allocate()
    except Exception:
        return "an abstract port (its value type unknown)"
    value = allocated.get_value()
    if isinstance(value, ImageRgba8U):
        return "abstract Value[ImageRgba8U]"
    name = pretty_class_name(type(allocated))
    if name == "Value[object]":
        return f"abstract Value[object] holding a {type(value).__name__}"
    return f"abstract {name}"


def _ports(system, kind: str) -> dict:
    count = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return {get(i).get_name(): get(i) for i in range(count)}


def CheckModulePorts(module: str, system: System, *, simulation: bool = True) -> None:
    """Raises ModulePortError, listing every mismatch, unless `system` can take the place of
    `module` (a key of MODULE_PORTS) in the builders: see the module docstring for the rules.
    `simulation=False` (a hardware station) also refuses inputs only a simulation can feed."""
    if module not in MODULE_PORTS:
        raise KeyError(f"unknown module '{module}'; the modules are {list(MODULE_PORTS)}")
    if not isinstance(system, System):
        raise TypeError(f"{module}: expected a Drake System, got a {type(system).__name__}")
    spec = MODULE_PORTS[module]
    problems = []
    inputs, outputs = _ports(system, "input"), _ports(system, "output")
    for name, port in inputs.items():
        expected = spec.inputs.get(name)
        if expected is None:
            problems.append(
                f"input port '{name}' ({describe_port(port)}) is not one the builder "
                f"can connect (it connects {_listing(spec.inputs)})"
            )
        elif not expected.matches(port):
            problems.append(
                f"input port '{name}' expected {expected.describe()}, got {describe_port(port)}"
            )
        elif not simulation and name in spec.simulation_only_inputs:
            problems.append(
                f"input port '{name}' needs the simulated station's ground truth, "
                "which the hardware station does not have"
            )
    for name in spec.required_inputs:
        if name not in inputs:
            problems.append(
                f"input port '{name}' is missing (expected {spec.inputs[name].describe()})"
            )
    for name, expected in spec.outputs.items():
        if name in outputs:
            if not expected.matches(outputs[name]):
                problems.append(
                    f"output port '{name}' expected {expected.describe()}, got "
                    f"{describe_port(outputs[name])}"
                )
        elif name in spec.required_outputs:
            problems.append(f"output port '{name}' is missing (expected {expected.describe()})")
    if problems:
        label = pretty_class_name(type(system))
        if system.get_name():
            label += f" '{system.get_name()}'"
        raise ModulePortError(
            f"{module}: " + "; ".join(problems) + f" (the System is a {label}: "
            f"inputs {sorted(inputs)}, outputs {sorted(outputs)})"
        )


def _listing(ports: dict[str, PortSpec]) -> str:
    return ", ".join(f"'{n}' ({p.describe()})" for n, p in ports.items())


def MakeModule(module: str, value, argument, *, simulation: bool = True) -> System:
    """The System for `module` from a builder argument: a System as it is, or a function
    called with `argument` (the station, or the robot model) that returns one; checked with
    CheckModulePorts."""
    if isinstance(value, System):
        system = value
    elif callable(value):
        system = value(argument)
        if not isinstance(system, System):
            raise TypeError(
                f"{module}: the function {getattr(value, '__name__', value)!r} "
                f"returned a {type(system).__name__}, not a Drake System"
            )
    else:
        raise TypeError(
            f"{module} must be a Drake System or a function returning one, got a "
            f"{type(value).__name__}"
        )
    CheckModulePorts(module, system, simulation=simulation)
    return system


def ConnectModule(
    builder: DiagramBuilder,
    module: str,
    system: System,
    sources: dict[str, OutputPort | Callable[[], OutputPort]],
    optional=(),
) -> None:
    """Connects every input port of `system` (already checked) from `sources`, by name: an
    OutputPort, or a function that makes one on first need (e.g. the point-cloud pipeline).
    Ports named in `optional` without a source are left unconnected."""
    for name, port in _ports(system, "input").items():
        if name not in sources:
            if name in optional:
                continue
            raise ModulePortError(f"{module}: nothing in this diagram feeds input port '{name}'")
        source = sources[name]
        builder.Connect(source() if callable(source) else source, port)


__all__ = [
    "BODY_POSES",
    "CheckModulePorts",
    "ConnectModule",
    "IMAGE_RGBA",
    "MODULE_PORTS",
    "MakeModule",
    "ModulePortError",
    "ModuleSpec",
    "PLAN_DATA",
    "POINT_CLOUD",
    "POSE_BUNDLE",
    "PortSpec",
    "Vector",
    "describe_port",
]
