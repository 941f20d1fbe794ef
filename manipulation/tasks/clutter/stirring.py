"""Stirring the pile when it offers no grasp: StirBin1 pushes the closed fingertips through a top
of the pile, towards the empty part of bin1, or rolls what lies against a wall away from it
(stir_strokes), the gripper upright or leaned away from the robot (which reaches the far side
of bin1), or tips a box lying flat, too wide for the stroke every way (the cracker box), on end
against a wall: the fingertips push it to the wall and up its far end, whose face they lift by
friction, and it turns about its edge on the wall until it leans there, upright enough to be
grasped across its thickness. A pile that offers no grasp offers another once it has moved.
StirCalledFor says when: no grasp fits (or none can be reached), or STIR_AFTER_FAILURES picks
in a row failed; at most MAX_STIRS a run. A top stirred since the last cleared pick is stirred
after the others: stirred again, it mostly stays put. A stir whose arm is blocked rises from
where it is: kept pushing, the arm's command would run ahead of it (the plan runner takes a
plan that starts more than 0.1 rad from its command only where the arm stands still)."""

from __future__ import annotations

import dataclasses
import itertools
import logging

import numpy as np
from py_trees.common import Status
from pydrake.math import RigidTransform
from scipy.spatial import cKDTree

from manipulation.perception.grasp_selection import grasp_rotation
from manipulation.planning import ik
from manipulation.planning.behaviors import MOTION, PICK, Condition, RobotModel
from manipulation.planning.failure_causes import FailureCause
from manipulation.station import GRIPPER
from manipulation.tasks.clutter.cloud import (
    BLOCKED_ERROR,
    CLOUD_MAX_GRASPS,
    CLOUD_MIN_DISTANCE,
    CloudAction,
    arm_blocked,
)
from manipulation.tasks.clutter.ledger import CloudLedger, is_stir

logger = logging.getLogger("manipulation.integration")

MAX_STIRS = 16  # stirs of the pile in a run
STIR_AFTER_FAILURES = 3  # failed attempts in a row (of any cause) that call for a stir
STIR_DEPTH = 0.035  # m below the top of the pile that the closed fingertips push
STIR_FLOOR = 0.03  # m above bin1's floor that the fingertips stay, at least
STIR_RUN_UP = 0.06  # m before the top point that the stroke starts
STIR_FOLLOW = 0.09  # m past it that the stroke ends
STIR_WALL_MARGIN = 0.03  # m the fingertips keep from bin1's walls (the planner checks the rest)
STIR_CELL = 0.02  # m: the grid the empty part of bin1 is found on
STIR_NEAR_WALL = 0.07  # m: a top this close to a wall is rolled away from it first
# m from the wall along which it rolls that a roll's start is also tried, when the top reaches
# there: pressed in a corner, the gripper's body (146 mm across the stroke) meets that wall.
STIR_CORNER_ROOM = 0.09
# A stir's top: the points less than STIR_TOP_HEIGHT (m) below its highest one, joined to it
# by steps of at most STIR_TOP_STEP (m) across. The targets are the highest points of
# different tops (a box's flat top is one target, not four).
STIR_TOP_HEIGHT = 0.01
STIR_TOP_STEP = 0.012
STIR_PRESS = 0.005  # m into the top the fingertips press, rolling it
STIR_TILTS_DEG = (0.0, 20.0, 40.0)  # the stroke's approach leaned away from the robot
STIR_SPEED = 0.04  # m/s along the stroke (a slow push moves objects, not the arm)
# A top at most TIP_MAX_HEIGHT (m) above bin1's floor, longer and wider than the widest grasp,
# is a flat box: tipped on end against a wall that its length points to (along the bin's axis
# nearest it: pushed there, a box turned off the wall turns square with it), when nothing lies
# between, and nothing stands where the fingertips come down, TIP_BACK (m) behind its far end
# and TIP_LOW (m) above the floor. They push it to the wall, then on a line to
# TIP_END_FROM_WALL (m) from the wall and TIP_OVER (m) higher than the box is long. Pressing on
# the box, the arm falls a few tenths of a radian behind its plan: TIP_BLOCKED_ERROR blocks it.
TIP_MAX_HEIGHT = 0.08
TIP_BACK = 0.015
TIP_LOW = 0.02
TIP_END_FROM_WALL = 0.04
TIP_OVER = 0.03
TIP_BLOCKED_ERROR = 0.45


