"""Output folders (issue #10, section 3): every problem is one line, exit 2, nothing written.

Bad ``--out`` paths, results of another shape or kind, invalid draws of any trial or
sweep point, bad ``--jobs``/``--scheduler``, and default folder names from hostile
scenario names.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from chaoswarm.app.cli import main

SCENARIO = """
name = "{name}"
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
count = 2
cruise_speed_mps = 12.0
scan_width_m = 40.0
battery_wh = 593.0
"""


def scenario_text(name: str = "t") -> str:
    return SCENARIO.format(name=name)


@pytest.fixture()
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(scenario_text())
    return p


@pytest.fixture()
def sweep_file(tmp_path: Path, scenario: Path) -> Path:
    p = tmp_path / "sw.toml"
    p.write_text(
        f'base = "{scenario.name}"\ntrials = 2\n[grid]\n"mission.duration_s" = [2.0, 3.0]\n'
    )
    return p


def command(name: str, scenario: Path, sweep_file: Path, out: Path | None) -> list[str]:
    """A cheap invocation of command ``name`` writing to ``out`` (None: the default)."""
    o = [] if out is None else ["--out", str(out)]
    return {
        "run": ["run", str(scenario), "--json", "--no-plots", *o],
        "experiment": ["experiment", str(scenario), "--trials", "2", "--jobs", "1", "--json", *o],
        "compare": ["compare", str(scenario), "--trials", "1", "--jobs", "1", "--json", *o],
        "sweep": ["sweep", str(sweep_file), "--jobs", "1", "--no-plots", "--json", *o],
        "optimize-recipe": [
            "optimize-recipe",
            str(scenario),
            "--population",
            "2",
            "--generations",
            "1",
            "--jobs",
            "1",
            "--json",
            *o,
        ],
        "flight-test": ["flight-test", "matrice300", "--duration-s", "0.5", "--json", *o],
    }[name]


COMMANDS = ("run", "experiment", "compare", "sweep", "optimize-recipe", "flight-test")


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err
    assert len(lines) == 1, err
    assert lines[0].startswith("chaoswarm: ")
    return lines[0]


def tree(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


# --- bad --out paths -----------------------------------------------------------------------------


@pytest.mark.parametrize("cmd", COMMANDS)
def test_out_is_an_existing_file(cmd, tmp_path, scenario, sweep_file, capsys) -> None:
    out = tmp_path / "taken"
    out.write_text("keep me")
    before = tree(tmp_path)
    assert main(command(cmd, scenario, sweep_file, out)) == 2
    assert "not a folder" in one_error_line(capsys)
    assert out.read_text() == "keep me" and tree(tmp_path) == before


@pytest.mark.parametrize("cmd", COMMANDS)
def test_out_goes_through_a_file(cmd, tmp_path, scenario, sweep_file, capsys) -> None:
    (tmp_path / "file").write_text("x")
    before = tree(tmp_path)
    assert main(command(cmd, scenario, sweep_file, tmp_path / "file" / "sub" / "out")) == 2
    line = one_error_line(capsys)
    assert "file" in line and "not a folder" in line
    assert tree(tmp_path) == before


@pytest.mark.parametrize("cmd", COMMANDS)
def test_out_in_proc(cmd, tmp_path, scenario, sweep_file, capsys) -> None:
    before = tree(tmp_path)
    assert main(command(cmd, scenario, sweep_file, Path("/proc/x"))) == 2
    assert "/proc" in one_error_line(capsys)
    assert not Path("/proc/x").exists() and tree(tmp_path) == before


def cli_unprivileged(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run the CLI in a subprocess where file permissions bind (as root: without the
    capabilities that bypass them, through setpriv)."""
    prefix: list[str] = []
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv: permissions cannot be enforced")
        prefix = [
            setpriv,
            "--inh-caps=-all",
            "--bounding-set=-dac_override,-dac_read_search,-fowner",
            "--",
        ]
    env = {**os.environ, "MPLCONFIGDIR": str(cwd.parent / "mpl")}
    return subprocess.run(
        [*prefix, sys.executable, "-m", "chaoswarm.app.cli", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def assert_one_line_exit_2(proc: subprocess.CompletedProcess[str]) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and len(lines) == 1, proc.stderr
    return lines[0]


@pytest.mark.parametrize("cmd", COMMANDS)
def test_out_under_a_read_only_parent(cmd, tmp_path) -> None:
    sc, sw = tmp_path / "s.toml", tmp_path / "sw.toml"
    sc.write_text(scenario_text())
    sw.write_text('base = "s.toml"\ntrials = 2\n[grid]\n"mission.duration_s" = [2.0, 3.0]\n')
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        proc = cli_unprivileged(command(cmd, sc, sw, ro / "out"), tmp_path)
        assert "not writable" in assert_one_line_exit_2(proc)
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("cmd", ["run", "optimize-recipe"])
def test_default_out_in_a_read_only_cwd(cmd, tmp_path) -> None:
    sc = tmp_path / "s.toml"
    sc.write_text(scenario_text())
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        proc = cli_unprivileged(command(cmd, sc, sc, None), ro)
        assert "runs" in assert_one_line_exit_2(proc)
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


# --- default folder names ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "expected"),
    [("/abs/escaped", "abs_escaped"), ("../../up", "up"), ("two\\nlines", "two_lines")],
)
def test_default_out_is_a_safe_name_under_runs(name, expected, tmp_path, monkeypatch, capsys):
    sc = tmp_path / "s.toml"
    sc.write_text(scenario_text(name))
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    assert main(["run", str(sc), "--json", "--no-plots"]) == 0
    capsys.readouterr()
    made = list((cwd / "runs").iterdir())
    assert len(made) == 1 and made[0].name.startswith(expected + "-adaptive-grid-seed0")
    assert (made[0] / "result.json").is_file()
    assert sorted(p.name for p in cwd.iterdir()) == ["runs"]
    assert not Path("/abs").exists()


# --- shape and kind ------------------------------------------------------------------------------


def _files(out: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(out)): p.read_bytes()
        for p in out.rglob("*")
        if p.is_file() and ".rows" not in p.parts
    }


