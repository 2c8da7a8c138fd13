"""The sensor model a :class:`~localization.sensor_model.SensorConfig` names: the beam model or the likelihood field.

Both score a scan at the particles through ``log_likelihood(particles, observation, angles)`` and share
``select_beams``, ``lidar_poses``, ``evaluate`` and ``squash_exponent``
(:class:`~localization.sensor_model.LidarModel`), so the particle filter takes either. This module sits above
:mod:`localization.sensor_model` and :mod:`localization.likelihood_field`, which import neither it nor each other's
subclass.
"""

from __future__ import annotations

from localization.likelihood_field import LikelihoodFieldModel
from localization.map import OccupancyGrid
from localization.sensor_model import SensorConfig, SensorModel

AnySensorModel = SensorModel | LikelihoodFieldModel
"""Either sensor model: what :func:`sensor_model_from_config` returns."""

SENSOR_MODELS: dict[str, type[AnySensorModel]] = {"beam": SensorModel, "likelihood_field": LikelihoodFieldModel}
"""The sensor models by their ``sensor_model`` name, in the order of
:data:`~localization.sensor_model.SENSOR_MODEL_NAMES`."""


def sensor_model_from_config(grid: OccupancyGrid, config: SensorConfig | None = None) -> AnySensorModel:
    """The sensor model ``config.sensor_model`` names, on ``grid``, with ``config``'s settings.

    Parameters
    ----------
    grid : OccupancyGrid
        The map.
    config : SensorConfig, optional
        The settings; :class:`~localization.sensor_model.SensorConfig`'s defaults (the lab's beam model) when
        omitted.

    Returns
    -------
    SensorModel or LikelihoodFieldModel
    """
    config = SensorConfig() if config is None else config
    return SENSOR_MODELS[config.sensor_model](grid, config)
