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
    ``w = v / R``: in phase 1 the common speed only, leaving the wheels' differential modes (the
    body's rotation) to the stabilizer's forces, the arm springs and the motors' back-EMF.
    The attitude the LQR acts on is estimated from the IMU (:class:`Ctl` ``EST_*``): the gyro's
    rotation integrated with a leak (``controller.estimator``); the attitude relative to the pipe
    is not observable by an IMU, so the springs, which centre the body on the pipe's axis, are
    what keeps it there over a long run (docs/models.md, section 3).
Phase 2, non-straight configurations
    Variable velocity allocation (:func:`vva_speed_ratios`): rigid rolling through a bend of
    centreline radius R_b needs ``v_i = v_c (1 + (r / R_b) cos(beta_i))`` for the wheel at angle
    beta_i from the bend's outer normal, r = D/2. The PID loops track these speeds; the error-check
    module integrates the gyro's rate about the turn axis and completes when the measured rotation
    reaches phi_d, after which the controller is back in phase 1 (Fig. 4).
Stop
    Decelerate to the target position (or to zero speed) and hold it, stabilized by phase 1.

The per-tick law is a compiled kernel (:func:`controller_tick`). It reads the robot's measurements
of the tick, :class:`M` (the world side fills them from its sensors: ``pipebot.core.loop.motion``),
the command (:class:`~pipebot.core.robot.commands.Cmd`), its parameters (:class:`C`) and its own
state (:class:`Ctl`); it never sees the plant's state.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from pipebot.core._jit import njit
from pipebot.core.robot.commands import Cmd, Kind, vva_ratio
from pipebot.core.robot.constants import effective_inertias
from pipebot.core.robot.lqr import LqrDesign
from pipebot.core.robot.plant import C_PHI, C_PSI
from pipebot.mission.control import Controller
from pipebot.mission.robot import Robot
from pipebot.units import G_M_PER_S2

_CPHI = tuple(float(c) for c in C_PHI)
_CPSI = tuple(float(c) for c in C_PSI)

# ----------------------------------------------------------------------------------------------
# Packed controller parameters, state and measurements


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
    V_MAX = 23
    KT = 24
    RA = 25
    GEAR = 26
    ETA = 27
    WHEEL_R = 28
    MASS = 29
    G = 30
    ECOM = 31
    I_PHI = 32  # design-model inertias incl. the wheel drives [kg m^2]
    I_PSI = 33
    K_TILT = 34  # design-model restoring moment [N m/rad] and damping [N m s/rad]
    C_TILT = 35
    A_ATT = 36  # dt / attitude time constant (the estimator's high-pass)
    A_WHEEL = 37  # dt / (wheel-speed time constant + dt)
    A_PITCH = 38  # dt / (pitch time constant + dt)
    SLOPE0 = 39  # the map's slope at the start [rad] (the first pitch estimate's reference)
    ODO_TOL = 40  # odometry: a wheel's increment this far from the other two's is outvoted [rad]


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
    ODO0 = 17  # odometry angle at the chunk's start [rad] (NaN: a chunk begins; set at its 1st tick)
    TICK = 18  # ticks since the start of the run
    GYRO_TURN = 19  # last measured rate about the turn axis [rad/s]
    ODO = 20  # odometry angle: the median wheel's angle increments, summed [rad]
    ODO_READ = 21  # odometry angle at the last ranger reading (the filter's increment) [rad]
    CMD_KIND = 22  # command kind at the last tick (a new Phase2 command restarts the error check)
    EST_PHI = 23  # estimated attitude relative to the pipe's axis [rad]
    EST_PSI = 24
    W_EST1 = 25  # wheel speeds from the encoders [rad/s]
    W_EST2 = 26
    W_EST3 = 27
    ANG_PREV1 = 28  # the encoders' angles at the last tick [rad]
    ANG_PREV2 = 29
    ANG_PREV3 = 30
    SIN_PITCH = 31  # sine of the body's pitch from the accelerometer (low-passed)
    V_ODO_PREV = 32  # odometry speed at the last tick [m/s]
    INIT = 33  # 1 once the estimator has its first measurements
    ATT_KNOWN = 34  # 1: the runner gave the initial attitude (initial_controller_state)


