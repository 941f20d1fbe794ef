"""Exercise planning/open_door: write the OpenDoor behaviour of the stowing tree.

The student writes `OpenDoor(door, robot_model)`, a py_trees behaviour (an `Action` of
`manipulation.planning.behaviors`, as the course's `OpenDoor`) that opens one of the cabinet's
doors: SUCCESS at once when the door is already open, FAILURE (the arm held still) when the
gripper is not empty; else it grasps the handle and pulls the door round its hinge, in the stages
approach, insert, grasp, pull, release, retreat. The student writes `start`, `grasp_pose` (the
gripper's pose at the handle), `pull_poses` (the gripper carried round the hinge: the pull's
arc), `retreat_pose` and `next_stage`; the notebook gives the IK, the approach's path, the check
that the pull stays reachable (`plan_grasp`) and the plans' timing. It is graded against
`manipulation.planning.behaviors.OpenDoor` with the exercise's parameters (`exercise_params`:
the course's, its motions faster: the pull three times as fast), which the student's may not use.

Scenarios (the doors, their angles and the arm's start drawn per student):
- `unit_shut`, `unit_open`, `unit_holding`: the student's OpenDoor ticked once on a blackboard
  written by hand (the door shut and the gripper empty; the door already open; something in the
  gripper): what it returns and the plan and gripper command it writes;
- `unit_grasp`: grasp_pose for doors at seeded angles, both approach pitches and both rolls;
- `unit_arc`: pull_poses for a pose held to a door at a seeded angle, turned by seeded angles;
- `scene_0`, `scene_1`: the ground-truth planning diagram (thesis fig. 6-3) of the cabinet with
  the student's OpenDoor as the tree's root, one scene per door, the door a little open and the
  arm near home, until the behaviour's SUCCESS (and SETTLE s more), its FAILURE, a plan the
  runner stopped with nothing after it, or MAX_TIME. Recorded every CHECK s: the stage, both
  doors' angles, the fingers' width; at the end the gripper's distance to the door, and whether
  the robot ever pressed into the cabinet or the other door.
"""

from __future__ import annotations

import numpy as np

from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.behaviour_records import (
    gate_unless_behaviour_class,
    plan_record,
    status_code,
)
from autograder.probe import refuse_forbidden_instance

DOORS = ("left_door", "right_door")
STAGES = ("approach", "insert", "grasp", "pull", "release", "retreat")  # behaviors.STAGES
OPEN_ANGLE_DEG = 60.0  # planning.door.OPEN_ANGLE: a door open beyond this counts as open
# The exercise's OpenDoor parameters: the course's DOOR with faster motions (the pull three times as
# fast, the lines half as fast again, a shorter approach), so that the scenes are short
# (`exercise_params`).
DOOR_SPEED = 0.4  # rad/s
MIN_PULL = 2.0  # s
MIN_APPROACH = 1.5  # s
TASK_SPACE_SLOWDOWN = 1.0  # the gripper's lines and the pull at their speeds
STAGE_SLACK = 3.0  # s past a plan's end before a stage counts as stuck
# Where the handle is: 2 * handle_radius (m) is its width; fingers closed to within these of it
# are on it (DoorParams' handle_radius, closed_below and closed_above).
HANDLE_WIDTH = 0.010
GRIP_BELOW, GRIP_ABOVE = 0.004, 0.008
GRASP_WIDTH = 0.03  # m, the fingers' pre-shape (DoorParams.grasp_width)

