"""Sensors: ultrasonic rangers (HC-SR04 default, S14), wheel encoders, gyro."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipebot.mission.base import Config


class Ultrasonic(Config):
    """An ultrasonic ranger (HC-SR04 defaults, datasheet S14)."""

    name: str = Field("front", description="Sensor name.")
    model: Literal["hc-sr04", "generic"] = Field("hc-sr04", description="Sensor model.")
    mount_x_m: float = Field(0.15, description="Mount position ahead of the robot centre along x [m].")
    mount_yaw_deg: float = Field(0.0, ge=-180, le=180, description="Beam yaw from the robot's x axis [deg].")
    mount_pitch_deg: float = Field(0.0, ge=-90, le=90, description="Beam pitch from the x axis [deg].")
    cone_deg: float = Field(15.0, gt=0, le=90, description="Full beam cone angle [deg].")
    min_range_m: float = Field(0.02, ge=0, description="Minimum range [m].")
    max_range_m: float = Field(4.0, gt=0, le=50, description="Maximum range [m].")
    resolution_m: float = Field(0.003, ge=0, description="Range resolution [m].")
    rate_hz: float = Field(16.0, gt=0, le=16.0, description="Measurement rate [Hz] (HC-SR04: <= 16).")
    noise_std_m: float = Field(0.01, ge=0, description="Gaussian range noise [m].")
    incidence_limit_deg: float = Field(
        20.0, gt=0, lt=90, description="Echo only from surfaces met within this angle of their normal."
    )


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
    ultrasonic: list[Ultrasonic] = Field(
        default_factory=lambda: [Ultrasonic()], description="Ultrasonic rangers."
    )
    encoders: Encoders = Field(default_factory=Encoders, description="Wheel encoders.")
    gyro: Gyro = Field(default_factory=Gyro, description="Rate gyro.")