@dataclasses.dataclass(frozen=True)
class StirStroke:
    """A push of the closed fingertips (points in W) from `start` through the points `via` to
    `end` on straight lines (a stir: one line at one height), at `target`, the highest point of
    a top of the pile; `top` (3 x M): the points of that top (STIR_TOP_HEIGHT), the target
    alone if not given. `tip`: the stroke tips a flat box on end (it presses on the box)."""

    start: np.ndarray
    end: np.ndarray
    target: np.ndarray
    top: np.ndarray | None = dataclasses.field(default=None, compare=False, repr=False)
    via: tuple = ()
    tip: bool = False

    def __post_init__(self):
        if self.top is None:
            object.__setattr__(self, "top", np.asarray(self.target, dtype=float)[:, None])

    @property
    def direction(self) -> np.ndarray:
        """The level direction of the stroke's first line."""
        d = np.asarray((self.via or (self.end,))[0] - self.start, dtype=float)
        d[2] = 0.0
        return d / np.linalg.norm(d)

    @property
    def points(self) -> list:
        return [self.start, *self.via, self.end]

    def describe(self) -> str:
        """The stroke as StirBin1's feedback and its attempt's record give it: "stir from [x, y,
        z] to [x, y, z]" (m, to the mm), "tip from ..." for a tip."""
        kind = "tip" if self.tip else "stir"
        return f"{kind} from {np.round(self.start, 3).tolist()} to {np.round(self.end, 3).tolist()}"


def stir_strokes(p_W: np.ndarray, source, max_targets: int = 4) -> list[StirStroke]:
    """Pushes that topple or spread the pile in `source` (a bins.BinVolume) that the cloud
    `p_W` (3 x N, in W, cropped to its inside) shows, best first: through the highest points
    of its tops (STIR_TOP_HEIGHT; at least 6 cm apart), STIR_DEPTH below them, towards the
    emptiest part of the bin (the middle of the STIR_CELL cells with no points), or turned 45
    or 90 degrees from there. Before all of them, a flat box is tipped on end against a wall
    (TIP_MAX_HEIGHT), towards either end that has room: nothing else makes it graspable.
    A stroke is kept if both its ends keep STIR_WALL_MARGIN from the walls, and nothing the
    cloud shows stands where the fingers and the gripper's body come down at its start. A top
    within STIR_NEAR_WALL of a wall is first pressed on (STIR_PRESS) and rolled or dragged
    straight away from that wall; in a corner, also where it reaches STIR_CORNER_ROOM from the
    other wall."""
    p_W = np.asarray(p_W, dtype=float)
    if p_W.ndim != 2 or p_W.shape[0] != 3:
        raise ValueError(f"stir_strokes: p_W must be 3 x N points, got shape {p_W.shape}")
    if p_W.shape[1] == 0:
        return []
    X_SW = source.X_WS.inverse()
    p_S = X_SW.multiply(p_W)
    hx, hy = source.half_x - STIR_WALL_MARGIN, source.half_y - STIR_WALL_MARGIN
    empty_middle = _empty_middle(p_S, hx, hy)
    targets, tops = _stir_targets(p_W, p_S, max_targets)
    tips, strokes = [], []
    for k, top in zip(targets, tops, strict=False):
        tips += _tips_against_a_wall(p_W, p_S, k, top, source)
        strokes += _rolls_from_a_wall(p_W, p_S, k, top, source, hx, hy)
        strokes += _pushes_through(p_W, p_S, k, top, source, hx, hy, empty_middle)
    return tips + strokes


