"""The ``star-twin`` command line: one parser, one dispatcher, a module per command group.

``main`` builds the parser from the command-group modules and dispatches; ``core`` holds
the one-line argparse errors and the exit codes; ``argtypes`` the shared value types.

May import anything in star_twin; nothing in star_twin imports it.
"""
from star_twin.cli.main import main

__all__ = ["main"]
