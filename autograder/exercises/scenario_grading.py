"""The checks of exercise station/scenario (parent side: numpy only), and the common mistakes
they name.

Each request is graded from three records: what the student's scenario says (the pose it writes
for each requested object, its camera's X_WC), the station built from it after SETTLE seconds
(each object's pose and speed), and the reference's same records. Where an object or the camera
is off, its written pose is compared with what each common mistake would have written
(`object_mistakes`, `camera_mistake`), so that the feedback names the one the student made.
"""

from __future__ import annotations

import numpy as np

from autograder.checks import cm, vec
from autograder.exercises.scenario import (
    CAMERA_AXIS_OK,
    CAMERA_AXIS_ZERO,
    CAMERA_POSITION_OK,
    CAMERA_POSITION_ZERO,
    DROP_OK,
    HEIGHT_OK,
    MATCH,
    MATCH_DEG,
    POSITION_OK,
    POSITION_ZERO,
    REST_SPEED,
    REST_SPIN,
    SETTLE,
    TILT_OK,
    YAW_OK,
    YAW_ZERO,
    _angle_deg,
    _kinds,
    _request,
    _tilt,
    _unit,
    _wrap_deg,
    _yaw,
)
from autograder.exercises.scenario_requests import CLEARANCE

MAX_LINES = 6  # lines of detail in one check's feedback
HEIGHT_MATCH = 0.003  # m: a written height this close to a mistake's is that mistake
NO_NAME = (
    "the objects have no `name`, so each model instance is named after its model: give each "
    "manipuland the request's name"
)


def _ramp(error, ok, zero) -> float:
    return float(np.clip((zero - error) / (zero - ok), 0.0, 1.0))


def _xy_near(p, q) -> bool:
    return bool(np.linalg.norm(np.asarray(p[:2], float) - np.asarray(q[:2], float)) <= MATCH)


def object_mistakes(obj: dict, X_WS, written, reference) -> list[tuple[str, str]]:
    """The likely mistakes [(key, what it is)] in the pose `written` (4x4, the student's
    scenario's) of a requested object `obj` on the surface with frame X_WS, given the
    reference's `reference`."""
    if not np.all(np.isfinite(written)):
        return []
    out = []
    p, p_ref, S = written[:3, 3], reference[:3, 3], X_WS
    x, y = float(obj["x"]), float(obj["y"])
    yaw_WS = np.degrees(_yaw(S))
    if not _xy_near(p, p_ref):
        if obj["frame"] == "surface" and _xy_near(p, (x, y)):
            out.append(
                (
                    "surface_as_world",
                    "the request's (x, y) is in the surface's frame S, and your scenario "
                    "writes it as the world's: the object's centre in the world is "
                    "p_W = X_WS @ p_S",
                )
            )
        elif obj["frame"] == "surface" and _xy_near(p, S[:2, 3] + [x, y]):
            out.append(
                (
                    "not_turned",
                    "your (x, y) starts at the surface's origin but is not turned with its "
                    "frame, which is turned about the vertical from the world's (the shelves' "
                    "half a turn, the bins' a quarter and a half): p_W = X_WS @ p_S turns it too",
                )
            )
        elif obj["frame"] == "world" and _xy_near(p, (S @ [x, y, 0.0, 1.0])[:2]):
            out.append(
                (
                    "world_as_surface",
                    "an object whose `frame` is 'world' has its (x, y) in the world's frame, "
                    "and your scenario moves it by the surface's frame: use it as it is",
                )
            )
        elif _xy_near((p[1], p[0]), p_ref):
            out.append(("swapped", "x and y are swapped"))
    out += _height_mistakes(S, p[2], p_ref[2])
    tilt = _tilt(written)
    if tilt > TILT_OK:
        if abs(tilt - 90.0) < 1.0:
            out.append(
                (
                    "lying",
                    "an object is written lying on its side: a YCB model's y axis points to "
                    "its bottom, so it stands upright rolled -90 degrees about x (rpy_deg "
                    "[-90, 0, yaw])",
                )
            )
        elif abs(tilt - 180.0) < 1.0:
            out.append(
                (
                    "upside_down",
                    "an object is written upside down: roll it -90 degrees about x, not +90",
                )
            )
        else:
            out.append(("tilted", f"an object is written tilted {tilt:.0f} degrees from upright"))
    else:
        out += _yaw_mistakes(obj, yaw_WS, _yaw(written), _yaw(reference))
    return out


