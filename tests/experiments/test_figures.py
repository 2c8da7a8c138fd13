"""Report figures: drawn from the result files alone, with the values the metrics define."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json

import numpy as np
import pytest
from PIL import Image

import experiments.figures.style
import experiments.runner
import racesim.simulator
from experiments.figures import draw_run_figures, draw_sweep_figures
from experiments.figures.converged_but_lost import converged_but_lost_figure, worst_converged_but_lost
from experiments.figures.convergence import convergence_figure, slopes_figure
from experiments.figures.heatmap import heatmap_figure
from experiments.figures.seeds import seeds_figure
from experiments.figures.style import PNG_DPI, format_number
from experiments.figures.sweep_summary import read_summary
from experiments.figures.time_axis import LABEL_FONT_PT, held_intervals, label_layout
from experiments.figures.trajectory import trajectory_figure
from experiments.results import RunResult, load_run, write_run
from experiments.runner import run_episode
from experiments.scenario import load_scenario
from experiments.timeseries import TIMESERIES_COLUMNS
from localization.map import OccupancyGrid

SWERVE_AND_KIDNAP = """
[recording]
particle_snapshot_hz = 5.0
particle_snapshot_count = 50

[[disturbances]]
kind = "swerve"
at_s = 1.0
steering_deg = 15.0
duration_s = 0.4

