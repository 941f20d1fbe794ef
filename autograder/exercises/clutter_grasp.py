"""Exercise integration/clutter_grasp: choose the grasp that clutter clearing picks with.

The student writes a function `select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid)`:
from bin1's point cloud as the clearing tree's last look keeps it (`CloudLedger.look`: the
points of the pile, 3 x N in W, their unit normals, the points of the bin's walls and what lies
on its rim, the floor's height, the robot base's xy, and the points near which grasps failed
since the last cleared pick), one gripper pose X_WG (a RigidTransform) or None. It takes the
place of the course's selection (`perception.grasp_selection.bin_grasp_candidates`, which it
may not use) in the cloud clearing tree's CloudPick (its `select`), which plans and runs it.

Graded in two parts:
- on stored clouds of bin1 (`cloud/{k}`: seeded piles, dropped and settled, seen by the three
  cameras and cropped as the ledger crops them; rendered once by `references --inputs`), each
  grasp judged by the gripper's box geometry (the station's GRIPPER, in G: x closing, y the
  approach): from above, in the bin, the fingers' volume (swept down along the approach) and
  the body's clear of the cloud and the walls, enough points between the pads and narrower than
  the opening, the faces the pads touch square to the closing axis. A cloud counts in a check
  where the course's own grasp passes it;
- in the clutter-clearing simulation itself (the cloud clearing diagram and tree, cameras and
  all), from the settled pile of each of SIM_RUNS secret seeds (the plant's state after the
  drop, `sim/{k}/x0`) for SIM_TIME of simulated time: the objects in bin2 at the end, against
  the course's selection's count on the same pile (`sim/{k}/reference_cleared`, simulated when
  the inputs are made). The total is the leaderboard's measure. A selection whose grasps cannot
  hold anything on every stored cloud (none, from below or sideways, or nothing between the
  pads) is not simulated: it would clear nothing, and the feedback says so.

The seeds are drawn from a secret seed (`truth/seed`, in the references only); a student's
variant draws its own piles from it. The reference implementation is the course's selection
(`CourseSelection`), as CloudPick runs it (STRICT rules, else RELAXED; the best grasp).
"""

from __future__ import annotations

import inspect
import time

import numpy as np

from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.clutter_geometry import (
    bin_of,
    cloud_of,
    geometry_results,
    hopeless,
    judge,
)
from autograder.exercises.secrets import secret_seed

SLUG = "integration__clutter_grasp"
NUM_CLOUDS = 4  # stored clouds the grasps are judged on
SIM_RUNS = 2  # simulated piles
T_START = 2.9  # s: the settled pile's time (just before the tree's first look, at 3 s)
SIM_TIME = 21.0  # s of simulated time a run ends at: one pick and drop, and a little more
MAX_SEED_DRAWS = 6  # piles drawn again (from the same seed) until the course clears one
CALL_SECONDS = 20.0  # s one call of the selection may take (ours: about 1 s)
SIM_STEP_SECONDS = 200.0  # s of wall time one simulated run may take (ours: about 25 s)
LEADERBOARD = {"name": "objects cleared (bin1 to bin2, short runs)", "order": "desc"}

OUTCOMES = (
    "cleared",
    "no_grasp",
    "blocked",
    "ik_infeasible",
    "grasp_missed",
    "slipped",
    "dropped_in_transit",
    "stage_timeout",
    "stirred",
    "stir_failed",
    "running",
    "other",
)


# --- The piles and the runs (trusted when making the inputs; the probe runs them too) --------


def _clearing(seed: int, select=None):
    """(CloudClearingDiagram, tree root) of the cloud clearing on the clutter scenario of
    `seed`, with `select` (None: the course's selection)."""
    from manipulation.integration.cloud_diagram import BuildCloudClearingDiagram
    from manipulation.tasks.clutter import MakeCloudClearingTree, clutter_scenario

    made = {}

    def make_root(robot_model):
        robot_model.park_objects()  # nothing is recognised: the cloud stands for them
        made["root"] = MakeCloudClearingTree(robot_model, select=select)
        return made["root"]

    built = BuildCloudClearingDiagram(clutter_scenario(seed, cameras=None), make_root)
    return built, made["root"]


