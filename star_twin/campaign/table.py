"""The campaign's results table: ``results.csv``, one row per run, streamed as runs finish.

Each row is written and flushed when its run comes back, so a killed campaign loses
nothing that finished; :meth:`ResultTable.open` with ``resume`` keeps the complete rows
already there (a row cut by the kill is dropped) and says which runs are done.

Columns: ``index, scenario, gains, seed`` (the run's identity), the varied parameters
(``p.*``), ``status`` (``ok`` / ``error``), ``passed`` (1/0), ``margin`` (the smallest
normalised distance to an envelope bound, negative when outside), ``error``,
``elapsed_s``, one ``pass:<key>`` column per envelope and one ``m:<key>`` column per metric.
"""
from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

from star_twin.core.errors import UserError

ID_COLUMNS = ("index", "scenario", "gains", "seed")
STATUS_COLUMNS = ("status", "passed", "margin", "error", "elapsed_s")


def columns(param_columns, envelope_keys, metric_keys) -> list[str]:
    """The table's header, in order."""
    return (list(ID_COLUMNS) + list(param_columns) + list(STATUS_COLUMNS)
            + [f"pass:{k}" for k in envelope_keys] + [f"m:{k}" for k in metric_keys])


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def run_key(row: dict) -> tuple[int, str, str]:
    """A run's identity in the table: (sample index, scenario name, gain file)."""
    return int(row["index"]), str(row["scenario"]), str(row["gains"])


class ResultTable:
    """Append-only CSV of run rows (see the module docstring)."""

    def __init__(self, path: Path, header: list[str], done: list[dict]):
        self.path = path
        self.header = header
        self.rows = done
        self._fh = path.open("a", newline="", encoding="utf-8")
        self._w = csv.DictWriter(self._fh, fieldnames=header, extrasaction="ignore")

    @classmethod
    def open(cls, path: str | Path, header: list[str], resume: bool) -> ResultTable:
        """Start ``path`` afresh, or keep its complete rows when ``resume``.

        Raises
        ------
        UserError
            The file exists and ``resume`` is False, or its header is not this campaign's.
        """
        p = Path(path)
        done: list[dict] = []
        if p.exists():
            if not resume:
                raise UserError(f"{p}: a campaign's results are already there; use --resume to "
                                "go on with it, or another --out")
            done = read_rows(p, header)
        text = io.StringIO()
        w = csv.DictWriter(text, fieldnames=header)
        w.writeheader()
        w.writerows(done)                       # complete rows (strings) kept as they were
        tmp = p.with_name(p.name + ".tmp")              # a kill now leaves the old table whole
        tmp.write_text(text.getvalue(), encoding="utf-8")
        os.replace(tmp, p)
        return cls(p, header, done)

    def add(self, row: dict) -> None:
        """Write one row and flush it to the disk."""
        self._w.writerow({k: _cell(row.get(k)) for k in self.header})
        self._fh.flush()
        self.rows.append({k: _cell(row.get(k)) for k in self.header})

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()


def read_rows(path: str | Path, header: list[str] | None = None) -> list[dict]:
    """The complete rows of a results table, as dicts of strings.

    A last line cut by a kill (too few cells, or no newline at its end) is dropped.

    Raises
    ------
    UserError
        Not a results table, or (``header`` given) the columns differ.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{p}: cannot read the results table ({e.__class__.__name__})") from None
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]                              # cut in the middle of a row
    rows = list(csv.reader(lines))
    if not rows or rows[0][:len(ID_COLUMNS)] != list(ID_COLUMNS):
        raise UserError(f"{p}: not a campaign results table (no {','.join(ID_COLUMNS)} header)")
    if header is not None and rows[0] != header:
        raise UserError(f"{p}: its columns are not this campaign's (sweep file changed?); use "
                        "another --out")
    return [dict(zip(rows[0], r)) for r in rows[1:] if len(r) == len(rows[0])]


def as_float(v) -> float:
    """A table cell as a float (NaN when empty or not a number)."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")
