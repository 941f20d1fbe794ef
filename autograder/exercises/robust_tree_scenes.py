"""The scenes of the exercise integration/robust_tree (see robust_tree.py): their inputs, the
reference tree, and the run of a tree on a scene in the ground-truth stowing diagram. This runs
in the sandboxed kernel (the probe) and in the trusted grader (a variant's reference times); the
grader's checks are in robust_tree.py.
"""

from __future__ import annotations

import numpy as np

SOUP = "005_tomato_soup_can"
SHELF = "bottom_shelf"
OTHER_SHELF = "middle_shelf"  # the tree built for this too: the arguments are used
DOOR = "right_door"  # the door the reference opens (MakeStowingTree's)
# The objects of the scenes: the can, the sugar box on the bottom shelf (where it stands decides
# the can's spot) and the mustard bottle on the table; the cracker box, which stands in the right
# door's swing, and the upper shelves' objects are left out (fewer contacts to simulate).
OBJECTS = ("005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle")
SCENES = ("done", "shut", "knock")
TICK = 0.1  # s, the tree's tick period
OFFSET = 0.01  # s after each tick, the probe looks at the diagram
DONE_TIME = 1.0  # s simulated in `done`
SETTLE = 0.5  # s simulated after SUCCESS (tasks.stowing.SETTLE_TIME)
MAX_TIME = 45.0  # s simulated, at most (a variant's reference run)
LATE_CAP = 15.0  # s after the reference's SUCCESS, a long scene ends
TIME_OK, TIME_ZERO = 2.0, 12.0  # s later than the reference: full credit, none
# Where the can stands in `done`: where the reference's Place puts it on the bottom shelf
# (world x, y, m; place_behaviour.SPOT_XY).
DONE_XY = (0.829, -0.059)
# The common scenes: the can's seed in `shut`; the knock-out's stage of Place and spot.
SHUT_SEED = 3
SHUT_DOORS_DEG = (0.0, 0.0)  # the left and the right door's angles in `shut`
KNOCK_STAGE = "transit"
KNOCK_XY = (0.52, -0.02)
# The reference's times (s, simulated) on the common scenes (record_reference_times): `shut`,
# its first pick with a door open; `knock`, its SUCCESS.
REFERENCE_TIMES = {"shut": 18.01, "knock": 17.71}
# A variant: the can's seed in `shut`, the knock-out's stage and its spot on the table
# (world x, y, m: in reach, clear of the other objects on the table).
VARIANT_STAGES = ("transit", "enter")
VARIANT_KNOCK_REGION = ((0.45, 0.58), (-0.10, 0.06))
PLACE_STAGES = ("lift", "transit", "enter", "lower", "release", "retreat")  # tasks.stowing's
STATUS = {"SUCCESS": 0, "RUNNING": 1, "FAILURE": 2}
STATUS_NAMES = {v: k for k, v in STATUS.items()}
# The library's planning.geometry.SURFACES, for the grader's side (tests check they agree).
SURFACES = ("table", "bottom_shelf", "middle_shelf", "top_shelf", "bin1", "bin2")
MAX_TEXT = 1500  # characters of a tree's drawing kept
SCALARS = (
    "t_end",
    "status",
    "t_success",
    "on",
    "t_knocked",
    "repicked",
    "place_failures",
    "door_opened",
    "plans",
    "moved",
    "first_status",
    "t_door",
    "t_pick",
)


def ReferenceStowingTree(robot_model, object: str = SOUP, shelf: str = SHELF):
    """The reference: fig. 5-1 (MakeStowingTree's tree) with its pick-and-place branch retried,
    so that a failed attempt is tried again from the top of the branch inside the tree."""
    import py_trees

    from manipulation.planning import behaviors as b

    def fallback(name, *children):  # with memory, as MakeStowingTree's inner Selectors
        return py_trees.composites.Selector(name, True, list(children))

    door = fallback(
        "Reachable or open", b.Reachable(shelf, robot_model), b.OpenDoor(DOOR, robot_model)
    )
    hand = fallback(
        "Holding or pick", b.Holding(object, robot_model), b.Pick(robot_model, object, grasp="side")
    )
    branch = py_trees.composites.Sequence(
        "Pick and place", True, [door, hand, b.Place(robot_model, object, shelf)]
    )
    again = py_trees.decorators.Retry(name="Try again", child=branch, num_failures=3)
    return py_trees.composites.Selector("Stow", False, [b.On(object, shelf, robot_model), again])


# --- The scenes (kernel side, and the trusted side for the reference's times) ----------------


def _course_home(robot_model):
    """The course's home (the cabinet setup's start), not the snapshot's arm."""
    from manipulation.station import DEFAULT_IIWA_POSITION

    robot_model.q_home = np.array(DEFAULT_IIWA_POSITION["cabinet"], dtype=float)
    return robot_model


