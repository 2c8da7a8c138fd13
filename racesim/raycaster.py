"""Ray casting against world line segments: what the simulated lidar sees of the walls the car collides with.

The simulator's walls are line segments (the pymunk ``Segment`` shapes traced from the occupancy map), so the
lidar intersects rays with those same segments, independently of the filter's grid ray casting.

A :class:`SegmentRaycaster` indexes the segments once in a :class:`~racesim.segment_grid.SegmentGrid` and casts
in two ways. :meth:`~SegmentRaycaster.cast` walks each ray through the coarse cells it crosses, in order
(Amanatides-Woo), and tests only the segments listed in the current cell; a segment listed in several cells can be
hit beyond the current cell, so a hit is accepted only when it lies no further than where the ray leaves the
current cell, otherwise the walk goes on. :meth:`~SegmentRaycaster.sweep`, for a lidar's fan of evenly spaced
beams from one pose, tests each segment within range against the beams of the angular interval it subtends.

Hit rules, shared by the kernels and documented for tests that check them against a reference: a ray is
``origin + t (cos h, sin h)``, ``t >= 0``; a segment ``a + u (b - a)`` is closed and grown by
``SEGMENT_END_TOLERANCE`` of its length at both ends (``u`` in ``[-tol, 1 + tol]``), so a ray through the shared
endpoint of two walls (a corner) cannot slip between them. A ray parallel to a segment (to ``PARALLEL_TOLERANCE``,
so that headings such as ``np.pi``, whose sine is 1.2e-16, count as exact) hits it only if the segment lies on
the ray's line (both ends within ``LINE_TOLERANCE``), at its nearest point ahead (0 if the ray starts on it). A
circle is hit where the ray enters it, at 0 when the ray starts inside.

A hit on the indexed segments (the walls) is reported ``depth`` further along the ray (:class:`SegmentRaycaster`'s
parameter; the simulator's walls are the faces of the map's blocked cells and it reports them half a cell deeper,
the filter's ray convention); the per-call obstacles are reported where they are hit.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from racesim.segment_grid import SegmentGrid

SEGMENT_END_TOLERANCE = 1e-9
"""Growth of each segment at both ends, as a fraction of its length (see the module docstring)."""

PARALLEL_TOLERANCE = 1e-12
"""A ray and a segment closer than this to parallel (sine of the angle between them) count as parallel."""

LINE_TOLERANCE = 1e-9
"""A segment parallel to a ray lies on the ray's line when both its ends are this close to it, metres."""

_END = SEGMENT_END_TOLERANCE

_BLOCK = 32
"""Rays per block of neighbouring rays that the parallel kernel deals to the threads in turn."""


@numba.njit(cache=True, inline="always", error_model="numpy")
def _nearer_segment_hit(px, py, c, s, ax, ay, ex, ey, best):
    """``min(best, t)`` for the hit ``t`` of the ray ``(px, py) + t (c, s)`` on the segment ``a + u e``.

    The ray's parameter ``t`` and the segment's ``u`` are ``cross(w, e) / cross(d, e)`` and
    ``cross(w, d) / cross(d, e)`` with ``w = a - p``; ``u`` is tested on its numerator.
    """
    wx = ax - px
    wy = ay - py
    denom = c * ey - s * ex  # |e| sin(angle between ray and segment)
    t_num = wx * ey - wy * ex
    u_num = wx * s - wy * c  # signed distance of a from the ray's line
    # Flip signs so that the denominator is positive, then test without branches (``&``, not ``and``): most
    # segments of a cell are missed in ways a branch predictor cannot guess.
    if denom < 0.0:
        denom = -denom
        t_num = -t_num
        u_num = -u_num
    parallel = denom <= PARALLEL_TOLERANCE * (abs(ex) + abs(ey))
    crossing = (not parallel) & (t_num >= 0.0) & (u_num >= -_END * denom) & (u_num <= (1.0 + _END) * denom)
    # The division is made whatever the outcome (error_model="numpy": x / 0 is inf, not an exception), so that
    # consecutive tests do not wait on each other through ``best``: only a one-cycle min links them.
    t = t_num / denom
    best = min(best, t if crossing else math.inf)
    if not parallel:
        return best
    # Parallel: a hit only if the segment lies on the ray's line, at its nearest point ahead.
    if abs(u_num) > LINE_TOLERANCE or abs(u_num - denom) > LINE_TOLERANCE:
        return best
    ta = wx * c + wy * s
    tb = (wx + ex) * c + (wy + ey) * s
    if ta < 0.0 and tb < 0.0:
        return best
    return min(max(min(ta, tb), 0.0), best)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _hit_circle(px, py, c, s, cx, cy, r):
    """Distance along the ray to where it enters the circle; 0 from inside; inf on a miss."""
    wx = px - cx
    wy = py - cy
    q = wx * wx + wy * wy - r * r
    if q <= 0.0:
        return 0.0
    b = wx * c + wy * s
    if b >= 0.0:  # outside and heading away
        return math.inf
    disc = b * b - q
    if disc < 0.0:
        return math.inf
    # The nearer root -b - sqrt(disc), written as q / (-b + sqrt(disc)) to avoid cancellation.
    return q / (-b + math.sqrt(disc))


