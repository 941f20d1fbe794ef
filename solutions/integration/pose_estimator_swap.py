# ---
# jupyter:
#   autograder:
#     exercise: integration/pose_estimator_swap
#   jupytext:
#     formats: ipynb,py:percent
#     notebook_metadata_filter: autograder,-jupytext.text_representation.jupytext_version
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Exercise: a pose estimator of your own in the full stack
#
# The full stack of chapter 5 finds the objects with a DOPE-like network (`DopePoseEstimator`):
# camera 0's colour image in, a *pose bundle* out, a dict from each object's name to its pose
# $X_{WO}$ in the world frame. PoseRefinement then fits each object's model to the merged point
# cloud (ICP), starting from those poses, and the behaviour tree plans with the result. Thesis
# 6.1.2: "A big advantage of using Drake Systems is being able to replace any individual System
# within a Diagram with a new System simply by rewiring the ports." In this exercise you write
# the estimator yourself, **by any method you like**, and swap it into the full stack in place of
# DOPE.
#
# You write one class, `MyPoseEstimator`, in the cell under **Your System**. Everything else in
# this notebook already works. The last cell, the **self-check**, scores your System with the
# autograder's own checks.
#
# **How it is graded.** Since any method goes, the autograder judges your System's results, not
# its code. It runs this notebook from the top in a fresh kernel, takes your class out of it,
# builds it as `MyPoseEstimator(camera_info, X_WC)` (camera 0's intrinsics and pose), checks its
# ports against the contract table, and wires it into the perception stack of the full stack
# (your estimator on camera 0's image, then PoseRefinement on the merged cloud) on two secret
# scenes, neither of them this notebook's: in each, the six objects of the cabinet scenario stand
# upright at random spots of the table, the cabinet's floor or the shelf they stand on here (at
# least 12 cm from where this notebook has them, mostly in camera 0's view), turned by up to 25
# degrees from their orientation here. It compares the poses with the simulator's ground truth:
#
# | check | points | what |
# | --- | --- | --- |
# | `ports` | 1 | input `rgb_image` (ImageRgba8U) only, output `pose_bundle` (dict of RigidTransforms) |
# | `estimate` | 3 | your poses on the first scene: per object, within 5 cm of the true position (1/2 within 10 cm) |
# | `refined` | 4 | the refined poses, started from yours: per object, ADD-S under the benchmark's 2 cm |
# | `robustness` | 2 | the second scene: it runs in time (under 10 s an image), and its estimates and refined poses |
#
# Rules: your System must find the objects in the image. It may **not** read the simulator's
# ground truth (the `body_poses` port: a real station has none, so the grader refuses such a
# System and scores no pose check), and it may not use the course's DOPE estimator
# (`DopePoseEstimator`, `MakeDopePoseEstimator`, `DopeDetector`: a System that wraps them scores
# 0). Ground truth *outside* your System, to learn from, is fine: it is how DOPE was trained.

# %%
import cv2
import matplotlib.pyplot as plt
import numpy as np
from pydrake.common.value import AbstractValue, Value
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from autograder import self_check
from manipulation.integration import (
    MODULE_PORTS,
    BuildFullStackDiagram,
    BuildPerceptionDiagram,
    CheckModulePorts,
    MakeStationPoseEstimator,
)
from manipulation.perception import BENCHMARK_ADD_THRESHOLD, camera_info, model_point_cloud
from manipulation.planning import MakeStowingTree
from manipulation.station import LoadScenario, MakeManipulationStation, scenario_cameras
from manipulation.visualization import list_ports, show_port_graph

# %% [markdown]
# ## The System you replace
#
# The contract table (`MODULE_PORTS`, docs/design.md) says what the builders connect to a pose
# estimator: camera 0's colour image `rgb_image`, or, in simulation only, the ground truth
# `body_poses` (that is how chapter 5 swaps the simulator's poses in); and what they read from
# it: `pose_bundle` (required) and `annotated_image` (optional, for you to look at). The default,
# DOPE, and its ports:

