"""The pose estimator and the refinement, measured the way the field measures them.

Scenes: per setup, `--scenes` seeded station scenes from seed SEED0 on, which nothing else
uses (the estimator trains on scenes.SceneRenderer's own random streams; the tests use station
seeds 100-105 and 1100-1400, the clutter benchmark 0-19):

- `cabinet` (the shelves and the table): the six objects resting on the table, the cabinet's
  floor and its shelves, each on any face of its bounding box (upright, on a side, on an end,
  upside down: the DOPE scene generator's placement rules, without its distractors, with the
  station's own lights and camera), then settled by a simulation;
- `clutter_bins` (the piles): the clutter task's own scenario (`clutter_scenario(seed)`), the
  objects dropped into bin1 and settled.

Each settled scene is looked at with the station's three cameras, noise-free and with the
scenario's depth-noise model (`DepthNoise()`, its defaults), by the estimator on camera 0, the
thesis's default refinement (box around the guess, point-to-point ICP) and the setup's custom
one (cabinet: chapter 3's mustard-by-colour and potted-meat-near-the-shelf segmentations,
the guess moved along the camera ray where that fits the cloud better; clutter:
`MakeStationPoseRefinement`'s, the bins' walls left out, trimmed ICP, the guess moved along
the camera ray, poses the cloud does not bear out left out). An
object counts when at least half of it is visible in camera 0 (`VISIBLE`). Reported: detection
recall; ADD-S and ADD (`metrics.py`) of the estimator alone and after each refinement, as the
share under 2 cm and the area under the accuracy curve to 10 cm, over the detected objects;
the time per estimate and per object refined; and, on the default refinement's segmented
clouds, the course's ICP (`icp_point_to_point`) against open3d's (`register_point_to_point`),
both run as the refinement's two passes: their time ratio and their errors; and the course's
trimmed ICP (`icp_trimmed`, scipy's KD-tree) against its production path (`register_trimmed`,
open3d's KD-tree) on the same clouds: their time ratio and the largest pose difference.

    .venv/bin/python benchmarks/perception.py [--scenes 20] [--setups cabinet clutter_bins]
        [--noise both|off|on] [--out benchmarks/results/perception]
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from manipulation.integration.wiring import (  # noqa: E402
    REFINEMENT_MODEL_POINTS,
    MakeStationPoseRefinement,
)
from manipulation.models import YCB_OBJECTS  # noqa: E402
from manipulation.perception import (  # noqa: E402
    AddPointCloudPipeline,
    MakePoseRefinement,
    align_point_to_point,
    icp_point_to_point,
    icp_trimmed,
    model_point_cloud,
    pose_error,
    register_trimmed,
    segment_mustard_by_colour,
    segment_potted_meat_near_shelf,
    snap_if_it_fits,
)
from manipulation.perception.dope import ESTIMATOR_CAMERA, MakeDopePoseEstimator  # noqa: E402
from manipulation.perception.dope import keypoints as kp  # noqa: E402
from manipulation.perception.metrics import accuracy_auc, fraction_under  # noqa: E402
from manipulation.perception.pose_refinement import (  # noqa: E402
    MIN_SEGMENTED_POINTS,
    TRIMMED_INLIER_FRACTION,
)
from manipulation.station import (  # noqa: E402
    DepthNoise,
    LoadScenario,
    MakeManipulationStation,
    ScenarioError,
    iiwa_initial_position,
)
from manipulation.tasks.provenance import collect, write_results  # noqa: E402

SETUPS = ("cabinet", "clutter_bins")
SEED0 = 200
VISIBLE = 0.5  # an object counts when at least this share of it is visible in camera 0
SETTLE = {"cabinet": 1.0, "clutter_bins": 2.5}  # s simulated before looking
METRIC_POINTS = 2000  # model points for ADD and ADD-S
# The aims (issue 26): detection recall and the share of the detected objects under 2 cm ADD-S
# after the refinement.
AIMS = {"cabinet": (0.95, 0.95), "clutter_bins": (0.90, 0.90)}
STAGES = ("estimator", "default", "custom")


# --- Scenes -----------------------------------------------------------------------------------


@dataclasses.dataclass
class Scene:
    """A settled scene: its scenario (no cameras were needed to settle it) and the plant's
    positions after settling."""

    setup: str
    seed: int
    scenario: object
    q: np.ndarray


def _cabinet_scenario(seed: int):
    """The six objects at resting poses on the cabinet setup's surfaces, in view of camera 0."""
    renderer = _renderer()
    rng = np.random.default_rng(seed)
    for _ in range(20):  # a draw the station refuses (an object in the arm) is drawn again
        objects = renderer.sample(rng)["objects"]
        manipulands = [
            {
                "model": name,
                "pose": {
                    "xyz": X.translation().tolist(),
                    "rpy_deg": np.degrees(RollPitchYaw(X.rotation()).vector()).tolist(),
                },
            }
            for name, X in objects.items()
            if X is not None
        ]
        data = {"setup": "cabinet", "cabinet_doors_open_deg": [90, 90]}
        scenario = LoadScenario(data=data | {"manipulands": manipulands, "seed": seed})
        try:
            MakeManipulationStation(dataclasses.replace(scenario, cameras=[]))
            return scenario
        except ScenarioError:
            continue
    raise RuntimeError(f"no cabinet scene the station accepts for seed {seed}")