[[disturbances]]
kind = "kidnap"
at_s = 2.0
to = { x = 4.0, y = 0.2, theta_deg = 0.0 }
"""
RUN_FIGURES = ("convergence", "convergence_slopes", "errors", "trajectory")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, scenario_file):
    """A real 3 s closed-loop run on basement_loop with a swerve and a kidnapping, written as a run folder."""
    folder = tmp_path_factory.mktemp("run")
    record = run_episode(load_scenario(scenario_file(folder, "short", 3.0, SWERVE_AND_KIDNAP)))
    return write_run(record, record.metrics(), folder / "short_run", command=["test"])


def no_simulation(*args, **kwargs):
    raise AssertionError("figures must be drawn from the result files, not by simulating")


def synthetic_run(path, t, convergence_pct, disturbances=(), map_path=None, **columns):
    """A RunResult with the given time series (other columns zero) and two particle snapshots."""
    timeseries = {name: np.zeros_like(t) for name in TIMESERIES_COLUMNS}
    timeseries.update(t=t, convergence_pct=convergence_pct, **columns)
    return RunResult(
        path=path,
        timeseries=timeseries,
        metrics={"rmse_xy_m": 0.1},
        events={"disturbances": list(disturbances), "collisions": []},
        particle_times=np.array([t[0], t[-1]]),
        particles=np.zeros((2, 10, 3), dtype=np.float32),
        manifest={"scenario": "synthetic", "seed": 7, "map": map_path},
        settings={},
    )


def test_run_figures_are_drawn_from_the_files_alone(run_dir, monkeypatch):
    monkeypatch.setattr(experiments.runner, "run_episode", no_simulation)
    monkeypatch.setattr(racesim.simulator.Simulator, "__init__", no_simulation)

    paths = draw_run_figures(run_dir)

    expected = {f"{name}{suffix}" for name in RUN_FIGURES for suffix in (".png", ".pdf")} | {"particles.gif"}
    assert {p.name for p in paths} == expected
    assert all(p.parent == run_dir / "figures" and p.stat().st_size > 0 for p in paths)
    for name in RUN_FIGURES:
        with Image.open(run_dir / "figures" / f"{name}.png") as image:
            assert image.format == "PNG"
            assert image.info["dpi"] == pytest.approx((PNG_DPI, PNG_DPI), abs=0.05)
            width, height = image.size
            assert 800 <= width <= 2400 and 400 <= height <= 2400
        assert (run_dir / "figures" / f"{name}.pdf").read_bytes().startswith(b"%PDF-")
    run = load_run(run_dir)
    with Image.open(run_dir / "figures" / "particles.gif") as gif:
        assert gif.format == "GIF"
        assert gif.n_frames == min(len(run.particle_times), 150) > 1
        assert gif.size[0] == 480


def test_without_animation_no_gif_is_written(run_dir, tmp_path, monkeypatch):
    saved = []
    monkeypatch.setattr(experiments.figures.style, "save_figure", lambda figure, folder, stem: saved.append(stem) or [])
    (run_dir / "figures" / "particles.gif").unlink(missing_ok=True)

    assert draw_run_figures(run_dir, animation=False) == []

    assert saved == list(RUN_FIGURES)
    assert not (run_dir / "figures" / "particles.gif").exists()


def test_slope_segments_and_labels_are_the_dips_of_the_metric(tmp_path):
    t = np.arange(400) * 0.025
    # Two dips: to 40 % at 2.5 s, back at 3.0 s (120 %/s); to 70 % at 6.2 s, back at 7.2 s (30 %/s).
    pct = np.interp(t, [0, 2, 2.5, 3, 6, 6.2, 7.2, 10], [100, 100, 40, 100, 100, 70, 100, 100])
    figure = slopes_figure(synthetic_run(tmp_path, t, pct))

    axes = figure.axes[0]
    segments = [
        (list(line.get_xdata()), list(line.get_ydata())) for line in axes.lines if line.get_gid() == "dip-slope"
    ]
    assert segments == [
        (pytest.approx([2.5, 3.0]), pytest.approx([40.0, 100.0])),
        (pytest.approx([6.2, 7.2]), pytest.approx([70.0, 100.0])),
    ]
    labels = [text.get_text() for text in axes.texts if text.get_gid() == "dip-slope-label"]
    assert labels == ["120 %/s", "30.0 %/s"]
    assert "average convergence rate 75.0 %/s over 2 dips" in axes.get_title()


def test_a_run_without_dips_says_so(tmp_path):
    t = np.arange(200) * 0.025
    figure = slopes_figure(synthetic_run(tmp_path, t, np.full_like(t, 100.0)))
    axes = figure.axes[0]
    assert not [line for line in axes.lines if line.get_gid() == "dip-slope"]
    assert [text.get_text() for text in axes.texts if text.get_gid() == "no-dips"]
    assert "no convergence rate" in axes.get_title()


def by_gid(artists, gid):
    return [artist for artist in artists if artist.get_gid() == gid]


def span_extents(axes, gid):
    """``(start, end)`` of each bar of the one broken_barh collection with ``gid`` on ``axes``."""
    (collection,) = by_gid(axes.collections, gid)
    return [(float(path.vertices[:, 0].min()), float(path.vertices[:, 0].max())) for path in collection.get_paths()]


def legend_texts(figure):
    return [text.get_text() for legend in figure.legends for text in legend.get_texts()]


def without_health(run):
    """``run`` as an older result folder reads: no health, lost detector or particle count columns."""
    columns = {k: v for k, v in run.timeseries.items() if k not in ("health", "lost_detected", "num_particles")}
    return dataclasses.replace(run, timeseries=columns)


def detector_run(path, num_particles=200.0):
    """10 s at 10 Hz: truly lost (1 m off) from 2.5 s to 5.0 s, flagged from 3.0 s to 4.5 s and from 8.0 s on."""
    t = np.arange(100) * 0.1
    error = np.where((t > 2.45) & (t < 4.95), 1.0, 0.05)
    flags = np.where(((t > 2.95) & (t < 4.45)) | (t > 7.95), 1.0, 0.0)
    health = np.clip(1.0 - 0.8 * flags - 0.3 * (error > 0.5), 0.0, 1.0) + 0.01 * np.sin(t)
    run = synthetic_run(
        path,
        t,
        np.full_like(t, 99.0),
        error_xy_m=error,
        health=health,
        lost_detected=flags,
        num_particles=np.broadcast_to(np.asarray(num_particles, dtype=float), t.shape).copy(),
    )
    settings = {"filter": {"health_tolerance": 0.3, "health_time_constant": 0.3, "lost_below": 0.5}}
    return dataclasses.replace(run, settings=settings)


def test_held_intervals_hold_each_sample_until_the_next():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    assert held_intervals(t, [True, True, False, False, True, False]) == [(0.0, 2.0), (4.0, 5.0)]
    assert held_intervals(t, [False, False, False, True, True, True]) == [(3.0, 5.0)]  # the last sample holds 0 s
    assert held_intervals(t, [False] * 6) == []
    assert held_intervals(np.zeros(0), np.zeros(0, bool)) == []


def test_the_health_panel_draws_the_health_and_the_spans_of_the_detector_and_the_truth(tmp_path):
    run = detector_run(tmp_path)

    figure = convergence_figure(run)

    convergence, health = figure.axes  # a constant particle count: no twin axis
    assert convergence.get_shared_x_axes().joined(convergence, health)
    (line,) = by_gid(health.lines, "health")
    np.testing.assert_array_equal(line.get_ydata(), run.timeseries["health"])
    np.testing.assert_array_equal(line.get_xdata(), run.timeseries["t"])
    # By hand: flags on the samples at 3.0-4.4 s (held to 4.5 s) and 8.0 s to the last sample, 9.9 s.
    assert span_extents(health, "lost-detected") == [pytest.approx((3.0, 4.5)), pytest.approx((8.0, 9.9))]
    assert span_extents(health, "truly-lost") == [pytest.approx((2.5, 5.0))]
    (threshold,) = by_gid(health.lines, "lost-below")
    assert len(threshold.get_ydata()) == 0  # relative to the detector's baseline: a legend entry only
    # Lost 2.5 s, 1.5 s of it flagged; tracking 7.4 s (the last sample holds 0 s), 1.9 s of it flagged.
    assert health.get_title(loc="left") == (
        "truly lost 2.50 s of 9.90 s, the detector flagged 60.0 % of it; false alarms 25.7 % of the tracking time"
    )
    legend = legend_texts(figure)
    assert "lost detector flags the pose (3.40 s)" in legend
    assert "truly lost: position error above 0.5 m (2.50 s)" in legend
    assert "health: share of returns within 0.3 m of the map's range" in legend
    assert "flagged: health smoothed over 0.3 s < 0.5 x its baseline" in legend
    assert health.get_xlabel() == "time (s)" and convergence.get_xlabel() == ""
    figure.canvas.draw()


def test_a_varying_particle_count_goes_on_a_twin_axis(tmp_path):
    count = np.where(np.arange(100) < 50, 200.0, 1200.0)
    run = detector_run(tmp_path, num_particles=count)

    figure = convergence_figure(run)

    assert len(figure.axes) == 3
    (step,) = by_gid(figure.axes[2].lines, "num-particles")
    np.testing.assert_array_equal(step.get_ydata(), count)
    assert figure.axes[2].get_ylabel() == "particles"
    assert "particle count (right axis)" in legend_texts(figure)


def test_a_run_without_health_draws_the_convergence_figure_as_before(tmp_path):
    run = without_health(detector_run(tmp_path))

    figure = convergence_figure(run)

    (axes,) = figure.axes
    assert axes.get_xlabel() == "time (s)"
    assert not figure.legends
    np.testing.assert_array_equal(axes.lines[0].get_ydata(), run.timeseries["convergence_pct"])
    assert len(converged_but_lost_figure(run).axes) == 2  # convergence and error, no health panel
    figure.canvas.draw()


def test_the_convergence_figure_of_a_real_run_has_its_health_panel(run_dir):
    run = load_run(run_dir)
    health = convergence_figure(run).axes[1]
    (line,) = by_gid(health.lines, "health")
    np.testing.assert_array_equal(line.get_ydata(), run.timeseries["health"])


def test_converged_but_lost_marks_the_converged_spans_of_a_lost_filter(tmp_path):
    t = np.arange(200) * 0.05
    # The cloud is tight (99 %) while the error ramps to 6 m from 2 s to 6 s; it spreads (60 %) from 7 s to 8 s.
    convergence = np.where((t > 6.95) & (t < 7.95), 60.0, 99.0)
    error = np.interp(t, [0.0, 2.0, 6.0, 9.0, 10.0], [0.05, 0.05, 6.0, 0.3, 0.3])
    run = detector_run(tmp_path)
    run = dataclasses.replace(
        run,
        timeseries={
            **{k: np.interp(t, run.timeseries["t"], v) for k, v in run.timeseries.items()},
            "t": t,
            "convergence_pct": convergence,
            "error_xy_m": error,
        },
    )

    worst = worst_converged_but_lost(run)
    figure = converged_but_lost_figure(run)

    assert worst.t == pytest.approx(6.0) and worst.error_m == pytest.approx(6.0) and worst.convergence_pct == 99.0
    lost = error > 0.5
    expected = held_intervals(t, lost & (convergence >= 90.0))
    assert len(expected) == 2  # split by the spread from 7 s to 8 s
    error_axes = figure.axes[1]
    assert span_extents(error_axes, "converged-but-lost") == [pytest.approx(span) for span in expected]
    assert worst.duration_s == pytest.approx(sum(end - start for start, end in expected))
    (label,) = by_gid(error_axes.texts, "worst-label")
    assert (
        label.get_text()
        == "t = 6.00 s: 99.0 % of the particles within 0.1 m of their mean, the estimate 6.00 m from the car"
    )
    assert "99.0 % converged, 6.00 m off" in figure.axes[0].get_title()
    figure.canvas.draw()


def test_a_filter_never_converged_while_lost_says_so(tmp_path):
    t = np.arange(100) * 0.1
    run = synthetic_run(tmp_path, t, np.full_like(t, 100.0), error_xy_m=np.full_like(t, 0.05))
    assert worst_converged_but_lost(run) is None
    figure = converged_but_lost_figure(run)
    assert span_extents(figure.axes[1], "converged-but-lost") == []
    assert not by_gid(figure.axes[1].texts, "worst-label")
    assert "never calls a lost filter converged" in figure.axes[0].get_title()


def test_disturbance_labels_never_overlap():
    disturbances = [
        {"kind": kind, "start_s": start, "end_s": end}
        for kind, start, end in [
            ("accelerate", 6.0, 7.0),
            ("swerve", 6.5, 6.9),
            ("odometry_bias", 7.2, 9.0),
            ("kidnap", 8.0, 8.0),
            ("brake", 8.1, 8.5),
            ("lidar_dropout", 30.0, 31.0),
        ]
    ]
    seconds_per_point = 0.02
    layout = label_layout(disturbances, seconds_per_point)

    assert layout[-1] == (30.5, 0)  # nothing near it: centred on its span, lowest row
    spans = [
        (level, centre - half, centre + half)
        for item, (centre, level) in zip(disturbances, layout, strict=True)
        for half in [0.5 * (0.62 * LABEL_FONT_PT * len(item["kind"]) + 4.0) * seconds_per_point]
    ]
    for (level_a, low_a, high_a), (level_b, low_b, high_b) in itertools.combinations(spans, 2):
        assert level_a != level_b or high_a <= low_b or high_b <= low_a


def test_trajectory_view_clips_odometry_that_leaves_the_map(tmp_path):
    grid = OccupancyGrid(np.zeros((200, 200), bool), np.ones((200, 200), bool), 0.1, (-10.0, -10.0, 0.0))
    t = np.linspace(0.0, 5.0, 50)
    run = synthetic_run(
        tmp_path, t, np.full_like(t, 100.0), true_x=t, est_x=t, odom_x=t, odom_y=np.linspace(0.0, 500.0, 50)
    )
    run.events["collisions"].append({"t": 2.0, "x": 2.0, "y": 0.0, "other": "wall", "speed_mps": 1.0})
    axes = trajectory_figure(run, grid).axes[0]
    low, high = axes.get_ylim()
    assert -10.0 - 3.0 < low and high < 10.0 + 3.0  # the 20 m map plus the margin, not 500 m of drift
    legend = [text.get_text() for legend in axes.figure.legends for text in legend.get_texts()]
    assert "odometry, dead-reckoned (leaves the view)" in legend
    assert "collision (1)" in legend
    assert "particles at 2 instants" in legend


def test_a_run_whose_map_is_gone_is_drawn_without_it(tmp_path):
    t = np.linspace(0.0, 5.0, 50)
    run = synthetic_run(tmp_path, t, np.full_like(t, 100.0), map_path="/nowhere/no_such_map_xyz.yaml", true_x=t)
    axes = trajectory_figure(run).axes[0]
    assert "map not found" in axes.get_title()
    assert not axes.images


def write_summary(folder, keys, rows):
    """A summary.csv with the sweep's column order: run, grid keys, seed, status, metrics."""
    folder.mkdir(parents=True, exist_ok=True)
    columns = ["run", *keys, "seed", "status", "rmse_xy_m", "p95_xy_m", "lost"]
    with (folder / "summary.csv").open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({"run": "__".join(f"{k}={row[k]}" for k in (*keys, "seed")), **row})
    return folder


