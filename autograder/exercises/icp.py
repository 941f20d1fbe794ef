"""Exercise perception/icp: write point-to-point ICP, the alignment PoseRefinement runs.

The student writes `icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7,
max_correspondence_distance=np.inf) -> IcpResult`, the library's signature
(`manipulation/perception/icp.py`): match every moved model point to its nearest scene point,
drop matches longer than max_correspondence_distance, fit X_SM to the matches in closed form
(centroids and the SVD of the cross-covariance), repeat until the mean match length changes by
less than `tolerance`. It is graded against the library's `icp_point_to_point`, which the
student's may not use (nor the library's other ICPs and its closed-form fit, nor open3d's
registration).

Scenarios (input set `icp`; the model clouds are YCB objects' surface samples, the scenes other
samples of the same surfaces, moved and with 1 mm of noise):
- `one_step_*`: `max_iterations=1`, with the model frame away from the model's centroid, so that
  one match-and-fit step shows how the fit is computed (transposed rotation, no centroids,
  matches from the scene to the model, the inverse transform);
- `translation`: the scene is the model shifted by a few centimetres, not turned;
- `converge_*`: full views, from guesses 2 cm and 10 degrees off, default arguments;
- `max_distance`: a partial view (the half the camera sees) from a guess 5 mm off with
  `max_correspondence_distance=0.01`: without the cut-off the hidden half's matches pull;
- `clutter`: a partial view on a table, beside another box;
- the diagram: PoseRefinement on the cabinet scene (`cabinet_scenes`, default segmentation) with
  the student's ICP in the library's two-pass alignment, for four objects.
Poses are compared with the reference's and with the truth by the mean distance of the model's
points (ADD; ADD-S in the diagram). The reference-time `reduce` also runs the common mistakes'
ICPs on the same scenarios, so that feedback can name the one a submission made.

The ground truth is secret. The synthetic scenes (the true transforms, the scene samples, the
noise, the partial views, the clutter, the guesses) are drawn from a secret seed,
`truth/icp_seed`, drawn from the OS's entropy the first time the inputs are made and stored
only in this exercise's references (hidden from the sandbox), with the true transforms
`truth/{scenario}`; the cabinet scene's seed and true poses come from perception/segmentation
(`truth/scene_seed`, `truth/cabinet/{object}`, kept here too). The public input sets hold only
what the probe hands to the student's function: p_S, p_M, X_init, and the cabinet scene's
images, models and guesses (`guess/diagram/{object}`). Everything that needs the truth is scored
in `grade`. `references --inputs` reads the seeds back from the references, so the inputs and
references reproduce byte for byte (see segmentation.py). Where the references cannot be read
(a self-check in the sandbox), the reference's poses stand in for the truth.
"""

from __future__ import annotations

import os

import numpy as np

from autograder.checks import cm
from autograder.exercise import CheckSpec, Exercise, OutputError
from autograder.exercises.secrets import SCENE_SEED, no_secret_note, secret_seed
from autograder.exercises.segmentation import (
    DIAGRAM_OBJECTS,
    SCENE_SET,
    add_s,
    perturbed,
    render_cabinet_scenes,
    scene_cloud,
    scene_secret,
)

CRACKER, SUGAR, SOUP, MUSTARD, GELATIN, MEAT = (
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "009_gelatin_box",
    "010_potted_meat_can",
)
ICP_SET = "icp"
NOISE = 0.001  # m
MODEL_N = 800

