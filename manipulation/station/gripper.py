"""The WSG 50 gripper's geometry, read from its model (models/wsg/schunk_wsg_50.sdf): what the
grasp planners need to know of the hand, with one source, the model the simulator uses.

Lengths are in the gripper's body frame G (monogram notation: +x finger travel, +y approach,
+z finger width), in m.
"""

import dataclasses
import functools

from pydrake.geometry import Box, SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from manipulation.models import add_package_paths

WSG_URL = "package://manipulation/wsg/schunk_wsg_50.sdf"


@dataclasses.dataclass(frozen=True)
class GripperGeometry:
    """The WSG's collision geometry in G.

    Args:
        palm_face_y: the palm's face, where the fingers start.
        fingertip_y: the fingertips.
        finger_half_z: half a finger's width along z.
        finger_thickness: a finger's thickness along x (the closing axis).
        body_half_x: half the palm body's size along x.
        body_half_z: half the palm body's size along z.
        max_opening: the widest separation of the fingers' inner faces.
    """

    palm_face_y: float
    fingertip_y: float
    finger_half_z: float
    finger_thickness: float
    body_half_x: float
    body_half_z: float
    max_opening: float

    @property
    def finger_length(self) -> float:
        """From the palm's face to the fingertips, along y."""
        return self.fingertip_y - self.palm_face_y


def _box(plant, inspector, body) -> Box:
    boxes = [
        inspector.GetShape(g)
        for g in plant.GetCollisionGeometriesForBody(body)
        if isinstance(inspector.GetShape(g), Box)
    ]
    if len(boxes) != 1:
        raise ValueError(
            f"{WSG_URL}: expected one collision box on '{body.name()}', found {len(boxes)}"
        )
    return boxes[0]


@functools.cache
def wsg_geometry() -> GripperGeometry:
    """The WSG's GripperGeometry, parsed once from its model. The model gives lengths to the
    micrometre; sums are rounded to it, so that they come out as the model's numbers."""
    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    add_package_paths(parser)
    (wsg,) = parser.AddModelsFromUrl(WSG_URL)
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    body = _box(plant, inspector, plant.GetBodyByName("body", wsg))
    finger = _box(plant, inspector, plant.GetBodyByName("left_finger", wsg))
    joint = plant.GetJointByName("left_finger_sliding_joint", wsg)
    other = plant.GetJointByName("right_finger_sliding_joint", wsg)
    p_GF = joint.frame_on_parent().GetFixedPoseInBodyFrame().translation()  # a finger's base
    stroke = other.position_upper_limits()[0] - joint.position_lower_limits()[0]
    # Fully open, the fingers' centres are `stroke` further apart than closed, where their
    # inner faces touch: the inner faces are `stroke` apart.
    return GripperGeometry(
        palm_face_y=round(body.depth() / 2, 6),
        fingertip_y=round(float(p_GF[1] + finger.depth() / 2), 6),
        finger_half_z=round(finger.height() / 2, 6),
        finger_thickness=round(finger.width(), 6),
        body_half_x=round(body.width() / 2, 6),
        body_half_z=round(body.height() / 2, 6),
        max_opening=round(float(stroke), 6),
    )


GRIPPER = wsg_geometry()  # the station's gripper


__all__ = ["GRIPPER", "GripperGeometry", "WSG_URL", "wsg_geometry"]
