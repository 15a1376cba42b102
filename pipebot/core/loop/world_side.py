"""The world side of the closed loop: the truth route, the plant, and the sensors producing readings.

:class:`WorldSide` holds everything a real robot cannot know: the truth world (the map's lengths
perturbed by the scenario, :mod:`pipebot.core.geometry.world`, and its disturbances: pipe joints,
the wall's traction pipe by pipe, turbulent flow; :func:`truth_world`), the plant's state, the truth
world's range table and the faults (wheel-slip bursts, a kidnap). It advances the compiled tick
loop (:mod:`pipebot.core.loop.motion`) under the robot side's command, reading period by reading
period, and hands out :class:`Reading` objects, which hold what the robot's sensors report and
nothing else. The robot side (:mod:`pipebot.core.loop.robot_side`) is given those; the evaluation
(:mod:`pipebot.core.loop.evaluation`) reads the truth from here.

Batches. On straight pipe the plant may run many reading periods in one compiled call
(:meth:`WorldSide.run`); a reading handed out with :meth:`WorldSide.deliver` sets the world to its
state; if the robot side then changes its command, :meth:`WorldSide.rewind` discards the rest of
the batch (the plant is at that reading's state, the IMU noise of the discarded ticks is handed
out again): the same run as reading by reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pipebot.core.geometry.world import JointLaying, TruthWorld, truth_route
from pipebot.core.loop.motion import MotionStepper, Sensing, initial_motion_state, make_motion_model
from pipebot.core.loop.ticks import Event
from pipebot.core.robot.control import initial_controller_state
from pipebot.core.robot.disturbances import traction_factors, turbulence_table
from pipebot.core.robot.plant import X
from pipebot.core.sensing.beams import Beam, cast_range
from pipebot.core.sensing.encoders import EncoderModel, encoder_count
from pipebot.core.sensing.imu import ImuModel
from pipebot.core.sensing.range_table import beam_reach, mission_range_table, truth_range_table
from pipebot.core.sensing.ranger import RangerModel, rate_period_ticks
from pipebot.core.sensing.walls import pipe_geometry
from pipebot.mission.scenario import JOINT_END_MARGIN_M

RANGER_DRAW_BLOCK = 256  # readings whose ranger noise is drawn at once (a Generator call costs ~1 us)
NOISE_BLOCK_READINGS = 64  # reading periods of IMU noise drawn at once
SLIP_BURST_DURATION_S = 1.0
SLIP_BURST_ODOMETRY_GAIN = 1.3  # wheels spin: the encoders read 30 % more than the robot moves


class Reading(NamedTuple):
    """What the robot's sensors report at the end of one reading period, and nothing else.

    ``odometry_m``: the encoders' distance since the last reading (the controller's vote of the
    three wheels, :func:`pipebot.core.robot.control.consensus3`);
    ``ranges_m``: one reading per ranger [reported m]; ``gyro_rad``: the IMU's rates integrated
    over the period, about the body's roll axis and the stabilizer's phi (up) and psi (right)
    axes [rad]; ``accel_m_per_s2``: the IMU's mean specific force over the period in the body
    frame (x forward, y left, z up); ``wheel_counts``: each wheel's encoder counts over the period
    (int, wheels 1-3: a wheel off the wall over a branch opening spins apart from the others).
    ``tick`` counts the controller's ticks (its clock). Immutable (a named tuple: one is made per
    reading, 55 000 on the 1 km mission, at a third of a frozen dataclass's cost).
    """

    tick: int
    odometry_m: float
    ranges_m: np.ndarray
    gyro_rad: tuple[float, float, float]
    accel_m_per_s2: tuple[float, float, float]
    wheel_counts: tuple[int, int, int] = (0, 0, 0)


@dataclass(frozen=True)
class WorldEvent:
    """Something the world did that is logged: a kidnap or a slip burst (``kind``, ``message``)."""

    tick: int
    kind: str
    message: str


class WorldSide:
    """The truth world, the plant and the sensors of one run (see the module docstring).

    Parameters
    ----------
    plan : Plan
        The mission as planned (its pieces build the truth world; its route is the map).
    map_table : RangeTable
        The map's expected readings (the truth world's are derived from it).
    rng_world, rng_plant, rng_ranger, rng_faults, rng_imu : numpy.random.Generator
        The length errors, the IMU's noise, the rangers' draws, the slip bursts, the IMU's per-run
        errors.
    rng_disturbances : numpy.random.Generator
        The pipe joints, the wall's traction and the turbulence (three streams spawned from it,
        in that order), drawn only when the mission's disturbances are on
        (:attr:`~pipebot.mission.root.Mission.disturbances_enabled`).
    """

    def __init__(self, plan, map_table, *, rng_world, rng_plant, rng_ranger, rng_faults, rng_imu,
                 rng_disturbances):
        m = plan.mission
        self.mission = m
        self.disturbed = m.disturbances_enabled
        self.world, traction, turbulence = truth_world(plan, rng_world=rng_world,
                                                       rng_disturbances=rng_disturbances)
        self.route = self.world.route
        self.map_table = map_table
        dt = 1.0 / m.controller.pid_rate_hz
        self.imu = ImuModel.draw(m.sensors.imu, dt, rng=rng_imu)
        # the operator inserts the robot at a point of the map: the truth world puts it there
        self.nominal_start_m = float(m.scenario.start_s_m)
        if not 0.0 <= self.nominal_start_m < plan.route.length_m:
            raise ValueError(f"scenario.start_s_m must lie on the route, got {self.nominal_start_m}")
        self.start_s_m = float(self.world.map_to_truth_s(self.nominal_start_m))
        self.model = make_motion_model(m.robot, m.controller, self.route, imu=self.imu,
                                       counts_per_rev=m.sensors.encoders.counts_per_rev,
                                       start_slope_rad=float(plan.route.slope_rad(self.nominal_start_m)),
                                       medium=m.sensors.medium, traction_factors=traction,
                                       turbulence=turbulence)
        self.dt_s = self.model.dt_s
        # the robot's IMU was zeroed aligned in the pipe; the scenario's initial deviation is a
        # displacement after that, which the gyro measured (with the zeroing's error)
        phi0, psi0 = math.radians(m.scenario.initial_phi_deg), math.radians(m.scenario.initial_psi_deg)
        state = initial_motion_state(self.model, s_m=self.start_s_m, phi_rad=phi0, psi_rad=psi0)
        state.ctrl[:] = initial_controller_state((phi0 + self.imu.alignment_error_rad[0],
                                                  psi0 + self.imu.alignment_error_rad[1]))
        self.rangers = [RangerModel.from_config(u, m.sensors, dropout_prob=m.scenario.dropout_prob,
                                                spurious_prob=m.scenario.spurious_prob)
                        for u in m.sensors.ultrasonic]
        self.truth_table, self.n_cast = self._truth_table(m.sensors)
        self.period_ticks = max(rate_period_ticks(r.rate_hz, self.dt_s) for r in self.rangers)
        # the IMU noise of 64 readings is drawn at once (the same numbers, fewer rng calls)
        self.stepper = MotionStepper(self.model, state, max_ticks=self.period_ticks, record_every=0,
                                     noise_block=NOISE_BLOCK_READINGS)
        self.encoder = EncoderModel(m.sensors.encoders.counts_per_rev, m.robot.wheel_radius_m)
        self.rng_plant, self.rng_ranger, self.rng_faults = rng_plant, rng_ranger, rng_faults
        self.max_batch = NOISE_BLOCK_READINGS // 2
        self.sensing = Sensing.new(
            n_readings=self.max_batch, counts_per_rad=self.encoder.counts_per_rad,
            metres_per_count=self.encoder.metres_per_count, grid=self.truth_table.s_m,
            rows=self.truth_table.range_m[:len(self.rangers)],
            ranger_params=np.array([r.params for r in self.rangers]),
            n_state=self.stepper.x.size, n_ctl=self.stepper.cs.size)
        x = self.stepper.x
        self.sensing.counts[:] = [encoder_count(float(x[X.ANGLE1 + i]), self.encoder.counts_per_rad)
                                  for i in range(3)]
        self._counts = self.sensing.counts.tolist()  # after the last reading delivered
        self._batch_lists: tuple[list, list, list, list, list] = ([], [], [], [], [])
        self._batch_z = np.empty((0, len(self.rangers)))
        self._x_row = -1  # the batch's reading whose plant state stepper.x is yet to be set to
        self._kidnap_pending = False
        self._draws = np.zeros((0, len(self.rangers), 4))
        self._draw_at = 0
        self.tick = 0
        self.left = self.period_ticks  # ticks left in the current reading period
        kid = m.scenario.kidnap
        if kid is not None:
            s = min(max(float(kid.to_s_m), 0.0), self.route.length_m - 1e-3)
            at = _first_tick_at(kid.at_time_s, self.dt_s)
            self.sensing.kidnap[:] = (float(at), s, float(self.route.segment_index(s)), 0.0)
        self._slip_rate = m.scenario.slip_burst_rate_per_m
        self._slip_until_tick = -1
        self._batch_n = 0
        self._batch_end: tuple | None = None
        self._batch_event = (0, 0)
        self._delivered = 0
        self.delivered_expected_range_m = math.nan  # the first ranger's noise-free reading, truth
        # compile (or load from numba's cache) the loop before any clock starts: zero readings
        self.stepper.run_readings(_warm_command(), self.period_ticks, self.period_ticks, 0, rng_plant,
                                  self.sensing, self._draws[:0])

    def _truth_table(self, sensors):
        """The truth world's readings: the map's table shifted fitting by fitting."""
        per_metre = [r.reading_per_metre for r in self.rangers]
        beams = [Beam.from_config(u, range_scale=1.0 / k) for u, k in zip(sensors.ultrasonic, per_metre,
                                                                           strict=True)]
        reaches = [beam_reach(b) for b in beams]
        ahead, behind = max(r[0] for r in reaches), max(r[1] for r in reaches)
        if self.world.not_built:
            # the pipe is not the map's (a map error): its readings are cast, not carried over
            table = mission_range_table(self.route, sensors)
            return table, table.s_m.size
        if all(f == 1.0 for f in self.world.length_factors):
            return self.map_table, 0  # joints, if any, read as plain pipe (range_table docstring)
        geometry = None

        def cast(s_m):
            nonlocal geometry
            if geometry is None:
                geometry = pipe_geometry(self.route, open_length_m=max(ahead, behind) + 2.0)
            return np.array([cast_range(self.route, b, s_m, geometry=geometry) * k
                             for b, k in zip(beams, per_metre, strict=True)])

        return truth_range_table(self.map_table, self.world, ahead, behind, cast)

    # ------------------------------------------------------------------ the truth, for evaluation

    @property
    def x(self) -> np.ndarray:
        """The plant's state (:class:`~pipebot.core.robot.plant.X`)."""
        self._sync_x()
        return self.stepper.x

    def _sync_x(self) -> None:
        """Set the plant's state to that of the reading delivered last, if it is not yet (deliver
        leaves it to whoever reads it: most readings nobody does)."""
        r = self._x_row
        if r >= 0:
            self.stepper.x[:] = self.sensing.out_x[r]
            self._x_row = -1

    @property
    def s_m(self) -> float:
        return float(self.x[X.S])

    @property
    def t_s(self) -> float:
        return self.tick * self.dt_s

    def expected_range_now(self) -> float:
        """The first ranger's noise-free reading at the robot's true position."""
        return float(self.truth_table.expected(self.s_m, 0))

    # ------------------------------------------------------------------ advancing

    def run(self, command: np.ndarray, max_readings: int) -> int:
        """Run up to ``max_readings`` reading periods under ``command`` (the first from where the
        current period stands). Returns how many readings are ready for :meth:`deliver`; then
        :meth:`finish` (all delivered, none rewound) says whether an event cut the batch."""
        self._sync_x()  # the plant runs on from the reading delivered last
        if self._draw_at >= len(self._draws):
            self._draw_ranger_noise()
        n = max(1, min(max_readings, self.max_batch, len(self._draws) - self._draw_at))
        st = self.stepper
        self._batch_start_tick = self.tick
        s = self.sensing
        s.counts[:] = self._counts
        done_r, part, event = st.run_readings(command, self.period_ticks, self.left, n,
                                              self.rng_plant, s, self._draws[self._draw_at:self._draw_at + n])
        # the batch's readings as Python numbers, once (deliver hands them out one by one)
        self._batch_lists = (s.out_delta[:done_r].tolist(), s.out_counts[:done_r].tolist(),
                             s.out_imu[:done_r].tolist(), s.out_exp0[:done_r].tolist(),
                             s.out_x[:done_r].tolist())
        self._batch_z = s.out_z[:done_r].copy()  # each reading's ranges: a row of it
        self._kidnap_pending = bool(s.kidnap[0] >= 0)
        self._batch_n = done_r
        self._batch_end = (st.x.copy(), st.cs.copy(), st.volts.copy())
        self._batch_event = (part, event)
        self._first_left = self.left
        self._delivered = 0
        return done_r

    def _ticks_to(self, r: int) -> int:
        """Ticks from the batch's start to the end of its reading ``r``."""
        return self._first_left + r * self.period_ticks

    def deliver(self, r: int) -> tuple[Reading, tuple[WorldEvent, ...], list[float]]:
        """The batch's reading ``r`` (in order): the world is set to its state, the faults of that
        reading applied. Returns the reading, what the world did and the plant's state after the
        reading as a list (:attr:`x` as floats, for the judge and the recorder)."""
        tick = self.tick = self._batch_start_tick + self._first_left + r * self.period_ticks
        self.left = self.period_ticks
        self._x_row = r
        deltas, counts, imus, exp0, xs = self._batch_lists
        c = counts[r]
        p = self._counts
        wheel_counts = (c[0] - p[0], c[1] - p[1], c[2] - p[2])
        self._counts = c
        self._draw_at += 1
        self._delivered = r + 1
        events = ()
        if self._kidnap_pending:
            s = self.sensing
            if s.kidnap[3] == r + 1 and s.kidnap[0] >= 0:
                s.kidnap[0] = -1.0  # done: no more kidnaps
                self._kidnap_pending = False
                events = (WorldEvent(tick, "kidnap", f"robot moved to s = {s.kidnap[1]:.2f} m without telling it"),)
        delta = deltas[r]
        rate = self._slip_rate
        if rate > 0 and tick > self._slip_until_tick:
            if self.rng_faults.random() < rate * abs(delta):
                self._slip_until_tick = tick + round(SLIP_BURST_DURATION_S / self.dt_s)
                events += (WorldEvent(tick, "slip_burst", "wheel-slip burst: odometry reads long"),)
        if tick <= self._slip_until_tick:
            delta *= SLIP_BURST_ODOMETRY_GAIN
        imu = imus[r]
        self.delivered_expected_range_m = exp0[r]
        return (Reading(tick, delta, self._batch_z[r], (imu[0], imu[1], imu[2]), (imu[3], imu[4], imu[5]),
                        wheel_counts), events, xs[r])

    def rewind(self) -> None:
        """Discard the batch after the last reading delivered: the plant and the controller stay at
        its state, the gyro noise of the discarded ticks is handed out again."""
        r = self._delivered - 1
        s = self.sensing
        st = self.stepper
        self._sync_x()  # (the reading delivered last is r)
        st.cs[:] = s.out_cs[r]
        st.volts[:3] = s.out_volts[r]
        st.rewind_noise(self._ticks_to(r))
        if s.kidnap[3] > self._delivered:  # it happened in the discarded part: it is still to come
            s.kidnap[3] = 0.0
        self._batch_end = None

    def finish(self) -> Event:
        """After every reading of the batch was delivered (none rewound): the plant at the batch's
        end; an event inside the reading after them is returned (the ticks it ran counted)."""
        x_end, cs_end, v_end = self._batch_end
        st = self.stepper
        st.x[:] = x_end
        self._x_row = -1
        st.cs[:] = cs_end
        st.volts[:] = v_end
        part, event = self._batch_event
        n = self._batch_n
        if event:
            # an event inside reading n, after `part` ticks: the reading's reserved gyro noise stays
            # used (the rest of its period draws afresh), as when it was run reading by reading
            want = self._first_left if n == 0 else self.period_ticks
            st.rewind_noise(self._ticks_to(n - 1) + want if n else want)
            self.tick = self._batch_start_tick + (self._ticks_to(n - 1) if n else 0) + part
            self.left = want - part
        return Event(int(event))

    def _draw_ranger_noise(self) -> None:
        """The rangers' random draws for the next RANGER_DRAW_BLOCK readings (from rng_ranger)."""
        k = len(self.rangers)
        rng = self.rng_ranger
        d = np.empty((RANGER_DRAW_BLOCK, k, 4))
        d[:, :, 0] = rng.standard_normal((RANGER_DRAW_BLOCK, k))
        d[:, :, 1:] = rng.random((RANGER_DRAW_BLOCK, k, 3))
        self._draws = d
        self._draw_at = 0


