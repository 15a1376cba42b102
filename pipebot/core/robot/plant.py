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

Truth-world disturbances (:mod:`pipebot.core.robot.disturbances`): the friction coefficient is
``mu`` times the segment's ``G.TRACTION`` factor (1 unless the world varies it pipe by pipe), and
the flow ``u_f`` of the drag is the segment's mean flow times ``1 + I xi``, a turbulent fluctuation
read at the sweep ``X.FLOW_SWEEP`` (none without a turbulence table). Pipe joints are plain
geometry: short arcs of the truth route.

Integration: classical RK4 at the wheel-PID step (default 5 ms), the rolling/slipping mode and the
pipe geometry held over one step; ``tests/core/test_dynamics.py`` checks it against
``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-11).

The per-step functions are plain-float kernels compiled by numba (:mod:`pipebot.core._jit`); their
arrays are indexed by the named slots :class:`X` (state), :class:`P` (parameters) and :class:`G`
(route geometry), their intermediate tuples by the layouts ``GEO_*``, ``Q_*`` and ``SOL_*``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from pipebot.core._jit import njit
from pipebot.core.geometry.frames import SIDES_LU, side_lu
from pipebot.core.robot.wheels import (
    WHEEL_ANGLES_RAD,
    WHEEL_DIR_L,
    WHEEL_DIR_U,
    opening_half_length,
)
from pipebot.mission.robot import Robot
from pipebot.units import G_M_PER_S2, RHO_WATER_KG_PER_M3

#: moment arms per unit contact radius (Eq. 2 about phi, symmetric Eq. 3 about psi)
C_PHI = -np.sin(WHEEL_ANGLES_RAD)
C_PSI = np.cos(WHEEL_ANGLES_RAD)
# the same as tuples: compile-time constants inside the kernels
_CPHI = tuple(float(c) for c in C_PHI)
_CPSI = tuple(float(c) for c in C_PSI)
_DIR_L = tuple(float(c) for c in WHEEL_DIR_L)
_DIR_U = tuple(float(c) for c in WHEEL_DIR_U)


class X(IntEnum):
    """The world's state vector indices (float64 1-D array): the plant's, then what the world's
    sensors keep between ticks (the IMU's bias walk, its sums over a reading period)."""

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
    V_PREV = 19  # axial speed at the last tick [m/s] (the accelerometer's dv/dt)
    GWALK0 = 20  # the gyro bias's random walk, per axis (roll, phi, psi) [rad/s]
    GWALK1 = 21
    GWALK2 = 22
    IMU_G0 = 23  # the gyro's samples integrated over the current reading period [rad]
    IMU_G1 = 24
    IMU_G2 = 25
    IMU_A0 = 26  # the accelerometer's samples summed over the current reading period [m/s^2]
    IMU_A1 = 27
    IMU_A2 = 28
    IMU_N = 29  # samples in the current reading period
    LAST_OUT_TICK = 30  # the last tick after which |phi| or |psi| was outside +-2 deg (-1: none)
    FLOW_SWEEP = 31  # how far the turbulent flow's pattern has swept past the robot [diameters]


N_STATE = len(X)
#: continuous part of the state (integrated by RK4): X.S .. X.ENERGY_J
N_CONTINUOUS = int(X.ENERGY_J) + 1
# the same slots as plain ints, for the kernels' tuples of rates (numba indexes a tuple only by a
# constant int, not by an IntEnum member)
XT_V, XT_PHI, XT_PHI_RATE, XT_PSI, XT_PSI_RATE, XT_W1, XT_W2, XT_W3 = (
    int(X.V), int(X.PHI), int(X.PHI_RATE), int(X.PSI), int(X.PSI_RATE), int(X.W1), int(X.W2), int(X.W3))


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
    LZ0 = 18  # world-z components of the start frame's left and up axes, and of the arc's axis b
    UZ0 = 19
    BZ = 20
    TRACTION = 21  # factor on the wall friction coefficient mu (truth world: varies pipe by pipe)


N_GEOM = len(G)

# Layouts of the kernels' intermediate tuples (numba indexes a tuple only by a constant int).
#: local geometry at the robot (:func:`local_geometry`): curvature [1/m], turn axis (phi, psi),
#: arc normal (l, u), diameter [m], flow [m/s], sin and cos of the slope alpha
(GEO_KAPPA, GEO_B_PHI, GEO_B_PSI, GEO_N_L, GEO_N_U, GEO_DIAMETER, GEO_FLOW, GEO_SIN_ALPHA,
 GEO_COS_ALPHA) = range(9)
N_GEO = 9
#: what the body equations hold constant over a step (:func:`_body_constants`)
(Q_KAPPA, Q_B_PHI, Q_B_PSI, Q_FLOW, Q_RHO, Q_HALF_RHO_CDA, Q_BLOCKAGE, Q_GRAVITY_AXIAL,
 Q_GRAVITY_MOMENT, Q_K_TILT, Q_C_TILT, Q_WHEEL_R, Q_J_OVER_R2, Q_KT_G, Q_TORQUE_PER_VOLT, Q_RA,
 Q_B_WHEEL, Q_J_WHEEL, Q_P_HOTEL) = range(19)
