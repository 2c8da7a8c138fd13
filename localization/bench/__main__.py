"""Print the localization benchmarks on a map (the Stata basement by default): ``python -m localization.bench``."""

from __future__ import annotations

import argparse
import os
import platform
import sys

import numba
import numpy as np

from localization.bench.filter_bench import LAB_PARTICLES, bench_filter, fixed_cost, startup_seconds
from localization.bench.neighbour import NEIGHBOURS, busy_neighbour
from localization.bench.raycast_bench import BEAMS, FIELD_OF_VIEW_RAD, MAX_RANGE_M, bench_raycast
from localization.bench.sensor_bench import bench_sensor
from localization.bench.synthetic_map import maze_map
from localization.bench.table import format_table
from localization.map import MapNotFoundError, OccupancyGrid, load_map
from localization.raycast import DEFAULT_LOOKUP_MAX_MEMORY_MB

BENCHES = ("raycast", "filter", "sensor")


def print_raycast(grid: OccupancyGrid, args: argparse.Namespace) -> None:
    print(
        f"\nRay casting: {args.poses} random free poses x {BEAMS} beams over {FIELD_OF_VIEW_RAD} rad, "
        f"max range {MAX_RANGE_M} m"
    )
    rows = bench_raycast(
        grid, np.random.default_rng(args.seed), num_poses=args.poses, lookup_max_memory=args.lookup_max_memory
    )
    print(
        format_table(
            rows,
            [
                ("method", "method", "s"),
                ("layout", "layout", "s"),
                ("build_s", "build s", ".2f"),
                ("build_peak_mb", "build peak MB", ".0f"),
                ("cached_start_s", "cached start s", ".2f"),
                ("memory_mb", "memory MB", ".1f"),
                ("p99_error_cells", "p99 error cells", ".2f"),
                ("max_error_cells", "max error cells", ".1f"),
                ("mrays_per_s_1t", "Mrays/s 1 thread", ".1f"),
                ("mrays_per_s_2t", "Mrays/s 2 threads", ".1f"),
            ],
        )
    )
    print(
        f"lookup memory cap {args.lookup_max_memory:g} MB (--lookup-max-memory); errors against exact; each built "
        "in a fresh process, build peak: the rise of its peak RSS"
    )
    lookup = next(r for r in rows if r["method"] == "lookup")
    for k in (1, 2):
        gather = lookup.get(f"gather_mrays_per_s_{k}t", float("nan"))
        if gather == gather:  # not NaN: a per-cell table
            print(
                f"lookup on {k} thread(s): {lookup[f'mrays_per_s_{k}t']:.1f} M rays/s, the memory's limit for its "
                f"access pattern (the same reads alone) {gather:.1f} M rays/s: "
                f"{lookup[f'mrays_per_s_{k}t'] / gather:.0%} of it"
            )
    fastest = max(rows, key=lambda r: r["mrays_per_s_2t"])
    marching = next(r for r in rows if r["method"] == "ray_marching")
    print(
        f"fastest: {fastest['method']} at {fastest['mrays_per_s_2t']:.1f} M rays/s on 2 threads, "
        f"{fastest['mrays_per_s_2t'] / marching['mrays_per_s_2t']:.1f}x ray marching"
    )


