"""Exercise station/diff_ik: a task-space plan tracked through differential IK.

The student writes a LeafSystem `PseudoInverseController(plant)`, `plant` being the station's
robot alone (the iiwa with the WSG, `manipulation.station.diff_ik.MakeArmPlant`): inputs
`V_WG_desired` (6: the gripper frame G's desired spatial velocity in the world, [w; v]) and
`iiwa_position_measured` (7); output `iiwa_velocity_command` (7) = J_G⁺ V_WG_desired, J_G the
Jacobian of G's spatial velocity in W with respect to the iiwa's joint velocities. It is graded
against the course's `manipulation.station.diff_ik.PseudoInverseController` (which the
student's may not use, nor Drake's differential IK).

Scenarios (drawn per student from the seed; the stored set is `autograder/inputs/diff_ik.npz`):
- `commands`: the controller alone at seeded joint positions q and desired velocities V: the
  command v must achieve V (J_G(q) v = V, J_G stored in the references) with the shortest v
  (no motion in J_G's null space: v = J_G⁺ V);
- `singular`: at seeded singular poses (the elbow straight, q4 = 0, where J_G has rank 5) and
  a V that asks in part for the impossible: a finite command, the least-squares, minimum-norm
  one (J_G⁺ V);
- `plan0`..`plan2`: the controller in `MakeDiffIkTrackingDiagram` on the arm alone
  (kinematics only: the arm is where the integrator says, which is all a velocity controller
  needs here, and it runs in about a second where the station's physics takes ten): a
  task-space plan X_WG(t) of three knots through seeded poses, its velocity plus a pull towards
  its pose making V, the integrated joints sampled every SAMPLE_PERIOD; G's pose along each is
  compared with the plan's.

A wrong command is matched against models of the common mistakes (the Jacobian expressed in G,
[v; w] for [w; v], the transpose for the pseudo-inverse, the Jacobian of link 7 or of the WSG's
grasp frame, six joints solved square) to say which one it is.
"""

from __future__ import annotations

import json

import numpy as np

from autograder.exercise import (
    CheckSpec,
    Exercise,
    OutputError,
    compare_ports,
    port_table,
    student_port,
)
from autograder.probe import refuse_forbidden_instance

NUM_COMMANDS = 12  # seeded (q, V) at regular poses
NUM_SINGULAR = 3  # and at singular ones
NUM_PLANS = 3
SAMPLE_PERIOD = 0.02  # s, the tracking runs' samples (and their integrator's fixed step)
HOLD_AFTER = 0.3  # s sampled after a plan's end
# The command at a sample: J v = V within ACHIEVE_TOL |V| counts 1, within HALF_TOL |V| 1/2;
# v = J⁺ V within ACHIEVE_TOL |J⁺ V| (minimum norm, the singular poses) likewise.
ACHIEVE_TOL = 1e-4
HALF_TOL = 1e-2
MODEL_TOL = 1e-3  # a wrong command that is a mistake's within this (relative) is that mistake
BLOWN_UP = 1e3  # rad/s: a command this large at a singular pose has blown up
# Tracking: G's largest position (m) and rotation (rad) error along a plan, beyond the
# reference run's: full credit within the first, none at the second.
POSITION_ERROR = (0.001, 0.02)
ROTATION_ERROR = (0.01, 0.2)

MISTAKES = {
    "expressed_in_G": (
        "your Jacobian is expressed in G (CalcJacobianSpatialVelocity's last frame, "
        "frame_E, is the gripper's): V_WG_desired is expressed in the world, so pass "
        "plant.world_frame() as both frame_A and frame_E"
    ),
    "swapped": (
        "your command reads V_WG_desired as [v; w]: Drake orders a spatial velocity angular "
        "first, [w; v], as are the rows of CalcJacobianSpatialVelocity's Jacobian, so use V "
        "as it comes"
    ),
    "transpose": (
        "your command is J^T V, the Jacobian's transpose (which maps a wrench to joint "
        "torques, not a velocity to joint velocities); the pseudo-inverse, "
        "np.linalg.pinv(J) @ V, achieves V"
    ),
    "link7": (
        "your Jacobian is that of the iiwa's link 7 (the flange), not of the gripper frame G "
        "0.114 m beyond it: G is plant.GetFrameByName('body', "
        "plant.GetModelInstanceByName('wsg'))"
    ),
    "grasp_frame": (
        "your Jacobian is that of the WSG's grasp_frame, not of its body frame G: G is "
        "plant.GetFrameByName('body', plant.GetModelInstanceByName('wsg'))"
    ),
    "square": (
        "your command moves six of the seven joints (a square 6 x 6 Jacobian, solved): it "
        "achieves V, but not with the shortest joint velocity; the pseudo-inverse of the whole "
        "6 x 7 Jacobian spreads the motion over all seven joints and moves none in J's null "
        "space"
    ),
}
CHECK_MODELS = {
    "achieves": ("expressed_in_G", "swapped", "transpose", "link7", "grasp_frame"),
    "minimum_norm": ("square",),
    "singular": ("expressed_in_G", "swapped", "transpose", "link7", "grasp_frame", "square"),
}


