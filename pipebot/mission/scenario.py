"""The simulated world: initial state, truth perturbations, faults, limits."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from pipebot.mission.base import Config

#: no pipe joint of the truth world closer than this to a straight piece's end (a cut pipe is not
#: shorter) [m]; the laying length must exceed twice it
JOINT_END_MARGIN_M = 0.3


class Kidnap(Config):
    at_time_s: float = Field(gt=0, description="When the robot is moved [s].")
    to_s_m: float = Field(ge=0, description="Arc length it is moved to [m].")


class MapError(Config):
    """A map that is wrong: a fitting the robot's map has and the pipe does not (as-built drawings
    show a bend that was never laid; the truth has straight pipe of the same length there)."""

    kind: Literal["bend_not_in_pipe"] = Field(description="What is wrong with the map.")
    ct: int = Field(ge=1, description="The mapped fitting, by its CT number (1-based, as `pipebot "
                    "plan` prints it); must be a bend.")


class Disturbances(Config):
    """The truth world's pipe joints, wall traction and turbulent flow (docs/models.md).

    They exist only in the world the robot drives through: its map stays smooth.
    """

    enabled: bool | None = Field(
        None, description="Disturb the truth world. Omitted: on for a route in graph form "
        "('network', as `pipebot import` writes), off for an explicit 'route' (a test rig or lab pipe).")
    joint_spacing_m: float = Field(
        6.0, gt=2 * JOINT_END_MARGIN_M, le=100, description="Laying length of one pipe [m]: a straight longer than this "
        "is laid as pipes joined every this much, the first joint at a random offset (ductile iron "
        "and PVC: 18-20 ft, 5.5-6.1 m; EN 545: 6 m).")
    joint_deflection_deg: float = Field(
        0.5, ge=0, le=5, description="Root-mean-square angle between two neighbouring pipes' axes at a "
        "joint [deg] (pipes laid straight; allowed: PVC 1-2 deg, ductile-iron push-on 3-5 deg). "
        "The pipes next to a fitting lie on the design line.")
    traction_variation_frac: float = Field(
        0.1, ge=0, le=0.5, description="The wall friction of each pipe length (and fitting) is the "
        "robot's friction coefficient times 1 + e, e uniform in +-this [1].")
    turbulence_intensity_frac: float = Field(
        0.04, ge=0, le=0.3, description="Turbulence intensity u'/U: rms of the water speed's "
        "fluctuation over its mean [1] (about 0.16 Re^-1/8: 3-5 % in water mains).")
    turbulence_length_d: float = Field(
        2.0, gt=0, le=100, description="Correlation length of the fluctuation, in pipe diameters of "
        "flow swept past the robot [1].")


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
    map_error: MapError | None = Field(None, description="A fitting on the map that the pipe does not have.")
    battery_capacity_wh: float | None = Field(
        None, gt=0, description="Override the robot's battery capacity [Wh]."
    )
    disturbances: Disturbances = Field(
        default_factory=Disturbances, description="Pipe joints, wall traction varying pipe by pipe and "
        "turbulent flow in the truth world (on by default for a route in graph form)."
    )
