"""A laser scan's beam angles from its geometry fields, as ``sensor_msgs/LaserScan`` carries them, checked.

Beam ``i`` of a scan points at ``angle_min + i * angle_increment`` in the laser frame; a well-formed scan has
``round((angle_max - angle_min) / angle_increment) + 1`` ranges. Drivers disagree by one on whether ``angle_max``
is the last beam or one past it, so a count off by one is accepted; anything else means the ranges and the angles
disagree. The angles are returned in the message's order: a negative ``angle_increment`` (a lidar mounted upside
down) gives decreasing angles, which :class:`~localization.pipeline.Localizer` reverses together with the ranges.

The simulator's runner, the bag replay and the ROS node all compute a scan's angles here, so that one message
gives the filter the same bits on every path.
"""

from __future__ import annotations

import math

import numpy as np


class ScanGeometryError(ValueError):
    """A scan whose beam angles cannot be known; the message says which field is wrong and how."""


def scan_angles(angle_min: float, angle_increment: float, count: int, angle_max: float | None = None) -> np.ndarray:
    """The beam angles of a scan.

    Parameters
    ----------
    angle_min : float
        Angle of the first beam, rad.
    angle_increment : float
        Angle between beams, rad (negative for a clockwise scan).
    count : int
        Number of ranges in the scan.
    angle_max : float, optional
        Angle of the last beam, rad, checked against ``count`` when given.

    Returns
    -------
    ndarray of float64, shape (count,)
        ``angle_min + i * angle_increment``, rad.

    Raises
    ------
    ScanGeometryError
        If an angle is not finite, ``angle_increment`` is 0, fewer than two ranges came, or ``count`` disagrees
        with ``angle_max`` by more than one beam.
    """
    fields = {"angle_min": angle_min, "angle_increment": angle_increment}
    if angle_max is not None:
        fields["angle_max"] = angle_max
    try:
        values = {name: float(value) for name, value in fields.items()}
    except (TypeError, ValueError):
        raise ScanGeometryError(f"scan angles are not numbers: {fields}") from None
    if not all(math.isfinite(v) for v in values.values()):
        shown = ", ".join(f"{name}={value}" for name, value in values.items())
        raise ScanGeometryError(f"scan angles are not finite ({shown})")
    increment = values["angle_increment"]
    if increment == 0.0:
        raise ScanGeometryError("scan angle_increment is 0: the beams' angles are unknown")
    if count < 2:
        raise ScanGeometryError(f"scan has {count} range(s); at least 2 are needed")
    if angle_max is not None:
        expected = round((values["angle_max"] - values["angle_min"]) / increment) + 1
        if abs(count - expected) > 1:
            raise ScanGeometryError(
                f"scan has {count} ranges but its angles (angle_min={values['angle_min']:.6f}, "
                f"angle_max={values['angle_max']:.6f}, angle_increment={increment:.6g}) describe {expected} beams"
            )
    return values["angle_min"] + increment * np.arange(count)


class ScanAngleCache:
    """The angles of the latest scan geometry, so that a stream of like scans shares one read-only array.

    A lidar sends the same geometry in every scan; reusing the array saves recomputing it and lets the filter's
    checks of the angles run once per geometry.
    """

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._angles: np.ndarray | None = None

    def angles(
        self, angle_min: float, angle_increment: float, count: int, angle_max: float | None = None
    ) -> np.ndarray:
        """:func:`scan_angles`, computed once per distinct set of arguments in a row (read-only)."""
        key = (angle_min, angle_increment, count, angle_max)
        if key != self._key or self._angles is None:
            angles = scan_angles(angle_min, angle_increment, count, angle_max)
            angles.flags.writeable = False
            self._key, self._angles = key, angles
        return self._angles
