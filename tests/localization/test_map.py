"""Tests for localization.map: the map_server loader, pixel rules, placement in the world and the distance field.

Expected values are worked out by hand in the comments. Grid cells are written ``(col, row)`` as the API takes
them; arrays are indexed ``[row, col]`` with row 0 the origin row (the image's bottom row).
"""

import math
import pickle

import numpy as np
import pytest
import yaml
from PIL import Image

from localization.map import MapFileError, OccupancyGrid
from localization.map_search import MapNotFoundError, find_map
from localization.yaml_file import load_yaml

OCC, FREE, UNK = 0, 254, 205  # gray values: black is occupied, near-white is free, 205 is just unknown
O, F, U = 100, 0, -1  # the ROS occupancy values that occupancy_values() returns

# An asymmetric 5 x 3 image, top row first as it is stored in the file. The black pixels form an L in the top-left
# corner and the one unknown pixel sits in the bottom row, so a vertical flip, a horizontal flip or a transpose
# each changes the loaded grid.
IMAGE = np.array(
    [
        [OCC, OCC, FREE, FREE, FREE],  # top row: the map's far edge, grid row 2
        [OCC, FREE, FREE, FREE, FREE],  # grid row 1
        [FREE, FREE, FREE, UNK, FREE],  # bottom row: the origin row, grid row 0
    ],
    dtype=np.uint8,
)
# The same map in grid order, row 0 first.
IMAGE_VALUES = np.array(
    [
        [F, F, F, U, F],  # row 0
        [O, F, F, F, F],  # row 1
        [O, O, F, F, F],  # row 2
    ],
    dtype=np.int8,
)

