"""Exercise perception/depth_to_point_cloud: write DepthImageToPointCloud.

The student writes a LeafSystem with Drake's constructor
`DepthImageToPointCloud(camera_info, pixel_type=PixelType.kDepth32F, scale=1.0,
fields=BaseField.kXYZs)` and ports `depth_image`, `color_image`, `camera_pose` ->
`point_cloud`, graded against Drake's `pydrake.perception.DepthImageToPointCloud` (which the
student's may not use) on the station's seeded camera images (`autograder/scenes.py`).

Scenarios (three cameras each, 160 x 120):
- `camera_frame`: the cabinet scene, float32 metres, `camera_pose` not connected (the cloud stays
  in the camera frame, as in the course's point-cloud pipeline);
- `world_frame`: the same images with 1 % NaN and 1 % zero (too close) pixels, `camera_pose`
  connected to the camera's X_WC;
- `millimetres`: the clutter scene as a RealSense driver delivers it, uint16 millimetres with
  scale 0.001 (65535 beyond the range, 2 % dropouts of 0), `camera_pose` connected.
Each scenario also runs the reference diagram: the student's three Systems into Drake's
PointCloudConcatenation (with X_WC for camera-frame clouds, identity otherwise).

Checks compare per pixel (one point per pixel, row by row, as Drake orders them) at 1000 seeded
valid pixels per camera, and the validity of every pixel; a wrong cloud is matched against
models of the common mistakes (depth scale, intrinsics, pixel order, pose) to say which one it is.
"""

from __future__ import annotations

import functools
import itertools
import json

import numpy as np

from autograder import scenes
from autograder.checks import (
    CODE_NAMES,
    POSITION_TOL,
    cm,
    distances,
    nearest,
    point_codes,
    vec,
    voxel_precision,
    voxels,
)
from autograder.exercise import (
    CheckSpec,
    Exercise,
    OutputError,
    cloud_arrays,
    cloud_to_arrays,
    compare_ports,
    port_table,
    student_port,
)
from autograder.probe import refuse_forbidden_instance

# name: (scene, pixel type, scale, camera_pose connected)
SCENARIOS = {
    "camera_frame": ("cabinet", "32F", 1.0, False),
    "world_frame": ("cabinet", "32F", 1.0, True),
    "millimetres": ("clutter", "16U", 0.001, True),
}
SAMPLES = 1000
VOXEL = 0.01  # m, for comparing merged clouds


def scenario_input(inputs: dict, scenario: str, camera: str):
    """(depth (H, W) float32 or uint16, rgb (H, W, 3), X_WC (4, 4), intrinsics) of one camera
    in one scenario: the stored image with the scenario's dropouts applied."""
    scene, pixel_type, _, _ = SCENARIOS[scenario]
    depth = inputs[f"{scene}/{camera}/depth"].copy()
    if pixel_type == "16U":
        depth = scenes.to_depth16u(depth)
    flat = depth.reshape(-1)
    for kind, value in (("nan", np.nan), ("zero", 0)):
        key = f"dropouts/{scenario}/{camera}/{kind}"
        if key in inputs:
            flat[inputs[key]] = value
    return (
        depth,
        inputs[f"{scene}/{camera}/rgb"],
        inputs[f"{scene}/{camera}/X_WC"],
        inputs[f"{scene}/{camera}/intrinsics"],
    )


