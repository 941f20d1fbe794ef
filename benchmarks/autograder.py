"""How much does grading cost? Measured in one run, as ratios, because this machine is shared.

Prints:
- per exercise, a grade's footprint: the peak resident memory of the whole process tree and
  the CPU time, against Gradescope's defaults (768 MB; half a CPU) and the exercise's limit;
- per exercise, the time to grade its solution notebook (`grade_notebook`: sandbox, kernel,
  notebook, probe, comparison) against the time to merely execute the same notebook with
  nbclient in a kernel (same environment), each the median of `--repeat` runs, interleaved;
- a batch of 20 submissions (the two solution notebooks, ten copies each) graded with 1 and
  with 2 workers, alternately `--batch-repeat` times, and the speed-up of the medians.

Aims: grading overhead <= 1.5x the bare execution; 2 workers >= 1.7x faster than 1.

    .venv/bin/python benchmarks/autograder.py [--repeat 3] [--batch 20] [--batch-repeat 2]
        [--small] [--footprint-only] [--variant ID] [--out DIR]

`--small` makes the batch's submissions the solutions' System cells alone (a quicker run).
`--out DIR` also writes what it prints to DIR/results.md and DIR/results.json, with the
command, commit, machine and date. Run as root for the isolation graders use (the script says
which level it measured).
"""

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MANIPULATION_SHORT", "1")
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.modules.setdefault("rfc3987_syntax", None)  # see autograder/runner.py

from autograder import sandbox  # noqa: E402
from autograder.batch import run_batch  # noqa: E402
from autograder.exercises import all_exercises  # noqa: E402
from autograder.grade import grade_notebook  # noqa: E402
from autograder.paths import SOLUTIONS  # noqa: E402
from autograder.testing import small_solution  # noqa: E402
from manipulation.tasks.provenance import collect, write_results  # noqa: E402


