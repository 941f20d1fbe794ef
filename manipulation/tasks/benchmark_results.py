"""The clutter-clearing benchmark's results: the summary of a sweep's records, the files it
writes to --out (results.csv, results.md, results.json, cleared.png), and the readers of an
earlier sweep's results.json or runs.jsonl, whose runs `--include` puts beside a sweep's own.

`manipulation.tasks.benchmark` runs the sweeps; it re-exports `summary`, `markdown`, `plot`,
`write_results`, `load_runs`, `merge_runs`, `RUNS_FILE` and `BenchmarkError`.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from manipulation.planning.failure_causes import PLANNING_FAILURES
from manipulation.tasks.clutter import FAILURE_CAUSES, PERCEPTIONS
from manipulation.tasks.provenance import markdown_lines


class BenchmarkError(ValueError):
    """A benchmark that cannot run as asked (the message says what to change)."""


def _mean(values):
    values = list(values)
    return sum(values) / len(values) if values else float("nan")


def pick_counts(record) -> dict:
    """A run's pick attempts (not the stirs): how many (`picks`), how many were executed (not
    one of planning.failure_causes.PLANNING_FAILURES), how many of them cleared their object
    (`cleared`: the tree's success; the run's `cleared` counts the objects in bin2 at the end)
    and how many of those were planned on an object's pose (`cleared_on_poses`; the others on
    the cloud)."""
    picks = [a for a in record.get("attempts") or [] if a.get("kind") != "stir"]
    cleared = [a for a in picks if a["outcome"] == "cleared"]
    return {
        "picks": len(picks),
        "executed": sum(a["outcome"] not in PLANNING_FAILURES for a in picks),
        "cleared": len(cleared),
        "cleared_on_poses": sum(_on(a) == "pose" for a in cleared),
    }


def _on(attempt: dict) -> str:
    """What an attempt was planned on (Attempt.on; records written before it was kept: a
    cloud grasp names itself so)."""
    if "on" in attempt:
        return attempt["on"]
    return "cloud" if "cloud grasp at" in (attempt.get("grasp") or "") else "pose"


def summary(records) -> dict:
    """Per perception: runs, errors, objects, cleared, mean cleared %, failures by cause (all
    failed attempts, and the objects left by their cause), the pick attempts (`pick_counts`,
    summed), mean task and wall time, mean pose errors."""
    out = {}
    for p in dict.fromkeys(r["perception"] for r in records):
        mine = [r for r in records if r["perception"] == p]
        ok = [r for r in mine if not r.get("error")]
        failures, uncleared = {}, {}
        for r in ok:
            for cause, n in r["failures"].items():
                failures[cause] = failures.get(cause, 0) + n
            for cause in r["uncleared"].values():
                uncleared[cause] = uncleared.get(cause, 0) + 1
        out[p] = {
            "runs": len(mine),
            "errors": len(mine) - len(ok),
            "objects": sum(r["num_objects"] for r in ok),
            "cleared": sum(r["cleared"] for r in ok),
            "mean_cleared_percent": 100 * _mean(r["cleared_fraction"] for r in ok),
            "finished": sum(bool(r["finished"]) for r in ok),
            "stirs": sum(_stirs(r) for r in ok),
            "picks": {
                k: sum(pick_counts(r)[k] for r in ok)
                for k in ("picks", "executed", "cleared", "cleared_on_poses")
            },
            "failed_attempts": _ordered(failures),
            "uncleared": _ordered(uncleared),
            "mean_task_time": _mean(r["task_time"] for r in ok),
            "mean_wall_time": _mean(r["wall_time"] for r in mine),
            "mean_translation_error_mm": _mean(
                r["mean_translation_error_mm"] for r in ok if "mean_translation_error_mm" in r
            ),
            "mean_rotation_error_deg": _mean(
                r["mean_rotation_error_deg"] for r in ok if "mean_rotation_error_deg" in r
            ),
        }
    return out


def _stirs(record) -> int:
    """The stirs of the pile in a run (cloud clearing): attempts of kind "stir"."""
    return sum(a.get("kind") == "stir" for a in record.get("attempts") or [])


def _ordered(counts: dict) -> dict:
    return {
        c: counts[c]
        for c in FAILURE_CAUSES + tuple(sorted(set(counts) - set(FAILURE_CAUSES)))
        if c in counts
    }


def _causes(counts: dict) -> str:
    return ", ".join(f"{c} {n}" for c, n in _ordered(counts).items()) or "-"


def _share(part: int, whole: int) -> str:
    return f"{100 * part / whole:.0f} % ({part}/{whole})" if whole else "-"


def _fmt(x, digits=1):
    return "-" if x is None or x != x else f"{x:.{digits}f}"


def write_csv(records, path: Path):
    causes = [c for c in FAILURE_CAUSES if any(c in (r.get("failures") or {}) for r in records)]
    fields = (
        [
            "seed",
            "perception",
            "num_objects",
            "cleared",
            "cleared_fraction",
            "finished",
            "task_time",
            "wall_time",
            "attempts",
            "stirs",
        ]
        + [f"failed_{c}" for c in causes]
        + ["uncleared", "mean_translation_error_mm", "mean_rotation_error_deg", "error"]
    )
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for r in records:
            row = {k: r.get(k) for k in fields}
            row["stirs"] = _stirs(r)
            row["attempts"] = len(r.get("attempts") or []) - row["stirs"]
            for c in causes:
                row[f"failed_{c}"] = (r.get("failures") or {}).get(c, 0)
            row["uncleared"] = "; ".join(f"{o}: {c}" for o, c in (r.get("uncleared") or {}).items())
            for k in (
                "cleared_fraction",
                "task_time",
                "wall_time",
                "mean_translation_error_mm",
                "mean_rotation_error_deg",
            ):
                if isinstance(row.get(k), float):
                    row[k] = f"{row[k]:.6g}"
            writer.writerow(row)


def markdown(records, sweep_info: dict, provenance: dict | None = None) -> str:
    """The per-run table, the summary, and (with two variants or more) the side-by-side
    table, under the sweep's `provenance` (`provenance.collect`: command, commit, machine,
    date) and `sweep_info`."""
    s = summary(records)
    lines = ["# Clutter clearing benchmark", ""]
    if provenance is not None:
        lines += markdown_lines(provenance)
    lines += [
        f"- {k}: {v}" for k, v in sweep_info.items() if provenance is None or k != "command"
    ] + [""]
    lines += _summary_lines(s)
    lines += _side_by_side_lines(records, s)
    lines += _run_lines(records)
    return "\n".join(lines) + "\n"


def _summary_lines(s: dict) -> list[str]:
    """The summary table's lines: a row per perception variant of `s` (`summary`)."""
    lines = [
        "## Summary",
        "",
        "| perception | runs | cleared | mean cleared % | finished | failed attempts by "
        "cause | objects left, by cause | stirs | picks that cleared | executed grasps that "
        "cleared | clears on poses | mean task time (s) | mean wall time (s) | pose error "
        "(mm / deg) |",
        "| --- | ---: | ---: | ---: | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: |",
    ]
    for p, v in s.items():
        pose = (
            "-"
            if v["mean_translation_error_mm"] != v["mean_translation_error_mm"]
            else f"{v['mean_translation_error_mm']:.1f} / {v['mean_rotation_error_deg']:.1f}"
        )
        errors = f" ({v['errors']} errors)" if v["errors"] else ""
        lines.append(
            f"| {p} | {v['runs']}{errors} | {v['cleared']}/{v['objects']} | "
            f"{_fmt(v['mean_cleared_percent'])} | {v['finished']} | "
            f"{_causes(v['failed_attempts'])} | {_causes(v['uncleared'])} | "
            f"{v['stirs']} | {_share(v['picks']['cleared'], v['picks']['picks'])} | "
            f"{_share(v['picks']['cleared'], v['picks']['executed'])} | "
            f"{_share(v['picks']['cleared_on_poses'], v['picks']['cleared'])} | "
            f"{_fmt(v['mean_task_time'])} | "
            f"{_fmt(v['mean_wall_time'])} | {pose} |"
        )
    return lines


