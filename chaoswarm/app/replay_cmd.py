"""What ``chaoswarm run`` writes beside result.json, and the ``chaoswarm replay`` command.

``run`` flies the mission through a :class:`~chaoswarm.app.series.SeriesRecorder`, then
writes ``series.npz`` always, the geographic files when the territory has an origin
(:mod:`chaoswarm.app.gis`), and on request the animation (``--animate``) and a rerun
recording (``--rerun``). ``chaoswarm replay RUN_DIR`` renders the last two afterwards
from the saved ``series.npz``. Heavy imports (pyproj, matplotlib, ffmpeg, rerun) stay
inside the functions that need them.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from chaoswarm.core.errors import ChaoswarmError
from chaoswarm.core.files import ResultExistsError

#: The message of a missing rerun-sdk: one line naming the extra.
RERUN_MISSING = "--rerun needs rerun-sdk: pip install 'chaoswarm[viz]'"


def add_visual_options(p: argparse.ArgumentParser, *, also: bool) -> None:
    """``--animate [mp4|gif]`` and ``--rerun FILE.rrd``, for ``run`` (``also``) and ``replay``."""
    animate = "also write replay.mp4 (default)" if also else "write RUN_DIR/replay.mp4 (default)"
    write = "also write" if also else "write"
    p.add_argument(
        "--animate",
        nargs="?",
        const="mp4",
        choices=("mp4", "gif"),
        help=f"{animate} or replay.gif",
    )
    p.add_argument("--rerun", metavar="FILE.rrd", help=f"{write} a rerun recording (extra [viz])")


def require_rerun() -> None:
    """Raise ChaoswarmError (exit 2) when rerun-sdk is not installed."""
    try:
        import rerun  # noqa: F401
    except ImportError:
        raise ChaoswarmError(RERUN_MISSING) from None


def recording_factory(kind: Any) -> tuple[Any, list[Any]]:
    """A plant factory for ``run_mission`` that wraps the plant of ``kind`` in a recorder."""
    from chaoswarm.app.series import SeriesRecorder
    from chaoswarm.mission.loop import load_plant_factory

    inner = load_plant_factory(kind)
    recorders: list[SeriesRecorder] = []

    def factory(spec: Any) -> SeriesRecorder:
        recorders.append(SeriesRecorder(inner(spec)))
        return recorders[-1]

    return factory, recorders


def geo_block(scenario: Any) -> dict[str, Any] | None:
    """result.json's ``geo`` block (origin and PROJ string), or None for a run off the globe."""
    origin = scenario.territory.origin_lat_lon
    if origin is None:
        return None
    from chaoswarm.mission.geo import aeqd_crs

    out: dict[str, Any] = {"origin_lat_lon": list(origin), "crs": aeqd_crs(*origin)}
    if scenario.territory.geojson is not None:
        out["geojson"] = scenario.territory.geojson
    return out


def check_targets(
    out: Path, animate: str | None, rerun: str | None, force: bool
) -> tuple[Path | None, Path | None]:
    """The animation and rerun paths, checked before any work: never overwrite silently."""
    if rerun is not None:
        require_rerun()
    anim = out / f"replay.{animate}" if animate else None
    rrd = Path(rerun) if rerun else None
    for p in (anim, rrd):
        if p is not None and p.exists() and not force:
            raise ResultExistsError(
                f"{p} exists; refusing to overwrite a finished result (use --force)"
            )
    return anim, rrd


def prepare_run(out: Path, plant: Any, args: argparse.Namespace) -> tuple[Any, list[Any]]:
    """Check ``run``'s extra targets before flying; the recording plant factory and its recorders."""
    check_targets(out, args.animate, args.rerun, args.force)
    return recording_factory(plant)


def write_run(
    out: Path, result: Any, recorder: Any, setup: Any, args: argparse.Namespace
) -> list[str]:
    """result.json (with the ``geo`` block) and everything :func:`write_run_outputs` writes."""
    from chaoswarm.core.files import write_json_atomic

    doc = result.to_json()
    geo = geo_block(setup.scenario)
    if geo is not None:
        doc["geo"] = geo
    write_json_atomic(out / "result.json", doc, overwrite=args.force)
    return write_run_outputs(
        out, result, recorder, setup, animate=args.animate, rerun=args.rerun, overwrite=args.force
    )


def write_run_outputs(
    out: Path,
    result: Any,
    recorder: Any,
    setup: Any,
    *,
    animate: str | None = None,
    rerun: str | None = None,
    overwrite: bool = False,
) -> list[str]:
    """series.npz, the GIS files, and on request the animation and the rerun file; lines to print."""
    from chaoswarm.app.gis import write_gis
    from chaoswarm.app.series import build_series, save_series

    s = build_series(result, recorder, setup, geo_block(setup.scenario))
    save_series(out / "series.npz", s, overwrite=overwrite)
    lines = [f"wrote {out}/series.npz"]
    gis = write_gis(out, s, overwrite=overwrite)
    if gis:
        lines.append("wrote " + ", ".join(str(p) for p in gis))
    lines += visuals(out, s, animate, rerun, overwrite)
    return lines


def visuals(
    out: Path, s: Any, animate: str | None, rerun: str | None, overwrite: bool
) -> list[str]:
    lines = []
    if animate:
        from chaoswarm.app.animate import render

        st = render(s, out / f"replay.{animate}", animate, overwrite=overwrite)
        lines.append(
            f"wrote {st.path} ({st.frames} frames, {st.video_s:.1f} s at ×{st.speedup:.0f}, "
            f"rendered in {st.wall_s:.1f} s)"
        )
    if rerun:
        from chaoswarm.app.rerun_log import log_run

        path = log_run(s, Path(rerun), overwrite=overwrite)
        lines.append(f"wrote {path}")
    return lines


__all__ = [
    "RERUN_MISSING",
    "check_targets",
    "geo_block",
    "prepare_run",
    "recording_factory",
    "require_rerun",
    "visuals",
    "write_run",
    "write_run_outputs",
]