# %%
# NBVAL_CHECK_OUTPUT
scenario = LoadScenario(filename="cabinet")
station = MakeManipulationStation(scenario)
camera = {c.name: c for c in scenario_cameras(scenario)}["0"]
CAMERA_INFO, X_WC = camera_info(camera.intrinsics), station.camera_pose("0")
spec = MODULE_PORTS["pose_estimator"]
print(
    "inputs the builders can feed:",
    list(spec.inputs),
    "| simulation only:",
    list(spec.simulation_only_inputs),
)
print("outputs they read:", list(spec.outputs), "| required:", list(spec.required_outputs))
print(list_ports(MakeStationPoseEstimator(station)))

# %% [markdown]
# What the estimator sees, camera 0's image of the shipped cabinet scene (the camera hangs on the
# station's frame, so the image is upside down: the table is at the top):

# %%
station_context = station.CreateDefaultContext()
image = station.GetOutputPort("camera_0_rgb_image").Eval(station_context)
plt.figure(figsize=(7, 5))
plt.imshow(image.data[:, :, :3])
plt.title("camera 0, the shipped cabinet scene")
plt.axis("off")
plt.show()

# %% [markdown]
# ## Something to learn from
#
# Any method needs to know what the objects look like. Here are four labelled training images:
# the same station with the six objects placed differently (not a scene you are graded on), in
# each image all of them turned by another angle about the vertical (`TURNS`), rendered by camera
# 0, with, per object, its pixels (from the simulator's label image) and its true pose. Use them
# or not, as your method needs: for each `training` of `trainings`, `training["rgb"]` (480 x 640
# x 3), `training["masks"][name]` (480 x 640, bool), `training["poses"][name]` ($X_{WO}$) and
# `training["X_WC"]`. One of them:

# %%
# Where the training scene's objects stand, and their turns about the vertical (degrees).
TRAINING_POSES = {
    "005_tomato_soup_can": ([0.527, -0.049, 0.0385], 11.4),
    "006_mustard_bottle": ([0.525, 0.176, 0.0753], 107.0),
    "003_cracker_box": ([0.638, -0.21, 0.0928], 8.9),
    "004_sugar_box": ([0.87, -0.04, 0.1113], 89.5),
    "010_potted_meat_can": ([0.897, -0.077, 0.333], 101.6),
    "009_gelatin_box": ([0.895, 0.138, 0.591], 100.3),
}
TURNS = (-35.0, -15.0, 5.0, 25.0)  # degrees: the training views, each object turned by these


def training_scenario(turn=0.0):
    """The training scene, every object turned by `turn` degrees from TRAINING_POSES."""
    lines = ["setup: cabinet", "cabinet_doors_open_deg: [90, 90]", "manipulands:"]
    for name, (xyz, yaw) in TRAINING_POSES.items():
        pose = f"{{xyz: {xyz}, rpy_deg: [-90, 0, {yaw + turn}]}}"
        lines.append(f"  - {{model: {name}, pose: {pose}}}")
    return LoadScenario(data="\n".join(lines))


def labelled_image(scenario, camera_name="0"):
    """Camera `camera_name`'s image of `scenario`, each object's pixels and true pose."""
    station = MakeManipulationStation(scenario)
    context = station.CreateDefaultContext()
    rgb = station.GetOutputPort(f"camera_{camera_name}_rgb_image").Eval(context).data[:, :, :3]
    labels = station.GetOutputPort(f"camera_{camera_name}_label_image").Eval(context).data[:, :, 0]
    plant = station.plant()
    masks, poses = {}, {}
    for m in scenario.manipulands:
        body = plant.get_body(
            plant.GetBodyIndices(plant.GetModelInstanceByName(m.instance_name))[0]
        )
        masks[m.model] = labels == int(body.index())  # a body's render label is its index
        poses[m.model] = m.pose.to_rigid_transform()
    return {
        "rgb": np.array(rgb),
        "masks": masks,
        "poses": poses,
        "X_WC": station.camera_pose(camera_name),
    }


trainings = [labelled_image(training_scenario(turn)) for turn in TURNS]
training = trainings[2]
plt.figure(figsize=(7, 5))
plt.imshow(training["rgb"])
for name, mask in training["masks"].items():
    plt.contour(mask, levels=[0.5], colors="lime", linewidths=1)
    v, u = np.argwhere(mask).mean(axis=0)
    plt.text(u, v, name[4:], color="white", fontsize=8, ha="center")