@numba.njit(cache=True, inline="always", error_model="numpy")
def _hit_obstacles(px, py, c, s, circles, extra):
    """Nearest hit among the few obstacles tested against every ray (circles ``(K, 3)``, segments ``(P, 4)``)."""
    best = math.inf
    for k in range(circles.shape[0]):
        t = _hit_circle(px, py, c, s, circles[k, 0], circles[k, 1], circles[k, 2])
        if t < best:
            best = t
    for k in range(extra.shape[0]):
        ax = extra[k, 0]
        ay = extra[k, 1]
        best = _nearer_segment_hit(px, py, c, s, ax, ay, extra[k, 2] - ax, extra[k, 3] - ay, best)
    return best


@numba.njit(cache=True, inline="always")
def _reported(t_wall, depth, t_obstacle, max_range):
    """The range a ray reports: its wall hit ``depth`` further on, or a nearer obstacle; ``inf`` past ``max_range``.

    NaN (a NaN ray) stays NaN.
    """
    t = t_wall + depth
    if t > max_range:
        t = math.inf
    if t_obstacle < t and t_obstacle <= max_range:
        t = t_obstacle
    return t


@numba.njit(cache=True, inline="always", error_model="numpy")
def _cast_walls(px, py, c, s, max_range, x0, y0, cell, nx, ny, cell_start, cell_data):
    """Distance along the ray to the nearest indexed segment, or inf beyond ``max_range``.

    ``cell_data`` holds, for each entry of the CSR lists, the segment as ``[ax, ay, ex, ey]`` (start and
    direction), copied so that a cell's segments are contiguous in memory.
    """
    inf = math.inf
    if px != px or py != py or c != c or s != s:  # NaN origin or heading: no answer, and no wild cell index
        return math.nan
    x1 = x0 + nx * cell
    y1 = y0 + ny * cell
    # Clip the ray to the grid's box (slab method); a ray that never enters it hits no wall.
    t_lo = 0.0
    t_hi = max_range
    if c != 0.0:
        inv_c = 1.0 / c
        ta = (x0 - px) * inv_c
        tb = (x1 - px) * inv_c
        t_lo = max(t_lo, min(ta, tb))
        t_hi = min(t_hi, max(ta, tb))
    else:
        inv_c = inf
        if px < x0 or px > x1:
            return inf
    if s != 0.0:
        inv_s = 1.0 / s
        ta = (y0 - py) * inv_s
        tb = (y1 - py) * inv_s
        t_lo = max(t_lo, min(ta, tb))
        t_hi = min(t_hi, max(ta, tb))
    else:
        inv_s = inf
        if py < y0 or py > y1:
            return inf
    if t_lo > t_hi:
        return inf
    ix = min(max(math.floor((px + t_lo * c - x0) / cell), 0), nx - 1)
    iy = min(max(math.floor((py + t_lo * s - y0) / cell), 0), ny - 1)
    step_x = 1 if c > 0.0 else -1
    step_y = 1 if s > 0.0 else -1
    # Boundary of the current cell the ray leaves through, per axis (unused when the ray is axis-aligned).
    off_x = 1 if c > 0.0 else 0
    off_y = 1 if s > 0.0 else 0
    t_next_x = (x0 + (ix + off_x) * cell - px) * inv_c if c != 0.0 else inf
    t_next_y = (y0 + (iy + off_y) * cell - py) * inv_s if s != 0.0 else inf
    best = inf  # nearest hit so far; trusted once it lies within the current cell
    while True:
        t_exit = min(t_next_x, t_next_y)
        cid = iy * nx + ix
        for k in range(cell_start[cid], cell_start[cid + 1]):
            best = _nearer_segment_hit(
                px, py, c, s, cell_data[k, 0], cell_data[k, 1], cell_data[k, 2], cell_data[k, 3], best
            )
        if best <= t_exit:
            return best if best <= max_range else inf
        if t_exit >= max_range:
            return inf
        if t_next_x < t_next_y:
            ix += step_x
            if ix < 0 or ix >= nx:
                break
            t_next_x = (x0 + (ix + off_x) * cell - px) * inv_c
        else:
            iy += step_y
            if iy < 0 or iy >= ny:
                break
            t_next_y = (y0 + (iy + off_y) * cell - py) * inv_s
    # Off the grid. Every segment lies a cell inside it, so a pending hit cannot be left here but by rounding.
    return best if best <= max_range else inf


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _cast_rays(
    n_lanes, origins, headings, max_range, depth, x0, y0, cell, nx, ny, cell_start, cell_data, circles, extra, out
):
    n = headings.shape[0]
    n_blocks = (n + _BLOCK - 1) // _BLOCK
    # Each thread takes every n_lanes-th block of neighbouring rays: neighbouring beams cost alike and visit the
    # same cells, so the threads share the cheap and the expensive parts of a scan evenly and keep their caches.
    for lane in numba.prange(n_lanes):
        for block in range(lane, n_blocks, n_lanes):
            for i in range(block * _BLOCK, min(n, (block + 1) * _BLOCK)):
                px = origins[i, 0]
                py = origins[i, 1]
                c = math.cos(headings[i])
                s = math.sin(headings[i])
                t = _cast_walls(px, py, c, s, max_range, x0, y0, cell, nx, ny, cell_start, cell_data)
                out[i] = _reported(t, depth, _hit_obstacles(px, py, c, s, circles, extra), max_range)


