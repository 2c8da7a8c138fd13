"""Issue #13, C5: a map image too large to load is refused before it is decoded, naming the file, its size, the limit
and how to raise it; PIL's own decompression bomb guard ends in the same error, never in a PIL traceback."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from PIL import Image

from localization.map import MAX_MAP_PIXELS, MAX_MAP_PIXELS_VARIABLE, MapFileError, OccupancyGrid, load_map
from localization.map_search import MapNotFoundError, find_map


def write_map(folder, width, height):
    """A free ``width`` x ``height`` map (PNG and YAML) in ``folder``; returns the YAML path."""
    Image.fromarray(np.full((height, width), 254, dtype=np.uint8)).save(folder / "big.png")
    path = folder / "big.yaml"
    fields = {"image": "big.png", "resolution": 0.05, "origin": [0.0, 0.0, 0.0]}
    path.write_text(yaml.safe_dump({**fields, "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}))
    return path


def test_an_image_over_the_limit_is_refused_naming_file_size_limit_and_how_to_raise_it(tmp_path):
    path = write_map(tmp_path, 120, 50)
    with pytest.raises(MapFileError) as error:
        OccupancyGrid.from_yaml(path, max_pixels=5999)
    assert error.value.path == path and error.value.field == "image"
    message = str(error.value)
    assert message.startswith(f"{path}: image: big.png: expected an image of at most 5999 pixels")
    assert "got 120 x 50 pixels" in message
    assert f"raise the limit with max_pixels= or the environment variable {MAX_MAP_PIXELS_VARIABLE}" in message
    assert OccupancyGrid.from_yaml(path, max_pixels=6000).occupied.shape == (50, 120)


def test_the_environment_variable_sets_the_limit_and_a_bad_one_is_named(tmp_path, monkeypatch):
    path = write_map(tmp_path, 120, 50)
    monkeypatch.setenv(MAX_MAP_PIXELS_VARIABLE, "5999")
    with pytest.raises(MapFileError, match="at most 5999 pixels"):
        OccupancyGrid.from_yaml(path)
    with pytest.raises(MapFileError, match="at most 5999 pixels"):
        load_map(path)
    assert load_map(path, max_pixels=6000).width == 120  # the keyword wins over the environment
    monkeypatch.setenv(MAX_MAP_PIXELS_VARIABLE, "lots")
    with pytest.raises(MapFileError, match=rf"expected {MAX_MAP_PIXELS_VARIABLE} to be a positive whole number of "):
        OccupancyGrid.from_yaml(path)
    with pytest.raises(MapFileError, match="expected max_pixels to be a positive whole number of pixels, got 0"):
        OccupancyGrid.from_yaml(path, max_pixels=0)


def test_pils_decompression_bomb_error_becomes_a_map_file_error(tmp_path, monkeypatch):
    path = write_map(tmp_path, 120, 50)
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # 6000 pixels: over twice PIL's limit, which refuses it
    with pytest.raises(MapFileError) as error:
        OccupancyGrid.from_yaml(path)
    message = str(error.value)
    assert message.startswith(f"{path}: image: big.png: expected an image of at most {MAX_MAP_PIXELS} pixels")
    assert "Image size (6000 pixels) exceeds limit of 2000 pixels" in message
    assert "PIL.Image.MAX_IMAGE_PIXELS must be raised too" in message


def test_pils_decompression_bomb_warning_gives_way_to_the_loaders_own_limit(tmp_path, monkeypatch):
    # 6000 pixels: over PIL's limit, under twice it, so PIL only warns; under the loader's limit, so it loads (the
    # tests turn warnings into errors, so a warning that got through would fail this).
    path = write_map(tmp_path, 120, 50)
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 4000)
    assert OccupancyGrid.from_yaml(path).free.all()


@pytest.mark.parametrize("name", ["basement_loop", "stata_basement", "building_31"])
def test_the_default_limit_loads_every_known_map_ten_times_over(name):
    try:
        path = find_map(name)
    except MapNotFoundError:
        pytest.skip(f"{name} is not on the map search path")
    with Image.open(path.parent / yaml.safe_load(path.read_text())["image"]) as image:
        pixels = image.width * image.height
    assert 10 * pixels <= MAX_MAP_PIXELS
    grid = load_map(name)
    assert grid.width * grid.height == pixels
