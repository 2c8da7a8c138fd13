"""Strict reading of TOML tables: every key is known, every value has the expected type, errors name both.

Scenario and sweep files are read through :class:`TableReader`, which takes keys out of a table one by one with
their expected kind and raises :class:`ScenarioError` naming the file, the dotted key and what was expected (a
:class:`ScenarioWarning` names them for what reads but is probably a mistake);
:meth:`TableReader.finish` rejects the keys nobody asked for. :func:`dataclass_from_table` does the same for the
sections that set the fields of a frozen dataclass (the car, lidar and VESC settings).

As it reads, a reader builds :attr:`TableReader.resolved`: the same table with every default filled in, in the
file's own units, so that writing it out gives a file that reads back to the same settings.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

REQUIRED = object()
"""Marker for a key without a default."""


class ScenarioError(ValueError):
    """A scenario or sweep file that cannot be used; the message names the file, the key and what was expected."""


class ScenarioWarning(UserWarning):
    """A scenario that loads but probably does not do what its author meant; the message names the file and the key."""


def read_text(path, kind):
    """The text of a UTF-8 file, a byte order mark at its start dropped.

    Parameters
    ----------
    path : str or Path
    kind : str
        What the file should hold ("TOML", "YAML"), for the messages.

    Raises
    ------
    ScenarioError
        For a missing, unreadable or non-UTF-8 file, or a folder, naming the file (and the first bad byte).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: expected a {kind} file, but it is a folder") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot be read ({exc.strerror})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        body = exc.object  # the bytes after the byte order mark, which exc.start counts in
        line = body.count(b"\n", 0, exc.start) + 1
        column = exc.start - body.rfind(b"\n", 0, exc.start)
        raise ScenarioError(
            f"{path}: not valid {kind}: not UTF-8 text "
            f"(byte 0x{body[exc.start]:02x} at line {line}, column {column}: {exc.reason})"
        ) from None


def read_toml(path):
    """Parse a TOML file (:func:`read_text`) into a dict, or raise ScenarioError naming the file and the problem."""
    text = read_text(path, "TOML")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def flatten(table, prefix=""):
    """Nested dicts as one dict of dotted keys to leaves: ``{"a": {"b": 1}}`` -> ``{"a.b": 1}``."""
    flat = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, f"{dotted}."))
        else:
            flat[dotted] = value
    return flat


def is_number(value):
    """A finite int or float that is not a bool (an int beyond the range of a float is not finite)."""
    if not isinstance(value, numbers.Real) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