# name: (object, model frame offset from the mesh's frame (m), None or "centroid", view, clutter,
#        (guess distance m, guess angle deg) or "identity", rotation, kwargs)
SYNTHETIC = {
    "one_step_a": (
        CRACKER,
        (0.07, 0.1, 0.025),
        "full",
        False,
        (0.03, 15.0),
        "random",
        {"max_iterations": 1},
    ),
    "one_step_b": (
        SUGAR,
        (-0.04, 0.08, 0.02),
        "full",
        False,
        (0.03, 15.0),
        "random",
        {"max_iterations": 1},
    ),
    "translation": (MUSTARD, "centroid", "full", False, "identity", "identity", {}),
    "converge_a": (CRACKER, None, "full", False, (0.02, 10.0), "random", {}),
    "converge_b": (MUSTARD, None, "full", False, (0.02, 10.0), "random", {}),
    "converge_c": (GELATIN, None, "full", False, (0.02, 10.0), "random", {}),
    "max_distance": (
        CRACKER,
        None,
        "partial",
        False,
        (0.005, 3.0),
        "random",
        {"max_correspondence_distance": 0.01},
    ),
    "clutter": (SUGAR, None, "partial", True, (0.02, 10.0), "upright", {}),
}
CHECK_SCENARIOS = {
    "one_step": ("one_step_a", "one_step_b"),
    "translation": ("translation",),
    "converge": ("converge_a", "converge_b", "converge_c"),
    "max_distance": ("max_distance",),
    "clutter": ("clutter",),
}
DIAGRAM_SCENE = "cabinet"  # DIAGRAM_OBJECTS: cracker, sugar, soup, gelatin (their guesses are in
# the shared input set, so segmentation.py names them)
ICP_SEED = "truth/icp_seed"
ICP_REFERENCES = ("perception__icp",)

MISTAKES = {
    "transposed": "you rotate by the transpose of the fitted rotation: with W = sum (s - c_S)"
    "(m - c_M)^T = U S V^T, the rotation is R = U V^T (or, with the cross-"
    "covariance the other way round, V U^T)",
    "no_centroid": "you did not subtract the centroids before the SVD: the cross-covariance is "
    "of the centred points, W = sum (s - c_S)(m - c_M)^T, and p = c_S - R c_M",
    "scene_to_model": "your matches run from the scene to the model: match each moved model "
    "point to its nearest scene point (a tree of the scene's points, queried "
    "with X_SM @ p_M), so that clutter in the scene cannot pull the model",
    "inverse": "you returned the inverse of X_SM (X_MS): the result must map model points into "
    "the scene, p_S = X_SM @ p_M",
    "single_iteration": "your ICP stops after one iteration: repeat match-and-fit until the mean "
    "match distance changes by less than `tolerance` (or max_iterations)",
    "no_max_distance": "you ignore max_correspondence_distance: drop the matches longer than it "
    "before the fit",
}
STEP_MISTAKES = ("transposed", "no_centroid", "scene_to_model", "inverse")
LOOP_MISTAKES = (
    "transposed",
    "no_centroid",
    "scene_to_model",
    "single_iteration",
    "no_max_distance",
)

FULL, ZERO = 0.0005, 0.005  # m: pose gap with full credit, with none
STEP_FULL, STEP_ZERO = 5e-5, 1e-3  # m: the same for one step
DIAGRAM_SLACK, DIAGRAM_RANGE = 0.001, 0.005


# --- Inputs -------------------------------------------------------------------------------------


def _random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


_synthesized: dict[int, tuple] = {}  # secret seed: (public, secret) made in this process


def _make_synthetic() -> dict[str, np.ndarray]:
    """The public input set `icp` (`references --inputs`): `{scenario}/p_M|p_S|X_init`."""
    return _synthetic(secret_seed(ICP_SEED, ICP_REFERENCES, create=True))[0]


def synthetic_truth() -> dict | None:
    """{`truth/icp_seed`, `truth/{scenario}`: X_SM (4x4)}, made (again) from the secret seed;
    None where the references, which hold it, cannot be read."""
    seed = secret_seed(ICP_SEED, ICP_REFERENCES)
    if seed is None:
        return None
    return _synthetic(seed)[1]


