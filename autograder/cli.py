"""The command line: `python -m autograder COMMAND ...` (`--help` on each command)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _grade(args) -> int:
    from autograder.grade import grade_notebook
    from autograder.results import write_json_atomic

    result = grade_notebook(
        args.notebook,
        exercise=args.exercise,
        isolation=args.isolation,
        timeout=args.timeout,
        probe_timeout=args.probe_timeout,
        student=args.student,
    )
    if args.json:
        write_json_atomic(args.json, result.to_dict())
    if not args.quiet:
        print(result.report())
    return 0


def _batch(args) -> int:
    from autograder.batch import BatchError, run_batch
    from autograder.gradebook import GradebookError

    try:
        rows = _run_batch(run_batch, args)
    except (BatchError, GradebookError) as e:
        print(f"python -m autograder batch: {e}", file=sys.stderr)
        return 2
    errors = [r for r in rows if str(r.get("status", "")).startswith("error")]
    print(
        f"{len(rows)} submissions in {args.out}"
        + (f"; {len(errors)} could not be graded (see their status)" if errors else "")
    )
    return 0


def _run_batch(run_batch, args):
    return run_batch(
        args.directory,
        args.out,
        workers=args.workers,
        exercise=args.exercise,
        isolation=args.isolation,
        timeout=args.timeout,
        probe_timeout=args.probe_timeout,
        progress=not args.quiet,
        dask=args.dask,
        dask_timeout=args.dask_timeout,
        variants=args.variants,
        roster=args.roster,
    )


def _similarity(args) -> int:
    from autograder.similarity import SimilarityError, main

    try:
        return main(args.directory, args.exercise, args.threshold, args.json)
    except SimilarityError as e:
        print(f"python -m autograder similarity: {e}", file=sys.stderr)
        return 2


def _gradebook(args) -> int:
    from autograder.gradebook import GradebookError, gradebook

    try:
        gradebook(args.grades, args.out, args.roster)
    except GradebookError as e:
        print(f"python -m autograder gradebook: {e}", file=sys.stderr)
        return 2
    return 0


def _gradescope(args) -> int:
    from autograder.gradescope import build_zip
    from autograder.policy import LatePolicy, PolicyError

    try:
        late = LatePolicy.from_config(
            {"per_day": args.late_per_day, "cap": args.late_cap} if args.late_per_day else "none"
        )
        visibility = {}
        for item in args.visibility or ():
            check, sep, seen = item.partition("=")
            if not sep:
                raise PolicyError(f"--visibility takes CHECK=VISIBILITY, got {item!r}")
            visibility[check] = seen
        build_zip(args.out, args.exercise, late=late, visibility=visibility, variants=args.variants)
    except PolicyError as e:
        print(f"python -m autograder gradescope: {e}", file=sys.stderr)
        return 2
    return 0


def _gradescope_run(args) -> int:
    from autograder.gradescope import run

    data = run(args.root)
    print(data["output"])
    return 0


def _references(args) -> int:
    from autograder.references import run

    changed = run(check=args.check, names=args.exercise, inputs=args.inputs)
    if args.check and changed:
        print(
            f"{changed} stored file(s) differ from what the reference implementation gives "
            "now; if that is intended, run `python -m autograder references` and commit them",
            file=sys.stderr,
        )
        return 1
    return 0


def _exercises(args) -> int:
    from autograder.generate import run

    stale = run(check=args.check)
    return 1 if args.check and stale else 0


def _list(args) -> int:
    from autograder.exercises import all_exercises

    for name, ex in all_exercises().items():
        checks = ", ".join(f"{c.name} ({c.weight:g})" for c in ex.checks)
        print(f"{name}: {ex.title}; {ex.max_score:g} points: {checks}")
        if args.variants:
            print(f"    per student: {ex.variant_note}")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m autograder",
        description="Grades exercise notebooks against reference "
        "outputs (see autograder/__init__.py).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    def isolation(q):
        q.add_argument(
            "--isolation",
            default="auto",
            choices=["auto", "full", "uid", "basic"],
            help="how to isolate student code (default: the strongest available)",
        )
        q.add_argument(
            "--timeout",
            type=float,
            default=None,
            help="seconds for the whole notebook (default: the exercise's)",
        )
        q.add_argument(
            "--probe-timeout",
            type=float,
            default=None,
            help="seconds for each of the grader's runs of the student's code "
            "(default: the exercise's)",
        )

    q = sub.add_parser("grade", help="grade one notebook")
    q.add_argument("notebook", type=Path)
    q.add_argument(
        "--exercise", help="the exercise (default: from the notebook's metadata or its file name)"
    )
    q.add_argument("--json", type=Path, help="also write the result as JSON to this file")
    q.add_argument("--student", help="grade on this student's own variant of the scenes (their id)")
    q.add_argument("--quiet", action="store_true", help="do not print the report")
    isolation(q)
    q.set_defaults(run=_grade)

    q = sub.add_parser("batch", help="grade every notebook under a folder, in parallel")
    q.add_argument("directory", type=Path)
    q.add_argument("--out", type=Path, required=True, help="the CSV to write (and resume)")
    q.add_argument("--workers", type=int, default=1)
    q.add_argument(
        "--dask",
        nargs="?",
        const="local",
        default=None,
        metavar="SCHEDULER_ADDRESS|local",
        help="grade on a Dask cluster: 'local' (the default with no address) starts a "
        "LocalCluster of --workers processes; the workers must see the folder at its path",
    )
    q.add_argument(
        "--dask-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="how long to try to reach the Dask scheduler's address (default: "
        "autograder.batch.DASK_TIMEOUT)",
    )
    q.add_argument("--exercise")
    q.add_argument(
        "--variants",
        action="store_true",
        help="grade each student on their own variant of the scenes: the student is the "
        "submission's first folder (alice/icp.ipynb), or its file's stem",
    )
    q.add_argument(
        "--roster",
        type=Path,
        help="with --variants: a CSV of the students (an id column); a submission of a "
        "student not in it is not graded",
    )
    q.add_argument("--quiet", action="store_true", help="no progress bar")
    isolation(q)
    q.set_defaults(run=_batch)

    q = sub.add_parser("gradebook", help="a batch's grades as an LMS gradebook (Canvas CSV)")
    q.add_argument("grades", type=Path, help="the CSV `batch` wrote")
    q.add_argument("--out", type=Path, required=True, help="the gradebook CSV to write")
    q.add_argument("--roster", type=Path, help="a CSV of the students: id[,name,sis_id,...]")
    q.set_defaults(run=_gradebook)

    q = sub.add_parser(
        "similarity",
        help="the submissions under a folder that share code, with each other or the library",
    )
    q.add_argument("directory", type=Path)
    q.add_argument("--exercise", help="the exercise (default: each notebook's own)")
    q.add_argument(
        "--threshold",
        type=float,
        default=None,
        help="report a pair when one side shares this much of its code (default 0.6)",
    )
    q.add_argument("--json", type=Path, help="also write the reports as JSON to this file")
    q.set_defaults(run=_similarity)

    q = sub.add_parser("gradescope", help="write the zip Gradescope runs")
    q.add_argument("--out", type=Path, default=Path("autograder.zip"))
    q.add_argument(
        "--exercise",
        action="append",
        help="an exercise this assignment grades (repeat; default: all)",
    )
    q.add_argument(
        "--variants",
        action="store_true",
        help="grade each student on their own variant of the scenes (from their user id)",
    )
    q.add_argument(
        "--late-per-day",
        type=float,
        default=0.0,
        help="share of the score lost per day (or part of a day) late (default 0: none)",
    )
    q.add_argument(
        "--late-cap", type=float, default=1.0, help="the most a late submission loses (share)"
    )
    q.add_argument(
        "--visibility",
        action="append",
        metavar="CHECK=VISIBILITY",
        help="a check's visibility on Gradescope (visible, after_due_date, after_published, "
        "hidden: a hidden check carries no points); CHECK is exercise:check or check (repeat)",
    )
    q.set_defaults(run=_gradescope)

    q = sub.add_parser("gradescope-run", help="(what the zip's run_autograder runs)")
    q.add_argument("--root", default="/autograder")
    q.set_defaults(run=_gradescope_run)

    q = sub.add_parser("references", help="regenerate the stored reference outputs")
    q.add_argument(
        "--check", action="store_true", help="write nothing; fail if a stored file differs"
    )
    q.add_argument("--inputs", action="store_true", help="re-render the seeded inputs too")
    q.add_argument("--exercise", action="append")
    q.set_defaults(run=_references)

    q = sub.add_parser("exercises", help="write exercises/ from solutions/")
    q.add_argument(
        "--check", action="store_true", help="write nothing; fail if exercises/ is out of date"
    )
    q.set_defaults(run=_exercises)

    q = sub.add_parser("list", help="the exercises and their checks, by chapter")
    q.add_argument(
        "--variants", action="store_true", help="and what each draws per student (its variants)"
    )
    q.set_defaults(run=_list)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    return args.run(args)
