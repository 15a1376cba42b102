"""Plant dynamics: integrator convergence, motor and rolling kinematics, slip, openings, jam geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from pipebot.core.geometry.route import PieceSpec, compile_route
from pipebot.core.robot import body, plant, wheels
from pipebot.core.robot.disturbances import NO_TURBULENCE
from pipebot.mission.robot import Robot

D14 = 13.124 * 0.0254  # 14-in Sch 40 PVC inner diameter [m]


def _straight(length_m=20.0, d=D14):
    return compile_route([PieceSpec("straight", "route[0]", length_m=length_m, diameter_m=d),
                          PieceSpec("end", "route[1]")])


def _rhs(p, tab, volts):
    def f(_t, y):
        geo = np.zeros(9)
        plant.local_geometry(tab, plant.find_segment(tab, y[0], 0), y[0], geo)
        dy = np.zeros(13)
        body.plant_derivative(p, geo, y, volts, np.zeros(3), np.zeros(3), dy, np.zeros(16))
        return dy
    return f


def _run_steps(p, tab, x0, volts, dt, t_end):
    x = x0.copy()
    work = np.zeros(body.WORK_SHAPE)
    slipped = False
    for _ in range(round(t_end / dt)):
        body.plant_step(p, tab, NO_TURBULENCE, x, volts, dt, work)
        slipped |= bool(np.any(x[plant.X.SLIP1:plant.X.SLIP3 + 1] != 0))
    return x, slipped


def test_fixed_step_converges_to_solve_ivp():
    """RK4 at the 5 ms PID step is within 1e-9 rad of DOP853 (rtol 1e-12) and 4th order."""
    p = plant.plant_params(Robot()).values
    tab = plant.route_tables(_straight()).table
    volts = np.array([4.0, 2.5, 3.5])  # unequal: the body turns, accelerates; wheels roll
    x0 = np.zeros(plant.N_STATE)
    x0[plant.X.PHI], x0[plant.X.PSI], x0[plant.X.V] = math.radians(5), math.radians(-3), 0.05
    x0[plant.X.W1:plant.X.W3 + 1] = 0.05 / Robot().wheel_radius_m
    t_end = 1.0
    ref = solve_ivp(_rhs(p, tab, volts), (0, t_end), x0[:13], method="DOP853", rtol=1e-12,
                    atol=1e-12).y[:, -1]
    errs = {}
    for dt in (0.01, 0.005):
        x, slipped = _run_steps(p, tab, x0, volts, dt, t_end)
        assert not slipped
        errs[dt] = np.abs(x[:6] - ref[:6])
    assert ref[plant.X.V] > 0.2 and abs(ref[plant.X.PHI] - x0[plant.X.PHI]) > 0.01  # a non-trivial motion
    assert errs[0.005][[plant.X.PHI, plant.X.PSI]].max() < 1e-9
    assert errs[0.005][plant.X.V] < 1e-9
    assert errs[0.005][plant.X.S] < 1e-6
    ratio = errs[0.01][plant.X.PHI] / errs[0.005][plant.X.PHI]
    assert ratio > 8.0  # at least third order; RK4 gives ~16


def test_no_load_speed_matches_dc_motor_balance():
    """Equal voltages, level dry pipe: v = R eta G k_t V / (R_a b + eta G^2 k_t^2) (no drag, no tilt)."""
    robot = Robot(com_offset_m=0.0)
    m = robot.motor
    p = plant.plant_params(robot, fluid_density_kg_per_m3=1e-9).values
    tab = plant.route_tables(_straight(200.0)).table
    volts = np.full(3, 6.0)
    x, _ = _run_steps(p, tab, np.zeros(plant.N_STATE), volts, 0.005, 3.0)
    b = m.viscous_friction_nm_s_per_rad * m.gear_ratio**2
    eta_g_kt = m.gear_efficiency * m.gear_ratio * m.torque_constant_nm_per_a
    w = eta_g_kt * 6.0 / (m.resistance_ohm * b + eta_g_kt * m.gear_ratio * m.torque_constant_nm_per_a)
    assert x[plant.X.V] == pytest.approx(robot.wheel_radius_m * w, rel=1e-6)
    # Eq. (5) in rad/s: v = R w, all wheels equal
    assert np.allclose(x[plant.X.W1:plant.X.W3 + 1] * robot.wheel_radius_m, x[plant.X.V], rtol=1e-9)
    # energy: the electrical power V i of three motors plus the hotel load, at steady state
    cur = (6.0 - m.torque_constant_nm_per_a * m.gear_ratio * w) / m.resistance_ohm
    x2, _ = _run_steps(p, tab, x, volts, 0.005, 1.0)
    assert x2[plant.X.ENERGY_J] - x[plant.X.ENERGY_J] == pytest.approx(3 * 6.0 * cur + robot.hotel_power_w, rel=1e-4)


def test_equal_wheel_speeds_in_a_bend_grow_the_heading_error_at_kappa_v():
    """Rigid rolling with equal wheel speeds keeps the body's inertial heading: dphi/dt = -kappa v."""
    d = D14
    route = compile_route([PieceSpec("straight", "r[0]", length_m=0.5, diameter_m=d),
                           PieceSpec("bend", "r[1]", angle_rad=math.pi / 2, radius_d=1.0, direction="left"),
                           PieceSpec("straight", "r[2]", length_m=0.5), PieceSpec("end", "r[3]")])
    robot = Robot(com_offset_m=0.0, tilt_damping_nm_s_per_rad=0.0)
    p = plant.plant_params(robot).values
    tab = plant.route_tables(route).table
    x = np.zeros(plant.N_STATE)
    x[plant.X.S] = 0.5  # at the bend's entry
    v = 0.1
    x[plant.X.V] = v
    x[plant.X.W1:plant.X.W3 + 1] = v / robot.wheel_radius_m
    # voltage = back-EMF: the motors neither drive nor brake, the wheels roll on together
    volts = np.full(3, robot.motor.torque_constant_nm_per_a * robot.motor.gear_ratio * v / robot.wheel_radius_m)
    work = np.zeros(body.WORK_SHAPE)
    dt = 0.001
    for _ in range(10):  # 10 ms: the arm springs' moment has not yet turned the body
        body.plant_step(p, tab, NO_TURBULENCE, x, volts, dt, work)
    s_in = x[plant.X.S] - 0.5
    assert x[plant.X.PHI] == pytest.approx(-s_in / d, rel=0.01)  # kappa = 1/D, turn left is +phi
    assert abs(x[plant.X.PHI_RATE]) < 0.02 * v / d