def two_key_rows(rng):
    rows = []
    for a in (0.1, 0.2):
        for b in (1, 2, 3):
            for seed in range(3):
                value = rng.uniform(0.05, 0.5)
                rows.append(
                    {
                        "a": a,
                        "b": b,
                        "seed": seed,
                        "status": "done",
                        "rmse_xy_m": value,
                        "p95_xy_m": 2 * value,
                        "lost": False,
                    }
                )
    rows[0]["rmse_xy_m"] = ""  # a finished run without a value: left out of its cell's mean
    rows.append({"a": 0.2, "b": 3, "seed": 3, "status": "failed", "rmse_xy_m": "", "p95_xy_m": "", "lost": ""})
    rows.append({"a": 0.1, "b": 1, "seed": 3, "status": "pending", "rmse_xy_m": "", "p95_xy_m": "", "lost": ""})
    return rows


def expected_means(rows, x_key, y_key, metric, **fixed):
    """Seed means computed directly from the rows: rows by y value, columns by x value."""
    xs = sorted({r[x_key] for r in rows})
    ys = sorted({r[y_key] for r in rows})
    means = np.full((len(ys), len(xs)), np.nan)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            values = [
                r[metric]
                for r in rows
                if r[x_key] == x
                and r[y_key] == y
                and r["status"] == "done"
                and r[metric] != ""
                and all(r[k] == v for k, v in fixed.items())
            ]
            means[i, j] = sum(values) / len(values)
    return means