N_CTL = len(Ctl)


class M(IntEnum):
    """The controller's measurements of one tick (float64 vector): sensor outputs only, filled by
    the world side (:func:`pipebot.core.loop.ticks.run_ticks`).

    The IMU's rates about the body's roll axis and about the stabilizer's two axes (phi: the
    body's up axis, psi: its right axis) and its specific force in the body frame; the encoders'
    cumulative counts as wheel angles (whole counts times 2 pi / counts per revolution).
    """

    GYRO_ROLL = 0  # [rad/s]
    GYRO_PHI = 1
    GYRO_PSI = 2
    ACC_X = 3  # [m/s^2], body x forward, y left, z up
    ACC_Y = 4
    ACC_Z = 5
    ANGLE1 = 6  # encoder angles [rad]
    ANGLE2 = 7
    ANGLE3 = 8


N_MEAS = len(M)


def controller_params(robot: Robot, controller: Controller, design: LqrDesign, *,
                      start_slope_rad: float = 0.0, counts_per_rev: int = 1920) -> np.ndarray:
    """Pack the controller's parameters for :func:`controller_tick`.

    ``counts_per_rev``: the encoders' resolution (the odometry's vote tolerance, :func:`consensus3`).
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
    c[C.V_MAX] = m.voltage_max_v
    c[C.KT] = m.torque_constant_nm_per_a
    c[C.RA] = m.resistance_ohm
    c[C.GEAR] = m.gear_ratio
    c[C.ETA] = m.gear_efficiency
    c[C.WHEEL_R] = robot.wheel_radius_m
    c[C.MASS] = robot.mass_kg
    c[C.G] = G_M_PER_S2
    c[C.ECOM] = robot.com_offset_m
    c[C.I_PHI], c[C.I_PSI] = effective_inertias(robot, design.diameter_m)
    c[C.K_TILT] = robot.tilt_stiffness_nm_per_rad
    c[C.C_TILT] = robot.tilt_damping_nm_s_per_rad
    est = controller.estimator
    dt = c[C.DT]
    c[C.A_ATT] = min(1.0, dt / est.attitude_time_constant_s)
    c[C.A_WHEEL] = dt / (est.wheel_speed_time_constant_s + dt)
    c[C.A_PITCH] = dt / (est.pitch_time_constant_s + dt)
    c[C.SLOPE0] = start_slope_rad
    c[C.ODO_TOL] = ODO_TOL_COUNTS * 2.0 * math.pi / counts_per_rev
    c.setflags(write=False)
    return c


def initial_controller_state(known_attitude_rad: tuple[float, float] | None = None) -> np.ndarray:
    """Controller state at rest: zero integrators, phase 1.

    ``known_attitude_rad``: (phi, psi) relative to the pipe, for a runner that knows them (the
    perfect-knowledge drive, the tuner); the robot in the closed loop does not, and estimates them
    from its IMU from the first tick on.
    """
    s = np.zeros(N_CTL)
    s[Ctl.PHASE] = 1.0
    if known_attitude_rad is not None:
        s[Ctl.EST_PHI], s[Ctl.EST_PSI] = known_attitude_rad
        s[Ctl.ATT_KNOWN] = 1.0
    return s


# ----------------------------------------------------------------------------------------------
# Per-tick kernel


@njit(inline=True)
def median3(a, b, c):
    """The median of three numbers: the wheel the robot believes when one of three disagrees."""
    return max(min(a, b), min(max(a, b), c))


#: odometry vote: quantised increments of three wheels rolling alike differ by up to one count
ODO_TOL_COUNTS = 1.5


@njit(inline=True)
def consensus3(a, b, c, tol):
    """The three wheels' common increment: their mean, or the mean of the two that agree when the
    third is more than ``tol + 10 %`` away from them (spinning free over an opening, slipping).

    Not the median: with quantised increments (n or n + 1 counts) the median of three is biased
    by up to 0.1 count per increment towards the more frequent value (a 2 % odometry scale error
    at a few counts per tick); the mean is not, and the vote keeps the median's robustness.
    """
    dab = abs(a - b)
    dbc = abs(b - c)
    dac = abs(a - c)
    if dab <= dbc and dab <= dac:
        pair, odd = 0.5 * (a + b), c
    elif dbc <= dac:
        pair, odd = 0.5 * (b + c), a
    else:
        pair, odd = 0.5 * (a + c), b
    if abs(odd - pair) > tol + 0.1 * abs(pair):
        return pair
    return (a + b + c) / 3.0


@njit(inline=True)
def _pid(cp, dt, integ, dfilt, e_prev, err, v_ff):
    """:func:`pid_update` on plain floats: returns (voltage, integrator, filtered derivative)."""
    d = (cp[C.TF] * dfilt + cp[C.KD] * (err - e_prev)) / (cp[C.TF] + dt)
    vmax = cp[C.V_MAX]
    raw = cp[C.KP] * err + integ + d + v_ff
    out = raw
    if out > vmax:
        out = vmax
    if out < -vmax:
        out = -vmax
    if not ((raw > vmax and err > 0.0) or (raw < -vmax and err < 0.0)):
        integ += cp[C.KI] * err * dt
    return out, integ, d


@njit
def pid_update(cp, cs, i, err, v_ff):
    """One wheel's PID: voltage [V] from the speed error ``err`` [rad/s] and feed-forward ``v_ff``.

    ``V = Kp e + I + D + V_ff`` clipped to +-V_max; the derivative is filtered,
    ``D = Kd s / (T_f s + 1)`` discretised by backward Euler; the integrator ``I += Ki e dt`` is
    frozen while the output is saturated in the direction of the error (anti-windup).
    """
    out, integ, d = _pid(cp, cp[C.DT], cs[Ctl.I1 + i], cs[Ctl.D1 + i], cs[Ctl.E1 + i], err, v_ff)
    cs[Ctl.I1 + i] = integ
    cs[Ctl.D1 + i] = d
    cs[Ctl.E1 + i] = err
    return out


@njit(inline=True)
def _lqr_force(cp, i, phi, w_phi, psi, w_psi):
    """Wheel ``i``'s LQR force ``u_i = -K_i x`` (Eq. 4), clamped to +-U_max [N]."""
    k = C.K0 + 4 * i
    u = -(cp[k] * phi + cp[k + 1] * w_phi + cp[k + 2] * psi + cp[k + 3] * w_psi)
    if u > cp[C.U_MAX]:
        u = cp[C.U_MAX]
    if u < -cp[C.U_MAX]:
        u = -cp[C.U_MAX]
    return u


