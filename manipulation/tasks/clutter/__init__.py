"""Clutter clearing (thesis 6.2.1, fig. 3-4): the six YCB objects lie where they fell in bin1;
the robot moves them into bin2, one at a time, on ground-truth poses, on the full perception
stack, or from the point cloud alone, and the run says how many it cleared and why the others
were not.

- `bins`: the bins' insides (BinVolume) and which bin an object is in (`where`).
- `ledger`: what a run tried and what came of it (Attempt, ClutterLedger, CloudLedger).
- `behaviors`: waiting, choosing, recovering and looking (WaitUntilSettled, ChooseNext, ...).
- `picking`: Pick and Place for clutter, on poses (ClutterPick, BinPlace).
- `cloud`: the actions on the merged point cloud (ReadBin1Cloud, CloudPick, DropInBin2, ...).
- `stirring`: pushing the pile when it offers no grasp, and tipping a flat box on end against a
  wall (stir_strokes, StirBin1).
- `pose_stirring`: the same stirs for the tree on poses (pose_cloud, PoseStirCalledFor, ...).
- `recording`: each attempt recorded in its ledger (RecordAttempt, RecordCloudAttempt).
- `well_seen`: picks on the poses the cloud bears out (ChooseWellSeen, WellSeenPick).
- `trees`: the trees (MakeClutterTree, MakeCloudClearingTree, MakeStirOrPick).
- `runner`: `run_clutter_clearing` and its ClutterResult.
The cloud run's diagram builder is manipulation.integration.cloud_diagram.
"""

from manipulation.integration.cloud_diagram import (
    CLOUD_FORCE_LIMIT,
    BuildCloudClearingDiagram,
    CloudClearingDiagram,
)
from manipulation.tasks.clutter.behaviors import (
    Bin1Done,
    ChooseNext,
    IsTarget,
    Look,
    LookAtBin1,
    Recover,
    WaitUntil,
    WaitUntilSettled,
)
from manipulation.tasks.clutter.bins import (
    SOURCE_BIN,
    TARGET_BIN,
    BinVolume,
    bin_boxes,
    bin_volumes,
    where,
)
from manipulation.tasks.clutter.cloud import (
    BLOCKED_ERROR,
    CARRY_HEIGHT,
    CARRY_SPEED,
    CLOUD_SQUEEZE,
    EMPTY_POINTS,
    MAX_FAILURES_IN_A_ROW,
    Bin1HasPoints,
    Bin1LooksEmpty,
    CloudPick,
    DropInBin2,
    ReadBin1Cloud,
)
from manipulation.tasks.clutter.ledger import (
    FAILURE_CAUSES,
    MAX_ATTEMPTS,
    NO_GO_RADIUS,
    OUTSIDE_REACH,
    Attempt,
    CloudLedger,
    ClutterLedger,
)
from manipulation.tasks.clutter.picking import (
    CLUTTER_MIN_DISTANCE,
    NEIGHBOUR_OVERLAP,
    BinPlace,
    ClutterPick,
)
from manipulation.tasks.clutter.pose_stirring import (
    POSE_CLOUD_POINTS,
    STIRS_PER_CLEAR,
    NothingToStir,
    PoseStirCalledFor,
    ReadBin1FromPoses,
    pose_cloud,
    pose_stir_called_for,
)
from manipulation.tasks.clutter.recording import (
    ATTEMPT_TIMEOUT,
    RecordAttempt,
    RecordCloudAttempt,
)
from manipulation.tasks.clutter.runner import (
    LOOK_TIME,
    MAX_TIME,
    PERCEPTIONS,
    ClutterResult,
    clutter_scenario,
    run_clutter_clearing,
)
from manipulation.tasks.clutter.stirring import (
    MAX_STIRS,
    STIR_AFTER_FAILURES,
    STIR_CORNER_ROOM,
    STIR_DEPTH,
    STIR_PRESS,
    STIR_RUN_UP,
    STIR_TILTS_DEG,
    STIR_WALL_MARGIN,
    TIP_BACK,
    TIP_BLOCKED_ERROR,
    TIP_END_FROM_WALL,
    TIP_LOW,
    TIP_OVER,
    StirBin1,
    StirCalledFor,
    StirStroke,
    stir_strokes,
)
from manipulation.tasks.clutter.trees import (
    MakeCloudClearingTree,
    MakeClutterTree,
    MakeStirOrPick,
)
from manipulation.tasks.clutter.well_seen import (
    HELD_POINTS,
    POSE_SUPPORT,
    TARGET_RADIUS,
    ChooseWellSeen,
    WellSeenPick,
    between_fingers,
    gripper_overlap,
    pose_support,
    split_at,
)

__all__ = [
    "ATTEMPT_TIMEOUT",
    "Attempt",
    "BLOCKED_ERROR",
    "Bin1Done",
    "Bin1HasPoints",
    "Bin1LooksEmpty",
    "BinPlace",
    "BinVolume",
    "BuildCloudClearingDiagram",
    "CARRY_HEIGHT",
    "ChooseWellSeen",
    "HELD_POINTS",
    "POSE_SUPPORT",
    "TARGET_RADIUS",
    "WellSeenPick",
    "between_fingers",
    "gripper_overlap",
    "split_at",
    "pose_support",
    "CARRY_SPEED",
    "CLOUD_FORCE_LIMIT",
    "CLOUD_SQUEEZE",
    "CLUTTER_MIN_DISTANCE",
    "ChooseNext",
    "CloudClearingDiagram",
    "CloudLedger",
    "CloudPick",
    "ClutterLedger",
    "ClutterPick",
    "ClutterResult",
    "DropInBin2",
    "EMPTY_POINTS",
    "FAILURE_CAUSES",
    "IsTarget",
    "LOOK_TIME",
    "Look",
    "LookAtBin1",
    "MAX_ATTEMPTS",
    "MAX_FAILURES_IN_A_ROW",
    "MAX_STIRS",
    "MAX_TIME",
    "MakeCloudClearingTree",
    "MakeClutterTree",
    "MakeStirOrPick",
    "NEIGHBOUR_OVERLAP",
    "NO_GO_RADIUS",
    "NothingToStir",
    "OUTSIDE_REACH",
    "PERCEPTIONS",
    "POSE_CLOUD_POINTS",
    "PoseStirCalledFor",
    "ReadBin1Cloud",
    "ReadBin1FromPoses",
    "RecordAttempt",
    "RecordCloudAttempt",
    "Recover",
    "SOURCE_BIN",
    "STIR_AFTER_FAILURES",
    "STIR_CORNER_ROOM",
    "STIR_DEPTH",
    "STIR_PRESS",
    "STIR_RUN_UP",
    "STIR_TILTS_DEG",
    "STIR_WALL_MARGIN",
    "STIRS_PER_CLEAR",
    "StirBin1",
    "StirCalledFor",
    "StirStroke",
    "TARGET_BIN",
    "TIP_BACK",
    "TIP_BLOCKED_ERROR",
    "TIP_END_FROM_WALL",
    "TIP_LOW",
    "TIP_OVER",
    "WaitUntil",
    "WaitUntilSettled",
    "bin_boxes",
    "bin_volumes",
    "clutter_scenario",
    "pose_cloud",
    "pose_stir_called_for",
    "run_clutter_clearing",
    "stir_strokes",
    "where",
]
