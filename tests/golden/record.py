"""Record the missions whose results the redesign (issue #11) must not change.

Run from the repository root: ``python tests/golden/record.py``. It flies, through the CLI's
library entry points, the grid plant on ``paper.toml`` in every mode for seeds 0-2,
``sitl_calm.toml`` and ``sitl_wind.toml`` on the physics plant for seeds 0-1, and the CI
sweep, and writes ``tests/data/golden.json.gz``. ``tests/test_golden.py`` flies them again
and compares every number to 1e-9 relative. Re-record only in a commit that says which
result moved on purpose, and why.
"""

from __future__ import annotations

import gzip
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from golden.cases import CASES, SWEEP, fly, sweep_tables  # noqa: E402

OUT = ROOT / "tests" / "data" / "golden.json.gz"


def main() -> None:
    data: dict = {"missions": {}, "sweep": None}
    for case in CASES:
        print("flying", case.key, flush=True)
        data["missions"][case.key] = fly(case)
    with tempfile.TemporaryDirectory() as tmp:
        print("sweeping", SWEEP, flush=True)
        data["sweep"] = sweep_tables(Path(tmp) / "sweep")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(OUT, "wt", encoding="utf-8") as f:
        json.dump(data, f, sort_keys=True)
    print("wrote", OUT, OUT.stat().st_size, "bytes")


if __name__ == "__main__":
    main()