@numba.njit(cache=True, inline="always")
def _coarse_atan2(y, x):
    """``atan2(y, x)`` to within 1e-5 rad, several times faster: a degree-11 odd minimax polynomial for atan on
    [0, 1] after folding into the first octant. Accurate enough to pick the beams a segment may hit (one beam of
    slack is 4e-3 rad); never used for a range."""
    ax, ay = abs(x), abs(y)
    big, small = max(ax, ay), min(ax, ay)
    if big == 0.0:
        return 0.0
    z = small / big
    z2 = z * z
    r = z * (
        0.99997726 + z2 * (-0.33262347 + z2 * (0.19354346 + z2 * (-0.11643287 + z2 * (0.05265332 - z2 * 0.01172120))))
    )
    if ay > ax:
        r = 0.5 * math.pi - r
    if x < 0.0:
        r = math.pi - r
    return -r if y < 0.0 else r


@numba.njit(cache=True, inline="always")
def _fan_index_range(a, b, span, count):
    """Indices ``[first, last]`` of the beams at ``k * step`` whose angles may fall in ``[a, b]`` (one beam of slack
    on each side, so that rounding never drops a beam the exact test would hit); ``span = step``."""
    first = max(math.ceil(a / span) - 1, 0)
    last = min(math.floor(b / span) + 1, count - 1)
    return first, last