def test_heatmap_colours_go_logarithmic_over_more_than_a_decade(tmp_path):
    import matplotlib.colors

    rows = [r for r in two_key_rows(np.random.default_rng(3)) if r["status"] == "done" and r["rmse_xy_m"] != ""]
    summary = read_summary(write_summary(tmp_path / "linear", ["a", "b"], rows))
    assert type(heatmap_figure(summary, "rmse_xy_m").axes[0].images[0].norm) is matplotlib.colors.Normalize
    for row in rows:
        if row["a"] == 0.1 and row["b"] == 1:
            row["rmse_xy_m"] = 30.0  # a lost setting beside good ones
    summary = read_summary(write_summary(tmp_path / "lost", ["a", "b"], rows))
    figure = heatmap_figure(summary, "rmse_xy_m")
    assert isinstance(figure.axes[0].images[0].norm, matplotlib.colors.LogNorm)
    assert figure.axes[-1].get_ylabel().endswith(", log scale")


def test_heatmap_cells_are_the_seed_means(tmp_path):
    rows = two_key_rows(np.random.default_rng(3))
    summary = read_summary(write_summary(tmp_path / "sweep", ["a", "b"], rows))

    figure = heatmap_figure(summary, "rmse_xy_m")

    axes = figure.axes[0]
    expected = expected_means(rows, "a", "b", "rmse_xy_m")
    np.testing.assert_allclose(np.ma.filled(axes.images[0].get_array(), np.nan), expected, rtol=1e-12)
    cells = {
        (round(text.get_position()[1]), round(text.get_position()[0])): text.get_text().split("\n")[0]
        for text in axes.texts
        if text.get_gid() == "cell"
    }
    assert cells == {(i, j): format_number(v) for (i, j), v in np.ndenumerate(expected)}
    assert [tick.get_text() for tick in axes.get_xticklabels()] == ["0.1", "0.2"]
    assert "2 of 20 runs skipped: 1 failed, 1 pending" in figure.get_suptitle()
    assert "1 finished run without a value" in figure.get_suptitle()


