"""argparse types and the options several commands share.

Every type raises :class:`argparse.ArgumentTypeError`, which the parser turns into one
line on stderr and exit status 2 before any command starts.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from enum import Enum
from typing import Any, TypeVar

from chaoswarm.core.errors import ScenarioError
from chaoswarm.evaluation.executor import DEFAULT_SCHEDULER_TIMEOUT_S, Execution, parse_scheduler

E = TypeVar("E", bound=Enum)


def nonneg_int(s: str) -> int:
    """argparse type: an integer >= 0 (argparse prefixes the option name to the message)."""
    return _int(s, 0)


def pos_int(s: str) -> int:
    """argparse type: an integer >= 1."""
    return _int(s, 1)


def _int(s: str, lo: int) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{s!r}: expected an integer >= {lo}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"{v}: expected an integer >= {lo}")
    return v


def finite_float(
    lo: float | None = None, hi: float | None = None, *, above: bool = False
) -> Callable[[str], float]:
    """argparse type: a finite number, optionally >= ``lo`` (> ``lo`` with ``above``), <= ``hi``."""

    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{s!r}: expected a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{s!r}: expected a finite number")
        if lo is not None and (v <= lo if above else v < lo):
            raise argparse.ArgumentTypeError(
                f"{v:g}: expected a number {'>' if above else '>='} {lo:g}"
            )
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{v:g}: expected a number <= {hi:g}")
        return v

    return parse


def scheduler_address(s: str) -> str:
    """argparse type: a Dask scheduler address, ``tcp://HOST:PORT`` (``HOST:PORT`` means tcp)."""
    try:
        return parse_scheduler(s)
    except ScenarioError as e:
        raise argparse.ArgumentTypeError(f"{s!r}: expected {e.allowed}") from None


def enum_value(cls: type[E], value: str, key: str) -> E:
    """``cls(value)``, or a :class:`ScenarioError` naming ``key`` and the allowed values."""
    try:
        return cls(value)
    except ValueError:
        raise ScenarioError(key, value, f"one of {', '.join(m.value for m in cls)}") from None


def parse_modes(text: str) -> tuple[Any, ...]:
    """``"adaptive,fixed"`` as a tuple of :class:`~chaoswarm.mission.scenario.Mode`."""
    from chaoswarm.mission.scenario import Mode

    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            out.append(Mode(part))
        except ValueError:
            raise ScenarioError(
                "--modes", part, f"comma-separated modes from {', '.join(m.value for m in Mode)}"
            ) from None
    if len(set(out)) != len(out):
        raise ScenarioError("--modes", text, "distinct modes")
    return tuple(out)


def add_executor_options(p: argparse.ArgumentParser) -> None:
    """``--jobs``, ``--scheduler`` and ``--scheduler-timeout-s``."""
    p.add_argument("--jobs", type=pos_int, help="local worker processes (default: all cores)")
    p.add_argument(
        "--scheduler", type=scheduler_address, help="tcp://HOST:PORT of a running Dask scheduler"
    )
    p.add_argument(
        "--scheduler-timeout-s",
        type=finite_float(0.0, above=True),
        default=DEFAULT_SCHEDULER_TIMEOUT_S,
        help="give up when the Dask cluster has had no worker this long (default: %(default)g s)",
    )


def execution_of(args: argparse.Namespace) -> Execution:
    """The executor options of ``args``, with a progress bar as :func:`show_progress` says."""
    return Execution(
        jobs=args.jobs,
        scheduler=args.scheduler,
        scheduler_timeout_s=args.scheduler_timeout_s,
        progress=show_progress(args),
    )


def show_progress(args: argparse.Namespace) -> bool:
    """A progress bar only on a terminal, and never with ``--json`` or ``--quiet``."""
    return (
        sys.stderr.isatty()
        and not getattr(args, "json", False)
        and not getattr(args, "quiet", False)
    )
