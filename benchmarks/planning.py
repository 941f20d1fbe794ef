"""How reliable and how fast is the stowing task? Measured in one run over seeded can positions.

The stowing task (thesis fig. 5-1: the soup can from the table onto the cabinet's bottom shelf)
on the ground-truth planning diagram (fig. 6-3), once per seed: `run_stowing(seed=s)` draws the
can upright at a random spot of the table (SOUP_RANDOM_REGION, any yaw). `--tree` picks the tree
(the hand-designed reactive one, PA-BT's, or pyperplan's feed-forward plan), `--disturbance`
knocks the can out of the gripper during Place's transit (`--replan` lets a failed feed-forward
plan be replanned). `--perception full` runs it on the full stack instead (fig. 6-1, the
reactive tree; `manipulation.tasks.run_stowing_with_perception`) and adds the can's pose error
at the first look. `--workers N` runs the seeds in N processes (each run is independent).

Prints a Markdown table, one row per seed (success, simulated task time, wall time, realtime
factor), and a summary: success rate, task time, total wall time, the overall realtime factor
(simulated / wall), and the actions' planning wall time. `--out DIR` also writes them to
DIR/results.md and DIR/results.json, with the command, commit, machine and date.

Aim: success >= 95 %, and the whole run at a realtime factor >= 1; with perception, >= 90 %.

    .venv/bin/python benchmarks/planning.py [--seeds 20] [--tree reactive|pa_bt|feed_forward]
        [--disturbance] [--replan] [--max-time 40] [--perception ground_truth|full]
        [--workers N] [--out benchmarks/results/stowing]
"""

import argparse
import concurrent.futures
import logging
import multiprocessing
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from manipulation.planning.stowing import SOUP, TREES
from manipulation.tasks.provenance import collect, write_results
from manipulation.tasks.stowing import KnockOut, run_stowing, stowing_scenario
from manipulation.tasks.stowing_perception import run_stowing_with_perception


def can_pose(seed: int) -> str:
    """The can's start on the table for `seed`, as run_stowing draws it: x, y (m), yaw (deg)."""
    pose = next(m.pose for m in stowing_scenario(None, seed).manipulands if m.model == SOUP)
    return f"({pose.xyz[0]:.3f}, {pose.xyz[1]:.3f}), {pose.rpy_deg[2]:+4.0f}°"


def run_seed(seed: int, args) -> tuple[int, object, float]:
    """One stowing run (in a worker process, or here): (seed, result, CPU seconds)."""
    if not args.verbose:
        # Failed attempts log warnings; they would break up the progress bar.
        logging.getLogger("manipulation").setLevel(logging.ERROR)
    cpu = time.process_time()
    if args.perception == "full":
        r = run_stowing_with_perception(seed=seed, max_time=args.max_time)
    else:
        r = run_stowing(
            seed=seed,
            max_time=args.max_time,
            tree=args.tree,
            disturbance=KnockOut() if args.disturbance else None,
            replan=args.replan,
        )
    r.final_pose = None  # a RigidTransform: not needed here, and it need not cross processes
    return seed, r, time.process_time() - cpu


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="how many seeds (0, 1, ...)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--tree", choices=list(TREES), default="reactive")
    parser.add_argument(
        "--disturbance",
        action="store_true",
        help="knock the can out of the gripper during Place's transit",
    )
    parser.add_argument(
        "--replan",
        action="store_true",
        help="replan a failed feed-forward plan from the world's state",
    )
    parser.add_argument("--max-time", type=float, default=40.0, help="simulated s per seed")
    parser.add_argument(
        "--perception",
        choices=["ground_truth", "full"],
        default="ground_truth",
        help="object poses from the simulator, or from the full perception stack "
        "(reactive tree only)",
    )
    parser.add_argument("--workers", type=int, default=1, help="processes to run seeds in")
    parser.add_argument("--verbose", action="store_true", help="show the behaviours' log")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="also write results.md and results.json (with their provenance) to DIR",
    )
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.perception == "full" and (args.tree != "reactive" or args.disturbance or args.replan):
        parser.error(
            "--perception full runs the reactive tree undisturbed: drop --tree, "
            "--disturbance and --replan"
        )
    return args


def run_seeds(args) -> tuple[list, float, float]:
    """Every seed's run, in seed order: ([(seed, result)], total wall s, the runs' CPU s)."""
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    results, cpu_times = [], []
    start = time.perf_counter()
    desc = f"stowing ({args.tree}{', perception' if args.perception == 'full' else ''})"
    if args.workers == 1:
        for seed in tqdm(seeds, desc=desc, unit="seed"):
            seed, r, cpu = run_seed(seed, args)
            results.append((seed, r))
            cpu_times.append(cpu)
    else:
        with concurrent.futures.ProcessPoolExecutor(
            args.workers, mp_context=multiprocessing.get_context("spawn")
        ) as pool:
            futures = [pool.submit(run_seed, seed, args) for seed in seeds]
            for future in tqdm(
                concurrent.futures.as_completed(futures), total=len(futures), desc=desc, unit="seed"
            ):
                seed, r, cpu = future.result()
                results.append((seed, r))
                cpu_times.append(cpu)
        results.sort(key=lambda item: item[0])
    # The runs' CPU time: on a shared machine, what unshared cores would have taken.
    return results, time.perf_counter() - start, sum(cpu_times)


def title_of(args) -> str:
    title = f"stowing, tree {args.tree}"
    if args.perception == "full":
        title += ", full perception (fig. 6-1)"
    if args.disturbance:
        title += ", can knocked out during Place's transit"
    if args.replan:
        title += ", replanning"
    return title


