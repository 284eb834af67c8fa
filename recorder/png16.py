"""16-bit grayscale PNG, the depth frames' format in a recording (``/camera/depth``, Foxglove's CompressedImage).

Written by hand with zlib and struct because the onboard install has no Pillow; the subset is the one
:func:`encode_png16` writes (one IDAT stream, filter 0 on every row, no interlace), which every PNG reader takes.
Filter 0 because at ``level`` 1 the encode is a single zlib pass over the big-endian samples: cheap enough for
the writer thread at the camera's rate.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_MAX_PIXELS = 1 << 28
"""No depth camera comes near this; a header that claims more is damaged, not large."""


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def encode_png16(img: np.ndarray, level: int = 1) -> bytes:
    """A 2-D uint16 array (rows, cols) as a 16-bit grayscale PNG; ``level`` is zlib's (0 stores, 9 is smallest)."""
    if not isinstance(img, np.ndarray) or img.ndim != 2 or img.dtype != np.uint16:
        what = f"{img.dtype} array of shape {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__
        raise ValueError(f"encode_png16: needs a 2-D uint16 array, got a {what}")
    rows, cols = img.shape
    if rows == 0 or cols == 0:
        raise ValueError(f"encode_png16: an image needs at least one pixel, got shape {img.shape}")
    if not 0 <= level <= 9:
        raise ValueError(f"encode_png16: level must be 0..9, got {level}")
    raw = np.zeros((rows, 1 + 2 * cols), np.uint8)  # column 0: each row's filter type, 0 (None)
    raw[:, 1:] = img.astype(">u2").view(np.uint8).reshape(rows, 2 * cols)
    ihdr = struct.pack(">IIBBBBB", cols, rows, 16, 0, 0, 0, 0)
    return (SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(raw.tobytes(), level))
            + _chunk(b"IEND", b""))


def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """The (type, payload) chunks up to IEND, each CRC-checked."""
    out: list[tuple[bytes, bytes]] = []
    pos = len(SIGNATURE)
    while True:
        if pos + 8 > len(data):
            raise ValueError(f"PNG truncated at byte {len(data)}: no IEND chunk")
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 8 + length + 4
        if end > len(data):
            raise ValueError(f"PNG truncated at byte {len(data)}: the {kind!r} chunk needs {end} bytes")
        payload = data[pos + 8:pos + 8 + length]
        (crc,) = struct.unpack(">I", data[end - 4:end])
        if crc != zlib.crc32(kind + payload):
            raise ValueError(f"PNG damaged: the {kind!r} chunk at byte {pos} fails its CRC")
        out.append((kind, payload))
        if kind == b"IEND":
            return out
        pos = end


def decode_png16(data: bytes) -> np.ndarray:
    """The uint16 array (rows, cols) of a PNG that :func:`encode_png16` wrote; ValueError for anything else."""
    data = bytes(data)
    if not data.startswith(SIGNATURE):
        raise ValueError(f"not a PNG (starts with {data[:8]!r})")
    chunks = _chunks(data)
    if chunks[0][0] != b"IHDR" or len(chunks[0][1]) != 13:
        raise ValueError("PNG damaged: it does not start with a 13-byte IHDR chunk")
    cols, rows, depth, colour, compression, filter_method, interlace = struct.unpack(">IIBBBBB", chunks[0][1])
    if depth != 16 or colour != 0:
        raise ValueError(f"not a 16-bit grayscale PNG: bit depth {depth}, colour type {colour} "
                         f"(depth frames are bit depth 16, colour type 0)")
    if compression != 0 or filter_method != 0 or interlace != 0:
        raise ValueError(f"unsupported PNG: compression {compression}, filter method {filter_method}, "
                         f"interlace {interlace} (only 0, 0, 0)")
    if rows == 0 or cols == 0 or rows * cols > _MAX_PIXELS:
        raise ValueError(f"PNG damaged: it claims {cols} x {rows} pixels")
    stride = 1 + 2 * cols
    expected = rows * stride
    inflater = zlib.decompressobj()
    try:
        # max_length: a damaged stream cannot inflate past the image it claims to be
        raw = inflater.decompress(b"".join(p for kind, p in chunks if kind == b"IDAT"), expected)
        if len(raw) == expected and not inflater.eof:  # the stream's checksum may still be unread
            raw += inflater.decompress(inflater.unconsumed_tail, 1)
    except zlib.error as exc:
        raise ValueError(f"PNG damaged: its image data does not inflate ({exc})") from None
    if len(raw) != expected or not inflater.eof:
        raise ValueError(f"PNG truncated or damaged: image data inflates to {len(raw)} bytes "
                         f"{'' if inflater.eof else 'and does not end '}(expected {expected} for {cols} x {rows})")
    rows_u8 = np.frombuffer(raw, np.uint8).reshape(rows, stride)
    filters = rows_u8[:, 0]
    if filters.any():
        row = int(np.flatnonzero(filters)[0])
        raise ValueError(f"unsupported PNG: row {row} uses filter type {filters[row]}; only 0 (None), "
                         f"which recorder.png16 writes")
    return rows_u8[:, 1:].copy().view(">u2").astype(np.uint16)
