"""Report figures drawn from a run's or a sweep's result files, never by simulating again.

:func:`draw_run_figures` writes into ``<run>/figures/``:

==========================  ===========================================================================
``convergence``             the seed report's Figure 1: particles within 0.1 m of their mean over time
``convergence_slopes``      the seed report's Figure 2: the recovery slope of each dip, their average
``errors``                  position and heading error with the filter's 2-sigma band
``trajectory``              truth, estimate, odometry and particle clouds on the map
``particles.gif``           the particle cloud following the car (``animation=True``)
==========================  ===========================================================================

When the run's time series has a ``health`` column, ``convergence`` has a second panel on its time axis: the health
score, the spans the lost detector flags and the spans the pose is truly lost (:mod:`experiments.figures.health`).
:func:`experiments.figures.converged_but_lost.converged_but_lost_figure` (the convergence percentage, the error and
the health of one run, showing whether a tight cloud is in the wrong place) is not drawn here;
``docs/figures/converged_but_lost.py`` draws it for the README.

:func:`draw_sweep_figures` writes into ``<sweep>/figures/`` a heat map (``heatmap_<metric>``) of each error metric
averaged over seeds across the first two grid keys, and its mean and spread across seeds against each grid key
(``seeds_<metric>``). :func:`draw_suite_figures` writes into ``<suite>/figures/`` each case's position error per
seed (``case_<case>``) and the suite's summary (``summary``). Static figures are saved as PNG (150 dpi) and PDF.

Figures are built on matplotlib's Agg canvas without pyplot, so they draw on a headless machine and in worker
processes; matplotlib is imported inside the functions only.
"""

from __future__ import annotations

import logging
from pathlib import Path

from experiments.results import load_run

FIGURES_DIR = "figures"
SWEEP_METRICS = ("rmse_xy_m", "p95_xy_m")

_log = logging.getLogger(__name__)


def draw_run_figures(run_dir, animation=True):
    """Draw the figures of a finished run into ``run_dir/figures/``.

    Parameters
    ----------
    run_dir : path
        A folder written by :func:`experiments.results.write_run`.
    animation : bool
        Also write ``particles.gif`` (when the run has at least two particle snapshots).

    Returns
    -------
    list of Path
        The files written.
    """
    from experiments.figures.animation import write_particle_animation
    from experiments.figures.convergence import convergence_figure, slopes_figure
    from experiments.figures.errors import errors_figure
    from experiments.figures.map_background import load_run_map
    from experiments.figures.style import save_figure
    from experiments.figures.trajectory import trajectory_figure

    run = load_run(run_dir)
    out = Path(run_dir) / FIGURES_DIR
    grid = load_run_map(run)
    paths = []
    paths += save_figure(convergence_figure(run), out, "convergence")
    paths += save_figure(slopes_figure(run), out, "convergence_slopes")
    paths += save_figure(errors_figure(run), out, "errors")
    paths += save_figure(trajectory_figure(run, grid), out, "trajectory")
    if animation and len(run.particle_times) > 1:
        paths.append(write_particle_animation(run, out / "particles.gif", grid))
    return paths


def draw_sweep_figures(sweep_dir, metrics=SWEEP_METRICS):
    """Draw the figures of a sweep from its ``summary.csv`` into ``sweep_dir/figures/``.

    Parameters
    ----------
    sweep_dir : path
        A folder written by :func:`experiments.sweep.run_sweep`.
    metrics : sequence of str
        Metric columns to draw: a heat map (with at least two grid keys) and a mean ± std figure each; a metric
        that no finished run has a value of is skipped (logged).

    Returns
    -------
    list of Path
        The files written.
    """
    from experiments.figures.heatmap import heatmap_figure
    from experiments.figures.seeds import seeds_figure
    from experiments.figures.style import save_figure
    from experiments.figures.sweep_summary import read_summary

    summary = read_summary(sweep_dir)
    out = Path(sweep_dir) / FIGURES_DIR
    paths = []
    for metric in metrics:
        if summary.missing_values(metric) == len(summary.rows):
            _log.warning("%s: no finished run has a value of %s: no figures of it", sweep_dir, metric)
            continue
        heatmap = heatmap_figure(summary, metric)
        if heatmap is not None:
            paths += save_figure(heatmap, out, f"heatmap_{metric}")
        paths += save_figure(seeds_figure(summary, metric), out, f"seeds_{metric}")
    return paths


def draw_suite_figures(suite_dir):
    """Draw the figures of a suite from its ``suite.json`` into ``suite_dir/figures/``.

    Parameters
    ----------
    suite_dir : path
        A folder written by :func:`experiments.suite.run_suite`.

    Returns
    -------
    list of Path
        The files written: ``case_<case>`` for each case with a finished run, and ``summary``.
    """
    from experiments.figures.style import save_figure
    from experiments.figures.suite import case_figure, summary_figure
    from experiments.suite import read_suite

    suite = read_suite(suite_dir)
    out = Path(suite_dir) / FIGURES_DIR
    paths = []
    for entry in suite["cases"]:
        if entry["done"]:
            paths += save_figure(case_figure(suite, entry["case"]), out, f"case_{entry['case'].replace('/', '_')}")
    if suite["cases"]:
        paths += save_figure(summary_figure(suite), out, "summary")
    return paths
