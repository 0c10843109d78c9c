"""One exception tree for the project; each error says what to do about it."""

from __future__ import annotations


class TeleopError(Exception):
    """Root of every error raised on purpose by passive-teleop."""


class ConfigError(TeleopError, ValueError):
    """A configuration file or value is invalid (names the file, key, value and allowed range)."""


class MapFormatError(TeleopError, ValueError):
    """A world map file is malformed (names the file, line and reason)."""


class ProtocolError(TeleopError, ValueError):
    """A wire message failed validation; ``reason`` is a short stable tag used for counting."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