#: what :func:`_solve` returns: accelerations, attitude rates, and per wheel (3-tuples) speed,
#: armature voltage balance and shaft torque
SOL_DV, SOL_DW_PHI, SOL_DW_PSI, SOL_DPHI, SOL_DPSI, SOL_W, SOL_BAL, SOL_TAU = range(8)



@dataclass(frozen=True)
class PlantParams:
    """Packed plant parameters for the kernels (see :class:`P`); built by :func:`plant_params`."""

    values: np.ndarray

    def __getitem__(self, key: P) -> float:
        return float(self.values[key])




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


#: how far the pipe goes on past an open end (the goal is a junction or a pipe the route does not
#: take): the plant runs on, and a robot this far past the end has missed its goal [m]
OPEN_END_RUN_M = 50.0


def route_tables(route, *, open_end_m: float | None = None,
                 traction_factors: np.ndarray | None = None) -> RouteTables:
    """Pack a compiled :class:`~pipebot.core.route.Route` (the *truth* geometry) for the plant.

    An open end (``end kind: open``) does not stop the pipe: the last straight is extended by
    ``open_end_m`` (default :data:`OPEN_END_RUN_M`; a cap or a route without an end entry keeps
    the route's length, where the front meets the wall). ``traction_factors``: one factor per
    segment on the wall friction coefficient (default 1: the robot's ``mu`` everywhere;
    :func:`pipebot.core.robot.disturbances.traction_factors`).

    Per segment: start arc length, length, curvature, the turn axis and direction in the
    (phi, psi) / (l, u) axes of the segment's start frame (constant along an arc because the frame
    turns with it), diameters, flow, the world-z components that give the slope, and the branch
    openings of a tee or cross passed along its run (``branch_side`` of its CT entry).
    """
    segs = route.segments
    tab = np.zeros((len(segs), N_GEOM))
    if traction_factors is None:
        tab[:, G.TRACTION] = 1.0
    else:
        f = np.asarray(traction_factors, dtype=float)
        if f.shape != (len(segs),) or not np.all(np.isfinite(f) & (f > 0)):
            raise ValueError(f"traction_factors must be {len(segs)} positive numbers (one per segment), "
                             f"got shape {f.shape}")
        tab[:, G.TRACTION] = f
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
        row[G.LZ0] = g.left[2]
        row[G.UZ0] = g.up[2]
        row[G.BZ] = float(np.cross(g.tangent, g.normal)[2])
        e = ct_by_index.get(g.config_index) if g.config_index >= 0 else None
        if (e is not None and g.kind == "straight" and e.type.value in ("tee", "cross")
                and e.action.value == "straight" and e.branch_side):
            sides = [s for s in e.branch_side.split("+") if s in SIDES_LU]
            row[G.N_OPEN] = len(sides[:2])
            for j, side in enumerate(sides[:2]):
                row[G.OPEN1_L + 2 * j], row[G.OPEN1_U + 2 * j] = SIDES_LU[side]
            row[G.OPEN_D] = g.length_m  # the run body is as long as the branch diameter
    end = route.ct[-1] if route.ct else None
    if (end is not None and end.type.value == "end" and end.end_kind == "open"
            and segs[-1].kind == "straight"):
        tab[-1, G.LENGTH] += OPEN_END_RUN_M if open_end_m is None else open_end_m
    tab.setflags(write=False)
    return RouteTables(tab, float(route.length_m))


# ----------------------------------------------------------------------------------------------
# Compiled geometry and clearance kernels (plain floats and arrays only; the body equations and
# the step are in pipebot.core.robot.body)


@njit(inline=True)
def find_segment(tab, s, hint):
    """Index of the segment holding arc length ``s``, searching from ``hint``."""
    n = tab.shape[0]
    k = int(hint)
    if k < 0:
        k = 0
    if k > n - 1:
        k = n - 1
    while k < n - 1 and s >= tab[k + 1, G.S0]:
        k += 1
    while k > 0 and s < tab[k, G.S0]:
        k -= 1
    return k


@njit(inline=True)
def _along(tab, k, s):
    """``(sig, frac)``: distance of ``s`` from the start of segment ``k``, clamped to the
    segment, and that as a fraction of its length (0 for a segment of length 0)."""
    sig = s - tab[k, G.S0]
    length = tab[k, G.LENGTH]
    if sig < 0.0:
        sig = 0.0
    if sig > length:
        sig = length
    return sig, (sig / length if length > 0.0 else 0.0)


@njit(inline=True)
def _diameter(tab, k, s):
    """Pipe diameter at ``s`` in segment ``k`` (linear taper; ``s`` clamped to the segment)."""
    frac = _along(tab, k, s)[1]
    return tab[k, G.D0] + (tab[k, G.D1] - tab[k, G.D0]) * frac