TICK = 0.1  # s, the tree's tick period
CHECK = 0.05  # s between the probe's looks at the diagram
MAX_TIME = 22.0  # s of simulated time per scene
SETTLE = 0.5  # s simulated after SUCCESS: the door must stay open, the arm away
STALL = 1.0  # s after the runner stopped a plan with no new plan: the scene ends
# Scenes (per student): the door to open starts this far open (deg), the arm this far (rad, on
# each joint) from the cabinet setup's home.
SCENE_THETA_DEG = (10.0, 25.0)
SCENE_Q_OFFSET = 0.08
N_SCENES = 2
# Unit cases (per student).
UNIT_THETA_DEG = (0.0, 40.0)
N_GRASP = 8  # 2 doors x 2 pitches x 2 rolls, each at its own angle
N_ARC = 4  # 2 per door
N_ARC_STEPS = 6
ARC_DTHETA_DEG = (10.0, 60.0)  # the largest turn of an arc case
COMMON_SEED = 20190601

# Tolerances.
POSE_OK, POSE_ZERO = 0.002, 0.02  # m, a unit's pose from the reference's
ANGLE_OK, ANGLE_ZERO = 1.0, 10.0  # deg
OPEN_OK = 3.0  # deg: full credit for a final angle within this of the reference's
CLEAR_OK, CLEAR_ZERO = 0.03, 0.01  # m, the gripper from the door at the end
OTHER_DOOR_OK = 1.0  # deg the other door may move
PRESS_OK = -0.002  # m: the robot never closer than this (signed) to the cabinet or other door
TIME_OK, TIME_ZERO = 1.0, 6.0  # s later than the reference's SUCCESS

UNITS = ("unit_shut", "unit_open", "unit_holding")
SCENES = tuple(f"scene_{k}" for k in range(N_SCENES))
# The columns of a scene's log.
LOG = ("t", "stage", "theta", "other", "width", "status")
# The shapes of the probe's arrays (None: any length); every other array is a scalar.
SHAPES = {
    "q": (7,),
    "plan_start": (7,),
    "X": (None, 4, 4),
    "arc": (None, N_ARC_STEPS, 4, 4),
    "p_WH": (None, 3),
    "n_W": (None, 3),
    "a_W": (None, 3),
    "X0": (None, 4, 4),
    "p_WJ": (None, 3),
    "p_WJ_other": (None, 3),
    "sign": (None,),
    "sign_other": (None,),
    "log": (None, len(LOG)),
}


def exercise_params():
    """The exercise's DoorParams: the course's DOOR with faster motions, and a stuck stage given
    up sooner (kernel side)."""
    import dataclasses

    from manipulation.planning.behaviors import DOOR

    return dataclasses.replace(
        DOOR,
        door_speed=DOOR_SPEED,
        min_pull=MIN_PULL,
        min_approach=MIN_APPROACH,
        task_space_slowdown=TASK_SPACE_SLOWDOWN,
        stage_slack=STAGE_SLACK,
    )


def make_inputs(seed) -> dict:
    """The seeded scenes and unit cases (numbers only: cheap, no simulation)."""
    rng = np.random.default_rng(seed)
    first = int(rng.integers(2))
    doors = np.array([(first + k) % 2 for k in range(N_SCENES)])
    out = {
        "scene/door": doors,
        "scene/theta_deg": rng.uniform(*SCENE_THETA_DEG, N_SCENES),
        "scene/q_offset": rng.uniform(-SCENE_Q_OFFSET, SCENE_Q_OFFSET, (N_SCENES, 7)),
    }
    grid = np.array([(d, p, r) for d in (0, 1) for p in (0, 1) for r in (-1.0, 1.0)])
    out["grasp/door"] = grid[:, 0].astype(int)
    out["grasp/pitch"] = grid[:, 1].astype(int)  # index into DoorParams.approach_pitches_deg
    out["grasp/roll"] = grid[:, 2]
    out["grasp/theta_deg"] = rng.uniform(*UNIT_THETA_DEG, N_GRASP)
    out["arc/door"] = np.array([k % 2 for k in range(N_ARC)])
    out["arc/theta_deg"] = rng.uniform(*UNIT_THETA_DEG, N_ARC)
    largest = rng.uniform(*ARC_DTHETA_DEG, N_ARC)
    out["arc/dtheta_deg"] = np.array(
        [np.linspace(0.0, d, N_ARC_STEPS) for d in largest]
    )  # (N_ARC, N_ARC_STEPS)
    # The pose held to the door that the arc carries: the handle's frame, turned and moved by
    # a seeded amount (any rigid pose does; the grasp's is one of them).
    out["arc/offset"] = rng.uniform(-0.1, 0.1, (N_ARC, 6))
    return out


