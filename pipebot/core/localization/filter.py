"""Particle filter localisation along the route (paper Sec. IV, Algorithm 1; DESIGN section 7).

State
-----
Each particle is a position along the robot's map and a scale ``kappa``: map metres per metre
travelled on the straight stretch it is on (it absorbs that stretch's map-length error and the
odometry's scale error; fittings are standard parts and keep their size). The route is cut into
stretches and fittings: stretch ``j`` runs from the exit of fitting ``j - 1`` (or the start) to the
entry ``A_j`` of fitting ``j`` (the route's end counts as a fitting of length 0). The position is
stored as ``x``, the arc length *as the sensor sees it*: on stretch ``j``,
``x = A_j - d`` with ``d`` the distance still to travel to the fitting's entry; in a fitting,
``x`` is the map's arc length. The map arc length is then

    s = A_j - kappa * (A_j - x) on a stretch,      s = x in a fitting,

and since the rangers see the truth geometry, whose straights have the truth length, the expected
reading of a particle is the map's range table read at ``q = max(x, E_{j-1})`` (no per-particle
geometry; the clamp at the stretch's start keeps a particle whose stretch is longer than the map
says from reading the previous fitting's part of the table). ``kappa`` is drawn from ``N(1, scale_std^2)`` when a particle enters a
stretch (``x`` starts at ``A_j - (A_j - E_{j-1}) / kappa``); readings then pick out the particles
whose (x, kappa) fit, so the scale is learned on every stretch.

Algorithm 1 with the pitfalls of peers avoided
-----------------------------------------------
- predict: ``x += delta + N(0, (odometry_noise_frac * |delta|)^2 + floor^2)`` (line 4);
- weight: a normalised mixture of hit (Gaussian around the expected reading), short (a nearer echo,
  uniform over ``[0, expected)``), max (a missed echo: the max-range reading, a point mass given
  width ``max_bin_m``) and random (uniform over the working range) (line 5), so one bad echo zeroes
  nothing; computed as ``log(p / c0) = log1p(...) >= 0`` where ``c0`` is the part that does not
  depend on the particle, added to log weights and shifted by their maximum before ``exp``
  (lines 6, 10);
- resample (line 3) only when the effective sample size ``1 / sum w^2`` falls below
  ``resample_ess_frac * N``, systematic, O(N), last cumulative weight clamped to 1;
- recovery (AMCL): ``w_slow += alpha_slow (w_hat - w_slow)``, ``w_fast += alpha_fast (w_hat - w_fast)``
  with ``w_hat`` the evidence of each reading with an echo; when ``1 - w_fast / w_slow`` reaches
  ``recovery_trigger`` the filter resamples and replaces that fraction (at most
  ``max_inject_frac``) by particles drawn uniformly over the route. Differences from AMCL, each to
  stop a failure seen in tests: ``w_hat`` is the evidence divided by what a perfectly placed
  particle scores on average for such a reading (readings with an echo are densities blurred by
  the sensor's noise, a no-echo reading is a point mass: raw evidence is not comparable between
  them, and the long featureless straights would set ``w_slow``); the averages start as plain
  means (bias-corrected, so the first reading does not set ``w_slow`` for a thousand updates);
  for ``1 / alpha_fast`` updates after an injection the averages are frozen (the injected
  particles lower the evidence, which would otherwise feed more injection); and the injection is
  done at the start of the next update, so that the new particles are weighted by a reading before
  an estimate is read off them.
- relocalization (local sensor resetting, only while recovery is off): when
  ``relocalize_after`` readings with an echo in a row score, at the best particle, below 1 % of
  what a well-placed particle scores, ``relocalize_frac`` of the particles are re-drawn where
  those readings, with the odometry between them, fit the table, within the belief's span widened
  by ``relocalize_radius_m + 4 scale_std L``, ``L`` how far the belief is into its stretch
  (docs/localization.md).

Outputs per update: :meth:`ParticleFilter.estimate` (weighted mean and std of the map arc length)
and :meth:`ParticleFilter.prob_in_window`. The hot path is a few compiled passes over
preallocated buffers (:mod:`pipebot.core.localization.kernels`: prediction, table look-up and hit exponent,
accumulation, sums and moments) and numpy's vectorised ``exp``/``log1p``/divide; every random draw
comes from the ``rng`` given (the prediction's normals from a xoshiro256++ state seeded by it,
drawn inside the compiled pass: pf_kernels). What follows the weighting of a reading
(relocalization, recovery or resampling) and where new particles are drawn is in
:class:`~pipebot.core.localization.recovery.RecoveryMixin`.
"""