@numba.njit(cache=True, error_model="numpy")
def _sweep(
    px,
    py,
    cos_t,
    sin_t,
    angle_min,
    step,
    cos_beam,
    sin_beam,
    max_range,
    depth,
    x0,
    y0,
    cell,
    nx,
    ny,
    cell_start,
    cell_segments,
    segments,
    circles,
    extra,
    out,
):
    """One sweep of evenly spaced beams from one origin: each segment within range is tested only against the
    beams of the angular interval it subtends (see :meth:`SegmentRaycaster.sweep`)."""
    n = cos_beam.shape[0]
    two_pi = 2.0 * math.pi
    # Beam directions in the world, and beam 0's, from the angle-sum formulas (see SegmentRaycaster.sweep).
    beam_c = np.empty(n)
    beam_s = np.empty(n)
    for b in range(n):
        beam_c[b] = cos_t * cos_beam[b] - sin_t * sin_beam[b]
        beam_s[b] = sin_t * cos_beam[b] + cos_t * sin_beam[b]
        out[b] = math.inf
    c0 = math.cos(angle_min) * cos_t - math.sin(angle_min) * sin_t
    s0 = math.cos(angle_min) * sin_t + math.sin(angle_min) * cos_t
    # Every segment that comes within max_range of the origin is listed in a cell of this box.
    i_lo = max(math.floor((px - max_range - x0) / cell), 0)
    i_hi = min(math.floor((px + max_range - x0) / cell), nx - 1)
    j_lo = max(math.floor((py - max_range - y0) / cell), 0)
    j_hi = min(math.floor((py + max_range - y0) / cell), ny - 1)
    seen = np.zeros(segments.shape[0], dtype=np.bool_)
    for j in range(j_lo, j_hi + 1):
        for i in range(i_lo, i_hi + 1):
            cid = j * nx + i
            for k in range(cell_start[cid], cell_start[cid + 1]):
                m = cell_segments[k]
                if seen[m]:
                    continue
                seen[m] = True
                ax, ay = segments[m, 0] - px, segments[m, 1] - py
                ex, ey = segments[m, 2] - segments[m, 0], segments[m, 3] - segments[m, 1]
                # Distance from the origin to the segment: farther than max_range, nothing of it is seen.
                u = min(max(-(ax * ex + ay * ey) / (ex * ex + ey * ey), 0.0), 1.0)
                cx, cy = ax + u * ex, ay + u * ey
                if cx * cx + cy * cy > max_range * max_range:
                    continue
                # Angles of the two ends from beam 0, in [0, 2 pi); the segment subtends the shorter arc between.
                bx, by = ax + ex, ay + ey
                alpha = _coarse_atan2(c0 * ay - s0 * ax, c0 * ax + s0 * ay)
                beta = _coarse_atan2(c0 * by - s0 * bx, c0 * bx + s0 * by)
                alpha = alpha + two_pi if alpha < 0.0 else alpha
                beta = beta + two_pi if beta < 0.0 else beta
                lo, hi = min(alpha, beta), max(alpha, beta)
                if cx * cx + cy * cy <= (LINE_TOLERANCE * 10.0) ** 2 or abs((hi - lo) - math.pi) < 1e-6:
                    ranges = ((0, n - 1), (0, -1))  # the origin is on (or in line with) it: test every beam
                elif hi - lo < math.pi:
                    ranges = (_fan_index_range(lo, hi, step, n), (0, -1))
                else:  # the arc wraps through beam 0's direction
                    ranges = (_fan_index_range(hi, two_pi + step, step, n), _fan_index_range(-step, lo, step, n))
                for first, last in ranges:
                    for b in range(first, last + 1):
                        out[b] = _nearer_segment_hit(0.0, 0.0, beam_c[b], beam_s[b], ax, ay, ex, ey, out[b])
    obstacles = circles.shape[0] or extra.shape[0]
    for b in range(n):
        t_obstacle = _hit_obstacles(px, py, beam_c[b], beam_s[b], circles, extra) if obstacles else math.inf
        out[b] = _reported(out[b], depth, t_obstacle, max_range)


