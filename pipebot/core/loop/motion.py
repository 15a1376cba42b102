"""The plant and the two-phase controller run together: the step-able API of the tick loop.

The tick loop itself (one tick: the sensors, the controller law, the plant step) is compiled in
:mod:`pipebot.core.loop.ticks`, with the records' columns (:class:`~pipebot.core.loop.ticks.Rec`)
and the events that end a run of ticks (:class:`~pipebot.core.loop.ticks.Event`).

Step-able API::

    model = make_motion_model(robot, controller, truth_route, gyro=sensors.gyro)
    state = initial_motion_state(model, s_m=0.0, phi_rad=..., psi_rad=...)
    chunk = advance(model, state, Phase1(0.3), n_ticks=12, rng=rng)     # ~1/16 s at 200 Hz
    chunk.state, chunk.event, chunk.t_s, chunk.column(Rec.S), chunk.wheel_angles_rad, ...

:class:`MotionStepper` is the in-place form for the closed loop, with :meth:`MotionStepper.run_readings`
running whole reading periods (the encoders and rangers read at the end of each) in one compiled
call. The plant always runs on the TRUTH route given to :func:`make_motion_model`; commands carry
what the controller knows from the MAP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipebot.core.loop.ticks import (
    _W_VOLTS,
    N_IMU_OUT,
    N_NOISE,
    N_REC,
    SETTLE_BAND_RAD,
    Event,
    Rec,
    new_work,
    run_readings,
    run_ticks,
)
from pipebot.core.planning.feasibility import fluid_density_kg_per_m3
from pipebot.core.robot.control import Ctl, controller_params, initial_controller_state
from pipebot.core.robot.disturbances import NO_TURBULENCE
from pipebot.core.robot.lqr import LqrDesign, design_lqr
from pipebot.core.robot.plant import N_STATE, G, RouteTables, X, plant_params, route_tables
from pipebot.core.sensing.imu import ImuModel
from pipebot.mission.control import Controller
from pipebot.mission.robot import Robot


@dataclass(frozen=True)
class MotionModel:
    """Everything the tick loop needs for one robot on one truth route (:func:`make_motion_model`)."""

    robot: Robot
    controller: Controller
    plant: np.ndarray  # plant parameters (plant.P)
    tables: RouteTables  # truth geometry (and the wall's traction, segment by segment)
    ctrl: np.ndarray  # controller parameters (control.C)
    imu: np.ndarray  # this run's IMU (imu.I)
    counts_per_rad: float  # the encoders' counts per radian of wheel rotation
    design: LqrDesign
    dt_s: float
    noisy: bool  # whether the IMU draws noise
    turbulence: np.ndarray  # the flow's turbulence table (disturbances; empty: steady)


def make_motion_model(robot: Robot, controller: Controller, truth_route, *, imu: ImuModel | None = None,
                      counts_per_rev: int = 1920, start_slope_rad: float | None = None,
                      design_diameter_m: float | None = None, medium: str = "water",
                      traction_factors: np.ndarray | None = None,
                      turbulence: np.ndarray | None = None) -> MotionModel:
    """Build the motion model: plant on ``truth_route``, LQR designed at ``design_diameter_m``.

    Parameters
    ----------
    robot, controller
        The mission's ``robot`` and ``controller`` sections.
    truth_route
        The compiled :class:`~pipebot.core.geometry.route.Route` the plant runs on (the world).
    imu
        This run's IMU (:meth:`ImuModel.draw`); None: a perfect one.
    counts_per_rev
        The encoders' counts per wheel revolution (``sensors.encoders.counts_per_rev``).
    start_slope_rad
        The map's slope at the start (the robot's first pitch estimate's reference); default the
        route's at its start.
    design_diameter_m
        Pipe diameter the LQR is designed for; default the route's first diameter.
    medium
        What fills the pipe, ``"water"`` or ``"air"`` (the mission's ``sensors.medium``): the
        fluid density of the drag.
    traction_factors, turbulence
        The truth world's disturbances: one factor per segment of ``truth_route`` on the wall
        friction, and the flow's turbulence table (:mod:`pipebot.core.robot.disturbances`);
        None: the robot's ``mu`` everywhere, a steady flow.
    """
    rho_f = fluid_density_kg_per_m3(medium)
    d = truth_route.segments[0].diameter_start_m if design_diameter_m is None else design_diameter_m
    design = design_lqr(robot, controller.lqr, d)
    imu = ImuModel.ideal() if imu is None else imu
    slope0 = float(truth_route.slope_rad(0.0)) if start_slope_rad is None else start_slope_rad
    return MotionModel(robot, controller, plant_params(robot, fluid_density_kg_per_m3=rho_f).values,
                       route_tables(truth_route, traction_factors=traction_factors),
                       controller_params(robot, controller, design, start_slope_rad=slope0,
                                         counts_per_rev=counts_per_rev),
                       imu.params(), counts_per_rev / (2.0 * math.pi), design,
                       1.0 / controller.pid_rate_hz, imu.noisy,
                       NO_TURBULENCE if turbulence is None else np.ascontiguousarray(turbulence, dtype=float))


@dataclass(frozen=True)
class MotionState:
    """Plant state (:class:`~pipebot.core.robot.plant.X`) and controller state (:class:`Ctl`)."""

    plant: np.ndarray
    ctrl: np.ndarray

    @property
    def tick(self) -> int:
        return int(self.ctrl[Ctl.TICK])

    def t_s(self, dt_s: float) -> float:
        return self.tick * dt_s


def initial_motion_state(model: MotionModel, *, s_m: float = 0.0, phi_rad: float = 0.0,
                         psi_rad: float = 0.0, attitude_known: bool = False) -> MotionState:
    """At rest at arc length ``s_m`` with the given attitude relative to the pipe.

    ``attitude_known``: the controller is told the initial attitude (perfect-knowledge runners);
    otherwise it estimates it from its IMU (:func:`~pipebot.core.robot.control.initial_controller_state`).
    """
    if not 0.0 <= s_m < model.tables.length_m:
        raise ValueError(f"s_m must lie on the route [0, {model.tables.length_m:.3f}) m, got {s_m}")
    x = np.zeros(N_STATE)
    x[X.LAST_OUT_TICK] = 0.0 if max(abs(phi_rad), abs(psi_rad)) >= SETTLE_BAND_RAD else -1.0
    x[X.S] = s_m
    x[X.PHI] = phi_rad
    x[X.PSI] = psi_rad
    tab = model.tables.table
    x[X.SEGMENT] = int(np.searchsorted(tab[:, G.S0], s_m, side="right") - 1)
    return MotionState(x, initial_controller_state((phi_rad, psi_rad) if attitude_known else None))


@dataclass(frozen=True)
class Chunk:
    """What :func:`advance` returns: the new state, why it stopped, and the per-tick record."""

    state: MotionState
    ticks: int
    event: Event
    records: np.ndarray  # (n_records, N_REC), columns :class:`Rec`
    dt_s: float

    @property
    def t_s(self) -> np.ndarray:
        return self.records[:, Rec.TICK] * self.dt_s

    def column(self, rec: Rec) -> np.ndarray:
        return self.records[:, rec]

    @property
    def wheel_angles_rad(self) -> np.ndarray:
        return self.records[:, Rec.ANGLE1:Rec.ANGLE3 + 1]

    @property
    def wheel_speeds_rad_per_s(self) -> np.ndarray:
        return self.records[:, Rec.W1:Rec.W3 + 1]

    @property
    def body_rates_rad_per_s(self) -> np.ndarray:
        """True (phi, psi) body rates, (n, 2): what the gyro measures before bias and noise."""
        return self.records[:, Rec.PHI_RATE:Rec.PSI_RATE + 1]


def advance(model: MotionModel, state: MotionState, command, n_ticks: int, *,
            rng: np.random.Generator, record_every: int = 1, stop_on_event: bool = True,
            work: np.ndarray | None = None) -> Chunk:
    """Run up to ``n_ticks`` ticks of controller + plant under one command.

    Parameters
    ----------
    command
        :class:`~pipebot.core.robot.commands.Phase1`, ``Phase2`` or ``Stop`` (or its
        ``as_array()``, to save the conversion).
    n_ticks
        Ticks to run (one tick = ``model.dt_s``).
    rng
        Draws the gyro noise (one standard normal pair per tick, only if the gyro is noisy).
    record_every
        Record every k-th tick (counted from the run's start), 0 for none.
    stop_on_event
        Return early when the error check completes (:attr:`Event.DONE`) or the true arc length
        reaches the command's ``until_s_m`` (:attr:`Event.UNTIL`). A jam, the front passing the
        route's end and a non-finite state always end the chunk.

    Returns
    -------
    Chunk
        The new state (the input state is not modified), the ticks run, the event, the records.
    """
    if n_ticks < 0:
        raise ValueError(f"n_ticks must be >= 0, got {n_ticks}")
    if record_every < 0:
        raise ValueError(f"record_every must be >= 0, got {record_every}")
    cmd = command if isinstance(command, np.ndarray) else command.as_array()
    x = state.plant.copy()
    cs = state.ctrl.copy()
    if model.noisy and n_ticks > 0:
        noise = rng.standard_normal((n_ticks, N_NOISE))
    else:
        noise = np.zeros((max(n_ticks, 1), N_NOISE))
    t0 = int(cs[Ctl.TICK])
    n_rec_max = 0 if record_every == 0 else (t0 + n_ticks) // record_every - t0 // record_every
    rec = np.empty((max(n_rec_max, 0), N_REC))
    if work is None:
        work = new_work()
    n, event, n_rec = run_ticks(model.plant, model.tables.table, model.turbulence, model.ctrl, model.imu,
                                model.counts_per_rad, x, cs, cmd, int(n_ticks), noise, 0, rec,
                                int(record_every), bool(stop_on_event), work)
    return Chunk(MotionState(x, cs), int(n), Event(int(event)), rec[:n_rec], model.dt_s)


@dataclass
class Sensing:
    """What :meth:`MotionStepper.run_readings` reads the sensors with, and where it writes.

    ``counts``: the three encoders' cumulative counts (int64, updated); ``out_imu``: the IMU's
    sums per reading (:data:`N_IMU_OUT`); ``grid``/``rows``: the
    truth world's range table (one row per ranger); ``ranger_params``: one
    :attr:`~pipebot.core.sensing.ranger.RangerModel.params` row per ranger; ``kidnap``: (at tick
    or -1, to s, segment, done). ``out_*`` hold one row per reading of a call.
    """

    counts: np.ndarray
    counts_per_rad: float
    metres_per_count: float
    grid: np.ndarray
    rows: np.ndarray
    ranger_params: np.ndarray
    kidnap: np.ndarray
    out_delta: np.ndarray
    out_counts: np.ndarray
    out_imu: np.ndarray
    out_z: np.ndarray
    out_exp0: np.ndarray
    out_x: np.ndarray
    out_cs: np.ndarray
    out_volts: np.ndarray

    @classmethod
    def new(cls, *, n_readings: int, counts_per_rad: float, metres_per_count: float, grid, rows,
            ranger_params, n_state: int, n_ctl: int) -> Sensing:
        k = rows.shape[0]
        n = max(n_readings, 1)
        return cls(np.zeros(3, dtype=np.int64), counts_per_rad, metres_per_count,
                   np.ascontiguousarray(grid, dtype=float), np.ascontiguousarray(rows, dtype=float),
                   np.ascontiguousarray(ranger_params, dtype=float).reshape(k, -1),
                   np.array([-1.0, 0.0, 0.0, 0.0]), np.zeros(n), np.zeros((n, 3), dtype=np.int64),
                   np.zeros((n, N_IMU_OUT)), np.zeros((n, k)), np.zeros(n), np.zeros((n, n_state)),
                   np.zeros((n, n_ctl)), np.zeros((n, 3)))


class MotionStepper:
    """In-place, allocation-free form of :func:`advance` for tight loops (the mission simulator).

    Holds the state and every buffer; :meth:`step` runs the kernel on them and returns
    ``(ticks, event, n_records)`` with the records in ``self.records[:n_records]`` (columns
    :class:`Rec`, overwritten by the next step). It gives the same numbers as :func:`advance` with
    the same rng. ``max_ticks`` bounds one step.

    ``noise_block`` > 1 draws the gyro noise of that many full steps at once and hands it out step
    by step: every step still takes ``2 n_ticks`` consecutive normals of the rng's stream, so the
    numbers are the same, but the rng is drawn ahead of the steps run (it must then be the same
    generator at every step, used for nothing else meanwhile; another one starts a new block).
    """

    def __init__(self, model: MotionModel, state: MotionState, *, max_ticks: int = 64,
                 record_every: int = 1, noise_block: int = 1):
        if max_ticks < 1 or record_every < 0 or noise_block < 1:
            raise ValueError(f"need max_ticks >= 1, record_every >= 0 and noise_block >= 1, got "
                             f"{max_ticks}, {record_every}, {noise_block}")
        self.model = model
        self.x = state.plant.copy()
        self.cs = state.ctrl.copy()
        self.records = np.empty((max_ticks, N_REC))
        self.max_ticks = max_ticks
        self.record_every = record_every
        self._noise = np.zeros((max_ticks * noise_block, N_NOISE))
        self._block = noise_block
        self._noise_at = self._noise.shape[0]  # first unused row of a drawn block (none drawn yet)
        self._noise_rng: np.random.Generator | None = None
        self._batch_start = 0
        self._work = new_work()
        self._noisy = model.noisy
        self._plant, self._table, self._ctrl, self._imu = (model.plant, model.tables.table,
                                                           model.ctrl, model.imu)
        self._turb = model.turbulence
        self._cpr = model.counts_per_rad

    def step(self, command: np.ndarray, n_ticks: int, rng: np.random.Generator,
             stop_on_event: bool = True) -> tuple[int, int, int]:
        """Run up to ``n_ticks`` ticks under ``command`` (a ``Phase1(...).as_array()`` etc.)."""
        if not 0 <= n_ticks <= self.max_ticks:
            raise ValueError(f"n_ticks must lie in [0, {self.max_ticks}], got {n_ticks}")
        noise = self._noise
        start = 0
        if self._noisy and n_ticks:
            if self._block == 1:
                # the same draws as into noise[:n_ticks]; the whole buffer saves making a view
                rng.standard_normal(out=noise if n_ticks == self.max_ticks else noise[:n_ticks])
            else:
                start = self._block_rows(n_ticks, rng)
        return run_ticks(self._plant, self._table, self._turb, self._ctrl, self._imu, self._cpr, self.x, self.cs,
                         command, n_ticks, noise, start, self.records, self.record_every,
                         stop_on_event, self._work)

    def run_readings(self, command: np.ndarray, period: int, first_left: int, n_read: int,
                     rng: np.random.Generator, sensing: Sensing, draws: np.ndarray) -> tuple[int, int, int]:
        """Run up to ``n_read`` reading periods (the first with ``first_left`` ticks left) in one
        compiled call, reading the encoders and rangers at the end of each (:func:`run_readings`).

        ``draws``: the rangers' draws of these readings, (n_read, k, 4). Returns ``(readings
        completed, ticks run in the next one, event)``. The gyro noise is the same as step by step
        (``noise_block`` > 1 is needed to hold the ticks); :meth:`rewind_noise` gives back what a
        discarded tail did not use.
        """
        n_ticks = first_left + period * (n_read - 1) if n_read else 0
        if self._block * self.max_ticks < n_ticks or period > self.max_ticks:
            raise ValueError(f"{n_read} readings of {period} ticks exceed the noise block")
        start = self._block_rows(n_ticks, rng) if self._noisy else 0
        self._batch_start = start
        s = sensing
        return run_readings(self._plant, self._table, self._turb, self._ctrl, self._imu, self.x, self.cs,
                            command, period, first_left, n_read, self._noise, start, self._work,
                            self.records, s.counts, s.counts_per_rad, s.metres_per_count, s.grid,
                            s.rows, s.ranger_params, draws, s.kidnap, s.out_delta, s.out_counts,
                            s.out_imu, s.out_z, s.out_exp0, s.out_x, s.out_cs, s.out_volts)

    def rewind_noise(self, ticks_used: int) -> None:
        """After :meth:`run_readings`: only its first ``ticks_used`` ticks are kept (the state was
        set back to theirs), so the gyro noise of the rest is handed out again, in order."""
        if self._noisy:
            self._noise_at = self._batch_start + ticks_used

    @property
    def volts(self) -> np.ndarray:
        """The motor voltages applied in the last tick (a view of the scratch array)."""
        return self._work[_W_VOLTS]

    def _block_rows(self, n_ticks: int, rng: np.random.Generator) -> int:
        """First row of the next ``n_ticks`` rows of drawn noise (drawing a new block if needed)."""
        noise = self._noise
        at = self._noise_at
        if rng is not self._noise_rng:  # another generator: what was drawn from the last is not its
            self._noise_rng = rng
            at = noise.shape[0]
        if at + n_ticks > noise.shape[0]:
            left = noise.shape[0] - at  # drawn, not used yet: they come first
            noise[:left] = noise[at:]
            rng.standard_normal(out=noise[left:])
            at = 0
        self._noise_at = at + n_ticks
        return at

    @property
    def state(self) -> MotionState:
        """A copy of the current state."""
        return MotionState(self.x.copy(), self.cs.copy())