def print_filter(grid: OccupancyGrid, args: argparse.Namespace) -> None:
    print(
        f"\nFull update (predict + update with resampling + estimate), {numba.get_num_threads()} threads, "
        "1081-beam scan, 100 beams scored"
    )
    rows = bench_filter(grid, seed=args.seed, lookup_max_memory=args.lookup_max_memory)
    print(
        format_table(
            rows,
            [
                ("method", "method", "s"),
                ("particles", "particles", "d"),
                ("spread_ms", "spread ms", ".3f"),
                ("spread_per_s", "spread updates/s", ".0f"),
                ("tracking_ms", "tracking ms", ".3f"),
                ("tracking_per_s", "tracking updates/s", ".0f"),
                ("peak_rss_mb", "peak RSS MB", ".0f"),
            ],
        )
    )
    by_key = {(r["method"], r["particles"]): r for r in rows}
    for n in sorted({r["particles"] for r in rows}):
        ratio = by_key[("plain", n)]["spread_ms"] / by_key[("lookup", n)]["spread_ms"]
        print(f"lookup vs the plain way at {n} particles (spread): {ratio:.1f}x faster")
    for row in fixed_cost(grid, seed=args.seed, lookup_max_memory=args.lookup_max_memory):
        print(
            f"fixed cost, lookup, {LAB_PARTICLES} particles tracking, {row['threads']} thread(s): full update "
            f"{row['update_ms']:.3f} ms, its {row['rays']} rays alone {row['raycast_ms']:.3f} ms: "
            f"{row['ratio']:.1f}x the ray casting"
        )
    startup = startup_seconds(args.map, args.synthetic_size, args.lookup_max_memory)
    print(f"startup (second start, map + lookup cache + numba cache + first update): {startup:.2f} s")


def print_sensor(grid: OccupancyGrid, args: argparse.Namespace) -> None:
    threads = numba.get_num_threads()
    print(f"\nSensor models: log_likelihood of one {BEAMS}-beam scan at random free poses, 1 and {threads} threads")
    rows = bench_sensor(grid, np.random.default_rng(args.seed), lookup_max_memory=args.lookup_max_memory)
    print(
        format_table(
            rows,
            [
                ("model", "model", "s"),
                ("particles", "particles", "d"),
                ("build_s", "build s", ".2f"),
                ("ms_1t", "ms 1 thread", ".3f"),
                (f"ms_{threads}t", f"ms {threads} threads", ".3f"),
                ("ns_per_beam_1t", "ns/beam 1 thread", ".1f"),
                (f"ns_per_beam_{threads}t", f"ns/beam {threads} threads", ".1f"),
            ],
        )
    )
    print(
        "beam: the lookup range method's fused ray lookup and table scoring, its build s the lookup table's load "
        "from the disk cache (or its first build); likelihood_field: one lookup per beam end, its build s the "
        "distance transform and the table"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m localization.bench", description=__doc__)
    parser.add_argument("--map", default="stata_basement", help="map name on the search path, or a YAML path")
    parser.add_argument(
        "--synthetic-size",
        type=int,
        default=0,
        metavar="CELLS",
        help="instead of --map, a maze of long corridors drawn in code, CELLS x CELLS at 0.05 m (e.g. 2000)",
    )
    parser.add_argument(
        "--lookup-max-memory",
        type=float,
        default=DEFAULT_LOOKUP_MAX_MEMORY_MB,
        metavar="MB",
        help="memory cap of the lookup table, which picks its layout (default %(default)g)",
    )
    parser.add_argument("--poses", type=int, default=10_000, help="random free poses per ray casting call")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", choices=BENCHES, help="run one benchmark only")
    parser.add_argument(
        "--busy",
        choices=NEIGHBOURS,
        help="run the benchmarks next to a busy process: numba (a second filter updating 4000 particles on "
        "numba's default threads) or spin (a plain loop on one core)",
    )
    args = parser.parse_args(argv)
    try:
        grid = maze_map(args.synthetic_size) if args.synthetic_size else load_map(args.map)
    except (MapNotFoundError, ValueError) as exc:  # a bad map file, or a maze too small to draw
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"map {grid.name}: {grid.width} x {grid.height} cells, {int(grid.free.sum())} free, {grid.resolution} m")
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numba {numba.__version__}, numpy {np.__version__}"
    )
    neighbour_map = args.map if not args.synthetic_size else "basement_loop"
    print(f"neighbour: {f'a busy {args.busy} process' if args.busy else 'none (a quiet machine)'}")
    with busy_neighbour(args.busy, neighbour_map):
        if args.only in (None, "raycast"):
            print_raycast(grid, args)
        if args.only in (None, "filter"):
            print_filter(grid, args)
        if args.only in (None, "sensor"):
            print_sensor(grid, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
