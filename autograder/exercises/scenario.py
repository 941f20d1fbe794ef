"""Exercise station/scenario: write a scene of the station as data (chapter 2, "Scenarios are
data").

The student writes `make_scenario(request)`, a function returning the scenario (YAML text or a
dict in LoadScenario's format, `manipulation/station/scenario.py`) that sets up a requested
scene: a setup (the cabinet with its doors at given angles, or the clutter bins), YCB objects
standing upright on named surfaces at (x, y, yaw) in the surface's frame or the world's, and
one camera at a position, looking at a target point. The requests (`scenario_requests.py`) are
drawn per student: `shelves` (objects on the cabinet's shelves, in the shelves' frames), `table`
(objects on the table, in the world's) and `bins` (objects in the bins, in the bins' frames).

The probe (kernel side), for each request: calls the student's function, loads its answer with
LoadScenario (a ScenarioError's message is kept for the feedback), records what the scenario
says (its setup, doors, objects and cameras, the pose it writes for each requested object, the
camera's X_WC), builds the station with MakeManipulationStation (its placement check raises a
ScenarioError for an object that starts inside something), lists the station's ports, and
simulates SETTLE seconds with the arm held where it starts; records each requested object's
pose and speed at the end. Nothing is rendered.

The grader (parent side) compares with the reference's run on the same requests
(`reference_scenario`, which the student's may not use): each object must rest upright on its
surface, at rest, where the reference's rests (x, y, and yaw), the camera must be where
requested and look at the target with its image upright, and the station must have the
reference's ports. A wrong pose is matched against the common mistakes (the surface's (x, y)
written as the world's, the yaw in radians in `rpy_deg`, the centre left on the surface, a
look_at written as a direction, ...) to say which one it is.
"""

from __future__ import annotations

import copy
import json

import numpy as np

from autograder.checks import cm
from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.scenario_requests import REQUESTS, make_requests

SETTLE = 0.4  # s simulated, the arm held where it starts
MAX_TEXT = 100_000  # characters of a scenario's YAML
MAX_OBJECTS, MAX_CAMERAS, MAX_PIXELS = 12, 8, 1920 * 1080  # what the grader builds
# Resting: upright within TILT_OK degrees, its centre within HEIGHT_OK of the reference's
# height, slower than REST_SPEED (m/s) and REST_SPIN (rad/s) at the end.
TILT_OK, HEIGHT_OK, REST_SPEED, REST_SPIN = 10.0, 0.005, 0.02, 0.3
# Placed: the scenario stands it on its surface, its bottom at most DROP_OK (m) above it (an
# object dropped from higher may land where asked, or topple).
DROP_OK = 0.01
POSITION_OK, POSITION_ZERO = 0.005, 0.03  # m, of the horizontal position: full credit, none
YAW_OK, YAW_ZERO = 2.0, 10.0  # degrees
CAMERA_POSITION_OK, CAMERA_POSITION_ZERO = 0.001, 0.05  # m
CAMERA_AXIS_OK, CAMERA_AXIS_ZERO = 1.0, 10.0  # degrees
MATCH = 0.005  # m: a written position this close to a mistake's is that mistake
MATCH_DEG = 0.5  # degrees, likewise for a yaw or a camera's axis


def _kinds(inputs) -> list[str]:
    return [k for k in REQUESTS if f"request/{k}" in inputs]


def _request(inputs, kind) -> dict:
    return json.loads(str(inputs[f"request/{kind}"]))


def _nan_pose() -> np.ndarray:
    return np.full((4, 4), np.nan)


def _yaw(R) -> float:
    """The yaw (rad) of an upright object: its x axis's direction in the world's xy."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _tilt(R) -> float:
    """How far (degrees) the object's y axis (its bottom) is from pointing straight down."""
    return float(np.degrees(np.arccos(np.clip(-R[2, 1], -1.0, 1.0))))


def _wrap_deg(a) -> float:
    return float(abs((np.degrees(a) + 180.0) % 360.0 - 180.0))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def _angle_deg(u, v) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(_unit(u), _unit(v)), -1.0, 1.0))))


# --- Kernel side ----------------------------------------------------------------------------------


def _load(value):
    """The Scenario of the student's answer (YAML text, a dict, or a Scenario)."""
    import dataclasses

    from manipulation.station import LoadScenario, Scenario

    if isinstance(value, Scenario):
        value = dataclasses.asdict(value)
    if isinstance(value, str):
        if len(value) > MAX_TEXT:
            raise ValueError(f"the scenario's text is {len(value)} characters; keep it short")
    elif not isinstance(value, dict):
        raise TypeError(
            "make_scenario must return the scenario as YAML text (a str) or a dict, not "
            f"{'None (did you forget the return?)' if value is None else type(value).__name__}"
        )
    return LoadScenario(data=value)


