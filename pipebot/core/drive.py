"""Running the plant and the two-phase controller: the step-able API and a perfect-knowledge runner.

Step-able API (for the closed-loop simulator, which drives it in chunks between filter updates)::

    model = make_motion_model(robot, controller, truth_route, gyro=sensors.gyro)
    state = initial_motion_state(model, s_m=0.0, phi_rad=..., psi_rad=...)
    chunk = advance(model, state, Phase1(0.3), n_ticks=12, rng=rng)     # ~1/16 s at 200 Hz
    chunk.state, chunk.event, chunk.t_s, chunk.column(Rec.S), chunk.wheel_angles_rad, ...

The plant always runs on the TRUTH route given to :func:`make_motion_model`; commands carry what
the controller knows from the MAP (a :class:`~pipebot.core.control.Phase2` is built from the map's
CT entry, a :class:`~pipebot.core.control.Stop` target is in map coordinates with the controller's
own position estimate). One tick is one wheel-PID period (``controller.pid_rate_hz``, default
5 ms): controller law, then one RK4 step of the plant. Time is ``t_s = tick * dt_s``.

:func:`run_drive` runs a whole route with perfect position knowledge: phase 2 from each turning CT
entry's ``s_m`` until the error check completes, stop at the stand-off from the END entry.
"""

from __future__ import annotations

import hashlib
import marshal
import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from pipebot.core import control as _control
from pipebot.core import dynamics as _dynamics
from pipebot.core.control import (
    Ctl,
    LqrDesign,
    Phase1,
    Phase2,
    Stop,
    controller_params,
    controller_tick,
    design_lqr,
    initial_controller_state,
    turn_axis,
)
from pipebot.core.dynamics import (
    N_STATE,
    RHO_AIR_KG_PER_M3,
    WORK_SHAPE,
    RouteTables,
    X,
    end_clearance,
    find_segment,
    local_geometry,
    njit,
    plant_params,
    plant_step,
    route_tables,
)
from pipebot.mission.control import Controller
from pipebot.mission.robot import Robot
from pipebot.units import RHO_WATER_KG_PER_M3


class Rec(IntEnum):
    """Columns of the per-tick record (:attr:`Chunk.records`)."""

    TICK = 0
    S = 1
    V = 2
    PHI = 3
    PSI = 4
    PHI_RATE = 5  # true body rates [rad/s] (what a perfect gyro reads)
    PSI_RATE = 6
    W1 = 7  # wheel speeds [rad/s]
    W2 = 8
    W3 = 9
    ANGLE1 = 10  # wheel angles [rad] (encoders)
    ANGLE2 = 11
    ANGLE3 = 12
    SLIP1 = 13  # 1 while the wheel slips (or spins free over an opening)
    SLIP2 = 14
    SLIP3 = 15
    CONTACT_LOST = 16  # bit mask of wheels over a branch opening
    JAMMED = 17
    PHASE = 18  # law in force: 1 or 2
    ROTATION = 19  # error-check rotation measured in the current phase 2 [rad]
    DONE = 20  # error check complete
    ENERGY_J = 21
    V_REF = 22
    VOLT1 = 23
    VOLT2 = 24
    VOLT3 = 25
    GYRO_TURN = 26  # measured rate about the map's turn axis in phase 2 [rad/s]


N_REC = len(Rec)


class Event(IntEnum):
    """Why :func:`advance` returned."""

    NONE = 0  # ran all the ticks asked for
    DONE = 1  # the error check completed (phase 2 -> 1)
    UNTIL = 2  # the true arc length reached the command's until_s_m
    JAM = 3  # the body met the wall
    END_HIT = 4  # the robot's front passed the end of the route
    NONFINITE = 5  # the state is not finite (a bug or absurd parameters)


