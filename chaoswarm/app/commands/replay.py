"""``chaoswarm replay RUN_DIR``: render a saved run again (animation, rerun recording)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from chaoswarm.app.replay_cmd import add_visual_options, check_targets, visuals
from chaoswarm.core.errors import ChaoswarmError


def add_replay(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir", help="a folder written by chaoswarm run (with series.npz)")
    add_visual_options(p, also=False)
    p.add_argument("--force", action="store_true", help="overwrite an existing replay file")


def handle_replay(args: argparse.Namespace) -> int:
    """``chaoswarm replay``: the animation and/or rerun file of a saved run."""
    from chaoswarm.app.series import load_series

    out = Path(args.run_dir)
    if not args.animate and not args.rerun:
        raise ChaoswarmError(
            "replay: nothing to do: give --animate [mp4|gif] and/or --rerun FILE.rrd"
        )
    if not out.is_dir():
        raise ChaoswarmError(f"{out}: not a run folder")
    check_targets(out, args.animate, args.rerun, args.force)
    s = load_series(out / "series.npz")
    for line in visuals(out, s, args.animate, args.rerun, args.force):
        sys.stdout.write(line + "\n")
    return 0