def _summary(scenario, request) -> tuple[dict, dict]:
    """(info, arrays) of what a loaded scenario says, for the requested objects and camera."""
    from manipulation.station import scenario_cameras

    by_name = {m.instance_name: m for m in scenario.manipulands}
    written = np.array([_nan_pose() for _ in request["objects"]])
    for i, obj in enumerate(request["objects"]):
        m = by_name.get(obj["name"])
        if m is not None and m.pose is not None:
            written[i] = m.pose.to_rigid_transform().GetAsMatrix4()
    cameras = scenario_cameras(scenario)
    named = [c for c in cameras if c.name == request["camera"]["name"]]
    chosen = named or (cameras if len(cameras) == 1 else [])
    info = {
        "setup": str(scenario.setup),
        "objects": [
            [str(m.instance_name)[:80], str(m.model)[:80], "pose" if m.pose else "random_pose"]
            for m in scenario.manipulands[:20]
        ],
        "cameras": [str(c.name)[:80] for c in cameras[:10]],
        "default_cameras": scenario.cameras is None,
        "time_step": float(scenario.time_step),
    }
    arrays = {
        "loaded": np.array(1),
        "doors": np.array(scenario.cabinet_doors_open_deg, dtype=float),
        "written": written,
        "X_WC": chosen[0].pose.to_rigid_transform().GetAsMatrix4() if chosen else _nan_pose(),
        "camera_named": np.array(int(bool(named))),
    }
    return info, arrays


def _check_size(scenario):
    from manipulation.station import scenario_cameras

    if len(scenario.manipulands) > MAX_OBJECTS:
        raise ValueError(f"{len(scenario.manipulands)} objects; the grader builds {MAX_OBJECTS}")
    cameras = scenario_cameras(scenario)
    if len(cameras) > MAX_CAMERAS:
        raise ValueError(f"{len(cameras)} cameras; the grader builds {MAX_CAMERAS}")
    for c in cameras:
        if c.intrinsics.width * c.intrinsics.height > MAX_PIXELS:
            raise ValueError(
                f"camera {c.name}'s image is {c.intrinsics.width} x {c.intrinsics.height}; "
                "the grader builds images up to 1920 x 1080 (the request's take the defaults)"
            )


def _settle(station, scenario, request) -> dict:
    """Simulates the station SETTLE s with the arm held where it starts and the gripper as it
    starts; the requested objects' poses and speeds at the end."""
    from pydrake.systems.analysis import Simulator

    from manipulation.station import iiwa_initial_position
    from manipulation.station.station import manipuland_body

    context = station.CreateDefaultContext()
    station.GetInputPort("iiwa_position").FixValue(context, iiwa_initial_position(scenario))
    station.GetInputPort("iiwa_feedforward_torque").FixValue(context, np.zeros(7))
    station.GetInputPort("wsg_position").FixValue(context, [scenario.wsg_initial_position])
    station.GetInputPort("wsg_force_limit").FixValue(context, [40.0])
    simulator = Simulator(station, context)
    simulator.AdvanceTo(SETTLE)
    plant = station.plant()
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    names = {m.instance_name for m in scenario.manipulands}
    n = len(request["objects"])
    final, speed = np.array([_nan_pose() for _ in range(n)]), np.full((n, 2), np.nan)
    for i, obj in enumerate(request["objects"]):
        if obj["name"] in names:
            body = manipuland_body(plant, obj["name"])
            final[i] = plant.EvalBodyPoseInWorld(plant_context, body).GetAsMatrix4()
            V = plant.EvalBodySpatialVelocityInWorld(plant_context, body)
            speed[i] = [np.linalg.norm(V.translational()), np.linalg.norm(V.rotational())]
    return {
        "built": np.array(1),
        "final": final,
        "speed": speed,
        "t": np.array(simulator.get_context().get_time()),
    }


def _ports(station) -> list[str]:
    return sorted(
        [station.get_input_port(i).get_name() for i in range(station.num_input_ports())]
        + [station.get_output_port(i).get_name() for i in range(station.num_output_ports())]
    )[:200]


