"""The robot side of the closed loop: what runs on the robot. It sees the map and readings only.

:class:`RobotSide` holds the robot's map (the planned route and its CT array, the map's range
table), the particle filter (or dead reckoning) and the supervisor of paper Fig. 8, which decides
the controller's command:

- phase 1 (stabilizer-velocity tracking) on straight pipe;
- phase 2 (VVA + error check) from the moment the filter puts the robot inside the approach window
  of CT_k with probability ``filter.switch_probability``, with the action CT_k asks for; back to
  phase 1 when the error check completes (the controller's event), k + 1; a configuration passed
  straight (tee or cross along its run, reducer) keeps phase 1's law and ends once the estimate is
  through it;
- at the END entry, stop with the robot's front ``controller.standoff_m`` before the end (the
  paper's experiment: ~14 in), steered by the filter's estimate.

It is handed :class:`~pipebot.core.loop.world_side.Reading` objects and returns :class:`Decision`
objects (what it did, for the log and for the evaluation); it imports nothing of the world side
(``tests/core/loop/test_robot_side.py`` holds it to that).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from pipebot.core.geometry.route import ConfigType
from pipebot.core.localization.filter import ParticleFilter
from pipebot.core.localization.layout import approach_window
from pipebot.core.loop.result import PHASE_CONFIG, PHASE_STOP, PHASE_TRACK
from pipebot.core.robot.commands import Phase1, Phase2, Stop
from pipebot.core.robot.constants import attitude_lag_s
from pipebot.core.robot.wheels import opening_edge_m

STOP_APPROACH_M = 1.0  # hand over to the stop controller this far before the stop point
SWITCH_MAX_STD_M = 1.5  # the supervisor acts only on a belief at least this concentrated
TURN_CUE_RAD = math.radians(3.0)  # the gyro felt the body turn this much about the mapped axis ...
TURN_CUE_WINDOW_M = 0.5  # ... within this much odometry: the pipe is turning
TURN_CUE_QUIET_S = 2.0  # ... counted only this long after a phase change (initial deviations, turns)
TURN_CUE_SEARCH_M = 1.5  # look for an unseen turn this far around its mapped entry (+ 3 sigma)
TURN_CUE_FIX_STD_M = 0.03  # position spread after a felt turn
#: a felt opening is searched for from TURN_CUE_SEARCH_M + 3 sigma (of the belief) before the branch
#: turn's fitting, and the robot may itself be 3 sigma behind its belief's mean then: the fitting
#: before it is within the cue's reach if it lies within TURN_CUE_SEARCH_M + this many sigma
OPENING_AMBIGUITY_Z = 6.0
UNSEEN_TEE_MAX_STD_M = 0.05  # a turn into a branch nobody sees: begun on a belief this tight, or ...
OPENING_CUE_COUNTS = 4  # ... on a wheel felt coming off the wall: the encoders' spread over one
OPENING_CUE_FRAC = 0.05  # reading above this many counts plus this share of the wheels' median
OPENING_FIX_MIN_STD_M = 0.01  # position spread after a felt opening (at least; one reading's travel)
ECHO_CHECK_READINGS = 24  # a fitting the map shows the rangers: judged on this many readings ...
ECHO_CHECK_MISSING_FRAC = 0.8  # ... of which this share without the echo the map predicts: not there
ECHO_CHECK_MAX_STD_M = 0.1  # ... counted only on a belief this concentrated ...
ECHO_CHECK_RANGE_M = 1.5  # ... within this much of the fitting (where it is called visible)
BLIND_END_Z = 2.0  # an end the rangers cannot see: the front stops at least this many sigma short of it


@dataclass(frozen=True)
class RobotConfig:
    """What the robot is told before a run: its own settings, not the world's (no scenario)."""

    robot: object  # pipebot.mission.Robot
    sensors: object  # pipebot.mission.Sensors
    controller: object  # pipebot.mission.Controller
    filter: object  # pipebot.mission.FilterConfig

    @classmethod
    def of(cls, mission) -> RobotConfig:
        return cls(mission.robot, mission.sensors, mission.controller, mission.filter)


@dataclass(frozen=True)
class Target:
    """The supervisor's current command and what it is for."""

    phase: int
    command: np.ndarray
    ct_index: int


