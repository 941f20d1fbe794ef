"""Writes the six YCB object models: textured OBJ meshes, MTL files, PNG
textures and SDFs.

    python -m manipulation.models.generate_ycb            # into manipulation/models/ycb
    python -m manipulation.models.generate_ycb --out DIR  # anywhere else

The output is deterministic: running it twice gives byte-identical files.
Sizes and masses come from ``manipulation.models.YCB_OBJECTS`` (the published
YCB values); the colours are each object's real dominant colours (facts.md
3a) and the labels are simple generated art (bands, a logo-like shape and a
word drawn with PIL's built-in bitmap font).  No scanned YCB data is used.

What makes the bytes reproducible:

* geometry is written with fixed-point formatting, and every quarter-turn
  point of a round section is placed exactly;
* the textures are drawn into palette-index arrays with numpy (no
  anti-aliasing) and PIL's built-in *bitmap* font (no FreeType);
* the PNGs are encoded here, with a small fixed-Huffman run-length deflate,
  rather than by zlib, whose output may differ between zlib builds.

Each object is one link whose origin is the centre of its bounding box, with
the axes of facts.md 3a (+y toward the object's bottom, +z out of the front
label).  Visual: the OBJ.  Collision: boxes / a cylinder matching the
published size, plus tiny spheres at the corners (on the rims for the can)
so that point contact has several points and resting objects do not rock.
Inertias are those of the uniform solid collision shape with the published
mass.
"""

import argparse
import math
import os
import struct
import zlib

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from manipulation.models import YCB_OBJECTS, models_dir

# Max texture side (pixels).
_MAX_TEXTURE = 512
# Friction on every YCB collision geometry.
_MU_STATIC = 1.0
_MU_DYNAMIC = 0.9
# Radius of the point-contact "corner" spheres.
_CORNER_RADIUS = 1e-5

# ---------------------------------------------------------------------------
# Number formatting.


def _fmt(x, digits=6):
    s = f"{x + 0.0:.{digits}f}"
    if s.lstrip("-").strip("0.") == "":
        return "0" if digits == 0 else "0." + "0" * digits
    return s


def _g(x):
    """Short, exact-enough text for SDF numbers."""
    s = f"{x + 0.0:.9g}"
    return "0" if s == "-0" else s


# ---------------------------------------------------------------------------
# A minimal, deterministic PNG writer (8-bit palette images).

_LEN_BASE = [3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43,
             51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258]
_LEN_EXTRA = [0] * 8 + [1] * 4 + [2] * 4 + [3] * 4 + [4] * 4 + [5] * 4 + [0]


def _reverse_bits(code, length):
    out = 0
    for _ in range(length):
        out = (out << 1) | (code & 1)
        code >>= 1
    return out


def _fixed_litlen(symbol):
    """(bits, length) of a fixed-Huffman literal/length symbol, already
    bit-reversed for LSB-first packing."""
    if symbol < 144:
        code, n = 0x30 + symbol, 8
    elif symbol < 256:
        code, n = 0x190 + symbol - 144, 9
    elif symbol < 280:
        code, n = symbol - 256, 7
    else:
        code, n = 0xC0 + symbol - 280, 8
    return _reverse_bits(code, n), n


_LITLEN = [_fixed_litlen(s) for s in range(288)]


def _length_code(length):
    """(bits, nbits) for a match length 3..258, symbol code + extra bits."""
    for i in range(len(_LEN_BASE) - 1, -1, -1):
        if length >= _LEN_BASE[i]:
            bits, n = _LITLEN[257 + i]
            extra = length - _LEN_BASE[i]
            return bits | (extra << n), n + _LEN_EXTRA[i]
    raise ValueError(length)


_LENGTHS = [None, None, None] + [_length_code(n) for n in range(3, 259)]


