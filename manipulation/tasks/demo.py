"""The headless demo: the stowing task on the full stack (thesis fig. 6-1), recorded to files.

    .venv/bin/python -m manipulation.tasks.demo [--out output/demo] [--seed N] [--max-time S]

Runs `run_stowing_with_perception` (perception and planning in the loop: the DOPE estimator on
camera 0, PoseRefinement on the three cameras' merged cloud, the stowing tree of fig. 5-1) on
the cabinet scenario, showing its progress over simulated time, and writes to the output folder:

- `replay.html`: the MeshCat recording of the run, a standalone page (MeshCat's javascript and
  every scene message are inside it: open it in any browser, offline);
- `first_look_annotated.png`: the estimator's `annotated_image` at the first perception update
  (t = 0), each object it found drawn as its cuboid, and `first_look_rgb.png`, the camera's
  colour image it looked at;
- `summary.json` and `summary.md`: success, the simulated task time, wall time and realtime
  factor, the number of perception updates, and the pose error of every object at the first
  look (the estimator's and the refined pose, against the simulator's ground truth).

It needs no display and no browser (MeshCat's server starts, and nobody has to connect). The
exit code is 0 when the can ends on the shelf, 1 when the task fails (the files are written
either way), 2 for bad arguments.

What the demo records, it records by swapping modules (thesis 6.1.2): the estimator and the
refinement are the full stack's defaults, each wrapped in a small Diagram with a pass-through
`BundleTap` on its pose bundle. The taps change nothing the stack computes; they see each
perception update as it happens (the progress bar advances on them), and the estimator's tap
keeps the images and the ground truth of the first update.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from manipulation.integration.ground_truth import GroundTruthPoseBundle
from manipulation.integration.wiring import MakeStationPoseEstimator, MakeStationPoseRefinement

DEFAULT_OUT = Path("output") / "demo"
DEFAULT_MAX_TIME = 40.0  # s of simulated time; the default scene is done in about 16 s
FILES = (
    "replay.html",
    "first_look_annotated.png",
    "first_look_rgb.png",
    "summary.json",
    "summary.md",
)


class BundleTap(LeafSystem):
    """A pass-through of a pose bundle that records when it is evaluated.

    .. pydrake_system::

        name: BundleTap
        input_ports:
        - pose_bundle
        - <extra names>
        output_ports:
        - pose_bundle

    - `pose_bundle` (abstract, dict name -> RigidTransform): copied to the output unchanged.
    - `extras` (name -> model value): more abstract inputs, read only at the first evaluation
      and kept in `first[name]` (an image is copied to a numpy array).

    Every evaluation (in the full stack: every perception update, as the tracker samples the
    bundle) appends its time to `times` and calls `on_evaluate(t)`; the first also keeps
    `first`: {"time": t, "pose_bundle": the bundle, and each extra input}. Recording, not
    state: the simulation is the same with or without the tap.
    """

    def __init__(self, extras: dict | None = None, on_evaluate=None):
        super().__init__()
        self._bundle = self.DeclareAbstractInputPort("pose_bundle", AbstractValue.Make({}))
        self._extras = {
            name: self.DeclareAbstractInputPort(name, model)
            for name, model in (extras or {}).items()
        }
        self.DeclareAbstractOutputPort("pose_bundle", lambda: AbstractValue.Make({}), self._Calc)
        self._on_evaluate = on_evaluate
        self.times: list[float] = []
        self.first: dict | None = None

    def _Calc(self, context, output):
        bundle = dict(self._bundle.Eval(context))
        t = context.get_time()
        if self.first is None:
            first = {"time": t, "pose_bundle": dict(bundle)}
            for name, port in self._extras.items():
                value = port.Eval(context)
                first[name] = (
                    np.array(value.data, copy=True) if isinstance(value, ImageRgba8U) else value
                )
            self.first = first
        self.times.append(t)
        if self._on_evaluate is not None:
            self._on_evaluate(t)
        output.set_value(bundle)


class Recorder:
    """The two recording modules for BuildFullStackDiagram (`pose_estimator=recorder.estimator,
    refinement=recorder.refinement`): the default estimator and refinement, each in a Diagram
    with a BundleTap on its pose bundle. `on_update(t)` is called at every perception update,
    after the refinement."""

    def __init__(self, on_update=None):
        self.on_update = on_update
        self.estimate_tap: BundleTap | None = None
        self.refined_tap: BundleTap | None = None

    def estimator(self, station) -> Diagram:
        """The default DOPE estimator; its tap also keeps, at the first update, the annotated
        image, the camera's image and the true poses of every manipuland (the station's
        `body_poses`: the wrapper is for simulation only)."""
        builder = DiagramBuilder()
        dope = builder.AddSystem(MakeStationPoseEstimator(station))
        truth = builder.AddNamedSystem(
            "first_look_ground_truth",
            GroundTruthPoseBundle(station.plant(), list(station.manipuland_bodies())),
        )
        image = dope.GetOutputPort("annotated_image").Allocate()
        tap = builder.AddNamedSystem(
            "estimate_tap",
            BundleTap({"annotated_image": image, "rgb_image": image, "ground_truth": Value({})}),
        )
        builder.ExportInput(dope.GetInputPort("rgb_image"), "rgb_image")
        builder.ConnectInput("rgb_image", tap.GetInputPort("rgb_image"))
        builder.ExportInput(truth.GetInputPort("body_poses"), "body_poses")
        builder.Connect(dope.GetOutputPort("pose_bundle"), tap.GetInputPort("pose_bundle"))
        builder.Connect(dope.GetOutputPort("annotated_image"), tap.GetInputPort("annotated_image"))
        builder.Connect(truth.GetOutputPort("pose_bundle"), tap.GetInputPort("ground_truth"))
        builder.ExportOutput(tap.GetOutputPort("pose_bundle"), "pose_bundle")
        builder.ExportOutput(dope.GetOutputPort("annotated_image"), "annotated_image")
        diagram = builder.Build()
        diagram.set_name("recorded_pose_estimator")
        self.estimate_tap = tap
        return diagram

    def refinement(self, station) -> Diagram:
        """The default PoseRefinement, its refined bundle tapped (the progress callback)."""
        builder = DiagramBuilder()
        refinement = builder.AddSystem(MakeStationPoseRefinement(station))
        refinement.set_name("pose_refinement")
        tap = builder.AddNamedSystem("refined_tap", BundleTap(on_evaluate=self._updated))
        builder.ExportInput(refinement.GetInputPort("pose_bundle"), "pose_bundle")
        builder.ExportInput(refinement.GetInputPort("point_cloud"), "point_cloud")
        builder.Connect(
            refinement.GetOutputPort("refined_pose_bundle"), tap.GetInputPort("pose_bundle")
        )
        builder.ExportOutput(tap.GetOutputPort("pose_bundle"), "refined_pose_bundle")
        diagram = builder.Build()
        diagram.set_name("recorded_pose_refinement")
        self.refined_tap = tap
        return diagram

    def _updated(self, t):
        if self.on_update is not None:
            self.on_update(t)

    def first_look_errors(self) -> dict:
        """{object: {"estimate": pose_error or None, "refined": pose_error or None}} at the
        first update, for every manipuland (None: not found), against the ground truth."""
        from manipulation.integration.full_stack import pose_errors

        first = self.estimate_tap.first if self.estimate_tap is not None else None
        if first is None:
            return {}
        truth = first["ground_truth"]
        refined = (
            self.refined_tap.first["pose_bundle"]
            if (self.refined_tap is not None and self.refined_tap.first is not None)
            else {}
        )
        estimate_errors = pose_errors(first["pose_bundle"], truth)
        refined_errors = pose_errors(refined, truth)
        return {
            name: {"estimate": estimate_errors.get(name), "refined": refined_errors.get(name)}
            for name in truth
        }


class Progress:
    """Progress over simulated time: a tqdm bar on a terminal, else a line every few seconds
    of simulated time (logs stay readable)."""

    def __init__(self, max_time: float, stream=None, line_every: float = 4.0):
        self.stream = stream or sys.stderr
        self.max_time = max_time
        self.line_every = line_every
        self.updates = 0
        self.start = time.perf_counter()
        self._next_line = 0.0
        self._bar = None
        if getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self._bar = tqdm(
                total=max_time,
                unit="s",
                file=self.stream,
                desc="",
                bar_format="{n:4.1f}/{total:.0f} s simulated |{bar}| {desc}",
            )

    def __call__(self, t: float):
        self.updates += 1
        wall = time.perf_counter() - self.start
        if self._bar is not None:
            self._bar.n = min(t, self.max_time)
            self._bar.set_description_str(
                f"{self.updates} perception updates, {wall:.0f} s wall", refresh=True
            )
        elif t >= self._next_line - 1e-9:
            print(
                f"  t = {t:4.1f} s simulated: {self.updates} perception updates, "
                f"{wall:.0f} s wall since the start",
                file=self.stream,
                flush=True,
            )
            self._next_line = t + self.line_every

    def close(self, t: float):
        if self._bar is not None:
            self._bar.total = max(t, 1e-3)  # the task is over: a full bar
            self._bar.n = t
            self._bar.refresh()
            self._bar.close()


def _error_entry(error) -> dict | None:
    if error is None:
        return None
    return {
        "translation_mm": round(1000 * error["translation_m"], 2),
        "rotation_deg": round(error["rotation_deg"], 2),
        "add_s_mm": round(1000 * error["add_m"], 2),
    }


def _write_png(path: Path, rgba: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(rgba[..., :3])).save(path)


def summary_markdown(summary: dict) -> str:
    """summary.md: the run in a few lines and the first look's pose errors as a table."""
    lines = [
        f"# Stowing with perception (thesis fig. 6-1): "
        f"{'success' if summary['success'] else 'FAILED'}",
        "",
        f"- {summary['message']}",
        "- scene: cabinet, "
        + (
            "the shipped scene"
            if summary["seed"] is None
            else f"the can placed by seed {summary['seed']}"
        )
        + f"; max time {summary['max_time_s']:g} s",
        f"- simulated task time: {summary['task_time_s']:.2f} s (run until "
        f"{summary['simulated_time_s']:.2f} s)",
        f"- wall time: {summary['wall_time_s']:.1f} s of simulation "
        f"({summary['total_wall_time_s']:.1f} s in all, with building and writing); "
        f"realtime factor {summary['realtime_factor']:.2f}",
        f"- perception updates: {summary['perception_updates']} (every "
        f"{summary['perception_period_s']:g} s, {summary['perception_wall_time_s']:.1f} s "
        "of wall time)",
        f"- closest robot-table distance: {summary['min_table_distance_mm']:.1f} mm",
        "",
        f"## The first look (t = {summary['first_look']['time_s']:g} s), against the ground truth",
        "",
        "Translation and ADD-S in mm; axis: the tilt (degrees) of the object's y axis "
        "(the can's symmetry axis), as `pose_errors` measures it.",
        "",
        "| object | estimate: translation | axis | ADD-S | refined: translation | axis | ADD-S |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, errors in summary["first_look"]["objects"].items():
        cells = []
        for stage in ("estimate", "refined"):
            e = errors[stage]
            cells += (
                ["not found", "", ""]
                if e is None
                else [
                    f"{e['translation_mm']:.1f}",
                    f"{e['rotation_deg']:.1f}",
                    f"{e['add_s_mm']:.1f}",
                ]
            )
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "## Files", ""]
    lines += [
        f"- `{name}` ({size / 1e6:.2f} MB)" if size > 1e6 else f"- `{name}` ({size} bytes)"
        for name, size in summary["files"].items()
    ]
    return "\n".join(lines) + "\n"


