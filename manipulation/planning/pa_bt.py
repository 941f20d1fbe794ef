"""PA-BT, Planning and Acting using Behavior Trees (Colledanchise, Marzinotto, Ögren; thesis
fig. 5-3).

PA-BT grows a behaviour tree from the goal: start with a Sequence of goal conditions; tick it;
when it fails, replace the failing condition C by

    Selector(memory=False)[C, Sequence[preconditions of A..., A]]

for an action A whose effects make C true, move the new subtree left if a subtree before it
would undo what it needs, and tick again. The actions are the same STRIPS actions the PDDL
planner uses (`load_pddl` grounds the PDDL files), so one file describes both planners.

`SymbolicWorld` is a set of true literals with `SymbolicCondition` and `SymbolicAction`
behaviours that read and change it, so trees run to completion without Drake; `GrownTree.rebuild`
makes the same tree out of the robot's own behaviours.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Callable, Iterable

import py_trees
from py_trees.common import Status

from manipulation.planning import strips
from manipulation.planning.strips import GroundAction, Literal, PlanningError

Behaviour = py_trees.behaviour.Behaviour
MakeNode = Callable[[str, tuple[str, ...]], Behaviour]


@dataclass
class ActionTemplate:
    """A ground STRIPS action: what must hold before it, what it makes true and false."""

    name: str
    args: tuple[str, ...]
    preconditions: list[Literal]
    effects_add: list[Literal]
    effects_del: list[Literal]
    cost: float = 1.0

    def __str__(self) -> str:
        return str(self.ground_action)

    @property
    def ground_action(self) -> GroundAction:
        return GroundAction(self.name, tuple(self.args))

    def applicable(self, state: Iterable[Literal]) -> bool:
        return set(self.preconditions) <= set(state)

    def apply(self, state: Iterable[Literal]) -> set[Literal]:
        return (set(state) - set(self.effects_del)) | set(self.effects_add)


# A PA-BT step of one's own: (failed literal, actions, make_condition, make_action) -> subtree.
ExpandStep = Callable[[Literal, list[ActionTemplate], MakeNode, MakeNode], Behaviour]


@dataclass
class PddlTask:
    """A grounded PDDL problem, as PA-BT and the symbolic world use it."""

    name: str
    actions: list[ActionTemplate]
    initial_state: frozenset[Literal]
    goals: list[Literal]


def _ground_fact(predicate, assignment: dict[str, str]) -> str:
    # Same text as pyperplan's facts: "(on soup table)"; a name not in `assignment` is a constant.
    return (
        "("
        + " ".join([predicate.name] + [assignment.get(v, v) for v, _ in predicate.signature])
        + ")"
    )


def load_pddl(domain_file, problem_file) -> PddlTask:
    """Ground the PDDL files with pyperplan into `ActionTemplate`s, initial state and goals.

    Facts that never change (pyperplan's statics) are left out of both the state and the
    preconditions: a condition on them could never fail. Preconditions keep the order the
    domain file writes them in, which is the order the tree checks them.
    """
    task, problem = strips.ground(domain_file, problem_file, keep_all_operators=True)
    actions = []
    for op in task.operators:
        pddl_name, args = strips.split_pddl_atom(op.name)
        lifted = problem.domain.actions[pddl_name]
        assignment = {var: arg for (var, _), arg in zip(lifted.signature, args, strict=False)}
        ordered = [_ground_fact(p, assignment) for p in lifted.precondition]
        preconditions = [f for f in dict.fromkeys(ordered) if f in op.preconditions]
        actions.append(
            ActionTemplate(
                name=strips.camel_case(pddl_name),
                args=args,
                preconditions=[Literal.from_pddl(f) for f in preconditions],
                effects_add=[Literal.from_pddl(f) for f in sorted(op.add_effects)],
                effects_del=[Literal.from_pddl(f) for f in sorted(op.del_effects)],
            )
        )
    goals = [Literal.from_pddl(_ground_fact(p, {})) for p in problem.goal]
    initial = frozenset(Literal.from_pddl(f) for f in task.initial_state)
    return PddlTask(problem.name, actions, initial, goals)


# --- A symbolic world to run trees in without Drake -------------------------------------------


class SymbolicWorld:
    """The world as a set of true literals, and factories for behaviours that read and change it.

    `make_condition(name, args)` and `make_action(name, args)` have the signature `grow_tree`
    and `feed_forward_tree` expect. Actions take `duration` RUNNING ticks before they finish.
    """

    def __init__(
        self, state: Iterable[Literal], actions: Iterable[ActionTemplate] = (), duration: int = 2
    ):
        self.initial_state = frozenset(state)
        self.state = set(self.initial_state)
        self.actions = {(a.name, tuple(a.args)): a for a in actions}
        self.duration = duration
        self.log: list[str] = []  # the actions that finished, in order

    def reset(self) -> None:
        self.state = set(self.initial_state)
        self.log = []

    def literals(self) -> frozenset[Literal]:
        return frozenset(self.state)

    def holds(self, literal: Literal) -> bool:
        return literal in self.state

    def disturb(self, add: Iterable[Literal] = (), remove: Iterable[Literal] = ()) -> None:
        """Change the world behind the tree's back (a can knocked out of the gripper)."""
        self.state -= set(remove)
        self.state |= set(add)

    def apply(self, action: ActionTemplate) -> None:
        self.state = action.apply(self.state)
        self.log.append(str(action))

    def make_condition(self, name: str, args: tuple[str, ...] = ()) -> "SymbolicCondition":
        return SymbolicCondition(Literal(name, tuple(args)), self)

    def make_action(self, name: str, args: tuple[str, ...] = ()) -> "SymbolicAction":
        key = (name, tuple(args))
        if key not in self.actions:
            raise KeyError(f"the symbolic world has no action {GroundAction(*key)}")
        return SymbolicAction(self.actions[key], self, self.duration)


class SymbolicCondition(py_trees.behaviour.Behaviour):
    """SUCCESS while its literal holds in the world, FAILURE otherwise."""

    def __init__(self, literal: Literal, world: SymbolicWorld, name: str | None = None):
        super().__init__(name or f"{literal}?")
        self.literal = literal
        self.world = world

    def update(self) -> Status:
        return Status.SUCCESS if self.world.holds(self.literal) else Status.FAILURE


class SymbolicAction(py_trees.behaviour.Behaviour):
    """RUNNING for `duration` ticks, then applies its effects and succeeds.

    It fails as soon as its preconditions stop holding, the way Place fails once the can has
    left the gripper: a real action cannot finish what the world no longer allows.
    """

    def __init__(
        self,
        action: ActionTemplate,
        world: SymbolicWorld,
        duration: int = 2,
        name: str | None = None,
    ):
        super().__init__(name or str(action))
        self.action = action
        self.world = world
        self.duration = duration
        self.ticks_left = duration

    def initialise(self) -> None:
        self.ticks_left = self.duration

    def update(self) -> Status:
        missing = [str(p) for p in self.action.preconditions if not self.world.holds(p)]
        if missing:
            self.feedback_message = "does not hold: " + ", ".join(missing)
            return Status.FAILURE
        if self.ticks_left > 0:
            self.ticks_left -= 1
            return Status.RUNNING
        self.world.apply(self.action)
        return Status.SUCCESS


def tick_tree(
    root: Behaviour,
    max_ticks: int = 200,
    stop_on_failure: bool = True,
    before_tick: Callable[[int], None] | None = None,
) -> list[Status]:
    """Tick `root` until SUCCESS (or FAILURE, if `stop_on_failure`), at most `max_ticks` times.

    `stop_on_failure=True` runs a tree once, as a feed-forward plan is run;
    `stop_on_failure=False` keeps ticking through failures, as the BehaviorTree System does.
    `before_tick(i)` runs before tick i, e.g. to disturb the world. Returns the root's statuses.
    """
    statuses = []
    for i in range(max_ticks):
        if before_tick is not None:
            before_tick(i)
        root.tick_once()
        statuses.append(root.status)
        if root.status == Status.SUCCESS or (stop_on_failure and root.status == Status.FAILURE):
            break
    return statuses


# --- PA-BT ---------------------------------------------------------------------------------------


@dataclass
class GrownTree:
    """The tree PA-BT grew, and what it knows about each node it made."""

    root: py_trees.composites.Sequence
    conditions: dict[uuid.UUID, Literal] = field(default_factory=dict)  # condition leaves
    actions: dict[uuid.UUID, ActionTemplate] = field(default_factory=dict)  # action leaves
    subtrees: dict[uuid.UUID, Literal] = field(default_factory=dict)  # Selectors: literal achieved
    expansions: list[str] = field(default_factory=list)  # "Holding(soup) <- Pick(soup, table)"
    ticks: int = 0

    def rebuild(
        self, make_condition: MakeNode, make_action: MakeNode, selector_memory: bool | None = None
    ) -> Behaviour:
        """The same tree made of other behaviours, e.g. grown symbolically, run by the robot.

        selector_memory: None keeps the grown Selectors' memory (False: the condition is checked
            on every tick). True gives every Selector memory, which a robot's actions need: an
            action that has started then finishes before its condition is looked at again (else
            Holding would cut Pick off as the fingers close, before the lift, and Reachable
            would cut OpenDoor off at 60 degrees with the gripper on the handle). Sequences
            keep the memory they were grown with.
        """

        def copy(node: Behaviour) -> Behaviour:
            if node.id in self.conditions:
                literal = self.conditions[node.id]
                return make_condition(literal.name, literal.args)
            if node.id in self.actions:
                action = self.actions[node.id]
                return make_action(action.name, tuple(action.args))
            kind = type(node)  # a Selector or Sequence that grow_tree made
            memory = node.memory
            if selector_memory is not None and isinstance(node, py_trees.composites.Selector):
                memory = bool(selector_memory)
            return kind(name=node.name, memory=memory, children=[copy(c) for c in node.children])

        return copy(self.root)


class _Grower:
    """The bookkeeping of one run of `grow_tree`."""

    def __init__(self, actions, make_condition, make_action, world_state_fn, memory, step=None):
        self.actions = list(actions)
        self.step = step
        self.make_condition = make_condition
        self.make_action = make_action
        self.world_state_fn = world_state_fn
        self.memory = memory
        self.tree: GrownTree | None = None

    def _fresh(self, node: Behaviour, what: str) -> Behaviour:
        # One parent per behaviour: a factory that hands out a node already in a tree breaks it.
        if (
            node.parent is not None
            or node.id in self.tree.conditions
            or node.id in self.tree.actions
        ):
            raise ValueError(
                f"the factory returned a behaviour already in the tree for {what}; "
                "return a new instance on every call"
            )
        return node

    def condition(self, literal: Literal) -> Behaviour:
        node = self._fresh(self.make_condition(literal.name, literal.args), str(literal))
        self.tree.conditions[node.id] = literal
        return node

    def action(self, template: ActionTemplate) -> Behaviour:
        node = self._fresh(self.make_action(template.name, tuple(template.args)), str(template))
        self.tree.actions[node.id] = template
        return node

    # What a subtree achieves, needs and undoes, for the conflict test.
    def guard(self, node: Behaviour) -> Literal | None:
        return self.tree.subtrees.get(node.id) or self.tree.conditions.get(node.id)

    def needs(self, node: Behaviour) -> set[Literal]:
        found = {self.tree.conditions[n.id] for n in node.iterate() if n.id in self.tree.conditions}
        return found - {self.guard(node)}

    def undoes(self, node: Behaviour) -> set[Literal]:
        # Net effect: a literal that one action deletes and a later one adds back is not lost.
        templates = [self.tree.actions[n.id] for n in node.iterate() if n.id in self.tree.actions]
        deleted = {lit for t in templates for lit in t.effects_del}
        added = {lit for t in templates for lit in t.effects_add}
        return deleted - added

    def conflict(self, first: Behaviour, second: Behaviour) -> bool:
        """Running `first` before `second` breaks something: `first` undoes what `second`
        needs, or `second` undoes what `first` achieved for the action after them both."""
        return bool(self.undoes(first) & self.needs(second)) or self.guard(first) in self.undoes(
            second
        )

    def increase_priority(self, subtree: Behaviour) -> None:
        """Move `subtree` left in its Sequence while a subtree before it conflicts with it."""
        parent = subtree.parent
        while True:
            index = parent.children.index(subtree)
            before = [c for c in parent.children[:index] if self.guard(c) is not None]
            if not before or not any(self.conflict(c, subtree) for c in before):
                return
            left = parent.children[index - 1]
            # If they conflict both ways, no order works; leave it to re-expansion at run time.
            if self.guard(left) is None or self.conflict(subtree, left):
                return
            parent.remove_child(subtree)
            parent.insert_child(subtree, index - 1)

    def ancestors(self, node: Behaviour) -> set[Literal]:
        found, parent = set(), node.parent
        while parent is not None:
            if parent.id in self.tree.subtrees:
                found.add(self.tree.subtrees[parent.id])
            parent = parent.parent
        return found

    def ranked(self, literal: Literal, avoid: set[Literal]) -> list[ActionTemplate]:
        """The actions, best first for achieving `literal`: first those that need nothing being
        achieved above (no loops), then the fewest preconditions false now, then the cheapest,
        then file order."""
        state = set(self.world_state_fn()) if self.world_state_fn is not None else None

        def key(item):
            index, a = item
            loops = any(p in avoid or p == literal for p in a.preconditions)
            unmet = 0 if state is None else sum(p not in state for p in a.preconditions)
            return (loops, unmet, a.cost, index)

        return [a for _, a in sorted(enumerate(self.actions), key=key)]

    def choose(self, literal: Literal, avoid: set[Literal]) -> ActionTemplate:
        """The action to achieve `literal`: the best ranked of those whose effects make it true."""
        achievers = [a for a in self.ranked(literal, avoid) if literal in a.effects_add]
        if not achievers:
            raise PlanningError(f"PA-BT: no action makes {literal} true")
        return achievers[0]

    def stepped(self, literal: Literal, avoid: set[Literal]) -> tuple[Behaviour, str]:
        """The subtree of `self.step` for `literal` (given the actions best first), with its
        conditions and actions recorded as the tree's; and what it does, for `expansions`."""
        templates = {(a.name, tuple(a.args)): a for a in self.actions}
        made: list[ActionTemplate] = []

        def make_condition(name, args=()):
            return self.condition(Literal(name, tuple(args)))

        def make_action(name, args=()):
            key = (name, tuple(args))
            if key not in templates:
                raise KeyError(f"PA-BT: there is no action {GroundAction(*key)}")
            made.append(templates[key])
            return self.action(templates[key])

        subtree = self.step(literal, self.ranked(literal, avoid), make_condition, make_action)
        if not isinstance(subtree, Behaviour) or subtree.parent is not None:
            what = type(subtree).__name__
            if isinstance(subtree, Behaviour):
                what = "one already in a tree"
            raise TypeError(
                f"PA-BT: the step for {literal} must return a new behaviour tree, not {what}"
            )
        return subtree, " | ".join(map(str, made)) or "nothing"

    def expand(self, node: Behaviour) -> None:
        """Replace the failing condition `node` by Selector[condition, Sequence[pre..., action]]."""
        literal = self.tree.conditions.pop(node.id)
        if self.step is not None:
            subtree, done = self.stepped(literal, self.ancestors(node) | {literal})
        else:
            template = self.choose(literal, self.ancestors(node) | {literal})
            steps = [self.condition(p) for p in template.preconditions] + [self.action(template)]
            subtree = py_trees.composites.Selector(
                name=f"Achieve {literal}",
                memory=False,
                children=[
                    self.condition(literal),
                    py_trees.composites.Sequence(
                        name=f"Run {template}", memory=self.memory, children=steps
                    ),
                ],
            )
            done = str(template)
        self.tree.subtrees[subtree.id] = literal
        node.parent.replace_child(node, subtree)
        self.tree.expansions.append(f"{literal} <- {done}")
        # Resolve conflicts for the new subtree and for every subtree that now contains it.
        current = subtree
        while current is not None and current.parent is not None:
            if current.id in self.tree.subtrees:
                self.increase_priority(current)
            current = current.parent

    def failing_condition(self) -> Behaviour | None:
        """The condition where the last tick failed (None if an action failed instead).

        Where every alternative of a Fallback failed (a step's subtree may hold several), the
        first alternative's failure: the actions come best first."""
        if self.step is not None:
            return self.first_failure(self.tree.root)
        node = self.tree.root.tip()
        while node is not None and node.id not in self.tree.conditions:
            node = node.parent
        return node

    def first_failure(self, node: Behaviour) -> Behaviour | None:
        """The condition that failed first, in tick order, under `node`, which failed."""
        if node.id in self.tree.conditions:
            return node
        children = list(node.children)
        guard = self.tree.subtrees.get(node.id)
        if guard is not None and children and self.tree.conditions.get(children[0].id) == guard:
            children = children[1:]  # the guard, checked first, is not expanded again
        for child in children:
            if child.status == Status.FAILURE:
                return self.first_failure(child)
        return None


def grow_tree(
    goals: Iterable[Literal | str],
    actions: Iterable[ActionTemplate],
    make_condition: MakeNode,
    make_action: MakeNode,
    world_state_fn: Callable[[], Iterable[Literal]] | None = None,
    reset_fn: Callable[[], None] | None = None,
    max_iterations: int = 30,
    max_ticks: int = 2000,
    memory: bool = True,
    expand: ExpandStep | None = None,
) -> GrownTree:
    """Grow a behaviour tree for `goals` by PA-BT, ticking it in the world the factories act on.

    make_condition(name, args), make_action(name, args): build one new behaviour per call
        (e.g. `SymbolicWorld.make_condition`, or the robot's condition and action classes).
    world_state_fn: the literals true now; among the actions that achieve a condition, PA-BT
        picks the one with the fewest false preconditions. None: the first in `actions`.
    reset_fn: called after each expansion. A simulator that resets itself grows the tree from
        the initial state, planning in a model before acting. None: the tree keeps acting
        where it is while it grows, as in the paper (it may then learn detours, e.g. putting the
        can down to open a door, because it picked the can before it found the door shut).
    memory: for the Sequences of preconditions and action (True, as the thesis's py_trees had:
        an action that has started is not interrupted when its own motion changes a
        precondition). With False, every condition is checked again on every tick.
    expand: a PA-BT step of one's own (the exercise planning/pa_bt_step),
        `expand(literal, actions, make_condition, make_action)`, returning the subtree that
        replaces the failed condition of `literal`; it gets all the actions, best first, and
        builds its leaves with the two factories it is given. None: the course's step, which
        puts the single best action under the condition.

    Raises PlanningError if a condition has no action that achieves it, or if the goals are
    not reached within `max_iterations` expansions or `max_ticks` ticks.
    """
    goals = [Literal.parse(g) if isinstance(g, str) else g for g in goals]
    grower = _Grower(actions, make_condition, make_action, world_state_fn, memory, expand)
    grower.tree = GrownTree(root=py_trees.composites.Sequence(name="Goals", memory=memory))
    tree = grower.tree
    for goal in goals:
        tree.root.add_child(grower.condition(goal))

    while tree.ticks < max_ticks:
        tree.root.tick_once()
        tree.ticks += 1
        status = tree.root.status
        if status == Status.RUNNING:
            continue
        if status == Status.SUCCESS:
            if world_state_fn is None or set(goals) <= set(world_state_fn()):
                return tree
            continue  # an action reported success without its effect: tick again
        failing = grower.failing_condition()
        if failing is None:
            continue  # an action failed (its preconditions broke); the next tick retries
        if len(tree.expansions) >= max_iterations:
            raise PlanningError(
                f"PA-BT: goals {', '.join(map(str, goals))} not reached after "
                f"{max_iterations} expansions ({'; '.join(tree.expansions)})"
            )
        grower.expand(failing)
        tree.root.stop(Status.INVALID)  # forget what was running; the tree has a new shape
        if reset_fn is not None:
            reset_fn()
    raise PlanningError(
        f"PA-BT: goals {', '.join(map(str, goals))} not reached in {max_ticks} "
        f"ticks ({len(tree.expansions)} expansions: {'; '.join(tree.expansions)})"
    )
