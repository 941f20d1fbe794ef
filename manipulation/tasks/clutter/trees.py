"""The clutter-clearing trees (thesis 6.2.1): MakeClutterTree moves the objects from bin1 into
bin2 one at a time by their poses (ground truth, or the full stack's estimates, with the cloud),
MakeCloudClearingTree from the point cloud alone, and MakeStirOrPick is the "Stir or pick" step
on the cloud that both use.

With full perception the cloud goes first: the estimator's poses are often centimetres and tens
of degrees off, and some objects are never perceived in the pile, so that with every pose first
few objects came from them, at the cost of many attempts. The poses are for what the cloud shows
too little of to grasp. With `well_seen` (the clutter runner's full stack has it), a pose that
bin1's cloud bears out goes before the cloud (well_seen.py: such a pose is rarely more than 2 cm
off)."""

from __future__ import annotations

import py_trees

from manipulation.planning.behaviors import MoveHome, RobotModel
from manipulation.tasks.clutter.behaviors import (
    Bin1Done,
    ChooseNext,
    IsTarget,
    LookAtBin1,
    Recover,
    WaitUntil,
    WaitUntilSettled,
)
from manipulation.tasks.clutter.bins import TARGET_BIN
from manipulation.tasks.clutter.cloud import (
    Bin1HasPoints,
    Bin1LooksEmpty,
    CloudPick,
    DropInBin2,
    ReadBin1Cloud,
)
from manipulation.tasks.clutter.ledger import CloudLedger, ClutterLedger
from manipulation.tasks.clutter.picking import BinPlace, ClutterPick
from manipulation.tasks.clutter.pose_stirring import (
    NothingToStir,
    PoseStirCalledFor,
    ReadBin1FromPoses,
)
from manipulation.tasks.clutter.recording import RecordAttempt, RecordCloudAttempt
from manipulation.tasks.clutter.stirring import StirBin1, StirCalledFor
from manipulation.tasks.clutter.well_seen import ChooseWellSeen, WellSeenPick

LIFT_CLEARANCE = 0.05  # m: a picked object is lifted until it is this far above the rims
CLOUD_SETTLE_TIME = 3.0  # s: the dropped objects have come to rest (they fall 0.3-0.9 m)
CLOUD_LOOK_WAIT = 0.3  # s the arm stands still at home before the cloud is read


