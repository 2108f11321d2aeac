"""Recorded missions must not move (issue #11): every number equal to 1e-9 relative.

The recorded values are in ``tests/data/golden.json.gz`` (``tests/golden/record.py``). A change
that moves a result on purpose re-records them in a commit that says why.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest
from golden.cases import CASES, compare, fly, sweep_tables

DATA = Path(__file__).parent / "data" / "golden.json.gz"


@pytest.fixture(scope="module")
def recorded() -> dict:
    with gzip.open(DATA, "rt", encoding="utf-8") as f:
        return json.load(f)


def _marks(case):
    return [pytest.mark.physics] if case.plant == "physics" else []


@pytest.mark.parametrize("case", [pytest.param(c, id=c.key, marks=_marks(c)) for c in CASES])
def test_mission_matches_recording(case, recorded):
    diffs = compare(recorded["missions"][case.key], fly(case))
    assert not diffs, "\n".join(diffs[:20])


def test_ci_sweep_matches_recording(recorded, tmp_path):
    diffs = compare(recorded["sweep"], sweep_tables(tmp_path / "sweep"))
    assert not diffs, "\n".join(diffs[:20])


def test_comparison_sees_a_moved_number(recorded):
    case = CASES[0]
    moved = json.loads(json.dumps(recorded["missions"][case.key]))
    moved["coverage"] *= 1 + 1e-8
    assert compare(recorded["missions"][case.key], moved) == [
        f"coverage.: {recorded['missions'][case.key]['coverage']!r} != {moved['coverage']!r}"
    ]


def test_comparison_allows_added_keys_only(recorded):
    case = CASES[0]
    rec = recorded["missions"][case.key]
    grown = {**json.loads(json.dumps(rec)), "a_new_metric": 1.0}
    assert compare(rec, grown) == []
    shrunk = {k: v for k, v in rec.items() if k != "coverage"}
    assert compare(rec, shrunk) == ["coverage: only in recorded"]
