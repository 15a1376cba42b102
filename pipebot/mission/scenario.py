"""The simulated world: initial state, truth perturbations, faults, limits."""

from __future__ import annotations

from pydantic import Field

from pipebot.mission.base import Config


class Kidnap(Config):
    at_time_s: float = Field(gt=0, description="When the robot is moved [s].")
    to_s_m: float = Field(ge=0, description="Arc length it is moved to [m].")


class Scenario(Config):
    duration_limit_s: float | None = Field(
        None, gt=0, description="Stop at this simulated time [s]; omitted: 3x the planned duration."
    )
    initial_phi_deg: float = Field(0.0, ge=-45, le=45, description="Initial rotation about y [deg].")
    initial_psi_deg: float = Field(0.0, ge=-45, le=45, description="Initial rotation about z [deg].")
    start_s_m: float = Field(0.0, ge=0, description="True start position along the route [m].")
    map_length_error_frac: float = Field(
        0.0, ge=0, le=0.5, description="Truth piece lengths differ from the map by up to this fraction."
    )
    dropout_prob: float = Field(0.0, ge=0, le=1, description="Ranger dropout probability per reading.")
    spurious_prob: float = Field(0.0, ge=0, le=1, description="Probability of a spurious echo.")
    slip_burst_rate_per_m: float = Field(0.0, ge=0, description="Wheel-slip bursts per metre.")
    kidnap: Kidnap | None = Field(None, description="Move the robot without telling it.")
    battery_capacity_wh: float | None = Field(
        None, gt=0, description="Override the robot's battery capacity [Wh]."
    )
