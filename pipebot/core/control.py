"""The two-phase motion controller (paper Sec. III, Eqs. 4-5, Figs. 3-5; DESIGN section 5).

Phase 1, stabilizer-velocity tracking
    An LQR on the linearised rotational dynamics, states ``x = [phi, dphi, psi, dpsi]`` and inputs
    the three wheels' axial forces (Eqs. 2-3 about x = 0), gives ``u = -K x`` (Eq. 4). K is computed
    by :func:`design_lqr` with python-control's ``lqr`` from the robot's parameters and Bryson-rule
    weights (never hard-coded). The correction is allocated over the wheels as forces (zero sum,
    since the moment arms of Eqs. 2-3 sum to zero) and applied as a torque feed-forward on each
    wheel's motor voltage, together with the feed-forward that cancels the gravity bias of Eq. (3)
    (``m g cos(alpha) e``) and the slope's pull. Three wheel-speed PID loops (anti-windup by
    conditional integration, filtered derivative) track the speed of Eq. (5) in rad/s form,
    ``w = v / R``, plus each wheel's share of the rotation the stabilizer is producing, so the
    speed loops and the stabilizer do not fight.
Phase 2, non-straight configurations
    Variable velocity allocation (:func:`vva_speed_ratios`): rigid rolling through a bend of
    centreline radius R_b needs ``v_i = v_c (1 + (r / R_b) cos(beta_i))`` for the wheel at angle
    beta_i from the bend's outer normal, r = D/2. The PID loops track these speeds; the error-check
    module integrates the gyro's rate about the turn axis and completes when the measured rotation
    reaches phi_d, after which the controller is back in phase 1 (Fig. 4).
Stop
    Decelerate to the target position (or to zero speed) and hold it, stabilized by phase 1.

The per-tick law is a plain-float kernel (:func:`controller_tick`) that numba compiles when present.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from pipebot.core.dynamics import C_PHI, C_PSI, njit
from pipebot.mission.control import Controller, LqrWeights
from pipebot.mission.robot import Robot
from pipebot.units import G_M_PER_S2

_CPHI = tuple(float(c) for c in C_PHI)
_CPSI = tuple(float(c) for c in C_PSI)

# ----------------------------------------------------------------------------------------------
# Commands


class Kind(IntEnum):
    """Command kinds understood by the kernel."""

    PHASE1 = 1
    PHASE2 = 2
    STOP = 3


class Cmd(IntEnum):
    """Command vector indices (float64)."""

    KIND = 0
    SPEED = 1  # target speed along the pipe [m/s] (phase 2: centreline speed in the turn)
    UNTIL_S = 2  # end the chunk when the true arc length reaches this [m] (NaN: never)
    STOP_S = 3  # stop target in the controller's position coordinates [m] (NaN: just stop)
    S_EST0 = 4  # controller's position estimate at the chunk's start [m] (NaN: true position)
    PHI_D = 5  # desired rotation of the error check [rad]
    RADIUS = 6  # centreline radius of the turn from the map [m]
    DIAMETER = 7  # pipe diameter from the map [m]
    B_PHI = 8  # turn axis from the map, (phi, psi) components
    B_PSI = 9
    VVA = 10  # 1: variable velocity allocation, 0: equal wheel speeds


N_CMD = len(Cmd)

_TURN_AXES = {"left": (1.0, 0.0), "right": (-1.0, 0.0), "up": (0.0, 1.0), "down": (0.0, -1.0)}


def turn_axis(direction: str) -> tuple[float, float]:
    """Turn axis ``b = t x n`` of a turn toward ``direction`` in (phi, psi) components.

    phi is the rotation about the route's up axis (a left turn is +phi), psi about its right axis
    (an up turn is +psi).
    """
    try:
        return _TURN_AXES[direction]
    except KeyError:
        raise ValueError(f"direction must be one of left, right, up, down; got {direction!r}") from None


@dataclass(frozen=True)
class Phase1:
    """Stabilize and track ``speed_m_per_s`` (paper phase 1). ``until_s_m``: end the chunk there."""

    speed_m_per_s: float
    until_s_m: float | None = None

    def as_array(self) -> np.ndarray:
        c = _blank()
        c[Cmd.KIND] = Kind.PHASE1
        c[Cmd.SPEED] = self.speed_m_per_s
        c[Cmd.UNTIL_S] = np.nan if self.until_s_m is None else self.until_s_m
        return c


@dataclass(frozen=True)
class Phase2:
    """Steer through a configuration from the robot's MAP (a CT entry): VVA + error check.

    ``angle_deg`` is phi_d; ``radius_m`` the centreline radius of the turn (tee branch: D/2);
    ``direction`` left/right/up/down; ``diameter_m`` the pipe diameter there. An entry with no
    turn (``angle_deg`` 0: a tee or cross passed along the run, a reducer) keeps phase 1's law and
    completes at once.
    """

    angle_deg: float
    radius_m: float | None
    direction: str | None
    diameter_m: float
    speed_m_per_s: float
    vva: bool = True
    until_s_m: float | None = None

    @classmethod
    def from_ct(cls, entry, speed_m_per_s: float, *, vva: bool = True) -> Phase2:
        """Phase-2 command for a CT entry (:class:`~pipebot.core.route.CTEntry`) of the map."""
        turning = entry.action.value.startswith("turn")
        return cls(entry.angle_deg if turning else 0.0, entry.radius_m if turning else None,
                   entry.direction if turning else None, entry.diameter_m, speed_m_per_s, vva)

    def as_array(self) -> np.ndarray:
        if self.diameter_m <= 0:
            raise ValueError(f"diameter_m must be > 0, got {self.diameter_m}")
        c = _blank()
        c[Cmd.KIND] = Kind.PHASE2
        c[Cmd.SPEED] = self.speed_m_per_s
        c[Cmd.UNTIL_S] = np.nan if self.until_s_m is None else self.until_s_m
        c[Cmd.DIAMETER] = self.diameter_m
        c[Cmd.VVA] = 1.0 if self.vva else 0.0
        if self.angle_deg > 0:
            if self.radius_m is None or self.radius_m <= 0 or self.direction is None:
                raise ValueError("a turning Phase2 needs radius_m > 0 and a direction")
            c[Cmd.PHI_D] = math.radians(self.angle_deg)
            c[Cmd.RADIUS] = self.radius_m
            c[Cmd.B_PHI], c[Cmd.B_PSI] = turn_axis(self.direction)
        return c


@dataclass(frozen=True)
class Stop:
    """Stop and hold, stabilized. With ``target_s_m``: stop there (controller's coordinates).

    ``s_est_m`` is the controller's position estimate at the chunk's start (odometry carries it
    through the chunk); None means the true position (perfect knowledge). ``speed_m_per_s`` caps
    the approach speed.
    """

    target_s_m: float | None = None
    s_est_m: float | None = None
    speed_m_per_s: float = 0.1

    def as_array(self) -> np.ndarray:
        c = _blank()
        c[Cmd.KIND] = Kind.STOP
        c[Cmd.SPEED] = self.speed_m_per_s
        c[Cmd.STOP_S] = np.nan if self.target_s_m is None else self.target_s_m
        c[Cmd.S_EST0] = np.nan if self.s_est_m is None else self.s_est_m
        return c


def _blank() -> np.ndarray:
    c = np.zeros(N_CMD)
    c[Cmd.UNTIL_S] = np.nan
    c[Cmd.STOP_S] = np.nan
    c[Cmd.S_EST0] = np.nan
    c[Cmd.VVA] = 1.0
    return c


# ----------------------------------------------------------------------------------------------
# Phase 1: LQR design


def effective_inertias(robot: Robot, diameter_m: float) -> tuple[float, float]:
    """Inertias about the phi and psi axes with the rolling wheel drives, I + 1.5 rho^2 J / R^2."""
    if not diameter_m > 0:
        raise ValueError(f"diameter_m must be > 0, got {diameter_m}")
    rho = diameter_m / 2
    jr = robot.wheel_drive_inertia_kg_m2 / robot.wheel_radius_m**2
    return robot.inertia_yy_kg_m2 + 1.5 * rho**2 * jr, robot.inertia_zz_kg_m2 + 1.5 * rho**2 * jr


def linearized_rotation_model(robot: Robot, diameter_m: float) -> tuple[np.ndarray, np.ndarray]:
    """State and input matrices of Eqs. (2)-(3) linearised about x = 0 (paper Sec. III).

    States ``[phi, dphi, psi, dpsi]`` [rad, rad/s]; inputs the three wheels' axial forces [N] with
    moment arms ``rho c_phi,i``, ``rho c_psi,i`` (rho = D/2, symmetric Eq. 3). The inertias include
    the wheel drives' share, ``I + 1.5 rho^2 J / R^2`` (wheels rolling), and the arm springs'
    restoring moment and damping enter the state matrix. The gravity term of Eq. (3) is a constant
    at the linearisation point and is cancelled by feed-forward, so it is not in the model.
    """
    rho = diameter_m / 2
    i_phi, i_psi = effective_inertias(robot, diameter_m)
    k = robot.tilt_stiffness_nm_per_rad
    c = robot.tilt_damping_nm_s_per_rad
    a = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-k / i_phi, -c / i_phi, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, -k / i_psi, -c / i_psi],
    ])
    b = np.zeros((4, 3))
    b[1] = rho * C_PHI / i_phi
    b[3] = rho * C_PSI / i_psi
    return a, b


def bryson_weights(weights: LqrWeights) -> tuple[np.ndarray, np.ndarray]:
    """Bryson's rule: ``Q = diag(1/x_max^2)``, ``R = I / F_max^2`` (symmetric by construction)."""
    ang = math.radians(weights.max_angle_deg)
    rate = math.radians(weights.max_rate_deg_per_s)
    q = np.diag([1 / ang**2, 1 / rate**2, 1 / ang**2, 1 / rate**2])
    r = np.eye(3) / weights.max_wheel_force_n**2
    return q, r


@dataclass(frozen=True)
class LqrDesign:
    """Result of :func:`design_lqr`: the law ``u = -gain @ x`` and what it came from."""

    gain: np.ndarray  # (3, 4) [N/rad, N s/rad]
    state_matrix: np.ndarray  # (4, 4)
    input_matrix: np.ndarray  # (4, 3)
    state_cost: np.ndarray  # (4, 4)
    input_cost: np.ndarray  # (3, 3)
    riccati: np.ndarray  # (4, 4) solution S of the algebraic Riccati equation
    closed_loop_poles: np.ndarray  # (4,) complex [1/s]
    diameter_m: float


def design_lqr(robot: Robot, weights: LqrWeights, diameter_m: float, *,
               state_cost: np.ndarray | None = None, input_cost: np.ndarray | None = None) -> LqrDesign:
    """LQR gain of the phase-1 stabilizer (paper Eq. 4) with python-control.

    Minimises ``J = int x^T Q x + u^T R u dt`` for the model of :func:`linearized_rotation_model`;
    the law is ``u = -K x``. Q and R default to Bryson's rule (:func:`bryson_weights`) and are
    symmetrised before the call (``control.lqr`` rejects a 1e-9 asymmetry). python-control is
    imported here, lazily: it costs about 2 s.

    Raises
    ------
    ValueError
        If a given cost matrix has the wrong shape.
    """
    import control  # noqa: PLC0415 - heavy import, only on the path that needs it

    a, b = linearized_rotation_model(robot, diameter_m)
    q0, r0 = bryson_weights(weights)
    q = q0 if state_cost is None else np.asarray(state_cost, dtype=float)
    r = r0 if input_cost is None else np.asarray(input_cost, dtype=float)
    if q.shape != (4, 4):
        raise ValueError(f"state_cost must have shape (4, 4), got {q.shape}")
    if r.shape != (3, 3):
        raise ValueError(f"input_cost must have shape (3, 3), got {r.shape}")
    q = 0.5 * (q + q.T)
    r = 0.5 * (r + r.T)
    k, s, e = control.lqr(a, b, q, r)
    k = np.asarray(k, dtype=float)
    return LqrDesign(k, a, b, q, r, np.asarray(s, dtype=float), np.asarray(e), float(diameter_m))


# ----------------------------------------------------------------------------------------------
# Phase 2: VVA


def vva_speed_ratios(radius_m: float, diameter_m: float, direction: str) -> np.ndarray:
    """Wheel-speed ratios ``v_i / v_c = 1 + (r / R_b) cos(beta_i)`` for a turn (DESIGN section 4).

    ``cos(beta_i) = c_i . b`` is the cosine of wheel i's angle from the bend's outer normal, r = D/2
    the pipe radius, R_b the centreline radius. A short-radius elbow (R_b = D) turning left gives
    (1, 0.567, 1.433); a tee branch (R_b = D/2) (1, 0.134, 1.866).
    """
    if not radius_m > 0 or not diameter_m > 0:
        raise ValueError(f"radius_m and diameter_m must be > 0, got {radius_m}, {diameter_m}")
    b_phi, b_psi = turn_axis(direction)
    return 1.0 + (diameter_m / 2 / radius_m) * (C_PHI * b_phi + C_PSI * b_psi)


# ----------------------------------------------------------------------------------------------
# Packed controller parameters and state


class C(IntEnum):
    """Controller parameter vector indices."""

    DT = 0
    KP = 1
    KI = 2
    KD = 3
    TF = 4
    N_LQR = 5
    K0 = 6  # 12 entries: the (3, 4) LQR gain, row-major
    RHO_D = 18  # contact radius the LQR was designed for [m]
    U_MAX = 19  # clamp on each wheel's LQR force [N]
    ACCEL = 20
    DECEL = 21
    KPOS = 22
    GYRO_BIAS = 23
    GYRO_STD = 24
    V_MAX = 25
    KT = 26
    RA = 27
    GEAR = 28
    ETA = 29
    WHEEL_R = 30
    MASS = 31
    G = 32
    ECOM = 33
    FRONT = 34  # reference point to front [m]
    ROUTE_LENGTH = 35
    I_PHI = 36  # design-model inertias incl. the wheel drives [kg m^2]
    I_PSI = 37
    K_TILT = 38  # design-model restoring moment [N m/rad] and damping [N m s/rad]
    C_TILT = 39


N_CPARAMS = max(C) + 1


class Ctl(IntEnum):
    """Controller state vector indices."""

    V_REF = 0
    I1 = 1  # PID integrators [V]
    I2 = 2
    I3 = 3
    D1 = 4  # filtered derivative terms [V]
    D2 = 5
    D3 = 6
    E1 = 7  # previous speed errors [rad/s]
    E2 = 8
    E3 = 9
    U1 = 10  # held LQR wheel forces [N]
    U2 = 11
    U3 = 12
    LQR_COUNT = 13
    ROT = 14  # error-check rotation measured since phase 2 began [rad]
    DONE = 15  # 1 once the error check has completed in the current phase-2 command
    PHASE = 16  # 1 or 2: the law in force at the last tick
    ODO0 = 17  # mean wheel angle at the chunk's start [rad]
    TICK = 18  # ticks since the start of the run
    GYRO_TURN = 19  # last measured rate about the turn axis [rad/s]
    W_CMD_PHI = 20  # body rates commanded by the stabilizer's reference model [rad/s]
    W_CMD_PSI = 21
    CMD_KIND = 22  # command kind at the last tick (a new Phase2 command restarts the error check)


N_CTL = len(Ctl)


def controller_params(robot: Robot, controller: Controller, design: LqrDesign, *, route_length_m: float,
                      gyro_bias_rad_per_s: float = 0.0, gyro_noise_std_rad_per_s: float = 0.0) -> np.ndarray:
    """Pack the controller's parameters for :func:`controller_tick`.

    Raises ValueError when the LQR rate does not divide the PID rate.
    """
    ratio = controller.pid_rate_hz / controller.lqr_rate_hz
    n_lqr = round(ratio)
    if abs(ratio - n_lqr) > 1e-9 or n_lqr < 1:
        raise ValueError(f"pid_rate_hz ({controller.pid_rate_hz:g}) must be a whole multiple of "
                         f"lqr_rate_hz ({controller.lqr_rate_hz:g})")
    m = robot.motor
    pid = controller.pid
    c = np.zeros(N_CPARAMS)
    c[C.DT] = 1.0 / controller.pid_rate_hz
    c[C.KP] = pid.kp_v_per_rad_per_s
    c[C.KI] = pid.ki_v_per_rad
    c[C.KD] = pid.kd_v_s2_per_rad
    c[C.TF] = 1.0 / (2 * math.pi * pid.derivative_filter_hz)
    c[C.N_LQR] = n_lqr
    c[C.K0:C.K0 + 12] = design.gain.reshape(-1)
    c[C.RHO_D] = design.diameter_m / 2
    c[C.U_MAX] = controller.lqr_force_limit_n
    c[C.ACCEL] = controller.accel_m_per_s2
    c[C.DECEL] = controller.decel_m_per_s2
    c[C.KPOS] = controller.stop_position_gain_per_s
    c[C.GYRO_BIAS] = gyro_bias_rad_per_s
    c[C.GYRO_STD] = gyro_noise_std_rad_per_s
    c[C.V_MAX] = m.voltage_max_v
    c[C.KT] = m.torque_constant_nm_per_a
    c[C.RA] = m.resistance_ohm
    c[C.GEAR] = m.gear_ratio
    c[C.ETA] = m.gear_efficiency
    c[C.WHEEL_R] = robot.wheel_radius_m
    c[C.MASS] = robot.mass_kg
    c[C.G] = G_M_PER_S2
    c[C.ECOM] = robot.com_offset_m
    c[C.FRONT] = robot.front_offset_m
    c[C.ROUTE_LENGTH] = route_length_m
    c[C.I_PHI], c[C.I_PSI] = effective_inertias(robot, design.diameter_m)
    c[C.K_TILT] = robot.tilt_stiffness_nm_per_rad
    c[C.C_TILT] = robot.tilt_damping_nm_s_per_rad
    c.setflags(write=False)
    return c


def initial_controller_state() -> np.ndarray:
    """Controller state at rest: zero integrators, phase 1."""
    s = np.zeros(N_CTL)
    s[Ctl.PHASE] = 1.0
    return s


# ----------------------------------------------------------------------------------------------
# Per-tick kernel


@njit(inline=True)
def _pid(cp, dt, integ, dfilt, e_prev, err, v_ff):
    """:func:`pid_update` on plain floats: returns (voltage, integrator, filtered derivative)."""
    d = (cp[4] * dfilt + cp[3] * (err - e_prev)) / (cp[4] + dt)
    vmax = cp[25]
    raw = cp[1] * err + integ + d + v_ff
    out = raw
    if out > vmax:
        out = vmax
    if out < -vmax:
        out = -vmax
    if not ((raw > vmax and err > 0.0) or (raw < -vmax and err < 0.0)):
        integ += cp[2] * err * dt
    return out, integ, d


@njit
def pid_update(cp, cs, i, err, v_ff):
    """One wheel's PID: voltage [V] from the speed error ``err`` [rad/s] and feed-forward ``v_ff``.

    ``V = Kp e + I + D + V_ff`` clipped to +-V_max; the derivative is filtered,
    ``D = Kd s / (T_f s + 1)`` discretised by backward Euler; the integrator ``I += Ki e dt`` is
    frozen while the output is saturated in the direction of the error (anti-windup).
    """
    out, integ, d = _pid(cp, cp[0], cs[1 + i], cs[4 + i], cs[7 + i], err, v_ff)
    cs[1 + i] = integ
    cs[4 + i] = d
    cs[7 + i] = err
    return out


@njit(inline=True)
def _lqr_force(cp, i, phi, w_phi, psi, w_psi):
    """Wheel ``i``'s LQR force ``u_i = -K_i x`` (Eq. 4), clamped to +-U_max [N]."""
    u = -(cp[6 + 4 * i] * phi + cp[7 + 4 * i] * w_phi + cp[8 + 4 * i] * psi + cp[9 + 4 * i] * w_psi)
    if u > cp[19]:
        u = cp[19]
    if u < -cp[19]:
        u = -cp[19]
    return u


@njit(refcount=False)
def controller_tick(cp, x, cmd, cs, noise_phi, noise_psi, geo, volts):
    """Controller law for one PID tick: fills ``volts`` [V] for the three wheels.

    Reads the measured quantities from the plant state ``x`` (angles and wheel speeds exact; body
    rates through the gyro model: bias plus ``noise_*`` times the noise std), the command ``cmd``
    (:class:`Cmd`) and the controller state ``cs`` (:class:`Ctl`, updated in place). ``geo`` is the
    local geometry at the robot (:func:`~pipebot.core.dynamics.local_geometry`; the slope feeds the
    gravity feed-forward). Only same-module kernels are called, so numba's per-file cache is safe.
    The wheel loops work on plain floats and write the state back once (the arithmetic is that
    of :func:`pid_update`).
    """
    dt = cp[0]
    r = cp[30]
    rho = cp[18]
    kind = int(cmd[0])
    if kind == 2 and cs[22] != 2.0:
        # a new phase-2 command: the error check measures this configuration's rotation afresh
        cs[14] = 0.0
        cs[15] = 0.0
    cs[22] = kind
    gphi = x[3] + cp[23] + cp[24] * noise_phi
    gpsi = x[5] + cp[23] + cp[24] * noise_psi
    # position estimate: true, or the chunk's estimate carried by wheel odometry
    if math.isnan(cmd[4]):
        s_est = x[0]
    else:
        s_est = cmd[4] + r * ((x[9] + x[10] + x[11]) / 3.0 - cs[17])
    # speed target
    v_cmd = cmd[1]
    if kind == 3:
        if math.isnan(cmd[3]):
            v_t = 0.0
        else:
            d = cmd[3] - s_est
            mag = abs(d)
            v_t = math.sqrt(2.0 * cp[21] * mag)
            if cp[22] * mag < v_t:
                v_t = cp[22] * mag
            if v_cmd < v_t:
                v_t = v_cmd
            if d < 0.0:
                v_t = -v_t
    else:
        v_t = v_cmd
    v_ref = cs[0]
    dv = v_t - v_ref
    lim = (cp[20] if abs(v_t) > abs(v_ref) else cp[21]) * dt
    if dv > lim:
        dv = lim
    if dv < -lim:
        dv = -lim
    v_ref += dv
    cs[0] = v_ref
    # which law: phase 2 while a turning Phase2 command's error check is not complete
    law = 1
    if kind == 2 and cmd[5] > 0.0 and cs[15] == 0.0:
        law = 2
    if law == 1 and cs[16] == 2.0:
        # back to phase 1: drop the differential part of the integrators (the VVA torques) and
        # start the reference model from the measured rates (bumpless transfer)
        mean = (cs[1] + cs[2] + cs[3]) / 3.0
        cs[1] = mean
        cs[2] = mean
        cs[3] = mean
        cs[13] = 0.0
        cs[20] = gphi
        cs[21] = gpsi
    cs[16] = law
    # feed-forward forces: gravity moment of Eq. (3) and the slope's pull (all laws)
    mg = cp[31] * cp[32]
    m_grav = mg * geo[8] * cp[33]
    f_slope = mg * geo[7] / 3.0
    kt_g = cp[26] * cp[28]
    f2v = cp[27] * r / (cp[29] * kt_g)
    if law == 1:
        # LQR (Eq. 4) on the measured angles and the reference model's rates, at the LQR rate
        phi = x[2]
        psi = x[4]
        w_phi = cs[20]
        w_psi = cs[21]
        if cs[13] <= 0.0:
            cs[13] = cp[5]
            u0 = _lqr_force(cp, 0, phi, w_phi, psi, w_psi)
            u1 = _lqr_force(cp, 1, phi, w_phi, psi, w_psi)
            u2 = _lqr_force(cp, 2, phi, w_phi, psi, w_psi)
            cs[10] = u0
            cs[11] = u1
            cs[12] = u2
        else:
            u0 = cs[10]
            u1 = cs[11]
            u2 = cs[12]
        cs[13] -= 1.0
        cs[19] = 0.0
        # reference model: the rotation the LQR forces produce in the design model (Eqs. 2-3)
        m_phi = 0.0 + _CPHI[0] * u0 + _CPHI[1] * u1 + _CPHI[2] * u2
        m_psi = 0.0 + _CPSI[0] * u0 + _CPSI[1] * u1 + _CPSI[2] * u2
        w_phi += dt * (rho * m_phi - cp[38] * phi - cp[39] * w_phi) / cp[36]
        w_psi += dt * (rho * m_psi - cp[38] * psi - cp[39] * w_psi) / cp[37]
        cs[20] = w_phi
        cs[21] = w_psi
        f0 = u0 + m_grav * _CPSI[0] / (1.5 * rho) + f_slope
        f1 = u1 + m_grav * _CPSI[1] / (1.5 * rho) + f_slope
        f2 = u2 + m_grav * _CPSI[2] / (1.5 * rho) + f_slope
        w0 = (v_ref + rho * (_CPHI[0] * w_phi + _CPSI[0] * w_psi)) / r
        w1 = (v_ref + rho * (_CPHI[1] * w_phi + _CPSI[1] * w_psi)) / r
        w2 = (v_ref + rho * (_CPHI[2] * w_phi + _CPSI[2] * w_psi)) / r
    else:
        bphi = cmd[8]
        bpsi = cmd[9]
        rate = gphi * bphi + gpsi * bpsi
        cs[19] = rate
        rot = cs[14] + rate * dt
        cs[14] = rot
        ratio = 0.5 * cmd[7] / cmd[6] if cmd[10] != 0.0 else 0.0
        f0 = m_grav * _CPSI[0] / (1.5 * rho) + f_slope
        f1 = m_grav * _CPSI[1] / (1.5 * rho) + f_slope
        f2 = m_grav * _CPSI[2] / (1.5 * rho) + f_slope
        w0 = v_ref * (1.0 + ratio * (_CPHI[0] * bphi + _CPSI[0] * bpsi)) / r
        w1 = v_ref * (1.0 + ratio * (_CPHI[1] * bphi + _CPSI[1] * bpsi)) / r
        w2 = v_ref * (1.0 + ratio * (_CPHI[2] * bphi + _CPSI[2] * bpsi)) / r
        if rot >= cmd[5]:
            cs[15] = 1.0
    # the three wheel-speed PIDs (Eq. 5 in rad/s plus the stabilizer's rotation; VVA in phase 2)
    e0 = w0 - x[6]
    e1 = w1 - x[7]
    e2 = w2 - x[8]
    v0, i0, d0 = _pid(cp, dt, cs[1], cs[4], cs[7], e0, kt_g * w0 + f2v * f0)
    v1, i1, d1 = _pid(cp, dt, cs[2], cs[5], cs[8], e1, kt_g * w1 + f2v * f1)
    v2, i2, d2 = _pid(cp, dt, cs[3], cs[6], cs[9], e2, kt_g * w2 + f2v * f2)
    cs[1] = i0
    cs[2] = i1
    cs[3] = i2
    cs[4] = d0
    cs[5] = d1
    cs[6] = d2
    cs[7] = e0
    cs[8] = e1
    cs[9] = e2
    volts[0] = v0
    volts[1] = v1
    volts[2] = v2
