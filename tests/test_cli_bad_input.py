"""Every class of bad input exits 2 with one line naming the key, and writes nothing."""

from __future__ import annotations

from pathlib import Path

import pytest

from chaoswarm.app.cli import main

BASE = """
name = "t"
seed = 0
[territory]
outer = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]
cell_size_m = 10.0
obstacles = [ {{ center_m = [50.0, 50.0], radius_m = 10.0 }} ]
[mission]
duration_s = 2.0
mode = "adaptive"
[[fleet]]
model = "matrice300"
count = {count}
cruise_speed_mps = {speed}
scan_width_m = 40.0
battery_wh = 593.0
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _ok(**kw) -> str:
    return BASE.format(count=kw.get("count", 2), speed=kw.get("speed", 12.0))


CASES = {
    "toml_syntax": (lambda: "name = \n[territory", "toml"),
    "unknown_key": (lambda: _ok().replace("[mission]", "[mission]\nbogus = 1"), "mission.bogus"),
    "unknown_top": (lambda: "colour = 'red'\n" + _ok(), "colour"),
    "wrong_type": (
        lambda: _ok().replace("duration_s = 2.0", 'duration_s = "long"'),
        "mission.duration_s",
    ),
    "nan": (lambda: _ok().replace("duration_s = 2.0", "duration_s = nan"), "mission.duration_s"),
    "negative": (lambda: _ok(speed=-3.0), "fleet[0].cruise_speed_mps"),
    "self_intersecting": (
        lambda: _ok().replace(
            "outer = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]",
            "outer = [[0.0, 0.0], [200.0, 100.0], [200.0, 0.0], [0.0, 100.0]]",
        ),
        "territory.outer",
    ),
    "degenerate": (
        lambda: _ok().replace(
            "outer = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]",
            "outer = [[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]]",
        ),
        "territory.outer",
    ),
    "obstacle_outside": (
        lambda: _ok().replace("[50.0, 50.0]", "[500.0, 50.0]"),
        "territory.obstacles[0]",
    ),
    "zero_drones": (lambda: _ok(count=0), "fleet[0].count"),
    "no_fleet": (lambda: _ok().split("[[fleet]]")[0], "fleet"),
    "unknown_airframe": (lambda: _ok().replace('"matrice300"', '"hindenburg"'), "fleet[0].model"),
    "unknown_mode": (lambda: _ok().replace('mode = "adaptive"', 'mode = "panic"'), "mission.mode"),
    "cell_too_large": (
        lambda: _ok().replace("cell_size_m = 10.0", "cell_size_m = 500.0"),
        "territory.cell_size_m",
    ),
    "bad_param": (lambda: _ok() + "\n[params]\npsi_max = 90.0\n", "params.psi_max"),
    # issue #10: values beyond any physical bound, named by their own key
    "tick_not_dividing": (
        lambda: _ok().replace("duration_s = 2.0", "duration_s = 2.0\ntick_s = 0.7"),
        "mission.tick_s",
    ),
    "physics_tick": (
        lambda: _ok().replace(
            "duration_s = 2.0", 'duration_s = 2.0\ntick_s = 0.001\nplant = "physics"'
        ),
        "mission.tick_s",
    ),
    "altitude_1e308": (lambda: _ok() + "[physics]\naltitude_m = 1e308\n", "physics.altitude_m"),
    "gnss_lag_1e308": (lambda: _ok() + "[gnss]\nlag_s = 1e308\n", "gnss.lag_s"),
    "gnss_rate_1e308": (lambda: _ok() + "[gnss]\nrate_hz = 1e308\n", "gnss.rate_hz"),
    "gnss_sigma_1e308": (lambda: _ok() + "[gnss]\nsigma_m = 1e308\n", "gnss.sigma_m ="),
    "wind_1e308": (lambda: _ok() + "[wind]\nspeed_mps = 1e308\n", "wind.speed_mps"),
    "latency_1e308": (lambda: _ok() + "[link]\nlatency_s = 1e308\n", "link.latency_s"),
    "battery_1e308": (
        lambda: _ok().replace("battery_wh = 593.0", "battery_wh = 1e308"),
        "fleet[0].battery_wh",
    ),
    "max_speed_1e308": (lambda: _ok() + "max_speed_mps = 1e308\n", "fleet[0].max_speed_mps"),
    "speed_1e308": (lambda: _ok(speed=1e308), "fleet[0].cruise_speed_mps"),
    "count_int64": (lambda: _ok(count=2**63 - 1), "fleet[0].count"),
    "count_beyond_int64": (lambda: _ok(count=10**30), "fleet[0].count"),
    "coordinate_1e308": (lambda: _ok().replace("[200.0, 0.0]", "[1e308, 0.0]"), "territory.outer"),
    "obstacle_covers_all": (
        lambda: _ok().replace("radius_m = 10.0", "radius_m = 5000.0"),
        "territory.obstacles[0].radius_m",
    ),
    "hole_outside": (
        lambda: _ok().replace(
            "cell_size_m = 10.0",
            "cell_size_m = 10.0\nholes = [[[500.0, 500.0], [510.0, 500.0], [510.0, 510.0]]]",
        ),
        "territory.holes[0]",
    ),
    "bowtie_hole": (
        lambda: _ok().replace(
            "cell_size_m = 10.0",
            "cell_size_m = 10.0\nholes = [[[100.0, 20.0], [140.0, 60.0], [140.0, 20.0], [100.0, 60.0]]]",
        ),
        "territory.holes[0]",
    ),
    "blackout_after_end": (
        lambda: _ok() + '[[faults]]\nkind = "link_blackout"\nfrom_s = 100.0\nto_s = 200.0\n',
        "faults[0].from_s",
    ),
    "loss_after_end": (
        lambda: _ok() + '[[faults]]\nkind = "drone_loss"\ndrone = 0\nat_s = 5.0\n',
        "faults[0].at_s",
    ),
    "grid_too_large": (
        lambda: _ok().replace("cell_size_m = 10.0", "cell_size_m = 0.01"),
        "territory.cell_size_m",
    ),
    "memory_too_large": (
        lambda: (
            _ok()
            .replace("cell_size_m = 10.0", "cell_size_m = 0.05")
            .replace("scan_width_m = 40.0", "scan_width_m = 1000.0")
        ),
        "fleet[0].scan_width_m",
    ),
    "nested_too_deep": (
        lambda: _ok().replace("[mission]", "[mission]\nstart_m = [[[[[[[[1.0]]]]]]]]"),
        "mission.start_m",
    ),
    "nested_beyond_recursion": (
        lambda: "x = " + "[" * 20_000 + "]" * 20_000 + "\n" + _ok(),
        "toml",
    ),
    "name_too_long": (lambda: _ok().replace('name = "t"', 'name = "' + "x" * 101 + '"'), "name"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_exits_2_with_one_line(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    make, key = CASES[case]
    path = _write(tmp_path, make())
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out), "--json"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert str(path) in lines[0]
    assert key in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists()


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["run", str(tmp_path / "nope.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.toml" in err and len(err.strip().splitlines()) == 1


def test_binary_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\x00\xff\xfe\x89PNG")
    rc = main(["run", str(p)])
    err = capsys.readouterr().err
    assert rc == 2 and "UTF-8" in err and len(err.strip().splitlines()) == 1


def test_directory_instead_of_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["run", str(tmp_path)])
    assert rc == 2
    assert "directory" in capsys.readouterr().err


def test_bad_cli_values(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, _ok())
    assert main(["run", str(path), "--mode", "panic"]) == 2
    assert "--mode" in capsys.readouterr().err
    assert main(["run", str(path), "--seed", "-4"]) == 2
    assert "--seed" in capsys.readouterr().err
    assert main(["run"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "scenario" in err


def test_finished_result_not_overwritten(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, _ok())
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--json", "--no-plots"]) == 0
    before = (out / "result.json").read_bytes()
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out), "--json", "--no-plots", "--seed", "3"]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert (out / "result.json").read_bytes() == before


@pytest.mark.parametrize("what", ["dev_zero", "fifo", "too_big"])
def test_only_small_regular_files_are_read(
    what: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A device, a FIFO (whose open would block) or a huge file: one line, exit 2, promptly."""
    import os
    import time

    if what == "dev_zero":
        path = Path("/dev/zero")
    elif what == "fifo":
        path = tmp_path / "pipe.toml"
        os.mkfifo(path)
    else:
        path = tmp_path / "big.toml"
        path.write_text(_ok() + "# " + "x" * (1 << 20) + "\n")
    out = tmp_path / "out"
    t0 = time.monotonic()
    rc = main(["run", str(path), "--out", str(out)])
    assert time.monotonic() - t0 < 5.0
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert str(path) in err and "file" in err
    assert not out.exists()


