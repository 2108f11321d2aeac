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


def _speed_list(text: str) -> list[float]:
    """``--speeds-mps 0,2,4``: comma-separated finite speeds >= 0, m/s."""
    try:
        speeds = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: comma-separated numbers") from None
    if not speeds or not all(0.0 <= v <= limits.MAX_SPEED_MPS for v in speeds):
        raise argparse.ArgumentTypeError(f"{text!r}: speeds in [0, {limits.MAX_SPEED_MPS:g}] m/s")
    return speeds


def add_power_curve(p: argparse.ArgumentParser) -> None:
    p.add_argument("model")
    p.add_argument("--speeds-mps", type=_speed_list, default=None)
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


#: Published (airspeed m/s, electric power W, label) points per airframe, from
#: docs/airframes.md. Only the spec endurances are published for the bundled airframes
#: (power = battery energy / endurance, taken as hover); they are the points the powertrain
#: efficiency was fitted to, so they check the fit, not the forward-flight model.
PUBLISHED_POINTS: dict[str, tuple[tuple[float, float, str], ...]] = {
    "matrice300": ((0.0, 548.0 / (55.0 / 60.0), "DJI spec: 55 min on 548 Wh"),),
}


def power_curve_doc(physics: dict[str, Any]) -> dict[str, Any]:
    """The physics entry point's curve plus ``model_w``, the grid plant's electric power
    (:class:`chaoswarm.plants.energy.PowerModel`) at the same speeds, W, and
    ``zeng_constant_speed_w``, the same model at Zeng et al.'s constant hover rotor speed."""
    import numpy as np

    from chaoswarm.core.airframes import load_airframe
    from chaoswarm.plants.energy import PowerModel

    af = load_airframe(physics["model"])
    v = np.asarray(physics["speeds_mps"], dtype=float)
    model_w = PowerModel.from_airframe(af).power_w(v)
    zeng_w = PowerModel.from_airframe(af, rotor_speed="hover").power_w(v)
    return {
        **physics,
        "model_w": [float(x) for x in model_w],
        "zeng_constant_speed_w": [float(x) for x in zeng_w],
    }


def plot_power_curve(doc: dict[str, Any], path: Path, *, overwrite: bool = False) -> Path:
    """Both curves of ``doc`` (and any :data:`PUBLISHED_POINTS`) as a PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from chaoswarm.core.airframes import load_airframe
    from chaoswarm.core.files import save_figure_atomic
    from chaoswarm.plants.energy import PowerModel

    model = doc["model"]
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(doc["flown_mps"], doc["physics_w"], "o-", label="physics plant (PyBullet, flown)")
    fine = np.linspace(0.0, max(doc["speeds_mps"]), 200)
    af = load_airframe(model)
    pm = PowerModel.from_airframe(af)
    ax.plot(fine, pm.power_w(fine), "-", label="grid model (Zeng et al. 2019, trimmed rotor speed)")
    zeng = PowerModel.from_airframe(af, rotor_speed="hover")
    ax.plot(fine, zeng.power_w(fine), "--", color="0.5", label="Zeng et al., constant rotor speed")
    for v, pw, label in PUBLISHED_POINTS.get(model, ()):
        ax.plot([v], [pw], "k*", markersize=10, label=label)
    ax.set_xlabel("airspeed, m/s")
    ax.set_ylabel("electric power, W")
    ax.set_title(f"{model}: steady level flight, still air")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        return save_figure_atomic(path, fig, overwrite=overwrite)
    finally:
        plt.close(fig)


def handle_power_curve(args: argparse.Namespace) -> int:
    """``chaoswarm power-curve``: electric power against airspeed, physics vs grid (sim3d)."""
    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        check_out(out_dir, "power-curve")
        refuse_finished(out_dir, "power_curve.json", args.force)
    out = power_curve_doc(_entry_command("power-curve")(args.model, args.speeds_mps, out_dir))
    out["outputs"] = []
    if out_dir is not None:
        png = out_dir / f"power_curve_{args.model}.png"
        out["outputs"] = [str(plot_power_curve(out, png, overwrite=True))]
        from chaoswarm.core.files import write_json_atomic

        write_json_atomic(out_dir / "power_curve.json", out, overwrite=args.force)
    print(json.dumps(out) if args.json else json.dumps(out, indent=2))
    return 0