@pytest.mark.parametrize("direction", ["left", "right", "up", "down"])
@pytest.mark.parametrize("radius_d", [0.5, 1.0, 1.5])
def test_vva_speeds_are_the_rigid_rolling_speeds_of_the_bend(direction, radius_d):
    """Body rates that follow the pipe (w = kappa v b) give wheel speeds v (1 + (r/R_b) cos beta_i),
    and with them the heading error relative to the pipe does not change."""
    from pipebot.core.robot.commands import turn_axis, vva_speed_ratios

    d = D14
    route = compile_route([PieceSpec("straight", "r[0]", length_m=0.5, diameter_m=d),
                           PieceSpec("bend", "r[1]", angle_rad=math.pi / 2, radius_d=radius_d,
                                     direction=direction),
                           PieceSpec("straight", "r[2]", length_m=0.5), PieceSpec("end", "r[3]")])
    robot = Robot()
    p = plant.plant_params(robot).values
    tab = plant.route_tables(route).table
    b_phi, b_psi = turn_axis(direction)
    v, kappa = 0.1, 1 / (radius_d * d)
    y = np.zeros(13)
    y[plant.X.S] = 0.6
    y[plant.X.V] = v
    y[plant.X.PHI_RATE], y[plant.X.PSI_RATE] = kappa * v * b_phi, kappa * v * b_psi
    geo = np.zeros(9)
    plant.local_geometry(tab, plant.find_segment(tab, 0.6, 0), 0.6, geo)
    assert geo[0] == pytest.approx(kappa) and (geo[1], geo[2]) == pytest.approx((b_phi, b_psi))
    rho = d / 2
    rolling = (v + rho * (plant.C_PHI * y[plant.X.PHI_RATE] + plant.C_PSI * y[plant.X.PSI_RATE])) / v
    assert rolling == pytest.approx(vva_speed_ratios(radius_d * d, d, direction))
    dy = np.zeros(13)
    body.plant_derivative(p, geo, y, np.full(3, 1.0), np.zeros(3), np.zeros(3), dy, np.zeros(16))
    assert abs(dy[plant.X.PHI]) < 1e-15 and abs(dy[plant.X.PSI]) < 1e-15


