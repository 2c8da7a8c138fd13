"""``nav_msgs/OccupancyGrid`` to and from :class:`~localization.map.OccupancyGrid`.

A map message holds ``info.width x info.height`` int8 cells, row-major with row 0 at ``info.origin`` (the same
layout as the grid's arrays, so no flip), values 0..100 for occupancy percentages and -1 for unknown, as
map_server publishes them. The origin's yaw is honoured; the float32 resolution is read back as the decimal it was
written as.
"""

from __future__ import annotations

import array
import math
from typing import TYPE_CHECKING

import numpy as np
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg

from localization.map import OccupancyGrid
from localization.ros.conversions import pose_from_msg, pose_to_msg

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time


def grid_from_msg(msg: OccupancyGridMsg, unknown_is_occupied: bool = True) -> OccupancyGrid:
    """Build a grid from a map message.

    Parameters
    ----------
    msg : nav_msgs.msg.OccupancyGrid
    unknown_is_occupied : bool
        See :class:`~localization.map.OccupancyGrid`.

    Returns
    -------
    OccupancyGrid
        Named after the message's frame and size, e.g. ``"/map (map, 1730x1300)"``.

    Raises
    ------
    ValueError
        If the size, the resolution or the origin is unusable, or the data length is not ``width * height``;
        the message says which.
    """
    info = msg.info
    width, height = int(info.width), int(info.height)
    if width < 1 or height < 1:
        raise ValueError(f"map has no cells (width {width}, height {height})")
    if len(msg.data) != width * height:
        raise ValueError(f"map data has {len(msg.data)} cells, expected width x height = {width} x {height}")
    # The message carries float32: take the shortest decimal that rounds to it (0.05, not 0.0500000007), so that a
    # map from the topic equals the same map from its YAML, down to the digest that keys the lookup table cache.
    resolution = float(str(np.float32(info.resolution)))
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"map resolution must be a positive number of metres per cell, got {resolution}")
    try:
        origin = pose_from_msg(info.origin)
    except ValueError as exc:
        raise ValueError(f"map origin: {exc}") from None
    values = np.frombuffer(msg.data, dtype=np.int8).reshape(height, width)
    name = f"map message ({msg.header.frame_id or 'no frame'}, {width}x{height})"
    return OccupancyGrid.from_occupancy_values(
        values, resolution, origin, unknown_is_occupied=unknown_is_occupied, name=name
    )


def grid_to_msg(grid: OccupancyGrid, stamp: Time, frame_id: str = "map") -> OccupancyGridMsg:
    """A grid as a map message, as map_server would publish it (100 occupied, 0 free, -1 unknown).

    Parameters
    ----------
    grid : OccupancyGrid
    stamp : builtin_interfaces.msg.Time
    frame_id : str

    Returns
    -------
    nav_msgs.msg.OccupancyGrid
    """
    msg = OccupancyGridMsg()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.info.map_load_time = stamp
    msg.info.resolution = float(grid.resolution)
    msg.info.width, msg.info.height = grid.width, grid.height
    msg.info.origin = pose_to_msg(grid.origin)
    msg.data = array.array("b", grid.occupancy_values().tobytes())
    return msg
