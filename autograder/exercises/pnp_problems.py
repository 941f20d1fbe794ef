"""The keypoint problems of exercise perception/pnp: drawn from a seed (trusted side: they are
checked with the course's solve_pose when they are made), and the geometry the grader scores
them with (numpy only: the grader's side does not import the library).
"""

from __future__ import annotations

import numpy as np

COMMON_SEED = 3407  # the common problems' (the variants' are drawn from the secret)
OBJECTS = (  # the network's (keypoints.OBJECT_NAMES; a test checks)
    "003_cracker_box",
    "004_sugar_box",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "009_gelatin_box",
    "010_potted_meat_can",
)
DEFAULTS = {"min_keypoints": 6, "min_inliers": 5}  # solve_pose's (a test checks)
# group: one spec per problem: (keypoints found, what is wrong, {argument: value}, expected)
GROUPS = {
    "clean": [(9, "", {}, "pose")] * 3,
    "missing": [(7, "", {}, "pose"), (6, "", {}, "pose"), (5, "", {"min_keypoints": 5}, "pose")],
    "outliers": [
        (9, "one_off", {}, "pose"),
        (9, "two_off", {}, "pose"),
        (9, "corners_swapped", {}, "pose"),
    ],
    "too_few": [
        (5, "", {}, "none"),
        (4, "", {}, "none"),
        (7, "", {"min_keypoints": 8}, "none"),
        (7, "two_off", {"min_inliers": 6}, "none"),
    ],
}
POSE_GROUPS = ("clean", "missing", "outliers")
SIZES = ((640, 480), (848, 480), (1280, 720))  # image sizes of the cameras drawn
NOISE = (0.3, 0.8)  # px: the keypoints' noise (standard deviation), drawn per problem
OFF = (0.25, 0.5)  # of the object's size in the image: how far a wrong keypoint is
MIN_OFF = 40.0  # px: at least
T_FULL, T_ZERO = 0.005, 0.03  # m: translation gap (beyond the course's) with full credit, none
R_FULL, R_ZERO = 1.0, 6.0  # degrees: the same for the rotation
CHECK_T, CHECK_R = 0.02, 3.0  # m, degrees: how close the course's pose must be, for a problem


# --- The problems (trusted: `references --inputs`, a variant) ----------------------------------


def problem_names() -> list[str]:
    return [f"{group}_{k}" for group, specs in GROUPS.items() for k in range(len(specs))]


def group_of(name: str) -> str:
    return name.rsplit("_", 1)[0]


def spec_of(name: str):
    group, k = name.rsplit("_", 1)
    return GROUPS[group][int(k)]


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


def _draw(rng, spec):
    """(object, intrinsics [w, h, fx, fy, cx, cy], X_CO 4x4, keypoints (9, 2)) of one problem."""
    from manipulation.perception.dope.keypoints import cuboid_points

    found, wrong, _, _ = spec
    w, h = SIZES[int(rng.integers(len(SIZES)))]
    fx = rng.uniform(0.7, 1.1) * w
    intrinsics = np.array(
        [w, h, fx, fx * rng.uniform(0.98, 1.02), (w - 1) / 2 + rng.uniform(-15, 15)]
        + [(h - 1) / 2 + rng.uniform(-15, 15)]
    )
    _, _, fx, fy, cx, cy = intrinsics
    name = OBJECTS[int(rng.integers(len(OBJECTS)))]
    while True:  # a pose whose whole cuboid is in the image
        z = rng.uniform(0.5, 1.4)
        u, v = rng.uniform(0.2, 0.8) * w, rng.uniform(0.2, 0.8) * h
        X = np.eye(4)
        X[:3, :3] = _random_rotation(rng)
        X[:3, 3] = [(u - cx) / fx * z, (v - cy) / fy * z, z]
        uv = project(intrinsics, X, cuboid_points(name))
        if uv.min() > 2 and np.all(uv.max(axis=0) < [w - 2, h - 2]):
            break
    keypoints = uv + rng.normal(scale=rng.uniform(*NOISE), size=uv.shape)
    order = rng.permutation(9)
    keypoints[order[found:]] = np.nan
    size = float(np.ptp(uv, axis=0).max())
    seen = order[:found]
    moved = {"one_off": 1, "two_off": 2, "three_off": 3}.get(wrong, 0)
    for i in rng.choice(seen, moved, replace=False):
        a = rng.uniform(0, 2 * np.pi)
        keypoints[i] += max(MIN_OFF, rng.uniform(*OFF) * size) * np.array([np.cos(a), np.sin(a)])
    if wrong == "corners_swapped":  # two corners' keypoints each on the other's corner
        corners = [i for i in seen if i < 8]
        a, b = max(
            ((a, b) for a in corners for b in corners if a < b),
            key=lambda ab: np.linalg.norm(uv[ab[0]] - uv[ab[1]]) + rng.uniform(0, 0.3 * size),
        )
        keypoints[[a, b]] = keypoints[[b, a]]
    return name, intrinsics, X, keypoints


_made: dict[int, tuple] = {}  # seed: its problems, made in this process