def test_a_third_grid_key_gives_one_heatmap_per_value(tmp_path):
    rng = np.random.default_rng(5)
    rows = [
        {
            "a": a,
            "b": b,
            "c": c,
            "seed": seed,
            "status": "done",
            "rmse_xy_m": rng.uniform(0, 1),
            "p95_xy_m": 1.0,
            "lost": False,
        }
        for a in (1, 2)
        for b in ("x", "y")
        for c in ("low", "high")
        for seed in range(2)
    ]
    summary = read_summary(write_summary(tmp_path / "sweep", ["a", "b", "c"], rows))

    figure = heatmap_figure(summary, "rmse_xy_m")

    panels = [axes for axes in figure.axes if axes.images]
    assert [axes.get_title() for axes in panels] == ["c = low", "c = high"]  # the file's order
    for axes, c in zip(panels, ("low", "high"), strict=True):
        expected = expected_means(rows, "a", "b", "rmse_xy_m", c=c)
        np.testing.assert_allclose(axes.images[0].get_array(), expected, rtol=1e-12)
    assert len({axes.images[0].get_clim() for axes in panels}) == 1  # one colour scale


def test_one_grid_key_draws_the_seed_spread_but_no_heatmap(tmp_path):
    rows = [
        {"noise": n, "seed": seed, "status": "done", "rmse_xy_m": n + 0.01 * seed, "p95_xy_m": "", "lost": True}
        for n in (0.4, 0.1, 0.2)
        for seed in range(3)
    ]
    sweep = write_summary(tmp_path / "sweep", ["noise"], rows)

    paths = draw_sweep_figures(sweep)

    assert {p.name for p in paths} == {"seeds_rmse_xy_m.png", "seeds_rmse_xy_m.pdf"}  # p95_xy_m: no values
    axes = seeds_figure(read_summary(sweep), "rmse_xy_m").axes[0]
    (bars,) = axes.containers
    data_line = bars.lines[0]
    np.testing.assert_allclose(data_line.get_xdata(), [0.1, 0.2, 0.4])
    np.testing.assert_allclose(data_line.get_ydata(), [0.11, 0.21, 0.41])
    assert "9 finished runs without a value" in seeds_figure(read_summary(sweep), "p95_xy_m").get_suptitle()


def test_sweep_figures_are_png_and_pdf(tmp_path, monkeypatch):
    monkeypatch.setattr(experiments.runner, "run_episode", no_simulation)
    sweep = write_summary(tmp_path / "sweep", ["a", "b"], two_key_rows(np.random.default_rng(1)))
    run = sweep / "runs" / "a=0.1__b=1__seed=1"
    run.mkdir(parents=True)
    (run / "manifest.json").write_text(json.dumps({"scenario": "stata_disturbances"}))

    paths = draw_sweep_figures(sweep)

    names = {p.name for p in paths}
    assert names == {
        f"{kind}_{m}.{s}" for kind in ("heatmap", "seeds") for m in ("rmse_xy_m", "p95_xy_m") for s in ("png", "pdf")
    }
    for path in paths:
        if path.suffix == ".png":
            with Image.open(path) as image:
                assert image.format == "PNG"
        else:
            assert path.read_bytes().startswith(b"%PDF-")
    assert "scenario stata_disturbances" in heatmap_figure(read_summary(sweep), "rmse_xy_m").get_suptitle()
