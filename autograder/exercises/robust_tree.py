"""Exercise integration/robust_tree: a stowing tree that recovers from the knock-out by itself.

The student writes `MakeRobustStowingTree(robot_model, object, shelf)`, a function returning a
py_trees tree built from the course's behaviours (`manipulation.planning.behaviors`: the
conditions On, Holding, Reachable, ..., the actions Pick, Place, OpenDoor, MoveHome) and
py_trees' composites and decorators, that stows `object` on `shelf`: the tree of thesis fig. 5-1
made robust. It may not use the course's tree builders (`forbidden`).

The grader ticks the tree in the ground-truth stowing diagram (thesis fig. 6-3;
BuildGroundTruthPlanningDiagram) as chapter 4's `run_stowing` does, with one difference that is
the point of the exercise: the tree is run once, as a robot runs a plan (PlanExecutor), so the
root's first FAILURE ends the run. In `run_stowing` the BehaviorTree System ticks a failed root
again, which is a retry from outside the tree; here the tree must recover inside itself.

Scenes (the common ones are stored in `autograder/inputs/robust_tree.npz`; a student's variant
draws its own, see `variant_inputs`):
- `done`: the can already standing on the shelf, the doors open, the arm at home: the tree must
  report SUCCESS from its first tick, without moving (1 s);
- `shut`: both doors shut, the can at a seeded spot of the table (`stowing_scenario(seed)`), no
  disturbance: the tree must open a door (with the gripper empty) and go on to pick the can; the
  run ends there, at the first Pick with a door open (the rest of the task is `knock`'s, and the
  door alone takes most of the grade's simulated time);
- `knock`: place_behaviour's snapshot (the arm holding the lifted can, the doors open), and the
  can knocked out of the gripper back onto the table (`KnockOut`: at a seeded stage of Place and
  a seeded spot): the tree must pick it up again and stow it.
Each scene has the can, the sugar box and the mustard bottle only (OBJECTS). Each long scene ends
at the root's first FAILURE, LATE_CAP after the reference's time, or when it is decided (`shut`:
the pick; `knock`: SUCCESS, and SETTLE more to see that done stays done).

The reference implementation (`ReferenceStowingTree`, fig. 5-1 with its pick-and-place branch
retried) is not simulated by the probe: its times on the common scenes are constants
(robust_tree_scenes.REFERENCE_TIMES; `record_reference_times` measures them again), and a
variant's are simulated when the variant is made (in a child process, cached beside the
references). The scenes, the reference tree and the runs are in robust_tree_scenes.py.
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

from autograder import paths
from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.robust_tree_scenes import (
    DONE_TIME,
    DOOR,
    LATE_CAP,
    MAX_TEXT,
    MAX_TIME,
    OTHER_SHELF,
    PLACE_STAGES,
    SCALARS,
    SCENES,
    SETTLE,
    SHELF,
    SOUP,
    STATUS,
    STATUS_NAMES,
    SURFACES,
    TIME_OK,
    TIME_ZERO,
    ReferenceStowingTree,
    _make_inputs,
    draw_scenes,
    record_reference_times,
    run_scene,
)

__all__ = ["EXERCISE", "PLACE_STAGES", "SETTLE", "SURFACES", "draw_scenes", "run_scene"]


# --- The exercise -------------------------------------------------------------------------------


class RobustTreeExercise(Exercise):
    name = "integration/robust_tree"
    title = "A stowing tree that recovers by itself"
    student_object = "MakeRobustStowingTree"
    kind = "function"
    signature = "MakeRobustStowingTree(robot_model, object, shelf)"
    forbidden = (
        "manipulation.planning.stowing.MakeStowingTree",
        "manipulation.planning.stowing.MakePaBtStowingTree",
        "manipulation.planning.stowing.MakeFeedForwardStowingTree",
        "manipulation.planning.pa_bt.grow_tree",
        "manipulation.planning.strips.feed_forward_tree",
        "autograder.exercises.robust_tree_scenes.ReferenceStowingTree",
    )
    input_sets = ("robust_tree",)
    varies = True
    heavy_variant = True  # its reference times are simulated: made in a child process
    variant_note = (
        "per student: where the can stands on the table in the shut-doors scene, and at which "
        "stage of Place and onto which spot of the table the can is knocked out; the scene "
        "with the can already on the shelf, and the arm's start in the knock-out scene, are "
        "the same for everyone"
    )
    todo = (
        "build and return the stowing tree from the course's behaviours (On, Holding, "
        "Reachable, OpenDoor, Pick, Place, ...) and py_trees' composites, so that it opens a "
        "door when the shelf is shut, and picks the can again when it is knocked out of the "
        "gripper, without its root ever reporting FAILURE"
    )
    checks = (
        CheckSpec(
            "tree",
            1.0,
            "MakeRobustStowingTree(robot_model, object, shelf) returns a py_trees tree with a "
            "Pick of the object and a Place of it on the shelf (for another shelf too), each "
            "behaviour in one place",
        ),
        CheckSpec(
            "done",
            1.0,
            "the can already on the shelf: SUCCESS from the first tick, the arm still",
        ),
        CheckSpec(
            "shut_doors",
            2.5,
            "both doors shut: the tree opens a door, with the gripper empty, and goes on to "
            "pick the can",
        ),
        CheckSpec(
            "recovers",
            4.0,
            "the can knocked out of the gripper on its way to the shelf: the tree picks it "
            "again and stows it, its root never reporting FAILURE",
        ),
        CheckSpec(
            "time",
            1.5,
            "the pick after the door, and the SUCCESS after the knock-out, no more than 2 s "
            "after the reference's (none from 12 s later)",
        ),
    )
    notebook_timeout = 400.0
    probe_timeout = 200.0  # s for one scene (its simulation, on a loaded machine), or the tree

    # --- inputs, variants and references --------------------------------------------------------
    def make_input_sets(self):
        return {"robust_tree": _make_inputs}

    def variant_inputs(self):
        """This student's scenes (drawn from the secret and the id) and the reference's times on
        them: simulated the first time, then read from the cache beside the references."""
        from autograder.exercises.secrets import variant_secret
        from autograder.references import npz_bytes

        seed = self.variant_seed(variant_secret())
        digest = hashlib.sha256(f"{self.name}:{self.variant}:{seed}".encode()).hexdigest()[:20]
        cache = paths.REFERENCES / "variants" / f"{self.slug}--{digest}-inputs.npz"
        if cache.exists():
            with np.load(cache, allow_pickle=False) as f:
                return {k: f[k] for k in f.files}
        for attempt in range(5):  # a scene the reference cannot stow is drawn again
            arrays = draw_scenes(seed, attempt)
            times = record_reference_times(arrays)
            if all(np.isfinite(t) for t in times.values()):
                for scene, t in times.items():
                    arrays[f"reference/{scene}"] = np.array(t, dtype=float)
                cache.parent.mkdir(parents=True, exist_ok=True)
                tmp = cache.with_name(f".{cache.name}.{os.getpid()}.tmp")
                tmp.write_bytes(npz_bytes(arrays))
                tmp.replace(cache)  # (two graders making it at once write the same bytes)
                return arrays
        raise RuntimeError(f"no scenes for student {self.variant!r} that the reference stows")

    def reference(self):
        return ReferenceStowingTree

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        import logging

        # The behaviours log every refusal as a warning; the checks say what matters.
        logging.getLogger("manipulation.planning").setLevel(logging.ERROR)
        if student is ReferenceStowingTree:
            # Its times are inputs (measured when they were made: see the module docstring).
            report.step(
                "reference",
                lambda: report.save(
                    "reference",
                    {s: np.asarray(inputs[f"reference/{s}"], float) for s in ("shut", "knock")},
                ),
                self.probe_timeout,
            )
            return
        if (
            report.step(
                "tree",
                lambda: self._tree(student, report),
                self.probe_timeout,
                gate_on_not_implemented=True,
            )
            is None
            or report.data["gate"]
        ):
            return
        for scene in SCENES:
            cap = MAX_TIME
            if scene != "done":
                cap = min(MAX_TIME, float(inputs[f"reference/{scene}"]) + LATE_CAP)
            report.step(
                scene,
                lambda scene=scene, cap=cap: self._scene(student, inputs, scene, cap, report),
                self.probe_timeout,
            )

    def _tree(self, student, report):
        """The student's tree, built for the shelf and for another: what it is made of."""
        import py_trees

        from manipulation.planning.behaviors import On, Pick, Place, RobotModel
        from manipulation.tasks.stowing import stowing_scenario

        robot = RobotModel(stowing_scenario())
        arrays = {}
        for key, shelf in (("shelf", SHELF), ("other", OTHER_SHELF)):
            root = student(robot, SOUP, shelf)
            if not isinstance(root, py_trees.behaviour.Behaviour):
                raise TypeError(
                    f"MakeRobustStowingTree(robot_model, object, shelf) returned a "
                    f"{type(root).__name__}, not a py_trees behaviour (the tree's root)"
                )
            nodes = []
            for b in root.iterate():
                nodes.append(b)
                if len(nodes) > 500:
                    raise ValueError("the tree has more than 500 behaviours")
            places = [b for b in nodes if isinstance(b, Place)]
            arrays[f"{key}/nodes"] = len(nodes)
            arrays[f"{key}/unique"] = int(len({id(b) for b in nodes}) == len(nodes))
            arrays[f"{key}/place"] = sum(
                b.object == SOUP and b.surface.name == shelf for b in places
            )
            arrays[f"{key}/place_other"] = sum(b.surface.name != shelf for b in places)
            arrays[f"{key}/pick"] = sum(isinstance(b, Pick) and b.object == SOUP for b in nodes)
            arrays[f"{key}/on"] = sum(
                isinstance(b, On) and b.object == SOUP and b.surface == shelf for b in nodes
            )
            if key == "shelf":
                report.info("tree", py_trees.display.unicode_tree(root)[:MAX_TEXT])
        report.save("tree", {k: np.array(v) for k, v in arrays.items()})
        return True

    def _scene(self, student, inputs, scene, cap, report):
        arrays, info = run_scene(student, inputs, scene, max_time=cap)
        for key, text in info.items():
            report.info(f"{scene}/{key}", text)
        report.save(scene, arrays)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        arrays = outputs.arrays("reference")
        return {f"{s}/t": arrays[s] for s in ("shut", "knock")}

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        tree, problem = self._load(outputs, "tree")
        results = [self._grade_tree(tree, problem, outputs)]
        if tree is None:
            why = f"Not graded: {problem}"
            return results + [self.result(c.name, 0.0, why) for c in self.checks[1:]]
        scenes = {s: self._load(outputs, s) for s in SCENES}
        results.append(self._grade_done(scenes["done"], outputs))
        results.append(self._grade_shut(scenes["shut"], outputs))
        results.append(self._grade_knock(scenes["knock"], outputs, inputs))
        results.append(self._grade_time(scenes, refs))
        return results

    def _load(self, outputs, step_name):
        """(arrays, "") of a step, or (None, why not); every array validated (scalars)."""
        step = outputs.step(step_name)
        if step["status"] == "missing" and outputs.step("tree")["status"] != "ok":
            return None, "not run, because building your tree failed: " + _hint(
                outputs.step("tree")["error"]
            )
        if step["status"] != "ok":
            what = "ran out of time" if step["status"] == "timeout" else "failed"
            return None, f"the {step_name} scene {what}: {_hint(step['error'])}"
        try:
            arrays = outputs.arrays(step_name)
        except OutputError as e:
            return None, f"its output: {e}"
        required = TREE_KEYS if step_name == "tree" else SCALARS
        for key in required:
            value = arrays.get(key)
            if value is None or value.shape != () or not np.isfinite(value) and "t_" not in key:
                return None, f"its output '{key}' is missing or not a number"
        return {k: float(arrays[k]) for k in required}, ""

    def _grade_tree(self, tree, problem, outputs):
        if tree is None:
            return self.result("tree", 0.0, f"Not graded: {problem}")
        lines, score = [], 0.4
        if tree["shelf/unique"] and tree["other/unique"]:
            score += 0.2
        else:
            lines.append(
                "Likely mistake: one behaviour instance sits in two places of your tree (a "
                "py_trees behaviour has one parent): make a new condition or action for each "
                "place, e.g. Holding(object, robot_model) twice, not one `holding` reused"
            )
        if tree["shelf/place"] >= 1 and tree["shelf/pick"] >= 1:
            score += 0.2
        else:
            lines.append(
                f"your tree for ({SOUP}, {SHELF}) has "
                f"{int(tree['shelf/pick'])} Pick(robot_model, object) and "
                f"{int(tree['shelf/place'])} Place(robot_model, object, shelf): it needs both"
            )
        if tree["other/place"] >= 1 and not tree["other/place_other"]:
            score += 0.2
        else:
            lines.append(
                f"built for the shelf '{OTHER_SHELF}', your tree does not put the object "
                "there: build it from the arguments `object` and `shelf`, not from names "
                "written into the function"
            )
        if score >= 1.0 - 1e-9:
            return self.result("tree", 1.0, "a py_trees tree with Pick and Place of the object")
        return self.result("tree", score, "\n".join(lines))

    def _grade_done(self, loaded, outputs):
        arrays, problem = loaded
        if arrays is None:
            return self.result("done", 0.0, f"Not graded: {problem}")
        first, status = int(arrays["first_status"]), int(arrays["status"])
        still = arrays["plans"] == 0 and arrays["moved"] < 0.01
        if first == STATUS["SUCCESS"] and status == STATUS["SUCCESS"] and still:
            return self.result("done", 1.0, "SUCCESS from the first tick, the arm still")
        lines = [
            f"with the can already on the {SHELF}, your tree's root was "
            f"{STATUS_NAMES.get(first, first)} after its first tick and "
            f"{STATUS_NAMES.get(status, status)} after {DONE_TIME:g} s"
            + ("" if still else f", and it sent {int(arrays['plans'])} motion plan(s)")
        ]
        if not still or first != STATUS["SUCCESS"]:
            lines.append(
                "Likely mistake: your tree does not check first whether the task is done: "
                "make its root a Selector without memory whose first child is On(object, "
                "shelf)?, so that a stowed can is left where it is (a sequence of actions "
                "alone picks it up again)"
            )
        failure = outputs.info("done/failure", "")
        if failure:
            lines.append(f"(what failed: {failure})")
        return self.result("done", 0.0, "\n".join(lines))

    def _outcome(self, arrays):
        """(stowed: SUCCESS with the can on the shelf, on the shelf, the state's words)."""
        on = int(arrays["on"])
        on_shelf = on == SURFACES.index(SHELF)
        success = bool(np.isfinite(arrays["t_success"]))
        where = SURFACES[on] if 0 <= on < len(SURFACES) else "no surface (in the gripper?)"
        status = STATUS_NAMES.get(int(arrays["status"]), "?")
        return success and on_shelf, on_shelf, where, status

    def _tail(self, outputs, scene) -> list[str]:
        failure = outputs.info(f"{scene}/failure", "")
        tree = outputs.info(f"{scene}/tree", "")
        lines = [f"(what failed: {failure})"] if failure else []
        if tree:
            lines.append("your tree at the end:\n" + str(tree)[:MAX_TEXT])
        return lines

    def _grade_shut(self, loaded, outputs):
        arrays, problem = loaded
        if arrays is None:
            return self.result("shut_doors", 0.0, f"Not graded: {problem}")
        opened = bool(np.isfinite(arrays["t_door"]))
        status = STATUS_NAMES.get(int(arrays["status"]), "?")
        if np.isfinite(arrays["t_pick"]) and status != "FAILURE":
            return self.result(
                "shut_doors",
                1.0,
                f"a door open at t = {arrays['t_door']:.1f} s, and the tree went on to pick "
                f"the can at t = {arrays['t_pick']:.1f} s",
            )
        failure = str(outputs.info("shut/failure", ""))
        lines = [
            f"both doors shut: your tree ended {status} at t = {arrays['t_end']:.1f} s, "
            + (
                f"a door open since t = {arrays['t_door']:.1f} s but no Pick after it"
                if opened
                else "both doors still shut"
            )
        ]
        if "shut in the cabinet" in failure:
            lines.append(
                "Likely mistake: no branch of your tree opens a door: Place refuses a shelf "
                "behind shut doors. Before the pick, make the shelf reachable: a Selector "
                "(with memory) of Reachable(shelf)? and OpenDoor(door)"
            )
        elif "gripper is not empty" in failure:
            lines.append(
                "Likely mistake: your tree picks the can before it opens the door, and "
                "OpenDoor needs the gripper free for the handle: open the door first, then "
                "pick"
            )
        elif "would hit" in failure:
            lines.append(
                f"an object on the table stands in that door's swing: open the other one ({DOOR})"
            )
        lines += self._tail(outputs, "shut")
        return self.result("shut_doors", 0.5 if opened else 0.0, "\n".join(lines))

    def _grade_knock(self, loaded, outputs, inputs):
        arrays, problem = loaded
        if arrays is None:
            return self.result("recovers", 0.0, f"Not graded: {problem}")
        stage = PLACE_STAGES[int(np.clip(int(inputs["knock/stage"]), 0, len(PLACE_STAGES) - 1))]
        if not np.isfinite(arrays["t_knocked"]):
            return self.result(
                "recovers",
                0.0,
                "\n".join(
                    [
                        f"the can was never knocked out: the grader does it when the course's "
                        f"Place(robot_model, object, shelf) enters its '{stage}' stage, and "
                        "your tree's never did (use the course's Place, for the object held)"
                    ]
                    + self._tail(outputs, "knock")
                ),
            )
        stowed, on_shelf, where, status = self._outcome(arrays)
        knocked = f"knocked out at t = {arrays['t_knocked']:.1f} s (Place's '{stage}')"
        if stowed:
            return self.result(
                "recovers",
                1.0,
                f"{knocked}, picked again, and SUCCESS at t = {arrays['t_success']:.1f} s with "
                f"the can on the {SHELF}",
            )
        lines = [
            f"{knocked}: your tree ended {status} at t = {arrays['t_end']:.1f} s, the can "
            f"on the {where}"
        ]
        if not arrays["repicked"] and status == "FAILURE":
            if arrays["place_failures"] >= 2:
                lines.append(
                    "Likely mistake: your tree tried Place again, but not Pick: Place cannot "
                    "go on without the can in the gripper. Retry the whole pick-and-place "
                    "branch (Holding(object)? | Pick, then Place), so that the next attempt "
                    "finds Holding false and picks the can from where it fell"
                )
            else:
                lines.append(
                    "Likely mistake: nothing in your tree tries again when Place fails, so "
                    "the failure reaches the root, as it does for a feed-forward plan. The "
                    "grader runs your tree once, as a robot runs a plan: the root's FAILURE "
                    "is final. Make the pick-and-place branch try again inside the tree "
                    "(e.g. py_trees.decorators.Retry around it), and let its conditions "
                    "(Holding(object)? | Pick) decide what the next attempt does"
                )
        elif on_shelf:
            lines.append(
                "the can is on the shelf, but your tree did not report SUCCESS: end with "
                "On(object, shelf)? true and the root succeeding"
            )
        lines += self._tail(outputs, "knock")
        fraction = 0.6 if on_shelf else 0.4 if arrays["repicked"] else 0.0
        return self.result("recovers", fraction, "\n".join(lines))

    def _grade_time(self, scenes, refs):
        parts, lines, slow = [], [], False
        for scene, label, key in (
            ("shut", "doors shut, the pick after the door", "t_pick"),
            ("knock", "knock-out, SUCCESS", "t_success"),
        ):
            arrays, _ = scenes[scene]
            ref = float(refs[f"{scene}/t"])
            done = arrays is not None and (
                self._outcome(arrays)[0]
                if scene == "knock"
                else np.isfinite(arrays["t_pick"]) and int(arrays["status"]) != STATUS["FAILURE"]
            )
            if not done:
                parts.append(0.0)
                lines.append(f"{label}: not done")
                continue
            late = float(arrays[key]) - ref
            slow = slow or late > TIME_OK
            parts.append(float(np.clip((TIME_ZERO - late) / (TIME_ZERO - TIME_OK), 0, 1)))
            lines.append(f"{label}: t = {arrays[key]:.1f} s (the reference: {ref:.1f} s)")
        fraction = float(np.mean(parts))
        if slow:
            lines.append(
                "a slower tree runs motions the task does not need (e.g. MoveHome between "
                "the actions), or waits for something before acting"
            )
        return self.result("time", fraction, "\n".join(lines))


TREE_KEYS = tuple(
    f"{k}/{x}"
    for k in ("shelf", "other")
    for x in ("nodes", "unique", "place", "place_other", "pick", "on")
)


def _hint(error: str) -> str:
    if "returned a" in error and "not a py_trees" in error:
        return error + " - return the tree's root"
    if "TypeError" in error and "argument" in error:
        return error + " - keep the signature MakeRobustStowingTree(robot_model, object, shelf)"
    return error


EXERCISE = RobustTreeExercise()
