"""The checks of planning/open_door (parent side: numpy only): the probe's unit and scene
outputs against the reference's, with feedback that names the likely mistake. The exercise,
its scenarios and the probe are in open_door.py."""

from __future__ import annotations

import numpy as np

from autograder.checks import cm
from autograder.exercises.behaviour_records import PLAN_KINDS, STATUS, STATUS_NAMES
from autograder.exercises.open_door import (
    ANGLE_OK,
    ANGLE_ZERO,
    CLEAR_OK,
    CLEAR_ZERO,
    DOORS,
    GRASP_WIDTH,
    GRIP_ABOVE,
    GRIP_BELOW,
    HANDLE_WIDTH,
    LOG,
    OPEN_ANGLE_DEG,
    OPEN_OK,
    OTHER_DOOR_OK,
    POSE_OK,
    POSE_ZERO,
    PRESS_OK,
    STAGES,
    TIME_OK,
    TIME_ZERO,
)

COLUMN = {name: i for i, name in enumerate(LOG)}
OPEN_ZERO_DEG = OPEN_ANGLE_DEG - 5.0  # a final angle this low earns nothing on `opened`
WHY_CHARS = 160  # of a failure's reason repeated in the checks after `stages`


def _ramp(value, ok, zero) -> float:
    """1 at `ok` or better, 0 at `zero` or worse, linear between (either direction)."""
    if ok == zero:
        return float(value <= ok)
    return float(np.clip((zero - value) / (zero - ok), 0.0, 1.0))


