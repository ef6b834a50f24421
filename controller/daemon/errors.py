"""The daemon's start-up error (the lifecycle raises it, the commands and ``ebplan serve`` catch it)."""

from __future__ import annotations


class DaemonError(RuntimeError):
    """The daemon cannot start (the message says why; :attr:`exit_code` the kind)."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code
