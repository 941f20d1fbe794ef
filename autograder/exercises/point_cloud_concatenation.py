"""Exercise perception/point_cloud_concatenation: write PointCloudConcatenation.

The student writes a LeafSystem with Drake's constructor
`PointCloudConcatenation(id_list, default_rgb=[255.0, 255.0, 255.0])` and ports
`point_cloud_CiSi_{id}` (PointCloud) and `X_FCi_{id}` (RigidTransform) for each id ->
`point_cloud_FS` (PointCloud): every cloud moved into the common frame F and merged, NaN points
dropped, colours carried along (a cloud without colours gets `default_rgb`). It is graded
against Drake's `pydrake.systems.perception.PointCloudConcatenation`, which the student's may
not use.

Scenarios:
- `synthetic`: three seeded clouds with ids '805212060373', 'left' and '7' (a real camera's
  serial number, a name, a number), 5 % NaN points each, 'left' without colours,
  `default_rgb=[12, 200, 34]`, seeded random poses;
- `station`: the course's point-cloud pipeline on the cabinet scene's stored images (Drake's
  DepthImageToPointCloud for each camera, the camera-frame clouds into the student's System with
  each camera's X_WC).

The output's order is not graded (Drake's puts the last id first); points are matched to the
reference's within 0.1 mm.
"""

from __future__ import annotations

import functools
import json

import numpy as np

from autograder import scenes
from autograder.checks import POSITION_TOL, cm, match, nearest, vec, voxel_precision, voxels
from autograder.exercise import (
    CheckSpec,
    Exercise,
    OutputError,
    cloud_arrays,
    cloud_to_arrays,
    compare_ports,
    port_table,
)
from autograder.probe import refuse_forbidden_instance

SYNTHETIC_IDS = ("805212060373", "left", "7")
NO_COLOURS = "left"
DEFAULT_RGB = (12.0, 200.0, 34.0)
SAMPLES = 2000
VOXEL = 0.01

MISTAKES = {
    "no_transform": "your points are not moved into the common frame: apply X_FCi to cloud i "
    "(p_F = R_FC p_C + p_FC)",
    "inverse": "you applied the inverse of X_FCi (X_CiF instead of X_FCi)",
    "transposed": "you rotated by the transpose of X_FCi's rotation",
    "rotation_only": "you rotated but did not translate: add X_FCi.translation()",
    "translation_only": "you translated but did not rotate",
    "first_only": "only the first cloud is in your output: merge every id's cloud",
    "last_only": "only the last cloud is in your output: append the clouds, do not overwrite",
}


def _make_synthetic(seed: int = 881) -> dict:
    """The synthetic scenario's clouds and poses drawn with `seed` (the stored set's is public:
    it is what the self-check and the common grade use; a student's variant's is secret)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    out = {}
    for k, cloud_id in enumerate(SYNTHETIC_IDS):
        n = (400, 250, 300)[k]
        xyz = (rng.uniform(-0.4, 0.4, (3, n)) + rng.uniform(-1, 1, (3, 1))).astype(np.float32)
        xyz[:, rng.choice(n, n // 20, replace=False)] = np.nan
        out[f"synthetic/{cloud_id}/xyz"] = xyz
        if cloud_id != NO_COLOURS:
            out[f"synthetic/{cloud_id}/rgb"] = rng.integers(0, 256, (3, n)).astype(np.uint8)
        X = np.eye(4)
        X[:3, :3] = Rotation.from_quat(rng.normal(size=4)).as_matrix()
        X[:3, 3] = rng.uniform(-1, 1, 3)
        out[f"synthetic/{cloud_id}/X_FC"] = X
    return out


def model_cloud(inputs, mistake="right") -> np.ndarray:
    """The finite points (3, N) of the synthetic scenario's output under `mistake`."""
    parts = []
    ids = list(SYNTHETIC_IDS)
    if mistake == "first_only":
        ids = ids[:1]
    elif mistake == "last_only":
        ids = ids[-1:]
    for cloud_id in ids:
        p = inputs[f"synthetic/{cloud_id}/xyz"].astype(float)
        X = inputs[f"synthetic/{cloud_id}/X_FC"]
        R, t = X[:3, :3], X[:3, 3:4]
        p = {
            "right": R @ p + t,
            "first_only": R @ p + t,
            "last_only": R @ p + t,
            "no_transform": p,
            "inverse": R.T @ (p - t),
            "transposed": R.T @ p + t,
            "rotation_only": R @ p,
            "translation_only": p + t,
        }[mistake]
        parts.append(p[:, np.all(np.isfinite(p), axis=0)])
    return np.hstack(parts)


