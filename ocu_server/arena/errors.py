"""The single error type of the arena layer.

Every failure while reading an arena (missing file, malformed YAML, bad image, schema violation,
impossible geometry) becomes an :class:`ArenaError` whose ``str()`` is exactly one line
``<file>: <field>: <reason>`` so a CLI can print it and exit with status 2.
"""

from __future__ import annotations

from pathlib import Path


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class ArenaError(Exception):
    """An arena could not be loaded: which ``file``, which ``field`` (e.g. ``regions[2].rect``),
    and why (``reason``)."""

    def __init__(self, file: str | Path, field: str, reason: str) -> None:
        self.file = str(file)
        self.field = _one_line(field) or "-"
        self.reason = _one_line(reason)
        super().__init__(self.file, self.field, self.reason)

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: {self.reason}"

    def __repr__(self) -> str:
        return f"ArenaError({self.file!r}, {self.field!r}, {self.reason!r})"
