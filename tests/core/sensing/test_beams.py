"""Beam casting against the pipe geometry and the precomputed range table (DESIGN section 6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipebot.core.geometry.frames import route_frames
from pipebot.core.geometry.route import PieceSpec, compile_route
from pipebot.core.sensing.beams import Beam, cast_range
from pipebot.core.sensing.range_table import mission_range_table, range_table
from pipebot.core.sensing.ranger import RangerModel
from pipebot.core.sensing.walls import cast_rays, pipe_geometry
from pipebot.io.mission_file import load_mission_text, plan_loaded
from pipebot.mission import Sensors

D14 = 13.124 * 0.0254  # 14-in Sch 40 PVC inner diameter [m]
R14 = D14 / 2


def _route(*fittings, first_m=6.0, after_m=6.0, end="cap", d=D14):
    pieces = [PieceSpec("straight", "route[0]", length_m=first_m, diameter_m=d, slope_rad=0.0)]
    for kind, kw in fittings:
        pieces.append(PieceSpec(kind, f"route[{len(pieces)}]", **kw))
        pieces.append(PieceSpec("straight", f"route[{len(pieces)}]", length_m=after_m))
    pieces.append(PieceSpec("end", f"route[{len(pieces)}]", end_kind=end))
    return compile_route(pieces)


def _bend(angle_deg, radius_d=1.5, direction="left"):
    return "bend", dict(angle_rad=math.radians(angle_deg), radius_d=radius_d, direction=direction)


def _tee(exit_="run", side="left"):
    return "tee", dict(exit=exit_, direction=side if exit_ == "branch" else None, branch_side=side,
                       branch_diameter_m=D14)


def _before(route, d_sensor, beam=Beam()):
    """Robot arc lengths that put the sensor ``d_sensor`` before the first configuration."""
    return route.ct[0].s_m - np.asarray(d_sensor, dtype=float) - beam.mount_m[0]


def test_end_cap_reads_its_distance_and_grazing_wall_is_no_echo():
    route = compile_route([PieceSpec("straight", "route[0]", length_m=8.0, diameter_m=D14),
                           PieceSpec("end", "route[1]", end_kind="cap")])
    beam = Beam()
    d = np.array([3.9, 3.0, 2.0, 1.5, 1.0, 0.5, 0.1])
    s = 8.0 - d - beam.mount_m[0]
    np.testing.assert_allclose(cast_range(route, beam, s), d, atol=1e-9)
    # Beyond 1.28 m the cone's edge meets the wall at 82.5 deg from its normal: not an echo, so
    # readings above ~1.3 m exist (above) and a featureless stretch reads the maximum range.
    far = cast_range(route, beam, [0.5])
    assert far[0] == beam.max_range_m
    # With a 90 deg incidence limit every wall hit would echo: the reading would be capped near
    # r / tan(7.5 deg) = 1.27 m.
    lax = Beam(incidence_limit_rad=math.radians(89.9))
    capped = cast_range(route, lax, [0.5])[0]
    assert capped == pytest.approx(R14 / math.tan(math.radians(7.5)), abs=0.02)


def test_open_end_and_no_echo_read_max_range():
    route = compile_route([PieceSpec("straight", "route[0]", length_m=5.0, diameter_m=D14),
                           PieceSpec("end", "route[1]", end_kind="open")])
    beam = Beam()
    assert np.all(cast_range(route, beam, [1.0, 3.0, 4.5]) == beam.max_range_m)


def test_the_pipe_goes_on_beyond_an_open_end():
    """An open end is where the route stops, not the pipe: a sensor at or past the end (the robot
    within its mount offset of it, or driven on) is still inside the pipe and reads no echo (it
    read the minimum range, as from outside the pipe); a cap closes it."""
    route = compile_route([PieceSpec("straight", "route[0]", length_m=5.0, diameter_m=D14),
                           PieceSpec("end", "route[1]", end_kind="open")])
    beam = Beam()
    geo = pipe_geometry(route, open_length_m=6.0)
    assert geo.primitives[-1].label == "beyond open end"
    s = np.array([4.8, 4.85, 4.9, 5.0])  # the sensor 0.05 m before to 0.15 m past the end
    assert np.all(cast_range(route, beam, s, geometry=geo) == beam.max_range_m)
    table = range_table(route, [beam])
    assert np.all(table.expected(np.linspace(4.0, 5.0, 21)) == beam.max_range_m)
    past = np.array([[5.5, 0.0, 0.0], [5.5, 0.0, 0.1]])
    axial = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert np.all(np.isinf(cast_rays(geo, past, axial, 4.0, beam.incidence_limit_rad)))
    capped = compile_route([PieceSpec("straight", "route[0]", length_m=5.0, diameter_m=D14),
                            PieceSpec("end", "route[1]", end_kind="cap")])
    np.testing.assert_allclose(cast_range(capped, beam, [4.0]), 5.0 - 4.0 - beam.mount_m[0])


def test_min_range_clips_close_echoes():
    route = compile_route([PieceSpec("straight", "route[0]", length_m=2.0, diameter_m=D14),
                           PieceSpec("end", "route[1]", end_kind="cap")])
    beam = Beam()
    assert cast_range(route, beam, [2.0 - beam.mount_m[0] - 0.005])[0] == beam.min_range_m


@pytest.mark.parametrize("angle,radius_d", [(22.5, 1.5), (45.0, 1.0), (45.0, 1.5)])
def test_shallow_elbows_are_seen_through(angle, radius_d):
    route = _route(_bend(angle, radius_d), after_m=8.0, end="open")
    beam = Beam()
    r = cast_range(route, beam, _before(route, [3.5, 2.5, 1.5, 1.0, 0.5, 0.2]))
    assert np.all(r == beam.max_range_m)


@pytest.mark.parametrize("radius_d", [1.0, 1.5])
def test_ninety_degree_elbow_echoes_from_its_outer_wall(radius_d):
    route = _route(_bend(90.0, radius_d), after_m=8.0, end="open")
    beam = Beam()
    d = np.array([2.5, 2.0, 1.5, 1.2])
    r = cast_range(route, beam, _before(route, d))
    # An echo, beyond the entry but within the elbow's outer wall (R + r from its centre).
    assert np.all(r < beam.max_range_m)
    R = radius_d * D14
    assert np.all(r > d) and np.all(r < d + R + R14 + 0.05)
    # The reading falls as the robot approaches (slope ~ -1).
    assert np.all(np.diff(r) < 0)


def test_axial_ray_passes_a_tee_run_and_a_reducer():
    for fit in (_tee("run"), ("reducer", dict(length_m=0.1, diameter_m=0.28))):
        route = _route(fit, after_m=8.0, end="open")
        geo = pipe_geometry(route)
        beam = Beam()
        s = _before(route, [3.0, 1.5, 0.5])
        pos, t, _, _ = route_frames(route, s)
        origin = pos + beam.mount_m[0] * t
        dist = cast_rays(geo, origin, t, beam.max_range_m, beam.incidence_limit_rad)
        assert np.all(np.isinf(dist))
    # The whole cone reads nothing through a concentric reducer either.
    route = _route(("reducer", dict(length_m=0.1, diameter_m=0.28)), after_m=8.0, end="open")
    assert np.all(cast_range(route, Beam(), _before(route, [3.0, 1.5, 0.5])) == 4.0)


@pytest.mark.parametrize("exit_", ["run", "branch"])
def test_tee_branch_far_wall_echoes_to_the_cone(exit_):
    route = _route(_tee(exit_), after_m=8.0, end="open")
    beam = Beam()
    d = np.array([3.0, 2.5, 2.0, 1.5])
    r = cast_range(route, beam, _before(route, d))
    # The rays that enter the branch opening meet its far wall; the nearest echo is where that
    # wall (a cylinder of radius r about the branch axis, r past the entry) turns from the ray by
    # the incidence limit: r (1 + cos(limit)) past the tee's entry (nearly axial rays; their
    # slope adds ~2 mm), a little short of one branch diameter.
    near_wall = d + R14 * (1.0 + math.cos(beam.incidence_limit_rad))
    assert np.all(r >= near_wall - 1e-3)
    np.testing.assert_allclose(r, near_wall, atol=0.005)
    # Closer than r / tan(7.5 deg) no ray of the cone enters the opening: no echo.
    near = cast_range(route, beam, _before(route, [0.6, 0.3]))
    assert np.all(near == beam.max_range_m)


def test_side_looking_sensor_reads_the_wall():
    route = compile_route([PieceSpec("straight", "route[0]", length_m=10.0, diameter_m=D14),
                           PieceSpec("end", "route[1]", end_kind="open")])
    offset = 0.05
    beam = Beam(name="left", mount_m=(0.0, offset, 0.0), yaw_rad=math.pi / 2,
                half_cone_rad=math.radians(7.5))
    r = cast_range(route, beam, [3.0, 5.0])
    np.testing.assert_allclose(r, R14 - offset, atol=1e-6)


def test_table_matches_direct_casting():
    route = _route(_bend(90.0), _tee("run", "right"), after_m=5.0)
    beams = [Beam(), Beam(name="up", mount_m=(0.1, 0.0, 0.05), pitch_rad=math.radians(20))]
    table = range_table(route, beams)
    rng = np.random.default_rng(3)
    s = rng.uniform(0.0, route.length_m, 150)
    for k, beam in enumerate(beams):
        direct = cast_range(route, beam, s)
        err = np.abs(table.expected(s, k) - direct)
        assert np.quantile(err, 0.98) < 0.01
        assert err.max() < 0.05


def test_table_is_coarse_on_featureless_straights():
    route = compile_route([PieceSpec("straight", "route[0]", length_m=40.0, diameter_m=D14),
                           PieceSpec("end", "route[1]", end_kind="cap")])
    table = range_table(route, [Beam()])
    # Fine (1 cm) only within reach of the cap and of the start.
    assert table.s_m.size < 700
    s = np.linspace(0.0, 40.0, 400)
    np.testing.assert_allclose(table.expected(s), cast_range(route, Beam(), s), atol=1e-6)


def test_mission_table_converts_time_of_flight_with_the_assumed_speed_of_sound():
    text = """
