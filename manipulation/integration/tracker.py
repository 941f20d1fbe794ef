"""ObjectPoseTracker: what the planner knows of the objects between perception updates.

Perception (three cameras rendered, the estimator's network, ICP for every object) is far
slower than the tree's ticks, so the tracker samples the refined pose bundle only every
`perception_period`: an abstract zero-order hold that keeps each object's last estimate.

An object in the hand moves without being looked at, and the cameras see it badly then (the
fingers hide it and pull ICP towards them). So, as the thesis's Holding condition does, the
tracker tells it from the hand: when the fingers close on an object (they are closing, and
RobotModel.in_hand, the rule of the tree's `holding` fact, says it is gripped) it fixes X_GO,
centred between the fingers, and reports X_WO = X_WG(q) X_GO from the measured arm position
q. Fingers that open pass through the width of whatever lies between them; as they are not
closing, that is no grasp.

When the fingers open on a place (the object's bottom within FALL_HEIGHT of what is under
it: a surface, or another object the tracker knows of), the object stays where the hand let
go. Let go of higher up (a drop) it falls, and when the fingers close past it nobody saw
where it went: either way it is left out until perception finds it again. (A dropped object
kept where it was let go of would hang in mid-air over the drop spot, where the next drop's
fingers would close on it.) Estimates of an object the open hand is around are ignored too:
what the cameras see there is mostly fingers.

With `only_when_still`, a sample that falls due while the arm moves waits until it stands
still: in clutter the arm hides the pile for most of a pick. With `look_from` (the arm's home,
out of the cameras' view of the pile) it waits until the arm stands still there: a pick's
pauses (the fingers closing on an object, or opening over the other bin) are views of the arm
as much as of the pile, and every sample costs a render of the cameras and a refinement of every
object. Where the arm cannot get home it still looks, once it has stood still elsewhere for
STILL_ELSEWHERE perception periods.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from manipulation.planning.behaviors import AT_HOME_TOLERANCE, RobotModel

# rad: no joint moved more than this since the last update (a tick) means the arm stands still.
STILL_MOTION = 1e-3
# m: an object let go of with its bottom more than this above what is under it falls.
FALL_HEIGHT = 0.05
# m: the fingers are closing when their separation shrank by more than this since the last update.
CLOSING_MOTION = 5e-4
# With `look_from`: perception periods the arm stands still elsewhere before a sample is taken
# there anyway (it cannot get to `look_from`). Longer than a pick's pauses.
STILL_ELSEWHERE = 3


@dataclasses.dataclass(frozen=True)
class TrackedPoses:
    """The tracker's abstract state: the last pose of every object (`poses`), the held object
    and its pose in the gripper (`held` = (name, X_GO), or None), when the next perception
    sample is due (`next_sample`, s), how many there have been (`samples`), the arm's
    position and the fingers' separation at the last update (`q`, to tell whether it stands
    still; `width`, m, whether the fingers are closing), and since when the arm has stood still
    (`still_since`, s; None while it moves)."""

    poses: dict
    held: tuple | None = None
    next_sample: float = 0.0
    samples: int = 0
    q: tuple | None = None
    width: float | None = None
    still_since: float | None = None

    def __deepcopy__(self, memo):  # immutable: Drake's copies may share it
        return self


class ObjectPoseTracker(LeafSystem):
    """Holds the perceived poses between perception updates and carries the held object with
    the hand (module docstring).

    .. pydrake_system::

        name: ObjectPoseTracker
        input_ports:
        - pose_bundle
        - iiwa_position
        - wsg_state
        - door_poses
        output_ports:
        - pose_bundle

    - `pose_bundle` (input, abstract, dict name -> X_WO): the perceived poses (PoseRefinement's
      `refined_pose_bundle`), read only every `perception_period`.
    - `iiwa_position` (7): the measured arm position; `wsg_state` (2): finger separation (m)
      and its rate.
    - `door_poses` (abstract, dict door -> X_WD, optional): passed through as it is at every
      evaluation (not held).
    - `pose_bundle` (output): the last pose of every object seen so far, the held object's from
      the hand's pose now, and the doors'. Names are the robot model's instance names where it
      knows the object (a YCB model name is resolved), else as perceived.

    A periodic unrestricted update every `update_period` (the tree's tick, by default) looks
    at the hand: it latches an object the closing fingers grip, and releases it when they no
    longer hold it. Perception is sampled at the updates at k `perception_period` (and at
    initialization if `sample_at_initialization`: on a hardware station the first images
    arrive only after the simulation starts, so it waits for the first period). An object the
    estimator did not find in a sample keeps its last pose. With `only_when_still`, a sample
    due while the arm moves (a joint moved more than STILL_MOTION since the last update) waits
    for the first update at which it stands still. With `look_from` (an arm configuration, 7),
    it waits for the first update at which the arm stands still there (within
    AT_HOME_TOLERANCE on every joint), or has stood still elsewhere for STILL_ELSEWHERE
    periods, and the next sample is due a period after it.

    `perception_wall_time` (s) and `history` ([(t, perceived bundle)], with `keep_history`)
    record the samples, for measurements; they are not state.
    """

    def __init__(
        self,
        robot_model: RobotModel,
        perception_period: float = 1.0,
        update_period: float = 0.1,
        *,
        sample_at_initialization: bool = True,
        keep_history: bool = False,
        only_when_still: bool = False,
        look_from=None,
    ):
        super().__init__()
        if not isinstance(robot_model, RobotModel):
            raise TypeError(f"robot_model must be a RobotModel, got {type(robot_model).__name__}")
        if not update_period > 0:
            raise ValueError(f"update_period must be positive (s), got {update_period}")
        if not perception_period >= update_period:
            raise ValueError(
                f"perception_period ({perception_period} s) must be at least the "
                f"update_period ({update_period} s)"
            )
        self._robot = robot_model
        self._perception_period = float(perception_period)
        self._update_period = float(update_period)
        self._sample_at_initialization = bool(sample_at_initialization)
        self._keep_history = bool(keep_history)
        self._only_when_still = bool(only_when_still) or look_from is not None
        self._look_from = None
        if look_from is not None:
            self._look_from = np.asarray(look_from, dtype=float)
            if self._look_from.shape != (7,):
                raise ValueError(
                    f"look_from must be an arm configuration (7 joint angles), got shape "
                    f"{self._look_from.shape}"
                )
        self.perception_wall_time = 0.0
        self.history: list[tuple[float, dict]] = []

        self._perceived = self.DeclareAbstractInputPort("pose_bundle", AbstractValue.Make({}))
        self._q = self.DeclareVectorInputPort("iiwa_position", 7)
        self._wsg = self.DeclareVectorInputPort("wsg_state", 2)
        self._doors = self.DeclareAbstractInputPort("door_poses", AbstractValue.Make({}))
        self._state = self.DeclareAbstractState(AbstractValue.Make(TrackedPoses({})))
        self.DeclareAbstractOutputPort(
            "pose_bundle",
            lambda: AbstractValue.Make({}),
            self._CalcPoses,
            prerequisites_of_calc={
                self.abstract_state_ticket(self._state),
                self._q.ticket(),
                self._doors.ticket(),
            },
        )
        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._update_period, 0.0, self._Update)

    def perception_period(self) -> float:
        return self._perception_period

    def tracked(self, context) -> TrackedPoses:
        """The tracker's state in its `context`."""
        return context.get_abstract_state(self._state).get_value()

    # --- Events -----------------------------------------------------------------------------

    def _Initialize(self, context, state):
        self.history.clear()
        t = context.get_time()
        hand = self._hand(context)
        track = TrackedPoses(
            {},
            None,
            next_sample=t,
            samples=0,
            q=tuple(float(x) for x in self._q.Eval(context)),
            width=hand[1],
        )
        if self._sample_at_initialization:
            track = self._look(context, track, hand)
        else:
            track = dataclasses.replace(track, next_sample=t + self._perception_period)
        state.get_mutable_abstract_state(self._state).set_value(track)

    def _Update(self, context, state):
        track, hand = self.tracked(context), self._hand(context)
        q = tuple(float(x) for x in self._q.Eval(context))
        t = context.get_time()
        still = track.q is not None and max(abs(a - b) for a, b in zip(q, track.q)) <= STILL_MOTION
        if not still:
            still_since = None
        else:
            still_since = t if track.still_since is None else track.still_since
        if t >= track.next_sample - 1e-9 and self._may_look(q, still_since, t):
            track = self._look(context, track, hand)
        track = dataclasses.replace(
            self._grasp(track, hand), q=q, width=hand[1], still_since=still_since
        )
        state.get_mutable_abstract_state(self._state).set_value(track)

    def _may_look(self, q, still_since: float | None, t: float) -> bool:
        """Whether a sample that is due may be taken now (only_when_still, look_from)."""
        if not self._only_when_still:
            return True
        if still_since is None:
            return False
        if self._look_from is None:
            return True
        there = np.max(np.abs(np.asarray(q) - self._look_from)) < AT_HOME_TOLERANCE
        return there or t - still_since >= STILL_ELSEWHERE * self._perception_period - 1e-9

    def _hand(self, context) -> tuple[RigidTransform, float]:
        """(X_WG, finger separation) now."""
        return (
            self._robot.X_WG(np.asarray(self._q.Eval(context), dtype=float)),
            float(self._wsg.Eval(context)[0]),
        )

    def _look(self, context, track: TrackedPoses, hand) -> TrackedPoses:
        """One perception sample merged into `track`: not for the held object, nor for one the
        hand is around (between the open fingers: hidden by them)."""
        t = context.get_time()
        start = time.perf_counter()
        perceived = self._perceived.Eval(context) if self._perceived.HasValue(context) else {}
        self.perception_wall_time += time.perf_counter() - start
        if self._keep_history:
            self.history.append((t, dict(perceived)))
        poses = dict(track.poses)
        held = track.held[0] if track.held is not None else None
        X_WG, width = hand
        for name, X_WO in perceived.items():
            name = self._name(name)
            if name == held or (
                name in poses
                and name in self._robot.objects
                and self._robot.in_hand(name, poses[name], X_WG, width)[0]
            ):
                continue
            poses[name] = RigidTransform(X_WO)
        if self._look_from is not None:
            next_sample = t + self._perception_period  # a period after this look
        else:
            next_sample = track.next_sample  # the next of the periods' grid
            while next_sample <= t + 1e-9:
                next_sample += self._perception_period
        return dataclasses.replace(
            track, poses=poses, next_sample=next_sample, samples=track.samples + 1
        )

    def _grasp(self, track: TrackedPoses, hand) -> TrackedPoses:
        """Latches an object the closing fingers grip; releases one they no longer hold."""
        robot = self._robot
        X_WG, width = hand
        poses, held = dict(track.poses), track.held
        if held is not None:
            name, X_GO = held
            poses[name] = X_WG @ X_GO
            between, gripped = robot.in_hand(name, poses[name], X_WG, width)
            if not gripped:
                held = None
                if not between or robot.drop_height(name, poses[name], poses) > FALL_HEIGHT:
                    # The fingers closed past it, or let go of it in mid-air: it is not in the
                    # hand, and nobody saw where it went. Unknown until perception finds it.
                    del poses[name]
                # else the fingers opened on a place: it is where the hand let go of it.
        elif track.width is not None and width < track.width - CLOSING_MOTION:
            best = None
            for name, X_WO in poses.items():
                if name in robot.objects and robot.in_hand(name, X_WO, X_WG, width)[1]:
                    p_GO = X_WG.inverse() @ X_WO.translation()
                    offset = np.linalg.norm(p_GO[[0, 2]])
                    if best is None or offset < best[0]:
                        best = (offset, name, p_GO)
            if best is not None:
                _, name, p_GO = best
                X_GO = X_WG.inverse() @ poses[name]
                p_GO[0] = 0.0  # centred between the fingers
                held = (name, RigidTransform(X_GO.rotation(), p_GO))
        return dataclasses.replace(track, poses=poses, held=held)

    # --- Output -----------------------------------------------------------------------------

    def _CalcPoses(self, context, output):
        track = self.tracked(context)
        poses = dict(track.poses)
        if track.held is not None:
            name, X_GO = track.held
            poses[name] = self._robot.X_WG(self._q.Eval(context)) @ X_GO
        if self._doors.HasValue(context):
            poses.update(self._doors.Eval(context))
        output.set_value(poses)

    def _name(self, name: str) -> str:
        try:
            return self._robot.resolve_object(name)
        except ValueError:
            return name


__all__ = [
    "CLOSING_MOTION",
    "FALL_HEIGHT",
    "STILL_ELSEWHERE",
    "ObjectPoseTracker",
    "TrackedPoses",
]