def _empty_middle(p_S: np.ndarray, hx: float, hy: float) -> np.ndarray:
    """The emptiest part of the bin (in its frame S, within hx, hy of its middle): the middle of
    the STIR_CELL cells with no points of p_S (3 x N, in S)."""
    xs = np.arange(-hx, hx + 1e-9, STIR_CELL)
    ys = np.arange(-hy, hy + 1e-9, STIR_CELL)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    ix = np.floor((p_S[0] + hx) / STIR_CELL + 0.5).astype(int)
    iy = np.floor((p_S[1] + hy) / STIR_CELL + 0.5).astype(int)
    occupied = np.zeros(gx.shape, dtype=bool)
    ok = (ix >= 0) & (ix < len(xs)) & (iy >= 0) & (iy < len(ys))
    occupied[ix[ok], iy[ok]] = True
    empty = cells[~occupied.ravel()]
    return empty.mean(axis=0) if len(empty) else np.zeros(2)


def _stir_targets(p_W: np.ndarray, p_S: np.ndarray, max_targets: int) -> tuple[list, list]:
    """The stirs' targets, highest first, up to `max_targets`: the indices of the highest
    points, each at least 6 cm from the ones before and not on their tops; and their tops
    (3 x M points each, _top_of)."""
    targets, tops = [], []
    on_a_top = np.zeros(p_W.shape[1], dtype=bool)
    # (Heights are world heights, p_W[2]: the bin is level.)
    for k in np.argsort(-p_W[2]):
        if not on_a_top[k] and all(np.linalg.norm(p_S[:2, k] - p_S[:2, j]) > 0.06 for j in targets):
            targets.append(k)
            top = _top_of(p_W, k)
            on_a_top |= top
            tops.append(p_W[:, top].copy())
            if len(targets) == max_targets:
                break
    return targets, tops


def _tips_against_a_wall(p_W, p_S, k: int, top, source) -> list[StirStroke]:
    """The strokes that tip the flat box whose top (3 x M, in W) has its highest point at k on
    end against a wall (the module's docstring, TIP_MAX_HEIGHT): none if the top is higher, or
    narrower than the widest grasp either way."""
    top_S = source.X_WS.inverse().multiply(top)
    highest = np.max(top[2])
    # (A point of a box's side is a target of its own, whose top reaches the box's top.)
    if top.shape[1] < 3 or highest > p_W[2, k] + 1e-6 or highest - source.floor_z > TIP_MAX_HEIGHT:
        return []
    middle = top_S[:2].mean(axis=1)
    spread = top_S[:2] - middle[:, None]
    _, axes = np.linalg.eigh(spread @ spread.T)
    width, length = (np.ptp(axes[:, i] @ spread) for i in (0, 1))
    if width <= ik.MAX_GRASP_WIDTH:
        return []
    axis = int(np.argmax(np.abs(axes[:, 1])))  # the bin's axis nearest the box's length
    other = 1 - axis
    wall = (source.half_x, source.half_y)[axis]
    across = np.abs(p_S[other] - middle[other])
    breadth = np.ptp(top_S[other])  # across the bin's axis (wider than `width` turned off it)
    lo, hi = np.min(top_S[axis]), np.max(top_S[axis])
    # Nothing lies on it (the side of a box is not a top of its own).
    on = (p_S[axis] > lo) & (p_S[axis] < hi) & (across < breadth / 2)
    if np.any(on & (p_W[2] > highest + 0.005)):
        return []
    strokes = []
    for sign in (1.0, -1.0) if hi > -lo else (-1.0, 1.0):  # the nearer wall first
        along = sign * p_S[axis]
        near, far = (hi, lo) if sign > 0 else (-lo, -hi)
        start = far - TIP_BACK
        # Room for the fingertips behind it, nothing between it and the wall, nor where the
        # fingertips and the gripper's body (146 x 50 mm, across the stroke, a finger's
        # length up) come down.
        raised = p_W[2] > source.floor_z + TIP_LOW + 0.01
        between = (along > near + 0.005) & (across < breadth / 2 + 0.01) & raised
        fingers = (np.abs(along - start) < 0.03) & (along < far - 0.003) & (across < 0.03) & raised
        body = (
            (np.abs(along - start) < 0.035)
            & (across < 0.08)
            & (p_W[2] > source.floor_z + TIP_LOW + GRIPPER.finger_length - 0.01)
        )
        if start < STIR_WALL_MARGIN - wall or np.any(between | fingers | body):
            continue
        line = [start, start + max(wall - near, 0.0), wall - TIP_END_FROM_WALL]
        # Its length along the axis; turned off it, its own (it turns square at the wall).
        heights = [TIP_LOW, TIP_LOW, TIP_LOW + min(length, near - far) + TIP_OVER]
        points = []
        for a, h in zip(line, heights, strict=True):
            q = np.zeros(3)
            q[axis], q[other] = sign * a, middle[other]
            p = source.X_WS.multiply(q)
            p[2] = source.floor_z + h
            points.append(p)
        via = (points[1],) if line[1] - line[0] > 0.01 else ()
        strokes.append(StirStroke(points[0], points[2], p_W[:, k].copy(), top, via, tip=True))
    return strokes