def test_grid_estimate_is_stated_in_the_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, CASES["memory_too_large"][0]())
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert "would need" in err and "GiB" in err and "at most 4 GiB" in err, err


def test_flight_test_bounds_and_physics_tick_are_checked_before_any_work(tmp_path) -> None:
    """Bounds at the argument, and the physics rate rule at load (before the plant starts)."""
    import subprocess
    import sys

    for args in (
        ["flight-test", "x500", "--wind-mps", "1e308"],
        ["flight-test", "x500", "--duration-s", "1e9"],
        ["flight-test", "x500", "--wind-from-deg", "1e5"],
    ):
        p = subprocess.run(
            [sys.executable, "-m", "chaoswarm", *args], capture_output=True, text=True, timeout=60
        )
        assert p.returncode == 2, (args, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and "expected a number <=" in p.stderr
    scn = tmp_path / "tick.toml"
    scn.write_text(
        'name = "t"\n[territory]\nouter = [[0, 0], [500, 0], [500, 500], [0, 500]]\n'
        "[mission]\nduration_s = 10\ntick_s = 0.001\n"
        '[[fleet]]\nmodel = "matrice300"\ncount = 2\ncruise_speed_mps = 10\n'
        "scan_width_m = 40\nbattery_wh = 500\n"
    )
    out = tmp_path / "out"
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "chaoswarm",
            "run",
            str(scn),
            "--plant",
            "physics",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"chaoswarm: {scn}: mission.tick_s = 0.001: expected a whole number of physics steps "
        "of 1/240 s on the physics plant (physics.physics_hz = 240)"
    ]
    assert not out.exists()
