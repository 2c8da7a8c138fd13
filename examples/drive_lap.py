"""Drive one lap of the project's ``basement_loop`` map with pure pursuit, and plot truth against VESC odometry.

The controller (:class:`experiments.drivers.pure_pursuit.PurePursuit`) steers on the ground-truth pose along the
loop's centreline waypoints (``LOOP_WAYPOINTS_M`` of :mod:`localization.maps.draw_basement_loop`, which drew the
map), at 2.5 m/s on the straights, slowing before tight turns so that the tyres keep their grip. The simulator
runs directly (no gymnasium): 200 Hz physics, the controller at 40 Hz. The figure shows the map, the driven path
(truth) and the path dead-reckoned from the VESC odometry, which drifts away from the truth (speed and steering
noise, wheel slip in the turns).

Run from the repository root::

    python examples/drive_lap.py                  # writes results/drive_lap.png
    python examples/drive_lap.py --out lap.png --speed 2.0 --seed 1
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from experiments.drivers.pure_pursuit import PurePursuit, PurePursuitSettings
from localization.geometry import compose
from localization.map import load_map
from localization.maps.draw_basement_loop import LOOP_WAYPOINTS_M
from racesim.messages import Collision, Odometry
from racesim.render import UNKNOWN_RGB, map_raster
from racesim.simulator import Simulator
from racesim.world import box_polygon

ROOT = Path(__file__).resolve().parent.parent
MAP_NAME = "basement_loop"
CONTROL_HZ = 40.0
LOOKAHEAD_M = 1.2
MAX_LATERAL_ACCELERATION = 4.0  # m/s^2, well inside the tyres' mu g = 6.9 m/s^2
MAX_LAP_TIME_S = 240.0


def drive_lap(speed=2.5, seed=0):
    """Drive one lap; returns a dict of the truth and odometry paths, lap time, collisions, and the grid."""
    grid = load_map(MAP_NAME)
    start = np.zeros(3)
    sim = Simulator(grid, seed=seed, start_pose=start)
    car = sim.config.car
    waypoints = np.array(LOOP_WAYPOINTS_M, dtype=float)
    settings = PurePursuitSettings(
        waypoints=tuple(map(tuple, waypoints)),
        speed=speed,
        lookahead=LOOKAHEAD_M,
        max_lateral_acceleration=MAX_LATERAL_ACCELERATION,
        loop=True,
    )
    controller = PurePursuit(settings, car)
    truth, odometry, collisions = [start.copy()], [start.copy()], []
    lap_time = None
    while sim.time < MAX_LAP_TIME_S:
        speed_command, steering = controller.command(sim.time, sim.ground_truth().pose, None)
        if controller.progress_m >= controller.length_m:
            lap_time = sim.time
            break
        sim.command(speed=speed_command, steering=steering)
        for event in sim.advance(1.0 / CONTROL_HZ):
            if isinstance(event, Odometry):
                odometry.append(compose(start, event.pose))  # odom frame = the start pose in the map
            elif isinstance(event, Collision):
                collisions.append(event)
        truth.append(sim.ground_truth().pose)
    return {
        "grid": grid,
        "truth": np.array(truth),
        "odometry": np.array(odometry),
        "lap_time": lap_time,
        "lap_length": controller.length_m,
        "collisions": collisions,
        "waypoints": waypoints,
        "clearance": wall_clearance(grid, np.array(truth), car),
    }


def wall_clearance(grid, poses, car):
    """Smallest distance (m, to within a map cell) from the car's outline to a blocked cell along ``poses``."""
    outline = np.array(box_polygon(car.length, car.width, car.body_ahead_of_rear_axle))
    edge_points = np.vstack(
        [
            a + f * (b - a)
            for a, b in zip(outline, np.roll(outline, -1, 0), strict=True)
            for f in np.linspace(0.0, 1.0, 8, endpoint=False)
        ]
    )
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    xy = np.stack(
        [
            poses[:, :1] + c * edge_points[:, 0] - s * edge_points[:, 1],
            poses[:, 1:2] + s * edge_points[:, 0] + c * edge_points[:, 1],
        ],
        axis=-1,
    ).reshape(-1, 2)
    cells = grid.world_to_cell(xy)
    return float(grid.distance_field[cells[:, 1], cells[:, 0]].min())


def plot(run, out):
    """Save the map with the truth and odometry paths to ``out`` (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    grid = run["grid"]
    corners = grid.grid_to_world([[0, 0], [grid.width, 0], [0, grid.height], [grid.width, grid.height]])
    x_range = (corners[:, 0].min(), corners[:, 0].max())
    y_range = (corners[:, 1].min(), corners[:, 1].max())
    figure = Figure(figsize=(14, 8.6), dpi=120)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    axes.set_facecolor(np.array(UNKNOWN_RGB) / 255)  # off the map, where odometry may wander, looks like unknown
    image = map_raster(grid, x_range, y_range, grid.resolution)
    axes.imshow(image, extent=(*x_range, *y_range), interpolation="nearest")
    truth, odometry = run["truth"], run["odometry"]
    axes.plot(truth[:, 0], truth[:, 1], color="#1f5fbf", lw=1.6, label="ground truth")
    axes.plot(odometry[:, 0], odometry[:, 1], color="#d62828", lw=1.2, ls="--", label="VESC odometry (dead reckoning)")
    waypoints = run["waypoints"]
    axes.plot(*np.vstack([waypoints, waypoints[:1]]).T, color="0.4", lw=0.6, ls=":", label="loop centreline")
    axes.plot(*truth[0, :2], marker="o", color="black", ms=7, ls="none", label="start / finish")
    axes.plot(*odometry[-1, :2], marker="x", color="#d62828", ms=8, mew=2, ls="none", label="odometry at the finish")
    drift = float(np.hypot(*(odometry[-1, :2] - truth[-1, :2])))
    lap = "no lap" if run["lap_time"] is None else f"lap {run['lap_length']:.1f} m in {run['lap_time']:.2f} s"
    axes.set_title(
        f"basement_loop, pure pursuit on ground truth: {lap}, {len(run['collisions'])} collisions, "
        f"odometry drift at the finish {drift:.2f} m"
    )
    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    axes.set_aspect("equal")
    axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9)
    figure.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out)
    return drift


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "drive_lap.png", help="PNG to write")
    parser.add_argument("--speed", type=float, default=2.5, help="speed on the straights, m/s")
    parser.add_argument("--seed", type=int, default=0, help="seed of the lidar and odometry noise")
    args = parser.parse_args(argv)
    run = drive_lap(args.speed, args.seed)
    drift = plot(run, args.out)
    if run["lap_time"] is None:
        print(f"no full lap within {MAX_LAP_TIME_S} s")
    else:
        print(f"lap of {run['lap_length']:.1f} m in {run['lap_time']:.2f} s simulated")
    print(
        f"collisions: {len(run['collisions'])}"
        + "".join(f"\n  t={c.stamp:.2f} s at {c.position}" for c in run["collisions"][:5])
    )
    print(f"closest approach of the car's body to a wall: {run['clearance']:.2f} m")
    print(f"odometry drift at the finish: {drift:.2f} m")
    print(f"wrote {args.out}")
    return 0 if run["lap_time"] is not None and not run["collisions"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
