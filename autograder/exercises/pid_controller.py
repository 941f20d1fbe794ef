"""Exercise systems/pid_controller: write a PID controller with the chapter's controller ports.

The student writes a LeafSystem `PidController(kp, ki, kd)` (each gain a vector of n) with the
ports of chapter 1's `PdController`: inputs `reference` (q_r, n) and `measured_state` ([q, v],
2n), output `command` (n), and a continuous state z (n), the integral of the position error:
z' = q_r - q, zero in a fresh context, u = kp (q_r - q) + ki z - kd v. It is graded against
Drake's PidController behind the same ports (`manipulation.feedback_loop.MakePidController`),
which the student's may not use, nor derive from or hold Drake's class or the chapter's
`PdController`.

Scenarios (drawn from a seed: the stored set's is public, a student's variant's secret):
- `contexts`: the System built for three joints with seeded gains, in fresh contexts (z = 0)
  and in contexts whose state is a seeded integral, each with a seeded reference and measured
  state: the command and the state's derivative, evaluated;
- `closed_loop`: the System for one joint with seeded gains in the chapter's loop
  (`MakeJointLoop`) with a seeded reference and a constant disturbance torque, which leaves a PD
  an offset of d / kp that the integral removes; simulated twice from fresh contexts (the
  second run must be the first, bit for bit).

The reference-time `reduce` also stores the outputs of models of the common mistakes (a PD, the
integral with the wrong sign, +kd v, the integral of ki e), Drake's controller with other gains,
so that feedback names the one a submission makes.
"""

from __future__ import annotations

import json

import numpy as np

from autograder.exercise import CheckSpec, Exercise, OutputError, compare_ports, port_table
from autograder.probe import refuse_forbidden_instance

JOINTS = 3  # of the System evaluated on contexts
FRESH = 4  # contexts with the state as the System's default (z = 0)
SEEDED = 6  # contexts with a seeded integral
DURATION = 8.0  # s of the closed loop
LOG_PERIOD = 0.01  # s
SAMPLES = int(round(DURATION / LOG_PERIOD)) + 1
TOL = 1e-6  # relative, on a command or a derivative
BOUND = 100.0  # rad, rad/s (and the integral): a loop whose state leaves it has diverged
LOOP_TOL = 1e-3  # rad from the reference run, for full credit (none at ten times it)

# name: (the model's gains from the true ones, its feedback)
MISTAKES = {
    "pd": (
        lambda kp, ki, kd: (kp, 0 * ki, kd),
        "your command has no integral term: it is the chapter's PD law, kp (q_r - q) - kd v, "
        "which the disturbance leaves an offset of d / kp; add ki z, z the continuous state",
    ),
    "integral_sign": (
        lambda kp, ki, kd: (kp, -ki, kd),
        "the integral acts with the wrong sign: z integrates the error q_r - q (z' = q_r - q) "
        "and the command adds + ki z; with one of the two signs turned the integral pushes "
        "the joint away from the reference",
    ),
    "damping_sign": (
        lambda kp, ki, kd: (kp, ki, -kd),
        "your derivative term is + kd v: the error's derivative is d(q_r - q)/dt = -v for a "
        "constant reference, so the damping term is - kd v (on the measured velocity)",
    ),
}
DERIVATIVE_MISTAKES = {
    "negated": "your state's derivative is q - q_r: z integrates the error q_r - q",
    "scaled": (
        "your state's derivative is ki (q_r - q): the state is the integral of the error "
        "itself, z' = q_r - q, and the command multiplies it by ki"
    ),
}


