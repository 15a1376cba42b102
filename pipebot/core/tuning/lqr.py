"""Tuning the phase-1 stabilizer: LQR weights searched against the nonlinear closed loop.

LQR (paper Sec. III, Eq. 4; ``docs/tuning.md``)
    The weights keep the shape Bryson's rule gives them (:func:`~pipebot.core.control.bryson_weights`:
    ``Q = diag(1/phi_m^2, 1/rate_m^2, 1/phi_m^2, 1/rate_m^2)``, ``R = I / F_m^2``, phi_m and rate_m
    from the mission) and one knob is searched: the corrective wheel force F_m accepted at phi_m.
    Only the ratio of Q to R shapes K, so F_m spans the whole family from "the springs alone" to
    bang-bang. Each candidate is run in the NONLINEAR closed loop (the numba plant and controller of
    :mod:`pipebot.core.drive`, from rest at the initial deviations, accelerating to the cruise
    speed) at the mission's operating points (:func:`operating_points`). The tuned design is the
    gentlest one (smallest F_m, i.e. the least corrective force) whose response settles into the
    +-band within the target settling time at every operating point, whose linear closed-loop
    poles have at least the target damping ratio, without reaching a hard limit: a wheel slipping
    (traction), a motor voltage at the battery's (the motor's torque), or a closed-loop pole too
    fast for the LQR's sampling rate. The stabilizer's own force clamp
    (``controller.lqr_force_limit_n``) may saturate; when the target cannot be met it is often the
    limit that binds, and the result names it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from pipebot.core.outcomes import FAILURE_OF_EVENT
from pipebot.core.robot.commands import Phase1
from pipebot.core.robot.control import Ctl
from pipebot.core.robot.lqr import LqrDesign, design_lqr
from pipebot.core.robot.plant import C_PSI
from pipebot.core.tuning.common import (
    _ROUND_DIGITS,
    HARD_LIMITS,
    LIMIT_TEXT,
    LQR_FORCE_LIMIT,
    LQR_RATE,
    MOTOR_VOLTAGE,
    SEARCH_RANGE,
    TRACTION,
    OperatingPoint,
    _one_blas_thread,
    _test_route,
)
from pipebot.mission.control import Controller, LqrWeights
from pipebot.mission.robot import Robot
from pipebot.units import G_M_PER_S2

_F_GRID_N = tuple(10.0 ** (k / 4.0) for k in range(-12, 9))  # the searched F_m [N]
_BISECT_STEPS = 12


# ----------------------------------------------------------------------------------------------
# LQR: targets and operating points


@dataclass(frozen=True)
class LqrTarget:
    """What the stabilizer must do (paper Fig. 3: initial deviations gone within 2 s).

    Attributes
    ----------
    settling_time_s
        |phi| and |psi| inside ``band_rad`` from this time on [s].
    initial_phi_rad, initial_psi_rad
        Initial deviations, from rest [rad].
    band_rad
        Settling band (the paper's +-2 deg).
    min_damping_ratio
        Smallest damping ratio of the linear closed-loop poles (0.7: ~5 % overshoot). Without it
        the gentlest design would be no control at all: the arm springs alone bring 10 deg inside
        2 deg in about 1.2 s, ringing at zeta ~ 0.1.
    min_lqr_rate_ratio
        The LQR's sampling frequency ``2 pi lqr_rate_hz`` must be at least this many times the
        fastest closed-loop pole's magnitude [-].
    tail_s
        The response is simulated for ``settling_time_s + tail_s`` (it must stay in the band).
    """

    settling_time_s: float = 2.0
    initial_phi_rad: float = math.radians(10.0)
    initial_psi_rad: float = math.radians(10.0)
    band_rad: float = math.radians(2.0)
    min_damping_ratio: float = 0.7
    min_lqr_rate_ratio: float = 10.0
    tail_s: float = 1.0

    def __post_init__(self):
        if not self.settling_time_s > 0:
            raise ValueError(f"settling_time_s must be > 0, got {self.settling_time_s}")
        for name in ("initial_phi_rad", "initial_psi_rad"):
            v = getattr(self, name)
            if not abs(v) < math.radians(45.0):
                raise ValueError(f"{name} must lie within +-45 deg, got {math.degrees(v):g} deg")
        if not 0 < self.band_rad < math.radians(45.0):
            raise ValueError(f"band_rad must lie in (0, 45 deg), got {self.band_rad}")
        if not 0 <= self.min_damping_ratio < 1:
            raise ValueError(f"min_damping_ratio must lie in [0, 1), got {self.min_damping_ratio}")
        if not self.min_lqr_rate_ratio > 0:
            raise ValueError(f"min_lqr_rate_ratio must be > 0, got {self.min_lqr_rate_ratio}")
        if not self.tail_s > 0:
            raise ValueError(f"tail_s must be > 0, got {self.tail_s}")

    @property
    def window_s(self) -> float:
        """Simulated length of each response [s]."""
        return self.settling_time_s + self.tail_s


# ----------------------------------------------------------------------------------------------
# LQR: one candidate in the nonlinear loop


@dataclass(frozen=True)
class Response:
    """The nonlinear closed-loop response of one design at one operating point.

    ``peak_wheel_force_n`` is the largest axial contact force of a wheel (stabilizer, feed-forward
    and propulsion together; from the motor torque and the wheel's acceleration, averaged over
    each step); ``traction_limit_n`` the smallest ``mu N_i`` of the three wheels there.
    """

    point: OperatingPoint
    settling_time_s: float  # nan: not inside the band at the end of the window
    peak_lqr_force_n: float  # largest |u_i| of Eq. (4) after the clamp
    peak_wheel_force_n: float
    traction_limit_n: float
    peak_voltage_v: float
    slipped: bool
    force_clamped: bool
    voltage_saturated: bool
    event: str  # "none", or the Failure it stands for: jam | hit_end | diverged
    first_reached_s: tuple[tuple[str, float], ...] = ()  # (limit, first time reached), in time order

    @property
    def traction_used(self) -> float:
        """Peak wheel force over the traction available to that wheel (max over wheels) [-]."""
        return self.peak_wheel_force_n / self.traction_limit_n if self.traction_limit_n > 0 else math.inf


@dataclass(frozen=True)
class LqrCandidate:
    """A weight choice, its LQR design and its nonlinear responses."""

    weights: LqrWeights
    design: LqrDesign
    responses: tuple[Response, ...]
    lqr_rate_hz: float
    force_limit_n: float
    voltage_max_v: float

    @property
    def gain(self) -> np.ndarray:
        """K of Eq. (4), (3, 4) [N/rad, N s/rad]."""
        return self.design.gain

    @property
    def damping_ratio(self) -> float:
        """Smallest damping ratio of the linear closed-loop poles."""
        p = self.design.closed_loop_poles
        return float(np.min(-np.real(p) / np.abs(p)))

    @property
    def fastest_pole_rad_per_s(self) -> float:
        return float(np.max(np.abs(self.design.closed_loop_poles)))

    @property
    def lqr_rate_ratio(self) -> float:
        """``2 pi lqr_rate_hz / |p|max``: LQR samples per radian of the fastest pole [-]."""
        return 2 * math.pi * self.lqr_rate_hz / self.fastest_pole_rad_per_s

    @property
    def settling_time_s(self) -> float:
        """Worst settling time over the operating points (nan if one does not settle)."""
        t = [r.settling_time_s for r in self.responses]
        return math.nan if any(math.isnan(x) for x in t) else max(t)

    @property
    def peak_wheel_force_n(self) -> float:
        return max(r.peak_wheel_force_n for r in self.responses)

    @property
    def peak_lqr_force_n(self) -> float:
        return max(r.peak_lqr_force_n for r in self.responses)

    @property
    def peak_voltage_v(self) -> float:
        return max(r.peak_voltage_v for r in self.responses)

    @property
    def traction_used(self) -> float:
        return max(r.traction_used for r in self.responses)

    def limits_reached(self, target: LqrTarget) -> tuple[str, ...]:
        """Every limit the design reaches (hard ones and the stabilizer's force clamp): those of
        the response in the order it first reaches them (earliest over the operating points),
        then the LQR rate (a property of the linear design)."""
        first: dict[str, float] = {}
        for r in self.responses:
            for name, t in r.first_reached_s:
                first[name] = min(t, first.get(name, math.inf))
        rate = [LQR_RATE] if self.lqr_rate_ratio < target.min_lqr_rate_ratio else []
        return tuple(sorted(first, key=lambda k: (first[k], k)) + rate)

    def violations(self, target: LqrTarget) -> tuple[str, ...]:
        """The hard limits reached (the design is not admissible)."""
        return tuple(x for x in self.limits_reached(target) if x in HARD_LIMITS)

    def performs(self, target: LqrTarget) -> bool:
        """Settles in time everywhere (and without a jam) with the required damping."""
        t = self.settling_time_s
        return (not math.isnan(t) and t <= target.settling_time_s
                and all(r.event == "none" for r in self.responses)
                and self.damping_ratio >= target.min_damping_ratio - 1e-12)

    def meets(self, target: LqrTarget) -> bool:
        """Performs and reaches no hard limit."""
        return self.performs(target) and not self.violations(target)




def simulate_response(robot: Robot, controller: Controller, point: OperatingPoint, target: LqrTarget,
                      *, medium: str = "water", design_diameter_m: float | None = None) -> Response:
    """Run the nonlinear closed loop from the target's initial deviations at ``point``.

    From rest on a straight of the point's diameter, slope and flow: phase 1 (LQR + wheel PID of
    ``controller``, the LQR designed at ``design_diameter_m``, default the point's diameter) at
    the cruise speed ``controller.speed_m_per_s`` for ``target.window_s``, with an ideal IMU and
    the initial attitude given to the controller (the design is judged on the stabilizer, not on
    the estimator). The LQR forces are read after every LQR update, so a
    saturated clamp is seen exactly.
    """
    from pipebot.core.loop.motion import MotionStepper, initial_motion_state, make_motion_model
    from pipebot.core.loop.ticks import Rec
    from pipebot.core.metrics import settling_time_s as settling

    speed = controller.speed_m_per_s
    length = speed * target.window_s * 1.5 + robot.body_length_m + 1.0
    route = _test_route(point, length)
    model = make_motion_model(robot, controller, route, imu=None, medium=medium,
                              design_diameter_m=design_diameter_m)
    state = initial_motion_state(model, phi_rad=target.initial_phi_rad, psi_rad=target.initial_psi_rad,
                                 attitude_known=True)
    n_lqr = int(round(controller.pid_rate_hz / controller.lqr_rate_hz))
    n_total = int(math.ceil(target.window_s / model.dt_s / n_lqr)) * n_lqr
    stepper = MotionStepper(model, state, max_ticks=n_lqr)
    rng = np.random.default_rng(0)  # never drawn: the IMU is ideal
    cmd = Phase1(speed).as_array()
    recs = np.empty((n_total, stepper.records.shape[1]))
    u_peak = 0.0
    t_clamp = math.nan
    clamp = controller.lqr_force_limit_n * (1 - 1e-9)
    n = 0
    event = 0
    while n < n_total:
        ticks, event, n_rec = stepper.step(cmd, n_lqr, rng, stop_on_event=False)
        recs[n:n + n_rec] = stepper.records[:n_rec]
        n += n_rec
        cs = stepper.cs
        u = max(abs(cs[Ctl.U1]), abs(cs[Ctl.U2]), abs(cs[Ctl.U3]))
        u_peak = max(u_peak, u)
        if u >= clamp and math.isnan(t_clamp):
            t_clamp = (n - n_lqr) * model.dt_s  # the update at the chunk's first tick
        if event >= 3 or ticks < n_lqr:
            break
    recs = recs[:n]
    dt = model.dt_s
    t = recs[:, Rec.TICK] * dt
    t_settle = settling(t, recs[:, Rec.PHI], recs[:, Rec.PSI], band_rad=target.band_rad)
    failure = FAILURE_OF_EVENT.get(int(event))
    name = "none" if failure is None else failure.value
    if name != "none" or n < n_total:
        t_settle = math.nan
    # wheel contact forces from the torque balance J dw/dt = tau - R F (step averages)
    m = robot.motor
    w = recs[:, Rec.W1:Rec.W3 + 1]
    w_prev = np.vstack([np.zeros((1, 3)), w[:-1]])
    volts = recs[:, Rec.VOLT1:Rec.VOLT3 + 1]
    w_mid = 0.5 * (w + w_prev)
    kt_g = m.torque_constant_nm_per_a * m.gear_ratio
    tau = (m.gear_efficiency * kt_g * (volts - kt_g * w_mid) / m.resistance_ohm
           - m.viscous_friction_nm_s_per_rad * m.gear_ratio**2 * w_mid)
    force = (tau - robot.wheel_drive_inertia_kg_m2 * (w - w_prev) / dt) / robot.wheel_radius_m
    normal = (robot.spring_normal_force_n
              + (2.0 / 3.0) * robot.mass_kg * G_M_PER_S2 * math.cos(point.slope_rad) * C_PSI)
    traction = robot.friction_coefficient * np.maximum(normal, 0.0)
    used = np.max(np.abs(force), axis=0) / np.where(traction > 0, traction, np.inf)
    worst = int(np.argmax(used))
    v_peak = float(np.max(np.abs(volts))) if len(volts) else 0.0
    t_start = t - dt  # records hold the state after each tick; the tick began dt earlier

    def first(mask: np.ndarray) -> float:
        return float(t_start[np.argmax(mask)]) if mask.any() else math.nan

    reached = [(LQR_FORCE_LIMIT, t_clamp),
               (MOTOR_VOLTAGE, first(np.any(np.abs(volts) >= m.voltage_max_v * (1 - 1e-9), axis=1))),
               (TRACTION, first(np.any(recs[:, Rec.SLIP1:Rec.SLIP3 + 1] != 0, axis=1)))]
    reached = tuple(sorted(((k, v) for k, v in reached if not math.isnan(v)), key=lambda kv: kv[1]))
    return Response(
        point=point,
        settling_time_s=float(t_settle),
        peak_lqr_force_n=u_peak,
        peak_wheel_force_n=float(np.max(np.abs(force[:, worst]))) if len(force) else 0.0,
        traction_limit_n=float(traction[worst]),
        peak_voltage_v=v_peak,
        slipped=bool(np.any(recs[:, Rec.SLIP1:Rec.SLIP3 + 1] != 0)),
        force_clamped=u_peak >= controller.lqr_force_limit_n * (1 - 1e-9),
        voltage_saturated=v_peak >= m.voltage_max_v * (1 - 1e-9),
        event=name,
        first_reached_s=reached,
    )


def evaluate_lqr(robot: Robot, controller: Controller, weights: LqrWeights,
                 points: tuple[OperatingPoint, ...], target: LqrTarget, *, medium: str = "water",
                 design_diameter_m: float | None = None) -> LqrCandidate:
    """Design the LQR for ``weights`` (at the first point's diameter) and run it at every point."""
    if not points:
        raise ValueError("points must hold at least one operating point")
    d = points[0].diameter_m if design_diameter_m is None else design_diameter_m
    design = design_lqr(robot, weights, d)
    ctl_w = controller.model_copy(update={"lqr": weights})
    responses = tuple(simulate_response(robot, ctl_w, p, target, medium=medium, design_diameter_m=d)
                      for p in points)
    return LqrCandidate(weights, design, responses, controller.lqr_rate_hz, controller.lqr_force_limit_n,
                        robot.motor.voltage_max_v)


# ----------------------------------------------------------------------------------------------
# LQR: the search


@dataclass(frozen=True)
class LqrTuning:
    """Result of :func:`tune_lqr`.

    ``candidate`` is the tuned design when ``feasible``; otherwise the admissible design that
    came closest (the fastest settling one that reaches no hard limit), or the gentlest one when
    none is admissible. ``binding_limit`` names what prevents the target (None when feasible);
    ``active`` says what set the tuned design: ``"settling_time"``, ``"damping"`` or
    ``"search_range"`` (the gentlest design searched already meets everything).
    """

    target: LqrTarget
    feasible: bool
    candidate: LqrCandidate
    binding_limit: str | None
    active: str | None
    message: str
    points: tuple[OperatingPoint, ...]
    sweep: tuple[LqrCandidate, ...] = field(repr=False)

    @property
    def weights(self) -> LqrWeights:
        return self.candidate.weights


def tune_lqr(robot: Robot, controller: Controller, points: tuple[OperatingPoint, ...],
             target: LqrTarget = LqrTarget(), *, medium: str = "water",
             design_diameter_m: float | None = None,
             progress: Callable[[int, int], None] | None = None) -> LqrTuning:
    """Choose the LQR weights for a settling-time target, validated in the nonlinear loop.

    Bryson's rule (``controller.lqr``'s max_angle_deg and max_rate_deg_per_s) fixes the shape
    of Q and R; the force allowance F_m (``max_wheel_force_n``) is searched on a log grid from
    1 mN to 100 N and refined by bisection. The result is the smallest F_m whose nonlinear
    responses at every operating point meet the target (:meth:`LqrCandidate.meets`).

    Parameters
    ----------
    robot, controller
        The mission's sections; the wheel PID, rates, force clamp and cruise speed are used as
        they are.
    points
        Operating points (:func:`operating_points`); the LQR is designed at the first one's
        diameter unless ``design_diameter_m`` is given.
    target
        Settling time, initial deviations, band, damping, sampling-rate ratio.
    medium
        ``"water"`` or ``"air"`` (drag).
    progress
        Called as ``progress(done, total)`` after each candidate (a CLI shows a bar with it).

    Returns
    -------
    LqrTuning
        The design, whether it meets the target and, if not, the binding limit.
    """
    with _one_blas_thread():
        return _tune_lqr(robot, controller, points, target, medium, design_diameter_m, progress)


def _tune_lqr(robot, controller, points, target, medium, design_diameter_m, progress) -> LqrTuning:
    base = controller.lqr
    total = len(_F_GRID_N) + _BISECT_STEPS + 1
    done = 0

    def run(force_n: float) -> LqrCandidate:
        nonlocal done
        w = base.model_copy(update={"max_wheel_force_n": force_n})
        c = evaluate_lqr(robot, controller, w, points, target, medium=medium,
                         design_diameter_m=design_diameter_m)
        done += 1
        if progress is not None:
            progress(min(done, total), total)
        return c

    sweep = [run(f) for f in _F_GRID_N]
    ok = [c.meets(target) for c in sweep]
    if not any(ok):
        if progress is not None:
            progress(total, total)
        cand, binding = _diagnose(sweep, target)
        t = cand.settling_time_s
        got = "does not settle within the window" if math.isnan(t) else f"settles in {t:.3f} s"
        which = ("Even the gentlest design searched reaches it; it" if cand.violations(target)
                 else "The closest admissible design")
        msg = (f"a settling time of {target.settling_time_s:g} s cannot be met; limited by "
               f"{LIMIT_TEXT[binding]}. {which} {got} with damping ratio {cand.damping_ratio:.2f} "
               f"(max_wheel_force_n = {cand.weights.max_wheel_force_n:g} N)")
        return LqrTuning(target, False, cand, binding, None, msg, points, tuple(sweep))
    k = ok.index(True)
    best = sweep[k]
    if k == 0:
        active = "search_range"
    else:
        lo, hi = _F_GRID_N[k - 1], _F_GRID_N[k]
        failing = sweep[k - 1]
        for _ in range(_BISECT_STEPS):
            mid = math.sqrt(lo * hi)
            c = run(mid)
            if c.meets(target):
                hi, best = mid, c
            else:
                lo, failing = mid, c
        active = "damping" if failing.damping_ratio < target.min_damping_ratio else "settling_time"
        # report a value with 4 significant digits, rounded up (towards the feasible side)
        f_round = _ceil_sig(hi)
        c = run(f_round)
        if c.meets(target):
            best = c
    if progress is not None:
        progress(total, total)
    why = {"damping": "the damping ratio", "settling_time": "the settling time",
           "search_range": "the gentlest design searched"}[active]
    msg = (f"settles in {best.settling_time_s:.3f} s (target {target.settling_time_s:g} s), damping "
           f"ratio {best.damping_ratio:.2f}; the gentlest design that meets the target, set by {why}")
    return LqrTuning(target, True, best, None, active, msg, points, tuple(sweep))


def _ceil_sig(value: float, digits: int = _ROUND_DIGITS) -> float:
    """``value`` rounded up to ``digits`` significant digits."""
    scale = 10.0 ** (digits - 1 - int(math.floor(math.log10(abs(value)))))
    return math.ceil(value * scale - 1e-9) / scale


def _diagnose(sweep: list[LqrCandidate], target: LqrTarget) -> tuple[LqrCandidate, str]:
    """The closest admissible candidate of an infeasible search and the limit that binds.

    No admissible candidate: the hard limit the gentlest one already reaches. Otherwise the
    fastest-settling admissible candidate; if its force clamp saturates, the clamp binds (more
    aggressive weights only saturate it longer); else the hard limit the next, more aggressive
    candidate reaches.
    """
    admissible = [i for i, c in enumerate(sweep) if not c.violations(target)]
    if not admissible:
        return sweep[0], sweep[0].violations(target)[0]

    def key(i):
        t = sweep[i].settling_time_s
        return (math.inf if math.isnan(t) else round(t, 4), i)

    i_best = min(admissible, key=key)
    best = sweep[i_best]
    if LQR_FORCE_LIMIT in best.limits_reached(target):
        return best, LQR_FORCE_LIMIT
    for c in sweep[i_best + 1:]:
        if c.violations(target):
            return best, c.violations(target)[0]
    return best, SEARCH_RANGE


