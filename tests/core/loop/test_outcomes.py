"""Outcomes judged by the truth, each a reproduction that failed before (issue 15, items 1-5).

- a tee or cross passed along its run with a downward branch stalled until the time limit;
- configurations passed, goal reached and being stuck came from the robot's belief;
- a route ending open after a long straight drove off its end in a perfect world;
- an exploding state was not `diverged`;
- the settling time was read off the 4 Hz records, the speed tracking error was exactly 0.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipebot.core.geometry.world import truth_route
from pipebot.core.loop.evaluation import STUCK_TIME_S, Evaluation
from pipebot.core.loop.motion import advance, initial_motion_state, make_motion_model
from pipebot.core.loop.simulation import Simulation
from pipebot.core.loop.ticks import Event
from pipebot.core.outcomes import Failure
from pipebot.core.robot.commands import Phase1
from pipebot.core.robot.plant import N_STATE, X
from pipebot.errors import MissionError
from pipebot.io.mission_file import load_mission_text, plan_loaded

from ...conftest import MISSIONS

PERFECT = "scenario: {map_length_error_frac: 0.0, dropout_prob: 0.0, spurious_prob: 0.0}\n"


def _plan(route: str, extra: str = ""):
    text = f"schema_version: 1\nname: outcome\nroute:\n{route}controller: {{speed_m_per_s: 0.2}}\n{extra}"
    return plan_loaded(load_mission_text(text, "outcome.yaml"))


def _run(plan, seed: int):
    sim = Simulation(plan, seed=seed)
    sim.run()
    return sim.result()


TEE_DOWN = """  - {type: straight, length_m: 6.0, diameter_m: 0.3}
  - {type: tee, exit: run, branch_side: down}
  - {type: straight, length_m: 4.0}
  - {type: end, kind: cap}
"""
CROSS_VERTICAL = """  - {type: straight, length_m: 6.0, diameter_m: 0.3}
  - {type: cross, branch_axis: vertical, exit: run, branch_diameter_m: 0.2}
  - {type: straight, length_m: 4.0}
  - {type: end, kind: cap}