def test_experiment_of_another_shape_is_refused(tmp_path, scenario, capsys) -> None:
    out = tmp_path / "E"
    base = ["experiment", str(scenario), "--jobs", "1", "--json", "--out", str(out)]
    assert main([*base, "--trials", "3"]) == 0
    capsys.readouterr()
    before = _files(out)
    assert {"trials.csv", "summary.json", "report.md", "coverage_vs_time.png"} <= set(before)
    for change in (["--trials", "2"], ["--trials", "3", "--modes", "adaptive,lawnmower"]):
        assert main([*base, *change]) == 2
        line = one_error_line(capsys)
        assert "another shape" in line and "--force" in line
        assert _files(out) == before
    # More trials of the same experiment resume (3 rows kept, 1 trial more per mode).
    assert main([*base, "--trials", "4"]) == 0
    capsys.readouterr()
    assert len((out / "trials.csv").read_text().splitlines()) == 1 + 4 * 2
    # --force replaces a result of another shape.
    assert main([*base, "--trials", "2", "--force"]) == 0
    capsys.readouterr()
    assert len((out / "trials.csv").read_text().splitlines()) == 1 + 2 * 2


def test_sweep_of_another_shape_is_refused(tmp_path, sweep_file, capsys) -> None:
    out = tmp_path / "S"
    args = ["sweep", str(sweep_file), "--jobs", "1", "--no-plots", "--json", "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    before = _files(out)
    text = sweep_file.read_text()
    sweep_file.write_text(text.replace("trials = 2", "trials = 1"))
    assert main(args) == 2
    assert "another shape" in one_error_line(capsys)
    assert _files(out) == before


def test_run_and_experiment_never_share_a_folder(tmp_path, scenario, capsys) -> None:
    run_out, exp_out = tmp_path / "R", tmp_path / "E"
    assert main(["run", str(scenario), "--json", "--out", str(run_out)]) == 0
    exp = ["experiment", str(scenario), "--trials", "2", "--jobs", "1", "--json"]
    assert main([*exp, "--out", str(exp_out)]) == 0
    capsys.readouterr()
    r_before, e_before = _files(run_out), _files(exp_out)
    assert main([*exp, "--out", str(run_out), "--force"]) == 2
    assert "holds a result of chaoswarm run" in one_error_line(capsys)
    assert main(["run", str(scenario), "--json", "--force", "--out", str(exp_out)]) == 2
    assert "holds a result of chaoswarm experiment" in one_error_line(capsys)
    assert _files(run_out) == r_before and _files(exp_out) == e_before
    assert not (run_out / "manifest.json").exists()


# --- invalid draws -------------------------------------------------------------------------------

BAD_DRAWS = {
    "bowtie": (
        ("outer = [[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]]"),
        ("outer = [[0.0, 0.0], [200.0, 100.0], [200.0, 0.0], [0.0, 100.0]]"),
        "territory.outer",
    ),
    "obstacle_outside": ("[50.0, 50.0]", "[500.0, 50.0]", "territory.obstacles[0]"),
    "huge_cell": ("cell_size_m = 10.0", "cell_size_m = 1000.0", "territory.cell_size_m"),
    "too_fast": ("cruise_speed_mps = 12.0", "cruise_speed_mps = 300.0", "cruise_speed_mps"),
    "start_outside": ('mode = "adaptive"', 'mode = "adaptive"\nstart_m = [900.0, 50.0]', "start_m"),
}


@pytest.mark.parametrize("case", sorted(BAD_DRAWS))
@pytest.mark.parametrize("cmd", ["experiment", "compare", "sweep"])
def test_invalid_draw_writes_nothing(cmd, case, tmp_path, scenario, sweep_file, capsys) -> None:
    old, new, key = BAD_DRAWS[case]
    assert old in scenario.read_text()
    scenario.write_text(scenario.read_text().replace(old, new))
    out = tmp_path / "out"
    assert main(command(cmd, scenario, sweep_file, out)) == 2
    line = one_error_line(capsys)
    assert key in line and str(scenario) in line
    assert not out.exists()


def test_invalid_sweep_point_draw_writes_nothing(tmp_path, scenario, capsys) -> None:
    # Point 0 is valid; point 1 launches outside the territory. Nothing may run or be written.
    sw = tmp_path / "sw.toml"
    sw.write_text(
        'base = "s.toml"\ntrials = 2\n[grid]\n"mission.start_m" = [[100.0, 80.0], [900.0, 50.0]]\n'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(sw), "--jobs", "1", "--no-plots", "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert str(sw) in line and 'grid."mission.start_m"' in line and "point 1" in line
    assert not out.exists()


# --- executor arguments --------------------------------------------------------------------------


@pytest.mark.parametrize("cmd", ["experiment", "compare", "sweep", "optimize-recipe"])
@pytest.mark.parametrize(
    ("extra", "key"),
    [
        (["--jobs", "0"], "--jobs"),
        (["--scheduler", "not a url"], "--scheduler"),
        (["--scheduler", "http://127.0.0.1:1"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler"),
        (["--scheduler-timeout-s", "0"], "--scheduler-timeout-s"),
    ],
)
def test_bad_executor_arguments_write_nothing(
    cmd, extra, key, tmp_path, scenario, sweep_file, capsys
) -> None:
    out = tmp_path / "out"
    assert main([*command(cmd, scenario, sweep_file, out), *extra]) == 2
    assert key in one_error_line(capsys)
    assert not out.exists()


def test_unreachable_scheduler_writes_nothing(tmp_path, scenario, capsys) -> None:
    out = tmp_path / "out"
    args = command("experiment", scenario, scenario, out)
    assert main([*args, "--scheduler", "tcp://127.0.0.1:1", "--scheduler-timeout-s", "1"]) == 2
    assert "cannot reach the Dask scheduler" in one_error_line(capsys)
    assert not out.exists()


def test_run_into_a_per_plant_folder_of_compare_is_refused(tmp_path, scenario, capsys) -> None:
    # compare writes grid/ and physics/ experiment tables without a store of their own.
    grid = tmp_path / "C" / "grid"
    grid.mkdir(parents=True)
    (grid / "trials.csv").write_text("trial,mode\n")
    assert main(["run", str(scenario), "--json", "--out", str(grid)]) == 2
    assert "holds a result of chaoswarm experiment" in one_error_line(capsys)
    assert sorted(p.name for p in grid.iterdir()) == ["trials.csv"]
