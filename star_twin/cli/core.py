"""What every command line of the project shares: one-line argparse errors and the dispatcher.

Both ``star-twin`` (:mod:`star_twin.cli`) and the stand-alone HIL entry point
(``python -m star_twin.cli.hil``) use these, so neither imports the other.
Imports: the standard library and :mod:`star_twin.core.errors` only.
"""
from __future__ import annotations

import argparse
import sys

from star_twin.core.errors import UserError


class OneLineParser(argparse.ArgumentParser):
    """argparse with one-line errors (exit code 2)."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog.split()[0]} --help)\n")


def warn_if_never_engaged(command: str, metrics: dict) -> None:
    """One line on stderr when a run never engaged vision control: it flew nothing."""
    if metrics.get("vision_engaged_at_s") is None:
        print(f"star-twin {command}: warning: vision control never engaged: not every scan found "
              "its edge (the target outside the scan limits?)", file=sys.stderr)


def dispatch(args) -> int:
    """Run a parsed subcommand: UserError or OSError -> one line and exit 2; Ctrl-C -> 130."""
    try:
        return int(args.func(args) or 0)
    except UserError as err:
        print(f"star-twin {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:                 # a file or device the command could not use
        where = f"{err.filename}: " if err.filename else ""
        print(f"star-twin {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"star-twin {args.command}: interrupted", file=sys.stderr)
        return 130