def _height_mistakes(S, z, z_ref) -> list[tuple[str, str]]:
    if abs(z - z_ref) <= HEIGHT_MATCH:
        return []
    z_S = float(S[2, 3])
    half = z_ref - z_S - CLEARANCE
    if abs(z - z_S) <= HEIGHT_MATCH:
        return [
            (
                "centre_on_surface",
                "an object's centre is at its surface's height, so its lower half starts "
                "inside the surface: its centre goes half its height above it (standing "
                "upright, its height is its y size, YCB_OBJECTS[model]['dims'][1])",
            )
        ]
    if abs(z) <= HEIGHT_MATCH:
        return [("z_zero", "an object's z is 0: it goes half its height above its surface")]
    if abs(z_S) > 0.01 and abs(z - half) <= HEIGHT_MATCH:
        return [
            (
                "z_in_surface_frame",
                "an object's z is its height above its surface (the surface's frame), not the "
                "world's: add the surface's own height",
            )
        ]
    if abs(z - (z_S + 2 * half)) <= HEIGHT_MATCH:
        return [
            (
                "whole_height",
                "an object's centre is a whole height above its surface: half its height is enough",
            )
        ]
    if z < z_ref:
        return [("too_low", "an object is written too low: partly inside its surface")]
    if z > z_ref + 0.01:
        return [("too_high", "an object is written above its surface, and drops")]
    return []


def _yaw_mistakes(obj, yaw_WS_deg, yaw, yaw_ref) -> list[tuple[str, str]]:
    if _wrap_deg(yaw - yaw_ref) <= YAW_OK:
        return []
    near = lambda a: _wrap_deg(yaw - a) <= MATCH_DEG  # noqa: E731
    asked = float(obj["yaw"])
    if any(near(np.radians(c)) for c in (yaw_ref, yaw_ref + 2 * np.pi, yaw_ref - 2 * np.pi, asked)):
        return [
            (
                "yaw_radians",
                "the yaw went into rpy_deg in radians: rpy_deg takes degrees "
                "(np.degrees(yaw)), the request's yaw is in radians",
            )
        ]
    if near(np.degrees(yaw_ref)) or near(np.degrees(asked)):
        return [("yaw_twice", "the yaw was turned into degrees twice: rpy_deg takes it in degrees")]
    surface_turned = abs(((yaw_WS_deg + 180.0) % 360.0) - 180.0) > 1.0
    if obj["frame"] == "surface" and surface_turned and near(asked):
        return [
            (
                "surface_yaw",
                "the yaw is in the surface's frame, which is turned about the vertical from "
                "the world's (the shelves' half a turn, the bins' a quarter and a half): add "
                "the surface's own yaw",
            )
        ]
    if obj["frame"] == "surface" and surface_turned and near(asked - np.radians(yaw_WS_deg)):
        return [("yaw_subtracted", "the surface's yaw was subtracted from the request's: add it")]
    if near(-yaw_ref):
        return [("yaw_sign", "the yaw's sign is reversed (a positive yaw turns x towards y)")]
    return []


