"""The belief-map network: one RGB image in, per object 9 belief maps out (8 cuboid corners and
the centroid), in the spirit of DOPE (Tremblay et al. 2018), small enough to train on a CPU.

DOPE runs VGG-19 features through six stages of belief maps and affinity fields. Here the
scenes hold at most one instance of each object, so the affinity fields that group keypoints
into instances are not needed: each belief map has one peak, its maximum. The network is a
small encoder-decoder (U-Net-like, plain torch): four stride-2 stages down to 1/16 of the
input, then back up to 1/4 with skip connections, so each output cell sees the whole object
(for the largest box, about 80 pixels of the network's input) while keeping 4-pixel cells.
Beside each belief map it predicts, per cell, the offset from the cell's centre to the
keypoint, which places a peak to a fraction of a cell (a belief blob at an object's outline is
lopsided, so its centroid is not). One stage suffices; DOPE's refinement stages would double
the cost of training.

Coordinates: a "continuous" pixel coordinate u puts pixel i's area at [i, i + 1), the
convention of the labels (`keypoints.py`). Downscaling the image by `INPUT_SCALE` with
cv2.INTER_AREA and taking maps at `STRIDE` are then both plain divisions; see `image_to_map`.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
from torch import nn

# The network sees the camera's 640 x 480 image downscaled by 2 (cv2.INTER_AREA).
INPUT_SCALE = 2
INPUT_SIZE = (320, 240)  # (width, height) of the network's input
STRIDE = 4  # belief-map cell size in input pixels
NUM_KEYPOINTS = 9  # 8 cuboid corners, then the centroid
# Per-channel mean and spread of the input, roughly those of the training images.
_MEAN = (0.45, 0.45, 0.45)
_STD = (0.25, 0.25, 0.25)
# The beliefs' initial logit: sigmoid(-4.6) is about 0.01, the share of positive cells.
INITIAL_BELIEF_LOGIT = -4.6


def _conv(c_in: int, c_out: int, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class BeliefNet(nn.Module):
    """Image (B, 3, H, W), float in [0, 1] -> (belief-map logits (B, num_objects * 9, H/4, W/4),
    offsets (B, num_objects * 9, 2, H/4, W/4)). Channel `9 * i + k` is keypoint k of object i;
    a sigmoid of it is the belief in [0, 1]. Near a keypoint, its offset channels point from
    the cell's centre to the keypoint (in cells): the belief says where, coarsely, the offset
    says exactly (as CenterNet's offsets do), which a skewed belief blob cannot."""

    def __init__(self, num_objects: int, width: int = 32):
        super().__init__()
        w = width
        self.num_objects = num_objects
        self.width = width
        self.register_buffer("mean", torch.tensor(_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(_STD).view(1, 3, 1, 1))
        self.enc1 = nn.Sequential(_conv(3, w // 2, 2), _conv(w // 2, w // 2))  # 1/2
        self.enc2 = nn.Sequential(_conv(w // 2, w, 2), _conv(w, w))  # 1/4
        self.enc3 = nn.Sequential(_conv(w, 2 * w, 2), _conv(2 * w, 2 * w))  # 1/8
        # At 1/16, dilated convolutions widen the context to the whole of a large object.
        self.enc4 = nn.Sequential(
            _conv(2 * w, 4 * w, 2), _conv(4 * w, 4 * w), _conv(4 * w, 4 * w, dilation=2)
        )  # 1/16
        self.dec3 = nn.Sequential(_conv(4 * w + 2 * w, 2 * w), _conv(2 * w, 2 * w))  # 1/8
        self.dec2 = nn.Sequential(_conv(2 * w + w, 2 * w), _conv(2 * w, 2 * w))  # 1/4
        self.head = nn.Conv2d(2 * w, num_objects * NUM_KEYPOINTS, 1)
        self.offsets = nn.Conv2d(2 * w, num_objects * NUM_KEYPOINTS * 2, 1)
        # Start every belief near 0.01, the rate of positive cells, so the first steps do not
        # spend themselves on learning that most of the image is background.
        nn.init.constant_(self.head.bias, INITIAL_BELIEF_LOGIT)

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        x = (image - self.mean) / self.std
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e4 = self.enc4(e3)
        up = nn.functional.interpolate(e4, size=e3.shape[-2:], mode="bilinear", align_corners=False)
        d3 = self.dec3(torch.cat([up, e3], 1))
        up = nn.functional.interpolate(d3, size=e2.shape[-2:], mode="bilinear", align_corners=False)
        d2 = self.dec2(torch.cat([up, e2], 1))
        offsets = self.offsets(d2)
        B, _, h, w = offsets.shape
        return self.head(d2), offsets.view(B, -1, 2, h, w)


def preprocess(rgb: np.ndarray) -> np.ndarray:
    """A camera image (H, W, 3 or 4) uint8 at full resolution -> the network's input image
    (INPUT_SIZE, 3 channels, uint8), downscaled with cv2.INTER_AREA as in training."""
    rgb = np.ascontiguousarray(rgb[..., :3])
    if (rgb.shape[1], rgb.shape[0]) == INPUT_SIZE:
        return rgb
    return cv2.resize(rgb, INPUT_SIZE, interpolation=cv2.INTER_AREA)


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """(B, H, W, 3) or (H, W, 3) uint8 -> (B, 3, H, W) float in [0, 1]."""
    t = torch.from_numpy(np.ascontiguousarray(images))
    if t.dim() == 3:
        t = t.unsqueeze(0)
    return t.permute(0, 3, 1, 2).float().div_(255.0)


def image_to_map(uv: np.ndarray) -> np.ndarray:
    """Continuous full-resolution pixel coordinates -> continuous belief-map coordinates
    (cell j spans [j, j + 1)); cv2.INTER_AREA averages whole pixel blocks, so both steps are
    plain divisions."""
    return np.asarray(uv, dtype=float) / (INPUT_SCALE * STRIDE)


def map_to_image(uv_map: np.ndarray) -> np.ndarray:
    """The inverse of `image_to_map`."""
    return np.asarray(uv_map, dtype=float) * (INPUT_SCALE * STRIDE)


def save_weights(net: BeliefNet, path, object_names, extra=None):
    """Writes the weights in half precision (half the size; the beliefs do not notice) with
    what is needed to rebuild the network."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in net.state_dict().items()}
    torch.save(
        {
            "format": "dope-beliefnet-2",
            "object_names": list(object_names),
            "width": net.width,
            "input_size": INPUT_SIZE,
            "stride": STRIDE,
            "state_dict": state,
            "extra": extra or {},
        },
        path,
    )


def load_weights(path) -> tuple[BeliefNet, list[str], dict]:
    """Reads `save_weights`'s file: (network in eval mode, object names, extra info)."""
    blob = torch.load(path, map_location="cpu", weights_only=True)
    if blob.get("format") != "dope-beliefnet-2":
        raise ValueError(
            f"{path} is not a weights file written by "
            "manipulation.perception.dope.network.save_weights"
        )
    if tuple(blob["input_size"]) != INPUT_SIZE or blob["stride"] != STRIDE:
        raise ValueError(
            f"{path} was trained for input {blob['input_size']} and stride "
            f"{blob['stride']}; this code uses {INPUT_SIZE} and {STRIDE}"
        )
    names = list(blob["object_names"])
    net = BeliefNet(len(names), width=blob["width"])
    net.load_state_dict({k: v.float() for k, v in blob["state_dict"].items()})
    net.eval()
    return net, names, blob.get("extra", {})
