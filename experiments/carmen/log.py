"""A strict streaming reader of CARMEN robot logs, gzip-compressed or plain text, into typed records.

A CARMEN log (the Carnegie Mellon Robot Navigation Toolkit's logger; the Radish data sets use it) holds one message
per line, ``NAME fields... ipc_timestamp ipc_hostname logger_timestamp``, and comment lines starting with ``#``.
The formats below are those CARMEN's logger writes and reads back (``src/logger/writelog.c`` and ``readlog.c``):

===============================  ===================================================================================
message                          fields between the name and the three trailing time fields
===============================  ===================================================================================
``ODOM``                         ``x y theta tv rv accel``
``TRUEPOS``                      ``true_x true_y true_theta odom_x odom_y odom_theta``
``FLASER``, ``RLASER``           ``num_readings`` readings, ``x y theta`` (laser pose), ``odom_x odom_y odom_theta``
                                 (robot pose)
``ROBOTLASER1``, ``ROBOTLASER2``  ``laser_type start_angle field_of_view angular_resolution maximum_range accuracy
                                 remission_mode num_readings`` readings ``num_remissions`` remissions, the laser
                                 pose, the robot pose, ``tv rv forward_safety_dist side_safety_dist turn_axis``
``PARAM``                        ``name value``, then ``ipc_timestamp ipc_hostname logger_timestamp`` or, as in the
                                 Radish logs (``PARAM robot_frontlaser_offset 0.0 nohost 0``), ``hostname timestamp``
===============================  ===================================================================================

Poses are metres and radians (headings are wrapped to ``[-pi, pi)`` here: the logs hold some above pi); ranges are
metres. The old ``FLASER`` / ``RLASER`` lines carry no beam geometry. Their number of readings tells the SICK LMS's
mode, as CARMEN's laser driver configures it (``set_laser_config_structure``): 181 or 361 readings span 180 degrees
from -90 degrees at 1 or 0.5 degree, 101, 201 or 401 readings span 100 degrees from -50 degrees at 1, 0.5 or 0.25
degree, and one reading fewer leaves the last beam out (180 readings span -90 to +89 degrees). Other counts are
taken as 180 degrees from -90 degrees, ``pi / (n - 1)`` apart. CARMEN's reader (``carmen_laser_guess_angle_increment``)
guesses the same steps but puts the first beam at -90 degrees whatever the count, although it takes 400 and 401
readings to span 100 degrees (``carmen_laser_guess_fov``): that would turn a 100-degree scan 40 degrees to the
right. These lines carry no maximum range either (:attr:`LaserMessage.max_range` is None;
:mod:`experiments.carmen.dataset` settles it). The new ``ROBOTLASER`` lines give their start angle, angular
resolution and maximum range.

:class:`CarmenLog` reads a file (gzip by its magic bytes, whatever its name) and yields :class:`Param`,
:class:`Odometry`, :class:`TruePose` and :class:`LaserMessage` records in file order, with their line numbers. A
line that is not a CARMEN message, or a known message with a wrong field count or a field that is not a finite
number, raises :class:`CarmenFormatError` naming the file, the line and what was expected, but for a last line that
the end of the file cuts off (no end of line after it; a gzip stream that ends before its end marker cuts the line it
was in): a log copied or written only in part keeps its complete lines, and the cut one is left out and named in
:attr:`CarmenLog.cut_off_line`. Other message types
(``NEFF`` in the Radish corrected logs: the SLAM's effective sample size; ``SYNC``, ``RAWLASER1``...) are skipped
and counted in :attr:`CarmenLog.skipped`.
"""

from __future__ import annotations

import gzip
import math
import re
import zlib
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from localization.geometry import wrap_angle

GZIP_MAGIC = b"\x1f\x8b"
MESSAGE_NAME = re.compile(r"[A-Z][A-Z0-9_]*\Z")
TRAILER = ("ipc_timestamp", "ipc_hostname", "logger_timestamp")
OLD_LASERS = ("FLASER", "RLASER")
ROBOT_LASERS = ("ROBOTLASER1", "ROBOTLASER2")
FRONT_LASERS = ("FLASER", "ROBOTLASER1")
"""Laser messages of the front laser (the others are the rear laser's)."""
OLD_LASER_GEOMETRY = {
    180: (-90.0, 1.0),
    181: (-90.0, 1.0),
    360: (-90.0, 0.5),
    361: (-90.0, 0.5),
    100: (-50.0, 1.0),
    101: (-50.0, 1.0),
    200: (-50.0, 0.5),
    201: (-50.0, 0.5),
    400: (-50.0, 0.25),
    401: (-50.0, 0.25),
}
"""First beam and angular step, degrees, of an old laser line by its number of readings: the SICK LMS's modes as
CARMEN's laser driver configures them."""