def _deflate_rle(data):
    """Compresses ``data`` as one fixed-Huffman deflate block that uses only
    literals and distance-1 matches (runs).  Pure Python, so the bytes do not
    depend on the zlib build."""
    arr = np.frombuffer(data, dtype=np.uint8)
    n = len(arr)
    # run[i] = number of consecutive bytes from i on equal to arr[i].
    run = np.ones(n, dtype=np.int64)
    if n > 1:
        same = arr[1:] == arr[:-1]
        # Walk backwards, vectorised by segments.
        idx = np.flatnonzero(~same)  # positions i where arr[i] != arr[i+1]
        ends = np.append(idx, n - 1)  # last index of each run
        starts = np.insert(idx + 1, 0, 0)
        for s, e in zip(starts.tolist(), ends.tolist()):
            run[s:e + 1] = np.arange(e - s + 1, 0, -1)
    run = run.tolist()
    values = arr.tolist()
    acc = 0b011  # BFINAL = 1, BTYPE = 01 (fixed Huffman), LSB first
    nacc = 3
    out = bytearray()
    dist_bits, dist_n = 0, 5  # distance code 0 (distance 1), no extra bits
    i = 0
    while i < n:
        bits, nb = _LITLEN[values[i]]
        acc |= bits << nacc
        nacc += nb
        i += 1
        # Bytes after a literal that repeat it: emit as matches.
        remaining = run[i - 1] - 1
        while remaining >= 3:
            length = min(remaining, 258)
            if remaining - length in (1, 2):
                length -= 3  # never leave a tail that cannot be a match
            lb, ln = _LENGTHS[length]
            acc |= lb << nacc
            nacc += ln
            acc |= dist_bits << nacc
            nacc += dist_n
            remaining -= length
            i += length
        while remaining > 0:
            bits, nb = _LITLEN[values[i]]
            acc |= bits << nacc
            nacc += nb
            remaining -= 1
            i += 1
        while nacc >= 8:
            out.append(acc & 0xFF)
            acc >>= 8
            nacc -= 8
    bits, nb = _LITLEN[256]
    acc |= bits << nacc
    nacc += nb
    while nacc > 0:
        out.append(acc & 0xFF)
        acc >>= 8
        nacc -= 8
    return bytes(out)


def _png_chunk(kind, payload):
    body = kind + payload
    return struct.pack(">I", len(payload)) + body + struct.pack(
        ">I", zlib.crc32(body) & 0xFFFFFFFF)


def encode_png(indices, palette):
    """Returns PNG bytes for an (H, W) uint8 palette-index image."""
    indices = np.asarray(indices, dtype=np.uint8)
    h, w = indices.shape
    # Per row: filter None (0) or Up (2), whichever has fewer value changes.
    rows = []
    prev = None
    for r in range(h):
        line = indices[r]
        best = (0, line)
        if prev is not None:
            up = (line.astype(np.int16) - prev).astype(np.uint8)
            if np.count_nonzero(np.diff(up)) < np.count_nonzero(np.diff(line)):
                best = (2, up)
        rows.append(bytes([best[0]]) + best[1].tobytes())
        prev = line.astype(np.int16)
    raw = b"".join(rows)
    zdata = b"\x78\x01" + _deflate_rle(raw) + struct.pack(
        ">I", zlib.adler32(raw) & 0xFFFFFFFF)
    plte = b"".join(bytes(c) for c in palette)
    return (b"\x89PNG\r\n\x1a\n"
            + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
            + _png_chunk(b"PLTE", plte)
            + _png_chunk(b"IDAT", zdata)
            + _png_chunk(b"IEND", b""))


# ---------------------------------------------------------------------------
# Drawing.  A Canvas is a palette-index image; a Region is a rectangle of it
# (one face of a box, the wrap of a can, ...).  Drawing coordinates are
# normalised to the region: u in [0, 1] to the right, r in [0, 1] downward.


def _font():
    # The classic built-in bitmap font: no FreeType, so the glyph pixels are
    # the same on every platform.
    if hasattr(ImageFont, "load_default_imagefont"):
        return ImageFont.load_default_imagefont()
    return ImageFont.load_default()


def _text_mask(text):
    font = _font()
    left, top, right, bottom = font.getbbox(text)
    im = Image.new("L", (right - left + 2, bottom - top + 2), 0)
    ImageDraw.Draw(im).text((1 - left, 1 - top), text, fill=255, font=font)
    mask = np.asarray(im) > 127
    ys, xs = np.nonzero(mask)
    return mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]


class Canvas:
    def __init__(self, width, height, background):
        self.palette = []
        self.pix = np.zeros((height, width), dtype=np.uint8)
        self.pix[:] = self.colour(background)

    def colour(self, rgb):
        rgb = tuple(int(c) for c in rgb)
        if rgb not in self.palette:
            self.palette.append(rgb)
        return self.palette.index(rgb)

    def region(self, x0, y0, x1, y1):
        return Region(self, x0, y0, x1, y1)

    def png(self):
        return encode_png(self.pix, self.palette)


