"""The depth frames' 16-bit PNG: bit-exact round trips, Pillow (what Foxglove's browser stands for) reads it,
and anything else is a ValueError that says what is wrong."""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from recorder.png16 import SIGNATURE, decode_png16, encode_png16

RNG = np.random.default_rng(7)


def depth_like(rows: int = 48, cols: int = 64) -> np.ndarray:
    """A ramp with noise and holes (0), like a depth frame in mm."""
    ramp = np.linspace(300, 9000, cols)[None, :] + RNG.normal(0, 20, (rows, cols))
    img = ramp.clip(0, 65535).astype(np.uint16)
    img[RNG.random((rows, cols)) < 0.05] = 0
    return img


@pytest.mark.parametrize("shape", [(1, 1), (1, 5), (7, 1), (48, 64), (480, 640)])
@pytest.mark.parametrize("level", [0, 1, 9])
def test_round_trip_and_pillow_reads_it_bit_exact(shape, level):
    img = RNG.integers(0, 65536, shape, dtype=np.uint16)
    img.flat[0], img.flat[-1] = 0, 65535  # both ends of the range
    png = encode_png16(img, level)
    out = decode_png16(png)
    assert out.dtype == np.uint16 and out.shape == shape
    np.testing.assert_array_equal(out, img)
    with Image.open(io.BytesIO(png)) as pil:
        assert pil.format == "PNG" and pil.mode == "I;16" and pil.size == (shape[1], shape[0])
        pil.load()  # a decode error (CRC, zlib) would raise here
        np.testing.assert_array_equal(np.asarray(pil).astype(np.uint16), img)


def test_header_says_16_bit_gray_big_endian():
    png = encode_png16(np.array([[0x0102, 0xA0B0]], np.uint16))
    assert png.startswith(SIGNATURE)
    assert png[12:16] == b"IHDR"
    assert struct.unpack(">IIBBBBB", png[16:29]) == (2, 1, 16, 0, 0, 0, 0)
    idat = png.index(b"IDAT")
    (length,) = struct.unpack(">I", png[idat - 4:idat])
    assert zlib.decompress(png[idat + 4:idat + 4 + length]) == b"\x00\x01\x02\xa0\xb0"  # filter 0, then BE


def test_views_and_depth_images_encode():
    img = depth_like()
    view = img[::2, 1::3]  # not contiguous
    np.testing.assert_array_equal(decode_png16(encode_png16(view)), view)
    assert len(encode_png16(img, 1)) < img.nbytes


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.uint8), np.zeros((4, 4), np.float32),
                                 np.zeros((2, 2, 2), np.uint16), np.zeros((0, 3), np.uint16), [[1, 2]]])
def test_encode_refuses_what_is_not_a_2d_uint16_image(bad):
    with pytest.raises(ValueError, match="encode_png16"):
        encode_png16(bad)


def test_decode_refuses_a_wrong_signature():
    with pytest.raises(ValueError, match="not a PNG"):
        decode_png16(b"GIF89a" + b"\x00" * 40)


@pytest.mark.parametrize("mode", ["L", "RGB", "LA"])
def test_decode_refuses_what_pillow_writes_that_encode_does_not(mode):
    buf = io.BytesIO()
    Image.new(mode, (8, 4)).save(buf, format="PNG")
    with pytest.raises(ValueError, match="not a 16-bit grayscale PNG: bit depth 8"):
        decode_png16(buf.getvalue())


def test_decode_refuses_other_filters():
    raw = b"\x02" + b"\x00\x01" * 3  # one row, filter 2 (Up)
    ihdr = struct.pack(">IIBBBBB", 3, 1, 16, 0, 0, 0, 0)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    png = SIGNATURE + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    with pytest.raises(ValueError, match="row 0 uses filter type 2"):
        decode_png16(png)


def test_decode_refuses_every_truncation_and_a_damaged_crc():
    png = encode_png16(depth_like(6, 9))
    for n in range(len(png)):
        with pytest.raises(ValueError):
            decode_png16(png[:n])
    damaged = bytearray(png)
    damaged[len(SIGNATURE) + 10] ^= 0xFF  # inside IHDR
    with pytest.raises(ValueError, match="CRC"):
        decode_png16(bytes(damaged))
    with pytest.raises(ValueError, match="truncated"):
        decode_png16(png[:-12])  # without IEND
