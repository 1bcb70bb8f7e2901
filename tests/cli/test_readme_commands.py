"""The README's command table against argparse: every option of every subcommand appears in
its row(s), and no option in a row is unknown to that subcommand. Rows may be added (a
subcommand may have several rows; their options are pooled)."""
from __future__ import annotations

import argparse
import re

from star_twin.cli.main import build_parser
from star_twin.core.config import REPO_ROOT

_ROW = re.compile(r"^\| `star-twin (?P<cmd>[a-z][a-z-]*)(?P<rest>[^`]*)` \|")
_OPTION = re.compile(r"(?<![\w-])(--?[a-zA-Z][\w-]*)")


def _subcommands() -> dict[str, set[str]]:
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {o for a in sp._actions for o in a.option_strings if o not in ("-h", "--help")}
            for name, sp in sub.choices.items()}


def _readme_rows() -> dict[str, set[str]]:
    rows: dict[str, set[str]] = {}
    for line in (REPO_ROOT / "README.md").read_text(encoding="utf-8").splitlines():
        m = _ROW.match(line)
        if m:
            rows.setdefault(m["cmd"], set()).update(_OPTION.findall(m["rest"]))
    return rows


def test_the_readme_table_parser_finds_rows_and_options():
    rows = _readme_rows()
    assert "run" in rows and "--no-rrd" in rows["run"]
    assert _OPTION.findall(" SCENARIO [-k PATTERN] [--out DIR] x-y") == ["-k", "--out"]


def test_every_subcommand_and_option_is_in_the_readme_table():
    rows, cli = _readme_rows(), _subcommands()
    missing_cmds = sorted(set(cli) - set(rows))
    assert not missing_cmds, f"README command table has no row for: {', '.join(missing_cmds)}"
    missing = {c: sorted(opts - rows[c]) for c, opts in cli.items() if opts - rows[c]}
    assert not missing, f"options missing from the README command table: {missing}"


def test_no_readme_option_is_unknown_to_argparse():
    rows, cli = _readme_rows(), _subcommands()
    unknown_cmds = sorted(set(rows) - set(cli))
    assert not unknown_cmds, f"README rows for commands argparse does not have: {unknown_cmds}"
    unknown = {c: sorted(opts - cli[c]) for c, opts in rows.items() if opts - cli[c]}
    assert not unknown, f"README options argparse does not know: {unknown}"
