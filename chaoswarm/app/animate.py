"""An animated replay of a run (replay.mp4 or replay.gif) from its :class:`RunSeries`.

The frame shows the territory and its obstacles, the coverage filling in, each drone with
its heading and a short trail, the clock and the coverage; on the physics plant also the
reported positions next to the true ones and the mean wind as an arrow.

Bounded cost: the video plays the mission at least :data:`MIN_SPEEDUP` times faster than
real time and never runs longer than :data:`MAX_VIDEO_S` (a 30 min mission becomes 60 s).
Frames are drawn by blitting on a pre-rendered background (matplotlib's Agg canvas), so a
frame costs a few milliseconds; mp4 goes through the ffmpeg that the imageio-ffmpeg wheel
bundles, GIF through Pillow.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chaoswarm.app.series import RunSeries
from chaoswarm.core.files import atomic_write

MAX_VIDEO_S = 60.0  #: the longest video, s
MIN_SPEEDUP = 4.0  #: mission seconds per video second, at least
TRAIL_S = 20.0  #: mission seconds of trail behind each drone
FORMATS = ("mp4", "gif")


@dataclass(frozen=True, slots=True)
class RenderStats:
    """What a render produced."""

    path: Path
    frames: int
    fps: float
    video_s: float  #: length of the video, s
    speedup: float  #: mission seconds per video second
    wall_s: float  #: time the render took, s
    cpu_s: float  #: CPU time of this process and the ffmpeg it ran, s (load-independent)


def frame_ticks(s: RunSeries, fps: float) -> tuple[np.ndarray, float]:
    """Tick index of every frame and the speed-up, within the bounds above."""
    duration = float(s.t_s[-1] - s.t_s[0])
    speedup = max(MIN_SPEEDUP, duration / MAX_VIDEO_S)
    n_frames = max(2, math.floor(duration / speedup * fps) + 1)
    t = s.t_s[0] + np.arange(n_frames) * speedup / fps
    ticks = np.searchsorted(s.t_s, np.minimum(t, s.t_s[-1]) - 1e-9)
    return np.clip(ticks, 0, s.n_ticks - 1), speedup


def _coverage_codes(s: RunSeries, k: int) -> np.ndarray:
    """(ny, nx) 0 unscanned free, 1 scanned (true and claimed), 2 claimed only, 3 true only, -1 not free."""
    claimed = s.coverage_at(k)
    code = np.where(claimed, 1, 0)
    if s.first_scan_true is not None:
        true = s.coverage_at(k, true=True)
        code = np.where(claimed & ~true, 2, code)
        code = np.where(true & ~claimed, 3, code)
    return np.where(s.free, code, -1)


class _StatusText:
    """The clock, coverage and wind lines, drawn with Pillow into the frame's top-right corner.

    A matplotlib text draw costs 10-20 ms a frame, more than everything else together; a
    Pillow draw of the same lines costs well under one.
    """

    #: the widest line the status can have, for the size of its patch
    WIDEST = "coverage 100.0%  true 100.0%"

    def __init__(self, w_px: int, lines: int, size_px: int = 13) -> None:
        import matplotlib
        from PIL import ImageFont

        self.font = ImageFont.truetype(
            str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSansMono.ttf"), size_px
        )
        self.h = (size_px + 4) * lines + 4
        self.w = int(self.font.getlength(self.WIDEST)) + 6
        self.x0 = w_px - self.w - 8

    def paint(self, screen: np.ndarray, text: str) -> None:
        from PIL import Image, ImageDraw

        patch = Image.new("RGBA", (self.w, self.h), (255, 255, 255, 255))
        ImageDraw.Draw(patch).multiline_text(
            (self.w - 2, 2),
            text,
            fill=(0, 0, 0, 255),
            font=self.font,
            anchor="ra",
            align="right",
            spacing=4,
        )
        screen[4 : 4 + self.h, self.x0 : self.x0 + self.w] = np.asarray(patch)


def _coverage_layers(s: RunSeries, fig, ax) -> tuple[np.ndarray, np.ndarray]:
    """The drawn background blended with each coverage colour, and each pixel's cell.

    Returns ``layers`` (4 · H · W,) uint32 RGBA (background, scanned, claimed only, true
    only, one after the other) and ``pix_cell`` (H · W,) the flat cell index under each
    pixel, −1 where the pixel is off the grid or outside the free territory.
    """
    import shapely

    bg = np.asarray(fig.canvas.buffer_rgba()).copy()
    h, w = bg.shape[:2]
    cols, rows = np.meshgrid(np.arange(w) + 0.5, h - (np.arange(h) + 0.5))
    xy = ax.transData.inverted().transform(np.column_stack([cols.ravel(), rows.ravel()]))
    ny, nx = s.free.shape
    ix = np.floor((xy[:, 0] - s.grid_origin_m[0]) / s.cell_size_m).astype(np.int64)
    iy = np.floor((xy[:, 1] - s.grid_origin_m[1]) / s.cell_size_m).astype(np.int64)
    on = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    rings = s.rings()
    poly = shapely.Polygon(rings[0], rings[1:])
    on[on] = shapely.contains_xy(poly, xy[on, 0], xy[on, 1])
    for cx, cy, r in s.obstacles:  # obstacles stay their own colour
        on &= (xy[:, 0] - cx) ** 2 + (xy[:, 1] - cy) ** 2 > r * r
    pix_cell = np.where(on, iy * nx + ix, -1)
    alpha = 0.75
    layers = [bg]
    for rgb in ((127, 201, 127), (253, 174, 97), (199, 233, 192)):
        out = bg.astype(np.float32)
        out[..., :3] = (1 - alpha) * out[..., :3] + alpha * np.array(rgb, np.float32)
        layers.append(out.round().astype(np.uint8))
    stacked = np.stack(layers).reshape(-1, 4)
    return np.ascontiguousarray(stacked).view(np.uint32)[:, 0], pix_cell


class _Scene:
    """The figure of a replay: static map drawn once, moving artists drawn per frame."""

    def __init__(self, s: RunSeries, size_px: tuple[int, int], speedup: float) -> None:
        import matplotlib

        matplotlib.use("Agg")  # no display; the caller may not have one
        import matplotlib.pyplot as plt

        self.s = s
        self.plt = plt
        self.fig = plt.figure(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
        self.ax = self.fig.add_axes((0.02, 0.02, 0.96, 0.88))
        self._draw_static(speedup, small=size_px[0] < 800)
        self._add_artists()
        self.fig.canvas.draw()
        self.layers, pix_cell = _coverage_layers(s, self.fig, self.ax)
        self.screen = np.asarray(self.fig.canvas.buffer_rgba())  # the canvas' pixels, in place
        self.flat_screen = self.screen.reshape(-1, 4).view(np.uint32)[:, 0]
        self.n_pix = pix_cell.shape[0]
        self.in_pix = np.flatnonzero(pix_cell >= 0)
        self.in_cell = pix_cell[self.in_pix]
        small = size_px[0] < 800  # the gif
        self.status = _StatusText(
            size_px[0], 3 if self.wind is not None else 2, 11 if small else 13
        )
        self.trail_ticks = max(1, round(TRAIL_S / s.meta["tick_s"]))

    def _draw_static(self, speedup: float, small: bool) -> None:
        from matplotlib.patches import Circle, Polygon

        s, ax, fig = self.s, self.ax, self.fig
        ax.set_aspect("equal")
        ax.set_axis_off()
        rings = s.rings()
        (x0, y0), (x1, y1) = rings[0].min(axis=0), rings[0].max(axis=0)
        self.span = max(x1 - x0, y1 - y0)
        self.corner = (x1 - 0.08 * self.span, y1 - 0.08 * self.span)  # the wind arrow's place
        pad = 0.03 * self.span
        ax.set_xlim(x0 - pad, x1 + pad)
        ax.set_ylim(y0 - pad, y1 + pad)
        ax.add_patch(Polygon(rings[0], closed=True, fc="#f4f4f0", ec="black", lw=1.2, zorder=0))
        for r in rings[1:]:
            ax.add_patch(Polygon(r, closed=True, fc="#d0d0d0", ec="black", lw=0.8, hatch="//"))
        for cx, cy, r in s.obstacles:
            ax.add_patch(Circle((cx, cy), r, fc="#8a6d4b", ec="black", lw=0.6, zorder=3))
        m = s.meta
        title = f"{m['scenario']} · {m['mode']} · {m['plant']} plant · seed {m['seed']}"
        fig.text(0.02, 0.96, title, fontsize=9 if small else 11, weight="bold")
        legend = "green: scanned"
        if s.pos_reported is not None:
            legend += "  orange: claimed only  pale: true only  ○ reported ● true"
        legend += f"  ×{speedup:.0f} real time"
        fig.text(0.02, 0.925, legend, fontsize=6 if small else 8, color="#444")

    def _add_artists(self) -> None:
        from matplotlib.collections import LineCollection

        s, ax, n = self.s, self.ax, self.s.n_drones
        z = np.zeros(n)
        colors = self.plt.get_cmap("tab10")(np.arange(n) % 10)
        arrow = dict(angles="xy", scale_units="xy", animated=True)
        self.trails = LineCollection([], colors=colors, linewidths=1.0, alpha=0.7, zorder=4)
        self.trails.set_animated(True)
        ax.add_collection(self.trails)
        self.dots = ax.scatter(z, z, s=28, c=colors, ec="black", lw=0.5, zorder=6, animated=True)
        scale = 1.0 / (0.04 * self.span)  # a heading arrow is 4 % of the map
        self.arrows = ax.quiver(
            z, z, z + 1, z, color=colors, scale=scale, width=0.004, zorder=7, **arrow
        )
        self.animated = [self.trails, self.dots, self.arrows]
        self.reported = self.wind = None
        if s.pos_reported is not None:
            self.reported = ax.scatter(
                z, z, s=40, facecolors="none", edgecolors=colors, lw=1.0, zorder=5, animated=True
            )
            self.animated.append(self.reported)
        if s.wind_true is not None:
            wx, wy = self.corner
            self.wind = ax.quiver(
                [wx], [wy], [0.0], [0.0], color="#1f78b4", scale=1.0 / (0.01 * self.span),
                width=0.006, zorder=8, **arrow,
            )  # fmt: skip
            self.animated.append(self.wind)

    def frame(self, k: int) -> np.ndarray:
        """The RGBA frame (H, W, 4) at tick ``k``; a view of the canvas, valid until the next."""
        s = self.s
        # The coverage, painted straight into the canvas: each pixel picks its cell's code
        # from the pre-blended layers (background, scanned, claimed only, true only).
        self.flat_screen[:] = self.layers[: self.n_pix]
        code = np.maximum(_coverage_codes(s, k).ravel(), 0)
        self.flat_screen[self.in_pix] = self.layers[code[self.in_cell] * self.n_pix + self.in_pix]
        p = s.pos_true[k, :, :2]
        a = max(0, k - self.trail_ticks)
        seg = s.pos_true[a : k + 1 : max(1, (k - a) // 40), :, :2]  # at most ~40 segments
        self.trails.set_segments([np.vstack([seg[:, i], p[i]]) for i in range(s.n_drones)])
        self.dots.set_offsets(p)
        self.dots.set_sizes(np.where(s.active[k], 28, 10))
        self.arrows.set_offsets(p)
        self.arrows.set_UVC(np.cos(s.heading_rad[k]), np.sin(s.heading_rad[k]))
        if self.reported is not None:
            self.reported.set_offsets(s.pos_reported[k])
        t, dur = float(s.t_s[k]), float(s.t_s[-1])
        text = f"t {int(t // 60):02d}:{t % 60:04.1f} / {int(dur // 60):02d}:{dur % 60:04.1f}"
        text += f"\ncoverage {100 * s.coverage[k]:5.1f}%"
        if s.true_coverage is not None:
            text += f"  true {100 * s.true_coverage[k]:5.1f}%"
        if self.wind is not None:
            we, wn = s.wind_true[k]
            self.wind.set_UVC([we], [wn])
            text += f"\nwind {math.hypot(we, wn):4.1f} m/s"
        for art in self.animated:
            self.ax.draw_artist(art)
        self.status.paint(self.screen, text)
        return self.screen

    def close(self) -> None:
        self.plt.close(self.fig)


def _write_mp4(tmp: Path, frames, size_px: tuple[int, int], fps: float) -> None:
    import imageio_ffmpeg

    gen = imageio_ffmpeg.write_frames(
        str(tmp),
        size_px,
        pix_fmt_in="rgba",
        fps=fps,
        codec="libx264",
        quality=6,
        macro_block_size=16,
        ffmpeg_log_level="error",
        output_params=["-f", "mp4"],  # the temporary name has no .mp4 to guess from
    )
    gen.send(None)
    try:
        for f in frames:
            gen.send(f)
    finally:
        gen.close()


def _write_gif(tmp: Path, frames, fps: float) -> None:
    from PIL import Image

    imgs = [
        Image.fromarray(f[..., :3]).convert("P", palette=Image.Palette.ADAPTIVE, colors=64)
        for f in frames
    ]
    imgs[0].save(
        tmp, format="GIF", save_all=True, append_images=imgs[1:], duration=round(1000 / fps), loop=0
    )


def render(
    s: RunSeries,
    path: Path,
    fmt: str = "mp4",
    *,
    overwrite: bool = False,
    fps: float | None = None,
) -> RenderStats:
    """Render the replay of ``s`` to ``path`` (mp4 or gif), atomically.

    Parameters
    ----------
    s
        The run's series.
    path
        Output file; an existing one is kept unless ``overwrite``.
    fmt
        ``"mp4"`` (H.264, 960 × 720) or ``"gif"`` (640 × 480, fewer frames per second).
    fps
        Frames per second of the video; default 15 (mp4) or 10 (gif).
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS}, not {fmt!r}")
    wall0, cpu0 = time.perf_counter(), _cpu_s()
    fps = float(fps or (15.0 if fmt == "mp4" else 10.0))
    size = (960, 720) if fmt == "mp4" else (640, 480)
    ticks, speedup = frame_ticks(s, fps)
    scene = _Scene(s, size, speedup)
    frames = (scene.frame(int(k)) for k in ticks)
    try:
        if fmt == "mp4":
            atomic_write(
                Path(path), lambda p: _write_mp4(p, frames, size, fps), overwrite=overwrite
            )
        else:
            atomic_write(Path(path), lambda p: _write_gif(p, frames, fps), overwrite=overwrite)
    finally:
        scene.close()
    return RenderStats(
        path=Path(path),
        frames=len(ticks),
        fps=fps,
        video_s=len(ticks) / fps,
        speedup=speedup,
        wall_s=time.perf_counter() - wall0,
        cpu_s=_cpu_s() - cpu0,
    )


def _cpu_s() -> float:
    """User + system CPU seconds of this process and of its finished children (ffmpeg)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


__all__ = ["FORMATS", "MAX_VIDEO_S", "MIN_SPEEDUP", "RenderStats", "frame_ticks", "render"]
