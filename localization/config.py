"""The particle filter's settings: a frozen dataclass of the filter's own settings around one config per model.

:class:`FilterConfig` holds the number of particles, the initial spread, augmented-MCL recovery, the convergence
radius and the seed, and one nested config for each part it builds: ``sensor``
(:class:`~localization.sensor_model.SensorConfig`), ``motion`` (:class:`~localization.motion_model.MotionConfig`)
and ``resampling`` (:class:`~localization.resampling.ResamplingConfig`). Every setting is declared once, with its
default, unit and description, in the config of the part that uses it.

Setting names follow the RSS lab's ROS parameters where the lab has them (``num_particles``,
``num_beams_per_particle``, ``scan_field_of_view``, ...) and are unique across the groups, so the flat view that
files and ROS parameters use (:meth:`FilterConfig.from_mapping`, :meth:`FilterConfig.flat`,
:meth:`FilterConfig.descriptions`) needs no group prefix.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from localization.health import HealthConfig
from localization.kld_sampling import KldConfig
from localization.motion_model import MotionConfig
from localization.resampling import ResamplingConfig
from localization.scan_motion import ScanMotionConfig
from localization.sensor_model import SensorConfig
from localization.settings import check_settings, described, is_setting, setting

RECOVERY_MODES = ("health", "augmented", "off")
"""The relocalisation mechanisms of :class:`FilterConfig`'s ``recovery``."""

FILTER_MODEL_DEFAULTS: dict[str, Any] = {
    "motion_noise": (0.2, 0.2, 0.5),
    "motion_noise_floor": (0.004, 0.004, 0.004),
    "sigma_hit": 2.0,
    "table_width": 0,
    "beam_skip_distance": 0.5,
}
"""Where the filter's defaults differ from its models' (the lab's numbers, which ``SensorModel(grid)`` and
``MotionModel()`` keep for the lab's API): chosen by measurement over the simulated scenarios and the real logs
(the README's "Choosing the defaults"). The lab's 0.1 m/m of motion noise cannot follow the slides of a swerve and
its 8 px (0.4 m at 10 m) hit spread cannot pull a cloud back onto the pose it slid off. Keeping the lab's 0.05 m table
pixel at any range (``table_width = 0``) keeps the hit spread in metres: the lab's 201 pixels made sigma_hit 0.8 m
on the real logs' 82 m lasers. Leaving out, while tracking, the beams that fewer than 30 % of the particles agree
with to 0.5 m (nav2 amcl's beam skipping, at its distance) keeps walls the map does not have from pulling the pose."""

PRESETS: dict[str, dict[str, Any]] = {
    "rss_lab": {
        "num_particles": 200,
        "num_beams_per_particle": 100,
        "recovery": "off",
        "walls_stop_particles": False,
        "min_scan_returns": 0,
        "kld_sampling": False,
        "scan_matching": False,
        **{name: None for name in FILTER_MODEL_DEFAULTS},
    },
}
"""Named sets of settings that a file or a parameter selects with ``preset = "<name>"``, applied before its other
settings (None: the model's own default). ``rss_lab`` is the RSS lab's filter as the handout gives it: 200
particles, 100 beams, the 4-part beam model with sigma_hit 8 px, the proportional motion model with its noise,
and none of the robustness of this package's defaults (no recovery, walls do not stop particles, a fixed particle
count, no scan matching)."""

GROUPS = {
    "sensor": SensorConfig,
    "motion": MotionConfig,
    "resampling": ResamplingConfig,
    "health": HealthConfig,
    "kld": KldConfig,
    "scan_motion": ScanMotionConfig,
}
"""The nested configs of :class:`FilterConfig`, by attribute name."""


def _filter_defaults(config: Any) -> Any:
    """A model's config with :data:`FILTER_MODEL_DEFAULTS` applied to the settings it holds."""
    names = {f.name for f in dataclasses.fields(config)}
    return dataclasses.replace(config, **{k: v for k, v in FILTER_MODEL_DEFAULTS.items() if k in names})


