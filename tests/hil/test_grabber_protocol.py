"""Frame-grabber protocol: scan table, strips, and the link budget."""
from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from star_twin.core.config import load_config
from star_twin.hil import grabber_protocol as g
from star_twin.hil.endpoint import Endpoint, Streamed
from star_twin.hil.link import (STANDARD_BAUDS, Decoder, FrameType, LinkError, PayloadError,
                                lowest_standard_baud, max_wire_size, wire_time_s)
from star_twin.core.ports import Frame
from star_twin.vision.scans import build_scan_table

PROPS = settings(max_examples=100, deadline=None, database=None)
ROWS, COLS = 480, 640
L = 2 * load_config().window_px + 1          # samples per strip


@pytest.fixture(scope="module")
def flat_index() -> np.ndarray:
    return build_scan_table(load_config()).flat_index


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return np.random.default_rng(1).integers(0, 256, (ROWS, COLS), dtype=np.uint8)


def send_table(chunks: list[g.ScanTableChunk]) -> tuple[np.ndarray | None, list[g.TableStatus]]:
    asm = g.ScanTableAssembler()
    acks = [asm.add(g.decode_message(g.encode_message(c))) for c in chunks]
    return asm.table, acks


# --------------------------------------------------------------------------- scan table

def test_thesis_scan_table_goes_compactly_in_one_message(flat_index):
    assert flat_index.shape == (84, L)
    chunks = g.scan_table_messages(flat_index, (ROWS, COLS), table_id=7)
    assert len(chunks) == 1 and chunks[0].form == g.FORM_ARITH
    payload = g.encode_message(chunks[0])
    assert len(payload) == 16 + 84 * 8 == 688
    table, acks = send_table(chunks)
    assert np.array_equal(table, flat_index)
    assert acks[-1] == g.TableStatus(7, 84, True)


def test_small_messages_reassemble_out_of_order(flat_index):
    chunks = g.scan_table_messages(flat_index, (ROWS, COLS), table_id=1, max_payload=80)
    assert len(chunks) == 11 and all(len(g.encode_message(c)) <= 80 for c in chunks)
    asm = g.ScanTableAssembler()
    for c in chunks[::-1][:-1]:
        assert not asm.add(c).complete
    assert asm.add(chunks[0]) == g.TableStatus(1, 84, True)
    assert np.array_equal(asm.table, flat_index)


@PROPS
@given(st.integers(1, 60), st.integers(1, 60), st.integers(0, 2 ** 32 - 1))
def test_any_arithmetic_table_round_trips(n, l, seed):
    rng = np.random.default_rng(seed)
    start = rng.integers(COLS * 100, COLS * 300, n)              # +-60 steps stay inside
    step = rng.choice([1, -1, COLS, -COLS, 3], n)
    idx = start[:, None] + step[:, None] * np.arange(l)[None, :]
    if n * l > g.MAX_STRIP_PIXELS:
        return
    chunks = g.scan_table_messages(idx, (ROWS, COLS))
    table, _ = send_table(chunks)
    assert np.array_equal(table, idx)


def test_scan_table_validation():
    with pytest.raises(ValueError):
        g.scan_table_messages(np.array([[0, ROWS * COLS]]))          # outside the image
    with pytest.raises(ValueError):
        g.scan_table_messages(np.zeros((100, 41), dtype=int))        # 4100 pixels > one STRIPS
    with pytest.raises(ValueError):
        g.scan_table_messages(np.zeros(5, dtype=int))                # not (N, L)
    with pytest.raises(ValueError):
        g.scan_table_messages(np.array([[0, 5, 7]]))                 # not arithmetic
    with pytest.raises(PayloadError):                                # indices outside on decode
        bad = g.ScanTableChunk(0, g.FORM_ARITH, 10, 10, 1, 2, 0, (3, 100))
        g.decode_message(g.encode_message(bad))
    with pytest.raises(PayloadError):                                # the old EXPLICIT form
        g.decode_message(bytes([g.MSG_SCAN_TABLE, 0, 0, 1]) + bytes(12) + bytes(8))


# --------------------------------------------------------------------------- strips

