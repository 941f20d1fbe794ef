"""The ledgers of a clutter-clearing run: what the tree tried and what came of it. The tree's
behaviours read them to choose (what is worth a try, when bin1 is done, when to stir) and the
runner reads them for its result. ClutterLedger holds the attempts on objects by their poses;
CloudLedger the attempts on what the merged cloud shows in bin1, and the last look at it.

An attempt's outcome is "running", "cleared", a failure cause (FAILURE_CAUSES, the values of
planning.failure_causes.FailureCause), or for a stir "stirred" or "stir_failed"."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from manipulation.models import YCB_OBJECTS
from manipulation.perception import downsample, estimate_normals, make_point_cloud
from manipulation.perception.grasp_selection import outside_boxes
from manipulation.planning.behaviors import Z_W, RobotModel, down_grasp_candidates, object_extent
from manipulation.planning.failure_causes import PLANNING_FAILURES, FailureCause
from manipulation.station import GRIPPER
from manipulation.tasks.clutter.bins import SOURCE_BIN, bin_boxes, bin_volumes, where

logger = logging.getLogger("manipulation.integration")

# The causes a failed attempt is recorded under (planning.failure_causes.FailureCause, in its
# order); an attempt's outcome is one of them, or "cleared".
FAILURE_CAUSES = tuple(c.value for c in FailureCause)
MAX_ATTEMPTS = 3  # executed attempts per object (ClutterLedger.failures)
# Two poses of the bin's contents are the same world when no object moved more than this.
SAME_WORLD = (0.01, np.radians(5.0))  # m, rad
VOXEL_SIZE = 0.005  # m between the cloud's points once it is downsampled
WALL_MARGIN = 0.005  # m: points this close to the bin's walls and floor are the bin's
ABOVE_RIM = 0.12  # m: points higher above bin1's rim are the robot's, not the pile's
OUTSIDE_REACH = 0.15  # m outside bin1's walls that what lies on or over its rim is seen
ROBOT_MARGIN = 0.03  # m: points this near the robot's collision shapes are the robot's
NORMAL_RADIUS = 0.012  # m: the normals are fit to the neighbours this close
# A target of a stir (stirring.stir_strokes) this close across (m) and in height (m) to a top
# stirred since the last cleared pick is that top again: the strokes of other tops go first.
STIR_REPEAT_RADIUS = 0.02
STIR_REPEAT_HEIGHT = 0.02
# m: a grasp centred this close across to where the arm was blocked on the way to one, or
# the fingers closed on nothing (since the last cleared pick), is not tried: the next plan
# there meets the same thing, or the cloud there shows what the fingers cannot hold.
NO_GO_RADIUS = 0.03


def _same_world(a: dict, b: dict, cylinders=()) -> bool:
    """Whether no object moved more than SAME_WORLD between poses `a` and `b`. A can of
    `cylinders` (names) is the same however it turned about its axis (its y): one lying on its
    side rolls, slowly, for as long as it lies there, and its grasps are the same."""
    for name, X in a.items():
        Y = b.get(name)
        if Y is None:
            return False
        if name in cylinders:
            cos = abs(X.rotation().col(1) @ Y.rotation().col(1))
            turned = np.arccos(np.clip(cos, -1.0, 1.0))
        else:
            turned = (X.rotation().inverse() @ Y.rotation()).ToAngleAxis().angle()
        if (
            np.linalg.norm(X.translation() - Y.translation()) > SAME_WORLD[0]
            or turned > SAME_WORLD[1]
        ):
            return False
    return len(a) == len(b)


@dataclasses.dataclass
class Attempt:
    """One pick and place of `object`: simulated start and end times (s), `outcome` ("cleared",
    "running", or a failure cause), the failing action's `reason`, and the grasp Pick chose.
    `kind` "stir" is a push through the pile (cloud clearing), not a pick: its outcome is
    "stirred" or "stir_failed", and it is not counted among the failed attempts. `on`: what it
    was planned on, "pose" (an object's pose) or "cloud" (what the cloud shows)."""

    object: str
    t_start: float
    t_end: float | None = None
    outcome: str = "running"
    reason: str = ""
    grasp: str = ""
    kind: str = "pick"
    on: str = "pose"


def is_stir(attempt) -> bool:
    """Whether `attempt` is a stir of the pile (not a pick)."""
    return attempt.kind == "stir"


class ClutterLedger:
    """The attempts of one run, shared by the tree's ChooseNext, Bin1Done and RecordAttempt
    (and read by the runner). `poses_after[i]` is the world (the pose bundle) when attempt i
    ended."""

    def __init__(self, robot_model: RobotModel, objects):
        self.robot = robot_model
        self.objects = tuple(objects)
        self.cylinders = {
            n for n, m in robot_model.objects.items() if YCB_OBJECTS[m]["shape"] == "cylinder"
        }
        self.bins = bin_volumes(robot_model)
        self.attempts: list[Attempt] = []
        self.poses_after: list[dict] = []
        self.current: Attempt | None = None
        self.unseen: set[str] = set()  # objects the last `order` had no pose for
        # Objects that were ever seen in bin1 (a pose there): perception may place one
        # elsewhere, or not at all, for the whole run.
        self.seen_in_bin1: set[str] = set()
        # When LookAtBin1 last finished (s): the poses read after it are a fresh look.
        self.last_look: float | None = None
        # The cloud ledger of a tree that also grasps from the cloud (MakeClutterTree).
        self.cloud = None

    def looked_since_last_attempt(self) -> bool:
        """Whether the tree has looked at the bins (LookAtBin1) since the last attempt ended."""
        if self.last_look is None:
            return False
        ends = [a.t_end for a in self.attempts if a.t_end is not None]
        return not ends or self.last_look >= max(ends) - 1e-9

    def failures(self, name: str) -> int:
        """The executed attempts on `name` that failed (MAX_ATTEMPTS counts these): one that
        planned no grasp (PLANNING_FAILURES) moved nothing, and is tried again whenever the
        pile has changed (`blocked`)."""
        return sum(
            a.object == name and a.outcome not in ("cleared", *PLANNING_FAILURES)
            for a in self.attempts
            if a.outcome != "running"
        )

    def blocked(self, name: str, poses: dict) -> bool:
        """Whether the last attempt on `name` failed and nothing in bin1 has moved since (what
        moves elsewhere, an object falling off the table or rolling in bin2, changes no grasp
        in bin1)."""
        for a, after in zip(reversed(self.attempts), reversed(self.poses_after), strict=False):
            if a.object == name:
                if a.outcome == "cleared":
                    return False
                pile = {
                    n
                    for world in (after, poses)
                    for n, X in world.items()
                    if where(self.bins, X) == SOURCE_BIN
                }
                return _same_world(
                    {n: X for n, X in after.items() if n in pile},
                    {n: X for n, X in poses.items() if n in pile},
                    self.cylinders,
                )
        return False

    def order(self, poses: dict) -> list[str]:
        """The objects in bin1 still worth a try, best first: those that a grasp from above
        fits first (Pick's grasp="down": down onto the object, across a side narrow enough for
        the WSG's stroke), then the topmost first (its top highest: nothing lies on it). An
        object whose attempt failed is not tried again until something in the bin has moved
        (the same attempt would fail the same way), and not after MAX_ATTEMPTS."""
        ranked = []
        self.unseen = {n for n in self.objects if n not in poses}
        for name in self.objects:
            X = poses.get(name)
            if X is None or where(self.bins, X) != SOURCE_BIN:
                continue
            self.seen_in_bin1.add(name)
            if self.failures(name) >= MAX_ATTEMPTS or self.blocked(name, poses):
                continue
            model = self.robot.objects[name]
            graspable = bool(down_grasp_candidates(model, X, opening=GRIPPER.max_opening))
            top = X.translation()[2] + object_extent(model, X.rotation(), Z_W) / 2
            ranked.append((not graspable, -round(float(top), 3), name))
        return [r[-1] for r in sorted(ranked)]

    def start(self, attempt: Attempt):
        self.current = attempt
        self.attempts.append(attempt)
        self.poses_after.append({})

    def finish(self, outcome: str, reason: str, t: float, poses: dict):
        a = self.current
        a.outcome, a.reason, a.t_end = str(outcome), reason, t
        self.poses_after[-1] = dict(poses)
        self.current = None
        if outcome == "cleared" and self.cloud is not None:
            self.cloud.cleared()  # the pile has changed: every place is worth a try again
        logger.info(
            "attempt on %s at t = %.1f-%.1f s: %s%s",
            a.object,
            a.t_start,
            t,
            outcome,
            f" ({reason})" if reason else "",
        )


class CloudLedger:
    """The attempts of one cloud run, shared by the tree and read by the runner: `attempts`
    (Attempt; the runner fills in `object`), the failed grasps' points (`avoid`), those
    where the arm was blocked on the way or the fingers closed on nothing (`no_go`), the tops
    stirred (`stirred`, 3 x M points each; these three since the last cleared pick), the
    cropped cloud of the last look (`bin1_points`, 3 x N) and when it was taken."""

    def __init__(self, robot_model: RobotModel):
        self.robot = robot_model
        self.bins = bin_volumes(robot_model)
        self.source = self.bins[SOURCE_BIN]
        self.boxes = bin_boxes(robot_model, SOURCE_BIN)
        plant = robot_model.plant
        base = plant.GetBodyByName("iiwa_link_0", robot_model.iiwa)
        self.base_xy = plant.EvalBodyPoseInWorld(plant.CreateDefaultContext(), base).translation()[
            :2
        ]
        self.attempts: list = []
        self.current = None
        self.avoid: list[np.ndarray] = []
        self.no_go: list[np.ndarray] = []
        self.stirred: list[np.ndarray] = []
        self.bin1_points: np.ndarray | None = None
        self.bin1_normals: np.ndarray | None = None
        self.bin1_walls: np.ndarray | None = None
        self.last_look: float | None = None
        self.objects = tuple(robot_model.objects)
        self.seen_in_bin1: set[str] = set()  # nothing is recognised, so none is ever seen

    def picks(self) -> list:
        """The pick attempts (not the stirs)."""
        return [a for a in self.attempts if not is_stir(a)]

    def stirs(self) -> list:
        return [a for a in self.attempts if is_stir(a)]

    def looked_since_last_attempt(self) -> bool:
        if self.last_look is None or self.bin1_points is None:
            return False
        ends = [a.t_end for a in self.attempts if a.t_end is not None]
        return not ends or self.last_look >= max(ends) - 1e-9

    def failures_in_a_row(self) -> int:
        n = 0
        for a in reversed(self.attempts):
            if a.outcome == "running" or is_stir(a):
                continue
            if a.outcome == "cleared":
                break
            n += 1
        return n

    def look(self, cloud, t: float, q=None, wsg_width: float = 0.0):
        """Keeps what `cloud` (the merged cloud, in W) shows in bin1 (`crop`) and its normals
        (NORMAL_RADIUS), as the look at time t. With the arm's configuration `q` (and the
        fingers `wsg_width` apart), the points within ROBOT_MARGIN of the robot are left out:
        when the arm cannot go home, the look is taken with it in view, and a grasp of its own
        fingers would hold nothing."""
        p, self.bin1_walls = self.crop(cloud)
        if q is not None:
            p = p[:, ~self.robot.near_robot(p, q, wsg_width, ROBOT_MARGIN)]
            walls = self.bin1_walls
            self.bin1_walls = walls[:, ~self.robot.near_robot(walls, q, wsg_width, ROBOT_MARGIN)]
        self.bin1_points, self.last_look = p, float(t)
        self.bin1_normals = (
            estimate_normals(make_point_cloud(p), NORMAL_RADIUS).normals()
            if p.shape[1]
            else np.zeros((3, 0))
        )

    def crop(self, cloud) -> tuple[np.ndarray, np.ndarray]:
        """The points of `cloud` (a Drake PointCloud in W) inside bin1 clear of its walls and
        floor, and those the gripper must not touch: its walls and floor (up to ABOVE_RIM over
        the rim) and what lies on its rim or over it, up to OUTSIDE_REACH outside; each
        downsampled to VOXEL_SIZE (the second, coarser): (3 x N, 3 x M)."""
        p = cloud.xyzs()
        p = p[:, np.all(np.isfinite(p), axis=0)]
        b = self.source
        p_S = b.X_WS.inverse().multiply(p)

        def within(margin):  # bin1's footprint grown by margin, up to ABOVE_RIM over the rim
            return (
                (np.abs(p_S[0]) < b.half_x + margin)
                & (np.abs(p_S[1]) < b.half_y + margin)
                & (p[2] < b.rim_z + ABOVE_RIM)
            )

        inside = within(0.03) & (p[2] > b.floor_z - 0.03)
        # What lies on the rim or over it, outside: an object dropped there sticks out of the
        # crop, and the fingers must not come down on the part the crop leaves out.
        over_rim = ~inside & within(OUTSIDE_REACH) & (p[2] > b.rim_z - 0.02)
        outside = p[:, over_rim]
        p = p[:, inside]
        pile = outside_boxes(p, self.boxes, WALL_MARGIN)

        def thin(q, size):
            return downsample(make_point_cloud(q), size).xyzs() if q.shape[1] else q

        # The walls only stop the gripper: coarser points do.
        return (
            thin(p[:, pile], VOXEL_SIZE),
            thin(np.hstack([p[:, ~pile], outside]), 2 * VOXEL_SIZE),
        )

    def near_no_go(self, p_W) -> bool:
        """Whether `p_W` is within NO_GO_RADIUS across of a place in `no_go`."""
        return any(np.linalg.norm(np.asarray(p_W)[:2] - b[:2]) < NO_GO_RADIUS for b in self.no_go)

    def stirred_before(self, target) -> bool:
        """Whether `target` (a stir's target, in W) lies on a top stirred since the last
        cleared pick (within STIR_REPEAT_RADIUS across and STIR_REPEAT_HEIGHT in height of
        one of its points)."""
        target = np.asarray(target, dtype=float)
        return any(
            np.any(
                (np.hypot(*(top[:2] - target[:2, None])) < STIR_REPEAT_RADIUS)
                & (np.abs(top[2] - target[2]) < STIR_REPEAT_HEIGHT)
            )
            for top in self.stirred
        )

    def cleared(self):
        """A pick succeeded: the pile has changed, every place is worth a try again."""
        self.avoid.clear()
        self.no_go.clear()
        self.stirred.clear()

    def start(self, attempt):
        self.current = attempt
        self.attempts.append(attempt)

    def finish(self, outcome: str, reason: str, t: float):
        a = self.current
        a.outcome, a.reason, a.t_end = str(outcome), reason, t
        self.current = None
        logger.info(
            "cloud attempt %d at t = %.1f-%.1f s: %s%s",
            len(self.attempts),
            a.t_start,
            t,
            outcome,
            f" ({reason})" if reason else "",
        )


__all__ = [
    "ABOVE_RIM",
    "FAILURE_CAUSES",
    "MAX_ATTEMPTS",
    "NORMAL_RADIUS",
    "NO_GO_RADIUS",
    "OUTSIDE_REACH",
    "ROBOT_MARGIN",
    "SAME_WORLD",
    "STIR_REPEAT_HEIGHT",
    "STIR_REPEAT_RADIUS",
    "VOXEL_SIZE",
    "WALL_MARGIN",
    "Attempt",
    "ClutterLedger",
    "CloudLedger",
    "is_stir",
]
