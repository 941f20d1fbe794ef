"""Exercise planning/place_behaviour: write the Place behaviour of the stowing tree.

The student writes `Place(robot_model, object, surface)`, a py_trees behaviour (an `Action` of
`manipulation.planning.behaviors`, as the course's `Place`) that puts the held object down on a
shelf of the cabinet: it refuses (FAILURE, the arm held still) when the object is not in the
gripper or the shelf is shut; else it picks the first free spot on the shelf (the notebook's
`free_spots`), works out the gripper's poses of the place motion (pre-place in front of the
shelf, entry with the object PLACE.entry_height above the shelf, release at
PLACE.release_height), and runs the stages transit, enter, lower, release (the fingers open,
the arm still), retreat. The notebook gives the IK and path planning (`plan_place`); the
student writes `start`, `place_poses`, `during` and `next_stage`. It is graded against
`manipulation.planning.behaviors.Place` (which the student's may not use).

The start is the moment the stowing task's Pick has lifted the soup can (a snapshot of the
reference run of `run_stowing()`, stored in `autograder/inputs/place_behaviour.npz`: the arm's
joints, the finger width and the can's pose; both doors open).

Scenarios:
- `unit_held`, `unit_not_held`, `unit_shut`: the student's Place ticked once on a blackboard
  written by hand (the snapshot; the can on the table and the gripper empty; the doors reported
  shut): what it returns and the plan and gripper command it writes;
- `unit_poses`: the student's place_poses for a spot on the shelf, from the snapshot: where
  each pose puts the can (its bottom above the shelf, its centre from the spot), the
  approach's direction, how far the pre-place keeps the can out of the cabinet (checked against
  the numbers the exercise states, PLACE.release_height and PLACE.entry_height; the course's
  Place, which plans in one method, has no place_poses);
- `stow`: the ground-truth stowing diagram (thesis fig. 6-3; BuildGroundTruthPlanningDiagram)
  from the snapshot, with the reactive stowing tree of fig. 5-1 ticking the student's Place in
  place of the course's, until the tree's SUCCESS (and half a second more), its FAILURE, or
  16 s of simulated time. Recorded: when the fingers open and how high the can's bottom is
  above the shelf then, every plan the tree published and whether the runner took it, the
  can's final pose and the surface it rests on, the time of SUCCESS.
"""

from __future__ import annotations

import types

import numpy as np

from autograder.checks import cm
from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.behaviour_records import (
    PLAN_KINDS,
    STATUS,
    STATUS_NAMES,
    gate_unless_behaviour_class,
    plan_record,
    status_code,
)
from autograder.probe import refuse_forbidden_instance

SOUP = "005_tomato_soup_can"
SUGAR = "004_sugar_box"  # the bottom shelf's other object: where it stands decides the spot
# A student's variant: the sugar box at a random spot of the bottom shelf (W, m), clear of its
# walls and behind the row the can is put in, and the can at a random spot of the table.
VARIANT_SUGAR_REGION = ((0.90, 0.97), (-0.20, 0.20))
VARIANT_SPOT_Y = (-0.20, 0.20)  # m: where on the shelf's row `unit_poses`' spot is, per student
SHELF = "bottom_shelf"
TICK = 0.1  # s, the tree's tick period
CHECK = 0.02  # s between the probe's looks at the diagram, 10 ms after each tick
MAX_TIME = 16.0  # s of simulated time
SETTLE = 0.5  # s simulated after SUCCESS
# The snapshot: the reference run of run_stowing() (seed 0) at Place's first tick, after Pick's
# lift (see `record_snapshot`).
SNAPSHOT_Q = [0.2824126, 0.4336459, 0.0301045, -1.9644928, -1.046981, 0.9640399, -0.9627353]
SNAPSHOT_WSG = 0.0659735
SNAPSHOT_SOUP_XYZ = [0.5012039, -0.0504822, 0.1874485]
SNAPSHOT_SOUP_RPY_DEG = [-89.83279, 0.16378, 0.33056]
# Where the can stands on the table in the shipped scenario (for `unit_not_held`).
TABLE_SOUP_XYZ = [0.50, -0.05, 0.0385]
# The spot on the shelf (W, m) that `unit_poses` asks place_poses for: where the course's Place
# puts the can.
SPOT_XY = (0.829, -0.059)
# Release: full credit for the can's bottom within these of the shelf (m) when the fingers open,
# none beyond the outer bounds.
RELEASE_OK = (-0.003, 0.010)
RELEASE_ZERO = (-0.012, 0.018)
STILL_SPEED = 0.1  # rad/s (norm of the joint velocities): the arm is still
POSE_OK, POSE_ZERO = 0.01, 0.05  # m, of the final position
TILT_OK, TILT_ZERO = 5.0, 30.0  # deg, of the final orientation (the can's axis)
TIME_OK, TIME_ZERO = 1.0, 6.0  # s later than the reference's SUCCESS
UNITS = ("unit_held", "unit_not_held", "unit_shut")
# The shapes of the probe's arrays (None: any length); every other array is a scalar.
SHAPES = {
    "q": (7,),
    "plan_start": (7,),
    "plan_end": (7,),
    "X_WO": (4, 4),
    "published": (None, 3),
    "release": (5,),
    "bottoms": (3,),
    "centres": (3, 2),
}


