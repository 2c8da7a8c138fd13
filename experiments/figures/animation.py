"""An animated GIF of the particle cloud: a window following the car over the map, with truth and estimate.

The run's particle snapshots are subsampled to at most ``max_frames`` frames. Each frame rasterises only the
window's patch of the map and draws the figure once, straight into matplotlib.animation's PillowWriter, so a 60 s
run renders in a few seconds. The GIF is written to a temporary name and renamed into place.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from experiments.figures.map_background import draw_map, load_run_map
from experiments.figures.style import ESTIMATE, PARTICLES, TRUTH, disturbance_colour, run_label, styled
from racesim.render import map_raster

HEADING_TICK_M = 0.25
"""Length of the heading tick drawn from each particle, m."""
POSE_ARROW_M = 0.6
"""Length of the heading line of the true and estimated poses, m."""
TRAIL_S = 4.0
"""The true path of the last this many seconds is drawn behind the car."""
LABEL_HOLD_S = 1.0
"""A disturbance is named on the frames from its start to its end, or to this long after its start."""


PALETTE_COLOURS = 128
PALETTE_SAMPLE_FRAMES = 8


def shared_palette_writer(fps):
    """A matplotlib PillowWriter whose GIF frames all use one palette, taken once from a sample of the frames.

    Pillow would otherwise choose a palette per frame: five times slower for a typical run, larger, and the map's
    greys flicker between frames.
    """
    from matplotlib.animation import PillowWriter
    from PIL import Image

    class SharedPaletteWriter(PillowWriter):
        def finish(self):
            frames = [frame.convert("RGB") for frame in self._frames]
            sample = frames[:: max(1, len(frames) // PALETTE_SAMPLE_FRAMES)]
            width, height = frames[0].size
            montage = Image.new("RGB", (width, height * len(sample)))
            for i, frame in enumerate(sample):
                montage.paste(frame, (0, height * i))
            palette = montage.quantize(colors=PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT)
            self._frames = [frame.quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames]
            super().finish()

    return SharedPaletteWriter(fps=fps)


def frame_indices(count, max_frames):
    """At most ``max_frames`` snapshot indices evenly spaced over ``count`` snapshots, first and last included."""
    return np.unique(np.linspace(0, count - 1, min(count, max_frames)).round().astype(int))


def _heading_segments(poses, length):
    """Line segments ``(N, 2, 2)`` from each pose's position ``length`` along its heading."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    tips = poses[:, :2] + length * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    return np.stack([poses[:, :2], tips], axis=1)


def active_disturbances(disturbances, t):
    """The disturbances to name at time ``t``: started, and not past their end (or :data:`LABEL_HOLD_S`)."""
    return [d for d in disturbances if d["start_s"] <= t <= max(d["end_s"], d["start_s"] + LABEL_HOLD_S)]


