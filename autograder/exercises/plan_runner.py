"""Exercise planning/plan_runner: write a joint-space RobotPlanRunner.

The student writes a LeafSystem `RobotPlanRunner(plant, control_period=0.005)` with the
plan_runner ports of the contract table (`manipulation.integration.modules.MODULE_PORTS`):
inputs `plan_data` (PlanData), `iiwa_position_measured`, `iiwa_velocity_estimated`,
`iiwa_torque_external` (7 each); outputs `iiwa_position_command` and `iiwa_torque_command`
(7 each). It follows joint-space plans: a plan's time starts when the plan arrives (the update
that first reads its plan_id), the command is q(t - t_start), the last position is held after
the plan's end, a new plan replaces the running one at once, and before any plan the runner
holds the position measured at the start. It is graded against the course's
`manipulation.planning.plan_runner.RobotPlanRunner` (which the student's may not use).

Scenarios (the plans are stored inputs, `autograder/inputs/plan_runner.npz`: knot times and
positions only; the probe rebuilds each PlanData):
- `single`: the runner alone (a constant measured position q_m, zero velocity and torque), one
  cubic plan from q_m arriving at t = 0.5 s; the command sampled every 10 ms, half-way between
  the control updates, to 3.5 s;
- `sequence`: the runner alone, a linear plan at 0.3 s, replaced at 1.2 s (while it runs) by a
  cubic plan, and a third plan at 3.0 s, after the second has ended; sampled to 4.5 s;
- `closed_loop`: the runner between the simulated station's arm ports (cabinet, no cameras, no
  objects), one cubic plan at 0.3 s; the measured joints sampled to 3 s and compared with the
  reference runner's run.

Each sample of the runner alone is in a phase (before any plan, running plan k, holding after
plan k), and each check grades one kind of phase: a command within 0.01 rad of the reference's
(on every joint) counts 1, within 0.05 rad 1/2. A wrong command is matched against models of
the common mistakes (the plan at absolute time, the measured position after the end, zeros
before any plan, ...) to say which one it is.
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

CONTROL_PERIOD = 0.005
TOL = 0.01  # rad, on every joint, for full credit of a sample
HALF_TOL = 0.05  # rad, for half credit
# The plans of each scenario, in the order they arrive, and where the samples are.
PLANS = {"single": 1, "sequence": 3, "closed_loop": 1}
SAMPLES = {
    "single": np.arange(0.0025, 3.5, 0.01),
    "sequence": np.arange(0.0025, 4.5, 0.01),
    "closed_loop": np.arange(0.0025, 3.0, 0.01),
}
ISOLATED = ("single", "sequence")
# Closed loop: full credit within these of the reference run (rad), none at ten times them.
CLOSED_LOOP_MAX_TOL = 0.02
CLOSED_LOOP_FINAL_TOL = 0.01

MISTAKES = {
    "absolute_time": (
        "your command is the plan at the simulation time t; a plan's own time "
        "starts when it arrives: command q(t - t_start), t_start being the time "
        "of the update that first read the plan (PlanData's time starts at 0)"
    ),
    "measured_after_end": (
        "after the plan's end your runner goes back to the measured "
        "position; hold the plan's last position, plan.q(plan.duration())"
    ),
    "first_knot_after_end": (
        "after the plan's end your runner goes back to the plan's first "
        "knot; hold its last position, plan.q(plan.duration())"
    ),
    "zeros_before": (
        "before any plan your command is zero (the arm would swing to q = 0); "
        "hold the position measured at the start (latch iiwa_position_measured "
        "in an initialization event)"
    ),
    "default_before": (
        "before any plan your command is the plant's default configuration, "
        "not where the arm is; hold the position measured at the start (latch "
        "iiwa_position_measured in an initialization event)"
    ),
    "deferred": (
        "a plan that arrived while another ran waited for it to end; a new plan (a "
        "new plan_id) replaces the running one at once"
    ),
}
# Which models can explain the wrong samples of each check.
CHECK_MODELS = {
    "before_plan": ("zeros_before", "default_before"),
    "follows": ("absolute_time",),
    "holds_last": ("measured_after_end", "first_knot_after_end"),
    "new_plans": ("absolute_time", "deferred"),
}


# --- Inputs ---------------------------------------------------------------------------------


def _make_plans(seed: int = 2020) -> dict:
    """The plans drawn with `seed` (knot times and positions), the arrival times and the
    measured position of the runner-alone scenarios (the stored set's seed is public; a
    student's variant's is secret)."""
    from manipulation.station import DEFAULT_IIWA_POSITION

    rng = np.random.default_rng(seed)
    q0 = np.array(DEFAULT_IIWA_POSITION["cabinet"], dtype=float)
    lower = np.array([-2.96706, -2.0944, -2.96706, -2.0944, -2.96706, -2.0944, -3.05433]) + 0.1
    upper = -lower
    out = {}

    def knots(start, n, spread):
        qs = [start] + [
            np.clip(start + rng.uniform(-spread, spread, 7), lower, upper) for _ in range(n - 1)
        ]
        return np.array(qs)

    q_m = np.round(q0 + rng.uniform(-0.15, 0.15, 7), 6)
    out["q_measured"] = q_m

    def put(scenario, k, arrival, times, q, cubic):
        out[f"{scenario}/plan{k}/arrival"] = np.array(float(arrival))
        out[f"{scenario}/plan{k}/times"] = np.asarray(times, dtype=float)
        out[f"{scenario}/plan{k}/knots"] = np.asarray(q, dtype=float)
        out[f"{scenario}/plan{k}/cubic"] = np.array(int(cubic))

    put("single", 0, 0.5, [0.0, 1.0, 2.0], knots(q_m, 3, 0.35), True)
    b = knots(q_m, 2, 0.3)
    put("sequence", 0, 0.3, [0.0, 1.5], b, False)
    # The second plan arrives 0.9 s into the first and starts where the first is then.
    c_start = b[0] + (b[1] - b[0]) * 0.9 / 1.5
    c = knots(c_start, 3, 0.25)
    put("sequence", 1, 1.2, [0.0, 0.5, 1.0], c, True)
    put("sequence", 2, 3.0, [0.0, 1.0], knots(c[-1], 2, 0.3), True)
    put("closed_loop", 0, 0.3, [0.0, 1.0, 2.0], knots(q0, 3, 0.3), True)
    return out


def make_plan(inputs: dict, scenario: str, k: int):
    """PlanData k of `scenario`, rebuilt from the stored knots (kernel side)."""
    from manipulation.planning import MakeJointSpacePlan

    return MakeJointSpacePlan(
        inputs[f"{scenario}/plan{k}/knots"],
        inputs[f"{scenario}/plan{k}/times"],
        "cubic" if int(inputs[f"{scenario}/plan{k}/cubic"]) else "linear",
    )


def schedule(inputs: dict, scenario: str) -> list[tuple[float, float]]:
    """[(arrival, duration)] of the scenario's plans (s)."""
    out = []
    for k in range(PLANS[scenario]):
        times = inputs[f"{scenario}/plan{k}/times"]
        out.append((float(inputs[f"{scenario}/plan{k}/arrival"]), float(times[-1] - times[0])))
    return out