def _as_array(value, columns, name):
    """A C-contiguous float64 ``(n, columns)`` array of finite values, ``(0, columns)`` for None."""
    if value is None:
        return np.empty((0, columns), dtype=np.float64)
    array = np.ascontiguousarray(value, dtype=np.float64)
    if array.ndim == 1 and array.size == columns:
        array = array.reshape(1, columns)
    if array.ndim != 2 or array.shape[1] != columns:
        raise ValueError(f"{name} must have shape (n, {columns}), got {np.shape(value)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite")
    return array


def _lanes():
    """How many lanes the parallel kernel splits rays into: numba's thread pool size.

    An attribute read, where ``numba.get_num_threads()`` takes two locks (2 us, a tenth of a small scan). With
    fewer active threads than lanes, the lanes are shared out among the active threads.
    """
    return numba.config.NUMBA_NUM_THREADS


def pose_values(pose, what="pose"):
    """``(x, y, theta)`` floats of a pose (an array or any sequence of three numbers), or a ValueError naming it."""
    try:
        x, y, theta = (float(v) for v in (pose.tolist() if isinstance(pose, np.ndarray) else pose))
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be three numbers [x, y, theta], got {pose!r}") from None
    return x, y, theta


def _check_max_range(max_range):
    if not (max_range > 0.0 and math.isfinite(max_range)):
        raise ValueError(f"max_range must be a positive finite number of metres, got {max_range!r}")
    return float(max_range)


