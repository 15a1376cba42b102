"""The robot: body, arms, wheels, motors, battery. Defaults are the paper's robot as far as known.

Sources (see ``docs/models.md`` and ``research/parameters.md``): S1 = SmartCrawler (Sensors 2022),
S19 = PVC Sch 40 dimensions, S20 = Pololu 37D gearmotor; values marked *default* are engineering
defaults derived from physics, not the paper's own numbers.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from pipebot.mission.base import Config


class Motor(Config):
    """DC gear motor driving one wheel (default: 12 V class with encoder, *default* after S20)."""

    voltage_max_v: float = Field(12.0, gt=0, description="Battery voltage available to the motor [V].")
    torque_constant_nm_per_a: float = Field(
        0.0191, gt=0, description="Motor-side torque constant k_t [N m/A] (= back-EMF constant)."
    )
    resistance_ohm: float = Field(2.4, gt=0, description="Armature resistance [ohm].")
    gear_ratio: float = Field(30.0, gt=0, description="Gear reduction, motor turns per wheel turn.")
    gear_efficiency: float = Field(0.8, gt=0, le=1, description="Gearbox efficiency.")
    rotor_inertia_kg_m2: float = Field(
        1.0e-6, gt=0, description="Rotor inertia on the motor side [kg m^2]."
    )
    viscous_friction_nm_s_per_rad: float = Field(
        1.0e-6, ge=0, description="Viscous friction on the motor side [N m s/rad]."
    )
    encoder_counts_per_rev: int = Field(
        1920, gt=0, description="Encoder counts per wheel revolution (64 CPR x gear ratio 30)."
    )


class Robot(Config):
    """A three-arm wall-press robot (paper Sec. II, Fig. 2). Size adjustable within its diameter range."""

    name: str = Field("smartcrawler-default", description="Preset name, for reports.")
    mass_kg: float = Field(2.0, gt=0, le=200, description="Robot mass m [kg] (*default*).")
    inertia_yy_kg_m2: float = Field(0.015, gt=0, description="I_yy about the pitch axis [kg m^2].")
    inertia_zz_kg_m2: float = Field(0.015, gt=0, description="I_zz about the yaw axis [kg m^2].")
    body_length_m: float = Field(0.30, gt=0, le=5, description="Length of the body along x [m].")
    hub_radius_m: float = Field(0.03, gt=0, description="Radius of the central body [m].")
    arm_length_m: float = Field(0.22, gt=0, description="Arm length L [m] (*default*).")
    wheel_radius_m: float = Field(0.04, gt=0, description="Wheel radius R [m] (*default*).")
    wheel_width_m: float = Field(0.02, gt=0, description="Wheel width [m].")
    min_pipe_diameter_m: float = Field(
        0.2286, gt=0, description="Smallest inner diameter the arms adapt to [m] (9 in, S1)."
    )
    max_pipe_diameter_m: float = Field(
        0.5588, gt=0, description="Largest inner diameter the arms adapt to [m] (22 in, S1)."
    )
    min_bend_radius_d: float = Field(
        1.0, gt=0, description="Smallest elbow centreline radius it can pass, as x D."
    )
    spring_stiffness_n_per_m: float = Field(
        1500.0, gt=0, description="Arm spring stiffness k [N/m] (*default*)."
    )
    spring_normal_force_n: float = Field(
        35.0, gt=0, description="Wheel normal force from the arm spring at nominal size [N]."
    )
    friction_coefficient: float = Field(
        0.5, gt=0, le=2, description="Wheel-wall friction coefficient mu (*default*, wet PVC)."
    )
    drag_coefficient: float = Field(1.1, gt=0, description="Drag coefficient C_d (S18 ~ flat disk).")
    frontal_area_m2: float = Field(0.015, gt=0, description="Frontal area A [m^2] (*default*).")
    battery_capacity_wh: float = Field(50.0, gt=0, description="Usable battery energy [Wh].")
    hotel_power_w: float = Field(1.5, ge=0, description="Electronics power draw [W].")
    motor: Motor = Field(default_factory=Motor, description="Wheel motors (three identical).")

    @model_validator(mode="after")
    def _range(self):
        if self.min_pipe_diameter_m >= self.max_pipe_diameter_m:
            raise ValueError("min_pipe_diameter_m must be smaller than max_pipe_diameter_m")
        return self

    @property
    def traction_limit_n(self) -> float:
        """Total axial traction of three wheels before they slip, 3 mu N [N]."""
        return 3.0 * self.friction_coefficient * self.spring_normal_force_n

    @property
    def wheel_stall_torque_nm(self) -> float:
        """Stall torque at the wheel at full voltage [N m]."""
        m = self.motor
        return m.torque_constant_nm_per_a * m.voltage_max_v / m.resistance_ohm * m.gear_ratio * m.gear_efficiency

    @property
    def wheel_no_load_speed_rad_per_s(self) -> float:
        """No-load wheel speed at full voltage [rad/s]."""
        m = self.motor
        return m.voltage_max_v / m.torque_constant_nm_per_a / m.gear_ratio