# --- Inputs -----------------------------------------------------------------------------------


def make_problems(seed: int) -> dict:
    """The seeded (q, V) of the commands and singular scenarios and the plans' knots (trusted
    side: it runs the course's controller to keep only plans it tracks well away from the joint
    limits and the singular poses)."""
    from manipulation.station import DEFAULT_IIWA_POSITION
    from manipulation.station.diff_ik import MakeArmPlant, PseudoInverseController

    rng = np.random.default_rng(seed)
    plant = MakeArmPlant()
    # The cabinet setup's home pose with the elbow a little straighter: the draws around it
    # stay clear of joint 4's limit (-2.09 rad; home is at -1.75).
    q_home = np.array(DEFAULT_IIWA_POSITION["cabinet"], dtype=float) + [0, 0, 0, 0.3, 0, 0, 0]
    out = {}

    def velocity():
        return np.concatenate([rng.normal(0, 0.3, 3), rng.normal(0, 0.1, 3)])

    def sigma(q):
        return np.linalg.svd(jacobians(plant, q)["G"], compute_uv=False)

    qs, Vs = [], []
    while len(qs) < NUM_COMMANDS:
        q = q_home + rng.uniform(-0.5, 0.5, 7)
        if sigma(q)[-1] > 0.08:
            qs.append(q)
            Vs.append(velocity())
    out["commands/q"], out["commands/V"] = np.array(qs), np.array(Vs)
    qs, Vs = [], []
    while len(qs) < NUM_SINGULAR:
        q = q_home + rng.uniform(-0.5, 0.5, 7)
        q[3] = 0.0  # the elbow straight
        if sigma(q)[-2] > 0.08:
            qs.append(q)
            Vs.append(velocity())
    out["singular/q"], out["singular/V"] = np.array(qs), np.array(Vs)
    lower = plant.GetPositionLowerLimits()[:7] + 0.1
    upper = plant.GetPositionUpperLimits()[:7] - 0.1
    k = 0
    while k < NUM_PLANS:
        plan = _draw_plan(plant, rng, q_home + rng.uniform(-0.3, 0.3, 7))
        q = track(PseudoInverseController, plant, plan)
        p, quat = poses(plant, q)
        p_plan, quat_plan = plan_poses(plan)
        ok = (
            np.all(np.isfinite(q))
            and np.max(np.linalg.norm(p - p_plan, axis=0)) < 1e-4
            and np.all((q >= lower[:, None]) & (q <= upper[:, None]))
            and min(sigma(qi)[-1] for qi in q.T[::5]) > 0.08
        )
        if ok:
            for key, value in plan.items():
                out[f"plan{k}/{key}"] = value
            k += 1
    return out


def _draw_plan(plant, rng, q0) -> dict:
    """A plan from G's pose at q0 through two poses a little way off, each up to 12 cm and
    0.4 rad from the one before."""
    from pydrake.common.eigen_geometry import AngleAxis
    from pydrake.math import RigidTransform, RotationMatrix

    from manipulation.station.diff_ik import gripper_pose

    X = [gripper_pose(plant, q0)]
    for _ in range(2):
        axis = rng.normal(size=3)
        turn = RotationMatrix(AngleAxis(rng.uniform(0.1, 0.4), axis / np.linalg.norm(axis)))
        X.append(
            RigidTransform(
                turn @ X[-1].rotation(), X[-1].translation() + rng.uniform(-0.12, 0.12, 3)
            )
        )
    t1 = rng.uniform(0.9, 1.3)
    return {
        "q0": q0,
        "times": np.array([0.0, t1, t1 + rng.uniform(0.9, 1.3)]),
        "p": np.column_stack([x.translation() for x in X]),
        "quat": np.column_stack([x.rotation().ToQuaternion().wxyz() for x in X]),
    }


