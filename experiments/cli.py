"""The ``racelab`` command (also ``python -m experiments``): run scenarios, sweeps, figures and benchmarks.

    racelab run scenarios/default.toml [--seed N] [--out DIR] [--map PATH] [--figures]
    racelab sweep scenarios/sweeps/motion_noise.toml [--workers N | --scheduler tcp://host:8786]
    racelab suite [--seeds 0-4] [--scenarios 'scenarios/*.toml'] [--real-data DIR | --no-real-data] [--out DIR]
    racelab figures results/default/20261213T214501Z_abc1234
    racelab record scenarios/default.toml --bag run.bag
    racelab replay run.bag --scenario scenarios/default.toml
    racelab bench

Exit status: 0 on success, 1 when a run or some runs of a sweep or the suite failed, 2 for bad input (a scenario
or sweep file that does not read, a missing map or results folder, an output folder that is a file or cannot be
written: refused before any work), 130 on Ctrl-C, 141 when the output pipe closes.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import sys
import time
from pathlib import Path

from experiments.bags import BagError
from experiments.results import (
    DEFAULT_RESULTS_DIR,
    PROJECT_ROOT,
    RunFileError,
    RunWriteError,
    git_state,
    is_run_dir,
    new_run_dir,
    write_run,
)
from experiments.tables import ScenarioError
from localization.map import MapFileError, MapNotFoundError

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141


class UsageError(Exception):
    """Bad input from the command line: printed as ``racelab: error: ...`` with exit status 2."""


def _say(args, message):
    if not args.quiet:
        print(message, file=sys.stderr, flush=True)


def check_output_folder(option, path, new=False):
    """Refuse an output folder before any work starts: a file, or a folder that cannot be made or written into.

    Parameters
    ----------
    option : str
        The option that named ``path`` (``--out``), for the message.
    path : path
        The folder to write into; it and its missing parents are created later, by the writer.
    new : bool
        Whether the folder must not exist yet (a rosbag2 bag).

    Raises
    ------
    UsageError
        Naming ``option``, ``path`` and what was expected.
    """
    path = Path(path)
    nearest = path.absolute()
    while not os.path.exists(nearest):
        nearest = nearest.parent
    exists = nearest == path.absolute()
    it = "it" if exists else str(nearest)
    expected = "a new folder" if new else "a folder to write into"
    if new and exists:
        raise UsageError(f"{option} {path}: expected {expected}, but it already exists")
    if not nearest.is_dir():
        raise UsageError(f"{option} {path}: expected {expected}, but {it} is a file")
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {path}: expected {expected}, but {it} is not writable")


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
    if args.out:
        check_output_folder("--out", args.out)
    else:
        check_output_folder("--results", Path(args.results) / scenario.name)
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
    for item in metrics.get("reconvergence_s") or []:
        seconds = "never" if item["seconds"] is None else f"{item['seconds']:.2f} s"
        lines.append(f"  {item['kind']} at {item['start_s']:.1f} s: back under 0.2 m after {seconds}")
    return "\n".join(lines)


def command_sweep(args):
    from experiments.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    out = Path(args.out) if args.out else Path(args.results) / "sweeps" / sweep.name
    check_output_folder("--out" if args.out else "--results", out)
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


def command_suite(args):
    from experiments.figures import draw_suite_figures
    from experiments.suite import (
        DEFAULT_REAL_DATA,
        DEFAULT_SEEDS,
        find_real_logs,
        markdown_table,
        plan_suite,
        run_suite,
        scenario_files,
    )

    started = time.perf_counter()
    seeds = DEFAULT_SEEDS if args.seeds is None else args.seeds
    scenarios = scenario_files(args.scenarios)
    if not scenarios:
        raise UsageError(f"--scenarios {args.scenarios}: no scenario file matches")
    if args.no_real_data:
        logs = []
    elif args.real_data is not None:
        logs = find_real_logs(args.real_data, required=True)  # a folder without logs: FileNotFoundError, exit 2
    else:
        logs = find_real_logs(DEFAULT_REAL_DATA, required=False)
        if not logs:
            _say(args, f"no robot logs in {DEFAULT_REAL_DATA}: the suite runs the scenarios only")
    out = Path(args.out) if args.out else Path(args.results) / "suite"
    check_output_folder("--out" if args.out else "--results", out)
    cases = plan_suite(scenarios, logs, seeds, out, say=lambda line: _say(args, line))
    total = sum(len(case.runs) for case in cases)
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{args.workers} local worker(s)"
    _say(
        args,
        f"suite: {len(scenarios)} scenario(s) and {len(logs)} log(s) x {len(seeds)} seed(s) = {total} runs "
        f"on {where}, into {out}",
    )
    bar = _progress_bar(args, total, "suite", "runs")
    failures = []

    def progress(done, count, name, status):
        bar.update(done - bar.n)
        if status == "failed":
            failures.append(name)
            bar.write(f"run {name} failed; its traceback is in {out / 'runs' / name / 'failed.json'}", sys.stderr)

    with bar:
        suite = run_suite(
            cases,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=progress,
            say=lambda line: None if args.quiet else bar.write(line, sys.stderr),
        )
    print(markdown_table(suite["cases"]), flush=True)
    _say(args, f"tables in {out / 'suite.md'}, {out / 'suite.csv'} and {out / 'suite.json'}")
    for path in draw_suite_figures(out):
        _say(args, f"figure {path}")
    done = sum(row["status"] == "done" for row in suite["runs"])
    _say(args, f"{done} of {total} runs finished, {len(failures)} failed in this invocation")
    _say(args, f"wall time of the command {time.perf_counter() - started:.1f} s")
    return EXIT_FAILED if failures or done < total else EXIT_OK


def _seeds(text):
    """``--seeds``: ``0-4``, ``0,1,2`` or ``3``."""
    from experiments.suite import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def command_figures(args):
    from experiments.figures import FIGURES_DIR, draw_run_figures, draw_suite_figures, draw_sweep_figures
    from experiments.suite import SUITE_FILE

    folder = Path(args.results_dir)
    if is_run_dir(folder):
        draw = functools.partial(draw_run_figures, animation=not args.no_animation)
    elif (folder / "summary.csv").is_file():
        draw = draw_sweep_figures
    elif (folder / SUITE_FILE).is_file():
        draw = draw_suite_figures
    else:
        raise UsageError(
            f"{folder}: neither a finished run (metrics.json, timeseries.csv), a sweep (summary.csv) "
            f"nor a suite ({SUITE_FILE})"
        )
    check_output_folder("results_dir", folder / FIGURES_DIR)
    for path in draw(folder):
        print(path)
    return EXIT_OK


def command_record(args):
    from experiments.bags import record_bag
    from experiments.scenario import load_scenario

    scenario = load_scenario(args.scenario, map_override=args.map)
    check_output_folder("--bag", args.bag, new=True)
    seed = scenario.seed if args.seed is None else args.seed
    with _progress_bar(args, scenario.duration, f"{scenario.name} seed {seed}", "sim s") as bar:
        record = record_bag(scenario, args.bag, seed, progress=lambda t: bar.update(t - bar.n), storage=args.storage)
        bar.update(scenario.duration - bar.n)
    print(args.bag)
    _say(args, format_metrics(record.metrics()))
    return EXIT_OK


def command_replay(args):
    from experiments.bags import InitialPoseError, ReplayOptions, ReplaySource, replay_bag
    from experiments.filter_settings_file import read_filter_settings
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
    topics = {"scan_topic": args.scan_topic, "odom_topic": args.odom_topic}
    max_odometry_dt = args.max_odometry_dt
    if args.config:
        settings = read_filter_settings(args.config)
        config = _replaced(config, settings.filter, args.config)
        for line in settings.notes:
            _say(args, line)
        topics = {name: settings.node.get(name, value) for name, value in topics.items()}
        max_odometry_dt = settings.node.get("max_odometry_dt", max_odometry_dt)
    config = _replaced(config, dict(_setting(item) for item in args.set), "--set")
    if args.lidar_offset is not None:
        config = _replaced(config, {"lidar_offset_x": args.lidar_offset}, "--lidar-offset")
    reference = DEFAULT_REFERENCE_TOPIC if args.reference is None else args.reference
    try:
        options = ReplayOptions(
            **{name: value for name, value in topics.items() if value is not None},
            reference_topic=reference or None,
            reference_required=reference not in ("", DEFAULT_REFERENCE_TOPIC),
            initial=args.initial,
            initial_std=args.initial_std,
            **({} if max_odometry_dt is None else {"max_odometry_dt": max_odometry_dt}),
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    source = ReplaySource.of(args.bag, map_path, config, args.seed, options)
    if args.out:
        check_output_folder("--out", args.out)
    else:
        check_output_folder("--results", Path(args.results) / source.name)
    try:
        record = replay_bag(args.bag, load_map(map_path), config, seed=args.seed, options=options, source=source)
    except InitialPoseError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else new_run_dir(args.results, source.name, git_state())
    write_run(record, record.metrics(), out)
    if args.figures:
        from experiments.figures import draw_run_figures

        for path in draw_run_figures(out):
            _say(args, f"figure {path}")
    print(out)
    _say(args, format_metrics(record.metrics()))
    if record.warnings:
        _say(args, f"{len(record.warnings)} warning(s) about the bag's messages in {out / 'events.json'}")
    return EXIT_OK


DEFAULT_REFERENCE_TOPIC = "/ground_truth"


def _replaced(config, values, source):
    """``config`` with flat filter settings replaced; a bad name or value is a usage error naming ``source``."""
    try:
        return config.replace(source=str(source), **values)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _setting(item):
    """``KEY=VALUE`` from ``--set`` as ``(key, value)``, the value read as TOML (``0.8``, ``[0.1, 0.1, 0.2]``,
    ``"odometry"``) or else taken as a bare string (``odometry``)."""
    key, sep, text = item.partition("=")
    if not sep or not key.strip():
        raise UsageError(f"--set {item!r}: expected KEY=VALUE, e.g. --set num_particles=500")
    from experiments.tables import tomllib

    try:
        value = tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        value = text
    return key.strip(), value


def _seed(text):
    """A seed: a non-negative integer (numpy's SeedSequence takes no negative one)."""
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if seed < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return seed


def _initial(text):
    """``--initial``: ``reference``, ``global`` or ``x,y,yaw`` (m, m, rad)."""
    if text in ("reference", "global"):
        return text
    return _numbers(text, 3, "--initial", "reference, global or x,y,yaw (m, m, rad)")


def _initial_std(text):
    return _numbers(text, 3, "--initial-std", "three standard deviations sx,sy,syaw (m, m, rad)")


def _numbers(text, count, option, expected):
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(map(math.isfinite, values)):
        raise argparse.ArgumentTypeError(f"{option}: expected {expected}, got {text!r}")
    return values


def command_benchmark(args):
    from experiments.carmen import CarmenFormatError
    from experiments.real_benchmark import format_table, run_real_benchmark

    out = Path(args.out) if args.out else Path(args.results) / "benchmark_real"
    check_output_folder("--out" if args.out else "--results", out)
    try:
        rows = run_real_benchmark(args.folder, out, seed=args.seed, say=lambda line: _say(args, line))
    except (FileNotFoundError, CarmenFormatError) as exc:
        raise UsageError(str(exc)) from None
    print(format_table(rows))
    _say(args, f"results in {out}")
    return EXIT_OK


def command_import_carmen(args):
    from experiments.carmen import CarmenFormatError, import_carmen

    options = {}
    if args.resolution is not None:
        if not (math.isfinite(args.resolution) and args.resolution > 0):
            raise UsageError(f"--resolution: expected a positive number of metres, got {args.resolution}")
        options["resolution"] = args.resolution
    if args.clear_no_return is not None:
        if not (math.isfinite(args.clear_no_return) and args.clear_no_return >= 0):
            raise UsageError(f"--clear-no-return: expected 0 or more metres, got {args.clear_no_return}")
        options["clear_no_return_m"] = args.clear_no_return
    check_output_folder("--out", args.out)
    started = time.perf_counter()
    bars = {}
    labels = {"read": (f"reading {Path(args.log).name}", "kB"), "write": (f"writing {Path(args.out) / 'bag'}", "msgs")}

    def progress(stage, done, total):
        if stage not in bars:
            for bar in bars.values():
                bar.close()  # one stage at a time
            bars[stage] = _progress_bar(args, total, *labels[stage])
        bars[stage].update(done - bars[stage].n)

    try:
        summary = import_carmen(args.log, args.out, progress=progress, **options)
    except CarmenFormatError as exc:
        raise UsageError(str(exc)) from None
    finally:
        for bar in bars.values():
            bar.close()
    for warning in summary.warnings:
        _say(args, f"warning: {warning}")
    for line in summary.lines():
        _say(args, line)
    _say(args, f"wall time of the command {time.perf_counter() - started:.1f} s")
    print(args.out)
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
    run.add_argument("--seed", type=_seed, help="the run's seed (default: the scenario's)")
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

    suite = commands.add_parser(
        "suite", parents=[common], help="the whole benchmark: every scenario and robot log over seeds, one table"
    )
    suite.add_argument("--seeds", type=_seeds, help="seeds, e.g. 0-4 or 0,3 (default 0-4)")
    suite.add_argument(
        "--scenarios",
        default=str(PROJECT_ROOT / "scenarios" / "*.toml"),
        metavar="GLOB",
        help="scenario files to run (default: the project's scenarios/*.toml)",
    )
    real = suite.add_mutually_exclusive_group()
    real.add_argument(
        "--real-data", metavar="DIR", help="replay every CARMEN log of DIR (default: ../shared/data/carmen if there)"
    )
    real.add_argument("--no-real-data", action="store_true", help="run the scenarios only")
    where = suite.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    where.add_argument("--scheduler", help="address of a Dask scheduler, e.g. tcp://host:8786")
    suite.add_argument("--out", help="suite folder (default: RESULTS/suite)")
    suite.set_defaults(handler=command_suite)

    figures = commands.add_parser("figures", parents=[common], help="draw a run's, a sweep's or a suite's figures")
    figures.add_argument("results_dir", help="a run folder, a sweep folder or a suite folder")
    figures.add_argument("--no-animation", action="store_true", help="skip the particle-cloud GIF of a run")
    figures.set_defaults(handler=command_figures)

    record = commands.add_parser("record", parents=[common], help="run a scenario and write it as a ROS 2 bag")
    record.add_argument("scenario", help="scenario TOML file")
    record.add_argument("--bag", required=True, help="the bag folder to create")
    record.add_argument("--seed", type=_seed, help="the run's seed (default: the scenario's)")
    record.add_argument("--map", help="use this map instead of the scenario's")
    record.add_argument(
        "--storage",
        choices=["mcap", "sqlite3"],
        default="mcap",
        help="rosbag2 storage: mcap (the ROS 2 default since Iron, opened by Foxglove; default) or sqlite3",
    )
    record.set_defaults(handler=command_record)

    replay = commands.add_parser("replay", parents=[common], help="run the filter offline on a ROS 2 bag")
    replay.add_argument("bag", help="a rosbag2 folder, whatever its name (from the car, or racelab record)")
    replay.add_argument("--map", help="map name or YAML path (default: the --scenario's)")
    replay.add_argument("--scenario", help="take the filter settings (and map) from this scenario file")
    replay.add_argument(
        "--config",
        help="filter settings from a file: a scenario's [filter] (or a flat TOML table), or the node's params YAML "
        "(particle_filter: ros__parameters: ...; its scan_topic, odom_topic and max_odometry_dt apply too)",
    )
    replay.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="one filter setting by its name, after --config (repeatable): --set num_particles=500",
    )
    replay.add_argument("--scan-topic", help="sensor_msgs/LaserScan topic (default /scan)")
    replay.add_argument("--odom-topic", help="nav_msgs/Odometry topic (default /odom)")
    replay.add_argument(
        "--reference",
        "--truth-topic",
        dest="reference",
        help=f"reference pose topic for the error (default {DEFAULT_REFERENCE_TOPIC} when the bag has it); '' for none",
    )
    replay.add_argument(
        "--initial",
        type=_initial,
        default="reference",
        help="start: reference (the bag's /initialpose, else its first reference pose), global (the whole map) or "
        "x,y,yaw (m, m, rad); default reference",
    )
    replay.add_argument(
        "--initial-std",
        type=_initial_std,
        default=(0.1, 0.1, 0.1),
        metavar="SX,SY,SYAW",
        help="spread of the initial cloud around a pose, m, m, rad (default 0.1,0.1,0.1)",
    )
    replay.add_argument(
        "--max-odometry-dt",
        type=float,
        help="longest gap one odometry message is integrated over, s (default 0.5, the car's)",
    )
    replay.add_argument("--lidar-offset", type=float, help="lidar ahead of base_link, m (default: the bag's tf)")
    replay.add_argument("--seed", type=_seed, default=0, help="seed of the filter's generator (default 0)")
    replay.add_argument("--out", help="write the run's files straight into this folder")
    replay.add_argument("--figures", action="store_true", help="also draw the figures")
    replay.set_defaults(handler=command_replay)

    benchmark = commands.add_parser(
        "benchmark", parents=[common], help="score the filter's defaults on data: real robot logs"
    )
    benchmark.add_argument("kind", choices=["real"], help="real: import and replay every robot log in FOLDER")
    benchmark.add_argument("folder", help="a folder of CARMEN logs (*.log, *.log.gz)")
    benchmark.add_argument("--out", help="results folder (default: results/benchmark_real)")
    benchmark.add_argument("--seed", type=_seed, default=0, help="seed of the filter's generator (default 0)")
    benchmark.set_defaults(handler=command_benchmark)

    carmen = commands.add_parser(
        "import-carmen", parents=[common], help="make a replayable dataset (ROS 2 bag and map) of a CARMEN log"
    )
    carmen.add_argument("log", help="a CARMEN log, plain or gzip-compressed (e.g. intel-corrected.log.gz)")
    carmen.add_argument("--out", required=True, help="folder to write bag/ and map.yaml, map.pgm into")
    carmen.add_argument("--resolution", type=float, metavar="M", help="map cell size, m (default 0.05)")
    carmen.add_argument(
        "--clear-no-return",
        type=float,
        metavar="M",
        help="let beams without a return clear free space up to M metres (default 0: they are left out)",
    )
    carmen.set_defaults(handler=command_import_carmen)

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
        RunFileError,
        FileNotFoundError,
        FileExistsError,
    ) as exc:
        print(f"racelab: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RunWriteError as exc:  # the run finished but some of its files could not be written
        print(f"racelab: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("racelab: interrupted; finished runs are kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # Whoever read the output went away (``racelab figures DIR | head``): stop quietly, as shell tools do.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
