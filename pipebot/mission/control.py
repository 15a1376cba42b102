"""Controller settings: phase 1 (LQR + wheel PID), phase 2 (VVA + error check), rates, stop."""

from __future__ import annotations

from pydantic import Field

from pipebot.mission.base import Config


class LqrWeights(Config):
    """LQR weights by Bryson's rule: Q = diag(1/x_max^2), R = I/F_max^2."""

    max_angle_deg: float = Field(2.0, gt=0, description="Acceptable |phi|, |psi| [deg].")
    max_rate_deg_per_s: float = Field(5.0, gt=0, description="Acceptable angle rates [deg/s].")
    max_wheel_force_n: float = Field(15.0, gt=0, description="Acceptable corrective wheel force [N].")


class Pid(Config):
    """Wheel speed PID (output: motor voltage per wheel-speed error in rad/s)."""

    kp_v_per_rad_per_s: float = Field(1.0, ge=0, description="Proportional gain [V s/rad].")
    ki_v_per_rad: float = Field(10.0, ge=0, description="Integral gain [V/rad].")
    kd_v_s2_per_rad: float = Field(0.0, ge=0, description="Derivative gain [V s^2/rad].")
    derivative_filter_hz: float = Field(20.0, gt=0, description="Derivative low-pass cutoff [Hz].")


class Controller(Config):
    speed_m_per_s: float = Field(0.1, gt=0, le=2.0, description="Cruise speed on straights [m/s].")
    bend_speed_m_per_s: float | None = Field(
        None, gt=0, description="Centreline speed in phase 2 [m/s]; omitted: the cruise speed."
    )
    standoff_m: float = Field(
        0.3556, ge=0, description="Stop this far before the route's end [m] (paper: ~14 in)."
    )
    lqr: LqrWeights = Field(default_factory=LqrWeights, description="Phase 1 stabilizer weights.")
    pid: Pid = Field(default_factory=Pid, description="Wheel speed loops.")
    vva: bool = Field(True, description="Variable velocity allocation in phase 2 (off: equal speeds).")
    error_check_tolerance_deg: float = Field(
        5.0, gt=0, description="Phase 2 ends when the measured rotation is within this of phi_d [deg]."
    )
    pid_rate_hz: float = Field(200.0, gt=0, description="Wheel PID loop rate [Hz].")
    lqr_rate_hz: float = Field(50.0, gt=0, description="LQR loop rate [Hz].")