@functools.cache
def _renderer():
    """The DOPE scene generator without distractors, jitter or floating objects: it draws
    only where the objects rest."""
    from manipulation.perception.dope.scenes import Randomization, SceneRenderer

    randomization = Randomization(
        p_object_present=1.0,
        p_object_floating=0.0,
        p_default_look=1.0,
        p_default_arm=1.0,
        p_doors_wide_open=1.0,
        num_distractors=(0, 0),
        camera_jitter_m=0.0,
        camera_jitter_deg=0.0,
    )
    camera = kp.estimator_camera(ESTIMATOR_CAMERA, "cabinet")
    return SceneRenderer(np.random.default_rng(0), randomization, [], camera, "cabinet")


def make_scene(setup: str, seed: int) -> Scene:
    """The scene of `setup` drawn with `seed`, settled."""
    if setup == "cabinet":
        scenario = _cabinet_scenario(seed)
    else:
        from manipulation.tasks.clutter import clutter_scenario

        scenario = clutter_scenario(seed, cameras=None)
    station = MakeManipulationStation(dataclasses.replace(scenario, cameras=[]))
    context = station.CreateDefaultContext()
    for name, value in (
        ("iiwa_position", iiwa_initial_position(scenario)),
        ("iiwa_feedforward_torque", np.zeros(7)),
        ("wsg_position", [scenario.wsg_initial_position]),
        ("wsg_force_limit", [40.0]),
    ):
        station.GetInputPort(name).FixValue(context, value)
    simulator = Simulator(station, context)
    simulator.AdvanceTo(SETTLE[setup])
    plant = station.plant()
    q = plant.GetPositions(plant.GetMyContextFromRoot(context)).copy()
    return Scene(setup, seed, scenario, q)


# --- Looking at a scene -----------------------------------------------------------------------


def _custom_refinement(station):
    if station.scenario.setup == "clutter_bins":
        return MakeStationPoseRefinement(station)
    names = [m.model for m in station.scenario.manipulands]
    # The guess moved along the estimator camera's line of sight where that fits the cloud
    # better (not in the station's refinement: see wiring.station_guess_corrections).
    shelf_snap = functools.partial(
        snap_if_it_fits, p_WC=station.camera_pose(ESTIMATOR_CAMERA).translation()
    )
    custom = {
        "006_mustard_bottle": segment_mustard_by_colour,
        "010_potted_meat_can": segment_potted_meat_near_shelf,
    }
    return MakePoseRefinement(
        names,
        segmentations={n: f for n, f in custom.items() if n in names},
        corrections={n: shelf_snap for n in names},
        num_points=REFINEMENT_MODEL_POINTS,
    )