def _synthetic(seed: int) -> tuple[dict, dict]:
    """(public, secret) arrays of the synthetic scenarios of secret seed `seed` (trusted)."""
    if seed in _synthesized:
        return _synthesized[seed]
    from manipulation.perception import model_point_cloud

    rng = np.random.default_rng(seed)
    out, truth = {}, {ICP_SEED: np.array(seed, dtype=np.int64)}
    for k, (name, (obj, offset, view, clutter, guess, rotation, _)) in enumerate(SYNTHETIC.items()):
        p_M = model_point_cloud(obj, MODEL_N, seed=100 + k)
        if offset == "centroid":  # the model frame at the model points' centroid
            shift = -p_M.mean(axis=1, keepdims=True)
        else:
            shift = np.zeros((3, 1)) if offset is None else np.reshape(offset, (3, 1))
        p_M = p_M + shift
        surface = model_point_cloud(obj, MODEL_N, seed=int(rng.integers(1 << 62))) + shift
        X = np.eye(4)
        if rotation == "random":
            X[:3, :3] = _random_rotation(rng)
            X[:3, 3] = rng.uniform([0.4, -0.4, 0.0], [1.0, 0.4, 0.5])
        elif rotation == "upright":  # lying on its widest face, turned about the vertical
            a = rng.uniform(-np.pi, np.pi)
            X[:3, :3] = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
            X[:3, 3] = rng.uniform([0.4, -0.4, 0.0], [1.0, 0.4, 0.0])
        else:
            X[:3, 3] = rng.uniform(-0.04, 0.04, 3)
        p_S = X[:3, :3] @ surface + X[:3, 3:4]
        if view == "partial":
            # The half of the object a camera sees, from above and from the side.
            direction = rng.normal(size=3)
            direction[2] = abs(direction[2]) + 0.5
            direction /= np.linalg.norm(direction)
            centre = p_S.mean(axis=1, keepdims=True)
            p_S = p_S[:, ((p_S - centre).T @ direction) > 0]
        p_S = p_S + rng.normal(scale=NOISE, size=p_S.shape)
        if clutter:
            z = p_S[2].min()
            c = X[:3, 3]
            table = np.vstack(
                [
                    rng.uniform(c[0] - 0.2, c[0] + 0.2, 700),
                    rng.uniform(c[1] - 0.2, c[1] + 0.2, 700),
                    z + rng.normal(scale=NOISE, size=700),
                ]
            )
            other = model_point_cloud(GELATIN, 300, seed=int(rng.integers(1 << 62)))
            other = other - other.min(axis=1, keepdims=True)
            other = other + np.array([[c[0] + 0.09], [c[1] - 0.02], [z]])
            p_S = np.hstack([p_S, table, other])
            p_S = p_S[:, rng.permutation(p_S.shape[1])]
        if guess == "identity":
            X_init = np.eye(4)
        else:
            X_init = perturbed(X, guess[0], False, int(rng.integers(1 << 30)), guess[1])
        out[f"{name}/p_M"] = p_M
        out[f"{name}/p_S"] = p_S
        out[f"{name}/X_init"] = X_init
        truth[f"truth/{name}"] = X
    _synthesized[seed] = (out, truth)
    return out, truth


# --- Models of the common mistakes (reference time) ---------------------------------------------


def _fit(p_M, p_S, mistake="right"):
    c_M, c_S = p_M.mean(axis=1), p_S.mean(axis=1)
    if mistake == "no_centroid":
        W = p_S @ p_M.T
    else:
        W = (p_S - c_S[:, None]) @ (p_M - c_M[:, None]).T
    U, _, Vt = np.linalg.svd(W)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0]) @ Vt
    if mistake == "transposed":
        R = R.T
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = c_S - R @ c_M
    return X


def model_icp(
    p_S,
    p_M,
    X_init,
    mistake="right",
    max_iterations=100,
    tolerance=1e-7,
    max_correspondence_distance=np.inf,
) -> np.ndarray:
    """Point-to-point ICP as the library's, or with one of MISTAKES (reference time)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(p_S.T)
    X = np.array(X_init, dtype=float)
    previous = np.inf
    if mistake == "single_iteration":
        max_iterations = 1
    limit = np.inf if mistake == "no_max_distance" else max_correspondence_distance
    for _ in range(max_iterations):
        moved = X[:3, :3] @ p_M + X[:3, 3:4]
        if mistake == "scene_to_model":
            d, i = cKDTree(moved.T).query(p_S.T)
            keep = d <= limit
            if keep.sum() < 3:
                break
            X = _fit(p_M[:, i[keep]], p_S[:, keep])
        else:
            d, i = tree.query(moved.T)
            keep = d <= limit
            if keep.sum() < 3:
                break
            X = _fit(p_M[:, keep], p_S[:, i[keep]], mistake)
        error = d[keep].mean()
        if abs(previous - error) < tolerance:
            break
        previous = error
    if mistake == "inverse":
        X = np.linalg.inv(X)
    return X


def add(X1, X2, p_M) -> float:
    """The mean distance (m) between the model's points at X1 and at X2 (ADD)."""
    return float(
        np.mean(
            np.linalg.norm((X1[:3, :3] - X2[:3, :3]) @ p_M + (X1[:3, 3:4] - X2[:3, 3:4]), axis=0)
        )
    )