def run_rows(args, results) -> tuple[list[str], list[dict]]:
    """The per-seed table (Markdown lines) and the same runs as data."""
    columns = [
        "seed",
        "can (x, y), yaw",
        "success",
        "task time (s)",
        "simulated (s)",
        "wall (s)",
        "RTF",
    ]
    if args.disturbance:
        columns += ["knocked out", "replans"]
    if args.perception == "full":
        columns += ["can at first look: position (mm)", "ADD-S (mm)", "looks"]
    columns.append("message")
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    runs = []
    for seed, r in results:
        row = [
            str(seed),
            can_pose(seed),
            "yes" if r.success else "**no**",
            f"{r.time:.2f}" if r.success else "-",
            f"{r.simulated_time:.2f}",
            f"{r.wall_time:.1f}",
            f"{r.simulated_time / r.wall_time:.2f}",
        ]
        run = {
            "seed": seed,
            "can": can_pose(seed),
            "success": r.success,
            "time": r.time,
            "simulated_time": r.simulated_time,
            "wall_time": r.wall_time,
            "message": r.message,
            "planning_time": r.planning_time,
        }
        if args.disturbance:
            row += ["yes" if r.disturbed else "no", str(r.replans)]
            run.update(disturbed=r.disturbed, replans=r.replans)
        if args.perception == "full":
            e = r.first_pose_error
            row += (
                [f"{1000 * e['translation_m']:.1f}", f"{1000 * e['add_m']:.1f}"]
                if e
                else ["not found", "-"]
            ) + [str(r.perception_updates)]
            run.update(first_pose_error=e, perception_updates=r.perception_updates)
        row.append("" if r.success else r.message.replace("|", "/"))
        lines.append("| " + " | ".join(row) + " |")
        runs.append(run)
    return lines, runs


def summary_lines(args, results, total_wall: float, total_cpu: float) -> tuple[list, dict]:
    """The summary (Markdown lines) and its numbers."""
    ok = [r for _, r in results if r.success]
    simulated = sum(r.simulated_time for _, r in results)
    sim_wall = sum(r.wall_time for _, r in results)
    first, last = args.first_seed, args.first_seed + args.seeds - 1
    aim = 90 if args.perception == "full" else 95
    lines = [
        f"**Summary** ({args.seeds} seeds {first}..{last})",
        "",
        f"- success: {len(ok)}/{len(results)} = {100 * len(ok) / len(results):.0f} % "
        f"(aim >= {aim} %)",
    ]
    numbers = {
        "successes": len(ok),
        "runs": len(results),
        "aim_success_percent": aim,
        "simulated_s": simulated,
        "simulations_wall_s": sim_wall,
        "total_wall_s": total_wall,
        "total_cpu_s": total_cpu,
    }
    if ok:
        times = np.array([r.time for r in ok])
        lines.append(
            f"- task time (successes): mean {times.mean():.2f} s, min "
            f"{times.min():.2f} s, max {times.max():.2f} s"
        )
        numbers["task_time_s"] = {"mean": times.mean(), "min": times.min(), "max": times.max()}
    if args.disturbance:
        lines.append(
            f"- knocked out in {sum(r.disturbed for _, r in results)} runs; replans: "
            f"{sum(r.replans for _, r in results)}"
        )
    lines += [
        f"- simulated {simulated:.1f} s in {sim_wall:.1f} s wall (the simulations), "
        f"{total_wall:.1f} s wall in all (with building the diagrams)",
        f"- overall realtime factor: {simulated / sim_wall:.2f} (simulations), "
        f"{simulated / total_wall:.2f} (in all, {args.workers} worker"
        f"{'s' if args.workers > 1 else ''}) (aim >= 1); on the runs' CPU time "
        f"({total_cpu:.1f} s) {simulated / total_cpu:.2f}",
    ]
    return lines, numbers


def planning_lines(results, sim_wall: float) -> tuple[list[str], dict]:
    """The actions' planning wall time per behaviour (Markdown lines) and its numbers."""
    planning = {}
    for _, r in results:
        for name, seconds in r.planning_time.items():
            planning.setdefault(name, []).append(seconds)
    if not planning:
        return [], {}
    lines = [
        "",
        "Planning wall time per behaviour (s, summed over each run's planning steps):",
        "",
        "| behaviour | total | mean per run | max per run |",
        "|---|---|---|---|",
    ]
    numbers = {}
    for name, values in sorted(planning.items()):
        v = np.array(values)
        lines.append(f"| {name} | {v.sum():.1f} | {v.mean():.2f} | {v.max():.2f} |")
        numbers[name] = {"total": v.sum(), "mean": v.mean(), "max": v.max()}
    all_planning = sum(sum(v) for v in planning.values())
    lines += [
        "",
        f"Planning is {100 * all_planning / sim_wall:.0f} % of the simulations' wall "
        "time (the simulation waits while a behaviour plans).",
    ]
    return lines, numbers


def main(argv=None):
    args = parse_args(argv)
    provenance = collect()
    results, total_wall, total_cpu = run_seeds(args)
    title = title_of(args)
    table, runs = run_rows(args, results)
    summary, numbers = summary_lines(args, results, total_wall, total_cpu)
    planning, planning_numbers = planning_lines(results, numbers["simulations_wall_s"])
    body = [f"### {title}: {args.seeds} seeds", "", *table, "", *summary, *planning]
    print("\n" + "\n".join(body))
    if args.out is not None:
        options = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        paths = write_results(
            args.out,
            "Stowing benchmark",
            body,
            {
                "options": options,
                "summary": numbers,
                "planning_time_s": planning_numbers,
                "runs": runs,
            },
            provenance,
        )
        print("\nwrote " + ", ".join(str(p) for p in paths.values()))


if __name__ == "__main__":
    main()
