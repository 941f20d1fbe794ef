"""The clutter-clearing benchmark (thesis 6.2.1 and 6.2.2): many seeded runs of the task, spread
over worker processes or a Dask cluster, and their results with their provenance.

    python -m manipulation.tasks.benchmark --num-seeds 20 --workers 2 --out results/
    python -m manipulation.tasks.benchmark --seeds 0-4,9 --perception both --dask local

Each run (one seed, one perception variant) is `run_clutter_clearing` on a fresh diagram in a
process of its own: a pool of `--workers` spawned processes, or the workers of a Dask cluster
(`--dask local`, or a scheduler's address). Runs are seeded and on simulated time, so a seed
gives the same numbers wherever it runs; only wall times differ. `--speedup` times the seeds
with 1 and then 2 workers and checks that the numbers agree. `--depth-noise` and
`--no-well-seen` (the full stack's tree grasps on the cloud first) say how every run is run
(RunOptions).

`--out` (default `clutter_benchmark/`) gets `results.csv` (a row per run), `results.md` (the
command, commit, machine and date; the summary, failures by cause, the variants side by side),
`results.json` (all of it, every attempt) and `cleared.png`; each run is appended to
`runs.jsonl` as it ends, so a stopped sweep keeps what it finished. `--include` adds an earlier
sweep's runs (its results.json or runs.jsonl) to the tables.
`manipulation.tasks.benchmark_results` writes and reads these files.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import multiprocessing
import os
import re
import sys
import time
from pathlib import Path

from manipulation.tasks.benchmark_results import (
    RUNS_FILE,
    BenchmarkError,
    _causes,
    _mean,
    load_runs,
    markdown,
    merge_runs,
    plot,
    summary,
    write_results,
)
from manipulation.tasks.clutter import (
    MAX_TIME,
    PERCEPTIONS,
    run_clutter_clearing,
)
from manipulation.tasks.provenance import collect

DEFAULT_OUT = Path("clutter_benchmark")
DEFAULT_SEEDS = "0-19"
# The numbers of a run that must be the same every time (everything but the wall time).
DETERMINISTIC_KEYS = (
    "seed",
    "perception",
    "num_objects",
    "cleared",
    "cleared_objects",
    "finished",
    "task_time",
    "failures",
    "uncleared",
    "attempts",
    "pose_errors",
    "seen_in_bin1",
    "error",
)


# --- One run (in a worker process) ----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """How the runs of a sweep are run (run_clutter_clearing's options). `depth_noise`: the
    cameras' depth with the station's noise model (no effect on ground truth). `well_seen` (on
    by default): the full stack picks the poses that bin1's cloud bears out first
    (MakeClutterTree's `well_seen`); off, it grasps on the cloud first. The other variants run
    as they are."""

    depth_noise: bool = False
    well_seen: bool = True

    def arguments(self, perception: str) -> dict:
        """run_clutter_clearing's keyword arguments for a run of `perception`."""
        return {
            "depth_noise": self.depth_noise,
            "well_seen": self.well_seen and perception == "full",
        }


def run_one(
    seed: int,
    perception: str = "ground_truth",
    max_time: float = MAX_TIME,
    options: RunOptions = RunOptions(),
) -> dict:
    """One run of the clutter-clearing task with `options` (RunOptions), as a record of plain
    data (see `record`). A run that raises is recorded with its `error`, so that a sweep goes
    on."""
    import logging

    # The tree logs every stage; a sweep's workers keep quiet but for errors.
    logging.getLogger("manipulation").setLevel(logging.ERROR)

    start = time.perf_counter()
    try:
        result = run_clutter_clearing(
            int(seed), perception=perception, max_time=max_time, **options.arguments(perception)
        )
    except Exception as error:  # recorded, not raised: one bad run must not end a sweep
        return {
            "seed": int(seed),
            "perception": perception,
            "error": f"{type(error).__name__}: {error}",
            "wall_time": time.perf_counter() - start,
        }
    return record(result)


def record(result) -> dict:
    """A ClutterResult as the benchmark's record: its numbers, the cleared fraction, the
    number of attempts, the mean pose errors, and the wall time."""
    numbers = result.numbers()
    errors = result.pose_errors
    out = {
        "seed": result.seed,
        "perception": result.perception,
        "num_objects": result.num_objects,
        "cleared": result.cleared,
        "cleared_fraction": result.cleared_fraction,
        "cleared_objects": numbers["cleared_objects"],
        "finished": result.finished,
        "task_time": numbers["task_time"],
        "failures": numbers["failures"],
        "uncleared": numbers["uncleared"],
        "attempts": numbers["attempts"],
        "pose_errors": errors,
        "seen_in_bin1": numbers["seen_in_bin1"],
        "error": None,
        "wall_time": result.wall_time,
    }
    if errors:
        out["mean_translation_error_mm"] = 1000 * _mean(e["translation_m"] for e in errors.values())
        out["mean_rotation_error_deg"] = _mean(e["rotation_deg"] for e in errors.values())
    return out


def deterministic(record_: dict) -> dict:
    """The part of a record that must not change from one run of its seed to the next."""
    return {k: record_.get(k) for k in DETERMINISTIC_KEYS}


# --- A sweep --------------------------------------------------------------------------------------


@dataclasses.dataclass
class Sweep:
    """The records of a sweep, in (perception, seed) order, and its wall time (s)."""

    records: list
    wall_time: float
    workers: int
    backend: str


def parse_seeds(text: str) -> list[int]:
    """'0-19', '3', '0,2,5-7' -> the seeds, in order, each once. Raises BenchmarkError."""
    seeds = []
    for part in str(text).split(","):
        part = part.strip()
        match = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not match:
            raise BenchmarkError(
                f"--seeds: '{part}' is not a seed or a range of seeds; write "
                "e.g. 0-19, 7 or 0,2,5-7 (non-negative integers)"
            )
        low, high = int(match[1]), int(match[2] if match[2] is not None else match[1])
        if high < low:
            raise BenchmarkError(f"--seeds: the range '{part}' runs backwards; write {high}-{low}")
        seeds += [s for s in range(low, high + 1) if s not in seeds]
    return seeds


def _tasks(seeds, perceptions):
    return [(int(s), p) for p in perceptions for s in seeds]


def _check(seeds, perceptions, workers, max_time):
    if not seeds:
        raise BenchmarkError("no seeds to run")
    for p in perceptions:
        if p not in PERCEPTIONS:
            raise BenchmarkError(
                f"unknown perception '{p}'; use one of {list(PERCEPTIONS)} or both"
            )
    if "full" in perceptions:
        try:
            from manipulation.integration.full_stack import BuildFullStackDiagram  # noqa: F401
        except ImportError as error:
            raise BenchmarkError(
                "perception 'full' needs manipulation.integration.full_stack."
                f"BuildFullStackDiagram, which is not available: {error}"
            ) from None
    if not isinstance(workers, int) or workers < 1:
        raise BenchmarkError(f"--workers must be a positive whole number, got {workers!r}")
    if not max_time > 0:
        raise BenchmarkError(f"--max-time must be positive (s), got {max_time}")


def _progress(total, desc, enabled):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="run", disable=not enabled, file=sys.stderr)


def run_sweep(
    seeds,
    perceptions=("ground_truth",),
    *,
    workers: int = 1,
    dask=None,
    max_time: float = MAX_TIME,
    progress: bool = True,
    on_record=None,
    options: RunOptions = RunOptions(),
) -> Sweep:
    """Runs every (seed, perception) and returns the records, in (perception, seed) order.
    `on_record(record)` is called with each record as soon as its run ends (in the order the
    runs end).

    Without `dask`: a pool of `workers` processes (spawn; each run in a new process). With
    `dask`: "local" (a LocalCluster of `workers` single-threaded worker processes, closed
    after), a scheduler address ("tcp://host:8786"), or a dask.distributed Client.
    `options`: how every run is run (RunOptions, `run_one`)."""
    seeds, perceptions = list(seeds), list(perceptions)
    _check(seeds, perceptions, workers, max_time)
    tasks = _tasks(seeds, perceptions)
    start = time.perf_counter()
    if dask is None:
        records = _run_pool(tasks, workers, max_time, progress, on_record, options)
        backend = "processes"
    else:
        records, backend = _run_dask(tasks, dask, workers, max_time, progress, on_record, options)
    wall = time.perf_counter() - start
    order = {t: i for i, t in enumerate(tasks)}
    records.sort(key=lambda r: order[(r["seed"], r["perception"])])
    return Sweep(records, wall, workers, backend)


def _run_pool(tasks, workers, max_time, progress, on_record=None, options=RunOptions()):
    # Each run in a fresh process: nothing (a Drake diagram, py_trees' blackboard) carries over.
    context = multiprocessing.get_context("spawn")
    records = []
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, mp_context=context, max_tasks_per_child=1
    ) as pool:
        futures = [pool.submit(run_one, s, p, max_time, options) for s, p in tasks]
        with _progress(len(tasks), f"clutter runs ({workers} workers)", progress) as bar:
            for future in concurrent.futures.as_completed(futures):
                records.append(future.result())
                if on_record is not None:
                    on_record(records[-1])
                bar.update(1)
    return records