class PointCloudConcatenationExercise(Exercise):
    name = "perception/point_cloud_concatenation"
    title = "Merging the cameras' point clouds"
    student_object = "PointCloudConcatenation"
    kind = "system"
    signature = "PointCloudConcatenation(id_list, default_rgb=[255.0, 255.0, 255.0])"
    forbidden = ("pydrake.systems.perception.PointCloudConcatenation",)
    input_sets = ("station_images", "point_cloud_concatenation")
    varies = True
    variant_note = (
        "the synthetic scenario's clouds and poses are drawn per student; the station's "
        "cabinet scene is the same for everyone"
    )

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return _make_synthetic(self.variant_seed(variant_secret()))

    todo = (
        "write PointCloudConcatenation's __init__ (declare, for each id, the input ports "
        "point_cloud_CiSi_{id} and X_FCi_{id}, and the output port point_cloud_FS) and the "
        "method that computes point_cloud_FS"
    )
    checks = (
        CheckSpec(
            "ports",
            1.0,
            "for each id, inputs point_cloud_CiSi_{id} (PointCloud) and "
            "X_FCi_{id} (RigidTransform); output point_cloud_FS (PointCloud)",
        ),
        CheckSpec(
            "points",
            3.5,
            "every cloud's points moved into frame F and merged, within 0.1 mm (any order)",
        ),
        CheckSpec("nan_points", 1.5, "NaN points dropped"),
        CheckSpec(
            "colors", 1.5, "each point keeps its colour; a cloud without colours gets default_rgb"
        ),
        CheckSpec(
            "diagram",
            2.5,
            "the station's merged cloud, with your System in the course's "
            "point-cloud pipeline in place of Drake's",
        ),
    )
    probe_timeout = 30.0

    def make_input_sets(self):
        return {
            "station_images": scenes.render_station_images,
            "point_cloud_concatenation": _make_synthetic,
        }

    def reference(self):
        from pydrake.systems.perception import PointCloudConcatenation

        return PointCloudConcatenation

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        def construct(ids, **kwargs):
            system = student(list(ids), **kwargs)
            refuse_forbidden_instance(system, report)
            return port_table(system)

        cameras = scenes.cameras_of(inputs, "cabinet")
        for label, ids, kwargs in (
            ("cameras", cameras, {}),
            ("serials", SYNTHETIC_IDS, {"default_rgb": list(DEFAULT_RGB)}),
        ):
            table = report.step(
                f"construct_{label}",
                functools.partial(construct, ids, **kwargs),
                self.probe_timeout,
                gate_on_not_implemented=(label == "cameras"),
            )
            if table is not None:
                report.info(f"ports_{label}", table)
            if report.data["gate"] or (label == "cameras" and table is None):
                return
        report.step(
            "synthetic", lambda: self._synthetic(student, inputs, report), self.probe_timeout
        )
        report.step("station", lambda: self._station(student, inputs, report), self.probe_timeout)

    def _synthetic(self, student, inputs, report):
        from pydrake.common.value import Value
        from pydrake.math import RigidTransform
        from pydrake.perception import BaseField, Fields, PointCloud
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantValueSource

        builder = DiagramBuilder()
        system = builder.AddNamedSystem(
            "concatenation", student(list(SYNTHETIC_IDS), default_rgb=list(DEFAULT_RGB))
        )
        for cloud_id in SYNTHETIC_IDS:
            xyz = inputs[f"synthetic/{cloud_id}/xyz"]
            rgb = inputs.get(f"synthetic/{cloud_id}/rgb")
            fields = BaseField.kXYZs | (BaseField.kRGBs if rgb is not None else 0)
            cloud = PointCloud(xyz.shape[1], Fields(fields))
            cloud.mutable_xyzs()[:] = xyz
            if rgb is not None:
                cloud.mutable_rgbs()[:] = rgb
            for port, value in (
                (f"point_cloud_CiSi_{cloud_id}", cloud),
                (f"X_FCi_{cloud_id}", RigidTransform(inputs[f"synthetic/{cloud_id}/X_FC"])),
            ):
                source = builder.AddSystem(ConstantValueSource(Value(value)))
                builder.Connect(source.get_output_port(), _input(system, port))
        builder.ExportOutput(_output(system), "merged")
        diagram = builder.Build()
        report.save("synthetic", cloud_to_arrays("merged", _eval_cloud(diagram)))

    def _station(self, student, inputs, report):
        from pydrake.common.value import Value
        from pydrake.math import RigidTransform
        from pydrake.perception import BaseField, DepthImageToPointCloud
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.primitives import ConstantValueSource
        from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

        cameras = scenes.cameras_of(inputs, "cabinet")
        builder = DiagramBuilder()
        system = builder.AddNamedSystem("point_cloud_concatenation", student(cameras))
        for camera in cameras:
            depth = inputs[f"cabinet/{camera}/depth"]
            h, w = depth.shape
            info = scenes.make_camera_info(inputs[f"cabinet/{camera}/intrinsics"])
            converter = builder.AddNamedSystem(
                f"point_cloud_{camera}",
                DepthImageToPointCloud(info, fields=BaseField.kXYZs | BaseField.kRGBs),
            )
            depth_image = ImageDepth32F(w, h)
            depth_image.mutable_data[:, :, 0] = depth
            color_image = ImageRgba8U(w, h)
            color_image.mutable_data[:, :, :3] = inputs[f"cabinet/{camera}/rgb"]
            color_image.mutable_data[:, :, 3] = 255
            for port, value in (
                (converter.depth_image_input_port(), depth_image),
                (converter.color_image_input_port(), color_image),
            ):
                builder.Connect(
                    builder.AddSystem(ConstantValueSource(Value(value))).get_output_port(), port
                )
            builder.Connect(
                converter.point_cloud_output_port(), _input(system, f"point_cloud_CiSi_{camera}")
            )
            X_WC = builder.AddSystem(
                ConstantValueSource(Value(RigidTransform(inputs[f"cabinet/{camera}/X_WC"])))
            )
            builder.Connect(X_WC.get_output_port(), _input(system, f"X_FCi_{camera}"))
        builder.ExportOutput(_output(system), "merged")
        diagram = builder.Build()
        with np.errstate(invalid="ignore"):
            cloud = _eval_cloud(diagram)
        report.save("station", cloud_to_arrays("merged", cloud))

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        refs = {}
        for label in ("cameras", "serials"):
            refs[f"ports_{label}"] = np.array(json.dumps(outputs.info(f"ports_{label}")))
        xyz, rgb = cloud_arrays(outputs.arrays("synthetic"), "merged", need_rgb=True)
        finite = np.all(np.isfinite(xyz), axis=0)
        refs["synthetic/xyz"] = xyz[:, finite].astype(np.float32)
        refs["synthetic/rgb"] = rgb[:, finite]
        xyz, rgb = cloud_arrays(outputs.arrays("station"), "merged", need_rgb=True)
        finite = np.flatnonzero(np.all(np.isfinite(xyz), axis=0))
        rng = np.random.default_rng(0)
        pick = np.sort(rng.choice(finite, size=min(SAMPLES, finite.size), replace=False))
        refs["station/n_finite"] = np.array(finite.size)
        refs["station/xyz"] = xyz[:, pick].astype(np.float32)
        refs["station/rgb"] = rgb[:, pick]
        refs["station/voxels"] = voxels(xyz, VOXEL)
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results = [self._grade_ports(outputs, refs)]
        synthetic, problem = self._load(outputs, "synthetic")
        if synthetic is None:
            for name in ("points", "nan_points", "colors"):
                results.append(self.result(name, 0.0, f"Not graded: {problem}"))
        else:
            results += self._grade_synthetic(synthetic, refs, inputs)
        results.append(self._grade_station(outputs, refs))
        return results

    def _load(self, outputs, step_name):
        step = outputs.step(step_name)
        construct = outputs.step("construct_cameras")
        if step["status"] == "missing" and construct["status"] != "ok":
            return None, (
                f"the {step_name} scenario did not run, because constructing your "
                f"System failed: {construct['error']}"
            )
        if step["status"] != "ok":
            what = "ran out of time" if step["status"] == "timeout" else "failed"
            return None, (f"the {step_name} scenario {what}: {step['error']}")
        try:
            return cloud_arrays(outputs.arrays(step_name), "merged"), ""
        except OutputError as e:
            return None, f"the {step_name} scenario's output: {e}"

    def _grade_ports(self, outputs, refs):
        fractions, problems = [], []
        for label, what in (
            ("cameras", "ids ['0', '1', '2']"),
            ("serials", f"ids {list(SYNTHETIC_IDS)}"),
        ):
            step = outputs.step(f"construct_{label}")
            if step["status"] != "ok":
                fractions.append(0.0)
                problems.append(f"constructing it with {what} failed: {step['error']}")
                continue
            fraction, p = compare_ports(
                outputs.info(f"ports_{label}"), json.loads(str(refs[f"ports_{label}"]))
            )
            fractions.append(fraction)
            problems += [f"with {what}: {x}" for x in p]
        return self.result(
            "ports",
            float(np.mean(fractions)),
            "; ".join(problems) if problems else "all ports as Drake's",
        )

    def _grade_synthetic(self, cloud, refs, inputs):
        xyz, rgb = cloud
        ref_xyz = refs["synthetic/xyz"].astype(float)
        ref_rgb = refs["synthetic/rgb"]
        finite = xyz[:, np.all(np.isfinite(xyz), axis=0)]
        d, index = match(ref_xyz, xyz)
        recall = float(np.mean(d <= POSITION_TOL))
        precision = float(np.mean(nearest(finite, ref_xyz) <= POSITION_TOL)) if finite.size else 0.0
        fraction = (recall + precision) / 2
        if fraction >= 1.0:
            points = self.result("points", 1.0, "every point where the reference has it")
        else:
            lines = [
                f"{100 * recall:.1f} % of the reference's points are in your output, "
                f"{100 * precision:.1f} % of your finite points are in the reference's "
                f"(within {POSITION_TOL * 1000:g} mm); your output has {finite.shape[1]} "
                f"finite points, the reference {ref_xyz.shape[1]}"
            ]
            missing = np.flatnonzero(d > POSITION_TOL)
            if missing.size:
                k = missing[0]
                near = nearest(ref_xyz[:, k : k + 1], finite, radius=0.5)[0]
                lines.append(
                    f"e.g. the reference's point {vec(ref_xyz[:, k])} is not in your "
                    "output" + (f" (your nearest is {cm(near)} away)" if np.isfinite(near) else "")
                )
            best = max(MISTAKES, key=lambda m: self._fit(finite, model_cloud(inputs, m)))
            if self._fit(finite, model_cloud(inputs, best)) > 0.9:
                lines.append(f"Likely mistake: {MISTAKES[best]}.")
            points = self.result("points", fraction, "\n".join(lines))

        n_nan_in = sum(
            int(np.sum(np.all(np.isnan(inputs[f"synthetic/{i}/xyz"]), axis=0)))
            for i in SYNTHETIC_IDS
        )
        n_nan_out = int(np.sum(np.all(np.isnan(xyz), axis=0)))
        if n_nan_out == 0 and finite.shape[1] > 0:
            nan = self.result("nan_points", 1.0, "no NaN points in your output")
        else:
            nan = self.result(
                "nan_points",
                0.0 if finite.shape[1] == 0 else 1 - min(1, n_nan_out / n_nan_in),
                f"your output has {n_nan_out} NaN points (the inputs have {n_nan_in}); drop a "
                "point whose coordinates are NaN (np.isnan) before you merge"
                if finite.shape[1]
                else "your output has no finite points",
            )

        if rgb is None:
            colors = self.result(
                "colors",
                0.0,
                "your output has no colours: point_cloud_FS "
                "carries Fields(BaseField.kXYZs | BaseField.kRGBs)",
            )
        else:
            found = d <= POSITION_TOL
            same = (
                np.all(rgb[:, index[found]] == ref_rgb[:, found], axis=0)
                if found.any()
                else np.zeros(0, bool)
            )
            fraction = float(np.mean(same)) if found.any() else 0.0
            if found.mean() < 0.5:
                # The positions are wrong, so grade the colours as a multiset: are the
                # reference's colours in the output, as many times?
                rgb_finite = rgb[:, np.all(np.isfinite(xyz), axis=0)]
                fraction = _multiset_overlap(rgb_finite, ref_rgb)
            if fraction >= 1.0:
                colors = self.result(
                    "colors",
                    1.0,
                    "every matched point has the reference's colour"
                    if found.mean() >= 0.5
                    else "your output has the reference's colours (compared as a "
                    "set, since the points are not where they should be)",
                )
            else:
                lines = [
                    f"{100 * fraction:.1f} % of your matched points have the reference's colour"
                ]
                default = np.all(ref_rgb == np.array(DEFAULT_RGB, np.uint8)[:, None], axis=0)
                bad_default = found & default
                if bad_default.any() and not np.all(
                    rgb[:, index[bad_default]] == np.array(DEFAULT_RGB, np.uint8)[:, None]
                ):
                    lines.append(
                        f"the cloud '{NO_COLOURS}' has no colours: its points must get "
                        f"default_rgb ({[int(c) for c in DEFAULT_RGB]} here), as "
                        "the constructor was given"
                    )
                elif not np.all(same | default[found]):
                    lines.append(
                        "colours do not stay with their points: drop the NaN points' "
                        "colours with the same mask as their positions, and transform "
                        "only the positions"
                    )
                colors = self.result("colors", fraction, "\n".join(lines))
        return [points, nan, colors]

    @staticmethod
    def _fit(points, model) -> float:
        if points.shape[1] == 0 or model.shape[1] == 0:
            return 0.0
        recall = float(np.mean(nearest(model, points, 1e-3) < np.inf))
        precision = float(np.mean(nearest(points, model, 1e-3) < np.inf))
        return min(recall, precision)

    def _grade_station(self, outputs, refs):
        cloud, problem = self._load(outputs, "station")
        if cloud is None:
            return self.result("diagram", 0.0, f"Not graded: {problem}")
        xyz, rgb = cloud
        finite = xyz[:, np.all(np.isfinite(xyz), axis=0)]
        n_ref = int(refs["station/n_finite"])
        d, index = match(refs["station/xyz"].astype(float), finite)
        recall = float(np.mean(d <= POSITION_TOL))
        precision = voxel_precision(voxels(finite, VOXEL), refs["station/voxels"])
        count = min(finite.shape[1], n_ref) / max(finite.shape[1], n_ref, 1)
        colour = 0.0
        if rgb is not None and (d <= POSITION_TOL).any():
            rgb_finite = rgb[:, np.all(np.isfinite(xyz), axis=0)]
            ok = d <= POSITION_TOL
            colour = float(
                np.mean(np.all(rgb_finite[:, index[ok]] == refs["station/rgb"][:, ok], axis=0))
            )
        fraction = (recall + precision + count + colour) / 4
        if fraction >= 1.0:
            return self.result("diagram", 1.0, "the station's merged cloud matches the reference")
        return self.result(
            "diagram",
            fraction,
            (
                f"the merged cloud has {finite.shape[1]} finite points (reference {n_ref}); "
                f"{100 * recall:.1f} % of the reference's sampled points are in it, "
                f"{100 * precision:.1f} % of its points lie where the reference has points, "
                f"{100 * colour:.1f} % of the matched points have the right colour"
            ),
        )


