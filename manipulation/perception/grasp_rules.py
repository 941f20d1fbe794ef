"""The rules a grasp from the cloud must pass (`grasp_selection.bin_grasp_candidates`), the
constants that tune them, and the grasp they give.

A grasp is judged against the WSG's box geometry (the station's GRIPPER) in the gripper frame G
(x: the fingers close along it, y: the approach, the fingers pointing +y). `GraspRules` holds
the thresholds that the RELAXED rules loosen when nothing passes the STRICT ones; `CloudGrasp`
is a grasp that passed, with its score.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.math import RigidTransform

from manipulation.station import GRIPPER

# How a grasp is found and judged (the constants below name each threshold):
#
# - a grasp is a closing direction (level, every `yaw_step_deg`), an approach straight down or
#   leaning away from the robot (`tilts_deg`), and a point of the cloud that the gripper's
#   centre line goes through, the highest between the fingers (within TOP_TOLERANCE); the
#   points are drawn among those that face up or are the top of a ridge (TOP_RADIUS), and a
#   grasp off the middle of what lies between its fingers (RECENTRE) is tried again centred
#   on it (a point near one end of an object puts a finger on it);
# - the open fingers come down along the approach until they would touch a point of the cloud
#   (FINGER_CLEARANCE short of it; a point of the pile, not of the walls, they may push into by
#   FINGER_PUSH), the floor, or go GRASP_DEPTH past the first point between them; the body
#   behind them must stay clear too;
# - it is kept if at least MIN_POINTS points lie between the fingers' pads, at least
#   MIN_HOLD deep, and what lies there is narrower than the opening; with normals, only if the
#   points where each finger will touch (within CONTACT_BAND of the outermost ones) span
#   CONTACT_SPREAD across the pad (a face, not an edge at the pad's rim) and face
#   along the closing direction (antipodal: a finger on a slanted face squeezes the object
#   out), judged on those that look sideways (the rim of the top face within the band is not
#   where the pad presses: on a thin box lying flat it is most of the band); a face the
#   cameras do not see (they look down past the side of a thin box) counts as square when
#   the flat top held runs out to a straight edge square to the closing direction;
#   and not if what is held widens towards the fingertips by more than WIDENING (the fingers
#   would touch a face that looks up, above the widest part of a can lying on its side, and
#   squeeze it down and out);
# - and only if the pads reach PAST_WIDEST of the held width below its top (past a can's
#   widest part), unless both touched faces are seen flat (FLAT_FACE) down the pads' length
#   or are such edges of a flat top;
# - its score prefers the top of the pile, a grasp held deep, the points centred between the
#   fingers, faces square to the fingers, a narrow grasp and an upright approach.
#
# The gripper's geometry is the station's GRIPPER (read from the WSG's model).
OPENING_MARGIN = 0.0015  # m each side: a grasp counts on a little less than the full stroke
OPENING = GRIPPER.max_opening - 2 * OPENING_MARGIN  # m between the open fingers' inner faces
# The openings tried for each grasp, widest first: a narrower one leaves a neighbour under
# the fingers (which then stop on it) instead of between them.
OPENINGS = (OPENING, 0.085, 0.065, 0.05)

FINGER_CLEARANCE = 0.006  # m the fingers stop short of a point of the cloud
FINGER_PUSH = 0.010  # m past a point of the pile the fingers may go (pushing it aside)
FLOOR_CLEARANCE = 0.006  # m the fingertips stay above the bin's floor
GRASP_DEPTH = 0.060  # m past the first point between the fingers that they go down
MIN_HOLD = 0.018  # m of the object the pads must hold, along the approach
MIN_POINTS = 12  # points between the pads
WIDTH_MARGIN = 0.006  # m: what lies between the fingers is this much narrower each side
CONTACT_BAND = 0.006  # m: the points this close to the outermost ones are touched
CONTACT_SPREAD = 0.006  # m the touched points span across the pad (along z), each side
FACING_UP = 0.7  # |n_z| of the points the centres are drawn from, with normals
TOP_TOLERANCE = 0.01  # m: nothing between the fingers this far above the centre point
PAST_WIDEST = 0.6  # the pads reach this fraction of the held width below its top
FLAT_FACE = 0.95  # mean |cos| of a face seen square to the closing axis
MIN_WIDTH = 0.015  # m: anything thinner between the fingers is an edge
ANTIPODAL_MIN = 0.75  # mean |cos| of the touched points' normals to the closing axis
WIDENING = 0.004  # m: wider than this nearer the tips, and the object is refused
TILTS_DEG = (0.0, 20.0, 40.0)
YAW_STEP_DEG = 15.0
NUM_CENTERS = 120
RECENTRE = 0.005  # m off the middle of what is held, and the centre is moved there
RUN_GAP = 0.012  # m: a gap this wide along the closing axis separates two objects
TOP_RADIUS = 0.01  # m: a point the highest this far around is a top (a centre)
TOP_HEIGHT_TOLERANCE = 0.001  # m: "the highest" of a top, give or take this
# Centres are drawn with weight (height above the floor)^2, the height at least this (m).
CENTER_MIN_HEIGHT = 0.005
ALONG_PADS = 1.0  # score per m the middle of what is held is off along the pads
RIM_COLUMN = 0.005  # m: the columns across the pads an unseen face's edge is fit on
NEIGHBOURHOOD = 0.2  # m across from a centre that the gripper reaches
# Judging the touched faces by their normals:
SIDEWAYS = 0.5  # |n_z| below it, a normal looks sideways (within 30 deg of level)
SEEN_SQUARE = 0.5  # |cos| to x of a sideways normal that shows the face is seen
MIN_FACE_POINTS = 3  # sideways points that show a face is seen
FLAT_RUN = 0.6  # a face seen flat runs this fraction of the hold down the pads
LEVEL = 0.5  # |level part| of a normal whose direction turns the grasp square
# The widening test compares the part of the hold nearest the tips (1 / NEAR_TIPS of it) with
# the rest, when each has MIN_TIP_POINTS points.
NEAR_TIPS = 3
MIN_TIP_POINTS = 3
# The score's weights: height above the floor, hold, centring, squareness, width, uprightness.
SCORE_HEIGHT = 2.0
SCORE_HOLD = 1.0
SCORE_CENTRING = 2.0
SCORE_SQUARE = 0.1
SCORE_WIDTH = 0.3
SCORE_UPRIGHT = 0.02


@dataclasses.dataclass(frozen=True)
class GraspRules:
    """The thresholds a grasp must pass (see above): STRICT by default; RELAXED for when
    nothing passes STRICT (a riskier grasp is better than none)."""

    antipodal_min: float = ANTIPODAL_MIN
    past_widest: float = PAST_WIDEST
    finger_push: float = FINGER_PUSH
    top_tolerance: float = TOP_TOLERANCE


STRICT = GraspRules()
RELAXED = GraspRules(antipodal_min=0.6, past_widest=0.45, finger_push=0.02, top_tolerance=0.02)


@dataclasses.dataclass
class CloudGrasp:
    """A grasp from the cloud: the gripper's pose X_WG at the grasp, its score (higher is
    better), the width of what lies between the fingers (m, along x), how deep the pads hold it
    (m), a label for logs, and how far apart the fingers open for it (m, inner faces)."""

    X_WG: RigidTransform
    score: float
    width: float
    hold: float
    label: str
    opening: float = OPENING
    face_yaw: float | None = None  # rad: the closing direction square to the touched faces
    square: float = 1.0  # mean |cos| of the touched points' normals to x
    center: np.ndarray | None = None  # the point of the cloud the grasp was centred on (W)
    centring: float = 0.0  # m the middle of what is held is off the centre line