def _rolls_from_a_wall(p_W, p_S, k: int, top, source, hx: float, hy: float) -> list[StirStroke]:
    """The strokes that press on target k when it lies within STIR_NEAR_WALL of a wall and roll
    or drag it straight away from that wall (in a corner, also from STIR_CORNER_ROOM off the
    other wall, where its top reaches); none if it lies farther from the walls."""
    strokes = []
    t = p_S[:, k]
    # Against a wall, nothing fits between: the fingertips press on its top and roll or
    # drag it away from the wall.
    room = np.array([hx + STIR_WALL_MARGIN - abs(t[0]), hy + STIR_WALL_MARGIN - abs(t[1])])
    wall = int(np.argmin(room))
    if room[wall] < STIR_NEAR_WALL:
        u = np.zeros(2)
        u[wall] = -np.sign(t[wall])
        start = np.clip(t[:2], [-hx, -hy], [hx, hy])
        starts = [start]
        other = 1 - wall
        if room[other] < STIR_CORNER_ROOM:
            # In a corner: also pressed farther from the other wall, where the top
            # reaches (cloud points as high within 15 mm there).
            moved = start.copy()
            moved[other] = np.sign(t[other]) * (
                (hx, hy)[other] + STIR_WALL_MARGIN - STIR_CORNER_ROOM
            )
            under = (np.hypot(*(p_S[:2] - moved[:, None])) < 0.015) & (p_W[2] > p_W[2, k] - 0.015)
            if np.any(under):
                starts.append(moved)
        for start in starts:
            end = np.clip(start + STIR_FOLLOW * u, [-hx, -hy], [hx, hy])
            if np.linalg.norm(end - start) < 0.03:
                continue
            ends = [source.X_WS.multiply(np.array([q[0], q[1], 0.0])) for q in (start, end)]
            for e in ends:
                e[2] = max(source.floor_z + STIR_FLOOR, p_W[2, k] - STIR_PRESS)
            strokes.append(StirStroke(ends[0], ends[1], p_W[:, k].copy(), top))
    return strokes


