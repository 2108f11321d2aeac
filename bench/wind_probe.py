"""What the wind estimator is fed inside one physics mission (docs/sitl.md, "The calm-air
wind error").

Not a speed benchmark. Flies one mission and logs, at every estimator update, exactly what
:class:`autopilot.wind_estimator.ScaledWindEstimator` is given (the GNSS ground velocity z,
the nominal-drag air velocity u, the valid mask), its state [w_e, w_n, θ] after the update,
and the truth it does not see: the velocity, the wind at the drone, the body rates, and each
drone's true scale √(β₀/β) of the drawn airframe. Prints the wind error over the second half,
θ at the end, the fraction of valid updates and the time of each drone's first, and the error of θ_fit · u against the true air
velocity (θ_fit the least-squares scale per drone over the valid updates) at the updates
the acceleration bound passes, split by tilt rate. ``--save`` writes the
log as .npz for offline re-filtering. It wraps ``Autopilots.estimate_wind`` and reads the
plant's private state: a probe, not an API.

Usage::

    python bench/wind_probe.py scenarios/sitl_calm.toml --seed 0 --mismatch 0.1
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np

import sim3d.autopilots as aps
import sim3d.plant as sp
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario

LOG: dict[str, list[Any]] = {}
PLANTS: list[Any] = []
RATE_BINS_RADPS = (0.0, 0.15, 0.3, 0.45, 0.6, np.inf)


def _patch() -> None:
    init0 = sp.PhysicsPlant.__init__
    est0 = aps.Autopilots.estimate_wind

    def init(self: Any, *a: Any, **kw: Any) -> None:
        init0(self, *a, **kw)
        PLANTS.append(self)

    def est(self: Any, first: Any, nav: Any, alive: Any) -> None:
        truth = PLANTS[-1]._nav.truth  # (``first`` is it, or its velocity before the fix)
        fed: list[tuple[Any, ...]] = []
        accel = (truth.vel - self._prev_vel) / self._dt_ap
        update0 = self.estimator.update
        self.estimator.update = lambda z, u, ok: (fed.append((z, u, ok)), update0(z, u, ok))
        try:
            est0(self, first, nav, alive)
        finally:
            del self.estimator.update
        if not fed:
            return
        z, u, ok = fed[0]
        plant = PLANTS[-1]
        wind = np.broadcast_to(plant._wind_now, truth.vel.shape)[:, :2]
        row = {
            "t": plant._k * plant._dt, "z": z, "u": u, "valid": ok, "x": self.estimator.state,
            "vel": truth.vel[:, :2], "wind": wind, "alive": alive, "omega_b": truth.omega_b,
            "accel": accel[:, :2],
        }  # fmt: skip
        for k, v in row.items():
            LOG.setdefault(k, []).append(np.array(v, copy=True))

    sp.PhysicsPlant.__init__ = init  # type: ignore[method-assign]
    aps.Autopilots.estimate_wind = est  # type: ignore[method-assign]


def summary(arr: dict[str, np.ndarray], theta_true: np.ndarray, t_end_s: float) -> dict[str, Any]:
    """The figures printed for one logged mission (see the module docstring)."""
    t, x, w, alive, valid, u = arr["t"], arr["x"], arr["wind"], arr["alive"], arr["valid"], arr["u"]
    half = (t >= 0.5 * t_end_s)[:, None] & alive
    err = np.linalg.norm(x[:, :, :2] - w, axis=2)
    va = arr["vel"] - w
    rate = np.hypot(arr["omega_b"][:, :, 0], arr["omega_b"][:, :, 1])
    cross: dict[str, list[float]] = {}
    for i in range(u.shape[1]):
        m = valid[:, i]
        if not m.any():
            continue
        th = float(np.sum(u[m, i] * va[m, i]) / np.sum(u[m, i] ** 2))
        e = th * u[:, i] - va[:, i]
        vh = va[:, i] / np.maximum(np.linalg.norm(va[:, i], axis=1), 1e-9)[:, None]
        c = vh[:, 0] * e[:, 1] - vh[:, 1] * e[:, 0]
        for lo, hi in itertools.pairwise(RATE_BINS_RADPS):
            s = alive[:, i] & (np.linalg.norm(u[:, i], axis=1) >= 1.0) & (rate[:, i] >= lo)
            s &= np.linalg.norm(arr["accel"][:, i], axis=1) < aps.WIND_MAX_ACCEL_MPS2
            s &= rate[:, i] < hi
            if s.any():
                cross.setdefault(f"{lo:g}-{hi:g}", []).append(float(np.sqrt(np.mean(c[s] ** 2))))
    return {
        "wind_error_second_half_mps": float(np.sqrt(np.mean(err[half] ** 2))),
        "theta_true": theta_true.round(4).tolist(),
        "theta_end": x[-1, :, 2].round(4).tolist(),
        "valid_fraction": float(valid[alive].mean()),
        "first_valid_s": [float(t[np.argmax(c)]) if c.any() else None for c in valid.T],
        "cross_track_error_of_theta_fit_u_by_tilt_rate_radps": cross,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mismatch", type=float, default=0.1)
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--save", type=Path, default=None, help="write the log as .npz")
    args = ap.parse_args(argv)
    _patch()
    over = {"seed": args.seed, "physics.model_mismatch": args.mismatch,
            "mission.duration_s": args.duration_s}  # fmt: skip
    res = run_mission(load_scenario(args.scenario, over))
    f = PLANTS[-1].mismatch.factors
    theta_true = np.sqrt(f[:, 0] / f[:, 1])  # √(β₀/β), β = c f_drag / (m f_mass)
    arr = {k: np.array(v) for k, v in LOG.items()}
    out = {"wind_estimate_error_mps": res.extra["wind_estimate_error_mps"]}
    out.update(summary(arr, theta_true, args.duration_s))
    if args.save:
        np.savez(args.save, theta_true=theta_true, **arr)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