def _make_dropouts(seed: int = 2019) -> dict:
    """The pixels each scenario drops (NaN or zero depth), drawn with `seed` (the stored set's
    is public; a student's variant's is secret)."""
    rng = np.random.default_rng(seed)
    n = scenes.WIDTH * scenes.HEIGHT
    out = {}
    for camera in ("0", "1", "2"):
        perm = rng.permutation(n).astype(np.int32)
        out[f"dropouts/world_frame/{camera}/nan"] = np.sort(perm[: n // 100])
        out[f"dropouts/world_frame/{camera}/zero"] = np.sort(perm[n // 100 : n // 50])
        perm = rng.permutation(n).astype(np.int32)
        out[f"dropouts/millimetres/{camera}/zero"] = np.sort(perm[: n // 50])
    return out


# --- Models of the common mistakes (parent side) ------------------------------------------------
# Each model predicts the point of pixel index i from the inputs; the grader tries every
# combination and names the one that explains the student's cloud.

INTRINSICS = {
    "right": "",
    "fx_fy_swapped": "x uses fy and y uses fx; it is x = (u - cx) z / fx and y = (v - cy) z / fy",
    "u_v_swapped": "x and y are swapped: u is the column (x to the right), v the row (y down)",
    "half_pixel": (
        "the principal point is off by half a pixel: use camera_info.center_x() and "
        "center_y(), not width / 2 and height / 2"
    ),
    "no_principal_point": "subtract the principal point: x = (u - cx) z / fx, y = (v - cy) z / fy",
    "times_focal": "divide by the focal length, do not multiply: x = (u - cx) z / fx",
}
POSES = {
    "right": "",
    "ignored": "camera_pose is connected, but your points are still in the camera frame: "
    "return X_PC @ p_C",
    "transposed": "you rotated by the transpose of camera_pose's rotation: p_P = R_PC p_C + p_PC, "
    "with R_PC = X_PC.rotation().matrix(), not its transpose",
    "inverse": "you applied the inverse of camera_pose (X_CP instead of X_PC): p_P = X_PC @ p_C",
    "no_translation": "you rotated but did not translate: add X_PC.translation()",
    "no_rotation": "you translated but did not rotate: p_P = R_PC p_C + p_PC",
}
SCALES = {
    "right": "",
    "missing": "your depths are {inv:g} times too large: multiply the depth image by `scale` "
    "({scale:g} here, millimetres to metres); did you use the depth scale?",
    "divided": "you divided by the depth scale; multiply by it (z = scale * depth)",
}
ORDERS = {
    "right": "",
    "column_major": (
        "your points are in column order; point i must be pixel "
        "(u, v) = (i % width, i // width), row by row, as Drake orders them"
    ),
}


def model_points(
    depth_raw,
    idx,
    intrinsics,
    X,
    scale,
    pose_connected,
    intr="right",
    pose="right",
    scale_mode="right",
):
    """The (3, k) points of pixels `idx` (row-major indices) under the given mistakes."""
    w, h, fx, fy, cx, cy = (float(v) for v in intrinsics)
    u = (idx % int(w)).astype(float)
    v = (idx // int(w)).astype(float)
    d = depth_raw.reshape(-1)[idx].astype(float)
    z = {"right": d * scale, "missing": d, "divided": d / scale}[scale_mode]
    if intr == "fx_fy_swapped":
        fx, fy = fy, fx
    elif intr == "u_v_swapped":
        u, v = v, u
    elif intr == "half_pixel":
        cx, cy = w / 2, h / 2
    elif intr == "no_principal_point":
        cx, cy = 0.0, 0.0
    if intr == "times_focal":
        p = np.vstack([(u - cx) * z * fx, (v - cy) * z * fy, z])
    else:
        p = np.vstack([(u - cx) * z / fx, (v - cy) * z / fy, z])
    if not pose_connected:
        return p
    R, t = X[:3, :3], X[:3, 3:4]
    return {
        "right": R @ p + t,
        "ignored": p,
        "transposed": R.T @ p + t,
        "inverse": R.T @ (p - t),
        "no_translation": R @ p,
        "no_rotation": p + t,
    }[pose]


def column_major_index(idx, w, h):
    """The index at which a column-major cloud holds row-major pixel `idx`."""
    u, v = idx % w, idx // w
    return u * h + v


class DepthImageToPointCloudExercise(Exercise):
    name = "perception/depth_to_point_cloud"
    title = "From a depth image to a point cloud"
    student_object = "DepthImageToPointCloud"
    kind = "system"
    signature = (
        "DepthImageToPointCloud(camera_info, pixel_type=PixelType.kDepth32F, scale=1.0, "
        "fields=BaseField.kXYZs)"
    )
    forbidden = ("pydrake.perception.DepthImageToPointCloud",)
    input_sets = ("station_images", "depth_to_point_cloud")
    todo = (
        "write DepthImageToPointCloud's __init__ (declare the input ports depth_image, "
        "color_image and camera_pose and the output port point_cloud) and the method that "
        "computes point_cloud from them"
    )
    checks = (
        CheckSpec(
            "ports",
            1.0,
            "input ports depth_image (the depth image of the pixel type), "
            "color_image (ImageRgba8U), camera_pose (RigidTransform); output "
            "point_cloud (PointCloud)",
        ),
        CheckSpec("points", 3.0, "camera-frame points, one per pixel, within 0.1 mm"),
        CheckSpec(
            "invalid_depth",
            1.5,
            "NaN pixels become NaN points; too near (0) and too far "
            "(inf, or 65535 mm) become +inf points",
        ),
        CheckSpec("colors", 1.0, "each point has its pixel's RGB colour"),
        CheckSpec(
            "camera_pose",
            1.5,
            "with camera_pose connected, the points are in the parent frame: p_P = X_PC p_C",
        ),
        CheckSpec("depth_scale", 1.0, "16-bit millimetre depth images with scale 0.001"),
        CheckSpec(
            "diagram",
            1.0,
            "the merged cloud of the point-cloud pipeline with your System in place of Drake's",
        ),
    )
    notebook_timeout = 300.0
    probe_timeout = 30.0

    # --- inputs and references -----------------------------------------------------------------
    varies = True
    variant_note = (
        "the pixels whose depth is dropped are drawn per student; the station's camera "
        "images are the same for everyone"
    )

    def variant_inputs(self):
        from autograder.exercises.secrets import variant_secret

        return _make_dropouts(self.variant_seed(variant_secret()))

    def make_input_sets(self):
        return {
            "station_images": scenes.render_station_images,
            "depth_to_point_cloud": _make_dropouts,
        }

    def reference(self):
        from pydrake.perception import DepthImageToPointCloud

        return DepthImageToPointCloud

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        from pydrake.perception import BaseField
        from pydrake.systems.sensors import PixelType

        fields = BaseField.kXYZs | BaseField.kRGBs
        info = scenes.make_camera_info(inputs["cabinet/0/intrinsics"])
        pixel_types = {"32F": (PixelType.kDepth32F, 1.0), "16U": (PixelType.kDepth16U, 0.001)}

        def construct(label):
            pixel_type, scale = pixel_types[label]
            system = student(info, pixel_type=pixel_type, scale=scale, fields=fields)
            refuse_forbidden_instance(system, report)
            return port_table(system)

        for label in pixel_types:
            table = report.step(
                f"construct_{label}",
                functools.partial(construct, label),
                self.probe_timeout,
                gate_on_not_implemented=(label == "32F"),
            )
            if table is not None:
                report.info(f"ports_{label}", table)
            if report.data["gate"] or (label == "32F" and table is None):
                return
        for scenario in SCENARIOS:
            built = report.step(
                scenario,
                functools.partial(
                    self._run, student, inputs, scenario, report, pixel_types, fields
                ),
                self.probe_timeout,
            )
            if built is not None:
                report.step(
                    f"{scenario}_diagram",
                    functools.partial(self._merge, built, scenario, report),
                    self.probe_timeout,
                )

    def _run(self, student, inputs, scenario, report, pixel_types, fields):
        from pydrake.common.value import Value
        from pydrake.math import RigidTransform
        from pydrake.systems.framework import DiagramBuilder
        from pydrake.systems.perception import PointCloudConcatenation
        from pydrake.systems.primitives import ConstantValueSource
        from pydrake.systems.sensors import ImageDepth16U, ImageDepth32F, ImageRgba8U

        scene, label, scale, connected = SCENARIOS[scenario]
        pixel_type, _ = pixel_types[label]
        cameras = scenes.cameras_of(inputs, scene)
        builder = DiagramBuilder()
        concatenation = builder.AddNamedSystem("concatenation", PointCloudConcatenation(cameras))
        for camera in cameras:
            depth, rgb, X_WC, intrinsics = scenario_input(inputs, scenario, camera)
            h, w = depth.shape
            converter = builder.AddNamedSystem(
                f"converter_{camera}",
                student(
                    scenes.make_camera_info(intrinsics),
                    pixel_type=pixel_type,
                    scale=scale,
                    fields=fields,
                ),
            )
            depth_image = (ImageDepth16U if label == "16U" else ImageDepth32F)(w, h)
            depth_image.mutable_data[:, :, 0] = depth
            color_image = ImageRgba8U(w, h)
            color_image.mutable_data[:, :, :3] = rgb
            color_image.mutable_data[:, :, 3] = 255
            for port, value in (("depth_image", depth_image), ("color_image", color_image)) + (
                (("camera_pose", RigidTransform(X_WC)),) if connected else ()
            ):
                source = builder.AddSystem(ConstantValueSource(Value(value)))
                builder.Connect(source.get_output_port(), student_port(converter, "input", port))
            cloud = student_port(converter, "output", "point_cloud")
            builder.ExportOutput(cloud, f"cloud_{camera}")
            builder.Connect(cloud, concatenation.GetInputPort(f"point_cloud_CiSi_{camera}"))
            X_FC = RigidTransform() if connected else RigidTransform(X_WC)
            pose = builder.AddSystem(ConstantValueSource(Value(X_FC)))
            builder.Connect(pose.get_output_port(), concatenation.GetInputPort(f"X_FCi_{camera}"))
        builder.ExportOutput(concatenation.GetOutputPort("point_cloud_FS"), "merged")
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        arrays = {}
        for camera in cameras:
            arrays.update(cloud_to_arrays(camera, _cloud(diagram, context, f"cloud_{camera}")))
        report.save(scenario, arrays)
        return diagram, context

    def _merge(self, built, scenario, report):
        diagram, context = built
        report.save(
            f"{scenario}_diagram", cloud_to_arrays("merged", _cloud(diagram, context, "merged"))
        )

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        inputs = self.inputs()
        refs = {}
        for label in ("32F", "16U"):
            refs[f"ports_{label}"] = np.array(json.dumps(outputs.info(f"ports_{label}")))
        rng = np.random.default_rng(0)
        for scenario, (scene, *_rest) in SCENARIOS.items():
            arrays = outputs.arrays(scenario)
            for camera in scenes.cameras_of(inputs, scene):
                xyz, rgb = cloud_arrays(arrays, camera)
                code = point_codes(xyz)
                valid = np.flatnonzero(code == 0)
                idx = np.sort(rng.choice(valid, size=min(SAMPLES, valid.size), replace=False))
                refs[f"{scenario}/{camera}/code"] = code
                refs[f"{scenario}/{camera}/idx"] = idx.astype(np.int32)
                refs[f"{scenario}/{camera}/xyz"] = xyz[:, idx].astype(np.float32)
                refs[f"{scenario}/{camera}/rgb"] = rgb[:, idx]
            xyz, rgb = cloud_arrays(outputs.arrays(f"{scenario}_diagram"), "merged")
            finite = np.flatnonzero(np.all(np.isfinite(xyz), axis=0))
            pick = np.sort(rng.choice(finite, size=min(2 * SAMPLES, finite.size), replace=False))
            refs[f"{scenario}/merged/n_finite"] = np.array(finite.size)
            refs[f"{scenario}/merged/xyz"] = xyz[:, pick].astype(np.float32)
            refs[f"{scenario}/merged/voxels"] = voxels(xyz, VOXEL)
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results = [self._grade_ports(outputs, refs)]
        clouds, errors = {}, {}
        construct = outputs.step("construct_32F")
        for scenario, (scene, label, *_rest) in SCENARIOS.items():
            step = outputs.step(scenario)
            built = outputs.step(f"construct_{label}")
            if step["status"] == "missing" and "ok" not in (construct["status"], built["status"]):
                errors[scenario] = (
                    f"{scenario}: not run, because constructing your System "
                    f"failed: {built['error'] or construct['error']}"
                )
                continue
            if step["status"] != "ok":
                errors[scenario] = _step_problem(scenario, step)
                continue
            try:
                arrays = outputs.arrays(scenario)
                clouds[scenario] = {}
                for camera in scenes.cameras_of(inputs, scene):
                    try:
                        clouds[scenario][camera] = cloud_arrays(arrays, camera)
                    except OutputError as e:
                        clouds[scenario][camera] = str(e)
            except OutputError as e:
                errors[scenario] = f"{scenario}: {e}"
        results.append(
            self._grade_positions("points", "camera_frame", clouds, errors, refs, inputs)
        )
        results.append(self._grade_invalid(clouds, errors, refs, inputs))
        results.append(self._grade_colors(clouds, errors, refs, inputs))
        results.append(
            self._grade_positions("camera_pose", "world_frame", clouds, errors, refs, inputs)
        )
        results.append(
            self._grade_positions("depth_scale", "millimetres", clouds, errors, refs, inputs)
        )
        results.append(self._grade_diagram(outputs, refs, inputs))
        return results

    def _grade_ports(self, outputs, refs):
        fractions, problems = [], []
        for label, what in (("32F", "pixel_type=kDepth32F"), ("16U", "pixel_type=kDepth16U")):
            reference = json.loads(str(refs[f"ports_{label}"]))
            step = outputs.step(f"construct_{label}")
            if step["status"] != "ok":
                fractions.append(0.0)
                problems.append(f"constructing it with {what} failed: {step['error']}")
                continue
            fraction, p = compare_ports(outputs.info(f"ports_{label}"), reference)
            fractions.append(fraction)
            problems += [f"with {what}: {x}" for x in p]
        feedback = "; ".join(problems) if problems else "all ports as Drake's"
        return self.result("ports", float(np.mean(fractions)), feedback)

    def _grade_positions(self, check, scenario, clouds, errors, refs, inputs):
        """Points of `scenario` at the sampled pixels against the reference: full credit within
        0.1 mm, half within 1 cm. `camera_pose` also accepts points that are X_WC times the
        student's own camera-frame points (so a wrong intrinsic costs `points`, not this), and
        `depth_scale` grades the distance from the camera only (within 1 %)."""
        if scenario in errors:
            return self.result(check, 0.0, f"Not graded: {errors[scenario]}")
        scene, label, scale, connected = SCENARIOS[scenario]
        fractions, worst, notes, diagnoses = [], None, [], []
        for camera, cloud in clouds[scenario].items():
            idx = refs[f"{scenario}/{camera}/idx"].astype(np.int64)
            ref = refs[f"{scenario}/{camera}/xyz"].astype(float)
            n = refs[f"{scenario}/{camera}/code"].size
            if isinstance(cloud, str):
                fractions.append(0.0)
                notes.append(f"camera '{camera}': {cloud}")
                continue
            xyz = cloud[0]
            if xyz.shape[1] != n:
                # Not one point per pixel: half credit for the reference points that are there.
                fractions.append(0.5 * float(np.mean(nearest(ref, xyz) <= POSITION_TOL)))
                notes.append(
                    f"camera '{camera}': your cloud has {xyz.shape[1]} points; it must "
                    f"have one per pixel ({n}), invalid pixels included (as +inf or "
                    "NaN), row by row"
                )
                continue
            mine = xyz[:, idx]
            d = distances(mine, ref)
            score = np.where(d <= POSITION_TOL, 1.0, np.where(d <= 0.01, 0.5, 0.0))
            X = scenario_input(inputs, scenario, camera)[2]
            if check == "camera_pose":
                own = clouds.get("camera_frame", {}).get(camera)
                if own is not None and not isinstance(own, str) and own[0].shape[1] == n:
                    expected = X[:3, :3] @ own[0][:, idx] + X[:3, 3:4]
                    d_own = distances(mine, expected)
                    score = np.maximum(
                        score,
                        d_own
                        <= POSITION_TOL
                        * np.maximum(1.0, np.abs(expected).max(axis=0, initial=1.0)),
                    )
            diagnosis = ""
            if np.mean(d <= POSITION_TOL) < 0.999:
                fit, combo = self._best_model(xyz, idx, scenario, camera, inputs)
                diagnosis = self._advice(combo, scale) if fit >= 0.9 else ""
                diagnoses.append(diagnosis)
                if check == "depth_scale" and combo is not None and combo[3] == "right":
                    # The scale is right; the points are off for another reason (graded by
                    # the other checks).
                    score = np.maximum(score, fit)
            fractions.append(float(np.mean(score)))
            k = int(np.argmax(d))
            if d[k] > POSITION_TOL and (worst is None or d[k] > worst[0]):
                worst = (d[k], camera, int(idx[k]), mine[:, k], ref[:, k])
        fraction = float(np.mean(fractions))
        if fraction >= 1.0 and worst is None:
            return self.result(
                check, 1.0, f"all sampled points within {POSITION_TOL * 1000:g} mm of the reference"
            )
        lines = [
            f"{scenario} scenario: {100 * fraction:.1f} % credit (a point within "
            f"{POSITION_TOL * 1000:g} mm of the reference counts 1, within 1 cm 1/2)"
        ]
        if check == "camera_pose" and fraction >= 1.0:
            lines = [
                "camera_pose is applied right (your world-frame points are X_PC times your "
                "camera-frame points), but the points themselves are off: see `points`"
            ]
        if check == "depth_scale" and fraction >= 1.0:
            lines = [
                "the depth scale is applied right, but the points are off for another "
                "reason: see the other checks"
            ]
        lines += notes
        if worst is not None and fraction < 1.0:
            d, camera, i, mine, theirs = worst
            w = int(scenes.WIDTH)
            lines.append(
                f"point {i} of camera '{camera}' (pixel u={i % w}, v={i // w}) is "
                f"{cm(d)} from the reference: yours {vec(mine)}, reference "
                f"{vec(theirs)}"
            )
        found = [x for x in diagnoses if x]
        if found and fraction < 1.0:
            lines.append(max(set(found), key=found.count))
        elif diagnoses and fraction < 1.0:
            lines.append(
                "your points match none of the common mistakes the grader knows; "
                "compare with p_C = ((u - cx) z / fx, (v - cy) z / fy, z), z = scale * "
                "depth" + (", then p_P = X_PC p_C" if connected else "")
            )
        return self.result(check, fraction, "\n".join(lines))

    def _best_model(self, xyz, idx, scenario, camera, inputs):
        """(fit, (order, intrinsics, pose, scale)) of the combination of mistakes that best
        explains the student's points at pixels `idx` (fit: the fraction within 0.1 %)."""
        scene, label, scale, connected = SCENARIOS[scenario]
        depth, _, X, intrinsics = scenario_input(inputs, scenario, camera)
        w, h = int(intrinsics[0]), int(intrinsics[1])
        best = (0.0, None)
        for order, intr, pose, sc in itertools.product(
            ORDERS,
            INTRINSICS,
            POSES if connected else ["right"],
            SCALES if label == "16U" else ["right"],
        ):
            if (order, intr, pose, sc) == ("right", "right", "right", "right"):
                continue
            mine = xyz[:, column_major_index(idx, w, h)] if order == "column_major" else xyz[:, idx]
            model = model_points(depth, idx, intrinsics, X, scale, connected, intr, pose, sc)
            with np.errstate(invalid="ignore"):
                tol = 1e-3 * np.maximum(1.0, np.linalg.norm(model, axis=0))
                fit = float(np.mean(distances(mine, model) <= tol))
            if fit > best[0]:
                best = (fit, (order, intr, pose, sc))
        return best

    @staticmethod
    def _advice(combo, scale) -> str:
        order, intr, pose, sc = combo
        advice = [
            ORDERS[order],
            INTRINSICS[intr],
            POSES[pose],
            SCALES[sc].format(inv=1 / scale, scale=scale),
        ]
        text = "; ".join(a for a in advice if a)
        return "Likely mistake: " + text + ("" if text.endswith("?") else ".")

    def _grade_invalid(self, clouds, errors, refs, inputs):
        right, total, lines, graded = 0, 0, [], 0
        for scenario, (scene, label, _scale, _connected) in SCENARIOS.items():
            if scenario in errors:
                lines.append(f"{scenario} not graded: {errors[scenario]}")
                total += sum(
                    int(np.count_nonzero(refs[f"{scenario}/{c}/code"]))
                    for c in scenes.cameras_of(inputs, scene)
                )
                continue
            for camera, cloud in clouds[scenario].items():
                ref_code = refs[f"{scenario}/{camera}/code"]
                if isinstance(cloud, str) or cloud[0].shape[1] != ref_code.size:
                    total += int(np.count_nonzero(ref_code))
                    continue
                graded += 1
                code = point_codes(cloud[0])
                depth = scenario_input(inputs, scenario, camera)[0].reshape(-1)
                invalid = ref_code != 0
                # A valid pixel the student made invalid counts against them too.
                wrong_valid = (ref_code == 0) & (code != 0)
                total += int(invalid.sum()) + int(wrong_valid.sum())
                right += int(np.sum(code[invalid] == ref_code[invalid]))
                for k in np.flatnonzero((invalid & (code != ref_code)) | wrong_valid)[:1]:
                    lines.append(
                        _invalid_advice(
                            depth[k], label, code[k], ref_code[k], camera, int(k), cloud[0][:, k]
                        )
                    )
        fraction = right / total if total else 0.0
        if not graded:
            fraction = 0.0
        head = (
            f"{100 * fraction:.1f} % of the invalid pixels handled as Drake does "
            "(NaN -> NaN point; 0 and inf or 65535 -> +inf point)"
        )
        return self.result("invalid_depth", fraction, "\n".join([head] + sorted(set(lines))[:4]))

    def _grade_colors(self, clouds, errors, refs, inputs):
        if "camera_frame" in errors:
            return self.result("colors", 0.0, f"Not graded: {errors['camera_frame']}")
        fractions, lines = [], []
        for camera, cloud in clouds["camera_frame"].items():
            if isinstance(cloud, str):
                fractions.append(0.0)
                lines.append(f"camera '{camera}': {cloud}")
                continue
            xyz, rgb = cloud
            idx = refs[f"camera_frame/{camera}/idx"].astype(np.int64)
            ref = refs[f"camera_frame/{camera}/rgb"]
            if rgb is None:
                fractions.append(0.0)
                lines.append(
                    "your cloud has no colours: create it with the `fields` the "
                    "constructor was given (BaseField.kXYZs | BaseField.kRGBs here) and "
                    "fill mutable_rgbs() from the color image's first three channels"
                )
                continue
            if rgb.shape[1] != refs[f"camera_frame/{camera}/code"].size:
                fractions.append(0.0)
                lines.append(f"camera '{camera}': one colour per pixel expected")
                continue
            mine = rgb[:, idx]
            ok = np.all(mine == ref, axis=0)
            fractions.append(float(np.mean(ok)))
            if not ok.all():
                lines.append(_color_advice(mine, ref, inputs, camera))
        fraction = float(np.mean(fractions))
        if fraction >= 1.0:
            return self.result("colors", 1.0, "all sampled colours exact")
        return self.result(
            "colors",
            fraction,
            "\n".join(
                [f"{100 * fraction:.1f} % of the sampled colours exact"] + sorted(set(lines))
            ),
        )

    def _grade_diagram(self, outputs, refs, inputs):
        parts, lines = [], []
        for scenario in ("camera_frame", "millimetres"):
            step = outputs.step(f"{scenario}_diagram")
            if outputs.step(scenario)["status"] != "ok":
                parts.append(0.0)
                lines.append(f"{scenario}: not run, because your System failed on this scenario")
                continue
            if step["status"] != "ok":
                parts.append(0.0)
                lines.append(_step_problem(f"{scenario} (the merged cloud)", step))
                continue
            try:
                xyz, _ = cloud_arrays(outputs.arrays(f"{scenario}_diagram"), "merged")
            except OutputError as e:
                parts.append(0.0)
                lines.append(f"{scenario}: the merged cloud: {e}")
                continue
            finite = xyz[:, np.all(np.isfinite(xyz), axis=0)]
            n_ref = int(refs[f"{scenario}/merged/n_finite"])
            recall = float(np.mean(nearest(refs[f"{scenario}/merged/xyz"], finite) <= POSITION_TOL))
            precision = voxel_precision(voxels(finite, VOXEL), refs[f"{scenario}/merged/voxels"])
            count = min(finite.shape[1], n_ref) / max(finite.shape[1], n_ref, 1)
            parts.append((recall + precision + count) / 3)
            if parts[-1] < 1.0:
                lines.append(
                    f"{scenario}: the merged cloud has {finite.shape[1]} finite points "
                    f"(reference {n_ref}); {100 * recall:.1f} % of the reference's sampled "
                    f"points are in it, {100 * precision:.1f} % of its points lie where the "
                    "reference has points"
                )
        fraction = float(np.mean(parts))
        if fraction >= 1.0:
            return self.result("diagram", 1.0, "the pipeline's merged cloud matches the reference")
        return self.result("diagram", fraction, "\n".join(lines))


def _cloud(diagram, context, port):
    from pydrake.perception import PointCloud

    value = diagram.GetOutputPort(port).Eval(context)
    if not isinstance(value, PointCloud):
        raise TypeError(f"point_cloud's value is a {type(value).__name__}, not a PointCloud")
    return value


def _step_problem(name, step) -> str:
    if step["status"] == "timeout":
        return f"{name}: your System {step['error']} (the limit is per scenario)"
    if step["status"] == "missing":
        return f"{name}: {step['error']}"
    hint = ""
    if "camera_pose" in step["error"] and "not connected" in step["error"]:
        hint = (
            " - when camera_pose is not connected, the cloud stays in the camera frame: "
            "check `port.HasValue(context)` before you Eval it"
        )
    return f"{name}: running your System raised {step['error']}{hint}"


def _invalid_advice(depth, label, code, ref_code, camera, k, point) -> str:
    w = scenes.WIDTH
    where = f"pixel (u={k % w}, v={k // w}) of camera '{camera}'"
    if ref_code == 0:
        return f"{where} has a valid depth ({depth:g}) but your point is {CODE_NAMES[int(code)]}"
    if ref_code == 2:
        what = "is NaN"
    elif label == "16U":
        what = (
            "is 0 (kTooClose: no return)" if depth == 0 else "is 65535 (kTooFar: beyond the range)"
        )
    else:
        what = "is 0 (kTooClose)" if depth == 0 else "is +inf (kTooFar: beyond the range)"
    return (
        f"{where} {what}: its point must be {CODE_NAMES[int(ref_code)]}, yours is "
        f"{vec(point) if code == 0 else CODE_NAMES[int(code)]}"
        + (" - check for the invalid values before you scale the depth" if code == 0 else "")
    )


def _color_advice(mine, ref, inputs, camera) -> str:
    if np.all(mine == ref[::-1]):
        return "your colours are in BGR order; rgbs are red, green, blue (channels 0, 1, 2)"
    if np.all(mine == 255) or np.all(mine == 0):
        return "all your colours are the same; copy color_image.data[v, u, :3] into the rgbs"
    if np.mean(np.all(mine == ref, axis=0)) < 0.2:
        return (
            "your colours do not belong to the points' pixels; point i's colour is "
            "color_image.data[i // width, i % width, :3]"
        )
    return "some colours differ from the image's"


EXERCISE = DepthImageToPointCloudExercise()