def _default_refinement(station):
    return MakePoseRefinement(
        [m.model for m in station.scenario.manipulands], num_points=REFINEMENT_MODEL_POINTS
    )


class Looker:
    """The station of a scene with its cameras (noise-free or noisy), the estimator, the merged
    cloud and both refinements, in one diagram."""

    def __init__(self, scene: Scene, noise: bool):
        scenario = dataclasses.replace(
            scene.scenario, cameras=None, depth_noise=DepthNoise() if noise else None
        )
        builder = DiagramBuilder()
        station = builder.AddSystem(MakeManipulationStation(scenario))
        estimator = builder.AddSystem(MakeDopePoseEstimator(station))
        cloud = AddPointCloudPipeline(builder, station)
        refinements = {
            "default": builder.AddSystem(_default_refinement(station)),
            "custom": builder.AddSystem(_custom_refinement(station)),
        }
        builder.Connect(
            station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image"),
            estimator.GetInputPort("rgb_image"),
        )
        for refinement in refinements.values():
            builder.Connect(
                estimator.GetOutputPort("pose_bundle"), refinement.GetInputPort("pose_bundle")
            )
            builder.Connect(cloud, refinement.GetInputPort("point_cloud"))
        self.diagram = builder.Build()
        self.station, self.estimator, self.refinements, self.cloud = (
            station,
            estimator,
            refinements,
            cloud,
        )
        self.context = self.diagram.CreateDefaultContext()
        plant = station.plant()
        plant.SetPositions(plant.GetMyMutableContextFromRoot(self.context), scene.q)

    def ground_truth(self) -> dict:
        """name -> (X_WO, share of it visible in camera 0)."""
        station = self.station
        station_context = station.GetMyContextFromRoot(self.context)
        plant = station.plant()
        plant_context = plant.GetMyContextFromRoot(self.context)
        label = station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_label_image").Eval(
            station_context
        )
        camera = kp.estimator_camera(ESTIMATOR_CAMERA, station.scenario.setup)
        info = kp.make_camera_info(camera)
        X_CW = station.camera_pose(ESTIMATOR_CAMERA).inverse()
        truth = {}
        for m in station.scenario.manipulands:
            body = plant.GetBodyByName(YCB_OBJECTS[m.model]["body"])
            X_WO = plant.EvalBodyPoseInWorld(plant_context, body)
            _, seen = kp.visibility(
                label.data, int(body.index()), m.model, X_CW.multiply(X_WO), info
            )
            truth[m.model] = (X_WO, seen)
        return truth

    def look(self) -> dict:
        """The estimator's bundle, each refinement's, the default refinement's segmented
        clouds, and the times (s) of each step."""
        ctx = self.context
        station_context = self.station.GetMyContextFromRoot(ctx)
        times = {}
        t = time.perf_counter()
        self.station.GetOutputPort(f"camera_{ESTIMATOR_CAMERA}_rgb_image").Eval(station_context)
        times["render_rgb"] = time.perf_counter() - t
        t = time.perf_counter()
        estimated = self.estimator.GetOutputPort("pose_bundle").Eval(
            self.estimator.GetMyContextFromRoot(ctx)
        )
        times["estimate"] = time.perf_counter() - t
        t = time.perf_counter()
        self.cloud.Eval(self.cloud.get_system().GetMyContextFromRoot(ctx))
        times["cloud"] = time.perf_counter() - t
        refined, segmented = {}, {}
        for kind, refinement in self.refinements.items():
            sub = refinement.GetMyContextFromRoot(ctx)
            t = time.perf_counter()
            refined[kind] = refinement.GetOutputPort("refined_pose_bundle").Eval(sub)
            times[f"refine_{kind}"] = time.perf_counter() - t
        sub = self.refinements["default"].GetMyContextFromRoot(ctx)
        for name in estimated:
            port = f"segmented_point_cloud_{name}"
            if self.refinements["default"].HasOutputPort(port):
                cloud = self.refinements["default"].GetOutputPort(port).Eval(sub)
                segmented[name] = cloud.xyzs().astype(float)
        return dict(estimated=estimated, refined=refined, segmented=segmented, times=times)