def camera_mistake(X_WC, position, target) -> str:
    """The likely mistake in the camera pose X_WC (4x4) asked at `position` looking at
    `target` (world, m), or ''."""
    p, R = X_WC[:3, 3], X_WC[:3, :3]
    P, T = np.asarray(position, float), np.asarray(target, float)
    want = _unit(T - P)
    if np.linalg.norm(p - T) <= MATCH and _angle_deg(R[:, 2], P - T) <= 2.0:
        return (
            "the camera's position and the target are swapped: xyz is where the camera is, "
            "look_at the point it looks at"
        )
    if np.linalg.norm(T - 2 * P) > 1e-3 and _angle_deg(R[:, 2], T - 2 * P) <= MATCH_DEG:
        return (
            "look_at is the point the camera looks at, in the world frame; your scenario "
            "gives it the direction to the target (target - position)"
        )
    if _angle_deg(R[:, 2], -want) <= 2.0:
        return "the camera looks straight away from the target: its +z is its optical axis"
    if _angle_deg(R[:, 0], want) <= 2.0 or _angle_deg(R[:, 1], want) <= 2.0:
        return (
            "another of the camera's axes points at the target: a camera's optical axis is "
            "the +z of its frame C (+x to the image's right, +y down)"
        )
    if _angle_deg(R[:, 2], want) <= CAMERA_AXIS_OK and R[2, 1] > 0:
        return (
            "its image is upside down: the camera frame's +y points down in the image, so "
            "the world's up is its -y (look_at keeps the image upright)"
        )
    return ""


