"""Place: put the held object down on a surface, at the best free spot that plans clear, and
back away."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from py_trees.common import Status
from pydrake.math import RigidTransform, RotationMatrix

from manipulation.planning import ik
from manipulation.planning.behaviors.base import Action, Stage, pose_array
from manipulation.planning.failure_causes import FailureCause
from manipulation.planning.geometry import Z_W, footprint_radius, object_extent
from manipulation.planning.motion import MOTION, MotionParams
from manipulation.planning.world import RobotModel
from manipulation.station import GRIPPER

logger = logging.getLogger("manipulation.planning")


@dataclasses.dataclass(frozen=True)
class PlaceParams:
    """Where Place puts the held object, and how it goes in and out."""

    motion: MotionParams = MOTION
    entry_height: float = 0.02  # m: the held object's bottom above the surface going in
    release_height: float = 0.005  # m: ... where the fingers open
    margin: float = 0.03  # m between a placed object and walls, edges or others
    shelf_depth: float = 0.04  # m from a shelf's front edge to the object's near side
    spot_step: float = 0.02  # m between the spots tried, on a grid over the surface
    max_spots: int = 8  # spots planned in full, at most
    neighbour_below: float = 0.05  # m: objects this far below a surface's top are on it
    open_height: float = 0.5  # m: ... and up to this high over one open above
    neighbour_reach: float = 0.1  # m: ... and up to this far beyond its edges
    gripper_lane: float = 0.04  # m beside the open fingers kept free in front of a spot
    easy_reach: float = 0.5  # m from the base's axis: the arm's easy reach
    shelf_slack: float = 0.01  # m left between the object going in and a shelf's ceiling
    front_clearance: float = 0.03  # m clear of a shelf's front at the pre-place
    min_backout: float = 0.05  # m, at least, out from the entry to the pre-place
    above_entry: float = 0.12  # m from the entry up to the pre-place over an open surface
    support_band: tuple = (-0.01, 0.03)  # m: a held object this far over a surface is still on it
    spot_digits: int = 2  # decimals of a metre that spots' reach is compared in
    room_cap: float = 0.2  # m: spots with more room than this rank equal


PLACE = PlaceParams()  # the defaults


class Place(Action):
    """Put the held `object` down on `surface`.

    A free spot on the surface (`margin` from its edges and from the other objects there; on
    a shelf, behind an open door, `shelf_depth` in from the front), the held object kept as it
    is in the hand (X_GO) and turned about the vertical so that the gripper enters a shelf from
    its front (an open surface is entered from above). Stages: `transit` (to the pre-place,
    in front of the shelf or above the spot), `enter` (straight in, the object `entry_height`
    above the surface), `lower` (to `release_height`), `release` (the fingers open),
    `retreat` (back out the way it came). SUCCESS when the object rests on the surface, free of
    the gripper; FAILURE, with the reason, when the object is not held at the start or is lost
    on the way (checked every tick), the surface is shut or full, or no spot is reachable. If
    the object is still down on its support (a Pick cut short after closing), a `lift` stage
    comes first.
    """

    def __init__(
        self,
        robot_model: RobotModel,
        object: str,
        surface: str,
        *,
        max_spots: int | None = None,
        name: str | None = None,
        params: PlaceParams = PLACE,
    ):
        self.object = robot_model.resolve_object(object)
        self.surface = robot_model.resolve_surface(surface)
        self.model = robot_model.objects[self.object]
        self.params = params
        self.max_spots = int(params.max_spots if max_spots is None else max_spots)
        super().__init__(robot_model, name or f"Place({self.object}, {surface})", params.motion)

    # --- Where ------------------------------------------------------------------------------

    def _neighbours(self, X_SW: RigidTransform) -> list:
        """(p_S xy, footprint radius) of the other objects on or near the surface."""
        s, params = self.surface, self.params
        others = []
        for name, X in self.read("poses").items():
            if name == self.object or name not in self.robot.objects:
                continue
            p_S = X_SW @ X.translation()
            if (
                -params.neighbour_below < p_S[2] < (s.ceiling or params.open_height)
                and abs(p_S[0]) < s.half_x + params.neighbour_reach
                and abs(p_S[1]) < s.half_y + params.neighbour_reach
            ):
                others.append((p_S[:2], footprint_radius(self.robot.objects[name], X)))
        return others

    def spots(self, X_WO: RigidTransform) -> list[np.ndarray]:
        """Free xy positions (W) for the object's centre on the surface, best first."""
        s, params = self.surface, self.params
        radius = footprint_radius(self.model, X_WO)
        door_open = self.read("door_open") if s.doors else {}
        halves = [sign for door, sign in s.doors if door_open.get(door, False)]
        X_SW = s.X_WS.inverse()
        others = self._neighbours(X_SW)
        margin = radius + params.margin
        xs = np.arange(-s.half_x + margin, s.half_x - margin + 1e-9, params.spot_step)
        ys = np.arange(-s.half_y + margin, s.half_y - margin + 1e-9, params.spot_step)
        if s.entry_W is not None:
            # Near the front, so the arm reaches in no further than it must.
            front = -np.sign((X_SW.rotation() @ s.entry_W)[0]) * s.half_x
            xs = np.array([front - np.sign(front) * (params.shelf_depth + radius)])
        out = []
        for x in xs:
            for y in ys:
                if s.doors and not any(y * h >= 0 for h in halves):
                    continue  # behind a shut door
                p_W = s.X_WS @ np.array([x, y, 0.0])
                if s.place_region_W is not None:
                    (x0, x1), (y0, y1) = s.place_region_W
                    if not (x0 <= p_W[0] <= x1 and y0 <= p_W[1] <= y1):
                        continue
                clear = min(
                    (np.linalg.norm(np.array([x, y]) - c) - r - radius for c, r in others),
                    default=np.inf,
                )
                if clear < params.margin:
                    continue
                if s.entry_W is not None and any(
                    abs(c[1] - y) < r + GRIPPER.max_opening / 2 + params.gripper_lane and c[0] > x
                    for c, r in others
                ):
                    continue  # something in front of it, in the gripper's way
                out.append((p_W[:2], x, y, clear))
        if not out:
            return []
        # Prefer, on a shelf, the spot nearest the robot (the arm reaches in least), elsewhere
        # the one nearest the arm's easy reach; among equals, the most room.
        digits, cap = params.spot_digits, params.room_cap
        if s.entry_W is not None:
            out.sort(key=lambda o: (round(np.linalg.norm(o[0]), digits), -min(o[3], cap)))
        else:
            out.sort(
                key=lambda o: (
                    round(abs(np.linalg.norm(o[0]) - params.easy_reach), digits),
                    -min(o[3], cap),
                )
            )
        return [o[0] for o in out]

    def problem(self):
        poses = self.read("poses")
        return (
            self.q(),
            str(self.read("holding")),
            str(sorted(self.read("door_open").items())),
            *[pose_array(poses[n]) for n in sorted(poses)],
        )

    def start(self) -> Status:
        if self.read("holding") != self.object:
            return self.fail(
                f"{self.object} is not in the gripper (holding {self.read('holding')})",
                FailureCause.DROPPED_IN_TRANSIT,
            )
        s = self.surface
        if s.doors and not any(self.read("door_open").get(d, False) for d, _ in s.doors):
            return self.fail(f"{s.name} is shut in the cabinet: open a door first")
        X_WO = self.pose_of(self.object)
        if X_WO is None:
            return self.fail(
                f"no pose for '{self.object}' on the blackboard", FailureCause.NOT_PERCEIVED
            )
        q = self.q()
        X_WG = self.robot.X_WG(q)
        X_GO = X_WG.inverse() @ X_WO
        spots = self.spots(X_WO)
        if not spots:
            return self.fail(
                f"no free spot on {s.name} for {self.object}", FailureCause.PLACE_INFEASIBLE
            )
        self.sync_world()
        lift = None
        if self._near_support(X_WO):
            # Still down where it was picked (a Pick cut short after closing): up first.
            lift = self._plan_lift(q, X_WG, X_GO)
            if isinstance(lift, str):
                return self.fail(
                    f"cannot lift {self.object} off its support: {lift}",
                    FailureCause.PLACE_INFEASIBLE,
                )
            lift, q = lift
            X_WG = self.robot.X_WG(q)
        failures = []
        for p_xy in spots[: self.max_spots]:
            plans = self._plan_spot(q, X_WG, X_GO, X_WO, p_xy)
            if isinstance(plans, str):
                failures.append(f"spot ({p_xy[0]:.2f}, {p_xy[1]:.2f}): {plans}")
                continue
            self._plans = plans
            if lift is not None:
                return self.issue("lift", lift)
            return self.issue("transit", plans["transit"])
        return self.fail(
            f"no reachable spot on {s.name}: "
            + " | ".join(failures[:3])
            + (f" | ... ({len(failures)} spots tried)" if len(failures) > 3 else ""),
            FailureCause.PLACE_INFEASIBLE,
        )

    def _plan_lift(self, q, X_WG: RigidTransform, X_GO: RigidTransform):
        """(the lift off the support, the configuration it ends at), or why there is none."""
        motion = self.motion
        line = self.line_knots(
            q, X_WG, ik.lift_pose(X_WG, motion.lift_height), self.object, motion.ik_min_distance
        )
        if isinstance(line, ik.IkResult):
            return line.message
        lift = self.robot.joint_plan(*line, params=motion)
        why = self.robot.check_plan(lift, held=(self.object, X_GO), params=motion)
        if why:
            return why
        return lift, line[0][-1]

    def _near_support(self, X_WO: RigidTransform) -> bool:
        """Whether the held object's bottom is within `support_band` above a surface under it."""
        p = X_WO.translation()
        bottom = p[2] - object_extent(self.model, X_WO.rotation(), Z_W) / 2
        low, high = self.params.support_band
        return any(
            s.contains_xy(p) and low < bottom - s.z < high for s in self.robot.surfaces.values()
        )

    def _place_poses(self, X_WG, X_GO, p_xy):
        """The gripper's poses (low: the release, high: the entry, pre: the pre-place) for the
        object at spot p_xy, or why it cannot go there."""
        s, params = self.surface, self.params
        R_WG = X_WG.rotation()
        if s.entry_W is not None:
            # Turn about the vertical so the approach's level part points into the shelf.
            y = R_WG.col(1)
            turn = np.arctan2(s.entry_W[1], s.entry_W[0]) - np.arctan2(y[1], y[0])
            R_WG = RotationMatrix.MakeZRotation(turn) @ R_WG
        R_WO = R_WG @ X_GO.rotation()
        half_height = object_extent(self.model, R_WO, Z_W) / 2
        if s.ceiling is not None and (
            2 * half_height + params.entry_height > s.ceiling - params.shelf_slack
        ):
            return f"{self.object} is too tall for {s.name}"

        def gripper_at(p_O):
            return RigidTransform(R_WG, p_O - R_WG @ X_GO.translation())

        p_low = np.array([p_xy[0], p_xy[1], s.z + half_height + params.release_height])
        p_high = p_low + [0.0, 0.0, params.entry_height - params.release_height]
        if s.entry_W is not None:
            # Back out along the entry until the object and the gripper are clear of the front.
            radius = footprint_radius(self.model, RigidTransform(R_WO, p_low))
            inside = np.dot(p_high - s.front_W(), s.entry_W) + radius + params.front_clearance
            p_pre = p_high - max(inside, params.min_backout) * s.entry_W
        else:
            p_pre = p_high + [0.0, 0.0, params.above_entry]
        return gripper_at(p_low), gripper_at(p_high), gripper_at(p_pre), p_low, p_high

    def _plan_spot(self, q, X_WG, X_GO, X_WO, p_xy):
        robot, motion = self.robot, self.motion
        poses = self._place_poses(X_WG, X_GO, p_xy)
        if isinstance(poses, str):
            return poses
        X_low, X_high, X_pre, p_low, p_high = poses
        held = (self.object, X_GO)
        high = robot.solve_ik(X_high, q, ignore=self.object)
        if not high.success:
            return f"entry: {high.message}"
        # The pre-place in the same arm posture as the entry (seeded from it), else nearest
        # the arm's.
        pre = robot.solve_ik(X_pre, high.q, ignore=self.object, extra_seeds=False)
        if not pre.success:
            pre = robot.solve_ik(X_pre, q, ignore=self.object)
        if not pre.success:
            return f"pre-place: {pre.message}"
        transit, why = self.path_to(pre.q, q_start=q, held=held)
        if transit is None:
            return f"transit: {why}"
        line = self.line_knots(pre.q, X_pre, X_high, self.object, motion.ik_min_distance)
        if isinstance(line, ik.IkResult):
            return f"enter: {line.message}"
        enter = robot.joint_plan(*line, params=motion)
        why = robot.check_plan(enter, held=held, params=motion)
        if why:
            return f"enter: {why}"
        low = robot.solve_ik(X_low, line[0][-1], ignore=self.object, extra_seeds=False)
        if not low.success:
            return f"lower: {low.message}"
        lower = robot.joint_plan([line[0][-1], low.q], params=motion)
        # Out the way it came, the fingers open and the object left behind.
        robot.set_fingers(motion.wsg_open)
        back = [low.q] + line[0][::-1]
        retreat = robot.joint_plan(
            back, [np.linalg.norm(p_low - p_high)] + line[1][::-1], params=motion
        )
        why = robot.check_plan(retreat, ignore=(self.object,), params=motion)
        robot.set_world(self.q(), float(self.read("wsg_width")), self.read("poses"))
        if why:
            return f"retreat: {why}"
        return {"transit": transit, "enter": enter, "lower": lower, "retreat": retreat}

    def during(self, stage: Stage) -> Status | None:
        if stage.name in ("lift", "transit", "enter", "lower") and (
            self.read("holding") != self.object
        ):
            return self.fail(
                f"{self.object} left the gripper during '{stage.name}'",
                FailureCause.DROPPED_IN_TRANSIT,
            )
        return None

    def next_stage(self, stage: Stage) -> Status:
        follow = {"lift": "transit", "transit": "enter", "enter": "lower", "release": "retreat"}
        if stage.name in follow:
            return self.issue(follow[stage.name], self.from_here(self._plans[follow[stage.name]]))
        if stage.name == "lower":
            return self.hold("release", self.motion.wsg_open)
        # retreat
        on = self.read("on").get(self.object)
        if on == self.surface.name:
            self.stage = None
            self.feedback_message = f"{self.object} on {on}"
            logger.info(
                "%s: t = %.2f s: SUCCESS: %s", self.name, self.read("time"), self.feedback_message
            )
            return Status.SUCCESS
        return self.fail(
            f"{self.object} is not on {self.surface.name} after the release (it is on {on})",
            FailureCause.PLACED_OFF_TARGET,
        )


__all__ = ["PLACE", "Place", "PlaceParams"]
