"""A simulated 2D lidar, a Hokuyo UST-10LX by default: true ranges from the world's segments, then its errors.

Each beam's true range comes from a :class:`~racesim.raycaster.SegmentRaycaster` over the walls the car collides
with, plus the moving obstacles of the moment; the simulator's raycaster reports a wall half a cell past its face
(:attr:`~racesim.world.World.wall_depth`, the filter's ray convention). A wall on a dark surface
(:class:`~racesim.world.DarkSurface`) beyond that surface's ``max_range`` has no true range: black walls send too
little light back. The measurement model then gives each beam one fate:

1. with probability ``p_dropout``: no return (``inf``);
2. with probability ``p_random``: a return uniform in ``[range_min, range_max]``;
3. with probability ``p_short``, if the true range ``r`` is finite and above ``range_min``: a return uniform in
   ``[range_min, r)`` (something unmapped in the way);
4. otherwise, if ``r`` is finite: ``r + N(0, sigma_hit_m^2)``; else no return.

Finally the REP 117 rules: a value above ``range_max`` becomes ``+inf`` (nothing within range) and one below
``range_min`` becomes ``-inf`` (too close to measure). Ranges are float32, as in ``sensor_msgs/LaserScan``.

A scan draws ``num_beams`` float32 uniforms (the fates, and where a random or short return lands) and
``num_beams`` float32 normals, whatever the configuration and the scene, so a seed reproduces a run bit for bit.

With ``motion_skew`` the beams are not simultaneous: the mirror sweeps the field of view in
``sweep_time * field_of_view / 2 pi`` seconds, beam ``i`` leaves ``i * time_increment`` after the first, and a
moving lidar casts it from the pose it has reached by then (the twist held constant over the sweep).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numba
import numpy as np

from localization.geometry import compose, integrate_twist
from racesim.messages import LaserScan
from racesim.raycaster import pose_values

MAX_RANGE_LIMIT_M = 30.0
"""Largest ``range_max`` accepted, metres (the UST-10LX is specified to 10 m and detects to about 30 m)."""

_NOISE_RANGE_SIGMAS = 6.0
"""True ranges are cast this many ``sigma_hit_m`` beyond ``range_max``, so noise can bring a far wall into range."""


def _is_real(value):
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)


@dataclass(frozen=True)
class LidarConfig:
    """Lidar parameters, SI units; defaults are the Hokuyo UST-10LX of the RACECAR.

    Attributes
    ----------
    num_beams : int
        Beams per scan (1081: 0.25 deg apart over 270 deg).
    field_of_view : float
        Angle from the first beam to the last, rad, in ``(0, 2 pi]``; the beams are symmetric about the laser's x
        axis.
    rate_hz : float
        Scans per second.
    range_min, range_max : float
        Valid range interval, m; ``range_max`` at most ``MAX_RANGE_LIMIT_M``.
    offset_x : float
        Position of the laser frame ahead of base_link, m (the laser faces forward, on the car's axis).
    sigma_hit_m : float
        Standard deviation of the Gaussian noise on a hit, m.
    p_short, p_dropout, p_random : float
        Probabilities of a short return, of no return, and of a uniformly random return (see the module
        docstring for the order in which they apply).
    motion_skew : bool
        Whether each beam is cast from the pose the moving lidar has when it fires.
    sweep_time : float
        Duration of one mirror rotation, s, at most one scan period (the 270 deg take 3/4 of it).
    """

    num_beams: int = 1081
    field_of_view: float = math.radians(270.0)
    rate_hz: float = 40.0
    range_min: float = 0.06
    range_max: float = 10.0
    offset_x: float = 0.275
    sigma_hit_m: float = 0.01
    p_short: float = 0.005
    p_dropout: float = 0.005
    p_random: float = 0.002
    motion_skew: bool = False
    sweep_time: float = 0.025

    def __post_init__(self):
        if not isinstance(self.num_beams, numbers.Integral) or isinstance(self.num_beams, (bool, np.bool_)):
            raise ValueError(f"LidarConfig.num_beams: expected an integer, got {self.num_beams!r}")
        if self.num_beams < 2:
            raise ValueError(f"LidarConfig.num_beams: expected at least 2 beams, got {self.num_beams}")
        object.__setattr__(self, "num_beams", int(self.num_beams))
        for name in (
            "field_of_view",
            "rate_hz",
            "range_min",
            "range_max",
            "offset_x",
            "sigma_hit_m",
            "p_short",
            "p_dropout",
            "p_random",
            "sweep_time",
        ):
            value = getattr(self, name)
            if not _is_real(value):
                raise ValueError(f"LidarConfig.{name}: expected a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.motion_skew, (bool, np.bool_)):
            raise ValueError(f"LidarConfig.motion_skew: expected True or False, got {self.motion_skew!r}")
        object.__setattr__(self, "motion_skew", bool(self.motion_skew))
        self._check(0.0 < self.field_of_view <= 2.0 * math.pi, "field_of_view", "an angle in (0, 2 pi] rad")
        self._check(self.rate_hz > 0.0, "rate_hz", "a positive rate, Hz")
        self._check(self.range_min >= 0.0, "range_min", "a non-negative range, m")
        self._check(
            self.range_min < self.range_max <= MAX_RANGE_LIMIT_M,
            "range_max",
            f"a range above range_min ({self.range_min} m) and at most {MAX_RANGE_LIMIT_M} m",
        )
        self._check(self.sigma_hit_m >= 0.0, "sigma_hit_m", "a non-negative standard deviation, m")
        for name in ("p_short", "p_dropout", "p_random"):
            self._check(0.0 <= getattr(self, name) <= 1.0, name, "a probability in [0, 1]")
        self._check(
            0.0 < self.sweep_time <= (1.0 + 1e-9) / self.rate_hz,
            "sweep_time",
            f"a positive duration of at most one scan period (1 / rate_hz = {1.0 / self.rate_hz} s)",
        )

    def _check(self, ok, name, expected):
        if not ok:
            raise ValueError(f"LidarConfig.{name}: expected {expected}, got {getattr(self, name)!r}")

    @property
    def angle_min(self):
        """Angle of the first beam in the laser frame, rad: ``-field_of_view / 2``, rounded to float32.

        ``sensor_msgs/LaserScan`` carries its angles as float32, so a scan recorded in a bag keeps them exactly.
        """
        return float(np.float32(-0.5 * self.field_of_view))

    @property
    def angle_increment(self):
        """Angle between neighbouring beams, rad, rounded to float32 (as :attr:`angle_min`)."""
        return float(np.float32(self.field_of_view / (self.num_beams - 1)))

    @property
    def time_increment(self):
        """Time between neighbouring beams, s; 0 without ``motion_skew`` (the scan is taken as instantaneous)."""
        if not self.motion_skew:
            return 0.0
        return self.sweep_time * (self.field_of_view / (2.0 * math.pi)) / (self.num_beams - 1)

    @property
    def period(self):
        """Time between scans, s."""
        return 1.0 / self.rate_hz


def _finite_pose(pose):
    """``(x, y, theta)`` floats of the laser pose, or a ValueError unless they are three finite numbers."""
    x, y, theta = pose_values(pose, "laser_pose")
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        raise ValueError(f"laser_pose must be three finite numbers [x, y, theta], got {pose!r}")
    return x, y, theta


@numba.njit(cache=True)
def _measure(true_ranges, uniforms, normals, range_min, range_max, sigma_hit_m, p_short, p_dropout, p_random):
    """Apply the error model of the module docstring beam by beam; float32 ranges ``(B,)``.

    One uniform per beam picks its fate: below ``p_dropout`` no return; in the next ``p_random`` a random return;
    in the next ``p_short`` a short one; otherwise a hit with Gaussian noise from ``normals``. Rescaled to its
    interval, the same uniform is uniform again and places a random or short return.
    """
    n = true_ranges.shape[0]
    out = np.empty(n, dtype=np.float32)
    random_end = p_dropout + p_random
    short_end = random_end + p_short
    for i in range(n):
        r = true_ranges[i]
        u = uniforms[i]
        finite = math.isfinite(r)
        short = False
        if u < p_dropout:
            value = math.inf
        elif u < random_end:
            value = range_min + (u - p_dropout) / p_random * (range_max - range_min)
        elif u < short_end and finite and r > range_min:
            value = range_min + (u - random_end) / p_short * (r - range_min)
            short = True
        elif finite:
            value = r + sigma_hit_m * normals[i]
        else:
            value = math.inf
        if value > range_max:
            value = math.inf
        elif value < range_min:
            value = -math.inf
        v32 = np.float32(value)
        if short and v32 >= r and math.isfinite(value):
            # Rounding to float32 must not lift a short return onto the obstacle it stopped short of.
            v32 = np.nextafter(v32, np.float32(-math.inf))
        out[i] = v32
    return out


def _darken(ranges, wall_ranges, origins, headings, dark_surfaces):
    """``ranges`` ``(B,)`` with ``inf`` where the beam's wall hit is on a dark surface beyond its ``max_range``.

    ``wall_ranges`` ``(B,)`` are the same beams cast against the walls alone (where ``ranges`` is nearer, an
    obstacle was hit first and is seen as usual); ``origins`` ``(B, 2)`` or ``(2,)`` and ``headings`` ``(B,)`` place
    the hit points, m and rad.
    """
    hit = np.isfinite(wall_ranges)
    reach = np.where(hit, wall_ranges, 0.0)
    points = origins + reach[:, None] * np.column_stack([np.cos(headings), np.sin(headings)])
    dark = np.zeros(ranges.shape, dtype=bool)
    for surface in dark_surfaces:
        inside = True if surface.region is None else surface.region.contains(points)
        dark |= hit & (wall_ranges > surface.max_range) & inside
    return np.where(dark & ~(ranges < wall_ranges), np.inf, ranges)


class Lidar:
    """A scanning lidar in the simulated world.

    Parameters
    ----------
    config : LidarConfig
    raycaster : SegmentRaycaster
        The world's walls.
    rng : numpy.random.Generator
        The lidar's own noise stream.

    Attributes
    ----------
    angles : ndarray, shape (num_beams,)
        Beam angles in the laser frame, rad, from ``-field_of_view / 2`` to ``+field_of_view / 2`` (read-only;
        computed as :attr:`LaserScan.angles` computes them, so the two agree exactly).
    beam_times : ndarray, shape (num_beams,)
        When each beam fires after the first, s (all 0 without ``motion_skew``).
    """

    def __init__(self, config, raycaster, rng):
        if not isinstance(config, LidarConfig):
            raise TypeError(f"config must be a LidarConfig, got {type(config).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.config = config
        self.raycaster = raycaster
        self.rng = rng
        index = np.arange(config.num_beams)
        self.angles = config.angle_min + config.angle_increment * index
        self.angles.setflags(write=False)
        self.beam_times = config.time_increment * index
        self.beam_times.setflags(write=False)
        self._cast_range = config.range_max + _NOISE_RANGE_SIGMAS * config.sigma_hit_m
        # The LaserScan fields after the stamp and before the ranges, computed once (they are properties).
        self._scan_fields = (
            config.angle_min,
            config.angle_increment,
            config.time_increment,
            config.range_min,
            config.range_max,
        )

    def laser_pose(self, base_pose):
        """World pose ``(3,)`` or ``(N, 3)`` of the laser frame for base_link pose(s) ``base_pose``."""
        return compose(base_pose, np.array([self.config.offset_x, 0.0, 0.0]))

    def laser_velocity(self, base_velocity):
        """Twist ``[vx, vy, omega]`` of the laser in its own frame, for base_link's twist in base_link.

        The laser sits ``offset_x`` ahead of base_link, so turning adds ``omega * offset_x`` sideways.
        """
        vx, vy, omega = np.asarray(base_velocity, dtype=float)
        return np.array([vx, vy + omega * self.config.offset_x, omega])

    def true_ranges(self, laser_pose, velocity=None, circles=None, extra_segments=None, dark_surfaces=()):
        """Noise-free ranges of one sweep, float64 ``(num_beams,)`` metres, ``inf`` where nothing is hit.

        Parameters are those of :meth:`scan`. Walls are looked for up to a few ``sigma_hit_m`` beyond
        ``range_max``, so a value can exceed ``range_max`` by that much.
        """
        pose = _finite_pose(laser_pose)
        ranges, origins, headings = self._cast(pose, velocity, circles, extra_segments)
        if not dark_surfaces:
            return ranges
        obstacles = any(shapes is not None and len(shapes) for shapes in (circles, extra_segments))
        walls = self._cast(pose, velocity, None, None)[0] if obstacles else ranges
        return _darken(ranges, walls, origins, headings, dark_surfaces)

    def _cast(self, pose, velocity, circles, extra_segments):
        """Ranges ``(B,)`` of one sweep from ``pose`` ``(x, y, theta)``, and its beams' origins ``(B, 2)`` or ``(2,)``
        and world headings ``(B,)``."""
        if not (self.config.motion_skew and velocity is not None):
            ranges = self.raycaster.sweep(pose, self.angles, self._cast_range, circles, extra_segments)
            return ranges, np.array(pose[:2]), pose[2] + self.angles
        velocity = np.asarray(velocity, dtype=np.float64)
        if velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
            raise ValueError(f"velocity must be three finite numbers [vx, vy, omega], got {velocity!r}")
        poses = compose(np.array(pose), integrate_twist(velocity[0], velocity[1], velocity[2], self.beam_times))
        headings = poses[:, 2] + self.angles
        ranges = self.raycaster.cast(
            poses[:, :2], headings, self._cast_range, circles=circles, extra_segments=extra_segments
        )
        return ranges, poses[:, :2], headings

    def scan(self, stamp, laser_pose, velocity=None, circles=None, extra_segments=None, dark_surfaces=()):
        """Take one scan.

        Parameters
        ----------
        stamp : float
            Time of the first beam, s.
        laser_pose : ndarray, shape (3,)
            World pose of the laser frame when the first beam fires, metres and radians.
        velocity : ndarray, shape (3,), optional
            ``[vx, vy, omega]`` of the laser in its own frame, m/s and rad/s; used only with ``motion_skew``.
        circles : ndarray, shape (K, 3), optional
            Circular obstacles ``[cx, cy, r]`` in the world, metres.
        extra_segments : ndarray, shape (P, 4), optional
            More world segments ``[x0, y0, x1, y1]`` (the edges of box obstacles), metres.
        dark_surfaces : sequence of racesim.world.DarkSurface, optional
            Walls that return nothing from beyond their ``max_range``: a beam whose wall hit lies in one's region
            (and is not hidden behind an obstacle) and farther than its ``max_range`` has no true range.

        Returns
        -------
        LaserScan
            Ranges float32 ``(num_beams,)``: ``+inf`` for no return, ``-inf`` below ``range_min``.
        """
        cfg = self.config
        true = self.true_ranges(laser_pose, velocity, circles, extra_segments, dark_surfaces)
        # float32 draws, like the ranges they perturb, cost a sixth less than float64 ones.
        uniforms = self.rng.random(cfg.num_beams, dtype=np.float32)
        normals = self.rng.standard_normal(cfg.num_beams, dtype=np.float32)
        ranges = _measure(
            true,
            uniforms,
            normals,
            cfg.range_min,
            cfg.range_max,
            cfg.sigma_hit_m,
            cfg.p_short,
            cfg.p_dropout,
            cfg.p_random,
        )
        return LaserScan(float(stamp), *self._scan_fields, ranges)