@dataclass(frozen=True)
class FilterConfig:
    """Every setting of :class:`~localization.particle_filter.ParticleFilter`; the models' settings default to the
    lab's numbers except those in :data:`FILTER_MODEL_DEFAULTS`."""

    num_particles: int = setting(
        200,
        "number of particles; with kld_sampling (the default) the count to start with, within min_particles and "
        "max_particles, and KLD sampling sets it at each resampling (set min_particles to keep more)",
        "particles",
        minimum=1,
    )
    initial_position_std: float = setting(0.1, "std of the initial particle cloud around a pose", "m", minimum=0.0)
    initial_heading_std: float = setting(0.1, "std of the initial particle headings around a pose", "rad", minimum=0.0)
    recovery: str = setting(
        "health",
        "how the filter relocalises: health (once the lost detector flags a pose far off, inject particles near "
        "the estimate, then over the whole map, until it is found and for recovery_confirm_s after), augmented "
        "(Probabilistic Robotics' augmented MCL on the scan likelihood) or off",
        choices=RECOVERY_MODES,
    )
    recovery_rate: float = setting(
        10.0, "health recovery: share of the particles replaced per second while searching", "1/s", above=0.0
    )
    recovery_below: float = setting(
        0.4,
        "health recovery: particles are injected only while the smoothed health is below this times its baseline",
        above=0.0,
        maximum=1.0,
    )
    recovery_local_s: float = setting(
        1.0,
        "health recovery: for this long after the pose is lost, particles are injected near the estimate",
        "s",
        minimum=0.0,
    )
    recovery_local_std: tuple = setting(
        (1.0, 1.0, 0.5),
        "health recovery: spread of the particles injected near the estimate in x, y, theta",
        "m, m, rad",
        minimum=0.0,
    )
    recovery_candidates: int = setting(
        30,
        "health recovery: each guess over the whole map is drawn from this many poses over free space, by their "
        "likelihood on the current scan (1: a plain uniform guess)",
        minimum=1,
    )
    recovery_margin: float = setting(
        0.35,
        "health recovery: a pose flagged lost is searched for at once when one of the candidate poses over free "
        "space beats every particle on the scan by this much squashed log-likelihood per scored beam",
        minimum=0.0,
    )
    recovery_margin_scans: int = setting(
        2,
        "health recovery: the candidates must beat every particle by recovery_margin on this many scans in a row to "
        "start that search: one scan that happens to fit elsewhere (a map that is wrong where the car is) is no "
        "evidence",
        minimum=1,
    )
    recovery_confirm_s: float = setting(
        2.0,
        "health recovery: once a search over the whole map has found a pose, guesses over free space go on "
        "replacing recovery_rate of the particles per second for this long, at the particle count tracking keeps, so "
        "that a look-alike place the search settled on gives way to a pose that fits the scans better (0: the search "
        "ends when the pose is found)",
        "s",
        minimum=0.0,
    )
    recovery_watch_candidates: int = setting(
        0,
        "health recovery: while the pose is not flagged lost, this many new poses over free space are scored on "
        "each scan with the best rivals kept from the scans before, away from the estimate; once they have beaten "
        "every particle by recovery_watch_evidence, the pose is flagged lost and searched for over the whole map "
        "at once (0, the default: only the lost detector starts a search; 30 finds a mirror-image kidnap, but "
        "made false jumps on unseen drives)",
        "poses",
        minimum=0,
    )
    recovery_watch_drift: float = setting(
        0.1,
        "health recovery: the watch's evidence grows by the best rival's lead over the best particle, less this, "
        "at each scan, and falls back to 0 at most (a cumulative sum test)",
        "squashed log-likelihood per scored beam",
        minimum=0.0,
    )
    recovery_watch_evidence: float = setting(
        6.0,
        "health recovery: the watch's evidence at which the pose is flagged lost",
        "squashed log-likelihood per scored beam",
        above=0.0,
    )
    min_scan_returns: int = setting(
        10,
        "while the pose is tracked, a scan with fewer returns than this among its scored beams is not weighed, and "
        "the particles keep the odometry's motion: in a room of black walls the beam model's max-range returns "
        "pulled the cloud towards open space, 1.5 m off in 2 s (0: every scan is weighed, as the lab's filter does)",
        "beams",
        minimum=0,
    )
    walls_stop_particles: bool = setting(
        True, "a particle whose motion would end in a wall or off the map does not make it (map-aware motion)"
    )
    body_front: float = setting(
        0.0,
        "walls_stop_particles: the front of the robot ahead of the particle frame, kept out of walls with "
        "base_link and the lidar; 0 when unknown (a scenario takes its car's)",
        "m",
        minimum=0.0,
    )
    body_rear: float = setting(
        0.0,
        "walls_stop_particles: the back of the robot behind the particle frame; 0 when unknown (a scenario takes "
        "its car's)",
        "m",
        minimum=0.0,
    )
    alpha_slow: float = setting(0.001, "augmented MCL: rate of the slow likelihood average", "1/scan", above=0.0)
    alpha_fast: float = setting(0.1, "augmented MCL: rate of the fast likelihood average", "1/scan", maximum=1.0)
    convergence_radius: float = setting(0.1, "radius of the convergence percentage", "m", above=0.0)
    seed: int = setting(
        -1, "seed of the filter's random generator when none is passed; -1 draws fresh entropy", minimum=-1
    )
    sensor: SensorConfig = field(default_factory=lambda: _filter_defaults(SensorConfig()))
    motion: MotionConfig = field(default_factory=lambda: _filter_defaults(MotionConfig()))
    resampling: ResamplingConfig = field(default_factory=ResamplingConfig)
    health: HealthConfig = field(default_factory=HealthConfig)
    kld: KldConfig = field(default_factory=KldConfig)
    scan_motion: ScanMotionConfig = field(default_factory=ScanMotionConfig)

    def __post_init__(self) -> None:
        check_settings(self)
        for name, kind in GROUPS.items():
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"{name}: expected a {kind.__name__}, got {getattr(self, name)!r}")
        if not self.alpha_slow < self.alpha_fast:
            raise ValueError(
                f"alpha_slow, alpha_fast: expected 0 < alpha_slow < alpha_fast <= 1, got {self.alpha_slow}, "
                f"{self.alpha_fast}"
            )

    @classmethod
    def setting_fields(cls) -> dict[str, dataclasses.Field]:
        """``{name: field}`` of every setting, the filter's own first, then each group's, in declaration order."""
        fields = {f.name: f for f in dataclasses.fields(cls) if is_setting(f)}
        for kind in GROUPS.values():
            fields.update((f.name, f) for f in dataclasses.fields(kind))
        return fields

    @classmethod
    def group_of(cls, name: str) -> str | None:
        """The group attribute that holds setting ``name`` (``"sensor"``, ...), None for the filter's own."""
        for group, kind in GROUPS.items():
            if name in {f.name for f in dataclasses.fields(kind)}:
                return group
        return None

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str = "<settings>") -> FilterConfig:
        """Build from flat setting names; an unknown name or a bad value is an error naming it and ``source``.

        A ``preset`` entry names one of :data:`PRESETS`, applied first; the other entries change it.

        Raises
        ------
        ValueError
            ``"<source>: <setting>: expected ..., got ..."``, or the list of unknown names with the known ones.
        """
        values = dict(values)
        preset = values.pop("preset", None)
        base = cls() if preset is None else cls.preset(preset, source)
        return base.replace(source=source, **values)

    @classmethod
    def preset(cls, name: str, source: str = "<settings>") -> FilterConfig:
        """The settings of preset ``name`` (:data:`PRESETS`), the defaults for the rest.

        Raises
        ------
        ValueError
            ``"<source>: preset: expected one of [...], got ..."``.
        """
        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f"{source}: preset: expected one of {sorted(PRESETS)}, got {name!r}")
        fields = cls.setting_fields()
        values = {key: fields[key].default if value is None else value for key, value in PRESETS[name].items()}
        return cls().replace(source=f"{source}: preset {name}", **values)

    def replace(self, source: str = "<settings>", **values: Any) -> FilterConfig:
        """A copy with some settings changed, by flat name (``config.replace(sigma_hit=0.8)``).

        Raises
        ------
        ValueError
            As :meth:`from_mapping`.
        """
        known = self.setting_fields()
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"{source}: unknown filter setting(s) {unknown}; known settings are {sorted(known)}")
        own = {name: value for name, value in values.items() if self.group_of(name) is None}
        try:
            groups = {}
            for group in GROUPS:
                changes = {name: value for name, value in values.items() if self.group_of(name) == group}
                if changes:
                    groups[group] = dataclasses.replace(getattr(self, group), **changes)
            return dataclasses.replace(self, **own, **groups)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None

    def flat(self) -> dict[str, Any]:
        """``{name: value}`` of every setting, in :meth:`setting_fields` order."""
        return {name: self.value(name) for name in self.setting_fields()}

    def value(self, name: str) -> Any:
        """The value of setting ``name``, whichever group holds it."""
        group = self.group_of(name)
        return getattr(self if group is None else getattr(self, group), name)

    @classmethod
    def descriptions(cls) -> dict[str, tuple[Any, str]]:
        """``{name: (default, description with its unit)}`` for every setting, in :meth:`setting_fields` order."""
        defaults = cls()
        return {name: (defaults.value(name), described(f)) for name, f in cls.setting_fields().items()}
