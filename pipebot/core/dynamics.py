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
    try:  # numba's (underscored) option to compile without its reference-counting runtime
        from numba.core.cpu import CPUTargetOptions as _CPUTargetOptions

        _NRT_OPTION = hasattr(_CPUTargetOptions, "_nrt")
    except ImportError:  # pragma: no cover - another numba layout: keep the runtime
        _NRT_OPTION = False

    def njit(fn=None, *, inline: bool = False, refcount: bool = True):
        """Compile ``fn`` with numba (cached on disk; ``inline``: inlined into its callers).

        ``refcount=False`` compiles without numba's reference-counting runtime (NRT): for a kernel
        that only reads and writes the arrays it is given (no allocation, no array returned) it
        drops the atomic incref/decref calls numba otherwise makes on each array argument and view.
        """
        opts = {"cache": True, "error_model": "numpy", "inline": "always" if inline else "never"}
        if not refcount and _NRT_OPTION:
            opts["_nrt"] = False
        return _numba_njit(**opts)(fn) if fn is not None else _numba_njit(**opts)

except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False

    def njit(fn=None, *, inline: bool = False, refcount: bool = True):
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

#
# How the step is organised for speed (the equations are those above, evaluated in the same order
# of floating-point operations, so the results are bit-identical to a plain evaluation):
# everything that is constant over one step (the geometry and its trigonometry, the wheels' moment
# arms, the drag's area factor, the rolling/slipping mode's 3x3 mass matrix and its cofactors) is
# computed once per step; the RK4 stages work on plain floats (tuples), not on arrays; the first
# stage reuses the accelerations of the traction check; the accelerations of rolling wheels, which
# are overwritten by the rolling constraint at the end of the step, are not integrated.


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
def _along(tab, k, s):
    """``(sig, frac)``: distance of ``s`` from the start of segment ``k``, clamped to the
    segment, and that as a fraction of its length (0 for a segment of length 0)."""
    sig = s - tab[k, 0]
    length = tab[k, 1]
    if sig < 0.0:
        sig = 0.0
    if sig > length:
        sig = length
    return sig, (sig / length if length > 0.0 else 0.0)


@njit(inline=True)
def _diameter(tab, k, s):
    """Pipe diameter at ``s`` in segment ``k`` (linear taper; ``s`` clamped to the segment)."""
    frac = _along(tab, k, s)[1]
    return tab[k, 7] + (tab[k, 8] - tab[k, 7]) * frac


@njit(inline=True)
def _geometry(tab, k, s):
    """:func:`local_geometry` as a tuple (kappa, b_phi, b_psi, n_l, n_u, D, flow, sin, cos)."""
    sig, frac = _along(tab, k, s)
    kap = tab[k, 2]
    ks = kap * sig
    if ks == 0.0:
        # straight (or the arc's start): cos(0) = 1 and sin(+-0) = +-0 exactly, without libm
        tz = tab[k, 10] + ks * tab[k, 11]
    else:
        tz = math.cos(ks) * tab[k, 10] + math.sin(ks) * tab[k, 11]
    if tz > 1.0:
        tz = 1.0
    if tz < -1.0:
        tz = -1.0
    return (kap, tab[k, 3], tab[k, 4], tab[k, 5], tab[k, 6], tab[k, 7] + (tab[k, 8] - tab[k, 7]) * frac,
            tab[k, 9], tz, math.sqrt(1.0 - tz * tz))


@njit(inline=True)
def local_geometry(tab, k, s, out):
    """Pipe geometry at ``s`` in segment ``k``: out = [kappa, b_phi, b_psi, n_l, n_u, D, flow,
    sin(alpha), cos(alpha)]."""
    g = _geometry(tab, k, s)
    out[0] = g[0]
    out[1] = g[1]
    out[2] = g[2]
    out[3] = g[3]
    out[4] = g[4]
    out[5] = g[5]
    out[6] = g[6]
    out[7] = g[7]
    out[8] = g[8]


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
def _jammed(phi, psi, kappa, n_l, n_u, r_pipe, half_len, hub_r):
    """True when the body meets the wall (:func:`end_clearance` < 0) or tilts past 1.4 rad.

    The exact clearance is only evaluated when a cheap bound cannot rule a contact out: for
    ``|phi|, |psi| <= 0.5`` (where ``|tan a| <= 1.093 |a|``) each end lies within
    ``1.1 l (|phi| + |psi|)`` of the pipe's tangent line, whose point there is within
    ``kappa l^2 / 2`` of the centreline, so the clearance is at least
    ``r - r_hub - l (1.1 (|phi| + |psi|) + kappa l / 2)``; a margin of 1e-9 m covers rounding
    (very gentle arcs, 1e-12 < kappa < 1e-3, always take the exact path).
    """
    aphi = abs(phi)
    apsi = abs(psi)
    if aphi > 1.4 or apsi > 1.4:
        return True
    if (aphi <= 0.5 and apsi <= 0.5 and (kappa <= 1e-12 or kappa >= 1e-3)
            and r_pipe - hub_r - half_len * (1.1 * (aphi + apsi) + 0.5 * max(kappa, 0.0) * half_len)
            > 1e-9):
        return False
    return end_clearance(phi, psi, kappa, n_l, n_u, r_pipe, half_len, hub_r) < 0.0


