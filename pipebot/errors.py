"""Error hierarchy. User errors are PipebotError; anything else is a bug and shows a traceback."""

from __future__ import annotations

from dataclasses import dataclass


class PipebotError(Exception):
    """Base class of every error caused by user input or a failed run (no traceback shown)."""

    exit_code = 2


@dataclass(frozen=True)
class Issue:
    """One located problem in a mission file.

    ``path`` is the dotted path into the document (``route[2].angle_deg``); ``line`` and
    ``column`` are 1-based and refer to the value (or the key, for unknown keys), 0 when unknown.
    """

    path: str
    message: str
    line: int = 0
    column: int = 0
    file: str = ""
    severity: str = "error"

    def format(self) -> str:
        where = self.file or "<mission>"
        if self.line:
            where += f":{self.line}:{self.column}"
        head = f"{self.path}: " if self.path else ""
        return f"{where}: {self.severity}: {head}{self.message}"


class MissionError(PipebotError):
    """A mission file that cannot be used: every problem found, each located."""

    def __init__(self, issues: list[Issue]):
        self.issues = sorted(issues, key=lambda i: (i.line, i.column, i.path, i.message))
        super().__init__(self.render())

    def render(self) -> str:
        lines = [i.format() for i in self.issues]
        n = len(self.issues)
        lines.append(f"{n} error{'s' if n != 1 else ''}")
        return "\n".join(lines)


class PlanningError(PipebotError):
    """A route that cannot be planned or travelled; carries located issues where known."""

    def __init__(self, message: str, issues: list[Issue] | None = None):
        self.issues = issues or []
        super().__init__(message)


class SimulationError(PipebotError):
    """A simulation that cannot proceed (e.g. a non-finite state)."""

    exit_code = 1
