"""User-facing errors: one line saying what is wrong, where, and what is allowed.

The CLI prints ``str(err)`` on stderr and exits with code 2, no traceback.
"""


class UserError(Exception):
    """Bad input from a user (file, option or value). Exit code 2."""


class ConfigError(UserError):
    """A configuration, gain or scenario file is malformed or out of range."""


class InputError(UserError):
    """An input file (image, log, recording) is missing, unreadable or malformed."""