class RequestGrade:
    """The records of one request (`kind`) and what each check makes of them."""

    def __init__(self, ex, outputs, refs, inputs, kind):
        self.kind = kind
        self.request = _request(inputs, kind)
        self.objects = self.request["objects"]
        n = len(self.objects)
        self.X_WS = np.asarray(inputs[f"X_WS/{kind}"], dtype=float)
        self.ref = {k.split("/", 1)[1]: v for k, v in refs.items() if k.startswith(f"{kind}/")}
        self.load, self.load_problem = ex.arrays(outputs, kind, "scenario", n)
        self.load_error = _text(outputs.info(f"{kind}/load_error"))
        self.built, self.build_problem, self.build_error = None, "", ""
        if self.load and self.load["loaded"]:
            self.built, self.build_problem = ex.arrays(outputs, kind, "station", n)
            self.build_error = _text(outputs.info(f"{kind}/build_error"))
        self.summary = _clean_summary(outputs.info(f"{kind}/summary"))
        ports = outputs.info(f"{kind}/ports")
        self.ports = [str(p) for p in ports] if isinstance(ports, list) else None
        self.mistakes = [
            object_mistakes(o, self.X_WS[i], self.written(i), self.ref["written"][i])
            for i, o in enumerate(self.objects)
        ]
        instances = {name for name, _ in self.summary["objects"]}
        for i, o in enumerate(self.objects):
            if o["name"] not in instances and o["model"] in instances:
                self.mistakes[i].append(("no_name", NO_NAME))

    def loaded(self) -> bool:
        return bool(self.load and self.load["loaded"])

    def standing(self) -> bool:
        return bool(self.built and self.built["built"])

    def written(self, i) -> np.ndarray:
        return self.load["written"][i] if self.loaded() else np.full((4, 4), np.nan)

    def label(self, i) -> str:
        return f"{self.kind}: {self.objects[i]['name']}"

    def unloaded(self) -> str:
        """Why the scenario was not loaded (or '')."""
        if self.load is None:
            return f"{self.kind}: calling your make_scenario {self.load_problem}"
        if not self.load["loaded"]:
            return f"{self.kind}: LoadScenario refused your scenario: {self.load_error}"
        return ""

    def ungraded(self) -> str:
        """Why an object check cannot be graded: the station was not built (or '')."""
        if self.standing():
            return ""
        if not self.loaded():
            return self.unread()
        return f"{self.kind}: not graded, the station was not built (see the check `loads`)"

    def unread(self) -> str:
        """The line of a check that needs the loaded scenario, when there is none."""
        return f"{self.kind}: not graded, there is no scenario (see the check `loads`)"

    def unbuilt(self) -> str:
        """Why the station was not built and simulated (or '')."""
        if not self.loaded():
            return self.unloaded()
        if self.built is None:
            step = f"building and simulating the station {self.build_problem}"
            ts = self.summary["time_step"]
            if "time" in self.build_problem and isinstance(ts, float) and ts < 0.002:
                step += f" (your time_step is {ts:g} s; the request takes the default 0.002)"
            return f"{self.kind}: {step}"
        if not self.built["built"]:
            return f"{self.kind}: the station could not be built: {self.build_error}"
        return ""

    # --- checks: each returns (fraction, lines, likely mistakes) ------------------------------
    def loads(self):
        if not self.loaded():
            likely = []
            if "KeyError: 'cabinet_doors_open_deg'" in self.load_problem:
                likely.append(
                    (
                        "doors",
                        "only the cabinet's requests have cabinet_doors_open_deg (the clutter "
                        "setup has no doors): read it only where the request has it",
                    )
                )
            if "got array(" in self.load_error:
                likely.append(
                    (
                        "numpy",
                        "a numpy array where the format takes a list of numbers: write "
                        "p.tolist() (LoadScenario reads plain YAML data: lists, numbers, text)",
                    )
                )
            return 0.0, [self.unloaded()], likely
        if not self.standing():
            return 0.5, [self.unbuilt()], [m for ms in self.mistakes for m in ms]
        return 1.0, [], []

    def models(self):
        if not self.loaded():
            return 0.0, [self.unread()], []
        lines, likely, score = [], [], 0.0
        setup = self.summary["setup"]
        if setup == self.request["setup"]:
            score += 0.3
        else:
            lines.append(
                f"{self.kind}: the setup is {setup!r}; the request asks for "
                f"{self.request['setup']!r}"
            )
        mine = self.summary["objects"]
        wanted = [(o["name"], o["model"]) for o in self.objects]
        both = set(mine) & set(wanted)
        score += 0.5 * len(both) / len(set(mine) | set(wanted))
        names = {n: m for n, m in mine}
        for name, model in wanted:
            if (name, model) in both:
                continue
            if name in names:
                lines.append(f"{self.kind}: {name} is a {names[name]}, not a {model}")
            else:
                lines.append(f"{self.kind}: there is no object named {name!r} (a {model})")
                if model in names:
                    likely.append(("no_name", NO_NAME))
        extra = [n for n, m in mine if (n, m) not in set(wanted) and n not in dict(wanted)]
        if extra and not likely:
            lines.append(f"{self.kind}: objects the request does not ask for: {', '.join(extra)}")
        doors = self.request.get("cabinet_doors_open_deg")
        if doors is None or setup != "cabinet":
            score += 0.2 if setup == self.request["setup"] else 0.0
        elif np.allclose(self.load["doors"], doors, atol=0.5):
            score += 0.2
        else:
            lines.append(
                f"{self.kind}: the doors are open {vec(self.load['doors'])} degrees; the request "
                f"asks for {vec(doors)} (cabinet_doors_open_deg, in degrees)"
            )
        return score, lines, likely

    def final(self, i):
        """(object i's final pose, None), or (None, the result of a check of it) when it cannot
        be graded: no station, or no such object in it."""
        why = self.ungraded()
        if why:
            return None, (0.0, [why], self.mistakes[i])
        X = self.built["final"][i]
        if not np.all(np.isfinite(X)):
            line = f"{self.label(i)}: there is no such object in your station"
            return None, (0.0, [line], self.mistakes[i])
        return X, None

    def rests(self, i):
        X, ungraded = self.final(i)
        if ungraded:
            return ungraded
        v = self.built["speed"][i]
        X_ref = self.ref["final"][i]
        tilt = _tilt(X)
        upright = tilt <= TILT_OK
        dz = X[2, 3] - X_ref[2, 3]
        on = bool(upright and abs(dz) <= HEIGHT_OK)
        still = bool(np.all(np.isfinite(v)) and v[0] <= REST_SPEED and v[1] <= REST_SPIN)
        drop = self.written(i)[2, 3] - self.ref["written"][i][2, 3]
        placed = bool(np.isfinite(drop) and abs(drop) <= DROP_OK)
        problems = []
        if not placed:
            problems.append(
                "your scenario does not stand it on its surface"
                + (f" (it starts {cm(drop)} above, and drops)" if drop > 0 else "")
            )
        if not upright:
            problems.append(f"it is tilted {tilt:.0f} degrees from upright")
        elif not on:
            where = "above" if dz > 0 else "below"
            problems.append(f"its centre is {cm(abs(dz))} {where} where it stands on its surface")
        if not still:
            problems.append(f"it still moves ({v[0]:.2f} m/s, {v[1]:.1f} rad/s)")
        if not problems:
            return 1.0, [], []
        moved = np.linalg.norm(X[:3, 3] - self.written(i)[:3, 3])
        if np.isfinite(moved) and moved > 0.01:
            problems.append(f"it moved {cm(moved)} from where your scenario put it")
        line = f"{self.label(i)} after {SETTLE:g} s: " + "; ".join(problems)
        return float(np.mean([upright, on, still, placed])), [line], self.mistakes[i]

    def position(self, i):
        X, ungraded = self.final(i)
        if ungraded:
            return ungraded
        X_ref = self.ref["final"][i]
        d = float(np.linalg.norm(X[:2, 3] - X_ref[:2, 3]))
        fraction = _ramp(d, POSITION_OK, POSITION_ZERO)
        if fraction >= 1.0:
            return 1.0, [], []
        line = (
            f"{self.label(i)} rests at (x, y) = {vec(X[:2, 3])}, {cm(d)} from the requested "
            f"{vec(X_ref[:2, 3])} (world, m)"
        )
        return fraction, [line], self.mistakes[i]

    def yaw(self, i):
        X, ungraded = self.final(i)
        if ungraded:
            return ungraded
        X_ref = self.ref["final"][i]
        if _tilt(X) > TILT_OK:
            return 0.0, [f"{self.label(i)} is not upright, so it has no yaw"], self.mistakes[i]
        error = _wrap_deg(_yaw(X) - _yaw(X_ref))
        fraction = _ramp(error, YAW_OK, YAW_ZERO)
        if fraction >= 1.0:
            return 1.0, [], []
        line = (
            f"{self.label(i)} is turned {np.degrees(_yaw(X)):.1f} degrees about the vertical "
            f"(its x axis from the world's), {error:.1f} from the requested "
            f"{np.degrees(_yaw(X_ref)):.1f}"
        )
        return fraction, [line], self.mistakes[i]

    def camera(self):
        if not self.loaded():
            return 0.0, [self.unread()], []
        cam = self.request["camera"]
        X = self.load["X_WC"]
        cameras = self.summary["cameras"]
        if not np.all(np.isfinite(X)):
            if self.summary["default_cameras"]:
                text = (
                    f"{self.kind}: your scenario has no `cameras:`, so the station has the "
                    f"setup's three (named {', '.join(cameras)}); list the request's camera"
                )
            else:
                text = f"{self.kind}: there is no camera named {cam['name']!r} (yours: {cameras})"
            return 0.0, [text], []
        p, R = X[:3, 3], X[:3, :3]
        P, T = np.asarray(cam["position"], float), np.asarray(cam["target"], float)
        dp = float(np.linalg.norm(p - P))
        axis = _angle_deg(R[:, 2], T - P)
        upright = abs(R[2, 0]) < 0.02 and R[2, 1] < 0
        score = (
            0.4 * _ramp(dp, CAMERA_POSITION_OK, CAMERA_POSITION_ZERO)
            + 0.4 * _ramp(axis, CAMERA_AXIS_OK, CAMERA_AXIS_ZERO)
            + 0.2 * upright
        )
        lines = []
        if not self.load["camera_named"]:
            score *= 0.5
            lines.append(
                f"{self.kind}: your camera is named {(cameras or ['?'])[0]!r}; the request "
                f"names it {cam['name']!r} (its ports are camera_<name>_...)"
            )
        if score >= 1.0:
            return 1.0, [], []
        if dp > CAMERA_POSITION_OK:
            lines.append(f"{self.kind}: the camera is at {vec(p)}, {cm(dp)} from {vec(P)}")
        if axis > CAMERA_AXIS_OK:
            lines.append(
                f"{self.kind}: its optical axis (+z) is {axis:.0f} degrees off the direction "
                "to the target"
            )
        if not upright:
            lines.append(
                f"{self.kind}: its image is not upright (its +x is not horizontal, or "
                "its +y points up)"
            )
        mistake = camera_mistake(X, P, T)
        return score, lines, [("camera", mistake)] if mistake else []

    def ports_check(self):
        why = self.ungraded()
        if why:
            return 0.0, [why], []
        if self.ports is None:
            return 0.0, [f"{self.kind}: the probe did not list your station's ports"], []
        ref = [str(p) for p in np.atleast_1d(self.ref["ports"])]
        mine, want = set(self.ports), set(ref)
        if mine == want:
            return 1.0, [], []
        lines = []
        missing, extra = sorted(want - mine), sorted(mine - want)
        if missing:
            lines.append(f"{self.kind}: no ports {', '.join(missing[:4])}")
        if extra:
            lines.append(f"{self.kind}: extra ports {', '.join(extra[:4])}")
        likely = []
        if self.summary["default_cameras"]:
            likely.append(
                (
                    "default_cameras",
                    "a scenario without `cameras:` gets the setup's three cameras (ports "
                    "camera_0_..., camera_1_..., camera_2_...); `cameras:` lists the ones you "
                    "want",
                )
            )
        return len(mine & want) / len(mine | want), lines, likely