def phases(inputs: dict, scenario: str) -> tuple[np.ndarray, np.ndarray]:
    """(phase, plan) per sample: phase 0 before any plan, 1 running, 2 holding after the end;
    plan the index of the plan in effect (-1 before any)."""
    t = SAMPLES[scenario]
    phase = np.zeros(t.size, dtype=int)
    plan = np.full(t.size, -1, dtype=int)
    for k, (arrival, duration) in enumerate(schedule(inputs, scenario)):
        on = t >= arrival
        plan[on] = k
        phase[on] = np.where(t[on] <= arrival + duration, 1, 2)
    return phase, plan


def _plan_source(plans):
    """A LeafSystem that outputs on `plan_data` the last of `plans` [(time, PlanData)] whose
    time has come, PlanData.NoPlan() before the first."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import LeafSystem

    from manipulation.planning import PlanData

    class PlanSchedule(LeafSystem):
        def __init__(self):
            super().__init__()
            self._none = PlanData.NoPlan()
            self.DeclareAbstractOutputPort(
                "plan_data",
                lambda: AbstractValue.Make(PlanData.NoPlan()),
                self._calc,
                prerequisites_of_calc={self.time_ticket()},
            )

        def _calc(self, context, output):
            plan = self._none
            for t, p in plans:
                if context.get_time() >= t - 1e-9:
                    plan = p
            output.set_value(plan)

    return PlanSchedule()


class PlanRunnerExercise(Exercise):
    name = "planning/plan_runner"
    title = "Following joint-space plans: the RobotPlanRunner"
    student_object = "RobotPlanRunner"
    kind = "system"
    signature = "RobotPlanRunner(plant, control_period=0.005)"
    forbidden = ("manipulation.planning.plan_runner.RobotPlanRunner",)
    input_sets = ("plan_runner",)
    todo = (
        "write RobotPlanRunner's __init__ (declare the input ports plan_data, "
        "iiwa_position_measured, iiwa_velocity_estimated and iiwa_torque_external, the "
        "output ports iiwa_position_command and iiwa_torque_command, its state and its "
        "periodic update) and the methods that latch the measured position and follow "
        "the plan"
    )
    checks = (
        CheckSpec(
            "ports",
            1.0,
            "inputs plan_data (PlanData), iiwa_position_measured, "
            "iiwa_velocity_estimated, iiwa_torque_external (7 each); outputs "
            "iiwa_position_command, iiwa_torque_command (7 each)",
        ),
        CheckSpec(
            "before_plan",
            1.0,
            "before any plan, the command holds the position measured at the start",
        ),
        CheckSpec(
            "follows",
            2.5,
            "the command follows a plan from the moment it arrives: "
            "q(t - t_start), within 0.01 rad",
        ),
        CheckSpec("holds_last", 1.5, "after a plan's end, the command holds its last position"),
        CheckSpec(
            "new_plans",
            1.5,
            "a new plan replaces the running one at once, and a later "
            "plan starts from its own arrival",
        ),
        CheckSpec(
            "closed_loop",
            2.5,
            "your runner driving the simulated station's arm along a "
            "plan: the measured joints against the reference run's",
        ),
    )
    probe_timeout = 60.0

    # --- inputs and references -----------------------------------------------------------------
    varies = True
    variant_note = "every scenario's plans and the measured position are drawn per student"

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return _make_plans(self.variant_seed(variant_secret()))

    def make_input_sets(self):
        return {"plan_runner": _make_plans}

    def reference(self):
        from manipulation.planning.plan_runner import RobotPlanRunner

        return RobotPlanRunner

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        from manipulation.station import LoadScenario, MakeManipulationStation

        def station():
            return MakeManipulationStation(
                LoadScenario(data={"setup": "cabinet", "cameras": [], "manipulands": []})
            )

        built = {}

        def construct():
            built["station"] = station()
            system = student(built["station"].plant(), control_period=CONTROL_PERIOD)
            refuse_forbidden_instance(system, report)
            return port_table(system)

        table = report.step(
            "construct", construct, self.probe_timeout, gate_on_not_implemented=True
        )
        if table is None or report.data["gate"]:
            return
        report.info("ports", table)
        plant = built["station"].plant()
        for scenario in ISOLATED:
            report.step(
                scenario,
                lambda scenario=scenario: self._alone(student, plant, inputs, scenario, report),
                self.probe_timeout,
                gate_on_not_implemented=True,
            )
            if report.data["gate"]:
                return
        report.step(
            "closed_loop",
            lambda: self._closed_loop(student, station(), inputs, report),
            self.probe_timeout,
        )

    def _alone(self, student, plant, inputs, scenario, report):
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantVectorSource

        builder = DiagramBuilder()
        runner = builder.AddNamedSystem(
            "plan_runner", student(plant, control_period=CONTROL_PERIOD)
        )
        plans = [
            (arrival, make_plan(inputs, scenario, k))
            for k, (arrival, _) in enumerate(schedule(inputs, scenario))
        ]
        source = builder.AddNamedSystem("plans", _plan_source(plans))
        builder.Connect(source.get_output_port(), student_port(runner, "input", "plan_data"))
        for name, value in (
            ("iiwa_position_measured", inputs["q_measured"]),
            ("iiwa_velocity_estimated", np.zeros(7)),
            ("iiwa_torque_external", np.zeros(7)),
        ):
            if runner.HasInputPort(name):
                constant = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
                builder.Connect(constant.get_output_port(), runner.GetInputPort(name))
        command = student_port(runner, "output", "iiwa_position_command")
        torque = (
            runner.GetOutputPort("iiwa_torque_command")
            if runner.HasOutputPort("iiwa_torque_command")
            else None
        )
        builder.ExportOutput(command, "command")
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_context()
        runner_context = runner.GetMyContextFromRoot(context)
        simulator.Initialize()
        q, tau = [], []
        for t in SAMPLES[scenario]:
            simulator.AdvanceTo(float(t))
            q.append(
                _vector(diagram.GetOutputPort("command").Eval(context), "iiwa_position_command")
            )
            if torque is not None:
                tau.append(_vector(torque.Eval(runner_context), "iiwa_torque_command"))
        arrays = {"command": np.array(q, dtype=float).T}
        if tau:
            arrays["torque"] = np.array(tau, dtype=float).T
        report.save(scenario, arrays)

    def _closed_loop(self, student, station, inputs, report):
        from pydrake.systems.analysis import Simulator
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantVectorSource

        builder = DiagramBuilder()
        builder.AddNamedSystem("station", station)
        runner = builder.AddNamedSystem(
            "plan_runner", student(station.plant(), control_period=CONTROL_PERIOD)
        )
        plans = [
            (arrival, make_plan(inputs, "closed_loop", k))
            for k, (arrival, _) in enumerate(schedule(inputs, "closed_loop"))
        ]
        source = builder.AddNamedSystem("plans", _plan_source(plans))
        builder.Connect(source.get_output_port(), student_port(runner, "input", "plan_data"))
        for name in ("iiwa_position_measured", "iiwa_velocity_estimated", "iiwa_torque_external"):
            if runner.HasInputPort(name):
                builder.Connect(station.GetOutputPort(name), runner.GetInputPort(name))
        builder.Connect(
            student_port(runner, "output", "iiwa_position_command"),
            station.GetInputPort("iiwa_position"),
        )
        if runner.HasOutputPort("iiwa_torque_command"):
            torque = runner.GetOutputPort("iiwa_torque_command")
        else:
            torque = builder.AddSystem(ConstantVectorSource(np.zeros(7))).get_output_port()
        builder.Connect(torque, station.GetInputPort("iiwa_feedforward_torque"))
        for name, value in (("wsg_position", [0.1]), ("wsg_force_limit", [40.0])):
            constant = builder.AddSystem(ConstantVectorSource(value))
            builder.Connect(constant.get_output_port(), station.GetInputPort(name))
        diagram = builder.Build()
        simulator = Simulator(diagram)
        station_context = station.GetMyContextFromRoot(simulator.get_context())
        simulator.Initialize()
        q, cmd = [], []
        for t in SAMPLES["closed_loop"]:
            simulator.AdvanceTo(float(t))
            q.append(
                np.array(
                    station.GetOutputPort("iiwa_position_measured").Eval(station_context),
                    dtype=float,
                )
            )
            cmd.append(
                np.array(
                    station.GetOutputPort("iiwa_position_commanded").Eval(station_context),
                    dtype=float,
                )
            )
        report.save("closed_loop", {"measured": np.array(q).T, "command": np.array(cmd).T})

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        from manipulation.integration.modules import MODULE_PORTS

        inputs = self.inputs()
        spec = MODULE_PORTS["plan_runner"]
        names = set(spec.inputs) | set(spec.outputs)
        ports = [row for row in outputs.info("ports") if row["name"] in names]
        refs = {"ports": np.array(json.dumps(ports))}
        for scenario in ISOLATED:
            refs[f"{scenario}/command"] = outputs.arrays(scenario)["command"]
            for model, q in mistake_models(inputs, scenario).items():
                refs[f"{scenario}/model/{model}"] = q
        refs["closed_loop/measured"] = outputs.arrays("closed_loop")["measured"]
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results = [self._grade_ports(outputs, refs)]
        commands, errors = {}, {}
        for scenario in ISOLATED:
            commands[scenario], errors[scenario] = self._load(outputs, scenario, "command")
        for check in ("before_plan", "follows", "holds_last", "new_plans"):
            results.append(self._grade_phase(check, commands, errors, refs, inputs))
        results.append(self._grade_closed_loop(outputs, refs))
        return results

    def _load(self, outputs, scenario, key):
        step = outputs.step(scenario)
        if step["status"] == "missing" and outputs.step("construct")["status"] != "ok":
            return None, (
                f"the {scenario} scenario did not run, because constructing your "
                f"System failed: {outputs.step('construct')['error']}"
            )
        if step["status"] != "ok":
            what = "ran out of time" if step["status"] == "timeout" else "failed"
            return None, f"the {scenario} scenario {what}: {step['error']}"
        try:
            q = outputs.arrays(scenario).get(key)
        except OutputError as e:
            return None, f"the {scenario} scenario's output: {e}"
        n = SAMPLES[scenario].size
        if q is None or q.shape != (7, n):
            return None, (
                f"the {scenario} scenario's output has shape "
                f"{None if q is None else q.shape}, not (7, {n})"
            )
        return q.astype(float), ""

    def _grade_ports(self, outputs, refs):
        step = outputs.step("construct")
        if step["status"] != "ok":
            return self.result("ports", 0.0, f"constructing your System failed: {step['error']}")
        fraction, problems = compare_ports(outputs.info("ports"), json.loads(str(refs["ports"])))
        return self.result(
            "ports",
            fraction,
            "; ".join(problems) if problems else "all ports as the contract table's plan_runner",
        )

    def _grade_phase(self, check, commands, errors, refs, inputs):
        """The samples of the phases `check` grades, in both runner-alone scenarios."""
        credits, notes, worst, wrong_fits = [], [], None, {}
        for scenario in ISOLATED:
            phase, plan = phases(inputs, scenario)
            if check == "before_plan":
                mask = phase == 0
            elif check == "holds_last":
                mask = phase == 2
            elif check == "follows":
                mask = (phase == 1) & (plan == 0)
            else:
                mask = (phase == 1) & (plan > 0)
            if not mask.any():
                continue
            if commands[scenario] is None:
                credits.append(np.zeros(mask.sum()))
                notes.append(f"Not graded: {errors[scenario]}")
                continue
            mine = commands[scenario][:, mask]
            ref = refs[f"{scenario}/command"][:, mask]
            with np.errstate(invalid="ignore"):
                e = np.max(np.abs(mine - ref), axis=0)
            e = np.where(np.isfinite(e), e, np.inf)
            credits.append(np.where(e <= TOL, 1.0, np.where(e <= HALF_TOL, 0.5, 0.0)))
            bad = e > TOL
            if bad.any():
                t = SAMPLES[scenario][mask]
                k = int(np.argmax(e))
                if worst is None or e[k] > worst[0]:
                    worst = (e[k], scenario, t[k], int(plan[mask][k]), mine[:, k], ref[:, k])
                for model in CHECK_MODELS[check]:
                    m = refs[f"{scenario}/model/{model}"][:, mask][:, bad]
                    with np.errstate(invalid="ignore"):
                        fits = np.max(np.abs(mine[:, bad] - m), axis=0) <= TOL
                    wrong_fits.setdefault(model, []).append(fits)
        if not credits:
            return self.result(check, 0.0, "not graded")
        credit = np.concatenate(credits)
        fraction = float(np.mean(credit))
        if fraction >= 1.0 and worst is None:
            return self.result(check, 1.0, f"every sample within {TOL:g} rad of the reference")
        lines = [
            f"{100 * fraction:.1f} % credit over {credit.size} samples (a command within "
            f"{TOL:g} rad of the reference's on every joint counts 1, within "
            f"{HALF_TOL:g} rad 1/2)"
        ] + notes
        if worst is not None:
            e, scenario, t, k, mine, ref = worst
            what = (
                "before any plan"
                if k < 0
                else f"plan {k + 1} of the {scenario} scenario arrived at "
                f"{schedule(inputs, scenario)[k][0]:.2f} s and lasts "
                f"{schedule(inputs, scenario)[k][1]:.2f} s"
            )
            j = int(np.argmax(np.abs(mine - ref))) if np.all(np.isfinite(mine)) else 0
            lines.append(
                f"the largest difference: at t = {t:.4f} s of the {scenario} scenario "
                f"({what}), joint {j + 1} is commanded {mine[j]:.4f} rad, the "
                f"reference {ref[j]:.4f} rad"
            )
        fits = {m: float(np.mean(np.concatenate(f))) for m, f in wrong_fits.items()}
        if fits:
            best = max(fits, key=fits.get)
            if fits[best] >= 0.8:
                lines.append(f"Likely mistake: {MISTAKES[best]}.")
        return self.result(check, fraction, "\n".join(lines))

    def _grade_closed_loop(self, outputs, refs):
        q, problem = self._load(outputs, "closed_loop", "measured")
        if q is None:
            return self.result("closed_loop", 0.0, f"Not graded: {problem}")
        ref = refs["closed_loop/measured"]
        with np.errstate(invalid="ignore"):
            d = np.abs(q - ref)
        d = np.where(np.isfinite(d), d, np.inf)
        e_max = float(np.max(d))
        e_final = float(np.max(d[:, -1]))
        f_max = np.clip((10 * CLOSED_LOOP_MAX_TOL - e_max) / (9 * CLOSED_LOOP_MAX_TOL), 0, 1)
        f_final = np.clip(
            (10 * CLOSED_LOOP_FINAL_TOL - e_final) / (9 * CLOSED_LOOP_FINAL_TOL), 0, 1
        )
        fraction = float(0.5 * f_max + 0.5 * f_final)
        t = SAMPLES["closed_loop"]
        k = int(np.argmax(np.max(d, axis=0)))
        when = f"at t = {t[k]:.2f} s; " if e_max > 0 else ""
        text = (
            f"the measured joints of your run are at most {e_max:.4f} rad from the "
            f"reference run's ({when}full credit within "
            f"{CLOSED_LOOP_MAX_TOL:g} rad), and {e_final:.4f} rad at the end (full credit "
            f"within {CLOSED_LOOP_FINAL_TOL:g} rad)"
        )
        if fraction >= 1.0:
            return self.result(
                "closed_loop", 1.0, "the arm follows the plan as with the reference runner: " + text
            )
        return self.result("closed_loop", fraction, text[0].upper() + text[1:])


def mistake_models(inputs: dict, scenario: str) -> dict[str, np.ndarray]:
    """The command (7, N) at the scenario's samples of a runner with each mistake (kernel or
    trusted side: it rebuilds the plans)."""
    from manipulation.station import DEFAULT_IIWA_POSITION

    t = SAMPLES[scenario]
    plans = [make_plan(inputs, scenario, k) for k in range(PLANS[scenario])]
    sched = schedule(inputs, scenario)
    phase, current = phases(inputs, scenario)
    q_m = inputs["q_measured"].astype(float)
    right = np.empty((7, t.size))
    models = {m: np.empty((7, t.size)) for m in MISTAKES}
    for i, (ti, ph, k) in enumerate(zip(t, phase, current, strict=False)):
        if k < 0:
            right[:, i] = q_m
            for m in models:
                models[m][:, i] = q_m
            models["zeros_before"][:, i] = 0.0
            models["default_before"][:, i] = DEFAULT_IIWA_POSITION["cabinet"]
            continue
        plan, (arrival, _duration) = plans[k], sched[k]
        right[:, i] = plan.q(ti - arrival)
        for m in models:
            models[m][:, i] = right[:, i]
        models["absolute_time"][:, i] = plan.q(ti)
        if ph == 2:
            models["measured_after_end"][:, i] = q_m
            models["first_knot_after_end"][:, i] = plan.q(0.0)
    # A plan arriving while another runs waits for it to end (then starts at once).
    deferred = models["deferred"]
    running, start = None, 0.0
    for i, ti in enumerate(t):
        while True:
            nxt = 0 if running is None else running + 1
            end = None if running is None else start + sched[running][1]
            if nxt < len(sched) and ti >= sched[nxt][0] and (end is None or ti >= end):
                start = sched[nxt][0] if end is None else max(sched[nxt][0], end)
                running = nxt
            else:
                break
        deferred[:, i] = q_m if running is None else plans[running].q(ti - start)
    return models


def _vector(value, name) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (7,):
        raise ValueError(f"'{name}' has {v.size} values, not 7")
    return v


EXERCISE = PlanRunnerExercise()
