"""A DOPE-like deep pose estimator (thesis 4.2.3; Tremblay et al. 2018), in plain torch.

- `keypoints`: each object's cuboid, its 9 keypoints in pixels and its shape symmetries.
- `scenes`: seeded random scenes of a station setup (the cabinet, or the clutter bins),
  rendered with exact labels.
- `data`: the datasets of those scenes (`python -m manipulation.perception.dope.data`).
- `network`: the belief-map network (8 cuboid corners and the centroid per object).
- `train`: renders the data and trains the shipped weights, one file per setup: `weights.pt`
  (cabinet) and `weights_clutter_bins.pt` (`python -m manipulation.perception.dope.train
  [--setup clutter_bins]`).
- `estimator`: the `DopePoseEstimator` System (`rgb_image` in; `pose_bundle`, world-frame
  poses of the objects found in the image, and `annotated_image` out), and
  `MakeDopePoseEstimator(station, camera_name)`.

The weights are trained for each setup's camera `ESTIMATOR_CAMERA`; `MakeDopePoseEstimator`
picks the station's setup's (`weights_for_setup`).
"""

from manipulation.perception.dope import data
from manipulation.perception.dope.estimator import (
    DEFAULT_WEIGHTS,
    Detection,
    DopeDetector,
    DopePoseEstimator,
    MakeDopePoseEstimator,
    weights_for_setup,
)
from manipulation.perception.dope.keypoints import ESTIMATOR_CAMERA, OBJECT_NAMES

__all__ = [
    "DEFAULT_WEIGHTS",
    "Detection",
    "DopeDetector",
    "DopePoseEstimator",
    "ESTIMATOR_CAMERA",
    "MakeDopePoseEstimator",
    "OBJECT_NAMES",
    "data",
    "weights_for_setup",
]