def make_problems(seed: int) -> tuple[dict, dict]:
    """(public, truth) of the problems of `seed`: `problem/{name}/object|intrinsics|keypoints|
    arguments` ([min_keypoints, min_inliers]), and `truth/{name}` (X_CO 4x4). Each is drawn again
    until the course's solve_pose recovers it (or gives None where None is expected)."""
    if seed in _made:
        return _made[seed]
    from pydrake.systems.sensors import CameraInfo

    from manipulation.perception.dope.estimator import solve_pose

    public, truth = {}, {}
    for n, name in enumerate(problem_names()):
        spec = spec_of(name)
        arguments = {**DEFAULTS, **spec[2]}
        for attempt in range(100):
            rng = np.random.default_rng((seed, n, attempt))
            obj, intrinsics, X, keypoints = _draw(rng, spec)
            w, h, fx, fy, cx, cy = intrinsics
            found = solve_pose(
                obj, keypoints, CameraInfo(int(w), int(h), fx, fy, cx, cy), **arguments
            )
            if spec[3] == "none" and found is None:
                break
            if spec[3] == "pose" and found is not None:
                e_t, e_r = pose_errors(found[0].GetAsMatrix4(), X, *symmetries(obj))
                if (
                    e_t <= CHECK_T
                    and e_r <= CHECK_R
                    and _unambiguous(obj, intrinsics, X, keypoints)
                ):
                    break
        else:
            raise RuntimeError(f"no problem {name} of seed {seed} that the course solves")
        public[f"problem/{name}/object"] = np.array(obj)
        public[f"problem/{name}/intrinsics"] = intrinsics
        public[f"problem/{name}/keypoints"] = keypoints
        public[f"problem/{name}/arguments"] = np.array(
            [arguments["min_keypoints"], arguments["min_inliers"]]
        )
        truth[f"truth/{name}"] = X
    _made[seed] = public, truth
    return public, truth


# Other sound ways to solve (RANSAC's method, its threshold in pixels) that must find a problem's
# pose too: a problem where they do not is ambiguous (wrong keypoints that agree), drawn again.
OTHER_SOLVERS = (("EPNP", 3.0), ("EPNP", 10.0), ("SQPNP", 5.0))


def _unambiguous(name, intrinsics, X, keypoints) -> bool:
    """Whether RANSAC with each of OTHER_SOLVERS, then refined on its inliers, finds X too."""
    import cv2

    from manipulation.perception.dope.keypoints import cuboid_points

    found = np.isfinite(keypoints).all(axis=1)
    p_O, uv = cuboid_points(name)[found], keypoints[found]
    _, _, fx, fy, cx, cy = intrinsics
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    for method, threshold in OTHER_SOLVERS:
        cv2.setRNGSeed(0)
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            p_O, uv, K, None, flags=getattr(cv2, f"SOLVEPNP_{method}"), reprojectionError=threshold
        )
        if not ok or inliers is None:
            return False
        i = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(p_O[i], uv[i], K, None, rvec, tvec)
        Y = np.eye(4)
        Y[:3, :3], Y[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        e_t, e_r = pose_errors(Y, X, *symmetries(name))
        if e_t > CHECK_T or e_r > CHECK_R:
            return False
    return True


def symmetries(name: str) -> tuple[np.ndarray, bool]:
    """(the sign vectors of the object's half turns (S, 3), whether it is symmetric about its y
    axis) from the library (trusted side; the grader reads them from the references)."""
    from manipulation.perception.dope.keypoints import SHAPE_SYMMETRIES, SYMMETRIC_ABOUT_Y

    return np.array(SHAPE_SYMMETRIES[name], dtype=float), name in SYMMETRIC_ABOUT_Y


# --- Geometry (numpy only: the grader's side) ---------------------------------------------------


def project(intrinsics, X_CO: np.ndarray, p_O: np.ndarray) -> np.ndarray:
    """(n, 2) pixels (u, v) of the object points p_O (n, 3) at X_CO (4x4)."""
    _, _, fx, fy, cx, cy = (float(v) for v in intrinsics)
    p_C = p_O @ X_CO[:3, :3].T + X_CO[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.column_stack([fx * p_C[:, 0] / p_C[:, 2] + cx, fy * p_C[:, 1] / p_C[:, 2] + cy])


def rotation_error(R: np.ndarray, R_true: np.ndarray, signs: np.ndarray, about_y: bool) -> float:
    """The angle (deg) between two orientations up to the object's shape symmetries (for an
    object symmetric about y: between the y axes), as keypoints.symmetric_rotation_error."""
    if about_y:
        return float(np.degrees(np.arccos(np.clip(R[:, 1] @ R_true[:, 1], -1, 1))))
    angles = [
        np.arccos(np.clip((np.trace((R @ np.diag(s)).T @ R_true) - 1) / 2, -1, 1)) for s in signs
    ]
    return float(np.degrees(min(angles)))


def pose_errors(X: np.ndarray, X_true: np.ndarray, signs, about_y) -> tuple[float, float]:
    """(translation m, rotation deg up to the shape symmetries) between two 4x4 poses."""
    return (
        float(np.linalg.norm(X[:3, 3] - X_true[:3, 3])),
        rotation_error(X[:3, :3], X_true[:3, :3], signs, about_y),
    )


def ramp(gap: float, full: float, zero: float) -> float:
    return float(np.clip(1 - (gap - full) / (zero - full), 0, 1))


def agreeing(intrinsics, X_CO, p_O, keypoints, threshold) -> int:
    """How many found keypoints lie within `threshold` pixels of their point projected at X_CO."""
    found = np.isfinite(keypoints).all(axis=1)
    if X_CO is None or not found.any():
        return 0
    uv = project(intrinsics, X_CO, p_O)
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(uv[found] - keypoints[found], axis=1)
    return int(np.sum(d <= threshold))


def valid_pose(X) -> bool:
    if X is None or X.shape != (4, 4) or not np.all(np.isfinite(X)):
        return False
    R = X[:3, :3]
    return bool(np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0)


def invert(X: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = X[:3, :3].T
    out[:3, 3] = -X[:3, :3].T @ X[:3, 3]
    return out
