"""Latency of the particle_filter node: ``python -m localization.ros.bench``.

The node runs as its own process (``python -m localization.ros``) on the Stata basement map (found on the map
search path, ``RACELAB_MAP_PATH``). This process plays the car in real time: a synthetic car
(:mod:`~localization.ros.bench.synthetic_car`) drives down a hallway at 1 m/s, its VESC odometry goes out at
50 Hz and its 1081-beam Hokuyo scans, ray-cast from the true pose and computed before the clock starts, at 40 Hz.
Latency is from a scan's publication to the reception of the pose the node publishes for it, matched by stamp,
over loopback DDS: the node's scan-received-to-pose-published time plus one transport each way. A scan without a
pose was dropped (the node fell behind the sensor QoS's queue). p50 and p99 are printed for each particle count
and ``num_threads`` (0, numba's default of every core, and 1, the node's default), with the machine and its load
average.

This is a benchmark, not a test: it prints figures and asserts nothing.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import itertools
import os
import platform
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, cast

import numba
import numpy as np
import rclpy
import yaml
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import LaserScan

from localization.bench.table import format_table
from localization.config import FilterConfig
from localization.map import load_map
from localization.map_search import MapNotFoundError, find_map
from localization.particle_filter import ParticleFilter
from localization.ros.bench.synthetic_car import SyntheticCar, timeline
from localization.ros.conversions import odometry_msg, seconds_to_stamp
from localization.ros.scan_messages import scan_to_msg

START = (0.0, 0.0, 0.0)  # the RSS simulator's start on the Stata map, facing down a 25 m hallway
SPEED_M_S = 1.0
CAR_PARAMS = Path(__file__).resolve().parent.parent / "params" / "car.yaml"
LIDAR_OFFSET_X_M = yaml.safe_load(CAR_PARAMS.read_text())["particle_filter"]["ros__parameters"]["lidar_offset_x"]
"""The car's lidar mount, m, as the car's params file gives it to the node."""
WARM_UP_DEADLINE_S = 120.0


def _machine() -> str:
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return (
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
        f"rclpy {importlib.metadata.version('ros-rclpy')}, load average {load}"
    )


class _Player:
    """This process's side of the graph: publishes the car's messages, records when each pose comes back."""

    def __init__(self, context: Context) -> None:
        self.publisher_node = rclpy.create_node("bench_car", context=context)
        self.listener_node = rclpy.create_node("bench_listener", context=context)
        self.scan_pub = self.publisher_node.create_publisher(LaserScan, "/scan", qos_profile_sensor_data)
        self.odom_pub = self.publisher_node.create_publisher(Odometry, "/odom", 50)
        self.received: dict[tuple[int, int], int] = {}  # scan stamp (sec, nanosec): perf_counter_ns of its pose
        self.positions: dict[tuple[int, int], tuple[float, float]] = {}
        self._lock = threading.Lock()
        self.listener_node.create_subscription(Odometry, "/pf/pose/odom", self._on_pose, 100)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.listener_node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_pose(self, msg: Odometry) -> None:
        now = time.perf_counter_ns()
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        with self._lock:
            self.received.setdefault(key, now)
            self.positions[key] = (msg.pose.pose.position.x, msg.pose.pose.position.y)

    def received_at(self, key: tuple[int, int]) -> int | None:
        with self._lock:
            return self.received.get(key)

    def close(self) -> None:
        self.executor.shutdown()
        self._thread.join(timeout=5)
        self.publisher_node.destroy_node()
        self.listener_node.destroy_node()


def _messages(car: SyntheticCar, duration_s: float, t0: float) -> list[tuple[float, str, Any]]:
    """Every message of the run, built in advance: ``(t, kind, msg)`` in time order."""
    out: list[tuple[float, str, Any]] = []
    for t, kind in timeline(duration_s):
        stamp = seconds_to_stamp(t0 + t)
        if kind == "odometry":
            out.append((t, kind, odometry_msg(stamp, "odom", "base_link", car.odometry_pose(t), twist=car.twist)))
        else:
            out.append((t, kind, scan_to_msg(car.scan(t), car.angle_min, car.angle_increment, stamp)))
    return out


def _start_node(map_path: Path, particles: int, range_method: str, seed: int, threads: int) -> subprocess.Popen[bytes]:
    parameters = {
        "num_threads": threads,
        "map_yaml": str(map_path),
        "num_particles": particles,
        "range_method": range_method,
        "lidar_offset_x": LIDAR_OFFSET_X_M,
        "seed": seed,
        "set_initial_pose": "true",
        "initial_pose.x": float(START[0]),
        "initial_pose.y": float(START[1]),
        "initial_pose.yaw": float(START[2]),
        "publish_tf": "none",
    }
    ros_args = [arg for name, value in parameters.items() for arg in ("-p", f"{name}:={value}")]
    return subprocess.Popen(
        [sys.executable, "-m", "localization.ros", "--ros-args", *ros_args, "--log-level", "warn"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def _run(
    player: _Player, messages: list[tuple[float, str, Any]], warm_up: LaserScan
) -> tuple[np.ndarray, int, list[tuple[tuple[int, int], tuple[float, float]]]]:
    """Publish ``messages`` on their schedule after ``warm_up``.

    Returns
    -------
    latencies : ndarray
        Milliseconds, one per scan answered.
    dropped : int
        Scans never answered.
    answered : list of ((int, int), (float, float))
        ``((sec, nanosec), (x, y))``: each answered scan's stamp and the position published for it, m.
    """
    scan_pub, odom_pub = player.scan_pub, player.odom_pub
    deadline = time.monotonic() + WARM_UP_DEADLINE_S
    while time.monotonic() < deadline:  # until the node is up, has its map and answers a scan
        scan_pub.publish(warm_up)
        time.sleep(0.2)
        if player.received_at((warm_up.header.stamp.sec, warm_up.header.stamp.nanosec)) is not None:
            break
    else:
        raise RuntimeError(f"the node did not answer a scan within {WARM_UP_DEADLINE_S:.0f} s")
    sent: dict[tuple[int, int], int] = {}
    begin = time.perf_counter()
    for t, kind, msg in messages:
        pause = begin + t - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
        if kind == "odometry":
            odom_pub.publish(msg)
        else:
            sent[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = time.perf_counter_ns()
            scan_pub.publish(msg)
    time.sleep(1.0)  # the last poses
    answered = [k for k in sent if player.received_at(k) is not None]
    latencies = np.array([(cast(int, player.received_at(k)) - sent[k]) * 1e-6 for k in answered])
    return latencies, len(sent) - len(answered), [(k, player.positions[k]) for k in answered]


def _error(car: SyntheticCar, key: tuple[int, int], xy: tuple[float, float], t0: float) -> float:
    """Distance, m, from the estimate ``xy`` published for the scan stamped ``key`` to the car's true position."""
    t = key[0] + key[1] * 1e-9 - t0
    return float(np.hypot(*(np.asarray(xy) - car.pose(t)[:2])))