def plan_of(inputs: dict, k: int) -> dict:
    return {key: inputs[f"plan{k}/{key}"] for key in ("q0", "times", "p", "quat")}


def trajectory(plan: dict):
    """The plan's X_WG(t): a cubic through the positions (at rest at both ends), the
    orientations slerped."""
    from pydrake.common.eigen_geometry import Quaternion
    from pydrake.trajectories import PiecewisePolynomial, PiecewisePose, PiecewiseQuaternionSlerp

    times = [float(t) for t in plan["times"]]
    zero = np.zeros((3, 1))
    p = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, plan["p"], zero, zero)
    R = PiecewiseQuaternionSlerp(times, [Quaternion(w) for w in plan["quat"].T])
    return PiecewisePose(p, R)


def sample_times(plan: dict) -> np.ndarray:
    end = float(plan["times"][-1]) + HOLD_AFTER
    return np.arange(0.0, end + 1e-9, SAMPLE_PERIOD)


def track(make_controller, plant, plan: dict, on_error=None) -> np.ndarray:
    """The iiwa's joints (7, samples) along `plan`, `make_controller(plant)` in the tracking
    diagram on the arm alone (RK3 at a fixed step of SAMPLE_PERIOD, so that a controller gone
    wild costs no more steps). A failure stops the run: the samples left are NaN, and
    `on_error(exception)` is told."""
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator

    from manipulation.station.diff_ik import MakeDiffIkTrackingDiagram

    controller = make_controller(plant)
    for direction, name in (
        ("input", "V_WG_desired"),
        ("input", "iiwa_position_measured"),
        ("output", "iiwa_velocity_command"),
    ):
        student_port(controller, direction, name)
    diagram = MakeDiffIkTrackingDiagram(controller, trajectory(plan), plan["q0"], plant=plant)
    simulator = Simulator(diagram)
    integrator = ResetIntegratorFromFlags(simulator, "runge_kutta3", SAMPLE_PERIOD)
    integrator.set_fixed_step_mode(True)
    context = simulator.get_context()
    simulator.Initialize()
    times = sample_times(plan)
    q = np.full((7, times.size), np.nan)
    port = diagram.GetOutputPort("iiwa_position")
    for i, t in enumerate(times):
        try:
            simulator.AdvanceTo(float(t))
            qi = np.array(port.Eval(context), dtype=float).reshape(-1)
        except Exception as e:  # noqa: BLE001 - the student's controller may raise anything
            if on_error is not None:
                on_error(e)
            break
        if qi.shape != (7,) or not np.all(np.isfinite(qi)) or np.max(np.abs(qi)) > 1e3:
            if on_error is not None:
                on_error(
                    ValueError(
                        f"the arm's joints are not finite (or past 1000 rad) at t = {t:.2f} s"
                    )
                )
            break
        q[:, i] = qi
    return q


def poses(plant, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """G's positions (3, N) and orientations (wxyz, 4, N) at the joints q (7, N); NaN where q
    is."""
    from manipulation.station.diff_ik import gripper_pose

    context = plant.CreateDefaultContext()
    p = np.full((3, q.shape[1]), np.nan)
    quat = np.full((4, q.shape[1]), np.nan)
    for i in range(q.shape[1]):
        if np.all(np.isfinite(q[:, i])):
            X = gripper_pose(plant, q[:, i], context)
            p[:, i], quat[:, i] = X.translation(), X.rotation().ToQuaternion().wxyz()
    return p, quat


def plan_poses(plan: dict) -> tuple[np.ndarray, np.ndarray]:
    """The plan's positions and orientations at its samples (held after its end)."""
    traj = trajectory(plan)
    times = np.minimum(sample_times(plan), traj.end_time())
    X = [traj.GetPose(float(t)) for t in times]
    return (
        np.column_stack([x.translation() for x in X]),
        np.column_stack([x.rotation().ToQuaternion().wxyz() for x in X]),
    )


def jacobians(plant, q) -> dict[str, np.ndarray]:
    """J (6 x 7, the iiwa's columns) at q of G in W expressed in W ("G"), and of the mistakes'
    frames: expressed in G, of link 7's origin, of the WSG's grasp frame (trusted side)."""
    from pydrake.multibody.tree import JacobianWrtVariable

    from manipulation.station.diff_ik import gripper_frame, iiwa_velocity_columns

    context = plant.CreateDefaultContext()
    plant.SetPositions(context, plant.GetModelInstanceByName("iiwa"), np.asarray(q, float))
    W, G = plant.world_frame(), gripper_frame(plant)
    columns = iiwa_velocity_columns(plant)

    def J(frame, expressed=W):
        return plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, frame, np.zeros(3), W, expressed
        )[:, columns]

    wsg = plant.GetModelInstanceByName("wsg")
    return {
        "G": J(G),
        "expressed_in_G": J(G, G),
        "link7": J(plant.GetFrameByName("iiwa_link_7")),
        "grasp_frame": J(plant.GetFrameByName("grasp_frame", wsg)),
    }


