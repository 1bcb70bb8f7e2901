"""star_twin.recording.runlog: log.csv written row by row and read back, streamed."""
from __future__ import annotations

import numpy as np
import pytest

from star_twin.core.errors import InputError
from star_twin.recording.runlog import CsvLog, columns, read_log, thruster_count

COLUMNS = columns(8)


def _write(path, n: int, seed: int = 0) -> np.ndarray:
    """n rows of random values (every 7th row without a true state); the values, (n, C)."""
    rng = np.random.default_rng(seed)
    log = CsvLog(path, 8)
    rows = []
    for k in range(n):
        v = rng.normal(size=45)
        true = None if k % 7 == 3 else v[12:18]
        log.write(k * 0.1, v[:6], v[6:12], true, v[18:21], v[21:29], v[29:37], bool(k % 2))
        rows.append(np.r_[k * 0.1, v[:12], np.full(6, np.nan) if true is None else true, v[18:37], k % 2])
    log.close()
    return np.array(rows)


def test_round_trip_bit_for_bit_across_blocks(tmp_path):
    """Several parse blocks and a part-filled last one: every value back exactly, NaN where empty."""
    want = _write(tmp_path / "log.csv", 150)
    log = read_log(tmp_path / "log.csv", block=64)
    got = np.stack([log[c] for c in COLUMNS], axis=1)
    assert got.shape == want.shape == (150, len(COLUMNS))
    assert all(np.array_equal(log[c], v, equal_nan=True) for c, v in read_log(tmp_path / "log.csv").items())
    assert np.array_equal(got.view(np.int64), want.view(np.int64))


def test_header_only_and_a_row_cut_short(tmp_path):
    p = tmp_path / "log.csv"
    CsvLog(p, 8).close()
    assert read_log(p)["t"].shape == (0,)
    _write(p, 3)
    text = p.read_text()
    p.write_text(text[: text.rindex("\n", 0, len(text) - 1) + 12])    # a crash mid-row
    log = read_log(p)
    assert log["t"].shape == (3,) and np.isnan(log["rpm_8"][-1]) and log["t"][-1] == pytest.approx(0.2)


@pytest.mark.parametrize("text,what", [("", "empty file"), ("t,ref_x\n0,0\n", "missing column"),
                                       (None, "column ref_y: not a number")])
def test_bad_files_one_line(tmp_path, text, what):
    p = tmp_path / "log.csv"
    if text is None:
        _write(p, 2)
        lines = p.read_text().splitlines()
        cells = lines[2].split(",")
        cells[COLUMNS.index("ref_y")] = "abc"
        p.write_text("\n".join(lines[:2] + [",".join(cells)]) + "\n")
    else:
        p.write_text(text)
    with pytest.raises(InputError, match=what) as e:
        read_log(p)
    assert "\n" not in str(e.value)
    if text is None:
        assert ":3:" in str(e.value)


def test_a_six_thruster_log_has_six_thrust_and_speed_columns_and_reads_back(tmp_path):
    p = tmp_path / "log.csv"
    log = CsvLog(p, 6)
    log.write(0.1, np.zeros(6), np.zeros(6), None, np.zeros(3), np.arange(6.0), -np.arange(6.0), True)
    log.close()
    header = p.read_text().splitlines()[0].split(",")
    assert "thrust_cmd_6" in header and "thrust_cmd_7" not in header and "rpm_6" in header
    back = read_log(p)
    assert thruster_count(back) == 6 and list(back) == columns(6)
    assert back["thrust_cmd_6"][0] == 5.0 and back["rpm_6"][0] == -5.0


def test_rows_are_the_bytes_csv_writer_gives_for_the_repr_cells(tmp_path):
    """A row is joined in one pass: the same bytes as csv.writer on the per-cell repr
    (empty where not finite), NaN, +-inf, -0.0, tiny and huge values, float32 and int
    inputs and a missing true state included."""
    import csv
    import io

    def cells(a):
        return [""] * 6 if a is None else ["" if not np.isfinite(v) else repr(float(v)) for v in np.asarray(a, float)]

    rng = np.random.default_rng(3)
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324, 1.7976931348623157e308, 1e-7, 0.1, 1 / 3])
    log, want = CsvLog(tmp_path / "log.csv", 8), io.StringIO(newline="")
    w = csv.writer(want)
    w.writerow(COLUMNS)
    for k in range(60):
        v = np.where(rng.random(37) < 0.3, rng.choice(special, 37), rng.normal(size=37) * 10.0 ** rng.integers(-9, 9, 37))
        ref, true, rates = v[:6], None if k % 5 == 0 else v[12:18], v[18:21]
        meas = rng.normal(size=6).astype(np.float32) if k % 2 else v[6:12]
        thrust, rpm = v[21:29], rng.integers(-3200, 3201, 8) if k % 3 == 0 else v[29:37]
        log.write(k * 0.1, ref, meas, true, rates, thrust, rpm, k % 2 == 0)
        w.writerow([repr(float(k * 0.1))] + cells(ref) + cells(meas) + cells(true) + cells(rates)
                   + cells(thrust) + cells(rpm) + ["1" if k % 2 == 0 else "0"])
    log.close()
    assert (tmp_path / "log.csv").read_bytes() == want.getvalue().encode()
    assert ",,,,,," in want.getvalue() and "inf" not in want.getvalue()
