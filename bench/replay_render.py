"""Render times of the replays (docs/benchmarks.md, "Replay rendering").

``python bench/replay_render.py [SCENARIO ...]`` (default: paper sar_valley sitl_wind) flies
each scenario in ``scenarios/`` through the series recorder, then renders replay.mp4 and
replay.gif and writes a rerun recording into a temporary folder, printing the wall times.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from chaoswarm.app.animate import render
from chaoswarm.app.replay_cmd import geo_block, recording_factory
from chaoswarm.app.series import build_series
from chaoswarm.mission.draw import prepare
from chaoswarm.mission.loop import run_mission
from chaoswarm.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def main(names: list[str]) -> None:
    out = Path(tempfile.mkdtemp(prefix="replay_render_"))
    for name in names:
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        setup = prepare(sc, sc.seed)
        factory, recs = recording_factory(sc.mission.plant)
        t0 = time.perf_counter()
        res = run_mission(sc, setup=setup, plant_factory=factory)
        t_run = time.perf_counter() - t0
        t0 = time.perf_counter()
        s = build_series(res, recs[0], setup, geo_block(sc))
        t_series = time.perf_counter() - t0
        print(
            f"{name}: {sc.mission.plant.value}, {res.duration_s:g} s, {s.n_drones} drones; "
            f"mission {t_run:.1f} s, series {t_series:.2f} s",
            flush=True,
        )
        for fmt in ("mp4", "gif"):
            st = render(s, out / f"{name}.{fmt}", fmt)
            size = os.path.getsize(st.path) / 1e6
            print(
                f"  {fmt}: {st.frames} frames, {st.video_s:.1f} s of video (x{st.speedup:.0f}), "
                f"rendered in {st.wall_s:.1f} s wall, {st.cpu_s:.1f} s CPU, {size:.2f} MB",
                flush=True,
            )
        try:
            from chaoswarm.app.rerun_log import log_run
        except ImportError:
            continue
        t0 = time.perf_counter()
        p = log_run(s, out / f"{name}.rrd")
        print(f"  rrd: {time.perf_counter() - t0:.2f} s, {os.path.getsize(p) / 1e6:.1f} MB")
    print(f"files in {out}")


if __name__ == "__main__":
    main(sys.argv[1:] or ["paper", "sar_valley", "sitl_wind"])
