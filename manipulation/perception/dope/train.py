"""Trains the belief-map network on rendered scenes and writes the shipped weights.

    python -m manipulation.perception.dope.train                 # the shipped weights.pt
    python -m manipulation.perception.dope.train --setup clutter_bins   # weights_clutter_bins.pt
    python -m manipulation.perception.dope.train --images 400 --epochs 2 --out /tmp/w.pt

It renders the training and validation scenes (`data.py`) into a cache folder outside the
repository (`~/.cache/manipulation/dope`, or $MANIPULATION_CACHE/dope), reusing them when
they are there, then trains on the CPU: one torch thread (two threads crawl when another
process shares the two cores) and bfloat16 convolutions where the CPU has them (AVX-512 BF16
or AMX; `--precision fp32` otherwise). Everything is seeded: the same arguments on the same
machine give the same weights. Training takes most of the time, rendering a small part of it.

Training follows DOPE's recipe on a smaller budget: Gaussian belief-map targets around each
projected keypoint, colour jitter and noise on top of the rendered domain randomisation, and
128 x 128 crops, most of them around an object (a fifth of the image's cost, and nearly all
of its signal). The loss is a focal binary cross-entropy that takes soft targets (Li et al.
2020's "quality focal loss"), which learns sparse peaks much faster than DOPE's L2 loss, plus
an L1 loss on the sub-cell offsets; it takes each object's keypoints in the order of whichever
of its shape symmetries the network agrees with (see `keypoint_loss`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from pydrake.math import RigidTransform
from tqdm import tqdm

from manipulation.perception.dope import data as dope_data
from manipulation.perception.dope.estimator import DopeDetector, weights_for_setup
from manipulation.perception.dope.keypoints import (
    NUM_KEYPOINTS,
    OBJECT_NAMES,
    estimator_camera,
    make_camera_info,
    symmetric_permutations,
    symmetric_rotation_error,
)
from manipulation.perception.dope.network import (
    INPUT_SIZE,
    STRIDE,
    BeliefNet,
    image_to_map,
    preprocess,
    save_weights,
)
from manipulation.station import SETUPS

DEFAULT_OUT = Path(__file__).parent / "weights.pt"
SIGMA = 1.5  # belief-map Gaussian, in cells (a cell is 8 camera pixels)
OFFSET_RADIUS = 2.0  # cells around a keypoint that learn its offset
# An object counts (positive targets) when this much of it and this many pixels are seen;
# one seen less than that, but seen, is left out of the loss (neither object nor background).
MIN_VISIBILITY = 0.3
MIN_PIXELS = 100
CROP = (128, 128)  # (height, width) of the training crops, in network pixels
P_RANDOM_CROP = 0.25
# A crop around an object is centred on it give or take 1 / (2 CROP_JITTER) of the crop.
CROP_JITTER = 1.5
# Augmentation: brightness and per-channel gain factors, contrast factor, the spread of the
# Gaussian noise (image values in [0, 1]), and how often a batch image is blurred.
BRIGHTNESS = (0.7, 1.3)
CHANNEL_GAIN = (0.85, 1.15)
CONTRAST = (0.7, 1.3)
MAX_NOISE = 0.04
P_BLUR = 0.2
# AdamW's weight decay, and the share of the one-cycle schedule that warms the rate up.
WEIGHT_DECAY = 1e-4
WARMUP = 0.15
# The held-out metrics count an object seen with at least this many pixels.
EVAL_MIN_PIXELS = 300


def cache_dir() -> Path:
    root = os.environ.get("MANIPULATION_CACHE", "~/.cache/manipulation")
    return Path(root).expanduser() / "dope"


def ensure_data(
    folder: Path, num_images: int, seed: int, workers: int, setup: str = "cabinet"
) -> dict:
    """The dataset in `folder`, rendered unless an identical one (same version, seed and
    randomisation, at least as many images) is there already."""
    labels = folder / "labels.json"
    if labels.exists():
        data = dope_data.load(folder)
        meta = data["meta"]
        if (
            meta["version"] == dope_data.DATA_VERSION
            and meta["seed"] == seed
            and dope_data.dataset_setup(data) == setup
            and meta["num_images"] >= num_images
            and meta["randomization"]
            == json.loads(json.dumps(dataclasses.asdict(dope_data.Randomization())))
        ):
            print(f"reusing {meta['num_images']} rendered scenes in {folder}")
            data["samples"] = data["samples"][:num_images]
            return data
    return dope_data.generate(folder, num_images, seed, workers=workers, setup=setup)


def load_arrays(folder: Path, data: dict):
    """Network-resolution images (N, H, W, 3) uint8, keypoints in belief-map coordinates
    (N, objects, 9, 2) and each object's role (N, objects): 1 positive, 0 background (absent
    or unseen), -1 left out."""
    samples = data["samples"]
    images = np.empty((len(samples), INPUT_SIZE[1], INPUT_SIZE[0], 3), np.uint8)
    keypoints = np.zeros((len(samples), len(OBJECT_NAMES), NUM_KEYPOINTS, 2), np.float32)
    role = np.zeros((len(samples), len(OBJECT_NAMES)), np.int8)
    for i, s in enumerate(tqdm(samples, desc="loading images", unit="img", leave=False)):
        images[i] = preprocess(cv2.imread(str(folder / s["image"]))[:, :, ::-1])
        for j, name in enumerate(OBJECT_NAMES):
            o = s["objects"][name]
            if not o["present"] or o["visible_pixels"] == 0:
                continue
            kp = np.array(o["keypoints"])
            if (
                o["visibility"] >= MIN_VISIBILITY
                and o["visible_pixels"] >= MIN_PIXELS
                and np.all(np.isfinite(kp))
            ):
                role[i, j] = 1
                keypoints[i, j] = image_to_map(kp)
            else:
                role[i, j] = -1
    return images, keypoints, role


def belief_targets(keypoints: torch.Tensor, role: torch.Tensor, h: int, w: int):
    """For a batch's keypoints (B, objects, 9, 2) in belief-map coordinates and the objects'
    roles (B, objects): the Gaussian belief targets (B, objects * 9, h, w), the loss mask
    (B, objects * 9, 1, 1), the offset targets (B, objects * 9, 2, h, w) from each cell's
    centre to the keypoint (cells) and their weights (B, objects * 9, h, w): 1 within
    OFFSET_RADIUS cells of a seen object's keypoint."""
    B, num_objects = role.shape
    u = keypoints[..., 0].reshape(B, num_objects * NUM_KEYPOINTS, 1, 1)
    v = keypoints[..., 1].reshape(B, num_objects * NUM_KEYPOINTS, 1, 1)
    xs = torch.arange(w, dtype=torch.float32).view(1, 1, 1, w) + 0.5
    ys = torch.arange(h, dtype=torch.float32).view(1, 1, h, 1) + 0.5
    du, dv = (u - xs).expand(B, -1, h, w), (v - ys).expand(B, -1, h, w)
    d2 = du**2 + dv**2
    positive = (role == 1).repeat_interleave(NUM_KEYPOINTS, 1).view(B, -1, 1, 1)
    mask = (role != -1).repeat_interleave(NUM_KEYPOINTS, 1).view(B, -1, 1, 1)
    target = torch.exp(-d2 / (2 * SIGMA**2)) * positive
    offset_weight = (d2 <= OFFSET_RADIUS**2) * positive
    return target, mask.float(), torch.stack([du, dv], 2), offset_weight.float()


