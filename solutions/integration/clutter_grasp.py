# ---
# jupyter:
#   autograder:
#     exercise: integration/clutter_grasp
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
# # Exercise: choosing the grasp that clears the clutter
#
# Chapter 5's clutter clearing (thesis 6.2.1) can run on the point cloud alone: nothing is
# recognised, the tree looks at bin1 with the three cameras, crops the merged cloud to the bin's
# inside, and `CloudPick` grasps "what a grasp from above fits best" there, then `DropInBin2`
# carries it over bin2 and lets go. The grasp is chosen by the course's selection
# (`bin_grasp_candidates`, chapter 5's model-free end of clutter perception: "recognizing that
# there is a pile"). In this exercise you write that choice yourself, and CloudPick plans and
# runs your grasp instead.
#
# You write one function, `select_grasp`, in the cell under **Your selection** (with any helpers
# you like). Everything else in this notebook already works. The last cell, the
# **self-check**, scores your function with the autograder's own checks.
#
# **How it is graded.** The autograder runs this notebook from the top in a fresh kernel, takes
# your function out of it, and calls it on four stored clouds of bin1 (piles of the six objects,
# dropped from secret seeds and settled, seen and cropped as the tree sees them). It judges each
# grasp by the gripper's box geometry. Then it drops your function into the clutter-clearing
# simulation itself (the cloud clearing diagram and tree: cameras, planning, contact) on two
# more secret piles, each run from the settled pile for about 18 s of simulated time (one pick
# and drop), and counts the objects that end in bin2 against the course's selection's count on
# the same piles:
#
# | check | points | what |
# | --- | --- | --- |
# | `signature` | 1 | `select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid)` returns a `RigidTransform` (or `None`) on every cloud, within 20 s |
# | `approach` | 1 | from above: G's y (the approach) within 60 degrees of straight down |
# | `in_bin` | 1 | the pads' centre inside bin1, the fingertips above its floor |
# | `clear` | 1.5 | the open fingers (swept down along the approach) and the gripper's body clear of the cloud and of the bin's walls |
# | `holds` | 1.5 | points between the pads, narrower than the opening, held at least 15 mm deep |
# | `antipodal` | 1 | the faces the pads touch look along the closing axis |
# | `clearing` | 3 | in the simulation: objects in bin2, against the course's selection's count (the leaderboard's measure) |
#
# A selection whose grasps can hold nothing on every stored cloud (none at all, from below or
# sideways, nothing between the pads) is not simulated: it would clear nothing, and the feedback
# says so. Your function must be your own: it may not use the course's selection
# (`bin_grasp_candidates` and its helpers in `manipulation.perception.grasp_selection`; a
# function that does scores 0). The gripper's geometry (`GRIPPER`) and the rules' constants
# (`manipulation.perception.grasp_rules`) are yours to use.

# %%
import matplotlib.pyplot as plt
import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from autograder import self_check
from autograder.exercises import get
from manipulation.perception.grasp_selection import bin_grasp_candidates
from manipulation.station import GRIPPER

# %% [markdown]
# ## What CloudPick sees
#
# The cloud clearing diagram drops the six objects into bin1 at t = 0; its tree waits 3 s for them
# to settle, then looks: the merged cloud of the three cameras, cropped by the tree's ledger
# (`CloudLedger.look`) as `ReadBin1Cloud` does. The grader stores four such looks, each at a pile
# of its own dropped and settled (public: `autograder/inputs/clutter_grasp.npz`; the two piles of
# the simulation are secret). Here is the first:

# %%
piles = get("integration/clutter_grasp").inputs()
p_W, normals_W, walls_W = (
    piles[f"cloud/0/{n}"].astype(float) for n in ("p_W", "normals_W", "walls_W")
)
floor_z, rim_z = float(piles["bin/floor_z"]), float(piles["bin/rim_z"])
base_xy = piles["bin/base_xy"].astype(float)

# %%
# NBVAL_CHECK_OUTPUT
print(f"{p_W.shape[1]} points of the pile, {walls_W.shape[1]} of the walls and the rim")
print(f"bin1's floor at z = {floor_z:.3f} m, its rim at z = {rim_z:.3f} m")
print("the gripper (m, in G):", GRIPPER)

