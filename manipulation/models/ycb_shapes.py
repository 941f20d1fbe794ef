"""The six YCB objects' generated shapes: each object's mesh, texture, collision and corners.

Each builder returns (mesh, canvas, collision, corners) where collision is a list of ("box",
size, centre) / ("cylinder", radius, length, centre) along y, and corners a list of points for
the contact spheres. The colours are each object's real dominant colours (docs/facts.md 3a)
and the labels are simple generated art (bands, a logo-like shape and a word).
"""

import math

from manipulation.models.ycb_canvas import MAX_TEXTURE, Canvas
from manipulation.models.ycb_mesh import (
    Atlas,
    Mesh,
    blend,
    box_layout,
    box_mesh,
    circle,
    loft_mesh,
    quarter_exact,
    rounded_rect,
    split,
    unit_circle,
)

RED = (200, 22, 28)
YELLOW = (255, 204, 0)
ORANGE = (240, 128, 24)
WHITE = (248, 248, 244)
BLACK = (24, 24, 24)
BLUE = (24, 64, 168)
SILVER = (190, 190, 196)
DARK_SILVER = (140, 140, 148)
GOLD = (212, 170, 60)


def _box_object(dims, paint):
    X, Y, Z = dims
    size, rects = box_layout(X, Y, Z)
    canvas = Canvas(size[0], size[1], BLACK)
    regions = {k: canvas.region(*v) for k, v in rects.items()}
    paint(regions)
    atlas = Atlas(*size)
    mesh = box_mesh(X, Y, Z, atlas, regions)
    collision = [("box", (X, Y, Z), (0.0, 0.0, 0.0))]
    corners = [
        (sx * X / 2, sy * Y / 2, sz * Z / 2) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)
    ]
    return mesh, canvas, collision, corners


def _paint_cracker(f):
    for face in f.values():
        face.fill(RED)
    fr = f["front"]
    fr.star(0.5, 0.27, 0.46, 16, ORANGE, inner=0.78)
    fr.ellipse(0.5, 0.27, 0.40, 0.13, YELLOW)
    fr.text("CRACKERS", 0.5, 0.27, 0.07, RED, max_width=0.66)
    # A plate of crackers: orange squares with docker holes.
    for i in range(3):
        for j in range(3):
            u0 = 0.14 + 0.25 * i
            r0 = 0.50 + 0.14 * j
            fr.rect(u0, r0, u0 + 0.21, r0 + 0.115, ORANGE)
            for a in range(3):
                for b in range(3):
                    fr.ellipse(
                        u0 + 0.045 + 0.06 * a, r0 + 0.025 + 0.033 * b, 0.010, 0.0075, (170, 80, 10)
                    )
    fr.rect(0.0, 0.93, 1.0, 0.97, YELLOW)
    bk = f["back"]
    bk.rect(0.08, 0.08, 0.92, 0.30, YELLOW)
    bk.text("CRACKERS", 0.5, 0.19, 0.08, RED, max_width=0.78)
    bk.rect(0.12, 0.40, 0.62, 0.90, WHITE)
    bk.lines(0.15, 0.43, 0.59, 0.87, 12, 0.008, BLACK)
    for side in ("+x", "-x"):
        s = f[side]
        s.rect(0.12, 0.0, 0.88, 1.0, YELLOW)
        s.text("CRACKERS", 0.5, 0.5, 0.7, RED, max_width=0.6, rotate=1)
    for end in ("top", "bottom"):
        f[end].rect(0.0, 0.35, 1.0, 0.65, YELLOW)