def scene_scenario(inputs: dict, scene: str):
    """The Scenario of `scene` (see the module docstring)."""
    from autograder.exercises import place_behaviour as place
    from manipulation.tasks.stowing import stowing_scenario

    if scene == "knock":
        scenario = place.snapshot_scenario(
            {
                "snapshot/q": np.array(place.SNAPSHOT_Q),
                "snapshot/wsg": np.array(place.SNAPSHOT_WSG),
                "snapshot/soup_xyz": np.array(place.SNAPSHOT_SOUP_XYZ),
                "snapshot/soup_rpy_deg": np.array(place.SNAPSHOT_SOUP_RPY_DEG),
            }
        )
    elif scene == "shut":
        scenario = stowing_scenario(seed=int(inputs["shut/seed"]))
        scenario.cabinet_doors_open_deg = list(SHUT_DOORS_DEG)
    else:
        scenario = stowing_scenario()
    scenario.manipulands = [m for m in scenario.manipulands if m.model in OBJECTS]
    return scenario


def _failure_text(root) -> str:
    """`behaviour: why` of every behaviour of the tree that ended in FAILURE."""
    import py_trees

    parts = []
    for b in root.iterate():
        if b.status == py_trees.common.Status.FAILURE:
            why = getattr(b, "failure_reason", "") or b.feedback_message
            if why:
                parts.append(f"{b.name}: {why}")
    return "; ".join(parts)[:800]


def run_scene(make_tree, inputs: dict, scene: str, max_time: float | None = None):
    """Runs the tree that `make_tree(robot_model, object, shelf)` builds on `scene` (the tree's
    root's FAILURE is final). Returns (arrays, info): what happened, as numbers, and texts."""
    import py_trees
    from py_trees.common import Access, Status
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialVelocity
    from pydrake.systems.analysis import Simulator

    from manipulation.integration import BuildGroundTruthPlanningDiagram
    from manipulation.planning import PlanData
    from manipulation.planning.behavior_tree import BehaviorTree
    from manipulation.planning.behaviors import MOTION, Z_W, Pick, Place, object_extent
    from manipulation.tasks.stowing import knocked_out_pose

    holding = scene == "knock"
    made = {}

    def behavior_tree(robot):
        _course_home(robot)
        made["root"] = root = make_tree(robot, SOUP, SHELF)
        if not isinstance(root, py_trees.behaviour.Behaviour):
            raise TypeError(f"the function returned a {type(root).__name__}, not a py_trees tree")
        return BehaviorTree(
            root,
            list(robot.objects),
            TICK,
            robot,
            initial_wsg_position=0.0 if holding else MOTION.wsg_open,
        )

    built = BuildGroundTruthPlanningDiagram(
        scene_scenario(inputs, scene), behavior_tree=behavior_tree
    )
    robot, station, bt = built.robot_model, built.station, built.behavior_tree
    root = made["root"]
    simulator = Simulator(built.diagram)
    context = simulator.get_context()
    tree_context = bt.GetMyContextFromRoot(context)
    station_context = station.GetMyContextFromRoot(context)
    plant = station.plant()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    body = robot.object_bodies[SOUP]
    X_knocked, stage = None, None
    if scene == "knock":
        stage = PLACE_STAGES[int(inputs["knock/stage"])]
        R_WO = plant.EvalBodyPoseInWorld(plant_context, body).rotation()
        X_knocked = knocked_out_pose(robot, SOUP, R_WO, tuple(map(float, inputs["knock/xy"])))
    if scene == "done":
        shelf = robot.surfaces[SHELF]
        R_WO = plant.EvalBodyPoseInWorld(plant_context, body).rotation()
        height = object_extent(robot.objects[SOUP], R_WO, Z_W)
        plant.SetFreeBodyPose(
            plant_context, body, RigidTransform(R_WO, [*DONE_XY, shelf.z + height / 2 + 5e-4])
        )
    facts = py_trees.blackboard.Client(name="autograder")
    for key in ("holding", "door_open"):
        facts.register_key(key, access=Access.READ)
    q0 = station.GetOutputPort("iiwa_position_measured").Eval(station_context).copy()
    end = DONE_TIME if scene == "done" else (MAX_TIME if max_time is None else max_time)

    simulator.Initialize()
    t, t_success, t_knocked, status, first_status = 0.0, None, None, 1, None
    repicked, place_failures, door_opened, plans, moved = False, 0, False, 0, 0.0
    last_plan, t_door, t_pick = None, None, None
    while t < end - 1e-9:
        t = round(t + (TICK if t else OFFSET), 6)
        simulator.AdvanceTo(t)
        status = int(bt.GetOutputPort("status").Eval(tree_context)[0])
        first_status = status if first_status is None else first_status
        plan = bt.GetOutputPort("plan_data").Eval(tree_context)
        if isinstance(plan, PlanData) and plan.plan_id != last_plan:
            last_plan = plan.plan_id
            plans += plan.plan_type.name != "kNoPlan"
        q = station.GetOutputPort("iiwa_position_measured").Eval(station_context)
        moved = max(moved, float(np.max(np.abs(q - q0))))
        door_opened = door_opened or any(facts.door_open.values())
        if door_opened and t_door is None:
            t_door = t
        nodes = list(root.iterate())
        picking = any(isinstance(b, Pick) and b.stage is not None for b in nodes)
        if picking and t_pick is None and (door_opened or scene != "shut"):
            t_pick = t  # (`shut`: the first pick with a door open)
        if t_knocked is not None:
            repicked = repicked or any(isinstance(b, Pick) and b.stage is not None for b in nodes)
            place_failures += any(
                isinstance(b, Place) and b.status == Status.FAILURE for b in nodes
            )
        elif X_knocked is not None and any(
            isinstance(b, Place)
            and b.object == SOUP
            and b.stage is not None
            and b.stage.name == stage
            for b in nodes
        ):
            plant.SetFreeBodyPose(plant_context, body, X_knocked)
            plant.SetFreeBodySpatialVelocity(plant_context, body, SpatialVelocity(np.zeros(6)))
            t_knocked = t
        if status == STATUS["SUCCESS"] and t_success is None:
            t_success = t
        if status == STATUS["FAILURE"] and scene != "done":
            break  # run once: the root's FAILURE is final
        if t_success is not None and t >= t_success + SETTLE - 1e-9 and scene != "done":
            break
        if scene == "shut" and t_pick is not None:
            break  # a door is open and the tree goes on with the task: decided
    X = plant.EvalBodyPoseInWorld(plant_context, body)
    on = robot.resting_on(SOUP, X)
    arrays = {
        "t_end": t,
        "status": status,
        "t_success": np.nan if t_success is None else t_success,
        "on": SURFACES.index(on) if on in SURFACES else -1,
        "t_knocked": np.nan if t_knocked is None else t_knocked,
        "repicked": int(repicked),
        "place_failures": place_failures,
        "door_opened": int(door_opened),
        "plans": plans,
        "moved": moved,
        "first_status": 1 if first_status is None else first_status,
        "t_door": np.nan if t_door is None else t_door,
        "t_pick": np.nan if t_pick is None else t_pick,
    }
    info = {
        "failure": _failure_text(root),
        "tree": py_trees.display.unicode_tree(root, show_status=True)[:MAX_TEXT],
    }
    return {k: np.array(v) for k, v in arrays.items()}, info