def _arguments(argv):
    parser = argparse.ArgumentParser(
        prog="python -m manipulation.tasks.demo",
        description="Runs the stowing task on the full stack (perception and planning, thesis "
        "fig. 6-1) headless, and writes a MeshCat replay (HTML), the pose "
        "estimator's annotated camera image (PNG) and a summary (JSON, Markdown).",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"output folder (default: {DEFAULT_OUT}; created if missing)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="draw the soup can's spot on the table from this seed (a "
        "non-negative integer; default: the shipped scene)",
    )
    parser.add_argument(
        "--max-time",
        type=float,
        default=DEFAULT_MAX_TIME,
        help=f"give up after this much simulated time, s (default: {DEFAULT_MAX_TIME:g})",
    )
    args = parser.parse_args(argv)
    if args.seed is not None and args.seed < 0:
        parser.error(f"--seed must be a non-negative integer, got {args.seed}")
    if not (np.isfinite(args.max_time) and args.max_time > 0):
        parser.error(f"--max-time must be a positive number of seconds, got {args.max_time:g}")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} exists and is not a folder")
    return args


def _summary(result, recorder, first, seed, max_time, simulated, soup, perception_period):
    """summary.json's content, but for the files' sizes and the total wall time."""
    return {
        "task": f"stow {soup} on bottom_shelf (cabinet scenario)",
        "success": bool(result.success),
        "message": result.message,
        "on": result.on,
        "seed": seed,
        "max_time_s": max_time,
        "task_time_s": round(result.time, 3),
        "simulated_time_s": round(simulated, 3),
        "wall_time_s": round(result.wall_time, 2),
        "total_wall_time_s": None,
        "realtime_factor": round(simulated / result.wall_time, 3),
        "perception_updates": int(result.perception_updates),
        # run_stowing_with_perception's own measure of the can at the first update (refined):
        # the same as the tap's, which shows that the taps saw the run's first look.
        "first_pose_error": _error_entry(result.first_pose_error),
        "perception_period_s": perception_period,
        "perception_wall_time_s": round(result.perception_wall_time, 2),
        "min_table_distance_mm": round(1000 * result.min_table_distance, 2),
        "planning_wall_time_s": {k: round(v, 3) for k, v in result.planning_time.items()},
        "first_look": {
            "time_s": first["time"],
            "camera_image": list(first["annotated_image"].shape[1::-1]),  # width, height
            "found": sorted(first["pose_bundle"]),
            "objects": {
                name: {stage: _error_entry(e) for stage, e in errors.items()}
                for name, errors in recorder.first_look_errors().items()
            },
        },
        "files": {},
    }


