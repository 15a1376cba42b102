"""The whole route with perfect position knowledge: the paper's Figs. 3, 5 and 9 as scenarios.

:func:`run_drive` needs no filter and no supervisor: phase 2 begins at each turning CT entry's
true ``s_m`` and lasts until the error check completes; the robot stops at the stand-off from the
END entry. The tuning command and the controller's tests use it to judge the controller alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipebot.core import metrics
from pipebot.core.loop.motion import advance, initial_motion_state, make_motion_model
from pipebot.core.loop.ticks import N_REC, Event, Rec, new_work
from pipebot.core.outcomes import FAILURE_OF_EVENT, Failure
from pipebot.core.robot.commands import Phase1, Phase2, Stop, turn_axis
from pipebot.core.robot.control import Ctl
from pipebot.core.robot.lqr import LqrDesign
from pipebot.core.robot.plant import X, jam_limit_rad
from pipebot.core.sensing.imu import ImuModel

__all__ = ["ConfigResult", "DriveResult", "run_drive"]


@dataclass(frozen=True, kw_only=True)
class ConfigResult:
    """How the robot passed one CT entry in :func:`run_drive`."""

    index: int
    type: str
    action: str
    s_m: float
    angle_deg: float
    radius_m: float | None
    direction: str | None
    t_start_s: float
    t_end_s: float  # error check complete (turns), or the configuration passed
    measured_rotation_deg: float  # error check at completion (turns); 0 otherwise
    true_rotation_deg: float  # body's true heading change over the phase (turns)
    max_heading_error_deg: float  # max |(phi, psi)| relative to the pipe while in the configuration
    jam_limit_deg: float  # body-end limit of the heading error there (outward)
    passed: bool

    @property
    def rotation_error_deg(self) -> float:
        return self.measured_rotation_deg - self.angle_deg


@dataclass(frozen=True)
class DriveResult:
    """Time series (time on axis 0) and outcome of :func:`run_drive`."""

    t_s: np.ndarray
    records: np.ndarray  # (n, N_REC), columns :class:`Rec`
    configurations: tuple[ConfigResult, ...]
    reached_goal: bool
    failure: str | None  # None or a Failure value: jam, hit_end, time_limit, diverged, battery_empty
    final_s_m: float
    final_distance_to_end_m: float  # robot's front to the route's end
    stop_target_s_m: float
    energy_wh: float
    dt_s: float
    design: LqrDesign = field(repr=False)

    def column(self, rec: Rec) -> np.ndarray:
        return self.records[:, rec]

    @property
    def s_m(self) -> np.ndarray:
        return self.records[:, Rec.S]

    @property
    def v_m_per_s(self) -> np.ndarray:
        return self.records[:, Rec.V]

    @property
    def phi_rad(self) -> np.ndarray:
        return self.records[:, Rec.PHI]

    @property
    def psi_rad(self) -> np.ndarray:
        return self.records[:, Rec.PSI]

    @property
    def phase(self) -> np.ndarray:
        return self.records[:, Rec.PHASE]

    @property
    def settling_time_s(self) -> float:
        """First time after which |phi| and |psi| stay below 2 deg (DESIGN section 8)."""
        return metrics.settling_time_s(self.t_s, self.phi_rad, self.psi_rad)

    @property
    def configurations_passed(self) -> int:
        return sum(c.passed for c in self.configurations)


def run_drive(plan_or_route, mission, *, rng: np.random.Generator, vva: bool | None = None,
              record_every: int = 1, time_limit_s: float | None = None, ideal_imu: bool = False,
              initial_phi_deg: float | None = None, initial_psi_deg: float | None = None,
              start_s_m: float | None = None, speed_m_per_s: float | None = None,
              settle_s: float = 1.0) -> DriveResult:
    """Run the whole route with perfect position knowledge (paper Figs. 3, 5, 9 as scenarios).

    Phase 1 until the true arc length reaches a turning CT entry's ``s_m``; phase 2 (VVA + error
    check, from that entry) until the error check completes; back to phase 1; after the last turn,
    stop with the robot's front ``controller.standoff_m`` before the END and hold, stabilized,
    for ``settle_s``. Configurations passed straight (tee/cross run, reducer) stay in phase 1.
    Perfect knowledge is the position and the initial attitude, given to the controller; its IMU
    and encoders are the mission's (``ideal_imu``: a perfect IMU).

    Parameters
    ----------
    plan_or_route
        A :class:`~pipebot.core.planning.Plan` or a compiled Route (truth = map).
    mission
        The mission (robot, controller, sensors.imu and encoders, scenario initial state and start).
    rng
        The IMU's per-run errors and noise.
    vva
        Override ``controller.vva`` (False: equal wheel speeds in phase 2).
    record_every
        Record every k-th tick.
    time_limit_s
        Simulated time limit; default 3x the planned duration plus 30 s.
    ideal_imu
        A perfect IMU instead of the mission's.
    initial_phi_deg, initial_psi_deg, start_s_m, speed_m_per_s
        Override the scenario's initial state / the cruise speed.
    """
    route = getattr(plan_or_route, "route", plan_or_route)
    robot, ctl_cfg, scen = mission.robot, mission.controller, mission.scenario
    imu = None if ideal_imu else ImuModel.draw(mission.sensors.imu, 1.0 / ctl_cfg.pid_rate_hz, rng=rng)
    model = make_motion_model(robot, ctl_cfg, route, imu=imu,
                              counts_per_rev=mission.sensors.encoders.counts_per_rev,
                              medium=mission.sensors.medium)
    dt = model.dt_s
    speed = ctl_cfg.speed_m_per_s if speed_m_per_s is None else speed_m_per_s
    bend_speed = ctl_cfg.bend_speed_m_per_s or speed
    use_vva = ctl_cfg.vva if vva is None else vva
    s0 = scen.start_s_m if start_s_m is None else start_s_m
    phi0 = scen.initial_phi_deg if initial_phi_deg is None else initial_phi_deg
    psi0 = scen.initial_psi_deg if initial_psi_deg is None else initial_psi_deg
    state = initial_motion_state(model, s_m=s0, phi_rad=math.radians(phi0), psi_rad=math.radians(psi0),
                                 attitude_known=True)
    length = route.length_m
    stop_s = length - ctl_cfg.standoff_m - robot.front_offset_m
    limit_s = (3.0 * (length - s0) / speed + 30.0) if time_limit_s is None else time_limit_s
    n_limit = int(math.ceil(limit_s / dt))
    chunk_ticks = int(round(1.0 / dt))
    work = new_work()
    pieces: list[np.ndarray] = []
    configs: list[ConfigResult] = []
    failure: str | None = None

    def run(cmd, *, until_event: bool, max_ticks: int | None = None):
        nonlocal state, failure
        arr = cmd.as_array()
        done = 0
        budget = n_limit - state.tick if max_ticks is None else min(max_ticks, n_limit - state.tick)
        while done < budget:
            n = min(chunk_ticks, budget - done)
            ch = advance(model, state, arr, n, rng=rng, record_every=record_every,
                         stop_on_event=until_event, work=work)
            state = ch.state
            done += ch.ticks
            if ch.records.size:
                pieces.append(ch.records)
            if ch.event in (Event.JAM, Event.END_HIT, Event.NONFINITE):
                failure = FAILURE_OF_EVENT[ch.event].value
                return ch.event
            if ch.event in (Event.DONE, Event.UNTIL):
                return ch.event
            if state.plant[X.ENERGY_J] > robot.battery_capacity_wh * 3600.0:
                failure = Failure.BATTERY_EMPTY.value
                return Event.NONE
        if failure is None and state.tick >= n_limit:
            failure = Failure.TIME_LIMIT.value
        return Event.NONE

    for e in route.ct:
        if not e.action.is_turn or e.s_m < s0 or failure is not None:
            continue
        ev = run(Phase1(speed, until_s_m=e.s_m), until_event=True)
        if ev != Event.UNTIL:
            break
        t_start = state.t_s(dt)
        x_start = state.plant.copy()
        n_before = sum(p.shape[0] for p in pieces)
        ev = run(Phase2.from_ct(e, bend_speed, vva=use_vva), until_event=True)
        recs = np.concatenate(pieces)[n_before:] if len(pieces) else np.empty((0, N_REC))
        b_phi, b_psi = turn_axis(e.direction)
        x_end = state.plant
        # true heading change = pipe turned so far + change of the relative attitude
        turned = min(max(x_end[X.S] - e.s_m, 0.0) / e.radius_m, math.radians(e.angle_deg))
        rel0 = x_start[X.PHI] * b_phi + x_start[X.PSI] * b_psi
        rel1 = x_end[X.PHI] * b_phi + x_end[X.PSI] * b_psi
        heading = np.hypot(recs[:, Rec.PHI], recs[:, Rec.PSI]) if len(recs) else np.zeros(1)
        configs.append(ConfigResult(
            index=e.index, type=e.type.value, action=e.action.value, s_m=e.s_m, angle_deg=e.angle_deg,
            radius_m=e.radius_m, direction=e.direction, t_start_s=t_start, t_end_s=state.t_s(dt),
            measured_rotation_deg=math.degrees(state.ctrl[Ctl.ROT]),
            true_rotation_deg=math.degrees(turned + rel1 - rel0),
            max_heading_error_deg=math.degrees(float(heading.max())),
            jam_limit_deg=math.degrees(jam_limit_rad(robot, e.diameter_m, e.radius_m, e.direction)),
            passed=ev == Event.DONE and failure is None))
        if ev != Event.DONE:
            break

    if failure is None:
        # stop at the stand-off, then hold until settled (or the time limit)
        settle_ticks = int(round(settle_s / dt))
        while failure is None:
            stop_cmd = Stop(stop_s, float(state.plant[X.S]), speed)  # the true position, chunk by chunk
            run(stop_cmd, until_event=False, max_ticks=chunk_ticks)
            x = state.plant
            if failure == Failure.TIME_LIMIT:
                break
            if abs(x[X.S] - stop_s) < 0.005 and abs(x[X.V]) < 0.002:
                run(Stop(stop_s, float(x[X.S]), speed), until_event=False, max_ticks=settle_ticks)
                break
    recs = np.concatenate(pieces) if pieces else np.empty((0, N_REC))
    t_rec = recs[:, Rec.TICK] * dt
    for e in route.ct:
        if e.action.is_turn or e.type.value == "end" or e.s_m < s0:
            continue
        inside = (recs[:, Rec.S] >= e.s_m) & (recs[:, Rec.S] <= e.s_m + e.length_m)
        through = np.nonzero(recs[:, Rec.S] >= e.s_m + e.length_m)[0]
        heading = np.hypot(recs[inside, Rec.PHI], recs[inside, Rec.PSI])
        t_in = t_rec[np.argmax(inside)] if inside.any() else math.nan
        configs.append(ConfigResult(
            index=e.index, type=e.type.value, action=e.action.value, s_m=e.s_m, angle_deg=0.0,
            radius_m=None, direction=None, t_start_s=float(t_in),
            t_end_s=float(t_rec[through[0]]) if through.size else math.nan,
            measured_rotation_deg=0.0, true_rotation_deg=0.0,
            max_heading_error_deg=math.degrees(float(heading.max())) if heading.size else math.nan,
            jam_limit_deg=math.degrees(jam_limit_rad(robot, e.diameter_m, None, None)),
            passed=bool(through.size)))
    configs.sort(key=lambda c: c.index)
    x = state.plant
    final_front_gap = length - (x[X.S] + robot.front_offset_m)
    reached = failure is None and abs(final_front_gap - ctl_cfg.standoff_m) < 0.0254
    if failure == Failure.TIME_LIMIT and abs(final_front_gap - ctl_cfg.standoff_m) < 0.0254:
        failure, reached = None, True
    return DriveResult(recs[:, Rec.TICK] * dt, recs, tuple(configs), bool(reached), failure, float(x[X.S]),
                       float(final_front_gap), float(stop_s), float(x[X.ENERGY_J]) / 3600.0, dt,
                       model.design)
