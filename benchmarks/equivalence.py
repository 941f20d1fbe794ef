"""Does a refactoring change what the robot does? Runs the stowing and clutter-clearing tasks
and writes every deterministic result, attempt by attempt, as JSON; `--compare` checks a new
run against a stored one and names each difference.

The cases: `run_stowing()` with each tree kind (and the reactive tree on seeds 0-3, and with
the KnockOut disturbance), and `run_clutter_clearing(seed, perception=p)` for seeds 0-3 and each
perception variant. Wall times are left out: they are the only numbers that differ between
two runs of the same case.

    .venv/bin/python benchmarks/equivalence.py --out results.json [--workers 2]
        [--clutter-time 300] [--only TEXT] [--compare benchmarks/results/equivalence/baseline.json]
    .venv/bin/python benchmarks/equivalence.py --results a.json b.json --compare baseline.json
"""

import argparse
import concurrent.futures
import json
import logging
import math
import sys

CLUTTER_SEEDS = (0, 1, 2, 3)
PERCEPTIONS = ("ground_truth", "cloud", "full")
STOWING_CASES = (
    {"tree": "reactive"},
    {"tree": "pa_bt"},
    {"tree": "feed_forward"},
    {"tree": "reactive", "seed": 0},
    {"tree": "reactive", "seed": 1},
    {"tree": "reactive", "seed": 2},
    {"tree": "reactive", "seed": 3},
    {"tree": "reactive", "disturbance": True},
    {"tree": "feed_forward", "disturbance": True, "replan": True},
)


def _round(value):
    """Plain data, floats rounded to 1e-9 (a refactoring may not move them further)."""
    if isinstance(value, float):
        return round(value, 9) if math.isfinite(value) else str(value)
    if isinstance(value, dict):
        return {str(k): _round(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_round(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        return _round(value.item())
    return value


def stowing_case(case: dict) -> tuple[str, dict]:
    from manipulation.tasks.stowing import KnockOut, run_stowing

    logging.getLogger("manipulation").setLevel(logging.ERROR)
    kwargs = dict(case)
    if kwargs.pop("disturbance", False):
        kwargs["disturbance"] = KnockOut()
    r = run_stowing(**kwargs)
    X = r.final_pose
    numbers = {
        "success": r.success,
        "time": r.time,
        "on": r.on,
        "status": r.status,
        "message": r.message,
        "min_table_distance": r.min_table_distance,
        "p_WO": list(X.translation()),
        "R_WO": X.rotation().matrix().tolist(),
        "tree_kind": r.tree_kind,
        "disturbed": r.disturbed,
        "replans": r.replans,
        "simulated_time": r.simulated_time,
        "planning_actions": sorted(r.planning_time),
    }
    return "stowing " + json.dumps(case, sort_keys=True), _round(numbers)


def clutter_case(case: dict) -> tuple[str, dict]:
    from manipulation.tasks.clutter import run_clutter_clearing

    logging.getLogger("manipulation").setLevel(logging.ERROR)
    r = run_clutter_clearing(case["seed"], perception=case["perception"], max_time=case["max_time"])
    numbers = r.numbers()
    numbers["message"] = r.message
    return "clutter " + json.dumps(case, sort_keys=True), _round(numbers)


def run_all(workers: int, clutter_time: float, only: str | None) -> dict:
    jobs = [
        (clutter_case, {"seed": s, "perception": p, "max_time": clutter_time})
        for p in reversed(PERCEPTIONS)
        for s in CLUTTER_SEEDS
    ]
    jobs += [(stowing_case, c) for c in STOWING_CASES]
    if only:
        jobs = [j for j in jobs if only in j[0].__name__ + json.dumps(j[1], sort_keys=True)]
    results = {}
    with concurrent.futures.ProcessPoolExecutor(workers) as pool:
        futures = [pool.submit(f, c) for f, c in jobs]
        for future in concurrent.futures.as_completed(futures):
            name, numbers = future.result()
            results[name] = numbers
            print(f"done: {name}", file=sys.stderr, flush=True)
    return dict(sorted(results.items()))


# Names a stored run may use that the code has since renamed (old -> new): the failure cause
# of a release off the target surface.
RENAMED = {"placed_outside_bin2": "placed_off_target"}


def renamed(value):
    """`value` with every string (and dict key) in RENAMED given its new name."""
    if isinstance(value, dict):
        return {RENAMED.get(k, k): renamed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [renamed(v) for v in value]
    return RENAMED.get(value, value) if isinstance(value, str) else value


def differences(old, new, path="") -> list[str]:
    """Each place where `new` differs from `old`, named by its path."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = []
        for key in sorted(set(old) | set(new)):
            if key not in new:
                out.append(f"{path}/{key}: missing in the new run")
            elif key not in old:
                out.append(f"{path}/{key}: not in the stored run")
            else:
                out += differences(old[key], new[key], f"{path}/{key}")
        return out
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [
            d
            for i, (a, b) in enumerate(zip(old, new, strict=True))
            for d in differences(a, b, f"{path}[{i}]")
        ]
    return [] if old == new else [f"{path}: {old!r} -> {new!r}"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="where to write the results (JSON)")
    parser.add_argument(
        "--results",
        nargs="+",
        help="compare these stored results files (merged) instead of running the cases",
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--clutter-time",
        type=float,
        default=300.0,
        help="max_time of each clutter run (s, simulated)",
    )
    parser.add_argument("--only", help="run only the cases whose description contains this")
    parser.add_argument("--compare", help="a stored results file to compare with")
    args = parser.parse_args()
    if args.results:
        results = {}
        for path in args.results:
            with open(path) as f:
                results.update(json.load(f))
    else:
        if not args.out:
            parser.error("--out is needed when the cases are run")
        results = run_all(args.workers, args.clutter_time, args.only)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1, sort_keys=True)
        print(f"{len(results)} cases written to {args.out}")
    if args.compare:
        with open(args.compare) as f:
            stored = renamed(json.load(f))
        if args.only or args.results:
            stored = {k: v for k, v in stored.items() if k in results}
        found = differences(stored, results)
        for line in found:
            print("DIFFERS", line)
        print(
            f"{len(results)} cases compared with {args.compare}: "
            f"{'identical' if not found else f'{len(found)} differences'}"
        )
        sys.exit(1 if found else 0)


if __name__ == "__main__":
    main()
