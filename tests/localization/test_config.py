"""FilterConfig: the lab's defaults, checked construction from a mapping, descriptions, immutability."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest
from conftest import box_room

from localization.config import FilterConfig
from localization.particle_filter import ParticleFilter
from localization.sensor_model import SensorModel


def test_defaults_are_the_lab_numbers():
    config = FilterConfig()
    assert config.num_particles == 200
    assert config.num_beams_per_particle == 100
    assert config.scan_field_of_view == 4.71
    assert config.scan_theta_discretization == 500
    assert config.lidar_scale_to_map_scale == 1.0
    assert (config.alpha_hit, config.alpha_short, config.alpha_max, config.alpha_rand) == (0.74, 0.07, 0.07, 0.12)
    assert config.sigma_hit == 8.0
    assert config.table_width == 201
    assert config.squash_exponent == 1.0 / 2.2
    assert config.lidar_offset_x == 0.0
    assert config.range_method == "lookup"
    assert config.resampler == "systematic"
    assert config.convergence_radius == 0.1


def test_from_an_empty_mapping_is_the_defaults():
    assert FilterConfig.from_mapping({}) == FilterConfig()


def test_sensor_model_settings_match_the_sensor_model_defaults():
    # The config and SensorModel both carry the lab's numbers; they must agree, name for name.
    settings = FilterConfig().sensor_model_settings()
    parameters = inspect.signature(SensorModel).parameters
    assert set(settings) == set(parameters) - {"grid"}
    for name, value in settings.items():
        assert value == parameters[name].default, name


def test_from_mapping_sets_the_given_fields_only():
    config = FilterConfig.from_mapping({"num_particles": 500, "range_method": "exact", "sigma_hit": 4}, "pf.toml")
    assert config.num_particles == 500
    assert config.range_method == "exact"
    assert config.sigma_hit == 4.0
    assert isinstance(config.sigma_hit, float)
    assert config.num_beams_per_particle == 100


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
    assert config.motion_noise == (0.2, 0.3, 0.4)
    assert type(config.motion_noise) is tuple
    assert config.motion_noise_floor == (0, 0, 0.01)
    assert type(config.motion_noise_floor) is tuple
    assert config.odometry_alphas == (1, 2, 3, 4)
    assert type(config.odometry_alphas) is tuple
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
    assert getattr(FilterConfig.from_mapping({name: value}), name) == value


@pytest.mark.parametrize("value", [0.0, -0.1, 1.01, 2])
def test_ess_threshold_outside_zero_one_is_rejected(value):
    with pytest.raises(ValueError, match=r"ess_threshold: expected a fraction in \(0, 1\]"):
        FilterConfig(ess_threshold=value)


@pytest.mark.parametrize("value", [1e-9, 0.5, 1.0, 1])
def test_ess_threshold_inside_zero_one_is_accepted(value):
    assert FilterConfig(ess_threshold=value).ess_threshold == float(value)


@pytest.mark.parametrize(("slow", "fast"), [(0.1, 0.1), (0.2, 0.1), (0.0, 0.1), (0.001, 1.5)])
def test_alpha_slow_must_be_below_alpha_fast(slow, fast):
    with pytest.raises(ValueError, match=r"alpha_slow, alpha_fast: expected 0 < alpha_slow < alpha_fast <= 1"):
        FilterConfig.from_mapping({"alpha_slow": slow, "alpha_fast": fast})


def test_alpha_slow_below_alpha_fast_is_accepted():
    config = FilterConfig(alpha_slow=0.05, alpha_fast=1.0)
    assert (config.alpha_slow, config.alpha_fast) == (0.05, 1.0)


@pytest.mark.parametrize("name", ["motion_noise", "motion_noise_floor"])
def test_negative_motion_noise_is_rejected(name):
    with pytest.raises(ValueError, match=rf"^run\.toml: {name}: expected non-negative numbers"):
        FilterConfig.from_mapping({name: (0.1, -0.01, 0.1)}, source="run.toml")


def test_negative_odometry_alpha_is_rejected():
    with pytest.raises(ValueError, match=r"odometry_alphas: expected non-negative numbers"):
        FilterConfig(odometry_alphas=(0.05, 0.005, -0.05, 0.005))


def test_zero_noise_is_accepted():
    assert FilterConfig(motion_noise=(0, 0, 0)).motion_noise == (0, 0, 0)


@pytest.mark.parametrize(("name", "value"), [("num_particles", 0), ("convergence_radius", 0.0)])
def test_non_positive_counts_and_radii_are_rejected(name, value):
    with pytest.raises(ValueError, match=rf"^{name}: expected a positive"):
        FilterConfig(**{name: value})


def test_descriptions_cover_every_field_with_its_default():
    descriptions = FilterConfig.descriptions()
    fields = dataclasses.fields(FilterConfig)
    assert list(descriptions) == [f.name for f in fields]
    defaults = FilterConfig()
    for f in fields:
        default, description = descriptions[f.name]
        assert isinstance(description, str), f.name
        assert description.strip(), f.name
        assert default == getattr(defaults, f.name), f.name
    assert descriptions["num_particles"][0] == 200
    assert descriptions["squash_exponent"][0] == 1.0 / 2.2


def test_config_is_frozen():
    config = FilterConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.num_particles = 10
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.range_method = "exact"
    assert config.num_particles == 200


def test_particle_filter_rejects_an_unknown_setting():
    with pytest.raises(ValueError, match="unknown_setting") as info:
        ParticleFilter(box_room(2.0), unknown_setting=1)
    assert "ParticleFilter" in str(info.value)


def test_particle_filter_names_a_bad_setting():
    with pytest.raises(ValueError, match=r"^ParticleFilter: num_particles: expected an integer"):
        ParticleFilter(box_room(2.0), num_particles="300")


def test_particle_filter_takes_its_settings_into_its_config():
    pf = ParticleFilter(box_room(2.0), num_particles=50, range_method="exact", resampler="stratified")
    assert pf.config == FilterConfig(num_particles=50, range_method="exact", resampler="stratified")
    assert pf.num_particles == 50
    assert pf.particles.shape == (50, 3)


def test_numpy_numbers_are_accepted_as_plain_ones():
    config = FilterConfig(num_particles=np.int64(300), sigma_hit=np.float32(8.0))
    assert config.num_particles == 300 and type(config.num_particles) is int
    assert config.sigma_hit == 8.0 and type(config.sigma_hit) is float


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