def scene_scenario(inputs: dict, k: int):
    """The cabinet scenario of scene `k`: no objects, no cameras, the scene's door open by its
    angle (the other shut), the arm at home plus the scene's offset (kernel side)."""
    from manipulation.station import DEFAULT_IIWA_POSITION, LoadScenario

    door = int(inputs["scene/door"][k])
    degs = [0.0, 0.0]
    degs[door] = float(inputs["scene/theta_deg"][k])
    q = np.array(DEFAULT_IIWA_POSITION["cabinet"]) + np.asarray(inputs["scene/q_offset"][k])
    return LoadScenario(
        data={
            "setup": "cabinet",
            "cameras": [],
            "manipulands": [],
            "cabinet_doors_open_deg": degs,
            "iiwa_initial_position": [float(x) for x in q],
        }
    )


def scene_door(inputs: dict, k: int) -> str:
    return DOORS[int(inputs["scene/door"][k])]


def _is_course(student) -> bool:
    return getattr(student, "__module__", "") == "manipulation.planning.behaviors.door"


def _uses_about_hinge(student) -> bool:
    """Whether the student's methods call DoorAngle.about_hinge (the arc the exercise asks for)."""
    from autograder.probe import _code_objects, _functions_of

    return any(
        "about_hinge" in code.co_names
        for fn in _functions_of(student)
        for code in _code_objects(fn.__code__)
    )


