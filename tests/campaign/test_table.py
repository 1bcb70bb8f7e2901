"""The results table: streamed rows, a row cut by a kill dropped, resume keeps the rest."""
from __future__ import annotations

import pytest

from star_twin.campaign.table import ResultTable, columns, read_rows
from star_twin.core.errors import UserError

HEAD = columns(["p.a"], ["s/lock_lost"], ["lock_lost"])


def _row(i):
    return {"index": i, "scenario": "s", "gains": "g.toml", "seed": 7, "p.a": 0.5 + i,
            "status": "ok", "passed": True, "margin": 0.25, "error": "", "elapsed_s": 1.0,
            "pass:s/lock_lost": True, "m:lock_lost": 0.0}


def test_rows_are_on_disk_as_soon_as_added_and_a_cut_row_is_dropped(tmp_path):
    p = tmp_path / "results.csv"
    t = ResultTable.open(p, HEAD, resume=False)
    for i in range(3):
        t.add(_row(i))
        assert len(read_rows(p, HEAD)) == i + 1                   # flushed, readable now
    t.close()
    p.write_text(p.read_text() + "3,s,g.toml,7,3.5,ok")          # killed mid-row
    rows = read_rows(p, HEAD)
    assert [r["index"] for r in rows] == ["0", "1", "2"] and rows[1]["p.a"] == "1.5"
    with pytest.raises(UserError, match="--resume"):
        ResultTable.open(p, HEAD, resume=False)
    t = ResultTable.open(p, HEAD, resume=True)                    # cut row gone for good
    t.add(_row(3))
    t.close()
    assert [r["index"] for r in read_rows(p, HEAD)] == ["0", "1", "2", "3"]


def test_another_campaigns_table_is_refused(tmp_path):
    p = tmp_path / "results.csv"
    ResultTable.open(p, HEAD, resume=False).close()
    with pytest.raises(UserError, match="columns are not this campaign's"):
        ResultTable.open(p, columns(["p.b"], [], []), resume=True)
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(UserError, match="not a campaign results table"):
        read_rows(tmp_path / "x.csv")
