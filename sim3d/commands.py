"""The CLI's physics commands: ``chaoswarm airframe MODEL`` and ``chaoswarm flight-test MODEL``.

The CLI reaches these functions by name (so the grid-only path never imports pybullet);
they validate their inputs, return plain JSON-able dicts (finite numbers or None) and
never print. Bad input raises :class:`chaoswarm.core.errors.ScenarioError`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from chaoswarm.core.airframes import load_airframe
from chaoswarm.core.errors import ScenarioError

__all__ = ["airframe_command", "flight_test_command"]

DEFAULT_AUTOPILOT_HZ = 48


def _finite_or_none(x: Any) -> Any:
    """Recursively replace non-finite floats (and numpy scalars) by JSON-safe values."""
    if isinstance(x, dict):
        return {str(k): _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, bool) or x is None or isinstance(x, str):
        return x
    try:
        f = float(x)
    except (TypeError, ValueError):
        return x
    if isinstance(x, int):
        return x
    return f if math.isfinite(f) else None


def airframe_command(model: str, *, autopilot_hz: int = DEFAULT_AUTOPILOT_HZ) -> dict[str, Any]:
    """Summary of an airframe and its designed autopilot.

    Parameters
    ----------
    model
        Airframe name.
    autopilot_hz
        Rate the gains are designed for, Hz.

    Returns
    -------
    dict
        ``{"model", "mass_kg", "hover_rotor_speed_radps", "hover_power_w" (electric,
        k km ω_h³ / η), "thrust_to_weight", "autopilot_hz", "gains": {loop: {kp, ki, kd,
        i_limit}}, "margins": {loop: {"gm_db", "pm_deg", "gm_low_db", "crossover_radps"}}}``
        with loops ``rate``, ``attitude``, ``yaw``, ``altitude``, ``velocity``. Infinite
        margins are None.

    Raises
    ------
    ScenarioError
        Unknown model (``fleet.model``) or a bad ``autopilot_hz``.
    """
    af = load_airframe(model)
    if isinstance(autopilot_hz, bool) or not (
        isinstance(autopilot_hz, int | float) and math.isfinite(autopilot_hz) and autopilot_hz > 0
    ):
        raise ScenarioError("--autopilot-hz", autopilot_hz, "a number > 0")
    from .flight_test import designed_gains  # lazy: python-control is slow to import

    gains = designed_gains(model, autopilot_hz).to_json()
    return _finite_or_none(
        {
            "model": model,
            "mass_kg": af.mass_kg,
            "hover_rotor_speed_radps": af.hover_rotor_speed_radps,
            "hover_power_w": af.hover_shaft_power_w / af.powertrain_efficiency,
            "thrust_to_weight": af.thrust_to_weight,
            "autopilot_hz": autopilot_hz,
            "gains": gains["gains"],
            "margins": gains["margins"],
        }
    )


def flight_test_command(
    model: str,
    wind_mps: float = 0.0,
    wind_from_deg: float = 0.0,
    duration_s: float | None = None,
    out_dir: Path | None = None,
) -> dict[str, Any]:
    """Run :func:`sim3d.flight_test.flight_test`; with ``out_dir``, save its plot there.

    Parameters
    ----------
    model
        Airframe name.
    wind_mps
        Constant wind speed, m/s (>= 0).
    wind_from_deg
        Compass bearing the wind blows from, degrees.
    duration_s
        Hover phase length, s (>= 1); None: 10 s.
    out_dir
        Directory for ``flight_test_<model>.png`` (the responses against the linear model).
        The CLI guards the directory (it writes ``flight_test.json`` itself and refuses an
        existing one without ``--force``), so the PNG is replaced if present.

    Returns
    -------
    dict
        The :meth:`FlightTestResult.to_json` dict (finite numbers or None), plus
        ``"outputs"``: the files written.

    Raises
    ------
    ScenarioError
        ``--wind-mps`` negative or not a number, ``--wind-from-deg`` / ``--duration-s``
        invalid, or an unknown model (``fleet.model``).
    """
    from .flight_test import DEFAULT_HOVER_S, flight_test

    out = Path(out_dir) if out_dir is not None else None
    # flight_test checks the wind, the duration and the model before any work
    result = flight_test(
        model,
        wind_mps=wind_mps,
        wind_from_deg=wind_from_deg,
        duration_s=DEFAULT_HOVER_S if duration_s is None else duration_s,
        out_dir=out,
        overwrite=True,
    )
    doc = _finite_or_none(result.to_json())
    doc["outputs"] = [] if out is None else [str(out / f"flight_test_{model}.png")]
    return doc