from __future__ import annotations

import math

import numpy as np

from pipebot.core.geometry.route import Route
from pipebot.core.localization import kernels as _k
from pipebot.core.localization.layout import stretch_layout, turn_profile
from pipebot.core.localization.likelihood import MapRanges
from pipebot.core.localization.recovery import EvidenceAverages, RecoveryMixin
from pipebot.core.sensing.range_table import RangeTable

__all__ = ["ParticleFilter"]

_LOG_TURN_CONTRADICTION = math.log(1e-3)  # a window the best particle explains at < 0.1 % (3.7 sigma)
_EXP_FLOOR = -700.0  # exp() of anything lower is denormal or 0, and numpy's exp is slow there



class ParticleFilter(RecoveryMixin):
    """Route localisation by particles (see the module docstring).

    Parameters
    ----------
    route : Route
        The robot's map.
    table : RangeTable
        Expected readings along the map (reported metres), one row per ranger, in the order of the
        readings given to :meth:`update`.
    config : FilterConfig
        Filter settings (``pipebot.mission.FilterConfig``).
    n_particles : int, optional
        Number of particles (default ``config.n_particles``).
    rng : numpy.random.Generator
        The filter's own random stream.
    range_noise_std_m : float or sequence of float
        Each ranger's noise std (the hit term's sigma is this and ``config.range_model_std_m`` in
        quadrature).
    min_range_m : float or sequence
        Each ranger's minimum range (reported metres); maximum ranges come from ``table``.
    start_s_m : float
        Known start (map arc length) for ``config.init == "known_start"``.
    """

    def __init__(self, route: Route, table: RangeTable, config, n_particles: int | None = None, *,
                 rng: np.random.Generator, range_noise_std_m=0.01, min_range_m=0.02,
                 start_s_m: float = 0.0):
        n = int(config.n_particles if n_particles is None else n_particles)
        if n < 2:
            raise ValueError(f"n_particles must be >= 2, got {n}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError("rng must be a numpy.random.Generator")
        if not isinstance(table, RangeTable):
            raise ValueError("table must be a RangeTable")
        self.route = route
        self.table = table
        self.config = config
        self.n = n
        self._rng = rng
        self.layout = stretch_layout(route)
        self.ranges = MapRanges(table, config, range_noise_std_m, min_range_m)
        self.likelihoods = self.ranges.likelihoods
        _k.compile_all()
        self._grid = self.ranges.grid
        self._edges_list = self.layout.edges_m.tolist()

        # State and buffers.
        # per-particle floats as rows of one block (x, kappa, 1 - kappa, anchor, exit, lower, and the
        # map's turn at the IMU window's start), and a spare block: resampling gathers into the
        # spare and the two swap (_bind)
        self._block = np.empty((8, n))
        self._block2 = np.empty((8, n))
        self._j = np.empty(n, dtype=np.intp)
        self._j2 = np.empty(n, dtype=np.intp)
        self._idx = np.empty(n, dtype=np.intp)  # ancestors (resampling scratch)
        self._bind()
        self.logw = np.empty(n)
        self._wu = np.empty(n)  # exp(logw - shift): weights up to the factor 1 / _tot
        self._tot = float(n)
        self._q = np.empty(n)  # table coordinate (pf_kernels)
        # the prediction's normals: drawn inside its compiled pass from a state seeded by rng
        self._normal_state = _k.normal_state(rng)
        self._t1 = np.empty(n)
        self._t2 = np.empty(n)
        self._mask = np.empty(n, dtype=bool)
        self._s = np.empty(n)
        self._s_valid = False  # _s and _est are those of the current particles and weights
        self._est = (0.0, 0.0)
        self._x_range = None  # bounds of x (None: unknown)
        self._q_range = None  # bounds of q (None: q itself is stale)
        self._starts = np.concatenate([[0.0], self.layout.exits_m[:-1]])  # exit of the previous fitting
        # |s - x| = |1 - kappa| (A - x) with kappa within 4 scale_std of 1 and A - x at most a
        # stretch's length over kappa.
        stretch = float(np.diff(np.concatenate([[0.0], self.layout.anchors_m])).max())
        k_std = min(4.0 * config.scale_std, 0.9)
        self._s_slack = k_std / (1.0 - k_std) * stretch + 1e-6
        # settings read at every update, as plain attributes
        self._recovery = bool(config.recovery)
        self._relocalize = bool(config.relocalize) and not self._recovery  # recovery covers it
        self._ess_min = config.resample_ess_frac * n
        self._odo_frac2 = config.odometry_noise_frac**2
        self._odo_floor2 = config.odometry_noise_floor_m**2
        self.ess = float(n)
        self.evidence = EvidenceAverages(config.alpha_slow, config.alpha_fast)
        self._pending = None
        self._last_z = None
        self.last_inject_ratio = 0.0
        self.last_inject_frac = 0.0
        self.n_resamples = 0
        self.n_injections = 0
        self.n_relocalizations = 0
        self._contradicting: list[tuple[float, np.ndarray]] = []  # (odometry, readings)
        self._llsum = np.empty(n) if self._relocalize else None  # per-particle sum over readings
        self._odometry_m = 0.0  # odometry since the start, for the readings' relative positions
        self._pending_local = False
        self.n_updates = 0
        self.log_evidence = 0.0
        # the IMU's window: the gyro's rotation and the odometry since it began; weighed against
        # the map's turn over each particle's path when it is imu_window_m long
        self.turns = turn_profile(route)
        self._use_imu = bool(config.use_imu)
        self._use_ranger = bool(config.use_ranger)
        self._win_m = config.imu_window_m
        self._turn_std2 = math.radians(config.imu_turn_std_deg) ** 2
        self._turn_scale2 = config.imu_turn_scale_frac ** 2
        self._win_turn = [0.0, 0.0]
        self._win_odo = 0.0
        self.turn_contradiction = False
        self.n_turn_updates = 0
        if config.init == "global":
            self.init_global()
        else:
            self.init_known(start_s_m, config.init_std_m)

    # ------------------------------------------------------------------ initialisation

    def _bind(self) -> None:
        """Name the rows of the particle block: ``x``, ``kappa``, ``1 - kappa`` (``_c``), the
        fitting's entry (``_anchor``) and exit (``_exit``), the stretch's start (``_lower``:
        ``q = max(x, lower)``), and the map's turn (phi, psi) at the start of the IMU's window
        (``_turn0_phi``, ``_turn0_psi``: :meth:`predict`)."""
        b = self._block
        (self.x, self.kappa, self._c, self._anchor, self._exit, self._lower, self._turn0_phi,
         self._turn0_psi) = b

    def _draw_scale(self, size: int) -> np.ndarray:
        std = self.config.scale_std
        if std == 0:
            return np.ones(size)
        k = 1.0 + std * self._rng.standard_normal(size)
        return np.clip(k, 1.0 - 4.0 * std, 1.0 + 4.0 * std)

    def _from_map(self, s_m: np.ndarray):
        """(x, kappa, j, anchor, exit) of particles at map arc lengths ``s_m`` with fresh scales."""
        lay = self.layout
        s = np.clip(s_m, 0.0, lay.length_m)
        j, inside = lay.locate(s)
        kappa = self._draw_scale(s.size)
        a = lay.anchors_m[j]
        x = np.where(inside, s, a - (a - s) / kappa)
        return x, kappa, j, a, lay.exits_m[j]

    def _from_table(self, q: np.ndarray):
        """(x, kappa, j, anchor, exit) of particles at table coordinates ``q`` (where a reading
        fits the map's table), fresh scales."""
        lay = self.layout
        j, _ = lay.locate(np.clip(q, 0.0, lay.length_m))
        kappa = self._draw_scale(q.size)
        return q, kappa, j, lay.anchors_m[j], lay.exits_m[j]

    def _set(self, sl, x, kappa, j, a, e):
        self.x[sl], self.kappa[sl], self._j[sl], self._anchor[sl], self._exit[sl] = x, kappa, j, a, e
        self._c[sl] = 1.0 - kappa
        self._lower[sl] = self._starts[j]
        self._q_range = None
        self._s_valid = False

    def _reset_weights(self):
        self.logw.fill(-math.log(self.n))
        self._wu.fill(1.0)
        self._tot = float(self.n)
        self.ess = float(self.n)
        self._s_valid = False
        self._x_range = None
        self._q_range = None

    def _sort(self):
        """Order particles by ``x`` (``np.interp`` is fastest on nearly sorted queries)."""
        order = np.argsort(self.x, kind="stable")
        for arr in (self.x, self.kappa, self._c, self._j, self._anchor, self._exit, self._lower,
                    self._turn0_phi, self._turn0_psi, self.logw, self._wu):
            arr[:] = arr[order]
        self._q_range = None
        self._s_valid = False

    def init_known(self, s_m: float, std_m: float) -> None:
        """Belief ``N(s_m, std_m^2)`` around a known start (map arc length)."""
        if not math.isfinite(s_m) or not std_m >= 0:
            raise ValueError(f"need a finite start and std_m >= 0, got {s_m}, {std_m}")
        s = np.sort(s_m + std_m * self._rng.standard_normal(self.n))
        self._set(slice(None), *self._from_map(s))
        self._turns_neutral(slice(None))
        self._sort()
        self._reset_weights()
        self._forget_pending()

    def _forget_pending(self) -> None:
        """A new belief: draws queued for the next predict (recovery's, relocalization's) and the
        readings that contradicted the old belief no longer apply."""
        self._contradicting = []
        self._pending = None
        self._pending_local = False

    def init_global(self) -> None:
        """Belief uniform over the whole route (paper Algorithm 1: "uniformly randomize")."""
        s = np.sort(self._rng.uniform(0.0, self.layout.length_m, self.n))
        self._set(slice(None), *self._from_map(s))
        self._turns_neutral(slice(None))
        self._sort()
        self._reset_weights()
        self._forget_pending()

    def _turns_neutral(self, sl) -> None:
        """New particles start the IMU window as if they had explained it so far: the map's turn
        at their position less what the gyro has measured in the window."""
        x, a, c = self.x[sl], self._anchor[sl], self._c[sl]
        s = np.where(x < a, x + c * (a - x), x)
        t_phi, t_psi = self.turns.at(s)
        self._turn0_phi[sl] = t_phi - self._win_turn[0]
        self._turn0_psi[sl] = t_psi - self._win_turn[1]

    # ------------------------------------------------------------------ Algorithm 1

    def predict(self, delta_odometry_m: float, turn_rad: tuple[float, float] | None = None) -> None:
        """Move every particle by the odometry increment with noise (Algorithm 1, line 4).

        ``delta_odometry_m``: distance travelled since the last predict, from the encoders [m];
        ``turn_rad``: the gyro's rotation since then about the stabilizer's (phi, psi) axes, summed
        into the IMU's window (:meth:`update`).
        """
        self.last_inject_frac = 0.0
        if self._pending is not None:
            self._inject()
        d = float(delta_odometry_m)
        if not math.isfinite(d):
            raise ValueError(f"delta_odometry_m must be finite, got {delta_odometry_m}")
        self._odometry_m += d
        if turn_rad is not None:
            self._win_turn[0] += turn_rad[0]
            self._win_turn[1] += turn_rad[1]
        self._win_odo += d
        sigma = math.sqrt(self._odo_frac2 * d * d + self._odo_floor2)
        x_lo, x_hi, q_lo, q_hi, margin = _k.predict_pass(
            self.x, self._q, self._lower, self._exit, d, sigma, self._normal_state, _k.ZIG_K,
            _k.ZIG_W, _k.ZIG_F)
        self._s_valid = False
        if margin <= 0.0:  # some particles passed their fitting's exit
            np.less_equal(self._exit, self.x, out=self._mask)
            self._cross()
            self._x_range = None
        else:
            self._x_range = (x_lo, x_hi)
            self._q_range = (q_lo, q_hi)

    def _table_coordinates(self) -> tuple[float, float]:
        """Bounds of the table coordinates ``q`` (recomputed if stale)."""
        if self._q_range is None:
            _k.table_coordinates(self.x, self._q, self._lower)
            self._q_range = (float(self._q.min()), float(self._q.max()))
        return self._q_range

    def _cross(self):
        """Particles past their fitting's exit enter the next stretch with a fresh scale."""
        lay = self.layout
        last = lay.anchors_m.size - 1
        self._x_range = None
        while True:
            idx = np.flatnonzero(self._mask)
            if idx.size == 0:
                return
            over = self.x[idx] - self._exit[idx]
            prev_exit = self._exit[idx]
            j = np.minimum(self._j[idx] + 1, last)
            a = lay.anchors_m[j]
            kappa = self._draw_scale(idx.size)
            self._set(idx, a - (a - prev_exit) / kappa + over, kappa, j, a, lay.exits_m[j])
            np.greater_equal(self.x, self._exit, out=self._mask)

    def update(self, ranges_m=None) -> float:
        """Weight by the readings, resample if needed (Algorithm 1, lines 5-11).

        ``ranges_m``: one reading per ranger (reported metres), NaN where a ranger gave none this
        tick; ``None`` when no ranger did. Returns the effective sample size ``1 / sum w^2`` of the
        weights this update produced (before any resampling; :attr:`ess` is that of the current
        particle set).
        """
        if self._use_imu and self._win_odo >= self._win_m:
            self._weigh_turn()
        if ranges_m is None or not self._use_ranger:
            return self.ess
        z_all = ranges_m if type(ranges_m) is np.ndarray else np.atleast_1d(np.asarray(ranges_m, float))
        ranges = self.ranges
        if z_all.size != ranges.n_sensors:
            raise ValueError(f"expected {ranges.n_sensors} readings, got {z_all.size}")
        logw = self.logw
        log_c0 = log_ref = bound = 0.0
        active = []
        used = False
        echo = False
        i_lo = i_hi = -1
        for k, z in enumerate(z_all.tolist()):
            if z != z:  # NaN: no reading from this ranger
                continue
            tm = ranges.terms[k]
            z = min(max(z, tm.min_range_m), tm.max_range_m)
            no_echo = z >= tm.max_range_m - 1e-9
            echo |= not no_echo
            log_ref += tm.log_ref_none if no_echo else tm.log_ref_echo
            if not used:
                used = True
                if self._x_range is None:
                    self._x_range = (float(self.x.min()), float(self.x.max()))
                i_lo, i_hi = ranges.cells(*self._table_coordinates())
            if ranges.constant(k, i_lo, i_hi):
                # Every particle expects the same reading: one likelihood for all, no weight moves.
                log_c0 += ranges.constant_log_p(k, i_lo, z, no_echo)
                continue
            if no_echo:
                log_c0 += tm.log_c0_none
                bound += math.log1p(math.exp(tm.b_none))
            else:
                log_c0 += tm.log_c0_echo
                bound += math.log1p(math.exp(tm.b_echo) + tm.short_echo / max(tm.scale * z, 1e-300))
            active.append((k, z, no_echo))
        if not used:
            return self.ess
        self._last_z = z_all
        self.n_updates += 1
        if not active:
            self.log_evidence = log_c0
            self._after_weighting(log_c0 - log_ref, echo, log_c0 - log_ref)
            return self.ess
        # Shift by a bound of the maximum (the previous one is <= 0 and no reading adds more than
        # ``bound``): no pass for the max, no overflow, and the top particle stays above
        # exp(-log N - bound), so the sum cannot underflow.
        last = len(active) - 1
        best = None  # the best particle's log(p / c0) summed over this update's readings
        for i, (k, z, no_echo) in enumerate(active):
            self._add_log_likelihood(k, z, no_echo, bound if i == last else None)
            if self._relocalize and echo:
                if last == 0:
                    best = float(self._t1.max())
                else:
                    if i == 0:
                        self._llsum[:] = self._t1
                    else:
                        self._llsum += self._t1
                    if i == last:
                        best = float(self._llsum.max())
        wu = self._wu
        np.exp(wu, out=wu)
        tot, sq, s1, s2, ref = _k.weight_sums_and_moments(self.x, self._anchor, self._c, wu, self._s)
        self._tot = tot
        shift = bound + math.log(tot)
        logw -= shift  # normalised: logsumexp(logw) = 0
        self.log_evidence = log_c0 + shift
        ess = tot * tot / sq
        self.ess = ess
        self._s_valid = True
        m1 = s1 / tot
        self._est = (ref + m1, math.sqrt(max(s2 / tot - m1 * m1, 0.0)))
        self._after_weighting(self.log_evidence - log_ref, echo,
                              None if best is None else log_c0 + best - log_ref)
        return ess

    def _weigh_turn(self) -> None:
        """Weigh the IMU's window: the gyro's rotation against the map's turn over each particle's
        path since the window began, ``N(measured - (C(s_now) - C(s_then)); 0, sigma^2)`` per axis
        with ``sigma^2 = imu_turn_std^2 + (imu_turn_scale_frac |measured|)^2`` (docs/localization.md).
        Sets :attr:`turn_contradiction` when no particle explains the window (3.7 sigma)."""
        m_phi, m_psi = self._win_turn
        self._win_turn = [0.0, 0.0]
        self._win_odo = 0.0
        s = self.map_s()
        t_phi, t_psi = self.turns.at(s)
        r_phi = m_phi - (t_phi - self._turn0_phi)
        r_psi = m_psi - (t_psi - self._turn0_psi)
        self._turn0_phi[:] = t_phi
        self._turn0_psi[:] = t_psi
        sd2 = self._turn_std2 + self._turn_scale2 * (m_phi * m_phi + m_psi * m_psi)
        ll = -0.5 * (r_phi * r_phi + r_psi * r_psi) / sd2
        self.turn_contradiction = float(ll.max()) < _LOG_TURN_CONTRADICTION
        self.n_turn_updates += 1
        logw = self.logw
        logw += ll
        top = float(logw.max())
        wu = self._wu
        np.subtract(logw, top, out=wu)
        np.maximum(wu, _EXP_FLOOR, out=wu)
        np.exp(wu, out=wu)
        tot = float(wu.sum())
        logw -= top + math.log(tot)
        self._tot = tot
        self.ess = tot * tot / float(np.dot(wu, wu))
        self._s_valid = False
        if self.ess < self._ess_min:
            self._resample(0)

    def _add_log_likelihood(self, k: int, z: float, no_echo: bool, bound: float | None) -> None:
        """``logw += log(p(z | x) / c0)`` for every particle, fused in place; if ``bound`` is
        given (the last reading of the update), also ``_wu = max(logw - bound, floor)``."""
        tm = self.ranges.terms[k]
        t, t2 = self._t1, self._t2
        b = tm.b_none if no_echo else tm.b_echo
        short = not no_echo  # a nearer echo than expected is possible
        # t = b - (a (r - z))^2 and t2 = a r where a r > a z (else inf), r read from the table at q
        grid, row, slope = self.ranges.padded[k]
        q_lo, q_hi = self._q_range  # (set by the update before any reading is weighed)
        _k.hit_exponents(self._q, grid, row, slope, tm.scale * z, b, b - _EXP_FLOOR, t, short, t2,
                         q_lo, q_hi)
        np.exp(t, out=t)
        if short:
            np.divide(tm.short_echo, t2, out=t2)
            t += t2
        np.log1p(t, out=t)  # log(p / c0) >= 0
        if bound is None:
            self.logw += t
        else:
            _k.accumulate_and_shift(self.logw, t, bound, _EXP_FLOOR, self._wu)

    def _resample(self, n_inject: int, injected=None):
        """Systematic resampling of ``n - n_inject`` particles (O(N)), then the injected ones."""
        keep = self.n - n_inject
        # cumulative weights scaled to keep, the last one clamped, ceil(C - u) (Kitagawa): one
        # compiled pass that gathers the ancestors into the spare block, then a swap
        _k.systematic_gather(self._wu, keep, self._rng.random(), self._t1, self._block, self._j,
                             self._block2, self._j2, self._idx)
        self._block, self._block2 = self._block2, self._block
        self._j, self._j2 = self._j2, self._j
        self._bind()
        if n_inject:
            self._set(slice(keep, None), *injected)
            self._turns_neutral(slice(keep, None))
            self._sort()
            self.last_inject_frac = n_inject / self.n
        self._reset_weights()
        self.n_resamples += 1

    # ------------------------------------------------------------------ outputs

    @property
    def weights(self) -> np.ndarray:
        """Normalised particle weights (a copy)."""
        return self._wu / self._tot

    def map_s(self) -> np.ndarray:
        """Map arc length of every particle [m] (a view of an internal buffer)."""
        if not self._s_valid:
            self._moments()
        return self._s

    def _moments(self) -> None:
        sw, _, s1, s2, ref = _k.weight_sums_and_moments(self.x, self._anchor, self._c, self._wu,
                                                        self._s)
        m1 = s1 / sw
        self._est = (ref + m1, math.sqrt(max(s2 / sw - m1 * m1, 0.0)))
        self._s_valid = True

    def estimate(self) -> tuple[float, float]:
        """Weighted mean and standard deviation of the map arc length [m]."""
        if not self._s_valid:  # (the estimate is kept with the map positions it comes from)
            self._moments()
        return self._est

    def prob_in_window(self, lo_m: float, hi_m: float) -> float:
        """Posterior probability that the robot's map arc length is in ``[lo_m, hi_m]``."""
        if self._x_range is not None:
            # |s - x| <= 4 scale_std (A - x): a window clear of every particle needs no pass.
            x_lo, x_hi = self._x_range
            if hi_m < x_lo - self._s_slack or lo_m > x_hi + self._s_slack:
                return 0.0
        s = self.map_s()
        return min(1.0, _k.window_mass(s, self._wu, lo_m, hi_m) / self._tot)