def execute(path: Path) -> float:
    """Seconds to execute the notebook with nbclient, kernel start and shutdown included."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    t = time.monotonic()
    NotebookClient(
        nb,
        timeout=600,
        kernel_name="python3",
        allow_errors=True,
        resources={"metadata": {"path": str(path.parent)}},
    ).execute()
    return time.monotonic() - t


def grade(path: Path, name: str, student: str | None = None):
    """Seconds to grade the solution notebook, and its score (full marks on the common scenes;
    on a student's variant the solution can lose a little where the scene is harder)."""
    t = time.monotonic()
    result = grade_notebook(path, exercise=name, student=student)
    seconds = time.monotonic() - t
    assert result.score == result.max_score or student is not None, result.report()
    assert result.score >= 0.9 * result.max_score, result.report()
    return seconds, result.score


SPIN = "x = 0\nfor i in range(24_000_000):\n    x += i"  # about 2 s of one core


def machine_speedup(jobs: int = 4) -> float:
    """What this machine gives two processes right now: the time of `jobs` CPU-bound jobs one
    at a time over the time of the same jobs two at a time (2.0 on two idle cores; less when
    other work shares them). Each job is a process in a session of its own, as each sandbox is
    (Linux's autogroup scheduling shares the CPU between sessions, not processes)."""
    import subprocess

    times = []
    for workers in (1, 2):
        t = time.monotonic()
        for first in range(0, jobs, workers):
            procs = [
                subprocess.Popen([sys.executable, "-S", "-c", SPIN], start_new_session=True)
                for _ in range(min(workers, jobs - first))
            ]
            for proc in procs:
                proc.wait()
        times.append(time.monotonic() - t)
    return times[0] / times[1]


class Report:
    """What the benchmark prints, kept as Markdown lines and numbers for `--out`."""

    def __init__(self):
        self.lines: list[str] = []
        self.numbers: dict = {}

    def say(self, text: str = "") -> None:
        print(text)
        self.lines.append(text)


def grading_overhead(args, report: Report) -> None:
    """Per exercise, the median time to grade its solution and to execute it, interleaved."""
    report.say(
        f"\nGrading a solution notebook vs executing it (median of {args.repeat}, interleaved):"
    )
    report.say(f"  {'exercise':40s} {'execute':>8s} {'grade':>8s} {'ratio':>6s}")
    ratios, per_exercise = [], {}
    for name, exercise in all_exercises().items():
        path = SOLUTIONS / exercise.notebook
        execute(path)  # warm the file cache once
        bare, graded = [], []
        for _ in range(args.repeat):
            bare.append(execute(path))
            graded.append(grade(path, name)[0])
        b, g = statistics.median(bare), statistics.median(graded)
        ratios.append(g / b)
        per_exercise[name] = {"execute_s": b, "grade_s": g, "ratio": g / b}
        report.say(f"  {name:40s} {b:7.1f}s {g:7.1f}s {g / b:5.2f}x")
    report.say(f"  overhead: {max(ratios):.2f}x at most (aim <= 1.5x)")
    report.numbers["grading"] = {
        "exercises": per_exercise,
        "max_overhead": max(ratios),
        "aim_max_overhead": 1.5,
    }


GRADESCOPE_MEMORY = 768 << 20  # bytes: Gradescope's default memory for an autograder
GRADESCOPE_CPU = 0.5  # Gradescope's default share of a virtual CPU per autograder


def _tree_rss() -> int:
    """The resident memory (bytes) of this process and all its descendants: what a container
    holding the grader counts against its memory limit."""
    import psutil

    me = psutil.Process()
    total = 0
    for p in [me, *me.children(recursive=True)]:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total


def footprint(report: Report, student: str | None = None) -> None:
    """Per exercise, grading its solution once: the peak resident memory of the whole process
    tree (sampled every 50 ms), the CPU time it used, and what that means on Gradescope's
    defaults (768 MB; half a CPU, where the same CPU time takes twice the wall time). With
    `student`, on that student's variant, its references computed afresh (as in a new
    Gradescope container): the grader's own render or simulation of the scenes counts."""
    import resource
    import threading

    from autograder.grade import STARTUP_SLACK

    on = f", on student {student!r}'s variant" if student else ""
    report.say(f"\nA grade's footprint (each solution graded once{on}):")
    report.say(
        f"  {'exercise':40s} {'peak RSS':>9s} {'CPU':>7s} {'wall':>7s} {'at 1/2 CPU':>10s} "
        f"{'limit':>6s}  on Gradescope's defaults"
    )
    rows = {}
    for name, exercise in all_exercises().items():
        peak, stop = [0], threading.Event()

        def sample(peak=peak, stop=stop):
            while not stop.is_set():
                peak[0] = max(peak[0], _tree_rss())
                stop.wait(0.05)

        if student is not None:
            exercise.with_variant(student).variant_file().unlink(missing_ok=True)
        sampler = threading.Thread(target=sample, daemon=True)
        before = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        sampler.start()
        wall, score = grade(SOLUTIONS / exercise.notebook, name, student)
        stop.set()
        sampler.join()
        after = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
        cpu = sum(a.ru_utime + a.ru_stime - b.ru_utime - b.ru_stime for a, b in zip(after, before))
        limit = exercise.notebook_timeout + 3 * exercise.probe_timeout + STARTUP_SLACK
        half = max(wall, cpu / GRADESCOPE_CPU)
        verdict = []
        if peak[0] > GRADESCOPE_MEMORY:
            verdict.append(f"memory: raise to {-(-peak[0] // (512 << 20)) * 0.5:g} GB")
        if half > limit:
            verdict.append("CPU: raise to 1 CPU")
        verdict = "; ".join(verdict) or "fits"
        rows[name] = {
            "peak_rss_mb": round(peak[0] / 2**20),
            "cpu_s": round(cpu, 1),
            "wall_s": round(wall, 1),
            "half_cpu_wall_s": round(half, 1),
            "limit_s": limit,
            "verdict": verdict,
            "score": score,
            "max_score": exercise.max_score,
        }
        scored = (
            "" if score == exercise.max_score else f" (scored {score:g}/{exercise.max_score:g})"
        )
        report.say(
            f"  {name:40s} {peak[0] / 2**20:7.0f}MB {cpu:6.1f}s {wall:6.1f}s {half:9.1f}s "
            f"{limit:5.0f}s  {verdict}{scored}"
        )
    report.numbers["footprint" if student is None else "footprint_variant"] = {
        "student": student,
        "exercises": rows,
        "gradescope_default_memory_mb": GRADESCOPE_MEMORY >> 20,
        "gradescope_default_cpu": GRADESCOPE_CPU,
    }


def make_submissions(subs: Path, count: int, small: bool) -> None:
    """`count` submissions in `subs`, the exercises' solutions in turn (or their System cells)."""
    names = list(all_exercises().values())
    for i in range(count):
        exercise = names[i % len(names)]
        target = subs / f"student{i:02d}" / Path(exercise.notebook).name
        target.parent.mkdir(parents=True)
        if small:
            small_solution(target, exercise.name)
        else:
            shutil.copy(SOLUTIONS / exercise.notebook, target)


def batch_speedup(args, report: Report) -> None:
    """A batch graded with 1 and 2 workers in turn, and the machine's own speed-up between."""
    with tempfile.TemporaryDirectory(prefix="autograder-bench-") as tmp:
        subs = Path(tmp) / "submissions"
        make_submissions(subs, args.batch, args.small)
        kind = "System cells only" if args.small else "full solution notebooks"
        report.say(f"\nA batch of {args.batch} submissions ({kind}):")
        times = {1: [], 2: []}
        calibration = []
        for run in range(args.batch_repeat):  # interleaved: 1, 2, 1, 2, ...
            for workers in (1, 2):
                out = Path(tmp) / f"grades_{workers}_{run}.csv"
                t = time.monotonic()
                rows = run_batch(subs, out, workers=workers, progress=False)
                times[workers].append(time.monotonic() - t)
                assert all(float(r["score"]) == float(r["max_score"]) for r in rows), rows
                report.say(
                    f"  {workers} worker{'s' if workers > 1 else ' '}: "
                    f"{times[workers][-1]:6.1f} s ({times[workers][-1] / args.batch:.1f} "
                    f"s per submission; load average {os.getloadavg()[0]:.1f})"
                )
            calibration.append(machine_speedup())
        t1, t2 = statistics.median(times[1]), statistics.median(times[2])
        possible = statistics.median(calibration)
        report.say(
            f"  speed-up with 2 workers: {t1 / t2:.2f}x, medians {t1:.0f} s and "
            f"{t2:.0f} s (aim >= 1.7x)"
        )
        report.say(
            f"  the machine's own speed-up for two CPU-bound processes, measured "
            f"between the batches: {possible:.2f}x, so the batch reaches "
            f"{t1 / t2 / possible:.0%} of what two workers can get here"
        )
    report.numbers["batch"] = {
        "submissions": args.batch,
        "kind": kind,
        "wall_s": times,
        "speedup_2_over_1": t1 / t2,
        "aim_speedup": 1.7,
        "machine_speedup": possible,
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--batch", type=int, default=20)
    p.add_argument("--batch-repeat", type=int, default=2)
    p.add_argument("--small", action="store_true")
    p.add_argument(
        "--footprint-only",
        action="store_true",
        help="only each grade's memory and CPU time (against Gradescope's defaults)",
    )
    p.add_argument(
        "--variant",
        metavar="ID",
        help="also measure each grade's footprint on student ID's variant of the scenes",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="also write results.md and results.json (with their provenance) to DIR",
    )
    args = p.parse_args(argv)
    provenance = collect()
    report = Report()
    level, _ = sandbox.detect()
    report.say(
        f"isolation: {level}; {os.cpu_count()} cores; load average "
        f"{os.getloadavg()[0]:.1f} at the start"
    )
    report.numbers["isolation"] = str(level)
    footprint(report)
    if args.variant:
        footprint(report, args.variant)
    if not args.footprint_only:
        grading_overhead(args, report)
        batch_speedup(args, report)
    report.say(f"\nload average {os.getloadavg()[0]:.1f} at the end")
    if args.out is not None:
        body = ["```", *"\n".join(report.lines).strip("\n").splitlines(), "```"]
        paths = write_results(args.out, "Autograder benchmark", body, report.numbers, provenance)
        print("wrote " + ", ".join(str(path) for path in paths.values()))


if __name__ == "__main__":
    main()
