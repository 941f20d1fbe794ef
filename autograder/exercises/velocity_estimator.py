"""Exercise systems/velocity_estimator: estimate a joint's velocity from its sampled position.

The student writes a discrete-time LeafSystem `VelocityEstimator(n, h, tau)`: input `position`
(q, n), output `velocity` (n), and a periodic discrete update every h seconds (offset 0) that
takes the finite difference d = (q - q_prev) / h of the position sampled now and at the last
update and passes it through a first-order low-pass filter of time constant tau,
v <- v + alpha (d - v), alpha = h / (tau + h). The output is the filter's state (no direct
feedthrough), and the first update starts from the first position (q_prev = q at t = 0, v = 0),
so the first velocity is zero, not q / h. Graded against the course's
`manipulation.feedback_loop.VelocityEstimator` (which the student's may not use).

Scenarios (drawn from a seed: the stored set's is public, a student's variant's secret):
- `signal_k` (SIGNALS of them): the estimator for two joints, with a seeded period and time
  constant, fed a seeded noisy sinusoid that starts away from zero, held constant between
  updates; the output sampled half-way between updates. The samples of the filter's first
  three time constants grade the start, the rest the steady filtering;
- `closed_loop`: the chapter's loop from a seeded start position, the PD's velocity taken from
  the estimator (only q measured), against the reference estimator's run.

The reference-time `reduce` also stores the outputs of models of the common mistakes (no
division by h, the filter's coefficient inverted, the first sample not initialised), the
reference's recursion with that mistake, so that feedback names the one a submission makes.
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
from autograder.exercises.pid_controller import LOG_PERIOD, LOOP_TOL, simulate_loop
from autograder.probe import refuse_forbidden_instance

JOINTS = 2
SIGNALS = 3
SIGNAL_DURATION = 1.0  # s
START = 3.0  # time constants of the start (graded apart)
LOOP_DURATION = 4.0  # s
LOOP_SAMPLES = int(round(LOOP_DURATION / LOG_PERIOD)) + 1
TOL = 1e-6  # relative, on a velocity

MISTAKES = {
    "no_division": (
        "your finite difference is not divided by the period: d = (q - q_prev) / h, a velocity "
        "in rad/s, not the step's rad"
    ),
    "inverted": (
        "your filter's coefficient is inverted: the new estimate moves a fraction "
        "alpha = h / (tau + h) of the way to d, v <- v + alpha (d - v), which is small when "
        "tau is large; yours moves tau / (tau + h)"
    ),
    "no_initialization": (
        "your first update starts from q_prev = 0, not from the first position, so the first "
        "velocity is q / h (huge); set q_prev to the position at t = 0 (an initialization "
        "event: DeclareInitializationDiscreteUpdateEvent) before the first update"
    ),
}


def model_velocity(q: np.ndarray, h: float, tau: float, mistake: str) -> np.ndarray:
    """The velocity (K, n) an estimator with `mistake` outputs after each update, on samples
    q (K, n) at t = 0, h, 2h, ... (the reference's recursion, written out)."""
    alpha = h / (tau + h)
    if mistake == "inverted":
        alpha = 1.0 - alpha
    last = np.zeros(q.shape[1]) if mistake == "no_initialization" else q[0].copy()
    v, out = np.zeros(q.shape[1]), []
    for now in q:
        d = now - last if mistake == "no_division" else (now - last) / h
        v = v + alpha * (d - v)
        last = now
        out.append(v)
    return np.array(out)


def make_inputs(seed: int) -> dict[str, np.ndarray]:
    """The signals and the loop of `seed`."""
    rng = np.random.default_rng(seed)
    out = {}
    for k in range(SIGNALS):
        h = float(np.round(rng.uniform(0.004, 0.02), 4))
        tau = float(np.round(rng.uniform(2 * h, 0.08), 4))
        t = np.arange(int(round(SIGNAL_DURATION / h)))[:, None] * h
        offset = rng.uniform(0.3, 1.5, JOINTS) * rng.choice([-1.0, 1.0], JOINTS)
        amplitude = rng.uniform(0.2, 1.0, JOINTS)
        omega = 2 * np.pi * rng.uniform(0.3, 2.0, JOINTS)
        phase = rng.uniform(0, 2 * np.pi, JOINTS)
        noise = rng.uniform(1e-4, 2e-3) * rng.standard_normal((t.size, JOINTS))
        q = offset + amplitude * np.sin(omega * t + phase) + noise
        out[f"signal{k}/h"] = np.array(h)
        out[f"signal{k}/tau"] = np.array(tau)
        out[f"signal{k}/q"] = np.round(q, 6)
    h = float(np.round(rng.uniform(0.002, 0.01), 4))
    loop = {
        "loop/kp": rng.uniform(20.0, 30.0, 1),
        "loop/kd": rng.uniform(4.0, 7.0, 1),
        "loop/q0": rng.uniform(0.2, 0.8, 1) * rng.choice([-1.0, 1.0]),
        "loop/q_r": rng.uniform(0.5, 1.5, 1) * rng.choice([-1.0, 1.0]),
        "loop/h": np.array(h),
        "loop/tau": np.array(float(np.round(rng.uniform(2 * h, 0.03), 4))),
    }
    out.update({key: np.round(value, 6) for key, value in loop.items()})
    return out


def sample_count(inputs, k) -> int:
    return int(inputs[f"signal{k}/q"].shape[0])


def start_samples(inputs, k) -> int:
    """How many of signal k's first samples grade the start (its first START time constants)."""
    h, tau = float(inputs[f"signal{k}/h"]), float(inputs[f"signal{k}/tau"])
    return min(sample_count(inputs, k), int(np.ceil(START * tau / h)) + 1)


def _signal_source(samples: np.ndarray, h: float):
    """A LeafSystem whose output `position` is samples[j] from (j - 1/2) h to (j + 1/2) h."""
    from pydrake.systems.framework import LeafSystem

    class SampledSignal(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort(
                "position",
                samples.shape[1],
                self._calc,
                prerequisites_of_calc={self.time_ticket()},
            )

        def _calc(self, context, output):
            j = int(np.floor(context.get_time() / h + 0.5))
            output.SetFromVector(samples[min(max(j, 0), len(samples) - 1)])

    return SampledSignal()


def run_signal(make, inputs, k) -> np.ndarray:
    """The velocity (K, JOINTS) of `make(n, h, tau)` fed signal k, half-way between updates."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    h, tau = float(inputs[f"signal{k}/h"]), float(inputs[f"signal{k}/tau"])
    q = inputs[f"signal{k}/q"]
    builder = DiagramBuilder()
    estimator = builder.AddNamedSystem("velocity_estimator", make(JOINTS, h, tau))
    source = builder.AddNamedSystem("signal", _signal_source(np.asarray(q, dtype=float), h))
    builder.Connect(source.get_output_port(), student_port(estimator, "input", "position"))
    velocity = student_port(estimator, "output", "velocity")
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = estimator.GetMyContextFromRoot(simulator.get_context())
    out = []
    for j in range(len(q)):
        simulator.AdvanceTo((j + 0.5) * h)
        v = np.array(velocity.Eval(context), dtype=float).reshape(-1)
        if v.shape != (JOINTS,):
            raise ValueError(f"'velocity' has {v.size} values, not {JOINTS}")
        out.append(v)
    return np.array(out)


def run_loop(make, inputs) -> np.ndarray:
    """The joint's state (2, LOOP_SAMPLES) in the chapter's loop (a PD), from rest at q0, with
    the velocity from `make(1, h, tau)`."""
    from manipulation.feedback_loop import MakeJointLoop, MakePidController

    kp, kd = inputs["loop/kp"], inputs["loop/kd"]
    diagram, logger = MakeJointLoop(
        MakePidController(kp, 0 * kp, kd),
        q_r=float(inputs["loop/q_r"][0]),
        estimator=make(1, float(inputs["loop/h"]), float(inputs["loop/tau"])),
        log_period=LOG_PERIOD,
    )

    def start(diagram, context):
        joint = diagram.GetSubsystemByName("joint")
        joint.GetMyMutableContextFromRoot(context).SetContinuousState(
            [float(inputs["loop/q0"][0]), 0.0]
        )

    return simulate_loop(diagram, logger, LOOP_DURATION, start)


class VelocityEstimatorExercise(Exercise):
    name = "systems/velocity_estimator"
    title = "A discrete-time velocity estimator"
    student_object = "VelocityEstimator"
    kind = "system"
    signature = (
        "VelocityEstimator(n, h, tau) (n joints; the update period h, the time constant tau, s)"
    )
    forbidden = ("manipulation.feedback_loop.VelocityEstimator",)
    input_sets = ("velocity_estimator",)
    varies = True
    variant_note = (
        "the signals (their periods, time constants, sinusoids and noise) and the loop's gains, "
        "period, time constant, start and reference are drawn per student; the joint and the "
        "durations are the same for everyone"
    )
    todo = (
        "write VelocityEstimator's __init__ (the input port position, the discrete state, the "
        "initialization and the periodic update every h, the output port velocity) and its "
        "update: the finite difference through the low-pass filter"
    )
    checks = (
        CheckSpec("ports", 1.0, "input position (n), output velocity (n)"),
        CheckSpec(
            "feedthrough",
            1.0,
            "no direct feedthrough: the velocity is the discrete state, not computed from the "
            "current position",
        ),
        CheckSpec("period", 1.0, "one periodic discrete update, every h from t = 0"),
        CheckSpec(
            "start",
            1.5,
            "the first three time constants of the seeded signals: the first update starts "
            "from the first position",
        ),
        CheckSpec(
            "signals",
            2.5,
            "the velocity on the seeded noisy sinusoids, after the start, against the reference's",
        ),
        CheckSpec(
            "closed_loop",
            3.0,
            "the chapter's loop with the PD's velocity from your estimator: the joint against "
            "the reference run's",
        ),
    )
    notebook_timeout = 120.0
    probe_timeout = 20.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"velocity_estimator": lambda: make_inputs(1969)}

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return make_inputs(self.variant_seed(variant_secret()))

    def reference(self):
        from manipulation.feedback_loop import VelocityEstimator

        return VelocityEstimator

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        def construct():
            system = student(JOINTS, float(inputs["signal0/h"]), float(inputs["signal0/tau"]))
            refuse_forbidden_instance(system, report)
            table = port_table(system)
            report.info("ports", table)
            if system.HasInputPort("position") and system.HasOutputPort("velocity"):
                report.info(
                    "feedthrough",
                    bool(
                        system.HasDirectFeedthrough(
                            system.GetInputPort("position").get_index(),
                            system.GetOutputPort("velocity").get_index(),
                        )
                    ),
                )
            timing = system.GetUniquePeriodicDiscreteUpdateAttribute()
            context = system.CreateDefaultContext()
            report.info(
                "timing",
                {
                    "period": None if timing is None else float(timing.period_sec()),
                    "offset": None if timing is None else float(timing.offset_sec()),
                    "discrete": int(context.num_discrete_state_groups()),
                    "continuous": int(context.num_continuous_states()),
                },
            )
            return table

        table = report.step(
            "construct", construct, self.probe_timeout, gate_on_not_implemented=True
        )
        if table is None or report.data["gate"]:
            return
        for k in range(SIGNALS):
            report.step(
                f"signal{k}",
                lambda k=k: report.save(f"signal{k}", {"v": run_signal(student, inputs, k)}),
                self.probe_timeout,
                gate_on_not_implemented=True,
            )
            if report.data["gate"]:
                return
        report.step(
            "closed_loop",
            lambda: report.save("closed_loop", {"x": run_loop(student, inputs)}),
            self.probe_timeout,
        )

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        inputs = self.inputs()
        refs = {"ports": np.array(json.dumps(outputs.info("ports")))}
        for k in range(SIGNALS):
            refs[f"signal{k}/v"] = outputs.arrays(f"signal{k}")["v"]
            h, tau = float(inputs[f"signal{k}/h"]), float(inputs[f"signal{k}/tau"])
            for mistake in MISTAKES:
                refs[f"model/{mistake}/signal{k}"] = model_velocity(
                    np.asarray(inputs[f"signal{k}/q"], dtype=float), h, tau, mistake
                )
        refs["closed_loop/x"] = outputs.arrays("closed_loop")["x"]
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results = [self._grade_ports(outputs, refs)]
        results += self._grade_structure(outputs, inputs)
        results += self._grade_signals(outputs, refs, inputs)
        results.append(self._grade_loop(outputs, refs, inputs))
        return results

    def _construct_error(self, outputs):
        step = outputs.step("construct")
        return "" if step["status"] == "ok" else f"constructing your System failed: {step['error']}"

    def _grade_ports(self, outputs, refs):
        error = self._construct_error(outputs)
        if error:
            return self.result("ports", 0.0, error)
        fraction, problems = compare_ports(outputs.info("ports"), json.loads(str(refs["ports"])))
        return self.result("ports", fraction, "; ".join(problems) if problems else "both ports")

    def _grade_structure(self, outputs, inputs):
        error = self._construct_error(outputs)
        if error:
            return [self.result("feedthrough", 0.0, error), self.result("period", 0.0, error)]
        feedthrough = outputs.info("feedthrough")
        if feedthrough is False:
            through = self.result(
                "feedthrough", 1.0, "no direct feedthrough: the velocity comes from the state"
            )
        elif feedthrough is True:
            through = self.result(
                "feedthrough",
                0.0,
                "your 'velocity' has direct feedthrough from 'position'.\nLikely mistake: the "
                "velocity is computed in the output from the current position; compute it in "
                "the periodic update, keep it in the discrete state and output the state "
                "(DeclareStateOutputPort), so the estimate changes only at the updates",
            )
        else:
            through = self.result(
                "feedthrough", 0.0, "Not graded: your System has no port 'position' or 'velocity'"
            )
        timing = outputs.info("timing")
        timing = timing if isinstance(timing, dict) else {}
        h = float(inputs["signal0/h"])
        period, offset = timing.get("period"), timing.get("offset")
        if not isinstance(period, (int, float)) or not isinstance(offset, (int, float)):
            when = self.result(
                "period",
                0.0,
                "your System has no periodic discrete update of one period (declare one with "
                "DeclarePeriodicDiscreteUpdateEvent(h, 0.0, update); its state with "
                f"DeclareDiscreteState; it has {timing.get('discrete')} discrete state groups)",
            )
        elif abs(period - h) <= 1e-9 * h and abs(offset) <= 1e-12:
            when = self.result("period", 1.0, f"one periodic discrete update every h = {h:g} s")
        else:
            when = self.result(
                "period",
                0.0 if abs(period - h) > 1e-9 * h else 0.5,
                f"your update runs every {period:g} s from t = {offset:g} s; built with "
                f"h = {h:g} s it must run every h from t = 0",
            )
        return [through, when]

    def _grade_signals(self, outputs, refs, inputs):
        credit = {"start": [], "signals": []}
        notes, worst = [], None
        fits = {m: [] for m in MISTAKES}
        for k in range(SIGNALS):
            n, m = sample_count(inputs, k), start_samples(inputs, k)
            spans = {"start": slice(0, m), "signals": slice(m, n)}
            v, why = self._load(outputs, f"signal{k}", "v", (n, JOINTS))
            if v is None:
                notes.append(why)
                for check, span in spans.items():
                    credit[check].append(np.zeros(span.stop - span.start))
                continue
            ref = refs[f"signal{k}/v"]
            ok = _close(v, ref)
            for check, span in spans.items():
                credit[check].append(ok[span].astype(float))
            bad = np.flatnonzero(~ok)
            if bad.size:
                j = bad[0]
                if worst is None:
                    worst = (k, j, v[j], ref[j])
                for mistake in MISTAKES:
                    model = refs[f"model/{mistake}/signal{k}"]
                    fits[mistake].append(bool(_close(v[bad], model[bad]).all()))
        likely = next((m for m, f in fits.items() if f and all(f)), None)
        results = []
        for check in ("start", "signals"):
            c = np.concatenate(credit[check]) if credit[check] else np.zeros(1)
            fraction = float(np.mean(c)) if c.size else 1.0
            if fraction >= 1.0:
                results.append(
                    self.result(check, 1.0, f"all {c.size} samples: the reference's velocity")
                )
                continue
            lines = [f"{int(c.sum())} of {c.size} samples give the reference's velocity"] + notes
            if worst is not None:
                k, j, mine, ref = worst
                h = float(inputs[f"signal{k}/h"])
                lines.append(
                    f"e.g. signal {k + 1} (h = {h:g} s, tau = {float(inputs[f'signal{k}/tau']):g}"
                    f" s) after the update at t = {j * h:.4g} s: your velocity {_fmt(mine)}, "
                    f"the reference's {_fmt(ref)}"
                )
            if likely:
                lines.append(f"Likely mistake: {MISTAKES[likely]}.")
            elif outputs.info("feedthrough") is True:
                lines.append(
                    "Likely mistake: the velocity is computed in the output from the current "
                    "position (see the feedthrough check)"
                )
            results.append(self.result(check, fraction, "\n".join(lines)))
        return results

    def _load(self, outputs, step, key, shape):
        s = outputs.step(step)
        if s["status"] != "ok":
            error = self._construct_error(outputs)
            if s["status"] == "missing" and error:
                return None, error
            what = "ran out of time" if s["status"] == "timeout" else "failed"
            return None, f"the {step} scenario {what}: {s['error']}"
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

    def _grade_loop(self, outputs, refs, inputs):
        x, why = self._load(outputs, "closed_loop", "x", (2, LOOP_SAMPLES))
        if x is None:
            return self.result("closed_loop", 0.0, f"Not graded: {why}")
        ref = refs["closed_loop/x"]
        diverged = np.flatnonzero(~np.isfinite(x[0]))
        if diverged.size:
            return self.result(
                "closed_loop",
                0.0,
                f"the loop with your estimator diverged at t = {diverged[0] * LOG_PERIOD:.2f} s; "
                "with the reference's it settles at the reference",
            )
        e_max = float(np.max(np.abs(x[0] - ref[0])))
        fraction = float(np.clip((10 * LOOP_TOL - e_max) / (9 * LOOP_TOL), 0, 1))
        text = (
            f"with your estimator the joint is at most {e_max:.4g} rad from the reference run's "
            f"(full credit within {LOOP_TOL:g} rad, none from {10 * LOOP_TOL:g} rad)"
        )
        return self.result("closed_loop", fraction, text)


def _close(mine, ref) -> np.ndarray:
    """Per row, whether every value is within TOL (relative, absolute near 0) of the reference."""
    with np.errstate(invalid="ignore", over="ignore"):
        ok = np.abs(mine - ref) <= TOL * (1.0 + np.abs(ref))
    return np.all(ok, axis=-1)


def _fmt(v) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in np.asarray(v, dtype=float).reshape(-1)) + "]"


EXERCISE = VelocityEstimatorExercise()
