"""How reliable and how fast is the stowing task? Measured in one run over seeded can positions.

The stowing task (thesis fig. 5-1: the soup can from the table onto the cabinet's bottom shelf)
on the ground-truth planning diagram (fig. 6-3), once per seed: `run_stowing(seed=s)` draws the
can upright at a random spot of the table (SOUP_RANDOM_REGION, any yaw). `--tree` picks the tree
(the hand-designed reactive one, PA-BT's, or pyperplan's feed-forward plan), `--disturbance`
knocks the can out of the gripper during Place's transit (`--replan` lets a failed feed-forward
plan be replanned). `--perception full` runs the stowing task on the full stack instead (thesis
fig. 6-1: the cameras, the pose estimator and refinement in the loop, the reactive tree;
`manipulation.integration.run_stowing_with_perception`) and adds the can's pose error at the
first look. `--workers N` runs the seeds in N processes (each run is independent).

Prints a Markdown table, one row per seed (success, simulated task time, wall time, realtime
factor), and a summary: success rate, task time, total wall time, the overall realtime factor
(simulated / wall), and the actions' planning wall time.

Aim: success >= 95 %, and the whole run at a realtime factor >= 1; with perception (issue 5),
success >= 90 %.

    .venv/bin/python benchmarks/planning.py [--seeds 20] [--tree reactive|pa_bt|feed_forward]
        [--disturbance] [--replan] [--max-time 40] [--perception ground_truth|full]
        [--workers N]
"""

import argparse
import concurrent.futures
import logging
import multiprocessing
import time

import numpy as np
from tqdm import tqdm

from manipulation.planning.stowing import SOUP, TREES
from manipulation.tasks.stowing import KnockOut, run_stowing, stowing_scenario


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
        from manipulation.tasks import run_stowing_with_perception
        r = run_stowing_with_perception(seed=seed, max_time=args.max_time)
    else:
        r = run_stowing(seed=seed, max_time=args.max_time, tree=args.tree,
                        disturbance=KnockOut() if args.disturbance else None,
                        replan=args.replan)
    r.final_pose = None   # a RigidTransform: not needed here, and it need not cross processes
    return seed, r, time.process_time() - cpu


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=20, help="how many seeds (0, 1, ...)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--tree", choices=list(TREES), default="reactive")
    parser.add_argument("--disturbance", action="store_true",
                        help="knock the can out of the gripper during Place's transit")
    parser.add_argument("--replan", action="store_true",
                        help="replan a failed feed-forward plan from the world's state")
    parser.add_argument("--max-time", type=float, default=40.0, help="simulated s per seed")
    parser.add_argument("--perception", choices=["ground_truth", "full"], default="ground_truth",
                        help="object poses from the simulator, or from the full perception stack "
                             "(reactive tree only)")
    parser.add_argument("--workers", type=int, default=1, help="processes to run seeds in")
    parser.add_argument("--verbose", action="store_true", help="show the behaviours' log")
    args = parser.parse_args()
    if args.seeds < 1:
        parser.error("--seeds must be at least 1")
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.perception == "full" and (args.tree != "reactive" or args.disturbance or args.replan):
        parser.error("--perception full runs the reactive tree undisturbed: drop --tree, "
                     "--disturbance and --replan")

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
                args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(run_seed, seed, args) for seed in seeds]
            for future in tqdm(concurrent.futures.as_completed(futures), total=len(futures),
                               desc=desc, unit="seed"):
                seed, r, cpu = future.result()
                results.append((seed, r))
                cpu_times.append(cpu)
        results.sort(key=lambda item: item[0])
    total_wall = time.perf_counter() - start
    # The runs' CPU time: on a shared machine, what unshared cores would have taken.
    total_cpu = sum(cpu_times)

    title = f"stowing, tree {args.tree}"
    if args.perception == "full":
        title += ", full perception (fig. 6-1)"
    if args.disturbance:
        title += ", can knocked out during Place's transit"
    if args.replan:
        title += ", replanning"
    print(f"\n### {title}: {args.seeds} seeds\n")
    columns = ["seed", "can (x, y), yaw", "success", "task time (s)", "simulated (s)",
               "wall (s)", "RTF"]
    if args.disturbance:
        columns += ["knocked out", "replans"]
    if args.perception == "full":
        columns += ["can at first look: position (mm)", "ADD-S (mm)", "looks"]
    columns.append("message")
    print("| " + " | ".join(columns) + " |")
    print("|" + "|".join("---" for _ in columns) + "|")
    for seed, r in results:
        row = [str(seed), can_pose(seed), "yes" if r.success else "**no**",
               f"{r.time:.2f}" if r.success else "-", f"{r.simulated_time:.2f}",
               f"{r.wall_time:.1f}", f"{r.simulated_time / r.wall_time:.2f}"]
        if args.disturbance:
            row += ["yes" if r.disturbed else "no", str(r.replans)]
        if args.perception == "full":
            e = r.first_pose_error
            row += ([f"{1000 * e['translation_m']:.1f}", f"{1000 * e['add_m']:.1f}"] if e
                    else ["not found", "-"]) + [str(r.perception_updates)]
        row.append("" if r.success else r.message.replace("|", "/"))
        print("| " + " | ".join(row) + " |")

    ok = [r for _, r in results if r.success]
    simulated = sum(r.simulated_time for _, r in results)
    sim_wall = sum(r.wall_time for _, r in results)
    print(f"\n**Summary** ({args.seeds} seeds {seeds.start}..{seeds.stop - 1})\n")
    aim = 90 if args.perception == "full" else 95
    print(f"- success: {len(ok)}/{len(results)} = {100 * len(ok) / len(results):.0f} % "
          f"(aim >= {aim} %)")
    if ok:
        times = np.array([r.time for r in ok])
        print(f"- task time (successes): mean {times.mean():.2f} s, min {times.min():.2f} s, "
              f"max {times.max():.2f} s")
    if args.disturbance:
        print(f"- knocked out in {sum(r.disturbed for _, r in results)} runs; replans: "
              f"{sum(r.replans for _, r in results)}")
    print(f"- simulated {simulated:.1f} s in {sim_wall:.1f} s wall (the simulations), "
          f"{total_wall:.1f} s wall in all (with building the diagrams)")
    print(f"- overall realtime factor: {simulated / sim_wall:.2f} (simulations), "
          f"{simulated / total_wall:.2f} (in all, {args.workers} worker"
          f"{'s' if args.workers > 1 else ''}) (aim >= 1); on the runs' CPU time "
          f"({total_cpu:.1f} s) {simulated / total_cpu:.2f}")
    planning = {}
    for _, r in results:
        for name, seconds in r.planning_time.items():
            planning.setdefault(name, []).append(seconds)
    if planning:
        print("\nPlanning wall time per behaviour (s, summed over each run's planning steps):\n")
        print("| behaviour | total | mean per run | max per run |")
        print("|---|---|---|---|")
        for name, values in sorted(planning.items()):
            v = np.array(values)
            print(f"| {name} | {v.sum():.1f} | {v.mean():.2f} | {v.max():.2f} |")
        all_planning = sum(sum(v) for v in planning.values())
        print(f"\nPlanning is {100 * all_planning / sim_wall:.0f} % of the simulations' wall "
              "time (the simulation waits while a behaviour plans).")


if __name__ == "__main__":
    main()
