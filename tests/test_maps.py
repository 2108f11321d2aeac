"""chaoswarm maps: valid, deterministic territories on both sides of every static threshold."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from chaoswarm.algorithm.rules import default_rules
from chaoswarm.app.cli import main
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.maps import (
    MARGIN,
    PAPER_BASE,
    THRESHOLDS,
    generate_maps,
    holds,
    map_scenario_dict,
    to_toml,
)
from chaoswarm.mission.scenario import load_scenario, scenario_from_dict


@pytest.fixture(scope="module")
def twelve():
    return generate_maps(PAPER_BASE, 12, 3)


def test_thresholds_are_the_default_rules():
    by_number = {r.number: r.condition for r in default_rules().rules}
    for metric, (n, op, thr) in THRESHOLDS.items():
        assert (by_number[n].metric, by_number[n].op.value, by_number[n].threshold) == (
            metric,
            op,
            thr,
        )


def test_maps_are_valid_and_span_both_sides_of_each_threshold(twelve):
    for metric, (_, _, thr) in THRESHOLDS.items():
        values = [getattr(m.profile, metric) for m, _ in twelve]
        sides = {holds(metric, v) for v in values}
        assert sides == {True, False}, (metric, values)
        assert all(abs(v - thr) >= MARGIN for v in values)
    for m, doc in twelve:
        sc = scenario_from_dict(doc)
        setup = prepare(sc, sc.seed)
        assert setup.territory.polygon.is_valid
        assert len(setup.territory.obstacles.radius_m) == len(m.obstacles)
        # The written profile is the analyser's on the map as loaded.
        from chaoswarm.algorithm.analyser import static_profile

        assert static_profile(setup.territory) == m.profile


def test_the_first_two_maps_are_opposite_on_every_threshold(twelve):
    a, b = twelve[0][0].profile, twelve[1][0].profile
    for metric in THRESHOLDS:
        assert holds(metric, getattr(a, metric)) != holds(metric, getattr(b, metric))


def test_toml_round_trips(twelve):
    for _, doc in twelve[:4]:
        assert tomllib.loads(to_toml(doc)) == doc


def test_base_fleet_and_mission_are_kept_and_start_dropped(twelve):
    base = {**PAPER_BASE, "mission": {**PAPER_BASE["mission"], "start_m": [10.0, 10.0]}}
    doc = map_scenario_dict(base, twelve[0][0])
    assert doc["fleet"] == PAPER_BASE["fleet"]
    assert "start_m" not in doc["mission"] and doc["mission"]["duration_s"] == 60.0


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_same_seed_same_bytes_and_map_i_independent_of_count(tmp_path, capsys):
    assert main(["maps", "--count", "3", "--seed", "7", "--out", str(tmp_path / "a")]) == 0
    assert main(["maps", "--count", "3", "--seed", "7", "--out", str(tmp_path / "b")]) == 0
    base = str(Path(__file__).parents[1] / "scenarios" / "paper.toml")
    assert (
        main(["maps", "--count", "2", "--seed", "7", "--out", str(tmp_path / "c"), "--base", base])
        == 0
    )
    a, b, c = (_files(tmp_path / k) for k in "abc")
    assert a == b
    assert len(a) == 4  # three maps and maps.csv
    for name, text in c.items():
        if name != "maps.csv":
            assert a[name] == text
    assert main(["maps", "--count", "3", "--seed", "8", "--out", str(tmp_path / "d")]) == 0
    assert _files(tmp_path / "d") != a
    # Each file is a scenario the CLI loads.
    for name in a:
        if name.endswith(".toml"):
            load_scenario(tmp_path / "a" / name)


@pytest.mark.parametrize(
    "argv",
    [
        ["--count", "0"],
        ["--count", "2", "--seed", "-1"],
        ["--count", "2", "--base", "no/such/file.toml"],
    ],
)
def test_bad_input_exits_2_one_line_nothing_written(tmp_path, capsys, argv):
    out = tmp_path / "out"
    assert main(["maps", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("chaoswarm:")
    assert not out.exists()


def test_finished_maps_are_not_overwritten(tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["maps", "--count", "1", "--out", str(out)]) == 0
    before = _files(out)
    assert main(["maps", "--count", "2", "--out", str(out)]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert _files(out) == before
