"""Exercise perception/pnp: keypoints to pose (PnP), the function the DOPE-style estimator is
built around (thesis 4.2.3).

The student writes `solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5)`:
from the pixels (u, v) of the 9 keypoints of object `name` (its cuboid's 8 corners and centroid,
`cuboid_points(name)`; NaN where not found, some wrong), the camera's intrinsics, the pose X_CO
of the object in the camera frame (a RigidTransform), or None when fewer than `min_keypoints`
are found or fewer than `min_inliers` agree with one pose. The library's `solve_pose` is the
reference (it returns X_CO with its inlier count and error; the reference here returns its X_CO
only); the student's may not call it, but may call OpenCV's solvePnP and solvePnPRansac.

Problems (seeded: `pnp_problems.make_problems`; a student's variant draws its own), by group
(each group one check): an object of the six at a random pose 0.5-1.4 m in front of a random
camera (three image sizes, random focal lengths and principal points), its keypoints projected
with pixel noise;
- `clean`: all 9 keypoints found;
- `missing`: 5 to 7 found (the others NaN), one with min_keypoints=5;
- `outliers`: one or two keypoints far off, or two corners' keypoints swapped;
- `too_few`: None expected: 4 or 5 found (min_keypoints=6), 7 found with min_keypoints=8, and 7
  found of which 2 are far off with min_inliers=6 (only 5 agree; OpenCV's RANSAC itself gives
  up below 5).
Every problem is checked when it is made: the course's solve_pose recovers the pose (or gives
None where None is expected), and so do other sound settings of RANSAC (OTHER_SOLVERS), else
it is drawn again. A pose is scored by its translation and rotation errors (up to the object's
shape symmetries) against the truth, beside the course's.

The estimator (`estimator`): DopePoseEstimator with the student's function as its
`pose_solver`, on camera 0's stored 640 x 480 images of integration/pose_estimator_swap's two
cabinet scenes (its input set; the network runs once per image): per object, the student's
pose must agree with the network's keypoints (as many within the course's outlier threshold as
agree with the course's pose, less SLACK), and no pose where the keypoints agree with none.
The reference-time `reduce` stores what the checks need (the truth, the keypoints, the cuboids,
the shape symmetries, the course's least-squares model of no outlier rejection), so the grader's
side needs numpy only.
"""

from __future__ import annotations

import numpy as np

from autograder.checks import cm
from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.pnp_problems import (
    COMMON_SEED,
    DEFAULTS,
    GROUPS,
    OBJECTS,
    R_FULL,
    R_ZERO,
    T_FULL,
    T_ZERO,
    agreeing,
    group_of,
    make_problems,
    pose_errors,
    problem_names,
    spec_of,
    symmetries,
)
from autograder.exercises.pnp_problems import invert as _invert
from autograder.exercises.pnp_problems import ramp as _ramp
from autograder.exercises.pnp_problems import valid_pose as _valid_pose
from autograder.exercises.pose_estimator_swap import SCENES as IMAGES

PROBLEM_SET = "pnp"
IMAGE_SET = "pose_estimator_swap"  # camera 0's images of its scenes, and the camera
PROBLEM_SECONDS = 10.0
ESTIMATOR_SECONDS = 45.0  # s: an image (the first loads the network)
MAX_BUNDLE = 64
# Of the problems with a pose to find, the share a function must return one for, for its Nones
# to count (a function that always returns None earns nothing).
MIN_ANSWERED = 0.5
SLACK = 2  # keypoints: a pose in the estimator may agree with this many fewer than the course's