@dataclass(frozen=True)
class Decision:
    """Something the robot side did at a tick, for the log and the evaluation.

    ``kind``: ``"phase2"`` (phase 2 began at CT ``ct_index``: ``estimate_m`` is the belief's mean
    then, ``window_m`` the start of the approach window, ``turning`` whether the entry is a turn),
    ``"passed"`` (the robot's belief: the error check completed, or the estimate is through a straight
    configuration), ``"phase1"``, ``"stop"``. ``message`` is the log's text.
    """

    tick: int
    kind: str
    message: str
    ct_index: int
    estimate_m: float = math.nan
    window_m: float = math.nan
    turning: bool = False


class RobotSide:
    """The filter and the supervisor on the robot's map (see the module docstring).

    Parameters
    ----------
    map_route : Route
        The robot's map: the planned route and its CT array.
    config : RobotConfig
        The robot's, its sensors', the controller's and the filter's settings.
    map_table : RangeTable
        The map's expected readings.
    rng : numpy.random.Generator
        The filter's random stream.
    start_s_m : float
        The known start on the map, for ``filter.init == "known_start"``.
    range_noise_std_m, min_range_m : sequences of float
        The rangers' noise and minimum range (their datasheet values, which the robot knows).
    n_particles : int, optional
        Overrides ``filter.n_particles``.
    use_filter : bool
        False: dead reckoning from the encoders instead of the filter.
    record_filter_inputs : bool
        Keep every odometry increment and reading fed to the filter and the approach windows asked
        about (``filter_inputs``), to replay the filter alone (the simulate benchmark).
    dt_s : float
        The controller's tick (the readings' ticks are counted in it).
    """

    def __init__(self, map_route, config: RobotConfig, map_table, *, rng: np.random.Generator,
                 start_s_m: float, range_noise_std_m, min_range_m, n_particles: int | None = None,
                 use_filter: bool = True, record_filter_inputs: bool = False, dt_s: float):
        m = config
        self.map_route = map_route
        self.config = m
        self.dt_s = dt_s
        self.use_filter = use_filter
        self.pf = ParticleFilter(self.map_route, map_table, m.filter, n_particles, rng=rng,
                                 range_noise_std_m=list(range_noise_std_m),
                                 min_range_m=list(min_range_m), start_s_m=start_s_m)
        self.n_particles = self.pf.n
        self.dead_reckoning_s = start_s_m
        self.estimate = (start_s_m, float(m.filter.init_std_m))
        self.filter_inputs: list[tuple[float, np.ndarray, list]] | None = \
            [] if record_filter_inputs else None
        ctl = m.controller
        self.ct = self.map_route.ct
        self.k = 0
        self.cruise = ctl.speed_m_per_s
        self.bend_speed = ctl.bend_speed_m_per_s or ctl.speed_m_per_s
        self.stop_s_map = self.ct[-1].s_m - ctl.standoff_m - m.robot.front_offset_m
        self.aimed_standoff_m = ctl.standoff_m  # where the front is meant to stop before the end [m]
        self._track_cmd = Phase1(self.cruise).as_array()
        self.target = Target(PHASE_TRACK, self._track_cmd, 0)
        self._windows = [approach_window(self.map_route, i, m.filter) for i in range(len(self.ct) - 1)]
        self._switch_p = m.filter.switch_probability
        self._straight_until: float | None = None
        self._last_switch_tick = 0
        # a fitting the rangers show before it (with the rangers in use): the filter's window decides
        # the switch; any other turn is found by feeling it (the IMU)
        self._map_table = map_table
        self._echo_counts = [0, 0]  # readings, on the way to a visible fitting, with an echo expected; missed
        self._visible = [bool(m.filter.use_ranger) and self._config_visible(map_table, i)
                         for i in range(len(self.ct) - 1)]
        self._turning = [e.action.is_turn for e in self.ct]
        # each unseen branch turn's fitting before it along the route and the gap between them [m]:
        # an opening (or a turn) felt within that of the fitting could be the other's. The one after
        # it lies beyond the turn, on the branch: the robot reaches it only by turning here
        fittings = self.ct[:-1]
        self._other_before = [(math.inf, None)] + [(e.s_m - (o.s_m + o.length_m), o)
                                                   for o, e in itertools.pairwise(fittings)]
        end = self.ct[-1]
        self._blind_end = (end.type is ConfigType.END and end.end_kind != "open"
                           and not (bool(m.filter.use_ranger) and self._config_visible(map_table, end.index)))
        self._decisions: list[Decision] = []
        self._phase2_from = (0.0, 0.0, 0.0, 0.0)  # odometry, rotations and spread where phase 2 began
        self._stopping_on_mismatch = False
        self._last_tick = 0
        self.period_s = 0.0
        # the gyro's rotation and the odometry, cumulative, per reading (for the felt-turn cue)
        self._odo_m = 0.0
        self._rot = [0.0, 0.0]
        self._history: deque[tuple[float, float, float]] = deque(maxlen=512)

    def _config_visible(self, table, index: int) -> bool:
        """Whether the rangers get an echo of CT entry ``index`` in the metre and a half before it."""
        e = self.ct[index]
        s = np.linspace(max(0.0, e.s_m - ECHO_CHECK_RANGE_M), e.s_m, 31)
        return any(bool(np.any(table.expected(s, k) < table.max_range_m[k] - 1e-6))
                   for k in range(table.n_sensors))

    @property
    def command(self) -> np.ndarray:
        return self.target.command

    # ------------------------------------------------------------------ readings

    def on_reading(self, reading) -> list[Decision]:
        """One reading through the filter (or dead reckoning) and the supervisor."""
        self._decisions = []
        delta = reading.odometry_m
        z = reading.ranges_m
        self._odo_m += delta
        self.period_s = (reading.tick - self._last_tick) * self.dt_s
        self._last_tick = reading.tick
        self._rot[0] += reading.gyro_rad[1]
        self._rot[1] += reading.gyro_rad[2]
        self._history.append((self._odo_m, self._rot[0], self._rot[1]))
        self.dead_reckoning_s += delta
        if self.filter_inputs is not None:
            self.filter_inputs.append((delta, z.copy(), []))
        if self.use_filter:
            self.pf.predict(delta, (reading.gyro_rad[1], reading.gyro_rad[2]))
            self.pf.update(z)
            self.estimate = self.pf.estimate()
        else:
            self.estimate = (self.dead_reckoning_s, 0.0)
        self._supervise(reading)
        return self._decisions

    def on_error_check_done(self, tick: int) -> list[Decision]:
        """The controller's error check completed: the configuration is passed."""
        self._decisions = []
        if self.target.phase == PHASE_CONFIG:
            self._configuration_passed(tick)
        return self._decisions

    def _decide(self, tick: int, kind: str, message: str, ct_index: int, **kw) -> None:
        self._decisions.append(Decision(tick, kind, message, ct_index, **kw))

    def _configuration_passed(self, tick: int) -> None:
        e = self.ct[self.k]
        what = "error check complete" if e.action.is_turn else "passage ended (the estimate is through it)"
        self._decide(tick, "passed", f"{e.label} {e.type.value} {e.action.value}: {what}", e.index)
        self.k += 1
        self._echo_counts = [0, 0]
        # the felt-turn cue counts from here: not the rotation of the turn just completed (a bend
        # 0.7 m after a 135 deg one was "felt" at once, and begun 0.7 m early), nor the body's
        # settling as phase 1 takes over
        self._last_switch_tick = tick
        self._history.clear()
        self.target = Target(PHASE_TRACK, self._track_cmd, self.k)
        self._decide(tick, "phase1", "phase 1 (stabilizer-velocity tracking)", self.k)

    def _prob_in_window(self, lo: float, hi: float) -> float:
        if self.use_filter:
            if self.filter_inputs is not None:
                self.filter_inputs[-1][2].append((lo, hi))
            return self.pf.prob_in_window(lo, hi)
        return 1.0 if lo <= self.dead_reckoning_s <= hi else 0.0

    def _supervise(self, reading) -> None:
        mean, std = self.estimate
        tick = reading.tick
        if self.target.phase != PHASE_TRACK:
            if self._stopping_on_mismatch:
                return  # stopped where it was: nothing more to decide
            if self.target.phase == PHASE_STOP:
                self.target = Target(PHASE_STOP, Stop(self._stop_at(std), mean, self.cruise).as_array(), self.k)
            elif self.target.phase == PHASE_CONFIG and self._turning[self.k]:
                self._check_turn_felt(tick)
            elif self._straight_until is not None and mean >= self._straight_until:
                # a configuration passed straight (tee/cross run, reducer): phase 2 keeps the
                # stabilizer's law with equal wheel speeds and ends once the robot is through it
                self._straight_until = None
                self._configuration_passed(tick)
            return
        e = self.ct[self.k]
        turning = self._turning[self.k]
        if turning and not self._visible[self.k]:
            self._supervise_unseen(e, self._windows[self.k][0], mean, std, reading)
            return
        if not turning and e.type is not ConfigType.END:
            # a passage (a tee or cross along its run, a reducer) needs no precise switch: its law
            # (equal wheel speeds) begins once the belief's mean reaches the window, however wide
            # the belief (a wide one must not hold the supervisor at it while the fittings after
            # it go by)
            lo, hi = self._windows[self.k]
            if mean >= lo or (std <= SWITCH_MAX_STD_M and self._prob_in_window(lo, hi) >= self._switch_p):
                self._begin_phase2(e, lo, mean, False, "", tick)
            return
        if e.type is ConfigType.END:
            # the approach begins once the mean reaches it, however wide the belief: on a long
            # open-ended run nothing narrows it, and driving on is never the safer choice
            stop_at = self._stop_at(std)
            if mean >= stop_at - STOP_APPROACH_M:
                self.target = Target(PHASE_STOP, Stop(stop_at, mean, self.cruise).as_array(), self.k)
                self._decide(tick, "stop", f"stop: {self.aimed_standoff_m:.3f} m before the end", e.index)
            return
        if std > SWITCH_MAX_STD_M:
            return  # a diffuse belief (e.g. just after a recovery injection) decides nothing
        lo, hi = self._windows[self.k]
        if turning and self._echo_missing(e, lo, mean, std, reading.ranges_m, tick):
            return
        if mean + 6.0 * std + 0.05 < lo:
            return  # the window is out of the belief's reach: nothing to decide yet
        if mean > hi or self._prob_in_window(lo, hi) >= self._switch_p:
            self._begin_phase2(e, lo, mean, turning, "", tick)

    def _stop_at(self, std: float) -> float:
        """Where the robot stops on the map: ``controller.standoff_m`` before the end; before an end
        the rangers cannot see (IMU and odometry only, or out of the beam) also at least
        :data:`BLIND_END_Z` belief sigmas before it, so that a front it cannot see coming is met
        with probability about 2 % rather than decided by the map's last length error."""
        if not self._blind_end:
            return self.stop_s_map
        front_limit = self.ct[-1].s_m - self.config.robot.front_offset_m
        target = min(self.stop_s_map, front_limit - BLIND_END_Z * std)
        self.aimed_standoff_m = front_limit - target
        return target

    def _begin_phase2(self, e, lo: float, mean: float, turning: bool, why: str, tick: int) -> None:
        if turning:
            cmd = Phase2.from_ct(e, self.bend_speed, vva=self.config.controller.vva).as_array()
        else:
            # a passage (tee or cross along its run, reducer): equal wheel speeds, no stabilizer,
            # so that a wheel over a branch opening does not make the stabilizer brake the others
            cmd = Phase2.from_ct(e, self.cruise).as_array()
            self._straight_until = e.s_m + e.length_m
        self.target = Target(PHASE_CONFIG, cmd, self.k)
        self._last_switch_tick = tick
        self._phase2_from = (self._odo_m, self._rot[0], self._rot[1], self.estimate[1])
        self._decide(tick, "phase2", f"phase 2 at {e.label} ({e.type.value}, {e.action.value}){why}",
                     e.index, estimate_m=mean, window_m=lo, turning=turning)

    def _felt_rotation(self, axis_lu) -> float:
        """The gyro's rotation about a turn's axis over the last TURN_CUE_WINDOW_M of odometry [rad]."""
        if not self._history:
            return 0.0
        odo, r_phi, r_psi = self._history[-1]
        base = self._history[0]
        for h in reversed(self._history):
            base = h
            if odo - h[0] >= TURN_CUE_WINDOW_M:
                break
        b_phi, b_psi = axis_lu
        return (r_phi - base[1]) * b_phi + (r_psi - base[2]) * b_psi

    def _supervise_unseen(self, e, lo: float, mean: float, std: float, reading) -> None:
        """A turn the ranger cannot see (a shallow elbow gives no echo, DESIGN section 6).

        Its position is known only by odometry since the last fitting seen (map length errors of a
        few per cent: decimetres), too coarsely to start VVA on the estimate. The robot feels the
        pipe turning instead: as the pipe's axis curves away the walls turn the body with it, and
        the gyro measures a rotation about the mapped turn's axis. Phase 2 begins on that cue once
        the belief says the elbow may be near; the cue also fixes the position (the robot is as far
        into the elbow as it has turned). A belief well past the elbow with nothing felt is a map
        that disagrees with the pipe: the robot stops and says so, it never guesses a turn.
        """
        if e.type in (ConfigType.TEE, ConfigType.CROSS):
            self._supervise_unseen_branch(e, lo, mean, std, reading)
            return
        reach = TURN_CUE_SEARCH_M + 3.0 * std
        if mean + reach < lo:
            return
        settled = (reading.tick - self._last_switch_tick) * self.dt_s >= TURN_CUE_QUIET_S
        felt = self._felt_rotation(e.axis_lu) if settled else 0.0
        if felt > TURN_CUE_RAD:
            # the pipe has turned as much as the body has, plus the body's lag behind it on its
            # springs (robot.constants.attitude_lag_s) at the speed it goes
            lag_m = attitude_lag_s(self.config.robot, e.diameter_m) * abs(reading.odometry_m) / (
                self.period_s if self.period_s > 0 else 1.0)
            s_fix = e.s_m + min(felt, math.radians(e.angle_deg)) * e.radius_m + lag_m
            if self.use_filter:
                self.pf.init_known(s_fix, TURN_CUE_FIX_STD_M)
                self.estimate = self.pf.estimate()
            else:
                self.dead_reckoning_s = s_fix
                self.estimate = (s_fix, 0.0)
            self._begin_phase2(e, lo, self.estimate[0], True, " on the felt turn", reading.tick)
        elif mean - reach > lo:
            self._mismatch(reading.tick, e, f"the belief is {mean - lo:.2f} m past the entry of "
                           f"{e.label} ({e.type.value}, {e.action.value}, {e.angle_deg:g} deg) and "
                           "the gyro has felt no turn")

    def _supervise_unseen_branch(self, e, lo: float, mean: float, std: float, reading) -> None:
        """A turn into a tee's or cross's branch that the rangers do not show (or are not used).

        The pipe does not turn the body before the robot steers into the branch, so no rotation is
        felt before the turn. On a belief within :data:`UNSEEN_TEE_MAX_STD_M` the turn begins as at
        a visible fitting. A wider one (odometry since the last fix, map lengths off by a few per
        cent) would begin it decimetres away and jam; the robot feels for the opening instead: the
        wheel that reaches the branch's bore first comes off the wall, spins apart from the other
        two and the body yaws (:func:`_opening_felt`), which places the robot at the bore's edge
        (:func:`pipebot.core.robot.wheels.opening_edge_m`: its own wheel geometry) and begins the
        turn there. It does so only where that cue cannot be another fitting's: with the fitting
        before it within the search's reach plus the robot's own lag behind its belief
        (:data:`OPENING_AMBIGUITY_Z`: its opening, or its turn, could be what is felt), or with the
        belief past the fitting and nothing felt, the robot stops before guessing (``uncertain`` /
        ``map_mismatch``: safe stops). The fitting after it does not count: it lies beyond the
        turn, on the branch, which the robot reaches only by turning here.
        """
        hi = self._windows[self.k][1]
        tick = reading.tick
        if mean + 3.0 * std + 0.05 < lo:
            return
        if std <= UNSEEN_TEE_MAX_STD_M:
            if mean > hi or self._prob_in_window(lo, hi) >= self._switch_p:
                self._begin_phase2(e, lo, mean, True, "", tick)
            return
        reach = TURN_CUE_SEARCH_M + 3.0 * std
        gap, other = self._other_before[self.k]
        if gap <= TURN_CUE_SEARCH_M + OPENING_AMBIGUITY_Z * std:
            self._safe_stop(tick, e, "uncertain", f"{e.label} ({e.type.value}, {e.action.value}) cannot be "
                            f"seen before the turn, the position is known only to +-{std:.2f} m (1 sigma; "
                            f"a turn needs {UNSEEN_TEE_MAX_STD_M:.2f} m), and {other.label} "
                            f"({other.type.value}) lies within that reach before it: a wheel felt coming "
                            "off the wall could be either")
            return
        settled = (tick - self._last_switch_tick) * self.dt_s >= TURN_CUE_QUIET_S
        if settled and mean + reach >= e.s_m and self._opening_felt(reading.wheel_counts):
            travel = abs(reading.odometry_m)
            s_fix = e.s_m + opening_edge_m(e.length_m, e.diameter_m, e.axis_lu) + travel
            fix_std = max(travel, OPENING_FIX_MIN_STD_M)
            if self.use_filter:
                self.pf.init_known(s_fix, fix_std)
                self.estimate = self.pf.estimate()
            else:
                self.dead_reckoning_s = s_fix
                self.estimate = (s_fix, 0.0)
            self._begin_phase2(e, lo, self.estimate[0], True, " on the felt opening", tick)
        elif mean - reach > e.s_m + e.length_m:
            self._mismatch(tick, e, f"the belief is {mean - e.s_m:.2f} m past {e.label} ({e.type.value}, "
                           f"{e.action.value}) and no wheel has come off the wall at its branch")

    @staticmethod
    def _opening_felt(counts) -> bool:
        """One wheel's encoder apart from the others over a reading: a wheel off the wall (a branch's
        bore) spins free while the stabilizer holds the body, whose yaw the other wheels correct.

        Straight pipe, joints and traction changes keep the spread within two counts (p99, the
        district mission in water); a wheel over an opening puts it at tens of counts within a
        reading of the bore's edge (``tests/core/loop/test_outcomes.py``)."""
        c1, c2, c3 = counts
        lo_c, mid, hi_c = sorted((c1, c2, c3))
        return hi_c - lo_c > OPENING_CUE_COUNTS + OPENING_CUE_FRAC * abs(mid)

    def _echo_missing(self, e, lo: float, mean: float, std: float, z, tick: int) -> bool:
        """A turn the map shows the rangers, whose echo does not come: the map is wrong there.

        On the way to the fitting, every reading for which the map predicts an echo at the belief's
        mean is counted, and so are those without one (a dropout, or no wall where the map has
        one). Dropouts are a tenth of the readings or so; when, by the fitting's entry, at least
        :data:`ECHO_CHECK_MISSING_FRAC` of :data:`ECHO_CHECK_READINGS` or more are missing, the
        fitting is not where the map has it (or not at all): the robot stops rather than steer
        into a wall. True when it stopped.
        """
        if std <= ECHO_CHECK_MAX_STD_M and e.s_m - ECHO_CHECK_RANGE_M <= mean <= lo:
            table = self._map_table
            for k in range(table.n_sensors):
                top = table.max_range_m[k] - 1e-6
                if float(table.expected(mean, k)) < top:
                    self._echo_counts[0] += 1
                    self._echo_counts[1] += int(z[k] >= top)
        n, missed = self._echo_counts
        if mean >= lo - 0.05 and n >= ECHO_CHECK_READINGS and missed >= ECHO_CHECK_MISSING_FRAC * n:
            self._mismatch(tick, e, f"the rangers got no echo in {missed} of the {n} readings for which "
                           f"the map shows the walls of {e.label} ({e.type.value}, {e.angle_deg:g} deg)")
            return True
        return False

    def _check_turn_felt(self, tick: int) -> None:
        """The error check of a turn that does not come: the mapped turn not felt.

        Phase 2 ends when the IMU has measured the fitting's rotation (the controller's error
        check). If the robot has rolled the fitting's length, plus the switch's uncertainty and a
        metre, and the rotation about the turn's axis is still short of the mapped angle by more
        than ``controller.error_check_tolerance_deg``, the pipe has not turned as the map says
        (a fitting on the map but not in the pipe, a wrong angle): the robot stops and says so
        rather than steer on through a straight pipe.
        """
        e = self.ct[self.k]
        odo0, r_phi0, r_psi0, std0 = self._phase2_from
        if self._odo_m - odo0 < e.length_m + 1.0 + 3.0 * std0:
            return
        b_phi, b_psi = e.axis_lu
        felt = (self._rot[0] - r_phi0) * b_phi + (self._rot[1] - r_psi0) * b_psi
        short = e.angle_deg - math.degrees(felt)
        if short > self.config.controller.error_check_tolerance_deg:
            self._mismatch(tick, e, f"the IMU has measured {math.degrees(felt):.1f} of its "
                           f"{e.angle_deg:g} deg over {self._odo_m - odo0:.2f} m of phase 2, "
                           f"{e.length_m:.2f} m of turn mapped")

    def _mismatch(self, tick: int, e, why: str) -> None:
        """The readings contradict the map: stop where the robot is and say where and why."""
        self._safe_stop(tick, e, "mismatch", f"map mismatch at {e.label}: {why}; stopping")

    def _safe_stop(self, tick: int, e, kind: str, message: str) -> None:
        """Stop where the robot is (``kind``: mismatch, uncertain) and say where and why."""
        self.target = Target(PHASE_STOP, Stop(None, self.estimate[0], self.cruise).as_array(), self.k)
        self._stopping_on_mismatch = True
        self._decide(tick, kind, message if kind == "mismatch" else f"stopping: {message}", e.index,
                     estimate_m=self.estimate[0])