@functools.cache
def _model(name: str) -> np.ndarray:
    return model_point_cloud(name, METRIC_POINTS)


def _errors(name, X_true, X) -> dict:
    if X is None:
        return {"adds": np.inf, "add": np.inf}
    p_M = _model(name)
    return {
        "adds": pose_error(X_true, X, p_M, symmetric=True)["add_m"],
        "add": pose_error(X_true, X, p_M)["add_m"],
    }


def _icp_pair(name, p_S, X_init, X_true) -> dict | None:
    """The refinement's two passes by the course's ICP and by open3d's, on the same cloud."""
    if p_S.shape[1] < MIN_SEGMENTED_POINTS:
        return None
    p_M = model_point_cloud(name, REFINEMENT_MODEL_POINTS)
    t = time.perf_counter()
    X = icp_point_to_point(p_S, p_M, X_init).X
    X = icp_point_to_point(p_S, p_M, X, max_correspondence_distance=0.01).X
    t_teaching = time.perf_counter() - t
    t = time.perf_counter()
    Y = align_point_to_point(p_S, None, p_M, X_init)
    t_production = time.perf_counter() - t
    return {
        "teaching_s": t_teaching,
        "production_s": t_production,
        "teaching_adds": _errors(name, X_true, X)["adds"],
        "production_adds": _errors(name, X_true, Y)["adds"],
        "difference_m": float(np.linalg.norm(X.translation() - Y.translation())),
    }


def _trimmed_pair(name, p_S, X_init) -> dict | None:
    """The trimmed ICP by the course's loop on scipy's KD-tree and on open3d's, on one cloud."""
    if p_S.shape[1] < MIN_SEGMENTED_POINTS:
        return None
    p_M = model_point_cloud(name, REFINEMENT_MODEL_POINTS)
    times, poses = [], []
    for icp in (icp_trimmed, register_trimmed):
        t = time.perf_counter()
        poses.append(icp(p_S, p_M, X_init, inlier_fraction=TRIMMED_INLIER_FRACTION).X)
        times.append(time.perf_counter() - t)
    X, Y = poses
    return {
        "teaching_s": times[0],
        "production_s": times[1],
        "difference": float(np.abs(X.GetAsMatrix4() - Y.GetAsMatrix4()).max()),
    }


def evaluate(scene: Scene, noise: bool) -> dict:
    """One look at `scene`: a record per object and the step times."""
    looker = Looker(scene, noise)
    truth = looker.ground_truth()
    seen = looker.look()
    objects = []
    for name, (X_true, visible) in truth.items():
        X_est = seen["estimated"].get(name)
        record = {"name": name, "visible": float(visible), "detected": X_est is not None}
        record["estimator"] = _errors(name, X_true, X_est)
        for kind in ("default", "custom"):
            X = seen["refined"][kind].get(name) if X_est is not None else None
            record[kind] = _errors(name, X_true, X)
        if X_est is not None and name in seen["segmented"]:
            record["icp"] = _icp_pair(name, seen["segmented"][name], X_est, X_true)
            record["trimmed"] = _trimmed_pair(name, seen["segmented"][name], X_est)
        objects.append(record)
    return {
        "setup": scene.setup,
        "seed": scene.seed,
        "noise": noise,
        "objects": objects,
        "times": seen["times"],
        "refined_objects": len(seen["estimated"]),
    }


# --- Summing up -------------------------------------------------------------------------------


