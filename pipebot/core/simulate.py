"""The closed-loop mission: plant, two-phase controller, sensors, particle filter, supervisor.

Multi-rate loop (DESIGN section 8, paper Sec. V and Fig. 8):

- the plant and the wheel PID run in the compiled kernel at ``controller.pid_rate_hz`` (the LQR at
  its own rate inside it), driven in chunks by :class:`~pipebot.core.drive.MotionStepper`;
- at every ultrasonic reading (``sensors.ultrasonic[*].rate_hz``, <= 16 Hz) the encoders are read,
  the particle filter predicts from the odometry and weights by the readings, the supervisor decides
  the next command, and one row of the time series is recorded;
- the supervisor: phase 1 (stabilizer-velocity tracking) on straight pipe; phase 2 (VVA + error
  check) from the moment the filter puts the robot inside the approach window of CT_k with
  probability ``filter.switch_probability``, with the action CT_k asks for; back to phase 1 when
  the error check completes, k + 1; at the END entry, stop with the robot's front
  ``controller.standoff_m`` before the end (the paper's experiment: ~14 in), steered by the
  filter's estimate.

The robot's knowledge is the MAP (``plan.route``); the plant and the sensors see the TRUTH world
(``pipebot.core.world``: map lengths perturbed by the scenario). Failures are outcomes: a jam, a wrong
turn, getting lost, an empty battery, the front hitting the end, a time limit or a non-finite state
end the run with ``success: false`` and a ``failure`` reason.

Random streams (``numpy.random.Generator.spawn`` of the seed's generator, in this order): world
(length errors), plant (gyro noise), rangers, filter, faults (slip bursts). Adding a sensor does not
change the process noise.
"""

from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass

import numpy as np

from pipebot import __version__
from pipebot.core import metrics
from pipebot.core.control import Phase1, Phase2, Stop
from pipebot.core.drive import (
    Event,
    MotionStepper,
    initial_motion_state,
    interp_at,
    interval,
    make_motion_model,
    ranger_reading,
)
from pipebot.core.drive import settling_time_s as drive_settling_time_s
from pipebot.core.dynamics import X
from pipebot.core.pf import ParticleFilter, approach_window
from pipebot.core.route import ConfigType
from pipebot.core.sensors import EncoderModel, RangerModel, rate_period_ticks
from pipebot.core.simresult import PHASE_CONFIG, PHASE_STOP, PHASE_TRACK, SimEvent, SimulationResult
from pipebot.core.truth_table import truth_range_table
from pipebot.core.ultrasonic import Beam, beam_reach, cast_range, mission_range_table, pipe_geometry
from pipebot.core.world import truth_route

COLUMNS = (
    "t_s", "s_true_m", "s_true_map_m", "s_est_m", "s_std_m", "x_m", "y_m", "z_m", "v_m_per_s",
    "v_target_m_per_s", "phi_rad", "psi_rad", "heading_error_rad", "wheel_speed_1_rad_per_s",
    "wheel_speed_2_rad_per_s", "wheel_speed_3_rad_per_s", "range_m", "range_expected_m", "phase",
    "ct_index", "energy_wh",
)

WRONG_TURN_TOLERANCE_M = 0.25  # a turn begun farther than this from the fitting is a wrong turn
LOST_ERROR_M = 3.0  # estimate this far from the truth (and 4 sigma) ...
LOST_TIME_S = 30.0  # ... for this long: the robot is lost
STOP_APPROACH_M = 1.0
SWITCH_MAX_STD_M = 1.5  # the supervisor acts only on a belief at least this concentrated
TURN_CUE_RAD = math.radians(1.0)  # attitude off the pipe axis by this much: the pipe is turning
TURN_CUE_QUIET_S = 2.0  # ... counted only this long after a phase change (initial deviations, turns)
TURN_CUE_SEARCH_M = 1.5  # look for an unseen turn this far around its mapped entry (+ 3 sigma)
TURN_CUE_FIX_STD_M = 0.03  # position spread after a felt turn  # hand over to the stop controller this far before the stop point
SETTLED_SPEED_M_PER_S = 0.005  # stopped: slower than this ...
SETTLED_TIME_S = 1.0  # ... for this long
SLIP_BURST_DURATION_S = 1.0
SLIP_BURST_ODOMETRY_GAIN = 1.3  # wheels spin: the encoders read 30 % more than the robot moves
SNAPSHOT_PERIOD_S = 1.0
SNAPSHOT_PARTICLES = 200
RECORD_EVERY_READINGS = 4  # one time-series row every 4th ranger reading (~4 Hz)

# plant-state indices as plain ints for the per-reading code (an IntEnum look-up costs more)
_S, _V, _ENERGY = int(X.S), int(X.V), int(X.ENERGY_J)
_ANGLE1, _ANGLE2, _ANGLE3 = int(X.ANGLE1), int(X.ANGLE2), int(X.ANGLE3)