def record_reference_times(inputs: dict | None = None) -> dict:
    """The reference's times (s, simulated) on the long scenes of `inputs` (None: the common
    ones; REFERENCE_TIMES are these): `shut`, its first pick with a door open; `knock`, its
    SUCCESS with the can on the shelf; nan for what it did not do."""
    inputs = _common_scenes() if inputs is None else inputs
    times = {}
    for scene in ("shut", "knock"):
        arrays, _ = run_scene(ReferenceStowingTree, inputs, scene)
        if scene == "shut":
            times[scene] = float(arrays["t_pick"])
        else:
            ok = np.isfinite(arrays["t_success"]) and int(arrays["on"]) == SURFACES.index(SHELF)
            times[scene] = float(arrays["t_success"]) if ok else np.nan
    return times


def draw_scenes(seed: int, attempt: int = 0) -> dict:
    """A variant's scenes (the inputs but the reference's times), drawn from `seed`: the can's
    seed in `shut`, the knock-out's stage (VARIANT_STAGES) and spot (VARIANT_KNOCK_REGION)."""
    rng = np.random.default_rng((seed, attempt))
    stage = VARIANT_STAGES[int(rng.integers(len(VARIANT_STAGES)))]
    return {
        "shut/seed": np.array(int(rng.integers(1 << 31))),
        "knock/stage": np.array(PLACE_STAGES.index(stage)),
        "knock/xy": np.array([rng.uniform(*r) for r in VARIANT_KNOCK_REGION]),
    }


def _common_scenes() -> dict:
    return {
        "shut/seed": np.array(SHUT_SEED),
        "knock/stage": np.array(PLACE_STAGES.index(KNOCK_STAGE)),
        "knock/xy": np.array(KNOCK_XY, dtype=float),
    }


def _make_inputs() -> dict:
    arrays = _common_scenes()
    for scene, t in REFERENCE_TIMES.items():
        arrays[f"reference/{scene}"] = np.array(t, dtype=float)
    return arrays