def _pushes_through(
    p_W, p_S, k: int, top, source, hx: float, hy: float, empty_middle
) -> list[StirStroke]:
    """The strokes through target k, STIR_DEPTH below it, towards `empty_middle` (in S) or
    turned 45 or 90 degrees from there: those whose ends keep within hx, hy of the bin's middle
    and whose start has room for the fingers and the gripper's body."""
    strokes = []
    t = p_S[:, k]
    z_tip = max(source.floor_z + STIR_FLOOR, p_W[2, k] - STIR_DEPTH)
    toward = empty_middle - t[:2]
    if np.linalg.norm(toward) < 0.02:
        toward = -t[:2]  # towards the middle of the bin
    if np.linalg.norm(toward) < 0.02:
        toward = np.array([1.0, 0.0])
    toward = toward / np.linalg.norm(toward)
    for turn in np.radians([0.0, 45.0, -45.0, 90.0, -90.0]):
        c, s_ = np.cos(turn), np.sin(turn)
        u = np.array([c * toward[0] - s_ * toward[1], s_ * toward[0] + c * toward[1]])
        start = t[:2] - STIR_RUN_UP * u
        end = t[:2] + STIR_FOLLOW * u
        if np.any(np.abs(start) > [hx, hy]):
            continue
        # The stroke stops at the margin.
        for i in range(2):
            if abs(end[i]) > (hx, hy)[i]:
                end = start + (end - start) * (
                    (np.sign(end[i]) * (hx, hy)[i] - start[i]) / (end[i] - start[i])
                )
        if np.linalg.norm(end - t[:2]) < 0.03 or np.dot(end - t[:2], u) <= 0:
            continue
        # Nothing where the fingers (within 3 cm) or the body (146 x 50 mm, across the
        # stroke, a finger's length up) come down.
        d = p_S[:2] - start[:, None]
        along, across = u @ d, np.array([-u[1], u[0]]) @ d
        fingers = (np.hypot(along, across) < 0.03) & (p_W[2] > z_tip + 0.01)
        body = (
            (np.abs(along) < 0.035)
            & (np.abs(across) < 0.08)
            & (p_W[2] > z_tip + GRIPPER.finger_length - 0.01)
        )
        if np.any(fingers | body):
            continue
        ends = [source.X_WS.multiply(np.array([q[0], q[1], 0.0])) for q in (start, end)]
        for e in ends:
            e[2] = z_tip
        strokes.append(StirStroke(ends[0], ends[1], p_W[:, k].copy(), top))
    return strokes


def _top_of(p_W: np.ndarray, k: int) -> np.ndarray:
    """The mask of the points of the top whose highest point is p_W[:, k]: those less than
    STIR_TOP_HEIGHT below it, joined to it by steps of at most STIR_TOP_STEP across."""
    band = np.flatnonzero(p_W[2] > p_W[2, k] - STIR_TOP_HEIGHT)
    tree = cKDTree(p_W[:2, band].T)
    start = int(np.flatnonzero(band == k)[0])
    seen = np.zeros(band.size, dtype=bool)
    seen[start], frontier = True, [start]
    while frontier:
        nxt = []
        for near in tree.query_ball_point(p_W[:2, band[frontier]].T, STIR_TOP_STEP):
            fresh = [j for j in near if not seen[j]]
            seen[fresh] = True
            nxt.extend(fresh)
        frontier = nxt
    mask = np.zeros(p_W.shape[1], dtype=bool)
    mask[band[seen]] = True
    return mask


