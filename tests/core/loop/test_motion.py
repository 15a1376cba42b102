"""Controller scenarios with perfect position knowledge (paper Figs. 3, 5, 9) and the step-able API."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pipebot.core.loop.drive import jam_limit_rad, run_drive
from pipebot.core.loop.motion import advance, initial_motion_state, make_motion_model
from pipebot.core.loop.ticks import Event, Rec
from pipebot.core.robot.commands import Phase1, Phase2, Stop
from pipebot.errors import PlanningError
from pipebot.io.mission_file import load_mission_text, plan_loaded

LAB = Path(__file__).resolve().parents[3] / "missions" / "lab-14in-pipe.yaml"
IN = 0.0254
BAND = math.radians(2.0)


def _mission(pieces: list[str], extra: str = "", medium: str = "air"):
    route = "\n".join(f"  - {p}" for p in pieces)
    text = f"schema_version: 1\nname: t\nroute:\n{route}\nsensors: {{medium: {medium}}}\n{extra}\n"
    loaded = load_mission_text(text, "t.yaml")
    return plan_loaded(loaded), loaded.mission


def _straight(length_m=4.0, extra_piece="", extra=""):
    return _mission([f"{{type: straight, length_m: {length_m}, diameter_in: 13.124{extra_piece}}}",
                     "{type: end, kind: cap}"], extra)


def _settling_from_motion(res):
    """First time after which |phi|, |psi| < 2 deg (motion starts at t = 0)."""
    return res.settling_time_s


@pytest.mark.parametrize("phi_deg, psi_deg", [(10, 10), (25, 25), (-25, -25), (25, -25)])
def test_stabilizes_within_two_seconds(phi_deg, psi_deg):
    plan, mission = _straight(3.0)
    res = run_drive(plan, mission, rng=np.random.default_rng(0), initial_phi_deg=phi_deg,
                    initial_psi_deg=psi_deg)
    assert res.failure is None
    t_settle = _settling_from_motion(res)
    assert t_settle < 2.0
    late = res.t_s >= 2.0
    assert np.all(np.abs(res.phi_rad[late]) < BAND) and np.all(np.abs(res.psi_rad[late]) < BAND)
    # it really started away from zero and stayed inside the traction limit
    assert abs(math.degrees(res.phi_rad[0])) > 0.9 * abs(phi_deg)
    assert res.column(Rec.SLIP1)[late].max() == 0


@pytest.mark.parametrize("speed", [0.1, 0.2, 0.3])
def test_tracks_speed_on_a_level_straight(speed):
    plan, mission = _straight(5.0)
    res = run_drive(plan, mission, rng=np.random.default_rng(0), speed_m_per_s=speed,
                    initial_phi_deg=10, initial_psi_deg=10)
    steady = (res.t_s > 3.0) & (res.s_m < res.stop_target_s_m - speed**2 / 0.4 - 0.05)
    assert steady.sum() > 100
    err = np.abs(res.v_m_per_s[steady] - speed).max() / speed
    assert err < 0.02
    assert res.reached_goal


@pytest.mark.parametrize("extra_piece, medium", [(", slope_deg: 10", "air"), (", flow_m_per_s: -1.0", "water")])
def test_holds_speed_up_a_slope_and_against_flow(extra_piece, medium):
    plan, mission = _mission([f"{{type: straight, length_m: 4.0, diameter_in: 13.124{extra_piece}}}",
                              "{type: end, kind: cap}"], "", medium)
    res = run_drive(plan, mission, rng=np.random.default_rng(0))
    steady = (res.t_s > 3.0) & (res.s_m < res.stop_target_s_m - 0.1)
    assert np.abs(res.v_m_per_s[steady] - 0.1).max() / 0.1 < 0.02
    assert res.reached_goal and res.column(Rec.SLIP1)[steady].max() == 0
    # the load is really there: more voltage than on the level dry pipe
    plan0, mission0 = _straight(4.0)
    res0 = run_drive(plan0, mission0, rng=np.random.default_rng(0))
    steady0 = (res0.t_s > 3.0) & (res0.s_m < res0.stop_target_s_m - 0.1)
    volts = res.records[steady][:, Rec.VOLT1:Rec.VOLT3 + 1].sum(axis=1).mean()
    volts0 = res0.records[steady0][:, Rec.VOLT1:Rec.VOLT3 + 1].sum(axis=1).mean()
    assert volts > volts0 + 1.0


def test_planning_rejects_what_the_robot_cannot_climb():
    from pipebot.core.planning.plan import plan_mission

    text = ("schema_version: 1\nname: t\nroute:\n  - {type: straight, length_m: 4.0, diameter_in: 13.124, "
            "slope_deg: 45, flow_m_per_s: -1.5}\n  - {type: end, kind: cap}\n")
    with pytest.raises(PlanningError) as exc:
        plan_mission(load_mission_text(text, "t.yaml").mission)
    assert any("steeper than the robot can climb" in i.message for i in exc.value.issues)


BENDS = [(a, rd, d) for a in (90.0, 45.0, 22.5) for rd in (1.0, 1.5) for d in ("left", "right")]
BENDS += [(90.0, 1.0, "up"), (90.0, 1.0, "down")]


def _bend_route(piece: str):
    return _mission(["{type: straight, length_m: 1.0, diameter_in: 13.124}", piece,
                     "{type: straight, length_m: 1.0}", "{type: end, kind: cap}"])


@pytest.mark.parametrize("angle, radius_d, direction", BENDS)
def test_passes_bends_with_vva(angle, radius_d, direction):
    plan, mission = _bend_route(f"{{type: bend, angle_deg: {angle}, radius_d: {radius_d}, direction: {direction}}}")
    res = run_drive(plan, mission, rng=np.random.default_rng(1))
    assert res.failure is None and res.reached_goal
    (c,) = [c for c in res.configurations if c.type == "bend"]
    assert c.passed
    # within the +-2 deg band, widened by the gyro's scale tolerance: the error check ends the turn
    # when the gyro has measured phi_d, up to 3 % from the true rotation
    tol = mission.sensors.imu.gyro.scale_tolerance_frac * angle
    assert c.max_heading_error_deg < 0.1 * c.jam_limit_deg and c.max_heading_error_deg < 2.0 + tol
    assert abs(c.measured_rotation_deg - angle) <= 5.0  # the error check ends phase 2 at phi_d
    assert abs(c.true_rotation_deg - angle) <= 5.0
    # back on the pipe's axis within a few seconds (the springs realign it, docs/models.md)
    after = res.t_s > c.t_end_s + 3.0
    assert after.sum() > 100 and np.all(np.hypot(res.phi_rad[after], res.psi_rad[after]) < BAND)


@pytest.mark.parametrize("exit_, side", [("branch", "left"), ("branch", "right"), ("run", "left"), ("run", "right")])
def test_passes_tees(exit_, side):
    plan, mission = _bend_route(f"{{type: tee, exit: {exit_}, branch_side: {side}}}")
    res = run_drive(plan, mission, rng=np.random.default_rng(1))
    assert res.failure is None and res.reached_goal
    (c,) = [c for c in res.configurations if c.type == "tee"]
    assert c.passed and c.max_heading_error_deg < 0.5 * c.jam_limit_deg
    if exit_ == "branch":
        assert abs(c.measured_rotation_deg - 90.0) <= 5.0 and abs(c.true_rotation_deg - 90.0) <= 5.0
    else:
        # one wheel crossed the branch opening without wall contact
        assert np.any(res.column(Rec.CONTACT_LOST) != 0)


def test_equal_wheel_speeds_jam_in_a_short_radius_elbow():
    plan, mission = _bend_route("{type: bend, angle_deg: 90, radius_d: 1.0, direction: left}")
    res = run_drive(plan, mission, rng=np.random.default_rng(1), vva=False)
    assert res.failure == "jam" and not res.reached_goal
    (c,) = res.configurations
    assert not c.passed and c.max_heading_error_deg >= c.jam_limit_deg - 1.0
    assert c.measured_rotation_deg < 45.0  # it did not turn with the pipe


def test_jam_limit_is_tighter_in_bends():
    from pipebot.mission.robot import Robot

    robot = Robot()
    d = 13.124 * IN
    straight = jam_limit_rad(robot, d, None, None)
    short = jam_limit_rad(robot, d, d, "left")
    long_ = jam_limit_rad(robot, d, 1.5 * d, "left")
    tee = jam_limit_rad(robot, d, d / 2, "left")
    assert tee < short < long_ < straight


def test_lab_scenario_stops_14_in_from_the_end():
    loaded = load_mission_text(LAB.read_text(), str(LAB))
    plan = plan_loaded(loaded)
    res = run_drive(plan, loaded.mission, rng=np.random.default_rng(7))
    assert res.failure is None and res.reached_goal
    assert abs(res.final_distance_to_end_m - 14 * IN) <= 1 * IN
    assert res.settling_time_s < 2.0
    cruise = (res.t_s > 2.0) & (res.s_m < res.stop_target_s_m - 0.1)
    # the speed loop's ripple from encoder quantisation stays within 2.5 % of the set speed
    # (seed 7: median 0.55 mm/s, 99th percentile 1.7 mm/s, peak 2.03 mm/s)
    assert np.abs(res.v_m_per_s[cruise] - 0.1).max() < 0.0025
    # held, stabilized, at the end
    assert abs(res.v_m_per_s[-1]) < 0.002 and abs(res.phi_rad[-1]) < BAND
    assert res.energy_wh > 0


def _noisy_model(mission, plan):
    """The mission's robot with an IMU of the mission's part (this run's errors drawn from seed 1)."""
    from pipebot.core.sensing.imu import ImuModel

    imu = ImuModel.draw(mission.sensors.imu, 1.0 / mission.controller.pid_rate_hz, rng=np.random.default_rng(1))
    return make_motion_model(mission.robot, mission.controller, plan.route, imu=imu,
                             counts_per_rev=mission.sensors.encoders.counts_per_rev)


def test_same_seed_same_run_other_seed_other_noise():
    plan, mission = _bend_route("{type: bend, angle_deg: 90, radius_d: 1.5, direction: right}")
    a = run_drive(plan, mission, rng=np.random.default_rng(5))
    b = run_drive(plan, mission, rng=np.random.default_rng(5))
    c = run_drive(plan, mission, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(a.records, b.records)
    assert a.configurations == b.configurations
    assert not np.array_equal(a.records[:, Rec.ROTATION], c.records[:, Rec.ROTATION])


def test_advance_in_chunks_equals_one_call_and_time_is_ticks_times_dt():
    plan, mission = _bend_route("{type: bend, angle_deg: 45, radius_d: 1.0, direction: left}")
    model = _noisy_model(mission, plan)
    s0 = initial_motion_state(model, phi_rad=0.1, psi_rad=-0.1)
    one = advance(model, s0, Phase1(0.2), 400, rng=np.random.default_rng(3))
    st, recs, rng = s0, [], np.random.default_rng(3)
    for n in (12, 13, 12, 13) * 10:
        ch = advance(model, st, Phase1(0.2), n, rng=rng)
        st = ch.state
        recs.append(ch.records)
    recs = np.concatenate(recs)[:400]
    np.testing.assert_array_equal(one.records, recs)
    np.testing.assert_array_equal(one.t_s, np.arange(1, 401) * model.dt_s)
    assert one.event == Event.NONE and one.ticks == 400
    np.testing.assert_array_equal(s0.plant, initial_motion_state(model, phi_rad=0.1, psi_rad=-0.1).plant)


def test_advance_events_until_done_and_end():
    plan, mission = _bend_route("{type: bend, angle_deg: 45, radius_d: 1.0, direction: left}")
    (bend,) = [e for e in plan.route.ct if e.type.value == "bend"]
    model = make_motion_model(mission.robot, mission.controller, plan.route)
    st = initial_motion_state(model)
    rng = np.random.default_rng(0)
    ch = advance(model, st, Phase1(0.1, until_s_m=bend.s_m), 100_000, rng=rng)
    assert ch.event == Event.UNTIL
    s = ch.column(Rec.S)
    assert s[-1] >= bend.s_m > s[-2]
    ch = advance(model, ch.state, Phase2.from_ct(bend, 0.1), 100_000, rng=rng)
    assert ch.event == Event.DONE
    assert math.degrees(ch.column(Rec.ROTATION)[-1]) >= 45.0
    assert ch.column(Rec.PHASE)[0] == 2 and ch.column(Rec.DONE)[-1] == 1
    # past the route's end the robot hits the cap
    ch = advance(model, ch.state, Phase1(0.3), 100_000, rng=rng)
    assert ch.event == Event.END_HIT
    # a stop with an estimate carried by odometry
    st = initial_motion_state(model)
    ch = advance(model, st, Stop(0.5, s_est_m=0.0, speed_m_per_s=0.2), 2000, rng=rng)
    assert ch.state.plant[1] == pytest.approx(0.0, abs=1e-3)
    assert ch.column(Rec.S)[-1] == pytest.approx(0.5, abs=0.005)
    with pytest.raises(ValueError, match="n_ticks"):
        advance(model, st, Phase1(0.1), -1, rng=rng)


def test_stepper_gives_the_same_numbers_as_advance():
    from pipebot.core.loop.motion import MotionStepper

    plan, mission = _bend_route("{type: bend, angle_deg: 45, radius_d: 1.0, direction: left}")
    model = _noisy_model(mission, plan)
    s0 = initial_motion_state(model, phi_rad=0.1)
    one = advance(model, s0, Phase1(0.2), 130, rng=np.random.default_rng(4))
    stepper, rng, recs = MotionStepper(model, s0, max_ticks=13), np.random.default_rng(4), []
    cmd = Phase1(0.2).as_array()
    for _ in range(10):
        n, event, n_rec = stepper.step(cmd, 13, rng)
        assert (n, event, n_rec) == (13, 0, 13)
        recs.append(stepper.records[:n_rec].copy())
    np.testing.assert_array_equal(np.concatenate(recs), one.records)
    np.testing.assert_array_equal(stepper.state.plant, one.state.plant)
    with pytest.raises(ValueError, match="n_ticks"):
        stepper.step(cmd, 14, rng)


def test_stepper_noise_block_gives_the_same_numbers():
    """Drawing the gyro noise of many steps at once hands out the same normals, step by step."""
    from pipebot.core.loop.motion import MotionStepper

    plan, mission = _bend_route("{type: bend, angle_deg: 45, radius_d: 1.0, direction: left}")
    model = _noisy_model(mission, plan)
    assert model.noisy
    s0 = initial_motion_state(model, phi_rad=0.1)
    cmd = Phase1(0.2).as_array()
    lengths = [13, 5, 13, 0, 1, 13, 7, 13, 13, 2] * 4  # partial steps and block refills (block = 3 x 13)
    ref = MotionStepper(model, s0, max_ticks=13)
    blk = MotionStepper(model, s0, max_ticks=13, noise_block=3)
    rng_ref, rng_blk = np.random.default_rng(11), np.random.default_rng(11)
    for n in lengths:
        assert ref.step(cmd, n, rng_ref) == blk.step(cmd, n, rng_blk)
        np.testing.assert_array_equal(blk.records, ref.records)
    np.testing.assert_array_equal(blk.x, ref.x)
    np.testing.assert_array_equal(blk.cs, ref.cs)
    # another generator starts afresh: it is not given the first one's drawn-ahead numbers
    rng_new_ref, rng_new_blk = np.random.default_rng(12), np.random.default_rng(12)
    for n in (13, 4):
        ref.step(cmd, n, rng_new_ref)
        blk.step(cmd, n, rng_new_blk)
    np.testing.assert_array_equal(blk.x, ref.x)
    with pytest.raises(ValueError, match="noise_block"):
        MotionStepper(model, s0, noise_block=0)


def test_consecutive_turns_each_restart_the_error_check():
    """Two elbows in a row: the second phase 2 measures its own rotation (regression)."""
    from pipebot.io.mission_file import load_mission_text, plan_loaded

    text = """
schema_version: 1
name: s-bend
route:
  - {type: straight, length_m: 2.0, diameter_m: 0.30}
  - {type: bend, angle_deg: 45, radius_d: 1.5, direction: left}
  - {type: straight, length_m: 3.0}
  - {type: bend, angle_deg: 45, radius_d: 1.5, direction: right}
  - {type: straight, length_m: 3.0}
  - {type: end}
"""
    plan = plan_loaded(load_mission_text(text))
    res = run_drive(plan, plan.mission, rng=np.random.default_rng(0), record_every=0)
    assert res.failure is None and res.reached_goal
    assert [c.passed for c in res.configurations] == [True, True]
    for c in res.configurations:
        assert abs(c.measured_rotation_deg - 45.0) < 5.0
