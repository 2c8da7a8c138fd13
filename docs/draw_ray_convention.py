"""Draw where a range ends on an occupancy grid: ``python docs/draw_ray_convention.py`` writes
``docs/ray_convention.png``, the figure of the README's "Ray casting" section.

A few cells of a wall two cells thick and three beams from one sensor, 0, 30 and 50 degrees off the wall's normal.
For each beam: where it enters the first blocked cell (the face), where the project's range methods end it (half
a cell further along the beam), and where the lab's ScanSimulator2D ends it from 40 starts spread over one cell
along the beam (its march stops at the first point that lands in a blocked cell: anywhere from the face to one
cell past it). The ranges come from the project's own ``exact`` and ``scan_simulator_2d`` methods.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from localization.map import OccupancyGrid
from localization.raycast import range_method

OUTPUT = Path(__file__).resolve().parent / "ray_convention.png"
WIDTH, HEIGHT = 8, 8  # cells
WALL_COLUMNS = (6, 7)
SENSOR = np.array([1.3, 0.8])  # grid units (cells), in the free cell (1, 0)
BEAM_ANGLES_DEG = (0.0, 30.0, 50.0)
LAB_STARTS = 40


def grid():
    """The figure's map, one metre per cell so that grid units and world units coincide."""
    occupied = np.zeros((HEIGHT, WIDTH), dtype=bool)
    occupied[:, list(WALL_COLUMNS)] = True
    return OccupancyGrid(occupied, np.ones_like(occupied), 1.0, [0.0, 0.0, 0.0], name="figure")


def draw(path=OUTPUT):
    """Draw the figure into ``path`` (PNG)."""
    world = grid()
    exact = range_method(world, "exact", max_range=20.0)
    # Enough bins that the lab's heading binning does not move these beams.
    lab = range_method(world, "scan_simulator_2d", max_range=20.0, theta_discretization=1 << 16)
    fig = Figure(figsize=(6.4, 6.6), dpi=110)
    ax = fig.subplots()
    for row in range(HEIGHT):
        for col in range(WIDTH):
            blocked = bool(world.blocked[row, col])
            ax.add_patch(
                Rectangle((col, row), 1, 1, facecolor="0.55" if blocked else "white", edgecolor="0.75", lw=0.8)
            )
            if blocked:
                ax.plot(col + 0.5, row + 0.5, "+", color="0.3", ms=5)
    colours = ("tab:blue", "tab:orange", "tab:green")
    for angle_deg, colour in zip(BEAM_ANGLES_DEG, colours, strict=True):
        heading = np.radians(angle_deg)
        direction = np.array([np.cos(heading), np.sin(heading)])
        pose = np.array([*SENSOR, heading])
        stop = exact.ranges(pose, [0.0])[0, 0]
        entry = stop - 0.5
        # The lab's march from starts spread over one cell back along the beam, shifted to this sensor.
        backs = np.linspace(0.0, 1.0, LAB_STARTS, endpoint=False)
        starts = np.column_stack([SENSOR - backs[:, None] * direction, np.full(LAB_STARTS, heading)])
        lab_stops = lab.ranges(starts, [0.0])[:, 0] - backs
        end = SENSOR + (stop + 0.9) * direction
        ax.plot(*np.column_stack([SENSOR, end]), color=colour, lw=1.2)
        ax.plot(*(SENSOR + lab_stops[:, None] * direction).T, ".", color=colour, ms=5, alpha=0.5)
        ax.plot(*(SENSOR + entry * direction), "o", mfc="white", mec=colour, ms=7, mew=1.5)
        ax.plot(*(SENSOR + stop * direction), "o", color=colour, ms=7)
        ax.annotate(f"{angle_deg:.0f}°", SENSOR + 2.2 * direction, color=colour, fontsize=9, ha="center", va="bottom")
    ax.plot(*SENSOR, "k^", ms=9)
    ax.text(SENSOR[0], SENSOR[1] - 0.3, "sensor", ha="center", va="top", fontsize=9)
    handles = [
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            mfc="white",
            mec="k",
            ms=7,
            label="enters the first blocked cell (ranges ended here before)",
        ),
        Line2D([], [], ls="", marker="o", color="k", ms=7, label="range: half a cell further along the beam"),
        Line2D([], [], ls="", marker=".", color="k", ms=5, alpha=0.5, label="the lab's ScanSimulator2D, 40 starts"),
        Line2D([], [], ls="", marker="+", color="0.3", ms=5, label="blocked cell centre"),
    ]
    ax.legend(handles=handles, loc="upper left", fontsize=8, framealpha=0.95)
    ax.set_xlim(0, WIDTH)
    ax.set_ylim(0, HEIGHT)
    ax.set_aspect("equal")
    ax.set_xticks(range(WIDTH + 1))
    ax.set_yticks(range(HEIGHT + 1))
    ax.tick_params(labelsize=8)
    ax.set_xlabel("cells")
    ax.set_title("Where a range ends: half a cell past the beam's entry\ninto the first blocked cell", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUTPUT, help=f"PNG to write (default {OUTPUT})")
    print(draw(parser.parse_args(argv).out))


if __name__ == "__main__":
    main()
