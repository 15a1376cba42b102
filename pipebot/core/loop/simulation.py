"""The closed-loop mission: world side, robot side, evaluation and recording, run together.

Multi-rate loop (DESIGN section 8, paper Sec. V and Fig. 8): the plant and the wheel PID run in the
compiled tick loop at ``controller.pid_rate_hz`` (the LQR at its own rate inside it); at every
ultrasonic reading (``sensors.ultrasonic[*].rate_hz``, <= 16 Hz) the world side hands a
:class:`~pipebot.core.loop.world_side.Reading` to the robot side, whose filter and supervisor decide
the next command (:mod:`pipebot.core.loop.robot_side`); the evaluation judges the outcome by the
truth (:mod:`pipebot.core.loop.evaluation`); every fourth reading a row of the time series is
recorded (:mod:`pipebot.core.loop.recorder`).

Random streams (``numpy.random.Generator.spawn`` of the seed's generator, in this order): world
(length errors), plant (the IMU's noise), rangers, filter, faults (slip bursts), the IMU's per-run
errors, the world's disturbances (joints, traction, turbulence; drawn only when they are on).
Adding a sensor does not change the process noise; switching the disturbances on or off changes
nothing else.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pipebot.core.loop.evaluation import Evaluation
from pipebot.core.loop.recorder import RECORD_EVERY_READINGS, SNAPSHOT_PERIOD_S, Recorder
from pipebot.core.loop.result import (
    PHASE_CONFIG,
    PHASE_STOP,
    PHASE_TRACK,
    SimEvent,
    SimulationResult,
)
from pipebot.core.loop.robot_side import RobotConfig, RobotSide
from pipebot.core.loop.ticks import Event
from pipebot.core.loop.world_side import WorldSide
from pipebot.core.outcomes import Failure
from pipebot.core.robot.commands import Cmd
from pipebot.core.robot.plant import X
from pipebot.core.sensing.range_table import mission_range_table

#: reading periods run in one compiled call while the command does not change every reading
BATCH_READINGS = 32

#: a run's random streams, in spawn order (module docstring)
RANDOM_STREAMS = ("world", "plant", "ranger", "filter", "faults", "imu", "disturbances")


def random_streams(seed: int) -> dict[str, np.random.Generator]:
    """The independent generators of the run of ``seed``, by :data:`RANDOM_STREAMS` name."""
    gens = np.random.default_rng(int(seed)).spawn(len(RANDOM_STREAMS))
    return dict(zip(RANDOM_STREAMS, gens, strict=True))


_DECISION_KIND = {"phase2": "phase", "phase1": "phase", "stop": "phase", "passed": "configuration_done",
                  "mismatch": "map_mismatch", "uncertain": "uncertain"}


class Simulation:
    """One closed-loop run of a planned mission; step it with :meth:`run`, read :meth:`result`.

    Parameters
    ----------
    plan : pipebot.core.planning.plan.Plan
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
        rng_world, rng_plant, rng_ranger, rng_filter, rng_faults, rng_imu, rng_disturbances = \
            random_streams(self.seed).values()
        if map_table is None:
            map_table = mission_range_table(plan.route, m.sensors)
        self.map_table = map_table
        self.world_side = WorldSide(plan, map_table, rng_world=rng_world, rng_plant=rng_plant,
                                    rng_ranger=rng_ranger, rng_faults=rng_faults, rng_imu=rng_imu,
                                    rng_disturbances=rng_disturbances)
        w = self.world_side
        self.world = w.world
        self.map_route, self.truth_route = plan.route, w.route
        self.dt_s = w.dt_s
        self.period_ticks = w.period_ticks
        self.events: list[SimEvent] = []
        # the robot knows where the operator inserted it on the map, nothing of the world
        self.robot = RobotSide(plan.route, RobotConfig.of(m), map_table, rng=rng_filter,
                               start_s_m=w.nominal_start_m,
                               range_noise_std_m=[r.noise_std_m for r in w.rangers],
                               min_range_m=[r.min_range_m for r in w.rangers], n_particles=n_particles,
                               use_filter=use_filter, record_filter_inputs=record_filter_inputs,
                               dt_s=self.dt_s)
        self.use_filter = use_filter
        self.n_particles = self.robot.n_particles
        self.evaluation = Evaluation(plan, self.world, dt_s=self.dt_s, log=self._log)
        self.time_limit_s = self.evaluation.time_limit_s
        snap = max(1, round(SNAPSHOT_PERIOD_S / (RECORD_EVERY_READINGS * self.period_ticks * self.dt_s)))
        self.recorder = Recorder(self.world, snapshot_every=snap)
        self._particles = self.robot.pf.map_s if use_filter else None
        self._last_range = w.rangers[0].max_range_m
        self._n_readings = 0
        self._moving = (None, False)  # (the target it was judged for, whether it commands motion)
        self._record(w.expected_range_now())
        self.wall_time_s = 0.0
        self._t_end = math.inf

    # ------------------------------------------------------------------ public

    @property
    def done(self) -> bool:
        return self.evaluation.done

    @property
    def tick(self) -> int:
        return self.world_side.tick

    @property
    def t_s(self) -> float:
        return self.world_side.t_s

    @property
    def s_m(self) -> float:
        return self.world_side.s_m

    @property
    def ct_index(self) -> int:
        return self.robot.k

    @property
    def n_ct(self) -> int:
        return len(self.robot.ct)

    @property
    def pf(self):
        """The robot's particle filter."""
        return self.robot.pf

    @property
    def filter_inputs(self):
        return self.robot.filter_inputs

    @property
    def progress(self) -> float:
        if self.done:
            return 1.0
        return min(1.0, max(self.s_m / self.truth_route.length_m, self.t_s / self.time_limit_s))

    def run(self, sim_seconds: float | None = None) -> None:
        """Advance by ``sim_seconds`` of simulated time (None: to the end of the mission)."""
        t_end = math.inf if sim_seconds is None else self.t_s + sim_seconds
        t0 = time.perf_counter()
        self._t_end = t_end
        try:
            while not self.done and self.tick * self.dt_s < t_end:
                self._step()
        finally:
            self.wall_time_s += time.perf_counter() - t0

    # ------------------------------------------------------------------ the loop

    def _log(self, tick: int, kind: str, message: str, ct_index: int = -1) -> None:
        self.events.append(SimEvent(tick * self.dt_s, kind, message, ct_index))

    def _step(self) -> None:
        """Up to BATCH_READINGS reading periods under the robot's command, then their readings
        through the robot side and the evaluation one by one (the same run as reading by reading)."""
        w, robot = self.world_side, self.robot
        target = robot.target
        n_max = 1 if target.phase == PHASE_STOP else BATCH_READINGS
        if self._t_end != math.inf:  # run(sim_seconds) stops where a reading-by-reading loop would
            left_s = self._t_end - self.tick * self.dt_s
            n_max = max(1, min(n_max, math.ceil((left_s - w.left * self.dt_s) / (w.period_ticks * self.dt_s)
                                                 - 1e-9) + 1))
        n = w.run(target.command, n_max)
        for r in range(n):
            reading, world_events, xl = w.deliver(r)
            for ev in world_events:
                self._log(ev.tick, ev.kind, ev.message)
            self._decide(reading, xl)
            if self.done or robot.target is not target:
                w.rewind()
                return
        event = w.finish()
        if event == Event.NONE:
            return
        if event == Event.DONE:
            self._apply(robot.on_error_check_done(w.tick))
        else:
            self.evaluation.on_world_event(event, w.tick, robot.k)
        if self.done:
            self._record(w.expected_range_now())

    def _decide(self, reading, xl: list[float]) -> None:
        """One reading through the robot side, then recording and the outcome checks (``xl``: the
        plant's state after the reading, as floats)."""
        self._last_range = float(reading.ranges_m[0])
        self._apply(self.robot.on_reading(reading))
        self._n_readings += 1
        if self._n_readings % RECORD_EVERY_READINGS == 0:
            self._record(self.world_side.delivered_expected_range_m, xl)
        target = self.robot.target
        if target is not self._moving[0]:  # a new target: is the robot commanded to move?
            self._moving = (target, target.phase != PHASE_STOP and float(target.command[Cmd.SPEED]) > 0.0)
        moving = self._moving[1]
        self.evaluation.aimed_standoff_m = self.robot.aimed_standoff_m
        if self.evaluation.check(reading.tick, xl, self.robot.estimate, target.phase, self.robot.k, moving):
            self._record(self.world_side.expected_range_now(), xl)

    def _apply(self, decisions) -> None:
        """The robot side's decisions: to the evaluation (switch errors, configurations passed)
        first, then to the log."""
        for d in decisions:
            if d.kind == "phase2":
                self.evaluation.on_phase2(d, d.tick, self.s_m)
            if d.kind in ("phase1", "phase2", "stop"):
                self.evaluation.on_phase_change(d.tick, float(self.world_side.x[X.LAST_OUT_TICK]))
            self._log(d.tick, _DECISION_KIND[d.kind], d.message, d.ct_index)
            if d.kind in ("mismatch", "uncertain"):
                self.evaluation.safe_stop(Failure.MAP_MISMATCH if d.kind == "mismatch" else Failure.UNCERTAIN,
                                          d.message, d.ct_index)

    def _record(self, expected_range: float, xl: list[float] | None = None) -> None:
        if xl is None:
            xl = self.world_side.x.tolist()
        self.recorder.record(self.t_s, xl, self.robot.target, self.robot.estimate, self._last_range,
                             expected_range, self.robot.k, self._particles)

    # ------------------------------------------------------------------ result

    def final_distance_to_end_m(self) -> float:
        return self.evaluation.final_distance_to_end_m(self.s_m)

    def result(self, *, wall_time_s: float | None = None, interrupted: bool = False) -> SimulationResult:
        """The run's time series, events and summary (also for an unfinished run)."""
        cols = self.recorder.columns()
        ev = self.evaluation
        failure = ev.failure
        if interrupted and failure is None and not ev.reached_goal:
            failure = Failure.INTERRUPTED.value
        wall = self.wall_time_s if wall_time_s is None else wall_time_s
        settle = ev.settling_time_s(float(self.world_side.x[X.LAST_OUT_TICK]), self.tick)
        summary = ev.summary(cols, failure=failure, wall_time_s=wall, s_true_m=self.s_m, seed=self.seed,
                             n_particles=self.n_particles, use_filter=self.use_filter,
                             mission_text=self.mission_text, settle_s=settle)
        snap_t, snaps = self.recorder.snapshots()
        return SimulationResult(cols, tuple(self.events), summary, snap_t, snaps, self.truth_route,
                                self.map_route)


__all__ = ["BATCH_READINGS", "PHASE_CONFIG", "PHASE_STOP", "PHASE_TRACK", "Simulation"]