class OpenDoorExercise(Exercise):
    name = "planning/open_door"
    title = "Opening the cabinet's door: the OpenDoor behaviour"
    student_object = "OpenDoor"
    kind = "behaviour"
    signature = "OpenDoor(door, robot_model)"
    forbidden = ("manipulation.planning.behaviors.OpenDoor",)
    input_sets = ("open_door",)
    varies = True
    heavy_variant = True  # simulated: made in a child process
    variant_note = (
        "drawn per student: which door each of the two scenes opens first, how far open it "
        "starts, where the arm starts; the doors' angles, pitches and turns of the grasp and "
        "arc cases; the refusals' situations are the same for everyone"
    )
    todo = (
        "write OpenDoor's start (SUCCESS when the door is open, FAILURE when the gripper is "
        "not empty; else plan_grasp and issue 'approach'), grasp_pose (the gripper at the "
        "handle), pull_poses (the gripper carried round the hinge), retreat_pose and "
        "next_stage (approach, insert, grasp, pull, release, retreat)"
    )
    checks = (
        CheckSpec(
            "first_tick",
            1.0,
            "one tick: RUNNING with a joint-space plan from where the arm is and the fingers "
            "pre-shaped, the door shut; SUCCESS when it is already open; FAILURE, holding still, "
            "when the gripper is not empty",
        ),
        CheckSpec(
            "grasp_pose",
            1.5,
            "grasp_pose at seeded door angles, pitches and rolls: within 2 mm and 1 degree "
            "of the reference's",
        ),
        CheckSpec(
            "pull_arc",
            1.5,
            "pull_poses: the pose carried round the door's hinge, within 2 mm and 1 degree "
            "of the reference's, at every knot",
        ),
        CheckSpec(
            "stages",
            1.0,
            "in simulation, the stages approach, insert, grasp, pull, release, retreat, in "
            "that order, then SUCCESS",
        ),
        CheckSpec(
            "grip",
            1.0,
            "the fingers on the handle through the whole pull, opened only after it",
        ),
        CheckSpec(
            "opened",
            2.0,
            "the door's final angle within 3 degrees of the reference's (about 73), "
            "past 60 degrees",
        ),
        CheckSpec(
            "clear",
            1.5,
            "at the end the gripper is out of the door's swing (3 cm or more from it), "
            "the other door untouched, nothing pressed, every plan taken by the runner",
        ),
        CheckSpec("time", 0.5, "SUCCESS no more than 1 s after the reference's"),
    )
    probe_timeout = 60.0

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {"open_door": lambda: make_inputs(COMMON_SEED)}

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return make_inputs(self.variant_seed(variant_secret()))

    def reference(self):
        from manipulation.planning.behaviors import OpenDoor

        return OpenDoor

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        if not gate_unless_behaviour_class(student, report, "class OpenDoor(Action)"):
            return
        made = {}
        report.info("about_hinge", bool(not _is_course(student) and _uses_about_hinge(student)))

        def construct():
            from manipulation.planning.behaviors import RobotModel

            made["robot"] = RobotModel(scene_scenario(inputs, 0))
            self._make(student, "left_door", made["robot"], report)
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
                lambda unit=unit: self._unit(student, made["robot"], unit, report),
                self.probe_timeout,
                gate_on_not_implemented=(unit == "unit_shut"),
            )
            if report.data["gate"]:
                return
        report.step(
            "unit_grasp",
            lambda: self._grasp_poses(student, made["robot"], inputs, report),
            self.probe_timeout,
        )
        report.step(
            "unit_arc",
            lambda: self._arc(student, made["robot"], inputs, report),
            self.probe_timeout,
        )
        for k, scene in enumerate(SCENES):
            report.step(
                scene,
                lambda k=k, scene=scene: self._scene(student, inputs, k, scene, report),
                self.probe_timeout,
            )

    def _make(self, student, door, robot, report):
        import py_trees

        if _is_course(student):
            behaviour = student(door, robot, params=exercise_params())
        else:
            behaviour = student(door, robot)
        if not isinstance(behaviour, py_trees.behaviour.Behaviour):
            raise TypeError(
                f"OpenDoor(...) made a {type(behaviour).__name__}, not a py_trees behaviour"
            )
        refuse_forbidden_instance(behaviour, report)
        return behaviour

    def _door_poses(self, robot, thetas: dict):
        """{door: X_WD} with the doors at `thetas` (rad), from the robot's plant."""
        from pydrake.math import RigidTransform

        plant = robot.plant
        context = plant.CreateDefaultContext()
        poses = {}
        for door in DOORS:
            joint = plant.GetJointByName(f"{door}_hinge")
            from manipulation.planning.door import DoorAngle

            joint.set_angle(context, DoorAngle(door, plant).joint_angle(thetas.get(door, 0.0)))
        for door in DOORS:
            poses[door] = RigidTransform(plant.GetBodyByName(door).EvalPoseInWorld(context))
        return poses

    def _blackboard(self, robot, unit):
        """Writes the blackboard by hand for `unit` (the BehaviorTree System's keys); the left
        door shut unless `unit_open`; returns (blackboard, q)."""
        import py_trees
        from py_trees.common import Access

        from manipulation.planning.behaviors import READ_KEYS, WRITE_KEYS

        q = np.asarray(robot.q_home, dtype=float)
        theta = np.radians(75.0) if unit == "unit_open" else 0.0
        poses = self._door_poses(robot, {"left_door": theta})
        holding = unit == "unit_holding"
        bb = py_trees.blackboard.Client(name="autograder")
        for key in dict.fromkeys(READ_KEYS + WRITE_KEYS):
            bb.register_key(key, access=Access.WRITE)
        bb.q, bb.v, bb.tau_external = q, np.zeros(7), np.zeros(7)
        bb.wsg_width = 0.05 if holding else 0.1
        bb.wsg_force = 30.0 if holding else 0.0
        bb.poses, bb.time = poses, 0.0
        bb.robot_moving, bb.plan_finished = False, True
        bb.holding = "something" if holding else None
        bb.gripper_empty = not holding
        bb.on = {}
        bb.door_open = {d: (unit == "unit_open" and d == "left_door") for d in DOORS}
        bb.plan, bb.wsg_command = None, 0.1
        return bb, q

    def _unit(self, student, robot, unit, report):
        """Ticks a new OpenDoor(left_door) once on a hand-written blackboard."""
        bb, q = self._blackboard(robot, unit)
        behaviour = self._make(student, "left_door", robot, report)
        behaviour.tick_once()
        command = bb.wsg_command
        arrays = {
            "status": np.array(status_code(behaviour.status)),
            "wsg_command": np.array(float(command) if np.isscalar(command) else np.nan),
            "q": q,
        }
        arrays.update(plan_record(bb.plan))
        report.info(f"{unit}_message", str(getattr(behaviour, "feedback_message", ""))[:600])
        report.save(unit, arrays)

    def _grasp_poses(self, student, robot, inputs, report):
        """grasp_pose(X_WD, pitch, roll) at each grasp case (the course's: _grasp_pose)."""
        from pydrake.math import RigidTransform

        params = exercise_params()
        plant = robot.plant
        out = {k: [] for k in ("X", "p_WH", "n_W", "a_W")}
        behaviours = {d: self._make(student, d, robot, report) for d in DOORS}
        for k in range(len(inputs["grasp/door"])):
            door = DOORS[int(inputs["grasp/door"][k])]
            theta = np.radians(float(inputs["grasp/theta_deg"][k]))
            X_WD = self._door_poses(robot, {door: theta})[door]
            pitch = np.radians(params.approach_pitches_deg[int(inputs["grasp/pitch"][k])])
            roll = float(inputs["grasp/roll"][k])
            b = behaviours[door]
            method = b._grasp_pose if _is_course(student) else getattr(b, "grasp_pose", None)
            if not callable(method):
                raise TypeError("your OpenDoor has no method grasp_pose(X_WD, pitch, roll)")
            X = method(RigidTransform(X_WD), float(pitch), roll)
            if not isinstance(X, RigidTransform):
                raise TypeError(f"grasp_pose returned a {type(X).__name__}, not a RigidTransform")
            X_DH = plant.GetFrameByName(f"{door}_handle").GetFixedPoseInBodyFrame()
            from manipulation.planning.door import DoorAngle

            out["X"].append(X.GetAsMatrix4())
            out["p_WH"].append((X_WD @ X_DH).translation())
            out["n_W"].append(X_WD.rotation().matrix()[:, 0])
            out["a_W"].append(DoorAngle(door, plant).a_W)
        report.save("unit_grasp", {k: np.array(v, dtype=float) for k, v in out.items()})

    def _arc(self, student, robot, inputs, report):
        """pull_poses(X_WG0, dthetas) at each arc case (the course's: about_hinge)."""
        from pydrake.math import RigidTransform, RollPitchYaw

        from manipulation.planning.door import DoorAngle

        plant = robot.plant
        out = {k: [] for k in ("arc", "X0", "p_WJ", "p_WJ_other", "sign", "sign_other")}
        behaviours = {d: self._make(student, d, robot, report) for d in DOORS}
        for k in range(len(inputs["arc/door"])):
            index = int(inputs["arc/door"][k])
            door, other = DOORS[index], DOORS[1 - index]
            theta = np.radians(float(inputs["arc/theta_deg"][k]))
            X_WD = self._door_poses(robot, {door: theta})[door]
            X_DH = plant.GetFrameByName(f"{door}_handle").GetFixedPoseInBodyFrame()
            offset = np.asarray(inputs["arc/offset"][k], dtype=float)
            X0 = X_WD @ X_DH @ RigidTransform(RollPitchYaw(offset[:3] * 10), offset[3:])
            dthetas = np.radians(np.asarray(inputs["arc/dtheta_deg"][k], dtype=float))
            b = behaviours[door]
            if _is_course(student):
                poses = [b.angle.about_hinge(float(d)) @ X0 for d in dthetas]
            else:
                method = getattr(b, "pull_poses", None)
                if not callable(method):
                    raise TypeError("your OpenDoor has no method pull_poses(X_WG0, dthetas)")
                poses = list(method(RigidTransform(X0), dthetas.copy()))
            if len(poses) != len(dthetas) or not all(isinstance(X, RigidTransform) for X in poses):
                raise TypeError(
                    f"pull_poses must return one RigidTransform per angle ({len(dthetas)})"
                )
            angle, other_angle = DoorAngle(door, plant), DoorAngle(other, plant)
            out["arc"].append([X.GetAsMatrix4() for X in poses])
            out["X0"].append(X0.GetAsMatrix4())
            out["p_WJ"].append(angle.p_WJ)
            out["p_WJ_other"].append(other_angle.p_WJ)
            out["sign"].append(angle.sign)
            out["sign_other"].append(other_angle.sign)
        report.save("unit_arc", {k: np.array(v, dtype=float) for k, v in out.items()})

    def _scene(self, student, inputs, k, scene, report):
        """Scene k in the ground-truth planning diagram, the student's OpenDoor its tree's root."""
        from autograder.exercises.open_door_scene import run_scene

        door = scene_door(inputs, k)
        arrays, info = run_scene(
            lambda robot: self._make(student, door, robot, report), scene_scenario(inputs, k), door
        )
        report.info(f"{scene}_failure", info["failure"][:600])
        report.info(f"{scene}_stopped", info["stopped"][:3])
        report.save(scene, arrays)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        refs = {}
        for step in (*UNITS, "unit_grasp", "unit_arc", *SCENES):
            for key, value in outputs.arrays(step).items():
                refs[f"{step}/{key}"] = value
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        units = {u: self._load(outputs, u) for u in UNITS}
        scenes = [self._load(outputs, s) for s in SCENES]
        from autograder.exercises import open_door_grading as grading

        return [
            grading.first_tick(self, units, outputs),
            grading.grasp_pose(self, self._load(outputs, "unit_grasp"), refs),
            grading.pull_arc(self, self._load(outputs, "unit_arc"), refs, outputs),
            *grading.scenes(self, scenes, refs, outputs),
        ]

    def _load(self, outputs, step_name):
        """(arrays, "") of a step, or (None, why not)."""
        step = outputs.step(step_name)
        construct = outputs.step("construct")
        if step["status"] == "missing" and construct["status"] != "ok":
            return None, f"not run, because constructing your OpenDoor failed: {construct['error']}"
        if step["status"] != "ok":
            what = "ran out of time" if step["status"] == "timeout" else "failed"
            return None, f"it {what}: {step['error']}"
        try:
            arrays = outputs.arrays(step_name)
        except OutputError as e:
            return None, f"its output: {e}"
        required = {
            "unit_grasp": ("X",),
            "unit_arc": ("arc",),
        }.get(step_name)
        if required is None:
            required = (
                ("status", "plan_kind")
                if step_name.startswith("unit")
                else ("log", "status", "t_status", "clearance", "pressed", "n_stopped")
            )
        for key in required:
            if key not in arrays:
                return None, f"its output has no '{key}'"
        for key, value in arrays.items():
            shape = SHAPES.get(key, ())
            if value.ndim != len(shape) or any(
                n is not None and n != m for n, m in zip(shape, value.shape, strict=False)
            ):
                return None, f"its output '{key}' has shape {value.shape}, not {shape}"
            if (
                value.dtype.kind == "f"
                and key not in ("t_status", "wsg_command")
                and not np.all(np.isfinite(value))
            ):
                return None, f"its output '{key}' is not finite"
        return arrays, ""


EXERCISE = OpenDoorExercise()
