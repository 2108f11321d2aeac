"""``chaoswarm airframe`` and ``chaoswarm flight-test``: the physics stage, by entry point.

They reach sim3d through the ``chaoswarm.commands`` entry points, so chaoswarm never
imports the physics stack and ``chaoswarm run`` on the grid never loads pybullet.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from chaoswarm.app.options import finite_float
from chaoswarm.app.outdir import check_out, refuse_finished
from chaoswarm.core import limits
from chaoswarm.core.errors import ChaoswarmError


def add_airframe(p: argparse.ArgumentParser) -> None:
    p.add_argument("model")
    p.add_argument("--json", action="store_true")


def add_flight_test(p: argparse.ArgumentParser) -> None:
    p.add_argument("model")
    p.add_argument("--wind-mps", type=finite_float(0.0, limits.MAX_WIND_MPS), default=0.0)
    p.add_argument(
        "--wind-from-deg",
        type=finite_float(-limits.MAX_ANGLE_DEG, limits.MAX_ANGLE_DEG),
        default=0.0,
    )
    p.add_argument(
        "--duration-s", type=finite_float(0.0, limits.MAX_FLIGHT_TEST_S, above=True), default=None
    )
    p.add_argument("--out")
    p.add_argument("--json", action="store_true")
    p.add_argument("--force", action="store_true")


def _entry_command(name: str) -> Callable[..., dict[str, Any]]:
    eps = entry_points(group="chaoswarm.commands", name=name)
    if not eps:
        raise ChaoswarmError(
            f"the '{name}' command needs the physics stage (sim3d); reinstall with pip install -e ."
        )
    return next(iter(eps)).load()


def handle_airframe(args: argparse.Namespace) -> int:
    """``chaoswarm airframe``: hover figures, designed gains and margins (sim3d)."""
    out = _entry_command("airframe")(args.model)
    if args.json:
        print(json.dumps(out))
    else:
        print(json.dumps(out, indent=2))
    return 0


def handle_flight_test(args: argparse.Namespace) -> int:
    """``chaoswarm flight-test``: hover, altitude and velocity steps in PyBullet (sim3d)."""
    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        check_out(out_dir, "flight-test")
        refuse_finished(out_dir, "flight_test.json", args.force)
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
