"""Thread safety of ParticleFilter: odometry and scans on different threads, readers on a third.

On the car the odometry and scan callbacks run on different threads, and the pose publisher reads the estimate
from yet another. The filter serialises its methods with one lock, so a concurrent run must equal, bit for bit, a
serial replay of the same operations in the order the threads actually took the lock. That order is recorded
by wrapped models: ``MotionModel.evaluate`` and ``SensorModel.log_likelihood`` run while the filter holds its
lock (in ``predict`` and ``update``), and every random draw (motion noise, resampling) happens inside the same
lock hold, so the recorded list is the order in which the filter's state and its generator were used.
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time

import numpy as np
from conftest import box_room

from localization.config import FilterConfig
from localization.geometry import compose
from localization.motion_model import MotionModel
from localization.particle_filter import ParticleFilter
from localization.raycast import range_method
from localization.sensor_model import SensorModel

SEED = 20240517
NUM_PARTICLES = 300
NUM_PREDICTS = 300
NUM_UPDATES = 100
START_POSE = np.array([-1.0, -0.5, 0.3])
SCAN_ANGLES = np.linspace(-np.deg2rad(135.0), np.deg2rad(135.0), 1081)  # Hokuyo UST-10LX


def _odometry():
    """``NUM_PREDICTS`` distinct body-frame steps: dx and dtheta strictly increasing, so no two are equal."""
    i = np.arange(NUM_PREDICTS)
    return np.column_stack([0.003 + 1e-5 * i, 2e-4 * np.cos(i), 0.002 + 1e-6 * i])


def _scans(grid, odometry):
    """``NUM_UPDATES`` scans ray-cast from the true pose after every third odometry step, with range noise."""
    exact = range_method(grid, "exact")
    poses = [START_POSE]
    for step in odometry:
        poses.append(compose(poses[-1], step))
    noise = np.random.default_rng(SEED + 1)
    scans = [
        exact.ranges(poses[3 * j], SCAN_ANGLES)[0] + noise.normal(0.0, 0.02, SCAN_ANGLES.size)
        for j in range(NUM_UPDATES)
    ]
    assert all(np.all(np.isfinite(scan)) and scan.min() > 0.5 for scan in scans)  # inside the room, off the walls
    return scans


class Recorder:
    """The shared list of operations, plus a probe that catches two model calls running at the same time."""

    def __init__(self):
        self.order = []
        self.overlaps = 0
        self._probe = threading.Lock()

    @contextlib.contextmanager
    def call(self, kind, index):
        """Record ``(kind, index)`` and run the body, counting an overlap if another model call is running."""
        alone = self._probe.acquire(blocking=False)  # False: another model call is running, the filter lock failed
        self.overlaps += not alone
        self.order.append((kind, index))
        try:
            yield
        finally:
            if alone:
                self._probe.release()


class RecordingMotionModel(MotionModel):
    """The lab's motion model, recording ``("predict", i)`` with ``i`` the index of the odometry step it gets."""

    def __init__(self, recorder, odometry, **kwargs):
        super().__init__(**kwargs)
        self.recorder = recorder
        self.index = {step.tobytes(): i for i, step in enumerate(odometry)}
        assert len(self.index) == len(odometry)

    def evaluate(self, particles, odometry):
        i = self.index[np.asarray(odometry, dtype=float).tobytes()]
        with self.recorder.call("predict", i):
            return super().evaluate(particles, odometry)


class RecordingSensorModel(SensorModel):
    """The lab's sensor model, recording ``("update", j)`` with ``j`` the index of the scan its beams come from."""

    def __init__(self, recorder, scans, grid, **kwargs):
        super().__init__(grid, **kwargs)
        self.recorder = recorder
        beams = self.select_beams(SCAN_ANGLES)
        self.index = {scan[beams].tobytes(): j for j, scan in enumerate(scans)}
        assert len(self.index) == len(scans)

    def log_likelihood(self, particles, observation, angles=None, skip_beams=False):
        j = self.index[np.asarray(observation, dtype=float).tobytes()]
        with self.recorder.call("update", j):
            return super().log_likelihood(particles, observation, angles, skip_beams)