class CarmenFormatError(ValueError):
    """A file that is not a CARMEN log, or a malformed line; the message names the file, the line and what was
    expected."""

    def __init__(self, path: str | Path, line: int, expected: str) -> None:
        self.path, self.line, self.expected = Path(path), int(line), expected
        super().__init__(f"{path}:{line}: {expected}")

    def __reduce__(self):
        return type(self), (self.path, self.line, self.expected)


@dataclass(frozen=True)
class Param:
    """A ``PARAM`` line: a parameter of the robot's configuration, ``value`` as written."""

    line: int
    name: str
    value: str


@dataclass(frozen=True, eq=False)
class Odometry:
    """An ``ODOM`` line: the odometry pose ``(3,)`` (m, rad), velocities (m/s, rad/s, m/s^2) and ``stamp`` (s)."""

    line: int
    pose: np.ndarray
    tv: float
    rv: float
    acceleration: float
    stamp: float


@dataclass(frozen=True, eq=False)
class TruePose:
    """A ``TRUEPOS`` line (a simulator's): the true pose and the odometry pose, ``(3,)`` each, at ``stamp`` (s)."""

    line: int
    pose: np.ndarray
    odometry_pose: np.ndarray
    stamp: float


@dataclass(frozen=True, eq=False)
class LaserMessage:
    """A laser line (``FLASER``, ``RLASER``, ``ROBOTLASER1``, ``ROBOTLASER2``).

    Attributes
    ----------
    line : int
    message : str
        The message name.
    ranges : ndarray, shape (B,)
        Readings, metres, beam ``i`` at ``angle_min + i * angle_increment`` in the laser's frame.
    angle_min, angle_increment : float
        Radians.
    max_range : float or None
        The laser's maximum range, metres; None on ``FLASER`` / ``RLASER`` lines, which do not carry it.
    laser_pose, robot_pose : ndarray, shape (3,)
        Poses of the laser and of the robot when the scan was taken (in a SLAM-corrected log, the corrected ones).
    stamp : float
        Seconds.
    """

    line: int
    message: str
    ranges: np.ndarray
    angle_min: float
    angle_increment: float
    max_range: float | None
    laser_pose: np.ndarray
    robot_pose: np.ndarray
    stamp: float

    @property
    def front(self) -> bool:
        """Whether the front laser took this scan."""
        return self.message in FRONT_LASERS


Record = Param | Odometry | TruePose | LaserMessage


class _Fields:
    """The fields of one line, read left to right, with errors that name the file, the line and the field."""

    def __init__(self, path: Path, line: int, tokens: list[str]) -> None:
        self.path, self.line, self.tokens, self.at = path, line, tokens, 1
        self.message = tokens[0]

    def error(self, expected: str) -> CarmenFormatError:
        return CarmenFormatError(self.path, self.line, f"{self.message}: {expected}")

    def expect_count(self, count: int, layout: str) -> None:
        """Fail unless the line has exactly ``count`` fields after the message name."""
        have = len(self.tokens) - 1
        if have != count:
            raise self.error(f"expected {count} fields ({layout}), got {have}")

    def number(self, name: str) -> float:
        return float(self.numbers(1, name)[0])

    def integer(self, name: str, minimum: int = 0) -> int:
        token = self.tokens[self.at]
        try:
            value = int(token)
        except ValueError:
            raise self.error(f"field {self.at} ({name}): expected an integer, got {token!r}") from None
        if value < minimum:
            raise self.error(f"field {self.at} ({name}): expected an integer of at least {minimum}, got {value}")
        self.at += 1
        return value

    def numbers(self, count: int, name: str) -> np.ndarray:
        tokens = self.tokens[self.at : self.at + count]
        try:
            values = np.array(tokens, dtype=np.float64)
        except ValueError:
            values = None
        if values is None or not np.all(np.isfinite(values)):
            for offset, token in enumerate(tokens):
                try:
                    good = math.isfinite(float(token))
                except ValueError:
                    good = False
                if not good:
                    raise self.error(f"field {self.at + offset} ({name}): expected a finite number, got {token!r}")
        self.at += count
        return values

    def pose(self, name: str) -> np.ndarray:
        x, y, theta = self.numbers(3, name)
        return np.array([x, y, wrap_angle(float(theta))])

    def skip(self, count: int) -> None:
        self.at += count

    def stamp(self) -> float:
        """The trailing ``ipc_timestamp ipc_hostname logger_timestamp``: the message's own (ipc) stamp, seconds."""
        stamp = self.number("ipc_timestamp")
        self.skip(1)
        self.number("logger_timestamp")
        return stamp