def test_traction_limit_makes_a_wheel_slip_and_caps_its_force():
    robot = Robot()
    p = plant.plant_params(robot).values
    tab = plant.route_tables(_straight()).table
    x = np.zeros(plant.N_STATE)
    volts = np.array([12.0, -12.0, 0.0])  # fight: far more than mu N at the contact
    work = np.zeros(body.WORK_SHAPE)
    body.plant_step(p, tab, NO_TURBULENCE, x, volts, 0.005, work)
    # wheel 2 (upper left, lighter) slips backward; wheel 1 at the bottom carries more weight and rolls
    assert x[plant.X.SLIP2] == -1.0 and x[plant.X.SLIP1] == 0.0
    assert x[plant.X.W2] * robot.wheel_radius_m < x[plant.X.V] + 0.0  # spinning backward on the wall
    geo = np.zeros(9)
    plant.local_geometry(tab, 0, 0.0, geo)
    forces, nrm = np.zeros(3), np.zeros(3)
    body.contact_forces(p, geo, np.zeros(13), volts, np.zeros(3), np.zeros(3), forces, np.zeros(16))
    body.normal_forces(p, geo, np.ones(3), nrm)
    assert abs(forces[1]) > robot.friction_coefficient * nrm[1]
    assert abs(forces[0]) < robot.friction_coefficient * nrm[0]
    # the weight's share loads the bottom wheel: N_1 - (N_2 + N_3)/2 = m g (vertical balance)
    assert nrm[0] - 0.5 * (nrm[1] + nrm[2]) == pytest.approx(robot.mass_kg * 9.80665)
    assert nrm.sum() == pytest.approx(3 * robot.spring_normal_force_n)


def test_wheel_over_a_tee_opening_loses_contact():
    d = D14
    route = compile_route([PieceSpec("straight", "r[0]", length_m=1.0, diameter_m=d),
                           PieceSpec("tee", "r[1]", exit="run", branch_side="left"),
                           PieceSpec("straight", "r[2]", length_m=1.0), PieceSpec("end", "r[3]")])
    tab = plant.route_tables(route).table
    k = plant.find_segment(tab, 1.0 + d / 2, 0)
    contact = [plant.wheel_contact(tab, k, 1.0 + d / 2, d / 2, i) for i in range(3)]
    # wheel 2 sits 30 deg from the left side (upper left): over the opening; 1 (bottom), 3 not
    assert contact == [1.0, 0.0, 1.0]
    k0 = plant.find_segment(tab, 0.5, 0)
    assert [plant.wheel_contact(tab, k0, 0.5, d / 2, i) for i in range(3)] == [1.0, 1.0, 1.0]