def _build_filter(grid, odometry, scans):
    """A filter on ``grid`` with recording models, seeded, initialised around the start pose; and its recorder."""
    recorder = Recorder()
    config = FilterConfig.from_mapping({"num_particles": NUM_PARTICLES, "range_method": "exact"})
    rng = np.random.default_rng(SEED)
    motion = RecordingMotionModel(
        recorder, odometry, noise=config.motion.motion_noise, noise_floor=config.motion.motion_noise_floor, rng=rng
    )
    sensor = RecordingSensorModel(recorder, scans, grid, config=config.sensor)
    pf = ParticleFilter(grid, NUM_PARTICLES, rng=rng, motion_model=motion, sensor_model=sensor, range_method="exact")
    assert pf.motion_model is motion and pf.sensor_model is sensor and pf.rng is rng
    pf.initialize(START_POSE, std=(0.2, 0.2, 0.1))
    return pf, recorder


def _replay(pf, order, odometry, scans):
    for kind, k in order:
        if kind == "predict":
            pf.predict(odometry[k])
        else:
            pf.update(scans[k], SCAN_ANGLES)


def _operations(recorder):
    """The recorded predicts and updates in lock order: a predict moves the particles and then the watch's rival
    poses, and an update scores both, two model calls each, one after the other under the lock."""
    return [call for call, _ in itertools.groupby(recorder.order)]


def _switches(order):
    return sum(a[0] != b[0] for a, b in itertools.pairwise(order))


def test_concurrent_predict_update_and_reads_equal_the_serial_replay_in_lock_order():
    grid = box_room(6.0)
    odometry = _odometry()
    scans = _scans(grid, odometry)
    pf, recorder = _build_filter(grid, odometry, scans)
    # Compile every kernel before the race, so that the threads interleave from the first call.
    warm, _ = _build_filter(grid, odometry, scans)
    _replay(warm, [("predict", 0), ("update", 0)], odometry, scans)
    warm.estimate(), warm.covariance(), warm.convergence()

    start = threading.Barrier(3)
    errors = []
    update_estimates = []

    def run(body):
        try:
            start.wait(timeout=30)
            body()
        except BaseException as exc:
            errors.append(exc)

    def predicts():
        for step in odometry:
            pf.predict(step)
            time.sleep(0.0005)

    def updates():
        for scan in scans:
            update_estimates.append(pf.update(scan, SCAN_ANGLES))
            time.sleep(0.0015)

    threads = [threading.Thread(target=run, args=(body,)) for body in (predicts, updates)]
    for thread in threads:
        thread.start()
    reads = []
    try:
        start.wait(timeout=30)
        while any(thread.is_alive() for thread in threads):
            reads.append((pf.estimate(), pf.covariance(), pf.convergence()))
            time.sleep(0.0002)
    finally:
        for thread in threads:
            thread.join(timeout=60)
    assert not any(thread.is_alive() for thread in threads)
    assert errors == []

    # Every read taken during the race is a real pose, covariance and percentage.
    assert len(reads) >= 20
    for estimate, covariance, convergence in reads:
        assert estimate.shape == (3,) and np.all(np.isfinite(estimate))
        assert -np.pi <= estimate[2] < np.pi
        assert covariance.shape == (3, 3) and np.all(np.isfinite(covariance))
        assert np.all(np.diag(covariance) >= 0)
        assert np.isfinite(convergence) and 0.0 <= convergence <= 100.0 + 1e-9
    assert len(update_estimates) == NUM_UPDATES
    assert all(np.all(np.isfinite(estimate)) for estimate in update_estimates)

    # The lock serialised the model calls, each thread's calls came in its own order, and the two interleaved.
    order = _operations(recorder)
    assert recorder.overlaps == 0
    assert [k for kind, k in order if kind == "predict"] == list(range(NUM_PREDICTS))
    assert [k for kind, k in order if kind == "update"] == list(range(NUM_UPDATES))
    assert _switches(order) >= 40, f"the threads barely interleaved: {_switches(order)} switches"

    # Replaying the recorded order serially on a fresh filter gives the same particles and weights, bit for bit.
    serial, serial_recorder = _build_filter(grid, odometry, scans)
    _replay(serial, order, odometry, scans)
    assert _operations(serial_recorder) == order
    np.testing.assert_array_equal(serial.particles, pf.particles)
    np.testing.assert_array_equal(serial.weights, pf.weights)
    np.testing.assert_array_equal(serial.estimate(), pf.estimate())

    # The comparison can fail: the same operations in another order end elsewhere.
    batched = sorted(order, key=lambda op: op[0] == "update")
    other, _ = _build_filter(grid, odometry, scans)
    _replay(other, batched, odometry, scans)
    assert not np.array_equal(other.particles, pf.particles)