class Region:
    def __init__(self, canvas, x0, y0, x1, y1):
        self.c = canvas
        self.x0, self.y0, self.x1, self.y1 = x0, y0, x1, y1
        self.w = x1 - x0
        self.h = y1 - y0
        # Pixel-centre coordinates, normalised.
        self.u = (np.arange(self.w) + 0.5) / self.w
        self.r = (np.arange(self.h) + 0.5) / self.h

    @property
    def view(self):
        return self.c.pix[self.y0:self.y1, self.x0:self.x1]

    def paint(self, mask, rgb):
        self.view[mask] = self.c.colour(rgb)

    def fill(self, rgb):
        self.view[:] = self.c.colour(rgb)

    def rect(self, u0, r0, u1, r1, rgb):
        m = ((self.u[None, :] >= u0) & (self.u[None, :] < u1)
             & (self.r[:, None] >= r0) & (self.r[:, None] < r1))
        self.paint(m, rgb)

    def ellipse(self, uc, rc, ru, rr, rgb):
        du = (self.u[None, :] - uc) / ru
        dr = (self.r[:, None] - rc) / rr
        self.paint(du * du + dr * dr <= 1.0, rgb)

    def round_rect(self, u0, r0, u1, r1, radius_u, rgb):
        """Rounded rectangle; the corner radius is given in u units and made
        circular in pixels."""
        radius_r = radius_u * self.w / self.h
        U = self.u[None, :]
        R = self.r[:, None]
        inside = (U >= u0) & (U < u1) & (R >= r0) & (R < r1)
        cu = np.clip(U, u0 + radius_u, u1 - radius_u)
        cr = np.clip(R, r0 + radius_r, r1 - radius_r)
        du = (U - cu) / radius_u
        dr = (R - cr) / radius_r
        m = inside & (du * du + dr * dr <= 1.0)
        self.paint(m, rgb)

    def polygon(self, points, rgb):
        """Convex polygon, vertices (u, r) counter-clockwise on screen."""
        U = self.u[None, :] * self.w
        R = self.r[:, None] * self.h
        m = np.ones((self.h, self.w), dtype=bool)
        pts = [(u * self.w, r * self.h) for u, r in points]
        for (ua, ra), (ub, rb) in zip(pts, pts[1:] + pts[:1]):
            m &= (ub - ua) * (R - ra) - (rb - ra) * (U - ua) <= 0.0
        self.paint(m, rgb)

    def star(self, uc, rc, radius_u, n, rgb, inner=0.55):
        """An n-pointed burst: a disc plus n triangles, radius in u units."""
        ar = self.w / self.h
        self.ellipse(uc, rc, radius_u * inner, radius_u * inner * ar, rgb)
        for k in range(n):
            a = 2.0 * math.pi * k / n
            b = a + math.pi / n
            c = a - math.pi / n
            tip = (uc + radius_u * math.sin(a), rc - radius_u * ar * math.cos(a))
            p1 = (uc + radius_u * inner * math.sin(b),
                  rc - radius_u * inner * ar * math.cos(b))
            p2 = (uc + radius_u * inner * math.sin(c),
                  rc - radius_u * inner * ar * math.cos(c))
            self.polygon([p2, p1, tip][::-1], rgb)
            self.polygon([p2, p1, tip], rgb)

    def text(self, text, uc, rc, height, rgb, max_width=0.9, rotate=0,
             outline=None):
        """Draws ``text`` centred at (uc, rc), ``height`` (fraction of the
        region height) tall, at most ``max_width`` of the region wide.
        ``rotate`` = number of quarter turns counter-clockwise."""
        mask = _text_mask(text)
        mask = np.rot90(mask, rotate)
        mh, mw = mask.shape
        th = max(1, int(round(height * self.h)))
        tw = max(1, int(round(th * mw / mh)))
        if tw > max_width * self.w:
            tw = max(1, int(max_width * self.w))
            th = max(1, int(round(tw * mh / mw)))
        rows = (np.arange(th) * mh) // th
        cols = (np.arange(tw) * mw) // tw
        big = mask[rows][:, cols]
        top = int(round(rc * self.h - th / 2.0))
        left = int(round(uc * self.w - tw / 2.0))
        if outline is not None:
            k = max(1, th // 10)
            grown = np.zeros((th + 2 * k, tw + 2 * k), dtype=bool)
            for dy in range(2 * k + 1):
                for dx in range(2 * k + 1):
                    grown[dy:dy + th, dx:dx + tw] |= big
            self._blit(grown, top - k, left - k, outline)
        self._blit(big, top, left, rgb)

    def _blit(self, mask, top, left, rgb):
        h, w = mask.shape
        y0, x0 = max(top, 0), max(left, 0)
        y1, x1 = min(top + h, self.h), min(left + w, self.w)
        if y1 <= y0 or x1 <= x0:
            return
        sub = mask[y0 - top:y1 - top, x0 - left:x1 - left]
        self.view[y0:y1, x0:x1][sub] = self.c.colour(rgb)

    def lines(self, u0, r0, u1, r1, n, thickness, rgb):
        """``n`` horizontal lines (a nutrition-facts look)."""
        for k in range(n):
            rr = r0 + (r1 - r0) * (k + 0.5) / n
            self.rect(u0, rr - thickness / 2, u1, rr + thickness / 2, rgb)


# ---------------------------------------------------------------------------
# Meshes.


class Mesh:
    def __init__(self):
        self.verts = []  # (x, y, z, u, v, nx, ny, nz)
        self.tris = []

    def add(self, p, uv, n):
        self.verts.append((p[0], p[1], p[2], uv[0], uv[1], n[0], n[1], n[2]))
        return len(self.verts) - 1

    def tri(self, a, b, c):
        self.tris.append((a, b, c))

    def obj(self, mtl_name, material):
        lines = ["# Generated by manipulation/models/generate_ycb.py; do not edit.",
                 f"mtllib {mtl_name}", "o " + material]
        lines += [f"v {_fmt(v[0])} {_fmt(v[1])} {_fmt(v[2])}" for v in self.verts]
        lines += [f"vt {_fmt(v[3])} {_fmt(v[4])}" for v in self.verts]
        lines += [f"vn {_fmt(v[5], 5)} {_fmt(v[6], 5)} {_fmt(v[7], 5)}"
                  for v in self.verts]
        lines.append(f"usemtl {material}")
        lines += ["f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in t)
                  for t in self.tris]
        return "\n".join(lines) + "\n"


def _mtl(material, png_name):
    return ("# Generated by manipulation/models/generate_ycb.py; do not edit.\n"
            f"newmtl {material}\n"
            "Ka 1.000000 1.000000 1.000000\n"
            "Kd 1.000000 1.000000 1.000000\n"
            "Ks 0.000000 0.000000 0.000000\n"
            "d 1.000000\n"
            "illum 1\n"
            f"map_Kd {png_name}\n")


def _unit_circle(n):
    """n points (s, c) = (sin phi, cos phi), phi = -pi + 2 pi k / n, with the
    quarter-turn points exact (n must be a multiple of 4)."""
    assert n % 4 == 0
    out = []
    for k in range(n + 1):
        q, rem = divmod(k, n // 4)
        if rem == 0:
            s, c = [(0.0, -1.0), (-1.0, 0.0), (0.0, 1.0), (1.0, 0.0),
                    (0.0, -1.0)][q]
        else:
            phi = -math.pi + 2.0 * math.pi * k / n
            s, c = math.sin(phi), math.cos(phi)
        out.append((s, c))
    return out


class Atlas:
    """Pixel layout helper: maps region-normalised (u, r) to texture UVs."""

    def __init__(self, width, height):
        self.width, self.height = width, height

    def uv(self, region, u, r):
        px = region.x0 + u * region.w
        py = region.y0 + r * region.h
        return (px / self.width, 1.0 - py / self.height)


def _split(lengths, scale):
    """Integer pixel boundaries for consecutive lengths at ``scale``."""
    edges = [0]
    total = 0.0
    for L in lengths:
        total += L
        edges.append(int(round(total * scale)))
    return edges


# -- boxes ------------------------------------------------------------------


def _box_layout(X, Y, Z):
    """Cross-shaped net: [+x][front][-x][back] around y, top above and bottom
    below the front.  Returns (canvas size, face -> pixel rectangle)."""
    W = 2 * (X + Z)
    H = Y + 2 * Z
    scale = min(_MAX_TEXTURE / W, _MAX_TEXTURE / H)
    cols = _split([Z, X, Z, X], scale)
    rows = _split([Z, Y, Z], scale)
    rects = {
        "+x": (cols[0], rows[1], cols[1], rows[2]),
        "front": (cols[1], rows[1], cols[2], rows[2]),
        "-x": (cols[2], rows[1], cols[3], rows[2]),
        "back": (cols[3], rows[1], cols[4], rows[2]),
        "top": (cols[1], rows[0], cols[2], rows[1]),
        "bottom": (cols[1], rows[2], cols[2], rows[3]),
    }
    return (cols[-1], rows[-1]), rects


def _box_mesh(X, Y, Z, atlas, regions):
    """24-vertex box; each face mapped to its region (see _box_layout)."""
    hx, hy, hz = X / 2, Y / 2, Z / 2
    m = Mesh()
    # face: normal, and a function (x, y, z) -> (u, r) in the face region.
    faces = {
        "front": ((0, 0, 1), lambda x, y, z: ((hx - x) / X, (y + hy) / Y)),
        "back": ((0, 0, -1), lambda x, y, z: ((x + hx) / X, (y + hy) / Y)),
        "+x": ((1, 0, 0), lambda x, y, z: ((z + hz) / Z, (y + hy) / Y)),
        "-x": ((-1, 0, 0), lambda x, y, z: ((hz - z) / Z, (y + hy) / Y)),
        "top": ((0, -1, 0), lambda x, y, z: ((hx - x) / X, (z + hz) / Z)),
        "bottom": ((0, 1, 0), lambda x, y, z: ((hx - x) / X, (hz - z) / Z)),
    }
    for name in ("front", "back", "+x", "-x", "top", "bottom"):
        n, to_ur = faces[name]
        # Corners of the face, counter-clockwise seen from outside: in the
        # face's (u, r) picture that is (0,0), (0,1), (1,1), (1,0) because r
        # points down.
        corners = []
        for (u, r) in ((0, 0), (0, 1), (1, 1), (1, 0)):
            corners.append(_face_point(name, u, r, hx, hy, hz))
        ids = []
        for p in corners:
            u, r = to_ur(*p)
            ids.append(m.add(p, atlas.uv(regions[name], u, r), n))
        m.tri(ids[0], ids[1], ids[2])
        m.tri(ids[0], ids[2], ids[3])
    return m


def _face_point(name, u, r, hx, hy, hz):
    """Inverse of the face maps in _box_mesh."""
    if name == "front":
        return (hx - u * 2 * hx, r * 2 * hy - hy, hz)
    if name == "back":
        return (u * 2 * hx - hx, r * 2 * hy - hy, -hz)
    if name == "+x":
        return (hx, r * 2 * hy - hy, u * 2 * hz - hz)
    if name == "-x":
        return (-hx, r * 2 * hy - hy, hz - u * 2 * hz)
    if name == "top":
        return (hx - u * 2 * hx, -hy, r * 2 * hz - hz)
    if name == "bottom":
        return (hx - u * 2 * hx, hy, hz - r * 2 * hz)
    raise KeyError(name)


# -- round objects (can, bottle) -------------------------------------------


def _loft_mesh(rings, n, atlas, side, top_uv, bottom_uv, y_top, y_bottom):
    """Lofted solid along y.

    ``rings``: list of (y, section) top to bottom, where section(t) returns
    the point (x, z) at the fraction t in [0, 1] of the way round (t = 0 at
    the back, -z; 0.25 at +x; 0.5 at the front, +z; 0.75 at -x); consecutive
    rings form one band.  The side texture region ``side`` is wrapped with u = (phi + pi) /
    (2 pi) (front, +z, at u = 0.5) and r = (y - y_top) / (y_bottom - y_top).
    The end caps are fans with constant UVs ``top_uv`` / ``bottom_uv``."""
    m = Mesh()
    ts = [k / n for k in range(n + 1)]
    span = y_bottom - y_top
    for (ya, sa), (yb, sb) in zip(rings, rings[1:]):
        pa = [sa(t) for t in ts]
        pb = [sb(t) for t in ts]
        ids_a, ids_b = [], []
        for k in range(n + 1):
            km, kp, kk = (k - 1) % n, (k + 1) % n, k % n
            for ids, p, y in ((ids_a, pa, ya), (ids_b, pb, yb)):
                # Tangent around the ring (central difference) ...
                t = (p[kp][0] - p[km][0], p[kp][1] - p[km][1])
                d = (pb[kk][0] - pa[kk][0], yb - ya, pb[kk][1] - pa[kk][1])
                tv = (t[0], 0.0, t[1])
                # ... and along the band; normal = d x t is outward.
                nx = d[1] * tv[2] - d[2] * tv[1]
                ny = d[2] * tv[0] - d[0] * tv[2]
                nz = d[0] * tv[1] - d[1] * tv[0]
                L = math.sqrt(nx * nx + ny * ny + nz * nz)
                nrm = (nx / L, ny / L, nz / L)
                u = k / n
                r = (y - y_top) / span
                ids.append(m.add((p[kk][0], y, p[kk][1]),
                                 atlas.uv(side, u, r), nrm))
        for k in range(n):
            a, b, c, d = ids_a[k], ids_b[k], ids_a[k + 1], ids_b[k + 1]
            m.tri(a, b, c)
            m.tri(c, b, d)
    # End fans.
    for (y, sec), uv, ny in ((rings[0], top_uv, -1.0), (rings[-1], bottom_uv, 1.0)):
        pts = [sec(t) for t in ts[:n]]
        centre = m.add((0.0, y, 0.0), uv, (0.0, ny, 0.0))
        ids = [m.add((p[0], y, p[1]), uv, (0.0, ny, 0.0)) for p in pts]
        for k in range(n):
            a, b = ids[k], ids[(k + 1) % n]
            if ny < 0:
                m.tri(centre, a, b)
            else:
                m.tri(centre, b, a)
    return m


def _quarter_exact(t):
    """(sin phi, cos phi) for phi = -pi + 2 pi t, exact at quarter turns."""
    q = 4.0 * t
    if q == int(q):
        return [(0.0, -1.0), (-1.0, 0.0), (0.0, 1.0), (1.0, 0.0),
                (0.0, -1.0)][int(q)]
    phi = -math.pi + 2.0 * math.pi * t
    return math.sin(phi), math.cos(phi)


def _circle(radius):
    def f(t):
        s, c = _quarter_exact(t)
        return (-radius * s, radius * c)
    return f


def _rounded_rect(a, b, rho):
    """Section with half-widths a (x) and b (z) and corner radius rho,
    parametrised by arc length (so a texture wraps it without distortion)."""
    quarter = (a - rho) + (b - rho) + 0.5 * math.pi * rho

    def first_quadrant(s):
        # From the back centre (0, -b) toward (+a, 0); s = arc length.
        if s <= a - rho:
            return (s, -b)
        s -= a - rho
        if s < 0.5 * math.pi * rho:
            ang = s / rho
            return (a - rho + rho * math.sin(ang), -(b - rho) - rho * math.cos(ang))
        s -= 0.5 * math.pi * rho
        return (a, -(b - rho) + s)

    def f(t):
        q, frac = divmod(4.0 * t, 1.0)
        q = int(q) % 4
        if frac == 0.0:
            return [(0.0, -b), (a, 0.0), (0.0, b), (-a, 0.0)][q]
        if q in (0, 2):
            x, z = first_quadrant(frac * quarter)
        else:  # the mirror image of the first quadrant, walked backwards
            x, z = first_quadrant((1.0 - frac) * quarter)
            z = -z
        if q >= 2:  # the other half is the first half turned by pi
            x, z = -x, -z
        return (x, z)
    return f


def _blend(f0, f1, w):
    def f(t):
        x0, z0 = f0(t)
        x1, z1 = f1(t)
        return (x0 + (x1 - x0) * w, z0 + (z1 - z0) * w)
    return f


# ---------------------------------------------------------------------------
# The objects.  Each builder returns (mesh, canvas, collision, corners) where
# collision is a list of ("box", size, centre) / ("cylinder", radius, length,
# centre) along y, and corners a list of points for the contact spheres.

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
    size, rects = _box_layout(X, Y, Z)
    canvas = Canvas(size[0], size[1], BLACK)
    regions = {k: canvas.region(*v) for k, v in rects.items()}
    paint(regions)
    atlas = Atlas(*size)
    mesh = _box_mesh(X, Y, Z, atlas, regions)
    collision = [("box", (X, Y, Z), (0.0, 0.0, 0.0))]
    corners = [(sx * X / 2, sy * Y / 2, sz * Z / 2)
               for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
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
                    fr.ellipse(u0 + 0.045 + 0.06 * a, r0 + 0.025 + 0.033 * b,
                               0.010, 0.0075, (170, 80, 10))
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
        fr.polygon([(uc - 0.06, 0.66), (uc + 0.06, 0.66), (uc, 0.72)][::-1],
                   (40, 150, 50))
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
    scale = _MAX_TEXTURE / side_w
    cols = _split([side_w], scale)
    rows = _split([Y, D], scale)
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
    circ = _unit_circle(n)
    m = Mesh()
    # Side band, then the two textured end discs.
    rings = [(-Y / 2, _circle(R)), (Y / 2, _circle(R))]
    side_mesh = _loft_mesh(rings, n, atlas, side, (0, 0), (0, 0), -Y / 2, Y / 2)
    # Keep only the side triangles of the loft (drop its flat fans), then add
    # discs with their own texture.
    nside = 2 * (n + 1)
    m.verts = side_mesh.verts[:nside]
    m.tris = side_mesh.tris[:2 * n]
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
            s, c = _quarter_exact((2 * k + 1) / 16.0)
            corners.append((-R * s, sy * Y / 2, R * c))
    return m, canvas, collision, corners


def _mustard_object(dims):
    X, Y, Z = dims
    a, b = X / 2, Z / 2
    y0, y1 = -Y / 2, Y / 2
    # Profile, top (cap, toward -y) to bottom.
    cap_r, neck_r, nozzle_r = 0.016, 0.013, 0.006
    y_cap_top = y0 + 0.0075      # nozzle cone ends here
    y_cap_bot = y0 + 0.0275      # bottom of the cap
    y_neck_bot = y0 + 0.0315
    y_body = y0 + 0.0575         # top of the straight body
    body = _rounded_rect(a, b, 0.8 * b)
    rings = [(y0, _circle(nozzle_r)),
             (y0 + 0.0045, _circle(0.0085)),
             (y_cap_top, _circle(cap_r - 0.001)),
             (y_cap_top + 0.0015, _circle(cap_r)),
             (y_cap_bot, _circle(cap_r)),
             (y_cap_bot, _circle(neck_r)),
             (y_neck_bot, _circle(neck_r))]
    shoulder = 8
    for i in range(1, shoulder + 1):
        t = i / shoulder
        t = t * t * (3.0 - 2.0 * t)
        y = y_neck_bot + (y_body - y_neck_bot) * i / shoulder
        rings.append((y, _blend(_circle(neck_r), body, t)))
    rings += [(y1 - 0.004, body),
              (y1, _rounded_rect(a - 0.004, b - 0.004, 0.8 * b - 0.004))]
    side_w = 2.0 * (X + Z)  # roughly the perimeter
    scale = min(_MAX_TEXTURE / side_w, _MAX_TEXTURE / Y)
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
    side.rect(0.0, 0.0, 1.0, rc(y_cap_top), RED)           # nozzle
    side.rect(0.0, rc(y_cap_top), 1.0, rc(y_cap_bot), (236, 186, 0))  # cap
    # Front label (front = u 0.5): a red pennant with a white word.
    side.round_rect(0.33, 0.42, 0.67, 0.80, 0.05, WHITE)
    side.round_rect(0.345, 0.44, 0.655, 0.78, 0.045, RED)
    side.polygon([(0.36, 0.47), (0.64, 0.47), (0.64, 0.57), (0.5, 0.60),
                  (0.36, 0.57)][::-1], WHITE)
    side.text("CLASSIC", 0.5, 0.52, 0.045, RED, max_width=0.24)
    side.text("MUSTARD", 0.5, 0.68, 0.07, WHITE, max_width=0.28)
    side.rect(0.33, 0.86, 0.67, 0.89, RED)
    # Back label (u 0 / 1): nutrition facts.
    for u0, u1 in ((0.0, 0.13), (0.87, 1.0)):
        side.rect(u0, 0.45, u1, 0.85, WHITE)
        side.lines(u0 + 0.01 if u0 > 0 else u0, 0.48, u1 - 0.01 if u1 < 1 else u1,
                   0.82, 10, 0.006, BLACK)
    atlas = Atlas(width, side_h + 8)
    mesh = _loft_mesh(rings, 64, atlas, side,
                      atlas.uv(red_patch, 0.5, 0.5),
                      atlas.uv(yellow_patch, 0.5, 0.5), y0, y1)
    # Collision: body box, shoulder box, cap cylinder (all along y).
    y_body_top = y_body
    collision = [
        ("box", (X, y1 - y_body_top, Z), (0.0, (y1 + y_body_top) / 2, 0.0)),
        ("box", (0.6 * X, y_body_top - y_cap_bot, 0.7 * Z),
         (0.0, (y_body_top + y_cap_bot) / 2, 0.0)),
        ("cylinder", cap_r, y_cap_bot - y0, (0.0, (y0 + y_cap_bot) / 2, 0.0)),
    ]
    corners = [(sx * X / 2, sy, sz * Z / 2) for sx in (-1, 1)
               for sy in (y_body_top, y1) for sz in (-1, 1)]
    return mesh, canvas, collision, corners


def _build(name, info):
    dims = info["dims"]
    if name == "005_tomato_soup_can":
        return _soup_object(dims)
    if name == "006_mustard_bottle":
        return _mustard_object(dims)
    paint = {"003_cracker_box": _paint_cracker,
             "004_sugar_box": _paint_sugar,
             "009_gelatin_box": _paint_gelatin,
             "010_potted_meat_can": _paint_meat}[name]
    return _box_object(dims, paint)


# ---------------------------------------------------------------------------
# Mass properties and SDF.


def _solid_inertia(collision, mass):
    """COM and rotational inertia about the COM (diagonal; every solid here
    is symmetric about the y axis' x-z planes) for uniform density."""
    parts = []
    for c in collision:
        if c[0] == "box":
            _, (sx, sy, sz), p = c
            vol = sx * sy * sz
            I = (1 / 12 * (sy * sy + sz * sz), 1 / 12 * (sx * sx + sz * sz),
                 1 / 12 * (sx * sx + sy * sy))  # per unit mass
        else:
            _, r, h, p = c
            vol = math.pi * r * r * h
            I = ((3 * r * r + h * h) / 12, r * r / 2, (3 * r * r + h * h) / 12)
        parts.append((vol, p, I))
    total = sum(v for v, _, _ in parts)
    com = tuple(sum(v * p[i] for v, p, _ in parts) / total for i in range(3))
    Ixx = Iyy = Izz = 0.0
    for vol, p, I in parts:
        m = mass * vol / total
        dx, dy, dz = (p[i] - com[i] for i in range(3))
        Ixx += m * (I[0] + dy * dy + dz * dz)
        Iyy += m * (I[1] + dx * dx + dz * dz)
        Izz += m * (I[2] + dx * dx + dy * dy)
    return com, (Ixx, Iyy, Izz)


def _friction(indent):
    p = " " * indent
    return (f"{p}<drake:proximity_properties>\n"
            f"{p}  <drake:mu_dynamic>{_MU_DYNAMIC}</drake:mu_dynamic>\n"
            f"{p}  <drake:mu_static>{_MU_STATIC}</drake:mu_static>\n"
            f"{p}</drake:proximity_properties>\n")


_DESCRIPTIONS = {
    "003_cracker_box": "cracker box (red, yellow logo panel)",
    "004_sugar_box": "sugar box (yellow and white, blue lettering)",
    "005_tomato_soup_can": "tomato soup can (red upper / white lower label, silver ends)",
    "006_mustard_bottle": "mustard bottle (bright yellow, red and white label, cap toward -y)",
    "009_gelatin_box": "gelatin box (strawberry red, white and blue text)",
    "010_potted_meat_can": "potted meat can (blue label, yellow lettering, metal ends)",
}


def _sdf(name, info, collision, corners):
    body = info["body"]
    mass = info["mass"]
    X, Y, Z = info["dims"]
    com, I = _solid_inertia(collision, mass)
    shape = {"box": "solid box", "cylinder": "solid cylinder",
             "bottle": "solid body box + shoulder box + cap cylinder"}[info["shape"]]
    lines = [
        '<?xml version="1.0"?>',
        "<!--",
        f"  YCB {name}: {_DESCRIPTIONS[name]}.",
        "  Generated by manipulation/models/generate_ycb.py; do not edit.",
        "",
        f"  Published size (YCB set): {_g(X * 1000)} x {_g(Y * 1000)} x {_g(Z * 1000)} mm"
        " along the link's x, y, z;",
        f"  published mass {_g(mass)} kg.  Origin at the centre of the bounding box;",
        "  +y toward the bottom of the object, +z out of the front label.",
        f"  Inertia: {shape},",
        "  uniform density, published mass.",
        f"  Collision: primitives (mu_static {_MU_STATIC}, mu_dynamic {_MU_DYNAMIC}) plus tiny",
        "  spheres at the corners / rims, for stable point contact.",
        "  Visual: the generated textured OBJ (meshes/, with its MTL and PNG).",
        "-->",
        '<sdf version="1.7" xmlns:drake="http://drake.mit.edu">',
        f'  <model name="{name}">',
        f'    <link name="{body}">',
        "      <inertial>",
        f"        <pose>{_g(com[0])} {_g(com[1])} {_g(com[2])} 0 0 0</pose>",
        f"        <mass>{_g(mass)}</mass>",
        "        <inertia>",
        f"          <ixx>{_g(I[0])}</ixx>",
        "          <ixy>0</ixy>",
        "          <ixz>0</ixz>",
        f"          <iyy>{_g(I[1])}</iyy>",
        "          <iyz>0</iyz>",
        f"          <izz>{_g(I[2])}</izz>",
        "        </inertia>",
        "      </inertial>",
        '      <visual name="visual">',
        "        <geometry>",
        "          <mesh>",
        f"            <uri>package://manipulation/ycb/meshes/{name}.obj</uri>",
        "          </mesh>",
        "        </geometry>",
        "      </visual>",
    ]
    for i, c in enumerate(collision):
        if c[0] == "box":
            _, size, p = c
            geom = f"<box><size>{_g(size[0])} {_g(size[1])} {_g(size[2])}</size></box>"
            rpy = "0 0 0"
        else:
            _, r, h, p = c
            geom = (f"<cylinder><radius>{_g(r)}</radius>"
                    f"<length>{_g(h)}</length></cylinder>")
            rpy = "1.5707963267948966 0 0"  # cylinder z -> link y (axis only)
        lines += [
            f'      <collision name="collision_{i}">',
            f"        <pose>{_g(p[0])} {_g(p[1])} {_g(p[2])} {rpy}</pose>",
            f"        <geometry>{geom}</geometry>",
            _friction(8).rstrip("\n"),
            "      </collision>",
        ]
    for i, p in enumerate(corners):
        lines += [
            f'      <collision name="point_contact_{i}">',
            f"        <pose>{_g(p[0])} {_g(p[1])} {_g(p[2])} 0 0 0</pose>",
            f"        <geometry><sphere><radius>{_g(_CORNER_RADIUS)}</radius></sphere></geometry>",
            _friction(8).rstrip("\n"),
            "      </collision>",
        ]
    lines += ["    </link>", "  </model>", "</sdf>"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------


def generate(out_dir=None):
    """Writes every YCB file under ``out_dir`` (default: this package's
    ``ycb`` directory): ``<name>.sdf`` and ``meshes/<name>.{obj,mtl,png}``.
    Returns the written paths, relative to ``out_dir``."""
    if out_dir is None:
        out_dir = os.path.join(models_dir(), "ycb")
    os.makedirs(os.path.join(out_dir, "meshes"), exist_ok=True)
    written = []

    def put(rel, data):
        path = os.path.join(out_dir, rel)
        if isinstance(data, str):
            data = data.encode("utf-8")
        with open(path, "wb") as f:
            f.write(data)
        written.append(rel)

    for name, info in YCB_OBJECTS.items():
        mesh, canvas, collision, corners = _build(name, info)
        material = name
        put(os.path.join("meshes", f"{name}.png"), canvas.png())
        put(os.path.join("meshes", f"{name}.mtl"), _mtl(material, f"{name}.png"))
        put(os.path.join("meshes", f"{name}.obj"), mesh.obj(f"{name}.mtl", material))
        put(f"{name}.sdf", _sdf(name, info, collision, corners))
    return written


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=None,
                        help="output directory (default: manipulation/models/ycb)")
    args = parser.parse_args(argv)
    for rel in generate(args.out):
        print(rel)


if __name__ == "__main__":
    main()