def _side_by_side_lines(records, s: dict) -> list[str]:
    """The side-by-side table's lines (a row per seed), or none with fewer than two variants."""
    lines = []
    variants = [p for p in PERCEPTIONS if p in s]
    if len(variants) > 1:
        names = {"ground_truth": "ground truth", "full": "full perception", "cloud": "cloud grasps"}
        title = " and ".join(names[p] for p in variants)
        lines += [
            "",
            f"## {title[0].upper() + title[1:]}, side by side",
            "",
            "| seed | "
            + " | ".join(f"{names[p]} cleared" for p in variants)
            + (" | full: pose error (mm / deg) |" if "full" in variants else " |"),
            "| ---: | "
            + " | ".join("---:" for _ in variants)
            + (" | ---: |" if "full" in variants else " |"),
        ]
        by = {(r["seed"], r["perception"]): r for r in records}
        for seed in dict.fromkeys(r["seed"] for r in records):
            cells = []
            for p in variants:
                r = by.get((seed, p))
                cells.append(
                    "-"
                    if r is None
                    else "error"
                    if r.get("error")
                    else f"{r['cleared']}/{r['num_objects']}"
                )
            if "full" in variants:
                r = by.get((seed, "full"))
                cells.append(
                    "-"
                    if r is None or "mean_translation_error_mm" not in r
                    else f"{r['mean_translation_error_mm']:.1f} / "
                    f"{r['mean_rotation_error_deg']:.1f}"
                )
            lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    return lines