@njit(inline=True)
def _body_constants(p, geo):
    """What the body equations hold constant over a step, from the parameters and the geometry.

    (kappa, b_phi, b_psi, u_f, rho, 1/2 rho_w C_d A, (1 - A/A_pipe)^2, -m g sin(alpha),
    m g cos(alpha) e, k_t, c_t, R, J/R^2, k_t G, eta G k_t (motor torque per volt x R_a), R_a,
    b G^2, J, P_hotel). ``geo`` is indexable like :func:`local_geometry`'s output.
    """
    ratio = p[13] / (0.7853981633974483 * geo[5] * geo[5])
    if ratio > 0.9:
        ratio = 0.9
    mg = p[0] * p[15]
    r = p[4]
    kt_g = p[17] * p[19]
    return (geo[0], geo[1], geo[2], geo[6], 0.5 * geo[5], 0.5 * p[14] * p[12],
            (1.0 - ratio) * (1.0 - ratio), -mg * geo[7], mg * geo[8] * p[7], p[8], p[9], r,
            p[3] / (r * r), kt_g, p[20] * kt_g, p[18], p[21], p[3], p[22])


@njit(inline=True)
def _mass_cofactors(m_b, i_phi, i_psi, jr, arms, roll):
    """Cofactors and inverse determinant of ``M_b + J/R^2 sum_rolling a_i a_i^T`` (symmetric 3x3).

    ``arms`` = (rho c_phi,1..3, rho c_psi,1..3); ``roll[i]``: wheel i rolls. Returns
    (c00, c01, c02, c11, c12, c22, 1/det).
    """
    m00 = m_b
    m11 = i_phi
    m22 = i_psi
    m01 = 0.0
    m02 = 0.0
    m12 = 0.0
    for i in range(3):
        if roll[i]:
            a1 = arms[i]
            a2 = arms[3 + i]
            m00 += jr
            m01 += jr * a1
            m02 += jr * a2
            m11 += jr * a1 * a1
            m12 += jr * a1 * a2
            m22 += jr * a2 * a2
    c00 = m11 * m22 - m12 * m12
    c01 = m12 * m02 - m01 * m22
    c02 = m01 * m12 - m11 * m02
    c11 = m00 * m22 - m02 * m02
    c12 = m02 * m01 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    return c00, c01, c02, c11, c12, c22, 1.0 / (m00 * c00 + m01 * c01 + m02 * c02)


@njit(inline=True)
def _wheel(rolling, a1, a2, v, wphi, wpsi, w_slip, volt, fslip, q):
    """One wheel in :func:`_solve`: (speed, V - k_t G w, shaft torque, axial force on the body)."""
    r = q[11]
    w = (v + a1 * wphi + a2 * wpsi) / r if rolling else w_slip
    bal = volt - q[13] * w
    tau = q[14] * bal / q[15] - q[16] * w
    return w, bal, tau, (tau / r if rolling else fslip)


