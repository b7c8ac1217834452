"""gailjax's own errors: bad input or a failed check, said in gailjax's words.

Every check at a public boundary raises :class:`GailjaxError` (a ``ValueError``) or one of its
subclasses, whose message names the argument or file and what to do. The command line prints
exactly these as one line (``gailjax COMMAND: error: ...``, exit code 2); anything else is a
bug in gailjax and keeps its traceback.
"""

from __future__ import annotations


class GailjaxError(ValueError):
    """Bad input or a failed check at a public boundary."""


class GailjaxTypeError(GailjaxError, TypeError):
    """An argument of the wrong kind (a function where a Policy was expected, ...)."""


class GailjaxFileNotFoundError(GailjaxError, FileNotFoundError):
    """A file or folder the command needs is not there."""


class GailjaxSettingError(GailjaxError):
    """A config setting with a bad value: ``name`` is the setting, ``reason`` what is wrong
    (the CLI names the flag instead of the field)."""

    def __init__(self, name: str, message: str):
        super().__init__(message)
        self.name = name
        prefix = f"{name}: "
        self.reason = message[len(prefix) :] if message.startswith(prefix) else message
