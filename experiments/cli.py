"""The ``racelab`` command (also ``python -m experiments``): run scenarios, sweeps, figures and benchmarks.

    racelab run scenarios/default.toml [--seed N] [--out DIR] [--map PATH] [--figures]
    racelab sweep scenarios/sweeps/motion_noise.toml [--workers N | --scheduler tcp://host:8786]
    racelab figures results/default/20261213T214501Z_abc1234
    racelab record scenarios/default.toml --bag run.bag
    racelab replay run.bag --scenario scenarios/default.toml
    racelab bench

Exit status: 0 on success, 1 when a run or some runs of a sweep failed, 2 for bad input (a scenario or sweep file
that does not read, a missing map or results folder), 130 on Ctrl-C, 141 when the output pipe closes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from experiments.bags import BagError
from experiments.results import DEFAULT_RESULTS_DIR, git_state, is_run_dir, new_run_dir, write_run
from experiments.tables import ScenarioError
from localization.map import MapFileError, MapNotFoundError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141


class UsageError(Exception):
    """Bad input from the command line: printed as ``racelab: error: ...`` with exit status 2."""


def _say(args, message):
    if not args.quiet:
        print(message, file=sys.stderr, flush=True)


def _progress_bar(args, total, description, unit):
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=description,
        unit=unit,
        disable=args.quiet,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} {unit} [{elapsed}<{remaining}]",
        file=sys.stderr,
    )


def command_run(args):
    from experiments.runner import run_episode
    from experiments.scenario import load_scenario

    started = time.perf_counter()
    scenario = load_scenario(args.scenario, map_override=args.map)
    seed = scenario.seed if args.seed is None else args.seed
    with _progress_bar(args, scenario.duration, f"{scenario.name} seed {seed}", "sim s") as bar:
        record = run_episode(scenario, seed, progress=lambda t: bar.update(t - bar.n))
        bar.update(scenario.duration - bar.n)
    metrics = record.metrics()
    out = Path(args.out) if args.out else new_run_dir(args.results, scenario.name, git_state())
    write_run(record, metrics, out)
    if args.figures:
        from experiments.figures import draw_run_figures

        for path in draw_run_figures(out):
            _say(args, f"figure {path}")
    print(out)
    _say(args, format_metrics(metrics))
    _say(args, f"wall time of the command {time.perf_counter() - started:.1f} s")
    return EXIT_OK


def format_metrics(metrics):
    """A few lines of the headline metrics, for the terminal."""

    def number(key, digits):
        value = metrics.get(key)
        return "n/a" if value is None else f"{value:.{digits}f}"

    lines = [
        f"position RMSE {number('rmse_xy_m', 3)} m, p95 {number('p95_xy_m', 3)} m, max {number('max_xy_m', 3)} m, "
        f"final {number('final_xy_m', 3)} m; heading RMSE {number('rmse_theta_deg', 2)} deg",
        f"convergence: mean {number('mean_convergence_pct', 1)} %, rate {number('convergence_rate_pct_per_s', 0)} %/s "
        f"over {metrics.get('convergence_dips', 0)} dips; lost: {'yes' if metrics.get('lost') else 'no'}; "
        f"collisions: {metrics.get('collisions', 0)}",
        f"{number('sim_s', 1)} s simulated in {number('wall_s', 2)} s: {number('realtime_factor', 1)}x real time",
    ]
    for item in metrics.get("reconvergence_s", []):
        seconds = "never" if item["seconds"] is None else f"{item['seconds']:.2f} s"
        lines.append(f"  {item['kind']} at {item['start_s']:.1f} s: back under 0.2 m after {seconds}")
    return "\n".join(lines)


def command_sweep(args):
    from experiments.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    out = Path(args.out) if args.out else Path(args.results) / "sweeps" / sweep.name
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{args.workers} local worker(s)"
    _say(args, f"sweep {sweep.name}: {len(sweep.runs)} runs on {where}, into {out}")
    bar = _progress_bar(args, len(sweep.runs), sweep.name, "runs")
    failures = []

    def progress(done, total, name, status):
        bar.update(done - bar.n)
        if status == "failed":
            failures.append(name)
            bar.write(f"run {name} failed; its traceback is in {out / 'runs' / name / 'failed.json'}")

    with bar:
        rows = run_sweep(sweep, out, workers=args.workers, scheduler=args.scheduler, progress=progress)
    print(out / "summary.csv")
    done = sum(row["status"] == "done" for row in rows)
    _say(args, f"{done} of {len(rows)} runs finished, {len(failures)} failed in this invocation")
    if args.figures:
        from experiments.figures import draw_sweep_figures

        for path in draw_sweep_figures(out):
            _say(args, f"figure {path}")
    return EXIT_FAILED if failures or done < len(rows) else EXIT_OK


def command_figures(args):
    from experiments.figures import draw_run_figures, draw_sweep_figures

    folder = Path(args.results_dir)
    if is_run_dir(folder):
        paths = draw_run_figures(folder, animation=not args.no_animation)
    elif (folder / "summary.csv").is_file():
        paths = draw_sweep_figures(folder)
    else:
        raise UsageError(f"{folder}: neither a finished run (metrics.json, timeseries.csv) nor a sweep (summary.csv)")
    for path in paths:
        print(path)
    return EXIT_OK


def command_record(args):
    from experiments.bags import record_bag
    from experiments.scenario import load_scenario

    scenario = load_scenario(args.scenario, map_override=args.map)
    seed = scenario.seed if args.seed is None else args.seed
    with _progress_bar(args, scenario.duration, f"{scenario.name} seed {seed}", "sim s") as bar:
        record = record_bag(scenario, args.bag, seed, progress=lambda t: bar.update(t - bar.n))
        bar.update(scenario.duration - bar.n)
    print(args.bag)
    _say(args, format_metrics(record.metrics()))
    return EXIT_OK


def command_replay(args):
    from experiments.bags import ReplaySource, replay_bag
    from experiments.scenario import load_scenario
    from localization.config import FilterConfig
    from localization.map import load_map
    from localization.map_search import find_map

    if args.scenario:
        scenario = load_scenario(args.scenario, map_override=args.map)
        config, map_path = scenario.filter, scenario.map_path
    elif args.map:
        config, map_path = FilterConfig(), find_map(args.map)
    else:
        raise UsageError("replay needs the map: give --map MAP, or --scenario FILE whose map and filter to use")
    if args.lidar_offset is not None:
        config = config.replace(lidar_offset_x=args.lidar_offset)
    bag = Path(args.bag)
    table = {
        "bag": str(bag.resolve()),
        "map": str(map_path),
        "seed": args.seed,
        "topics": {"scan": args.scan_topic, "odom": args.odom_topic, "truth": args.truth_topic},
        "filter": {k: list(v) if isinstance(v, tuple) else v for k, v in config.flat().items()},
    }
    source = ReplaySource(name=f"replay_{bag.name}", source=str(bag), map_path=map_path, table=table)
    record = replay_bag(
        bag,
        load_map(map_path),
        config,
        seed=args.seed,
        scan_topic=args.scan_topic,
        odom_topic=args.odom_topic,
        truth_topic=args.truth_topic or None,
        source=source,
    )
    out = Path(args.out) if args.out else new_run_dir(args.results, source.name, git_state())
    write_run(record, record.metrics(), out)
    if args.figures:
        from experiments.figures import draw_run_figures

        for path in draw_run_figures(out):
            _say(args, f"figure {path}")
    print(out)
    _say(args, format_metrics(record.metrics()))
    return EXIT_OK


def command_bench(args):
    from experiments.bench import main as bench_main

    return bench_main(["--map", args.map] if args.map else [])


def build_parser():
    parser = argparse.ArgumentParser(prog="racelab", description=__doc__.split("\n\n")[0])
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--quiet", action="store_true", help="no progress bars or log lines, only results")
    common.add_argument(
        "--results", default=str(DEFAULT_RESULTS_DIR), help="results folder (default: the project's results/)"
    )
    commands = parser.add_subparsers(dest="command", required=True)

    run = commands.add_parser("run", parents=[common], help="run one scenario in closed loop and write its results")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--seed", type=int, help="the run's seed (default: the scenario's)")
    run.add_argument("--out", help="write the run's files straight into this folder")
    run.add_argument("--map", help="use this map (name on the search path, or a YAML path) instead of the scenario's")
    run.add_argument("--figures", action="store_true", help="also draw the run's figures into OUT/figures")
    run.set_defaults(handler=command_run)

    sweep = commands.add_parser("sweep", parents=[common], help="run a sweep of scenarios over a grid and seeds")
    sweep.add_argument("sweep", help="sweep TOML file")
    where = sweep.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    where.add_argument("--scheduler", help="address of a Dask scheduler, e.g. tcp://host:8786")
    sweep.add_argument("--out", help="sweep folder (default: RESULTS/sweeps/NAME)")
    sweep.add_argument("--figures", action="store_true", help="also draw the sweep's figures")
    sweep.set_defaults(handler=command_sweep)

    figures = commands.add_parser("figures", parents=[common], help="draw a run's or a sweep's figures")
    figures.add_argument("results_dir", help="a run folder or a sweep folder")
    figures.add_argument("--no-animation", action="store_true", help="skip the particle-cloud GIF of a run")
    figures.set_defaults(handler=command_figures)

    record = commands.add_parser("record", parents=[common], help="run a scenario and write it as a ROS 2 bag")
    record.add_argument("scenario", help="scenario TOML file")
    record.add_argument("--bag", required=True, help="the bag folder to create")
    record.add_argument("--seed", type=int, help="the run's seed (default: the scenario's)")
    record.add_argument("--map", help="use this map instead of the scenario's")
    record.set_defaults(handler=command_record)

    replay = commands.add_parser("replay", parents=[common], help="run the filter offline on a ROS 2 bag")
    replay.add_argument("bag", help="a rosbag2 folder (from the car, or from racelab record)")
    replay.add_argument("--map", help="map name or YAML path (default: the --scenario's)")
    replay.add_argument("--scenario", help="take the filter settings (and map) from this scenario file")
    replay.add_argument("--scan-topic", default="/scan", help="sensor_msgs/LaserScan topic (default /scan)")
    replay.add_argument("--odom-topic", default="/odom", help="nav_msgs/Odometry topic (default /odom)")
    replay.add_argument(
        "--truth-topic", default="/ground_truth", help="reference pose topic for the error, '' for none"
    )
    replay.add_argument("--lidar-offset", type=float, help="lidar ahead of base_link, m (default: the bag's tf)")
    replay.add_argument("--seed", type=int, default=0, help="seed of the filter's generator (default 0)")
    replay.add_argument("--out", help="write the run's files straight into this folder")
    replay.add_argument("--figures", action="store_true", help="also draw the figures")
    replay.set_defaults(handler=command_replay)

    bench = commands.add_parser("bench", parents=[common], help="closed-loop speed benchmark")
    bench.add_argument("--map", help="map for the benchmark scenario (default: its own, the Stata basement)")
    bench.set_defaults(handler=command_bench)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "workers", 1) is not None and getattr(args, "workers", 1) < 1:
        parser.error("--workers: expected at least 1")
    try:
        return args.handler(args)
    except (
        ScenarioError,
        BagError,
        MapNotFoundError,
        MapFileError,
        UsageError,
        FileNotFoundError,
        FileExistsError,
    ) as exc:
        print(f"racelab: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("racelab: interrupted; finished runs are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # Whoever read the output went away (``racelab figures DIR | head``): stop quietly, as shell tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