DROP = object()  # a YAML field value meaning "leave this key out"
DEFAULT_FIELDS = {
    "resolution": 0.25,
    "origin": [-1.0, 2.0, 0.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def write_map(tmp_path, pixels=IMAGE, image_name="map.png", yaml_name="map.yaml", **yaml_fields):
    """Write ``pixels`` (uint8, top row first; gray, gray + alpha, RGB or RGBA) and a map YAML naming it.

    The YAML holds :data:`DEFAULT_FIELDS` updated with ``yaml_fields``; a field set to :data:`DROP` is left out.
    With ``pixels=None`` no image is written. Returns the YAML path.
    """
    if pixels is not None:
        Image.fromarray(np.asarray(pixels, dtype=np.uint8)).save(tmp_path / image_name)
    fields = {"image": image_name, **DEFAULT_FIELDS, **yaml_fields}
    path = tmp_path / yaml_name
    path.write_text(yaml.safe_dump({key: value for key, value in fields.items() if value is not DROP}))
    return path


def load(tmp_path, pixels=IMAGE, unknown_is_occupied=True, **yaml_fields):
    """Write a map with :func:`write_map` and load it."""
    return OccupancyGrid.from_yaml(write_map(tmp_path, pixels, **yaml_fields), unknown_is_occupied)


def one_row_values(tmp_path, pixels, **yaml_fields):
    """Load a one-row image and return its occupancy values (100 / 0 / -1) left to right."""
    return load(tmp_path, np.asarray(pixels, dtype=np.uint8)[np.newaxis], **yaml_fields).occupancy_values()[0]


# --- orientation of a loaded image ------------------------------------------------------------------------------


def test_image_top_row_becomes_last_grid_row(tmp_path):
    """The loader flips the image once: image row 0 (top) is grid row height - 1, the bottom row is grid row 0."""
    grid = load(tmp_path)
    assert (grid.width, grid.height) == (5, 3)
    np.testing.assert_array_equal(grid.occupancy_values(), IMAGE_VALUES)
    np.testing.assert_array_equal(grid.occupied[-1], [True, True, False, False, False])
    np.testing.assert_array_equal(grid.occupied[0], [False] * 5)
    np.testing.assert_array_equal(grid.known[0], [True, True, True, False, True])


def test_loaded_cells_are_occupied_free_or_unknown(tmp_path):
    """Single cells, indexed [row, col]: the L of black pixels, a free cell and the unknown bottom-row pixel."""
    grid = load(tmp_path)
    assert grid.occupied[2, 0] and grid.occupied[2, 1] and grid.occupied[1, 0]
    assert not grid.occupied[0, 0] and grid.known[0, 0]  # image bottom-left: free
    assert not grid.occupied[2, 4] and grid.known[2, 4]  # image top-right: free
    assert not grid.known[0, 3] and not grid.occupied[0, 3]  # image bottom row, col 3: unknown
    assert grid.resolution == 0.25
    np.testing.assert_array_equal(grid.origin, [-1.0, 2.0, 0.0])


def test_cell_centre_to_world_single_point(tmp_path):
    """Cell (col 1, row 2), the top-row black pixel, has its centre at (-1 + 1.5 * 0.25, 2 + 2.5 * 0.25)."""
    grid = load(tmp_path)
    centre = grid.cell_to_world([1, 2])
    assert centre.shape == (2,)
    np.testing.assert_allclose(centre, [-0.625, 2.625], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(grid.world_to_cell([-0.625, 2.625]), [1, 2])
    assert grid.world_to_cell([-0.625, 2.625]).shape == (2,)
    assert not grid.is_free([-0.625, 2.625])


def test_cell_centres_to_world_array(tmp_path):
    """(N, 2) cells: (0, 0) -> (-0.875, 2.125), (4, 2) -> (0.125, 2.625), (3, 0) -> (-0.125, 2.125)."""
    grid = load(tmp_path)
    cells = np.array([[0, 0], [4, 2], [3, 0]])
    expected = np.array([[-0.875, 2.125], [0.125, 2.625], [-0.125, 2.125]])
    centres = grid.cell_to_world(cells)
    assert centres.shape == (3, 2)
    np.testing.assert_allclose(centres, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(grid.world_to_cell(expected), cells)


def test_world_to_grid_corners(tmp_path):
    """The origin is grid (0, 0), the far corner (-1 + 5 * 0.25, 2 + 3 * 0.25) is grid (5, 3)."""
    grid = load(tmp_path)
    np.testing.assert_allclose(grid.world_to_grid([-1.0, 2.0]), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(grid.world_to_grid([[0.25, 2.75], [-0.5, 2.5]]), [[5.0, 3.0], [2.0, 2.0]], atol=1e-12)
    # Just inside the far corner is the last cell; just outside the origin is column -1.
    np.testing.assert_array_equal(grid.world_to_cell([[0.24, 2.74], [-1.01, 2.1]]), [[4, 2], [-1, 0]])


def test_world_grid_round_trip(tmp_path):
    """world_to_grid and grid_to_world invert each other, for points inside and outside the map."""
    grid = load(tmp_path)
    points = np.random.default_rng(3).uniform(-5.0, 5.0, size=(50, 2))
    np.testing.assert_allclose(grid.grid_to_world(grid.world_to_grid(points)), points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(grid.world_to_grid(grid.grid_to_world(points)), points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(grid.grid_to_world(grid.world_to_grid(points[0])), points[0], rtol=0, atol=1e-12)


def test_is_free_at_world_points(tmp_path):
    """is_free looks up the cell under each world point; unknown counts as blocked by default, outside is False."""
    points = np.array(
        [
            [-0.875, 2.125],  # cell (0, 0): free
            [-0.875, 2.375],  # cell (0, 1): occupied
            [-0.125, 2.125],  # cell (3, 0): unknown
            [-1.100, 2.125],  # left of the map
            [0.125, 2.800],  # above the map
        ]
    )
    grid = load(tmp_path)
    free = grid.is_free(points)
    assert free.shape == (5,)
    np.testing.assert_array_equal(free, [True, False, False, False, False])
    assert grid.is_free(points[0]).shape == ()
    np.testing.assert_array_equal(
        load(tmp_path, unknown_is_occupied=False).is_free(points), [True, False, True, False, False]
    )


def test_free_cell_centres_row_major():
    """free_cell_centres lists the centres of free cells row by row, starting at row 0."""
    occupied = [[False, False, True], [False, False, False]]
    known = [[True, True, True], [True, False, True]]
    grid = OccupancyGrid(occupied, known, 1.0, [10.0, 20.0, 0.0])
    # Free: (col 0, row 0), (1, 0), (0, 1), (2, 1); (2, 0) is occupied and (1, 1) unknown.
    expected = [[10.5, 20.5], [11.5, 20.5], [10.5, 21.5], [12.5, 21.5]]
    np.testing.assert_allclose(grid.free_cell_centres(), expected, atol=1e-12)


# --- a yaw-rotated origin ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("yaw", "expected"),
    [
        # Cell (col 1, row 2) has its centre at (0.75, 1.25) m in the grid frame (resolution 0.5); rotate that by yaw
        # and add the origin (1, 2).
        pytest.param(math.pi / 2, [1.0 - 1.25, 2.0 + 0.75], id="yaw=pi/2"),
        pytest.param(math.pi, [1.0 - 0.75, 2.0 - 1.25], id="yaw=pi"),
        pytest.param(-math.pi / 2, [1.0 + 1.25, 2.0 - 0.75], id="yaw=-pi/2"),
        # cos 3.14 = -0.9999987317, sin 3.14 = 0.0015926529:
        # x = 1 + 0.75 cos - 1.25 sin, y = 2 + 0.75 sin + 1.25 cos.
        pytest.param(3.14, [0.24801013505873687, 0.751196075027941], id="yaw=3.14"),
    ],
)
def test_rotated_origin_cell_centre(tmp_path, yaw, expected):
    """The origin's yaw from the YAML rotates the grid about the origin corner."""
    grid = load(tmp_path, resolution=0.5, origin=[1.0, 2.0, yaw])
    assert grid.origin[2] == yaw
    np.testing.assert_allclose(grid.cell_to_world([1, 2]), expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(grid.world_to_cell(expected), [1, 2])
    assert not grid.is_free(expected)  # cell (1, 2) is one of the black pixels


@pytest.mark.parametrize("yaw", [math.pi / 2, 3.14, -2.0])
def test_rotated_origin_round_trip(yaw):
    """With a rotated origin, world <-> grid and cell -> world -> cell still invert each other."""
    grid = OccupancyGrid(np.zeros((4, 6), bool), np.ones((4, 6), bool), 0.0504, [25.9, 48.5, yaw])
    points = np.random.default_rng(5).uniform(-30.0, 30.0, size=(40, 2))
    np.testing.assert_allclose(grid.grid_to_world(grid.world_to_grid(points)), points, rtol=0, atol=1e-9)
    np.testing.assert_allclose(grid.world_to_grid(grid.grid_to_world(points)), points, rtol=0, atol=1e-9)
    cells = np.array([[0, 0], [5, 3], [2, 1]])
    np.testing.assert_array_equal(grid.world_to_cell(grid.cell_to_world(cells)), cells)


def test_stata_like_origin_cell_centre():
    """Origin (25.9, 48.5, 3.14) at 0.0504 m per cell: cell (0, 0)'s centre is 0.0252 m along both grid axes.

    x = 25.9 + 0.0252 (cos 3.14 - sin 3.14), y = 48.5 + 0.0252 (sin 3.14 + cos 3.14).
    """
    grid = OccupancyGrid(np.zeros((2, 2), bool), np.ones((2, 2), bool), 0.0504, [25.9, 48.5, 3.14])
    np.testing.assert_allclose(grid.cell_to_world([0, 0]), [25.87475989710697, 48.474840166813955], atol=1e-12)


def test_is_free_with_rotated_origin(tmp_path):
    """With yaw pi/2 the grid's +x is world +y and its +y is world -x, which decides which points are on the map."""
    rotated = load(tmp_path, resolution=0.5, origin=[1.0, 2.0, math.pi / 2])
    # Cell (2, 2) centre: grid (1.25, 1.25) m -> rotated (-1.25, 1.25) -> world (-0.25, 3.25): free.
    # Cell (1, 2) centre: world (-0.25, 2.75): black. World (1.5, 2.5) is grid (1, -1): below row 0, off the map.
    points = [[-0.25, 3.25], [-0.25, 2.75], [1.5, 2.5]]
    np.testing.assert_array_equal(rotated.is_free(points), [True, False, False])
    # Without the yaw, world (1.5, 2.5) would be grid (1, 1): a free cell.
    assert load(tmp_path, resolution=0.5, origin=[1.0, 2.0, 0.0]).is_free([1.5, 2.5])


# --- pixel rules ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("negate", "grays", "expected"),
    [
        # occupancy = (255 - v) / 255: occupied above 0.65 (v <= 89), free below 0.196 (v >= 206).
        pytest.param(0, [0, 89, 90, 150, 205, 206, 255], [O, O, U, U, U, F, F], id="negate=0"),
        # occupancy = v / 255: occupied above 0.65 (v >= 166), free below 0.196 (v <= 49).
        pytest.param(1, [255, 166, 165, 100, 50, 49, 0], [O, O, U, U, U, F, F], id="negate=1"),
    ],
)
def test_trinary_thresholds(tmp_path, negate, grays, expected):
    """Gray values just either side of occupied_thresh 0.65 and free_thresh 0.196, plain and negated."""
    np.testing.assert_array_equal(one_row_values(tmp_path, grays, negate=negate), expected)


def test_trinary_thresholds_are_strict(tmp_path):
    """A pixel exactly at a threshold is unknown: with negate 1, 51 / 255 = 0.2 and 204 / 255 = 0.8 exactly."""
    values = one_row_values(tmp_path, [50, 51, 204, 205], negate=1, free_thresh=0.2, occupied_thresh=0.8)
    np.testing.assert_array_equal(values, [F, U, U, O])


def test_rgb_reads_mean_of_channels(tmp_path):
    """An RGB pixel's gray value is the mean of R, G and B (not Pillow's luminance, which would give U, F, U)."""
    pixels = [[0, 255, 0], [255, 255, 0], [255, 110, 255]]  # means 85, 170, 206.7
    np.testing.assert_array_equal(one_row_values(tmp_path, pixels), [O, U, F])


def test_trinary_averages_every_channel_alpha_included_as_map_server_does(tmp_path):
    """map_server's trinary mode averages all channels, alpha too: opaque gray 204 reads as 216.75, which is free."""
    rgba = [[0, 0, 0, 255], [254, 254, 254, 255], [204, 204, 204, 255], [0, 0, 0, 0], [150, 150, 150, 0]]
    # means 63.75, 254.25, 216.75, 0, 112.5 -> occupancy 0.75, 0.003, 0.15, 1.0, 0.56
    np.testing.assert_array_equal(one_row_values(tmp_path, rgba), [O, F, F, O, U])
    gray_alpha = [[0, 255], [254, 255], [150, 255], [254, 0]]  # means 127.5, 254.5, 202.5, 127
    np.testing.assert_array_equal(one_row_values(tmp_path, gray_alpha), [U, F, U, U])


@pytest.mark.parametrize("layout", ["LA", "RGBA"])
def test_scale_mode_transparent_pixel_is_unknown(tmp_path, layout):
    """In scale mode a pixel with alpha < 255 is unknown; opaque pixels follow the thresholds on their colour."""
    gray = np.array([0, 0, 0, 254, 254, 150], dtype=np.uint8)
    alpha = np.array([255, 254, 0, 255, 0, 255], dtype=np.uint8)
    channels = [gray, alpha] if layout == "LA" else [gray, gray, gray, alpha]
    values = one_row_values(tmp_path, np.stack(channels, axis=-1), mode="scale")
    np.testing.assert_array_equal(values, [O, U, U, F, U, U])


def test_raw_mode_pixels_are_percentages(tmp_path):
    """In raw mode the pixel value is the occupancy in percent: occupied above 65, free below 19.6, > 100 unknown."""
    grays = [0, 19, 20, 65, 66, 100, 101, 255]
    np.testing.assert_array_equal(one_row_values(tmp_path, grays, mode="raw"), [F, F, U, U, O, O, U, U])


def test_raw_mode_rgb_reads_mean_of_channels(tmp_path):
    """A raw RGB pixel's percentage is the mean of its channels: 70 -> occupied, 20 -> unknown, 10 -> free."""
    pixels = [[60, 70, 80], [10, 20, 30], [0, 10, 20]]
    np.testing.assert_array_equal(one_row_values(tmp_path, pixels, mode="raw"), [O, U, F])


def test_pgm_image_loads_like_png(tmp_path):
    """A binary PGM (P5) image gives the same grid as the PNG, flipped the same way."""
    yaml_path = write_map(tmp_path, image_name="map.pgm")
    assert (tmp_path / "map.pgm").read_bytes()[:2] == b"P5"
    grid = OccupancyGrid.from_yaml(yaml_path)
    np.testing.assert_array_equal(grid.occupancy_values(), IMAGE_VALUES)


def test_unknown_is_occupied_controls_blocked_and_free(tmp_path):
    """Unknown cells are blocked by default; with unknown_is_occupied=False only occupied cells are blocked."""
    occupied = IMAGE_VALUES == O
    unknown = IMAGE_VALUES == U
    default = load(tmp_path)
    assert default.unknown_is_occupied
    np.testing.assert_array_equal(default.blocked, occupied | unknown)
    np.testing.assert_array_equal(default.free, ~(occupied | unknown))
    assert default.blocked[0, 3] and not default.free[0, 3]

    permissive = load(tmp_path, unknown_is_occupied=False)
    np.testing.assert_array_equal(permissive.blocked, occupied)
    np.testing.assert_array_equal(permissive.free, ~occupied)
    assert permissive.free[0, 3] and not permissive.known[0, 3]


# --- distance field ---------------------------------------------------------------------------------------------


def distance_grid(unknown_is_occupied=True):
    """9 rows x 11 columns at 0.5 m: occupied cell (col 3, row 4), unknown cell (col 8, row 4), the rest free."""
    occupied = np.zeros((9, 11), dtype=bool)
    occupied[4, 3] = True
    known = np.ones((9, 11), dtype=bool)
    known[4, 8] = False
    return OccupancyGrid(occupied, known, 0.5, [0.0, 0.0, 0.0], unknown_is_occupied=unknown_is_occupied)


@pytest.mark.parametrize(
    ("row", "col", "cells"),
    [
        (4, 3, 0.0),  # the occupied cell itself
        (4, 8, 0.0),  # the unknown cell, blocked
        (4, 4, 1.0),  # next to the occupied cell
        (5, 4, math.sqrt(2)),  # diagonal to it
        (5, 5, math.sqrt(5)),  # 1 row, 2 columns from it; the edge is 4 cells away
        (3, 6, math.sqrt(5)),  # 1 row, 2 columns from the unknown cell (sqrt 10 from the occupied one)
        (0, 0, 1.0),  # corner: the row below the map counts as blocked
        (6, 1, 2.0),  # 2 cells from the left edge, sqrt 8 from the occupied cell
        (8, 10, 1.0),  # the opposite corner
    ],
)
def test_distance_field_values(row, col, cells):
    """Euclidean distance in metres from a cell centre to the nearest blocked cell centre or past the map edge."""
    field = distance_grid().distance_field
    assert field.shape == (9, 11)
    assert field[row, col] == pytest.approx(cells * 0.5, rel=1e-6)


def test_distance_field_with_unknown_as_free():
    """With unknown_is_occupied=False the unknown cell is free: 3 cells from the right edge, and no longer nearest."""
    field = distance_grid(unknown_is_occupied=False).distance_field
    assert field[4, 8] == pytest.approx(3 * 0.5, rel=1e-6)
    assert field[3, 6] == pytest.approx(math.sqrt(10) * 0.5, rel=1e-6)
    assert field[4, 3] == 0.0


def test_distance_field_zero_exactly_on_blocked_cells():
    """The field is 0 on every blocked cell and at least one cell (0.5 m) on every free cell."""
    grid = distance_grid()
    field = grid.distance_field
    assert field.dtype == np.float32
    np.testing.assert_array_equal(field == 0, grid.blocked)
    assert field[grid.free].min() == pytest.approx(0.5)


# --- ROS occupancy values ---------------------------------------------------------------------------------------


def test_occupancy_values_round_trip():
    """occupancy_values gives 100 / 0 / -1 per cell and from_occupancy_values rebuilds the same grid."""
    occupied = [[True, False, False], [False, False, True]]
    known = [[True, True, False], [True, False, True]]
    grid = OccupancyGrid(occupied, known, 0.1, [1.0, -2.0, 0.5])
    values = grid.occupancy_values()
    assert values.dtype == np.int8
    np.testing.assert_array_equal(values, [[O, F, U], [F, U, O]])

    rebuilt = OccupancyGrid.from_occupancy_values(values, 0.1, [1.0, -2.0, 0.5])
    np.testing.assert_array_equal(rebuilt.occupied, grid.occupied)
    np.testing.assert_array_equal(rebuilt.known, grid.known)
    np.testing.assert_array_equal(rebuilt.occupancy_values(), values)
    assert rebuilt.resolution == 0.1
    np.testing.assert_array_equal(rebuilt.origin, [1.0, -2.0, 0.5])


def test_from_occupancy_values_thresholds():
    """Percentages are thresholded like an image: > 65 occupied, < 19.6 free; between, -1 and > 100 unknown."""
    values = np.array([[66, 65, 19, 20, -1, 101, 0, 100]], dtype=np.int8)
    grid = OccupancyGrid.from_occupancy_values(values, 0.05, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(grid.occupancy_values(), [[O, U, F, U, U, U, F, O]])


# --- bad map files ----------------------------------------------------------------------------------------------


def assert_map_file_error(excinfo, path, field):
    """The error names the file and the field, in its message and its attributes."""
    message = str(excinfo.value)
    assert str(path) in message
    assert field in message
    assert excinfo.value.field == field


def test_missing_yaml(tmp_path):
    """A YAML path that does not exist."""
    path = tmp_path / "absent.yaml"
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(path)
    assert_map_file_error(excinfo, path, "file")
    assert "not found" in str(excinfo.value)


@pytest.mark.parametrize("text", ["- image: map.png\n- resolution: 0.05\n", "just a string\n", ""])
def test_yaml_not_a_mapping(tmp_path, text):
    """A YAML file holding a list, a scalar or nothing instead of a mapping of keys."""
    path = tmp_path / "map.yaml"
    path.write_text(text)
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(path)
    assert_map_file_error(excinfo, path, "file")


def test_yaml_syntax_error(tmp_path):
    """A file that is not YAML at all."""
    path = tmp_path / "map.yaml"
    path.write_text("image: [map.png\n")
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(path)
    assert_map_file_error(excinfo, path, "file")


def test_binary_yaml(tmp_path):
    """Passing the image instead of its YAML (a binary file) is a MapFileError naming the file."""
    path = write_map(tmp_path)
    image_path = tmp_path / "map.png"
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(image_path)
    assert_map_file_error(excinfo, path.parent / "map.png", "file")


def test_missing_image(tmp_path):
    """The YAML names an image that does not exist next to it."""
    path = write_map(tmp_path, pixels=None, image_name="absent.png")
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(path)
    assert_map_file_error(excinfo, path, "image")
    assert str(tmp_path / "absent.png") in str(excinfo.value)


def test_unreadable_image(tmp_path):
    """The YAML names a text file called .png."""
    path = write_map(tmp_path, pixels=None)
    (tmp_path / "map.png").write_text("this is not a PNG\n")
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(path)
    assert_map_file_error(excinfo, path, "image")
    assert str(tmp_path / "map.png") in str(excinfo.value)


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        *[
            pytest.param({key: DROP}, key, id=f"missing {key}")
            for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh")
        ],
        pytest.param({"resolution": 0}, "resolution", id="resolution 0"),
        pytest.param({"resolution": -0.05}, "resolution", id="resolution negative"),
        pytest.param({"resolution": "0.05"}, "resolution", id="resolution a string"),
        pytest.param({"occupied_thresh": -0.1}, "occupied_thresh", id="occupied_thresh < 0"),
        pytest.param({"occupied_thresh": 1.5}, "occupied_thresh", id="occupied_thresh > 1"),
        pytest.param({"free_thresh": -0.1}, "free_thresh", id="free_thresh < 0"),
        pytest.param({"free_thresh": 1.5}, "free_thresh", id="free_thresh > 1"),
        pytest.param({"free_thresh": 0.5, "occupied_thresh": 0.5}, "free_thresh", id="free_thresh = occupied"),
        pytest.param({"free_thresh": 0.7, "occupied_thresh": 0.6}, "free_thresh", id="free_thresh > occupied"),
        pytest.param({"origin": [1.0, 2.0]}, "origin", id="origin 2 numbers"),
        pytest.param({"origin": "1.0, 2.0, 0.0"}, "origin", id="origin a string"),
        pytest.param({"origin": [1.0, 2.0, "north"]}, "origin", id="origin yaw a string"),
        pytest.param({"mode": "binary"}, "mode", id="bad mode"),
        pytest.param({"negate": 2}, "negate", id="negate 2"),
        pytest.param({"negate": 0.5}, "negate", id="negate 0.5"),
    ],
)
def test_bad_yaml_field(tmp_path, fields, field):
    """Each bad or missing field is a MapFileError naming the YAML file and the field."""
    path = write_map(tmp_path, **fields)
    with pytest.raises(MapFileError) as excinfo:
        OccupancyGrid.from_yaml(path)
    assert_map_file_error(excinfo, path, field)


# --- YAML numbers as ROS reads them ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "value"),
    [
        *[("1e-9", 1e-9), ("5e-2", 0.05), ("1E3", 1000.0), ("-2e+1", -20.0), ("1.0e5", 1e5), ("1.e5", 1e5)],
        *[(".5", 0.5), ("-.5", -0.5), ("1.0", 1.0), (".inf", math.inf)],
    ],
)
def test_yaml_1_2_floats_are_floats(text, value):
    """Scientific notation without a dot or a signed exponent, and a signed leading dot, are numbers for ROS."""
    loaded = load_yaml(f"x: {text}")["x"]
    assert type(loaded) is float and loaded == value


@pytest.mark.parametrize(
    ("text", "value"),
    [
        *[("e5", "e5"), ("1e", "1e"), ("1.2.3", "1.2.3"), ("inf", "inf"), ("nan", "nan"), ("infinity", "infinity")],
        *[("'1e-9'", "1e-9"), ("08", "08"), ("1_0e5", "1_0e5"), ("1e5x", "1e5x"), ("0x1e5", 485), ("12", 12)],
    ],
)
def test_other_scalars_stay_what_yaml_1_1_says(text, value):
    """Strings that are not numbers, quoted numbers, ints (hex ones with an e too) keep their YAML 1.1 reading."""
    loaded = load_yaml(f"x: {text}")["x"]
    assert type(loaded) is type(value) and loaded == value


def test_load_yaml_leaves_pyyaml_s_own_safe_loader_alone():
    assert load_yaml("5e-2") == 0.05
    assert yaml.safe_load("5e-2") == "5e-2"


def test_a_map_with_a_resolution_in_scientific_notation_loads(tmp_path):
    """``resolution: 5e-2`` and ``origin: [-2e+1, 1E1, 0]`` are what map_server reads: 0.05 m and (-20, 10, 0)."""
    path = write_map(tmp_path)
    path.write_text(
        "image: map.png\nresolution: 5e-2\norigin: [-2e+1, 1E1, 0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    grid = OccupancyGrid.from_yaml(path)
    assert grid.resolution == 0.05
    np.testing.assert_array_equal(grid.origin, [-20.0, 10.0, 0.0])


# --- the real Stata basement map --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stata_map():
    """The Stata basement map, found on RACELAB_MAP_PATH (the CI script points it at the shared maps folder)."""
    try:
        path = find_map("stata_basement")
    except MapNotFoundError as exc:
        pytest.skip(f"stata_basement map not on the search path; set RACELAB_MAP_PATH to its folder ({exc})")
    return OccupancyGrid.from_yaml(path)


def test_stata_map_loads(stata_map):
    """The Stata basement map: 1730 x 1300 cells of 0.0504 m, origin (25.9, 48.5, 3.14)."""
    assert (stata_map.width, stata_map.height) == (1730, 1300)
    assert stata_map.resolution == 0.0504
    np.testing.assert_array_equal(stata_map.origin, [25.9, 48.5, 3.14])
    assert stata_map.unknown_is_occupied


def test_stata_map_start_is_free(stata_map):
    """The RSS simulator's start, world (0, 0), is a free cell.

    With yaw 3.14 the origin's inverse rotation takes (0, 0) - (25.9, 48.5) to grid (512.36, 963.12) cells.
    """
    np.testing.assert_array_equal(stata_map.world_to_cell([0.0, 0.0]), [512, 963])
    assert stata_map.is_free([0.0, 0.0])
    assert stata_map.known[963, 512] and not stata_map.occupied[963, 512]


def test_map_file_error_survives_pickling():
    """Process pools and dask workers pickle exceptions; the fields come back intact."""
    error = pickle.loads(pickle.dumps(MapFileError("m.yaml", "origin", "expected three numbers")))
    assert (str(error.path), error.field, error.expected) == ("m.yaml", "origin", "expected three numbers")
    assert str(error) == "m.yaml: origin: expected three numbers"


def test_is_free_is_false_for_non_finite_points():
    grid = OccupancyGrid(np.zeros((2, 2), bool), np.ones((2, 2), bool), 1.0, [0.0, 0.0, 0.0])
    assert grid.is_free([[0.5, 0.5], [np.nan, 0.5], [np.inf, 0.5]]).tolist() == [True, False, False]


def test_digest_survives_a_trip_through_a_ros_message():
    from localization.geometry import quaternion_to_yaw, yaw_to_quaternion

    occupied = np.zeros((4, 6), dtype=bool)
    occupied[0] = True
    grid = OccupancyGrid(occupied, np.ones_like(occupied), 0.0504, [25.9, 48.5, 3.14])
    travelled = OccupancyGrid(
        occupied,
        np.ones_like(occupied),
        float(np.float32(0.0504)),
        [25.9, 48.5, quaternion_to_yaw(*yaw_to_quaternion(3.14))],
    )
    assert travelled.digest == grid.digest
    moved = OccupancyGrid(occupied, np.ones_like(occupied), 0.0504, [25.9, 48.6, 3.14])
    assert moved.digest != grid.digest


@pytest.mark.parametrize("origin", [[1.8e302, 0.0, 0.0], [0.0, -2e8, 0.0], [0.0, 0.0, 1e9]])
def test_an_origin_beyond_any_real_map_is_refused(origin):
    # A fuzzed /map message with origin 1.8e302 overflowed the map's digest.
    with pytest.raises(ValueError, match=r"origin must be three finite numbers \(x, y, yaw\) within \+-1e\+08"):
        OccupancyGrid(np.zeros((2, 2), bool), np.ones((2, 2), bool), 0.1, origin)