def _run_lines(records) -> list[str]:
    """The per-run table's lines: a row per record, an error in place of the numbers."""
    lines = [
        "",
        "## Runs",
        "",
        "| seed | perception | cleared | task time (s) | finished | failed attempts by "
        "cause | objects left (cause) | pose error (mm / deg) | wall time (s) |",
        "| ---: | --- | ---: | ---: | ---: | --- | --- | ---: | ---: |",
    ]
    for r in records:
        if r.get("error"):
            lines.append(
                f"| {r['seed']} | {r['perception']} | error: {r['error']} | | | | | "
                f"| {_fmt(r.get('wall_time'))} |"
            )
            continue
        left = ", ".join(f"{o} ({c})" for o, c in r["uncleared"].items()) or "-"
        pose = (
            "-"
            if "mean_translation_error_mm" not in r
            else f"{r['mean_translation_error_mm']:.1f} / {r['mean_rotation_error_deg']:.1f}"
        )
        lines.append(
            f"| {r['seed']} | {r['perception']} | {r['cleared']}/{r['num_objects']} | "
            f"{r['task_time']:.1f} | {'yes' if r['finished'] else 'no'} | "
            f"{_causes(r['failures'])} | {left} | {pose} | {r['wall_time']:.1f} |"
        )
    return lines


