"""Where a command writes: the checks made on ``--out`` before any work.

A result folder holds one kind of result. ``run`` writes ``result.json`` and
``flight-test`` ``flight_test.json``; experiment, compare, sweep and optimize-recipe own a
result store (``manifest.json``, whose ``meta.kind`` names the command). The kinds share
file names (``coverage_vs_time.png``), so a folder of one kind is never reused for
another, even with ``--force``: ``--force`` replaces a result of the same kind.
"""

from __future__ import annotations

import json
from pathlib import Path

from chaoswarm.core.files import OutputDirError, check_writable_dir, safe_name

#: The file that marks a result of a command, for folders without a result store
#: (``trials.csv`` alone: the per-plant folders ``grid/`` and ``physics/`` of compare).
MARKERS = {
    "run": "result.json",
    "flight-test": "flight_test.json",
    "power-curve": "power_curve.json",
    "experiment": "trials.csv",
    "maps": "maps.csv",
    "tune-rules": "tune.json",
}
#: Where a command writes when no ``--out`` is given.
DEFAULT_PARENT = Path("runs")


def folder_kind(out: Path) -> str | None:
    """The kind of result ``out`` holds (a command name), or None for an empty/new folder."""
    manifest = out / "manifest.json"
    if manifest.is_file():
        try:
            kind = json.loads(manifest.read_text(encoding="utf-8"))["meta"]["kind"]
        except (OSError, ValueError, KeyError, TypeError):
            kind = None
        return str(kind) if kind else "result store"
    for kind, marker in MARKERS.items():
        if (out / marker).exists():
            return kind
    return None


def check_out(out: Path, kind: str) -> Path:
    """Refuse an ``--out`` that cannot be written or holds another kind of result.

    Raises
    ------
    OutputDirError
        ``out`` is a file, goes through a file, is not writable, or holds a result of
        another command.
    """
    out = Path(out)
    check_writable_dir(out)
    found = folder_kind(out) if out.is_dir() else None
    if found is not None and found != kind:
        raise OutputDirError(
            f"{out} holds a result of chaoswarm {found}; chaoswarm {kind} needs its own folder "
            "(use another --out)"
        )
    return out


def check_default_parent() -> None:
    """The default parent ``runs/`` (in the current folder) must be writable."""
    check_writable_dir(DEFAULT_PARENT)


def default_out(name: str) -> Path:
    """A fresh folder ``runs/<safe name>``, ``-2``, ``-3``, … (a default never overwrites)."""
    base = DEFAULT_PARENT / safe_name(name)
    if not base.exists():
        return base
    k = 2
    while Path(f"{base}-{k}").exists():
        k += 1
    return Path(f"{base}-{k}")


def refuse_finished(out: Path, marker: str, force: bool) -> None:
    """A finished result (``out/marker``) is never overwritten without ``--force``."""
    if (out / marker).exists() and not force:
        raise OutputDirError(
            f"{out / marker} exists: a finished result is never overwritten (use another --out or --force)"
        )
