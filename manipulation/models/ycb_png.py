"""A minimal, deterministic PNG writer for the generated YCB textures (8-bit palette images).

The image data is compressed here, as one fixed-Huffman deflate block of literals and runs
(distance-1 matches), in pure Python, rather than by zlib, whose output may differ between zlib
builds: the same image always gives the same bytes.
"""

import struct
import zlib

import numpy as np

_LEN_BASE = [
    3,
    4,
    5,
    6,
    7,
    8,
    9,
    10,
    11,
    13,
    15,
    17,
    19,
    23,
    27,
    31,
    35,
    43,
    51,
    59,
    67,
    83,
    99,
    115,
    131,
    163,
    195,
    227,
    258,
]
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
        for s, e in zip(starts.tolist(), ends.tolist(), strict=False):
            run[s : e + 1] = np.arange(e - s + 1, 0, -1)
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
    return struct.pack(">I", len(payload)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)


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
    zdata = b"\x78\x01" + _deflate_rle(raw) + struct.pack(">I", zlib.adler32(raw) & 0xFFFFFFFF)
    plte = b"".join(bytes(c) for c in palette)
    return (
        b"\x89PNG\r\n\x1a\n"
        + _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 3, 0, 0, 0))
        + _png_chunk(b"PLTE", plte)
        + _png_chunk(b"IDAT", zdata)
        + _png_chunk(b"IEND", b"")
    )
