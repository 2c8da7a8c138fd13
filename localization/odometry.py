"""From stamped VESC twists to filter odometry: the one path from odometry messages into the filter.

The VESC driver publishes the car's body-frame twist (``vx``, ``vy`` in m/s, ``omega`` in rad/s) at about 50 Hz.
:class:`TwistIntegrator` turns each message into the body-frame displacement ``[dx, dy, dtheta]`` since the
previous message by integrating that message's twist exactly (an arc, :func:`localization.geometry.integrate_twist`)
over the time between the two stamps, and guards the stream against the faults a long run meets: a repeated or
backward stamp (a glitch, a bag loop, a simulator reset), a gap (dropped messages), non-finite values and twists
no car drives. Faults give a warning string for the caller to log and never an exception or a NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from localization.geometry import compose, integrate_twist, inverse

DEFAULT_MAX_DT = 0.5
"""Longest interval, s, one message's twist is integrated over (the VESC publishes at about 50 Hz)."""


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
    - ``stamp <= previous`` (a repeated or backward stamp): no odometry and a warning. The previous stamp is kept,
      so one glitched stamp costs nothing; only when the next message continues after the backward one (a bag
      loop, a simulator reset) does integration restart on the new clock, from the backward stamp.
    - ``dt = stamp - previous > max_dt`` (a gap): the twist is integrated over ``max_dt`` only, with a warning.
    - a non-finite stamp or twist, or a twist faster than ``max_speed`` or ``max_yaw_rate``: no odometry, a
      warning, and the previous stamp is kept so that the next good message covers the gap.
    - otherwise: the message's twist integrated over ``dt``.

    :meth:`advance` extrapolates the latest twist up to a later time (a scan's stamp), so that the particles are
    where the car is when the scan was taken even if the odometry message just before it is still on its way. A
    message stamped within the stretch already extrapolated is then late, not wrong: it yields no warning, and the
    correction that makes that stretch its own twist's rather than the one extrapolated (nothing when the twists
    are the same), so that a node whose odometry queue falls behind its scans loses none of the motion; its twist
    becomes the one extrapolated next. Extrapolation never goes more than ``max_dt`` past
    the newest message, so a scan stamped far ahead cannot make the later messages late.

    Parameters
    ----------
    max_dt : float, optional
        Longest interval, seconds, that one message's twist is integrated over.
    max_speed : float, optional
        Fastest plausible linear speed ``hypot(vx, vy)``, m/s.
    max_yaw_rate : float, optional
        Fastest plausible ``|omega|``, rad/s.

    Raises
    ------
    ValueError
        If a limit is not a positive finite number.
    """

    def __init__(
        self,
        max_dt: float = DEFAULT_MAX_DT,
        max_speed: float = math.inf,
        max_yaw_rate: float = math.inf,
    ) -> None:
        max_dt, max_speed, max_yaw_rate = float(max_dt), float(max_speed), float(max_yaw_rate)
        if not (math.isfinite(max_dt) and max_dt > 0.0):
            raise ValueError(f"max_dt must be a positive finite number of seconds, got {max_dt!r}")
        for name, limit in (("max_speed", max_speed), ("max_yaw_rate", max_yaw_rate)):
            if not limit > 0.0:
                raise ValueError(f"{name} must be a positive number, got {limit!r}")
        self.max_dt, self.max_speed, self.max_yaw_rate = max_dt, max_speed, max_yaw_rate
        self._previous_stamp: float | None = None
        self._message_stamp: float | None = None  # latest message's stamp; _previous_stamp may be ahead (advance)
        self._backward_stamp: float | None = None  # a stamp that went back, until the next message says why
        self._twist: tuple[float, float, float] | None = None

    @property
    def previous_stamp(self) -> float | None:
        """Stamp (s) integration stands at, or None before the first message."""
        return self._previous_stamp

    @property
    def latest_message_stamp(self) -> float | None:
        """Stamp (s) of the newest message integrated or remembered, or None before the first one."""
        return self._message_stamp

    @property
    def pending_backward_stamp(self) -> float | None:
        """Stamp (s) of the latest message, if it went back and no message after it has said why yet."""
        return self._backward_stamp

    def reset(self) -> None:
        """Forget the previous stamp: the next message starts the stream again."""
        self._previous_stamp = self._message_stamp = self._backward_stamp = self._twist = None

    def advance(self, stamp: float) -> OdometryStep:
        """Integrate the latest message's twist from where integration stands up to ``stamp`` (seconds).

        Returns
        -------
        OdometryStep
            The extrapolated displacement, or None (no message yet, ``stamp`` not ahead, or not finite); never a
            warning. Extrapolation stops ``max_dt`` after the newest message.
        """
        previous, latest = self._previous_stamp, self._message_stamp
        if previous is None or latest is None or self._twist is None or not math.isfinite(stamp):
            return OdometryStep(None, None)
        target = min(stamp, latest + self.max_dt)
        if target <= previous:
            return OdometryStep(None, None)
        self._previous_stamp = target
        odometry = integrate_twist(*self._twist, target - previous)
        odometry.flags.writeable = False
        return OdometryStep(odometry, None)

    def _implausible(self, stamp: float, vx: float, vy: float, omega: float) -> str | None:
        """Why this message cannot be used, or None."""
        values = (stamp, vx, vy, omega)
        if not all(math.isfinite(v) for v in values):
            return "a non-finite or non-numeric stamp or twist"
        if math.hypot(vx, vy) > self.max_speed:
            return f"a speed of {math.hypot(vx, vy):.6g} m/s, above max_speed = {self.max_speed:g} m/s"
        if abs(omega) > self.max_yaw_rate:
            return f"a yaw rate of {omega:.6g} rad/s, beyond max_yaw_rate = {self.max_yaw_rate:g} rad/s"
        return None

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
            values = (math.nan,) * 4
        fault = self._implausible(*values)
        if fault is not None:
            return OdometryStep(
                None,
                f"ignored an odometry message with {fault} (stamp={stamp!r}, vx={vx!r}, vy={vy!r}, "
                f"omega={omega!r}); keeping the previous stamp",
            )
        stamp, vx, vy, omega = values
        previous, backward = self._previous_stamp, self._backward_stamp
        self._backward_stamp = None
        late = previous is not None and self._message_stamp is not None and self._message_stamp < stamp <= previous
        if previous is None or late:
            # The first message; or one whose stretch advance() has already extrapolated with the twist before it.
            self._previous_stamp = stamp if previous is None else previous
            correction = None
            if late and self._twist is not None and self._twist != (vx, vy, omega):
                assert previous is not None and self._message_stamp is not None  # what late means
                span = previous - self._message_stamp
                correction = compose(inverse(integrate_twist(*self._twist, span)), integrate_twist(vx, vy, omega, span))
                correction.flags.writeable = False
            self._message_stamp, self._twist = stamp, (vx, vy, omega)
            return OdometryStep(correction, None)
        if stamp <= previous and (backward is None or stamp <= backward):
            self._backward_stamp = stamp
            return OdometryStep(
                None,
                f"odometry stamp {stamp:.6f} s is not after the previous stamp {previous:.6f} s "
                f"(dt = {stamp - previous:.6f} s); ignored it, and integration restarts from it only if the next "
                "message follows it (a bag loop or a reset)",
            )
        restart = stamp <= previous
        if restart:  # this message follows a backward one: the clock really restarted there
            assert backward is not None
            previous = backward
        self._message_stamp, self._twist = stamp, (vx, vy, omega)
        dt = stamp - previous
        warning = f"odometry clock restarted at {previous:.6f} s (a bag loop or a reset)" if restart else None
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
