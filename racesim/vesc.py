"""VESC-like odometry: speed from the wheels, yaw rate from the commanded steering, dead-reckoned pose.

As ``vesc_to_odom`` on the RSS car does, the speed comes from the motor's rotation (so wheel spin and skids show up
as speed the car does not have) and the yaw rate from the *commanded* steering angle through the bicycle model,
``omega = v tan(delta) / L``. The message carries that twist in base_link and the pose dead-reckoned from it in the
odom frame. Noise: proportional on speed, additive on steering, a speed scale error, a steering offset bias,
dropped messages and jittered stamps, all from the generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from localization.geometry import compose, integrate_twist
from racesim.messages import Odometry, ros_stamp


@dataclass(frozen=True)
class VescConfig:
    """Rate and noise of the VESC odometry.

    Attributes
    ----------
    rate_hz : float
        Message rate (the RSS car: about 50 Hz).
    speed_noise : float
        Std of the speed error as a fraction of the speed.
    steering_noise : float
        Std of the additive steering error, rad.
    speed_scale_error : float
        Fractional calibration error of the speed (0.02: reads 2 % fast).
    steering_offset : float
        Constant steering bias, rad.
    drop_probability : float
        Chance that a message is lost.
    stamp_jitter : float
        Std of the stamp's error, s.
    """

    rate_hz: float = 50.0
    speed_noise: float = 0.01
    steering_noise: float = 0.005
    speed_scale_error: float = 0.0
    steering_offset: float = 0.0
    drop_probability: float = 0.0
    stamp_jitter: float = 0.0

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"vesc rate_hz: expected a positive rate, got {self.rate_hz!r}")
        for name in ("speed_noise", "steering_noise", "stamp_jitter"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"vesc {name}: expected a non-negative number, got {getattr(self, name)!r}")
        if not 0 <= self.drop_probability < 1:
            raise ValueError(f"vesc drop_probability: expected a probability in [0, 1), got {self.drop_probability!r}")


class VescOdometry:
    """Turns wheel speed and steering command into odometry messages, dead-reckoning the odom-frame pose.

    Parameters
    ----------
    config : VescConfig
    wheelbase : float
        m.
    rng : numpy.random.Generator
    """

    def __init__(self, config, wheelbase, rng):
        self.config = config
        self.wheelbase = float(wheelbase)
        self.rng = rng
        self.pose = np.zeros(3)
        self._last_time = None

    def reset(self):
        """Restart dead reckoning at the odom origin (the VESC driver restarting)."""
        self.pose = np.zeros(3)
        self._last_time = None

    def measure(self, time, wheel_speed, steering_command, bias=(0.0, 0.0)):
        """Integrate up to ``time`` and return the message, or None when this one is dropped.

        Parameters
        ----------
        time : float
            Simulation time, s.
        wheel_speed : float
            Surface speed of the wheels, m/s.
        steering_command : float
            The servo command, rad.
        bias : tuple of 2 float
            Extra ``(speed scale, steering offset)`` for odometry-bias disturbances.

        Returns
        -------
        Odometry or None
        """
        c = self.config
        draws = self.rng.standard_normal(3)
        dropped = self.rng.random() < c.drop_probability
        speed = wheel_speed * (1.0 + c.speed_scale_error + bias[0]) * (1.0 + c.speed_noise * draws[0])
        steering = steering_command + c.steering_offset + bias[1] + c.steering_noise * draws[1]
        omega = speed * math.tan(steering) / self.wheelbase
        dt = 0.0 if self._last_time is None else time - self._last_time
        self._last_time = time
        if dt > 0:
            self.pose = compose(self.pose, integrate_twist(speed, 0.0, omega, dt))
        if dropped:
            return None
        stamp = ros_stamp(time + c.stamp_jitter * draws[2])
        return Odometry(stamp=stamp, vx=speed, vy=0.0, omega=omega, pose=self.pose.copy())
