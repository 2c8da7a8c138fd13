"""SE(2) pose algebra shared by the filter and the simulator.

Poses are float64 arrays ``[x, y, theta]`` of shape ``(3,)`` or ``(N, 3)``, in metres and radians. Headings are
wrapped to ``[-pi, pi)`` by :func:`wrap_angle`, the one wrapping function of the project.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np
import numpy.typing as npt

TWO_PI = 2.0 * np.pi


@overload
def wrap_angle(angle: float) -> float: ...
@overload
def wrap_angle(angle: np.ndarray) -> np.ndarray: ...
@overload
def wrap_angle(angle: float | npt.ArrayLike) -> float | np.ndarray: ...
def wrap_angle(angle: float | npt.ArrayLike) -> float | np.ndarray:
    """Wrap angles to ``[-pi, pi)``.

    Parameters
    ----------
    angle : float or ndarray
        Angles in radians, any shape.

    Returns
    -------
    float or ndarray
        The same angles in ``[-pi, pi)``, same shape.
    """
    if isinstance(angle, float):  # one angle, on per-message paths: the math module is ten times cheaper
        wrapped = math.fmod(angle + math.pi, TWO_PI)
        wrapped = wrapped + math.pi if wrapped < 0 else wrapped - math.pi
        return -math.pi if wrapped >= math.pi else wrapped
    wrapped_array = np.mod(np.asarray(angle, dtype=float) + np.pi, TWO_PI) - np.pi
    # np.mod can return exactly 2*pi for inputs a hair below a multiple of 2*pi, which lands on +pi.
    wrapped_array = np.where(wrapped_array >= np.pi, wrapped_array - TWO_PI, wrapped_array)
    return wrapped_array if wrapped_array.ndim else float(wrapped_array)


def compose(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """Compose poses: ``a (+) b``, the pose ``b`` given in the frame of ``a``, expressed in ``a``'s parent frame.

    Parameters
    ----------
    a, b : ndarray, shape (3,) or (N, 3)
        Poses; broadcast against each other.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        The composed pose(s), heading wrapped.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape == b.shape == (3,):
        return _compose_one(*a.tolist(), *b.tolist())
    cos_t, sin_t = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + cos_t * b[..., 0] - sin_t * b[..., 1]
    y = a[..., 1] + sin_t * b[..., 0] + cos_t * b[..., 1]
    theta = wrap_angle(a[..., 2] + b[..., 2])
    return np.stack([x, y, theta], axis=-1)


def _compose_one(ax: float, ay: float, at: float, bx: float, by: float, bt: float) -> np.ndarray:
    """:func:`compose` for two single poses with the math module: a tenth of the cost on a per-message path."""
    c, s = math.cos(at), math.sin(at)
    theta = math.fmod(at + bt + math.pi, TWO_PI)
    theta = theta + math.pi if theta < 0 else theta - math.pi
    return np.array([ax + c * bx - s * by, ay + s * bx + c * by, -math.pi if theta >= math.pi else theta])


def inverse(a: npt.ArrayLike) -> np.ndarray:
    """Invert poses, so that ``compose(a, inverse(a))`` is the identity.

    Parameters
    ----------
    a : ndarray, shape (3,) or (N, 3)

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
    """
    a = np.asarray(a, dtype=float)
    cos_t, sin_t = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -cos_t * a[..., 0] - sin_t * a[..., 1]
    y = sin_t * a[..., 0] - cos_t * a[..., 1]
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative(a: npt.ArrayLike, b: npt.ArrayLike) -> np.ndarray:
    """The pose of ``b`` seen from ``a``: ``inverse(a) (+) b``.

    This is the body-frame odometry ``[dx, dy, dtheta]`` that moves pose ``a`` to pose ``b``.

    Parameters
    ----------
    a, b : ndarray, shape (3,) or (N, 3)

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
    """
    return compose(inverse(a), b)


