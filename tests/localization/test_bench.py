"""The benchmarks' instruments: the gather microbenchmark reads what the lookup reads, the fixed cost's two timings,
the thread setting and the busy neighbour."""

from __future__ import annotations

import multiprocessing

import numba
import numpy as np
import pytest
from conftest import box_room

from localization.bench.filter_bench import LAB_PARTICLES, fixed_cost
from localization.bench.neighbour import busy_neighbour
from localization.bench.raycast_bench import _gather, gather_rays_per_second, lookup_reads
from localization.bench.threads import numba_threads
from localization.raycast import range_method


def test_the_gather_kernel_reads_exactly_the_ranges_the_lookup_returns(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path))
    grid = box_room(4.0, resolution=0.1)
    method = range_method(grid, "lookup", max_range=6.0)
    rng = np.random.default_rng(0)
    poses = np.vstack([grid.sample_free_poses(500, rng), [[-9.0, 0.0, 0.0]]])  # the last one off the map
    angles = np.linspace(-2.355, 2.355, 100)
    rows, columns = lookup_reads(method, poses, angles)
    out = np.empty((poses.shape[0], angles.size))
    _gather(method.table.rows, rows, columns, method.table.quantum, out)
    np.testing.assert_array_equal(out, method.ranges(poses, angles))
    assert rows[-1] == -1 and np.all(out[-1] == 0.0)
    assert gather_rays_per_second(method, poses, angles, min_seconds=0.01) > 0


def test_the_fixed_cost_times_the_lab_sized_update_beside_the_casting_of_its_own_rays(tmp_path, monkeypatch):
    monkeypatch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path))
    before = numba.get_num_threads()
    (row,) = fixed_cost(box_room(4.0, resolution=0.1), threads=(1,), min_seconds=0.01)
    assert numba.get_num_threads() == before
    assert row["threads"] == 1 and row["rays"] == LAB_PARTICLES * 100  # the default 100 scored beams
    # The update casts the same rays and does the rest of the filter's work besides.
    assert row["update_ms"] > row["raycast_ms"] > 0
    assert row["ratio"] == pytest.approx(row["update_ms"] / row["raycast_ms"])


def test_the_thread_setting_holds_in_the_block_is_capped_at_the_process_maximum_and_is_restored():
    before = numba.get_num_threads()
    with numba_threads(1) as count:
        assert count == numba.get_num_threads() == 1
    assert numba.get_num_threads() == before
    with numba_threads(10_000) as count:
        assert count == numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    with pytest.raises(RuntimeError), numba_threads(1):
        raise RuntimeError("the benchmark failed")
    assert numba.get_num_threads() == before


def _children():
    return [child for child in multiprocessing.active_children() if child.name.startswith("busy-")]


def test_the_busy_neighbour_runs_while_the_block_runs_and_not_after():
    with busy_neighbour("spin", "basement_loop"):
        (child,) = _children()
        assert child.is_alive()
    child.join(timeout=5)
    assert not child.is_alive() and _children() == []
    with busy_neighbour(None, "basement_loop"):
        assert _children() == []
    with pytest.raises(ValueError, match="expected one of"):
        with busy_neighbour("yes", "basement_loop"):
            pass