def _symmetry_channels() -> torch.Tensor:
    """(4, objects * 9) channel orders: for each of (up to) four shape symmetries, the target
    channel each output channel is compared with (an object with fewer symmetries repeats
    them)."""
    orders = np.zeros((4, len(OBJECT_NAMES) * NUM_KEYPOINTS), np.int64)
    for j, name in enumerate(OBJECT_NAMES):
        perms = symmetric_permutations(name)
        for k in range(4):
            orders[k, j * NUM_KEYPOINTS : (j + 1) * NUM_KEYPOINTS] = (
                j * NUM_KEYPOINTS + perms[k % len(perms)]
            )
    return torch.from_numpy(orders)


SYMMETRY_CHANNELS = _symmetry_channels()


def keypoint_loss(logits, offsets, target, mask, offset_target, offset_weight):
    """Quality focal loss on the beliefs plus the L1 error of the offsets, per keypoint of a
    seen object. Per object, the targets are taken in whichever of its shape symmetries'
    keypoint orders the beliefs agree with best: the cuboid at X_CO S is the same cuboid, and
    telling them apart needs texture cues that a small network learns slowly."""
    B, C, h, w = logits.shape
    p = torch.sigmoid(logits)
    with torch.no_grad():
        agreement = torch.stack(
            [
                (p * target[:, order]).sum((2, 3)).view(B, -1, NUM_KEYPOINTS).sum(2)
                for order in SYMMETRY_CHANNELS
            ]
        )  # (orders, B, objects)
        best = agreement.argmax(0).repeat_interleave(NUM_KEYPOINTS, 1)  # (B, C)
        order = SYMMETRY_CHANNELS[best, torch.arange(C)]  # (B, C): target channel of each
    pick = order.view(B, C, 1, 1).expand(B, C, h, w)
    t = target.gather(1, pick)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, t, reduction="none")
    belief = ((bce * (p - t).square()).sum((2, 3)) * mask.view(B, C)).sum()  # beta = 2
    wgt = offset_weight.gather(1, pick)
    offset_t = offset_target.gather(1, order.view(B, C, 1, 1, 1).expand(B, C, 2, h, w))
    error = (offsets - offset_t).abs().sum(2)
    offset = ((error * wgt).sum((2, 3)) / wgt.sum((2, 3)).clamp(min=1)).sum()
    return (belief + offset) / target.flatten(2).amax(2).gt(0.5).sum().clamp(min=1)