def MakeClutterTree(
    robot_model: RobotModel,
    ledger: ClutterLedger | None = None,
    objects=None,
    look_time: float | None = None,
    cloud=None,
    stir: bool = True,
    well_seen: bool = False,
) -> py_trees.behaviour.Behaviour:
    """The clutter-clearing tree on the objects' poses, run once (a OneShot decorator at the
    root, whose `ledger` is the tree's):

        Sequence "Clear bin1"                         (memory=True)
        ├── WaitUntilSettled                          (the objects are dropped at t = 0)
        ├── Selector "Until bin1 is done"             (memory=False: checked every tick)
        │   ├── Bin1Done?                             (nothing left that is worth a try;
        │   │                                          with `stir`, and NothingToStir?)
        │   └── Keep going (FAILURE, SUCCESS -> RUNNING)
        │       └── Sequence "Move one object"        (memory=True)
        │           ├── Recover                       (gripper open, empty, clear above)
        │           ├── LookAtBin1                    (with look_time: home, and still)
        │           ├── ChooseNext                    (writes `clutter_target`)
        │           └── Selector "The chosen one"     (memory=True)
        │               ├── Sequence: IsTarget(o1)? -> RecordAttempt(o1):
        │               │       ClutterPick(o1) -> BinPlace(o1, bin2)
        │               └── ... one branch per object
        │           (with `stir`, these two are the first child of a Selector "Pick, else
        │            stir", whose second is PoseStirCalledFor? -> ReadBin1FromPoses ->
        │            RecordStir: StirBin1)
        └── MoveHome

    Args:
        ledger: the ClutterLedger the tree shares (default: a new one).
        objects: the objects to move (default: every manipuland).
        look_time: s (with perception, long enough for a sample once the arm stands still at
            home, and a tick to read it: runner.LOOK_TIME): before each choice the arm
            goes home and stands still that long, and bin1 is done only after such a look.
            Without, the tree chooses from where the arm is (ground truth needs no look).
        cloud: a CloudLedger (the tree's BehaviorTree then reads the merged cloud; needs
            look_time). Each look also reads bin1's cloud (ReadBin1Cloud), and a Selector "The
            cloud, else a known object" comes in place of ChooseNext and the chosen one:
            MakeStirOrPick on what the cloud shows, and the objects' poses only when it shows
            too little to grasp (Bin1HasPoints? fails) or offers no grasp. Bin1 is done only
            when, besides, the cloud looks empty (Bin1LooksEmpty?).
        well_seen: with a cloud, the Selector's first child is "A well-seen object": an object
            whose pose the cloud bears out (ChooseWellSeen), picked by WellSeenPick and dropped
            over bin2 (DropInBin2); one that plans no grasp hands over to the cloud on the same
            look.
        stir: without a cloud, stir the pile when nothing can be picked (pose_stirring): a
            Selector "Pick, else stir" comes in place of ChooseNext and the chosen one, its
            second child PoseStirCalledFor? -> ReadBin1FromPoses -> RecordStir: StirBin1, and
            bin1 is done only when, besides, NothingToStir? holds. The stirs are recorded in a
            CloudLedger, `ledger.cloud`.
    """
    objects = [
        robot_model.resolve_object(o) for o in (robot_model.objects if objects is None else objects)
    ]
    if ledger is None:
        ledger = ClutterLedger(robot_model, objects)
    if cloud is not None and look_time is None:
        raise ValueError(
            "a clutter tree with a cloud ledger looks before each choice: give "
            "look_time (s, long enough for the tracker to look once the arm stands still)"
        )
    ledger.cloud = cloud
    branches = _object_branches(robot_model, objects, ledger)
    look = [] if look_time is None else [LookAtBin1(robot_model, ledger, look_time)]
    choose = [
        ChooseNext(ledger),
        py_trees.composites.Selector("The chosen one", memory=True, children=branches),
    ]
    done = Bin1Done(ledger, need_look=look_time is not None)
    if well_seen and cloud is None:
        raise ValueError("well_seen judges the poses by the cloud: give a cloud ledger (cloud=)")
    if cloud is not None:
        first = []
        if well_seen:
            chosen = py_trees.composites.Selector(
                "The well-seen one",
                memory=True,
                children=_object_branches(robot_model, objects, ledger, cloud),
            )
            first = [
                py_trees.composites.Sequence(
                    "A well-seen object",
                    memory=True,
                    children=[ChooseWellSeen(ledger, cloud), chosen],
                )
            ]
        look, choose, done = _cloud_first(robot_model, cloud, look, choose, done, first)
    elif stir:
        choose, done = _stir_on_poses(robot_model, ledger, choose, done)
    move_one = py_trees.composites.Sequence(
        "Move one object", memory=True, children=[Recover(robot_model, ledger), *look, *choose]
    )
    return _clear_bin1(robot_model, ledger, done, move_one)


def _clear_bin1(robot_model: RobotModel, ledger: ClutterLedger, done, move_one):
    """The root around `move_one`, run once: wait, move objects until `done`, go home."""
    keep_going = py_trees.decorators.FailureIsRunning(
        name="Keep going", child=py_trees.decorators.SuccessIsRunning(name="Next", child=move_one)
    )
    task = py_trees.composites.Sequence(
        "Clear bin1",
        memory=True,
        children=[
            WaitUntilSettled(),
            py_trees.composites.Selector(
                "Until bin1 is done", memory=False, children=[done, keep_going]
            ),
            MoveHome(robot_model),
        ],
    )
    # Once: when it is over it stays over (ticked again, the task would start afresh).
    root = py_trees.decorators.OneShot(
        name="Once", child=task, policy=py_trees.common.OneShotPolicy.ON_COMPLETION
    )
    root.ledger = ledger
    return root


