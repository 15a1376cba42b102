"""Plant dynamics of the three-wheel wall-press robot (paper Sec. II-A, Eqs. 1-3; DESIGN section 4).

Model (every equation, parameter and deviation is listed in ``docs/models.md``)
------------------------------------------------------------------------------
Generalised velocities ``u = (v, w_phi, w_psi)``: axial speed along the pipe and the body's absolute
angular rates about the two transverse axes (phi about the paper's y, the vertical route axis ``u``;
psi about the paper's z, the horizontal axis ``-l``, positive nose up). Wheel i sits at angle gamma_i =
0, 120, 240 deg around the axis (wheel 1 at the bottom) and touches the wall at the contact radius
rho = D/2. An axial force F_i at wheel i has the moment arms

    c_phi,i = -sin(gamma_i) = (0, -sqrt3/2, +sqrt3/2)     (Eq. 2)
    c_psi,i =  cos(gamma_i) = (1, -1/2, -1/2)               (Eq. 3, symmetric form)

times rho, and a body motion ``u`` moves that contact along the pipe at ``a_i . u`` with
``a_i = (1, rho c_phi,i, rho c_psi,i)`` (rigid body, virtual work). The body equations are Eqs. (1)-(3):

    m dv/dt       = sum F_i - m g sin(alpha) - F_d                          (1)
    I_yy dw_phi/dt = rho sum c_phi,i F_i - k_t phi - c_t dphi/dt            (2)
    I_zz dw_psi/dt = rho sum c_psi,i F_i - k_t psi - c_t dpsi/dt - m g cos(alpha) e   (3)

with the arm-spring restoring moment k_t (relative to the pipe), the drag
``F_d = 1/2 rho_w C_d A |v - u_f| (v - u_f) / (1 - A/A_pipe)^2`` and the gravity moment of the centre
of mass e ahead of the wheel plane. Each wheel is a DC gear motor (quasi-static armature):

    i = (V - k_t G w) / R_a,  tau = eta G k_t i - b G^2 w,   J dw/dt = tau - R F_i

A wheel either rolls (``R w_i = a_i . u``; F_i is the constraint force, which must stay within
``mu N_i``) or slips (``F_i = mu N_i sign(R w_i - a_i . u)``). With rolling wheels eliminated the
body obeys ``(M_b + J/R^2 sum a_i a_i^T) du/dt = sum a_i tau_i / R + sum_slip a_i F_i + Q``, a 3x3
solve. The normal force of each wheel is the spring preload plus its share of the weight,
``N_i = N_0 + (2/3) m g cos(alpha) cos(gamma_i)``, and zero over a junction's branch opening.

Bends: the route frame turns at curvature kappa about the axis ``b = t x n``; phi and psi are the
body's attitude *relative to the pipe*, so ``dphi/dt = w_phi - kappa v b_phi`` and
``dpsi/dt = w_psi - kappa v b_psi``. Rigid rolling through the bend (zero heading error) needs
``w = kappa v b``, i.e. wheel speeds ``v (1 + (rho/R_b) cos(beta_i))`` with cos(beta_i) = c_i . b:
what VVA allocates. The robot jams when an end of its body (half-length l, radius r_hub) meets the
wall of the local (straight or toroidal) pipe.

Integration: classical RK4 at the wheel-PID step (default 5 ms), the rolling/slipping mode and the
pipe geometry held over one step; ``tests/core/test_dynamics.py`` checks it against
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11).

The per-step functions are plain-float kernels compiled by numba when it is installed (``njit``
falls back to plain Python otherwise; set ``PIPEBOT_NO_NUMBA=1`` to force that).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from pipebot.mission.robot import Robot
from pipebot.units import G_M_PER_S2, RHO_WATER_KG_PER_M3

try:  # numba is optional: the kernels are plain Python without it
    if os.environ.get("PIPEBOT_NO_NUMBA", "") not in ("", "0"):
        raise ImportError("disabled by PIPEBOT_NO_NUMBA")
    from numba import njit as _numba_njit

    HAVE_NUMBA = True

    def njit(fn=None, *, inline: bool = False):
        """Compile ``fn`` with numba (cached on disk; ``inline``: inlined into its callers)."""
        opts = {"cache": True, "error_model": "numpy", "inline": "always" if inline else "never"}
        return _numba_njit(**opts)(fn) if fn is not None else _numba_njit(**opts)

except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def njit(fn=None, *, inline: bool = False):
        """No numba: run ``fn`` as plain Python."""
        return fn if fn is not None else (lambda f: f)


N_WHEELS = 3
WHEEL_ANGLES_RAD = np.radians([0.0, 120.0, 240.0])
#: moment arms per unit contact radius (Eq. 2 about phi, symmetric Eq. 3 about psi)
C_PHI = -np.sin(WHEEL_ANGLES_RAD)
C_PSI = np.cos(WHEEL_ANGLES_RAD)
#: radial direction of each wheel in the route's (l, u) cross-section axes
WHEEL_DIR_L = np.sin(WHEEL_ANGLES_RAD)
WHEEL_DIR_U = -np.cos(WHEEL_ANGLES_RAD)
# the same as tuples: compile-time constants inside the kernels
_CPHI = tuple(float(c) for c in C_PHI)
_CPSI = tuple(float(c) for c in C_PSI)
_DIR_L = tuple(float(c) for c in WHEEL_DIR_L)
_DIR_U = tuple(float(c) for c in WHEEL_DIR_U)


class X(IntEnum):
    """Plant state vector indices (float64 1-D array)."""

    S = 0  # arc length of the wheel-contact centre along the route [m]
    V = 1  # axial speed [m/s]
    PHI = 2  # rotation about y relative to the pipe [rad]
    PHI_RATE = 3  # absolute body rate about y [rad/s] (= dphi/dt on straight pipe)
    PSI = 4  # rotation about z relative to the pipe [rad]
    PSI_RATE = 5  # absolute body rate about z [rad/s] (= dpsi/dt on straight pipe)
    W1 = 6  # wheel speeds [rad/s]
    W2 = 7
    W3 = 8
    ANGLE1 = 9  # wheel angles [rad] (what the encoders count)
    ANGLE2 = 10
    ANGLE3 = 11
    ENERGY_J = 12  # battery energy drawn [J]
    SLIP1 = 13  # 0 rolling, +-1 slipping (sign of the friction force), per wheel
    SLIP2 = 14
    SLIP3 = 15
    SEGMENT = 16  # index of the route segment holding S (search hint)
    JAMMED = 17  # 1 once the body has met the wall
    CONTACT_LOST = 18  # bit mask of wheels over a branch opening (bit i for wheel i+1)


N_STATE = len(X)


class P(IntEnum):
    """Plant parameter vector indices."""

    MASS = 0
    I_PHI = 1
    I_PSI = 2
    J_WHEEL = 3
    WHEEL_R = 4
    HUB_R = 5
    BODY_HALF = 6
    COM_OFFSET = 7
    K_TILT = 8
    C_TILT = 9
    N0 = 10
    MU = 11
    CDA = 12
    AREA = 13
    RHO_FLUID = 14
    G = 15
    V_MAX = 16
    KT = 17
    RA = 18
    GEAR = 19
    ETA = 20
    B_WHEEL = 21
    P_HOTEL = 22


N_PARAMS = len(P)


class G(IntEnum):
    """Columns of the route geometry table (one row per segment)."""

    S0 = 0
    LENGTH = 1
    KAPPA = 2
    B_PHI = 3  # turn axis t x n in (phi, psi) components
    B_PSI = 4
    N_L = 5  # direction the arc turns toward, in the (l, u) axes
    N_U = 6
    D0 = 7
    D1 = 8
    FLOW = 9
    TZ0 = 10  # world-z components of the start tangent and of the arc normal (slope)
    NZ0 = 11
    N_OPEN = 12  # number of branch openings along this segment (0, 1, 2)
    OPEN1_L = 13  # direction of opening 1 in (l, u)
    OPEN1_U = 14
    OPEN2_L = 15
    OPEN2_U = 16
    OPEN_D = 17  # diameter of the opening(s) [m]


N_GEOM = len(G)

_SIDE_VEC = {"left": (1.0, 0.0), "right": (-1.0, 0.0), "up": (0.0, 1.0), "down": (0.0, -1.0)}


@dataclass(frozen=True)
class PlantParams:
    """Packed plant parameters for the kernels (see :class:`P`); built by :func:`plant_params`."""

    values: np.ndarray

    def __getitem__(self, key: P) -> float:
        return float(self.values[key])


RHO_AIR_KG_PER_M3 = 1.204  # 20 degC, sea level


def plant_params(robot: Robot, *, fluid_density_kg_per_m3: float = RHO_WATER_KG_PER_M3) -> PlantParams:
    """Pack a robot's parameters (SI) into the plant parameter vector.

    ``fluid_density_kg_per_m3`` is the density of what fills the pipe (water in service, air in
    the paper's dry lab pipe) for the drag of Eq. (1).
    """
    if not fluid_density_kg_per_m3 > 0:
        raise ValueError(f"fluid_density_kg_per_m3 must be > 0, got {fluid_density_kg_per_m3}")
    m = robot.motor
    v = np.zeros(N_PARAMS)
    v[P.MASS] = robot.mass_kg
    v[P.I_PHI] = robot.inertia_yy_kg_m2
    v[P.I_PSI] = robot.inertia_zz_kg_m2
    v[P.J_WHEEL] = robot.wheel_drive_inertia_kg_m2
    v[P.WHEEL_R] = robot.wheel_radius_m
    v[P.HUB_R] = robot.hub_radius_m
    v[P.BODY_HALF] = 0.5 * robot.body_length_m
    v[P.COM_OFFSET] = robot.com_offset_m
    v[P.K_TILT] = robot.tilt_stiffness_nm_per_rad
    v[P.C_TILT] = robot.tilt_damping_nm_s_per_rad
    v[P.N0] = robot.spring_normal_force_n
    v[P.MU] = robot.friction_coefficient
    v[P.CDA] = robot.drag_coefficient * robot.frontal_area_m2
    v[P.AREA] = robot.frontal_area_m2
    v[P.RHO_FLUID] = fluid_density_kg_per_m3
    v[P.G] = G_M_PER_S2
    v[P.V_MAX] = m.voltage_max_v
    v[P.KT] = m.torque_constant_nm_per_a
    v[P.RA] = m.resistance_ohm
    v[P.GEAR] = m.gear_ratio
    v[P.ETA] = m.gear_efficiency
    v[P.B_WHEEL] = m.viscous_friction_nm_s_per_rad * m.gear_ratio**2
    v[P.P_HOTEL] = robot.hotel_power_w
    v.setflags(write=False)
    return PlantParams(v)


@dataclass(frozen=True)
class RouteTables:
    """A route's geometry packed for the kernels: one row per segment (columns :class:`G`)."""

    table: np.ndarray
    length_m: float


def route_tables(route) -> RouteTables:
    """Pack a compiled :class:`~pipebot.core.route.Route` (the *truth* geometry) for the plant.

    Per segment: start arc length, length, curvature, the turn axis and direction in the
    (phi, psi) / (l, u) axes of the segment's start frame (constant along an arc because the frame
    turns with it), diameters, flow, the world-z components that give the slope, and the branch
    openings of a tee or cross passed along its run (``branch_side`` of its CT entry).
    """
    segs = route.segments
    tab = np.zeros((len(segs), N_GEOM))
    ct_by_index = {e.index: e for e in route.ct}
    for k, g in enumerate(segs):
        row = tab[k]
        row[G.S0] = g.s_start_m
        row[G.LENGTH] = g.length_m
        row[G.KAPPA] = g.curvature_per_m
        n_l = float(np.dot(g.normal, g.left))
        n_u = float(np.dot(g.normal, g.up))
        row[G.N_L], row[G.N_U] = n_l, n_u
        # b = t x n = n_l (t x l) + n_u (t x u) = n_l u + n_u (-l): phi axis is u, psi axis is -l
        row[G.B_PHI], row[G.B_PSI] = n_l, n_u
        row[G.D0], row[G.D1] = g.diameter_start_m, g.diameter_end_m
        row[G.FLOW] = g.flow_m_per_s
        row[G.TZ0] = g.tangent[2]
        row[G.NZ0] = g.normal[2]
        e = ct_by_index.get(g.config_index) if g.config_index >= 0 else None
        if (e is not None and g.kind == "straight" and e.type.value in ("tee", "cross")
                and e.action.value == "straight" and e.branch_side):
            sides = [s for s in e.branch_side.split("+") if s in _SIDE_VEC]
            row[G.N_OPEN] = len(sides[:2])
            for j, side in enumerate(sides[:2]):
                row[G.OPEN1_L + 2 * j], row[G.OPEN1_U + 2 * j] = _SIDE_VEC[side]
            row[G.OPEN_D] = g.length_m  # the run body is as long as the branch diameter
    tab.setflags(write=False)
    return RouteTables(tab, float(route.length_m))


# ----------------------------------------------------------------------------------------------
# Compiled kernels (plain floats and arrays only)


@njit(inline=True)
def find_segment(tab, s, hint):
    """Index of the segment holding arc length ``s``, searching from ``hint``."""
    n = tab.shape[0]
    k = int(hint)
    if k < 0:
        k = 0
    if k > n - 1:
        k = n - 1
    while k < n - 1 and s >= tab[k + 1, 0]:
        k += 1
    while k > 0 and s < tab[k, 0]:
        k -= 1
    return k


@njit(inline=True)
def local_geometry(tab, k, s, out):
    """Pipe geometry at ``s`` in segment ``k``: out = [kappa, b_phi, b_psi, n_l, n_u, D, flow,
    sin(alpha), cos(alpha)]."""
    row = tab[k]
    sig = s - row[0]
    length = row[1]
    if sig < 0.0:
        sig = 0.0
    if sig > length:
        sig = length
    kap = row[2]
    frac = sig / length if length > 0.0 else 0.0
    tz = math.cos(kap * sig) * row[10] + math.sin(kap * sig) * row[11]
    if tz > 1.0:
        tz = 1.0
    if tz < -1.0:
        tz = -1.0
    out[0] = kap
    out[1] = row[3]
    out[2] = row[4]
    out[3] = row[5]
    out[4] = row[6]
    out[5] = row[7] + (row[8] - row[7]) * frac
    out[6] = row[9]
    out[7] = tz
    out[8] = math.sqrt(1.0 - tz * tz)


@njit(inline=True)
def wheel_contact(tab, k, s, rho, i):
    """1.0 if wheel ``i`` touches the wall at ``s`` (0.0 over a branch opening)."""
    row = tab[k]
    nopen = int(row[12])
    if nopen == 0:
        return 1.0
    wl = _DIR_L[i]
    wu = _DIR_U[i]
    half_d = 0.5 * row[17]
    centre = row[0] + 0.5 * row[1]
    for j in range(nopen):
        ol = row[13 + 2 * j]
        ou = row[14 + 2 * j]
        cosd = wl * ol + wu * ou
        if cosd <= 0.0:
            continue
        lat = rho * math.sqrt(max(0.0, 1.0 - cosd * cosd))
        if lat >= half_d:
            continue
        half_len = math.sqrt(half_d * half_d - lat * lat)
        if abs(s - centre) < half_len:
            return 0.0
    return 1.0


@njit
def end_clearance(phi, psi, kappa, n_l, n_u, r_pipe, half_len, hub_r):
    """Smallest wall clearance of the body's two end circles [m] (negative: jammed).

    The body axis points along (1, tan phi, tan psi) in the route's (t, l, u) axes; in a bend the
    wall is the torus of centreline radius 1/kappa about the turn axis (local geometry at s).
    """
    dl = math.tan(phi)
    du = math.tan(psi)
    norm = math.sqrt(1.0 + dl * dl + du * du)
    dt_ = half_len / norm
    dl *= half_len / norm
    du *= half_len / norm
    worst = 1e9
    for sign in (1.0, -1.0):
        pt = sign * dt_
        pl = sign * dl
        pu = sign * du
        if kappa <= 1e-12:
            dist = math.sqrt(pl * pl + pu * pu)
        else:
            rb = 1.0 / kappa
            wt = pt
            wl = pl - rb * n_l
            wu = pu - rb * n_u
            # turn axis b = (0, -n_u, n_l) in (t, l, u)
            wb = -wl * n_u + wu * n_l
            it = wt
            il = wl + wb * n_u
            iu = wu - wb * n_l
            rin = math.sqrt(it * it + il * il + iu * iu)
            dist = math.sqrt((rin - rb) ** 2 + wb * wb)
        c = r_pipe - hub_r - dist
        if c < worst:
            worst = c
    return worst


@njit(inline=True)
def _accelerations(p, geo, y, volts, mode, fslip, out):
    """Solve the body equations for ``du/dt``: out[0:3] = accelerations, out[3:6] = wheel torques.

    ``(M_b + J/R^2 sum_rolling a_i a_i^T) du/dt = sum_rolling a_i tau_i / R + sum_slipping a_i F_i + Q``
    with the symmetric 3x3 system solved by Cramer's rule.
    """
    v = y[1]
    phi = y[2]
    wphi = y[3]
    psi = y[4]
    wpsi = y[5]
    r = p[4]
    kap = geo[0]
    rho = 0.5 * geo[5]
    rel = v - geo[6]
    ratio = p[13] / (0.7853981633974483 * geo[5] * geo[5])
    if ratio > 0.9:
        ratio = 0.9
    drag = 0.5 * p[14] * p[12] * abs(rel) * rel / ((1.0 - ratio) * (1.0 - ratio))
    mg = p[0] * p[15]
    b0 = -mg * geo[7] - drag
    b1 = -p[8] * phi - p[9] * (wphi - kap * v * geo[1])
    b2 = -p[8] * psi - p[9] * (wpsi - kap * v * geo[2]) - mg * geo[8] * p[7]
    m00 = p[0]
    m11 = p[1]
    m22 = p[2]
    m01 = 0.0
    m02 = 0.0
    m12 = 0.0
    jr = p[3] / (r * r)
    kt_g = p[17] * p[19]
    for i in range(3):
        a1 = rho * _CPHI[i]
        a2 = rho * _CPSI[i]
        if mode[i] == 0.0:
            w = (v + a1 * wphi + a2 * wpsi) / r
        else:
            w = y[6 + i]
        tau = p[20] * kt_g * (volts[i] - kt_g * w) / p[18] - p[21] * w
        out[3 + i] = tau
        if mode[i] == 0.0:
            f = tau / r
            m00 += jr
            m01 += jr * a1
            m02 += jr * a2
            m11 += jr * a1 * a1
            m12 += jr * a1 * a2
            m22 += jr * a2 * a2
        else:
            f = fslip[i]
        b0 += f
        b1 += a1 * f
        b2 += a2 * f
    c00 = m11 * m22 - m12 * m12
    c01 = m12 * m02 - m01 * m22
    c02 = m01 * m12 - m11 * m02
    c11 = m00 * m22 - m02 * m02
    c12 = m02 * m01 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    inv = 1.0 / (m00 * c00 + m01 * c01 + m02 * c02)
    out[0] = (c00 * b0 + c01 * b1 + c02 * b2) * inv
    out[1] = (c01 * b0 + c11 * b1 + c12 * b2) * inv
    out[2] = (c02 * b0 + c12 * b1 + c22 * b2) * inv


@njit(inline=True)
def plant_derivative(p, geo, y, volts, mode, fslip, dy, work):
    """Time derivative ``dy`` of the continuous plant state ``y`` = ``x[:13]`` (order of :class:`X`).

    ``geo`` is the local geometry from :func:`local_geometry`; ``mode[i]`` is 0 for a rolling
    wheel, 1 for a slipping one with friction force ``fslip[i]`` [N]; ``work`` is scratch (>= 6).
    """
    _accelerations(p, geo, y, volts, mode, fslip, work)
    rho = 0.5 * geo[5]
    v = y[1]
    r = p[4]
    dy[0] = v
    dy[1] = work[0]
    dy[2] = y[3] - geo[0] * v * geo[1]
    dy[3] = work[1]
    dy[4] = y[5] - geo[0] * v * geo[2]
    dy[5] = work[2]
    power = p[22]
    for i in range(3):
        a1 = rho * _CPHI[i]
        a2 = rho * _CPSI[i]
        if mode[i] == 0.0:
            w = (v + a1 * y[3] + a2 * y[5]) / r
            dy[6 + i] = (work[0] + a1 * work[1] + a2 * work[2]) / r
        else:
            w = y[6 + i]
            dy[6 + i] = (work[3 + i] - r * fslip[i]) / p[3]
        dy[9 + i] = w
        cur = (volts[i] - p[17] * p[19] * w) / p[18]
        pw = volts[i] * cur
        if pw > 0.0:
            power += pw
    dy[12] = power


@njit(inline=True)
def contact_forces(p, geo, y, volts, mode, fslip, forces, work):
    """Axial contact forces F_i [N] in mode ``mode`` (a rolling wheel's is its constraint force)."""
    _accelerations(p, geo, y, volts, mode, fslip, work)
    rho = 0.5 * geo[5]
    r = p[4]
    for i in range(3):
        if mode[i] == 0.0:
            wdot = (work[0] + rho * _CPHI[i] * work[1] + rho * _CPSI[i] * work[2]) / r
            forces[i] = (work[3 + i] - p[3] * wdot) / r
        else:
            forces[i] = fslip[i]


@njit(inline=True)
def normal_forces(p, geo, contact, out):
    """Wheel normal forces N_i [N]: spring preload plus the weight's share, 0 without contact."""
    for i in range(3):
        n = p[10] + (2.0 / 3.0) * p[0] * p[15] * geo[8] * _CPSI[i]
        if n < 0.0:
            n = 0.0
        out[i] = n * contact[i]


#: shape of the scratch array of :func:`plant_step`
WORK_SHAPE = (13, 16)


@njit
def plant_step(p, tab, x, volts, dt, work):
    """Advance the plant state ``x`` (:class:`X`) in place by one fixed step ``dt`` [s].

    Voltages ``volts`` [V] are held over the step (zero-order hold of the wheel PID). Each wheel's
    mode is decided at the start of the step: a slipping wheel keeps slipping until its slip
    velocity changes sign; a rolling wheel whose constraint force would exceed mu N_i slips
    (largest excess first); a wheel over a branch opening spins free. The pipe geometry is that at
    the start of the step. Classical RK4; then the jam check. ``work``: scratch, shape WORK_SHAPE.
    """
    y = work[0]
    k1 = work[1]
    k2 = work[2]
    k3 = work[3]
    k4 = work[4]
    yt = work[5]
    geo = work[6]
    mode = work[7]
    fslip = work[8]
    nrm = work[9]
    contact = work[10]
    forces = work[11]
    scratch = work[12]
    r = p[4]
    k = find_segment(tab, x[0], x[16])
    x[16] = k
    local_geometry(tab, k, x[0], geo)
    rho = 0.5 * geo[5]
    lost = 0
    for i in range(3):
        contact[i] = wheel_contact(tab, k, x[0], rho, i)
        if contact[i] == 0.0:
            lost += 1 << i
    x[18] = lost
    normal_forces(p, geo, contact, nrm)
    for j in range(13):
        y[j] = x[j]
    for i in range(3):
        if contact[i] == 0.0:
            mode[i] = 1.0
            fslip[i] = 0.0
        elif x[13 + i] != 0.0:
            mode[i] = 1.0
            fslip[i] = x[13 + i] * p[11] * nrm[i]
        else:
            mode[i] = 0.0
            fslip[i] = 0.0
    for _ in range(3):
        contact_forces(p, geo, y, volts, mode, fslip, forces, scratch)
        worst = -1
        excess = 1.0
        for i in range(3):
            if mode[i] == 0.0:
                lim = p[11] * nrm[i]
                e = abs(forces[i]) / lim if lim > 0.0 else 1e9
                if e > excess:
                    excess = e
                    worst = i
        if worst < 0:
            break
        mode[worst] = 1.0
        fslip[worst] = p[11] * nrm[worst] * (1.0 if forces[worst] > 0.0 else -1.0)
        a1 = rho * _CPHI[worst]
        a2 = rho * _CPSI[worst]
        y[6 + worst] = (y[1] + a1 * y[3] + a2 * y[5]) / r
    plant_derivative(p, geo, y, volts, mode, fslip, k1, scratch)
    for j in range(13):
        yt[j] = y[j] + 0.5 * dt * k1[j]
    plant_derivative(p, geo, yt, volts, mode, fslip, k2, scratch)
    for j in range(13):
        yt[j] = y[j] + 0.5 * dt * k2[j]
    plant_derivative(p, geo, yt, volts, mode, fslip, k3, scratch)
    for j in range(13):
        yt[j] = y[j] + dt * k3[j]
    plant_derivative(p, geo, yt, volts, mode, fslip, k4, scratch)
    for j in range(13):
        x[j] = y[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for i in range(3):
        a1 = rho * _CPHI[i]
        a2 = rho * _CPSI[i]
        roll = (x[1] + a1 * x[3] + a2 * x[5]) / r
        if mode[i] == 0.0:
            x[6 + i] = roll
            x[13 + i] = 0.0
        else:
            sig1 = x[6 + i] - roll
            if contact[i] == 0.0:
                x[13 + i] = 0.0 if abs(sig1) < 1e-9 else (1.0 if sig1 > 0.0 else -1.0)
            elif fslip[i] * sig1 <= 0.0:
                x[6 + i] = roll  # the slip velocity crossed zero: rolling again
                x[13 + i] = 0.0
            else:
                x[13 + i] = 1.0 if fslip[i] > 0.0 else -1.0
    k = find_segment(tab, x[0], x[16])
    x[16] = k
    local_geometry(tab, k, x[0], geo)
    clear = end_clearance(x[2], x[4], geo[0], geo[3], geo[4], 0.5 * geo[5], p[6], p[5])
    if clear < 0.0 or abs(x[2]) > 1.4 or abs(x[4]) > 1.4:
        x[17] = 1.0
