"""The one exception type the CLI turns into a sentence and an exit code."""
from __future__ import annotations


class HostError(Exception):
    """A problem the user can fix: str() is one sentence naming the file,
    line, field or port; ``code`` is the process exit status."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code