def result_arrays(result) -> dict:
    """The student's result as numbers (kernel side): X (4x4) and, from an IcpResult (or anything
    with those attributes), iterations, rmse, converged, inlier_fraction."""
    from pydrake.math import RigidTransform

    X = getattr(result, "X", result)
    if isinstance(X, RigidTransform):
        X = X.GetAsMatrix4()
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4):
        raise ValueError(
            f"icp_point_to_point must return an IcpResult whose X is X_SM (a "
            f"RigidTransform); got {type(result).__name__}"
            + (f" with X of shape {X.shape}" if hasattr(result, "X") else "")
        )
    out = {"X": X}
    fields = {}
    for field in ("iterations", "rmse", "converged", "inlier_fraction"):
        value = getattr(result, field, None)
        try:
            fields[field] = float(value)
        except (TypeError, ValueError):
            pass
    if len(fields) == 4:
        out["fields"] = np.array(
            [fields[f] for f in ("iterations", "rmse", "converged", "inlier_fraction")]
        )
    return out


def two_pass_alignment(icp):
    """PoseRefinement's default alignment (`align_point_to_point`) with `icp` as its ICP."""
    from pydrake.math import RigidTransform

    def align(p_W, colors, p_M, X_WM_init):
        X = _as_transform(icp(p_W, p_M, X_WM_init))
        return _as_transform(icp(p_W, p_M, X, max_correspondence_distance=0.01))

    def _as_transform(result):
        X = getattr(result, "X", result)
        return X if isinstance(X, RigidTransform) else RigidTransform(np.asarray(X, float))

    return align


# --- The exercise -------------------------------------------------------------------------------