plt.title("the training image, each object's pixels outlined")
plt.axis("off")
plt.show()

# %% [markdown]
# ## Your System
#
# Write `MyPoseEstimator(camera_info, X_WC)`, a `LeafSystem` with
#
# - **input port** `rgb_image`: an `ImageRgba8U` of camera 0 (declare it with
#   `self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(width, height)))`; its `data`
#   is a height x width x 4 uint8 array);
# - **output port** `pose_bundle`: a dict `{object name: RigidTransform}` of the world-frame
#   poses $X_{WO}$ of the objects you find (declare it with
#   `self.DeclareAbstractOutputPort("pose_bundle", lambda: AbstractValue.Make({}), calc)`, and
#   in `calc` call `output.set_value(poses)`). The names are the YCB names the scenario uses
#   (`005_tomato_soup_can`, ...: the keys of `training["poses"]`).
#
# `camera_info` is camera 0's intrinsics (`focal_x()`, `center_x()`, ...), `X_WC` its pose in the
# world. Any method goes: colour segmentation, template matching, a small network of your own. It
# need not be precise: PoseRefinement (ICP on the merged cloud of the three cameras) finds each
# object from within a few cm and about 15 degrees of its pose. The objects stand upright on the
# table or a shelf, and the pose of a point seen by the camera is $p_W = X_{WC}\,p_C = R_{WC}\,p_C
# + p_{WC}$.
#
# Our solution (about 70 lines) matches each object's patches of the four training images
# against the image (OpenCV's `matchTemplate`) at a range of scales: the best match of the best
# patch wins; where it lies gives the direction to the object, and its scale the distance (an
# object that looks $s$ times as large is $s$ times closer); the object's height above the
# surface it stands on pins its centre's height. The orientation is that of the training image
# whose patch matched best: upright, turned as it was there (within about 10 degrees of the
# truth, which the refinement corrects).

# %% tags=["exercise"]
# The tops of the surfaces the objects stand on (m, world frame): the table, the cabinet's
# floor, its lower and its upper shelf.
SUPPORT_TOPS_Z = (-0.0127, 0.0233, 0.29165, 0.55395)