def _paint_sugar(f):
    for face in f.values():
        face.fill(YELLOW)
    for name in ("front", "back"):
        s = f[name]
        s.rect(0.0, 0.0, 1.0, 0.36, WHITE)
        s.round_rect(0.12, 0.08, 0.88, 0.28, 0.08, BLUE)
        s.text("PURE CANE", 0.5, 0.18, 0.07, WHITE, max_width=0.66)
        s.text("SUGAR", 0.5, 0.55, 0.13, BLUE, max_width=0.86)
        s.rect(0.0, 0.74, 1.0, 0.77, BLUE)
        s.ellipse(0.5, 0.87, 0.18, 0.05, WHITE)
    f["back"].rect(0.15, 0.82, 0.85, 0.95, WHITE)
    f["back"].lines(0.18, 0.83, 0.82, 0.94, 5, 0.006, BLACK)
    for side in ("+x", "-x"):
        s = f[side]
        s.rect(0.0, 0.0, 1.0, 0.36, WHITE)
        s.text("SUGAR", 0.5, 0.62, 0.45, BLUE, max_width=0.75, rotate=1)
    f["top"].fill(WHITE)
    f["top"].rect(0.0, 0.4, 1.0, 0.6, BLUE)


def _paint_gelatin(f):
    pink = (226, 38, 72)
    for face in f.values():
        face.fill(pink)
    fr = f["front"]
    fr.rect(0.0, 0.30, 1.0, 0.56, BLUE)
    fr.text("GELATIN", 0.5, 0.43, 0.15, WHITE, max_width=0.86)
    # strawberries
    for uc in (0.25, 0.5, 0.75):
        fr.ellipse(uc, 0.78, 0.09, 0.10, (190, 10, 30))
        fr.polygon([(uc - 0.06, 0.66), (uc + 0.06, 0.66), (uc, 0.72)][::-1], (40, 150, 50))
    fr.text("STRAWBERRY", 0.5, 0.16, 0.09, WHITE, max_width=0.8)
    bk = f["back"]
    bk.rect(0.1, 0.15, 0.9, 0.85, WHITE)
    bk.lines(0.14, 0.2, 0.86, 0.8, 8, 0.012, BLACK)
    for side in ("+x", "-x", "top", "bottom"):
        f[side].rect(0.0, 0.35, 1.0, 0.65, WHITE)
    for side in ("+x", "-x"):
        f[side].text("GELATIN", 0.5, 0.5, 0.8, BLUE, max_width=0.28, rotate=1)


def _paint_meat(f):
    for face in f.values():
        face.fill(BLUE)
    fr = f["front"]
    fr.rect(0.0, 0.08, 1.0, 0.12, YELLOW)
    fr.text("MEAT", 0.5, 0.32, 0.24, YELLOW, max_width=0.8, outline=(200, 30, 30))
    fr.round_rect(0.22, 0.55, 0.78, 0.86, 0.06, (236, 140, 130))
    fr.round_rect(0.27, 0.60, 0.73, 0.81, 0.05, (246, 170, 160))
    fr.rect(0.0, 0.90, 1.0, 0.94, YELLOW)
    bk = f["back"]
    bk.rect(0.15, 0.2, 0.85, 0.8, WHITE)
    bk.lines(0.18, 0.24, 0.82, 0.76, 8, 0.012, BLACK)
    for side in ("+x", "-x"):
        f[side].rect(0.0, 0.08, 1.0, 0.12, YELLOW)
        f[side].rect(0.0, 0.88, 1.0, 0.92, YELLOW)
    for end in ("top", "bottom"):
        f[end].fill(SILVER)
        f[end].round_rect(0.06, 0.1, 0.94, 0.9, 0.1, DARK_SILVER)
        f[end].round_rect(0.09, 0.16, 0.91, 0.84, 0.08, SILVER)