def make_inputs(seed: int) -> dict[str, np.ndarray]:
    """The gains, contexts and loop of `seed`."""
    rng = np.random.default_rng(seed)
    n, k = JOINTS, FRESH + SEEDED
    out = {
        "contexts/kp": rng.uniform(10.0, 40.0, n),
        "contexts/ki": rng.uniform(2.0, 20.0, n),
        "contexts/kd": rng.uniform(1.0, 8.0, n),
        "contexts/reference": rng.uniform(-1.5, 1.5, (k, n)),
        "contexts/state": np.hstack([rng.uniform(-1.5, 1.5, (k, n)), rng.uniform(-2, 2, (k, n))]),
        "contexts/integral": np.vstack([np.zeros((FRESH, n)), rng.uniform(-0.5, 0.5, (SEEDED, n))]),
        # The loop is stable for (b + kd) kp > J ki; here ki is at most a third of that.
        "loop/kp": rng.uniform(20.0, 30.0, 1),
        "loop/ki": rng.uniform(20.0, 30.0, 1),
        "loop/kd": rng.uniform(4.0, 7.0, 1),
        "loop/q_r": rng.uniform(0.5, 1.5, 1) * rng.choice([-1.0, 1.0]),
        "loop/disturbance": rng.uniform(3.0, 6.0, 1) * rng.choice([-1.0, 1.0]),
    }
    return {key: np.round(value, 6) for key, value in out.items()}


def _gains(inputs, scope):
    return tuple(np.asarray(inputs[f"{scope}/{g}"], dtype=float).copy() for g in ("kp", "ki", "kd"))


def _wrapper_evidence(system) -> list[str]:
    """A System that derives from the chapter's PdController (or any class of that name, or
    of Drake's name), or holds another System, is not the student's own PID law."""
    from pydrake.systems.framework import System

    evidence = [
        f"it derives from {k.__name__}"
        for k in type(system).__mro__[1:]
        if k.__name__ in ("PdController", "PidController")
    ]
    values = list(vars(system).values()) if hasattr(system, "__dict__") else []
    for v in list(values):
        if isinstance(v, (list, tuple, set)):
            values += list(v)
        elif isinstance(v, dict):
            values += list(v.values())
    evidence += [
        f"it holds a System ({type(v).__name__}); compute the PID law in your own methods"
        for v in values
        if isinstance(v, System)
    ]
    return sorted(set(evidence))


