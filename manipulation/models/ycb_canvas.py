"""Drawing the generated YCB textures: a Canvas is a palette-index image; a Region is a
rectangle of it (one face of a box, the wrap of a can, ...).

Drawing coordinates are normalised to the region: u in [0, 1] to the right, r in [0, 1]
downward. Shapes are filled without anti-aliasing and text is drawn with PIL's built-in
*bitmap* font (no FreeType), so the pixels are the same on every platform.
"""

import math

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from manipulation.models.ycb_png import encode_png

# Max texture side (pixels).
MAX_TEXTURE = 512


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
    return mask[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]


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
        return self.c.pix[self.y0 : self.y1, self.x0 : self.x1]

    def paint(self, mask, rgb):
        self.view[mask] = self.c.colour(rgb)

    def fill(self, rgb):
        self.view[:] = self.c.colour(rgb)

    def rect(self, u0, r0, u1, r1, rgb):
        m = (
            (self.u[None, :] >= u0)
            & (self.u[None, :] < u1)
            & (self.r[:, None] >= r0)
            & (self.r[:, None] < r1)
        )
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
        for (ua, ra), (ub, rb) in zip(pts, pts[1:] + pts[:1], strict=False):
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
            p1 = (uc + radius_u * inner * math.sin(b), rc - radius_u * inner * ar * math.cos(b))
            p2 = (uc + radius_u * inner * math.sin(c), rc - radius_u * inner * ar * math.cos(c))
            self.polygon([p2, p1, tip][::-1], rgb)
            self.polygon([p2, p1, tip], rgb)

    def text(self, text, uc, rc, height, rgb, max_width=0.9, rotate=0, outline=None):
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
                    grown[dy : dy + th, dx : dx + tw] |= big
            self._blit(grown, top - k, left - k, outline)
        self._blit(big, top, left, rgb)

    def _blit(self, mask, top, left, rgb):
        h, w = mask.shape
        y0, x0 = max(top, 0), max(left, 0)
        y1, x1 = min(top + h, self.h), min(left + w, self.w)
        if y1 <= y0 or x1 <= x0:
            return
        sub = mask[y0 - top : y1 - top, x0 - left : x1 - left]
        self.view[y0:y1, x0:x1][sub] = self.c.colour(rgb)

    def lines(self, u0, r0, u1, r1, n, thickness, rgb):
        """``n`` horizontal lines (a nutrition-facts look)."""
        for k in range(n):
            rr = r0 + (r1 - r0) * (k + 0.5) / n
            self.rect(u0, rr - thickness / 2, u1, rr + thickness / 2, rgb)