class StirBin1(CloudAction):
    """Pushes the closed fingertips through the top of the pile (stir_strokes, the first that
    can be planned): stages approach (above the stroke's start), descend, push (at
    STIR_SPEED), rise. SUCCESS when the gripper is back up; FAILURE if no stroke can be
    planned or the arm is blocked."""

    def __init__(self, robot_model: RobotModel, ledger: CloudLedger, name: str = "StirBin1"):
        super().__init__(robot_model, name)
        self.ledger = ledger
        self.chosen = None
        self.blocked_at = None

    def _X_WG(
        self, stroke: StirStroke, p_tip, turn: float = 0.0, tilt: float = 0.0
    ) -> RigidTransform:
        # Pointing down, the closing axis across the stroke (the fingers push side by side),
        # or turned by `turn` (rad) about the vertical (the closed fingers push as well any
        # way round; the arm reaches some turns and not others), the approach leaned by `tilt`
        # (rad) about the closing axis, away from the robot's base (grasp_rotation): the far
        # side of bin1 is out of reach straight down.
        u = stroke.direction
        R = grasp_rotation(
            np.arctan2(u[1], u[0]) + np.pi / 2 + turn, tilt, p_tip, self.ledger.base_xy
        )
        return RigidTransform(R, np.asarray(p_tip, dtype=float) - R.col(1) * GRIPPER.fingertip_y)

    def start(self) -> Status:
        ledger = self.ledger
        self.chosen, self.blocked_at = None, None
        if ledger.bin1_points is None:
            return self.fail("no stir: bin1 has not been looked at")
        self.sync_world()
        strokes = stir_strokes(ledger.bin1_points, ledger.source)
        if not strokes:
            return self.fail("no stir stroke fits what the cloud shows in bin1")
        # A top stirred since the last cleared pick and stirred again mostly stays put (a
        # box too wide to grasp, a bottle the fingertips slide over): other tops first.
        again = [ledger.stirred_before(s.target) for s in strokes]
        strokes = [s for s, a in zip(strokes, again, strict=False) if not a] + [
            s for s, a in zip(strokes, again, strict=False) if a
        ]
        found = self.plan_stroke(self.q(), strokes)
        if isinstance(found, str):
            return self.fail(found)
        self.chosen, self._plans = found
        ledger.stirred.append(self.chosen.top)
        self.feedback_message = self.chosen.describe()
        logger.info("%s: %s", self.name, self.feedback_message)
        return self.issue("approach", self._plans["approach"], MOTION.wsg_closed)

    def plan_stroke(self, q, strokes: list[StirStroke]):
        """The first of `strokes` (up to CLOUD_MAX_GRASPS) that can be planned from q, the
        gripper upright or leaned (STIR_TILTS_DEG) and turned any of four ways: (stroke, its
        plans by stage), or why none can (str).
        Uses the scratch world as it is set, the fingers closed."""
        # The fingers close on the way (the approach commands MOTION.wsg_closed) and push closed:
        # planned open, a stroke along a wall puts an open finger into it.
        self.robot.set_fingers(MOTION.wsg_closed)
        whys = []
        for stroke in strokes[:CLOUD_MAX_GRASPS]:
            for tilt in np.radians(STIR_TILTS_DEG):
                for turn in np.radians([0.0, 90.0, 180.0, 270.0]):
                    plans = self._plan(q, stroke, turn, tilt)
                    if not isinstance(plans, str):
                        return stroke, plans
            whys.append(plans)
        return f"no stir stroke can be planned ({len(whys)} tried): " + " | ".join(whys[:3])

    def _plan(self, q, stroke: StirStroke, turn: float, tilt: float = 0.0):
        robot = self.robot
        pushes = [self._X_WG(stroke, p, turn, tilt) for p in stroke.points]
        X_start, X_end = pushes[0], pushes[-1]
        X_above = ik.lift_pose(X_start, PICK.pregrasp_distance)
        pre = robot.solve_ik(X_above, q, min_distance=CLOUD_MIN_DISTANCE)
        if not pre.success:
            return f"above the start: {pre.message}"
        approach, why = self.path_to(pre.q)
        if approach is None:
            return f"approach: {why}"
        plans, last = {"approach": approach}, pre.q
        slow = MOTION.line_speed / STIR_SPEED
        for name, lines, room, scale in (
            ("descend", [(X_above, X_start)], CLOUD_MIN_DISTANCE, 1.0),
            ("push", list(itertools.pairwise(pushes)), CLOUD_MIN_DISTANCE, slow),
            ("rise", [(X_end, ik.lift_pose(X_end, PICK.pregrasp_distance))], None, 1.0),
        ):
            knots, lengths = [last], []
            for X_a, X_b in lines:
                line = self.line_knots(knots[-1], X_a, X_b, None, room)
                if isinstance(line, ik.IkResult):
                    return f"{name}: {line.message}"
                knots, lengths = knots + line[0][1:], lengths + line[1]
            plan = robot.joint_plan(knots, [scale * x for x in lengths])
            why = robot.check_plan(plan)
            if why:
                return f"{name}: {why}"
            plans[name], last = plan, knots[-1]
        return plans

    def during(self, stage) -> Status | None:
        error = TIP_BLOCKED_ERROR if self.chosen.tip and stage.name == "push" else BLOCKED_ERROR
        if stage.name == "rise" or not arm_blocked(self, stage, error):
            return None
        if stage.name == "approach":
            return self.fail(
                "stage 'approach' did not finish: the arm is blocked", FailureCause.STAGE_TIMEOUT
            )
        # Pushed as far as it goes: up from here.
        logger.info("%s: the %s is blocked; rising from here", self.name, stage.name)
        q = self.q()
        X = self.robot.X_WG(q)
        line = self.line_knots(q, X, ik.lift_pose(X, PICK.pregrasp_distance), None, None)
        if isinstance(line, ik.IkResult):
            return self.fail(
                f"stage '{stage.name}' did not finish: the arm is blocked, and "
                f"cannot rise: {line.message}",
                FailureCause.STAGE_TIMEOUT,
            )
        self.blocked_at = stage.name
        return self.issue("rise", self.robot.joint_plan(*line))

    def next_stage(self, stage) -> Status:
        following = {"approach": "descend", "descend": "push", "push": "rise"}
        if stage.name in following:
            name = following[stage.name]
            return self.issue(name, self.from_here(self._plans[name]))
        self.stage = None
        self.feedback_message = (
            "stirred" if self.blocked_at is None else f"stirred (the {self.blocked_at} was blocked)"
        )
        return Status.SUCCESS