# %%
fig, ax = plt.subplots(figsize=(6, 5))
ax.scatter(walls_W[0], walls_W[1], s=1, c="lightgrey")
shown = ax.scatter(p_W[0], p_W[1], s=2, c=p_W[2] - floor_z, cmap="viridis")
fig.colorbar(shown, label="height above the floor (m)")
ax.set_aspect("equal")
ax.set_title("bin1 from above: the pile, and the walls (grey)")
plt.show()

# %% [markdown]
# ## Your selection
#
# Write `select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid)`. CloudPick calls it at
# each attempt with the tree's last look at bin1:
#
# - `p_W` (3 x N): the points of the pile, in the world frame W, about 5 mm apart (the bin's walls
#   and floor cropped away); `normals_W` (3 x N): their unit normals (the sign is arbitrary);
# - `walls_W` (3 x M): points of the bin's walls and floor, and of anything lying on the rim: the
#   gripper must not touch them;
# - `floor_z`: the height of bin1's floor (m); `base_xy`: the robot base's x and y (m);
# - `avoid`: a list of points (W) near which your grasps failed since the last cleared pick (an
#   unreachable grasp, one that closed on nothing or slipped): try somewhere else.
#
# It returns the gripper's pose `X_WG` (a `RigidTransform`) at the grasp, or `None` if nothing
# fits. CloudPick opens the fingers, comes down to `X_WG` along the approach from 8 cm back,
# closes them with the gripper's full force, and lifts.
#
# **The gripper frame G** (chapter 2): x is the closing axis (the fingers close along it), y the
# approach (the fingers point along +y, the fingertips at `GRIPPER.fingertip_y`), and z = x × y;
# the pads span `GRIPPER.finger_half_z` either side of the x-y plane, from the palm's face
# (`GRIPPER.palm_face_y`) to the fingertips. The fingers open to `GRIPPER.max_opening` between
# their inner faces, each `GRIPPER.finger_thickness` thick; the gripper's body behind them is
# `2 * GRIPPER.body_half_x` across x.
#
# A grasp that works, in words: from above, on the top of something that fits between the open
# fingers, deep enough that the pads hold it, with the fingers and the body clear of the other
# points and of the walls all the way down, closing square to the faces the pads touch. On bin1's
# far side the arm reaches a grasp only leaned away from its base.
#
# Our solution (about 70 lines) takes the highest upward-facing point of each 2 cm square of the
# pile as a candidate centre, tries closing directions every 15 degrees and approaches leaned 20
# and 40 degrees away from the base, keeps those that pass the tests above (in G's axes at the
# centre, a few numpy masks), and returns the highest, best centred one.

# %% tags=["exercise"]
OPEN_HALF = 0.107 / 2  # m: half the opening we count on (a little under the stroke)
CLEARANCE = 0.005  # m kept around the fingers and the body
DEPTH = 0.06  # m at most the fingertips go below the centre point
MIN_HOLD = 0.025  # m of what is held between the pads, along the approach
PAST_WIDEST = 0.5  # and at least this fraction of its width
MIN_POINTS = 12  # points between the pads
MARGIN = 0.006  # m between what is held and each open finger
FLOOR_GAP = 0.008  # m from the fingertips to the floor
TILTS_DEG = (0.0, 20.0, 40.0)  # the approach leaned away from the robot's base
ANTIPODAL = 0.85  # mean |cos| to x of the normals of each face the pads touch, when seen


