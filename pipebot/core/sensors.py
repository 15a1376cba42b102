"""Sensor measurement models: ultrasonic ranger, wheel encoders, rate gyro (DESIGN section 6).

The ranger turns a geometric distance (from :mod:`pipebot.core.ultrasonic`) into what the module
reports. An ultrasonic ranger measures the echo's time of flight ``tof = 2 d / c_medium`` and
converts it with the speed of sound it assumes, ``reading = tof * c_assumed / 2``; so
``reading = d * c_assumed / c_medium``. An HC-SR04's ``t/58`` formula assumes air (~343 m/s): in
water (~1482 m/s) it reads ~4.3x short. A mission in water without an explicit assumed speed uses a
generic sonar calibrated for water (reading = distance), as the planner warns. The maximum range is
the module's time-out, in reported metres; in geometric metres it is ``max_range * c_medium /
c_assumed``.

Faults per reading, in this order: a dropout (no echo: the maximum range) with probability
``dropout_prob``; a spurious echo (uniform over the working range) with ``spurious_prob``; otherwise
the noiseless reading plus Gaussian noise, quantised to ``resolution_m`` and clipped to
``[min_range_m, max_range_m]``. "No echo" readings carry no noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["EncoderModel", "GyroModel", "RangerModel", "rate_period_ticks"]


def rate_period_ticks(rate_hz: float, dt_s: float) -> int:
    """Whole number of ``dt_s`` ticks between readings of a sensor limited to ``rate_hz``.

    The period is rounded up, so the sensor never runs faster than its limit (an HC-SR04 at 16 Hz on
    a 200 Hz loop reads every 13th tick, 15.4 Hz).
    """
    if rate_hz <= 0 or dt_s <= 0:
        raise ValueError(f"rate_hz and dt_s must be > 0, got {rate_hz}, {dt_s}")
    return max(1, math.ceil(1.0 / (rate_hz * dt_s) - 1e-9))


@dataclass(frozen=True)
class RangerModel:
    """Measurement model of one ultrasonic ranger (see the module docstring).

    All ranges in reported metres except ``distance_m`` arguments, which are geometric.
    """

    min_range_m: float = 0.02
    max_range_m: float = 4.0
    resolution_m: float = 0.003
    noise_std_m: float = 0.01
    dropout_prob: float = 0.0
    spurious_prob: float = 0.0
    rate_hz: float = 16.0
    medium_sound_speed_m_per_s: float = 343.0
    assumed_sound_speed_m_per_s: float = 343.0

    def __post_init__(self):
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError(
                f"need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}"
            )
        for name in ("resolution_m", "noise_std_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("dropout_prob", "spurious_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.rate_hz <= 0 or self.medium_sound_speed_m_per_s <= 0 or self.assumed_sound_speed_m_per_s <= 0:
            raise ValueError("rate_hz and the speeds of sound must be > 0")

    @classmethod
    def from_config(cls, ultrasonic, sensors, *, dropout_prob: float = 0.0,
                    spurious_prob: float = 0.0) -> RangerModel:
        """From a mission's ``Ultrasonic`` entry and its ``Sensors`` section (medium, speed of sound).

        ``dropout_prob`` and ``spurious_prob`` come from the scenario's faults.
        """
        c_medium = sensors.medium_sound_speed_m_per_s
        c_assumed = ultrasonic.assumed_sound_speed_m_per_s or c_medium
        return cls(
            min_range_m=ultrasonic.min_range_m,
            max_range_m=ultrasonic.max_range_m,
            resolution_m=ultrasonic.resolution_m,
            noise_std_m=ultrasonic.noise_std_m,
            dropout_prob=dropout_prob,
            spurious_prob=spurious_prob,
            rate_hz=ultrasonic.rate_hz,
            medium_sound_speed_m_per_s=c_medium,
            assumed_sound_speed_m_per_s=c_assumed,
        )

    @property
    def reading_per_metre(self) -> float:
        """Reported metres per geometric metre, ``c_assumed / c_medium``."""
        return self.assumed_sound_speed_m_per_s / self.medium_sound_speed_m_per_s

    @property
    def geometric_max_range_m(self) -> float:
        """The time-out as a geometric distance [m]."""
        return self.max_range_m / self.reading_per_metre

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def noiseless(self, distance_m) -> np.ndarray:
        """Reading without noise for geometric echo distances (``inf`` or beyond reach: no echo)."""
        d = np.asarray(distance_m, dtype=float) * self.reading_per_metre
        out = np.where(np.isfinite(d) & (d < self.max_range_m), d, self.max_range_m)
        return np.maximum(out, self.min_range_m)

    def measure(self, distance_m, *, rng: np.random.Generator) -> np.ndarray:
        """Simulated readings [reported m] for geometric echo distances ``distance_m``.

        Parameters
        ----------
        distance_m : array_like
            Distance to the first echo (``inf`` or at least the reach: no echo), geometric metres.
        rng : numpy.random.Generator
            Source of noise, dropouts and spurious echoes.
        """
        clean = np.atleast_1d(self.noiseless(distance_m))
        n = clean.shape
        no_echo = clean >= self.max_range_m
        z = clean + self.noise_std_m * rng.standard_normal(n)
        u = rng.random(n)
        spurious = rng.uniform(self.min_range_m, self.max_range_m, n)
        z = np.where(u < self.spurious_prob, spurious, z)
        dropout = rng.random(n) < self.dropout_prob
        if self.resolution_m > 0:
            z = np.round(z / self.resolution_m) * self.resolution_m
        z = np.clip(z, self.min_range_m, self.max_range_m)
        z = np.where((no_echo & (u >= self.spurious_prob)) | dropout, self.max_range_m, z)
        return z


@dataclass(frozen=True)
class EncoderModel:
    """Quadrature wheel encoders: whole counts of wheel rotation, distance from counts.

    A wheel that slips turns without the robot moving as far: its counts show the wheel's rotation,
    not the distance, and the difference is odometry error (the simulator supplies wheel angles).
    """

    counts_per_rev: int = 1920
    wheel_radius_m: float = 0.04

    def __post_init__(self):
        if self.counts_per_rev <= 0 or self.wheel_radius_m <= 0:
            raise ValueError("counts_per_rev and wheel_radius_m must be > 0")

    @property
    def metres_per_count(self) -> float:
        """Distance rolled per count, ``2 pi R / counts_per_rev`` [m]."""
        return 2.0 * math.pi * self.wheel_radius_m / self.counts_per_rev

    def counts(self, wheel_angle_rad) -> np.ndarray:
        """Cumulative counts for wheel angles (floor: a count when a line is passed)."""
        return np.floor(np.asarray(wheel_angle_rad, dtype=float) * self.counts_per_rev / (2.0 * math.pi)).astype(np.int64)

    def distance_m(self, counts) -> np.ndarray:
        """Distance rolled for counts (per wheel)."""
        return np.asarray(counts, dtype=float) * self.metres_per_count

    def odometry_m(self, counts_before, counts_after) -> float:
        """Centreline distance between two readings: the mean over the wheels.

        With wheels at 120 deg the mean of their arc lengths in a bend is the centreline's
        (``sum cos(beta_i) = 0``).
        """
        delta = np.asarray(counts_after, dtype=np.int64) - np.asarray(counts_before, dtype=np.int64)
        return float(np.mean(delta)) * self.metres_per_count


@dataclass(frozen=True)
class GyroModel:
    """Rate gyro: true rate plus a constant bias and white noise per sample."""

    noise_std_rad_per_s: float = 0.002
    bias_rad_per_s: float = 0.0005
    rate_hz: float = 200.0

    def __post_init__(self):
        if self.noise_std_rad_per_s < 0 or self.rate_hz <= 0:
            raise ValueError("noise_std_rad_per_s must be >= 0 and rate_hz > 0")

    @classmethod
    def from_config(cls, gyro) -> GyroModel:
        return cls(gyro.noise_std_rad_per_s, gyro.bias_rad_per_s, gyro.rate_hz)

    def measure(self, rate_rad_per_s, *, rng: np.random.Generator) -> np.ndarray:
        """Measured rates for true rates ``rate_rad_per_s`` (any shape)."""
        r = np.asarray(rate_rad_per_s, dtype=float)
        return r + self.bias_rad_per_s + self.noise_std_rad_per_s * rng.standard_normal(r.shape)