def integrate_twist(
    vx: float | np.ndarray, vy: float | np.ndarray, omega: float | np.ndarray, dt: float | np.ndarray
) -> np.ndarray:
    """Body-frame displacement of a constant twist held for ``dt`` seconds, integrated exactly (an arc).

    A twist ``(vx, vy, omega)`` in the body frame held constant traces a circular arc. Its displacement in the
    frame of the starting pose is ``V(omega dt) [vx, vy] dt`` with the SE(2) left Jacobian
    ``V(phi) = [[sin(phi)/phi, -(1-cos(phi))/phi], [(1-cos(phi))/phi, sin(phi)/phi]]``, which tends to the
    identity (a straight line) as ``phi -> 0``.

    Parameters
    ----------
    vx, vy : float or ndarray
        Linear velocity in the body frame, m/s.
    omega : float or ndarray
        Yaw rate, rad/s.
    dt : float or ndarray
        Duration, s.

    Returns
    -------
    ndarray, shape (3,) or (..., 3)
        ``[dx, dy, dtheta]`` in the body frame of the starting pose, metres and radians (dtheta not wrapped, so
        that a long interval keeps its full turn).
    """
    if all(isinstance(v, (int, float)) for v in (vx, vy, omega, dt)):
        return _integrate_twist_one(float(vx), float(vy), float(omega), float(dt))
    vx, vy, omega, dt = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (vx, vy, omega, dt)))
    phi = omega * dt
    small = np.abs(phi) < 1e-6
    safe_phi = np.where(small, 1.0, phi)
    # Taylor series below 1e-6 rad keep full precision where sin(phi)/phi would cancel.
    a = np.where(small, 1.0 - phi**2 / 6.0, np.sin(safe_phi) / safe_phi)
    b = np.where(small, phi / 2.0 - phi**3 / 24.0, (1.0 - np.cos(safe_phi)) / safe_phi)
    dx = (a * vx - b * vy) * dt
    dy = (b * vx + a * vy) * dt
    return np.stack([dx, dy, phi], axis=-1)


def _integrate_twist_one(vx: float, vy: float, omega: float, dt: float) -> np.ndarray:
    """:func:`integrate_twist` for plain floats with the math module (the per-message odometry path)."""
    phi = omega * dt
    if abs(phi) < 1e-6:
        a, b = 1.0 - phi**2 / 6.0, phi / 2.0 - phi**3 / 24.0
    else:
        a, b = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
    return np.array([(a * vx - b * vy) * dt, (b * vx + a * vy) * dt, phi])


def twist_from_displacement(
    dx: float | np.ndarray, dy: float | np.ndarray, dtheta: float | np.ndarray, dt: float | np.ndarray
) -> np.ndarray:
    """The constant body-frame twist whose arc over ``dt`` seconds is a displacement: inverts :func:`integrate_twist`.

    ``omega = dtheta / dt`` and ``[vx, vy] = V(dtheta)^-1 [dx, dy] / dt`` with the SE(2) left Jacobian ``V`` of
    :func:`integrate_twist`, ``V^-1 = [[a, b], [-b, a]] / (a^2 + b^2)`` for ``a = sin(phi)/phi``,
    ``b = (1 - cos(phi))/phi`` (the same Taylor series below 1e-6 rad), so that
    ``integrate_twist(*twist_from_displacement(dx, dy, dtheta, dt), dt)`` gives ``[dx, dy, dtheta]`` back to
    rounding.

    Parameters
    ----------
    dx, dy : float or ndarray
        Displacement in the body frame of the starting pose, metres.
    dtheta : float or ndarray
        Heading change, radians, with ``|dtheta| < 2 pi`` (a whole turn has no unique arc).
    dt : float or ndarray
        Duration, seconds, positive.

    Returns
    -------
    ndarray, shape (3,) or (..., 3)
        ``[vx, vy, omega]``: m/s, m/s, rad/s.

    Raises
    ------
    ValueError
        If a ``dt`` is not positive and finite, or a ``|dtheta|`` is 2 pi or more.
    """
    dx, dy, phi, dt = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (dx, dy, dtheta, dt)))
    if not np.all(np.isfinite(dt) & (dt > 0.0)):
        raise ValueError(f"dt must be positive and finite seconds, got {dt[~(np.isfinite(dt) & (dt > 0.0))]}")
    if not np.all(np.abs(phi) < TWO_PI):
        raise ValueError(f"|dtheta| must be below 2 pi rad (a whole turn has no unique arc), got {np.abs(phi).max()}")
    small = np.abs(phi) < 1e-6
    safe_phi = np.where(small, 1.0, phi)
    a = np.where(small, 1.0 - phi**2 / 6.0, np.sin(safe_phi) / safe_phi)
    b = np.where(small, phi / 2.0 - phi**3 / 24.0, (1.0 - np.cos(safe_phi)) / safe_phi)
    scale = 1.0 / ((a * a + b * b) * dt)
    return np.stack([(a * dx + b * dy) * scale, (a * dy - b * dx) * scale, phi / dt], axis=-1)


