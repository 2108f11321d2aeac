"""Atomic, never-overwriting result writers (JSON, CSV, PNG)."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from chaoswarm.core.errors import ChaoswarmError


class ResultExistsError(ChaoswarmError, FileExistsError):
    """A finished result is already there and overwriting was not asked for."""


def atomic_write(path: Path, write: Callable[[Path], None], *, overwrite: bool = False) -> Path:
    """Write ``path`` through ``write(tmp_path)`` then rename, so readers never see half a file.

    Raises :class:`ResultExistsError` if ``path`` exists and ``overwrite`` is false.
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise ResultExistsError(f"{path} exists; refusing to overwrite a finished result")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: Path, text: str, *, overwrite: bool = False) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"), overwrite=overwrite)


def write_json_atomic(path: Path, obj: Any, *, overwrite: bool = False) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    return write_text_atomic(
        path, json.dumps(obj, indent=2, allow_nan=False) + "\n", overwrite=overwrite
    )


def save_figure_atomic(path: Path, fig: Any, *, overwrite: bool = False, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically."""
    return atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=dpi), overwrite=overwrite)