def augment(x: torch.Tensor, gen: torch.Generator) -> torch.Tensor:
    """Colour jitter and sensor noise on a batch (B, 3, H, W) in [0, 1]."""
    B = x.shape[0]

    def uniform(lo, hi, *shape):
        return lo + (hi - lo) * torch.rand(*shape, generator=gen)

    x = x * uniform(*BRIGHTNESS, B, 1, 1, 1) * uniform(*CHANNEL_GAIN, B, 3, 1, 1)
    mean = x.mean((1, 2, 3), keepdim=True)
    x = (x - mean) * uniform(*CONTRAST, B, 1, 1, 1) + mean
    x = x + torch.randn(x.shape, generator=gen) * uniform(0.0, MAX_NOISE, B, 1, 1, 1)
    blur = torch.rand(B, generator=gen) < P_BLUR
    if blur.any():
        x[blur] = torch.nn.functional.avg_pool2d(x[blur], 3, 1, 1, count_include_pad=False)
    return x.clamp(0, 1)


def random_crops(images, keypoints, role, gen: torch.Generator):
    """Crops (B, 3, CROP) of a batch, and its keypoints moved into the crops' belief maps.
    Most crops are centred (give or take a third of a crop) on a random object that is seen:
    the object-free rest of the image teaches little, and at a fifth of the image's area a
    crop costs a fifth of its time. The others are anywhere."""
    B, _, H, W = images.shape
    h, w = CROP
    top = torch.randint(0, H - h + 1, (B,), generator=gen)
    left = torch.randint(0, W - w + 1, (B,), generator=gen)
    for b in range(B):
        seen = torch.nonzero(role[b] == 1).ravel()
        if len(seen) == 0 or torch.rand(1, generator=gen) < P_RANDOM_CROP:
            continue
        j = seen[torch.randint(len(seen), (1,), generator=gen)]
        u, v = (keypoints[b, j, -1] * STRIDE).ravel().tolist()  # its centroid, network pixels
        du, dv = (
            (torch.rand(2, generator=gen) - 0.5) * torch.tensor([w, h]) / CROP_JITTER
        ).tolist()
        left[b] = int(np.clip(round(u + du - w / 2), 0, W - w))
        top[b] = int(np.clip(round(v + dv - h / 2), 0, H - h))
    crops = torch.stack(
        [images[b, :, top[b] : top[b] + h, left[b] : left[b] + w] for b in range(B)]
    )
    shift = torch.stack([left, top], 1).float().view(B, 1, 1, 2) / STRIDE
    return crops, keypoints - shift