def plot(records, path: Path):
    """Cleared fraction per seed, one bar per perception variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    perceptions = list(dict.fromkeys(r["perception"] for r in records))
    seeds = list(dict.fromkeys(r["seed"] for r in records))
    by = {(r["seed"], r["perception"]): r for r in records}
    fig, ax = plt.subplots(figsize=(max(5.0, 0.45 * len(seeds) * len(perceptions) + 2), 3.6))
    width = 0.8 / len(perceptions)
    for i, p in enumerate(perceptions):
        xs = [k + (i - (len(perceptions) - 1) / 2) * width for k in range(len(seeds))]
        ys = [
            0.0
            if by.get((s, p)) is None or by[(s, p)].get("error")
            else by[(s, p)]["cleared_fraction"]
            for s in seeds
        ]
        mean = 100 * _mean(ys)
        ax.bar(xs, ys, width, label=f"{p.replace('_', ' ')} (mean {mean:.0f} %)")
    ax.axhline(0.8, color="gray", linestyle="--", linewidth=1, label="aim: 80 %")
    ax.set_xticks(range(len(seeds)), [str(s) for s in seeds])
    ax.set_xlabel("seed")
    ax.set_ylabel("fraction of objects cleared")
    ax.set_ylim(0, 1.05)
    ax.set_title("Clutter clearing: objects moved from bin1 to bin2")
    ax.legend(loc="lower right", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_results(
    records, out: Path, sweep_info: dict | None = None, provenance: dict | None = None
) -> dict[str, Path]:
    """Writes results.csv, results.md, results.json and cleared.png to `out`, with the
    sweep's `provenance` (`provenance.collect`) if given; returns their paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    info = dict(sweep_info or {})
    paths = {
        "csv": out / "results.csv",
        "markdown": out / "results.md",
        "json": out / "results.json",
        "plot": out / "cleared.png",
    }
    write_csv(records, paths["csv"])
    paths["markdown"].write_text(markdown(records, info, provenance))
    head = {} if provenance is None else {"provenance": provenance}
    paths["json"].write_text(
        json.dumps(
            {**head, "sweep": info, "summary": summary(records), "runs": records},
            indent=1,
            default=str,
        )
    )
    plot(records, paths["plot"])
    return paths


RUNS_FILE = "runs.jsonl"  # in --out: each run's record, appended as the run ends


def load_runs(path) -> tuple[Path, str, list[dict]]:
    """(path, its command, its runs) of an earlier sweep's results.json, or of the runs.jsonl
    of a sweep that may not have finished (a last line cut short by the stop is left out)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise BenchmarkError(f"--include {path}: cannot read it ({error.strerror})") from None
    if path.suffix == ".jsonl":
        lines = [line for line in text.splitlines() if line.strip()]
        runs = []
        for k, line in enumerate(lines):
            try:
                runs.append(json.loads(line))
            except ValueError as error:
                if k < len(lines) - 1:
                    raise BenchmarkError(
                        f"--include {path}: line {k + 1} is not JSON ({error})"
                    ) from None
        data = {"runs": runs, "sweep": {"command": f"the runs in {path.name}"}}
    else:
        try:
            data = json.loads(text)
        except ValueError as error:
            raise BenchmarkError(f"--include {path}: not JSON ({error})") from None
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list) or not all(
        isinstance(r, dict) and {"seed", "perception"} <= set(r) for r in runs
    ):
        raise BenchmarkError(
            f"--include {path}: not a benchmark's results.json or "
            f"{RUNS_FILE} (it has no runs with a seed and a perception each)"
        )
    unknown = sorted({r["perception"] for r in runs} - set(PERCEPTIONS))
    if unknown:
        raise BenchmarkError(f"--include {path}: unknown perception variants {unknown}")
    return path, str(data.get("sweep", {}).get("command", "command unknown")), runs


def merge_runs(records, included) -> list[dict]:
    """`records` and the included sweeps' runs (load_runs) of the (seed, perception) pairs
    `records` does not have, in (perception, seed) order; each included run names its file."""
    have = {(r["seed"], r["perception"]) for r in records}
    out = list(records)
    for path, _, runs in included:
        for r in runs:
            if (r["seed"], r["perception"]) not in have:
                have.add((r["seed"], r["perception"]))
                out.append(dict(r, included_from=str(path)))
    return sorted(out, key=lambda r: (PERCEPTIONS.index(r["perception"]), r["seed"]))


__all__ = [
    "BenchmarkError",
    "RUNS_FILE",
    "load_runs",
    "markdown",
    "merge_runs",
    "pick_counts",
    "plot",
    "summary",
    "write_csv",
    "write_results",
]