class IcpExercise(Exercise):
    name = "perception/icp"
    title = "Point-to-point ICP"
    student_object = "icp_point_to_point"
    kind = "function"
    signature = (
        "icp_point_to_point(p_S, p_M, X_init, max_iterations=100, tolerance=1e-7, "
        "max_correspondence_distance=np.inf) -> IcpResult"
    )
    _forbidden = tuple(
        f"manipulation.perception.icp.{f}"
        for f in (
            "icp_point_to_point",
            "icp_point_to_plane",
            "icp_trimmed",
            "icp_ransac",
            "best_fit_transform",
            "_nearest_rotation",
            "_icp_loop",
        )
    ) + (
        "manipulation.perception.pose_refinement.align_point_to_point",
        "manipulation.perception.registration.register_point_to_point",
        "manipulation.perception.registration.register_trimmed",
        "open3d.pipelines.registration.registration_icp",
        "open3d.pipelines.registration.registration_generalized_icp",
        "open3d.pipelines.registration.TransformationEstimationPointToPoint",
        "open3d.t.pipelines.registration.icp",
    )

    @property
    def forbidden(self):
        # Resolving open3d's names imports open3d; in a Jupyter kernel it then announces and
        # starts its web visualizer, which only clutters the self-check's output.
        os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")
        return self._forbidden

    input_sets = (SCENE_SET, ICP_SET)
    varies = True
    variant_note = (
        "the synthetic scenarios (the objects' poses, the scene samples, the noise, the partial "
        "views, the clutter, the guesses) are drawn per student; the cabinet scene of the "
        "diagram check is the same for everyone"
    )

    def _variant_secret(self) -> int:
        seed = secret_seed(ICP_SEED, ICP_REFERENCES)
        if seed is None:
            raise RuntimeError(
                "a student's variant is made from the exercise's secret seed, which only the "
                "grader can read (autograder/references/)"
            )
        return seed

    def variant_inputs(self):
        return _synthetic(self.variant_seed(self._variant_secret()))[0]

    def _synthetic_truth(self) -> dict | None:
        if self.variant is None:
            return synthetic_truth()
        return _synthetic(self.variant_seed(self._variant_secret()))[1]

    todo = (
        "write icp_point_to_point: match each moved model point to its nearest scene point, "
        "fit X_SM to the matches with the SVD, repeat until the mean match distance stops "
        "changing, and return an IcpResult"
    )
    checks = (
        CheckSpec(
            "one_step",
            2.5,
            "with max_iterations=1: one match-and-fit step, as the reference's (within 0.05 mm)",
        ),
        CheckSpec("translation", 1.0, "a scene shifted but not turned: found"),
        CheckSpec(
            "converge",
            2.0,
            "full views from guesses 2 cm and 10 degrees off: converges "
            "where the reference does (within 0.5 mm)",
        ),
        CheckSpec(
            "max_distance",
            1.5,
            "max_correspondence_distance: a partial view, matches longer than 1 cm dropped",
        ),
        CheckSpec("clutter", 1.0, "a partial view on a table, beside another box"),
        CheckSpec(
            "diagram",
            1.5,
            "PoseRefinement on the cabinet scene with your ICP in its "
            "alignment: the refined poses as good as the reference's",
        ),
        CheckSpec(
            "result",
            0.5,
            "the IcpResult's iterations, rmse, converged and inlier_fraction as the reference's",
        ),
    )
    notebook_timeout = 300.0
    probe_timeout = 30.0

    def make_input_sets(self):
        return {SCENE_SET: render_cabinet_scenes, ICP_SET: _make_synthetic}

    def reference(self):
        from manipulation.perception.icp import icp_point_to_point

        return icp_point_to_point

    # --- kernel side ---------------------------------------------------------------------------
    def probe(self, student, inputs, report):
        from pydrake.math import RigidTransform

        for k, (name, spec) in enumerate(SYNTHETIC.items()):
            kwargs = spec[-1]

            def run(name=name, kwargs=kwargs):
                result = student(
                    inputs[f"{name}/p_S"].copy(),
                    inputs[f"{name}/p_M"].copy(),
                    RigidTransform(inputs[f"{name}/X_init"]),
                    **kwargs,
                )
                report.save(name, result_arrays(result))

            report.step(name, run, self.probe_timeout, gate_on_not_implemented=(k == 0))
            if report.data["gate"]:
                return
        report.step("diagram", lambda: self._diagram(student, inputs, report), self.probe_timeout)

    @staticmethod
    def _diagram(student, inputs, report):
        from autograder.exercises.segmentation import refine

        p_W, colors = scene_cloud(inputs, DIAGRAM_SCENE)
        out = {}
        for name in DIAGRAM_OBJECTS:
            X_init = diagram_guess(inputs, name)
            out[name], _ = refine(
                None,
                two_pass_alignment(student),
                name,
                p_W,
                colors,
                inputs[f"model/{name}"],
                X_init,
            )
        report.save("diagram", out)

    # --- references ----------------------------------------------------------------------------
    def reduce(self, outputs):
        inputs = self.inputs()
        synthetic, scenes = self._synthetic_truth(), scene_secret()
        if synthetic is None or scenes is None:  # a self-check where the references are
            no_secret_note(self.name)  # hidden: the reference's poses stand in
        # The ground truth, stored as is (only here: it is secret).
        refs = dict(synthetic or {})
        if scenes is not None:
            refs[SCENE_SEED] = scenes[SCENE_SEED]
            refs.update(
                {
                    f"truth/{DIAGRAM_SCENE}/{name}": scenes[f"truth/{DIAGRAM_SCENE}/{name}"]
                    for name in DIAGRAM_OBJECTS
                }
            )
        for name, spec in SYNTHETIC.items():
            arrays = outputs.arrays(name)
            refs[f"{name}/X"] = arrays["X"]
            refs[f"{name}/fields"] = arrays["fields"]
            p_S, p_M, X_init = (inputs[f"{name}/{k}"] for k in ("p_S", "p_M", "X_init"))
            mistakes = STEP_MISTAKES if name.startswith("one_step") else LOOP_MISTAKES
            for mistake in mistakes:
                refs[f"{name}/model/{mistake}"] = model_icp(p_S, p_M, X_init, mistake, **spec[-1])
        arrays = outputs.arrays("diagram")
        for name in DIAGRAM_OBJECTS:
            refs[f"diagram/{name}/X"] = arrays[name]
            refs[f"diagram/{name}/add_s"] = np.array(
                add_s(diagram_truth(refs, name), arrays[name], inputs[f"model/{name}"])
            )
        return refs

    # --- parent side ---------------------------------------------------------------------------
    def grade(self, outputs, refs, inputs):
        results, matched = [], {}
        for check, scenarios in CHECK_SCENARIOS.items():
            fractions, lines, names = [], [], []
            for name in scenarios:
                fraction, line, mistake, same = self._grade_scenario(outputs, refs, inputs, name)
                fractions.append(fraction)
                matched[name] = same
                if fraction < 1:
                    lines.append(line)
                    names.append(mistake)
            fraction = float(np.mean(fractions))
            if fraction >= 1:
                results.append(
                    self.result(
                        check,
                        1.0,
                        {
                            "one_step": "one match-and-fit step, exactly as the reference's",
                            "translation": "the shift found",
                            "converge": "converges to the reference's pose in every scenario",
                            "max_distance": "long matches dropped: the reference's pose",
                            "clutter": "the clutter did not pull your model away",
                        }[check],
                    )
                )
                continue
            lines = lines[:3]
            found = [m for m in names if m]
            if found:
                best = max(sorted(set(found)), key=found.count)
                lines.append(f"Likely mistake: {MISTAKES[best]}.")
            results.append(self.result(check, fraction, "\n".join(lines)))
        results.append(self._grade_diagram(outputs, refs, inputs))
        results.append(self._grade_fields(outputs, refs, matched))
        return results

    def _load(self, outputs, name):
        step = outputs.step(name)
        if step["status"] != "ok":
            what = {"timeout": "ran out of time", "missing": "did not run"}.get(
                step["status"], "failed"
            )
            return None, f"{name}: your function {what}: {step['error']}"
        try:
            arrays = outputs.arrays(name)
            X = arrays.get("X")
            if X is None or X.shape != (4, 4) or not np.all(np.isfinite(X)):
                raise OutputError("no finite 4x4 pose")
        except OutputError as e:
            return None, f"{name}: {e}"
        return arrays, ""

    def _grade_scenario(self, outputs, refs, inputs, name):
        """(fraction, feedback line, the likely mistake or "", whether the pose is the
        reference's)."""
        arrays, problem = self._load(outputs, name)
        if arrays is None:
            return 0.0, problem, "", False
        X = arrays["X"].astype(float)
        p_M = inputs[f"{name}/p_M"]
        X_ref = refs[f"{name}/X"].astype(float)
        truth = refs.get(f"truth/{name}", X_ref).astype(float)
        to_ref = add(X, X_ref, p_M)
        if name.startswith("one_step"):
            fraction = float(np.clip(1 - (to_ref - STEP_FULL) / (STEP_ZERO - STEP_FULL), 0, 1))
            line = (
                f"{name}: after one step your pose is {cm(to_ref)} from the reference's "
                f"(mean distance of the model's points)"
            )
            mistakes = STEP_MISTAKES
        else:
            to_truth, ref_to_truth = add(X, truth, p_M), add(X_ref, truth, p_M)
            gap = min(to_ref, max(to_truth - ref_to_truth, 0.0))
            fraction = float(np.clip(1 - (gap - FULL) / (ZERO - FULL), 0, 1))
            line = (
                f"{name}: your pose is {cm(to_truth)} from the true pose, the reference's "
                f"{cm(ref_to_truth)} (from a guess {cm(add(inputs[f'{name}/X_init'], truth, p_M))} "
                f"off); yours is {cm(to_ref)} from the reference's"
            )
            mistakes = LOOP_MISTAKES
        mistake = ""
        if fraction < 1:
            distances = {
                m: add(X, refs[f"{name}/model/{m}"], p_M)
                for m in mistakes
                if f"{name}/model/{m}" in refs
            }
            if distances:
                best = min(distances, key=distances.get)
                if distances[best] < min(0.5 * to_ref, 0.002):
                    mistake = best
        return fraction, line, mistake, to_ref <= FULL

    def _grade_diagram(self, outputs, refs, inputs):
        arrays, problem = self._load_diagram(outputs)
        if arrays is None:
            return self.result("diagram", 0.0, f"Not graded: {problem}")
        fractions, lines = [], []
        for name in DIAGRAM_OBJECTS:
            X = arrays.get(name)
            if X is None or X.shape != (4, 4) or not np.all(np.isfinite(X)):
                fractions.append(0.0)
                lines.append(f"{name}: no refined pose")
                continue
            truth = diagram_truth(refs, name)
            p_M = inputs[f"model/{name}"]
            error = add_s(truth, X.astype(float), p_M)
            ref = float(refs[f"diagram/{name}/add_s"])
            fraction = float(np.clip(1 - (error - ref - DIAGRAM_SLACK) / DIAGRAM_RANGE, 0, 1))
            fractions.append(fraction)
            if fraction < 1:
                guess = add_s(truth, diagram_guess(inputs, name), p_M)
                lines.append(
                    f"{name}: refined from a guess {cm(guess)} off (ADD-S), your pose "
                    f"is {cm(error)} off, the reference's {cm(ref)}"
                )
        fraction = float(np.mean(fractions))
        if fraction >= 1:
            return self.result("diagram", 1.0, "every refined pose as good as the reference's")
        return self.result("diagram", fraction, "\n".join(lines))

    def _load_diagram(self, outputs):
        step = outputs.step("diagram")
        if step["status"] != "ok":
            what = {"timeout": "ran out of time", "missing": "did not run"}.get(
                step["status"], "failed"
            )
            return None, f"PoseRefinement with your ICP {what}: {step['error']}"
        try:
            return outputs.arrays("diagram"), ""
        except OutputError as e:
            return None, str(e)

    def _grade_fields(self, outputs, refs, matched):
        scores, problems, missing = [], [], False
        for name in SYNTHETIC:
            if not matched.get(name):
                continue
            arrays = outputs.arrays(name)
            fields = arrays.get("fields")
            if fields is None or fields.shape != (4,):
                missing = True
                scores.append(0.0)
                continue
            iterations, rmse, converged, inliers = (float(v) for v in fields)
            r_iterations, r_rmse, r_converged, r_inliers = (
                float(v) for v in refs[f"{name}/fields"]
            )
            ok = []
            max_iterations = SYNTHETIC[name][-1].get("max_iterations", 100)
            ok.append(1 <= iterations <= max_iterations and (max_iterations > 1 or iterations == 1))
            if not ok[-1]:
                problems.append(
                    f"{name}: iterations is {iterations:g}; it counts the "
                    f"match-and-fit rounds (here between 1 and {max_iterations})"
                )
            ok.append(np.isfinite(rmse) and abs(rmse - r_rmse) <= max(0.02 * r_rmse, 2e-5))
            if not ok[-1]:
                problems.append(
                    f"{name}: rmse is {rmse:.3g} m, the reference's {r_rmse:.3g} m: "
                    "the root-mean-square length of the kept matches at X"
                )
            ok.append(bool(converged) == bool(r_converged))
            if not ok[-1]:
                problems.append(
                    f"{name}: converged is {bool(converged)}, the reference's "
                    f"{bool(r_converged)}: True when the mean match length changed "
                    "by less than tolerance before max_iterations"
                )
            ok.append(abs(inliers - r_inliers) <= 0.01)
            if not ok[-1]:
                problems.append(
                    f"{name}: inlier_fraction is {inliers:.3f}, the reference's "
                    f"{r_inliers:.3f}: the fraction of model points whose match is "
                    "no longer than max_correspondence_distance"
                )
            scores.append(float(np.mean(ok)))
        if not scores:
            return self.result(
                "result",
                0.0,
                "Not graded: none of your poses is the reference's (see the checks above)",
            )
        fraction = float(np.mean(scores))
        if fraction >= 1:
            return self.result(
                "result", 1.0, "iterations, rmse, converged and inlier_fraction as the reference's"
            )
        if missing:
            problems.insert(
                0,
                "your function does not return an IcpResult (X, iterations, "
                "rmse, converged, inlier_fraction)",
            )
        return self.result("result", fraction, "\n".join(problems[:4]))


def diagram_guess(inputs, name) -> np.ndarray:
    """The diagram's guess of `name` (public: 2 cm and 10 degrees off, in secret directions)."""
    return inputs[f"guess/diagram/{name}"]


def diagram_truth(refs, name) -> np.ndarray:
    """X_WO of `name` in the diagram's scene, from the references (secret); without it (a
    self-check where the references are hidden), the reference's refined pose."""
    X = refs.get(f"truth/{DIAGRAM_SCENE}/{name}")
    return (X if X is not None else refs[f"diagram/{name}/X"]).astype(float)


EXERCISE = IcpExercise()
