"""The project's error vocabulary.

Every error a user can fix (bad config, schema mismatch, a channel already written by a live process, ...)
derives from ``BalluError``. The CLI prints such errors as one line and exits with status 2; anything else is
a bug and keeps its traceback.
"""

from __future__ import annotations


class BalluError(Exception):
    """An error the user can fix."""


class ConfigError(BalluError):
    """A configuration file is malformed: names the file, line and key."""

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 key: str | None = None) -> None:
        self.path, self.line, self.key, self.reason = path, line, key, message
        where = path or "<config>"
        if line is not None:
            where += f":{line}"
        super().__init__(f"{where}: {f'{key}: ' if key else ''}{message}")