MISTAKES = {
    "swapped": "your keypoints are in (row, column) order: OpenCV, like the camera model, takes "
    "pixels as (u, v) = (column, row), which is how `keypoints` holds them: pass them as they "
    "are, keypoints[found], not keypoints[found][:, ::-1]",
    "inverse": "you return X_OC, the camera in the object's frame: solvePnP's rvec and tvec "
    "map object points into the camera frame, p_C = R p_O + t, so they are X_CO itself; do not "
    "invert it",
    "transposed": "your rotation is transposed: cv2.Rodrigues(rvec)[0] is R_CO, use it as it "
    "is (RotationMatrix(R), not R.T)",
    "no_ransac": "no outlier rejection: your pose fits every keypoint, the wrong ones too; use "
    "cv2.solvePnPRansac (with a reprojection threshold of a few pixels) and refine on its "
    "inliers",
    "dlt": "OpenCV's default method, SOLVEPNP_ITERATIVE (solvePnP's and solvePnPRansac's), "
    "starts from a guess (DLT) that needs at least 6 points: pass flags=cv2.SOLVEPNP_EPNP (or "
    "SOLVEPNP_SQPNP), which works from 4 (RANSAC's consensus from 5)",
    "nan": "the keypoints not found are NaN, and OpenCV cannot use them: keep only the found "
    "rows (np.isfinite(keypoints).all(axis=1)) of the keypoints and of cuboid_points(name)",
    "count": "you return a pose from fewer keypoints than min_keypoints (the argument, not a "
    "number of your own): count the found keypoints first and return None when there are "
    "fewer",
    "inliers": "you return a pose that fewer than min_inliers keypoints agree with: RANSAC's "
    "inliers are the keypoints that agree; return None when there are fewer than min_inliers",
}


# --- The exercise -------------------------------------------------------------------------------


