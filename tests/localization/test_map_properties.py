"""Property tests of the map loader: whatever the YAML and the image, a map loads or raises MapFileError naming the
YAML file and the field at fault, never another exception.

Each example writes a map_server YAML (every field valid, or some of them dropped, mistyped or out of range, or the
whole text garbled) and an image (a random one of any PIL mode, saved as PNG, PGM/PPM or TIFF, or truncated, or
garbage bytes, or absent), and may pass a ``max_pixels`` below the image's size. The fields the example spoilt are
known; an error must name one of them.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import numpy as np
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from localization.map import MapFileError, OccupancyGrid
from localization.yaml_file import load_yaml

EXAMPLES = 800

LOADABLE_MODES = ("1", "L", "LA", "RGB", "RGBA", "P")
# (mode, file suffix) pairs PIL writes; I (a 16-bit PGM), I;16 and F are images the loader refuses (not 8-bit).
IMAGE_KINDS = [(mode, ".png") for mode in (*LOADABLE_MODES, "I;16")]
IMAGE_KINDS += [("1", ".pbm"), ("L", ".pgm"), ("I", ".pgm"), ("RGB", ".ppm"), ("F", ".tiff")]

VALID = {
    "resolution": st.floats(0.001, 10.0),
    "origin": st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3),
    "negate": st.sampled_from([0, 1]),
    "occupied_thresh": st.floats(0.6, 1.0),
    "free_thresh": st.floats(0.0, 0.5),
    "mode": st.sampled_from(["trinary", "scale", "raw"]),
}
JUNK = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.just(10**400),  # YAML reads it as an int beyond the range of a float
    st.floats(),
    st.text(max_size=8),
    st.lists(st.one_of(st.integers(), st.floats(), st.text(max_size=3)), max_size=4),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@st.composite
def images(draw):
    """``(bytes of the file or None, suffix, (width, height), state)``: a random image, whole or damaged.

    ``state`` is ``"whole"`` (an image the loader takes), ``"damaged"`` (truncated or replaced by random bytes: it
    may still read) or ``"unusable"`` (absent, or not an 8-bit image).
    """
    mode, suffix = draw(st.sampled_from(IMAGE_KINDS))
    width, height = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if mode == "F":
        image = Image.fromarray(rng.uniform(0.0, 255.0, (height, width)).astype(np.float32), mode="F")
    elif mode in ("I", "I;16"):
        image = Image.fromarray(rng.integers(0, 65535, (height, width)).astype(np.uint16)).convert(mode)
    else:
        image = Image.fromarray(rng.integers(0, 256, (height, width, 4)).astype(np.uint8), mode="RGBA").convert(mode)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"image{suffix}"
        image.save(path)
        data = path.read_bytes()
    damage = draw(st.sampled_from(["none", "none", "none", "truncate", "garbage", "absent"]))
    state = "whole" if mode in LOADABLE_MODES else "unusable"
    if damage == "truncate":
        data, state = data[: draw(st.integers(0, len(data) - 1))], "damaged" if state == "whole" else state
    elif damage == "garbage":
        data, state = draw(st.binary(max_size=64)), "damaged"
    elif damage == "absent":
        data, state = None, "unusable"
    return data, suffix, (width, height), state


@st.composite
def map_yamls(draw):
    """``(YAML text, spoilt field names)`` for an image called ``image.<suffix>``."""
    fields = {key: draw(strategy) for key, strategy in VALID.items()}
    if fields["free_thresh"] >= fields["occupied_thresh"]:
        fields["free_thresh"] = fields["occupied_thresh"] / 2
    fields["image"] = "IMAGE"
    spoilt = set()
    for key in draw(st.lists(st.sampled_from([*VALID, "image"]), max_size=3, unique=True)):
        spoilt.add(key)
        if draw(st.booleans()):
            del fields[key]
        else:
            fields[key] = draw(JUNK)
    if {"occupied_thresh", "free_thresh"} & spoilt:
        spoilt |= {"occupied_thresh", "free_thresh"}  # the order of the two is checked naming free_thresh
    fields.update(draw(st.dictionaries(st.sampled_from(["extra", "comment"]), JUNK, max_size=1)))  # ignored
    text = yaml.safe_dump(fields)
    if draw(st.integers(0, 9)) == 0:
        start = draw(st.integers(0, len(text)))
        text = text[:start] + draw(st.text(max_size=10)) + text[start + draw(st.integers(0, 10)) :]
        spoilt |= {"file", *VALID, "image"}
    return text, spoilt


@settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(images(), map_yamls(), st.one_of(st.none(), st.integers(1, 200)))
def test_a_map_loads_or_raises_map_file_error_naming_the_file_and_the_field(image, described, max_pixels):
    data, suffix, (width, height), state = image
    text, spoilt = described
    if max_pixels is not None and max_pixels < width * height and state == "whole":
        state = "unusable"
    if state != "whole":
        spoilt = spoilt | {"image"}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "map.yaml"
        path.write_text(text.replace("IMAGE", f"image{suffix}"), encoding="utf-8")
        if data is not None:
            (Path(folder) / f"image{suffix}").write_bytes(data)
        try:
            grid = OccupancyGrid.from_yaml(path, max_pixels=max_pixels)
        except MapFileError as error:
            assert str(error).startswith(f"{path}: {error.field}: ") and error.path == path
            assert set(error.field.split(", ")) <= spoilt, (str(error), spoilt)  # a missing-keys error names each
            return
    assert state != "unusable"
    if state == "whole":
        assert grid.occupied.shape == (height, width)
    assert not (grid.occupied & ~grid.known).any()


# YAML 1.2's core schema (yaml.org/spec/1.2.2, 10.3.2), the reading of ROS's parsers: an int, else a float.
YAML_1_2_INT = re.compile(r"[-+]?[0-9]+")
YAML_1_2_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?")


def _loaded(text, load):
    """What ``text`` loads to with ``load``, as a comparable repr, or the type of the error it raises."""
    try:
        return repr(load(text))
    except yaml.YAMLError as error:
        return type(error)


@settings(max_examples=EXAMPLES, deadline=None, database=None)
@given(st.text(alphabet="0123456789eE+-._xainfINF", max_size=8))
def test_load_yaml_differs_from_yaml_1_1_only_in_yaml_1_2_floats(text):
    """A scalar that YAML 1.2 reads as a float is that float; any other reads as PyYAML's safe_load reads it."""
    if YAML_1_2_FLOAT.fullmatch(text) and not YAML_1_2_INT.fullmatch(text):
        value = load_yaml(text)
        assert type(value) is float and value == float(text)
    else:
        assert _loaded(text, load_yaml) == _loaded(text, yaml.safe_load)
