"""The compiled tick loop: the plant and the two-phase controller run together, tick by tick.

One tick is one wheel-PID period (``controller.pid_rate_hz``, default 5 ms). A tick is, in order:
the world side finds the local truth geometry and fills the controller's measurement vector from
its sensors (:class:`~pipebot.core.robot.control.M`: gyro, encoders, ...); the robot side's
controller law turns it into motor voltages (:func:`~pipebot.core.robot.control.controller_tick`);
the world side steps the plant (:func:`~pipebot.core.robot.body.plant_step`). Time is
``t_s = tick * dt_s``.

:func:`run_ticks` runs ticks in place, recording them (columns :class:`Rec`) and stopping at an
:class:`Event`; :func:`run_readings` runs whole reading periods (the encoders and rangers read at
the end of each) in one compiled call. Their Python API is :mod:`pipebot.core.loop.motion`.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from pipebot.core._jit import njit
from pipebot.core.interp import interp_at, interval
from pipebot.core.robot.body import WORK_SHAPE, plant_step
from pipebot.core.robot.control import C, Ctl, M, controller_tick
from pipebot.core.robot.plant import (
    GEO_KAPPA,
    GEO_N_L,
    GEO_N_U,
    N_CONTINUOUS,
    G,
    P,
    X,
    find_segment,
    frame_z,
    local_geometry,
)
from pipebot.core.sensing.encoders import encoder_count
from pipebot.core.sensing.imu import I, accel_sample, gyro_sample
from pipebot.core.sensing.ranger import ranger_reading
from pipebot.units import G_M_PER_S2


class Rec(IntEnum):
    """Columns of the per-tick record (:attr:`.motion.Chunk.records`)."""

    TICK = 0
    S = 1
    V = 2
    PHI = 3
    PSI = 4
    PHI_RATE = 5  # true body rates [rad/s] (what a perfect gyro reads)
    PSI_RATE = 6
    W1 = 7  # wheel speeds [rad/s]
    W2 = 8
    W3 = 9
    ANGLE1 = 10  # wheel angles [rad] (encoders)
    ANGLE2 = 11
    ANGLE3 = 12
    SLIP1 = 13  # 1 while the wheel slips (or spins free over an opening)
    SLIP2 = 14
    SLIP3 = 15
    CONTACT_LOST = 16  # bit mask of wheels over a branch opening
    JAMMED = 17
    PHASE = 18  # law in force: 1 or 2
    ROTATION = 19  # error-check rotation measured in the current phase 2 [rad]
    DONE = 20  # error check complete
    ENERGY_J = 21
    V_REF = 22
    VOLT1 = 23
    VOLT2 = 24
    VOLT3 = 25
    GYRO_TURN = 26  # measured rate about the map's turn axis in phase 2 [rad/s]


N_REC = len(Rec)


#: a state beyond these bounds has diverged: far beyond what a robot of this kind reaches (tenths of
#: a m/s, tens of rad/s at the wheels, a few rad/s of body rate)
DIVERGED_SPEED_M_PER_S = 20.0
DIVERGED_RATE_RAD_PER_S = 1000.0
DIVERGED_WHEEL_RAD_PER_S = 10000.0


class Event(IntEnum):
    """Why a run of ticks returned."""

    NONE = 0  # ran all the ticks asked for
    DONE = 1  # the error check completed (phase 2 -> 1)
    UNTIL = 2  # the true arc length reached the command's until_s_m
    JAM = 3  # the body met the wall
    END_HIT = 4  # the robot's front passed the end of the route
    NONFINITE = 5  # the state is not finite, or beyond every physical bound: the numerics diverged


#: standard normals a tick draws (columns of the noise array): the gyro's white noise (roll, phi,
#: psi), the accelerometer's (x, y, z), the gyro bias's random walk (roll, phi, psi)
N_NOISE = 9
#: the settling band of the stabilization metric (DESIGN section 8: the paper's +-2 deg)
SETTLE_BAND_RAD = math.radians(2.0)
#: what the accelerometer measures of the world's gravity [m/s^2]
_G = G_M_PER_S2
#: the IMU's sums over a reading period, per reading (Sensing.out_imu): the gyro's integrated
#: rotation (roll, phi, psi) [rad], then the accelerometer's mean (x, y, z) [m/s^2]
N_IMU_OUT = 6


#: rows of a tick loop's scratch array: the plant step's, then the measurements, the local
#: geometry and the voltages
WORK_ROWS = WORK_SHAPE[0] + 3
_W_MEAS, _W_GEO, _W_VOLTS = WORK_ROWS - 3, WORK_ROWS - 2, WORK_ROWS - 1


def new_work() -> np.ndarray:
    """A scratch array for the tick loop."""
    return np.zeros((WORK_ROWS, WORK_SHAPE[1]))


# ----------------------------------------------------------------------------------------------
# Compiled loops


@njit(inline=True)
def _sense(x, tab, seg, geo, ip, counts_per_rad, dt, noise, row, meas):
    """The world side's sensors at one tick: the IMU's and the encoders' outputs in ``meas``.

    The IMU sees the body's rates (no roll: paper Sec. II-A) and the specific force ``a - g`` in
    the body frame: along the pipe the acceleration ``dv/dt``, across it the centripetal ``v^2
    kappa`` toward the bend's inside, and gravity through the pipe frame's world-z components,
    rotated by the body's attitude relative to the pipe, ``Rz(phi) Ry(-psi)``. The encoders give
    whole counts. The IMU's sums over the reading period are kept in the state.
    """
    s = x[X.S]
    v = x[X.V]
    dvdt = (v - x[X.V_PREV]) / dt
    x[X.V_PREV] = v
    tz, lz, uz = frame_z(tab, seg, s)
    cent = v * v * geo[GEO_KAPPA]
    f_t = dvdt + _G * tz
    f_l = cent * geo[GEO_N_L] + _G * lz
    f_u = cent * geo[GEO_N_U] + _G * uz
    cph = math.cos(x[X.PHI])
    sph = math.sin(x[X.PHI])
    cps = math.cos(x[X.PSI])
    sps = math.sin(x[X.PSI])
    f_x = cph * cps * f_t + sph * cps * f_l + sps * f_u
    f_y = -sph * f_t + cph * f_l
    f_z = -cph * sps * f_t - sph * sps * f_l + cps * f_u
    for k in range(3):
        x[X.GWALK0 + k] += ip[I.G_WALK] * noise[row, 6 + k]
    g0 = gyro_sample(ip, 0, 0.0, x[X.GWALK0], noise[row, 0])
    g1 = gyro_sample(ip, 1, x[X.PHI_RATE], x[X.GWALK1], noise[row, 1])
    g2 = gyro_sample(ip, 2, x[X.PSI_RATE], x[X.GWALK2], noise[row, 2])
    a0 = accel_sample(ip, 0, f_x, noise[row, 3])
    a1 = accel_sample(ip, 1, f_y, noise[row, 4])
    a2 = accel_sample(ip, 2, f_z, noise[row, 5])
    meas[M.GYRO_ROLL] = g0
    meas[M.GYRO_PHI] = g1
    meas[M.GYRO_PSI] = g2
    meas[M.ACC_X] = a0
    meas[M.ACC_Y] = a1
    meas[M.ACC_Z] = a2
    for i in range(3):
        meas[M.ANGLE1 + i] = encoder_count(x[X.ANGLE1 + i], counts_per_rad) / counts_per_rad
    x[X.IMU_G0] += g0 * dt
    x[X.IMU_G1] += g1 * dt
    x[X.IMU_G2] += g2 * dt
    x[X.IMU_A0] += a0
    x[X.IMU_A1] += a1
    x[X.IMU_A2] += a2
    x[X.IMU_N] += 1.0


@njit(inline=True)
def _record(rec_row, x, cs, volts):
    rec_row[Rec.TICK] = cs[Ctl.TICK]
    rec_row[Rec.S] = x[X.S]
    rec_row[Rec.V] = x[X.V]
    rec_row[Rec.PHI] = x[X.PHI]
    rec_row[Rec.PSI] = x[X.PSI]
    rec_row[Rec.PHI_RATE] = x[X.PHI_RATE]
    rec_row[Rec.PSI_RATE] = x[X.PSI_RATE]
    for i in range(3):
        rec_row[Rec.W1 + i] = x[X.W1 + i]
        rec_row[Rec.ANGLE1 + i] = x[X.ANGLE1 + i]
        slipping = x[X.SLIP1 + i] != 0.0 and (int(x[X.CONTACT_LOST]) >> i) & 1 == 0
        rec_row[Rec.SLIP1 + i] = 1.0 if slipping else 0.0
        rec_row[Rec.VOLT1 + i] = volts[i]
    rec_row[Rec.CONTACT_LOST] = x[X.CONTACT_LOST]
    rec_row[Rec.JAMMED] = x[X.JAMMED]
    rec_row[Rec.PHASE] = cs[Ctl.PHASE]
    rec_row[Rec.ROTATION] = cs[Ctl.ROT]
    rec_row[Rec.DONE] = cs[Ctl.DONE]
    rec_row[Rec.ENERGY_J] = x[X.ENERGY_J]
    rec_row[Rec.V_REF] = cs[Ctl.V_REF]
    rec_row[Rec.GYRO_TURN] = cs[Ctl.GYRO_TURN]


@njit(refcount=False)
def run_ticks(pp, tab, turb, cp, ip, cpr, x, cs, cmd, n_ticks, noise, noise_start, rec, rec_every,
              stop_on_event, work):
    """Run up to ``n_ticks`` ticks in place (module docstring); returns ``(ticks, event, n_rec)``.

    ``pp``/``tab``/``turb``: plant parameters, truth geometry and the flow's turbulence (world;
    :mod:`pipebot.core.robot.disturbances`, empty: steady); ``cp``/``cs``: controller
    parameters and state (robot); ``ip``: the IMU's parameters
    (:class:`~pipebot.core.sensing.imu.I`), ``cpr``: the encoders' counts per radian; ``noise``:
    :data:`N_NOISE` standard normals per tick from row ``noise_start``; ``rec``: records every
    ``rec_every`` ticks (0: none); ``work``: :func:`new_work`.
    """
    dt = cp[C.DT]
    front = pp[P.BODY_HALF]
    last = tab.shape[0] - 1
    length = tab[last, G.S0] + tab[last, G.LENGTH]
    meas = work[_W_MEAS]
    geo = work[_W_GEO]
    volts = work[_W_VOLTS]
    cs[Ctl.ODO0] = math.nan  # a new chunk: the controller takes its odometry origin at the 1st tick
    # a chunk that starts a new phase-2 command restarts the error check (controller_tick)
    done0 = 0.0 if (cmd[0] == 2.0 and cs[Ctl.CMD_KIND] != 2.0) else cs[Ctl.DONE]
    n_rec = 0
    event = 0
    n = 0
    for k in range(n_ticks):
        seg = find_segment(tab, x[X.S], x[X.SEGMENT])
        x[X.SEGMENT] = seg
        local_geometry(tab, seg, x[X.S], geo)
        _sense(x, tab, seg, geo, ip, cpr, dt, noise, noise_start + k, meas)
        controller_tick(cp, meas, cmd, cs, volts)
        plant_step(pp, tab, turb, x, volts, dt, work)
        cs[Ctl.TICK] += 1.0
        if abs(x[X.PHI]) >= SETTLE_BAND_RAD or abs(x[X.PSI]) >= SETTLE_BAND_RAD:
            x[X.LAST_OUT_TICK] = cs[Ctl.TICK]
        n = k + 1
        if rec_every > 0 and int(cs[Ctl.TICK]) % rec_every == 0 and n_rec < rec.shape[0]:
            _record(rec[n_rec], x, cs, volts)
            n_rec += 1
        bad = False
        for j in range(N_CONTINUOUS):
            if not math.isfinite(x[j]):
                bad = True
        if (abs(x[X.V]) > DIVERGED_SPEED_M_PER_S or abs(x[X.PHI_RATE]) > DIVERGED_RATE_RAD_PER_S
                or abs(x[X.PSI_RATE]) > DIVERGED_RATE_RAD_PER_S or abs(x[X.W1]) > DIVERGED_WHEEL_RAD_PER_S
                or abs(x[X.W2]) > DIVERGED_WHEEL_RAD_PER_S or abs(x[X.W3]) > DIVERGED_WHEEL_RAD_PER_S):
            bad = True  # exploding: no motor of the robot can reach these (a step too long for the plant)
        if bad:
            event = Event.NONFINITE
            break
        if x[X.JAMMED] != 0.0:
            event = Event.JAM
            break
        if x[X.S] + front > length:
            event = Event.END_HIT
            break
        if stop_on_event:
            if cs[Ctl.DONE] != done0 and cs[Ctl.DONE] == 1.0:
                event = Event.DONE
                break
            if not math.isnan(cmd[2]) and x[X.S] >= cmd[2]:
                event = Event.UNTIL
                break
    return n, event, n_rec


@njit(refcount=False)
def run_readings(pp, tab, turb, cp, ip, x, cs, cmd, period, first_left, n_read, noise, noise_start,
                 work, rec, counts, counts_per_rad, metres_per_count, tgrid, trows, rpar, draws,
                 kidnap, out_delta, out_counts, out_imu, out_z, out_exp0, out_x, out_cs, out_volts):
    """Run up to ``n_read`` reading periods, reading the encoders and rangers at the end of each.

    The first period has ``first_left`` ticks left, the others ``period``. At a period's end: the
    encoder counts (``counts``, int64 (3,), updated) are read, the odometry increment is the
    controller's since the last reading (``out_delta``: the wheels' vote, one wheel spinning free
    or slipping outvoted), the IMU's sums over the period go to ``out_imu``
    (:data:`N_IMU_OUT`) and restart; a pending kidnap (``kidnap`` = (at tick, to s, segment, done);
    ``done`` set to 1 when it happens) moves the robot; then every ranger reads the truth table
    (``tgrid``, ``trows``) with its parameters ``rpar`` and draws ``draws[r]``. The state after each
    reading goes to ``out_*``. Returns ``(readings completed, ticks run in the next one, event)``:
    an event ends the call inside the next reading.
    """
    volts = work[_W_VOLTS]
    n_sensors = trows.shape[0]
    j = -1
    start = noise_start
    for r in range(n_read):
        want = first_left if r == 0 else period
        n, event, _ = run_ticks(pp, tab, turb, cp, ip, counts_per_rad, x, cs, cmd, want, noise, start, rec,
                                0, True, work)
        start += want
        if event != 0 or n < want:
            return r, n, event
        c1 = encoder_count(x[X.ANGLE1], counts_per_rad)
        c2 = encoder_count(x[X.ANGLE2], counts_per_rad)
        c3 = encoder_count(x[X.ANGLE3], counts_per_rad)
        # the odometry the robot's controller keeps (the wheels' vote, :func:`consensus3`): one
        # implementation for the speed loop's stop and the filter
        out_delta[r] = cp[C.WHEEL_R] * (cs[Ctl.ODO] - cs[Ctl.ODO_READ])
        cs[Ctl.ODO_READ] = cs[Ctl.ODO]
        counts[0] = c1
        counts[1] = c2
        counts[2] = c3
        out_counts[r, 0] = c1
        out_counts[r, 1] = c2
        out_counts[r, 2] = c3
        n_imu = x[X.IMU_N] if x[X.IMU_N] > 0.0 else 1.0
        for i in range(3):
            out_imu[r, i] = x[X.IMU_G0 + i]
            out_imu[r, 3 + i] = x[X.IMU_A0 + i] / n_imu
            x[X.IMU_G0 + i] = 0.0
            x[X.IMU_A0 + i] = 0.0
        x[X.IMU_N] = 0.0
        if kidnap[3] == 0.0 and kidnap[0] >= 0.0 and cs[Ctl.TICK] >= kidnap[0]:
            x[X.S] = kidnap[1]
            x[X.SEGMENT] = kidnap[2]
            kidnap[3] = 1.0 + r  # the reading it happened at, plus one
        s = x[X.S]
        j = interval(tgrid, s, j)
        for i in range(n_sensors):
            e = interp_at(tgrid, trows[i], j, s)
            if i == 0:
                out_exp0[r] = e
            out_z[r, i] = ranger_reading(rpar[i], e, draws[r, i, 0], draws[r, i, 1],
                                         draws[r, i, 2], draws[r, i, 3])
        for i in range(x.size):
            out_x[r, i] = x[i]
        for i in range(cs.size):
            out_cs[r, i] = cs[i]
        for i in range(3):
            out_volts[r, i] = volts[i]
    return n_read, 0, 0
