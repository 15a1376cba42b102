"""The evaluation of a closed-loop run: a third party that reads both sides and judges by the truth.

:class:`Evaluation` watches the world side's truth and the robot side's decisions and decides the
outcome (:class:`~pipebot.core.outcomes.Failure`, or the goal reached) and the metrics of the
summary (DESIGN section 8; each outcome defined in docs/simulation.md):

- a turn begun farther than :data:`WRONG_TURN_TOLERANCE_M` from its fitting is a wrong turn (and a
  jam after one is reported as ``wrong_turn``);
- the estimate farther than :data:`LOST_ERROR_M` (and 4 of its sigmas) from the truth for
  :data:`LOST_TIME_S` is ``lost``;
- the time limit, an empty battery, a jam, the front past the end and a non-finite state end the
  run; the goal is reached when the robot, stopping, has been still for :data:`SETTLED_TIME_S`.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np

from pipebot import __version__
from pipebot.core import metrics
from pipebot.core.geometry.route import ConfigType
from pipebot.core.interp import interp_hinted
from pipebot.core.loop.result import PHASE_STOP, PHASE_TRACK
from pipebot.core.loop.ticks import Event
from pipebot.core.outcomes import FAILURE_OF_EVENT, Failure
from pipebot.core.robot.plant import OPEN_END_RUN_M, X

WRONG_TURN_TOLERANCE_M = 0.25  # a turn begun farther than this from the fitting is a wrong turn
LOST_ERROR_M = 3.0  # estimate this far from the truth (and 4 sigma) ...
LOST_TIME_S = 30.0  # ... for this long: the robot is lost
SETTLED_SPEED_M_PER_S = 0.005  # stopped: slower than this ...
SETTLED_TIME_S = 1.0  # ... for this long
GOAL_TOLERANCE_M = 0.10  # stopped with its front this close to the stand-off point (or 3 of its sigmas)
STUCK_PROGRESS_M = 0.05  # commanded to move, the robot advanced less than this ...
STUCK_TIME_S = 30.0  # ... in this long: it is stuck
OFF_AXIS_DEG = 10.0  # the body this far off the pipe's axis ...
OFF_AXIS_TIME_S = 5.0  # ... for this long in phase 1 (after OFF_AXIS_QUIET_S from a phase change)
OFF_AXIS_QUIET_S = 3.0
SETTLE_WINDOW_S = 10.0  # the stabilizer's settling is judged over the start's phase 1, at most this long

_S, _V, _ENERGY, _PHI, _PSI = int(X.S), int(X.V), int(X.ENERGY_J), int(X.PHI), int(X.PSI)
_LAST_OUT = int(X.LAST_OUT_TICK)


class Evaluation:
    """Outcome and metrics of one run, judged by the truth (see the module docstring).

    Parameters
    ----------
    plan : Plan
        The mission as planned (the map's CT array names the configurations).
    world : TruthWorld
        The truth route and its arc-length mapping to the map.
    dt_s : float
        The tick.
    log : callable
        ``log(tick, kind, message, ct_index)`` appends an event.
    """

    def __init__(self, plan, world, *, dt_s: float, log):
        m = plan.mission
        self.mission = m
        self.world = world
        self.dt_s = dt_s
        self._log = log
        self.ct = plan.route.ct
        self.switch_errors: list[float | None] = [None] * (len(self.ct) - 1)
        self.passed = 0
        self.wrong_turns = 0
        self.failure: str | None = None
        self.failure_detail = ""
        self.reached_goal = False
        #: the stand-off the robot side aims at (``controller.standoff_m``; more before an end its
        #: rangers cannot see, set by the closed loop from the robot side's stop target)
        self.aimed_standoff_m = float(m.controller.standoff_m)
        self.final_std_m: float | None = None
        self.done = False
        limit = m.scenario.duration_limit_s
        if limit is None:
            limit = 3.0 * plan.estimated_duration_s + 60.0
        self.time_limit_s = float(limit)
        self.battery_wh = m.scenario.battery_capacity_wh or m.robot.battery_capacity_wh
        self._battery_j = self.battery_wh * 3600.0
        self._stopped_since_tick: int | None = None
        self._lost_since_tick: int | None = None
        self._progress = (0, 0.0)  # (tick, true s) of the last progress
        self._off_axis_since_tick: int | None = None
        self._safe_stop: tuple | None = None  # (failure, why, CT index): a safe stop under way
        self._phase_change_tick = 0
        self._settle_tick: tuple[float, int] | None = None
        # the fittings' exits on the truth route, and the body's half length: a configuration is
        # passed when the robot's centre is that far past its fitting's exit
        # (mapped through the pieces, so that a fitting the pipe does not have, a map error, still
        # has its place)
        self._truth_exits = [float(world.map_to_truth_s(e.s_m + e.length_m)) for e in self.ct[:-1]]
        self._half_body = 0.5 * m.robot.body_length_m
        self._truth_breaks = np.ascontiguousarray(world.truth_breaks_m, dtype=float)
        self._map_breaks = np.ascontiguousarray(world.map_breaks_m, dtype=float)
        self._j_map = -1
        end = self.ct[-1]
        self._open_end = end.type is ConfigType.END and end.end_kind == "open"

    def truth_to_map_s(self, s_true_m: float) -> float:
        """The robot's true position as a map arc length (a scalar look-up with a hint)."""
        value, self._j_map = interp_hinted(self._truth_breaks, self._map_breaks, s_true_m, self._j_map)
        return value

    def final_distance_to_end_m(self, s_true_m: float) -> float:
        """From the robot's front to the truth route's end [m]."""
        return self.world.route.length_m - (s_true_m + self.mission.robot.front_offset_m)

    # ------------------------------------------------------------------ what happened

    def on_phase2(self, decision, tick: int, s_true_m: float) -> None:
        """Phase 2 began: its switch error, and whether the turn began away from its fitting."""
        s_true_map = float(self.world.truth_to_map_s(s_true_m))
        k = decision.ct_index  # (a CT entry's index is its place in the array)
        self.switch_errors[k] = decision.estimate_m - s_true_map
        if decision.turning and abs(s_true_map - decision.window_m) > WRONG_TURN_TOLERANCE_M:
            self.wrong_turns += 1
            self._log(tick, "wrong_turn",
                      f"{self.ct[k].label}: turn begun {s_true_map - decision.window_m:+.2f} m from the fitting", k)

    def on_phase_change(self, tick: int, last_out_tick: float) -> None:
        """A phase change at ``tick``; ``last_out_tick``: the world's last tick with the body
        outside the settling band (the first change ends the settling's window)."""
        self._phase_change_tick = tick
        if self._settle_tick is None:
            self._settle_tick = (last_out_tick, tick)

    def settling_time_s(self, last_out_tick: float, tick: int) -> float | None:
        """First time after which |phi| and |psi| stay inside +-2 deg, at the plant's rate, within
        the initial phase 1 and at most :data:`SETTLE_WINDOW_S` (phase 2 turns the body relative to
        the pipe on purpose, and the approach to a fitting may begin to)."""
        last, end = self._settle_tick if self._settle_tick is not None else (last_out_tick, tick)
        if last < 0:
            return 0.0
        if last >= end:
            return None
        return (last + 1) * self.dt_s

    def on_world_event(self, event: Event, tick: int, ct_index: int) -> None:
        """A jam, the front past the end, a non-finite state: the run ends."""
        if event == Event.JAM:
            reason = Failure.WRONG_TURN if self.wrong_turns else Failure.JAM
            self.fail(reason, "the robot jammed against the pipe wall", tick, ct_index)
        elif event == Event.END_HIT:
            if self._open_end:
                self.fail(Failure.MISSED_GOAL, f"the robot drove {OPEN_END_RUN_M:g} m past the open end "
                          "without stopping", tick, ct_index)
            else:
                self.fail(FAILURE_OF_EVENT[event], "the robot's front reached the end of the pipe", tick,
                          ct_index)
        elif event == Event.NONFINITE:
            self.fail(FAILURE_OF_EVENT[event], "the simulated state became non-finite or left every "
                      "physical bound (the numerics diverged)", tick, ct_index)

    def safe_stop(self, reason, detail: str, ct_index: int) -> None:
        """The robot side is stopping where it is (its readings contradict the map, or it cannot
        place a turn): once it has stopped (as at the goal: slower than SETTLED_SPEED_M_PER_S for
        SETTLED_TIME_S) the run ends with ``reason``; whatever happens on the way (a jam) is
        judged as usual."""
        self._safe_stop = (reason, detail, ct_index)

    def fail(self, reason, detail: str, tick: int, ct_index: int) -> None:
        if self.failure is None:
            self.failure = str(reason)
            self.failure_detail = detail
            self._log(tick, "failure", f"{reason}: {detail}", ct_index)
        self.done = True

    def check(self, tick: int, xl: list[float], estimate: tuple[float, float], phase: int,
              ct_index: int, moving: bool) -> bool:
        """The outcome checks after a reading (docs/simulation.md, "Outcomes"); ``xl``: the plant
        state as a list; ``moving``: the robot is commanded to move. Returns True when the goal
        was reached at this reading."""
        if tick * self.dt_s >= self.time_limit_s:
            self.fail(Failure.TIME_LIMIT, f"time limit of {self.time_limit_s:.0f} s reached", tick, ct_index)
            return False
        if xl[_ENERGY] >= self._battery_j:
            self.fail(Failure.BATTERY_EMPTY, "the battery is empty", tick, ct_index)
            return False
        if self._settle_tick is None and tick * self.dt_s >= SETTLE_WINDOW_S:
            self._settle_tick = (xl[_LAST_OUT], tick)
        s_true = xl[_S]
        while self.passed < len(self._truth_exits) and s_true >= self._truth_exits[self.passed] + self._half_body:
            e = self.ct[self.passed]
            self._log(tick, "configuration_passed", f"{e.label} {e.type.value} {e.action.value} passed", e.index)
            self.passed += 1
        t0, s0 = self._progress
        if not moving or s_true >= s0 + STUCK_PROGRESS_M:
            self._progress = (tick, s_true)
        elif (tick - t0) * self.dt_s >= STUCK_TIME_S:
            self.fail(Failure.STUCK, f"commanded to move, the robot advanced {s_true - s0:.3f} m in "
                                     f"{(tick - t0) * self.dt_s:.0f} s", tick, ct_index)
            return False
        off = 0.0  # [deg] judged in phase 1 only, once the body has had time to settle
        if phase == PHASE_TRACK and (tick - self._phase_change_tick) * self.dt_s >= OFF_AXIS_QUIET_S:
            off = math.degrees(math.hypot(xl[_PHI], xl[_PSI]))
        if off > OFF_AXIS_DEG:
            if self._off_axis_since_tick is None:
                self._off_axis_since_tick = tick
            elif (tick - self._off_axis_since_tick) * self.dt_s >= OFF_AXIS_TIME_S:
                self.fail(Failure.OFF_AXIS, f"the body stayed {off:.1f} deg off the pipe's axis for "
                                            f"{OFF_AXIS_TIME_S:.0f} s", tick, ct_index)
                return False
        else:
            self._off_axis_since_tick = None
        mean, std = estimate
        err = abs(mean - self.truth_to_map_s(xl[_S]))
        if self._open_end and self.final_distance_to_end_m(s_true) < 0.0:
            err = 0.0  # past an open end there is no map to be lost on: the goal is missed (below)
        if err > max(LOST_ERROR_M, 4.0 * std):  # the truth is outside the robot's belief
            if self._lost_since_tick is None:
                self._lost_since_tick = tick
            elif (tick - self._lost_since_tick) * self.dt_s >= LOST_TIME_S:
                self.fail(Failure.LOST, f"the position estimate was off by more than {LOST_ERROR_M} m "
                                        f"for {LOST_TIME_S:.0f} s", tick, ct_index)
                return False
        else:
            self._lost_since_tick = None
        if phase == PHASE_STOP:
            if abs(xl[_V]) < SETTLED_SPEED_M_PER_S:
                if self._stopped_since_tick is None:
                    self._stopped_since_tick = tick
                elif (tick - self._stopped_since_tick) * self.dt_s >= SETTLED_TIME_S:
                    if self._safe_stop is not None:
                        reason, detail, k = self._safe_stop
                        self.fail(reason, detail, tick, k)
                        return False
                    return self._stopped_at_goal(tick, s_true, std)
            else:
                self._stopped_since_tick = None
        return False

    def _stopped_at_goal(self, tick: int, s_true: float, std: float) -> bool:
        """The robot has stopped at the end: the goal is reached if its front is within
        max(GOAL_TOLERANCE_M, 3 sigma) of the stand-off point it aimed at, sigma being the spread it
        reports (the aim is ``controller.standoff_m``, or more before an end it cannot see)."""
        gap = self.final_distance_to_end_m(s_true)
        off = gap - self.aimed_standoff_m
        tol = max(GOAL_TOLERANCE_M, 3.0 * std)
        self.final_std_m = std
        self.done = True
        aim = ""
        if self.aimed_standoff_m != self.mission.controller.standoff_m:
            aim = f" (aimed at {self.aimed_standoff_m:.3f} m: an end its rangers cannot see)"
        if abs(off) <= tol:
            self.reached_goal = True
            self._log(tick, "goal", f"stopped {gap:.3f} m before the end{aim}", self.ct[-1].index)
            return True
        self.fail(Failure.MISSED_GOAL, f"stopped {gap:.3f} m before the end{aim}, {off:+.3f} m from the "
                                       f"stand-off point, outside its tolerance of {tol:.3f} m", tick,
                  self.ct[-1].index)
        return True

    # ------------------------------------------------------------------ summary

    def summary(self, cols, *, failure, wall_time_s: float, s_true_m: float, seed: int,
                n_particles: int, use_filter: bool, mission_text: str, settle_s: float | None) -> dict:
        """The summary of DESIGN section 8 from the recorded columns and the outcome."""
        t = cols["t_s"]
        sim_time = float(t[-1]) if t.size else 0.0
        err = cols["s_est_m"] - cols["s_true_map_m"]
        phi, psi = cols["phi_rad"], cols["psi_rad"]
        settle = settle_s
        # speed tracking: phase 1 rows after settling, at least 2 s after the last phase change
        phase = cols["phase"]
        change = np.r_[True, phase[1:] != phase[:-1]]
        t_change = np.maximum.accumulate(np.where(change, t, -np.inf))
        mask = (phase == PHASE_TRACK) & (t - t_change >= 2.0)
        if settle is not None:
            mask &= t >= settle
        v_err = cols["v_m_per_s"][mask] - cols["v_target_m_per_s"][mask]
        success = failure is None and self.reached_goal
        stopped = self.reached_goal or failure in (None, Failure.MISSED_GOAL)
        final_gap = self.final_distance_to_end_m(s_true_m) if stopped else None
        r = metrics.round_or_none
        n_cfg = len(self.ct) - 1
        return {
            "mission": self.mission.name,
            "success": bool(success),
            "reached_goal": bool(self.reached_goal),
            "failure": failure,
            "failure_detail": self.failure_detail or None,
            "sim_time_s": r(sim_time, 4),
            "wall_time_s": r(wall_time_s, 4),
            "realtime_factor": r(sim_time / wall_time_s, 1) if wall_time_s > 0 else None,
            "configurations_total": n_cfg,
            "configurations_passed": self.passed,
            "wrong_turns": self.wrong_turns,
            "final_distance_to_end_m": r(final_gap),
            "final_estimate_std_m": r(self.final_std_m),
            "localization_rmse_m": r(metrics.rmse(err)),
            "localization_max_error_m": r(metrics.max_abs(err)),
            "switch_errors_m": [r(e) for e in self.switch_errors],
            "stabilization_settling_time_s": r(settle, 4),
            "max_abs_phi_deg": r(None if phi.size == 0 else math.degrees(metrics.max_abs(phi)), 4),
            "max_abs_psi_deg": r(None if psi.size == 0 else math.degrees(metrics.max_abs(psi)), 4),
            "velocity_tracking_rmse_m_per_s": r(metrics.rmse(v_err)),
            "energy_wh": r(float(cols["energy_wh"][-1]) if t.size else 0.0),
            "route_length_m": r(self.world.map_route.length_m),
            "truth_route_length_m": r(self.world.route.length_m),
            "n_particles": n_particles if use_filter else 0,
            "localization": "particle_filter" if use_filter else "dead_reckoning",
            "disturbances": self.mission.disturbances_enabled,
            "seed": seed,
            "pipebot_version": __version__,
            "mission_sha256": hashlib.sha256(mission_text.encode("utf-8")).hexdigest(),
        }