def test_the_first_wheel_meets_a_branch_bore_where_the_contact_model_says():
    """``opening_edge_m`` (the robot side's placement on a felt opening) against the chord of the
    bore at each wheel's lateral offset: equal bores, a side branch meets the wheel 30 deg off it
    at (D/2)(1 - cos 30 deg) from the face; a branch below meets the bottom wheel at the face; a
    bore no wheel's line crosses leaves half the body length. The plant's contact switches there."""
    d = D14
    edge = wheels.opening_edge_m(d, d, (1.0, 0.0))  # left
    assert edge == pytest.approx(0.5 * d * (1.0 - math.sqrt(3.0) / 2.0))
    assert wheels.opening_edge_m(d, d, (0.0, -1.0)) == pytest.approx(0.0)  # down: the bottom wheel
    # a narrow bore up: the two upper wheels sit 60 deg off it, their lines (d/2) sin 60 away: missed
    assert wheels.opening_edge_m(0.5 * d, d, (0.0, 1.0)) == pytest.approx(0.25 * d)
    route = compile_route([PieceSpec("straight", "r[0]", length_m=1.0, diameter_m=d),
                           PieceSpec("tee", "r[1]", exit="run", branch_side="left"),
                           PieceSpec("straight", "r[2]", length_m=1.0), PieceSpec("end", "r[3]")])
    tab = plant.route_tables(route).table
    for s, want in ((1.0 + edge - 1e-4, 1.0), (1.0 + edge + 1e-4, 0.0)):
        k = plant.find_segment(tab, s, 0)
        assert plant.wheel_contact(tab, k, s, d / 2, 1) == want

def test_end_clearance_and_jam_geometry():
    robot = Robot()
    r, half, hub = D14 / 2, robot.body_length_m / 2, robot.hub_radius_m
    assert plant.end_clearance(0.0, 0.0, 0.0, 1.0, 0.0, r, half, hub) == pytest.approx(r - hub)
    # straight: the ends move sideways by half-length x sin(tilt)
    assert plant.end_clearance(0.2, 0.0, 0.0, 1.0, 0.0, r, half, hub) == pytest.approx(r - hub - half * math.sin(0.2))
    # in a bend at zero tilt the ends sit the sagitta off the centreline: sqrt(l^2 + R^2) - R
    rb = D14
    sag = math.hypot(half, rb) - rb
    assert plant.end_clearance(0.0, 0.0, 1 / rb, 1.0, 0.0, r, half, hub) == pytest.approx(r - hub - sag)
    # a tilt costs more clearance in the bend than in the straight, and more with the tilt
    tilts = np.radians([10, 20, 40])
    bend = [plant.end_clearance(-a, 0.0, 1 / rb, 1.0, 0.0, r, half, hub) for a in tilts]
    straight = [plant.end_clearance(-a, 0.0, 0.0, 1.0, 0.0, r, half, hub) for a in tilts]
    assert np.all(np.diff(bend) < 0) and np.all(np.array(bend) < np.array(straight))


def test_plant_params_rejects_bad_density():
    with pytest.raises(ValueError, match="fluid_density_kg_per_m3"):
        plant.plant_params(Robot(), fluid_density_kg_per_m3=0.0)


def test_robot_preset_is_self_consistent():
    robot = Robot()
    assert robot.max_speed_m_per_s == pytest.approx(1.56, abs=0.02)  # SmartCrawler (S1)
    for d in (robot.min_pipe_diameter_m, D14, robot.max_pipe_diameter_m):
        theta = robot.arm_angle_rad(d)
        assert robot.hub_radius_m + robot.arm_length_m * math.cos(theta) + robot.wheel_radius_m == pytest.approx(d / 2)
    with pytest.raises(ValueError, match="cannot reach"):
        Robot(arm_length_m=0.1)


def _rk4_reference(p, tab, x, volts, dt, mode, fslip):
    """Classical RK4 of :func:`plant_derivative` over one step, geometry and mode held."""
    geo = np.zeros(9)
    plant.local_geometry(tab, plant.find_segment(tab, x[0], 0), x[0], geo)

    def f(y):
        dy = np.zeros(13)
        body.plant_derivative(p, geo, y, volts, mode, fslip, dy, np.zeros(16))
        return dy

    y = x[:13].copy()
    k1 = f(y)
    k2 = f(y + 0.5 * dt * k1)
    k3 = f(y + 0.5 * dt * k2)
    k4 = f(y + dt * k3)
    return y + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), geo


