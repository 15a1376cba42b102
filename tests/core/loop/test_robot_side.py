"""The robot side's supervisor on readings: a mapped turn the IMU does not feel is a safe stop."""

from __future__ import annotations

import numpy as np

from pipebot.core.loop.robot_side import RobotConfig, RobotSide
from pipebot.core.loop.simulation import Simulation
from pipebot.io.mission_file import load_mission_text, plan_loaded

from ...conftest import MISSIONS


def _recorded(name: str, seed: int):
    """The readings and error-check events a run gives its robot side, and the run."""
    plan = plan_loaded(load_mission_text((MISSIONS / name).read_text(), name))
    inputs = []
    real_reading, real_done = RobotSide.on_reading, RobotSide.on_error_check_done

    def on_reading(self, reading):
        inputs.append(("reading", reading))
        return real_reading(self, reading)

    def on_done(self, tick):
        inputs.append(("done", tick))
        return real_done(self, tick)

    RobotSide.on_reading, RobotSide.on_error_check_done = on_reading, on_done
    try:
        sim = Simulation(plan, seed=seed)
        sim.run()
    finally:
        RobotSide.on_reading, RobotSide.on_error_check_done = real_reading, real_done
    return plan, sim, inputs


def _fresh(plan, sim, seed: int) -> RobotSide:
    m = plan.mission
    sensors = m.sensors.ultrasonic
    return RobotSide(plan.route, RobotConfig.of(m), sim.map_table,
                     rng=np.random.default_rng(seed).spawn(6)[3], start_s_m=m.scenario.start_s_m,
                     range_noise_std_m=[u.noise_std_m for u in sensors],
                     min_range_m=[u.min_range_m for u in sensors], dt_s=sim.dt_s)


def test_a_mapped_turn_the_imu_does_not_feel_stops_the_robot_with_map_mismatch():
    """Replay a real run of the branch tee into a fresh robot side, but from the switch to phase 2
    on let the IMU feel no rotation (the pipe goes straight where the map turns) and let no error
    check complete: once the robot has rolled the fitting's length and a metre more, it stops and
    says that the map and the pipe disagree, instead of steering on through a straight pipe."""
    plan, sim, inputs = _recorded("tee-branch.yaml", 7)
    assert sim.result().summary["success"]
    robot = _fresh(plan, sim, 7)
    e = plan.route.ct[0]
    assert e.action.is_turn
    decisions, phase2_odo, odo = [], None, 0.0
    for kind, arg in inputs:
        if kind == "done":
            if phase2_odo is None:
                decisions += robot.on_error_check_done(arg)
            continue  # after the switch the error check never completes: nothing turns
        reading = arg
        if phase2_odo is not None:
            reading = reading._replace(gyro_rad=(reading.gyro_rad[0], 0.0, 0.0))
        odo += reading.odometry_m
        got = robot.on_reading(reading)
        decisions += got
        if phase2_odo is None and any(d.kind == "phase2" for d in got):
            phase2_odo = odo
        if any(d.kind == "mismatch" for d in got):
            break
    kinds = [d.kind for d in decisions]
    assert "phase2" in kinds and "mismatch" in kinds
    assert "passed" not in kinds[kinds.index("phase2"):]
    stop = next(d for d in decisions if d.kind == "mismatch")
    assert stop.ct_index == e.index and "has measured 0.0 of its 90 deg" in stop.message
    # not before the fitting's length and the metre of margin, and soon after
    assert e.length_m + 1.0 <= odo - phase2_odo <= e.length_m + 1.0 + 0.2


def test_a_felt_turn_never_stops_a_real_run():
    """The same replay with the IMU's readings untouched gives no mismatch (the check's control)."""
    plan, sim, inputs = _recorded("tee-branch.yaml", 7)
    robot = _fresh(plan, sim, 7)
    kinds = []
    for kind, arg in inputs:
        got = robot.on_reading(arg) if kind == "reading" else robot.on_error_check_done(arg)
        kinds += [d.kind for d in got]
    assert "mismatch" not in kinds and "passed" in kinds
