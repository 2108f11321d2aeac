"""The multi-seed tables of docs/sitl.md, regenerated on the current code (one command).

Not a speed benchmark. Each table is a pair of functions: the missions it needs
(``_jobs_NAME``) and its Markdown rows from their figures (``_rows_NAME``). The missions of
all requested tables are flown once each (a mission shared by two tables is not flown
twice), in a process pool, and every table is printed as Markdown rows.

Tables (sections of docs/sitl.md):

* ``gnss_spread``: "Why GNSS noise raises true coverage": sitl_wind, link latency 0.1 s,
  seeds 0-39, gnss.sigma_m 0 and 6 m, as flown / neighbour guard off / geofence off.
* ``turn_rate``: "What the physics changes", turn rate: commanded (the engine's heading,
  before the uplink and the guards) against flown turn rate per 0.1-s tick; RMS track
  error over all samples and in steady flight, sitl_calm and sitl_wind seeds 0-19.
* ``obstacle_guard``: obstacle hits with the guard off (sitl_calm, sitl_wind, seeds 0-4)
  and with it on (every guarded mission of ``geofence``).
* ``geofence``: fence off -> on: sitl_wind, sitl_calm seeds 0-19; lshape and
  dense_obstacles on the physics plant seeds 0-5 (60 s).
* ``truth``: claimed / true / falsely claimed / redundancy, sitl_calm and sitl_wind seeds
  0-19, and the same seeds on the grid plant.
* ``links``: link loss, longest uplink gap, redirect windows missed, sitl_wind seeds 0-4.
* ``telemetry``: reporting ticks and reported - true position, sitl_wind seeds 0-19.
* ``neighbour``: neighbour guard off -> on, sitl_calm and sitl_wind seeds 0-29.
* ``collisions``: drone-drone collisions in the default missions of ``neighbour``.

Every mission is 60 s. Closest approaches are ``min_separation_m`` (true 3-D distance at
the 10-Hz tick boundaries).

Usage::

    python bench/sitl_tables.py                      # every table, 2 workers
    python bench/sitl_tables.py --table geofence truth --jobs 1
    python bench/sitl_tables.py --json runs/tables.json   # keep every mission's figures
    python bench/sitl_tables.py --from-json runs/tables.json --table links   # re-print only
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from chaoswarm.core.angles import wrap_angle
from chaoswarm.core.files import write_text_atomic
from chaoswarm.mission.loop import load_plant_factory, run_mission
from chaoswarm.mission.scenario import PlantKind, load_scenario

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 60.0
SITL = ("sitl_calm", "sitl_wind")

#: a mission: (scenario name, seed, overrides as sorted (key, value) pairs)
Job = tuple[str, int, tuple[tuple[str, Any], ...]]
Figures = dict[str, Any]


def job(name: str, seed: int, **over: Any) -> Job:
    """A mission of scenarios/NAME.toml at ``seed``; ``over`` keys use '__' for '.'."""
    return (name, seed, tuple(sorted((k.replace("__", "."), v) for k, v in over.items())))


def _turn_rates(log: Any, sent: list[Any], tick_s: float) -> tuple[list[float], list[float]]:
    """|commanded| (the engine's heading) and |flown| ground-track rate (deg/s) per tick.

    Samples: drones flying faster than 1 m/s (true and commanded, at both ticks) after 2 s,
    the track error's samples. ``sent[k]`` is the command sent at the tick of ``log.t[k]``.
    """
    flown = np.arctan2(log.vel[..., 1], log.vel[..., 0])
    speed = np.hypot(log.vel[..., 0], log.vel[..., 1])
    ok = log.alive & (speed > 1.0) & (log.cmd_speed > 1.0) & (log.t[:, None] >= 2.0)
    ok = ok[1:] & ok[:-1]
    eng = np.asarray(sent)
    n = min(len(eng) - 1, len(ok))
    cmd = np.abs(wrap_angle(np.diff(eng, axis=0)))[:n][ok[:n]]
    fly = np.abs(wrap_angle(np.diff(flown, axis=0)))[ok]
    return (np.degrees(cmd) / tick_s).tolist(), (np.degrees(fly) / tick_s).tolist()


def fly(j: Job) -> Figures:
    """Fly one mission; its summary figures, crash events and (physics) turn rates."""
    name, seed, over = j
    scn = load_scenario(
        ROOT / "scenarios" / f"{name}.toml",
        {"seed": seed, "mission.duration_s": DURATION_S, **dict(over)},
    )
    plants: list[Any] = []
    base = load_plant_factory(scn.mission.plant)

    sent: list[Any] = []

    def factory(spec: Any) -> Any:
        plant = base(spec)
        step = plant.step

        def recorded(commands: Any, dt_s: float) -> Any:
            sent.append(np.array(commands.heading_rad, float))
            return step(commands, dt_s)

        plant.step = recorded  # the engine's headings, before the uplink and the guards
        plants.append(plant)
        return plant

    r = run_mission(scn, plant_factory=factory)
    out: Figures = {"coverage": float(r.coverage), "redundancy": float(r.redundancy)}
    out |= {k: float(v) for k, v in r.extra.items() if isinstance(v, (int, float))}
    out["crash"] = [
        (float(e.t_s), int(e.drone), str(e.detail.get("reason")))
        for e in r.events
        if e.kind == "crash"
    ]
    if scn.mission.plant is PlantKind.PHYSICS and hasattr(plants[0], "tick_log"):
        turns = _turn_rates(plants[0].tick_log(), sent, scn.mission.tick_s)
        out["turn_cmd"], out["turn_fly"] = turns
    return out


# -- small formatting helpers ----------------------------------------------------------------
def ms(v: Any, d: int = 3, unit: str = "") -> str:
    """Mean ± sd (ddof 1) with ``d`` decimals."""
    a = np.asarray(v, float)
    return f"{a.mean():.{d}f} ± {a.std(ddof=1):.{d}f}{unit}"


def rng(v: Any, d: int = 3) -> str:
    """min–max."""
    a = np.asarray(v, float)
    return f"{a.min():.{d}f}–{a.max():.{d}f}"


def crashes(f: Figures, reason: str) -> list[tuple[float, int, str]]:
    return [c for c in f["crash"] if c[2] == reason]


def seeds_of(name: str, n: int, **over: Any) -> list[Job]:
    return [job(name, s, **over) for s in range(n)]


# -- the tables --------------------------------------------------------------------------------
GNSS_VARIANTS = {
    "as flown": {},
    "neighbour guard off": {"autopilot__neighbour_guard": False},
    "geofence off": {"autopilot__geofence": False},
}


def _gnss_job(sigma: float, variant: str, seed: int) -> Job:
    over = {"gnss__sigma_m": sigma, "link__latency_s": 0.1, **GNSS_VARIANTS[variant]}
    return job("sitl_wind", seed, **over)


GNSS_SEEDS = range(40)  #: 3 seeds (0-2) until 2026-12-17


def _jobs_gnss_spread() -> list[Job]:
    return [_gnss_job(s, v, k) for v in GNSS_VARIANTS for s in (0.0, 6.0) for k in GNSS_SEEDS]


def _rows_gnss_spread(res: dict[Job, Figures]) -> list[str]:
    out = [
        "| σ (m) | variant | true cov. | claimed cov. | closest approach (m) "
        "| neighbour-guard steps | geofence steps | true cov. at seeds 0-2 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rise, per_seed = [], {}
    for v in GNSS_VARIANTS:
        tc = {}
        for s in (0.0, 6.0):
            f = [res[_gnss_job(s, v, k)] for k in GNSS_SEEDS]
            mean = {k: np.mean([x[k] for x in f]) for k in f[0] if not isinstance(f[0][k], list)}
            tc[s] = np.array([x["true_coverage"] for x in f]) * 100
            first = "/".join(f"{x:.1f}" for x in tc[s][:3])
            out.append(
                f"| {s:g} | {v} | {ms(tc[s], 1, ' %')} | {mean['coverage'] * 100:.1f} % "
                f"| {mean['min_separation_m']:.1f} | {mean['neighbour_guard_steps']:.0f} "
                f"| {mean['geofence_steps']:.0f} | {first} % |"
            )
        d = per_seed[v] = tc[6.0] - tc[0.0]  # the same seed's draw (territory, launch) at both σ
        rise.append(f"{v}: {_mean_se(d)} pp (higher in {int((d > 0).sum())} of {d.size}, {_p(d)})")
    base = per_seed["as flown"]
    less = [f"{v}: {_mean_se(base - per_seed[v])} pp ({_p(base - per_seed[v])})" for v in RISE_OF]
    return [
        *out,
        "",
        "rise σ 6 − 0 m, mean ± s.e. over seeds: " + "; ".join(rise),
        "",
        "the rise as flown minus the rise with one factor off: " + "; ".join(less),
    ]


RISE_OF = ("neighbour guard off", "geofence off")


def _mean_se(d: Any) -> str:
    return f"{np.mean(d):+.1f} ± {np.std(d, ddof=1) / np.sqrt(len(d)):.1f}"


def _p(d: Any) -> str:
    """Wilcoxon signed-rank p of the paired differences ``d``."""
    return f"Wilcoxon p = {stats.wilcoxon(d).pvalue:.2g}" if np.any(np.asarray(d) != 0) else "all 0"


def _jobs_turn_rate() -> list[Job]:
    return seeds_of("sitl_calm", 20) + seeds_of("sitl_wind", 20)


def _rows_turn_rate(res: dict[Job, Figures]) -> list[str]:
    out = ["| scenario (seeds 0-19) | turn rate commanded p50/p90/p99/max | flown p50/p90/p99/max "
           "| track error, all samples (RMS, per mission) | steady flight |",
           "|---|---|---|---|---|"]  # fmt: skip
    for name in SITL:
        f = [res[j] for j in seeds_of(name, 20)]
        cmd = np.concatenate([x["turn_cmd"] for x in f])
        fl = np.concatenate([x["turn_fly"] for x in f])
        pct = lambda a: "/".join(f"{q:.0f}" for q in (*np.percentile(a, [50, 90, 99]), a.max()))
        alls = [x["track_error_all_deg"] for x in f]
        steady = [x["track_error_deg"] for x in f]
        out.append(
            f"| {name} | {pct(cmd)}°/s | {pct(fl)}°/s | {ms(alls, 1, '°')} ({rng(alls, 1)}°) "
            f"| {ms(steady, 2, '°')} |"
        )
    return out


def _jobs_obstacle_guard() -> list[Job]:
    off = [j for n in SITL for j in seeds_of(n, 5, autopilot__obstacle_guard=False)]
    return off + _jobs_geofence()


def _rows_obstacle_guard(res: dict[Job, Figures]) -> list[str]:
    off = [res[j] for n in SITL for j in seeds_of(n, 5, autopilot__obstacle_guard=False)]
    on = [res[j] for j in _jobs_geofence()]
    drones = sum(len(crashes(f, "obstacle")) for f in off)
    missions = sum(bool(crashes(f, "obstacle")) for f in off)
    hits_on = sum(len(crashes(f, "obstacle")) for f in on)
    steps = [f["guard_steps"] for f in on]
    return [
        "| obstacle guard | missions | drones that hit a disc | missions with a hit | guard_steps |",
        "|---|---|---|---|---|",
        f"| off (sitl_calm, sitl_wind, seeds 0-4) | {len(off)} | {drones} | {missions} | 0 |",
        f"| on (every mission of the geofence table) | {len(on)} | {hits_on} "
        f"| {sum(bool(crashes(f, 'obstacle')) for f in on)} | {min(steps):.0f}–{max(steps):.0f} |",
    ]


FENCE_CASES = (("sitl_wind", 20, {}), ("sitl_calm", 20, {}),
               ("lshape", 6, {"mission__plant": "physics"}),
               ("dense_obstacles", 6, {"mission__plant": "physics"}))  # fmt: skip


def _fence_jobs(name: str, n: int, over: dict[str, Any], on: bool) -> list[Job]:
    if on:  # the default: the same missions as the other tables'
        return seeds_of(name, n, **over)
    return seeds_of(name, n, autopilot__geofence=False, **over)


def _jobs_geofence() -> list[Job]:
    return [j for c in FENCE_CASES for on in (False, True) for j in _fence_jobs(*c, on)]


def _rows_geofence(res: dict[Job, Figures]) -> list[str]:
    out = ["| scenario | seeds | missions leaving Ω by > 1 m | largest excursion "
           "| `geofence_steps` (on) | true coverage off → on | crashes off / on |",
           "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, n, over in FENCE_CASES:
        off = [res[j] for j in _fence_jobs(name, n, over, False)]
        on = [res[j] for j in _fence_jobs(name, n, over, True)]
        cell = []
        for f in (off, on):
            out_m = {k: x["max_outside_m"] for k, x in enumerate(f) if x["max_outside_m"] > 1.0}
            who = ", ".join(f"{k}: {v:.1f}" for k, v in out_m.items())
            cell.append((len(out_m), f"{max(out_m.values()):.1f} m (seed {who})" if out_m else "0"))
        steps = [x["geofence_steps"] for x in on]
        tc = [np.mean([x["true_coverage"] for x in f]) for f in (off, on)]
        crash = [sum(len(x["crash"]) for x in f) for f in (off, on)]
        out.append(
            f"| {name} | 0–{n - 1} | {cell[0][0]} → **{cell[1][0]}** | {cell[0][1]} → "
            f"**{cell[1][1]}** | {min(steps):.0f}–{max(steps):.0f} | {tc[0]:.3f} → {tc[1]:.3f} "
            f"| {crash[0]} / {crash[1]} |"
        )
    return out


def _jobs_truth() -> list[Job]:
    grid = [j for n in SITL for j in seeds_of(n, 20, mission__plant="grid")]
    return _jobs_turn_rate() + grid


def _rows_truth(res: dict[Job, Figures]) -> list[str]:
    out = ["| scenario (60 s, seeds 0–19, fence on) | claimed | true | falsely claimed "
           "(of free cells) | redundancy | grid plant (coverage, redundancy) |",
           "|---|---|---|---|---|---|"]  # fmt: skip
    for name in SITL:
        f = [res[j] for j in seeds_of(name, 20)]
        g = [res[j] for j in seeds_of(name, 20, mission__plant="grid")]
        claimed = [x["coverage"] for x in f]
        true = [x["true_coverage"] for x in f]
        false = np.array([x["false_claimed"] for x in f]) * 100
        same = all(x["false_claimed"] == 0 and x["coverage"] == x["true_coverage"] for x in f)
        out.append(
            f"| {name} | {rng(claimed)} (mean {np.mean(claimed):.3f}) | "
            f"{'identical' if same else rng(true)} (mean {np.mean(true):.3f}) | "
            f"{rng(false, 2)} % ({false.mean():.2f} % mean) | {ms([x['redundancy'] for x in f], 2)} "
            f"| {rng([x['coverage'] for x in g])}, {ms([x['redundancy'] for x in g], 2)} |"
        )
    return out


def _jobs_telemetry() -> list[Job]:
    return seeds_of("sitl_wind", 20)


def _rows_telemetry(res: dict[Job, Figures]) -> list[str]:
    f = [res[j] for j in _jobs_telemetry()]
    rep = np.mean([x["reporting_fraction"] for x in f]) * 100
    return [
        "| telemetry | reporting ticks | reported − true, mean | p95 |",
        "|---|---|---|---|",
        f"| one nav packet per tick | {rep:.1f} % | {ms([x['report_error_m_mean'] for x in f], 2, ' m')} "
        f"| {np.mean([x['report_error_m_p95'] for x in f]):.2f} m |",
    ]


def _jobs_links() -> list[Job]:
    return seeds_of("sitl_wind", 5)


def _rows_links(res: dict[Job, Figures]) -> list[str]:
    f = [res[j] for j in _jobs_links()]
    up = [x["uplink_loss_measured"] * 100 for x in f]
    gap = [x["uplink_max_gap_s"] for x in f]
    miss = sum(x["redirect_window_miss_rate"] * x["redirect_windows"] for x in f)
    return [
        "| run (60 s) | uplink loss (set 5 %) | downlink loss | longest gap | t_r windows missed |",
        "|---|---|---|---|---|",
        f"| sitl_wind, seeds 0–4 | {rng(up, 1)} % | {f[0]['downlink_loss_measured'] * 100:.1f} % "
        f"(seed 0) | {rng(gap, 2)} s | **{miss:.0f}** ({f[0]['redirect_windows']:.0f} per mission) |",
    ]


def _nbr_jobs(name: str, on: bool) -> list[Job]:
    if on:  # the default: the same missions as the other tables' seeds 0-19
        return seeds_of(name, 30)
    return seeds_of(name, 30, autopilot__neighbour_guard=False)


def _jobs_neighbour() -> list[Job]:
    return [j for n in SITL for on in (False, True) for j in _nbr_jobs(n, on)]


def _rows_neighbour(res: dict[Job, Figures]) -> list[str]:
    out = ["| scenario | guard | missions with a collision | closest pair: min / p10 / median "
           "| missions with a pair < 5 m | true coverage | steady track error "
           "| `neighbour_guard_steps` |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for name in SITL:
        for on in (False, True):
            f = [res[j] for j in _nbr_jobs(name, on)]
            coll = [s for s, x in enumerate(f) if crashes(x, "collision")]
            sep = np.array([x["min_separation_m"] for x in f])
            steps = np.array([x["neighbour_guard_steps"] for x in f])
            steps_s = f"{steps.min():.0f}–{steps.max():.0f} (median {np.median(steps):.0f})"
            coll_s = f"{len(coll)}" + (f" (seeds {', '.join(map(str, coll))})" if coll else "")
            out.append(
                f"| {name} | {'on' if on else 'off'} | {coll_s} | {sep.min():.1f} / "
                f"{np.percentile(sep, 10):.1f} / {np.median(sep):.1f} m | {int((sep < 5).sum())} "
                f"| {ms([x['true_coverage'] for x in f])} "
                f"| {ms([x['track_error_deg'] for x in f], 2, '°')} | {steps_s if on else '0'} |"
            )
    return out


def _jobs_collisions() -> list[Job]:
    return _jobs_neighbour() + _jobs_geofence()


def _rows_collisions(res: dict[Job, Figures]) -> list[str]:
    out = ["| missions | flown | with a drone–drone collision (seed: t) | with an obstacle hit "
           "| other crashes |", "|---|---|---|---|---|"]  # fmt: skip
    groups = {f"{n}, seeds 0-29, defaults (guard on)": _nbr_jobs(n, True) for n in SITL} | {
        f"{n}, seeds 0-29, neighbour guard off": _nbr_jobs(n, False) for n in SITL
    }
    for label, jobs in groups.items():
        hits = [(j[1], crashes(res[j], "collision")) for j in jobs]
        coll = [f"{s}: {c[0][0]:.1f} s" for s, c in hits if c]
        obst = sum(bool(crashes(res[j], "obstacle")) for j in jobs)
        other = sum(
            len([c for c in res[j]["crash"] if c[2] not in ("collision", "obstacle")]) for j in jobs
        )
        out.append(
            f"| {label} | {len(jobs)} | {len(coll)} ({'; '.join(coll) or '–'}) | {obst} | {other} |"
        )
    return out


TABLES: dict[str, tuple[Callable[[], list[Job]], Callable[[dict[Job, Figures]], list[str]]]] = {
    name[len("_jobs_") :]: (fn, globals()["_rows_" + name[len("_jobs_") :]])
    for name, fn in list(globals().items())
    if name.startswith("_jobs_")
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--table", nargs="+", choices=sorted(TABLES), default=sorted(TABLES))
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--json", type=Path, help="also write every mission's figures here")
    ap.add_argument("--from-json", type=Path, help="print the tables from a --json file, no flight")
    args = ap.parse_args(argv)
    jobs = sorted({j for t in args.table for j in TABLES[t][0]()}, key=repr)
    if args.from_json:
        saved = json.loads(args.from_json.read_text())
        res = {
            (r.pop("scenario"), r.pop("seed"), tuple(sorted(r.pop("over").items()))): r
            for r in saved
        }
    else:
        t0 = time.perf_counter()
        print(f"{len(jobs)} missions of {DURATION_S:g} s, {args.jobs} workers", file=sys.stderr)
        with ProcessPoolExecutor(args.jobs) as pool:
            res = dict(zip(jobs, pool.map(fly, jobs, chunksize=1), strict=True))
        print(f"flown in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    for t in args.table:
        print(f"\n### {t}\n")
        print("\n".join(TABLES[t][1](res)))
    if args.json:
        rows = [{"scenario": j[0], "seed": j[1], "over": dict(j[2]), **res[j]} for j in jobs]
        write_text_atomic(args.json, json.dumps(rows, default=float), overwrite=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