def _stop(process: subprocess.Popen[bytes], grace_s: float = 20.0) -> None:
    """Ctrl-C the node process (rclpy shuts down cleanly on SIGINT); kill it if it has not exited in ``grace_s``."""
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m localization.ros.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", default="stata_basement", help="map name on the search path, or a YAML path")
    parser.add_argument("--particles", type=int, nargs="+", default=[200, 4000])
    parser.add_argument(
        "--threads", type=int, nargs="+", default=[0, 1], help="the node's num_threads (0: numba's default)"
    )
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each run")
    parser.add_argument("--range-method", default=FilterConfig().sensor.range_method)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        map_path = find_map(args.map)
    except MapNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    grid = load_map(map_path)
    car = SyntheticCar(grid, START, SPEED_M_S, lidar_offset_x=LIDAR_OFFSET_X_M, rng=np.random.default_rng(args.seed))
    car.check_path(args.seconds)
    print(f"map {grid.name}: {grid.width} x {grid.height} cells, {grid.resolution} m")
    print(_machine())
    # Build (or load) the range method's cache and compile the kernels here, so the node's start-up is short.
    ParticleFilter(grid, config=FilterConfig().replace(range_method=args.range_method, lidar_offset_x=LIDAR_OFFSET_X_M))
    t0 = 1000.0
    messages = _messages(car, args.seconds, t0)
    warm_up = scan_to_msg(car.scan(0.0), car.angle_min, car.angle_increment, seconds_to_stamp(t0))

    # A domain of its own on loopback, unless one is set; read by rclpy.init and inherited by the node process.
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randrange(1, 101)))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_LOCALHOST_ONLY", "1")
    context = Context()
    rclpy.init(context=context)
    # numba.config sets its NUMBA_* attributes at import time, which mypy cannot see.
    all_threads = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    rows: list[dict[str, Any]] = []
    try:
        for threads, particles in itertools.product(args.threads, args.particles):
            node = _start_node(map_path, particles, args.range_method, args.seed, threads)
            player = _Player(context)
            try:
                latencies, dropped, answered = _run(player, messages, warm_up)
            finally:
                player.close()
                _stop(node)
            rows.append(
                {
                    "particles": particles,
                    "threads": f"0 (all {all_threads})" if threads == 0 else str(threads),
                    "method": args.range_method,
                    "scans": len(latencies) + dropped,
                    "dropped": dropped,
                    "p50": float(np.percentile(latencies, 50)),
                    "p99": float(np.percentile(latencies, 99)),
                    "max": float(latencies.max()),
                    "error": float(np.median([_error(car, key, xy, t0) for key, xy in answered])),
                }
            )
    finally:
        rclpy.shutdown(context=context)
    print(
        f"\nscan published -> pose received (two processes, loopback DDS, {args.seconds:.0f} s at 40 Hz scans and "
        f"50 Hz odometry, {car.angles.size}-beam scans, 1 m/s down a hallway)"
    )
    print(
        format_table(
            rows,
            [
                ("threads", "num_threads", "s"),
                ("particles", "particles", "d"),
                ("method", "range method", "s"),
                ("scans", "scans", "d"),
                ("dropped", "dropped", "d"),
                ("p50", "p50 ms", ".2f"),
                ("p99", "p99 ms", ".2f"),
                ("max", "max ms", ".2f"),
                ("error", "median error m", ".3f"),
            ],
        )
    )
    print(f"after: load average {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