def settle(seed: int) -> dict:
    """The pile of `seed` after the drop, at T_START: the plant's state `x0`, and bin1's
    cloud as the tree's look keeps it (the arm at home)."""
    from pydrake.systems.analysis import Simulator

    built, root = _clearing(seed)
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(T_START)
    context = simulator.get_context()
    plant = built.station.plant()
    plant_context = plant.GetMyContextFromRoot(context)
    port = built.point_cloud
    cloud = port.Eval(port.get_system().GetMyContextFromRoot(context))
    ledger = root.ledger
    q = plant.GetPositions(plant_context, plant.GetModelInstanceByName("iiwa"))
    wsg = plant.GetPositions(plant_context, plant.GetModelInstanceByName("wsg"))
    ledger.look(cloud, T_START, q=q, wsg_width=float(np.sum(np.abs(wsg))))
    s = ledger.source
    return {
        "x0": np.array(plant.GetPositionsAndVelocities(plant_context)),
        "p_W": np.asarray(ledger.bin1_points, dtype=np.float32),
        "normals_W": np.asarray(ledger.bin1_normals, dtype=np.float32),
        "walls_W": np.asarray(ledger.bin1_walls, dtype=np.float32),
        "bin/X_WS": s.X_WS.GetAsMatrix4(),
        "bin/half": np.array([s.half_x, s.half_y]),
        "bin/floor_z": np.array(s.floor_z),
        "bin/rim_z": np.array(s.rim_z),
        "bin/base_xy": np.array(ledger.base_xy, dtype=float),
    }


def run_from_settled(x0, select=None, t_end: float = SIM_TIME) -> dict:
    """Cloud clearing from the settled pile `x0` (the plant's state at T_START) until t_end:
    {"cleared": objects in bin2, "attempts": [(outcome, reason)], "t": time reached}."""
    from pydrake.systems.analysis import Simulator

    from manipulation.tasks.clutter.bins import TARGET_BIN, bin_volumes, where

    built, root = _clearing(0, select)  # the pile is x0's, whatever the scenario drops
    simulator = Simulator(built.diagram)
    context = simulator.get_context()
    context.SetTime(T_START)
    plant = built.station.plant()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositionsAndVelocities(plant_context, np.asarray(x0, dtype=float))
    simulator.Initialize()
    simulator.AdvanceTo(t_end)
    ledger = root.ledger
    bins = bin_volumes(ledger.robot)
    cleared = [
        n
        for n in ledger.objects
        if where(bins, plant.EvalBodyPoseInWorld(plant_context, ledger.robot.object_bodies[n]))
        == TARGET_BIN
    ]
    return {
        "cleared": len(cleared),
        "attempts": [(a.outcome, a.reason or a.grasp) for a in ledger.attempts],
        "t": float(context.get_time()),
    }


def make_scenes(seed: int) -> dict:
    """The inputs of the piles of `seed`: NUM_CLOUDS stored clouds, SIM_RUNS settled piles
    that the course's selection clears an object from (drawn again until it does), and its
    counts there."""
    rng = np.random.default_rng((seed, 1))
    arrays = {}
    for k in range(NUM_CLOUDS):
        pile = settle(int(rng.integers(1 << 31)))
        for n in ("p_W", "normals_W", "walls_W"):
            arrays[f"cloud/{k}/{n}"] = pile[n]
        arrays.update({key: v for key, v in pile.items() if key.startswith("bin/")})
    for k in range(SIM_RUNS):
        for _ in range(MAX_SEED_DRAWS):
            pile = settle(int(rng.integers(1 << 31)))
            run = run_from_settled(pile["x0"])
            if run["cleared"] >= 1:
                break
        else:
            raise RuntimeError("the course's selection cleared nothing from the piles drawn")
        arrays[f"sim/{k}/x0"] = pile["x0"]
        arrays[f"sim/{k}/reference_cleared"] = np.array(run["cleared"], dtype=np.int64)
    return arrays