def mistake_commands(J: dict, V: np.ndarray) -> dict[str, np.ndarray]:
    """The command of a controller with each mistake, at one sample."""
    pinv = np.linalg.pinv
    six = np.zeros(7)
    six[:6] = np.linalg.lstsq(J["G"][:, :6], V, rcond=None)[0]
    return {
        "expressed_in_G": pinv(J["expressed_in_G"]) @ V,
        "swapped": pinv(J["G"]) @ np.concatenate([V[3:], V[:3]]),
        "transpose": J["G"].T @ V,
        "link7": pinv(J["link7"]) @ V,
        "grasp_frame": pinv(J["grasp_frame"]) @ V,
        "square": six,
    }


# --- The exercise -----------------------------------------------------------------------------


class DiffIkExercise(Exercise):
    name = "station/diff_ik"
    title = "A task-space plan tracked through differential IK: the PseudoInverseController"
    student_object = "PseudoInverseController"
    kind = "system"
    signature = "PseudoInverseController(plant)"
    forbidden = (
        "manipulation.station.diff_ik.PseudoInverseController",
        "pydrake.multibody.inverse_kinematics.DoDifferentialInverseKinematics",
        "pydrake.multibody.inverse_kinematics.DifferentialInverseKinematicsIntegrator",
    )
    input_sets = ("diff_ik",)
    todo = (
        "write PseudoInverseController's __init__ (the gripper frame G, a plant context of your "
        "own, the input ports V_WG_desired and iiwa_position_measured, the output port "
        "iiwa_velocity_command) and CalcOutput (G's Jacobian at the measured joints, its "
        "pseudo-inverse times V_WG_desired)"
    )
    checks = (
        CheckSpec(
            "ports",
            1.0,
            "inputs V_WG_desired (6), iiwa_position_measured (7); output iiwa_velocity_command (7)",
        ),
        CheckSpec(
            "achieves",
            3.0,
            "at seeded joints and desired velocities, the command achieves V: J_G v = V",
        ),
        CheckSpec(
            "minimum_norm",
            1.5,
            "and with the shortest joint velocity (no motion in J_G's null space): v = J_G⁺ V",
        ),
        CheckSpec(
            "singular",
            1.0,
            "at singular poses (the elbow straight), a finite command: the least-squares, "
            "minimum-norm J_G⁺ V",
        ),
        CheckSpec(
            "tracking",
            3.5,
            "your controller tracking seeded task-space plans X_WG(t): G's position and "
            "orientation error along each",
        ),
    )
    probe_timeout = 20.0
    notebook_timeout = 240.0

    # --- inputs and references -----------------------------------------------------------------
    varies = True
    variant_note = (
        "the joints and desired velocities of the commands, the singular poses and the plans "
        "are drawn per student; how many of each, the gain and the sample times are not"
    )

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return make_problems(self.variant_seed(variant_secret()))

    def make_input_sets(self):
        return {"diff_ik": lambda: make_problems(2052)}

    def reference(self):
        from manipulation.station.diff_ik import PseudoInverseController

        return PseudoInverseController

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        from manipulation.station.diff_ik import MakeArmPlant

        built = {}

        def construct():
            built["plant"] = plant = MakeArmPlant()
            system = student(plant)
            refuse_forbidden_instance(system, report)
            return port_table(system)

        table = report.step(
            "construct", construct, self.probe_timeout, gate_on_not_implemented=True
        )
        if table is None or report.data["gate"]:
            return
        report.info("ports", table)
        plant = built["plant"]
        for scenario in ("commands", "singular"):
            report.step(
                scenario,
                lambda scenario=scenario: self._commands(student, plant, inputs, scenario, report),
                self.probe_timeout,
                gate_on_not_implemented=True,
            )
            if report.data["gate"]:
                return
        for k in range(NUM_PLANS):
            report.step(
                f"plan{k}",
                lambda k=k: self._track(student, plant, inputs, k, report),
                self.probe_timeout,
            )

    def _commands(self, student, plant, inputs, scenario, report):
        system = student(plant)
        V_port = student_port(system, "input", "V_WG_desired")
        q_port = student_port(system, "input", "iiwa_position_measured")
        out_port = student_port(system, "output", "iiwa_velocity_command")
        context = system.CreateDefaultContext()
        qs, Vs = inputs[f"{scenario}/q"], inputs[f"{scenario}/V"]
        commands = np.full((len(qs), 7), np.nan)
        error = ""
        for i, (q, V) in enumerate(zip(qs, Vs)):
            try:
                V_port.FixValue(context, np.asarray(V, dtype=float))
                q_port.FixValue(context, np.asarray(q, dtype=float))
                v = np.array(out_port.Eval(context), dtype=float).reshape(-1)
                if v.shape != (7,):
                    raise ValueError(f"'iiwa_velocity_command' has {v.size} values, not 7")
                commands[i] = v
            except NotImplementedError:
                raise
            except Exception as e:  # noqa: BLE001 - the student's code may raise anything
                error = error or f"at sample {i + 1}: " + _describe(e)
        if error:
            report.info(f"{scenario}_error", error)
        report.save(scenario, {"command": commands})

    def _track(self, student, plant, inputs, k, report):
        errors = []
        q = track(student, plant, plan_of(inputs, k), on_error=errors.append)
        if errors:
            report.info(f"plan{k}_error", _describe(errors[0]))
        from manipulation.station.diff_ik import MakeArmPlant

        p, quat = poses(MakeArmPlant(), q)  # a plant of the grader's own for G's pose
        report.save(f"plan{k}", {"q": q, "p": p, "quat": quat})

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        from manipulation.station.diff_ik import MakeArmPlant

        inputs = self.inputs()
        plant = MakeArmPlant()
        refs = {"ports": np.array(json.dumps(outputs.info("ports")))}
        for scenario in ("commands", "singular"):
            refs[f"{scenario}/command"] = outputs.arrays(scenario)["command"]
            Js, models = [], {m: [] for m in MISTAKES}
            for q, V in zip(inputs[f"{scenario}/q"], inputs[f"{scenario}/V"]):
                J = jacobians(plant, q)
                Js.append(J["G"])
                for m, v in mistake_commands(J, V).items():
                    models[m].append(v)
            refs[f"{scenario}/J"] = np.array(Js)
            for m, vs in models.items():
                refs[f"{scenario}/model/{m}"] = np.array(vs)
        for k in range(NUM_PLANS):
            arrays = outputs.arrays(f"plan{k}")
            p_plan, quat_plan = plan_poses(plan_of(inputs, k))
            refs[f"plan{k}/p_plan"], refs[f"plan{k}/quat_plan"] = p_plan, quat_plan
            e_p, e_R = pose_errors(arrays["p"], arrays["quat"], p_plan, quat_plan)
            refs[f"plan{k}/errors"] = np.array([np.max(e_p), np.max(e_R)])
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results = [self._grade_ports(outputs, refs)]
        loaded = {s: self._load_commands(outputs, s, inputs) for s in ("commands", "singular")}
        results += self._grade_commands(loaded["commands"], refs, inputs, outputs)
        results.append(self._grade_singular(loaded["singular"], loaded["commands"][0], refs))
        results.append(self._grade_tracking(outputs, refs, inputs, loaded["commands"]))
        return results

    def _grade_ports(self, outputs, refs):
        step = outputs.step("construct")
        if step["status"] != "ok":
            return self.result("ports", 0.0, f"constructing your System failed: {step['error']}")
        fraction, problems = compare_ports(outputs.info("ports"), json.loads(str(refs["ports"])))
        return self.result(
            "ports", fraction, "; ".join(problems) if problems else "all ports as the reference's"
        )

    def _load_commands(self, outputs, scenario, inputs):
        """(commands (N, 7) or None, a note on what failed)."""
        n = len(inputs[f"{scenario}/q"])
        step = outputs.step(scenario)
        if step["status"] == "missing" and outputs.step("construct")["status"] != "ok":
            return None, (
                f"the {scenario} scenario did not run, because constructing your System "
                f"failed: {outputs.step('construct')['error']}"
            )
        if step["status"] != "ok":
            what = "ran out of time" if step["status"] == "timeout" else "failed"
            return None, f"the {scenario} scenario {what}: {step['error']}" + _hint(step["error"])
        try:
            v = outputs.arrays(scenario).get("command")
        except OutputError as e:
            return None, f"the {scenario} scenario's output: {e}"
        if v is None or v.shape != (n, 7):
            return None, f"the {scenario} scenario's output has shape {getattr(v, 'shape', None)}"
        note = str(outputs.info(f"{scenario}_error", "") or "")
        return v.astype(float), (f"your System raised {note[:600]}" + _hint(note)) if note else ""

    def _grade_commands(self, loaded, refs, inputs, outputs):
        v, note = loaded
        if v is None:
            return [
                self.result("achieves", 0.0, f"Not graded: {note}"),
                self.result("minimum_norm", 0.0, f"Not graded: {note}"),
            ]
        J, V = refs["commands/J"], inputs["commands/V"].astype(float)
        v_ref = refs["commands/command"]
        with np.errstate(invalid="ignore", over="ignore"):
            achieved = np.einsum("nij,nj->ni", J, np.nan_to_num(v, nan=0.0, posinf=0, neginf=0))
            r = np.linalg.norm(achieved - V, axis=1) / np.linalg.norm(V, axis=1)
            n = np.linalg.norm(v - v_ref, axis=1) / np.linalg.norm(v_ref, axis=1)
        finite = np.all(np.isfinite(v), axis=1)
        r = np.where(finite & np.isfinite(r), r, np.inf)
        n = np.where(finite & np.isfinite(n), n, np.inf)
        credit_a = _credit(r)
        credit_n = np.where(r <= ACHIEVE_TOL, _credit(n), 0.0)
        total = len(V)
        results = []
        lines = [
            f"{np.sum(r <= ACHIEVE_TOL)} of {total} commands achieve V (|J v - V| within "
            f"{ACHIEVE_TOL:g} |V|; within {HALF_TOL:g} |V| counts 1/2)"
        ]
        if note:
            lines.append(note)
        bad = r > ACHIEVE_TOL
        if bad.any():
            i = int(np.argmax(r))
            lines.append(
                f"the worst, at sample {i + 1}: J v - V = {_fmt(achieved[i] - V[i])} for "
                f"V = {_fmt(V[i])} ([w; v], rad/s and m/s)"
                if np.isfinite(r[i])
                else f"at sample {i + 1} your command is not a finite 7-vector"
            )
            lines += _likely(v, bad, refs, "commands", CHECK_MODELS["achieves"])
        results.append(self.result("achieves", float(np.mean(credit_a)), "\n".join(lines)))
        lines = [
            f"{np.sum(credit_n >= 1)} of {total} commands achieve V with the shortest joint "
            f"velocity (v within {ACHIEVE_TOL:g} |v| of J⁺ V; scored only where your command "
            "achieves V)"
        ]
        extra = (r <= ACHIEVE_TOL) & (n > ACHIEVE_TOL)
        if extra.any():
            i = int(np.argmax(np.where(extra, n, -1)))
            lines.append(
                f"at sample {i + 1} your command achieves V, but |v| = "
                f"{np.linalg.norm(v[i]):.4f} rad/s where the shortest has "
                f"{np.linalg.norm(v_ref[i]):.4f}: it also moves in J's null space"
            )
            found = _likely(v, extra, refs, "commands", CHECK_MODELS["minimum_norm"])
            lines += found or [
                "Likely mistake: your command adds motion that does not move G (a posture term, "
                "or a solve with some joints held); v = np.linalg.pinv(J) @ V has none"
            ]
        results.append(self.result("minimum_norm", float(np.mean(credit_n)), "\n".join(lines)))
        return results

    def _grade_singular(self, loaded, regular, refs):
        """`regular`: the commands at the regular poses (None if they failed), to tell a
        command that blows up only where J loses rank."""
        v, note = loaded
        if v is None:
            return self.result("singular", 0.0, f"Not graded: {note}")
        v_ref = refs["singular/command"]
        finite = np.all(np.isfinite(v), axis=1)
        with np.errstate(invalid="ignore", over="ignore"):
            size = np.where(finite, np.linalg.norm(np.nan_to_num(v), axis=1), np.inf)
            n = np.linalg.norm(v - v_ref, axis=1) / np.linalg.norm(v_ref, axis=1)
        n = np.where(finite & np.isfinite(n), n, np.inf)
        right = n <= ACHIEVE_TOL
        bounded = size <= BLOWN_UP
        credit = np.where(right, 1.0, np.where(bounded, 0.5, 0.0))
        lines = [
            f"{np.sum(right)} of {len(v)} commands at singular poses (q4 = 0, the elbow "
            "straight) are the least-squares, minimum-norm J⁺ V; a finite, bounded other "
            "command counts 1/2"
        ]
        if note:
            lines.append(note)
        if not bounded.all():
            i = int(np.argmax(~bounded))
            what = f"|v| = {size[i]:.3g} rad/s" if np.isfinite(size[i]) else "no finite command"
            lines.append(
                f"at singular pose {i + 1}: {what}, where J⁺ V has "
                f"{np.linalg.norm(v_ref[i]):.3f} rad/s"
            )
            sane = regular is not None and np.mean(
                np.all(np.isfinite(regular), axis=1)
                & (np.linalg.norm(np.nan_to_num(regular), axis=1) <= BLOWN_UP)
            )
            if sane and sane >= 0.8:
                lines.append(
                    "Likely mistake: your controller inverts a matrix that is singular here "
                    "(J J^T, or J's square part), which blows up where J loses rank; "
                    "np.linalg.pinv(J) drops the vanishing singular values and gives the "
                    "least-squares, minimum-norm command"
                )
        elif not right.all():
            lines += _likely(v, ~right, refs, "singular", CHECK_MODELS["singular"])
            if len(lines) == 1 or not lines[-1].startswith("Likely"):
                lines.append(
                    "your commands are bounded but not J⁺ V: a damped or regularised inverse, "
                    "or a pseudo-inverse cut at too large a singular value, gives another"
                )
        return self.result("singular", float(np.mean(credit)), "\n".join(lines))

    def _grade_tracking(self, outputs, refs, inputs, commands):
        fractions, lines = [], []
        for k in range(NUM_PLANS):
            step = outputs.step(f"plan{k}")
            if step["status"] != "ok":
                what = "ran out of time" if step["status"] == "timeout" else "failed"
                fractions.append(0.0)
                lines.append(f"plan {k + 1}: the run {what}: {step['error']}")
                continue
            try:
                arrays = outputs.arrays(f"plan{k}")
            except OutputError as e:
                fractions.append(0.0)
                lines.append(f"plan {k + 1}: {e}")
                continue
            p_plan, quat_plan = refs[f"plan{k}/p_plan"], refs[f"plan{k}/quat_plan"]
            p, quat = arrays.get("p"), arrays.get("quat")
            if (
                p is None
                or quat is None
                or p.shape != p_plan.shape
                or quat.shape != quat_plan.shape
            ):
                fractions.append(0.0)
                lines.append(f"plan {k + 1}: the run's output is malformed")
                continue
            e_p, e_R = pose_errors(p.astype(float), quat.astype(float), p_plan, quat_plan)
            ref_p, ref_R = refs[f"plan{k}/errors"]
            worst_p, worst_R = float(np.max(e_p)), float(np.max(e_R))
            f_p = _ramp(worst_p - ref_p, *POSITION_ERROR)
            f_R = _ramp(worst_R - ref_R, *ROTATION_ERROR)
            fractions.append(0.5 * (f_p + f_R))
            duration = float(inputs[f"plan{k}/times"][-1])
            if f_p >= 1 and f_R >= 1:
                lines.append(
                    f"plan {k + 1} ({duration:.1f} s): G within {1000 * POSITION_ERROR[0]:g} mm "
                    f"and {ROTATION_ERROR[0]:g} rad of the plan throughout"
                )
                continue
            error = outputs.info(f"plan{k}_error", "")
            if error:
                lines.append(
                    f"plan {k + 1} ({duration:.1f} s): the run stopped: {str(error)[:400]}"
                )
                continue
            line = (
                f"plan {k + 1} ({duration:.1f} s): G at most {_mm(worst_p)} and "
                f"{_rad(worst_R)} off the plan"
            )
            if np.isfinite(worst_p) and worst_p > POSITION_ERROR[0]:
                t = int(np.argmax(e_p)) * SAMPLE_PERIOD
                line += f"; the position's worst at t = {t:.2f} s"
            lines.append(line)
        fraction = float(np.mean(fractions))
        head = (
            f"full credit within {1000 * POSITION_ERROR[0]:g} mm and {ROTATION_ERROR[0]:g} rad "
            f"of the plan along each, none past {1000 * POSITION_ERROR[1]:g} mm and "
            f"{ROTATION_ERROR[1]:g} rad (position and orientation half each)"
        )
        text = "\n".join(lines + [head])
        if fraction < 1.0:
            v, _ = commands
            if v is not None:
                bad = np.ones(len(v), dtype=bool)
                found = _likely(v, bad, refs, "commands", CHECK_MODELS["achieves"])
                if found:
                    text += "\n" + found[0] + " (so G drifts off the plan)"
        return self.result("tracking", fraction, text)


