"""Draw the README's "Convergence is not correctness" figure: ``python docs/figures/converged_but_lost.py`` runs
``docs/figures/converged_but_lost.toml`` and writes ``docs/figures/converged_but_lost.png``.

The scenario is the default experiment's first 20 s with the filter's old lab settings and a wheel slip that
doubles the odometry's speed for 3 s: the particle cloud follows the odometry up a hallway, ahead of the car, and
stays tight. The figure (:func:`experiments.figures.converged_but_lost.converged_but_lost_figure`) has the seed
report's convergence percentage, the true position error and the health score with the lost detector on one time
axis; the script prints the instant the filter is farthest from the car while the convergence percentage calls it
converged, the numbers the README quotes.

``--from-run DIR`` draws from a run folder already written (by ``racelab run`` or ``--keep-run``) without
simulating.
"""

from __future__ import annotations

import argparse
import io
import tempfile
from pathlib import Path

from experiments.figures.converged_but_lost import CONVERGED_PCT, converged_but_lost_figure, worst_converged_but_lost
from experiments.figures.style import PNG_DPI, RC, format_number, run_label
from experiments.metrics import LOST_ERROR_M
from experiments.results import load_run, write_atomically, write_run

HERE = Path(__file__).resolve().parent
SCENARIO = HERE / "converged_but_lost.toml"
OUTPUT = HERE / "converged_but_lost.png"


def simulate(scenario_path, seed, run_dir):
    """Run ``scenario_path`` in closed loop with ``seed`` (the scenario's when None) into ``run_dir``."""
    from experiments.runner import run_episode
    from experiments.scenario import load_scenario

    record = run_episode(load_scenario(scenario_path), seed)
    return write_run(record, record.metrics(), run_dir)


def draw(run_dir, path=OUTPUT):
    """Draw the figure of the run folder ``run_dir`` into ``path`` (PNG, 150 dpi).

    Returns
    -------
    run : experiments.results.RunResult
        The run, read back from ``run_dir``.
    worst : experiments.figures.converged_but_lost.ConvergedButLost or None
        The converged-but-lost sample with the largest position error (None if the run has none).
    """
    import matplotlib

    run = load_run(run_dir)
    figure = converged_but_lost_figure(run)
    buffer = io.BytesIO()
    with matplotlib.rc_context(RC):
        figure.savefig(buffer, format="png", dpi=PNG_DPI)
    write_atomically(path, buffer.getvalue())
    Path(path).chmod(0o644)  # readable by all, as a checked-in file is (the temporary file was private)
    return run, worst_converged_but_lost(run)


def describe(run, worst):
    """The numbers the README quotes, one line."""
    if worst is None:
        return (
            f"{run_label(run)}: the convergence % never reads {CONVERGED_PCT:g} % or more while the error is above "
            f"{LOST_ERROR_M:g} m"
        )
    flag = "flags" if worst.lost_detected else "does not flag"
    return (
        f"{run_label(run)}: at t = {format_number(worst.t, 's')} {format_number(worst.convergence_pct, '%')} of the "
        f"particles are within the convergence radius of their mean while the estimate is "
        f"{format_number(worst.error_m, 'm')} from the car (health {format_number(worst.health)}, the lost detector "
        f"{flag} it); converged (>= {CONVERGED_PCT:g} %) but lost (> {LOST_ERROR_M:g} m) for "
        f"{format_number(worst.duration_s, 's')} in all"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=SCENARIO, help=f"scenario TOML (default {SCENARIO})")
    parser.add_argument("--seed", type=int, default=None, help="the run's seed (default: the scenario's)")
    parser.add_argument("--out", type=Path, default=OUTPUT, help=f"PNG to write (default {OUTPUT})")
    parser.add_argument("--keep-run", type=Path, default=None, help="write the run's files into this folder")
    parser.add_argument("--from-run", type=Path, default=None, help="draw from this run folder, without simulating")
    args = parser.parse_args(argv)
    if args.from_run is not None:
        run, worst = draw(args.from_run, args.out)
    elif args.keep_run is not None:
        run, worst = draw(simulate(args.scenario, args.seed, args.keep_run), args.out)
    else:
        with tempfile.TemporaryDirectory() as folder:
            run, worst = draw(simulate(args.scenario, args.seed, Path(folder) / "run"), args.out)
    print(args.out)
    print(describe(run, worst))


if __name__ == "__main__":
    main()