def summarise(looks: list[dict]) -> dict:
    """The measures over `looks` (of one setup and noise setting)."""
    objects = [o for look in looks for o in look["objects"]]
    counted = [o for o in objects if o["visible"] >= VISIBLE]
    detected = [o for o in counted if o["detected"]]
    out = {
        "scenes": len(looks),
        "objects": len(objects),
        "half_visible": len(counted),
        "detected": len(detected),
        "recall": len(detected) / len(counted) if counted else float("nan"),
    }
    for stage in STAGES:
        for metric in ("adds", "add"):
            errors = [o[stage][metric] for o in detected]
            out[f"{stage}_{metric}_under_2cm"] = fraction_under(errors)
            out[f"{stage}_{metric}_auc"] = accuracy_auc(errors)
        out[f"{stage}_adds_auc_all"] = accuracy_auc([o[stage]["adds"] for o in counted])
    refined = sum(look["refined_objects"] for look in looks)
    for step in ("render_rgb", "estimate", "cloud"):
        out[f"{step}_s"] = float(np.median([look["times"][step] for look in looks]))
    for kind in ("default", "custom"):
        total = sum(look["times"][f"refine_{kind}"] for look in looks)
        out[f"refine_{kind}_s_per_object"] = total / refined if refined else float("nan")
    pairs = [o["icp"] for o in objects if o.get("icp")]
    if pairs:
        out["icp_clouds"] = len(pairs)
        out["icp_time_ratio"] = sum(p["teaching_s"] for p in pairs) / sum(
            p["production_s"] for p in pairs
        )
        for which in ("teaching", "production"):
            out[f"icp_{which}_adds_median"] = float(np.median([p[f"{which}_adds"] for p in pairs]))
            out[f"icp_{which}_under_2cm"] = fraction_under([p[f"{which}_adds"] for p in pairs])
        out["icp_difference_median_m"] = float(np.median([p["difference_m"] for p in pairs]))
    trimmed = [o["trimmed"] for o in objects if o.get("trimmed")]
    if trimmed:
        out["trimmed_clouds"] = len(trimmed)
        out["trimmed_time_ratio"] = sum(p["teaching_s"] for p in trimmed) / sum(
            p["production_s"] for p in trimmed
        )
        out["trimmed_difference_max"] = max(p["difference"] for p in trimmed)
    return out


def _pct(x) -> str:
    return "n/a" if x != x else f"{100 * x:.1f} %"


def table(summaries: dict) -> list[str]:
    """Markdown tables of {(setup, noise): summary}."""
    lines = [
        "| setup | depth noise | scenes | objects half visible | detection recall | "
        "ADD-S < 2 cm: estimator / default / custom | ADD-S AUC (10 cm): estimator / "
        "default / custom | ADD < 2 cm: estimator / custom | aim (recall, custom ADD-S < 2 cm) |",
        "| --- | --- | ---: | ---: | ---: | --- | --- | --- | --- |",
    ]
    for (setup, noise), s in summaries.items():
        aim_recall, aim_accuracy = AIMS[setup]
        met = s["recall"] >= aim_recall and s["custom_adds_under_2cm"] >= aim_accuracy
        lines.append(
            f"| {setup} | {'on' if noise else 'off'} | {s['scenes']} | {s['half_visible']} | "
            f"{_pct(s['recall'])} | "
            + " / ".join(_pct(s[f"{st}_adds_under_2cm"]) for st in STAGES)
            + " | "
            + " / ".join(f"{s[f'{st}_adds_auc']:.3f}" for st in STAGES)
            + f" | {_pct(s['estimator_add_under_2cm'])} / {_pct(s['custom_add_under_2cm'])} | "
            f">= {aim_recall:.0%}, >= {aim_accuracy:.0%}: {'met' if met else 'not met'} |"
        )
    lines += [
        "",
        "| setup | depth noise | rgb render (s) | estimate (s) | merged cloud (s) | refine per "
        "object: default / custom (s) | ICP clouds | course ICP / open3d time | median ADD-S: "
        "course / open3d | median pose difference | trimmed ICP: course / open3d tree time | "
        "trimmed ICP: largest pose difference |",
        "| --- | --- | ---: | ---: | ---: | --- | ---: | ---: | --- | ---: | ---: | ---: |",
    ]
    for (setup, noise), s in summaries.items():
        icp = (
            f"{s['icp_clouds']} | {s['icp_time_ratio']:.2f}x | "
            f"{1000 * s['icp_teaching_adds_median']:.1f} / "
            f"{1000 * s['icp_production_adds_median']:.1f} mm | "
            f"{1000 * s['icp_difference_median_m']:.2f} mm"
            if "icp_clouds" in s
            else "0 | | | "
        )
        trimmed = (
            f"{s['trimmed_time_ratio']:.2f}x | {s['trimmed_difference_max']:.1e}"
            if "trimmed_clouds" in s
            else " | "
        )
        lines.append(
            f"| {setup} | {'on' if noise else 'off'} | {s['render_rgb_s']:.3f} | "
            f"{s['estimate_s']:.3f} | {s['cloud_s']:.3f} | "
            f"{s['refine_default_s_per_object']:.3f} / {s['refine_custom_s_per_object']:.3f} | "
            f"{icp} | {trimmed} |"
        )
    return lines