def rotation_matrix(theta: float) -> np.ndarray:
    """2x2 rotation matrix of angle ``theta`` (radians)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def circular_mean(angles: npt.ArrayLike, weights: npt.ArrayLike | None = None) -> float:
    """Weighted circular mean of angles.

    Parameters
    ----------
    angles : ndarray, shape (N,)
        Radians.
    weights : ndarray, shape (N,), optional
        Non-negative weights; uniform when omitted.

    Returns
    -------
    float
        The mean direction in ``[-pi, pi)``.
    """
    angles = np.asarray(angles, dtype=float)
    w = np.ones_like(angles) if weights is None else np.asarray(weights, dtype=float)
    return wrap_angle(np.arctan2(np.sum(w * np.sin(angles)), np.sum(w * np.cos(angles))))


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a rotation by ``yaw`` radians about z: ``(0, 0, sin(yaw / 2), cos(yaw / 2))``."""
    half = 0.5 * float(yaw)
    return 0.0, 0.0, math.sin(half), math.cos(half)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """The rotation about z (ZYX Euler yaw) of a quaternion, in ``[-pi, pi)`` radians.

    Scale- and sign-invariant: the quaternion need not be normalised, and ``q`` and ``-q`` give one yaw.

    Raises
    ------
    ValueError
        If a component is not finite or the quaternion is zero, so that no heading is defined.
    """
    x, y, z, w = float(x), float(y), float(z), float(w)
    if not all(math.isfinite(v) for v in (x, y, z, w)):
        raise ValueError(f"quaternion has a non-finite component: ({x}, {y}, {z}, {w})")
    if x * x + y * y + z * z + w * w < 1e-12:
        raise ValueError("quaternion is zero: no orientation is defined")
    return wrap_angle(math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


PLANAR_COVARIANCE_INDICES = (0, 1, 5)
"""Rows and columns of x, y and yaw in a 6x6 pose covariance over ``(x, y, z, roll, pitch, yaw)``."""


def planar_covariance_to_6x6(covariance: npt.ArrayLike) -> list[float]:
    """A 3x3 covariance over ``(x, y, yaw)`` as the 36 row-major entries of a 6x6 pose covariance (list of float).

    Zero outside the rows and columns of x, y and yaw (:data:`PLANAR_COVARIANCE_INDICES`).
    """
    covariance = np.asarray(covariance, dtype=float)
    if covariance.shape != (3, 3):
        raise ValueError(f"expected a 3x3 covariance over (x, y, yaw), got shape {covariance.shape}")
    full = np.zeros((6, 6))
    full[np.ix_(PLANAR_COVARIANCE_INDICES, PLANAR_COVARIANCE_INDICES)] = covariance
    return full.ravel().tolist()


def planar_covariance_from_6x6(values: npt.ArrayLike) -> np.ndarray:
    """The 3x3 covariance over ``(x, y, yaw)`` inside 36 row-major 6x6 pose covariance entries, ``(3, 3)``."""
    full = np.asarray(values, dtype=float)
    if full.size != 36:
        raise ValueError(f"expected 36 covariance entries (6x6), got {full.size}")
    return full.reshape(6, 6)[np.ix_(PLANAR_COVARIANCE_INDICES, PLANAR_COVARIANCE_INDICES)].copy()