class CourseSelection:
    """The reference implementation: the course's selection as CloudPick runs it (the best
    grasp of bin_grasp_candidates, STRICT rules, else RELAXED)."""

    def __call__(self, p_W, normals_W, walls_W, floor_z, base_xy, avoid):
        from manipulation.perception.grasp_selection import (
            RELAXED,
            STRICT,
            bin_grasp_candidates,
        )

        for rules in (STRICT, RELAXED):
            grasps = bin_grasp_candidates(
                p_W,
                floor_z=floor_z,
                normals_W=normals_W,
                obstacles_W=walls_W,
                base_xy=base_xy,
                avoid=avoid,
                rules=rules,
            )
            if grasps:
                return grasps[0].X_WG
        return None


COURSE = CourseSelection()


# --- The exercise -------------------------------------------------------------------------------


class ClutterGraspExercise(Exercise):
    name = "integration/clutter_grasp"
    title = "Choosing the grasp that clears the clutter"
    student_object = "select_grasp"
    kind = "function"
    signature = "select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid) -> X_WG or None"
    forbidden = (
        "manipulation.perception.grasp_selection.bin_grasp_candidates",
        "manipulation.perception.grasp_selection._grasp_at",
        "manipulation.perception.grasp_selection._fitting",
        "manipulation.perception.grasp_selection._evaluate",
    )
    input_sets = ("clutter_grasp",)
    varies = True
    heavy_variant = True  # simulated: made in a child process
    variant_note = (
        "the piles are drawn per student: the stored clouds' and the simulated runs' (the six "
        "objects dropped into bin1 from other seeds); the bins, the robot and the objects are "
        "the same for everyone"
    )
    todo = (
        "write select_grasp: from bin1's cloud (points, normals, the walls' points), one "
        "gripper pose X_WG from above on what fits between the fingers (or None)"
    )
    checks = (
        CheckSpec(
            "signature",
            1.0,
            "select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid) returns a "
            f"RigidTransform (or None) on every stored cloud, within {CALL_SECONDS:g} s",
        ),
        CheckSpec("approach", 1.0, "from above: G's y (the approach) within 60 degrees of down"),
        CheckSpec("in_bin", 1.0, "the pads' centre inside bin1, the fingertips above its floor"),
        CheckSpec(
            "clear",
            1.5,
            "the open fingers (swept down along the approach) and the gripper's body clear "
            "of the cloud and of the bin's walls",
        ),
        CheckSpec(
            "holds",
            1.5,
            "points between the pads, narrower than the opening, held at least 15 mm deep",
        ),
        CheckSpec(
            "antipodal",
            1.0,
            "the faces the pads touch look along the closing axis (G's x)",
        ),
        CheckSpec(
            "clearing",
            3.0,
            "in the clutter-clearing simulation, from two secret piles: the objects in bin2 "
            "against the course's selection's count (the leaderboard's measure)",
        ),
    )
    notebook_timeout = 400.0
    probe_timeout = SIM_STEP_SECONDS  # (the probe's cell gets twice this, and 20 s)

    def master_seed(self, create: bool = False) -> int | None:
        return secret_seed("truth/seed", (SLUG,), create=create)

    def variant_inputs(self):
        master = self.master_seed()
        if master is None:
            raise RuntimeError(
                "a student's variant is made from the exercise's secret seed, which only the "
                "grader can read (autograder/references/)"
            )
        return make_scenes(self.variant_seed(master))

    # --- inputs and references -----------------------------------------------------------------
    costly_inputs = True  # piles dropped, settled and cleared in simulation: minutes of CPU

    def make_input_sets(self):
        return {"clutter_grasp": lambda: make_scenes(self.master_seed(create=True))}

    def reference(self):
        return COURSE

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        import logging

        logging.getLogger("manipulation.integration").setLevel(logging.ERROR)
        logging.getLogger("manipulation.planning").setLevel(logging.ERROR)
        if student is not COURSE:
            problem = _signature_problem(student)
            report.info("signature", problem)
            if problem:
                return
        judged = []
        for k in range(NUM_CLOUDS):
            judged.append(
                report.step(
                    f"cloud_{k}",
                    lambda k=k: self._cloud(student, inputs, k, report),
                    self.probe_timeout,
                    gate_on_not_implemented=(k == 0),
                )
            )
            if report.data["gate"]:
                return
        if student is COURSE:
            for k in range(SIM_RUNS):
                report.step(
                    f"sim_{k}",
                    lambda k=k: report.save(
                        f"sim_{k}", {"cleared": inputs[f"sim/{k}/reference_cleared"]}
                    ),
                    self.probe_timeout,
                )
            return
        why = [hopeless(j) for j in judged]
        if all(why):
            report.info("sim_skipped", sorted(set(why)))
            return
        for k in range(SIM_RUNS):
            report.step(
                f"sim_{k}", lambda k=k: self._sim(student, inputs, k, report), SIM_STEP_SECONDS
            )

    def _cloud(self, student, inputs, k, report):
        from pydrake.math import RigidTransform

        p, n, w = cloud_of(inputs, k)
        start = time.monotonic()
        X = student(p, n, w, float(inputs["bin/floor_z"]), inputs["bin/base_xy"].copy(), [])
        seconds = time.monotonic() - start
        if X is not None and not isinstance(X, RigidTransform):
            raise TypeError(
                f"select_grasp returned a {type(X).__name__}: return a RigidTransform X_WG "
                "(or None if nothing fits)"
            )
        M = np.full((4, 4), np.nan) if X is None else X.GetAsMatrix4()
        report.save(
            f"cloud_{k}",
            {"none": np.array(X is None), "X_WG": M, "seconds": np.array(seconds)},
        )
        return None if X is None else judge(M, p, n, w, bin_of(inputs))

    def _sim(self, student, inputs, k, report):
        calls = []

        def select(p_W, normals_W, walls_W, floor_z, base_xy, avoid):
            start = time.monotonic()
            X = student(
                np.array(p_W, dtype=np.float64),
                np.array(normals_W, dtype=np.float64),
                np.array(walls_W, dtype=np.float64),
                float(floor_z),
                np.array(base_xy, dtype=np.float64),
                [np.array(a, dtype=np.float64) for a in avoid],
            )
            calls.append(time.monotonic() - start)
            if calls[-1] > CALL_SECONDS:
                raise TimeoutError(
                    f"one call of select_grasp took {calls[-1]:.0f} s in the simulation (at "
                    f"most {CALL_SECONDS:g} s)"
                )
            return X

        run = run_from_settled(inputs[f"sim/{k}/x0"], select)
        outcomes = [
            OUTCOMES.index(o) if o in OUTCOMES else len(OUTCOMES) - 1 for o, _ in run["attempts"]
        ]
        report.info(f"sim_{k}/reasons", [str(r)[:300] for _, r in run["attempts"][:12]])
        report.save(
            f"sim_{k}",
            {
                "cleared": np.array(run["cleared"], dtype=np.int64),
                "outcomes": np.array(outcomes, dtype=np.int64).reshape(-1),
                "calls": np.array(len(calls), dtype=np.int64),
                "t": np.array(run["t"]),
            },
        )

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        refs = {}
        master = self.master_seed()
        if master is not None:
            refs["truth/seed"] = np.array(master, dtype=np.int64)
        for k in range(NUM_CLOUDS):
            refs[f"reference/{k}/X_WG"] = outputs.arrays(f"cloud_{k}")["X_WG"].astype(float)
        for k in range(SIM_RUNS):
            refs[f"reference/sim_{k}"] = outputs.arrays(f"sim_{k}")["cleared"].astype(np.int64)
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        problem = outputs.info("signature")
        if problem:
            text = f"Not graded: {problem}"
            return [self.result("signature", 0.0, text)] + [
                self.result(c.name, 0.0, "Not graded: see `signature`.") for c in self.checks[1:]
            ]
        bin_ = bin_of(inputs)
        judged, lines, ok = [], [], 0
        for k in range(NUM_CLOUDS):
            X, problem = self._load_cloud(outputs, k)
            if problem:
                lines.append(f"cloud {k + 1}: {problem}")
                judged.append(None)
                continue
            ok += 1
            judged.append(None if X is None else judge(X, *cloud_of(inputs, k), bin_))
        reference = [
            judge(refs[f"reference/{k}/X_WG"], *cloud_of(inputs, k), bin_)
            for k in range(NUM_CLOUDS)
        ]
        results = [
            self.result(
                "signature",
                ok / NUM_CLOUDS,
                "\n".join(lines)
                or f"a RigidTransform (or None) on all {NUM_CLOUDS} clouds, in time",
            )
        ]
        results += geometry_results(self, judged, reference)
        results.append(self._grade_clearing(outputs, refs, judged))
        return results

    def _load_cloud(self, outputs, k):
        step = outputs.step(f"cloud_{k}")
        if step["status"] == "timeout":
            return None, f"select_grasp {step['error']} (the limit is {self.probe_timeout:g} s)"
        if step["status"] != "ok":
            return None, f"select_grasp raised {step['error']}"
        try:
            a = outputs.arrays(f"cloud_{k}")
            X = a["X_WG"].astype(float).reshape(4, 4)
            seconds = float(a["seconds"])
            none = bool(a["none"])
        except (OutputError, KeyError, ValueError) as e:
            return None, f"its output could not be read ({e})"
        if seconds > CALL_SECONDS:
            return None, f"select_grasp took {seconds:.0f} s (at most {CALL_SECONDS:g} s a call)"
        return (None if none else X), ""

    def _grade_clearing(self, outputs, refs, judged):
        skipped = outputs.info("sim_skipped")
        if skipped:
            why = ", ".join(str(w) for w in skipped)[:300]
            return self.result(
                "clearing",
                0.0,
                "Not simulated: on every stored cloud your grasp can hold nothing "
                f"({why}), so in the simulation it would clear nothing; fix the checks "
                "above first (the simulation runs once a grasp comes from above with "
                "points between its pads).",
                {**LEADERBOARD, "value": 0.0},
            )
        total, ref_total, lines, hints = 0, 0, [], set()
        for k in range(SIM_RUNS):
            ref = int(refs[f"reference/sim_{k}"])
            ref_total += ref
            step = outputs.step(f"sim_{k}")
            if step["status"] != "ok":
                lines.append(f"pile {k + 1}: the run {step['status']}: {step['error'][:400]}")
                continue
            try:
                a = outputs.arrays(f"sim_{k}")
                cleared = int(np.clip(int(a["cleared"]), 0, 6))
                outcomes = [int(o) for o in np.asarray(a["outcomes"]).reshape(-1)[:64]]
            except (OutputError, KeyError, ValueError, TypeError) as e:
                lines.append(f"pile {k + 1}: its record could not be read ({e})")
                continue
            total += cleared
            names = [OUTCOMES[o] if 0 <= o < len(OUTCOMES) else "other" for o in outcomes]
            lines.append(
                f"pile {k + 1}: {cleared} object(s) in bin2 by t = {SIM_TIME:g} s (the course's "
                f"selection: {ref}); attempts: " + (", ".join(names) or "none")
            )
            hints |= set(names)
        fraction = total / ref_total if ref_total else 0.0
        measure = {**LEADERBOARD, "value": float(total)}
        if fraction >= 1.0:
            return self.result("clearing", 1.0, "\n".join(lines), measure)
        lines += [_OUTCOME_HINTS[h] for h in _OUTCOME_HINTS if h in hints]
        return self.result("clearing", fraction, "\n".join(lines), measure)


