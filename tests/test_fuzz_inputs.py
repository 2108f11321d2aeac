"""Fuzzing the scenario schema: a bad value is one clean ScenarioError, never a crash.

Every key (table, array, array element and leaf) of every bundled scenario is replaced by
wrong types, NaN, ±inf, 0, negative values, 1e308 and the int64 extremes. Each mutant
must either load and prepare (a valid scenario) or raise :class:`ScenarioError` naming
a key; any other exception, or a numpy RuntimeWarning, fails the test. A sample of the
rejected mutants goes through the real CLI in a subprocess under a 4 GiB address-space
limit: exit 2, one stderr line, no traceback, nothing written, promptly.

The everyday budget is small (a few seconds); ``CHAOSWARM_FUZZ_EXAMPLES=2000 python -m
pytest tests/test_fuzz_inputs.py`` explores more: every key with every fixed bad value,
2000 random mutants, and a CLI sample of a tenth of that.
"""

from __future__ import annotations

import copy
import json
import math
import os
import resource
import subprocess
import sys
import time
import tomllib
import warnings
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from chaoswarm.core.errors import ScenarioError
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.scenario import scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]
FULL = "CHAOSWARM_FUZZ_EXAMPLES" in os.environ
EXAMPLES = int(os.environ.get("CHAOSWARM_FUZZ_EXAMPLES", "25"))
CLI_EXAMPLES = max(2, EXAMPLES // 10)
CLI_TIMEOUT_S = 20.0
CLI_MEMORY_BYTES = 4 << 30

BAD: tuple[Any, ...] = (
    "x",
    True,
    [],
    {},
    math.nan,
    math.inf,
    -math.inf,
    0,
    0.0,
    -1,
    -1.0,
    1e308,
    -1e308,
    2**63 - 1,
    -(2**63),
)


def _bundled() -> dict[str, dict[str, Any]]:
    out = {}
    for p in sorted([*ROOT.glob("scenarios/*.toml"), *ROOT.glob("scenarios/ci/*.toml")]):
        raw = tomllib.loads(p.read_text())
        if "base" not in raw:  # sweeps name a base scenario; they are not scenarios
            out[p.relative_to(ROOT).as_posix()] = raw
    return out


SCENARIOS = _bundled()


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path below ``node``: tables, arrays, their elements and leaves."""
    out: list[tuple[Any, ...]] = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


CASES = [(f, path) for f, raw in SCENARIOS.items() for path in _paths(raw)]


def _mutate(raw: dict[str, Any], path: tuple[Any, ...], value: Any) -> dict[str, Any]:
    out = copy.deepcopy(raw)
    node = out
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return out


def _outcome(raw: dict[str, Any]) -> ScenarioError | None:
    """None for a valid scenario, the ScenarioError otherwise; anything else propagates."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy warnings must not leak
        try:
            prepare(scenario_from_dict(raw, source="fuzz.toml"))
        except ScenarioError as e:
            msg = str(e)  # the file is named by validation; the CLI adds it to prepare's
            assert "\n" not in msg and " = " in msg and ": expected " in msg, msg
            return e
    return None


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _toml(raw: dict[str, Any]) -> str:
    """A TOML document of ``raw``, every top-level key on one line (inline tables)."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in raw.items())


def test_toml_writer_round_trips() -> None:
    for raw in SCENARIOS.values():
        assert tomllib.loads(_toml(raw)) == raw
    odd = {"a": [math.inf, -math.inf, 1e308, -(2**63)], "b": {"c": [], "d": {}}}
    assert tomllib.loads(_toml(odd)) == odd


def test_every_key_is_mutated() -> None:
    """The case list reaches every table and leaf of every bundled scenario."""
    assert len(SCENARIOS) >= 15
    keys = {p for _, p in CASES}
    for want in [
        ("territory", "outer", 0, 0),
        ("mission", "tick_s"),
        ("fleet", 0, "battery_wh"),
        ("wind", "speed_mps"),
        ("gnss", "preset"),
        ("faults", 0, "at_s"),
        ("link", "latency_s"),
    ]:
        assert want in keys, want


@settings(max_examples=EXAMPLES, suppress_health_check=[HealthCheck.too_slow])
@given(
    case=st.sampled_from(CASES),
    value=st.sampled_from(BAD) | st.floats() | st.integers(-(2**70), 2**70) | st.text(max_size=3),
    second=st.none() | st.tuples(st.sampled_from(range(10_000)), st.sampled_from(BAD)),
)
def test_mutant_is_valid_or_one_clean_error(
    case: tuple[str, tuple[Any, ...]], value: Any, second: tuple[int, Any] | None
) -> None:
    file, path = case
    raw = _mutate(SCENARIOS[file], path, value)
    if second is not None:  # a second mutation elsewhere in the same file, when it still exists
        paths = _paths(raw)
        if paths:
            p2 = paths[second[0] % len(paths)]
            raw = _mutate(raw, p2, second[1])
    _outcome(raw)


@pytest.mark.parametrize("file", sorted(SCENARIOS))
def test_every_key_with_bad_values(file: str) -> None:
    """Every key x bad values, validation and preparation, in process.

    Everyday: two of the fixed bad values per key, rotating along the keys (every value
    meets many keys); with CHAOSWARM_FUZZ_EXAMPLES set, every key meets every value.
    """
    raw = SCENARIOS[file]
    rejected = 0
    for i, path in enumerate(_paths(raw)):
        values = BAD if FULL else (BAD[i % len(BAD)], BAD[(i + 7) % len(BAD)])
        for value in values:
            if _outcome(_mutate(raw, path, value)) is not None:
                rejected += 1
    assert rejected > 0


def _limit_memory() -> None:  # runs in the child, before exec
    resource.setrlimit(resource.RLIMIT_AS, (CLI_MEMORY_BYTES, CLI_MEMORY_BYTES))


@settings(max_examples=CLI_EXAMPLES, suppress_health_check=[HealthCheck.too_slow])
@given(case=st.sampled_from(CASES), value=st.sampled_from(BAD))
def test_rejected_mutant_through_the_cli(
    case: tuple[str, tuple[Any, ...]], value: Any, tmp_path_factory: pytest.TempPathFactory
) -> None:
    file, path = case
    raw = _mutate(SCENARIOS[file], path, value)
    assume(_outcome(raw) is not None)  # a valid mutant would fly a whole mission
    tmp = tmp_path_factory.mktemp("cli")
    scen = tmp / "mutant.toml"
    scen.write_text(_toml(raw))
    out = tmp / "out"
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "chaoswarm", "run", str(scen), "--out", str(out), "--no-plots"],
        capture_output=True,
        text=True,
        timeout=CLI_TIMEOUT_S * 3,
        preexec_fn=_limit_memory,
        cwd=tmp,
    )
    elapsed = time.monotonic() - t0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (path, value, proc.stderr)
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert str(scen) in lines[0]
    assert not out.exists() or not any(out.iterdir())
    assert not (tmp / "runs").exists()
    assert elapsed < CLI_TIMEOUT_S, elapsed