@njit(inline=True)
def _solve(q, minv, arms, roll, fslip, volts, v, phi, wphi, psi, wpsi, w_slip):
    """Body accelerations (Eqs. 1-3 with the rolling wheels eliminated) at one state.

    ``q``: :func:`_body_constants`; ``minv``: :func:`_mass_cofactors` for the mode ``roll``;
    ``fslip``: friction force of each slipping wheel [N]; ``volts``: the held voltages; ``w_slip``:
    the wheel speeds (read for slipping wheels only); all 3-tuples. Returns (dv/dt, dw_phi/dt,
    dw_psi/dt, dphi/dt, dpsi/dt, w, V - k_t G w, tau) with the last three per wheel (3-tuples):
    each wheel's speed (``a_i . u / R`` when rolling), armature voltage balance and shaft torque.
    """
    c00, c01, c02, c11, c12, c22, inv = minv
    rel = v - q[3]
    drag = q[5] * abs(rel) * rel / q[6]
    b0 = q[7] - drag
    dphi = wphi - q[0] * v * q[1]
    dpsi = wpsi - q[0] * v * q[2]
    b1 = -q[9] * phi - q[10] * dphi
    b2 = -q[9] * psi - q[10] * dpsi - q[8]
    w0, bal0, tau0, f = _wheel(roll[0], arms[0], arms[3], v, wphi, wpsi, w_slip[0], volts[0], fslip[0], q)
    b0 += f
    b1 += arms[0] * f
    b2 += arms[3] * f
    w1, bal1, tau1, f = _wheel(roll[1], arms[1], arms[4], v, wphi, wpsi, w_slip[1], volts[1], fslip[1], q)
    b0 += f
    b1 += arms[1] * f
    b2 += arms[4] * f
    w2, bal2, tau2, f = _wheel(roll[2], arms[2], arms[5], v, wphi, wpsi, w_slip[2], volts[2], fslip[2], q)
    b0 += f
    b1 += arms[2] * f
    b2 += arms[5] * f
    return ((c00 * b0 + c01 * b1 + c02 * b2) * inv, (c01 * b0 + c11 * b1 + c12 * b2) * inv,
            (c02 * b0 + c12 * b1 + c22 * b2) * inv, dphi, dpsi, (w0, w1, w2), (bal0, bal1, bal2),
            (tau0, tau1, tau2))


@njit(inline=True)
def _wheel_rates(rolling, a1, a2, sol, tau, fslip, q, full):
    """d(wheel speed)/dt of one wheel (rolling: the constraint's, computed only with ``full``)."""
    if rolling:
        return (sol[0] + a1 * sol[1] + a2 * sol[2]) / q[11] if full else 0.0
    return (tau - q[11] * fslip) / q[17]


@njit(inline=True)
def _power(p_hotel, volts, bal, r_a):
    """Battery power: hotel load plus each motor's electrical power V i when positive."""
    power = p_hotel
    for i in range(3):
        pw = volts[i] * (bal[i] / r_a)
        if pw > 0.0:
            power += pw
    return power


@njit(inline=True)
def _rates(q, arms, roll, fslip, volts, v, sol, full):
    """Time derivative of the continuous state (order of :class:`X`, 13 floats) from :func:`_solve`.

    ``full`` False leaves the rolling wheels' accelerations at 0: the step overwrites those
    wheels' speeds with the rolling constraint, so they are not integrated.
    """
    w = sol[5]
    tau = sol[7]
    return (v, sol[0], sol[3], sol[1], sol[4], sol[2],
            _wheel_rates(roll[0], arms[0], arms[3], sol, tau[0], fslip[0], q, full),
            _wheel_rates(roll[1], arms[1], arms[4], sol, tau[1], fslip[1], q, full),
            _wheel_rates(roll[2], arms[2], arms[5], sol, tau[2], fslip[2], q, full),
            w[0], w[1], w[2], _power(q[18], volts, sol[6], q[15]))


@njit(inline=True)
def _arms(rho):
    """Moment arms (rho c_phi,1..3, rho c_psi,1..3) of the wheels (Eqs. 2-3)."""
    return (rho * _CPHI[0], rho * _CPHI[1], rho * _CPHI[2], rho * _CPSI[0], rho * _CPSI[1],
            rho * _CPSI[2])


@njit
def plant_derivative(p, geo, y, volts, mode, fslip, dy, work):
    """Time derivative ``dy`` of the continuous plant state ``y`` = ``x[:13]`` (order of :class:`X`).

    ``geo`` is the local geometry from :func:`local_geometry`; ``mode[i]`` is 0 for a rolling
    wheel, 1 for a slipping one with friction force ``fslip[i]`` [N]; ``work`` is unused (kept for
    the signature). :func:`plant_step` evaluates the same expressions on plain floats.
    """
    q = _body_constants(p, geo)
    arms = _arms(q[4])
    roll = (mode[0] == 0.0, mode[1] == 0.0, mode[2] == 0.0)
    fs = (fslip[0], fslip[1], fslip[2])
    vt = (volts[0], volts[1], volts[2])
    minv = _mass_cofactors(p[0], p[1], p[2], q[12], arms, roll)
    sol = _solve(q, minv, arms, roll, fs, vt, y[1], y[2], y[3], y[4], y[5], (y[6], y[7], y[8]))
    d = _rates(q, arms, roll, fs, vt, y[1], sol, True)
    for j in range(13):
        dy[j] = d[j]


