"""Scan-to-scan matching: the lidar's motion between two scans, by point-to-line ICP.

The points of the newer scan are moved by a guess of the motion (the wheel odometry's) into the older scan's frame.
Each looks, among the older scan's points within a few beams of its bearing there, for the nearest one; the segment
from that point to its nearer neighbour stands for the surface both scans hit (point-to-line ICP, as in Censi's
PLICP, with the bearing as the search index). Gauss-Newton steps on the point-to-segment distances move the guess
until it settles. A point whose nearest match is farther than a gate, which shrinks over the first iterations, is
left out, so that a person walking, a door opening or a wall seen round a new corner does not pull the answer.

The answer comes with its information matrix ``H = sum J^T J`` over the matches (divided by the matches' variance,
it is the inverse of the Gauss-Newton covariance). Along a hallway of bare walls the matches fix the sideways motion
and the turn but not the motion along the hallway, and ``H`` says so: its eigenvalue in that direction is near 0.
Each Gauss-Newton step is damped by a small multiple of ``trace(H)``, so that a direction the scans cannot see keeps
the guess rather than wandering.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

MIN_MATCHES = 20
"""Fewest matched points an answer is given with."""

MIN_OVERLAP = 0.5
"""Least share of the newer scan's returns that must be matched: two scans of the same place match 85-95 % of
them (at 0.1 s apart, driving at 3 m/s in the Stata basement); a scan after the car was carried off matches
another hallway's under 40 %."""

SEARCH_BEAMS = 6
"""The older scan's points within this many (matched) beams of a point's bearing are searched for its match."""

SETTLED_M = 1e-3
SETTLED_RAD = 1e-3
"""The iterations stop once a step moves the pose by less than these (metres, radians) at the final gate. A tenth
of the 0.015 m spread of one match: finer, and the matches that swap in and out at the gate's edge keep the steps
from ever settling (90 of 97 returns matched at 0.007 m, against a wall the car was pinned to)."""

GATE_M = (0.5, 0.1)
"""A match farther than this is left out: the first iteration's gate, halved each iteration down to the second,
metres."""

CLEARLY_BETTER_SHARE = 0.05
"""Share of a scan's returns by which a fit from a later guess must beat the first guess's (:func:`best_match`)."""

TURN_GUESS_TRUNCATE_M = 0.5
"""In :func:`turn_guess`, a difference of ranges counts at most this much, metres: a beam that sees past a corner
in one scan and not the other does not outweigh the rest."""

_DAMPING = 1e-6
"""Levenberg damping of each Gauss-Newton step, times ``trace(H)``."""


@dataclass(frozen=True)
class ScanMatch:
    """The outcome of :func:`match_scans`.

    Attributes
    ----------
    motion : ndarray, shape (3,)
        The newer lidar pose in the older lidar's frame, ``[x, y, theta]``, metres (of the points) and radians.
    information : ndarray, shape (3, 3)
        ``sum J^T J`` over the final matches, for the parameters ``(x, y, theta)``: 1 per m^2 on the translations
        (dimensionless), m per rad and m^2 per rad^2 on the turn. Divide by the match variance for an inverse
        covariance.
    matches : int
        How many of the newer scan's points were matched in the last iteration.
    rms_m : float
        Root mean square point-to-line distance of those matches, metres.
    converged : bool
        Whether the steps settled within the iterations allowed, with enough matches (:func:`match_scans`).
    """

    motion: np.ndarray
    information: np.ndarray
    matches: int
    rms_m: float
    converged: bool