def test_strips_are_the_scan_pixels(image, flat_index):
    (msg,) = g.strips_messages(image, flat_index, counter=41, t_us=1_234_567, table_id=7)
    assert np.array_equal(msg.array, image.reshape(-1)[flat_index])
    p = g.encode_message(msg)
    assert len(p) == 21 + 84 * L
    back = g.decode_message(p)
    assert back == msg and back.first == 0 and back.count == 84
    (f,) = g.StripsAssembler(7, 84, L).add(back)
    frame = f.to_frame(t=12.5)
    assert isinstance(frame, Frame) and frame.image is None and frame.strips_valid is None
    assert frame.strips.shape == (84, L) and frame.strips.dtype == np.uint8
    assert frame.counter == 41 and frame.t == 12.5
    assert np.array_equal(frame.strips, g.take_strips(image, flat_index))


@pytest.mark.parametrize("per", [1, 2, 5, 84, 100])
def test_strips_cut_into_messages_reassemble(image, flat_index, per):
    msgs = g.strips_messages(image, flat_index, 3, 99, table_id=2, per_message=per)
    assert len(msgs) == -(-84 // min(per, 84))
    assert [m.first for m in msgs] == list(range(0, 84, min(per, 84)))
    asm = g.StripsAssembler(2, 84, L)
    out = [f for m in msgs for f in asm.add(g.decode_message(g.encode_message(m)))]
    assert len(out) == 1 and out[0].valid.all() and out[0].t_us == 99
    assert np.array_equal(out[0].strips, g.take_strips(image, flat_index))
    assert asm.flush() is None


def test_lost_messages_leave_their_strips_missing(image, flat_index):
    s = g.take_strips(image, flat_index)
    asm = g.StripsAssembler(0, 84, L)
    f1 = g.strips_messages(image, flat_index, 1, 10, per_message=1)
    f2 = g.strips_messages(image, flat_index, 2, 20, per_message=1)
    lost = {0, 7, 8, 83}
    done = [f for m in f1 if m.first not in lost for f in asm.add(m)]
    assert done == []                                   # last strip lost: still open
    done = asm.add(f2[0])                               # the next frame starts: frame 1 is done
    assert len(done) == 1
    f = done[0]
    assert f.counter == 1 and set(np.flatnonzero(~f.valid)) == lost
    assert np.all(f.strips[sorted(lost)] == 0)
    np.testing.assert_array_equal(f.strips[f.valid], s[f.valid])
    frame = f.to_frame(1.0)
    np.testing.assert_array_equal(frame.strips_valid, f.valid)
    # a late message of a frame already done is ignored, as are other tables and shapes
    assert asm.add(f1[0]) == []
    assert asm.add(g.Strips(5, 2, 20, 84, L, 1, bytes(L))) == []
    assert asm.add(g.Strips(0, 2, 20, 84, L + 1, 1, bytes(L + 1))) == []
    # the last strip closes a frame at once; flush hands out one in progress
    assert [x.counter for x in asm.add(f2[83])] == [2]
    asm.add(g.Strips(0, 3, 30, 84, L, 5, f1[5].pixels))
    f3 = asm.flush()
    assert f3.counter == 3 and f3.valid.sum() == 1 and f3.valid[5]
    assert asm.flush() is None


def test_strips_messages_are_validated():
    with pytest.raises(ValueError):
        g.encode_message(g.Strips(0, 0, 0, 4, 3, 3, bytes(6)))          # strips 3..4 of 4
    with pytest.raises(ValueError):
        g.encode_message(g.Strips(0, 0, 0, 4, 3, 0, bytes(5)))          # not whole strips
    good = g.encode_message(g.Strips(0, 0, 0, 4, 3, 1, bytes(6)))
    # short by a byte, no pixels, l = 0, first = 3 (strips 3..4 of 4)
    for bad in (good[:-1], good[:21], good[:17] + b"\x00\x00" + good[19:], good[:19] + b"\x00\x03" + good[21:]):
        with pytest.raises(PayloadError):
            g.decode_message(bad)


def test_strips_over_the_codec_stream(image, flat_index):
    grabber, host = Endpoint(sync_on_start=False), Endpoint(sync_on_start=False)
    for k in range(5):
        for m in g.strips_messages(image, flat_index, k, 1000 * k, per_message=4):
            grabber.send_stream(g.encode_message(m), 0.0)
    wire = grabber.take_output()
    events = host.receive(wire[:7000], 0.0) + host.receive(wire[7000:], 0.0)
    asm = g.StripsAssembler(0, 84, L)
    got = [f for e in events if isinstance(e, Streamed) for f in asm.add(g.decode_message(e.payload))]
    assert [f.counter for f in got] == list(range(5))
    assert all(np.array_equal(f.strips, image.reshape(-1)[flat_index]) for f in got)


@pytest.mark.parametrize("msg", [g.StreamControl(True, 3), g.StreamControl(False, 1), g.StreamControl(True, 1, 1),
                                 g.StreamControl(True, 2, 65535),
                                 g.TableStatus(3, 12, False)])
def test_small_messages_round_trip(msg):
    assert g.decode_message(g.encode_message(msg)) == msg


def test_decoder_raises_only_link_errors_on_garbage():
    rng = random.Random(5)
    ids = [0x10, 0x11, 0x12, 0x20, 0x21, 0x90, 0x92, 0x55]   # 0x12, 0x21, 0x92: retired full-frame ids
    for _ in range(20_000):
        p = bytes([rng.choice(ids)]) + rng.randbytes(rng.randint(0, 60))
        try:
            g.decode_message(p)
        except LinkError:
            pass


# --------------------------------------------------------------------------- link budget

def test_grabber_link_budget_matches_protocol_md(flat_index, image):
    """Numbers quoted in hil/PROTOCOL.md, section "Link budget"."""
    whole = max_wire_size(len(g.encode_message(g.strips_messages(image, flat_index, 0, 0)[0])))
    parts = g.strips_messages(image, flat_index, 0, 0, per_message=1)
    one = max_wire_size(len(g.encode_message(parts[0])))
    hb = max_wire_size(0)
    assert (whole, one, len(parts) * one, hb) == (3990, 74, 6216, 6)
    # one message per frame (0) and one per strip (1, the host's default); 10 Hz: one
    # grabber heartbeat fits between frames (50 ms interval); 30 Hz: none
    for per_frame, b10, b30 in [(whole, 399_600, 1_197_000), (len(parts) * one, 622_200, 1_864_800)]:
        assert ((per_frame + hb) * 10 * 10, per_frame * 30 * 10) == (b10, b30)
    assert [lowest_standard_baud(b) for b in (399_600, 1_197_000, 622_200, 1_864_800)] == \
        [460_800, 1_500_000, 921_600, 2_000_000]
    assert wire_time_s(whole, 921_600) == pytest.approx(0.0433, abs=1e-4)
    assert wire_time_s(6216, 921_600) == pytest.approx(0.0674, abs=1e-4)
    # at 1 % of bytes corrupted: a whole-frame message is intact with probability 4e-18,
    # a one-strip message with 0.48
    assert 0.99 ** whole == pytest.approx(3.84e-18, rel=0.01) and 0.99 ** one == pytest.approx(0.475, abs=1e-3)
    # the scan table, once
    (tbl,) = g.scan_table_messages(flat_index)
    assert max_wire_size(len(g.encode_message(tbl))) == 696
    assert STANDARD_BAUDS.index(460_800) < STANDARD_BAUDS.index(921_600)


def test_real_strips_frame_fits_the_budget(flat_index):
    worst = np.full((ROWS, COLS), 7, dtype=np.uint8)             # no zeros: COBS worst case
    ep = Endpoint(sync_on_start=False)
    ep.take_output()                                          # the one-off 0x00 after opening
    ep.send_stream(g.encode_message(g.strips_messages(worst, flat_index, 0xFFFFFFFF, 2 ** 64 - 1)[0]), 0.0)
    wire = ep.take_output()
    assert len(wire) <= 3990
    (fr,) = Decoder().feed(wire)
    assert fr.type == FrameType.STREAM


def test_interleaved_order_covers_every_edge_early():
    order = g.interleaved_order(84)
    assert sorted(order) == list(range(84))
    edges = order // 7                                   # the thesis table: 12 edges x 7 scans
    assert len(set(edges[:18])) == 12 and len(set(edges[:6])) == 6