def select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, avoid):
    """The gripper's pose X_WG of a grasp from above on the pile, or None if nothing fits."""
    # BEGIN SOLUTION: return the best grasp's X_WG (a RigidTransform), or None
    up = np.abs(normals_W[2]) > 0.7
    far = np.ones(p_W.shape[1], dtype=bool)
    for a in avoid:
        far &= np.hypot(*(p_W[:2] - np.asarray(a)[:2, None])) > 0.03
    candidates = np.flatnonzero(up & far)
    if candidates.size == 0:
        return None
    # The highest of them in each 2 cm square across, highest first.
    cells = {}
    for i in candidates:
        key = tuple(np.floor(p_W[:2, i] / 0.02).astype(int))
        if key not in cells or p_W[2, i] > p_W[2, cells[key]]:
            cells[key] = i
    centres = sorted((p_W[:, i] for i in cells.values()), key=lambda c: -c[2])[:80]
    obstacles = np.hstack([p_W, walls_W])
    best, best_score = None, -np.inf
    for c in centres:
        near = np.hypot(*(obstacles[:2] - c[:2, None])) < 0.15
        for yaw in np.radians(np.arange(0, 180, 15)):
            for tilt in np.radians(TILTS_DEG):
                R = rotation(yaw, tilt, c, base_xy)
                grasp = evaluate(c, R, p_W, normals_W, obstacles[:, near], floor_z)
                if grasp is not None and np.linalg.norm(grasp[2]) > 0.005:
                    # Again, centred on the middle of what it holds (a pad near an object's end
                    # lets it turn out of the grip).
                    moved = c + R.matrix()[:, [0, 2]] @ grasp[2]
                    again = evaluate(moved, R, p_W, normals_W, obstacles[:, near], floor_z)
                    if again is not None and again[1] > grasp[1]:
                        grasp = again
                if grasp is not None and grasp[1] > best_score:
                    best, best_score = grasp[:2]
    return best
    # END SOLUTION


def rotation(yaw, tilt, c, base_xy):
    """R_WG: the fingers closing along x, level at `yaw`; the approach y down, leaned by `tilt`
    away from the robot's base (seen from c)."""
    # BEGIN SOLUTION: return R_WG (a RotationMatrix)
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    side = np.array([-x[1], x[0], 0.0])  # level, across x
    if side[:2] @ (c[:2] - base_xy) < 0:
        side = -side
    y = np.sin(tilt) * side + np.array([0.0, 0.0, -np.cos(tilt)])
    return RotationMatrix(np.column_stack([x, y, np.cross(x, y)]))
    # END SOLUTION


def evaluate(c, R, p_W, normals_W, obstacles, floor_z):
    """(X_WG, score, where the middle of what it holds is from c along G's x and z) of the grasp
    of rotation R whose pads close on the points under c, or None if it fails a test."""
    # BEGIN SOLUTION: (a helper of ours; yours may differ)
    Rm = R.matrix()
    x, y, z = Rm.T @ (p_W - c[:, None])  # in G's axes, at c
    u, v, w = Rm.T @ (obstacles - c[:, None])
    pads = (np.abs(x) < OPEN_HALF) & (np.abs(z) < GRIPPER.finger_half_z)
    if np.any(pads & (y < -0.01)):
        return None  # something between the fingers is higher than c
    # How far below c (along y) the fingertips go: DEPTH, down to FLOOR_GAP over the floor, or
    # until a finger or the body would touch a point (CLEARANCE short of it).
    down = -Rm[2, 1]
    lean = GRIPPER.finger_half_z * np.sqrt(1 - down**2)
    limits = [DEPTH, (c[2] - floor_z - FLOOR_GAP - lean) / down]
    finger = (
        (np.abs(u) >= OPEN_HALF)
        & (np.abs(u) < OPEN_HALF + GRIPPER.finger_thickness + CLEARANCE)
        & (np.abs(w) < GRIPPER.finger_half_z + CLEARANCE)
    )
    if finger.any():
        limits.append(v[finger].min() - CLEARANCE)
    body = (np.abs(u) < GRIPPER.body_half_x + CLEARANCE) & (
        np.abs(w) < GRIPPER.body_half_z + CLEARANCE
    )
    if body.any():
        limits.append(v[body].min() + GRIPPER.finger_length - CLEARANCE)
    s = min(limits)
    held = pads & (y < s) & (y > s - GRIPPER.finger_length)
    top = y[held].min() if held.any() else s
    if np.count_nonzero(held) < MIN_POINTS or s - top < MIN_HOLD:
        return None
    lo, hi = x[held].min(), x[held].max()
    if hi - lo > 2 * (OPEN_HALF - MARGIN):
        return None  # wider than the opening
    if s - top < PAST_WIDEST * (hi - lo):
        return None  # not past the widest part of a can lying on its side
    # Antipodal: where each pad touches, the faces that look sideways look along x.
    n_x = np.abs(Rm[:, 0] @ normals_W)
    square = 1.0
    for touched in (held & (x < lo + 0.006), held & (x > hi - 0.006)):
        sideways = touched & (np.abs(normals_W[2]) < 0.5)
        if np.count_nonzero(sideways) >= 3:
            square = min(square, n_x[sideways].mean())
    if square < ANTIPODAL:
        return None
    # Where the middle of what is held is, from c: across (x), and along the pads (z: the run of
    # points under the fingers' line through c, no gap wider than 12 mm).
    line = (np.abs(x) < GRIPPER.finger_half_z) & (y > top - 0.005) & (y < s) & (np.abs(z) < 0.1)
    zs = np.sort(z[line])
    gaps = np.flatnonzero(np.diff(zs) > 0.012)
    k = np.searchsorted(zs, 0.0)
    first = zs[gaps[gaps < k][-1] + 1] if np.any(gaps < k) else zs[0]
    last = zs[gaps[gaps >= k][0]] if np.any(gaps >= k) else zs[-1]
    middle = np.array([(lo + hi) / 2, (first + last) / 2])
    # The highest, held deepest, best centred, squarest, narrowest and most upright first.
    score = (
        2 * (c[2] - floor_z)
        + (s - top)
        - 2 * np.abs(middle).sum()
        + 0.2 * square
        - 0.3 * (hi - lo)
        + 0.05 * down
    )
    X_WG = RigidTransform(R, c + Rm[:, 1] * (s - GRIPPER.fingertip_y))
    return X_WG, score, middle
    # END SOLUTION


