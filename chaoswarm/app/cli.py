"""The ``chaoswarm`` command line.

Library code raises; this module alone prints and chooses exit codes: 0 on success,
2 on bad input (one line on stderr naming the file, key, value and what is allowed),
130 on Ctrl-C. Commands that need the physics stack reach it through the
``chaoswarm.commands`` / ``chaoswarm.plants`` entry points, so ``chaoswarm run`` on the
grid plant never imports pybullet.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, NoReturn

from chaoswarm.core.errors import ChaoswarmError, ScenarioError

log = logging.getLogger("chaoswarm")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"chaoswarm: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def _nonneg_int(key: str) -> Callable[[str], int]:
    """argparse type: an integer >= 0 (argparse prefixes the option name to the message)."""

    def parse(s: str) -> int:
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{s!r}: expected an integer >= 0") from None
        if v < 0:
            raise argparse.ArgumentTypeError(f"{v}: expected an integer >= 0")
        return v

    return parse


def _float(key: str, lo: float | None = None) -> Callable[[str], float]:
    """argparse type: a finite number, optionally >= ``lo``."""

    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{s!r}: expected a number") from None
        if v != v or v in (float("inf"), float("-inf")):
            raise argparse.ArgumentTypeError(f"{s!r}: expected a finite number")
        if lo is not None and v < lo:
            raise argparse.ArgumentTypeError(f"{v:g}: expected a number >= {lo:g}")
        return v

    return parse


def _progress(enabled: bool, desc: str):
    """A tqdm bar on stderr when enabled, else None."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=0, desc=desc, unit="tick", leave=False, file=sys.stderr, dynamic_ncols=True)


def _fresh_out(base: Path) -> Path:
    """``base`` if free, else ``base-2``, ``base-3``, … (a default never overwrites)."""
    if not base.exists():
        return base
    k = 2
    while Path(f"{base}-{k}").exists():
        k += 1
    return Path(f"{base}-{k}")


def _check_out(out: Path, marker: str, force: bool) -> None:
    if (out / marker).exists() and not force:
        raise ChaoswarmError(
            f"{out / marker} exists: a finished result is never overwritten (use another --out or --force)"
        )


# --- commands -----------------------------------------------------------------------------------


def cmd_run(args: argparse.Namespace) -> int:
    from chaoswarm.core.files import write_json_atomic
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.loop import run_mission
    from chaoswarm.mission.scenario import Mode, PlantKind, load_scenario

    scenario = load_scenario(args.scenario)
    mode = _enum(Mode, args.mode, "--mode") if args.mode else scenario.mission.mode
    plant = _enum(PlantKind, args.plant, "--plant") if args.plant else scenario.mission.plant
    seed = scenario.seed if args.seed is None else args.seed
    setup = prepare(scenario, seed)  # validates the territory draw before anything is written
    if args.out:
        out = Path(args.out)
        _check_out(out, "result.json", args.force)
    else:
        out = _fresh_out(Path("runs") / f"{scenario.name}-{mode.value}-{plant.value}-seed{seed}")
    show = sys.stderr.isatty() and not args.json and not args.quiet
    bar = _progress(show, f"{scenario.name} {mode.value}")

    def on_tick(k: int, n: int) -> None:
        if bar is not None:
            bar.total = n
            bar.n = k
            if k % 10 == 0 or k == n:
                bar.refresh()

    try:
        result = run_mission(
            scenario, mode=mode, seed=seed, plant=plant, setup=setup, on_tick=on_tick
        )
    finally:
        if bar is not None:
            bar.close()
    write_json_atomic(out / "result.json", result.to_json(), overwrite=args.force)
    if not args.no_plots:
        from chaoswarm.app.plots import save_mission_plots

        save_mission_plots(result, out, overwrite=True)
        if result.arrays.true_visits is not None:  # a plant whose truth differs from its reports
            from chaoswarm.app.physics_plots import save_physics_plots

            save_physics_plots(result, out)
    summary = result.summary()
    summary["out_dir"] = str(out)
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"{scenario.name}: {result.mode} on the {result.plant} plant, seed {seed}, {result.duration_s:g} s"
        )
        print(
            f"  coverage {100 * result.coverage:.2f}%   region coverage {100 * result.region_coverage:.2f}%"
        )
        print(
            f"  distance {result.distance_m:,.0f} m   energy {result.energy_wh:.1f} Wh   redundancy {100 * result.redundancy:.1f}%"
        )
        counts = result.event_counts()
        if counts:
            print("  events  " + "  ".join(f"{k} {v}" for k, v in sorted(counts.items())))
        for k in (
            "true_coverage",
            "false_claimed",
            "crashes",
            "wind_estimate_error_mps",
            "track_error_deg",
            "rtf",
        ):
            if k in result.extra:
                print(f"  {k} {result.extra[k]:.4g}")
        print(f"  wrote {out}/result.json and plots ({result.wall_time_s:.2f} s)")
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    from chaoswarm.algorithm.analyser import TerritoryAnalyser
    from chaoswarm.algorithm.controller import AdaptiveController
    from chaoswarm.algorithm.territory import CoverageGrid
    from chaoswarm.mission.draw import prepare
    from chaoswarm.mission.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    setup = prepare(scenario, scenario.seed)
    grid = CoverageGrid(setup.territory, scenario.territory.cell_size_m, setup.fleet.n)
    analyser = TerritoryAnalyser(
        setup.territory, grid, slow_period_s=scenario.mission.slow_period_s
    )
    profile = analyser.profile(0.0)
    ctl = AdaptiveController(
        scenario.params, alpha=scenario.controller.alpha, t_r_cap_s=scenario.controller.t_r_cap_s
    )
    target = ctl.target(profile)
    out = {
        "static": analyser.static.to_json(),
        "dynamic": profile.dynamic.to_json(),
        "target_params": target.theta.to_json(),
        "fired_rules": list(target.fired),
    }
    if args.json:
        print(json.dumps(out))
    else:
        s = out["static"]
        print(f"{scenario.name}: static profile")
        for k in ("kappa", "rho_o", "gamma", "delta", "Q"):
            print(f"  {k:6s} {s[k]:.4f}")
        print(f"  rules firing at start: {', '.join(map(str, target.fired)) or 'none'}")
        print("  target θ* at start (ψ_max in degrees, times in seconds):")
        base = scenario.params.to_json()
        for k, v in out["target_params"].items():
            print(f"  {k:8s} {v:8.3f}   (baseline {base[k]:.3f})")
    return 0