def _run_dask(tasks, dask, workers, max_time, progress, on_record=None, options=RunOptions()):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as error:
        raise BenchmarkError(
            f"--dask needs dask[distributed] ({error}); install the project's dependencies"
        ) from None
    cluster = None
    if isinstance(dask, Client):
        client, close = dask, False
    elif dask == "local":
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
        client, close = Client(cluster), True
    else:
        try:
            client, close = Client(str(dask), timeout="20s"), True
        except OSError as error:
            raise BenchmarkError(
                f"--dask: cannot reach the Dask scheduler at {dask}: {error}"
            ) from None
    try:
        futures = [
            client.submit(run_one, s, p, max_time, options, pure=False, key=f"clutter-{p}-{s}")
            for s, p in tasks
        ]
        records = []
        where = "local" if cluster is not None else client.scheduler.address
        with _progress(len(tasks), f"clutter runs (dask {where})", progress) as bar:
            for future in as_completed(futures):
                records.append(future.result())
                if on_record is not None:
                    on_record(records[-1])
                bar.update(1)
    finally:
        if close:
            client.close()
        if cluster is not None:
            cluster.close()
    return records, "dask"


# --- The command ----------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m manipulation.tasks.benchmark",
        description="Run the clutter-clearing task (thesis 6.2.1) over many seeds, in parallel "
        "processes or on a Dask cluster, and write its results (CSV, Markdown, "
        "JSON, a plot).",
    )
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--seeds", help=f"seeds to run: 0-19, 7, 0,2,5-7 (default {DEFAULT_SEEDS})")
    which.add_argument("--num-seeds", type=int, metavar="N", help="run seeds 0 to N-1")
    parser.add_argument(
        "--perception",
        default="ground_truth",
        choices=list(PERCEPTIONS) + ["both", "all"],
        help="what the tree plans on: ground_truth (the simulator's poses), "
        "full (the cameras, pose estimator and refinement), cloud (grasps "
        "from the merged point cloud, no objects recognised); both: "
        "ground_truth and full; all: the three (default ground_truth)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="worker processes (default 1); with --dask local, the cluster's",
    )
    parser.add_argument(
        "--dask",
        nargs="?",
        const="local",
        metavar="SCHEDULER_ADDRESS|local",
        help="run on a Dask distributed cluster: 'local' (the default when no "
        "address is given) starts a LocalCluster of --workers processes",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"directory for the results (default {DEFAULT_OUT}/)",
    )
    parser.add_argument(
        "--max-time",
        type=float,
        default=MAX_TIME,
        metavar="S",
        help=f"simulated seconds per run (default {MAX_TIME:g})",
    )
    parser.add_argument(
        "--speedup",
        action="store_true",
        help="run the seeds with 1 and then 2 workers, and report the speed-up",
    )
    parser.add_argument(
        "--speedup-seeds",
        metavar="SEEDS",
        help="with --speedup: time 1 and 2 workers on these seeds only (a "
        "subset, e.g. 0-3), then run all the seeds with --workers",
    )
    parser.add_argument(
        "--include",
        type=Path,
        action="append",
        default=[],
        metavar="RESULTS_JSON",
        help="add the runs of an earlier sweep (its results.json, or the "
        f"{RUNS_FILE} of one that was stopped) to the tables, for the "
        "seeds and variants this sweep does not run (repeatable)",
    )
    parser.add_argument(
        "--depth-noise",
        action="store_true",
        help="the cameras' depth images with the station's RealSense-like noise model "
        "(DepthNoise(), seeded per seed; no effect on ground_truth)",
    )
    parser.add_argument(
        "--well-seen",
        action=argparse.BooleanOptionalAction,
        help="the full stack picks the objects whose poses bin1's cloud bears out before "
        "any grasp on the cloud (the default); --no-well-seen: on the cloud first "
        "(run_clutter_clearing's well_seen; perception full only)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def _plan(args) -> tuple[list[int], list[str], list[int], list]:
    """(seeds, perceptions, the seeds --speedup times, the included sweeps) of the command's
    arguments. Raises BenchmarkError."""
    if args.num_seeds is not None:
        if args.num_seeds < 1:
            raise BenchmarkError(f"--num-seeds must be at least 1, got {args.num_seeds}")
        seeds = list(range(args.num_seeds))
    else:
        seeds = parse_seeds(args.seeds if args.seeds is not None else DEFAULT_SEEDS)
    perceptions = {"both": ["ground_truth", "full"], "all": list(PERCEPTIONS)}.get(
        args.perception, [args.perception]
    )
    if args.speedup and args.dask is not None:
        raise BenchmarkError(
            "--speedup compares 1 and 2 local worker processes; run it without --dask"
        )
    timed = seeds
    if args.speedup_seeds is not None:
        if not args.speedup:
            raise BenchmarkError("--speedup-seeds needs --speedup")
        timed = parse_seeds(args.speedup_seeds)
        if not set(timed) <= set(seeds):
            raise BenchmarkError(
                f"--speedup-seeds {args.speedup_seeds} must be among the "
                f"seeds of the sweep ({_seed_text(seeds)})"
            )
    _check(seeds, perceptions, args.workers, args.max_time)
    if args.well_seen is not None and "full" not in perceptions:
        flag = "--well-seen" if args.well_seen else "--no-well-seen"
        raise BenchmarkError(
            f"{flag} chooses a branch of the full stack's tree: run it with --perception "
            f"full (or both, all), not {args.perception}"
        )
    included = [load_runs(path) for path in args.include]
    return seeds, perceptions, timed, included


def _options(args) -> RunOptions:
    return RunOptions(depth_noise=bool(args.depth_noise), well_seen=args.well_seen is not False)


def _keeper(runs_file: Path):
    """A fresh `runs_file`, and the function that appends a record to it."""
    runs_file.write_text("")

    def keep(record):
        # Written the moment the run ends: a sweep stopped later keeps it.
        with runs_file.open("a") as f:
            f.write(json.dumps(record, default=str) + "\n")

    return keep


def _run_with_speedup(args, seeds, perceptions, timed, info: dict, keep, progress) -> Sweep:
    """`timed` with 1 and then 2 workers (the speed-up and whether the numbers agree go into
    `info`), then the rest of `seeds` with --workers; the sweep of every seed."""
    options = _options(args)
    one = run_sweep(
        timed, perceptions, workers=1, max_time=args.max_time, progress=progress, options=options
    )
    two = run_sweep(
        timed,
        perceptions,
        workers=2,
        max_time=args.max_time,
        progress=progress,
        on_record=keep,
        options=options,
    )
    same = [deterministic(a) for a in one.records] == [deterministic(b) for b in two.records]
    info.update(
        {
            "backend": "processes",
            "speedup_seeds": _seed_text(timed),
            "wall_time_1_worker_s": round(one.wall_time, 1),
            "wall_time_2_workers_s": round(two.wall_time, 1),
            "speedup_2_over_1": round(one.wall_time / two.wall_time, 2),
            "same_numbers_with_1_and_2_workers": same,
        }
    )
    sweep = two
    if set(timed) != set(seeds):
        # The rest of the sweep, with --workers; the timed runs are not run again.
        rest = run_sweep(
            [s for s in seeds if s not in timed],
            perceptions,
            workers=args.workers,
            max_time=args.max_time,
            progress=progress,
            on_record=keep,
            options=options,
        )
        records = sorted(
            two.records + rest.records,
            key=lambda r: (perceptions.index(r["perception"]), r["seed"]),
        )
        sweep = dataclasses.replace(rest, records=records, wall_time=two.wall_time + rest.wall_time)
        info.update({"workers": args.workers, "wall_time_s": round(sweep.wall_time, 1)})
    return sweep


def _print_report(records, info: dict, sweep: Sweep, paths: dict, speedup: bool) -> None:
    for p, v in summary(records).items():
        print(
            f"{p}: {v['cleared']}/{v['objects']} objects cleared "
            f"(mean {v['mean_cleared_percent']:.1f} % over {v['runs']} runs); failed "
            f"attempts: {_causes(v['failed_attempts'])}; left: {_causes(v['uncleared'])}"
        )
    if speedup:
        print(
            f"wall time of seeds {info['speedup_seeds']}: "
            f"{info['wall_time_1_worker_s']} s with 1 worker, "
            f"{info['wall_time_2_workers_s']} s with 2: speed-up "
            f"{info['speedup_2_over_1']}; same numbers: "
            f"{info['same_numbers_with_1_and_2_workers']}"
        )
    else:
        print(f"wall time: {sweep.wall_time:.1f} s")
    print("wrote " + ", ".join(str(p) for p in paths.values()))


def main(argv=None) -> int:
    """The command (`_parser`): runs the sweep, writes its results to --out with their
    provenance (command, commit, machine, date), and prints the summary. Returns 0; bad
    arguments exit with status 2 and a message."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        seeds, perceptions, timed, included = _plan(args)
    except BenchmarkError as error:
        parser.error(str(error))
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # the workers inherit it: one core each
    progress = not args.no_progress
    args.out.mkdir(parents=True, exist_ok=True)
    keep = _keeper(args.out / RUNS_FILE)
    command_line = "python -m manipulation.tasks.benchmark " + " ".join(
        sys.argv[1:] if argv is None else argv
    )
    provenance = collect(command_line)
    info = {
        "command": command_line,
        "seeds": _seed_text(seeds),
        "perception": ", ".join(perceptions),
        "max_time_s": args.max_time,
        "depth_noise": bool(args.depth_noise),
        "well_seen": args.well_seen is not False and "full" in perceptions,
    }
    if args.speedup:
        sweep = _run_with_speedup(args, seeds, perceptions, timed, info, keep, progress)
    else:
        sweep = run_sweep(
            seeds,
            perceptions,
            workers=args.workers,
            dask=args.dask,
            max_time=args.max_time,
            progress=progress,
            on_record=keep,
            options=_options(args),
        )
        info.update(
            {
                "backend": sweep.backend if args.dask is None else f"dask ({args.dask})",
                "workers": args.workers,
                "wall_time_s": round(sweep.wall_time, 1),
            }
        )
    records = sweep.records
    if included:
        records = merge_runs(records, included)
        info["included"] = "; ".join(f"{path} ({command})" for path, command, _ in included)
    paths = write_results(records, args.out, info, provenance)
    _print_report(records, info, sweep, paths, args.speedup)
    return 0


def _seed_text(seeds) -> str:
    if seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ",".join(map(str, seeds))


__all__ = [
    "BenchmarkError",
    "RUNS_FILE",
    "RunOptions",
    "Sweep",
    "deterministic",
    "load_runs",
    "main",
    "markdown",
    "merge_runs",
    "parse_seeds",
    "plot",
    "record",
    "run_one",
    "run_sweep",
    "summary",
    "write_results",
]


if __name__ == "__main__":
    sys.exit(main())
