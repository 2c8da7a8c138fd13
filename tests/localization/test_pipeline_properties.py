"""Property-based tests of the message handlers and the twist integrator: random streams of valid and broken
messages never raise out of a handler, never put a NaN in a pose, and every fault comes back as a warning that
says which stream it was on."""

from __future__ import annotations

import math

import numpy as np
from conftest import box_room
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from localization.config import FilterConfig
from localization.map import OccupancyGrid
from localization.odometry import TwistIntegrator
from localization.pipeline import Localizer

ROOM = box_room(4.0, resolution=0.1)
SOURCES = {"map", "initial_pose", "odometry", "scan"}
MAX_DT = 0.5

any_float = st.floats(allow_nan=True, allow_infinity=True)
plausible_float = st.floats(-50.0, 50.0)
number = st.one_of(plausible_float, any_float, st.integers(-(10**20), 10**20))
junk = st.one_of(st.none(), st.text(max_size=3), st.lists(st.integers(), max_size=2))


# --- TwistIntegrator ------------------------------------------------------------------------------------------------

stamps_s = st.one_of(st.floats(-10.0, 10.0), any_float)
twist_call = st.tuples(st.just("step"), stamps_s, number, number, number)
advance_call = st.tuples(st.just("advance"), stamps_s)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.one_of(twist_call, advance_call), max_size=60))
def test_twist_integrator_steps_are_finite_bounded_and_never_raise(calls):
    integrator = TwistIntegrator(max_dt=MAX_DT, max_speed=30.0, max_yaw_rate=30.0)
    for name, stamp, *twist in calls:
        step = integrator.step(stamp, *twist) if name == "step" else integrator.advance(stamp)
        if step.odometry is not None:
            assert step.odometry.shape == (3,) and np.all(np.isfinite(step.odometry))
            # No step covers more than max_dt at the speed limits.
            assert math.hypot(*step.odometry[:2]) <= 30.0 * MAX_DT + 1e-9
            assert abs(step.odometry[2]) <= 30.0 * MAX_DT + 1e-9
        assert step.warning is None or (isinstance(step.warning, str) and step.warning)
        latest = integrator.latest_message_stamp
        if latest is not None:
            # Extrapolation never carries the clock more than max_dt past the newest message.
            assert integrator.previous_stamp <= latest + MAX_DT + 1e-9


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 100.0), min_size=2, max_size=40), st.floats(-1.0, 1.0))
def test_the_displacement_of_a_clean_stream_is_its_twist_times_its_duration(stamps, speed):
    stamps = sorted(set(round(s, 6) for s in stamps))
    integrator = TwistIntegrator(max_dt=1e9)
    distance = 0.0
    for stamp in stamps:
        step = integrator.step(stamp, speed, 0.0, 0.0)
        assert step.warning is None
        distance += 0.0 if step.odometry is None else step.odometry[0]
    assert math.isclose(distance, speed * (stamps[-1] - stamps[0]), rel_tol=1e-9, abs_tol=1e-9)


# --- Localizer handlers ---------------------------------------------------------------------------------------------

stamp_ns = st.one_of(st.integers(0, 10**10), st.integers(-(10**12), 10**19), any_float, junk)
ranges = st.one_of(
    st.lists(st.one_of(st.floats(0.0, 6.0), any_float), min_size=0, max_size=40).map(np.array),
    st.integers(0, 40).map(lambda n: np.full(n, 1.5)),
    junk,
)


def _angles(count, kind):
    if kind == "increasing":
        return np.linspace(-2.0, 2.0, count)
    if kind == "decreasing":
        return np.linspace(2.0, -2.0, count)
    if kind == "nan":
        return np.full(count, np.nan)
    return np.zeros(count)  # not monotonic


angles_kind = st.sampled_from(["increasing", "decreasing", "nan", "flat"])
pose = st.one_of(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.lists(number, max_size=4), junk)
covariance = st.one_of(
    st.none(),
    st.floats(0.0, 1.0).map(lambda v: np.eye(3) * v),
    st.lists(any_float, min_size=9, max_size=9).map(lambda v: np.reshape(v, (3, 3))),
    junk,
)
small_grid = st.integers(0, 3).map(lambda k: box_room(2.0 + k, resolution=0.1))
occupied_grid = st.just(OccupancyGrid(np.ones((10, 10), bool), np.ones((10, 10), bool), 0.1, [0.0, 0.0, 0.0]))

message = st.one_of(
    st.tuples(st.just("odometry"), stamp_ns, number, number, number),
    st.tuples(st.just("scan"), stamp_ns, ranges, angles_kind),
    st.tuples(st.just("initial_pose"), pose, covariance),
    st.tuples(st.just("map"), st.one_of(small_grid, occupied_grid)),
    st.tuples(st.just("global")),
)


def _feed(localizer, item):
    kind, *fields = item
    if kind == "odometry":
        localizer.on_odometry(*fields)
    elif kind == "scan":
        stamp, values, angles = fields
        count = np.size(values) if isinstance(values, np.ndarray) else 3
        return localizer.on_scan(stamp, values, _angles(count, angles))
    elif kind == "initial_pose":
        localizer.on_initial_pose(*fields)
    elif kind == "map":
        localizer.on_map(*fields)
    else:
        localizer.initialize_global()
    return None


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.booleans(), st.lists(message, max_size=30))
def test_no_message_stream_raises_or_puts_a_nan_in_a_pose(with_map, stream):
    config = FilterConfig.from_mapping(
        {"num_particles": 30, "num_beams_per_particle": 10, "range_method": "exact", "max_range": 6.0, "seed": 0}
    )
    localizer = Localizer(ROOM if with_map else None, config)
    for item in stream:
        estimate = _feed(localizer, item)
        if estimate is not None:
            assert estimate.is_finite()
            assert math.isnan(estimate.health) or 0.0 <= estimate.health <= 1.0
        if localizer.filter is not None:
            assert np.all(np.isfinite(localizer.filter.particles))
    assert localizer.latest is None or localizer.latest.is_finite()
    for warning in localizer.warnings:
        assert warning.source in SOURCES and warning.message