schema_version: 1
name: t
route:
  - {type: straight, length_m: 5.0, diameter_in: 13.124}
  - {type: end, kind: cap}
sensors:
  medium: water
  ultrasonic:
    - {name: calibrated}
    - {name: air-formula, assumed_sound_speed_m_per_s: 343}
"""
    plan = plan_loaded(load_mission_text(text))
    table = mission_range_table(plan.route, plan.mission.sensors)
    s = np.array([3.0])
    d = 5.0 - 3.0 - 0.15
    assert table.expected(s, 0)[0] == pytest.approx(d, abs=1e-6)
    # The in-air formula in water reads 1482 / 343 = 4.3x short.
    assert table.expected(s, 1)[0] == pytest.approx(d * 343.0 / 1482.0, abs=1e-6)
    ranger = RangerModel.from_config(plan.mission.sensors.ultrasonic[1], plan.mission.sensors)
    assert ranger.geometric_max_range_m == pytest.approx(4.0 * 1482.0 / 343.0)


def test_ranger_noise_resolution_dropouts_and_spurious_echoes():
    rng = np.random.default_rng(0)
    m = RangerModel(noise_std_m=0.01, resolution_m=0.003)
    z = m.measure(np.full(20000, 2.0), rng=rng)
    assert abs(z.mean() - 2.0) < 1e-3 and 0.009 < z.std() < 0.011
    np.testing.assert_allclose(np.round(z / 0.003) * 0.003, z, atol=1e-12)
    assert np.all(m.measure(np.full(10, np.inf), rng=rng) == m.max_range_m)
    drop = RangerModel(dropout_prob=0.3).measure(np.full(20000, 1.0), rng=rng)
    assert 0.28 < np.mean(drop == 4.0) < 0.32
    spur = RangerModel(spurious_prob=0.2, noise_std_m=0.0).measure(np.full(20000, 1.0), rng=rng)
    off = np.abs(spur - 1.0) > 0.01
    assert 0.185 < off.mean() < 0.215  # 0.2 * (1 - 0.02 / 3.98): some land near 1.0
    np.testing.assert_array_equal(m.measure([1.0, 2.0], rng=np.random.default_rng(5)),
                                  m.measure([1.0, 2.0], rng=np.random.default_rng(5)))


def test_sensors_speed_of_sound_defaults():
    assert Sensors(medium="air").medium_sound_speed_m_per_s == 343.0
    assert Sensors(medium="water").medium_sound_speed_m_per_s == 1482.0
    assert Sensors(medium="water", sound_speed_m_per_s=1447.0).medium_sound_speed_m_per_s == 1447.0


def test_bad_beam_is_rejected():
    with pytest.raises(ValueError, match="half_cone_rad"):
        Beam(half_cone_rad=0.0)
    with pytest.raises(ValueError, match="min_range_m"):
        Beam(min_range_m=5.0, max_range_m=4.0)


# ----------------------------------------------------------------------------- other sensor models


def test_rate_limit_in_loop_ticks():
    from pipebot.core.sensing.ranger import rate_period_ticks

    assert rate_period_ticks(16.0, 1 / 200) == 13  # never faster than 16 Hz: 15.4 Hz
    assert rate_period_ticks(16.0, 1 / 16) == 1
    assert rate_period_ticks(50.0, 1 / 200) == 4
    with pytest.raises(ValueError):
        rate_period_ticks(0.0, 0.01)


def test_encoder_counts_are_quantised_and_odometry_is_the_wheel_mean():
    from pipebot.core.sensing.encoders import EncoderModel

    enc = EncoderModel(counts_per_rev=1920, wheel_radius_m=0.04)
    assert enc.metres_per_count == pytest.approx(2 * math.pi * 0.04 / 1920)
    step = 2 * math.pi / 1920
    np.testing.assert_array_equal(enc.counts([0.0, 0.99 * step, 1.01 * step, -0.5 * step]), [0, 0, 1, -1])
    # Rolling 1 m: counts within one of 1 / metres_per_count; distance back within one count.
    angle = 1.0 / 0.04
    c = enc.counts(angle)
    assert abs(float(enc.distance_m(c)) - 1.0) <= enc.metres_per_count
    # The robot's odometry is the wheels' vote (robot.control.consensus3, the one implementation):
    # wheels rolling alike give their mean; a slipping wheel's counts show its rotation, and it is
    # outvoted by the two that agree.
    from pipebot.core.robot.control import ODO_TOL_COUNTS, consensus3

    alike = [float(c) for c in enc.counts(np.array([1.0, 1.0, 1.0]) / 0.04)]
    slipping = [float(c) for c in enc.counts(np.array([1.0, 1.0, 1.3]) / 0.04)]
    assert consensus3(*alike, ODO_TOL_COUNTS) * enc.metres_per_count == pytest.approx(1.0, abs=enc.metres_per_count)
    assert consensus3(*slipping, ODO_TOL_COUNTS) * enc.metres_per_count == pytest.approx(1.0, abs=enc.metres_per_count)


def test_imu_noise_offsets_and_scale_from_the_part():
    """The IMU's per-sample noise is the density times sqrt(bandwidth), its per-run offsets and
    scale errors are drawn within the part's figures (MPU-6050 defaults), a perfect one is exact."""
    import math

    from pipebot.core.sensing.imu import I, ImuModel, accel_sample, gyro_sample
    from pipebot.mission.sensors import Imu

    cfg = Imu()
    dt = 0.005
    imu = ImuModel.draw(cfg, dt, rng=np.random.default_rng(0))
    assert imu.gyro_std_rad_per_s == pytest.approx(math.radians(0.005) * math.sqrt(100.0))  # 0.05 deg/s
    assert imu.accel_std_m_per_s2 == pytest.approx(400e-6 * 9.80665 * 10.0)
    assert all(abs(k - 1.0) <= 0.03 for k in imu.gyro_scale + imu.accel_scale)
    p = imu.params()
    rng = np.random.default_rng(1)
    n = rng.standard_normal(20000)
    g = np.array([gyro_sample(p, 1, 0.1, 0.0, v) for v in n])
    assert g.mean() == pytest.approx(p[I.G_SCALE1] * 0.1 + p[I.G_BIAS1], abs=5e-5)
    assert g.std() == pytest.approx(imu.gyro_std_rad_per_s, rel=0.05)
    assert gyro_sample(p, 1, 100.0, 0.0, 0.0) == p[I.G_MAX]  # full scale clips
    ideal = ImuModel.ideal().params()
    assert gyro_sample(ideal, 2, -0.3, 0.0, 1.7) == -0.3 and accel_sample(ideal, 2, 9.8, -2.0) == 9.8
    # the same seed draws the same run's errors
    assert ImuModel.draw(cfg, dt, rng=np.random.default_rng(0)) == imu




def test_small_steps_are_located_and_bends_of_the_readings_are_not():
    """A step of a few millimetres (the shortest echo's patch vanishing beside a slightly longer
    one) in readings that run on straight is located like a jump; a bend of readings that are
    continuous (the nearest surface changing) is not taken for one."""
    from pipebot.core.sensing.table_casting import _locate_jumps

    def cast(s):
        s = np.atleast_1d(s)
        step = 2.0 - s + 0.004 * (s > 0.0537)  # a 4 mm step at 5.37 cm, slope -1 on both sides
        bend = 1.0 + np.abs(s - 0.0512)  # continuous, slope -1 then +1
        return np.array([step, bend])

    s = np.arange(0.0, 0.2, 0.01)
    lo, hi, at = _locate_jumps(cast, s, cast(s), 0.05, 2e-4)
    assert lo.size == 1 and lo[0] <= 0.0537 <= hi[0] and hi[0] - lo[0] <= 2e-4
    assert s[at[0]] == pytest.approx(0.05)