class CarmenLog:
    """A CARMEN log file, read line by line into records.

    Parameters
    ----------
    path : str or Path
        The log, gzip-compressed (recognised by its magic bytes) or plain text.

    Attributes
    ----------
    skipped : collections.Counter
        Lines of message types this reader does not know, by type, counted as :meth:`records` reads them.
    cut_off_line : int or None
        The number of a last line that the end of the file cut off, left out (set when :meth:`records` reaches it).
    size : int
        The file's size on disk, bytes (the unit of :meth:`records`' progress).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.skipped: Counter[str] = Counter()
        self.cut_off_line: int | None = None
        self.size = self.path.stat().st_size

    def records(self, progress: Callable[[int], None] | None = None) -> Iterator[Record]:
        """Yield the log's records in file order.

        Parameters
        ----------
        progress : callable, optional
            Called with the bytes of the file read so far, every few thousand lines and at the end.

        Raises
        ------
        CarmenFormatError
            For a line that is not a CARMEN message or a malformed known message (but a cut-off last line), a file
            that is not text, a damaged gzip stream, or a file without any CARMEN message.
        """
        number = 0
        messages = 0
        with open(self.path, "rb") as raw:
            compressed = raw.read(2) == GZIP_MAGIC
            raw.seek(0)
            with gzip.GzipFile(fileobj=raw, mode="rb") if compressed else nullcontext(raw) as binary:
                try:
                    # Decoded line by line, so that a byte that is not UTF-8 is reported on its own line.
                    for number, data in enumerate(binary, start=1):
                        if progress is not None and number % 4096 == 0:
                            progress(raw.tell())
                        tokens = self._decode(number, data).split()
                        if not tokens or tokens[0].startswith("#"):
                            continue
                        try:
                            record = self._parse(number, tokens)
                        except CarmenFormatError:
                            if data.endswith(b"\n"):
                                raise
                            self.cut_off_line = number
                            break
                        messages += 1
                        if record is not None:
                            yield record
                except EOFError:  # the stream ends before its end marker: its last line is cut
                    self.cut_off_line = number + 1
                except (gzip.BadGzipFile, zlib.error) as exc:
                    raise CarmenFormatError(self.path, number + 1, f"expected a complete gzip stream ({exc})") from None
        if progress is not None:
            progress(self.size)
        if messages == 0:
            raise CarmenFormatError(self.path, number, "expected CARMEN messages (ODOM, FLASER, ...), found none")

    def _decode(self, number: int, data: bytes) -> str:
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CarmenFormatError(
                self.path,
                number,
                f"expected text (a CARMEN log), found a byte that is not UTF-8 text: 0x{data[exc.start]:02x} at "
                f"column {exc.start + 1}",
            ) from None

    def _parse(self, number: int, tokens: list[str]) -> Record | None:
        name = tokens[0]
        if not MESSAGE_NAME.match(name):
            shown = " ".join(tokens)
            raise CarmenFormatError(
                self.path,
                number,
                "expected a CARMEN message, an upper-case message name (ODOM, FLASER, ...) and its fields, got "
                f"{shown[:60]!r}{'...' if len(shown) > 60 else ''}",
            )
        fields = _Fields(self.path, number, tokens)
        if name == "ODOM":
            fields.expect_count(9, "x y theta tv rv accel, " + " ".join(TRAILER))
            pose = fields.pose("x y theta")
            tv, rv, acceleration = fields.numbers(3, "tv rv accel")
            return Odometry(number, pose, float(tv), float(rv), float(acceleration), fields.stamp())
        if name == "TRUEPOS":
            fields.expect_count(9, "true_x true_y true_theta odom_x odom_y odom_theta, " + " ".join(TRAILER))
            pose = fields.pose("true_x true_y true_theta")
            return TruePose(number, pose, fields.pose("odom_x odom_y odom_theta"), fields.stamp())
        if name in OLD_LASERS:
            return self._old_laser(fields)
        if name in ROBOT_LASERS:
            return self._robot_laser(fields)
        if name == "PARAM":
            if len(tokens) < 3:
                raise fields.error(f"expected a parameter name and value, got {len(tokens) - 1} field(s)")
            return Param(number, tokens[1], tokens[2])
        self.skipped[name] += 1
        return None

    def _old_laser(self, fields: _Fields) -> LaserMessage:
        if len(fields.tokens) < 2:
            raise fields.error("expected num_readings and the readings, got nothing")
        count = fields.integer("num_readings", minimum=1)
        fields.expect_count(
            count + 10, f"num_readings, {count} readings, x y theta odom_x odom_y odom_theta, " + " ".join(TRAILER)
        )
        ranges = fields.numbers(count, "reading")
        laser_pose = fields.pose("x y theta")
        robot_pose = fields.pose("odom_x odom_y odom_theta")
        start_deg, step_deg = OLD_LASER_GEOMETRY.get(count, (-90.0, 180.0 / max(count - 1, 1)))
        start, step = math.radians(start_deg), math.radians(step_deg)
        return self._laser(fields, ranges, start, step, None, laser_pose, robot_pose)

    def _robot_laser(self, fields: _Fields) -> LaserMessage:
        header = "laser_type start_angle field_of_view angular_resolution maximum_range accuracy remission_mode"
        if len(fields.tokens) < 10:
            raise fields.error(f"expected {header} num_readings, got {len(fields.tokens) - 1} field(s)")
        fields.integer("laser_type")
        start_angle, _, resolution, max_range, _ = fields.numbers(5, header)
        fields.integer("remission_mode")
        count = fields.integer("num_readings", minimum=1)
        remissions_at = fields.at + count
        if len(fields.tokens) <= remissions_at:
            raise fields.error(f"expected {count} readings and num_remissions, the line ends before")
        remissions = fields.tokens[remissions_at]
        try:
            remission_count = int(remissions)
        except ValueError:
            raise fields.error(
                f"field {remissions_at} (num_remissions): expected an integer, got {remissions!r}"
            ) from None
        layout = (
            f"{header} num_readings, {count} readings, num_remissions, {remission_count} remissions, laser pose, "
            f"robot pose, tv rv forward_safety_dist side_safety_dist turn_axis, " + " ".join(TRAILER)
        )
        fields.expect_count(8 + count + 1 + max(remission_count, 0) + 11 + 3, layout)
        if not resolution > 0 or not max_range > 0:
            raise fields.error(
                f"expected a positive angular_resolution and maximum_range, got {resolution} and {max_range}"
            )
        ranges = fields.numbers(count, "reading")
        fields.integer("num_remissions")
        fields.numbers(remission_count, "remission")
        laser_pose = fields.pose("laser_pose_x laser_pose_y laser_pose_theta")
        robot_pose = fields.pose("robot_pose_x robot_pose_y robot_pose_theta")
        fields.numbers(5, "tv rv forward_safety_dist side_safety_dist turn_axis")
        return self._laser(fields, ranges, start_angle, resolution, max_range, laser_pose, robot_pose)

    @staticmethod
    def _laser(fields, ranges, angle_min, angle_increment, max_range, laser_pose, robot_pose) -> LaserMessage:
        negative = np.flatnonzero(ranges < 0.0)
        if negative.size:
            first = int(negative[0])
            raise fields.error(f"reading {first}: expected a range of at least 0 m, got {ranges[first]}")
        stamp = fields.stamp()
        return LaserMessage(
            fields.line,
            fields.message,
            ranges,
            float(angle_min),
            float(angle_increment),
            None if max_range is None else float(max_range),
            laser_pose,
            robot_pose,
            stamp,
        )