class TableReader:
    """Take typed values out of one TOML table.

    Parameters
    ----------
    table : dict
    source : str
        The file, for error messages.
    prefix : str
        Dotted path of this table inside the file ("" for the top level).
    """

    def __init__(self, table, source, prefix=""):
        if not isinstance(table, dict):
            raise ScenarioError(f"{source}: {prefix or 'the file'}: expected a table, got {table!r}")
        self.table = table
        self.source = source
        self.prefix = prefix
        self.resolved = {}
        self._taken = set()

    def key_path(self, key):
        return f"{self.prefix}.{key}" if self.prefix else key

    def fail(self, key, expected, value):
        raise ScenarioError(f"{self.source}: {self.key_path(key)}: expected {expected}, got {value!r}")

    def _raw(self, key, default):
        self._taken.add(key)
        if key in self.table:
            return self.table[key], True
        if default is REQUIRED:
            raise ScenarioError(f"{self.source}: {self.key_path(key)}: required key is missing")
        return default, False

    def _keep(self, key, value, file_value=None):
        """Record ``key`` in :attr:`resolved` (as ``file_value`` when its file form differs) and return ``value``."""
        if value is not None:
            self.resolved[key] = value if file_value is None else file_value
        return value

    def number(self, key, default=REQUIRED, minimum=None, positive=False):
        """A finite number, as float; ``minimum`` inclusive, or strictly positive."""
        value, given = self._raw(key, default)
        if given:
            if not is_number(value):
                self.fail(key, "a number", value)
            if positive and not value > 0:
                self.fail(key, "a positive number", value)
            if minimum is not None and value < minimum:
                self.fail(key, f"a number >= {minimum}", value)
            value = float(value)
        return self._keep(key, value)

    def integer(self, key, default=REQUIRED, minimum=None):
        value, given = self._raw(key, default)
        if given:
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, "an integer", value)
            if minimum is not None and value < minimum:
                self.fail(key, f"an integer >= {minimum}", value)
        return self._keep(key, value)

    def boolean(self, key, default=REQUIRED):
        value, given = self._raw(key, default)
        if given and not isinstance(value, bool):
            self.fail(key, "true or false", value)
        return self._keep(key, value)

    def string(self, key, default=REQUIRED, choices=None):
        value, given = self._raw(key, default)
        if given:
            if not isinstance(value, str):
                self.fail(key, "a string", value)
            if choices is not None and value not in choices:
                self.fail(key, f"one of {list(choices)}", value)
        return self._keep(key, value)

    def numbers(self, key, length, default=REQUIRED):
        """A list of ``length`` numbers, as a tuple of floats."""
        value, given = self._raw(key, default)
        if given:
            if not (isinstance(value, list) and len(value) == length and all(map(is_number, value))):
                self.fail(key, f"a list of {length} numbers", value)
            value = tuple(float(v) for v in value)
        return self._keep(key, value, None if value is None else list(value))

    def integers(self, key, default=REQUIRED, minimum=None):
        """A non-empty list of integers (each at least ``minimum``), as a list."""
        value, given = self._raw(key, default)
        if given:
            ok = isinstance(value, list) and value
            ok = ok and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            ok = ok and (minimum is None or min(value) >= minimum)
            if not ok:
                bound = "" if minimum is None else f" >= {minimum}"
                self.fail(key, f"a non-empty list of integers{bound}", value)
        return self._keep(key, value)

    def points(self, key, default=REQUIRED):
        """A list of at least two ``[x, y]`` pairs, as a tuple of ``(x, y)`` tuples, metres."""
        value, given = self._raw(key, default)
        if given:
            ok = isinstance(value, list) and len(value) >= 2
            ok = ok and all(isinstance(p, list) and len(p) == 2 and all(map(is_number, p)) for p in value)
            if not ok:
                self.fail(key, "a list of at least two [x, y] points in metres", value)
            value = tuple((float(x), float(y)) for x, y in value)
        return self._keep(key, value, None if value is None else [list(p) for p in value])

    def pose(self, key, default=REQUIRED):
        """A table ``{x, y, theta_deg}`` (metres, degrees), as ``(x, y, theta)`` with theta in radians."""
        if key not in self.table and default is not REQUIRED:
            self._taken.add(key)
            if default is not None:
                self.resolved[key] = {"x": default[0], "y": default[1], "theta_deg": math.degrees(default[2])}
            return default
        reader = self.section(key)
        pose = (reader.number("x"), reader.number("y"), math.radians(reader.number("theta_deg", 0.0)))
        reader.finish()
        return pose

    def section(self, key):
        """A sub-table as a reader of its own; an absent section reads as an empty table."""
        value, given = self._raw(key, {})
        if given and not isinstance(value, dict):
            self.fail(key, "a table", value)
        reader = TableReader(value, self.source, self.key_path(key))
        self.resolved[key] = reader.resolved
        return reader

    def tables(self, key):
        """An array of tables (``[[key]]``), as readers; absent reads as none."""
        value, given = self._raw(key, [])
        if given and not (isinstance(value, list) and all(isinstance(v, dict) for v in value)):
            self.fail(key, "an array of tables ([[...]])", value)
        readers = [TableReader(v, self.source, f"{self.key_path(key)}[{i}]") for i, v in enumerate(value)]
        self.resolved[key] = [r.resolved for r in readers]
        return readers

    def finish(self):
        """Raise ScenarioError for any key that was never asked for."""
        unknown = sorted(set(self.table) - self._taken)
        if unknown:
            where = self.prefix or "the top level"
            known = sorted(self._taken)
            raise ScenarioError(f"{self.source}: unknown key(s) {unknown} in {where}; known keys are {known}")


def values_from_table(defaults, reader):
    """The values of a section whose keys are settings with these defaults, each checked by its default's type.

    Parameters
    ----------
    defaults : dict of str to value
        Every allowed key and its default, whose type (bool, int, float, str or tuple of numbers) the file's value
        must have; a key with another kind of default cannot be set from a file.
    reader : TableReader
        The section; all its keys are consumed (an unknown one is an error).

    Returns
    -------
    dict of str to value
    """
    values = {}
    for key, default in defaults.items():
        if isinstance(default, bool):
            values[key] = reader.boolean(key, default)
        elif isinstance(default, int):
            values[key] = reader.integer(key, default)
        elif isinstance(default, float):
            values[key] = reader.number(key, default)
        elif isinstance(default, str):
            values[key] = reader.string(key, default)
        elif isinstance(default, tuple):
            values[key] = reader.numbers(key, len(default), default)
        elif key in reader.table:
            reader.fail(key, "no value (this field cannot be set from a file)", reader.table[key])
    reader.finish()
    return values


def dataclass_from_table(base, reader):
    """``dataclasses.replace(base, **table)`` with every key checked against the dataclass's fields and types.

    Parameters
    ----------
    base : dataclass instance
        Supplies the defaults and the field types (by the type of each default).
    reader : TableReader
        The section; all its keys are consumed.
    """
    defaults = {f.name: getattr(base, f.name) for f in dataclasses.fields(base) if f.init}
    values = values_from_table(defaults, reader)
    try:
        return dataclasses.replace(base, **values)
    except ValueError as exc:
        raise ScenarioError(f"{reader.source}: {reader.prefix}: {exc}") from None