def _soup_object(dims):
    D, Y, _ = dims
    R = D / 2
    side_w = math.pi * D
    scale = MAX_TEXTURE / side_w
    cols = split([side_w], scale)
    rows = split([Y, D], scale)
    cap_px = rows[2] - rows[1]
    width, height = cols[1], rows[2]
    canvas = Canvas(width, height, SILVER)
    side = canvas.region(0, 0, width, rows[1])
    top = canvas.region(0, rows[1], cap_px, rows[2])
    bottom = canvas.region(cap_px, rows[1], 2 * cap_px, rows[2])
    # Label: red upper half, white lower half, silver rims.
    side.rect(0.0, 0.05, 1.0, 0.50, RED)
    side.rect(0.0, 0.50, 1.0, 0.95, WHITE)
    side.rect(0.0, 0.49, 1.0, 0.51, GOLD)
    side.rect(0.0, 0.05, 1.0, 0.065, GOLD)
    side.rect(0.0, 0.935, 1.0, 0.95, GOLD)
    for uc in (0.5, 0.0, 1.0):  # front, and the seam at the back
        side.ellipse(uc, 0.50, 0.045, 0.09, GOLD)
        side.ellipse(uc, 0.50, 0.035, 0.07, (232, 200, 90))
    side.text("CONDENSED", 0.5, 0.27, 0.10, WHITE, max_width=0.3)
    side.text("SOUP", 0.5, 0.73, 0.20, RED, max_width=0.3)
    side.text("TOMATO", 0.5, 0.86, 0.08, RED, max_width=0.2)
    for uc in (0.0, 1.0):  # across the seam: each copy shows one half
        side.text("SOUP", uc, 0.27, 0.12, WHITE, max_width=0.1)
    for cap in (top, bottom):
        cap.ellipse(0.5, 0.5, 0.5, 0.5, DARK_SILVER)
        cap.ellipse(0.5, 0.5, 0.44, 0.44, SILVER)
        for k in (0.30, 0.18):
            cap.ellipse(0.5, 0.5, k, k, DARK_SILVER)
            cap.ellipse(0.5, 0.5, k - 0.03, k - 0.03, SILVER)
    atlas = Atlas(width, height)
    n = 64
    circ = unit_circle(n)
    m = Mesh()
    # Side band, then the two textured end discs.
    rings = [(-Y / 2, circle(R)), (Y / 2, circle(R))]
    side_mesh = loft_mesh(rings, n, atlas, side, (0, 0), (0, 0), -Y / 2, Y / 2)
    # Keep only the side triangles of the loft (drop its flat fans), then add
    # discs with their own texture.
    nside = 2 * (n + 1)
    m.verts = side_mesh.verts[:nside]
    m.tris = side_mesh.tris[: 2 * n]
    for y, region, ny in ((-Y / 2, top, -1.0), (Y / 2, bottom, 1.0)):

        def ur(x, z, ny=ny):
            return (0.5 - x / D, 0.5 + z / D) if ny < 0 else (0.5 - x / D, 0.5 - z / D)

        centre = m.add((0.0, y, 0.0), atlas.uv(region, 0.5, 0.5), (0.0, ny, 0.0))
        ids = []
        for s, c in circ[:n]:
            x, z = -R * s, R * c
            ids.append(m.add((x, y, z), atlas.uv(region, *ur(x, z)), (0.0, ny, 0.0)))
        for k in range(n):
            a, b = ids[k], ids[(k + 1) % n]
            m.tri(*((centre, a, b) if ny < 0 else (centre, b, a)))
    collision = [("cylinder", R, Y, (0.0, 0.0, 0.0))]
    # Eight points on each rim: a can landing on its rim rocks over them
    # (losing energy at each) instead of rolling round the smooth edge.
    corners = []
    for sy in (-1, 1):
        for k in range(8):
            s, c = quarter_exact((2 * k + 1) / 16.0)
            corners.append((-R * s, sy * Y / 2, R * c))
    return m, canvas, collision, corners