def _kernel_fingerprint() -> int:
    """Hash of the compiled kernels' code in dynamics and control.

    numba's on-disk cache only notices edits to the file of the function it compiles; the loop
    below calls kernels in two other files, so their code is part of its cache key (a closure
    constant) and an edit there recompiles it.
    """
    h = hashlib.sha256()
    for mod in (_dynamics, _control):
        for name in sorted(vars(mod)):
            py = getattr(getattr(mod, name), "py_func", None)
            if py is not None and py.__module__ == mod.__name__:
                h.update(marshal.dumps(py.__code__))
    return int(h.hexdigest()[:12], 16)


def _make_loop(fingerprint: int):
    def run_ticks(pp, tab, cp, x, cs, cmd, n_ticks, noise, noise_start, rec, rec_every, stop_on_event, work):
        if fingerprint < 0:  # never; keeps the fingerprint in the compiled function's cache key
            return 0, 0, 0
        dt = cp[0]
        front = cp[34]
        length = cp[35]
        pwork = work  # rows [0, WORK_SHAPE[0]): plant_step's scratch; the last two: the controller's
        nw = work.shape[0]
        geo = work[nw - 2]
        volts = work[nw - 1]
        cs[17] = (x[9] + x[10] + x[11]) / 3.0
        # a chunk that starts a new phase-2 command restarts the error check (controller_tick)
        done0 = 0.0 if (cmd[0] == 2.0 and cs[22] != 2.0) else cs[15]
        n_rec = 0
        event = 0
        n = 0
        for k in range(n_ticks):
            seg = find_segment(tab, x[0], x[16])
            x[16] = seg
            local_geometry(tab, seg, x[0], geo)
            controller_tick(cp, x, cmd, cs, noise[noise_start + k, 0], noise[noise_start + k, 1], geo, volts)
            plant_step(pp, tab, x, volts, dt, pwork)
            cs[18] += 1.0
            n = k + 1
            if rec_every > 0 and int(cs[18]) % rec_every == 0 and n_rec < rec.shape[0]:
                row = rec[n_rec]
                row[0] = cs[18]
                for j in range(6):
                    row[1 + j] = x[j]
                row[3] = x[2]
                row[4] = x[4]
                row[5] = x[3]
                row[6] = x[5]
                for i in range(3):
                    row[7 + i] = x[6 + i]
                    row[10 + i] = x[9 + i]
                    row[13 + i] = 1.0 if x[13 + i] != 0.0 and (int(x[18]) >> i) & 1 == 0 else 0.0
                    row[23 + i] = volts[i]
                row[16] = x[18]
                row[17] = x[17]
                row[18] = cs[16]
                row[19] = cs[14]
                row[20] = cs[15]
                row[21] = x[12]
                row[22] = cs[0]
                row[26] = cs[19]
                n_rec += 1
            bad = False
            for j in range(13):
                if not math.isfinite(x[j]):
                    bad = True
            if bad:
                event = 5
                break
            if x[17] != 0.0:
                event = 3
                break
            if x[0] + front > length:
                event = 4
                break
            if stop_on_event:
                if cs[15] != done0 and cs[15] == 1.0:
                    event = 1
                    break
                if not math.isnan(cmd[2]) and x[0] >= cmd[2]:
                    event = 2
                    break
        return n, event, n_rec

    # neither allocates: compiled without numba's reference counting (dynamics.njit)
    ticks = njit(run_ticks, refcount=False)

    def run_readings(pp, tab, cp, x, cs, cmd, period, n_read, noise, noise_start, work, rec,
                     counts, counts_per_rad, metres_per_count, tgrid, trows, rpar, draws,
                     out_delta, out_z, out_exp0, out_x, out_cs, out_volts):
        volts = work[work.shape[0] - 1]
        n_sensors = trows.shape[0]
        j = -1
        for r in range(n_read):
            n, event, _ = ticks(pp, tab, cp, x, cs, cmd, period, noise, noise_start + r * period,
                                rec, 0, True, work)
            if event != 0 or n < period:
                return r, n, event
            c1 = math.floor(x[9] * counts_per_rad)
            c2 = math.floor(x[10] * counts_per_rad)
            c3 = math.floor(x[11] * counts_per_rad)
            out_delta[r] = ((c1 - counts[0]) + (c2 - counts[1]) + (c3 - counts[2])) \
                * metres_per_count / 3.0
            counts[0] = c1
            counts[1] = c2
            counts[2] = c3
            s = x[0]
            j = interval(tgrid, s, j)
            for i in range(n_sensors):
                e = interp_at(tgrid, trows[i], j, s)
                if i == 0:
                    out_exp0[r] = e
                out_z[r, i] = ranger_reading(rpar[i], e, draws[r, i, 0], draws[r, i, 1],
                                             draws[r, i, 2], draws[r, i, 3])
            for i in range(x.size):
                out_x[r, i] = x[i]
            for i in range(cs.size):
                out_cs[r, i] = cs[i]
            for i in range(volts.size):
                out_volts[r, i] = volts[i]
        return n_read, period, 0

    return ticks, njit(run_readings, refcount=False)


