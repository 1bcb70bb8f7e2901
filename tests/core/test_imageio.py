"""Image files: the size is read from the header, before anything is decoded (issue 22, item 6)."""
from __future__ import annotations

import struct
import time
import tracemalloc
import zlib

import cv2
import numpy as np
import pytest

from star_twin.cli.main import main
from star_twin.core import imageio
from star_twin.core.errors import InputError
from star_twin.core.imageio import header_size, load_gray8

CAM = (640, 480)
HUGE = 30000


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def zeros_zlib(total: int, chunk: int = 1 << 20) -> bytes:
    """The zlib stream of ``total`` zero bytes, built from one compressed chunk.

    Each chunk is compressed after a full flush (history reset), so the compressed
    block is the same every time and is repeated; the Adler-32 of n zeros is
    (n mod 65521) << 16 | 1. Takes ~0.1 s for 0.9 GB of zeros (compressing them: 12 s).
    """
    co = zlib.compressobj(9, zlib.DEFLATED, -15)
    blk = co.compress(bytes(chunk)) + co.flush(zlib.Z_FULL_FLUSH)
    n, rem = divmod(total, chunk)
    body = blk * n + co.compress(bytes(rem)) + co.flush()
    return b"\x78\xda" + body + struct.pack(">I", ((total % 65521) << 16) | 1)


def huge_png(width: int = HUGE, height: int = HUGE) -> bytes:
    """A whole, valid PNG of a width x height black image (~0.9 MB for 30000 x 30000).

    The IDAT holds the zlib stream of height rows of (filter byte 0 + width zeros):
    it decodes (to 0.9 GB); it is small only because zeros compress ~1000:1.
    """
    idat = zeros_zlib(height * (width + 1))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)      # 8-bit grayscale
    return imageio._PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")


def test_the_small_png_maker_makes_a_valid_stream():
    z = zeros_zlib(3 * (1 << 20) + 12345)
    assert zlib.decompress(z) == bytes(3 * (1 << 20) + 12345)      # Adler-32 checked by zlib
    small = huge_png(64, 48)
    img = cv2.imdecode(np.frombuffer(small, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img.shape == (48, 64) and not img.any()


def _patch_jpeg(data: bytes, width: int, height: int) -> bytes:
    """A JPEG with its SOF0 frame header's size replaced."""
    i = data.index(b"\xff\xc0")
    return data[:i + 5] + struct.pack(">HH", height, width) + data[i + 9:]


@pytest.fixture(scope="module")
def huge_png_bytes():
    return huge_png()


def test_headers_give_the_size_of_every_accepted_format():
    img = np.zeros((48, 64), np.uint8)
    for ext in (".png", ".jpg", ".pgm", ".bmp"):
        ok, buf = cv2.imencode(ext, img)
        assert ok and header_size(buf.tobytes()) == (64, 48), ext
    ok, buf = cv2.imencode(".ppm", np.zeros((48, 64, 3), np.uint8))
    assert header_size(buf.tobytes()) == (64, 48)
    assert header_size(b"P5\n# a comment\n640 480\n255\n" + bytes(10)) == (640, 480)
    assert header_size(b"GIF89a....") is None and header_size(b"") is None


def test_a_huge_png_is_refused_from_its_header_without_decoding(tmp_path, huge_png_bytes, monkeypatch):
    p = tmp_path / "huge.png"
    p.write_bytes(huge_png_bytes)
    assert p.stat().st_size < 2_000_000                  # a small file ...
    assert header_size(huge_png_bytes) == (HUGE, HUGE)   # ... that claims 900 megapixels
    decoded = []
    monkeypatch.setattr(imageio, "_decode_quietly", lambda d: decoded.append(1) or (None, ""))
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(InputError) as err:
        load_gray8(p, CAM)
    wall = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    msg = str(err.value)
    assert f"{HUGE}x{HUGE}" in msg and "from its header" in msg and "640x480" in msg, msg
    assert not decoded                                   # never handed to the decoder
    # the read buffer (read_bounded: up to MAX_IMAGE_BYTES), not the 900 MB of the image
    assert peak < imageio.MAX_IMAGE_BYTES + 10_000_000 < HUGE * HUGE // 8, peak
    assert wall < 5.0, wall                              # a decode took 5 s and 1.8 GB


@pytest.mark.parametrize("fmt", ["jpeg", "pgm", "npy"])
def test_other_formats_are_refused_from_their_header(tmp_path, fmt):
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", np.zeros((48, 64), np.uint8))
        p = tmp_path / "huge.jpg"
        p.write_bytes(_patch_jpeg(buf.tobytes(), HUGE, HUGE))
    elif fmt == "pgm":
        p = tmp_path / "huge.pgm"
        p.write_bytes(f"P5\n{HUGE} {HUGE}\n255\n".encode() + bytes(1000))
    else:
        p = tmp_path / "huge.npy"
        with p.open("wb") as fh:                      # a header claiming (30000, 30000), no data
            np.lib.format.write_array_header_1_0(fh, {"descr": "|u1", "fortran_order": False,
                                                      "shape": (HUGE, HUGE)})
    with pytest.raises(InputError) as err:
        load_gray8(p, CAM)
    assert "from its header" in str(err.value) and str(HUGE) in str(err.value), str(err.value)


def test_estimate_refuses_a_huge_png_in_one_line(tmp_path, huge_png_bytes, capsys):
    p = tmp_path / "huge.png"
    p.write_bytes(huge_png_bytes)
    t0 = time.perf_counter()
    assert main(["estimate", str(p)]) == 2
    assert time.perf_counter() - t0 < 10.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(p) in err[0] and f"{HUGE}x{HUGE}" in err[0], err


def test_an_image_of_the_camera_size_still_loads(tmp_path):
    img = (np.arange(480 * 640) % 251).astype(np.uint8).reshape(480, 640)
    for ext in (".png", ".pgm", ".bmp"):
        p = tmp_path / f"ok{ext}"
        assert cv2.imwrite(str(p), img)
        assert np.array_equal(load_gray8(p, CAM), img), ext
    np.save(tmp_path / "ok.npy", img)
    assert np.array_equal(load_gray8(tmp_path / "ok.npy", CAM), img)
