"""FilterConfig and the model configs: the lab's defaults written once, choices from the registries, checked
construction from flat names, units in the descriptions, immutability."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import box_room

from localization import raycast
from localization.config import FILTER_MODEL_DEFAULTS, GROUPS, FilterConfig
from localization.motion_model import (
    MOTION_MODEL_NAMES,
    MotionConfig,
    MotionModel,
    OdometryMotionModel,
    motion_model_from_config,
)
from localization.particle_filter import ParticleFilter
from localization.resampling import RESAMPLE_POLICIES, RESAMPLERS, ResamplingConfig
from localization.sensor_model import INVALID_RANGE_POLICIES, SensorConfig, SensorModel


def test_defaults_are_the_lab_numbers_except_the_measured_ones():
    config = FilterConfig.preset("rss_lab")
    sensor = config.sensor
    assert config.num_particles == 200
    assert sensor.num_beams_per_particle == 100
    assert sensor.scan_field_of_view == 4.71
    assert sensor.scan_theta_discretization == 500
    assert sensor.lidar_scale_to_map_scale == 1.0
    assert (sensor.alpha_hit, sensor.alpha_short, sensor.alpha_max, sensor.alpha_rand) == (0.74, 0.07, 0.07, 0.12)
    assert sensor.sigma_hit == 8.0
    assert sensor.table_width == 201
    assert sensor.squash_exponent == 1.0 / 2.2
    assert sensor.lidar_offset_x == 0.0
    assert sensor.range_method == "lookup"
    assert config.resampling.resampler == "systematic"
    assert config.convergence_radius == 0.1
    assert config.motion == MotionConfig() and config.sensor == SensorConfig()
    # The filter's defaults: the lab's, except the measured ones and the robustness the lab did not have.
    defaults = FilterConfig()
    assert defaults.sensor == dataclasses.replace(SensorConfig(), sigma_hit=2.0, table_width=0, beam_skip_distance=0.5)
    assert defaults.motion == MotionConfig(motion_noise=(0.2, 0.2, 0.5), motion_noise_floor=(0.004, 0.004, 0.004))
    assert (
        defaults.replace(
            recovery="off",
            walls_stop_particles=False,
            min_scan_returns=0,
            kld_sampling=False,
            scan_matching=False,
            **{k: config.value(k) for k in FILTER_MODEL_DEFAULTS},
        )
        == config
    )


def test_each_model_takes_its_defaults_from_its_config():
    grid = box_room(2.0)
    assert SensorModel(grid).config == FilterConfig.preset("rss_lab").sensor == SensorConfig()
    motion = MotionConfig()
    model = MotionModel()
    assert (model.noise, model.noise_floor, model.deterministic) == (
        motion.motion_noise,
        motion.motion_noise_floor,
        motion.deterministic,
    )
    assert OdometryMotionModel().alphas == motion.odometry_alphas == (0.05, 0.005, 0.05, 0.005)


def test_sensor_model_keywords_override_its_config():
    model = SensorModel(box_room(2.0), SensorConfig(sigma_hit=4.0), alpha_hit=0.5)
    assert (model.config.sigma_hit, model.config.alpha_hit, model.config.alpha_rand) == (4.0, 0.5, 0.12)


def test_choices_are_the_registries():
    fields = FilterConfig.setting_fields()
    assert fields["range_method"].metadata["choices"] == raycast.RANGE_METHODS
    assert fields["resampler"].metadata["choices"] == tuple(RESAMPLERS)
    assert fields["resample_when"].metadata["choices"] == RESAMPLE_POLICIES
    assert fields["invalid_ranges"].metadata["choices"] == INVALID_RANGE_POLICIES
    assert fields["motion_model"].metadata["choices"] == MOTION_MODEL_NAMES


@pytest.mark.parametrize("name", MOTION_MODEL_NAMES)
def test_every_motion_model_choice_builds_its_model(name):
    model = motion_model_from_config(MotionConfig(motion_model=name), np.random.default_rng(0))
    expected = {"proportional": MotionModel, "odometry": OdometryMotionModel}[name]
    assert type(model) is expected


def test_setting_names_are_unique_across_the_groups():
    names = [f.name for f in dataclasses.fields(FilterConfig) if f.name not in GROUPS]
    for kind in GROUPS.values():
        names += [f.name for f in dataclasses.fields(kind)]
    assert len(names) == len(set(names))
    assert set(FilterConfig.setting_fields()) == set(names)


def test_flat_round_trip():
    config = FilterConfig.from_mapping({"sigma_hit": 0.8, "motion_model": "odometry", "num_particles": 300})
    assert FilterConfig.from_mapping(config.flat()) == config
    assert config.sensor.sigma_hit == 0.8 and config.motion.motion_model == "odometry"
    assert config.value("sigma_hit") == 0.8 and config.value("num_particles") == 300


def test_from_an_empty_mapping_is_the_defaults():
    assert FilterConfig.from_mapping({}) == FilterConfig()


def test_from_mapping_sets_the_given_fields_only():
    config = FilterConfig.from_mapping({"num_particles": 500, "range_method": "exact", "sigma_hit": 4}, "pf.toml")
    assert config.num_particles == 500
    assert config.sensor.range_method == "exact"
    assert config.sensor.sigma_hit == 4.0
    assert isinstance(config.sensor.sigma_hit, float)
    assert dataclasses.replace(config.sensor, range_method="lookup", sigma_hit=2.0) == FilterConfig().sensor
    assert (config.motion, config.resampling) == (FilterConfig().motion, ResamplingConfig())


def test_unknown_key_names_the_key_and_the_source():
    with pytest.raises(ValueError, match="unknown filter setting") as info:
        FilterConfig.from_mapping({"num_particles": 10, "num_partcles": 10}, source="scenarios/kidnap.toml")
    message = str(info.value)
    assert "num_partcles" in message
    assert "scenarios/kidnap.toml" in message


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("num_particles", "200"),
        ("num_particles", 200.0),
        ("num_particles", True),
        ("deterministic", 1),
        ("deterministic", "true"),
        ("sigma_hit", "8"),
        ("sigma_hit", float("nan")),
        ("sigma_hit", True),
        ("motion_noise", (0.1, 0.1)),
        ("motion_noise", (0.1, 0.1, "0.1")),
        ("motion_noise", 0.1),
        ("odometry_alphas", (0.1, 0.1, 0.1)),
    ],
)
def test_wrong_type_names_the_field_and_the_source(name, value):
    with pytest.raises(ValueError, match=rf"^filter\.yaml: {name}: ") as info:
        FilterConfig.from_mapping({name: value}, source="filter.yaml")
    assert repr(value) in str(info.value)


def test_a_list_of_the_wrong_length_names_the_field():
    with pytest.raises(ValueError, match=r"^filter\.yaml: odometry_alphas: expected 4 numbers"):
        FilterConfig.from_mapping({"odometry_alphas": [0.1, 0.1, 0.1]}, source="filter.yaml")


def test_lists_for_tuple_fields_are_stored_as_tuples():
    config = FilterConfig.from_mapping(
        {"motion_noise": [0.2, 0.3, 0.4], "motion_noise_floor": [0, 0, 0.01], "odometry_alphas": [1, 2, 3, 4]}
    )
    motion = config.motion
    assert motion.motion_noise == (0.2, 0.3, 0.4)
    assert motion.motion_noise_floor == (0.0, 0.0, 0.01)
    assert motion.odometry_alphas == (1.0, 2.0, 3.0, 4.0)
    assert all(type(v) is tuple for v in (motion.motion_noise, motion.motion_noise_floor, motion.odometry_alphas))
    hash(config)  # frozen and made of tuples: hashable


@pytest.mark.parametrize("name", ["motion_model", "resample_when", "resampler", "range_method", "invalid_ranges"])
def test_each_bad_choice_is_named(name):
    with pytest.raises(ValueError, match=rf"^settings\.toml: {name}: expected one of \[") as info:
        FilterConfig.from_mapping({name: "bogus"}, source="settings.toml")
    assert "'bogus'" in str(info.value)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("motion_model", "odometry"),
        ("resample_when", "ess"),
        ("resampler", "multinomial"),
        ("range_method", "ray_marching"),
        ("invalid_ranges", "drop"),
    ],
)
def test_each_documented_choice_is_accepted(name, value):
    assert FilterConfig.from_mapping({name: value}).value(name) == value


@pytest.mark.parametrize("value", [0.0, -0.1, 1.01, 2])
def test_ess_threshold_outside_zero_one_is_rejected(value):
    with pytest.raises(ValueError, match=r"^ess_threshold: expected a value (> 0.0|<= 1.0)"):
        ResamplingConfig(ess_threshold=value)


@pytest.mark.parametrize("value", [1e-9, 0.5, 1.0, 1])
def test_ess_threshold_inside_zero_one_is_accepted(value):
    assert ResamplingConfig(ess_threshold=value).ess_threshold == float(value)


@pytest.mark.parametrize(("slow", "fast"), [(0.1, 0.1), (0.2, 0.1), (0.0, 0.1), (0.001, 1.5)])
def test_alpha_slow_must_be_below_alpha_fast(slow, fast):
    with pytest.raises(ValueError, match=r"alpha_(slow|fast)"):
        FilterConfig.from_mapping({"alpha_slow": slow, "alpha_fast": fast})


def test_alpha_slow_below_alpha_fast_is_accepted():
    config = FilterConfig(alpha_slow=0.05, alpha_fast=1.0)
    assert (config.alpha_slow, config.alpha_fast) == (0.05, 1.0)


@pytest.mark.parametrize("name", ["motion_noise", "motion_noise_floor", "odometry_alphas"])
def test_negative_motion_noise_is_rejected(name):
    value = (0.1, -0.01, 0.1, 0.1)[: len(getattr(MotionConfig(), name))]
    with pytest.raises(ValueError, match=rf"^run\.toml: {name}: expected each value >= 0.0"):
        FilterConfig.from_mapping({name: value}, source="run.toml")


def test_zero_noise_is_accepted():
    assert MotionConfig(motion_noise=(0, 0, 0)).motion_noise == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(("name", "value"), [("num_particles", 0), ("convergence_radius", 0.0)])
def test_non_positive_counts_and_radii_are_rejected(name, value):
    with pytest.raises(ValueError, match=rf"^{name}: expected a value (>=|>) "):
        FilterConfig(**{name: value})


def test_all_zero_sensor_alphas_are_rejected():
    with pytest.raises(ValueError, match="expected a positive sum"):
        SensorConfig(alpha_hit=0.0, alpha_short=0.0, alpha_max=0.0, alpha_rand=0.0)


def test_descriptions_cover_every_setting_with_its_default_and_unit():
    descriptions = FilterConfig.descriptions()
    assert list(descriptions) == list(FilterConfig.setting_fields())
    flat = FilterConfig().flat()
    for name, (default, description) in descriptions.items():
        assert description.strip(), name
        assert default == flat[name], name
    assert descriptions["num_particles"][0] == 200
    assert descriptions["squash_exponent"][0] == 1.0 / 2.2
    assert descriptions["sigma_hit"][1].endswith("[px]")
    assert descriptions["lidar_offset_x"][1].endswith("[m]")
    assert descriptions["scan_field_of_view"][1].endswith("[rad]")
    assert descriptions["motion_noise_floor"][1].endswith("[m, m, rad]")


def test_config_is_frozen():
    config = FilterConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.num_particles = 10
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.sensor.range_method = "exact"
    assert config.num_particles == 200


def test_a_group_of_the_wrong_kind_is_rejected():
    with pytest.raises(ValueError, match=r"^sensor: expected a SensorConfig"):
        FilterConfig(sensor=MotionConfig())


def test_particle_filter_rejects_an_unknown_setting():
    with pytest.raises(ValueError, match="unknown_setting") as info:
        ParticleFilter(box_room(2.0), unknown_setting=1)
    assert "ParticleFilter" in str(info.value)


def test_particle_filter_names_a_bad_setting():
    with pytest.raises(ValueError, match=r"^ParticleFilter: num_particles: expected an integer"):
        ParticleFilter(box_room(2.0), num_particles="300")


def test_particle_filter_takes_its_settings_into_its_config():
    pf = ParticleFilter(
        box_room(2.0), num_particles=50, range_method="exact", resampler="stratified", kld_sampling=False
    )
    assert pf.config == FilterConfig.from_mapping(
        {"num_particles": 50, "range_method": "exact", "resampler": "stratified", "kld_sampling": False}
    )
    assert pf.sensor_model.config.range_method == "exact"
    assert pf.num_particles == 50
    assert pf.particles.shape == (50, 3)


def test_numpy_numbers_are_accepted_as_plain_ones():
    config = FilterConfig.from_mapping({"num_particles": np.int64(300), "sigma_hit": np.float32(8.0)})
    assert config.num_particles == 300 and type(config.num_particles) is int
    assert config.sensor.sigma_hit == 8.0 and type(config.sensor.sigma_hit) is float


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("squash_exponent", 0.0),
        ("squash_exponent", -1.0),
        ("num_beams_per_particle", 0),
        ("scan_theta_discretization", 0),
        ("initial_position_std", -1.0),
        ("table_width", 1),
        ("sigma_hit", 0.0),
    ],
)
def test_out_of_range_settings_are_named_with_their_source(field, value):
    with pytest.raises(ValueError, match=rf"^filter\.yaml: {field}: "):
        FilterConfig.from_mapping({field: value}, source="filter.yaml")


@pytest.mark.parametrize("range_min", [10.0, 12.0])
def test_a_range_min_at_or_above_the_max_range_is_refused(range_min):
    with pytest.raises(ValueError, match=r"^s\.yaml: range_min: expected less than max_range \(10\.0 m\)"):
        FilterConfig.from_mapping({"range_min": range_min}, source="s.yaml")
    assert FilterConfig.from_mapping({"range_min": 0.5, "max_range": 30.0}).sensor.range_min == 0.5