class MyPoseEstimator(LeafSystem):
    """A pose estimator of my own.

    .. pydrake_system::

        name: MyPoseEstimator
        input_ports:
        - rgb_image
        output_ports:
        - pose_bundle
    """

    def __init__(self, camera_info, X_WC):
        super().__init__()
        # BEGIN SOLUTION: declare the input port rgb_image and the output port pose_bundle, and get your method ready (e.g. learn from `trainings`)
        self._K = camera_info.intrinsic_matrix()
        self._X_WC = RigidTransform(X_WC)
        w, h = camera_info.width(), camera_info.height()
        self._rgb = self.DeclareAbstractInputPort("rgb_image", Value(ImageRgba8U(w, h)))
        self.DeclareAbstractOutputPort(
            "pose_bundle", lambda: AbstractValue.Make({}), self.CalcPoseBundle
        )
        # Per object, one template per training view (each turned differently): its patch of
        # the training image, where its centre is in the patch, how far it was from the
        # camera, its orientation and its height.
        self._templates = {}
        for training in trainings:
            X_CW = training["X_WC"].inverse()
            for name, mask in training["masks"].items():
                x, y, w, h = cv2.boundingRect(mask.astype(np.uint8))
                X_WO = training["poses"][name]
                p_C = X_CW @ X_WO.translation()
                uv = (self._K @ p_C)[:2] / p_C[2]
                p_W = X_WO.rotation().matrix() @ model_point_cloud(name, 500)
                self._templates.setdefault(name, []).append(
                    {
                        "patch": training["rgb"][y : y + h, x : x + w],
                        "centre": uv - [x, y],
                        "depth": p_C[2],
                        "R_WO": X_WO.rotation(),
                        "height": np.ptp(p_W[2]),
                    }
                )
        # END SOLUTION

    def CalcPoseBundle(self, context, output):
        # BEGIN SOLUTION: find the objects in the image and output.set_value({name: X_WO}), their poses in the world frame
        rgb = np.ascontiguousarray(self._rgb.Eval(context).data[:, :, :3])
        small = cv2.resize(rgb, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        R_WC = self._X_WC.rotation().matrix()
        p_WC = self._X_WC.translation()
        poses = {}
        for name, templates in self._templates.items():
            # The best match of the object's templates wins: its view is turned most like it.
            matches = [(self._find(rgb, small, t), t) for t in templates]
            matches = [(m, t) for m, t in matches if m is not None]
            if not matches:
                continue
            (_, u, v, scale), template = max(matches, key=lambda mt: mt[0][0])
            ray_C = np.linalg.solve(self._K, [u, v, 1.0])  # towards the object, with z = 1
            z = template["depth"] / scale  # it looks `scale` times as large: it is closer
            z = self._on_support(ray_C, z, template["height"])
            p_C = z * ray_C
            p_W = R_WC @ p_C + p_WC
            poses[name] = RigidTransform(template["R_WO"], p_W)
        output.set_value(poses)
        # END SOLUTION

    def _find(self, rgb, small, template, min_score=0.5):
        # BEGIN SOLUTION: (a helper of ours; yours may differ)
        # (score, u, v, scale) of the template's best match, or None: coarse at half the
        # resolution (scales 0.7 to 1.5), then fine around the best match.
        patch = cv2.resize(template["patch"], None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        _, coarse = self._best_match(small, patch, np.arange(0.7, 1.51, 0.08))
        if coarse is None:
            return None
        s0, x0, y0 = coarse[0], max(2 * coarse[1] - 16, 0), max(2 * coarse[2] - 16, 0)
        h, w = template["patch"].shape[:2]
        window = rgb[y0 : y0 + int(h * (s0 + 0.08)) + 32, x0 : x0 + int(w * (s0 + 0.08)) + 32]
        score, fine = self._best_match(
            window, template["patch"], np.arange(s0 - 0.06, s0 + 0.061, 0.02)
        )
        if fine is None or score < min_score:
            return None
        s, x, y = fine
        u, v = np.array([x0 + x, y0 + y]) + s * template["centre"]
        return score, u, v, s
        # END SOLUTION

    def _on_support(self, ray_C, z, height, sigma_z=0.01, sigma_range=0.04):
        # BEGIN SOLUTION: (a helper of ours; yours may differ)
        # Upright on a surface, the object's centre is half its height above it: move it along
        # the camera's ray towards the nearest such height, as far as the uncertainty of its
        # distance (sigma_range of it) allows. With p(z) = p_WC + z R_WC ray_C, the depth z
        # minimising ((p_z(z) - z_c) / sigma_z)^2 + ((z - z_0) / (sigma_range z_0))^2.
        ray_W = self._X_WC.rotation().matrix() @ ray_C
        p_WC = self._X_WC.translation()
        height_now = p_WC[2] + z * ray_W[2]
        z_c = min((top + height / 2 for top in SUPPORT_TOPS_Z), key=lambda c: abs(c - height_now))
        a, w = ray_W[2] / sigma_z**2, 1 / (sigma_range * z) ** 2
        return (a * (z_c - p_WC[2]) + w * z) / (a * ray_W[2] + w)
        # END SOLUTION

    @staticmethod
    def _best_match(image, patch, scales):
        # BEGIN SOLUTION: (a helper of ours; yours may differ)
        # (score, (scale, x, y)) of the best normalised cross-correlation of `patch`, resized by
        # each of `scales`, in `image` (x, y: the top left corner of the match).
        best = (-np.inf, None)
        for s in scales:
            p = cv2.resize(patch, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
            if min(p.shape[:2]) < 4 or p.shape[0] > image.shape[0] or p.shape[1] > image.shape[1]:
                continue
            r = cv2.matchTemplate(image, p, cv2.TM_CCOEFF_NORMED)
            j = int(np.argmax(r))
            if r.flat[j] > best[0]:
                best = (r.flat[j], (s,) + divmod(j, r.shape[1])[::-1])
        return best
        # END SOLUTION


# %% [markdown]
# Your System's ports, and whether the builders accept it in place of DOPE (`CheckModulePorts`
# against the contract table, as for the hardware station, which has no ground truth):

# %%
# NBVAL_CHECK_OUTPUT
mine = MyPoseEstimator(CAMERA_INFO, X_WC)
print(list_ports(mine))
CheckModulePorts("pose_estimator", mine, simulation=False)
print("the builders accept it")


# %% [markdown]
# ## Drop it in
#
# The builders take a module as a System or as a function of the station that makes one. The
# perception half of the full stack (thesis fig. 6-2, `BuildPerceptionDiagram`) with your
# estimator, on the shipped cabinet scene, against the simulator's ground truth: how far each
# position is from the truth, and ADD-S (chapter 3) before and after the refinement. (Here the
# gripper hides half of the sugar box, which our template matching then misses; in the graded
# scenes most of every object is in view.)


# %%
def make_my_estimator(station):
    return MyPoseEstimator(camera_info(camera.intrinsics), station.camera_pose("0"))


perception = BuildPerceptionDiagram(scenario, pose_estimator=make_my_estimator)
context = perception.diagram.CreateDefaultContext()
estimates = perception.diagram.GetOutputPort("pose_bundle").Eval(context)
errors = perception.errors(context)
print("| object | estimate: position error | ADD-S | refined: ADD-S |")
print("| --- | ---: | ---: | ---: |")
for name, error in errors.items():
    print(
        f"| {name} | {100 * error['estimate']['translation_m']:.1f} cm "
        f"| {100 * error['estimate']['add_m']:.1f} cm | {100 * error['refined']['add_m']:.1f} cm |"
    )

# %%
# NBVAL_CHECK_OUTPUT
print(
    f"found {len(estimates)} of {len(scenario.manipulands)} objects;",
    sum(e["estimate"]["translation_m"] < 0.05 for e in errors.values()),
    "within 5 cm;",
    sum(e["refined"]["add_m"] < BENCHMARK_ADD_THRESHOLD for e in errors.values()),
    "refined under the benchmark's 2 cm",
)

# %% [markdown]
# ## The full stack, with your estimator
#
# The same argument swaps it into the full stack (thesis fig. 6-1), here with chapter 4's
# stowing tree: everything after the estimator, the refinement, the tracker, the tree and the
# runner, is unchanged. The diagram, and the estimator's connections:

# %%
full = BuildFullStackDiagram(scenario, MakeStowingTree, pose_estimator=make_my_estimator)
show_port_graph(full.diagram)

# %%
# NBVAL_CHECK_OUTPUT
estimator = full.pose_estimator
print("the estimator:", estimator.get_name(), "a", type(estimator).__name__)
print(
    "\n".join(
        sorted(
            f"{src.get_name()}.{src.get_output_port(j).get_name()} -> "
            f"{dst.get_name()}.{dst.get_input_port(i).get_name()}"
            for (dst, i), (src, j) in full.diagram.connection_map().items()
            if estimator in (src, dst)
        )
    )
)

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your System on the grader's own secret scenes (their
# images are in `autograder/inputs/`, their true poses are not), compared with the
# ground truth as the autograder compares them. The score is the one the autograder will give; a
# line that is not full marks says what differs and, for the mistakes it recognises (poses in
# the camera frame, a transposed or missing rotation or translation, names the grader does not
# know, missing objects, a wrong orientation), which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("integration/pose_estimator_swap", MyPoseEstimator)

# %% [markdown]
# ## Going further
#
# - Add the optional `annotated_image` output (an `ImageRgba8U`: the input with what you found
#   drawn on it); `BuildPerceptionDiagram` exports it.
# - Run the stowing task of chapter 5 with your estimator
#   (`run_stowing_with_perception(seed=0, pose_estimator=make_my_estimator)`): does the can get
#   stowed? Compare the time of one look with DOPE's.
# - Template matching fails when an object turns far from its training view, or when the arm
#   hides most of it. Which of the course's estimators degrades more gracefully, and why?