@njit(inline=True)
def _axial_force(rolling, a1, a2, sol, tau, fslip, q):
    """Axial contact force of one wheel [N]: a rolling wheel's constraint force, or ``fslip``."""
    if rolling:
        wdot = (sol[0] + a1 * sol[1] + a2 * sol[2]) / q[11]
        return (tau - q[17] * wdot) / q[11]
    return fslip


@njit
def contact_forces(p, geo, y, volts, mode, fslip, forces, work):
    """Axial contact forces F_i [N] in mode ``mode`` (a rolling wheel's is its constraint force).

    Arguments as :func:`plant_derivative`.
    """
    q = _body_constants(p, geo)
    arms = _arms(q[4])
    roll = (mode[0] == 0.0, mode[1] == 0.0, mode[2] == 0.0)
    fs = (fslip[0], fslip[1], fslip[2])
    minv = _mass_cofactors(p[0], p[1], p[2], q[12], arms, roll)
    sol = _solve(q, minv, arms, roll, fs, (volts[0], volts[1], volts[2]), y[1], y[2], y[3], y[4],
                 y[5], (y[6], y[7], y[8]))
    tau = sol[7]
    for i in range(3):
        forces[i] = _axial_force(roll[i], arms[i], arms[3 + i], sol, tau[i], fs[i], q)


@njit(inline=True)
def _normal_force(p, cos_alpha, i):
    """Normal force of wheel ``i`` in contact [N]: spring preload plus the weight's share (>= 0)."""
    n = p[10] + (2.0 / 3.0) * p[0] * p[15] * cos_alpha * _CPSI[i]
    if n < 0.0:
        n = 0.0
    return n


@njit
def normal_forces(p, geo, contact, out):
    """Wheel normal forces N_i [N]: spring preload plus the weight's share, 0 without contact."""
    for i in range(3):
        out[i] = _normal_force(p, geo[8], i) * contact[i]


@njit(inline=True)
def _most_excessive(q, arms, roll, sol, lims):
    """The rolling wheel whose constraint force exceeds its traction limit ``lims[i]`` the most.

    Returns (index or -1, its force [N]). A wheel without normal force cannot roll.
    """
    tau = sol[7]
    worst = -1
    excess = 1.0
    f_worst = 0.0
    for i in range(3):
        if roll[i]:
            f = _axial_force(True, arms[i], arms[3 + i], sol, tau[i], 0.0, q)
            lim = lims[i]
            if lim > 0.0:
                # |f| / lim > 1 exactly when |f| > lim: divide only for a wheel over its limit
                e = abs(f) / lim if abs(f) > lim else 0.0
            else:
                e = 1e9
            if e > excess:
                excess = e
                worst = i
                f_worst = f
    return worst, f_worst


#: shape of the scratch array of :func:`plant_step`
WORK_SHAPE = (13, 16)