def _object_branches(
    robot_model: RobotModel, objects, ledger: ClutterLedger, well_seen: CloudLedger | None = None
) -> list:
    """The chosen one's branches: IsTarget(o)? -> RecordAttempt(o): ClutterPick -> BinPlace
    (with `well_seen`, a cloud ledger: WellSeenPick on its looks -> DropInBin2)."""
    rim_z = max(v.rim_z for v in ledger.bins.values())
    branches = []
    for o in objects:
        lift_to = rim_z + LIFT_CLEARANCE
        if well_seen is None:
            moves = [
                ClutterPick(robot_model, o, lift_to=lift_to),
                BinPlace(robot_model, o, TARGET_BIN),
            ]
        else:
            moves = [
                WellSeenPick(robot_model, o, well_seen, lift_to=lift_to),
                DropInBin2(robot_model, well_seen),
            ]
        attempt = py_trees.composites.Sequence(f"Move {o}", memory=True, children=moves)
        # A well-seen pick that planned nothing hands over to the cloud on the same look.
        record = RecordAttempt(attempt, o, ledger, fail_unplanned=well_seen is not None)
        branches.append(
            py_trees.composites.Sequence(f"If {o}", memory=True, children=[IsTarget(o), record])
        )
    return branches


def _stir_on_poses(robot_model: RobotModel, ledger: ClutterLedger, choose: list, done):
    """MakeClutterTree's `choose` and `done` with stirs on the poses (pose_stirring): a stir
    when no object can be picked, recorded in a CloudLedger that becomes `ledger.cloud`."""
    stirs = CloudLedger(robot_model)
    ledger.cloud = stirs
    choose = [
        py_trees.composites.Selector(
            "Pick, else stir",
            memory=True,
            children=[
                py_trees.composites.Sequence("Pick one", memory=True, children=choose),
                py_trees.composites.Sequence(
                    "Stir on the poses",
                    memory=True,
                    children=[
                        PoseStirCalledFor(ledger, stirs),
                        ReadBin1FromPoses(robot_model, stirs),
                        RecordCloudAttempt(
                            StirBin1(robot_model, stirs), stirs, name="RecordStir", kind="stir"
                        ),
                    ],
                ),
            ],
        )
    ]
    done = py_trees.composites.Sequence(
        "Bin1 done, nothing to stir?",
        memory=False,
        children=[done, NothingToStir(ledger, stirs)],
    )
    return choose, done


def _cloud_first(
    robot_model: RobotModel, cloud: CloudLedger, look: list, choose: list, done, first=()
):
    """MakeClutterTree's `look`, `choose` and `done` with a cloud (its `cloud`): the behaviours
    of `first` (a well-seen object), then the cloud, then any known object (`choose`)."""
    look.append(ReadBin1Cloud(cloud))
    choose = [
        py_trees.composites.Selector(
            "The cloud, else a known object",
            memory=True,
            children=[
                *first,
                py_trees.composites.Sequence(
                    "What the cloud shows",
                    memory=True,
                    children=[Bin1HasPoints(cloud), MakeStirOrPick(robot_model, cloud)],
                ),
                py_trees.composites.Sequence("A known object", memory=True, children=choose),
            ],
        )
    ]
    done = py_trees.composites.Sequence(
        "Bin1 done, and empty?", memory=False, children=[done, Bin1LooksEmpty(cloud)]
    )
    return look, choose, done