class StirCalledFor(Condition):
    """SUCCESS when the pile should be stirred before the next pick: the last pick failed
    because no grasp fits (or none can be reached), or STIR_AFTER_FAILURES picks in a row
    failed; and there has been no stir since, and fewer than MAX_STIRS in the run."""

    def __init__(self, ledger: CloudLedger, name: str = "StirCalledFor?"):
        super().__init__(name)
        self.ledger = ledger

    def check(self):
        ledger = self.ledger
        if len(ledger.stirs()) >= MAX_STIRS:
            return False, f"{MAX_STIRS} stirs made"
        done = [a for a in ledger.attempts if a.outcome != "running"]
        if not done or is_stir(done[-1]):
            return False, "no pick since the last stir"
        last = done[-1]
        if last.outcome in ("no_grasp", "ik_infeasible", "blocked"):
            return True, f"the last pick failed: {last.outcome}"
        if ledger.failures_in_a_row() >= STIR_AFTER_FAILURES:
            return True, f"{ledger.failures_in_a_row()} picks in a row failed"
        return False, "the last pick did not call for it"


__all__ = [
    "MAX_STIRS",
    "STIR_AFTER_FAILURES",
    "STIR_CELL",
    "STIR_CORNER_ROOM",
    "STIR_DEPTH",
    "STIR_FLOOR",
    "STIR_FOLLOW",
    "STIR_NEAR_WALL",
    "STIR_PRESS",
    "STIR_RUN_UP",
    "STIR_SPEED",
    "STIR_TILTS_DEG",
    "STIR_TOP_HEIGHT",
    "STIR_TOP_STEP",
    "STIR_WALL_MARGIN",
    "TIP_BACK",
    "TIP_BLOCKED_ERROR",
    "TIP_END_FROM_WALL",
    "TIP_LOW",
    "TIP_MAX_HEIGHT",
    "TIP_OVER",
    "StirBin1",
    "StirCalledFor",
    "StirStroke",
    "stir_strokes",
]
