"""The ``chaoswarm`` command line.

Library code raises; this module alone prints and chooses exit codes: 0 on success,
2 on bad input (one line on stderr naming the file, key, value and what is allowed),
130 on Ctrl-C. Commands that need the physics stack reach it through the
``chaoswarm.commands`` / ``chaoswarm.plants`` entry points, so ``chaoswarm run`` on the
grid plant never imports pybullet.

Every subcommand is one row of :data:`COMMANDS`; a new command is a module under
:mod:`chaoswarm.app.commands` with an ``add_*(parser)`` and a ``handle_*(args) -> int``,
and one row here.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NoReturn

from chaoswarm.app.commands import adapt, evaluate, physics, replay, run
from chaoswarm.core.errors import ChaoswarmError, ScenarioError

log = logging.getLogger("chaoswarm")


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"chaoswarm: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


@dataclass(frozen=True, slots=True)
class Command:
    """One subcommand: its name, one line of help, its arguments and its handler."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    handle: Callable[[argparse.Namespace], int]


#: Every subcommand, in the order ``chaoswarm --help`` lists them.
COMMANDS: tuple[Command, ...] = (
    Command("run", "fly one mission and write result.json and plots", run.add_run, run.handle_run),
    Command(
        "analyze",
        "print the static profile and the θ* targeted at mission start",
        run.add_analyze,
        run.handle_analyze,
    ),
    Command(
        "experiment",
        "the paper's paired N-trial evaluation with statistics",
        evaluate.add_experiment,
        evaluate.handle_experiment,
    ),
    Command(
        "compare",
        "the same trials on the grid and the physics plant",
        evaluate.add_compare,
        evaluate.handle_compare,
    ),
    Command(
        "sweep",
        "a grid of scenario overrides, each point a paired N-trial experiment",
        evaluate.add_sweep,
        evaluate.handle_sweep,
    ),
    Command(
        "optimize-recipe",
        "the paper's GA over fleet recipes, eq. (5)",
        evaluate.add_optimize,
        evaluate.handle_optimize,
    ),
    Command(
        "maps",
        "random non-convex territories spanning the rules' thresholds",
        adapt.add_maps,
        adapt.handle_maps,
    ),
    Command(
        "tune-rules",
        "learn the rule magnitudes (Optuna TPE) and judge them on held-out maps",
        adapt.add_tune,
        adapt.handle_tune,
    ),
    Command(
        "airframe",
        "an airframe's hover figures, designed gains and margins",
        physics.add_airframe,
        physics.handle_airframe,
    ),
    Command(
        "flight-test",
        "hover, altitude step and velocity step in PyBullet",
        physics.add_flight_test,
        physics.handle_flight_test,
    ),
    Command(
        "power-curve",
        "electric power against airspeed: PyBullet flown vs the grid model",
        physics.add_power_curve,
        physics.handle_power_curve,
    ),
    Command(
        "replay",
        "render a saved run again: --animate (mp4/gif) and/or --rerun FILE.rrd",
        replay.add_replay,
        replay.handle_replay,
    ),
)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("chaoswarm")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command in :data:`COMMANDS`."""
    p = _Parser(prog="chaoswarm", description="Terrain-aware adaptive chaotic UAV-swarm coverage.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for c in COMMANDS:
        sp = sub.add_parser(c.name, help=c.help)
        c.add_arguments(sp)
        sp.set_defaults(func=c.handle)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; return its exit status (errors are one line on stderr)."""
    parser = build_parser()
    args = None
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
        src = getattr(args, "scenario", None)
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
    raise SystemExit(main())