class ScenarioExercise(Exercise):
    name = "station/scenario"
    title = "A scene of the station, as data: the scenario"
    student_object = "make_scenario"
    kind = "function"
    signature = "make_scenario(request: dict) -> str | dict (the scenario, YAML text or a dict)"
    forbidden = ("autograder.exercises.scenario_requests.reference_scenario",)
    input_sets = ("scenario",)
    varies = True
    heavy_variant = True  # its references are simulated: made in a child process
    variant_note = (
        "the requests are drawn per student: which objects, on which shelves or bins, where "
        "and turned how far, the cabinet's door angles, and the camera's name, position and "
        "target; the three kinds of request (shelves, table, bins) are the same for everyone"
    )
    todo = (
        "write make_scenario(request): the scenario (YAML text or a dict) with the request's "
        "setup, its objects standing on their surfaces where it says, and its camera"
    )
    checks = (
        CheckSpec(
            "loads",
            1.5,
            "each request's scenario loads (LoadScenario) and the station builds from it "
            "(no object starts inside something)",
        ),
        CheckSpec(
            "models",
            1.0,
            "the request's setup and door angles, and its objects: each model under its name, "
            "nothing more",
        ),
        CheckSpec(
            "rests",
            2.0,
            f"each object placed on its surface (not dropped from above it), and after "
            f"{SETTLE:g} s upright, at rest, standing on it (not fallen, not pushed away)",
        ),
        CheckSpec(
            "position",
            2.0,
            f"each object's (x, y) after settling within {cm(POSITION_OK)} of where it was "
            "asked for (none beyond 3 cm)",
        ),
        CheckSpec(
            "yaw",
            1.5,
            f"each object's yaw after settling within {YAW_OK:g} degrees of the requested "
            f"(none beyond {YAW_ZERO:g})",
        ),
        CheckSpec(
            "camera",
            1.5,
            "the camera's pose X_WC: at the requested position, its optical axis (+z) at the "
            "target, its image upright (+x horizontal)",
        ),
        CheckSpec(
            "ports",
            0.5,
            "the station's ports: the robot's, and the requested camera's images (and no "
            "other camera's)",
        ),
    )
    notebook_timeout = 240.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"scenario": lambda: make_requests(2002)}

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return make_requests(self.variant_seed(variant_secret()))

    def reference(self):
        from autograder.exercises.scenario_requests import reference_scenario

        def make_scenario(request):
            return reference_scenario(request)

        return make_scenario

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        import inspect

        try:
            inspect.signature(student).bind({})
        except TypeError as e:
            report.gate(
                "wrong_kind",
                f"it cannot be called with one request ({e}); keep its signature: {self.signature}",
            )
            return
        except ValueError:  # no signature to read (a builtin): let the call tell
            pass
        for k, kind in enumerate(_kinds(inputs)):
            request = _request(inputs, kind)
            made = {}

            def scenario(kind=kind, request=request, made=made):
                from manipulation.station import ScenarioError

                value = student(copy.deepcopy(request))
                try:
                    made["scenario"] = _load(value)
                except ScenarioError as e:
                    report.info(f"{kind}/load_error", str(e)[:1500])
                    report.save(f"{kind}_scenario", {"loaded": np.array(0)})
                    return
                info, arrays = _summary(made["scenario"], request)
                report.info(f"{kind}/summary", info)
                report.save(f"{kind}_scenario", arrays)

            report.step(
                f"{kind}_scenario", scenario, self.probe_timeout, gate_on_not_implemented=k == 0
            )
            if report.data["gate"]:
                return
            if "scenario" not in made:
                continue

            def station(kind=kind, request=request, made=made):
                from manipulation.station import MakeManipulationStation, ScenarioError

                _check_size(made["scenario"])
                try:
                    built = MakeManipulationStation(made["scenario"])
                except ScenarioError as e:
                    report.info(f"{kind}/build_error", str(e)[:1500])
                    report.save(f"{kind}_station", {"built": np.array(0)})
                    return
                report.info(f"{kind}/ports", _ports(built))
                report.save(f"{kind}_station", _settle(built, made["scenario"], request))

            report.step(f"{kind}_station", station, self.probe_timeout)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        refs = {}
        for kind in _kinds(self.inputs()):
            if outputs.info(f"{kind}/load_error") or outputs.info(f"{kind}/build_error"):
                raise RuntimeError(f"the reference's {kind} scenario does not build")
            for step in ("scenario", "station"):
                for key, value in outputs.arrays(f"{kind}_{step}").items():
                    refs[f"{kind}/{key}"] = value
            refs[f"{kind}/ports"] = np.array(outputs.info(f"{kind}/ports"))
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        from autograder.exercises.scenario_grading import grade_requests

        return grade_requests(self, outputs, refs, inputs)

    def arrays(self, outputs, kind, step, n):
        """(arrays, "") of a request's step, validated, or (None, why not)."""
        name = f"{kind}_{step}"
        status = outputs.step(name)
        if status["status"] != "ok":
            what = {"timeout": "ran out of time", "missing": "was not run"}.get(
                status["status"], "failed"
            )
            return None, f"{what}: {status['error']}"
        try:
            arrays = outputs.arrays(name)
        except OutputError as e:
            return None, f"its output: {e}"
        flag = "loaded" if step == "scenario" else "built"
        shapes = {
            "scenario": {"doors": (2,), "written": (n, 4, 4), "X_WC": (4, 4), "camera_named": ()},
            "station": {"final": (n, 4, 4), "speed": (n, 2), "t": ()},
        }[step]
        if flag not in arrays or arrays[flag].shape != () or float(arrays[flag]) not in (0.0, 1.0):
            return None, f"its output has no '{flag}' (0 or 1)"
        if float(arrays[flag]) == 0.0:
            return {flag: 0}, ""
        out = {flag: 1}
        for key, shape in shapes.items():
            value = arrays.get(key)
            if value is None or value.shape != shape:
                got = None if value is None else value.shape
                return None, f"its output '{key}' has shape {got}, not {shape}"
            out[key] = value.astype(float)
        return out, ""


EXERCISE = ScenarioExercise()
