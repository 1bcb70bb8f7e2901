"""``log.csv``: one row per control period, written and flushed as the run goes.

The columns follow the vehicle: ``thrust_cmd_<i>`` and ``rpm_<i>`` for its thrusters
i = 1..N (:func:`columns`); a reader finds N in the header (:func:`thruster_count`).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

DOFS = ("x", "y", "z", "roll", "pitch", "yaw")
#: The SI unit of each of :data:`DOFS` (positions m, angles rad).
DOF_UNITS = ("m", "m", "m", "rad", "rad", "rad")


def columns(n_thrusters: int) -> list[str]:
    """The header of a log of a vehicle with ``n_thrusters`` thrusters."""
    n = range(1, int(n_thrusters) + 1)
    return (["t"] + [f"ref_{d}" for d in DOFS] + [f"meas_{d}" for d in DOFS]
            + [f"true_{d}" for d in DOFS] + ["rate_p", "rate_q", "rate_r"]
            + [f"thrust_cmd_{i}" for i in n] + [f"rpm_{i}" for i in n] + ["locked"])


def thruster_count(log: dict) -> int:
    """N of a log read back (or of its header's names): its ``thrust_cmd_<i>`` columns."""
    n = 0
    while f"thrust_cmd_{n + 1}" in log:
        n += 1
    return n


def per_thruster(log: dict, name: str) -> np.ndarray:
    """The ``<name>_<i>`` columns of a log stacked, shape (T, N): ``rpm`` or ``thrust_cmd``."""
    return np.stack([log[f"{name}_{i}"] for i in range(1, thruster_count(log) + 1)], axis=1)


_NAN6 = np.full(6, np.nan)      # a missing 6-vector (true state without a twin): six empty cells
_EOL = csv.get_dialect("excel").lineterminator     # csv.writer's default dialect: "\r\n"


class CsvLog:
    """Append rows to ``log.csv`` and flush each one, so a crash keeps what was logged."""

    def __init__(self, path: str | Path, n_thrusters: int):
        self.path = Path(path)
        self.n_thrusters = int(n_thrusters)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.path.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(columns(self.n_thrusters))
        self._fh.flush()

    def write(self, t, ref, meas, true, rates, thrust_cmd, rpm, locked: bool) -> None:
        """One row. ``true`` may be None (no twin attached): those cells stay empty.

        Each cell is ``repr`` of the float, empty when it is not finite; joined in one
        pass (no cell needs quoting), the bytes ``csv.writer`` writes for the same cells.
        """
        vals = np.concatenate([np.asarray(a, float).reshape(-1) for a in
                               (ref, meas, _NAN6 if true is None else true, rates, thrust_cmd, rpm)]).tolist()
        # v - v == 0 exactly when v is finite (inf - inf and nan - nan are nan)
        self._fh.write(",".join([repr(float(t)), *[repr(v) if v - v == 0.0 else "" for v in vals],
                                 "1" if locked else "0"]) + _EOL)
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def read_log(path: str | Path, block: int = 4096) -> dict[str, np.ndarray]:
    """Read a log.csv back: column name -> float array (empty cells are NaN).

    Streams the file row by row into float blocks of ``block`` rows: memory is the
    arrays' own (8 bytes a cell), not the text and its cells as Python strings (an
    hour's log is 36,000 rows).
    """
    from star_twin.core.errors import InputError

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: file not found (or not a file)")
    try:
        with p.open(encoding="utf-8", newline="") as fh:
            rows = csv.reader(fh)
            header = next(rows, None)
            if header is None:
                raise InputError(f"{p}: empty file, expected a log.csv")
            cols = columns(max(1, thruster_count(set(header))))
            missing = [c for c in cols if c not in header]
            if missing:
                raise InputError(f"{p}: not a star-twin log.csv: missing column {missing[0]}")
            idx = [header.index(c) for c in cols]
            blocks = _parse_rows(p, rows, idx, cols, max(1, int(block)))
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read ({e.__class__.__name__}); expected a UTF-8 log.csv") from None
    data = np.concatenate(blocks) if blocks else np.full((0, len(cols)), np.nan)
    return {c: data[:, j] for j, c in enumerate(cols)}


def _parse_rows(p: Path, rows, idx: list[int], cols: list[str], block: int = 4096) -> list[np.ndarray]:
    """The data rows of a log.csv as float blocks, shape (<= block, len(cols)) each."""
    from star_twin.core.errors import InputError

    blocks, data, k = [], None, block
    for n, row in enumerate(rows):
        if k == block:
            data, k = np.full((block, len(cols)), np.nan), 0
            blocks.append(data)
        for j, i in enumerate(idx):
            cell = row[i] if i < len(row) else ""
            if cell.strip():
                try:
                    data[k, j] = float(cell)
                except ValueError:
                    raise InputError(f"{p}:{n + 2}: column {cols[j]}: not a number: {cell!r}") from None
        k += 1
    if blocks:
        blocks[-1] = blocks[-1][:k]
    return blocks