def evaluate(
    net: BeliefNet,
    folder: Path,
    data: dict,
    images: np.ndarray,
    keypoints: np.ndarray,
    role: np.ndarray,
    min_visibility: float = 0.5,
) -> dict:
    """Held-out metrics of the whole estimator (belief maps, peaks, PnP) on `data`: the
    belief loss, and for objects at least `min_visibility` visible with EVAL_MIN_PIXELS or more
    pixels the detection rate and the position and rotation errors of the detected ones (for
    the soup can, the angle between the axes)."""
    net.eval()
    info = make_camera_info(
        estimator_camera(data["meta"]["camera_name"], dope_data.dataset_setup(data))
    )
    detector = DopeDetector(info, network=(net, OBJECT_NAMES))
    losses, found, total, dp, dR, false_positives = [], 0, 0, [], [], 0
    with torch.inference_mode():
        for i, s in enumerate(data["samples"]):
            x = torch.from_numpy(images[i : i + 1]).permute(0, 3, 1, 2).float() / 255
            logits, offsets = net(x)
            targets = belief_targets(
                torch.from_numpy(keypoints[i : i + 1]),
                torch.from_numpy(role[i : i + 1]),
                *logits.shape[-2:],
            )
            losses.append(float(keypoint_loss(logits, offsets, *targets)))
            rgb = cv2.imread(str(folder / s["image"]))[:, :, ::-1]
            detections = {d.name: d for d in detector.detect(rgb)}
            for name, o in s["objects"].items():
                seen = (
                    o["present"]
                    and o["visibility"] >= min_visibility
                    and o["visible_pixels"] >= EVAL_MIN_PIXELS
                )
                if not o["present"] or o["visible_pixels"] == 0:
                    false_positives += name in detections
                if not seen:
                    continue
                total += 1
                if name not in detections:
                    continue
                found += 1
                X_CO = RigidTransform(np.array(o["X_CO"]))
                X_est = detections[name].X_CO
                dp.append(np.linalg.norm(X_est.translation() - X_CO.translation()))
                dR.append(symmetric_rotation_error(name, X_est.rotation(), X_CO.rotation()))
    net.train()
    dp, dR = np.array(dp), np.array(dR)
    return {
        "loss": float(np.mean(losses)),
        "objects": total,
        "detection_rate": found / max(total, 1),
        "false_positives_of_absent": false_positives,
        "median_position_error_m": float(np.median(dp)) if len(dp) else float("nan"),
        "within_2cm": float((dp < 0.02).mean()) if len(dp) else 0.0,
        "within_5cm": float((dp < 0.05).mean()) if len(dp) else 0.0,
        "median_rotation_error_deg": float(np.median(dR)) if len(dR) else float("nan"),
        "within_20deg": float((dR < 20).mean()) if len(dR) else 0.0,
    }