_OUTCOME_HINTS = {
    "blocked": "blocked: the arm cannot reach your grasp (its IK failed): lean the approach "
    "away from the robot's base (base_xy) on bin1's far side, and return another grasp "
    "next time (`avoid` holds where grasps failed)",
    "ik_infeasible": "ik_infeasible: no clear path to your grasp: keep the gripper clear of the "
    "walls and the pile",
    "grasp_missed": "grasp_missed: the fingers closed on nothing: grasp the points of an object, "
    "between the pads",
    "slipped": "slipped: what was grasped slipped out during the lift: close square to the faces "
    "the pads touch, deep enough, near the middle of what is held",
    "no_grasp": "no_grasp: select_grasp returned None with objects in the bin",
    "stage_timeout": "stage_timeout: the arm was blocked on the way (it came down on the pile or "
    "a wall)",
}


def _signature_problem(fn) -> str:
    """What is wrong with the student's function's signature, or ''."""
    try:
        inspect.signature(fn).bind(*range(6))
    except TypeError as e:
        return (
            f"select_grasp cannot be called with the six arguments CloudPick gives ({e}); keep "
            "the notebook's signature: select_grasp(p_W, normals_W, walls_W, floor_z, "
            "base_xy, avoid)"
        )
    except ValueError:
        return ""
    return ""


EXERCISE = ClutterGraspExercise()
