"""core.files.toml_value / toml_key: the one TOML writer (rules files, generated maps)."""

from __future__ import annotations

import math
import tomllib

import pytest

from chaoswarm.core.files import toml_key, toml_value


def test_what_it_writes_tomllib_reads_back_equal() -> None:
    doc = {
        "flag": True,
        "n": -3,
        "x": 0.1,
        "tiny": 5e-324,
        "s": 'a "quoted" ψ',
        "table": {"k": [1, 2.5], "ψ_max": "x"},
        "mixed": [1.0, "two", False],
    }
    text = "\n".join(f"{toml_key(k)} = {toml_value(v)}" for k, v in doc.items())
    assert tomllib.loads(text) == doc


def test_hand_written_forms() -> None:
    assert toml_value(False) == "false"
    assert toml_value(7) == "7"
    assert toml_value(0.1) == "0.1"  # the shortest repr, not 0.1000000000000000055...
    assert toml_value({"a": 1, "b c": (2,)}) == '{ a = 1, "b c" = [2] }'
    assert toml_key("t_r-cap") == "t_r-cap"  # bare where TOML allows it
    assert toml_key("ψ") == '"ψ"'


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_non_finite_numbers_are_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="cannot write"):
        toml_value(bad)


def test_a_value_toml_has_no_form_for_is_refused() -> None:
    with pytest.raises(TypeError, match="NoneType"):
        toml_value(None)