@njit(inline=True)
def _geometry(tab, k, s):
    """:func:`local_geometry` as a tuple (kappa, b_phi, b_psi, n_l, n_u, D, flow, sin, cos)."""
    sig, frac = _along(tab, k, s)
    kap = tab[k, G.KAPPA]
    ks = kap * sig
    if ks == 0.0:
        # straight (or the arc's start): cos(0) = 1 and sin(+-0) = +-0 exactly, without libm
        tz = tab[k, G.TZ0] + ks * tab[k, G.NZ0]
    else:
        tz = math.cos(ks) * tab[k, G.TZ0] + math.sin(ks) * tab[k, G.NZ0]
    if tz > 1.0:
        tz = 1.0
    if tz < -1.0:
        tz = -1.0
    return (kap, tab[k, G.B_PHI], tab[k, G.B_PSI], tab[k, G.N_L], tab[k, G.N_U], tab[k, G.D0] + (tab[k, G.D1] - tab[k, G.D0]) * frac,
            tab[k, G.FLOW], tz, math.sqrt(1.0 - tz * tz))


@njit(inline=True)
def local_geometry(tab, k, s, out):
    """Pipe geometry at ``s`` in segment ``k``: out = [kappa, b_phi, b_psi, n_l, n_u, D, flow,
    sin(alpha), cos(alpha)]."""
    g = _geometry(tab, k, s)
    out[GEO_KAPPA] = g[GEO_KAPPA]
    out[GEO_B_PHI] = g[GEO_B_PHI]
    out[GEO_B_PSI] = g[GEO_B_PSI]
    out[GEO_N_L] = g[GEO_N_L]
    out[GEO_N_U] = g[GEO_N_U]
    out[GEO_DIAMETER] = g[GEO_DIAMETER]
    out[GEO_FLOW] = g[GEO_FLOW]
    out[GEO_SIN_ALPHA] = g[GEO_SIN_ALPHA]
    out[GEO_COS_ALPHA] = g[GEO_COS_ALPHA]


@njit(inline=True)
def frame_z(tab, k, s):
    """World-z components ``(t_z, l_z, u_z)`` of the pipe frame at ``s`` in segment ``k``.

    On an arc the frame turns about b = t0 x n0: ``t = cos t0 + sin n0``, ``n = -sin t0 + cos n0``
    and, since ``l = n_l n - n_u b`` and ``u = n_u n + n_l b`` (l, u ⊥ t), their z components
    follow from ``n_z``; on a straight the frame is constant.
    """
    kap = tab[k, G.KAPPA]
    if kap == 0.0:
        return tab[k, G.TZ0], tab[k, G.LZ0], tab[k, G.UZ0]
    ks = kap * _along(tab, k, s)[0]
    c = math.cos(ks)
    sn = math.sin(ks)
    tz = c * tab[k, G.TZ0] + sn * tab[k, G.NZ0]
    nz = -sn * tab[k, G.TZ0] + c * tab[k, G.NZ0]
    n_l = tab[k, G.N_L]
    n_u = tab[k, G.N_U]
    return tz, n_l * nz - n_u * tab[k, G.BZ], n_u * nz + n_l * tab[k, G.BZ]


@njit(inline=True)
def wheel_contact(tab, k, s, rho, i):
    """1.0 if wheel ``i`` touches the wall at ``s`` (0.0 over a branch opening)."""
    row = tab[k]
    nopen = int(row[G.N_OPEN])
    if nopen == 0:
        return 1.0
    wl = _DIR_L[i]
    wu = _DIR_U[i]
    half_d = 0.5 * row[G.OPEN_D]
    centre = row[G.S0] + 0.5 * row[G.LENGTH]
    for j in range(nopen):
        half_len = opening_half_length(rho, half_d, wl, wu, row[G.OPEN1_L + 2 * j], row[G.OPEN1_U + 2 * j])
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


def jam_limit_rad(robot: Robot, diameter_m: float, radius_m: float | None, direction: str | None,
                  *, outward: bool = True) -> float:
    """Heading error at which the body jams in a bend (or straight pipe: radius None) [rad].

    ``outward``: the nose turned toward the bend's outer wall (the robot under-steering, as with
    equal wheel speeds); otherwise toward the inner wall. Found by bisection on the kernel's
    :func:`end_clearance`.
    """
    if direction is None:
        b_phi, b_psi, n_l, n_u, kappa = 1.0, 0.0, 1.0, 0.0, 0.0
    else:
        b_phi, b_psi = side_lu(direction)
        n_l, n_u = b_phi, b_psi  # b = t x n gives (b_phi, b_psi) = (n_l, n_u)
        kappa = 0.0 if radius_m is None else 1.0 / radius_m
    sign = -1.0 if outward else 1.0
    half, hub, r = 0.5 * robot.body_length_m, robot.hub_radius_m, diameter_m / 2

    def clear(a):
        return end_clearance(sign * a * b_phi, sign * a * b_psi, kappa, n_l, n_u, r, half, hub)

    lo, hi = 0.0, 1.4
    if clear(hi) >= 0:
        return hi
    if clear(lo) < 0:
        return 0.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if clear(mid) >= 0:
            lo = mid
        else:
            hi = mid
    return lo
