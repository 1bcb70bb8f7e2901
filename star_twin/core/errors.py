"""User-facing errors: one line saying what is wrong, where, and what is allowed.

The CLI prints ``str(err)`` on stderr and exits with code 2, no traceback.
"""


class UserError(Exception):
    """Bad input from a user (file, option or value). Exit code 2."""


class ConfigError(UserError):
    """A configuration, gain or scenario file is malformed or out of range."""


class InputError(UserError):
    """An input file (image, log, recording) is missing, unreadable or malformed."""


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM, raised in the main thread by the CLI's handler.

    Attributes
    ----------
    signum : int
        The signal; the CLI exits with 128 + signum (130 SIGINT, 143 SIGTERM).
    note : str or None
        What was kept, for the one line the CLI prints (e.g. "partial report in DIR/").
    """

    def __init__(self, signum: int, note: str | None = None):
        super().__init__(f"signal {signum}")
        self.signum, self.note = int(signum), note


def signal_name(err: BaseException) -> str:
    """"SIGINT" or "SIGTERM" for an interrupt (a bare KeyboardInterrupt is Ctrl-C's SIGINT)."""
    return {2: "SIGINT", 15: "SIGTERM"}.get(getattr(err, "signum", 2), f"signal {getattr(err, 'signum', 2)}")
