"""The probe: runs in the student's kernel, after the notebook, inside the sandbox.

`run(globals(), exercise, out_dir)` takes the student's System class (or function) out of the
notebook's namespace, decides whether it may be graded (it exists, it is implemented, it is the
student's own and not the reference implementation), and hands it to the exercise's `probe`,
which builds it, lists its ports, runs the seeded scenarios and saves raw numbers. It never
scores: the grader's parent process reads those numbers and compares them with the references,
which this process cannot read.

"The student's own" is decided in three ways, each documented to students in the notebook:
- a System must be a `LeafSystem` subclass defined in the notebook (`__module__ == "__main__"`)
  that is not, and does not subclass, a forbidden class (for these exercises, Drake's own);
- its methods (and the notebook functions they call) must not name a forbidden class, directly
  or as an attribute of a module (`pydrake.perception.DepthImageToPointCloud`), and a built
  instance must not hold one;
- while the probe runs it, every binding of a forbidden class in every loaded module is
  replaced by a trap, so that constructing one through any name fails the gate.
A determined student can defeat static checks (strings, `gc`), so these catch the honest
mistake and the casual copy; the instructor sees the submitted code in any case.
"""

from __future__ import annotations

import builtins
import contextlib
import importlib
import sys
import types
import warnings

from autograder.exercise import ProbeReport, describe_exception


class ForbiddenUse(BaseException):
    """Raised by the trap that stands in for a forbidden class while the probe runs."""


def _resolve(dotted: str):
    module, _, attr = dotted.rpartition(".")
    return getattr(importlib.import_module(module), attr)


def _code_objects(code: types.CodeType):
    yield code
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            yield from _code_objects(const)


def _functions_of(obj):
    """The Python functions that make up `obj` (a class's methods, the function itself, or
    the functions of a dict of them)."""
    if isinstance(obj, types.FunctionType):
        return [obj]
    if isinstance(obj, dict):
        return [f for value in obj.values() for f in _functions_of(value)]
    found = []
    if isinstance(obj, type):
        for klass in obj.__mro__:
            if klass.__module__ != "__main__":
                continue
            for value in vars(klass).values():
                if isinstance(value, (staticmethod, classmethod)):
                    value = value.__func__
                if isinstance(value, property):
                    found += [f for f in (value.fget, value.fset, value.fdel) if f]
                elif isinstance(value, types.FunctionType):
                    found.append(value)
    return found


def _reaches(module, names, ref, depth=3) -> bool:
    """Whether `module.a.b...` (attribute names from `names`, up to `depth`) is `ref`."""
    if depth == 0:
        return False
    for a in names:
        with warnings.catch_warnings():
            # numpy warns on the names it retired (np.object, np.str), which a method's
            # attribute names (self.object) may match.
            warnings.simplefilter("ignore")
            value = getattr(module, a, None)
        if value is ref:
            return True
        if isinstance(value, types.ModuleType) and _reaches(value, names, ref, depth - 1):
            return True
    return False


def static_uses(obj, forbidden: dict) -> list[str]:
    """Evidence that `obj` is, subclasses or names a forbidden object (see the module
    docstring). `forbidden` maps a readable name to the object."""
    evidence = []
    for label, ref in forbidden.items():
        if obj is ref:
            return [f"it is {label} itself"]
        if isinstance(obj, type) and isinstance(ref, type) and issubclass(obj, ref):
            evidence.append(f"it subclasses {label}")
    seen, queue = set(), list(_functions_of(obj))
    while queue:
        fn = queue.pop()
        if id(fn) in seen:
            continue
        seen.add(id(fn))
        g = getattr(fn, "__globals__", {})
        for code in _code_objects(fn.__code__):
            names = set(code.co_names)
            for name in names:
                value = g.get(name, getattr(builtins, name, None))
                for label, ref in forbidden.items():
                    if value is ref:
                        evidence.append(f"{fn.__qualname__} uses {label}")
                    elif isinstance(value, types.ModuleType) and _reaches(value, names, ref):
                        evidence.append(f"{fn.__qualname__} uses {label} (through {name})")
                # Follow the notebook's own helper functions the method calls.
                if isinstance(value, types.FunctionType) and value.__module__ == "__main__":
                    queue.append(value)
    return sorted(set(evidence))


def instance_uses(system, forbidden: dict) -> list[str]:
    evidence = []
    values = list(vars(system).values()) if hasattr(system, "__dict__") else []
    for v in list(values):
        if isinstance(v, (list, tuple, set)):
            values += list(v)
        elif isinstance(v, dict):
            values += list(v.values())
    for v in values:
        for label, ref in forbidden.items():
            if isinstance(ref, type) and isinstance(v, ref):
                evidence.append(f"it holds a {label}")
    return sorted(set(evidence))