RANGER_DRAW_BLOCK = 256  # readings whose ranger noise is drawn at once (a Generator call costs ~1 us)
NOISE_BLOCK_READINGS = 64  # reading periods of gyro noise drawn at once
BATCH_READINGS = 32  # reading periods run in one compiled call on straight pipe (_batch_step)


@dataclass(frozen=True)
class _Target:
    """The supervisor's current command and what it is for."""

    phase: int
    command: np.ndarray
    ct_index: int


class Simulation:
    """One closed-loop run of a planned mission; step it with :meth:`run`, read :meth:`result`.

    Parameters
    ----------
    plan : pipebot.core.planning.Plan
        The mission, planned (its route is the robot's map).
    seed : int
        Seed of every random stream (the run is reproducible from it and the mission).
    n_particles : int, optional
        Overrides ``filter.n_particles``.
    mission_text : str
        The mission file's text; its SHA-256 goes into the summary.
    use_filter : bool
        False replaces the particle filter by dead reckoning from the encoders (for comparison).
    record_filter_inputs : bool
        Keep every odometry increment and reading fed to the filter and the approach windows the
        supervisor asked it about (``filter_inputs``), to replay the filter alone (the simulate
        benchmark).
    map_table : RangeTable, optional
        The map's expected readings (``mission_range_table(plan.route, sensors)``), if already
        computed (it depends only on the plan: a campaign computes it once).
    """

    def __init__(self, plan, *, seed: int, n_particles: int | None = None, mission_text: str = "",
                 use_filter: bool = True, map_table=None, record_filter_inputs: bool = False):
        m = plan.mission
        self.plan, self.mission, self.seed = plan, m, int(seed)
        self.mission_text = mission_text
        rng_world, self.rng_plant, self.rng_ranger, rng_filter, self.rng_faults = \
            np.random.default_rng(self.seed).spawn(5)
        map_route = plan.route
        seg0 = map_route.segments[0]
        self.world = truth_route(plan.pieces, rng=rng_world,
                                 length_error_frac=m.scenario.map_length_error_frac,
                                 start_m=tuple(seg0.start_m), start_tangent=tuple(seg0.tangent))
        truth = self.world.route
        self.map_route, self.truth_route = map_route, truth
        ctl = m.controller
        self.model = make_motion_model(m.robot, ctl, truth, gyro=m.sensors.gyro, medium=m.sensors.medium)
        self.dt_s = self.model.dt_s
        start_truth = float(m.scenario.start_s_m)
        if not 0.0 <= start_truth < truth.length_m:
            raise ValueError(f"scenario.start_s_m must lie on the route, got {start_truth}")
        state = initial_motion_state(self.model, s_m=start_truth,
                                     phi_rad=math.radians(m.scenario.initial_phi_deg),
                                     psi_rad=math.radians(m.scenario.initial_psi_deg))
        # Rangers: readings from the truth geometry; the filter's table from the map.
        self.rangers = [RangerModel.from_config(u, m.sensors, dropout_prob=m.scenario.dropout_prob,
                                                spurious_prob=m.scenario.spurious_prob)
                        for u in m.sensors.ultrasonic]
        # Both tables in reported metres; the truth one is turned back into geometric distances.
        self.map_table = map_table if map_table is not None else mission_range_table(map_route, m.sensors)
        self._per_metre = np.array([r.reading_per_metre for r in self.rangers])
        self.truth_table, self.n_cast = self._truth_table(m.sensors)
        self.period_ticks = max(rate_period_ticks(r.rate_hz, self.dt_s) for r in self.rangers)
        # the gyro noise of 64 readings is drawn at once (the same numbers, fewer rng calls)
        self.stepper = MotionStepper(self.model, state, max_ticks=self.period_ticks, record_every=0,
                                     noise_block=NOISE_BLOCK_READINGS)
        # compile (or load from numba's cache) the kernel now, so that run()'s wall time and the
        # real-time factor measure the simulation, not the compiler; zero ticks change nothing
        self.stepper.step(Phase1(ctl.speed_m_per_s).as_array(), 0, self.rng_plant, True)
        self.encoder = EncoderModel(m.sensors.encoders.counts_per_rev, m.robot.wheel_radius_m)
        self.use_filter = use_filter
        self.pf = ParticleFilter(map_route, self.map_table, m.filter, n_particles, rng=rng_filter,
                                 range_noise_std_m=[r.noise_std_m for r in self.rangers],
                                 min_range_m=[r.min_range_m for r in self.rangers],
                                 start_s_m=float(self.world.truth_to_map_s(start_truth)))
        self.n_particles = self.pf.n
        self.dead_reckoning_s = float(self.world.truth_to_map_s(start_truth))
        self._counts_per_rad = m.sensors.encoders.counts_per_rev / (2.0 * math.pi)
        self._metres_per_count = self.encoder.metres_per_count
        self._counts = self._read_counts()
        self._est = (float(self.world.truth_to_map_s(start_truth)), float(m.filter.init_std_m))
        self._z = np.zeros(len(self.rangers))
        self._draws: list = []  # per reading, per ranger: (normal, u, spurious01, dropout01)
        self._draws_arr = np.zeros((0, len(self.rangers), 4))
        self._draw_at = 0
        # the batched path (_batch_step): its inputs and per-reading outputs
        self._batch = BATCH_READINGS if self.period_ticks * BATCH_READINGS <= self.stepper.max_ticks * \
            NOISE_BLOCK_READINGS else 0
        nb = max(self._batch, 1)
        self._b_counts = np.zeros(3, dtype=np.int64)
        self._b_out = (np.zeros(nb), np.zeros((nb, len(self.rangers))), np.zeros(nb),
                       np.zeros((nb, self.stepper.x.size)), np.zeros((nb, self.stepper.cs.size)),
                       np.zeros((nb, self.stepper.volts.size)))
        self._b_grid = np.ascontiguousarray(self.truth_table.s_m, dtype=float)
        self._b_rows = np.ascontiguousarray(self.truth_table.range_m[:len(self.rangers)], dtype=float)
        ranger_params = [(r.reading_per_metre, r.min_range_m, r.max_range_m, r.noise_std_m,
                          r.resolution_m, r.spurious_prob, r.dropout_prob) for r in self.rangers]
        self._b_rpar = np.array(ranger_params, dtype=float).reshape(len(self.rangers), 7)
        if self._batch:  # compile (or load) the batched kernel before the clock too: zero readings
            self.stepper.run_readings(Phase1(ctl.speed_m_per_s).as_array(), self.period_ticks, 0,
                                      self.rng_plant, (self._b_counts, 1.0, 1.0, self._b_grid,
                                                       self._b_rows, self._b_rpar,
                                                       self._draws_arr[:0]), self._b_out)
        # scalar look-ups of the loop on Python floats (numpy.interp's numbers, without its overhead)
        # the same compiled look-ups and ranger model as the batched path (drive.interval,
        # interp_at, ranger_reading), called one reading at a time; _j_*: the last intervals found
        self._ranger_rows = list(zip(self._b_rows, self._b_rpar, strict=True))
        self._truth_breaks = np.ascontiguousarray(self.world.truth_breaks_m, dtype=float)
        self._map_breaks = np.ascontiguousarray(self.world.map_breaks_m, dtype=float)
        self._j_range = -1
        self._j_map = -1
        self._n_readings = 0
        # per reading: (odometry increment, readings, approach windows queried)
        self.filter_inputs: list[tuple[float, np.ndarray, list]] | None = \
            [] if record_filter_inputs else None
        self._slip_rate = m.scenario.slip_burst_rate_per_m
        self._kidnap_cfg = m.scenario.kidnap
        # Supervisor.
        self.ct = map_route.ct
        self.k = 0
        self.cruise = ctl.speed_m_per_s
        self.bend_speed = ctl.bend_speed_m_per_s or ctl.speed_m_per_s
        self.stop_s_map = self.ct[-1].s_m - ctl.standoff_m - m.robot.front_offset_m
        self._track_cmd = Phase1(self.cruise).as_array()
        self.target = _Target(PHASE_TRACK, self._track_cmd, 0)
        self._windows = [approach_window(map_route, i, m.filter) for i in range(len(self.ct) - 1)]
        self._switch_p = m.filter.switch_probability
        self._straight_until: float | None = None
        self._last_switch_tick = 0
        self._visible = [self._config_visible(i) for i in range(len(self.ct) - 1)]
        self._turning = [e.action.value.startswith("turn") for e in self.ct]
        self.switch_errors: list[float | None] = [None] * (len(self.ct) - 1)
        self.passed = 0
        self.wrong_turns = 0
        self.failure: str | None = None
        self.failure_detail = ""
        self.events: list[SimEvent] = []
        self.reached_goal = False
        self._stopped_since_tick: int | None = None
        self._lost_since_tick: int | None = None
        self._slip_until_tick = -1
        self._kidnapped = False
        self.tick = 0
        self.done = False
        limit = m.scenario.duration_limit_s
        if limit is None:
            limit = 3.0 * plan.estimated_duration_s + 60.0
        self.time_limit_s = float(limit)
        self.battery_wh = m.scenario.battery_capacity_wh or m.robot.battery_capacity_wh
        self._battery_j = self.battery_wh * 3600.0
        # recorded rows: the plant state (as a list) and what the loop knew; the columns derived
        # from them (map arc length, position, heading error) are computed at once in result()
        self._rows_x: list[list[float]] = []
        self._rows_loop: list[tuple] = []
        self._n = 0
        self._snap_every = max(1, round(SNAPSHOT_PERIOD_S / (RECORD_EVERY_READINGS * self.period_ticks * self.dt_s)))
        self._snap_t: list[float] = []
        self._snap_s: list[np.ndarray] = []
        self._last_range = self.rangers[0].max_range_m
        self._record(self.truth_table.expected(start_truth, 0))
        self.wall_time_s = 0.0
        self._t_end = math.inf

    def _config_visible(self, index: int) -> bool:
        """Whether the rangers get an echo of CT entry ``index`` in the metre and a half before it."""
        e = self.ct[index]
        s = np.linspace(max(0.0, e.s_m - 1.5), e.s_m, 31)
        tab = self.map_table
        return any(bool(np.any(tab.expected(s, k) < tab.max_range_m[k] - 1e-6)) for k in range(tab.n_sensors))

    def _truth_table(self, sensors):
        """The truth world's readings: the map's table shifted fitting by fitting (truth_table)."""
        beams = [Beam.from_config(u, range_scale=1.0 / r.reading_per_metre)
                 for u, r in zip(sensors.ultrasonic, self.rangers, strict=True)]
        reaches = [beam_reach(b) for b in beams]
        ahead, behind = max(r[0] for r in reaches), max(r[1] for r in reaches)
        if self.truth_route is self.map_route or self.world.length_factors == tuple(1.0 for _ in self.world.length_factors):
            return self.map_table, 0
        geometry = None

        def cast(s_m):
            nonlocal geometry
            if geometry is None:
                geometry = pipe_geometry(self.truth_route, open_length_m=max(ahead, behind) + 2.0)
            return np.array([cast_range(self.truth_route, b, s_m, geometry=geometry) * k
                             for b, k in zip(beams, self._per_metre, strict=True)])

        return truth_range_table(self.map_table, self.map_route, self.truth_route, ahead, behind, cast)

    # ------------------------------------------------------------------ public

    @property
    def t_s(self) -> float:
        return self.tick * self.dt_s

    @property
    def s_m(self) -> float:
        return float(self.stepper.x[X.S])

    @property
    def ct_index(self) -> int:
        return self.k

    @property
    def n_ct(self) -> int:
        return len(self.ct)

    @property
    def progress(self) -> float:
        if self.done:
            return 1.0
        return min(1.0, max(self.s_m / self.truth_route.length_m, self.t_s / self.time_limit_s))

    def run(self, sim_seconds: float | None = None) -> None:
        """Advance by ``sim_seconds`` of simulated time (None: to the end of the mission)."""
        t_end = math.inf if sim_seconds is None else self.t_s + sim_seconds
        t0 = time.perf_counter()
        dt = self.dt_s
        self._t_end = t_end
        try:
            while not self.done and self.tick * dt < t_end:
                self._reading_step()
        finally:
            self.wall_time_s += time.perf_counter() - t0

    # ------------------------------------------------------------------ one reading period

    def _read_counts(self, xl: list[float] | None = None) -> list[int]:
        """Cumulative encoder counts of the three wheels (``xl``: the plant state as a list)."""
        if xl is None:
            xl = self.stepper.x.tolist()
        k = self._counts_per_rad
        return [math.floor(xl[_ANGLE1] * k), math.floor(xl[_ANGLE2] * k), math.floor(xl[_ANGLE3] * k)]

    def _reading_step(self) -> None:
        if (self._batch and self.target.phase == PHASE_TRACK
                and (self._kidnap_cfg is None or self._kidnapped)):
            self._batch_step()
        else:
            self._finish_reading(self.period_ticks)

    def _finish_reading(self, left: int) -> None:
        """Run the reading period's remaining ``left`` ticks, then sense and decide."""
        step = self.stepper.step
        rng = self.rng_plant
        while left > 0 and not self.done:
            ticks, event, _ = step(self.target.command, left, rng, True)
            self.tick += ticks
            left -= ticks
            if event:  # not Event.NONE
                self._on_event(Event(event))
            elif ticks == 0:  # pragma: no cover - the kernel always advances
                break
        if self.done:
            self._record(self._expected_now())
            return
        self._sense_and_decide()

    def _batch_step(self) -> None:
        """Up to BATCH_READINGS reading periods in one compiled call, then their readings through
        the filter and the supervisor one by one: the same run as period by period.

        The plant runs ahead under the current command (phase 1); if the supervisor changes it, or
        the run ends, after reading ``r`` of the batch, the plant is set back to its state after
        ``r`` (kept per reading) and the gyro noise of the rest is handed out again, so nothing
        that happened in the discarded tail counts. The encoders and rangers are read in the
        compiled code (:func:`pipebot.core.drive.ranger_reading`, as the per-reading path does with
        the same draws); slip bursts, the filter, the supervisor and the outcome checks run here,
        in order, on each reading's state.
        """
        if self._draw_at >= len(self._draws):
            self._draw_ranger_noise()
        st = self.stepper
        period = self.period_ticks
        n = min(self._batch, len(self._draws) - self._draw_at)
        if self._t_end != math.inf:  # run(sim_seconds) stops where the per-reading loop would
            n = max(1, min(n, math.ceil((self._t_end - self.tick * self.dt_s) / (period * self.dt_s)
                                        - 1e-9)))
        target = self.target
        b_counts = self._b_counts
        b_counts[0], b_counts[1], b_counts[2] = self._counts
        sensing = (b_counts, self._counts_per_rad, self._metres_per_count, self._b_grid,
                   self._b_rows, self._b_rpar, self._draws_arr[self._draw_at:self._draw_at + n])
        delta, z, exp0, xs, css, volts = self._b_out
        done_r, part, event = st.run_readings(target.command, period, n, self.rng_plant, sensing,
                                              self._b_out)
        x_end, cs_end, v_end = st.x.copy(), st.cs.copy(), st.volts.copy()
        x, zbuf = st.x, self._z
        kc = self._counts_per_rad
        for r in range(done_r):
            x[:] = xs[r]  # the state after reading r, as the per-reading path holds it
            xl = xs[r].tolist()
            self.tick += period
            self._counts = [math.floor(xl[_ANGLE1] * kc), math.floor(xl[_ANGLE2] * kc),
                            math.floor(xl[_ANGLE3] * kc)]
            self._draw_at += 1
            zbuf[:] = z[r]
            self._decide(float(delta[r]), xl, float(exp0[r]))
            if self.done or self.target is not target:
                st.cs[:] = css[r]
                st.volts[:] = volts[r]
                st.rewind_noise((r + 1) * period)
                return
        x[:] = x_end
        st.cs[:] = cs_end
        st.volts[:] = v_end
        if done_r < n:  # an event (or a short period) inside reading done_r, after `part` ticks
            st.rewind_noise(done_r * period + part)
            self.tick += part
            if event:
                self._on_event(Event(event))
            self._finish_reading(period - part)

    def _on_event(self, event: Event) -> None:
        if event == Event.DONE and self.target.phase == PHASE_CONFIG:
            e = self.ct[self.k]
            self._event("configuration_passed", f"CT{e.index} {e.type.value} {e.action.value} passed", e.index)
            self.passed += 1
            self.k += 1
            self.target = _Target(PHASE_TRACK, self._track_cmd, self.k)
            self._event("phase", "phase 1 (stabilizer-velocity tracking)", self.k)
        elif event == Event.JAM:
            self._fail("wrong_turn" if self.wrong_turns else "jam", "the robot jammed against the pipe wall")
        elif event == Event.END_HIT:
            self._fail("hit_end", "the robot's front reached the end of the pipe")
        elif event == Event.NONFINITE:
            self._fail("diverged", "the simulated state became non-finite")

    def _expected_now(self) -> float:
        return float(self.truth_table.expected(self.s_m, 0))

    def _sense_and_decide(self) -> None:
        x = self.stepper.x
        xl = x.tolist()  # the state as Python floats for the rest of the reading
        # Encoders -> odometry: the mean of the three wheels' counts (slip shows as odometry error;
        # a slip burst makes the wheels spin, so the counts exceed the motion).
        k = self._counts_per_rad
        counts = [math.floor(xl[_ANGLE1] * k), math.floor(xl[_ANGLE2] * k), math.floor(xl[_ANGLE3] * k)]
        c0 = self._counts
        delta = ((counts[0] - c0[0]) + (counts[1] - c0[1]) + (counts[2] - c0[2])) * self._metres_per_count / 3.0
        self._counts = counts
        # Kidnap: the robot is moved without telling it.
        kid = self._kidnap_cfg
        if kid is not None and not self._kidnapped and self.tick * self.dt_s >= kid.at_time_s:
            self._kidnap(kid.to_s_m)
            xl = x.tolist()
        # Rangers read the truth geometry.
        s_true = xl[_S]
        grid = self._b_grid
        j = self._j_range = interval(grid, s_true, self._j_range)
        z = self._z
        if self._draw_at >= len(self._draws):
            self._draw_ranger_noise()
        draws = self._draws[self._draw_at]
        self._draw_at += 1
        expected0 = 0.0
        for i, (row, par) in enumerate(self._ranger_rows):
            e = interp_at(grid, row, j, s_true)
            if i == 0:
                expected0 = e
            normal, u, spur01, drop01 = draws[i]
            z[i] = ranger_reading(par, e, normal, u, spur01, drop01)
        self._decide(delta, xl, expected0)

    def _decide(self, delta: float, xl: list[float], expected0: float) -> None:
        """One reading's odometry ``delta`` and ranges (``self._z``) through slip bursts, the
        filter and the supervisor; record and check the outcomes (``xl``: the plant state)."""
        rate = self._slip_rate
        if rate > 0 and self.tick > self._slip_until_tick:
            if self.rng_faults.random() < rate * abs(delta):
                self._slip_until_tick = self.tick + round(SLIP_BURST_DURATION_S / self.dt_s)
                self._event("slip_burst", "wheel-slip burst: odometry reads long")
        if self.tick <= self._slip_until_tick:
            delta *= SLIP_BURST_ODOMETRY_GAIN
        z = self._z
        self._last_range = z[0]
        # Filter (or dead reckoning).
        self.dead_reckoning_s += delta
        if self.filter_inputs is not None:
            self.filter_inputs.append((delta, z.copy(), []))
        if self.use_filter:
            self.pf.predict(delta)
            self.pf.update(z)
            self._est = self.pf.estimate()
        else:
            self._est = (self.dead_reckoning_s, 0.0)
        self._supervise()
        self._n_readings += 1
        if self._n_readings % RECORD_EVERY_READINGS == 0:
            self._record(expected0, xl)
        self._check_outcomes(xl)

    def _draw_ranger_noise(self) -> None:
        """The rangers' random draws for the next RANGER_DRAW_BLOCK readings (from rng_ranger)."""
        k = len(self.rangers)
        rng = self.rng_ranger
        d = np.empty((RANGER_DRAW_BLOCK, k, 4))
        d[:, :, 0] = rng.standard_normal((RANGER_DRAW_BLOCK, k))
        d[:, :, 1:] = rng.random((RANGER_DRAW_BLOCK, k, 3))
        self._draws_arr = d
        self._draws = d.tolist()
        self._draw_at = 0

    def _prob_in_window(self, lo: float, hi: float) -> float:
        if self.use_filter:
            if self.filter_inputs is not None:
                self.filter_inputs[-1][2].append((lo, hi))
            return self.pf.prob_in_window(lo, hi)
        return 1.0 if lo <= self.dead_reckoning_s <= hi else 0.0

    def _supervise(self) -> None:
        mean, std = self._est
        if self.target.phase != PHASE_TRACK:
            if self.target.phase == PHASE_STOP:
                self.target = _Target(PHASE_STOP, Stop(self.stop_s_map, mean, self.cruise).as_array(), self.k)
            elif self._straight_until is not None and mean >= self._straight_until:
                # a configuration passed straight (tee/cross run, reducer): phase 2 keeps the
                # stabilizer's law with equal wheel speeds and ends once the robot is through it
                self._straight_until = None
                self._on_event(Event.DONE)
            return
        e = self.ct[self.k]
        turning = self._turning[self.k]
        if turning and not self._visible[self.k]:
            self._supervise_unseen(e, self._windows[self.k][0], mean, std)
            return
        if std > SWITCH_MAX_STD_M:
            return  # a diffuse belief (e.g. just after a recovery injection) decides nothing
        if e.type is ConfigType.END:
            if mean >= self.stop_s_map - STOP_APPROACH_M:
                self.target = _Target(PHASE_STOP, Stop(self.stop_s_map, mean, self.cruise).as_array(), self.k)
                self._event("phase", f"stop: {self.mission.controller.standoff_m:.3f} m before the end", e.index)
            return
        lo, hi = self._windows[self.k]
        if mean + 6.0 * std + 0.05 < lo:
            return  # the window is out of the belief's reach: nothing to decide yet
        if mean > hi or self._prob_in_window(lo, hi) >= self._switch_p:
            self._begin_phase2(e, lo, mean, turning, "")

    def _begin_phase2(self, e, lo: float, mean: float, turning: bool, why: str) -> None:
        s_true_map = float(self.world.truth_to_map_s(self.s_m))
        self.switch_errors[self.k] = mean - s_true_map
        if turning and abs(s_true_map - lo) > WRONG_TURN_TOLERANCE_M:
            self.wrong_turns += 1
            self._event("wrong_turn", f"CT{e.index}: turn begun {s_true_map - lo:+.2f} m from the fitting",
                        e.index)
        if turning:
            cmd = Phase2.from_ct(e, self.bend_speed, vva=self.mission.controller.vva).as_array()
        else:
            cmd = self._track_cmd
            self._straight_until = e.s_m + e.length_m
        self.target = _Target(PHASE_CONFIG, cmd, self.k)
        self._last_switch_tick = self.tick
        self._event("phase", f"phase 2 at CT{e.index} ({e.type.value}, {e.action.value}){why}", e.index)

    def _supervise_unseen(self, e, lo: float, mean: float, std: float) -> None:
        """A turn the ranger cannot see (a shallow elbow gives no echo, DESIGN section 6).

        Its position is known only by odometry since the last fitting seen (map length errors of a
        few per cent: decimetres), too coarsely to start VVA on the estimate. The robot feels the
        pipe turning instead: its attitude relative to the pipe (the stabilizer's measured phi, psi)
        leaves the steady band as the axis curves away. Phase 2 begins on that cue once the belief
        says the elbow may be near; the cue also fixes the position (the robot is at the elbow's
        entry). Without the cue the estimate decides once it is well past the window.
        """
        reach = TURN_CUE_SEARCH_M + 3.0 * std
        if mean + reach < lo:
            return
        x = self.stepper.x
        settled = (self.tick - self._last_switch_tick) * self.dt_s >= TURN_CUE_QUIET_S
        felt = settled and math.hypot(x[X.PHI], x[X.PSI]) > TURN_CUE_RAD
        if felt:
            s_fix = e.s_m + float(math.hypot(x[X.PHI], x[X.PSI])) * e.radius_m
            if self.use_filter:
                self.pf.init_known(s_fix, TURN_CUE_FIX_STD_M)
                self._est = self.pf.estimate()
            else:
                self.dead_reckoning_s = s_fix
                self._est = (s_fix, 0.0)
            self._begin_phase2(e, lo, self._est[0], True, " on the felt turn")
        elif mean - reach > lo:
            self._begin_phase2(e, lo, mean, True, " on the estimate (no turn felt)")

    def _check_outcomes(self, xl: list[float] | None = None) -> None:
        """Time limit, battery, lost, goal reached; ``xl``: the plant state as a list, if at hand."""
        if xl is None:
            xl = self.stepper.x.tolist()
        if self.tick * self.dt_s >= self.time_limit_s:
            self._fail("time_limit", f"time limit of {self.time_limit_s:.0f} s reached")
            return
        if xl[_ENERGY] >= self._battery_j:
            self._fail("battery_empty", "the battery is empty")
            return
        mean, std = self._est
        s_true = xl[_S]
        self._j_map = interval(self._truth_breaks, s_true, self._j_map)
        err = abs(mean - interp_at(self._truth_breaks, self._map_breaks, self._j_map, s_true))
        if err > max(LOST_ERROR_M, 4.0 * std):  # the truth is outside the robot's belief
            if self._lost_since_tick is None:
                self._lost_since_tick = self.tick
            elif (self.tick - self._lost_since_tick) * self.dt_s >= LOST_TIME_S:
                self._fail("lost", f"the position estimate was off by more than {LOST_ERROR_M} m "
                                   f"for {LOST_TIME_S:.0f} s")
                return
        else:
            self._lost_since_tick = None
        if self.target.phase == PHASE_STOP:
            if abs(xl[_V]) < SETTLED_SPEED_M_PER_S:
                if self._stopped_since_tick is None:
                    self._stopped_since_tick = self.tick
                elif (self.tick - self._stopped_since_tick) * self.dt_s >= SETTLED_TIME_S:
                    self.reached_goal = True
                    self._event("goal", f"stopped {self.final_distance_to_end_m():.3f} m before the end",
                                self.ct[-1].index)
                    self._record(self._expected_now(), xl)
                    self.done = True
            else:
                self._stopped_since_tick = None

    def _kidnap(self, to_s_m: float) -> None:
        from pipebot.core.dynamics import X as _X

        truth = self.truth_route
        s = min(max(float(to_s_m), 0.0), truth.length_m - 1e-3)
        x = self.stepper.x
        x[_X.S] = s
        x[_X.SEGMENT] = int(truth.segment_index(s))
        self._kidnapped = True
        self._event("kidnap", f"robot moved to s = {s:.2f} m without telling it")

    def _fail(self, reason: str, detail: str) -> None:
        if self.failure is None:
            self.failure = reason
            self.failure_detail = detail
            self._event("failure", f"{reason}: {detail}", self.k)
        self.done = True

    def _event(self, kind: str, message: str, ct_index: int = -1) -> None:
        self.events.append(SimEvent(self.t_s, kind, message, ct_index))

    def final_distance_to_end_m(self) -> float:
        return self.truth_route.length_m - (self.s_m + self.mission.robot.front_offset_m)

    # ------------------------------------------------------------------ recording

    def _record(self, expected_range: float, xl: list[float] | None = None) -> None:
        """Keep one time-series row: the plant state and what the loop knows now.

        Only raw values are stored here; :meth:`_columns` derives the rest for all rows at once.
        ``xl``: the plant state as a list (``stepper.x.tolist()``), if at hand.
        """
        if xl is None:
            xl = self.stepper.x.tolist()
        if not math.isfinite(sum(xl[:_ENERGY + 1])) and not all(map(math.isfinite, xl[:_ENERGY + 1])):
            return  # a non-finite state is a failure (reported), never a recorded row
        target = self.target
        mean, std = self._est
        t = self.tick * self.dt_s
        self._rows_x.append(xl)
        self._rows_loop.append((t, mean, std,
                                float(target.command[1]) if target.phase != PHASE_STOP else 0.0,
                                self._last_range, expected_range, target.phase, self.k))
        if self._n % self._snap_every == 0 and self.use_filter:
            ms = np.sort(self.pf.map_s())
            step = max(1, ms.size // SNAPSHOT_PARTICLES)
            self._snap_t.append(t)
            self._snap_s.append(ms[::step][:SNAPSHOT_PARTICLES].copy())
        self._n += 1

    def _columns(self) -> dict[str, np.ndarray]:
        """The recorded rows as the :data:`COLUMNS` arrays (the derived ones computed vectorised)."""
        n = self._n
        xs = np.array(self._rows_x[:n], dtype=float).reshape(n, -1)
        loop = np.array(self._rows_loop[:n], dtype=float).reshape(n, 8)
        s = xs[:, X.S].copy()
        pos = self.truth_route.position(s).reshape(n, 3)
        phi, psi = xs[:, X.PHI].copy(), xs[:, X.PSI].copy()
        cols = {
            "t_s": loop[:, 0].copy(),
            "s_true_m": s,
            "s_true_map_m": np.asarray(self.world.truth_to_map_s(s), dtype=float).reshape(n),
            "s_est_m": loop[:, 1].copy(),
            "s_std_m": loop[:, 2].copy(),
            "x_m": pos[:, 0].copy(),
            "y_m": pos[:, 1].copy(),
            "z_m": pos[:, 2].copy(),
            "v_m_per_s": xs[:, X.V].copy(),
            "v_target_m_per_s": loop[:, 3].copy(),
            "phi_rad": phi,
            "psi_rad": psi,
            # math.hypot, as the loop's phase logic uses, not np.hypot (they may differ in the last bit)
            "heading_error_rad": np.array([math.hypot(a, b) for a, b in zip(phi.tolist(), psi.tolist(), strict=True)],
                                          dtype=float),
            "wheel_speed_1_rad_per_s": xs[:, X.W1].copy(),
            "wheel_speed_2_rad_per_s": xs[:, X.W2].copy(),
            "wheel_speed_3_rad_per_s": xs[:, X.W3].copy(),
            "range_m": loop[:, 4].copy(),
            "range_expected_m": loop[:, 5].copy(),
            "phase": loop[:, 6].astype(np.int64),
            "ct_index": loop[:, 7].astype(np.int64),
            "energy_wh": xs[:, X.ENERGY_J] / 3600.0,
        }
        return {name: cols[name] for name in COLUMNS}

    # ------------------------------------------------------------------ result

    def result(self, *, wall_time_s: float | None = None, interrupted: bool = False) -> SimulationResult:
        """The run's time series, events and summary (also for an unfinished run)."""
        cols = self._columns()
        failure = self.failure
        if interrupted and failure is None and not self.reached_goal:
            failure = "interrupted"
        wall = self.wall_time_s if wall_time_s is None else wall_time_s
        summary = self._summary(cols, failure, wall)
        if self._snap_s:
            m = min(len(s) for s in self._snap_s)
            snaps = np.array([s[:m] for s in self._snap_s])
        else:
            snaps = np.zeros((0, 0))
        return SimulationResult(cols, tuple(self.events), summary, np.array(self._snap_t), snaps,
                                self.truth_route, self.map_route)

    def _summary(self, cols, failure, wall_time_s) -> dict:
        t = cols["t_s"]
        sim_time = float(t[-1]) if t.size else 0.0
        err = cols["s_est_m"] - cols["s_true_map_m"]
        phi, psi = cols["phi_rad"], cols["psi_rad"]
        # settling of the initial deviations: over phase 1 before the first configuration (phase 2
        # turns the robot relative to the pipe on purpose)
        first_change = np.flatnonzero(cols["phase"] != PHASE_TRACK)
        upto = int(first_change[0]) if first_change.size else t.size
        settle = drive_settling_time_s(t[:upto], phi[:upto], psi[:upto]) if upto > 1 else math.nan
        settle = None if math.isnan(settle) else settle
        # speed tracking: phase 1 rows after settling, at least 2 s after the last phase change
        phase = cols["phase"]
        change = np.r_[True, phase[1:] != phase[:-1]]
        t_change = np.maximum.accumulate(np.where(change, t, -np.inf))
        mask = (phase == PHASE_TRACK) & (t - t_change >= 2.0)
        if settle is not None:
            mask &= t >= settle
        v_err = cols["v_m_per_s"][mask] - cols["v_target_m_per_s"][mask]
        success = failure is None and self.reached_goal
        final_gap = self.final_distance_to_end_m() if self.reached_goal or failure is None else None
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
            "localization_rmse_m": r(metrics.rmse(err)),
            "localization_max_error_m": r(metrics.max_abs(err)),
            "switch_errors_m": [r(e) for e in self.switch_errors],
            "stabilization_settling_time_s": r(settle, 4),
            "max_abs_phi_deg": r(None if phi.size == 0 else math.degrees(metrics.max_abs(phi)), 4),
            "max_abs_psi_deg": r(None if psi.size == 0 else math.degrees(metrics.max_abs(psi)), 4),
            "velocity_tracking_rmse_m_per_s": r(metrics.rmse(v_err)),
            "energy_wh": r(float(cols["energy_wh"][-1]) if t.size else 0.0),
            "route_length_m": r(self.map_route.length_m),
            "truth_route_length_m": r(self.truth_route.length_m),
            "n_particles": self.n_particles if self.use_filter else 0,
            "localization": "particle_filter" if self.use_filter else "dead_reckoning",
            "seed": self.seed,
            "pipebot_version": __version__,
            "mission_sha256": hashlib.sha256(self.mission_text.encode("utf-8")).hexdigest(),
        }