def _angle_deg(R_a, R_b) -> float:
    """The angle (deg) of the rotation between two rotation matrices."""
    c = (np.trace(np.asarray(R_a).T @ np.asarray(R_b)) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def _pose_errors(X, X_ref) -> tuple[float, float]:
    """(position error m, rotation error deg) of 4x4 pose X against X_ref."""
    return (
        float(np.linalg.norm(X[:3, 3] - X_ref[:3, 3])),
        _angle_deg(X[:3, :3], X_ref[:3, :3]),
    )


def _turned(X0, R, centre, turn_position=True, turn_rotation=True) -> np.ndarray:
    X = np.array(X0, dtype=float)
    if turn_rotation:
        X[:3, :3] = R @ X0[:3, :3]
    if turn_position:
        X[:3, 3] = centre + R @ (X0[:3, 3] - centre)
    return X


def _off(d) -> str:
    """A pose's distance from the reference's, to the hundredth of a millimetre (rounding
    differences print as 0)."""
    return cm(round(float(d), 5))


def _mm(d) -> str:
    return f"{1000 * float(d):.1f} mm"


def _door_label(index: int) -> str:
    return DOORS[int(index)].replace("_", " ")


# --- first_tick -----------------------------------------------------------------------------


def first_tick(ex, units, outputs):
    lines, score = [], 0.0
    arrays, problem = units["unit_shut"]
    if arrays is None:
        lines.append(f"ticked with the left door shut and the gripper empty: {problem}")
    else:
        status, kind = int(arrays["status"]), int(arrays["plan_kind"])
        message = outputs.info("unit_shut_message", "")
        if status == STATUS["RUNNING"]:
            score += 0.2
        else:
            lines.append(
                f"with the left door shut and the gripper empty your OpenDoor returned "
                f"{STATUS_NAMES.get(status, status)}"
                + (f" ({message})" if message else "")
                + ": it plans a grasp (self.plan_grasp()) and issues the 'approach', RUNNING"
            )
        if kind == 2:
            score += 0.1
            start = arrays.get("plan_start")
            q = arrays["q"].astype(float)
            error = float(np.max(np.abs(start.astype(float) - q))) if start is not None else np.inf
            if error <= 0.05:
                score += 0.1
            else:
                lines.append(
                    f"its approach starts {error:.3f} rad from the arm: start it at the "
                    "blackboard's q (plan_grasp's approach knots do)"
                )
        else:
            lines.append(
                f"it wrote {PLAN_KINDS.get(kind, '?')} to `plan`; the 'approach' is a "
                "joint-space plan (self.joint_plan(grasp.approach))"
            )
        command = float(arrays["wsg_command"])
        if np.isfinite(command) and abs(command - GRASP_WIDTH) <= 0.001:
            score += 0.1
        else:
            lines.append(
                f"the gripper command is {command:.3f} m: the approach pre-shapes the fingers "
                f"to params.grasp_width ({GRASP_WIDTH:g} m), so that only this door's handle "
                "goes between them"
            )
    for unit, situation, want, weight, fix in (
        (
            "unit_open",
            "the left door already open (75 degrees)",
            "SUCCESS",
            0.25,
            "check the blackboard's door_open[self.door] first: SUCCESS at once, no plan",
        ),
        (
            "unit_holding",
            "something in the gripper",
            "FAILURE",
            0.25,
            "fail (self.fail(reason)) when the blackboard's gripper_empty is false: the fingers "
            "must be free to take the handle",
        ),
    ):
        arrays, problem = units[unit]
        if arrays is None:
            lines.append(f"ticked with {situation}: {problem}")
            continue
        status, kind = int(arrays["status"]), int(arrays["plan_kind"])
        ok_status = STATUS_NAMES.get(status) == want
        score += weight * (0.6 * ok_status + 0.4 * (ok_status and kind in (0, 1)))
        if ok_status and kind in (0, 1):
            continue
        message = outputs.info(f"{unit}_message", "")
        lines.append(
            f"ticked with {situation}, your OpenDoor returned "
            f"{STATUS_NAMES.get(status, status)} and wrote {PLAN_KINDS.get(kind, '?')} to "
            "`plan`" + (f" ({message})" if message else "") + f"; {fix}"
        )
    if score >= 1.0 - 1e-9:
        return ex.result(
            "first_tick",
            1.0,
            "RUNNING with the approach from where the arm is, the fingers pre-shaped; SUCCESS "
            "when the door is open; FAILURE, holding still, when the gripper is not empty",
        )
    return ex.result("first_tick", score, "\n".join(lines))


# --- grasp_pose -----------------------------------------------------------------------------


def grasp_pose(ex, loaded, refs):
    arrays, problem = loaded
    if arrays is None:
        return ex.result("grasp_pose", 0.0, f"Not graded: calling your grasp_pose {problem}")
    X = arrays["X"].astype(float)
    X_ref = refs["unit_grasp/X"].astype(float)
    if X.shape != X_ref.shape:
        return ex.result("grasp_pose", 0.0, f"Not graded: {X.shape[0]} poses, not {len(X_ref)}")
    p_WH, n_W, a_W = (refs[f"unit_grasp/{k}"].astype(float) for k in ("p_WH", "n_W", "a_W"))
    fractions, worst, hints = [], (0.0, 0.0), {}
    for k in range(len(X)):
        d, angle = _pose_errors(X[k], X_ref[k])
        fractions.append(min(_ramp(d, POSE_OK, POSE_ZERO), _ramp(angle, ANGLE_OK, ANGLE_ZERO)))
        worst = max(worst, (d, angle))
        if d <= POSE_OK and angle <= ANGLE_OK:
            continue
        y, y_ref = X[k][:3, 1], X_ref[k][:3, 1]
        out = float((X[k][:3, 3] - p_WH[k]) @ n_W[k])
        if y @ n_W[k] > 0.1:
            hints.setdefault(
                "out_of_door",
                "Likely mistake: the grasp is on the wrong side of the handle: your approach "
                "(G's +y) points out of the door, towards the robot; it points into the door, "
                "y_G = -cos(pitch) n_W - sin(pitch) a_W, with n_W the door's outward normal "
                "(D's +x)",
            )
        elif out < 0.0:
            hints.setdefault(
                "behind",
                f"Likely mistake: the grasp is on the wrong side of the handle: your gripper's "
                f"origin is {cm(-out)} behind it, inside the door's slab; it is "
                "params.handle_depth back from the handle along the approach, p_WG = p_WH - "
                "handle_depth * y_G",
            )
        elif (y @ a_W[k]) * (y_ref @ a_W[k]) < 0:
            hints.setdefault(
                "pitch",
                "your approach is pitched up, not down: its vertical part is -sin(pitch) a_W",
            )
        elif np.linalg.norm(y - y_ref) < 0.02 and angle > 170.0:
            hints.setdefault(
                "roll",
                "your gripper is the other way up: the fingers close along x_G = roll * "
                "(a_W x n_W); use the roll you are given",
            )
        elif angle <= ANGLE_OK:
            hints.setdefault(
                "origin",
                "the orientation is right but the origin is not: it is the handle's position "
                "(X_WD @ self.X_DH) moved handle_depth back along y_G",
            )
    fraction = float(np.mean(fractions))
    n_ok = sum(f >= 1.0 for f in fractions)
    text = (
        f"{n_ok} of {len(X)} grasp poses within {cm(POSE_OK)} and {ANGLE_OK:g} degree of the "
        f"reference's (the worst {_off(worst[0])} and {worst[1]:.1f} degrees off)"
    )
    if fraction >= 1.0:
        return ex.result("grasp_pose", 1.0, text)
    return ex.result("grasp_pose", fraction, "\n".join([text, *hints.values()]))


# --- pull_arc -------------------------------------------------------------------------------

ARC_MISTAKES = {
    "closing": "turns the door shut, the opposite sense: it opens by sign * dθ about a_W",
    "other_hinge": "turns about the other door's hinge: each door turns about its own, p_WJ",
    "world_origin": (
        "turns about the world's vertical through its origin (the robot's base), not the "
        "hinge line: p_WG = p_WJ + R (p_WG0 - p_WJ)"
    ),
    "in_place": (
        "turns the gripper where it stands: its position must go round the hinge too, "
        "p_WG = p_WJ + R (p_WG0 - p_WJ)"
    ),
    "fixed_orientation": (
        "keeps the gripper's orientation: held to the door, it turns with it, R_WG = R R_WG0"
    ),
}


def _arc_models(refs, k) -> dict:
    """{mistake: the knots it would give} for arc case k (4x4 each), from the reference's own
    turn at each knot, R (about the hinge's axis, by sign * dθ)."""
    X0 = refs["unit_arc/X0"][k].astype(float)
    X_ref = refs["unit_arc/arc"][k].astype(float)
    p_WJ, p_other = refs["unit_arc/p_WJ"][k], refs["unit_arc/p_WJ_other"][k]
    same_sense = float(refs["unit_arc/sign"][k]) == float(refs["unit_arc/sign_other"][k])
    models = {name: [] for name in ARC_MISTAKES}
    models["other_sign"] = []
    for X in X_ref:
        R = X[:3, :3] @ X0[:3, :3].T
        models["closing"].append(_turned(X0, R.T, p_WJ))
        models["other_hinge"].append(_turned(X0, R, p_other))
        models["other_sign"].append(_turned(X0, R if same_sense else R.T, p_other))
        models["world_origin"].append(_turned(X0, R, np.zeros(3)))
        models["in_place"].append(_turned(X0, R, p_WJ, turn_position=False))
        models["fixed_orientation"].append(_turned(X0, R, p_WJ, turn_rotation=False))
    return models


def _matches(X, Y) -> bool:
    return all(
        d <= POSE_OK and a <= ANGLE_OK for d, a in (_pose_errors(x, y) for x, y in zip(X, Y))
    )


def pull_arc(ex, loaded, refs, outputs):
    if outputs.info("about_hinge", False):
        return ex.result(
            "pull_arc",
            0.0,
            "your OpenDoor calls DoorAngle.about_hinge, which computes the arc this exercise "
            "asks you to write: carry the pose round the hinge yourself (the rotation by "
            "sign * dθ about a_W, applied about the line through p_WJ)",
        )
    arrays, problem = loaded
    if arrays is None:
        return ex.result("pull_arc", 0.0, f"Not graded: calling your pull_poses {problem}")
    arcs, refs_arc = arrays["arc"].astype(float), refs["unit_arc/arc"].astype(float)
    if arcs.shape != refs_arc.shape:
        return ex.result(
            "pull_arc", 0.0, f"Not graded: your arcs have shape {arcs.shape}, not {refs_arc.shape}"
        )
    doors = refs["unit_arc/sign"].astype(float)
    fractions, worst, found = [], (0.0, 0.0), {}
    for k in range(len(arcs)):
        errors = [_pose_errors(x, y) for x, y in zip(arcs[k], refs_arc[k])]
        d = max(e[0] for e in errors)
        angle = max(e[1] for e in errors)
        fractions.append(min(_ramp(d, POSE_OK, POSE_ZERO), _ramp(angle, ANGLE_OK, ANGLE_ZERO)))
        worst = max(worst, (d, angle))
        if d <= POSE_OK and angle <= ANGLE_OK:
            continue
        door = "left" if doors[k] < 0 else "right"
        for name, knots in _arc_models(refs, k).items():
            if _matches(arcs[k], knots):
                found.setdefault("other_hinge" if name == "other_sign" else name, set()).add(door)
                break
    fraction = float(np.mean(fractions))
    n_ok = sum(f >= 1.0 for f in fractions)
    text = (
        f"{n_ok} of {len(arcs)} arcs within {cm(POSE_OK)} and {ANGLE_OK:g} degree of the "
        f"reference's at every knot (the worst knot {_off(worst[0])} and {worst[1]:.1f} "
        "degrees off)"
    )
    if fraction >= 1.0:
        return ex.result("pull_arc", 1.0, text)
    lines = [text]
    for name, doors_seen in found.items():
        which = "both doors" if len(doors_seen) == 2 else f"the {next(iter(doors_seen))} door"
        line = f"Likely mistake: for {which} your arc {ARC_MISTAKES[name]}"
        if name == "closing" and len(doors_seen) == 1:
            line += (
                "; the two doors open in opposite senses (self.sign: -1 for the left door, +1 "
                "for the right): multiply the turn by self.sign"
            )
        lines.append(line)
    return ex.result("pull_arc", fraction, "\n".join(lines))


# --- the scenes -----------------------------------------------------------------------------


def _stage_sequence(log) -> list[int]:
    codes = [int(c) for c in log[:, COLUMN["stage"]] if int(c) != -1]
    return [c for i, c in enumerate(codes) if i == 0 or codes[i - 1] != c]


def _names(codes) -> str:
    return " -> ".join(STAGES[c] if 0 <= c < len(STAGES) else "(another)" for c in codes) or (
        "none"
    )


class _Scene:
    """One scene's outputs, the student's and the reference's, as the checks read them."""

    def __init__(self, k, arrays, refs, inputs_door, outputs):
        self.k, self.a = k, arrays
        self.ref_log = refs[f"scene_{k}/log"].astype(float)
        self.ref_t = float(refs[f"scene_{k}/t_status"])
        self.log = arrays["log"].astype(float) if arrays is not None else None
        self.door = int(inputs_door)
        start = np.degrees(self.ref_log[0, COLUMN["theta"]])
        self.label = f"scene {k + 1} (the {_door_label(self.door)}, {start:.0f} degrees open)"
        self.failure = outputs.info(f"scene_{k}_failure", "") or ""
        self.stopped = outputs.info(f"scene_{k}_stopped", []) or []
        if self.log is not None and len(self.log):
            self.status = int(arrays["status"])
            self.final = float(np.degrees(self.log[-1, COLUMN["theta"]]))
            self.seq = _stage_sequence(self.log)
        else:
            self.status, self.final, self.seq = STATUS["RUNNING"], np.nan, []
        self.ref_final = float(np.degrees(self.ref_log[-1, COLUMN["theta"]]))

    @property
    def opened(self) -> bool:
        return bool(np.isfinite(self.final) and self.final >= OPEN_ANGLE_DEG)

    def why(self, full: bool = False) -> str:
        """Why the scene went wrong, as the behaviour or the runner said (shortened unless
        `full`)."""
        text = ""
        if self.failure:
            text = f"your OpenDoor's failure: {self.failure}"
        elif self.stopped:
            text = f"the runner: {self.stopped[0]}"
        if len(text) > WHY_CHARS and not full:
            text = text[: WHY_CHARS - 3] + "..."
        return f" ({text})" if text else ""


def scenes(ex, loaded, refs, outputs):
    names = ("stages", "grip", "opened", "clear", "time")
    door_inputs = [refs[f"scene_{k}/door"] for k in range(len(loaded))]
    parts = {n: [] for n in names}
    lines = {n: [] for n in names}
    for k, (arrays, problem) in enumerate(loaded):
        if arrays is None or not len(arrays["log"]):
            why = problem or "it recorded nothing"
            for n in names:
                parts[n].append(0.0)
                lines[n].append(f"scene {k + 1}: not graded: {why}")
            continue
        s = _Scene(k, arrays, refs, door_inputs[k], outputs)
        for n, grade in (
            ("stages", _stages),
            ("grip", _grip),
            ("opened", _opened),
            ("clear", _clear),
            ("time", _time),
        ):
            fraction, text = grade(s)
            parts[n].append(fraction)
            lines[n].append(f"{s.label}: {text}")
    return [ex.result(n, float(np.mean(parts[n])), "\n".join(lines[n])) for n in names]


def _stages(s):
    want = list(range(len(STAGES)))
    success = s.status == STATUS["SUCCESS"]
    if s.seq == want and success:
        return 1.0, f"{_names(s.seq)}, then SUCCESS"
    prefix = 0
    for a, b in zip(s.seq, want):
        if a != b:
            break
        prefix += 1
    fraction = 0.8 * prefix / len(want) + 0.2 * (success and s.seq == want)
    state = STATUS_NAMES.get(s.status, s.status)
    text = (
        f"your stages ran {_names(s.seq)}, then {state}{s.why(full=True)}; the reference's: "
        f"{_names(want)}"
    )
    if not s.seq:
        text = f"no stage ran: your OpenDoor ended {state} at its first tick{s.why(full=True)}"
    elif s.seq == want[:-1] and success:
        text += (
            "\nLikely mistake: no retreat: after 'release' your next_stage ended the action; "
            "back the gripper out of the door's face first (the 'retreat' stage)"
        )
    elif s.seq == want:
        text += "\n(all six stages ran, but the action did not end in SUCCESS)"
    return fraction, text


def _grip(s):
    pull = s.log[s.log[:, COLUMN["stage"]] == STAGES.index("pull")]
    if not len(pull):
        return 0.0, "no 'pull' stage ran" + s.why()
    width = pull[:, COLUMN["width"]]
    lo, hi = HANDLE_WIDTH - GRIP_BELOW, HANDLE_WIDTH + GRIP_ABOVE
    on = (width >= lo) & (width <= hi)
    fraction = float(np.mean(on))
    if fraction >= 0.98:
        return 1.0, (
            f"the fingers held the {_mm(HANDLE_WIDTH)} handle through the whole pull "
            f"({_mm(width.min())} to {_mm(width.max())} apart)"
        )
    opened = pull[width > hi]
    if len(opened):
        t, theta = opened[0, COLUMN["t"]], np.degrees(opened[0, COLUMN["theta"]])
        return 0.0 if fraction < 0.5 else fraction, (
            f"the fingers were {_mm(width.max())} apart during the pull (from t = "
            f"{t:.2f} s, the door at {theta:.0f} degrees; the reference's pull takes it to "
            f"{s.ref_final:.0f})\nLikely mistake: the fingers let go of the handle before the "
            "pull was over: keep them closed through the 'pull' (write no wsg_command with it); "
            "they open in the 'release' stage, after it"
        )
    return fraction, (
        f"the fingers closed to {_mm(width.min())} during the pull: not on the "
        f"{_mm(HANDLE_WIDTH)} handle (the grasp missed it: see grasp_pose)"
    )


def _opened(s):
    lo, ok = OPEN_ZERO_DEG, s.ref_final - OPEN_OK
    fraction = float(np.clip((s.final - lo) / (ok - lo), 0.0, 1.0))
    text = (
        f"the door ended at {s.final:.1f} degrees (the reference's at {s.ref_final:.1f}); "
        f"your OpenDoor ended {STATUS_NAMES.get(s.status, s.status)}"
    )
    if fraction >= 1.0:
        return 1.0, text
    start = np.degrees(s.log[0, COLUMN["theta"]])
    if s.final < start + 5.0:
        text += ": the door hardly moved" + s.why()
    else:
        text += s.why()
    return fraction, text


def _clear(s):
    if not s.opened:
        return 0.0, "not graded: the door was not opened"
    clearance = float(s.a["clearance"])
    f_swing = _ramp(-clearance, -CLEAR_OK, -CLEAR_ZERO)
    other = float(np.degrees(np.max(np.abs(s.log[:, COLUMN["other"]]))))
    pressed = float(s.a["pressed"])
    n_stopped = int(s.a["n_stopped"])
    faults = []
    if other > OTHER_DOOR_OK:
        faults.append(f"the other door moved {other:.1f} degrees")
    if pressed < PRESS_OK:
        faults.append(f"the robot pressed {cm(-pressed)} into the cabinet or the other door")
    if n_stopped:
        faults.append(
            f"the runner stopped {n_stopped} plan(s): " + " | ".join(map(str, s.stopped[:2]))
        )
    fraction = 0.5 * f_swing + 0.5 * (1.0 - len(faults) / 3.0)
    text = f"at the end the gripper is {cm(clearance)} from the door" + (
        "" if clearance < 0.2 else " or more"
    )
    if faults:
        text += "; " + "; ".join(faults)
    if f_swing < 1.0:
        retreated = STAGES.index("retreat") in s.seq
        text += "\nLikely mistake: " + (
            "no retreat: the arm stays in the door's swing, the fingers round the handle; "
            "after the release, back the gripper out along the door's outward normal "
            "(retreat_pose, params.retreat_distance)"
            if not retreated
            else "the retreat does not take the gripper out of the door's swing: "
            "retreat_pose moves it distance along the door's outward normal, n_W"
        )
    return fraction, text


def _time(s):
    if s.status != STATUS["SUCCESS"] or not s.opened:
        return 0.0, "no SUCCESS with the door open"
    late = float(s.a["t_status"]) - s.ref_t
    fraction = _ramp(late, TIME_OK, TIME_ZERO)
    text = f"SUCCESS at t = {float(s.a['t_status']):.2f} s (the reference: {s.ref_t:.2f} s)"
    if fraction < 1.0:
        text += "; a stage that waits longer than its plan costs time"
    return fraction, text