"""


@pytest.mark.parametrize("route", [TEE_DOWN, CROSS_VERTICAL], ids=["tee-down", "cross-vertical"])
def test_runs_with_a_downward_branch_are_passed(route):
    # was: 0/4 seeds, time_limit, the robot standing at the fitting with one wheel spinning
    for seed in (0, 1):
        r = _run(_plan(route), seed)
        assert r.summary["success"], (seed, r.summary["failure_detail"])
        assert r.summary["configurations_passed"] == 1


def _evaluation(plan, seed=0):
    world = truth_route(plan.pieces, rng=np.random.default_rng(seed), length_error_frac=0.0)
    log = []
    ev = Evaluation(plan, world, dt_s=0.005, log=lambda *a: log.append(a))
    return ev, log


def test_configurations_are_passed_by_the_truth_and_a_still_robot_is_stuck():
    plan = _plan(TEE_DOWN)
    ev, log = _evaluation(plan)
    tee = plan.route.ct[0]
    x = np.zeros(N_STATE)
    x[X.S] = tee.s_m + 0.5 * tee.length_m  # standing in the fitting, whatever the robot believes
    ticks_per_s = round(1 / ev.dt_s)
    believed = (tee.s_m + 3.0, 0.01)  # the belief is well past it
    tick = 0
    while not ev.done and tick < (STUCK_TIME_S + 5) * ticks_per_s:
        ev.check(tick, x.tolist(), believed, 1, 1, True)
        tick += ticks_per_s // 16
    assert ev.failure == Failure.STUCK
    assert ev.passed == 0
    assert STUCK_TIME_S <= tick / ticks_per_s <= STUCK_TIME_S + 1
    # and a robot told to stand still is not stuck
    ev2, _ = _evaluation(plan)
    for t in range(0, int((STUCK_TIME_S + 5) * ticks_per_s), ticks_per_s // 16):
        ev2.check(t, x.tolist(), believed, 1, 1, False)
    assert ev2.failure is None
    # passed once the true centre is half a body past the fitting's exit
    x[X.S] = tee.s_m + tee.length_m + 0.5 * plan.mission.robot.body_length_m + 1e-6
    ev2.check(10, x.tolist(), believed, 1, 1, True)
    assert ev2.passed == 1


@pytest.mark.parametrize("length_m", [20.0, 40.0])
def test_an_open_end_after_a_long_straight_is_reached_in_a_perfect_world(length_m):
    # was: 0/4 (20 m) and 0/8 (40 m), hit_end: the estimate fell behind and the robot drove off
    plan = _plan(f"  - {{type: straight, length_m: {length_m}, diameter_m: 0.3}}\n  - {{type: end, kind: open}}\n",
                 PERFECT)
    for seed in (0, 1):
        s = _run(plan, seed).summary
        assert s["success"], (seed, s["failure_detail"])
        assert abs(s["final_distance_to_end_m"] - plan.mission.controller.standoff_m) <= 0.10


def test_an_open_end_the_robot_overshoots_is_a_missed_goal_not_the_pipe_ending():
    """Carried 14.5 m ahead without knowing it (a kidnap, in a perfect world otherwise) just before
    an open end, the robot drives on past it, where the pipe goes on, and stops by its estimate
    about 14 m too far: a missed goal (it was `hit_end`, the pipe ending at the goal)."""
    plan = _plan("  - {type: straight, length_m: 60.0, diameter_m: 0.3}\n  - {type: end, kind: open}\n",
                 "scenario: {map_length_error_frac: 0.0, dropout_prob: 0.0, spurious_prob: 0.0, "
                 "kidnap: {at_time_s: 225.0, to_s_m: 59.5}}\n")
    s = _run(plan, 0).summary
    assert s["failure"] == "missed_goal", s["failure_detail"]
    assert -16.0 < s["final_distance_to_end_m"] < -12.0  # stopped beyond the end: the pipe went on


@pytest.mark.parametrize("slot, value", [(X.PHI_RATE, 5e4), (X.V, 1e4)], ids=["finite-but-absurd", "explodes"])
def test_an_exploding_state_is_diverged(slot, value):
    """A body rate no robot reaches stays finite after a step (it was run on as physics); a speed
    of 10 km/s makes the RK4 step explode (1e37 m/s after one tick): both end the run at once."""
    plan = _plan(TEE_DOWN)
    m = plan.mission
    model = make_motion_model(m.robot, m.controller, plan.route)
    state = initial_motion_state(model)
    plant = state.plant.copy()
    plant[slot] = value
    state = dataclasses.replace(state, plant=plant)
    ch = advance(model, state, Phase1(0.2), 10, rng=np.random.default_rng(0))
    assert ch.event == Event.NONFINITE and ch.ticks == 1


def test_settling_is_timed_at_the_plant_rate_and_speed_tracking_is_not_perfect():
    """The lab run (10 deg initial deviations): the settling time is a whole number of plant ticks
    and differs between seeds (it was 0.26 s, the 4 Hz record row, whatever the seed); the wheel
    loop reads quantised encoders, so its tracking error is not 0."""
    text = (MISSIONS / "lab-14in-pipe.yaml").read_text()
    plan = plan_loaded(load_mission_text(text, "lab.yaml"))
    dt = 1.0 / plan.mission.controller.pid_rate_hz
    settles = set()
    for seed in (0, 1, 2):
        s = _run(plan, seed).summary
        t = s["stabilization_settling_time_s"]
        assert 0.0 < t < 2.0
        assert abs(t / dt - round(t / dt)) < 1e-6
        settles.add(t)
        assert s["velocity_tracking_rmse_m_per_s"] > 0.0
    assert len(settles) > 1


def test_a_bend_on_the_map_that_the_pipe_does_not_have_is_a_safe_stop():
    """scenario.map_error: the map has a 90 deg elbow the pipe does not (straight pipe there). The
    rangers do not get the echo the map predicts on the way to it, and the robot stops where it
    is, `map_mismatch`, instead of steering into the wall of a straight pipe (it jammed 0.5 m into
    its turn before the check)."""
    plan = _plan("  - {type: straight, length_m: 6.0, diameter_m: 0.3}\n"
                 "  - {type: bend, angle_deg: 90, radius_d: 1.5, direction: left}\n"
                 "  - {type: straight, length_m: 4.0}\n  - {type: end, kind: cap}\n",
                 "scenario: {map_error: {kind: bend_not_in_pipe, ct: 1}}\n")
    for seed in (0, 1):
        r = _run(plan, seed)
        s = r.summary
        assert s["failure"] == "map_mismatch", (s["failure"], s["failure_detail"])
        assert "no echo" in s["failure_detail"] and "CT1" in s["failure_detail"]
        assert s["wrong_turns"] == 0 and s["switch_errors_m"] == [None]  # no turn was begun
        assert abs(r.columns["v_m_per_s"][-1]) < 0.01  # it stopped
        assert np.abs(np.degrees(r.columns["psi_rad"])).max() < 5.0  # and never steered


def test_a_map_error_names_a_bend_of_the_route():
    with pytest.raises(MissionError, match=r"scenario.map_error.ct: must be the CT number of a bend"):
        _plan(TEE_DOWN, "scenario: {map_error: {kind: bend_not_in_pipe, ct: 1}}\n")


_LONG_TEE = ("  - {type: straight, length_m: 30.0, diameter_m: 0.3}\n"
             "  - {type: tee, exit: branch, branch_side: right}\n"
             "  - {type: straight, length_m: 3.0}\n  - {type: end, kind: cap}\n")
_IMU_ONLY = "filter: {use_ranger: false}\nscenario: {map_length_error_frac: 0.05}\n"


def test_a_branch_turn_nobody_sees_is_begun_where_a_wheel_comes_off_the_wall():
    """With the rangers off (IMU and odometry only) a tee taken into its branch cannot be placed by
    the belief: 30 m of odometry on a map 5 % off leave decimetres, and the pipe does not turn the
    body before the robot steers. The wheel that reaches the branch's bore first comes off the wall
    and spins apart from the others: the turn begins there, within centimetres of the fitting
    (before this cue: an `uncertain` stop; before the stop: a jam)."""
    plan = _plan(_LONG_TEE, _IMU_ONLY)
    for seed in (0, 1):
        r = _run(plan, seed)
        s = r.summary
        assert s["success"], (seed, s["failure"], s["failure_detail"])
        assert any("on the felt opening" in e.message for e in r.events if e.kind == "phase")
        (sw,) = s["switch_errors_m"]
        assert abs(sw) < 0.03, (seed, sw)


def test_a_felt_opening_with_another_fitting_within_reach_is_a_safe_stop():
    """A tee passed along its run 0.8 m before the branch to be taken: a wheel coming off the wall
    within the belief's reach could be either bore, so the robot stops (`uncertain`) rather than
    turn at the first one."""
    plan = _plan("  - {type: straight, length_m: 30.0, diameter_m: 0.3}\n"
                 "  - {type: tee, exit: run, branch_side: left}\n"
                 "  - {type: straight, length_m: 0.8}\n"
                 "  - {type: tee, exit: branch, branch_side: right}\n"
                 "  - {type: straight, length_m: 3.0}\n  - {type: end, kind: cap}\n", _IMU_ONLY)
    r = _run(plan, 0)
    s = r.summary
    assert s["failure"] == "uncertain", (s["failure"], s["failure_detail"])
    assert "CT2 (tee, turn_right) cannot be seen before the turn" in s["failure_detail"]
    assert "CT1 (tee) lies within that reach" in s["failure_detail"]
    assert s["wrong_turns"] == 0 and s["switch_errors_m"][1] is None
    assert abs(r.columns["v_m_per_s"][-1]) < 0.01


def test_the_fitting_before_counts_as_far_as_the_robot_may_lag_its_belief():
    """A tee passed along its run GAP m before the branch to be taken, GAP beyond the search's reach
    (1.5 m + 3 sigma) but within 1.5 m + 6 sigma: when the search begins the robot may still be up
    to 3 sigma behind its belief, at the first tee's bore, so a wheel coming off the wall could be
    either: `uncertain` (OPENING_AMBIGUITY_Z). The failure detail states the belief's sigma, which
    places the gap between the two reaches."""
    import re

    from pipebot.core.loop.robot_side import OPENING_AMBIGUITY_Z, TURN_CUE_SEARCH_M

    gap = 4.5
    plan = _plan("  - {type: straight, length_m: 30.0, diameter_m: 0.3}\n"
                 "  - {type: tee, exit: run, branch_side: left}\n"
                 f"  - {{type: straight, length_m: {gap}}}\n"
                 "  - {type: tee, exit: branch, branch_side: right}\n"
                 "  - {type: straight, length_m: 3.0}\n  - {type: end, kind: cap}\n", _IMU_ONLY)
    s = _run(plan, 0).summary
    assert s["failure"] == "uncertain", (s["failure"], s["failure_detail"])
    std = float(re.search(r"known only to \+-([0-9.]+) m", s["failure_detail"]).group(1))
    assert TURN_CUE_SEARCH_M + 3.0 * std < gap <= TURN_CUE_SEARCH_M + OPENING_AMBIGUITY_Z * std, std
    assert s["wrong_turns"] == 0


def test_a_fitting_beyond_the_branch_turn_does_not_make_its_felt_opening_uncertain():
    """A tee 0.8 m into the branch to be taken (Net6's route 33 has one 21 m after a 508 mm tee
    turned into its branch): the robot meets it only by turning here, so a wheel coming off the
    wall on the way is this tee's bore, and the turn begins on it (it stopped `uncertain` before,
    as for a fitting before the turn)."""
    plan = _plan("  - {type: straight, length_m: 30.0, diameter_m: 0.3}\n"
                 "  - {type: tee, exit: branch, branch_side: right}\n"
                 "  - {type: straight, length_m: 0.8}\n"
                 "  - {type: tee, exit: run, branch_side: left}\n"
                 "  - {type: straight, length_m: 3.0}\n  - {type: end, kind: cap}\n", _IMU_ONLY)
    for seed in (0, 1):
        r = _run(plan, seed)
        s = r.summary
        assert s["success"], (seed, s["failure"], s["failure_detail"])
        assert any("on the felt opening" in e.message for e in r.events if e.kind == "phase")
        assert abs(s["switch_errors_m"][0]) < 0.03, (seed, s["switch_errors_m"])


def test_an_end_the_rangers_cannot_see_is_approached_on_the_belief_s_margin():
    """IMU and odometry only, 40 m to a cap on a map 5 % off: the cap cannot be seen, and the belief
    at the end is decimetres wide. The robot stops with its front at least ``BLIND_END_Z`` sigma
    short of where its map has the cap (and never closer than the stand-off), so that the map's
    last length error does not decide whether it hits it (stopping at the stand-off alone: seed 5
    hits the cap). The goal is judged against that aim."""
    from pipebot.core.loop.robot_side import BLIND_END_Z

    plan = _plan("  - {type: straight, length_m: 40.0, diameter_m: 0.3}\n  - {type: end, kind: cap}\n",
                 _IMU_ONLY)
    standoff = plan.mission.controller.standoff_m
    for seed in range(6):
        r = _run(plan, seed)
        s = r.summary
        assert s["success"], (seed, s["failure"], s["failure_detail"])
        std = s["final_estimate_std_m"]
        assert std > 0.1  # the case in point: a wide belief at an end nobody sees
        est_gap = plan.route.ct[-1].s_m - plan.mission.robot.front_offset_m - r.columns["s_est_m"][-1]
        assert est_gap >= max(standoff, BLIND_END_Z * std) - 0.02, (seed, est_gap, std)
