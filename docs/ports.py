"""Writes docs/ports.md, the port contract, from the code that is the contract: the station's
port names (`manipulation/station/ports.py`) and the modules' ports that the diagram builders
connect (`manipulation/integration/modules.py`, MODULE_PORTS; `wiring.py` for which station
port feeds which module input). Run it after changing either:

    .venv/bin/python docs/ports.py           # rewrites docs/ports.md
    .venv/bin/python docs/ports.py --check   # exit status 1 if docs/ports.md is out of date
"""

import argparse
import sys
from pathlib import Path

from manipulation.integration.modules import MODULE_PORTS
from manipulation.integration.wiring import RUNNER_STATION_INPUTS, TREE_STATION_INPUTS
from manipulation.station import (
    CAMERA_SIMULATION_ONLY_PORTS,
    HARDWARE_INPUT_PORTS,
    HARDWARE_OUTPUT_PORTS,
    SIMULATION_ONLY_OUTPUT_PORTS,
    camera_ports,
)

PORTS_MD = Path(__file__).with_name("ports.md")

# What feeds each module input in the builders, where it is not a station port of the same
# name (TREE_STATION_INPUTS and RUNNER_STATION_INPUTS give those).
FED_BY = {
    ("pose_estimator", "rgb_image"): "station `camera_0_rgb_image` (ESTIMATOR_CAMERA)",
    ("pose_estimator", "body_poses"): "station `body_poses` (simulation only)",
    ("refinement", "pose_bundle"): "the estimator's `pose_bundle`",
    ("refinement", "point_cloud"): "the merged cloud (AddPointCloudPipeline)",
    ("behavior_tree", "pose_bundle"): "ObjectPoseTracker's `pose_bundle` (fig. 6-1); "
    "GroundTruthPoseBundle's (fig. 6-3)",
    ("behavior_tree", "point_cloud"): "the merged cloud (with `tree_point_cloud`)",
    ("plan_runner", "plan_data"): "the tree's `plan_data`",
    ("door_poses", "body_poses"): "station `body_poses` (simulation only)",
}
# Where each module output goes.
FEEDS = {
    ("pose_estimator", "pose_bundle"): "the refinement (or, without one, the tracker)",
    ("pose_estimator", "annotated_image"): "an exported port of fig. 6-2",
    ("refinement", "refined_pose_bundle"): "ObjectPoseTracker's `pose_bundle`",
    ("behavior_tree", "plan_data"): "the runner's `plan_data`",
    ("behavior_tree", "status"): "read by the tasks",
    ("behavior_tree", "wsg_position"): "station `wsg_position`",
    ("plan_runner", "iiwa_position_command"): "station `iiwa_position`",
    ("plan_runner", "iiwa_torque_command"): "station `iiwa_feedforward_torque` (zero without it)",
    ("door_poses", "pose_bundle"): "ObjectPoseTracker's `door_poses`",
}

HEAD = """# The port contract

Port names are the public interface of the course's Systems: notebooks, exercises and the
autograder depend on them, and a module is swapped in by them. This file is generated from the
code that defines them, by `.venv/bin/python docs/ports.py` (`--check` says whether it is out
of date): the station's names from `manipulation/station/ports.py`, the modules' from
`MODULE_PORTS` in `manipulation/integration/modules.py`. Change a port only together with
every user of it, then run the script. The design is in [design.md](design.md).
"""

STATION = """## The station (`MakeManipulationStation`)

A real station (over LCM) and a simulated one have the same hardware ports, so a diagram built
on them alone runs unchanged on the robot. A simulation adds ground truth no real robot gives
(`SIMULATION_ONLY_OUTPUT_PORTS`, `CAMERA_SIMULATION_ONLY_PORTS`): lean on it in tests and
visualization only.
"""

MODULES = """## The modules (`MODULE_PORTS`)

Each module of the diagram builders (thesis figs. 6-1 to 6-3) is a constructor argument, a
System or a function that makes one. `CheckModulePorts` compares it with this table before
anything is connected, and refuses one that does not fit with a message naming the port:

- every input of the replacement must be one the builder can feed (a row below), of the
  table's kind and type; an input only a simulation can feed is refused on the hardware station;
- the required outputs must be there; other outputs in the table must have its type; outputs
  not in the table are allowed and left unconnected (PoseRefinement's
  `segmented_point_cloud_{name}`);
- the required inputs must be there.

In the tables, "required" is what a replacement must have and "optional" what it may leave
out; "connected to" is what the builders wire the port to.
"""


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "|".join(" --- " for _ in header) + "|"] + [
        "| " + " | ".join(row) + " |" for row in rows
    ]


def station_section() -> list[str]:
    rows = [
        ["input", f"`{n}`", str(size), "hardware and simulation"]
        for n, size in HARDWARE_INPUT_PORTS.items()
    ]
    rows += [
        ["output", f"`{n}`", str(size), "hardware and simulation"]
        for n, size in HARDWARE_OUTPUT_PORTS.items()
    ]
    simulation_camera = set(camera_ports("{name}")) - set(camera_ports("{name}", False))
    rows += [
        [
            "output, per camera",
            f"`{p}`",
            "image",
            "simulation only" if p in simulation_camera else "hardware and simulation",
        ]
        for p in camera_ports("{name}")
    ]
    assert simulation_camera == set(CAMERA_SIMULATION_ONLY_PORTS)
    rows += [
        ["output", f"`{n}`", "abstract", "simulation only"] for n in SIMULATION_ONLY_OUTPUT_PORTS
    ]
    return [STATION] + _table(["kind", "port", "size", "on"], rows)


def _module_rows(module: str, spec) -> list[list[str]]:
    rows = []
    station_inputs = (
        dict(TREE_STATION_INPUTS)
        if module == "behavior_tree"
        else ({n: n for n in RUNNER_STATION_INPUTS} if module == "plan_runner" else {})
    )
    for name, port in spec.inputs.items():
        need = "required" if name in spec.required_inputs else "optional"
        if name in spec.simulation_only_inputs:
            need += ", simulation only"
        source = (
            f"station `{station_inputs[name]}`"
            if name in station_inputs
            else FED_BY.get((module, name), "")
        )
        rows.append(["input", f"`{name}`", port.describe(), need, source])
    for name, port in spec.outputs.items():
        need = "required" if name in spec.required_outputs else "optional"
        rows.append(["output", f"`{name}`", port.describe(), need, FEEDS.get((module, name), "")])
    return rows


def modules_section() -> list[str]:
    lines = [MODULES]
    for module, spec in MODULE_PORTS.items():
        lines += [f"### `{module}`", ""]
        lines += _table(
            ["kind", "port", "type", "needed", "connected to"], _module_rows(module, spec)
        ) + [""]
    return lines


def ports_md() -> str:
    lines = [HEAD, *station_section(), "", *modules_section()]
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check",
        action="store_true",
        help="do not write: exit with status 1 if docs/ports.md is out of date",
    )
    args = parser.parse_args(argv)
    text = ports_md()
    if args.check:
        current = PORTS_MD.read_text() if PORTS_MD.exists() else ""
        if current != text:
            print(f"{PORTS_MD} is out of date: run .venv/bin/python docs/ports.py", file=sys.stderr)
            return 1
        return 0
    PORTS_MD.write_text(text)
    print(f"wrote {PORTS_MD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