def _make_snapshot() -> dict:
    return {
        "snapshot/q": np.array(SNAPSHOT_Q),
        "snapshot/wsg": np.array(SNAPSHOT_WSG),
        "snapshot/soup_xyz": np.array(SNAPSHOT_SOUP_XYZ),
        "snapshot/soup_rpy_deg": np.array(SNAPSHOT_SOUP_RPY_DEG),
    }


def record_snapshot(scenario=None) -> dict:
    """The snapshot of `scenario` (a stowing scenario; None: run_stowing()'s, whose snapshot
    the constants above are): its ground-truth stowing diagram run until the course's Place
    issues its first plan. RuntimeError if Place has not started by MAX_TIME (the Pick failed).
    (`references` does not run it for the common inputs: the constants are the inputs.)"""
    from pydrake.math import RollPitchYaw
    from pydrake.systems.analysis import Simulator

    from manipulation.integration import BuildGroundTruthPlanningDiagram
    from manipulation.planning.behaviors import Place
    from manipulation.planning.stowing import MakeStowingTree
    from manipulation.tasks.stowing import stowing_scenario

    built = BuildGroundTruthPlanningDiagram(scenario or stowing_scenario(), MakeStowingTree)
    simulator = Simulator(built.diagram)
    place = next(b for b in built.behavior_tree.root().iterate() if isinstance(b, Place))
    t = 0.0
    while place.stage is None:
        if t > MAX_TIME:
            raise RuntimeError("the course's stowing tree had not picked the can by MAX_TIME")
        t += TICK
        simulator.AdvanceTo(t)
    station_context, _ = built.subcontexts(simulator.get_context())
    X = built.pose_bundle.GetOutputPort("pose_bundle").Eval(
        built.pose_bundle.GetMyContextFromRoot(simulator.get_context())
    )[SOUP]
    return {
        "q": built.station.GetOutputPort("iiwa_position_measured").Eval(station_context),
        "wsg": built.station.GetOutputPort("wsg_state_measured").Eval(station_context)[0],
        "xyz": X.translation(),
        "rpy_deg": RollPitchYaw(X.rotation()).vector() * 180 / np.pi,
    }


def spot_xy(inputs) -> np.ndarray:
    """The spot (W, m) that `unit_poses` asks place_poses for: SPOT_XY, or a variant's."""
    return np.asarray(inputs.get("scene/spot_xy", SPOT_XY), dtype=float).reshape(2)


def stowing_scene(sugar_xy=None, soup_seed: int | None = None):
    """The stowing scenario (cabinet, both doors open, no cameras), the sugar box on the bottom
    shelf at `sugar_xy` (None: where the shipped scenario has it), the can at the spot of the
    table that `soup_seed` draws (None: the shipped spot)."""
    from manipulation.station import Pose
    from manipulation.tasks.stowing import stowing_scenario

    scenario = stowing_scenario(seed=soup_seed)
    for m in scenario.manipulands:
        if m.model == SUGAR and sugar_xy is not None:
            m.pose = Pose(xyz=[*map(float, sugar_xy), m.pose.xyz[2]], rpy_deg=m.pose.rpy_deg)
    return scenario


def snapshot_scenario(inputs: dict):
    """The stowing scene of the inputs (the common one, or a student's variant's: `stowing_scene`)
    at the snapshot."""
    import dataclasses

    from manipulation.station import Pose

    scenario = stowing_scene(inputs.get("scene/sugar_xy"))
    scenario = dataclasses.replace(
        scenario,
        iiwa_initial_position=[float(x) for x in inputs["snapshot/q"]],
        wsg_initial_position=float(inputs["snapshot/wsg"]),
    )
    for m in scenario.manipulands:
        if m.model == SOUP:
            m.pose = Pose(
                xyz=[float(x) for x in inputs["snapshot/soup_xyz"]],
                rpy_deg=[float(x) for x in inputs["snapshot/soup_rpy_deg"]],
            )
            m.random_pose = None
    return scenario


def _home(robot_model):
    """The course's home (the cabinet setup's start), not the snapshot's arm."""
    from manipulation.station import DEFAULT_IIWA_POSITION

    robot_model.q_home = np.array(DEFAULT_IIWA_POSITION["cabinet"], dtype=float)
    return robot_model