@numba.njit(cache=True, inline="always")
def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True)
def _solve3(h: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``-h^-1 g`` for a symmetric positive definite 3 x 3 ``h``, by its adjugate."""
    c00 = h[1, 1] * h[2, 2] - h[1, 2] * h[2, 1]
    c01 = h[1, 2] * h[2, 0] - h[1, 0] * h[2, 2]
    c02 = h[1, 0] * h[2, 1] - h[1, 1] * h[2, 0]
    c11 = h[0, 0] * h[2, 2] - h[0, 2] * h[2, 0]
    c12 = h[0, 1] * h[2, 0] - h[0, 0] * h[2, 1]
    c22 = h[0, 0] * h[1, 1] - h[0, 1] * h[1, 0]
    det = h[0, 0] * c00 + h[0, 1] * c01 + h[0, 2] * c02
    out = np.empty(3)
    out[0] = -(c00 * g[0] + c01 * g[1] + c02 * g[2]) / det
    out[1] = -(c01 * g[0] + c11 * g[1] + c12 * g[2]) / det
    out[2] = -(c02 * g[0] + c12 * g[1] + c22 * g[2]) / det
    return out


@numba.njit(cache=True)
def _icp(
    ref_x: np.ndarray,
    ref_y: np.ndarray,
    ref_centre: float,
    ref_step: float,
    cur_x: np.ndarray,
    cur_y: np.ndarray,
    guess: np.ndarray,
    gate_start: float,
    gate_end: float,
    max_iterations: int,
    motion: np.ndarray,
    information: np.ndarray,
) -> tuple:
    """Point-to-line ICP; ``ref_*`` hold one entry per beam (NaN without a return), evenly spaced in bearing by
    ``ref_step`` around ``ref_centre``. Writes ``motion`` (3,) and ``information`` (3, 3); returns ``(matches,
    sum of squared distances, converged)``."""
    n_ref = ref_x.shape[0]
    half = 0.5 * (n_ref - 1)
    tx, ty, th = guess[0], guess[1], guess[2]
    gate = gate_start
    matches = 0
    sum_sq = 0.0
    converged = False
    for _ in range(max_iterations):
        c = math.cos(th)
        s = math.sin(th)
        h = np.zeros((3, 3))
        g = np.zeros(3)
        matches = 0
        sum_sq = 0.0
        gate_sq = gate * gate
        for i in range(cur_x.shape[0]):
            px = c * cur_x[i] - s * cur_y[i] + tx
            py = s * cur_x[i] + c * cur_y[i] + ty
            k = round(_wrap(math.atan2(py, px) - ref_centre) / ref_step + half)
            best = -1
            best_sq = gate_sq
            for j in range(max(0, k - SEARCH_BEAMS), min(n_ref, k + SEARCH_BEAMS + 1)):
                d_sq = (ref_x[j] - px) ** 2 + (ref_y[j] - py) ** 2
                if d_sq < best_sq:  # False for NaN
                    best_sq = d_sq
                    best = j
            if best < 0:
                continue
            # The neighbour nearer the point, if it lies on the same surface (within the gate of the match).
            other = -1
            other_sq = 4.0 * gate_sq
            for j in (best - 1, best + 1):
                if 0 <= j < n_ref:
                    d_sq = (ref_x[j] - px) ** 2 + (ref_y[j] - py) ** 2
                    seg_sq = (ref_x[j] - ref_x[best]) ** 2 + (ref_y[j] - ref_y[best]) ** 2
                    if d_sq < other_sq and seg_sq < 4.0 * gate_sq and seg_sq > 0.0:
                        other_sq = d_sq
                        other = j
            if other < 0:
                continue
            ex = ref_x[other] - ref_x[best]
            ey = ref_y[other] - ref_y[best]
            length = math.sqrt(ex * ex + ey * ey)
            nx = -ey / length
            ny = ex / length
            e = nx * (px - ref_x[best]) + ny * (py - ref_y[best])
            jt = nx * (ty - py) + ny * (px - tx)  # d e / d theta
            jac = (nx, ny, jt)
            for a in range(3):
                g[a] += jac[a] * e
                for b in range(3):
                    h[a, b] += jac[a] * jac[b]
            matches += 1
            sum_sq += e * e
        if matches < MIN_MATCHES:
            break
        information[:, :] = h
        damping = _DAMPING * (h[0, 0] + h[1, 1] + h[2, 2])
        for a in range(3):
            h[a, a] += damping
        step = _solve3(h, g)
        tx += step[0]
        ty += step[1]
        th = _wrap(th + step[2])
        settled = abs(step[0]) + abs(step[1]) < SETTLED_M and abs(step[2]) < SETTLED_RAD
        if gate > gate_end:
            gate = max(gate_end, 0.5 * gate)
        elif settled:
            converged = True
            break
    motion[0] = tx
    motion[1] = ty
    motion[2] = th
    return matches, sum_sq, converged


@numba.njit(cache=True)
def _best_bearing_shift(older: np.ndarray, newer: np.ndarray, max_shift: int, truncate_m: float) -> int:
    """The shift ``k`` (beams) for which ``older[i + k]`` is nearest ``newer[i]`` over the beams both returned,
    in mean truncated absolute difference; 0 when no shift pairs :data:`MIN_MATCHES` returns."""
    n = older.shape[0]
    best_shift = 0
    best_cost = math.inf
    for k in range(-max_shift, max_shift + 1):
        total = 0.0
        pairs = 0
        for i in range(max(0, -k), min(n, n - k)):
            a = older[i + k]
            b = newer[i]
            if math.isfinite(a) and math.isfinite(b):
                total += min(abs(a - b), truncate_m)
                pairs += 1
        if pairs >= MIN_MATCHES and total / pairs < best_cost:
            best_cost = total / pairs
            best_shift = k
    return best_shift


def turn_guess(older_ranges: np.ndarray, newer_ranges: np.ndarray, angles: np.ndarray, max_turn_rad: float) -> float:
    """The lidar's turn between two scans from their range profiles alone, for a guess to start ICP from.

    A lidar that turns by ``theta`` sees at bearing ``a`` what it saw before at ``a + theta``: the newer ranges are
    the older ones shifted by ``theta`` over the bearing step, give or take what the translation changes. The shift
    with the least mean absolute difference (each truncated at :data:`TURN_GUESS_TRUNCATE_M`) is taken. It finds
    the spin of a car knocked round by a collision, which no odometry saw and which ICP from no turn cannot reach:
    0.3 rad moves the points of a wall 5 m off by 1.5 m.

    Parameters
    ----------
    older_ranges, newer_ranges, angles
        As for :func:`match_scans`.
    max_turn_rad : float
        The largest turn searched, either way, radians.

    Returns
    -------
    float
        The turn, radians, a whole number of bearing steps; 0 when the scans share too few returns.
    """
    angles = np.asarray(angles, dtype=float)
    step = (angles[-1] - angles[0]) / (len(angles) - 1)
    if not abs(step) > 0.0:
        return 0.0  # one bearing repeated (or NaN): no profile to shift
    max_shift = min(len(angles) - 1, int(max_turn_rad / abs(step)))
    older = np.asarray(older_ranges, dtype=float)
    newer = np.asarray(newer_ranges, dtype=float)
    return float(_best_bearing_shift(older, newer, max_shift, TURN_GUESS_TRUNCATE_M) * step)


def scan_points(ranges: np.ndarray, range_min: float, range_max: float, scale: float) -> np.ndarray:
    """A scan's beams as points, NaN where a beam has no return.

    Parameters
    ----------
    ranges : ndarray, shape (B,)
        Measured ranges, lidar metres.
    range_min, range_max : float
        A return is a finite range in ``[range_min, range_max)``.
    scale : float
        Lidar metres per map metre: the points are in map metres, ``ranges / scale``.

    Returns
    -------
    ndarray, shape (B,)
        The usable ranges in map metres, NaN elsewhere.
    """
    ranges = np.asarray(ranges, dtype=float)
    usable = (ranges >= range_min) & (ranges < range_max)  # False for NaN and inf without a warning
    return np.where(usable, ranges / scale, np.nan)


def match_scans(
    older_ranges: np.ndarray,
    newer_ranges: np.ndarray,
    angles: np.ndarray,
    guess: np.ndarray,
    gate_m: tuple[float, float] = GATE_M,
    max_iterations: int = 30,
) -> ScanMatch:
    """The newer scan's lidar pose in the older one's frame.

    Parameters
    ----------
    older_ranges, newer_ranges : ndarray, shape (B,)
        The two scans' ranges, metres, NaN where a beam has no return (:func:`scan_points`).
    angles : ndarray, shape (B,)
        The beams' bearings, evenly spaced (increasing or decreasing), radians; the same for both scans.
    guess : ndarray, shape (3,)
        Where to start: the motion ``[x, y, theta]`` the wheel odometry gives, m and rad.
    gate_m : (float, float), optional
        A match farther than this is left out: the first iteration's gate, halved each iteration down to the
        second, metres.
    max_iterations : int, optional
        Gauss-Newton steps at most.

    Returns
    -------
    ScanMatch
        Not ``converged`` when fewer than :data:`MIN_MATCHES` points, or less than :data:`MIN_OVERLAP` of the
        newer scan's returns, matched, or the steps did not settle; its
        ``motion`` is then the last iterate (the guess when nothing matched).
    """
    angles = np.asarray(angles, dtype=float)
    if len(angles) < 2:
        raise ValueError(f"angles: expected at least 2 beams, got {len(angles)}")
    older = np.asarray(older_ranges, dtype=float)
    newer = np.asarray(newer_ranges, dtype=float)
    if older.shape != angles.shape or newer.shape != angles.shape:
        raise ValueError(
            f"older_ranges, newer_ranges: expected {angles.shape[0]} ranges each, got {older.shape}, {newer.shape}"
        )
    step = (angles[-1] - angles[0]) / (len(angles) - 1)
    centre = 0.5 * (angles[0] + angles[-1])
    keep = np.isfinite(newer)
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    motion = np.empty(3)
    information = np.zeros((3, 3))
    matches, sum_sq, converged = _icp(
        older * cos_a,
        older * sin_a,
        centre,
        step,
        (newer * cos_a)[keep],
        (newer * sin_a)[keep],
        np.asarray(guess, dtype=float),
        gate_m[0],
        gate_m[1],
        max_iterations,
        motion,
        information,
    )
    rms = math.sqrt(sum_sq / matches) if matches else math.nan
    enough = matches >= max(MIN_MATCHES, MIN_OVERLAP * np.count_nonzero(keep))
    return ScanMatch(motion, information, int(matches), rms, bool(converged and enough))


def best_match(older_ranges: np.ndarray, newer_ranges: np.ndarray, angles: np.ndarray, guesses: list) -> ScanMatch:
    """:func:`match_scans` from each guess, and the answer from the first unless another fits clearly better.

    ICP from one guess settles in the nearest fit, which is a wrong one when the guess is far off: a car whose
    wheels spin against a wall has an odometry guess a turn of 0.3 rad away, which puts the points of a wall 5 m
    off more than a metre from where they belong, beyond the gate; a second guess, standing still, finds the right
    fit there. Each answer's misfit is counted in points: one per return of the newer scan left unmatched, plus each
    match's squared distance over the final gate's square (the truncated quadratic the gate makes of the fit). A
    later guess's converged answer replaces the one kept when its misfit is lower by more than
    :data:`CLEARLY_BETTER_SHARE` of the returns, so that in a scene that repeats (ribs along a wall) the first
    guess decides between fits that are as good.

    Parameters
    ----------
    older_ranges, newer_ranges, angles
        As for :func:`match_scans`.
    guesses : list of ndarray, shape (3,) each
        Where to start, m and rad, the most likely first; at least one.

    Returns
    -------
    ScanMatch
    """
    returns = np.count_nonzero(np.isfinite(np.asarray(newer_ranges, dtype=float)))

    def misfit(match: ScanMatch) -> float:
        return returns - match.matches + match.matches * (match.rms_m / GATE_M[1]) ** 2

    best = match_scans(older_ranges, newer_ranges, angles, guesses[0])
    for guess in guesses[1:]:
        match = match_scans(older_ranges, newer_ranges, angles, guess)
        if match.converged and (not best.converged or misfit(match) < misfit(best) - CLEARLY_BETTER_SHARE * returns):
            best = match
    return best
