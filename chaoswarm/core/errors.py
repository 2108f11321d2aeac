"""Errors raised by library code; only the CLI turns them into messages and exit codes."""

from __future__ import annotations

from typing import Any


class ChaoswarmError(Exception):
    """Base class of every error chaoswarm raises on purpose."""


class ScenarioError(ChaoswarmError, ValueError):
    """A scenario (or any user input) is invalid.

    The message is one line naming the file, the key, the bad value and what is allowed,
    so the CLI can print it as is.

    Parameters
    ----------
    key
        Dotted path of the offending key, e.g. ``"territory.cell_size_m"``.
    value
        The value that was rejected.
    allowed
        Human-readable statement of what is allowed, e.g. ``"a number > 0"``.
    file
        The scenario file, when known.
    """

    def __init__(self, key: str, value: Any, allowed: str, file: str | None = None) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        self.file = file
        super().__init__(self._format())

    def _format(self) -> str:
        where = f"{self.file}: " if self.file else ""
        shown = repr(self.value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        return f"{where}{self.key} = {shown}: expected {self.allowed}"

    def with_file(self, file: str) -> ScenarioError:
        """Return the same error, now naming ``file``."""
        return ScenarioError(self.key, self.value, self.allowed, file=file)

    def __reduce__(self):  # picklable across process pools and Dask workers
        return (ScenarioError, (self.key, self.value, self.allowed, self.file))


class SimulationFailure(ChaoswarmError, RuntimeError):
    """A simulation diverged or produced NaN; carries the reason instead of hanging."""