@pytest.mark.parametrize("slipping", [False, True])
@pytest.mark.parametrize("s_m", [0.3, 0.7])  # on the straight, in the bend
def test_plant_step_is_classical_rk4_of_the_derivative(slipping, s_m):
    """The step's plain-float RK4 (first stage shared with the traction check, rolling wheels'
    speeds set by the constraint) equals RK4 of :func:`plant_derivative` with the mode held."""
    route = compile_route([PieceSpec("straight", "r[0]", length_m=0.5, diameter_m=D14),
                           PieceSpec("bend", "r[1]", angle_rad=math.pi / 2, radius_d=1.5, direction="up"),
                           PieceSpec("straight", "r[2]", length_m=0.5), PieceSpec("end", "r[3]")])
    robot = Robot()
    p = plant.plant_params(robot).values
    tab = plant.route_tables(route).table
    x = np.zeros(plant.N_STATE)
    x[plant.X.S], x[plant.X.V] = s_m, 0.2
    x[plant.X.PHI], x[plant.X.PHI_RATE], x[plant.X.PSI], x[plant.X.PSI_RATE] = 0.03, -0.2, -0.02, 0.1
    x[plant.X.ANGLE1:plant.X.ENERGY_J + 1] = [1.0, 2.0, 3.0, 4.0]
    volts = np.array([3.0, 2.0, 2.5])
    mode, fslip = np.zeros(3), np.zeros(3)
    if slipping:  # wheel 3 spins forward on the wall and keeps slipping over the step
        geo = np.zeros(9)
        plant.local_geometry(tab, plant.find_segment(tab, s_m, 0), s_m, geo)
        nrm = np.zeros(3)
        body.normal_forces(p, geo, np.ones(3), nrm)
        x[plant.X.W3], x[plant.X.SLIP3] = 40.0, 1.0
        mode[2], fslip[2] = 1.0, robot.friction_coefficient * nrm[2]
    ref, geo = _rk4_reference(p, tab, x, volts, 0.005, mode, fslip)
    x1 = x.copy()
    body.plant_step(p, tab, NO_TURBULENCE, x1, volts, 0.005, np.zeros(body.WORK_SHAPE))
    rho, r = geo[5] / 2, robot.wheel_radius_m
    for i in range(3):
        if mode[i] == 0.0:  # rolling: the constraint sets the wheel's speed
            ref[6 + i] = (ref[1] + rho * plant.C_PHI[i] * ref[3] + rho * plant.C_PSI[i] * ref[5]) / r
    np.testing.assert_allclose(x1[:13], ref, rtol=1e-13, atol=1e-15)
    assert list(x1[plant.X.SLIP1:plant.X.SLIP3 + 1]) == [0.0, 0.0, 1.0 if slipping else 0.0]
    assert x1[plant.X.JAMMED] == 0.0


def test_jam_check_agrees_with_the_exact_clearance():
    """The step's jam check (a cheap clearance bound first) flags exactly the attitudes where
    :func:`end_clearance` is negative (or a tilt beyond 1.4 rad), straight and in bends, also for
    hubs so large that the body jams within the bound's range of tilts."""
    r, half = D14 / 2, Robot().body_length_m / 2
    rng = np.random.default_rng(5)
    n_jam = n = 0
    for hub in (Robot().hub_radius_m, 0.10, 0.14):
        for kappa, n_l, n_u in [(0.0, 1.0, 0.0), (1 / (1.5 * D14), 1.0, 0.0), (1 / (0.5 * D14), 0.0, -1.0),
                                (1e-4, 0.0, 1.0)]:
            for phi, psi in rng.uniform(-0.6, 0.6, (1000, 2)):
                exact = (plant.end_clearance(phi, psi, kappa, n_l, n_u, r, half, hub) < 0.0
                         or abs(phi) > 1.4 or abs(psi) > 1.4)
                assert plant._jammed(phi, psi, kappa, n_l, n_u, r, half, hub) == exact
                n_jam += exact
                n += 1
    assert 0.1 * n < n_jam < 0.9 * n  # both outcomes are well represented
