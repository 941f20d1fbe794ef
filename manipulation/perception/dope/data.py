"""Seeded training and test data for the DOPE-like pose estimator: rendered scenes of a
station setup with exact keypoint labels.

    python -m manipulation.perception.dope.data --out /tmp/dope_data --images 100 --seed 1
    python -m manipulation.perception.dope.data --out /tmp/bins --images 100 --setup clutter_bins

`generate` renders the scenes (`scenes.py`: random placements, occluders, distractors, lights)
and writes each image with its labels (`keypoints.py`: per object its pose X_CO, its cuboid's
keypoints in pixels, how much of it is visible). The same seed and image count give the same
files (on one machine). The label geometry and the randomisation's knobs are re-exported here.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from manipulation.perception.dope.keypoints import (
    ESTIMATOR_CAMERA,
    NUM_KEYPOINTS,
    OBJECT_NAMES,
    SHAPE_SYMMETRIES,
    SYMMETRIC_ABOUT_Y,
    cuboid_points,
    estimator_camera,
    intrinsic_matrix,
    keypoint_pose,
    keypoints_2d,
    make_camera_info,
    project,
    silhouette_area,
    symmetric_permutations,
    symmetric_rotation_error,
    visibility,
)
from manipulation.perception.dope.scenes import Randomization, SceneRenderer, random_textures
from manipulation.station import SETUPS

# Bumped whenever what the generator writes changes, so stale caches are not reused.
DATA_VERSION = 2

__all__ = [
    "DATA_VERSION",
    "ESTIMATOR_CAMERA",
    "NUM_KEYPOINTS",
    "OBJECT_NAMES",
    "Randomization",
    "SETUPS",
    "SHAPE_SYMMETRIES",
    "SYMMETRIC_ABOUT_Y",
    "cuboid_points",
    "dataset_setup",
    "estimator_camera",
    "generate",
    "intrinsic_matrix",
    "keypoint_pose",
    "keypoints_2d",
    "load",
    "make_camera_info",
    "project",
    "silhouette_area",
    "symmetric_permutations",
    "symmetric_rotation_error",
    "visibility",
]


def _render_chunk(args) -> list[dict]:
    """Renders samples [first, last) of chunk `c` into `out` (one process's share)."""
    out, seed, c, first, last, r, textures, camera_name, setup = args
    rng = np.random.default_rng([seed, c])
    # One renderer (lights, background, distractor set) per chunk: building it is the slow
    # part, placing things is not.
    renderer = SceneRenderer(rng, r, textures, estimator_camera(camera_name, setup), setup)
    samples = []
    for i in range(first, last):
        scene = renderer.sample(rng)
        rgb, label = renderer.render(scene)
        cv2.imwrite(str(out / "images" / f"{i:06d}.png"), rgb[:, :, ::-1])
        cv2.imwrite(str(out / "labels" / f"{i:06d}.png"), label.astype(np.uint16))
        samples.append(
            {
                "image": f"images/{i:06d}.png",
                "label_image": f"labels/{i:06d}.png",
                "X_WC": scene["X_WC"].GetAsMatrix4().tolist(),
                "objects": renderer.labels_of(scene, label),
            }
        )
    return samples, renderer.labels


def generate(
    out: str | Path,
    num_images: int,
    seed: int = 0,
    *,
    camera_name: str = ESTIMATOR_CAMERA,
    chunk: int = 16,
    randomization: Randomization | None = None,
    workers: int = 1,
    progress: bool = True,
    setup: str = "cabinet",
) -> dict:
    """Renders `num_images` samples into `out`: `images/{i:06d}.png` (RGB),
    `labels/{i:06d}.png` (the label image, 16-bit) and `labels.json` (camera, object order,
    per sample X_WC and per object its labels). Sample i depends only on `seed`, `chunk` and
    i (not on `workers`), so a larger dataset starts with a smaller one. Returns the labels."""
    out = Path(out)
    r = randomization or Randomization()
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    textures = random_textures(out / "textures", np.random.default_rng([seed, 1 << 30]))
    jobs = [
        (out, seed, c, c * chunk, min(num_images, (c + 1) * chunk), r, textures, camera_name, setup)
        for c in range((num_images + chunk - 1) // chunk)
    ]
    start = time.perf_counter()
    samples, labels = [], None
    with tqdm(total=num_images, desc="rendering scenes", unit="img", disable=not progress) as bar:
        if workers > 1:
            # Fresh processes: a forked VTK/EGL context is not safe to reuse.
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for chunk_samples, chunk_labels in pool.imap(_render_chunk, jobs):
                    samples += chunk_samples
                    labels = chunk_labels
                    bar.update(len(chunk_samples))
        else:
            for job in jobs:
                chunk_samples, labels = _render_chunk(job)
                samples += chunk_samples
                bar.update(len(chunk_samples))
    info = make_camera_info(estimator_camera(camera_name, setup))
    data = {
        "meta": {
            "version": DATA_VERSION,
            "seed": seed,
            "num_images": num_images,
            "chunk": chunk,
            "camera_name": camera_name,
            "camera_info": [
                info.width(),
                info.height(),
                info.focal_x(),
                info.focal_y(),
                info.center_x(),
                info.center_y(),
            ],
            "object_names": list(OBJECT_NAMES),
            "render_labels": labels,
            "randomization": dataclasses.asdict(r),
        },
        "samples": samples,
    }
    if setup != "cabinet":
        # Only then: a cabinet dataset names no setup (`dataset_setup` reads that as the
        # cabinet), so its labels, and the training cache keyed on them, do not change.
        data["meta"]["setup"] = setup
    (out / "labels.json").write_text(json.dumps(data))
    # Kept out of labels.json, which is the same for the same seed.
    data["seconds"] = round(time.perf_counter() - start, 1)
    return data


def dataset_setup(data: dict) -> str:
    """The setup a dataset (`generate`'s labels) was rendered in."""
    return data["meta"].get("setup", "cabinet")


def load(folder: str | Path) -> dict:
    """Reads a dataset written by `generate`."""
    return json.loads((Path(folder) / "labels.json").read_text())


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--images", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--setup", choices=SETUPS, default="cabinet")
    args = parser.parse_args()
    data = generate(args.out, args.images, args.seed, workers=args.workers, setup=args.setup)
    print(f"wrote {args.images} samples to {args.out} in {data['seconds']} s")


if __name__ == "__main__":
    main()
