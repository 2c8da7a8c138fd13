"""From stamped VESC twists to filter odometry: the one path from odometry messages into the filter.

The VESC driver publishes the car's body-frame twist (``vx``, ``vy`` in m/s, ``omega`` in rad/s) at about 50 Hz.
:class:`TwistIntegrator` turns each message into the body-frame displacement ``[dx, dy, dtheta]`` since the
previous message by integrating that message's twist exactly (an arc, :func:`localization.geometry.integrate_twist`)
over the time between the two stamps, and guards the stream against the faults a long run meets: a repeated or
backward stamp (a bag loop, a simulator reset), a gap (dropped messages) and non-finite values. Faults give a
warning string for the caller to log and never an exception or a NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from localization.geometry import integrate_twist

DEFAULT_MAX_DT = 0.5


@dataclass(frozen=True, eq=False)
class OdometryStep:
    """The result of one twist message.

    Attributes
    ----------
    odometry : ndarray, shape (3,), or None
        ``[dx, dy, dtheta]`` in the body frame of the pose at the previous stamp, metres and radians (read-only);
        None when this message yields no motion update.
    warning : str or None
        What went wrong with this message, for the caller to log; None when nothing did.
    """

    odometry: np.ndarray | None
    warning: str | None


class TwistIntegrator:
    """Integrate a stream of stamped body-frame twists into per-message odometry steps.

    Rules of :meth:`step`, for a message at ``stamp`` after one at ``previous``:

    - first message (or first after :meth:`reset`): no odometry, no warning; the stamp is remembered.
    - ``dt = stamp - previous <= 0`` (repeated or backward stamp): no odometry, a warning with both stamps, and
      integration restarts from the new stamp.
    - ``dt > max_dt`` (a gap): the twist is integrated over ``max_dt`` only, with a warning naming the gap.
    - a non-finite stamp or twist: no odometry, a warning, and the previous stamp is kept so that the next good
      message covers the gap.
    - otherwise: the message's twist integrated over ``dt``.

    :meth:`advance` extrapolates the latest twist up to a later time (a scan's stamp), so that the particles are
    where the car is when the scan was taken even if the odometry message just before it is still on its way. A
    message stamped within the stretch already extrapolated is then late, not wrong: it yields no odometry and no
    warning, and its twist becomes the one extrapolated next.

    Parameters
    ----------
    max_dt : float, optional
        Longest interval, seconds, that one message's twist is integrated over.

    Raises
    ------
    ValueError
        If ``max_dt`` is not a positive finite number.
    """

    def __init__(self, max_dt: float = DEFAULT_MAX_DT) -> None:
        max_dt = float(max_dt)
        if not (math.isfinite(max_dt) and max_dt > 0.0):
            raise ValueError(f"max_dt must be a positive finite number of seconds, got {max_dt!r}")
        self.max_dt = max_dt
        self._previous_stamp: float | None = None
        self._message_stamp: float | None = None  # latest message's stamp; _previous_stamp may be ahead (advance)
        self._twist: tuple[float, float, float] | None = None

    @property
    def previous_stamp(self) -> float | None:
        """Stamp (s) of the last message integrated from, or None before the first one."""
        return self._previous_stamp

    def reset(self) -> None:
        """Forget the previous stamp: the next message starts the stream again."""
        self._previous_stamp = self._message_stamp = self._twist = None

    def advance(self, stamp: float) -> OdometryStep:
        """Integrate the latest message's twist from where integration stands up to ``stamp`` (seconds).

        Returns
        -------
        OdometryStep
            The extrapolated displacement, or None (no message yet, ``stamp`` not ahead, or not finite); never a
            warning. Extrapolation covers at most ``max_dt``.
        """
        previous = self._previous_stamp
        if previous is None or self._twist is None or not math.isfinite(stamp) or stamp <= previous:
            return OdometryStep(None, None)
        dt = min(stamp - previous, self.max_dt)
        self._previous_stamp = stamp
        odometry = integrate_twist(*self._twist, dt)
        odometry.flags.writeable = False
        return OdometryStep(odometry, None)

    def step(self, stamp: float, vx: float, vy: float, omega: float) -> OdometryStep:
        """Turn one twist message into an odometry step.

        Parameters
        ----------
        stamp : float
            Message time, seconds (any epoch, the same for the whole stream).
        vx, vy : float
            Body-frame linear velocity, m/s.
        omega : float
            Yaw rate, rad/s.

        Returns
        -------
        OdometryStep
            The displacement since the previous message (or None) and a warning (or None).
        """
        try:
            values = tuple(float(v) for v in (stamp, vx, vy, omega))
        except (TypeError, ValueError):
            values = None
        if values is None or not all(math.isfinite(v) for v in values):
            return OdometryStep(
                None,
                f"ignored an odometry message with a non-finite or non-numeric stamp or twist "
                f"(stamp={stamp!r}, vx={vx!r}, vy={vy!r}, omega={omega!r}); keeping the previous stamp",
            )
        stamp, vx, vy, omega = values
        previous = self._previous_stamp
        late = previous is not None and self._message_stamp is not None and self._message_stamp < stamp <= previous
        if previous is None or late:
            # The first message; or one whose stretch advance() has already extrapolated.
            self._previous_stamp = stamp if previous is None else previous
            self._message_stamp, self._twist = stamp, (vx, vy, omega)
            return OdometryStep(None, None)
        self._message_stamp, self._twist = stamp, (vx, vy, omega)
        dt = stamp - previous
        if dt <= 0.0:
            self._previous_stamp = stamp
            return OdometryStep(
                None,
                f"odometry stamp {stamp:.6f} s is not after the previous stamp {previous:.6f} s "
                f"(dt = {dt:.6f} s, a bag loop or a reset?); restarting integration from the new stamp",
            )
        warning = None
        if dt > self.max_dt:
            warning = (
                f"gap of {dt:.6f} s in odometry (previous stamp {previous:.6f} s, this stamp {stamp:.6f} s) "
                f"exceeds max_dt = {self.max_dt:.6f} s; integrating over {self.max_dt:.6f} s only"
            )
            dt = self.max_dt
        self._previous_stamp = stamp
        odometry = integrate_twist(vx, vy, omega, dt)
        odometry.flags.writeable = False
        return OdometryStep(odometry, warning)