def run_demo(
    out=DEFAULT_OUT,
    seed: int | None = None,
    max_time: float = DEFAULT_MAX_TIME,
    *,
    progress_stream=None,
) -> dict:
    """Runs the demo (module docstring), writes its files to `out` and returns the summary
    (summary.json's content). Progress goes to `progress_stream` (default: stderr)."""
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    from manipulation.integration.full_stack import PERCEPTION_PERIOD
    from manipulation.planning.behavior_tree import SUCCESS
    from manipulation.planning.stowing import SOUP
    from manipulation.tasks.stowing import SETTLE_TIME
    from manipulation.tasks.stowing_perception import run_stowing_with_perception
    from manipulation.visualization import StartMeshcat

    print("Stowing the soup can on the full stack (perception and planning in the loop).")
    meshcat = StartMeshcat()  # it records the run; nobody needs to connect
    meshcat.Delete()
    meshcat.DeleteRecording()
    progress = Progress(max_time, progress_stream)
    recorder = Recorder(on_update=progress)
    print(
        "Building the diagram (station, 3 cameras, DOPE, PoseRefinement, tree, runner) ...",
        flush=True,
    )
    try:
        result = run_stowing_with_perception(
            seed=seed,
            meshcat=meshcat,
            max_time=max_time,
            pose_estimator=recorder.estimator,
            refinement=recorder.refinement,
        )
    finally:
        progress.close(
            recorder.refined_tap.times[-1]
            if recorder.refined_tap is not None and recorder.refined_tap.times
            else 0.0
        )
    simulated = (
        min(result.time + SETTLE_TIME, max_time) if result.status == SUCCESS else result.time
    )

    (out / "replay.html").write_text(meshcat.StaticHtml(), encoding="utf-8")
    first = recorder.estimate_tap.first
    _write_png(out / "first_look_annotated.png", first["annotated_image"])
    _write_png(out / "first_look_rgb.png", first["rgb_image"])
    summary = _summary(result, recorder, first, seed, max_time, simulated, SOUP, PERCEPTION_PERIOD)
    for name in ("replay.html", "first_look_annotated.png", "first_look_rgb.png"):
        summary["files"][name] = (out / name).stat().st_size
    summary["total_wall_time_s"] = round(time.perf_counter() - start, 1)
    (out / "summary.md").write_text(summary_markdown(summary), encoding="utf-8")
    summary["files"]["summary.md"] = (out / "summary.md").stat().st_size
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")

    return summary


def main(argv=None) -> int:
    """The command line (module docstring); returns the exit code."""
    args = _arguments(argv)
    summary = run_demo(args.out, args.seed, args.max_time)
    out = args.out
    soup = summary["first_pose_error"]
    success = summary["success"]
    print(f"{'Success' if success else 'FAILED'}: {summary['message']}")
    print(
        f"  simulated {summary['simulated_time_s']:.1f} s in {summary['wall_time_s']:.1f} s "
        f"wall (realtime factor {summary['realtime_factor']:.2f}), "
        f"{summary['perception_updates']} perception updates"
    )
    if soup is not None:
        print(
            f"  the can at the first look: {soup['translation_mm']:.1f} mm, "
            f"{soup['rotation_deg']:.1f} deg off (refined)"
        )
    print(f"Wrote {out}/: " + ", ".join(FILES))
    print(f"  open {out / 'replay.html'} in a browser to replay the run")
    if not success:
        print(f"The stowing task failed: {summary['message']}", file=sys.stderr)
        return 1
    return 0


__all__ = ["BundleTap", "Progress", "Recorder", "main", "run_demo", "summary_markdown"]

if __name__ == "__main__":
    sys.exit(main())