@njit(refcount=False)
def controller_tick(cp, meas, cmd, cs, volts):
    """Controller law for one PID tick: fills ``volts`` [V] for the three wheels.

    Reads the tick's measurements ``meas`` (:class:`M`), the command ``cmd`` (:class:`Cmd`) and
    the controller state ``cs`` (:class:`Ctl`, updated in place). The wheel loops work on plain
    floats and write the state back once (the arithmetic is that of :func:`pid_update`).
    """
    dt = cp[C.DT]
    r = cp[C.WHEEL_R]
    rho = cp[C.RHO_D]
    kind = int(cmd[Cmd.KIND])
    if kind == Kind.PHASE2 and cs[Ctl.CMD_KIND] != 2.0:
        # a new phase-2 command: the error check measures this configuration's rotation afresh
        cs[Ctl.ROT] = 0.0
        cs[Ctl.DONE] = 0.0
    cs[Ctl.CMD_KIND] = kind
    gphi = meas[M.GYRO_PHI]
    gpsi = meas[M.GYRO_PSI]
    g = cp[C.G]
    if cs[Ctl.INIT] == 0.0:
        # the first measurements: the encoders' origin, and the pitch relative to the pipe from
        # gravity against the map's slope at the start (the heading relative to the pipe is not
        # observable at rest: the robot was inserted along the pipe, its estimate starts at 0)
        for i in range(3):
            cs[Ctl.ANG_PREV1 + i] = meas[M.ANGLE1 + i]
        sp0 = meas[M.ACC_X] / g
        sp0 = min(max(sp0, -1.0), 1.0)
        cs[Ctl.SIN_PITCH] = sp0
        if cs[Ctl.ATT_KNOWN] == 0.0:
            cs[Ctl.EST_PSI] = math.asin(sp0) - cp[C.SLOPE0]
        cs[Ctl.INIT] = 1.0
    # wheel speeds from the encoders' count differences, low-passed; the robot's own speed from
    # the median wheel and its odometry from the wheels' vote (:func:`consensus3`), so that one
    # wheel spinning free (over a branch opening) or slipping is outvoted by the two that grip
    d0 = meas[M.ANGLE1] - cs[Ctl.ANG_PREV1]
    d1 = meas[M.ANGLE2] - cs[Ctl.ANG_PREV2]
    d2 = meas[M.ANGLE3] - cs[Ctl.ANG_PREV3]
    for i in range(3):
        raw = (meas[M.ANGLE1 + i] - cs[Ctl.ANG_PREV1 + i]) / dt
        cs[Ctl.ANG_PREV1 + i] = meas[M.ANGLE1 + i]
        cs[Ctl.W_EST1 + i] += cp[C.A_WHEEL] * (raw - cs[Ctl.W_EST1 + i])
    # in a turn each wheel rolls its VVA share of the centreline's distance (the outer wall's path
    # is longer): the vote compares, and the odometry sums, the centreline distances they imply
    q0 = 1.0
    q1 = 1.0
    q2 = 1.0
    if (kind == Kind.PHASE2 and cs[Ctl.DONE] == 0.0 and cmd[Cmd.PHI_D] > 0.0
            and cmd[Cmd.VVA] != 0.0):
        qr = 0.5 * cmd[Cmd.DIAMETER] / cmd[Cmd.RADIUS]
        q0 = vva_ratio(qr, cmd[Cmd.B_PHI], cmd[Cmd.B_PSI], 0)
        q1 = vva_ratio(qr, cmd[Cmd.B_PHI], cmd[Cmd.B_PSI], 1)
        q2 = vva_ratio(qr, cmd[Cmd.B_PHI], cmd[Cmd.B_PSI], 2)
    cs[Ctl.ODO] += consensus3(d0 / q0, d1 / q1, d2 / q2, cp[C.ODO_TOL] / min(q0, q1, q2))
    w_med = median3(cs[Ctl.W_EST1], cs[Ctl.W_EST2], cs[Ctl.W_EST3])
    v_odo = r * w_med
    a_odo = (v_odo - cs[Ctl.V_ODO_PREV]) / dt
    cs[Ctl.V_ODO_PREV] = v_odo
    # the body's pitch from gravity (the accelerometer's x less the odometry's acceleration)
    sp = (meas[M.ACC_X] - a_odo) / g
    sp = min(max(sp, -1.0), 1.0)
    cs[Ctl.SIN_PITCH] += cp[C.A_PITCH] * (sp - cs[Ctl.SIN_PITCH])
    odo = cs[Ctl.ODO]
    if cs[Ctl.ODO0] != cs[Ctl.ODO0]:  # the chunk's first tick
        cs[Ctl.ODO0] = odo
    # position estimate: the chunk's estimate carried by wheel odometry
    s_est = cmd[Cmd.S_EST0] + r * (odo - cs[Ctl.ODO0])
    # speed target
    v_cmd = cmd[Cmd.SPEED]
    if kind == Kind.STOP:
        if math.isnan(cmd[Cmd.STOP_S]):
            v_t = 0.0
        else:
            d = cmd[Cmd.STOP_S] - s_est
            mag = abs(d)
            v_t = math.sqrt(2.0 * cp[C.DECEL] * mag)
            if cp[C.KPOS] * mag < v_t:
                v_t = cp[C.KPOS] * mag
            if v_cmd < v_t:
                v_t = v_cmd
            if d < 0.0:
                v_t = -v_t
    else:
        v_t = v_cmd
    v_ref = cs[Ctl.V_REF]
    dv = v_t - v_ref
    lim = (cp[C.ACCEL] if abs(v_t) > abs(v_ref) else cp[C.DECEL]) * dt
    if dv > lim:
        dv = lim
    if dv < -lim:
        dv = -lim
    v_ref += dv
    cs[Ctl.V_REF] = v_ref
    # which law: phase 2 while a turning Phase2 command's error check is not complete
    # which law: phase 2 (VVA, no stabilizer) while a Phase2 command's error check is not complete;
    # a configuration passed straight (PHI_D = 0: a tee's or cross's run, a reducer) keeps phase 2's
    # equal wheel speeds until the supervisor ends it
    law = 1
    turning = cmd[Cmd.PHI_D] > 0.0
    if kind == Kind.PHASE2 and cs[Ctl.DONE] == 0.0:
        law = 2
    if law == 1 and cs[Ctl.PHASE] == 2.0:
        # back to phase 1: drop the differential part of the integrators (the VVA torques)
        mean = (cs[Ctl.I1] + cs[Ctl.I2] + cs[Ctl.I3]) / 3.0
        cs[Ctl.I1] = mean
        cs[Ctl.I2] = mean
        cs[Ctl.I3] = mean
        cs[Ctl.LQR_COUNT] = 0.0
    cs[Ctl.PHASE] = law
    # the attitude relative to the pipe: the gyro's rotation less the pipe's own (the map's turn,
    # in phase 2) integrated, high-passed (on average the body points along the pipe)
    w_pipe_phi = 0.0
    w_pipe_psi = 0.0
    if law == 2 and turning:
        k_v = v_odo / cmd[Cmd.RADIUS]
        w_pipe_phi = k_v * cmd[Cmd.B_PHI]
        w_pipe_psi = k_v * cmd[Cmd.B_PSI]
    a_att = cp[C.A_ATT]
    cs[Ctl.EST_PHI] += dt * (gphi - w_pipe_phi) - a_att * cs[Ctl.EST_PHI]
    cs[Ctl.EST_PSI] += dt * (gpsi - w_pipe_psi) - a_att * cs[Ctl.EST_PSI]
    # feed-forward forces: gravity moment of Eq. (3) and the slope's pull (all laws), from the
    # measured pitch
    mg = cp[C.MASS] * g
    sin_a = cs[Ctl.SIN_PITCH]
    m_grav = mg * math.sqrt(max(0.0, 1.0 - sin_a * sin_a)) * cp[C.ECOM]
    f_slope = mg * sin_a / 3.0
    kt_g = cp[C.KT] * cp[C.GEAR]
    f2v = cp[C.RA] * r / (cp[C.ETA] * kt_g)
    if law == 1:
        # LQR (Eq. 4) on the estimated attitude and the gyro's rates, at the LQR rate
        phi = cs[Ctl.EST_PHI]
        psi = cs[Ctl.EST_PSI]
        if cs[Ctl.LQR_COUNT] <= 0.0:
            cs[Ctl.LQR_COUNT] = cp[C.N_LQR]
            u0 = _lqr_force(cp, 0, phi, gphi, psi, gpsi)
            u1 = _lqr_force(cp, 1, phi, gphi, psi, gpsi)
            u2 = _lqr_force(cp, 2, phi, gphi, psi, gpsi)
            cs[Ctl.U1] = u0
            cs[Ctl.U2] = u1
            cs[Ctl.U3] = u2
        else:
            u0 = cs[Ctl.U1]
            u1 = cs[Ctl.U2]
            u2 = cs[Ctl.U3]
        cs[Ctl.LQR_COUNT] -= 1.0
        cs[Ctl.GYRO_TURN] = 0.0
        f0 = u0 + m_grav * _CPSI[0] / (1.5 * rho) + f_slope
        f1 = u1 + m_grav * _CPSI[1] / (1.5 * rho) + f_slope
        f2 = u2 + m_grav * _CPSI[2] / (1.5 * rho) + f_slope
        # the speed loops track the common speed only: the body's rotation (the wheels'
        # differential modes) is left to the stabilizer's forces, the arm springs and the motors'
        # back-EMF, so that the springs centre the body on the pipe's axis, which no sensor of
        # the robot measures (docs/models.md, section 3)
        w_c = v_ref / r
        e_c = w_c - w_med
        v0, i0, d0 = _pid(cp, dt, cs[Ctl.I1], cs[Ctl.D1], cs[Ctl.E1], e_c, kt_g * w_c + f2v * f0)
        v1, i1, d1 = _pid(cp, dt, cs[Ctl.I2], cs[Ctl.D2], cs[Ctl.E2], e_c, kt_g * w_c + f2v * f1)
        v2, i2, d2 = _pid(cp, dt, cs[Ctl.I3], cs[Ctl.D3], cs[Ctl.E3], e_c, kt_g * w_c + f2v * f2)
        e0 = e_c
        e1 = e_c
        e2 = e_c
    else:
        bphi = cmd[Cmd.B_PHI]
        bpsi = cmd[Cmd.B_PSI]
        rate = gphi * bphi + gpsi * bpsi
        cs[Ctl.GYRO_TURN] = rate
        rot = cs[Ctl.ROT] + rate * dt
        cs[Ctl.ROT] = rot
        ratio = 0.5 * cmd[Cmd.DIAMETER] / cmd[Cmd.RADIUS] if (cmd[Cmd.VVA] != 0.0 and turning) else 0.0
        f0 = m_grav * _CPSI[0] / (1.5 * rho) + f_slope
        f1 = m_grav * _CPSI[1] / (1.5 * rho) + f_slope
        f2 = m_grav * _CPSI[2] / (1.5 * rho) + f_slope
        w0 = v_ref * vva_ratio(ratio, bphi, bpsi, 0) / r
        w1 = v_ref * vva_ratio(ratio, bphi, bpsi, 1) / r
        w2 = v_ref * vva_ratio(ratio, bphi, bpsi, 2) / r
        if cmd[Cmd.PHI_D] > 0.0 and rot >= cmd[Cmd.PHI_D]:
            cs[Ctl.DONE] = 1.0
        # the three wheel-speed PIDs on the VVA speeds (Eq. 5 in rad/s)
        e0 = w0 - cs[Ctl.W_EST1]
        e1 = w1 - cs[Ctl.W_EST2]
        e2 = w2 - cs[Ctl.W_EST3]
        v0, i0, d0 = _pid(cp, dt, cs[Ctl.I1], cs[Ctl.D1], cs[Ctl.E1], e0, kt_g * w0 + f2v * f0)
        v1, i1, d1 = _pid(cp, dt, cs[Ctl.I2], cs[Ctl.D2], cs[Ctl.E2], e1, kt_g * w1 + f2v * f1)
        v2, i2, d2 = _pid(cp, dt, cs[Ctl.I3], cs[Ctl.D3], cs[Ctl.E3], e2, kt_g * w2 + f2v * f2)
    cs[Ctl.I1] = i0
    cs[Ctl.I2] = i1
    cs[Ctl.I3] = i2
    cs[Ctl.D1] = d0
    cs[Ctl.D2] = d1
    cs[Ctl.D3] = d2
    cs[Ctl.E1] = e0
    cs[Ctl.E2] = e1
    cs[Ctl.E3] = e2
    volts[0] = v0
    volts[1] = v1
    volts[2] = v2