@njit(refcount=False)
def plant_step(p, tab, x, volts, dt, work):
    """Advance the plant state ``x`` (:class:`X`) in place by one fixed step ``dt`` [s].

    Voltages ``volts`` [V] are held over the step (zero-order hold of the wheel PID). Each wheel's
    mode is decided at the start of the step: a slipping wheel keeps slipping until its slip
    velocity changes sign; a rolling wheel whose constraint force would exceed mu N_i slips
    (largest excess first); a wheel over a branch opening spins free. The pipe geometry is that at
    the start of the step. Classical RK4; then the jam check. ``work`` (shape WORK_SHAPE) is not
    used: the step keeps its intermediate values in plain floats (the argument stays for callers).
    """
    r = p[4]
    s = x[0]
    k = find_segment(tab, s, x[16])
    x[16] = k
    geo = _geometry(tab, k, s)
    q = _body_constants(p, geo)
    rho = q[4]
    arms = _arms(rho)
    c0 = wheel_contact(tab, k, s, rho, 0)
    c1 = wheel_contact(tab, k, s, rho, 1)
    c2 = wheel_contact(tab, k, s, rho, 2)
    x[18] = (0 if c0 != 0.0 else 1) + (0 if c1 != 0.0 else 2) + (0 if c2 != 0.0 else 4)
    contact = (c0, c1, c2)
    nrm = (_normal_force(p, geo[8], 0) * c0, _normal_force(p, geo[8], 1) * c1,
           _normal_force(p, geo[8], 2) * c2)
    mu = p[11]
    lims = (mu * nrm[0], mu * nrm[1], mu * nrm[2])
    slip = (x[13], x[14], x[15])
    roll = (c0 != 0.0 and slip[0] == 0.0, c1 != 0.0 and slip[1] == 0.0, c2 != 0.0 and slip[2] == 0.0)
    fs = (slip[0] * mu * nrm[0] if c0 != 0.0 else 0.0, slip[1] * mu * nrm[1] if c1 != 0.0 else 0.0,
          slip[2] * mu * nrm[2] if c2 != 0.0 else 0.0)
    v = x[1]
    phi = x[2]
    wphi = x[3]
    psi = x[4]
    wpsi = x[5]
    ws = (x[6], x[7], x[8])
    vt = (volts[0], volts[1], volts[2])
    # traction: rolling wheels whose constraint force exceeds mu N_i slip, largest excess first
    minv = _mass_cofactors(p[0], p[1], p[2], q[12], arms, roll)
    sol = _solve(q, minv, arms, roll, fs, vt, v, phi, wphi, psi, wpsi, ws)
    for _ in range(3):
        worst, f_worst = _most_excessive(q, arms, roll, sol, lims)
        if worst < 0:
            break
        f_new = lims[worst] * (1.0 if f_worst > 0.0 else -1.0)
        w_new = (v + arms[worst] * wphi + arms[3 + worst] * wpsi) / r
        if worst == 0:
            roll = (False, roll[1], roll[2])
            fs = (f_new, fs[1], fs[2])
            ws = (w_new, ws[1], ws[2])
        elif worst == 1:
            roll = (roll[0], False, roll[2])
            fs = (fs[0], f_new, fs[2])
            ws = (ws[0], w_new, ws[2])
        else:
            roll = (roll[0], roll[1], False)
            fs = (fs[0], fs[1], f_new)
            ws = (ws[0], ws[1], w_new)
        minv = _mass_cofactors(p[0], p[1], p[2], q[12], arms, roll)
        sol = _solve(q, minv, arms, roll, fs, vt, v, phi, wphi, psi, wpsi, ws)
    # classical RK4; the first stage is the traction check's solution at the step's start
    h2 = 0.5 * dt
    k1 = _rates(q, arms, roll, fs, vt, v, sol, False)
    v2 = v + h2 * k1[1]
    sol = _solve(q, minv, arms, roll, fs, vt, v2, phi + h2 * k1[2], wphi + h2 * k1[3],
                 psi + h2 * k1[4], wpsi + h2 * k1[5],
                 (ws[0] + h2 * k1[6], ws[1] + h2 * k1[7], ws[2] + h2 * k1[8]))
    k2 = _rates(q, arms, roll, fs, vt, v2, sol, False)
    v3 = v + h2 * k2[1]
    sol = _solve(q, minv, arms, roll, fs, vt, v3, phi + h2 * k2[2], wphi + h2 * k2[3],
                 psi + h2 * k2[4], wpsi + h2 * k2[5],
                 (ws[0] + h2 * k2[6], ws[1] + h2 * k2[7], ws[2] + h2 * k2[8]))
    k3 = _rates(q, arms, roll, fs, vt, v3, sol, False)
    v4 = v + dt * k3[1]
    sol = _solve(q, minv, arms, roll, fs, vt, v4, phi + dt * k3[2], wphi + dt * k3[3],
                 psi + dt * k3[4], wpsi + dt * k3[5],
                 (ws[0] + dt * k3[6], ws[1] + dt * k3[7], ws[2] + dt * k3[8]))
    k4 = _rates(q, arms, roll, fs, vt, v4, sol, False)
    y = (s, v, phi, wphi, psi, wpsi, ws[0], ws[1], ws[2], x[9], x[10], x[11], x[12])
    h6 = dt / 6.0
    for j in range(13):
        x[j] = y[j] + h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    for i in range(3):
        a1 = arms[i]
        a2 = arms[3 + i]
        rolled = (x[1] + a1 * x[3] + a2 * x[5]) / r
        if roll[i]:
            x[6 + i] = rolled
            x[13 + i] = 0.0
        else:
            sig1 = x[6 + i] - rolled
            if contact[i] == 0.0:
                x[13 + i] = 0.0 if abs(sig1) < 1e-9 else (1.0 if sig1 > 0.0 else -1.0)
            elif fs[i] * sig1 <= 0.0:
                x[6 + i] = rolled  # the slip velocity crossed zero: rolling again
                x[13 + i] = 0.0
            else:
                x[13 + i] = 1.0 if fs[i] > 0.0 else -1.0
    s = x[0]
    k = find_segment(tab, s, k)
    x[16] = k
    if _jammed(x[2], x[4], tab[k, 2], tab[k, 5], tab[k, 6], 0.5 * _diameter(tab, k, s), p[6], p[5]):
        x[17] = 1.0
