"""The BehaviorTree System (thesis 5.2.2, fig. 5-5): a py_trees tree ticked inside a Drake diagram.

Every tick period it writes its inputs, and the facts derived from them, to the py_trees
blackboard, ticks the tree once, and outputs what the tree's actions wrote there: the latest
PlanData (for a RobotPlanRunner) and the gripper's set point; and the root's status. The values
go through the blackboard, not straight to the behaviours, so that the tree stays a plain
py_trees tree (the thesis's design).
"""

from __future__ import annotations

import dataclasses
import difflib
import logging

import numpy as np
import py_trees
from py_trees.common import Access, Status
from pydrake.common.value import AbstractValue
from pydrake.perception import PointCloud
from pydrake.systems.framework import LeafSystem

from manipulation.planning.behaviors import MOVING_SPEED, READ_KEYS, WRITE_KEYS
from manipulation.planning.door import door_is_open
from manipulation.planning.geometry import DOORS
from manipulation.planning.motion import MOTION
from manipulation.planning.plan_data import PlanData
from manipulation.planning.world import RobotModel

logger = logging.getLogger("manipulation.planning")

# The status port's values, as the thesis's System had them.
STATUS_CODES = {Status.SUCCESS: 0, Status.RUNNING: 1, Status.FAILURE: 2, Status.INVALID: 1}
SUCCESS, RUNNING, FAILURE = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class _Outputs:
    """The System's abstract state: what it outputs until the next tick, and when the plan it
    outputs was first published (None before any)."""

    plan: PlanData
    status: int = RUNNING
    wsg_position: float = MOTION.wsg_open
    published_at: float | None = None
    ticks: int = 0

    def __deepcopy__(self, memo):  # immutable: Drake's copies may share it
        return self


def _culprit(error: Exception) -> str:
    """The name of the innermost behaviour on the traceback of `error` (which one raised)."""
    name, tb = "unknown", error.__traceback__
    while tb is not None:
        obj = tb.tb_frame.f_locals.get("self")
        if isinstance(obj, py_trees.behaviour.Behaviour):
            name = obj.name
        tb = tb.tb_next
    return name


