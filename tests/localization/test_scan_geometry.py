"""A scan's beam angles from its geometry fields: the Hokuyo's 1081 beams, the count rule, refusals, the cache."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.scan_geometry import ScanAngleCache, ScanGeometryError, scan_angles

HOKUYO_MIN = -math.radians(135.0)
HOKUYO_INCREMENT = math.radians(270.0) / 1080
HOKUYO_MAX = HOKUYO_MIN + 1080 * HOKUYO_INCREMENT


def test_a_hokuyo_scan_gives_its_1081_angles():
    angles = scan_angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1081, HOKUYO_MAX)
    assert angles.shape == (1081,) and angles.dtype == np.float64
    assert angles[0] == HOKUYO_MIN and angles[-1] == pytest.approx(math.radians(135.0), abs=1e-12)
    assert angles[540] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(np.diff(angles), HOKUYO_INCREMENT, rtol=1e-9)


def test_a_count_off_by_one_from_the_angles_is_accepted_and_further_is_refused():
    assert scan_angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1080, HOKUYO_MAX).size == 1080
    assert scan_angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1082, HOKUYO_MAX).size == 1082
    with pytest.raises(ScanGeometryError, match=r"1079 ranges but its angles .* describe 1081 beams"):
        scan_angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1079, HOKUYO_MAX)


def test_without_angle_max_any_count_of_two_or_more_is_taken():
    assert np.array_equal(scan_angles(1.0, -0.5, 3), [1.0, 0.5, 0.0])  # clockwise: in the message's order


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"angle_increment": 0.0}, "angle_increment is 0"),
        ({"angle_increment": math.nan}, r"not finite \(angle_min=.*angle_increment=nan"),
        ({"angle_min": math.inf}, "not finite"),
        ({"angle_max": -math.inf}, "angle_max=-inf"),
        ({"count": 1}, "1 range.*at least 2"),
        ({"count": 0}, "0 range.*at least 2"),
        ({"angle_min": "left"}, "not numbers"),
    ],
)
def test_a_scan_without_usable_angles_is_refused_naming_the_field(fields, message):
    arguments = {"angle_min": HOKUYO_MIN, "angle_increment": HOKUYO_INCREMENT, "count": 1081, "angle_max": HOKUYO_MAX}
    arguments.update(fields)
    with pytest.raises(ScanGeometryError, match=message):
        scan_angles(**arguments)


def test_the_cache_returns_one_read_only_array_per_geometry():
    cache = ScanAngleCache()
    first = cache.angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1081, HOKUYO_MAX)
    assert cache.angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1081, HOKUYO_MAX) is first
    assert not first.flags.writeable
    other = cache.angles(HOKUYO_MIN, HOKUYO_INCREMENT, 541)
    assert other is not first and other.size == 541
    np.testing.assert_array_equal(first, scan_angles(HOKUYO_MIN, HOKUYO_INCREMENT, 1081))