@njit
def interval(xp, x, hint):
    """``j`` with ``xp[j] <= x < xp[j + 1]`` (-1 left of ``xp[0]``, ``n - 1`` from ``xp[-1]``),
    trying ``hint`` first: ``bisect_right(xp, x) - 1``."""
    last = xp.size - 1
    if 0 <= hint < last and xp[hint] <= x < xp[hint + 1]:
        return hint
    lo = 0
    hi = xp.size
    while lo < hi:  # bisect_right
        mid = (lo + hi) >> 1
        if x < xp[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo - 1


@njit
def interp_at(xp, fp, j, x):
    """``numpy.interp(x, xp, fp)`` in interval ``j`` from :func:`interval`, with numpy's rules
    (and numbers): ``fp[0]`` left, ``fp[-1]`` at or right of ``xp[-1]``, ``fp[j]`` at ``xp[j]``, the
    slope from the other end if one end gives NaN; NaN at NaN."""
    if x != x:
        return x
    last = xp.size - 1
    if j < 0:
        return fp[0]
    if j >= last:
        return fp[last]
    x0 = xp[j]
    y0 = fp[j]
    if x0 == x:
        return y0
    y1 = fp[j + 1]
    x1 = xp[j + 1]
    slope = (y1 - y0) / (x1 - x0)
    out = slope * (x - x0) + y0
    if out != out:
        out = slope * (x - x1) + y1
        if out != out and y0 == y1:
            out = y0
    return out


@njit
def ranger_reading(par, distance_m, normal, u, spurious01, dropout01):
    """One ranger reading from a geometric echo distance and its draws (a standard normal, three
    uniforms on [0, 1)); ``par``: (reading per metre, min, max, noise std, resolution, spurious
    probability, dropout probability). The scalar form of
    :meth:`pipebot.core.sensors.RangerModel.measure`."""
    zmin = par[1]
    zmax = par[2]
    res = par[4]
    clean = distance_m * par[0]
    if not clean < zmax:  # also NaN/inf: no echo
        clean = zmax
    if clean < zmin:
        clean = zmin
    z = clean + par[3] * normal
    if u < par[5]:
        z = zmin + (zmax - zmin) * spurious01
    if res > 0:
        z = round(z / res) * res
    z = min(max(z, zmin), zmax)
    if (clean >= zmax and u >= par[5]) or dropout01 < par[6]:
        z = zmax
    return z


_LOOP = None


def _loop():
    global _LOOP
    if _LOOP is None:
        _LOOP = _make_loop(_kernel_fingerprint())
    return _LOOP[0]


def _readings_loop():
    _loop()
    return _LOOP[1]


# ----------------------------------------------------------------------------------------------
# Step-able API


@dataclass(frozen=True)
class MotionModel:
    """Everything the kernel needs for one robot on one truth route (build with make_motion_model)."""

    robot: Robot
    controller: Controller
    plant: np.ndarray  # plant parameters (dynamics.P)
    tables: RouteTables  # truth geometry
    ctrl: np.ndarray  # controller parameters (control.C)
    design: LqrDesign
    dt_s: float
    gyro_noise_std_rad_per_s: float


def make_motion_model(robot: Robot, controller: Controller, truth_route, *, gyro=None,
                      design_diameter_m: float | None = None, medium: str = "water") -> MotionModel:
    """Build the motion model: plant on ``truth_route``, LQR designed at ``design_diameter_m``.

    Parameters
    ----------
    robot, controller
        The mission's ``robot`` and ``controller`` sections.
    truth_route
        The compiled :class:`~pipebot.core.route.Route` the plant runs on (the world).
    gyro
        The mission's ``sensors.gyro`` (bias, white noise per PID tick) for the error check and the
        stabilizer's rates; None: a perfect gyro.
    design_diameter_m
        Pipe diameter the LQR is designed for; default the route's first diameter.
    medium
        What fills the pipe, ``"water"`` or ``"air"`` (the mission's ``sensors.medium``): the
        fluid density of the drag.
    """
    if medium not in ("water", "air"):
        raise ValueError(f"medium must be 'water' or 'air', got {medium!r}")
    rho_f = RHO_WATER_KG_PER_M3 if medium == "water" else RHO_AIR_KG_PER_M3
    d = truth_route.segments[0].diameter_start_m if design_diameter_m is None else design_diameter_m
    design = design_lqr(robot, controller.lqr, d)
    bias = 0.0 if gyro is None else gyro.bias_rad_per_s
    std = 0.0 if gyro is None else gyro.noise_std_rad_per_s
    cp = controller_params(robot, controller, design, route_length_m=truth_route.length_m,
                           gyro_bias_rad_per_s=bias, gyro_noise_std_rad_per_s=std)
    return MotionModel(robot, controller, plant_params(robot, fluid_density_kg_per_m3=rho_f).values,
                       route_tables(truth_route), cp,
                       design, 1.0 / controller.pid_rate_hz, std)


@dataclass(frozen=True)
class MotionState:
    """Plant state (:class:`~pipebot.core.dynamics.X`) and controller state (:class:`Ctl`)."""

    plant: np.ndarray
    ctrl: np.ndarray

    @property
    def tick(self) -> int:
        return int(self.ctrl[Ctl.TICK])

    def t_s(self, dt_s: float) -> float:
        return self.tick * dt_s


def initial_motion_state(model: MotionModel, *, s_m: float = 0.0, phi_rad: float = 0.0,
                         psi_rad: float = 0.0) -> MotionState:
    """At rest at arc length ``s_m`` with the given attitude relative to the pipe."""
    if not 0.0 <= s_m < model.tables.length_m:
        raise ValueError(f"s_m must lie on the route [0, {model.tables.length_m:.3f}) m, got {s_m}")
    x = np.zeros(N_STATE)
    x[X.S] = s_m
    x[X.PHI] = phi_rad
    x[X.PSI] = psi_rad
    tab = model.tables.table
    x[X.SEGMENT] = int(np.searchsorted(tab[:, 0], s_m, side="right") - 1)
    return MotionState(x, initial_controller_state())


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
        :class:`~pipebot.core.control.Phase1`, :class:`~pipebot.core.control.Phase2` or
        :class:`~pipebot.core.control.Stop` (or its ``as_array()``, to save the conversion).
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
    if model.gyro_noise_std_rad_per_s > 0 and n_ticks > 0:
        noise = rng.standard_normal((n_ticks, 2))
    else:
        noise = np.zeros((max(n_ticks, 1), 2))
    t0 = int(cs[Ctl.TICK])
    n_rec_max = 0 if record_every == 0 else (t0 + n_ticks) // record_every - t0 // record_every
    rec = np.empty((max(n_rec_max, 0), N_REC))
    if work is None:
        work = np.zeros((WORK_SHAPE[0] + 2, WORK_SHAPE[1]))
    n, event, n_rec = _loop()(model.plant, model.tables.table, model.ctrl, x, cs, cmd, int(n_ticks),
                              noise, 0, rec, int(record_every), bool(stop_on_event), work)
    return Chunk(MotionState(x, cs), int(n), Event(int(event)), rec[:n_rec], model.dt_s)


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
        self._noise = np.zeros((max_ticks * noise_block, 2))
        self._block = noise_block
        self._noise_at = self._noise.shape[0]  # first unused row of a drawn block (none drawn yet)
        self._noise_rng: np.random.Generator | None = None
        self._batch_start = 0
        self._work = np.zeros((WORK_SHAPE[0] + 2, WORK_SHAPE[1]))
        self._noisy = model.gyro_noise_std_rad_per_s > 0
        self._fn = _loop()
        self._plant, self._table, self._ctrl = model.plant, model.tables.table, model.ctrl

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
        return self._fn(self._plant, self._table, self._ctrl, self.x, self.cs, command, n_ticks, noise,
                        start, self.records, self.record_every, stop_on_event, self._work)

    def run_readings(self, command: np.ndarray, period: int, n_read: int, rng: np.random.Generator,
                     sensing, out) -> tuple[int, int, int]:
        """Run ``n_read`` reading periods of ``period`` ticks in one compiled call, reading the
        encoders and rangers at the end of each (the closed-loop simulator's fast path).

        ``sensing``: ``(counts, counts_per_rad, metres_per_count, truth_grid, truth_rows,
        ranger_params, draws)`` (``counts``: int64 (3,), updated; ``draws``: (n_read, k, 4)).
        ``out``: ``(delta, z, expected0, x, cs, volts)`` arrays with at least ``n_read`` rows,
        filled per completed reading (the state after it). Returns ``(readings completed, ticks run
        in the next one, event)``: an event (or a short period) ends the call inside reading
        ``readings completed``, after that many ticks. The gyro noise is the same as step by step
        (``noise_block`` > 1 is needed to hold ``n_read * period`` rows); :meth:`rewind_noise`
        gives back what a discarded tail did not use.
        """
        n_ticks = period * n_read
        if self._block * self.max_ticks < n_ticks or period > self.max_ticks:
            raise ValueError(f"{n_read} readings of {period} ticks exceed the noise block")
        start = self._block_rows(n_ticks, rng) if self._noisy else 0
        self._batch_start = start
        counts, cpr, mpc, tgrid, trows, rpar, draws = sensing
        delta, z, exp0, xs, css, volts = out
        return _readings_loop()(self._plant, self._table, self._ctrl, self.x, self.cs, command,
                                period, n_read, self._noise, start, self._work, self.records,
                                counts, cpr, mpc, tgrid, trows, rpar, draws, delta, z, exp0, xs,
                                css, volts)

    def rewind_noise(self, ticks_used: int) -> None:
        """After :meth:`run_readings`: only its first ``ticks_used`` ticks are kept (the state was
        set back to theirs), so the gyro noise of the rest is handed out again, in order."""
        if self._noisy:
            self._noise_at = self._batch_start + ticks_used

    @property
    def volts(self) -> np.ndarray:
        """The motor voltages applied in the last tick (a view of the controller's buffer)."""
        return self._work[self._work.shape[0] - 1]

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


# ----------------------------------------------------------------------------------------------
# Geometry helpers for reports


def jam_limit_rad(robot: Robot, diameter_m: float, radius_m: float | None, direction: str | None,
                  *, outward: bool = True) -> float:
    """Heading error at which the body jams in a bend (or straight pipe: radius None) [rad].

    ``outward``: the nose turned toward the bend's outer wall (the robot under-steering, as with
    equal wheel speeds); otherwise toward the inner wall. Found by bisection on the kernel's
    :func:`~pipebot.core.dynamics.end_clearance`.
    """
    if direction is None:
        b_phi, b_psi, n_l, n_u, kappa = 1.0, 0.0, 1.0, 0.0, 0.0
    else:
        b_phi, b_psi = turn_axis(direction)
        n_l, n_u = b_phi, b_psi  # b = t x n gives (b_phi, b_psi) = (n_l, n_u)
        kappa = 0.0 if radius_m is None else 1.0 / radius_m
    sign = -1.0 if outward else 1.0
    half, hub, r = 0.5 * robot.body_length_m, robot.hub_radius_m, diameter_m / 2

    def clear(a):
        return end_clearance(sign * a * b_phi, sign * a * b_psi, kappa, n_l, n_u, r, half, hub)

    lo, hi = 0.0, 1.4
    if clear(hi) >= 0:
        return hi
    if clear(lo) < 0:
        return 0.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if clear(mid) >= 0:
            lo = mid
        else:
            hi = mid
    return lo


def settling_time_s(t_s: np.ndarray, phi_rad: np.ndarray, psi_rad: np.ndarray, *,
                    band_rad: float = math.radians(2.0), t_start_s: float = 0.0) -> float:
    """First time after ``t_start_s`` from which |phi| and |psi| stay inside ``band_rad``.

    ``nan`` if they are outside the band at the last sample.
    """
    outside = (np.abs(phi_rad) >= band_rad) | (np.abs(psi_rad) >= band_rad)
    if outside.size == 0 or outside[-1]:
        return math.nan
    idx = np.nonzero(outside)[0]
    if idx.size == 0:
        return max(0.0, float(t_s[0]) - t_start_s)
    return float(t_s[idx[-1] + 1]) - t_start_s


# ----------------------------------------------------------------------------------------------
# Perfect-knowledge runner


@dataclass(frozen=True)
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
    failure: str | None  # None, "jam", "end_hit", "timeout", "nonfinite", "battery_empty"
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
        return settling_time_s(self.t_s, self.phi_rad, self.psi_rad)

    @property
    def configurations_passed(self) -> int:
        return sum(c.passed for c in self.configurations)


def run_drive(plan_or_route, mission, *, rng: np.random.Generator, vva: bool | None = None,
              record_every: int = 1, time_limit_s: float | None = None, ideal_gyro: bool = False,
              initial_phi_deg: float | None = None, initial_psi_deg: float | None = None,
              start_s_m: float | None = None, speed_m_per_s: float | None = None,
              settle_s: float = 1.0) -> DriveResult:
    """Run the whole route with perfect position knowledge (paper Figs. 3, 5, 9 as scenarios).

    Phase 1 until the true arc length reaches a turning CT entry's ``s_m``; phase 2 (VVA + error
    check, from that entry) until the error check completes; back to phase 1; after the last turn,
    stop with the robot's front ``controller.standoff_m`` before the END and hold, stabilized,
    for ``settle_s``. Configurations passed straight (tee/cross run, reducer) stay in phase 1.

    Parameters
    ----------
    plan_or_route
        A :class:`~pipebot.core.planning.Plan` or a compiled Route (truth = map).
    mission
        The mission (robot, controller, sensors.gyro, scenario initial state and start).
    rng
        Gyro noise.
    vva
        Override ``controller.vva`` (False: equal wheel speeds in phase 2).
    record_every
        Record every k-th tick.
    time_limit_s
        Simulated time limit; default 3x the planned duration plus 30 s.
    ideal_gyro
        Ignore the mission's gyro bias and noise.
    initial_phi_deg, initial_psi_deg, start_s_m, speed_m_per_s
        Override the scenario's initial state / the cruise speed.
    """
    route = getattr(plan_or_route, "route", plan_or_route)
    robot, ctl_cfg, scen = mission.robot, mission.controller, mission.scenario
    model = make_motion_model(robot, ctl_cfg, route, gyro=None if ideal_gyro else mission.sensors.gyro,
                              medium=mission.sensors.medium)
    dt = model.dt_s
    speed = ctl_cfg.speed_m_per_s if speed_m_per_s is None else speed_m_per_s
    bend_speed = ctl_cfg.bend_speed_m_per_s or speed
    use_vva = ctl_cfg.vva if vva is None else vva
    s0 = scen.start_s_m if start_s_m is None else start_s_m
    phi0 = scen.initial_phi_deg if initial_phi_deg is None else initial_phi_deg
    psi0 = scen.initial_psi_deg if initial_psi_deg is None else initial_psi_deg
    state = initial_motion_state(model, s_m=s0, phi_rad=math.radians(phi0), psi_rad=math.radians(psi0))
    length = route.length_m
    stop_s = length - ctl_cfg.standoff_m - robot.front_offset_m
    limit_s = (3.0 * (length - s0) / speed + 30.0) if time_limit_s is None else time_limit_s
    n_limit = int(math.ceil(limit_s / dt))
    chunk_ticks = int(round(1.0 / dt))
    work = np.zeros((WORK_SHAPE[0] + 2, WORK_SHAPE[1]))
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
                failure = {Event.JAM: "jam", Event.END_HIT: "end_hit", Event.NONFINITE: "nonfinite"}[ch.event]
                return ch.event
            if ch.event in (Event.DONE, Event.UNTIL):
                return ch.event
            if state.plant[X.ENERGY_J] > robot.battery_capacity_wh * 3600.0:
                failure = "battery_empty"
                return Event.NONE
        if failure is None and state.tick >= n_limit:
            failure = "timeout"
        return Event.NONE

    for e in route.ct:
        if not e.action.value.startswith("turn") or e.s_m < s0 or failure is not None:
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
            e.index, e.type.value, e.action.value, e.s_m, e.angle_deg, e.radius_m, e.direction,
            t_start, state.t_s(dt), math.degrees(state.ctrl[Ctl.ROT]),
            math.degrees(turned + rel1 - rel0), math.degrees(float(heading.max())),
            math.degrees(jam_limit_rad(robot, e.diameter_m, e.radius_m, e.direction)),
            ev == Event.DONE and failure is None))
        if ev != Event.DONE:
            break

    if failure is None:
        # stop at the stand-off, then hold until settled (or the time limit)
        settle_ticks = int(round(settle_s / dt))
        stop_cmd = Stop(stop_s, None, speed)
        while failure is None:
            run(stop_cmd, until_event=False, max_ticks=chunk_ticks)
            x = state.plant
            if failure == "timeout":
                break
            if abs(x[X.S] - stop_s) < 0.005 and abs(x[X.V]) < 0.002:
                run(stop_cmd, until_event=False, max_ticks=settle_ticks)
                break
    recs = np.concatenate(pieces) if pieces else np.empty((0, N_REC))
    t_rec = recs[:, Rec.TICK] * dt
    for e in route.ct:
        if e.action.value.startswith("turn") or e.type.value == "end" or e.s_m < s0:
            continue
        inside = (recs[:, Rec.S] >= e.s_m) & (recs[:, Rec.S] <= e.s_m + e.length_m)
        through = np.nonzero(recs[:, Rec.S] >= e.s_m + e.length_m)[0]
        heading = np.hypot(recs[inside, Rec.PHI], recs[inside, Rec.PSI])
        t_in = t_rec[np.argmax(inside)] if inside.any() else math.nan
        configs.append(ConfigResult(
            e.index, e.type.value, e.action.value, e.s_m, 0.0, None, None, float(t_in),
            float(t_rec[through[0]]) if through.size else math.nan, 0.0, 0.0,
            math.degrees(float(heading.max())) if heading.size else math.nan,
            math.degrees(jam_limit_rad(robot, e.diameter_m, None, None)), bool(through.size)))
    configs.sort(key=lambda c: c.index)
    x = state.plant
    final_front_gap = length - (x[X.S] + robot.front_offset_m)
    reached = failure is None and abs(final_front_gap - ctl_cfg.standoff_m) < 0.0254
    if failure == "timeout" and abs(final_front_gap - ctl_cfg.standoff_m) < 0.0254:
        failure, reached = None, True
    return DriveResult(recs[:, Rec.TICK] * dt, recs, tuple(configs), bool(reached), failure, float(x[X.S]),
                       float(final_front_gap), float(stop_s), float(x[X.ENERGY_J]) / 3600.0, dt,
                       model.design)
