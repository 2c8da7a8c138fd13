"""How well the filter is doing, from the scan alone: a health score per scan and a lost detector on it.

The seed report's convergence percentage measures how tight the particle cloud is, not whether it is in the right
place: a cloud that follows wrong odometry through a wall stays tight. :class:`ScanHealth` instead asks the scan.
It casts the scored beams from the estimate (the lidar ``lidar_offset_x`` ahead of it) and sorts each beam with a
return by its measured range ``z`` against the range ``d`` the map predicts:

- ``|z - d| <= health_tolerance``: it agrees;
- ``z > d + health_tolerance``: it went through a mapped wall, which no beam can do from the right pose;
- ``z < d - health_tolerance``: something unmapped is in front (a person, a box): it says nothing about the pose.

The health is the share of agreeing beams among those that agree or go through walls. Beams without a return (max
range, NaN, below ``range_min``) say nothing either, so a lidar dropout, a black wall or a crowd does not look like
being lost; nor does a scan with fewer than ``health_min_beams`` beams that agree or go through walls, whose share
is chance. While the pose is right almost every beam agrees; once it is wrong by more than the tolerance, beams
pass through the walls the estimate is next to.

:class:`LostDetector` smooths the score over ``health_time_constant`` seconds and compares it with the filter's own
baseline: a much slower average (``health_baseline_time_constant``) of the smoothed health while the pose is not
flagged, which starts at the first scan's health but at no less than ``health_baseline_start`` (a wrong initial pose
would otherwise set the level). The pose is flagged lost when the smoothed health is below ``lost_below`` times the
baseline on ``lost_after_scans`` scans in a row, or at once on one scan below ``lost_at_once_below`` times it; it is
found again when the smoothed health rises above ``found_above`` times the baseline, or after ``found_after_scans``
scans in a row above it (hysteresis, and evidence counted in scans: a log with a scan every second or more weighs
each scan almost alone in the smoothing, and a smoothed health climbing back from the lost level would keep the flag
up long after a relocalisation). A baseline rather than a fixed level, because the health of a well-tracked pose is
near 1 in simulation and 0.9 on a real robot's map with its clutter and mapping errors: what says "lost" is a fall
from what this map and this lidar give, as augmented MCL compares its fast and slow averages.

A look-alike place (a room's mirror image after a kidnap) keeps the health a little low, 0.7-1.0 of the baseline,
where the tracked pose gives 0.97-1.0, and the smoothed health stays above ``lost_below``. So the detector also
keeps a cumulative sum (Page's CUSUM) of each scan's shortfall, ``1 - health / baseline - lost_evidence_drift``,
floored at 0, each scan's counted for the distance the estimate moved since the previous one (at most
``lost_evidence_max_step``), and flags the pose lost once the sum passes ``lost_evidence``. Counted over the
distance rather than the scans, a car standing against a wall after a crash, whose one view fits poorly, adds no
evidence, while one driving through a look-alike place does (:attr:`LostDetector.lost_on_evidence`; the filter then
searches the whole map at once). A crash lowers the health as a look-alike place does; while the estimate slid
along the wall the car was pinned against, that counted as travel and the sum sent it across the map, which the
scan matching's carry now prevents (the README's "Choosing the defaults").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from localization.map import OccupancyGrid
from localization.raycast import ExactRangeMethod, cast_exact
from localization.sensor_model import SensorConfig
from localization.settings import check_settings, setting


@dataclass(frozen=True)
class HealthConfig:
    """The health score's tolerance and the lost detector's thresholds."""

    health_tolerance: float = setting(
        0.3,
        "a beam agrees with the map when its range is within this of the range expected from the estimate",
        "m",
        above=0.0,
    )
    health_min_beams: int = setting(
        10,
        "a scan's health counts only when at least this many of its beams agree or pass through walls; with "
        "fewer it says nothing, as a scan without returns (in a room of black walls one beam through a wall gave a "
        "health of 0 and a search over the map)",
        "beams",
        minimum=1,
    )
    health_time_constant: float = setting(
        0.5, "time constant of the smoothing of the health score before the lost detector", "s", minimum=0.0
    )
    health_baseline_time_constant: float = setting(
        20.0, "time constant of the baseline: the smoothed health's slow average while not lost", "s", above=0.0
    )
    health_baseline_start: float = setting(
        0.9,
        "the baseline starts at the first scan's health, or at this when that is lower: about the health of a "
        "tracked pose on the real logs (their medians are 0.95 and 0.96), so that a wrong initial pose, whose first "
        "scans pass through walls, is flagged lost instead of being the level a fall is measured from (0: the first "
        "health, whatever it is)",
        minimum=0.0,
        maximum=1.0,
    )
    lost_below: float = setting(
        0.8,
        "the pose is flagged lost when the smoothed health falls below this times the baseline",
        above=0.0,
        maximum=1.0,
    )
    found_above: float = setting(
        0.9,
        "a lost pose is found again when the smoothed health rises above this times the baseline",
        above=0.0,
        maximum=1.0,
    )
    lost_after_scans: int = setting(
        2,
        "the smoothed health must be below lost_below times the baseline on this many scans in a row to flag the "
        "pose: one scan is no evidence (with a scan every second or more, as in the CARMEN logs, the smoothing "
        "weighs each scan almost alone)",
        minimum=1,
    )
    found_after_scans: int = setting(
        8,
        "a lost pose is also found again when the health of this many scans in a row is above found_above times "
        "the baseline: the smoothed health climbs back from the lost level only with its time constant (0: only "
        "the smoothed health finds it)",
        minimum=0,
    )
    lost_at_once_below: float = setting(
        0.5,
        "one scan whose health falls below this times the baseline flags the pose lost at once, the smoothed health "
        "starting again from it (0: only the smoothed health flags)",
        minimum=0.0,
        maximum=1.0,
    )

    lost_evidence: float = setting(
        0.1,
        "the pose is also flagged lost, and searched for over the whole map, when the health's shortfall below the "
        "baseline beyond lost_evidence_drift, counted over the distance the estimate travels, adds up to this: a "
        "look-alike place keeps the health a little low wherever the car drives (0: off)",
        "m",
        minimum=0.0,
    )
    lost_evidence_drift: float = setting(
        0.1,
        "the shortfall of a scan's health below the baseline, as a share of it, that adds no evidence",
        minimum=0.0,
        maximum=1.0,
    )
    lost_evidence_max_step: float = setting(
        0.1,
        "a scan's shortfall counts for the distance the estimate moved since the previous scan, up to this: a car "
        "against a wall adds no evidence, and a scan a second after the last is one view, not ten",
        "m",
        above=0.0,
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.lost_below <= self.found_above:
            raise ValueError(
                f"lost_below, found_above: expected lost_below <= found_above, got {self.lost_below}, "
                f"{self.found_above}"
            )


@numba.njit(cache=True)
def _agreement(
    blocked: np.ndarray,
    grid_pose: np.ndarray,
    angles: np.ndarray,
    measured: np.ndarray,
    max_cells: float,
    metres_per_cell: float,
    scale: float,
    range_min: float,
    max_range: float,
    tol: float,
) -> tuple:
    """``(agreeing, through)``: of the beams with a return (finite, in ``[range_min, max_range)``), how many are
    within ``tol`` of the range expected from ``grid_pose`` (:func:`~localization.raycast.cast_exact`, times
    ``metres_per_cell`` and ``scale``), and how many are more than ``tol`` beyond it. Only beams with a return are
    cast."""
    agreeing = 0
    through = 0
    for b in range(measured.shape[0]):
        z = measured[b]
        if not (math.isfinite(z) and range_min <= z < max_range):
            continue
        cells = cast_exact(blocked, grid_pose[0], grid_pose[1], grid_pose[2] + angles[b], max_cells)
        expected = cells * metres_per_cell * scale
        if abs(z - expected) <= tol:
            agreeing += 1
        elif z > expected:
            through += 1
    return agreeing, through


class ScanHealth:
    """The share of a scan's returns that agree with the map seen from a pose, among those that agree or pass
    through its walls.

    Parameters
    ----------
    grid : OccupancyGrid
        The filter's map.
    sensor : SensorConfig
        The lidar's range limits, mount and map scale.
    tolerance_m : float
        Largest difference, lidar metres, between a measured and an expected range that still agrees.
    min_beams : int
        Fewest beams that agree or pass through walls for the scan to have a health (1: any).
    """

    def __init__(self, grid: OccupancyGrid, sensor: SensorConfig, tolerance_m: float, min_beams: int = 1) -> None:
        self._scale = sensor.lidar_scale_to_map_scale
        self._rays = ExactRangeMethod(grid, max_range=sensor.max_range / self._scale)
        self._offset = sensor.lidar_offset_x
        self._range_min = sensor.range_min
        self._max_range = sensor.max_range
        self._tolerance = float(tolerance_m)
        self._min_beams = max(int(min_beams), 1)

    def __call__(self, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> float:
        """Health of a scan at ``pose``.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            The estimate of base_link (the particle frame), map frame, m and rad.
        ranges : ndarray, shape (B,)
            Measured ranges of the scored beams, lidar metres.
        angles : ndarray, shape (B,)
            Their angles relative to the lidar, rad.

        Returns
        -------
        float
            In ``[0, 1]``; NaN when fewer than ``min_beams`` beams agree or pass through a wall (the scan says
            nothing) or the pose is not finite.
        """
        if not all(map(math.isfinite, pose[:3])):
            return math.nan  # no pose to check the scan against
        theta = float(pose[2])
        lidar = np.array([pose[0] + self._offset * math.cos(theta), pose[1] + self._offset * math.sin(theta), theta])
        rays = self._rays
        agreeing, through = _agreement(
            rays.blocked,
            rays.grid.poses_to_grid(lidar)[0],
            np.asarray(angles, dtype=float),
            np.asarray(ranges, dtype=float),
            rays.max_cells,
            rays.grid.resolution,
            self._scale,
            self._range_min,
            self._max_range,
            self._tolerance,
        )
        return agreeing / (agreeing + through) if agreeing + through >= self._min_beams else math.nan


class LostDetector:
    """The health score smoothed in time, with hysteresis between ``lost_below`` and ``found_above``, each needing a
    run of scans (``lost_after_scans``, ``found_after_scans``; see the module docstring).

    Parameters
    ----------
    config : HealthConfig

    Attributes
    ----------
    smoothed : float
        The smoothed health, NaN before the first scan with returns.
    baseline : float
        The slow average of ``smoothed`` while not lost, NaN before the first scan with returns.
    lost : bool
    lost_on_evidence : bool
        Whether the pose was flagged lost by the sum of the shortfall, until it is found again.
    """

    def __init__(self, config: HealthConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the history (a new initial pose): not lost, no health yet."""
        self.smoothed = math.nan
        self.baseline = math.nan
        self.lost = False
        self._run = 0  # scans in a row that point to the other verdict
        self._evidence = 0.0  # the shortfall's cumulative sum over the distance travelled, while not lost, m
        self.lost_on_evidence = False
        self._last_stamp_s: float | None = None

    def update(self, stamp_s: float, health: float, travelled_m: float = 0.0) -> bool:
        """Take one scan's health at ``stamp_s`` (s), with the distance the estimate moved since the previous scan
        (``travelled_m``, m), and return whether the pose is lost.

        A NaN health (a scan without returns) leaves the averages and the verdict as they were. An average with
        time constant ``tau`` weighs a scan ``dt`` after the previous one by ``1 - exp(-dt / tau)``, so the
        detector's delay is in seconds whatever the scan rate. The first health starts both averages, the baseline
        at ``health_baseline_start`` at least.
        """
        if math.isnan(health):
            return self.lost
        previous, self._last_stamp_s = self._last_stamp_s, stamp_s
        config = self.config
        if math.isnan(self.smoothed) or previous is None:
            self.smoothed, self.baseline = health, max(health, config.health_baseline_start)
            dt = 0.0
        else:
            dt = max(stamp_s - previous, 0.0)
            self.smoothed += _weight(dt, config.health_time_constant) * (health - self.smoothed)
        at_once = health < config.lost_at_once_below * self.baseline
        if at_once:
            self.smoothed = min(self.smoothed, health)  # a sudden fall is not averaged away
        was_lost = self.lost
        if self.lost:
            self._run = self._run + 1 if health > config.found_above * self.baseline else 0
            run_found = 0 < config.found_after_scans <= self._run
            self.lost = not (self.smoothed > config.found_above * self.baseline or run_found)
            if not self.lost:
                self.smoothed = max(self.smoothed, health)  # found on the run: start again from its level
        else:
            self.baseline += _weight(dt, config.health_baseline_time_constant) * (self.smoothed - self.baseline)
            below = self.smoothed < config.lost_below * self.baseline
            self._run = self._run + 1 if below else 0
            # No evidence against a baseline of 0: a map and lidar that never agreed give nothing to fall from.
            shortfall = 1.0 - health / self.baseline - config.lost_evidence_drift if self.baseline > 0.0 else 0.0
            step = min(travelled_m, config.lost_evidence_max_step)
            self._evidence = max(0.0, self._evidence + shortfall * step)
            self.lost_on_evidence = 0.0 < config.lost_evidence < self._evidence
            if self.lost_on_evidence:  # found again only once the health has risen above found_above
                self.smoothed = min(self.smoothed, config.lost_below * self.baseline)
            self.lost = (below and (at_once or self._run >= config.lost_after_scans)) or self.lost_on_evidence
        if self.lost != was_lost:
            self._run = 0
            self._evidence = 0.0
            self.lost_on_evidence = self.lost_on_evidence and self.lost
        return self.lost

    def flag_lost(self) -> None:
        """Flag the pose lost on evidence other than the health (a better pose elsewhere): the smoothed health
        starts again from ``lost_below`` times the baseline at most, so it is found again only once the health
        has risen above ``found_above`` times the baseline."""
        if not self.lost:
            self._run = 0  # the run of scans below now counts the scans above
        self.lost = True
        if self.baseline > 0.0:
            self.smoothed = min(self.smoothed, self.config.lost_below * self.baseline)


def _weight(dt: float, tau: float) -> float:
    """The weight of a sample ``dt`` s after the previous one in an average with time constant ``tau`` s."""
    return 1.0 if tau == 0.0 else -math.expm1(-dt / tau)


def detector_says_searching(detector: LostDetector, below: float) -> bool:
    """Whether the smoothed health is below ``below`` times the baseline: far enough off to search for the pose."""
    return detector.baseline > 0.0 and detector.smoothed < below * detector.baseline