def simulate_loop(diagram, logger, duration=DURATION, prepare=None) -> np.ndarray:
    """The logged joint state [q, v] (2, samples) of a run of the loop from a fresh context
    (which `prepare(diagram, context)` may set first); a run whose state leaves BOUND stops
    there (an unstable loop would otherwise take ever smaller steps), and its samples after
    are NaN."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import EventStatus

    simulator = Simulator(diagram)
    if prepare is not None:
        prepare(diagram, simulator.get_mutable_context())

    def monitor(context):
        x = context.get_continuous_state_vector().CopyToVector()
        if not np.all(np.abs(x) < BOUND):
            return EventStatus.ReachedTermination(diagram, "the loop diverged")
        return EventStatus.Succeeded()

    simulator.set_monitor(monitor)
    simulator.AdvanceTo(duration)
    x = np.array(logger.FindLog(simulator.get_context()).data(), dtype=float)
    samples = int(round(duration / LOG_PERIOD)) + 1
    out = np.full((2, samples), np.nan)
    out[:, : min(samples, x.shape[1])] = x[:, :samples]
    return out


def _vector(value, size, what) -> np.ndarray:
    v = np.array(value, dtype=float).reshape(-1)
    if v.shape != (size,):
        raise ValueError(f"{what} has {v.size} values, not {size}")
    return v


class PidControllerExercise(Exercise):
    name = "systems/pid_controller"
    title = "A PID controller: the integral as continuous state"
    student_object = "PidController"
    kind = "system"
    signature = "PidController(kp, ki, kd) (each gain a vector of n, one per joint)"
    forbidden = (
        "pydrake.systems.controllers.PidController",
        "manipulation.feedback_loop.MakePidController",
    )
    input_sets = ("pid_controller",)
    varies = True
    variant_note = (
        "the gains, the contexts' references, states and integrals, and the loop's gains, "
        "reference and disturbance are drawn per student; the joint and the durations are the "
        "same for everyone"
    )
    todo = (
        "write PidController's __init__ (the input ports reference and measured_state, the "
        "output port command, a continuous state of n: the integral of the position error), "
        "DoCalcTimeDerivatives and the command"
    )
    checks = (
        CheckSpec(
            "ports",
            1.0,
            "inputs reference (n) and measured_state (2n), output command (n)",
        ),
        CheckSpec(
            "state",
            1.0,
            "one continuous state of n (the integral), zero in a fresh context; no discrete or "
            "abstract state",
        ),
        CheckSpec(
            "command",
            2.5,
            "the command on seeded contexts (reference, measured state, integral): "
            "kp (q_r - q) + ki z - kd v",
        ),
        CheckSpec(
            "derivatives",
            1.5,
            "the state's time derivative on seeded contexts: the position error q_r - q",
        ),
        CheckSpec(
            "closed_loop",
            3.0,
            "the chapter's joint under a constant disturbance torque: the step response and its "
            "steady-state error against the reference run's",
        ),
        CheckSpec(
            "determinism",
            1.0,
            "the loop run again from a fresh context gives the same log, bit for bit",
        ),
    )
    notebook_timeout = 120.0
    probe_timeout = 20.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"pid_controller": lambda: make_inputs(1776)}

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return make_inputs(self.variant_seed(variant_secret()))

    def reference(self):
        from manipulation.feedback_loop import MakePidController

        return MakePidController

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        built = {}

        def construct():
            system = student(*_gains(inputs, "contexts"))
            if getattr(report, "forbidden", None):
                refuse_forbidden_instance(system, report, _wrapper_evidence(system))
            built["system"] = system
            context = system.CreateDefaultContext()
            report.info(
                "state",
                {
                    "continuous": int(context.num_continuous_states()),
                    "discrete": [
                        int(context.get_discrete_state(i).size())
                        for i in range(context.num_discrete_state_groups())
                    ],
                    "abstract": int(context.num_abstract_states()),
                    "initial": [
                        float(x) for x in context.get_continuous_state_vector().CopyToVector()[:12]
                    ],
                },
            )
            return port_table(system)

        table = report.step(
            "construct", construct, self.probe_timeout, gate_on_not_implemented=True
        )
        if table is None or report.data["gate"]:
            return
        report.info("ports", table)
        for group, rows in (("fresh", range(FRESH)), ("seeded", range(FRESH, FRESH + SEEDED))):
            report.step(
                group,
                lambda group=group, rows=rows: self._contexts(
                    built["system"], inputs, rows, group, report
                ),
                self.probe_timeout,
                gate_on_not_implemented=True,
            )
            if report.data["gate"]:
                return
        report.step(
            "closed_loop",
            lambda: self._closed_loop(student, inputs, report),
            self.probe_timeout,
        )

    def _contexts(self, system, inputs, rows, group, report):
        n = JOINTS
        commands, derivatives = [], []
        for k in rows:
            context = system.CreateDefaultContext()
            system.GetInputPort("reference").FixValue(context, inputs["contexts/reference"][k])
            system.GetInputPort("measured_state").FixValue(context, inputs["contexts/state"][k])
            if group == "seeded":
                size = context.num_continuous_states()
                if size != n:
                    raise ValueError(
                        f"your continuous state has {size} values, not {n}: the integral of "
                        "each joint's position error"
                    )
                context.SetContinuousState(inputs["contexts/integral"][k])
            u = system.GetOutputPort("command").Eval(context)
            commands.append(_vector(u, n, "'command'"))
            if context.num_continuous_states() == n:
                derivatives.append(
                    _vector(system.EvalTimeDerivatives(context).CopyToVector(), n, "z'")
                )
        arrays = {"command": np.array(commands)}
        if len(derivatives) == len(commands):
            arrays["derivatives"] = np.array(derivatives)
        report.save(group, arrays)

    def _closed_loop(self, student, inputs, report):
        from manipulation.feedback_loop import MakeJointLoop

        diagram, logger = MakeJointLoop(
            student(*_gains(inputs, "loop")),
            q_r=float(inputs["loop/q_r"][0]),
            disturbance=float(inputs["loop/disturbance"][0]),
            log_period=LOG_PERIOD,
        )
        # The same diagram, a fresh context each time.
        runs = [simulate_loop(diagram, logger) for _ in range(2)]
        report.save("closed_loop", {"x": runs[0], "x_again": runs[1]})

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        from manipulation.feedback_loop import MakeJointLoop, MakePidController

        inputs = self.inputs()
        refs = {"ports": np.array(json.dumps(outputs.info("ports")))}
        for group in ("fresh", "seeded"):
            for key, value in outputs.arrays(group).items():
                refs[f"{group}/{key}"] = value
        refs["closed_loop/x"] = outputs.arrays("closed_loop")["x"]
        # The mistakes' models: Drake's controller with other gains.
        for mistake, (gains, _) in MISTAKES.items():
            system = MakePidController(*gains(*_gains(inputs, "contexts")))
            u = []
            for k in range(FRESH + SEEDED):
                context = system.CreateDefaultContext()
                system.GetInputPort("reference").FixValue(context, inputs["contexts/reference"][k])
                system.GetInputPort("measured_state").FixValue(context, inputs["contexts/state"][k])
                context.SetContinuousState(inputs["contexts/integral"][k])
                u.append(system.GetOutputPort("command").Eval(context))
            refs[f"model/{mistake}/command"] = np.array(u)
            diagram, logger = MakeJointLoop(
                MakePidController(*gains(*_gains(inputs, "loop"))),
                q_r=float(inputs["loop/q_r"][0]),
                disturbance=float(inputs["loop/disturbance"][0]),
                log_period=LOG_PERIOD,
            )
            refs[f"model/{mistake}/x"] = simulate_loop(diagram, logger)
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results = [self._grade_ports(outputs, refs), self._grade_state(outputs)]
        results.append(self._grade_command(outputs, refs, inputs))
        results.append(self._grade_derivatives(outputs, refs, inputs))
        results += self._grade_loop(outputs, refs, inputs)
        return results

    def _not_run(self, outputs, step):
        s = outputs.step(step)
        if s["status"] == "missing" and outputs.step("construct")["status"] != "ok":
            return f"constructing your System failed: {outputs.step('construct')['error']}"
        what = "ran out of time" if s["status"] == "timeout" else "failed"
        return f"the {step} scenario {what}: {s['error']}"

    def _load(self, outputs, step, key, shape):
        if outputs.step(step)["status"] != "ok":
            return None, self._not_run(outputs, step)
        try:
            a = outputs.arrays(step).get(key)
        except OutputError as e:
            return None, f"the {step} scenario's output: {e}"
        if a is None or a.shape != shape:
            return None, (
                f"the {step} scenario's {key} has shape {None if a is None else a.shape}, "
                f"not {shape}"
            )
        return a.astype(float), ""

    def _grade_ports(self, outputs, refs):
        step = outputs.step("construct")
        if step["status"] != "ok":
            return self.result("ports", 0.0, f"constructing your System failed: {step['error']}")
        fraction, problems = compare_ports(outputs.info("ports"), json.loads(str(refs["ports"])))
        return self.result(
            "ports",
            fraction,
            "; ".join(problems) if problems else "all ports as the chapter's controller's",
        )

    def _grade_state(self, outputs):
        state = outputs.info("state")
        if not isinstance(state, dict):
            return self.result("state", 0.0, "Not graded: your System was not constructed")
        problems = []
        size = state.get("continuous")
        initial = state.get("initial")
        if size != JOINTS:
            problems.append(
                f"your continuous state has {size} values for {JOINTS} joints: declare one per "
                "joint, the integral of its position error (DeclareContinuousState(n))"
            )
        elif not (
            isinstance(initial, list)
            and len(initial) == JOINTS
            and all(isinstance(x, (int, float)) and x == 0 for x in initial)
        ):
            problems.append(
                f"in a fresh context your integral is {initial}, not zero: nothing has been "
                "integrated yet"
            )
        if state.get("discrete") or state.get("abstract"):
            problems.append(
                f"your System has discrete state {state.get('discrete')} and "
                f"{state.get('abstract')} abstract states: the PID's only state is the integral"
            )
        if size == 0:
            problems.append(
                "Likely mistake: the integral is kept outside the context (a Python attribute, "
                "or nowhere): the simulator integrates only the state it declares"
            )
        if not problems:
            return self.result("state", 1.0, f"one continuous state of {JOINTS}, zero at first")
        return self.result("state", max(0.0, 1 - 0.5 * len(problems)), "\n".join(problems))

    def _rows(self, outputs, key, refs, inputs):
        """(mine, reference, which contexts) over both groups that ran, and the notes."""
        mine, ref, rows, notes = [], [], [], []
        for group, span in (("fresh", range(FRESH)), ("seeded", range(FRESH, FRESH + SEEDED))):
            a, why = self._load(outputs, group, key, (len(span), JOINTS))
            if a is None:
                notes.append(f"the {group} contexts: {why}")
                continue
            mine.append(a)
            ref.append(refs[f"{group}/{key}"])
            rows += list(span)
        if not mine:
            return None, None, rows, notes
        return np.vstack(mine), np.vstack(ref), rows, notes

    def _grade_command(self, outputs, refs, inputs):
        mine, ref, rows, notes = self._rows(outputs, "command", refs, inputs)
        if mine is None:
            return self.result("command", 0.0, "Not graded: " + "; ".join(notes))
        ok = _close(mine, ref)
        fraction = ok.sum() / (FRESH + SEEDED)
        if ok.all() and not notes:
            return self.result("command", 1.0, f"all {ok.size} contexts: the reference's command")
        lines = [f"{ok.sum()} of the {FRESH + SEEDED} contexts give the reference's command"]
        lines += notes
        bad = np.flatnonzero(~ok)
        if bad.size:
            k, row = bad[0], rows[bad[0]]
            lines.append(
                f"e.g. context {row + 1}: reference {_fmt(inputs['contexts/reference'][row])}"
                f", measured state {_fmt(inputs['contexts/state'][row])}, integral "
                f"{_fmt(inputs['contexts/integral'][row])}: your command {_fmt(mine[k])}, "
                f"the reference's {_fmt(ref[k])}"
            )
            for mistake, (_, feedback) in MISTAKES.items():
                model = refs[f"model/{mistake}/command"][rows]
                if _close(mine[bad], model[bad]).all():
                    lines.append(f"Likely mistake: {feedback}.")
                    break
        return self.result("command", fraction, "\n".join(lines))

    def _grade_derivatives(self, outputs, refs, inputs):
        state = outputs.info("state")
        size = state.get("continuous") if isinstance(state, dict) else None
        if size != JOINTS:
            return self.result(
                "derivatives",
                0.0,
                f"Not graded: your continuous state has {size} values, not {JOINTS} (see the "
                "state check)",
            )
        mine, ref, rows, notes = self._rows(outputs, "derivatives", refs, inputs)
        if mine is None:
            return self.result("derivatives", 0.0, "Not graded: " + "; ".join(notes))
        ok = _close(mine, ref)
        fraction = ok.sum() / (FRESH + SEEDED)
        if ok.all() and not notes:
            return self.result("derivatives", 1.0, f"all {ok.size} contexts: z' = q_r - q")
        lines = [f"{ok.sum()} of the {FRESH + SEEDED} contexts give z' = q_r - q"] + notes
        bad = np.flatnonzero(~ok)
        if bad.size:
            k = bad[0]
            lines.append(
                f"e.g. context {rows[k] + 1}: your z' {_fmt(mine[k])}, q_r - q {_fmt(ref[k])}"
            )
            ki = np.asarray(inputs["contexts/ki"], dtype=float)
            for mistake, model in (("negated", -ref), ("scaled", ki * ref)):
                if _close(mine[bad], model[bad]).all():
                    lines.append(f"Likely mistake: {DERIVATIVE_MISTAKES[mistake]}.")
                    break
        return self.result("derivatives", fraction, "\n".join(lines))

    def _grade_loop(self, outputs, refs, inputs):
        x, why = self._load(outputs, "closed_loop", "x", (2, SAMPLES))
        if x is None:
            return [
                self.result("closed_loop", 0.0, f"Not graded: {why}"),
                self.result("determinism", 0.0, f"Not graded: {why}"),
            ]
        again, _ = self._load(outputs, "closed_loop", "x_again", (2, SAMPLES))
        q_r = float(inputs["loop/q_r"][0])
        offset = abs(float(inputs["loop/disturbance"][0]) / float(inputs["loop/kp"][0]))
        ref = refs["closed_loop/x"]
        with np.errstate(invalid="ignore", over="ignore"):
            d = np.abs(x[0] - ref[0])
        d = np.where(np.isfinite(d), d, np.inf)
        e_max = float(np.max(d))
        final, ref_final = abs(q_r - x[0, -1]), abs(q_r - ref[0, -1])
        if not np.isfinite(final):
            final = np.inf
        f_track = np.clip((10 * LOOP_TOL - e_max) / (9 * LOOP_TOL), 0, 1)
        f_final = np.clip((0.5 * offset - final) / (0.5 * offset - ref_final - LOOP_TOL), 0, 1)
        fraction = float(0.5 * f_track + 0.5 * f_final)
        diverged = np.flatnonzero(~np.isfinite(x[0]))
        if diverged.size:
            text = (
                f"your loop diverged: the joint left {BOUND:g} rad (or rad/s) at "
                f"t = {diverged[0] * LOG_PERIOD:.2f} s, where the reference run settles at "
                f"q_r = {q_r:.3g} rad"
            )
        else:
            text = (
                f"your joint is at most {e_max:.4g} rad from the reference run's (full credit "
                f"within {LOOP_TOL:g} rad); its steady-state error after {DURATION:g} s is "
                f"{final:.4g} rad, the reference's {ref_final:.4g} rad (a PD's would be "
                f"d / kp = {offset:.3g} rad)"
            )
        if fraction < 1.0:
            for mistake, (_, feedback) in MISTAKES.items():
                if _same_run(x[0], refs[f"model/{mistake}/x"][0]):
                    text += f"\nLikely mistake: {feedback}."
                    break
        loop = self.result("closed_loop", fraction, text)
        if again is None:
            return [loop, self.result("determinism", 0.0, "the second run left no log")]
        if np.array_equal(x, again, equal_nan=True):
            return [
                loop,
                self.result("determinism", 1.0, "the second run is the first, bit for bit"),
            ]
        with np.errstate(invalid="ignore", over="ignore"):
            gap = float(np.nanmax(np.abs(x - again)))
        return [
            loop,
            self.result(
                "determinism",
                0.0,
                f"the second run from a fresh context differs from the first by up to {gap:.3g}."
                "\nLikely mistake: your System keeps something between runs outside the context "
                "(a Python attribute, e.g. the integral or the last time): everything that "
                "changes while it runs must be the context's state, which a fresh context resets",
            ),
        ]


def _close(mine, ref) -> np.ndarray:
    """Per row, whether every value is within TOL (relative, absolute near 0) of the reference."""
    with np.errstate(invalid="ignore", over="ignore"):
        ok = np.abs(mine - ref) <= TOL * (1.0 + np.abs(ref))
    return np.all(ok, axis=-1)


def _same_run(mine, model) -> bool:
    """Whether two logged positions are one run: finite on the same samples, and there within
    LOOP_TOL (relative to the model's size)."""
    finite = np.isfinite(model)
    if not np.array_equal(finite, np.isfinite(mine)) or not finite.any():
        return False
    scale = 1.0 + np.max(np.abs(model[finite]))
    return bool(np.max(np.abs(mine[finite] - model[finite])) <= LOOP_TOL * scale)


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.asarray(v, dtype=float).reshape(-1)) + "]"


EXERCISE = PidControllerExercise()
