"""Particle filter settings (paper Algorithm 1, DESIGN section 7)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipebot.mission.base import Config


class FilterConfig(Config):
    n_particles: int = Field(1000, ge=10, le=10_000_000, description="Number of particles.")
    init: Literal["known_start", "global"] = Field(
        "known_start", description="Initial belief: at the start, or uniform over the route."
    )
    init_std_m: float = Field(0.05, ge=0, description="Spread of the known-start prior [m].")
    rate_hz: float = Field(16.0, gt=0, description="Filter update rate [Hz].")
    odometry_noise_frac: float = Field(
        0.05, ge=0, description="Odometry noise, std as a fraction of the distance travelled."
    )
    scale_std: float = Field(
        0.03, ge=0, description="Prior std of the odometry/map scale state (absorbs length errors)."
    )
    resample_ess_frac: float = Field(0.5, gt=0, le=1, description="Resample when ESS < this x N.")
    recovery: bool = Field(True, description="AMCL-style random-particle injection when lost.")
    alpha_slow: float = Field(0.001, gt=0, lt=1, description="Slow evidence average rate.")
    alpha_fast: float = Field(0.1, gt=0, lt=1, description="Fast evidence average rate.")
    approach_window_m: float = Field(
        0.05, gt=0, description="Half-width of the window before a configuration's switch point [m]."
    )
    switch_probability: float = Field(
        0.8, gt=0, le=1, description="Switch phases when P(inside the approach window) exceeds this."
    )
