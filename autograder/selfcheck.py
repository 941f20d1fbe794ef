"""The self-check a student runs at the end of an exercise notebook.

`self_check("perception/depth_to_point_cloud", DepthImageToPointCloud)` runs the grader's own
probe on the student's System and on the reference implementation, over the same stored seeded
inputs, and scores the first against the second with the grader's own checks. So the score it
prints is the score the autograder gives (the autograder compares with stored reference outputs
of the same reference, computed the same way).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from autograder.exercise import Outputs, ProbeReport
from autograder.paths import GRADING_ENV
from autograder.results import GradeResult


def probe_reference(exercise, out_dir, inputs=None) -> Outputs:
    """The reference implementation's raw outputs (no gates: it is the reference)."""
    inputs = exercise.inputs() if inputs is None else inputs
    report = ProbeReport(out_dir, exercise.name)
    report.forbidden = {}
    exercise.probe(exercise.reference(), inputs, report)
    return Outputs(out_dir)


def probe_student(exercise, obj, out_dir, namespace=None, inputs=None) -> Outputs:
    """The student's object's raw outputs, through the same gates as in the autograder."""
    from autograder.probe import probe_object, take

    namespace = {exercise.student_object: obj} if namespace is None else namespace
    report = ProbeReport(out_dir, exercise.name)
    obj = take(namespace, exercise, report)
    if obj is not None:
        probe_object(exercise, obj, namespace, report, inputs)
    return Outputs(out_dir)


def self_check(
    exercise_name: str, obj, show: bool = True, student: str | None = None
) -> GradeResult:
    """Scores `obj` (the student's System class or function) as the autograder would, prints
    the report (when `show`) and returns it. `student`: an id whose own variant of the scenes
    is used where it can be made (where the exercise's secret seed is readable: the
    instructor's checkout, not the student's kernel, which gets the common scenes)."""
    import __main__
    from autograder.exercises import get

    if os.environ.get(GRADING_ENV) == "1":
        print(
            f"{exercise_name}: the self-check is skipped while the autograder grades this notebook"
        )
        return None
    exercise = get(exercise_name)
    messages_before = []
    if student is not None and exercise.varies:
        variant = exercise.with_variant(student)
        try:
            variant.variant_inputs()
            exercise = variant
        except RuntimeError:
            messages_before.append(
                f"your own variant of the scenes can be made only by the grader: checked on "
                f"the common scenes ({exercise.variant_note})"
            )
    inputs = exercise.inputs()
    namespace = dict(vars(__main__))
    namespace[exercise.student_object] = obj
    with tempfile.TemporaryDirectory(prefix="self-check-") as tmp:
        outputs = probe_student(exercise, obj, Path(tmp) / "student", namespace, inputs)
        refs = {}
        if outputs.probe is not None and not outputs.probe.get("gate"):
            # (A gate, e.g. an exercise not implemented yet, scores nothing against anything:
            # the reference's run, the longer part, is skipped.)
            refs = exercise.reduce(probe_reference(exercise, Path(tmp) / "reference", inputs))
        checks, messages = exercise.grade_all(outputs, refs, inputs)
    result = GradeResult(
        exercise=exercise.name,
        submission="self-check",
        checks=checks,
        messages=messages_before + messages,
    )
    if show:
        print(result.report())
    return result