def _multiset_overlap(mine: np.ndarray, ref: np.ndarray) -> float:
    """The fraction of the reference's colours (3, N) that the student's (3, M) contain, counted
    with multiplicity."""
    if ref.shape[1] == 0:
        return 1.0

    def pack(c):
        return (c[0].astype(np.int64) << 16) | (c[1].astype(np.int64) << 8) | c[2]

    a, ca = np.unique(pack(mine), return_counts=True)
    b, cb = np.unique(pack(ref), return_counts=True)
    common, ia, ib = np.intersect1d(a, b, return_indices=True)
    return float(np.minimum(ca[ia], cb[ib]).sum() / ref.shape[1])


def _input(system, name):
    if not system.HasInputPort(name):
        names = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
        raise ValueError(f"your System has no input port named '{name}' (its inputs: {names})")
    return system.GetInputPort(name)


def _output(system):
    if not system.HasOutputPort("point_cloud_FS"):
        names = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
        raise ValueError(
            f"your System has no output port named 'point_cloud_FS' (its outputs: {names})"
        )
    return system.GetOutputPort("point_cloud_FS")


def _eval_cloud(diagram):
    from pydrake.perception import PointCloud

    value = diagram.GetOutputPort("merged").Eval(diagram.CreateDefaultContext())
    if not isinstance(value, PointCloud):
        raise TypeError(f"point_cloud_FS's value is a {type(value).__name__}, not a PointCloud")
    return value


EXERCISE = PointCloudConcatenationExercise()
