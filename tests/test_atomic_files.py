"""Result files are written whole or not at all, and a finished one is never overwritten."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from chaoswarm.core.files import ResultExistsError, atomic_write, write_json_atomic


def test_a_failed_write_leaves_neither_file_nor_temporary(tmp_path: Path) -> None:
    target = tmp_path / "result.json"

    def half_then_crash(p: Path) -> None:
        p.write_text('{"coverage": 0.')  # half a document, then the process "dies"
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, half_then_crash)
    assert list(tmp_path.iterdir()) == []


def test_existing_result_is_kept_unless_overwrite(tmp_path: Path) -> None:
    target = tmp_path / "result.json"
    write_json_atomic(target, {"a": 1})
    with pytest.raises(ResultExistsError):
        write_json_atomic(target, {"a": 2})
    assert json.loads(target.read_text()) == {"a": 1}
    write_json_atomic(target, {"a": 3}, overwrite=True)
    assert json.loads(target.read_text()) == {"a": 3}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_nan_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        write_json_atomic(tmp_path / "r.json", {"x": float("nan")})
    assert list(tmp_path.iterdir()) == []