# %% [markdown]
# ## Your grasp on the pile
#
# Your grasp, and the course's best on the same look for comparison: where the pads' centre is,
# which way the fingers close and how the approach leans (the angle of G's y from straight
# down). The grey points are the walls'.

# %%
mine = select_grasp(p_W, normals_W, walls_W, floor_z, base_xy, [])
course = bin_grasp_candidates(p_W, floor_z=floor_z, normals_W=normals_W, obstacles_W=walls_W)
fig, ax = plt.subplots(figsize=(6, 5))
ax.scatter(walls_W[0], walls_W[1], s=1, c="lightgrey")
ax.scatter(p_W[0], p_W[1], s=2, c=p_W[2] - floor_z, cmap="viridis")
pad = (GRIPPER.palm_face_y + GRIPPER.fingertip_y) / 2
for X, colour, label in (
    (mine, "red", "yours"),
    (course[0].X_WG if course else None, "k", "the course's"),
):
    if X is None:
        continue
    c = X.multiply([0.0, pad, 0.0])
    x_W = X.rotation().col(0)
    ends = np.array([c - 0.06 * x_W, c + 0.06 * x_W])
    ax.plot(ends[:, 0], ends[:, 1], color=colour, lw=2, label=label)
    y_W = X.rotation().col(1)
    print(
        f"{label}: the pads at ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}), the approach "
        f"{np.degrees(np.arccos(-y_W[2])):.0f} degrees from straight down"
    )
ax.set_aspect("equal")
ax.legend()
ax.set_title("the grasps (the line: where the fingers close)")
plt.show()

# %% [markdown]
# ## Drop it in
#
# `run_clutter_clearing(seed, perception="cloud", select=select_grasp, max_time=60.0)` runs the
# whole task with your selection in CloudPick (and `meshcat=` draws it). A run takes about a
# second of wall time per simulated second, so it is not run here; the self-check below runs your
# selection in the same diagram from two settled piles.

# %% [markdown]
# ## Self-check
#
# The autograder's checks, run here: your function on the stored clouds and in two short runs of
# the clutter-clearing simulation (the course's counts there were simulated when the clouds were
# made). The score is the one the autograder will give on the common piles (the autograder grades
# yours on piles of your own); a line that is not full marks says what is wrong and, for the
# mistakes it recognises, which one it is.

# %%
# NBVAL_CHECK_OUTPUT
result = self_check("integration/clutter_grasp", select_grasp)

# %% [markdown]
# ## Going further
#
# - Return another grasp when `avoid` says the last one failed there: how much does the second
#   attempt on a pile gain?
# - Run the whole task (`run_clutter_clearing`, above) on a few seeds with yours and with the
#   course's selection: which objects does each leave, and why (`result.uncleared`)?
# - The course's selection tries several openings and turns a grasp square to the faces it
#   touches (`grasp_rules`): which of its rules matter most in the simulation?