def train(
    seed: int = 0,
    num_images: int = 2000,
    epochs: int = 26,
    out: Path | None = None,
    num_val: int = 120,
    batch_size: int = 16,
    lr: float = 4e-3,
    width: int = 48,
    workers: int = 2,
    threads: int = 1,
    bf16: bool | None = None,
    setup: str = "cabinet",
) -> dict:
    """Renders (or reuses) the scenes of `setup` and trains; writes the weights to `out`
    (default: the shipped weights of the setup, `estimator.weights_for_setup`)."""
    out = weights_for_setup(setup) if out is None else out
    t0 = time.perf_counter()
    bf16 = _configure_torch(seed, threads, bf16)

    images, keypoints, role, val_folder, val_data, val_arrays, t_data, t_load = _training_data(
        seed, num_images, num_val, workers, setup, t0
    )
    print(
        f"data: {len(images)} training and {len(val_arrays[0])} validation scenes, "
        f"{t_data:.0f} s rendering, {t_load:.0f} s loading; training with {threads} "
        f"thread(s) in {'bfloat16' if bf16 else 'float32'}"
    )

    # channels_last: oneDNN's convolutions run faster on it on CPU.
    net = BeliefNet(len(OBJECT_NAMES), width=width).to(memory_format=torch.channels_last)
    net.train()
    optimizer = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=WEIGHT_DECAY)
    steps_per_epoch = len(images) // batch_size
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=lr, total_steps=epochs * steps_per_epoch, pct_start=WARMUP
    )
    gen = torch.Generator().manual_seed(seed)
    t_train = time.perf_counter()
    epoch_losses, running = _train_epochs(
        net,
        optimizer,
        schedule,
        gen,
        images,
        keypoints,
        role,
        epochs,
        steps_per_epoch,
        batch_size,
        bf16,
    )
    t_train = time.perf_counter() - t_train
    final_loss = float(np.mean(running[-max(1, steps_per_epoch // 4) :]))
    metrics = evaluate(net, val_folder, val_data, *val_arrays)
    total = time.perf_counter() - t0
    report = {
        "setup": setup,
        "seed": seed,
        "images": num_images,
        "epochs": epochs,
        "batch_size": batch_size,
        "threads": threads,
        "bf16": bool(bf16),
        "final_training_loss": final_loss,
        "epoch_losses": epoch_losses,
        "validation": metrics,
        "seconds_rendering": round(t_data, 1),
        "seconds_training": round(t_train, 1),
        "seconds_total": round(total, 1),
    }
    out = Path(out)
    save_weights(net, out, OBJECT_NAMES, extra=report)
    _print_summary(final_loss, seed, metrics, t_data, t_train, total, out)
    return report


def _configure_torch(seed: int, threads: int, bf16: bool | None) -> bool:
    """Seeds torch, makes it deterministic on `threads` threads; returns `bf16` (None: auto)."""
    if bf16 is None:
        # bfloat16 convolutions (AVX-512 BF16 / AMX) train about twice as fast; elsewhere
        # they are emulated and slow.
        bf16 = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)
    # Denormal floats make CPU convolutions crawl once weights get small.
    torch.set_flush_denormal(True)
    return bf16


def _training_data(seed: int, num_images: int, num_val: int, workers: int, setup: str, t0: float):
    """Renders (or reuses) and loads the training and validation scenes, timed from `t0`."""
    root = cache_dir()
    prefix = "" if setup == "cabinet" else f"{setup}_"
    train_folder = root / f"{prefix}train_seed{seed}"
    val_folder = root / f"{prefix}val_seed{seed + 1000}"
    train_data = ensure_data(train_folder, num_images, seed, workers, setup)
    val_data = ensure_data(val_folder, num_val, seed + 1000, workers, setup)
    t_data = time.perf_counter() - t0
    images, keypoints, role = load_arrays(train_folder, train_data)
    val_arrays = load_arrays(val_folder, val_data)
    t_load = time.perf_counter() - t0 - t_data
    return images, keypoints, role, val_folder, val_data, val_arrays, t_data, t_load


def _print_summary(final_loss, seed, metrics, t_data, t_train, total, out: Path) -> None:
    """Prints the final training loss, the held-out metrics and the time taken."""
    print(f"final training loss {final_loss:.4f}")
    print(
        "validation (held-out scenes, seed {}): {}".format(
            seed + 1000,
            json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in metrics.items()}),
        )
    )
    print(
        f"time: {t_data:.0f} s rendering, {t_train:.0f} s training, {total:.0f} s in all; "
        f"weights {out} ({out.stat().st_size / 1e6:.2f} MB)"
    )


def _train_epochs(
    net,
    optimizer,
    schedule,
    gen,
    images,
    keypoints,
    role,
    epochs: int,
    steps_per_epoch: int,
    batch_size: int,
    bf16: bool,
):
    """`epochs` passes over the training arrays (`load_arrays`) in random batches (from `gen`)
    of random crops, augmented. Returns (each epoch's mean loss, the last epoch's losses)."""
    images_t = torch.from_numpy(images)
    keypoints_t, role_t = torch.from_numpy(keypoints), torch.from_numpy(role)
    epoch_losses = []
    for epoch in range(epochs):
        order = torch.randperm(len(images), generator=gen)
        running = []
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch + 1}/{epochs}", unit="batch")
        for step in bar:
            idx = order[step * batch_size : (step + 1) * batch_size]
            x = images_t[idx].permute(0, 3, 1, 2).float().div_(255)
            x, kp = random_crops(x, keypoints_t[idx], role_t[idx], gen)
            x = augment(x, gen).contiguous(memory_format=torch.channels_last)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                logits, offsets = net(x)
            logits, offsets = logits.float(), offsets.float()
            targets = belief_targets(kp, role_t[idx], *logits.shape[-2:])
            loss = keypoint_loss(logits, offsets, *targets)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            schedule.step()
            running.append(float(loss.detach()))
            bar.set_postfix(loss=f"{np.mean(running[-50:]):.3f}")
        epoch_losses.append(float(np.mean(running)))
    return epoch_losses, running


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--images", type=int, default=2000, help="training scenes to render")
    parser.add_argument("--epochs", type=int, default=26)
    parser.add_argument("--val-images", type=int, default=120)
    parser.add_argument(
        "--setup",
        choices=SETUPS,
        default="cabinet",
        help="the station setup whose scenes it trains on",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where to write the weights (default: the setup's shipped file)",
    )
    parser.add_argument("--workers", type=int, default=2, help="rendering processes")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--lr", type=float, default=4e-3)
    parser.add_argument("--precision", choices=["auto", "bf16", "fp32"], default="auto")
    args = parser.parse_args()
    train(
        args.seed,
        args.images,
        args.epochs,
        args.out,
        args.val_images,
        lr=args.lr,
        workers=args.workers,
        threads=args.threads,
        bf16={"auto": None, "bf16": True, "fp32": False}[args.precision],
        setup=args.setup,
    )


if __name__ == "__main__":
    main()