class BehaviorTree(LeafSystem):
    """Ticks a py_trees tree every `tick_period` and outputs the plan and gripper command its
    actions write.

    .. pydrake_system::

        name: BehaviorTree
        input_ports:
        - iiwa_position
        - iiwa_velocity
        - iiwa_torque_external
        - wsg_state
        - wsg_force
        - pose_bundle
        output_ports:
        - plan_data
        - status
        - wsg_position

    - `iiwa_position`, `iiwa_velocity`, `iiwa_torque_external` (7 each): the station's measured
      arm state (`iiwa_position_measured`, `iiwa_velocity_estimated`, `iiwa_torque_external`).
    - `wsg_state` (2): finger separation (m) and its rate; `wsg_force` (1): grip force (N).
    - `pose_bundle` (abstract, a mapping name -> RigidTransform X_WO): the objects' poses and,
      if known, the doors' (`left_door`, `right_door`).
    - `point_cloud` (abstract, PointCloud; only with `point_cloud=True`): what the cameras see,
      in W (the merged cloud), for actions that grasp from the cloud. The blackboard's
      `point_cloud` is then a function that evaluates the port: the cameras render only when
      an action looks, not at every tick.
    - `plan_data` (abstract, PlanData): the latest plan an action wrote; `PlanData.NoPlan()`
      before any, and after an action wrote None (the runner then holds still).
    - `status` (1): the root's status after the last tick: 0 SUCCESS, 1 RUNNING, 2 FAILURE
      (1 before the first tick).
    - `wsg_position` (1): the finger separation the actions asked for (m).

    At each tick (a periodic unrestricted update, the first at t = 0) the System writes to the
    blackboard: `q`, `v`, `tau_external`, `wsg_width`, `wsg_force`, `poses` (a copy of the
    bundle), `time`, and the facts `robot_moving` (‖v‖ > MOVING_SPEED), `holding` (the object
    gripped between the fingers, or None), `gripper_empty`, `on` (each of `object_names` -> the
    surface it rests on free of the gripper, or None), `door_open` (each door in the bundle ->
    open beyond 60°), `plan_finished` (the last published plan's duration has passed since it
    was published and the robot is not moving). Then it ticks the root once, and reads `plan`
    and `wsg_command` back.

    `holding`, `gripper_empty` and `on` need the geometry of `robot_model` (a RobotModel);
    without one, `holding` is None, `gripper_empty` True and `on` None for every object, and
    `door_open` uses the station's standard cabinet.

    `object_names` are the objects the facts are about (instance names, or YCB or PDDL names
    when a robot model can resolve them). With a robot model, a name it does not know raises
    ValueError here; an object missing from the pose bundle at run time is logged once and
    has no facts (its `on` is None, it is never `holding`), so a condition on it fails.

    The tree's state lives in the py_trees objects, not in the Context: one simulation at a
    time per System. Its initialization event resets the tree and the blackboard's `plan`
    and `wsg_command`, so a new Simulator starts the task afresh.
    """

    def __init__(
        self,
        root: py_trees.behaviour.Behaviour,
        object_names,
        tick_period: float = 0.1,
        robot_model: RobotModel | None = None,
        *,
        initial_wsg_position: float = MOTION.wsg_open,
        point_cloud: bool = False,
    ):
        super().__init__()
        if not isinstance(root, py_trees.behaviour.Behaviour):
            raise TypeError(f"root must be a py_trees Behaviour, got {type(root).__name__}")
        if not tick_period > 0:
            raise ValueError(f"tick_period must be positive (s), got {tick_period}")
        if isinstance(object_names, str):
            object_names = [object_names]
        names = list(object_names)
        if not all(isinstance(n, str) and n for n in names):
            raise TypeError(f"object_names must be non-empty strings, got {names}")
        if robot_model is not None:
            if not isinstance(robot_model, RobotModel):
                raise TypeError(
                    f"robot_model must be a RobotModel, got {type(robot_model).__name__}"
                )
            names = [robot_model.resolve_object(n) for n in names]  # raises for unknown ones
        if len(set(names)) != len(names):
            raise ValueError(f"object_names has duplicates: {names}")
        self._root = root
        self._object_names = tuple(names)
        self._period = float(tick_period)
        self._robot = robot_model
        self._initial_wsg = float(initial_wsg_position)
        self._warned: set[str] = set()
        self._root.setup_with_descendants()

        self._blackboard = py_trees.blackboard.Client(name="BehaviorTree")
        for key in dict.fromkeys(READ_KEYS + WRITE_KEYS):
            self._blackboard.register_key(key, access=Access.WRITE)

        self._q = self.DeclareVectorInputPort("iiwa_position", 7)
        self._v = self.DeclareVectorInputPort("iiwa_velocity", 7)
        self._tau = self.DeclareVectorInputPort("iiwa_torque_external", 7)
        self._wsg_state = self.DeclareVectorInputPort("wsg_state", 2)
        self._wsg_force = self.DeclareVectorInputPort("wsg_force", 1)
        self._poses = self.DeclareAbstractInputPort("pose_bundle", AbstractValue.Make({}))
        self._cloud, self._ticking = None, []
        if point_cloud:
            self._blackboard.register_key(CLOUD_KEY, access=Access.WRITE)
            self._cloud = self.DeclareAbstractInputPort(
                "point_cloud", AbstractValue.Make(PointCloud())
            )

        self._state = self.DeclareAbstractState(
            AbstractValue.Make(_Outputs(PlanData.NoPlan(), wsg_position=self._initial_wsg))
        )
        ticket = {self.abstract_state_ticket(self._state)}
        self.DeclareAbstractOutputPort(
            "plan_data",
            lambda: AbstractValue.Make(PlanData.NoPlan()),
            lambda context, output: output.set_value(self._outputs(context).plan),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "status",
            1,
            lambda context, output: output.SetFromVector([float(self._outputs(context).status)]),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "wsg_position",
            1,
            lambda context, output: output.SetFromVector([self._outputs(context).wsg_position]),
            prerequisites_of_calc=ticket,
        )

        self.DeclareInitializationUnrestrictedUpdateEvent(self._Initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, 0.0, self._Tick)

    # --- Accessors --------------------------------------------------------------------------

    def root(self) -> py_trees.behaviour.Behaviour:
        return self._root

    def object_names(self) -> tuple[str, ...]:
        return self._object_names

    def tick_period(self) -> float:
        return self._period

    def robot_model(self) -> RobotModel | None:
        return self._robot

    def tree_string(self, show_status: bool = True) -> str:
        """The tree as text (py_trees' unicode rendering), with each node's last status."""
        return py_trees.display.unicode_tree(self._root, show_status=show_status)

    def _outputs(self, context) -> _Outputs:
        return context.get_abstract_state(self._state).get_value()

    # --- Events -----------------------------------------------------------------------------

    def _Initialize(self, context, state):
        self._root.stop(Status.INVALID)
        self._blackboard.plan = None
        self._blackboard.wsg_command = self._initial_wsg
        self._warned.clear()
        if self._cloud is None:
            # The blackboard outlives trees: no reader of another tree's cloud (and context).
            py_trees.blackboard.Blackboard.unset("/" + CLOUD_KEY)
        state.get_mutable_abstract_state(self._state).set_value(
            _Outputs(PlanData.NoPlan(), wsg_position=self._initial_wsg)
        )

    def _Tick(self, context, state):
        t = context.get_time()
        last = self._outputs(context)
        self._write_blackboard(context, t, last)
        try:
            self._root.tick_once()
        except Exception as error:
            raise RuntimeError(
                f"BehaviorTree: the tree raised while ticking at t = {t:.3f} s (in behaviour "
                f"{_culprit(error)}): {type(error).__name__}: {error}\n"
                f"{self.tree_string()}"
            ) from error
        finally:
            self._ticking.clear()
        status = STATUS_CODES[self._root.status]

        plan, published_at = last.plan, last.published_at
        written = self._blackboard.plan
        if written is None:
            if plan.plan_type.value != "no plan":  # a new "hold still", published once
                plan, published_at = PlanData.NoPlan(), t
        elif isinstance(written, PlanData):
            if written.plan_id != plan.plan_id:
                plan, published_at = written, t
        else:
            raise TypeError(
                f"BehaviorTree: at t = {t:.3f} s a behaviour wrote a "
                f"{type(written).__name__} to the blackboard's 'plan'; write a "
                "PlanData, or None to hold still"
            )
        wsg = self._blackboard.wsg_command
        try:
            wsg = float(wsg)
        except (TypeError, ValueError):
            raise TypeError(
                f"BehaviorTree: at t = {t:.3f} s the blackboard's 'wsg_command' is "
                f"{wsg!r}; write a finger separation in metres"
            ) from None
        if not np.isfinite(wsg):
            raise ValueError(f"BehaviorTree: at t = {t:.3f} s 'wsg_command' is {wsg}")
        state.get_mutable_abstract_state(self._state).set_value(
            _Outputs(plan, status, wsg, published_at, last.ticks + 1)
        )

    # --- The blackboard ---------------------------------------------------------------------

    def _vector(self, port, context, size):
        if not port.HasValue(context):
            raise RuntimeError(f"BehaviorTree: input port '{port.get_name()}' is not connected")
        value = np.array(port.Eval(context), dtype=float).reshape(-1)
        if value.shape != (size,):
            raise ValueError(
                f"BehaviorTree: '{port.get_name()}' must have {size} values, got {value.shape}"
            )
        return value

    def _warn_once(self, key: str, message: str):
        if key not in self._warned:
            self._warned.add(key)
            logger.warning("BehaviorTree: %s", message)

    def _write_blackboard(self, context, t: float, last: _Outputs):
        bb = self._blackboard
        q = self._vector(self._q, context, 7)
        v = self._vector(self._v, context, 7)
        tau = self._vector(self._tau, context, 7)
        wsg = self._vector(self._wsg_state, context, 2)
        force = self._vector(self._wsg_force, context, 1)
        if self._poses.HasValue(context):
            bundle = self._poses.Eval(context)
        else:
            self._warn_once(
                "pose_bundle", "input port 'pose_bundle' is not connected: no object or door poses"
            )
            bundle = {}
        try:
            poses = dict(bundle)
        except (TypeError, ValueError):
            raise TypeError(
                f"BehaviorTree: 'pose_bundle' must hold a mapping name -> "
                f"RigidTransform, got a {type(bundle).__name__}"
            ) from None
        for name in self._object_names:
            if name not in poses:
                close = difflib.get_close_matches(name, list(poses), n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                self._warn_once(
                    name,
                    f"the pose bundle has no pose for '{name}'{hint}; it has "
                    f"{sorted(poses)}. Facts about it are unknown",
                )

        moving = bool(np.linalg.norm(v) > MOVING_SPEED)
        width = float(wsg[0])
        holding, between = None, set()
        on = {name: None for name in self._object_names}
        robot = self._robot
        if robot is not None:
            X_WG = robot.X_WG(q)
            best = None
            for name in self._object_names:
                if name not in poses:
                    continue
                is_between, gripped = robot.in_hand(name, poses[name], X_WG, width)
                if is_between:
                    between.add(name)
                if gripped:
                    # Of two gripped objects (it should not happen), the one nearest the centre.
                    offset = np.linalg.norm((X_WG.inverse() @ poses[name].translation())[[0, 2]])
                    if best is None or offset < best[0]:
                        best = (offset, name)
            holding = None if best is None else best[1]
            for name in self._object_names:
                if name in poses and name not in between:
                    on[name] = robot.resting_on(name, poses[name])
        door_open = {}
        for door in DOORS:
            if door in poses:
                door_open[door] = (
                    robot.door_is_open(door, poses[door])
                    if robot is not None and door in robot.door_angles
                    else door_is_open(poses[door], door)
                )
        finished = (
            last.published_at is None or t - last.published_at >= last.plan.duration() - 1e-9
        ) and not moving

        bb.q, bb.v, bb.tau_external = q, v, tau
        bb.wsg_width, bb.wsg_force = width, float(force[0])
        bb.poses, bb.time = poses, float(t)
        bb.robot_moving = moving
        bb.holding = holding
        bb.gripper_empty = holding is None
        bb.on = on
        bb.door_open = door_open
        bb.plan_finished = bool(finished)
        if self._cloud is not None:
            bb.point_cloud = self._cloud_reader(context)

    def _cloud_reader(self, context):
        port, ticking = self._cloud, [context]
        # Dropped when the tick is over (_Tick): a context kept past the tick outlives its
        # Simulator, and pybind11 may hand out the dead Python object for whatever C++ object
        # is later made at its address (a crash far from here).
        self._ticking = ticking

        def read():
            if not ticking:
                raise RuntimeError(
                    "BehaviorTree: the point cloud can be read only during a "
                    "tick (call the blackboard's 'point_cloud' from a "
                    "behaviour's update)"
                )
            if not port.HasValue(ticking[0]):
                raise RuntimeError("BehaviorTree: input port 'point_cloud' is not connected")
            return port.Eval(ticking[0])

        return read


# The blackboard key of the point-cloud reader (BehaviorTree(point_cloud=True)).
CLOUD_KEY = "point_cloud"

__all__ = ["BehaviorTree", "CLOUD_KEY", "FAILURE", "RUNNING", "STATUS_CODES", "SUCCESS"]
