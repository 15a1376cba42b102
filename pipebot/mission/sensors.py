"""Sensors: ultrasonic rangers (HC-SR04 default, S14), wheel encoders, gyro.

Rangers are modelled in ``pipebot.core.ultrasonic`` (beam casting into the pipe geometry) and
``pipebot.core.sensors`` (noise, resolution, dropouts, spurious echoes, rate, speed of sound); see
``docs/localization.md``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pipebot.mission.base import Config
from pipebot.units import SPEED_OF_SOUND_AIR_M_PER_S, SPEED_OF_SOUND_WATER_M_PER_S

HC_SR04_MAX_RATE_HZ = 16.0  # >= 60 ms between triggers (datasheet S14)


class Ultrasonic(Config):
    """An ultrasonic ranger (HC-SR04 defaults, datasheet S14) and where it sits on the robot."""

    name: str = Field("front", description="Sensor name.")
    model: Literal["hc-sr04", "generic"] = Field(
        "hc-sr04",
        description="Sensor model: 'hc-sr04' (in-air module, <= 16 Hz) or 'generic' sonar.",
    )
    mount_x_m: float = Field(0.15, description="Mount position ahead of the robot centre along x [m].")
    mount_y_m: float = Field(0.0, description="Mount position to the left of the robot centre [m].")
    mount_z_m: float = Field(0.0, description="Mount position above the robot centre [m].")
    mount_yaw_deg: float = Field(0.0, ge=-180, le=180, description="Beam yaw from the robot's x axis [deg].")
    mount_pitch_deg: float = Field(0.0, ge=-90, le=90, description="Beam pitch from the x axis [deg].")
    cone_deg: float = Field(15.0, gt=0, lt=180, description="Full beam cone angle [deg].")
    min_range_m: float = Field(0.02, ge=0, description="Minimum range (closer echoes read this) [m].")
    max_range_m: float = Field(4.0, gt=0, le=50, description="Maximum range; no echo reads this [m].")
    resolution_m: float = Field(0.003, ge=0, description="Range resolution (quantisation step) [m].")
    rate_hz: float = Field(16.0, gt=0, le=100.0, description="Measurement rate [Hz] (HC-SR04: <= 16).")
    noise_std_m: float = Field(0.01, ge=0, description="Gaussian range noise [m].")
    incidence_limit_deg: float = Field(
        35.0,
        gt=0,
        lt=90,
        description="Specular echo rule: a surface echoes only where the beam meets it within this "
        "angle of its normal [deg]. 35 lets a 90 deg elbow's outer wall echo while the pipe wall at "
        "grazing angles and shallow elbows do not (docs/localization.md).",
    )
    assumed_sound_speed_m_per_s: float | None = Field(
        None,
        gt=0,
        description="Speed of sound the sensor converts time of flight with [m/s]. Omitted: that of "
        "the medium (a sensor calibrated for it). 343 in water reads ~4.3x short.",
    )

    @model_validator(mode="after")
    def _limits(self):
        if self.min_range_m >= self.max_range_m:
            raise ValueError("min_range_m must be smaller than max_range_m")
        if self.model == "hc-sr04" and self.rate_hz > HC_SR04_MAX_RATE_HZ:
            raise ValueError(f"an hc-sr04 measures at most {HC_SR04_MAX_RATE_HZ:g} times a second")
        return self


class Encoders(Config):
    counts_per_rev: int = Field(1920, gt=0, description="Encoder counts per wheel revolution.")


class Gyro(Config):
    noise_std_rad_per_s: float = Field(0.002, ge=0, description="White rate noise per sample [rad/s].")
    bias_rad_per_s: float = Field(0.0005, description="Constant rate bias [rad/s].")
    rate_hz: float = Field(200.0, gt=0, description="Sample rate [Hz].")


class Sensors(Config):
    medium: Literal["air", "water"] = Field(
        "water", description="Medium the sound travels in: sets the speed of sound."
    )
    sound_speed_m_per_s: float | None = Field(
        None,
        gt=0,
        description="Speed of sound in the medium [m/s]. Omitted: 343 in air, 1482 in water (20 degC).",
    )
    ultrasonic: list[Ultrasonic] = Field(
        default_factory=lambda: [Ultrasonic()], description="Ultrasonic rangers."
    )
    encoders: Encoders = Field(default_factory=Encoders, description="Wheel encoders.")
    gyro: Gyro = Field(default_factory=Gyro, description="Rate gyro.")

    @property
    def medium_sound_speed_m_per_s(self) -> float:
        """Speed of sound in the medium [m/s]."""
        if self.sound_speed_m_per_s is not None:
            return self.sound_speed_m_per_s
        return SPEED_OF_SOUND_AIR_M_PER_S if self.medium == "air" else SPEED_OF_SOUND_WATER_M_PER_S

    @model_validator(mode="after")
    def _unique_names(self):
        names = [u.name for u in self.ultrasonic]
        if len(set(names)) != len(names):
            raise ValueError("ultrasonic sensor names must be unique")
        return self