def _clean_summary(info) -> dict:
    """The probe's summary of a scenario, with every field of the type the checks read (the
    sandbox wrote it: a field of another type is left empty)."""
    info = info if isinstance(info, dict) else {}
    objects = info.get("objects")
    time_step = info.get("time_step")
    cameras = info.get("cameras")
    return {
        "setup": str(info.get("setup", ""))[:80],
        "objects": [
            (str(o[0])[:80], str(o[1])[:80])
            for o in (objects if isinstance(objects, list) else [])[:20]
            if isinstance(o, list) and len(o) >= 2
        ],
        "cameras": [str(c)[:80] for c in (cameras if isinstance(cameras, list) else [])[:10]],
        "default_cameras": info.get("default_cameras") is True,
        "time_step": float(time_step) if isinstance(time_step, (int, float)) else None,
    }


def _text(value) -> str:
    return str(value)[:1500] if isinstance(value, str) else ""


FULL = {
    "loads": "every request's scenario loads, and the station builds from it",
    "models": "the setup, the doors and the objects of every request",
    "rests": f"every object upright, at rest on its surface after {SETTLE:g} s",
    "position": f"every object within {cm(POSITION_OK)} of where it was asked for",
    "yaw": f"every object's yaw within {YAW_OK:g} degrees of the request's",
    "camera": "every camera where asked, looking at its target, its image upright",
    "ports": "every station's ports: the robot's and the requested camera's",
}


