"""The particle filter's settings: one frozen dataclass, built and checked in one place.

Field names follow the RSS lab's ROS parameters where the lab has them (``num_particles``,
``num_beams_per_particle``, ``scan_field_of_view``, ...). Each field carries a one-line description, which the ROS
node declares with the parameter.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, field

MOTION_MODELS = ("proportional", "odometry")
RESAMPLE_POLICIES = ("always", "ess")


def _setting(default, description):
    return field(default=default, metadata={"description": description})


@dataclass(frozen=True)
class FilterConfig:
    """Every setting of :class:`~localization.particle_filter.ParticleFilter`, with the lab's defaults."""

    num_particles: int = _setting(200, "number of particles")
    num_beams_per_particle: int = _setting(100, "lidar beams scored per particle, spread over the field of view")
    scan_field_of_view: float = _setting(4.71, "field of view the scored beams are spread over, rad")
    scan_theta_discretization: int = _setting(500, "heading bins of the lookup range method")
    lidar_scale_to_map_scale: float = _setting(1.0, "scale between lidar metres and map metres")
    deterministic: bool = _setting(False, "if true, the motion model adds no noise")
    lidar_offset_x: float = _setting(0.0, "lidar mounting offset ahead of the particle frame, m")
    range_method: str = _setting("lookup", "ray casting method: lookup, ray_marching or exact")
    alpha_hit: float = _setting(0.74, "sensor model weight of the Gaussian hit")
    alpha_short: float = _setting(0.07, "sensor model weight of short returns")
    alpha_max: float = _setting(0.07, "sensor model weight of max-range returns")
    alpha_rand: float = _setting(0.12, "sensor model weight of uniform random returns")
    sigma_hit: float = _setting(8.0, "standard deviation of the hit Gaussian, pixels")
    table_width: int = _setting(201, "sensor model table side, pixels (z_max = table_width - 1)")
    squash_exponent: float = _setting(1.0 / 2.2, "power applied to the product of beam likelihoods")
    invalid_ranges: str = _setting("max", "invalid lidar ranges become max-range returns (max) or are dropped (drop)")
    range_min: float = _setting(0.0, "lidar ranges below this are invalid, m")
    motion_model: str = _setting("proportional", "proportional (the lab's) or odometry (Probabilistic Robotics)")
    motion_noise: tuple = _setting(
        (0.1, 0.1, 0.1), "proportional model: noise std per unit displacement in x, y, theta"
    )
    motion_noise_floor: tuple = _setting(
        (0.002, 0.002, 0.002), "proportional model: noise std added at every step in x (m), y (m), theta (rad)"
    )
    odometry_alphas: tuple = _setting((0.05, 0.005, 0.05, 0.005), "odometry model: alpha1..alpha4")
    resampler: str = _setting("systematic", "systematic, stratified or multinomial")
    resample_when: str = _setting("always", "resample on every scan (always) or when the ESS is low (ess)")
    ess_threshold: float = _setting(0.5, "with resample_when=ess: resample below this fraction of num_particles")
    initial_position_std: float = _setting(0.1, "std of the initial particle cloud around a pose, m")
    initial_heading_std: float = _setting(0.1, "std of the initial particle headings around a pose, rad")
    recovery: bool = _setting(False, "inject random particles when the likelihood collapses (augmented MCL)")
    alpha_slow: float = _setting(0.001, "augmented MCL: rate of the slow likelihood average")
    alpha_fast: float = _setting(0.1, "augmented MCL: rate of the fast likelihood average")
    convergence_radius: float = _setting(0.1, "radius for the convergence percentage, m")
    seed: int = _setting(-1, "seed of the filter's random generator when none is passed; -1 draws fresh entropy")

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(f.default, tuple):
                if isinstance(value, list):
                    value = tuple(value)
                    object.__setattr__(self, f.name, value)
                if not (isinstance(value, tuple) and len(value) == len(f.default) and all(map(_is_number, value))):
                    raise ValueError(f"{f.name}: expected {len(f.default)} numbers, got {value!r}")
                if any(v < 0 for v in value):
                    raise ValueError(f"{f.name}: expected non-negative numbers, got {value!r}")
            elif isinstance(f.default, bool):
                if not isinstance(value, bool):
                    raise ValueError(f"{f.name}: expected true or false, got {value!r}")
            elif isinstance(f.default, int):
                if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                    raise ValueError(f"{f.name}: expected an integer, got {value!r}")
                object.__setattr__(self, f.name, int(value))
            elif isinstance(f.default, float):
                if not _is_number(value):
                    raise ValueError(f"{f.name}: expected a number, got {value!r}")
                object.__setattr__(self, f.name, float(value))
        self._check_choices()

    def _check_choices(self):
        choices = {
            "motion_model": MOTION_MODELS,
            "resample_when": RESAMPLE_POLICIES,
            "resampler": ("systematic", "stratified", "multinomial"),
            "range_method": ("lookup", "ray_marching", "exact"),
            "invalid_ranges": ("max", "drop"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}: expected one of {list(allowed)}, got {getattr(self, name)!r}")
        for name in ("num_particles", "num_beams_per_particle", "scan_theta_discretization"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.table_width < 2:
            raise ValueError(f"table_width: expected an integer >= 2, got {self.table_width}")
        for name in ("scan_field_of_view", "lidar_scale_to_map_scale", "sigma_hit", "squash_exponent"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive number, got {getattr(self, name)}")
        for name in ("alpha_hit", "alpha_short", "alpha_max", "alpha_rand", "range_min"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a non-negative number, got {getattr(self, name)}")
        for name in ("initial_position_std", "initial_heading_std"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a non-negative standard deviation, got {getattr(self, name)}")
        if not 0.0 < self.ess_threshold <= 1.0:
            raise ValueError(f"ess_threshold: expected a fraction in (0, 1], got {self.ess_threshold}")
        if not 0.0 < self.alpha_slow < self.alpha_fast <= 1.0:
            raise ValueError(
                f"alpha_slow, alpha_fast: expected 0 < alpha_slow < alpha_fast <= 1, got {self.alpha_slow}, "
                f"{self.alpha_fast}"
            )
        if not self.convergence_radius > 0:
            raise ValueError(f"convergence_radius: expected a positive number of metres, got {self.convergence_radius}")

    @classmethod
    def from_mapping(cls, values, source="<settings>"):
        """Build from a mapping of setting names; an unknown name is an error naming it and ``source``."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{source}: unknown filter setting(s) {unknown}; known settings are {sorted(known)}")
        try:
            return cls(**values)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    @classmethod
    def descriptions(cls):
        """``{name: (default, description)}`` for every setting, in declaration order."""
        return {f.name: (f.default, f.metadata["description"]) for f in dataclasses.fields(cls)}

    def sensor_model_settings(self):
        """The keyword arguments of :class:`~localization.sensor_model.SensorModel` taken from this config."""
        names = (
            "alpha_hit",
            "alpha_short",
            "alpha_max",
            "alpha_rand",
            "sigma_hit",
            "table_width",
            "squash_exponent",
            "lidar_scale_to_map_scale",
            "num_beams_per_particle",
            "scan_field_of_view",
            "scan_theta_discretization",
            "range_method",
            "lidar_offset_x",
            "invalid_ranges",
            "range_min",
        )
        return {name: getattr(self, name) for name in names}


def _is_number(value):
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