# --- Helpers ----------------------------------------------------------------------------------


def pose_errors(p, quat, p_plan, quat_plan) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: |p - p_plan| (m) and the angle between the orientations (rad); inf where
    not finite."""
    with np.errstate(invalid="ignore"):
        e_p = np.linalg.norm(p - p_plan, axis=0)
        n = np.linalg.norm(quat, axis=0)
        dot = np.abs(np.sum(quat * quat_plan, axis=0)) / np.where(n > 0, n, np.nan)
        e_R = 2 * np.arccos(np.clip(dot, 0.0, 1.0))
    return (
        np.where(np.isfinite(e_p), e_p, np.inf),
        np.where(np.isfinite(e_R), e_R, np.inf),
    )


def _hint(error: str) -> str:
    """What to do about the errors a first attempt commonly raises."""
    if "SetPositions" in error and "num_positions" in error:
        return (
            "\n(the plant has the WSG's two finger joints too, nine positions in all: set the "
            "iiwa's seven, plant.SetPositions(context, plant.GetModelInstanceByName('iiwa'), q))"
        )
    if "size 9 does not match" in error:
        return (
            "\n(the Jacobian has a column per velocity of the plant, nine with the WSG's "
            "fingers: keep the iiwa's seven, J[:, :7] on this plant)"
        )
    return ""


def _credit(e: np.ndarray) -> np.ndarray:
    return np.where(e <= ACHIEVE_TOL, 1.0, np.where(e <= HALF_TOL, 0.5, 0.0))


def _ramp(e: float, full: float, zero: float) -> float:
    if not np.isfinite(e):
        return 0.0
    return float(np.clip((zero - e) / (zero - full), 0.0, 1.0))


def _likely(v, mask, refs, scenario, models) -> list[str]:
    """["Likely mistake: ..."] when one model explains 80 % of the masked samples, else []."""
    if not mask.any():
        return []
    fits = {}
    for m in models:
        model = refs[f"{scenario}/model/{m}"]
        with np.errstate(invalid="ignore"):
            d = np.linalg.norm(v[mask] - model[mask], axis=1)
            scale = np.linalg.norm(model[mask], axis=1) + 1e-9
            fits[m] = float(np.mean(np.where(np.isfinite(d), d / scale <= MODEL_TOL, False)))
    best = max(fits, key=fits.get)
    return [f"Likely mistake: {MISTAKES[best]}."] if fits[best] >= 0.8 else []


def _fmt(x) -> str:
    return "[" + ", ".join(f"{float(a):.3g}" for a in x) + "]"


def _mm(e: float) -> str:
    return f"{1000 * e:.1f} mm" if np.isfinite(e) else "an unbounded distance (NaN)"


def _rad(e: float) -> str:
    return f"{e:.3f} rad" if np.isfinite(e) else "an unbounded angle"


def _describe(e: BaseException) -> str:
    from autograder.exercise import describe_exception

    return describe_exception(e)


EXERCISE = DiffIkExercise()