def _mustard_object(dims):
    X, Y, Z = dims
    a, b = X / 2, Z / 2
    y0, y1 = -Y / 2, Y / 2
    # Profile, top (cap, toward -y) to bottom.
    cap_r, neck_r, nozzle_r = 0.016, 0.013, 0.006
    y_cap_top = y0 + 0.0075  # nozzle cone ends here
    y_cap_bot = y0 + 0.0275  # bottom of the cap
    y_neck_bot = y0 + 0.0315
    y_body = y0 + 0.0575  # top of the straight body
    body = rounded_rect(a, b, 0.8 * b)
    rings = [
        (y0, circle(nozzle_r)),
        (y0 + 0.0045, circle(0.0085)),
        (y_cap_top, circle(cap_r - 0.001)),
        (y_cap_top + 0.0015, circle(cap_r)),
        (y_cap_bot, circle(cap_r)),
        (y_cap_bot, circle(neck_r)),
        (y_neck_bot, circle(neck_r)),
    ]
    shoulder = 8
    for i in range(1, shoulder + 1):
        t = i / shoulder
        t = t * t * (3.0 - 2.0 * t)
        y = y_neck_bot + (y_body - y_neck_bot) * i / shoulder
        rings.append((y, blend(circle(neck_r), body, t)))
    rings += [(y1 - 0.004, body), (y1, rounded_rect(a - 0.004, b - 0.004, 0.8 * b - 0.004))]
    side_w = 2.0 * (X + Z)  # roughly the perimeter
    scale = min(MAX_TEXTURE / side_w, MAX_TEXTURE / Y)
    width = int(round(side_w * scale))
    side_h = int(round(Y * scale))
    canvas = Canvas(width, side_h + 8, YELLOW)
    side = canvas.region(0, 0, width, side_h)
    red_patch = canvas.region(0, side_h, 8, side_h + 8)
    yellow_patch = canvas.region(8, side_h, 16, side_h + 8)
    red_patch.fill(RED)
    yellow_patch.fill(YELLOW)
    # Rows of the side texture: r = (y - y0) / Y.
    rc = lambda y: (y - y0) / Y  # noqa: E731
    side.rect(0.0, 0.0, 1.0, rc(y_cap_top), RED)  # nozzle
    side.rect(0.0, rc(y_cap_top), 1.0, rc(y_cap_bot), (236, 186, 0))  # cap
    # Front label (front = u 0.5): a red pennant with a white word.
    side.round_rect(0.33, 0.42, 0.67, 0.80, 0.05, WHITE)
    side.round_rect(0.345, 0.44, 0.655, 0.78, 0.045, RED)
    side.polygon([(0.36, 0.47), (0.64, 0.47), (0.64, 0.57), (0.5, 0.60), (0.36, 0.57)][::-1], WHITE)
    side.text("CLASSIC", 0.5, 0.52, 0.045, RED, max_width=0.24)
    side.text("MUSTARD", 0.5, 0.68, 0.07, WHITE, max_width=0.28)
    side.rect(0.33, 0.86, 0.67, 0.89, RED)
    # Back label (u 0 / 1): nutrition facts.
    for u0, u1 in ((0.0, 0.13), (0.87, 1.0)):
        side.rect(u0, 0.45, u1, 0.85, WHITE)
        side.lines(
            u0 + 0.01 if u0 > 0 else u0, 0.48, u1 - 0.01 if u1 < 1 else u1, 0.82, 10, 0.006, BLACK
        )
    atlas = Atlas(width, side_h + 8)
    mesh = loft_mesh(
        rings,
        64,
        atlas,
        side,
        atlas.uv(red_patch, 0.5, 0.5),
        atlas.uv(yellow_patch, 0.5, 0.5),
        y0,
        y1,
    )
    # Collision: body box, shoulder box, cap cylinder (all along y).
    y_body_top = y_body
    collision = [
        ("box", (X, y1 - y_body_top, Z), (0.0, (y1 + y_body_top) / 2, 0.0)),
        (
            "box",
            (0.6 * X, y_body_top - y_cap_bot, 0.7 * Z),
            (0.0, (y_body_top + y_cap_bot) / 2, 0.0),
        ),
        ("cylinder", cap_r, y_cap_bot - y0, (0.0, (y0 + y_cap_bot) / 2, 0.0)),
    ]
    corners = [
        (sx * X / 2, sy, sz * Z / 2) for sx in (-1, 1) for sy in (y_body_top, y1) for sz in (-1, 1)
    ]
    return mesh, canvas, collision, corners


def build(name, info):
    dims = info["dims"]
    if name == "005_tomato_soup_can":
        return _soup_object(dims)
    if name == "006_mustard_bottle":
        return _mustard_object(dims)
    paint = {
        "003_cracker_box": _paint_cracker,
        "004_sugar_box": _paint_sugar,
        "009_gelatin_box": _paint_gelatin,
        "010_potted_meat_can": _paint_meat,
    }[name]
    return _box_object(dims, paint)