def MakeStirOrPick(
    robot_model: RobotModel, ledger: CloudLedger, select=None
) -> py_trees.behaviour.Behaviour:
    """The "Stir or pick" step on `ledger`'s last look: a stir if one is called for
    (StirCalledFor), else a pick and drop, each recorded in the ledger. `select`: a grasp
    selection in place of the course's (CloudPick's)."""
    attempt = py_trees.composites.Sequence(
        "Pick and drop",
        memory=True,
        children=[CloudPick(robot_model, ledger, select=select), DropInBin2(robot_model, ledger)],
    )
    stir = py_trees.composites.Sequence(
        "Stir if called for",
        memory=True,
        children=[
            StirCalledFor(ledger),
            RecordCloudAttempt(
                StirBin1(robot_model, ledger), ledger, name="RecordStir", kind="stir"
            ),
        ],
    )
    # memory: a running stir is not cut short when its condition no longer holds.
    return py_trees.composites.Selector(
        "Stir or pick", memory=True, children=[stir, RecordCloudAttempt(attempt, ledger)]
    )


def MakeCloudClearingTree(
    robot_model: RobotModel, ledger: CloudLedger | None = None, select=None
) -> py_trees.behaviour.Behaviour:
    """The cloud clearing tree, run once (a OneShot root, whose `ledger` is the tree's, by
    default a new CloudLedger): it grasps whatever the cloud shows in bin1 and lets go of it
    over bin2, stirring the pile when it offers no grasp, until bin1 looks empty.

        Sequence "Clear bin1 from the cloud"          (memory=True)
        ├── WaitUntil(CLOUD_SETTLE_TIME)              (the objects are dropped at t = 0)
        ├── Selector "Until bin1 looks empty"         (memory=False: checked every tick)
        │   ├── Bin1LooksEmpty?                       (a fresh look finds fewer than
        │   │                                          EMPTY_POINTS there, or too many
        │   │                                          failures in a row)
        │   └── Keep going (FAILURE, SUCCESS -> RUNNING)
        │       └── Sequence "Move what is on top"    (memory=True)
        │           ├── Recover                       (gripper open, empty, clear above)
        │           ├── LookAtBin1                    (home: out of the cameras' view; still)
        │           ├── ReadBin1Cloud                 (the cloud, cropped to bin1's inside)
        │           ├── Bin1HasPoints?
        │           └── Selector "Stir or pick"       (memory=True; MakeStirOrPick)
        │               ├── Sequence: StirCalledFor? -> RecordStir: StirBin1
        │               └── RecordCloudAttempt: CloudPick -> DropInBin2
        └── MoveHome

    `select`: a grasp selection for CloudPick in place of the course's (see CloudPick).
    """
    if ledger is None:
        ledger = CloudLedger(robot_model)
    move_one = py_trees.composites.Sequence(
        "Move what is on top",
        memory=True,
        children=[
            Recover(robot_model, ledger),
            LookAtBin1(robot_model, ledger, CLOUD_LOOK_WAIT),
            ReadBin1Cloud(ledger),
            Bin1HasPoints(ledger),
            MakeStirOrPick(robot_model, ledger, select),
        ],
    )
    keep_going = py_trees.decorators.FailureIsRunning(
        name="Keep going", child=py_trees.decorators.SuccessIsRunning(name="Next", child=move_one)
    )
    task = py_trees.composites.Sequence(
        "Clear bin1 from the cloud",
        memory=True,
        children=[
            WaitUntil(CLOUD_SETTLE_TIME),
            py_trees.composites.Selector(
                "Until bin1 looks empty",
                memory=False,
                children=[Bin1LooksEmpty(ledger), keep_going],
            ),
            MoveHome(robot_model),
        ],
    )
    root = py_trees.decorators.OneShot(
        name="Once", child=task, policy=py_trees.common.OneShotPolicy.ON_COMPLETION
    )
    root.ledger = ledger
    return root


__all__ = [
    "CLOUD_LOOK_WAIT",
    "CLOUD_SETTLE_TIME",
    "LIFT_CLEARANCE",
    "MakeClutterTree",
    "MakeCloudClearingTree",
    "MakeStirOrPick",
]