def grade_requests(ex, outputs, refs, inputs) -> list:
    """The CheckResults of exercise `ex` (see the module docstring)."""
    requests = [RequestGrade(ex, outputs, refs, inputs, kind) for kind in _kinds(inputs)]
    parts = {name: [] for name in FULL}
    for r in requests:
        parts["loads"].append(r.loads())
        parts["models"].append(r.models())
        parts["camera"].append(r.camera())
        parts["ports"].append(r.ports_check())
        for i in range(len(r.objects)):
            parts["rests"].append(r.rests(i))
            parts["position"].append(r.position(i))
            parts["yaw"].append(r.yaw(i))
    results = []
    for name, graded in parts.items():
        fraction = float(np.mean([f for f, _, _ in graded])) if graded else 0.0
        if fraction >= 1.0:
            results.append(ex.result(name, 1.0, FULL[name]))
            continue
        lines = list(dict.fromkeys(line for _, ls, _ in graded for line in ls))
        likely = {}  # key: the first text of each mistake
        for _, _, mistakes in graded:
            for key, text in mistakes:
                likely.setdefault(key, text)
        text = lines[:MAX_LINES] + (["..."] if len(lines) > MAX_LINES else [])
        text += [f"Likely mistake: {m}." for m in list(likely.values())[:3]]
        results.append(ex.result(name, fraction, "\n".join(text)))
    return results