def truth_world(plan, *, rng_world: np.random.Generator, rng_disturbances: np.random.Generator
                ) -> tuple[TruthWorld, np.ndarray | None, np.ndarray | None]:
    """The truth world of a run: the map's route with its length errors and, when the mission's
    disturbances are on, its pipe joints, the wall's traction factors (one per truth segment) and
    the flow's turbulence table (:mod:`pipebot.core.robot.disturbances`; both None when off).

    ``rng_disturbances`` is spawned into three streams (joints, traction, turbulence), drawn only
    when the disturbances are on: off, the world is the one of a mission without them.
    """
    m = plan.mission
    seg0 = plan.route.segments[0]
    dist = m.scenario.disturbances
    on = m.disturbances_enabled
    rng_joints = rng_traction = rng_flow = None
    if on:
        rng_joints, rng_traction, rng_flow = rng_disturbances.spawn(3)
    err = m.scenario.map_error
    not_built = frozenset() if err is None else frozenset(
        j for j, g in enumerate(plan.route.segments) if g.config_index == err.ct - 1)
    world = truth_route(
        plan.pieces, rng=rng_world, length_error_frac=m.scenario.map_length_error_frac,
        start_m=tuple(seg0.start_m), start_tangent=tuple(seg0.tangent),
        joints=JointLaying(dist.joint_spacing_m, math.radians(dist.joint_deflection_deg), JOINT_END_MARGIN_M)
        if on else None,
        joint_rng=rng_joints, not_built=not_built)
    if not on:
        return world, None, None
    traction = traction_factors(len(world.route.segments), dist.traction_variation_frac, rng=rng_traction)
    turbulence = turbulence_table(dist.turbulence_intensity_frac, dist.turbulence_length_d, rng=rng_flow)
    return world, traction, turbulence


def _first_tick_at(t_s: float, dt_s: float) -> int:
    """The first tick ``k`` with ``k * dt_s >= t_s`` (in floating point, as the loop compares)."""
    k = max(0, math.ceil(t_s / dt_s))
    while k > 0 and (k - 1) * dt_s >= t_s:
        k -= 1
    while k * dt_s < t_s:
        k += 1
    return k


def _warm_command() -> np.ndarray:
    from pipebot.core.robot.commands import Phase1

    return Phase1(0.0).as_array()