def refuse_forbidden_instance(obj, report, extra_evidence=()) -> None:
    """Gates the grade ("forbidden") and raises ForbiddenUse when the student's built `obj` holds
    an instance of a forbidden class (instance_uses), or when `extra_evidence` (an exercise's
    own findings) names something; else does nothing."""
    evidence = instance_uses(obj, getattr(report, "forbidden", {})) + list(extra_evidence)
    if evidence:
        report.gate("forbidden", "; ".join(evidence))
        raise ForbiddenUse(evidence[0])


@contextlib.contextmanager
def trap(forbidden: dict, namespace: dict, used: list):
    """Replaces every binding of a forbidden object, in every loaded module and in the notebook's
    namespace, by a stand-in that records the use and raises ForbiddenUse; restores them after."""
    replaced = []

    def make_trap(label):
        def stand_in(*args, **kwargs):
            used.append(f"it called {label} while the grader ran it")
            raise ForbiddenUse(f"{label} may not be used in this exercise")

        return stand_in

    stand_ins = {id(ref): make_trap(label) for label, ref in forbidden.items()}
    dicts = [namespace]
    for module in list(sys.modules.values()):
        d = getattr(module, "__dict__", None)
        if isinstance(d, dict) and d is not namespace:
            dicts.append(d)
    for d in dicts:
        try:
            items = list(d.items())
        except Exception:  # noqa: BLE001
            continue
        for key, value in items:
            if id(value) in stand_ins and any(value is ref for ref in forbidden.values()):
                try:
                    d[key] = stand_ins[id(value)]
                    replaced.append((d, key, value))
                except Exception:  # noqa: BLE001 - a read-only mapping
                    pass
    try:
        yield
    finally:
        for d, key, value in replaced:
            d[key] = value


def take(namespace: dict, exercise, report: ProbeReport):
    """The student's object, or None after recording why not (the report's gate)."""
    name = exercise.student_object
    obj = namespace.get(name)
    if obj is None:
        report.gate("missing")
        return None
    if exercise.kind == "system":
        from pydrake.systems.framework import LeafSystem

        if not isinstance(obj, type):
            report.gate(
                "wrong_kind",
                f"it is a {type(obj).__name__}, not a class; define `class {name}(LeafSystem)`",
            )
            return None
        if not issubclass(obj, LeafSystem):
            report.gate("wrong_kind", f"class {name} does not derive from LeafSystem")
            return None
    elif exercise.kind == "function" and not callable(obj):
        report.gate("wrong_kind", f"it is a {type(obj).__name__}, not a function")
        return None
    elif exercise.kind == "functions" and not (
        isinstance(obj, dict) and obj and all(callable(v) for v in obj.values())
    ):
        report.gate(
            "wrong_kind",
            f"it is a {type(obj).__name__}, not a dict of functions ({{object name: function}})",
        )
        return None
    forbidden = forbidden_objects(exercise)
    evidence = static_uses(obj, forbidden)
    for part in obj.values() if exercise.kind == "functions" else [obj]:
        module = getattr(part, "__module__", None)
        if module != "__main__" and not evidence:
            evidence = [f"it is not defined in the notebook (it comes from {module})"]
    if evidence:
        report.gate("forbidden", "; ".join(evidence))
        return None
    return obj


def forbidden_objects(exercise) -> dict:
    out = {}
    for dotted in exercise.forbidden:
        try:
            out[f"{dotted.rsplit('.', 1)[1]} ({dotted.rsplit('.', 1)[0]})"] = _resolve(dotted)
        except (ImportError, AttributeError):
            pass
    return out


def probe_object(exercise, obj, namespace: dict, report: ProbeReport, inputs=None) -> None:
    """Runs the exercise's probe on `obj` under the trap; records a forbidden use as the gate."""
    forbidden = forbidden_objects(exercise)
    used: list[str] = []
    report.forbidden = forbidden
    with trap(forbidden, namespace, used):
        try:
            exercise.probe(obj, exercise.inputs() if inputs is None else inputs, report)
        except ForbiddenUse:
            pass
    if used:
        report.gate("forbidden", "; ".join(sorted(set(used))))


def run(
    namespace: dict,
    exercise_name: str,
    out_dir: str,
    probe_timeout: float | None = None,
    inputs_file: str | None = None,
):
    """The probe cell's one call (see runner.py); `inputs_file`: a student's variant's inputs,
    which the grader wrote (None: the stored input sets)."""
    from autograder.exercises import get

    exercise = get(exercise_name)
    if inputs_file:
        exercise = exercise.with_inputs_file(inputs_file)
    if probe_timeout:
        exercise.probe_timeout = probe_timeout
    report = ProbeReport(out_dir, exercise_name)
    try:
        obj = take(namespace, exercise, report)
        if obj is not None:
            probe_object(exercise, obj, namespace, report)
    except BaseException as e:  # noqa: BLE001
        report.info("probe_error", describe_exception(e))
    print(
        f"probe finished: gate={report.data['gate']}, steps="
        + ", ".join(f"{k}:{v['status']}" for k, v in report.data["steps"].items())
    )
