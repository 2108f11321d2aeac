"""Atomic, never-overwriting result writers (JSON, CSV, PNG) and output-folder checks."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import stat
import tempfile
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from chaoswarm.core import limits as L
from chaoswarm.core.errors import ChaoswarmError, ScenarioError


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


class OutputDirError(ChaoswarmError):
    """An output folder cannot be created or written."""


def csv_text(rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> str:
    """``rows`` as CSV text with a header of ``cols`` (``\\n`` line ends).

    A missing or None cell is empty, a float is written by ``repr`` (round-trips exactly),
    other values by ``str``; keys of a row not in ``cols`` are left out.
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(k)) for k in cols])
    return buf.getvalue()


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    return repr(v) if isinstance(v, float) else v


def write_csv_atomic(
    path: Path, rows: Sequence[Mapping[str, Any]], cols: Sequence[str], *, overwrite: bool = False
) -> Path:
    """Write ``rows`` as CSV (see :func:`csv_text`) to ``path`` atomically."""
    return write_text_atomic(path, csv_text(rows, cols), overwrite=overwrite)


def check_writable_dir(path: Path) -> None:
    """Raise :class:`OutputDirError` unless ``path`` is, or can be created as, a writable folder.

    Nothing is left behind: the first existing ancestor is probed by creating and removing
    a temporary folder in it, which also catches read-only file systems and ``/proc``.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"{path} exists and is not a folder; use another --out")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    probe = probe if str(probe) else Path(".")
    if not probe.is_dir():
        raise OutputDirError(
            f"{path} goes through {probe}, which is not a folder; use another --out"
        )
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".chaoswarm-probe-", dir=probe))
    except OSError as e:
        raise OutputDirError(
            f"cannot write {path}: {probe} is not writable ({e.strerror or e}); use another --out"
        ) from None


def safe_name(text: str, fallback: str = "run") -> str:
    """``text`` as one safe folder name: letters, digits, ``.``, ``_``, ``-``; no leading dot.

    ``"/abs/escaped"`` gives ``"abs_escaped"``, ``"../../up"`` gives ``"up"``, a newline an
    underscore, so a default output folder always stays inside its parent.
    """
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._-")
    s = re.sub(r"\.{2,}", ".", s)
    return s[:120] or fallback


def read_toml(path: str | Path, what: str = "TOML file") -> dict[str, Any]:
    """Read a TOML file; raise ScenarioError on a missing, unreadable or malformed file.

    Only a regular file of at most :data:`~chaoswarm.core.limits.MAX_FILE_BYTES` is
    opened: a directory, a FIFO or a device (``/dev/zero``) is refused from its
    ``stat`` before any read, so it can neither block nor fill the memory.
    """
    p = Path(path)
    f = str(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ScenarioError("file", f, f"an existing {what}", file=f) from None
    except OSError as e:
        raise ScenarioError("file", f, f"a readable file ({e.strerror})", file=f) from None
    if stat.S_ISDIR(st.st_mode):
        raise ScenarioError("file", f, "a TOML file, not a directory", file=f)
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError("file", f, "a regular TOML file (not a device, FIFO or socket)", file=f)
    limit = L.MAX_FILE_BYTES
    if st.st_size > limit:
        raise ScenarioError(
            "file",
            f,
            f"a file of at most {L.format_bytes(limit)} (it has {st.st_size} bytes)",
            file=f,
        )
    try:
        with p.open("rb") as fh:
            data = fh.read(limit + 1)  # the file may have grown since stat
        if len(data) > limit:
            raise ScenarioError("file", f, f"a file of at most {L.format_bytes(limit)}", file=f)
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError("file", f, "a UTF-8 text file", file=f) from None
    except OSError as e:
        raise ScenarioError("file", f, f"a readable file ({e.strerror})", file=f) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("toml", str(e).splitlines()[0], "valid TOML syntax", file=f) from None
    except RecursionError:  # tomllib parses nested arrays recursively
        raise ScenarioError(
            "toml", "deeply nested arrays", f"at most {L.MAX_NESTING} levels of nesting", file=f
        ) from None


# ------------------------------------------------------------------ writing TOML


def toml_key(k: str) -> str:
    """``k`` as a TOML key: bare when it may be, else a quoted basic string."""
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_string(k)


def toml_string(s: str) -> str:
    """``s`` as a TOML basic string (a JSON string is one)."""
    return json.dumps(s, ensure_ascii=False)


def toml_value(v: Any) -> str:
    """``v`` (bool, int, finite float, str, mapping, list or tuple of these) as a TOML value;
    floats as their shortest repr, so :func:`read_toml` reads back the same number."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")