class PnpExercise(Exercise):
    name = "perception/pnp"
    title = "Keypoints to pose: the perspective-n-point problem"
    student_object = "solve_pose"
    kind = "function"
    signature = (
        "solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5) -> "
        "RigidTransform X_CO or None"
    )
    forbidden = ("manipulation.perception.dope.estimator.solve_pose",)
    input_sets = (PROBLEM_SET, IMAGE_SET)
    varies = True
    heavy_variant = True  # its references run the network: made in a child process
    variant_note = (
        "the keypoint problems are drawn per student (the object, its pose, the camera, the "
        "noise, which keypoints are missing or wrong); the estimator's two images are the same "
        "for everyone"
    )
    todo = (
        "write solve_pose: keep the found keypoints (not NaN) and their cuboid points, return "
        "None if there are fewer than min_keypoints, solve the PnP problem robustly (RANSAC) "
        "with the camera's intrinsic matrix, return None if fewer than min_inliers agree, and "
        "return X_CO as a RigidTransform"
    )
    checks = (
        CheckSpec(
            "signature",
            1.0,
            "solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5), "
            "returning a RigidTransform or None",
        ),
        CheckSpec(
            "clean",
            2.0,
            "all 9 keypoints with pixel noise: X_CO as close to the true pose as the course's "
            "(within 5 mm and 1 degree more; up to the shape's symmetries)",
        ),
        CheckSpec("missing", 1.5, "5 to 7 keypoints found, the others NaN: X_CO"),
        CheckSpec("outliers", 2.0, "one or two keypoints far off, or two corners swapped: X_CO"),
        CheckSpec(
            "too_few",
            1.5,
            "None where fewer than min_keypoints are found or fewer than min_inliers agree "
            "(from a function that finds the other poses)",
        ),
        CheckSpec(
            "estimator",
            2.0,
            "in DopePoseEstimator on two stored images: poses that agree with the network's "
            "keypoints as the course's do, and None where none does",
        ),
    )
    notebook_timeout = 300.0
    probe_timeout = PROBLEM_SECONDS

    # --- inputs and references -----------------------------------------------------------------
    def make_input_sets(self):
        return {PROBLEM_SET: lambda: make_problems(COMMON_SEED)[0]}

    def _seed(self) -> int:
        if self.variant is None:
            return COMMON_SEED
        from autograder.exercises.secrets import variant_secret

        return self.variant_seed(variant_secret())

    def variant_inputs(self):
        return make_problems(self._seed())[0]

    def reference(self):
        from manipulation.perception.dope import estimator

        def solve_pose(name, keypoints, camera_info, min_keypoints=6, min_inliers=5):
            found = estimator.solve_pose(name, keypoints, camera_info, min_keypoints, min_inliers)
            return None if found is None else found[0]

        return solve_pose

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        accepts = report.step("signature", lambda: self._signature(student, report), 5.0)
        accepts = accepts or {}
        for k, name in enumerate(problem_names()):
            report.step(
                f"problem/{name}",
                lambda name=name: self._problem(student, inputs, name, accepts, report),
                PROBLEM_SECONDS,
                gate_on_not_implemented=(k == 0),
            )
            if report.data["gate"]:
                return
        shared = {}  # one estimator (and one load of the network) for both images
        for scene in IMAGES:
            report.step(
                f"estimator/{scene}",
                lambda scene=scene: self._estimator(student, inputs, scene, report, shared),
                ESTIMATOR_SECONDS,
            )

    @staticmethod
    def _signature(student, report) -> dict:
        """Which of the keyword arguments the function takes (the probe passes only those)."""
        import inspect

        try:
            parameters = list(inspect.signature(student).parameters.values())
        except (TypeError, ValueError):
            parameters = []
        positional = [
            p
            for p in parameters
            if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.VAR_POSITIONAL)
        ]
        names = {p.name: p for p in parameters}
        var_keyword = any(p.kind == p.VAR_KEYWORD for p in parameters)
        info = {
            "parameters": [p.name for p in parameters][:20],
            "positional": len(positional) >= 3
            or any(p.kind == p.VAR_POSITIONAL for p in positional),
            "defaults": {},
        }
        accepts = {}
        for key in DEFAULTS:
            accepts[key] = key in names or var_keyword
            if key in names:
                default = names[key].default
                info["defaults"][key] = (
                    None if default is inspect.Parameter.empty else repr(default)[:40]
                )
        info["accepts"] = accepts
        report.info("signature", info)
        return accepts

    @staticmethod
    def _camera(intrinsics):
        from autograder.scenes import make_camera_info

        return make_camera_info(intrinsics)

    def _problem(self, student, inputs, name, accepts, report):
        from pydrake.math import RigidTransform

        key = f"problem/{name}"
        min_keypoints, min_inliers = (int(v) for v in inputs[f"{key}/arguments"])
        arguments = {"min_keypoints": min_keypoints, "min_inliers": min_inliers}
        arguments = {k: v for k, v in arguments.items() if accepts.get(k, True)}
        X = student(
            str(inputs[f"{key}/object"]),
            np.array(inputs[f"{key}/keypoints"], dtype=float),
            self._camera(inputs[f"{key}/intrinsics"]),
            **arguments,
        )
        report.info(f"returned/{name}", type(X).__name__[:60])
        if X is None:
            report.save(key.replace("/", "__"), {"none": np.array(1)})
            return
        if not isinstance(X, RigidTransform):
            raise TypeError(
                f"solve_pose must return X_CO as a RigidTransform (or None), not a "
                f"{type(X).__name__}"
                + (": return the pose alone, not a tuple" if isinstance(X, tuple) else "")
            )
        report.save(key.replace("/", "__"), {"X": X.GetAsMatrix4()})

    def _estimator(self, student, inputs, scene, report, shared):
        """DopePoseEstimator with the student's function as its pose_solver on one image: its
        bundle, and the keypoints it solved for (the network runs once per image)."""
        from pydrake.math import RigidTransform
        from pydrake.systems.sensors import ImageRgba8U

        from manipulation.perception.dope.estimator import DopePoseEstimator

        calls = shared.setdefault("calls", [])
        calls.clear()
        if "estimator" not in shared:

            def recorded(name, keypoints, camera_info, **kwargs):
                calls.append((str(name), np.array(keypoints, dtype=float)))
                return student(name, keypoints, camera_info, **kwargs)

            shared["estimator"] = DopePoseEstimator(
                self._camera(inputs["camera/intrinsics"]),
                RigidTransform(inputs["camera/X_WC"]),
                pose_solver=recorded,
            )
        estimator = shared["estimator"]
        rgb = inputs[f"{scene}/rgb"]
        image = ImageRgba8U(rgb.shape[1], rgb.shape[0])
        image.mutable_data[:, :, :3] = rgb
        image.mutable_data[:, :, 3] = 255
        context = estimator.CreateDefaultContext()
        estimator.GetInputPort("rgb_image").FixValue(context, image)
        bundle = estimator.GetOutputPort("pose_bundle").Eval(context)
        names, poses = [], []
        for name, X in list(bundle.items())[:MAX_BUNDLE]:
            names.append(str(name)[:100])
            poses.append(X.GetAsMatrix4())
        report.info(f"estimator/{scene}/names", names)
        report.info(f"estimator/{scene}/called", [n for n, _ in calls][:MAX_BUNDLE])
        report.save(
            f"estimator__{scene}",
            {
                "poses": np.array(poses, dtype=float).reshape(-1, 4, 4),
                "keypoints": np.array([k for _, k in calls], dtype=float).reshape(-1, 9, 2),
            },
        )

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        import cv2

        from manipulation.perception.dope.estimator import outlier_threshold, reprojection_fit
        from manipulation.perception.dope.keypoints import cuboid_points, intrinsic_matrix

        inputs = self.inputs()
        refs = dict(make_problems(self._seed())[1])
        for name in OBJECTS:
            signs, about_y = symmetries(name)
            refs[f"symmetry/{name}"] = signs
            refs[f"about_y/{name}"] = np.array(about_y)
            refs[f"cuboid/{name}"] = cuboid_points(name)
        for name in problem_names():
            X, problem = _load_problem(outputs, name)
            if problem:
                raise RuntimeError(f"the reference failed on {name}: {problem}")
            refs[f"reference/{name}"] = np.full((4, 4), np.nan) if X is None else X
            # The model of no outlier rejection: least squares on every found keypoint.
            key = f"problem/{name}"
            keypoints = inputs[f"{key}/keypoints"]
            found = np.isfinite(keypoints).all(axis=1)
            obj = str(inputs[f"{key}/object"])
            K = intrinsic_matrix(self._camera(inputs[f"{key}/intrinsics"]))
            ok, rvec, tvec = cv2.solvePnP(
                cuboid_points(obj)[found], keypoints[found], K, None, flags=cv2.SOLVEPNP_EPNP
            )
            rvec, tvec = cv2.solvePnPRefineLM(
                cuboid_points(obj)[found], keypoints[found], K, None, rvec, tvec
            )
            model = np.eye(4)
            model[:3, :3], model[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
            refs[f"model/no_ransac/{name}"] = model
        camera = self._camera(inputs["camera/intrinsics"])
        X_CW = _invert(inputs["camera/X_WC"])
        for scene in IMAGES:
            bundle, keypoints, problem = _load_estimator(outputs, scene)
            if problem:
                raise RuntimeError(f"the reference failed on {scene}: {problem}")
            for name, kp in keypoints.items():
                found = np.isfinite(kp).all(axis=1)
                refs[f"{scene}/keypoints/{name}"] = kp
                refs[f"{scene}/threshold/{name}"] = np.array(
                    outlier_threshold(kp[found]) if found.any() else 0.0
                )
                if name in bundle:
                    from pydrake.math import RigidTransform

                    X_CO = X_CW @ bundle[name]
                    refs[f"{scene}/X_CO/{name}"] = X_CO
                    refs[f"{scene}/agreeing/{name}"] = np.array(
                        reprojection_fit(name, RigidTransform(X_CO), kp, camera)[0]
                    )
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        poses = {}
        problems = {}
        for name in problem_names():
            poses[name], problems[name] = _load_problem(outputs, name)
        results = [self._grade_signature(outputs, problems)]
        verdicts = {
            name: self._judge(name, poses[name], problems[name], refs, inputs)
            for name in problem_names()
        }
        # A None counts only from a function that returns poses where they can be found.
        expected = [n for n in problem_names() if spec_of(n)[3] == "pose"]
        answered = float(np.mean([poses[n] is not None for n in expected]))
        for group in GROUPS:
            results.append(self._grade_group(group, verdicts, answered))
        results.append(self._grade_estimator(outputs, refs, inputs))
        return results

    def _grade_signature(self, outputs, problems):
        info = outputs.info("signature")
        if not isinstance(info, dict):
            return self.result(
                "signature",
                0.0,
                f"the grader could not read your function's signature: "
                f"{outputs.step('signature')['error']}",
            )
        parts, lines = [], []
        parameters = info.get("parameters")
        parameters = parameters[:20] if isinstance(parameters, list) else []
        parts.append(bool(info.get("positional")))
        if not parts[-1]:
            lines.append(
                "solve_pose takes the object's name, the keypoints and the camera_info as its "
                f"first three arguments (yours: {', '.join(map(str, parameters))[:200]})"
            )
        defaults = info.get("defaults") if isinstance(info.get("defaults"), dict) else {}
        for key, value in DEFAULTS.items():
            parts.append(_number(defaults.get(key)) == value)
            if not parts[-1]:
                lines.append(
                    f"solve_pose takes the keyword argument {key}={value} (the estimator passes "
                    f"{key}; yours: "
                    + (f"{key}={str(defaults[key])[:40]}" if defaults.get(key) else "none")
                    + ")"
                )
        wrong = [n for n, p in problems.items() if "RigidTransform (or None)" in p]
        parts.append(not wrong)
        if wrong:
            returned = str(outputs.info(f"returned/{wrong[0]}", "?"))[:60]
            lines.append(
                f"solve_pose returned a {returned} (in {len(wrong)} problems): return X_CO as a "
                "RigidTransform, or None"
                + (
                    ", not a tuple (the course's solve_pose adds the inliers and the error; yours "
                    "returns the pose alone)"
                    if returned == "tuple"
                    else ""
                )
            )
        fraction = float(np.mean(parts))
        if fraction >= 1:
            return self.result("signature", 1.0, "the signature and the return type are right")
        return self.result("signature", fraction, "\n".join(lines))

    def _judge(self, name, X, problem, refs, inputs) -> dict:
        """{fraction, line, mistake} of one problem."""
        key = f"problem/{name}"
        obj = str(inputs[f"{key}/object"])
        keypoints = np.asarray(inputs[f"{key}/keypoints"], float)
        found = int(np.isfinite(keypoints).all(axis=1).sum())
        min_keypoints, min_inliers = (int(v) for v in inputs[f"{key}/arguments"])
        expected = spec_of(name)[3]
        arguments = [
            f"{k}={v}"
            for k, v in zip(DEFAULTS, (min_keypoints, min_inliers), strict=True)
            if v != DEFAULTS[k]
        ]
        what = f"{name} ({obj}, {found} of 9 keypoints found{''.join(', ' + a for a in arguments)})"
        if problem:
            mistake = "count" if expected == "none" and found < min_keypoints else ""
            return {"fraction": 0.0, "line": f"{what}: {problem}", "mistake": mistake}
        if expected == "none":
            if X is None:
                return {"fraction": 1.0, "line": "", "mistake": ""}
            wrong = {"one_off": 1, "two_off": 2}.get(spec_of(name)[1], 0)
            why = (
                f"only {found} keypoints are found (min_keypoints={min_keypoints})"
                if found < min_keypoints
                else f"only {found - wrong} of the {found} found keypoints agree with one pose "
                f"(min_inliers={min_inliers})"
            )
            return {
                "fraction": 0.0,
                "line": f"{what}: you returned a pose; None is expected: {why}",
                "mistake": "count" if found < min_keypoints else "inliers",
            }
        signs, about_y = refs[f"symmetry/{obj}"], bool(refs[f"about_y/{obj}"])
        truth, reference = refs[f"truth/{name}"], refs[f"reference/{name}"]
        if X is None:
            return {
                "fraction": 0.0,
                "line": f"{what}: you returned None; the pose can be found "
                f"(min_keypoints={min_keypoints}, min_inliers={min_inliers})",
                "mistake": "dlt" if found < 6 else "",
            }
        fraction, errors, gaps = self._score(X, truth, reference, signs, about_y)
        ref_errors = pose_errors(reference, truth, signs, about_y)
        line = (
            f"{what}: your X_CO is {cm(errors[0])} and {errors[1]:.1f} deg from the true pose "
            f"(the course's {cm(ref_errors[0])} and {ref_errors[1]:.1f} deg)"
        )
        mistake = ""
        if fraction < 1:
            mistake = self._mistake(name, X, truth, reference, signs, about_y, refs, inputs)
        return {"fraction": fraction, "line": line, "mistake": mistake}

    @staticmethod
    def _score(X, truth, reference, signs, about_y):
        e_t, e_r = pose_errors(X, truth, signs, about_y)
        r_t, r_r = pose_errors(reference, truth, signs, about_y)
        d_t, d_r = pose_errors(X, reference, signs, about_y)
        gap_t, gap_r = min(d_t, max(e_t - r_t, 0.0)), min(d_r, max(e_r - r_r, 0.0))
        fraction = min(_ramp(gap_t, T_FULL, T_ZERO), _ramp(gap_r, R_FULL, R_ZERO))
        return fraction, (e_t, e_r), (gap_t, gap_r)

    def _mistake(self, name, X, truth, reference, signs, about_y, refs, inputs) -> str:
        """The mistake (MISTAKES) that explains the pose X of problem `name`, or ''."""
        inverse = _invert(X)
        if self._score(inverse, truth, reference, signs, about_y)[0] >= 0.5:
            return "inverse"
        transposed = X.copy()
        transposed[:3, :3] = X[:3, :3].T
        if self._score(transposed, truth, reference, signs, about_y)[0] >= 0.5:
            return "transposed"
        key = f"problem/{name}"
        keypoints = np.asarray(inputs[f"{key}/keypoints"], float)
        obj = str(inputs[f"{key}/object"])
        p_O = refs[f"cuboid/{obj}"]
        intrinsics = inputs[f"{key}/intrinsics"]
        found = np.isfinite(keypoints).all(axis=1)
        size = float(np.ptp(keypoints[found], axis=0).max())
        threshold = max(3.0, 0.06 * size)
        straight = agreeing(intrinsics, X, p_O, keypoints, threshold)
        swapped = agreeing(intrinsics, X, p_O, keypoints[:, ::-1], threshold)
        if swapped >= 4 and swapped > straight:
            return "swapped"
        model = refs.get(f"model/no_ransac/{name}")
        if group_of(name) == "outliers" and model is not None:
            if self._score(X, model, model, signs, about_y)[0] >= 0.5:
                return "no_ransac"
        return ""

    def _grade_group(self, group, verdicts, answered=1.0):
        mine = [n for n in problem_names() if group_of(n) == group]
        fraction = float(np.mean([verdicts[n]["fraction"] for n in mine]))
        lines = []
        if group == "too_few" and answered < MIN_ANSWERED:
            fraction = 0.0
            lines.append(
                "a None counts only from a function that finds the pose where it can be found: "
                f"yours returned a pose for {answered:.0%} of those problems (see the checks "
                "above)"
            )
        if fraction >= 1:
            text = {
                "clean": "every pose as close to the truth as the course's",
                "missing": "the missing keypoints left out: every pose found",
                "outliers": "the wrong keypoints rejected: every pose found",
                "too_few": "None wherever the pose cannot be found",
            }[group]
            return self.result(group, 1.0, text)
        failed = [verdicts[n]["line"] for n in mine if verdicts[n]["fraction"] < 1]
        lines += failed[:3]
        found = [verdicts[n]["mistake"] for n in mine if verdicts[n]["mistake"]]
        clean = all(verdicts[n]["fraction"] >= 1 for n in problem_names() if group_of(n) == "clean")
        if group == "outliers" and not found and clean:
            found = ["no_ransac"]
        if group == "missing":
            if any("DLT" in line or "count >= 6" in line for line in failed):
                found = ["dlt"]
            else:  # a None from 5 keypoints is OpenCV's default method only if 9 give a pose
                found = [m for m in found if m != "dlt" or clean]
                found = found or (["nan"] if clean else [])
        if found:
            best = max(sorted(set(found)), key=found.count)
            lines.append(f"Likely mistake: {MISTAKES[best]}.")
        return self.result(group, fraction, "\n".join(lines))

    def _grade_estimator(self, outputs, refs, inputs):
        intrinsics = inputs["camera/intrinsics"]
        X_CW = _invert(inputs["camera/X_WC"])
        fractions, lines, mistakes = [], [], []
        for scene in IMAGES:
            bundle, _, problem = _load_estimator(outputs, scene)
            if problem:
                return self.result(
                    "estimator",
                    0.0,
                    f"Not graded: DopePoseEstimator with your solve_pose on "
                    f"the {scene} image: {problem}",
                )
            unknown = sorted(set(bundle) - set(OBJECTS))
            if unknown:
                lines.append(
                    f"{scene}: the bundle has objects the network does not know: {unknown[:3]}"
                )
            for name in OBJECTS:
                kp = refs.get(f"{scene}/keypoints/{name}")
                if kp is None:
                    continue
                threshold = float(refs[f"{scene}/threshold/{name}"])
                p_O = refs[f"cuboid/{name}"]
                mine = X_CW @ bundle[name] if name in bundle else None
                agree = agreeing(intrinsics, mine, p_O, kp, threshold)
                found = int(np.isfinite(kp).all(axis=1).sum())
                ref_agree = refs.get(f"{scene}/agreeing/{name}")
                if ref_agree is None:  # the course's: None
                    ok = mine is None or agree >= DEFAULTS["min_inliers"]
                    fractions.append(float(ok))
                    if not ok:
                        lines.append(
                            f"{scene}, {name}: you returned a pose that {agree} of its {found} "
                            f"keypoints agree with; the course's returns None (fewer than "
                            f"{DEFAULTS['min_inliers']} agree with any pose)"
                        )
                        mistakes.append(_estimator_mistake(intrinsics, mine, p_O, kp, threshold, 5))
                    continue
                need = max(DEFAULTS["min_inliers"], int(ref_agree) - SLACK)
                if mine is None:
                    fractions.append(0.0)
                    lines.append(
                        f"{scene}, {name}: you returned None; {int(ref_agree)} of its {found} "
                        "keypoints agree with the course's pose"
                    )
                    continue
                ok = agree >= need
                fractions.append(float(ok))
                if not ok:
                    lines.append(
                        f"{scene}, {name}: {agree} of its {found} keypoints agree with your pose "
                        f"(within {threshold:.0f} px), {int(ref_agree)} with the course's"
                    )
                    mistakes.append(_estimator_mistake(intrinsics, mine, p_O, kp, threshold, need))
        fraction = float(np.mean(fractions)) if fractions else 0.0
        if not any(_load_estimator(outputs, scene)[0] for scene in IMAGES):
            return self.result(
                "estimator",
                0.0,
                "with your solve_pose the estimator found no object in either image (the "
                "course's finds "
                + str(sum(f"{scene}/agreeing/{n}" in refs for scene in IMAGES for n in OBJECTS))
                + "): it returned None for every object",
            )
        if fraction >= 1 and not lines:
            return self.result(
                "estimator", 1.0, "in the estimator, every pose agrees with the keypoints"
            )
        head = (
            f"{sum(f >= 1 for f in fractions)} of {len(fractions)} objects right in the "
            "estimator's two images"
        )
        lines = [head] + lines[:4]
        named = [m for m in mistakes if m]
        if named:
            best = max(sorted(set(named)), key=named.count)
            lines.append(f"Likely mistake: {MISTAKES[best]}.")
        elif mistakes:
            lines.append(
                "The network's keypoints are noisier than the problems' and some are wrong: "
                "reject the outliers with a threshold of a few pixels (the course's: 6% of the "
                "object's size in the image, at least 3 px), refine the pose on the inliers "
                "(cv2.solvePnPRefineLM: EPnP alone is centimetres off on noisy keypoints), and "
                "return None when fewer than min_inliers agree with it."
            )
        return self.result("estimator", fraction, "\n".join(lines))


def _number(text) -> float | None:
    """The number a default's repr (from the probe) stands for, or None."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def _estimator_mistake(intrinsics, X, p_O, keypoints, threshold, need) -> str:
    """The mistake (MISTAKES) that explains a pose X_CO too few keypoints agree with, or ''."""
    agree = agreeing(intrinsics, X, p_O, keypoints, threshold)
    need = max(need, agree + 3)
    if agreeing(intrinsics, _invert(X), p_O, keypoints, threshold) >= need:
        return "inverse"
    if agreeing(intrinsics, X, p_O, keypoints[:, ::-1], threshold) >= need:
        return "swapped"
    return ""


def _load_problem(outputs, name) -> tuple[np.ndarray | None, str]:
    """(X_CO 4x4 or None, what went wrong or '') of the function's answer to problem `name`."""
    step = outputs.step(f"problem/{name}")
    if step["status"] != "ok":
        what = {"timeout": "ran out of time", "missing": "did not run"}.get(
            step["status"], "raised"
        )
        return None, f"your function {what}: {step['error']}"
    try:
        arrays = outputs.arrays(f"problem__{name}")
    except OutputError as e:
        return None, f"its answer could not be read ({e})"
    if "none" in arrays:
        return None, ""
    X = arrays.get("X")
    if X is None or not _valid_pose(X.astype(float)):
        return None, "its answer is not a proper rigid transform"
    return X.astype(float), ""


def _load_estimator(outputs, scene) -> tuple[dict, dict, str]:
    """({object: X_WO} of the estimator's bundle, {object: keypoints (9, 2)} it solved for,
    what went wrong or '')."""
    step = outputs.step(f"estimator/{scene}")
    if step["status"] != "ok":
        what = {"timeout": "ran out of time", "missing": "did not run"}.get(
            step["status"], "raised"
        )
        return {}, {}, f"it {what}: {step['error']}"
    try:
        arrays = outputs.arrays(f"estimator__{scene}")
    except OutputError as e:
        return {}, {}, str(e)
    names = outputs.info(f"estimator/{scene}/names")
    called = outputs.info(f"estimator/{scene}/called")
    poses, keypoints = arrays.get("poses"), arrays.get("keypoints")
    if (
        not isinstance(names, list)
        or not isinstance(called, list)
        or poses is None
        or keypoints is None
        or poses.shape != (len(names), 4, 4)
        or keypoints.shape != (len(called), 9, 2)
    ):
        return {}, {}, "the estimator's outputs could not be read"
    bundle = {
        str(n): poses[i].astype(float)
        for i, n in enumerate(names)
        if isinstance(n, str) and _valid_pose(poses[i].astype(float))
    }
    solved = {
        str(n): keypoints[i].astype(float) for i, n in enumerate(called) if isinstance(n, str)
    }
    return bundle, solved, ""


EXERCISE = PnpExercise()
