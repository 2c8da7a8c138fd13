"""Declaring and checking settings: a field with its default, unit, description and allowed values, in one place.

Each configuration of the filter (:class:`~localization.sensor_model.SensorConfig`,
:class:`~localization.motion_model.MotionConfig`, :class:`~localization.resampling.ResamplingConfig` and
:class:`~localization.config.FilterConfig` around them) is a frozen dataclass whose fields are declared with
:func:`setting` and whose ``__post_init__`` calls :func:`check_settings`. A field's type follows its default
(bool, int, float, str, or a tuple of floats), so the default is written once and the checks, the ROS parameter
declarations and the documentation tables all read it from the field.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Sequence
from dataclasses import Field, field
from typing import Any

PARTICLE_COUNT_LIMIT = 1_000_000
"""The most particles a setting counted in particles (unit ``"particles"``: ``num_particles``, ``min_particles``,
``max_particles``) may be set to, unless it declares a ``maximum`` of its own. A filter update takes about 1 kB per
particle at 100 beams per particle (200,000 particles: 200 MB), so this is about 1 GB: 5000 times the lab's 200
particles and 200 times the KLD ceiling's default, a tenth of what a slipped digit asks for."""


def setting(
    default: Any,
    description: str,
    unit: str = "",
    *,
    choices: Sequence[str] | None = None,
    minimum: float | None = None,
    above: float | None = None,
    maximum: float | None = None,
) -> Any:
    """A dataclass field for one setting.

    Parameters
    ----------
    default : bool, int, float, str or tuple of float
        The default; it also fixes the setting's type (a tuple: that many numbers).
    description : str
        One line, without the unit.
    unit : str, optional
        The unit (``"m"``, ``"rad"``, ``"px"``, ...); empty for a count, a name or a flag.
    choices : sequence of str, optional
        The allowed values of a string setting (take them from the registry that uses them).
    minimum, above, maximum : float, optional
        Bounds: ``value >= minimum``, ``value > above``, ``value <= maximum`` (each number of a tuple). A count of
        particles (``unit="particles"``) is at most :data:`PARTICLE_COUNT_LIMIT` unless ``maximum`` says otherwise.
    """
    if unit == "particles" and maximum is None:
        maximum = PARTICLE_COUNT_LIMIT
    metadata = {
        "description": description,
        "unit": unit,
        "choices": tuple(choices) if choices is not None else None,
        "minimum": minimum,
        "above": above,
        "maximum": maximum,
    }
    return field(default=default, metadata=metadata)


def is_setting(f: Field) -> bool:
    """Whether a dataclass field was declared with :func:`setting` (not a nested configuration)."""
    return "description" in f.metadata


def described(f: Field) -> str:
    """The field's description with its unit, as the ROS parameter descriptions and the docs show it."""
    unit = f.metadata["unit"]
    return f"{f.metadata['description']} [{unit}]" if unit else f.metadata["description"]


def _is_number(value: object) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(float(value))


def _coerce(f: Field, value: Any) -> Any:
    """``value`` as the type of the field's default, or a ValueError naming the field."""
    default = f.default
    if isinstance(default, tuple):
        ok = isinstance(value, (tuple, list)) and len(value) == len(default) and all(map(_is_number, value))
        if not ok:
            raise ValueError(f"{f.name}: expected {len(default)} numbers, got {value!r}")
        return tuple(float(v) for v in value)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ValueError(f"{f.name}: expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise ValueError(f"{f.name}: expected an integer, got {value!r}")
        return int(value)
    if isinstance(default, float):
        if not _is_number(value):
            raise ValueError(f"{f.name}: expected a finite number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ValueError(f"{f.name}: expected a string, got {value!r}")
    return value


def _check_bounds(f: Field, value: Any) -> None:
    meta = f.metadata
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ValueError(f"{f.name}: expected one of {list(meta['choices'])}, got {value!r}")
    if isinstance(value, (str, bool)):
        return
    numbers_, what = (value, "each value") if isinstance(value, tuple) else ((value,), "a value")
    unit = f" {meta['unit']}" if meta["unit"] else ""
    for number in numbers_:
        if meta["minimum"] is not None and number < meta["minimum"]:
            raise ValueError(f"{f.name}: expected {what} >= {meta['minimum']}{unit}, got {value!r}")
        if meta["above"] is not None and not number > meta["above"]:
            raise ValueError(f"{f.name}: expected {what} > {meta['above']}{unit}, got {value!r}")
        if meta["maximum"] is not None and number > meta["maximum"]:
            raise ValueError(f"{f.name}: expected {what} <= {meta['maximum']}{unit}, got {value!r}")


def check_settings(instance: Any) -> None:
    """Coerce and check every :func:`setting` field of a frozen dataclass instance, in place.

    Integers are accepted for floats, lists for tuples, numpy numbers for Python ones.

    Raises
    ------
    ValueError
        Naming the first field whose value has the wrong type, is not an allowed choice or is out of bounds.
    """
    for f in dataclasses.fields(instance):
        if not is_setting(f):
            continue
        value = _coerce(f, getattr(instance, f.name))
        _check_bounds(f, value)
        object.__setattr__(instance, f.name, value)