class PlaceBehaviourExercise(Exercise):
    name = "planning/place_behaviour"
    title = "Putting the can on the shelf: the Place behaviour"
    student_object = "Place"
    kind = "behaviour"
    signature = "Place(robot_model, object, surface)"
    forbidden = ("manipulation.planning.behaviors.Place",)
    input_sets = ("place_behaviour",)
    varies = True
    heavy_variant = True  # rendered or simulated: made in a child process
    variant_note = (
        "the stowing scene is drawn per student: where the can stands on the table (so where "
        "the arm holds it when Place starts) and where the sugar box stands on the bottom "
        "shelf (so which of the shelf's two first spots the can goes to), and the spot that "
        "place_poses is asked for; the refusals' situations are the same for everyone"
    )

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        seed = self.variant_seed(variant_secret())
        for attempt in range(10):  # a scene whose Pick fails is drawn again (deterministically)
            rng = np.random.default_rng((seed, attempt))
            sugar = [rng.uniform(*VARIANT_SUGAR_REGION[0]), rng.uniform(*VARIANT_SUGAR_REGION[1])]
            try:
                snap = record_snapshot(stowing_scene(sugar, int(rng.integers(1 << 31))))
            except RuntimeError:
                continue
            return {
                "snapshot/q": np.asarray(snap["q"], dtype=float),
                "snapshot/wsg": np.array(float(snap["wsg"])),
                "snapshot/soup_xyz": np.asarray(snap["xyz"], dtype=float),
                "snapshot/soup_rpy_deg": np.asarray(snap["rpy_deg"], dtype=float),
                "scene/sugar_xy": np.array(sugar),
                "scene/spot_xy": np.array([SPOT_XY[0], rng.uniform(*VARIANT_SPOT_Y)]),
            }
        raise RuntimeError(f"no stowing scene for student {self.variant!r} in which Pick works")

    todo = (
        "write Place's start (refuse when the object is not held or the shelf is shut; "
        "else choose a spot, plan, and issue the first stage), place_poses (the gripper's "
        "poses of the place motion), during and next_stage (the stages transit, enter, "
        "lower, release, retreat)"
    )
    checks = (
        CheckSpec(
            "refuses",
            1.5,
            "FAILURE, and no motion, when the object is not in the "
            "gripper, and when the shelf is shut",
        ),
        CheckSpec(
            "first_tick",
            1.0,
            "with the can in the gripper, the first tick returns "
            "RUNNING and writes a joint-space plan that starts where "
            "the arm is, the fingers still closed",
        ),
        CheckSpec(
            "place_poses",
            1.0,
            "place_poses for a spot: the can's bottom 5 mm (release) "
            "and 20 mm (entry) above the shelf, over the spot, "
            "upright, entering along the shelf's entry direction from "
            "a pre-place clear of its front",
        ),
        CheckSpec(
            "stowed",
            2.5,
            "in the stowing diagram, the tree reports SUCCESS with the can "
            "resting on the bottom shelf, free of the gripper",
        ),
        CheckSpec(
            "release",
            1.5,
            "the fingers open with the arm still and the can's bottom "
            "just above the shelf (-3 mm to 10 mm)",
        ),
        CheckSpec(
            "pose",
            1.0,
            "the can's final pose: within 1 cm of the reference's spot, upright (within 5 degrees)",
        ),
        CheckSpec(
            "plans",
            0.5,
            "the runner takes every plan the tree publishes (none starts away "
            "from the arm, leaves the joint limits or moves too fast)",
        ),
        CheckSpec("time", 1.0, "SUCCESS no more than 1 s after the reference's"),
    )
    probe_timeout = 60.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"place_behaviour": _make_snapshot}

    def reference(self):
        from manipulation.planning.behaviors import Place

        return Place

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        if not gate_unless_behaviour_class(student, report, "class Place(Action)"):
            return
        made = {}

        def construct():
            from manipulation.planning.behaviors import RobotModel

            made["robot"] = _home(RobotModel(snapshot_scenario(inputs)))
            self._make(student, made["robot"], report)
            return True

        if (
            report.step("construct", construct, self.probe_timeout, gate_on_not_implemented=True)
            is None
            or report.data["gate"]
        ):
            return
        for unit in UNITS:
            report.step(
                unit,
                lambda unit=unit: self._unit(student, made["robot"], inputs, unit, report),
                self.probe_timeout,
                gate_on_not_implemented=(unit == "unit_held"),
            )
            if report.data["gate"]:
                return
        report.step(
            "unit_poses",
            lambda: self._place_poses(student, made["robot"], inputs, report),
            self.probe_timeout,
        )
        report.step("stow", lambda: self._stow(student, inputs, report), self.probe_timeout)

    def _make(self, student, robot, report):
        import py_trees

        behaviour = student(robot, SOUP, SHELF)
        if not isinstance(behaviour, py_trees.behaviour.Behaviour):
            raise TypeError(
                f"Place(...) made a {type(behaviour).__name__}, not a py_trees behaviour"
            )
        refuse_forbidden_instance(behaviour, report)
        return behaviour

    def _blackboard(self, robot, inputs, unit):
        """Writes the blackboard by hand for `unit` (the BehaviorTree System's keys and facts);
        returns (q, poses)."""
        import py_trees
        from py_trees.common import Access
        from pydrake.math import RigidTransform, RollPitchYaw

        from manipulation.planning.behaviors import READ_KEYS, WRITE_KEYS, Z_W, object_extent

        plant = robot.plant
        context = plant.CreateDefaultContext()
        poses = {
            n: plant.EvalBodyPoseInWorld(context, robot.object_bodies[n]) for n in robot.objects
        }
        for door in robot.doors:
            poses[door] = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(door))
        q = np.asarray(inputs["snapshot/q"], dtype=float)
        held = unit != "unit_not_held"
        if not held:
            X = poses[SOUP]
            height = object_extent(robot.objects[SOUP], X.rotation(), Z_W)
            poses[SOUP] = RigidTransform(
                RollPitchYaw(np.radians([-90.0, 0.0, 0.0])),
                [TABLE_SOUP_XYZ[0], TABLE_SOUP_XYZ[1], robot.surfaces["table"].z + height / 2],
            )
        on = {
            n: (None if (held and n == SOUP) else robot.resting_on(n, X))
            for n, X in poses.items()
            if n in robot.objects
        }
        bb = py_trees.blackboard.Client(name="autograder")
        for key in dict.fromkeys(READ_KEYS + WRITE_KEYS):
            bb.register_key(key, access=Access.WRITE)
        bb.q, bb.v, bb.tau_external = q, np.zeros(7), np.zeros(7)
        bb.wsg_width = float(inputs["snapshot/wsg"]) if held else 0.1
        bb.wsg_force = 30.0 if held else 0.0
        bb.poses, bb.time = poses, 0.0
        bb.robot_moving = False
        bb.holding = SOUP if held else None
        bb.gripper_empty = not held
        bb.on = on
        bb.door_open = {d: unit != "unit_shut" for d in robot.doors}
        bb.plan_finished = True
        bb.plan, bb.wsg_command = None, 0.0 if held else 0.1
        return bb, q, poses

    def _unit(self, student, robot, inputs, unit, report):
        """Ticks a new Place once on a hand-written blackboard."""
        bb, q, _ = self._blackboard(robot, inputs, unit)
        behaviour = self._make(student, robot, report)
        behaviour.tick_once()
        arrays = {
            "status": np.array(status_code(behaviour.status)),
            "wsg_command": np.array(float(bb.wsg_command)),
            "q": q,
        }
        arrays.update(plan_record(bb.plan, with_end=True))
        report.info(f"{unit}_message", str(getattr(behaviour, "feedback_message", ""))[:600])
        report.save(unit, arrays)

    def _place_poses(self, student, robot, inputs, report):
        """The student's place_poses for the spot (SPOT_XY, or a variant's), from the snapshot:
        where each pose puts the
        can (its bottom above the shelf, its centre from the spot), the approach's direction,
        and how far the pre-place keeps the can out of the cabinet."""
        from pydrake.math import RigidTransform

        from manipulation.planning.behaviors import Z_W, footprint_radius, object_extent

        _, q, poses = self._blackboard(robot, inputs, "unit_poses")
        behaviour = self._make(student, robot, report)
        method = getattr(behaviour, "place_poses", None)
        if not callable(method):
            # The course's Place plans in one method (_plan_spot); the student's is scaffolded.
            report.save("unit_poses", {"kind": np.array(0)})
            return
        X_WG = robot.X_WG(q)
        X_GO = X_WG.inverse() @ poses[SOUP]
        result = method(X_WG, X_GO, spot_xy(inputs))
        if isinstance(result, str):
            report.info("unit_poses_message", result[:600])
            report.save("unit_poses", {"kind": np.array(1)})
            return
        result = tuple(result)
        if len(result) != 3 or not all(isinstance(X, RigidTransform) for X in result):
            raise TypeError(
                "place_poses must return three RigidTransforms (X_pre, X_entry, X_release) or a str"
            )
        s = robot.surfaces[SHELF]
        bottoms, centres = [], []
        for X in result:
            X_WO = X @ X_GO
            p = X_WO.translation()
            bottoms.append(
                p[2] - object_extent(robot.objects[SOUP], X_WO.rotation(), Z_W) / 2 - s.z
            )
            centres.append(p[:2])
        X_pre_O = result[0] @ X_GO
        radius = footprint_radius(robot.objects[SOUP], X_pre_O)
        outside = -(np.dot(X_pre_O.translation() - s.front_W(), s.entry_W) + radius)
        y = result[1].rotation().col(1)
        level = np.array([y[0], y[1], 0.0])
        angle = np.degrees(
            np.arccos(np.clip(level @ s.entry_W / max(np.linalg.norm(level), 1e-9), -1.0, 1.0))
        )
        X_WO = poses[SOUP]
        upright = np.degrees(
            np.arccos(
                np.clip(
                    abs((result[2] @ X_GO).rotation().col(1) @ X_WO.rotation().col(1)), -1.0, 1.0
                )
            )
        )
        half = object_extent(robot.objects[SOUP], X_WO.rotation(), Z_W) / 2
        report.save(
            "unit_poses",
            {
                "kind": np.array(2),
                "bottoms": np.array(bottoms),
                "centres": np.array(centres),
                "outside": np.array(outside),
                "approach_deg": np.array(angle),
                "tilt_deg": np.array(upright),
                "half_height": np.array(half),
            },
        )

    def _stow(self, student, inputs, report):
        import py_trees
        from pydrake.systems.analysis import Simulator

        from manipulation.integration import BuildGroundTruthPlanningDiagram
        from manipulation.planning import PlanData, PlanState
        from manipulation.planning.behavior_tree import BehaviorTree
        from manipulation.planning.behaviors import Z_W, Holding, On, Pick, object_extent

        Selector, Sequence = py_trees.composites.Selector, py_trees.composites.Sequence

        def make_tree(robot):
            _home(robot)
            place = self._make(student, robot, report)
            # The reactive stowing tree (thesis fig. 5-1; stowing.MakeStowingTree), the doors
            # open: its Place is the student's.
            root = Selector(
                "Stow",
                memory=False,
                children=[
                    On(SOUP, SHELF, robot),
                    Sequence(
                        "Pick and place",
                        memory=True,
                        children=[
                            Selector(
                                "Holding or pick",
                                memory=True,
                                children=[Holding(SOUP, robot), Pick(robot, SOUP, grasp="side")],
                            ),
                            place,
                        ],
                    ),
                ],
            )
            return BehaviorTree(root, list(robot.objects), TICK, robot, initial_wsg_position=0.0)

        built = BuildGroundTruthPlanningDiagram(snapshot_scenario(inputs), behavior_tree=make_tree)
        robot, station, bt = built.robot_model, built.station, built.behavior_tree
        simulator = Simulator(built.diagram)
        root = simulator.get_context()
        station_context = station.GetMyContextFromRoot(root)
        tree_context = bt.GetMyContextFromRoot(root)
        runner_context = built.plan_runner.GetMyContextFromRoot(root)
        bundle_context = built.pose_bundle.GetMyContextFromRoot(root)
        shelf_z = robot.surfaces[SHELF].z
        width = float(inputs["snapshot/wsg"])

        def soup():
            return built.pose_bundle.GetOutputPort("pose_bundle").Eval(bundle_context)[SOUP]

        def bottom(X):
            return X.translation()[2] - object_extent(robot.objects[SOUP], X.rotation(), Z_W) / 2

        simulator.Initialize()
        t, t_success, status = 0.0, None, 1
        release = None  # (t, bottom above the shelf, arm speed, wsg command)
        published, last_plan = [], None
        rejected, last_status = [], None
        while t < MAX_TIME - 1e-9:
            t = round(t + (CHECK / 2 if t == 0.0 else CHECK), 6)
            simulator.AdvanceTo(t)
            status = int(bt.GetOutputPort("status").Eval(tree_context)[0])
            command = float(bt.GetOutputPort("wsg_position").Eval(tree_context)[0])
            if release is None and command > width + 0.003:
                v = station.GetOutputPort("iiwa_velocity_estimated").Eval(station_context)
                X = soup()
                half = object_extent(robot.objects[SOUP], X.rotation(), Z_W) / 2
                release = (t, bottom(X) - shelf_z, float(np.linalg.norm(v)), command, half)
            plan = bt.GetOutputPort("plan_data").Eval(tree_context)
            if (
                isinstance(plan, PlanData)
                and plan.plan_id != last_plan
                and plan.plan_type.name != "kNoPlan"
            ):
                last_plan = plan.plan_id
                q = station.GetOutputPort("iiwa_position_measured").Eval(station_context)
                start = plan.q(0.0) if plan.plan_type.name == "kJointSpace" else q
                published.append((t, plan.duration(), float(np.max(np.abs(start - q)))))
            runner_status = built.plan_runner.GetOutputPort("plan_status").Eval(runner_context)
            key = (runner_status.plan_id, runner_status.state)
            if key != last_status:
                last_status = key
                if runner_status.state is PlanState.kRejected:
                    rejected.append(runner_status.message)
            if status == 0 and t_success is None:
                t_success = t
            if status == 2 or (t_success is not None and t >= t_success + SETTLE - 1e-9):
                break
        X = soup()
        on = robot.resting_on(SOUP, X)
        arrays = {
            "t_end": np.array(t),
            "status": np.array(status),
            "t_success": np.array(np.nan if t_success is None else t_success),
            "X_WO": X.GetAsMatrix4(),
            "bottom": np.array(bottom(X) - shelf_z),
            "on": np.array(SURFACES.index(on) if on in SURFACES else -1),
            "n_rejected": np.array(len(rejected)),
            "published": np.array(published, dtype=float).reshape(-1, 3),
        }
        if release is not None:
            arrays["release"] = np.array(release, dtype=float)
        report.info("stow_rejected", [m[:300] for m in rejected[:3]])
        failed = [
            b
            for b in bt.root().iterate()
            if b.status == py_trees.common.Status.FAILURE and b.feedback_message
        ]
        report.info(
            "stow_failure", "; ".join(f"{b.name}: {b.feedback_message}" for b in failed)[:800]
        )
        report.save("stow", arrays)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        refs = {}
        for unit in UNITS:
            for key, value in outputs.arrays(unit).items():
                refs[f"{unit}/{key}"] = value
        for key, value in outputs.arrays("stow").items():
            refs[f"stow/{key}"] = value
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        units = {u: self._load(outputs, u) for u in UNITS}
        stow = self._load(outputs, "stow")
        return [
            self._grade_refuses(units, outputs),
            self._grade_first_tick(units, outputs, inputs),
            self._grade_place_poses(outputs, inputs),
            *self._grade_stow(stow, outputs, refs, inputs),
        ]

    def _load(self, outputs, step_name):
        """(arrays, "") of a step, or (None, why not)."""
        step = outputs.step(step_name)
        construct = outputs.step("construct")
        if step["status"] == "missing" and construct["status"] != "ok":
            return None, (f"not run, because constructing your Place failed: {construct['error']}")
        if step["status"] != "ok":
            what = "ran out of time" if step["status"] == "timeout" else "failed"
            return None, f"it {what}: {step['error']}"
        try:
            arrays = outputs.arrays(step_name)
        except OutputError as e:
            return None, f"its output: {e}"
        required = {"unit_poses": ("kind",)}.get(step_name)
        for key in (
            required or ("status", "plan_kind")
            if step_name.startswith("unit")
            else ("status", "t_end", "t_success", "X_WO", "on", "n_rejected", "published")
        ):
            if key not in arrays:
                return None, f"its output has no '{key}'"
        for key, value in arrays.items():
            shape = SHAPES.get(key, ())
            if value.ndim != len(shape) or any(
                n is not None and n != m for n, m in zip(shape, value.shape, strict=False)
            ):
                return None, f"its output '{key}' has shape {value.shape}, not {shape}"
        return arrays, ""

    def _grade_refuses(self, units, outputs):
        parts, lines = [], []
        for unit, situation in (
            ("unit_not_held", "the can on the table, the gripper empty"),
            ("unit_shut", "the can in the gripper, both doors reported shut"),
        ):
            arrays, problem = units[unit]
            if arrays is None:
                parts.append(0.0)
                lines.append(f"ticked with {situation}: {problem}")
                continue
            status = int(arrays["status"])
            kind = int(arrays["plan_kind"])
            ok_status = status == STATUS["FAILURE"]
            ok_plan = kind in (0, 1)
            parts.append(0.5 * ok_status + 0.5 * (ok_plan and ok_status))
            if ok_status and ok_plan:
                continue
            message = outputs.info(f"{unit}_message", "")
            fix = (
                "check the blackboard's `holding` first: fail (self.fail(reason)) when it is "
                "not your object"
                if unit == "unit_not_held"
                else "check the blackboard's `door_open` for the shelf's doors "
                "(self.surface.doors): fail when every one of them is shut"
            )
            lines.append(
                f"ticked with {situation}, your Place returned "
                f"{STATUS_NAMES.get(status, status)} and wrote "
                f"{PLAN_KINDS.get(kind, '?')} to `plan`"
                + (f" ({message})" if message else "")
                + f": {fix}"
                + (
                    ""
                    if ok_plan
                    else "; a refusal writes None (self.fail does), so that the arm holds still"
                )
            )
        fraction = float(np.mean(parts))
        if fraction >= 1.0:
            return self.result("refuses", 1.0, "FAILURE, holding still, in both situations")
        return self.result("refuses", fraction, "\n".join(lines))

    def _grade_first_tick(self, units, outputs, inputs):
        arrays, problem = units["unit_held"]
        if arrays is None:
            return self.result(
                "first_tick",
                0.0,
                f"Not graded: ticking your Place with the can in the gripper: {problem}",
            )
        status = int(arrays["status"])
        kind = int(arrays["plan_kind"])
        message = outputs.info("unit_held_message", "")
        lines, score = [], 0.0
        if status == STATUS["RUNNING"]:
            score += 0.25
        else:
            lines.append(
                f"your Place returned {STATUS_NAMES.get(status, status)}"
                + (f" ({message})" if message else "")
                + "; with the can held and the shelf open it starts its first stage "
                "and returns RUNNING"
            )
        if kind == 2:
            score += 0.25
            start = arrays.get("plan_start")
            q = np.asarray(inputs["snapshot/q"], dtype=float)  # the arm, as the grader put it
            if start is not None and start.shape == (7,):
                error = float(np.max(np.abs(start.astype(float) - q.astype(float))))
                if error <= 0.05:
                    score += 0.25
                else:
                    lines.append(
                        f"the plan starts {error:.3f} rad from the arm (on some joint); "
                        "the runner refuses a plan that starts more than 0.1 rad away: "
                        "start every plan at the blackboard's `q`"
                    )
        else:
            lines.append(
                f"it wrote {PLAN_KINDS.get(kind, '?')} to `plan`; the first stage "
                "('transit') is a joint-space plan (self.issue(name, plan))"
            )
        command = float(arrays["wsg_command"]) if "wsg_command" in arrays else np.nan
        if np.isfinite(command) and command <= 0.01:
            score += 0.25
        else:
            lines.append(
                f"the gripper command is {command:.3f} m: the fingers must stay "
                "closed on the can (0) until the release"
            )
        if score >= 1.0:
            return self.result(
                "first_tick",
                1.0,
                "RUNNING, a joint-space plan from where the arm is, the fingers closed",
            )
        return self.result("first_tick", score, "\n".join(lines))

    def _grade_place_poses(self, outputs, inputs):
        arrays, problem = self._load(outputs, "unit_poses")
        if arrays is None:
            return self.result(
                "place_poses", 0.0, f"Not graded: calling your place_poses {problem}"
            )
        kind = int(arrays["kind"])
        if kind == 0:
            return self.result(
                "place_poses",
                0.0,
                "your Place has no method place_poses; keep the notebook's (plan_place calls it)",
            )
        if kind == 1:
            return self.result(
                "place_poses",
                0.0,
                (
                    "place_poses refused the spot, with the can held upright at the snapshot ("
                    f"{outputs.info('unit_poses_message', '')}); the can fits on the bottom shelf"
                ),
            )
        try:
            bottoms = arrays["bottoms"].astype(float).reshape(3)
            centres = arrays["centres"].astype(float).reshape(3, 2)
            offsets = np.linalg.norm(centres - spot_xy(inputs), axis=1)
            outside, approach, tilt, half = (
                float(arrays[k]) for k in ("outside", "approach_deg", "tilt_deg", "half_height")
            )
        except (KeyError, ValueError):
            return self.result(
                "place_poses", 0.0, "Not graded: the probe's record of your poses is incomplete"
            )
        lines, score = [], 0.0
        for k, label, want in (
            (2, "release", PLACE.release_height),
            (1, "entry", PLACE.entry_height),
        ):
            h = bottoms[k]
            if abs(h - want) <= 0.003:
                score += 0.25
                continue
            text = (
                f"at the {label} pose the can's bottom is "
                + (f"{cm(h)} above the shelf" if h >= 0 else f"{cm(-h)} below the shelf's top")
                + f"; it should be {cm(want)} above"
            )
            if abs(h - want - half) < 0.004:
                text += (
                    ": the can's centre is a whole can height above that; its centre is "
                    "half its height (object_extent(model, R_WO, Z_W) / 2) above its bottom"
                )
            elif abs(h - want + half) < 0.004:
                text += (
                    ": the can's centre is at the height its bottom should be at; add half "
                    "its height (object_extent(model, R_WO, Z_W) / 2)"
                )
            elif label == "release" and abs(h - PLACE.entry_height) < 0.003:
                text += ": that is the entry height; the release is PLACE.release_height"
            lines.append(text)
        if offsets[1] <= 0.005 and offsets[2] <= 0.005:
            score += 0.2
        else:
            lines.append(
                f"the can's centre is {cm(max(offsets[1], offsets[2]))} from the spot "
                "at the entry or release pose: its centre goes over p_xy (the gripper's "
                "position there is p_O - R_WG p_GO)"
            )
        if outside >= 0.025:
            score += 0.15
        else:
            lines.append(
                f"at the pre-place the can is only {cm(outside)} clear of the shelf's "
                "front edge (or inside it); back out along entry_W until it and 3 cm "
                "more are out"
            )
        if approach <= 5.0 and tilt <= 5.0:
            score += 0.15
        else:
            lines.append(
                f"the gripper's approach (its y, level part) is {approach:.0f} degrees "
                f"from the shelf's entry direction and the can is tilted {tilt:.0f} "
                "degrees: turn the gripper about the vertical only, so that its y "
                "points along entry_W"
            )
        if score >= 1.0 - 1e-9:
            return self.result(
                "place_poses",
                1.0,
                "the can 5 mm and 20 mm above the shelf "
                "over the spot, upright, entering from the "
                "front",
            )
        return self.result("place_poses", score, "\n".join(lines))

    def _grade_stow(self, stow, outputs, refs, inputs):
        arrays, problem = stow
        names = ("stowed", "release", "pose", "plans", "time")
        if arrays is None:
            return [self.result(n, 0.0, f"Not graded: the stowing run {problem}") for n in names]
        t_success = float(arrays["t_success"])
        success = bool(np.isfinite(t_success))
        status = int(arrays["status"])
        on = int(arrays["on"])
        on_name = SURFACES[on] if 0 <= on < len(SURFACES) else None
        t_end = float(arrays["t_end"])
        failure = outputs.info("stow_failure", "")
        why = f" (the tree's failures: {failure})" if failure else ""
        ref_t = float(refs["stow/t_success"])
        results = []

        # stowed
        where = {None: "on no surface (still in the gripper, or fallen over)"}.get(
            on_name, f"on the {on_name}"
        )
        if success and on_name == SHELF:
            results.append(
                self.result(
                    "stowed",
                    1.0,
                    f"SUCCESS at t = {t_success:.2f} s, the can resting on the {SHELF}",
                )
            )
        elif on_name == SHELF:
            state = STATUS_NAMES.get(status, status)
            results.append(
                self.result(
                    "stowed",
                    0.5,
                    (
                        f"the can ended resting on the {SHELF}, but the tree did not report "
                        f"SUCCESS: it was {state} at t = {t_end:.2f} s{why}"
                    ),
                )
            )
        elif success:
            results.append(
                self.result(
                    "stowed",
                    0.0,
                    f"the tree reported SUCCESS at t = "
                    f"{t_success:.2f} s, but the can ended "
                    f"{where}",
                )
            )
        else:
            state = (
                "FAILURE"
                if status == STATUS["FAILURE"]
                else f"still {STATUS_NAMES.get(status, status)} after {MAX_TIME:g} s"
            )
            results.append(
                self.result(
                    "stowed",
                    0.0,
                    f"the tree ended {state} at t = {t_end:.2f} s with the can {where}{why}",
                )
            )

        # release
        release = arrays.get("release")
        if release is None or release.shape != (5,):
            results.append(
                self.result(
                    "release",
                    0.0,
                    "the fingers never opened" + (f" ({failure})" if failure else ""),
                )
            )
        else:
            results.append(self._grade_release(release, refs))

        # pose
        X, X_ref = arrays["X_WO"].astype(float), refs["stow/X_WO"].astype(float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)):
            results.append(self.result("pose", 0.0, "the can's final pose is not a pose"))
        else:
            d = float(np.linalg.norm(X[:3, 3] - X_ref[:3, 3]))
            # The can's axis is its y.
            cos = np.clip(abs(float(X[:3, 1] @ X_ref[:3, 1])), -1.0, 1.0)
            tilt = float(np.degrees(np.arccos(cos)))
            f_d = np.clip((POSE_ZERO - d) / (POSE_ZERO - POSE_OK), 0, 1)
            f_tilt = np.clip((TILT_ZERO - tilt) / (TILT_ZERO - TILT_OK), 0, 1)
            fraction = float(min(f_d, f_tilt))
            text = (
                f"the can ended {cm(d)} from where the reference's ends ({_vec(X[:3, 3])} "
                f"against {_vec(X_ref[:3, 3])}), its axis {tilt:.1f} degrees from the "
                "reference's"
            )
            if fraction >= 1.0:
                results.append(self.result("pose", 1.0, text))
            else:
                hints = []
                if d > POSE_OK and on_name == SHELF:
                    hints.append(
                        "put it at the first spot free_spots returns, the object's "
                        "centre over the spot"
                    )
                if tilt > TILT_OK:
                    hints.append(
                        "it is not upright: keep the object as it is in the hand "
                        "(turn the gripper about the vertical only), and let go of it "
                        "just above the shelf"
                    )
                results.append(
                    self.result("pose", fraction, text + (": " + "; ".join(hints) if hints else ""))
                )

        # plans
        published = arrays["published"].astype(float)
        n_rejected = int(arrays["n_rejected"])
        rejected = outputs.info("stow_rejected", []) or []
        if published.ndim != 2 or published.shape[0] == 0:
            results.append(self.result("plans", 0.0, "the tree published no plan" + why))
        elif n_rejected:
            results.append(
                self.result(
                    "plans",
                    0.0,
                    (
                        f"the runner rejected {n_rejected} of the {published.shape[0]} plans "
                        "the tree published: " + " | ".join(str(m) for m in rejected[:2])
                    ),
                )
            )
        else:
            results.append(
                self.result("plans", 1.0, f"the runner took all {published.shape[0]} plans")
            )

        # time
        if not success:
            results.append(self.result("time", 0.0, "no SUCCESS"))
        else:
            late = t_success - ref_t
            fraction = float(np.clip((TIME_ZERO - late) / (TIME_ZERO - TIME_OK), 0, 1))
            text = f"SUCCESS at t = {t_success:.2f} s (the reference: {ref_t:.2f} s)"
            if fraction < 1.0:
                text += (
                    "; slower plans, or stages that wait for longer than their plan, cost "
                    "time (a stage is over when its plan's duration has passed and the arm "
                    "has stopped where the plan ends)"
                )
            results.append(self.result("time", fraction, text))
        return results

    def _grade_release(self, release, refs):
        t, h, speed, command, half = (float(x) for x in release)
        ref = refs.get("stow/release")
        ref_h = float(ref[1]) if ref is not None else np.nan
        lo, hi = RELEASE_OK
        if lo <= h <= hi:
            f_h = 1.0
        elif h > hi:
            f_h = float(np.clip((RELEASE_ZERO[1] - h) / (RELEASE_ZERO[1] - hi), 0, 1))
        else:
            f_h = float(np.clip((h - RELEASE_ZERO[0]) / (lo - RELEASE_ZERO[0]), 0, 1))
        still = speed <= STILL_SPEED
        fraction = f_h
        lines = [
            f"the fingers opened at t = {t:.2f} s with the can's bottom "
            + (f"{cm(h)} above the shelf" if h >= 0 else f"{cm(-h)} below the shelf's top")
            + (f" (the reference: {cm(ref_h)} above)" if np.isfinite(ref_h) else "")
            + f", the arm {'still' if still else f'moving ({speed:.2f} rad/s)'}"
        ]
        if h > hi:
            if abs(h - PLACE.entry_height) < 0.006:
                lines.append(
                    "Likely mistake: that is the entry height (PLACE.entry_height): the "
                    "fingers opened before the 'lower' stage brought the can down; the "
                    "order is transit, enter, lower, release, retreat"
                )
            elif abs(h - (half + PLACE.release_height)) < 0.008:
                lines.append(
                    "Likely mistake: the can's centre was a whole can height above the "
                    "shelf; its centre is half its height above its bottom, so release "
                    "it with the centre at shelf + half its height + "
                    "PLACE.release_height"
                )
            else:
                lines.append(
                    "it fell the rest of the way: lower it to PLACE.release_height "
                    "(its centre at the shelf + half its height + "
                    "PLACE.release_height) before the fingers open"
                )
        elif h < lo:
            lines.append(
                "it was pushed into the shelf: its centre must be half its height above "
                "the shelf (object_extent(model, R_WO, Z_W) / 2), plus "
                "PLACE.release_height"
            )
        if not still:
            lines.append(
                "open the fingers with the arm held still, in a stage of their own "
                "(self.hold('release', MOTION.wsg_open)), once 'lower' is over"
            )
            fraction *= 0.5
        if fraction >= 1.0:
            return self.result("release", 1.0, lines[0])
        return self.result("release", fraction, "\n".join(lines))


# The library's planning.geometry.SURFACES and planning.behaviors.PLACE heights (m), for the
# grader's side, which does not import the library (tests/test_exercises_planning.py checks
# that they agree).
SURFACES = ("table", "bottom_shelf", "middle_shelf", "top_shelf", "bin1", "bin2")
PLACE = types.SimpleNamespace(entry_height=0.02, release_height=0.005)


def _vec(p) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in np.asarray(p, float).ravel()) + ")"


EXERCISE = PlaceBehaviourExercise()