@styled
def write_particle_animation(run, path, grid=None, window_m=12.0, max_frames=150, fps=10.0, size_px=480):
    """Write the particle-cloud animation of a run as a GIF.

    Parameters
    ----------
    run : experiments.results.RunResult
        With at least two particle snapshots.
    path : path
        The GIF to write (its folder is created).
    grid : OccupancyGrid, optional
        The run's map; loaded from the manifest when omitted.
    window_m : float
        Width of the view, centred on the true pose, m.
    max_frames : int
    fps : float
        Frames per second of the GIF.
    size_px : int
        Width of the GIF, pixels.

    Returns
    -------
    Path
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    grid = load_run_map(run) if grid is None else grid
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ts = run.timeseries
    indices = frame_indices(len(run.particle_times), max_frames)
    times = run.particle_times[indices]
    rows = np.clip(np.searchsorted(ts["t"], times - 1e-9), 0, len(ts["t"]) - 1)
    truth = np.column_stack([ts["true_x"], ts["true_y"], ts["true_theta"]])
    estimate = np.column_stack([ts["est_x"], ts["est_y"], ts["est_theta"]])
    disturbances = run.events.get("disturbances", [])

    dpi = 100
    title_px = 44
    figure = Figure(figsize=(size_px / dpi, (size_px + title_px) / dpi), dpi=dpi)
    FigureCanvasAgg(figure)
    axes = figure.add_axes((0.0, 0.0, 1.0, size_px / (size_px + title_px)))
    half = window_m / 2
    pixel_m = max(grid.resolution, window_m / size_px) if grid is not None else None

    def window(row):
        return (truth[row, 0] - half, truth[row, 0] + half), (truth[row, 1] - half, truth[row, 1] + half)

    background = draw_map(axes, grid, *window(rows[0]), interpolation="nearest")
    axes.set_axis_off()
    cloud = axes.scatter([], [], s=6, color=PARTICLES, alpha=0.7, lw=0, zorder=8)
    ticks = LineCollection([], colors=PARTICLES, linewidths=0.6, alpha=0.6, zorder=8)
    axes.add_collection(ticks)
    (trail,) = axes.plot([], [], color=TRUTH, lw=1.2, alpha=0.7, zorder=4)
    (truth_dot,) = axes.plot([], [], "o", mfc="none", mec=TRUTH, ms=11, mew=1.8, zorder=6)
    truth_line = LineCollection([], colors=TRUTH, linewidths=2.2, zorder=6)
    axes.add_collection(truth_line)
    (estimate_dot,) = axes.plot([], [], "+", color=ESTIMATE, ms=14, mew=2.0, zorder=7)
    estimate_line = LineCollection([], colors=ESTIMATE, linewidths=1.8, zorder=7)
    axes.add_collection(estimate_line)
    axes.plot([0.04, 0.04 + 2.0 / window_m], [0.04, 0.04], color="black", lw=3, transform=axes.transAxes, zorder=8)
    axes.text(
        0.04 + 1.0 / window_m, 0.055, "2 m", transform=axes.transAxes, ha="center", va="bottom", fontsize=8, zorder=8
    )
    axes.legend(
        handles=[
            Line2D([], [], ls="none", marker="o", color=PARTICLES, ms=4, label="particles"),
            Line2D([], [], ls="none", marker="o", mfc="none", mec=TRUTH, ms=9, mew=1.8, label="truth"),
            Line2D([], [], ls="none", marker="+", color=ESTIMATE, ms=11, mew=2.0, label="estimate"),
        ],
        loc="upper right",
        fontsize=8,
        framealpha=0.85,
    )
    playback = (times[-1] - times[0]) / (len(times) / fps) if len(times) > 1 else 1.0
    title = figure.text(0.5, 1.0 - 6 / (size_px + title_px), "", ha="center", va="top", fontsize=9)
    event = axes.text(0.03, 0.97, "", transform=axes.transAxes, ha="left", va="top", fontsize=8.5, zorder=9)

    def update(frame):
        k, row = indices[frame], rows[frame]
        particles = np.asarray(run.particles[k], dtype=float)
        cloud.set_offsets(particles[:, :2])
        ticks.set_segments(_heading_segments(particles, HEADING_TICK_M))
        recent = (ts["t"] >= times[frame] - TRAIL_S) & (ts["t"] <= ts["t"][row])
        trail.set_data(truth[recent, 0], truth[recent, 1])
        truth_dot.set_data([truth[row, 0]], [truth[row, 1]])
        truth_line.set_segments(_heading_segments(truth[row], POSE_ARROW_M))
        estimate_dot.set_data([estimate[row, 0]], [estimate[row, 1]])
        estimate_line.set_segments(_heading_segments(estimate[row], POSE_ARROW_M))
        x_range, y_range = window(row)
        if background is not None:
            background.set_data(map_raster(grid, x_range, y_range, pixel_m))
            background.set_extent((*x_range, *y_range))
        axes.set_xlim(x_range)
        axes.set_ylim(y_range)
        title.set_text(
            f"{run_label(run)}: t = {times[frame]:5.1f} s\n"
            f"error {ts['error_xy_m'][row]:.2f} m, {ts['convergence_pct'][row]:.0f} % converged "
            f"(played at {playback:.0f}x)"
        )
        active = active_disturbances(disturbances, times[frame])
        event.set_text("  ".join(d["kind"] for d in active))
        event.set_bbox(
            {"facecolor": disturbance_colour(active[0]["kind"]), "alpha": 0.6, "edgecolor": "none"} if active else None
        )

    temporary = path.with_name(f".{path.name}.tmp.gif")  # PillowWriter picks the format from the suffix
    writer = shared_palette_writer(fps)
    try:
        with writer.saving(figure, temporary, dpi):
            for frame in range(len(indices)):
                update(frame)
                writer.grab_frame()
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)
    return path
