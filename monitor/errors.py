"""The error family of the package: a user mistake is a `GearwatchError`, never a traceback."""

from __future__ import annotations


class GearwatchError(Exception):
    """Base of every error the command line reports as a one-line message."""


class ConfigError(GearwatchError, ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    Parameters
    ----------
    message : str
        What was expected.
    file : str, optional
        The file it came from.
    key : str, optional
        Dotted key inside the file (``"channels.vs.fs"``).
    """

    def __init__(self, message: str, file: str | None = None, key: str | None = None):
        self.message, self.file, self.key = message, file, key
        super().__init__(str(self))

    def __str__(self) -> str:
        where = ": ".join(str(p) for p in (self.file, self.key and f"key '{self.key}'") if p)
        return f"{where}: {self.message}" if where else self.message