def _entry_command(name: str) -> Callable[..., dict[str, Any]]:
    eps = entry_points(group="chaoswarm.commands", name=name)
    if not eps:
        raise ChaoswarmError(
            f"the '{name}' command needs the physics stage (sim3d); reinstall with pip install -e ."
        )
    return next(iter(eps)).load()


def cmd_airframe(args: argparse.Namespace) -> int:
    out = _entry_command("airframe")(args.model)
    if args.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=2))
    return 0


def cmd_flight_test(args: argparse.Namespace) -> int:
    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        _check_out(out_dir, "flight_test.json", args.force)
    out = _entry_command("flight-test")(
        args.model,
        wind_mps=args.wind_mps,
        wind_from_deg=args.wind_from_deg,
        duration_s=args.duration_s,
        out_dir=out_dir,
    )
    if out_dir is not None:
        from chaoswarm.core.files import write_json_atomic

        write_json_atomic(out_dir / "flight_test.json", out, overwrite=args.force)
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))
    return 0


def _enum(cls, value: str, key: str):
    try:
        return cls(value)
    except ValueError:
        raise ScenarioError(key, value, f"one of {', '.join(m.value for m in cls)}") from None


# --- parser -------------------------------------------------------------------------------------

#: Further subcommands register here: name -> (add_arguments, handler, help).
EXTRA_COMMANDS: dict[
    str, tuple[Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int], str]
] = {}


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="chaoswarm", description="Terrain-aware adaptive chaotic UAV-swarm coverage.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="fly one mission and write result.json and plots")
    r.add_argument("scenario")
    r.add_argument("--mode", help="adaptive | fixed | lawnmower | random | levy | frontier")
    r.add_argument("--plant", help="grid | physics")
    r.add_argument("--seed", type=_nonneg_int("--seed"))
    r.add_argument("--out", help="output folder (default: a fresh folder under runs/)")
    r.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    r.add_argument("--force", action="store_true", help="overwrite a finished result in --out")
    r.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    r.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    a = sub.add_parser(
        "analyze", help="print the static profile and the θ* targeted at mission start"
    )
    a.add_argument("scenario")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_analyze)

    af = sub.add_parser("airframe", help="an airframe's hover figures, designed gains and margins")
    af.add_argument("model")
    af.add_argument("--json", action="store_true")
    af.set_defaults(func=cmd_airframe)

    ft = sub.add_parser("flight-test", help="hover, altitude step and velocity step in PyBullet")
    ft.add_argument("model")
    ft.add_argument("--wind-mps", type=_float("--wind-mps", 0.0), default=0.0)
    ft.add_argument("--wind-from-deg", type=_float("--wind-from-deg"), default=0.0)
    ft.add_argument("--duration-s", type=_float("--duration-s", 0.0), default=None)
    ft.add_argument("--out")
    ft.add_argument("--json", action="store_true")
    ft.add_argument("--force", action="store_true")
    ft.set_defaults(func=cmd_flight_test)

    for name, (add, handler, help_) in EXTRA_COMMANDS.items():
        sp = sub.add_parser(name, help=help_)
        add(sp)
        sp.set_defaults(func=handler)
    return p


def _register_extra() -> None:
    """Import the modules whose commands are defined next to their machinery."""
    for mod in (
        "chaoswarm.evaluation.experiment",
        "chaoswarm.evaluation.ga",
        "chaoswarm.evaluation.compare",
        "chaoswarm.evaluation.sweep",
    ):
        try:
            __import__(mod)
        except ModuleNotFoundError as e:
            if e.name != mod:
                raise


def main(argv: Sequence[str] | None = None) -> int:
    _register_extra()
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:  # usage errors (2) and --help (0), already printed
            return int(e.code or 0)
        logging.basicConfig(
            level=logging.INFO if args.verbose else logging.WARNING,
            format="%(levelname)s %(message)s",
        )
        return int(args.func(args) or 0)
    except ScenarioError as e:
        # Errors found after loading (the territory draw, the grid) still name the file.
        src = getattr(locals().get("args"), "scenario", None)
        if e.file is None and src and not e.key.startswith("-"):
            e = e.with_file(src)
        sys.stderr.write(f"chaoswarm: {str(e).splitlines()[0]}\n")
        return 2
    except ChaoswarmError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        sys.stderr.write(f"chaoswarm: {msg}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("chaoswarm: interrupted\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    # Run the package's module, not this __main__ copy, so registered subcommands are seen.
    from chaoswarm.app.cli import main as _main

    raise SystemExit(_main())