def run(setups, seeds, noises, progress=print) -> tuple[dict, list, list]:
    """Every look of every scene; returns ({(setup, noise): summary}, the looks, and what
    failed: a look that raises is reported, not summarised)."""
    looks, failed = [], []
    for setup in setups:
        for seed in seeds:
            scene = make_scene(setup, seed)
            for noise in noises:
                try:
                    looks.append(evaluate(scene, noise))
                except Exception as error:  # one bad look must not end the benchmark
                    failed.append(f"{setup} seed {seed} noise {noise}: {error!r}")
                    progress("FAILED " + failed[-1])
                    continue
                progress(f"{setup} seed {seed} noise {'on' if noise else 'off'} done")
    summaries = {
        (setup, noise): summarise([x for x in looks if x["setup"] == setup and x["noise"] == noise])
        for setup in setups
        for noise in noises
    }
    return summaries, looks, failed


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=20, help="scenes per setup")
    parser.add_argument("--seed0", type=int, default=SEED0, help="the first scene's seed")
    parser.add_argument("--setups", nargs="+", choices=SETUPS, default=list(SETUPS))
    parser.add_argument("--noise", choices=("both", "off", "on"), default="both")
    parser.add_argument("--out", type=Path, metavar="DIR", help="write results.md and .json")
    args = parser.parse_args(argv)
    if args.scenes < 1:
        parser.error("--scenes must be at least 1")
    provenance = collect()
    noises = {"both": (False, True), "off": (False,), "on": (True,)}[args.noise]
    seeds = range(args.seed0, args.seed0 + args.scenes)
    start = time.perf_counter()
    summaries, looks, failed = run(args.setups, seeds, noises)
    lines = table(summaries)
    if failed:
        lines += ["", "Looks that failed (not in the tables):", *[f"- {f}" for f in failed]]
    print("\n".join(lines))
    if args.out is not None:
        body = [
            f"{args.scenes} scenes per setup (seeds {seeds.start}-{seeds.stop - 1}), objects at "
            f"least {VISIBLE:.0%} visible in camera {ESTIMATOR_CAMERA}; the accuracy columns are "
            "over the objects the estimator detected (a pose a refinement left out counts as "
            f"a miss); {time.perf_counter() - start:.0f} s in all.",
            "",
            *lines,
        ]
        data = {
            "summaries": [{"setup": s, "noise": n, **v} for (s, n), v in summaries.items()],
            "looks": looks,
            "aims": {k: {"recall": a, "custom_adds_under_2cm": b} for k, (a, b) in AIMS.items()},
        }
        paths = write_results(args.out, "Perception benchmark", body, data, provenance)
        print("wrote " + ", ".join(str(p) for p in paths.values()))


if __name__ == "__main__":
    main()