class SegmentRaycaster:
    """Nearest hits of rays on a fixed set of world line segments, plus a few moving obstacles per call.

    Parameters
    ----------
    segments : ndarray, shape (M, 4)
        World line segments ``[x0, y0, x1, y1]``, metres. Zero-length segments are ignored.
    cell_size : float
        Edge of the coarse cells of the segment grid, metres (see :class:`~racesim.segment_grid.SegmentGrid`);
        the ranges do not depend on it.
    depth : float
        How much further along the ray a hit on the segments is reported, metres (see the module docstring).

    Attributes
    ----------
    grid : SegmentGrid
        The segments, indexed by the cells they cross.
    depth : float
    """

    def __init__(self, segments, cell_size=0.5, depth=0.0):
        if not (math.isfinite(depth) and depth >= 0.0):
            raise ValueError(f"depth must be a non-negative number of metres, got {depth!r}")
        self.depth = float(depth)
        self.grid = SegmentGrid(segments, cell_size)
        ny, nx = self.grid.shape
        x0, y0 = self.grid.origin
        self._walk_args = (x0, y0, self.grid.cell_size, nx, ny, self.grid.cell_start, self.grid.cell_data)
        self._no_circles = np.empty((0, 3), dtype=np.float64)
        self._no_segments = np.empty((0, 4), dtype=np.float64)
        self._fan_cache = (None, None, None, None, None)

    def _obstacles(self, circles, extra_segments):
        circles = self._no_circles if circles is None else _as_array(circles, 3, "circles")
        extra = self._no_segments if extra_segments is None else _as_array(extra_segments, 4, "extra_segments")
        if circles.shape[0] and np.any(circles[:, 2] < 0.0):
            raise ValueError("circles must have non-negative radii")
        return circles, extra

    def cast(self, origins, headings, max_range, circles=None, extra_segments=None):
        """Cast rays, each from its own origin.

        Parameters
        ----------
        origins : ndarray, shape (R, 2)
            Ray start points in the world, metres.
        headings : ndarray, shape (R,)
            Ray directions in the world, radians.
        max_range : float
            Range cap, metres.
        circles : ndarray, shape (K, 3), optional
            Circular obstacles ``[cx, cy, r]``, metres, tested against every ray.
        extra_segments : ndarray, shape (P, 4), optional
            More segments ``[x0, y0, x1, y1]`` tested against every ray (for instance the edges of moving boxes).

        Returns
        -------
        ndarray of float64, shape (R,)
            Distance to the nearest hit (a wall's ``depth`` further), metres; ``inf`` where nothing is hit within
            ``max_range``; 0 for a ray that starts inside a circle; NaN for a ray whose origin or heading is NaN.
        """
        origins = np.ascontiguousarray(origins, dtype=np.float64)
        headings = np.ascontiguousarray(headings, dtype=np.float64)
        if origins.ndim != 2 or origins.shape[1] != 2 or headings.shape != origins.shape[:1]:
            raise ValueError(f"origins must be (R, 2) and headings (R,), got {origins.shape} and {headings.shape}")
        circles, extra = self._obstacles(circles, extra_segments)
        out = np.empty(headings.shape[0], dtype=np.float64)
        _cast_rays(
            _lanes(),
            origins,
            headings,
            _check_max_range(max_range),
            self.depth,
            *self._walk_args,
            circles,
            extra,
            out,
        )
        return out

    def sweep(self, pose, angles, max_range, circles=None, extra_segments=None):
        """Cast a fan of evenly spaced beams (a lidar's) from one pose: segments are cast onto the beams.

        Instead of walking each beam through the grid, every segment within ``max_range`` of the sensor is tested
        against the beams of the angular interval it subtends (one beam of slack at each end), so each beam meets
        only the few segments in its direction. The hit test is the one of :meth:`cast`, and each beam's
        direction is ``(cos theta cos a - sin theta sin a, sin theta cos a + cos theta sin a)`` for pose heading
        ``theta`` and beam angle ``a``.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            Sensor pose in the world.
        angles : ndarray, shape (B,)
            Evenly spaced, increasing beam angles relative to the sensor heading, spanning at most 2 pi.
        max_range, circles, extra_segments
            As in :meth:`cast`.

        Returns
        -------
        ndarray of float64, shape (B,)
        """
        x, y, theta = pose_values(pose)
        cos_beam, sin_beam, first, step = self._fan(angles)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            return np.full(cos_beam.size, np.nan)
        circles, extra = self._obstacles(circles, extra_segments)
        out = np.empty(cos_beam.size, dtype=np.float64)
        grid = self.grid
        lo_x, lo_y = grid.origin
        ny, nx = grid.shape
        _sweep(
            x,
            y,
            math.cos(theta),
            math.sin(theta),
            first,
            step,
            cos_beam,
            sin_beam,
            _check_max_range(max_range),
            self.depth,
            lo_x,
            lo_y,
            grid.cell_size,
            nx,
            ny,
            grid.cell_start,
            grid.cell_segments,
            grid.segments,
            circles,
            extra,
            out,
        )
        return out

    def _fan(self, angles):
        """Cosines, sines, first angle and step of evenly spaced beam angles, checked and kept per angle array.

        The cache is one tuple, replaced in one assignment, so a concurrent caller sees the old or the new one.
        """
        cached = self._fan_cache
        if angles is cached[0]:
            return cached[1:]
        angles = np.ascontiguousarray(angles, dtype=np.float64)
        if angles.ndim != 1 or angles.size < 2:
            raise ValueError(f"angles must be (B >= 2,), got {angles.shape}")
        step = (angles[-1] - angles[0]) / (angles.size - 1)
        uneven = np.abs(np.diff(angles) - step).max() > 1e-9 * max(1.0, abs(step))
        if not step > 0 or uneven or step * (angles.size - 1) > 2 * math.pi + 1e-9:
            raise ValueError("angles must increase evenly and span at most 2 pi")
        cos_beam, sin_beam = np.cos(angles), np.sin(angles)
        kept = angles if not angles.flags.writeable else angles.copy()
        self._fan_cache = (kept, cos_beam, sin_beam, float(angles[0]), float(step))
        return self._fan_cache[1:]

    def __repr__(self):
        return f"SegmentRaycaster({self.grid!r}, depth={self.depth})"
