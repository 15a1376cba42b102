"""Recovery of a lost filter (AMCL, Thrun et al., Probabilistic Robotics, Sec. 8.3.5), with the
changes that stop the failures seen in tests (the filter's docstring lists them).

:class:`EvidenceAverages` keeps the short- and long-term averages of the evidence,
``w_slow += a_slow (w_hat - w_slow)`` and ``w_fast += a_fast (w_hat - w_fast)``; their ratio says
what fraction of the particles to replace, ``max(0, 1 - w_fast / w_slow)``. The averages are plain
means until ``1 / alpha`` readings are in (bias-corrected) and are frozen for ``1 / alpha_fast``
readings after an injection (the injected particles lower the evidence, which would otherwise feed
more injection).

:class:`RecoveryMixin` holds the particle filter's steps after a reading is weighed
(:class:`~pipebot.core.localization.filter.ParticleFilter` derives from it and holds the state
they read and set): relocalization's count of readings no particle explains and its draw of
particles where those readings fit the map's table (local sensor resetting), recovery's injection
of particles drawn where the last readings fit and uniformly over the route (AMCL), else
resampling when the effective sample size is low.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np

__all__ = ["EvidenceAverages", "RecoveryMixin"]

_LOG_CONTRADICTION = math.log(0.01)  # a reading scoring < 1 % of what a well-placed particle scores


class EvidenceAverages:
    """AMCL's evidence averages (see the module docstring)."""

    def __init__(self, alpha_slow: float, alpha_fast: float):
        if not (0 < alpha_slow < 1 and 0 < alpha_fast < 1):
            raise ValueError(f"alpha_slow and alpha_fast must lie in (0, 1), got {alpha_slow}, {alpha_fast}")
        self.alpha_slow = alpha_slow
        self.alpha_fast = alpha_fast
        self.w_slow = 0.0
        self.w_fast = 0.0
        self.n = 0
        self.refractory = 0

    def frozen(self) -> bool:
        """Whether the averages are frozen after an injection (counting one reading down)."""
        if self.refractory > 0:
            self.refractory -= 1
            return True
        return False

    def observe(self, log_relative_evidence: float) -> float:
        """Average one reading's relative evidence in; returns the fraction to inject."""
        self.n += 1
        w_hat = math.exp(min(log_relative_evidence, 50.0))
        a_slow = max(self.alpha_slow, 1.0 / self.n)
        a_fast = max(self.alpha_fast, 1.0 / self.n)
        self.w_slow += a_slow * (w_hat - self.w_slow)
        self.w_fast += a_fast * (w_hat - self.w_fast)
        if self.w_slow > 0:
            return max(0.0, 1.0 - self.w_fast / self.w_slow)
        return 0.0

    def freeze(self) -> None:
        """An injection happened: freeze the averages for ``1 / alpha_fast`` readings."""
        self.refractory = int(math.ceil(1.0 / self.alpha_fast))


class RecoveryMixin:
    """The particle filter's relocalization and recovery (see the module docstring): methods of
    :class:`~pipebot.core.localization.filter.ParticleFilter`, on its state."""

    def _after_weighting(self, log_relative_evidence: float, echo: bool,
                         log_relative_best: float | None = None) -> None:
        """After a reading: relocalization's count of contradicting readings (``log_relative_best``:
        the best particle's likelihood over a perfectly placed one's, log; a contradiction is a
        reading *no* particle explains, not a low average: a wide belief meeting its first echo
        scores low on average while some of it is right), then recovery or resampling."""
        cfg = self.config
        if self._relocalize:
            best = log_relative_evidence if log_relative_best is None else log_relative_best
            if echo and best < _LOG_CONTRADICTION and not self._in_fitting():
                # (readings from inside a fitting are not kept: the sensed position jumps at the
                # exit, so they could not be fitted with the odometry to the ones after it)
                self._contradicting.append((self._odometry_m, self._last_z.copy()))
                if len(self._contradicting) >= cfg.relocalize_after and self._pending is None:
                    self._pending = self._draw_local()
                    self._contradicting = []
                    if self._pending is not None:
                        self._pending_local = True
                        self.n_relocalizations += 1
                        return  # injected at the next predict, then weighted with the rest
            elif self._contradicting:
                self._contradicting = []
        self._resample_if_needed(log_relative_evidence)

    def _draw_local(self):
        """Particles for relocalization: drawn where the contradicting readings, taken together
        with the odometry between them, fit the map's table, within the belief's span widened by
        ``relocalize_radius_m + 4 scale_std L`` (``L``: how far the belief is into its stretch), with
        fresh scales. None if no place there explains every one of those readings (an unmapped
        fitting, spurious echoes) or the belief may be inside a fitting."""
        if self._in_fitting():
            return None
        cfg = self.config
        lay = self.layout
        x_lo, x_hi = float(self.x.min()), float(self.x.max())
        j = np.unique(self._j)
        starts = np.where(j > 0, lay.exits_m[np.maximum(j - 1, 0)], 0.0)
        # the scale's error has grown over what the belief has travelled on its stretch so far
        travelled = float(np.max(np.clip(x_hi - starts, 0.0, lay.anchors_m[j] - starts)))
        reach = cfg.relocalize_radius_m + 4.0 * cfg.scale_std * travelled
        g = self._grid
        grid_list = self.ranges.grid_list
        i0 = max(bisect_right(grid_list, x_lo - reach) - 1, 0)
        i1 = min(bisect_left(grid_list, x_hi + reach) + 1, g.size)
        if i1 - i0 < 2:
            return None
        gw = g[i0:i1]
        logp, worst = self.ranges.log_likelihood_near(
            gw, [(self._odometry_m - odo, zs) for odo, zs in self._contradicting])
        ok = worst >= _LOG_CONTRADICTION
        cell = np.exp(0.5 * (logp[:-1] + logp[1:]) - float(logp.max())) * np.diff(gw)
        cell *= ok[:-1] & ok[1:]
        total = float(cell.sum())
        if not total > 0:
            return None  # nowhere near the belief does the map explain those readings
        n_new = int(round(cfg.relocalize_frac * self.n))
        rng = self._rng
        pick = rng.choice(cell.size, size=n_new, p=cell / total)
        return self._from_table(gw[pick] + (gw[pick + 1] - gw[pick]) * rng.random(n_new))

    def _resample_if_needed(self, log_relative_evidence: float):
        cfg = self.config
        if not self._recovery:
            self.last_inject_ratio = 0.0
            if self.ess < self._ess_min:
                self._resample(0)
            return
        inject = 0.0
        if cfg.recovery:
            if self.evidence.frozen():
                pass
            elif not self._in_fitting() and self.estimate()[1] <= cfg.recovery_max_spread_m:
                # Only a confident belief can be surprised: after coasting (odometry alone over a
                # long straight or an unseen fitting) the belief is wide, and the first telling
                # reading scores low on average without the robot being lost.
                inject = self.evidence.observe(log_relative_evidence)
        self.last_inject_ratio = inject
        if inject >= cfg.recovery_trigger:
            # Drawn now from this reading, inserted at the next predict: they are moved by the
            # odometry and weighted by the next reading before anyone reads an estimate off them.
            self._pending = self._draw_injection(int(round(min(inject, cfg.max_inject_frac) * self.n)))
            self.evidence.freeze()
        elif self.ess < self._ess_min:
            self._resample(0)

    def _in_fitting(self) -> bool:
        """Whether some particle may be inside a fitting (from the bounds of ``x``).

        From inside a fitting the rangers see into the next stretch, whose scale the particles do
        not hold yet (it is drawn at the exit), so a shorter or longer next straight than the map's
        surprises every particle alike: that is no sign of being lost.
        """
        if self._x_range is None:
            return False
        edges = self._edges_list
        k_lo = bisect_right(edges, self._x_range[0])
        k_hi = bisect_right(edges, self._x_range[1])
        return k_lo != k_hi or k_lo % 2 == 1

    def _draw_injection(self, n_inject: int):
        """Particles for recovery: a share ``inject_from_reading`` drawn where the last readings fit
        the map's table (sensor resetting), the rest uniform over the route (AMCL)."""
        if n_inject <= 0:
            return None
        rng = self._rng
        n_read = int(round(self.config.inject_from_reading * n_inject))
        parts = []
        if n_read and self._last_z is not None:
            g = self._grid
            logp = self.ranges.log_likelihood_everywhere(self._last_z)
            width = np.diff(g)
            cell = np.exp(0.5 * (logp[:-1] + logp[1:]) - logp.max()) * width
            total = float(cell.sum())
            if total > 0 and np.isfinite(total):
                pick = rng.choice(width.size, size=n_read, p=cell / total)
                part = self._from_table(g[pick] + width[pick] * rng.random(n_read))
                # A reading fixes x, not the stretch's scale: take the scales the current particles
                # have learned (resampled by weight) rather than the prior.
                keep = rng.choice(self.n, size=n_read, p=self._wu / self._tot)
                kappa = self.kappa[keep]
                part = (part[0], kappa, part[2], part[3], part[4])
                parts.append(part)
            else:
                n_read = 0
        else:
            n_read = 0
        parts.append(self._from_map(rng.uniform(0.0, self.layout.length_m, n_inject - n_read)))
        return tuple(np.concatenate(c) for c in zip(*parts, strict=True))

    def _inject(self):
        pending, self._pending = self._pending, None
        self._resample(pending[0].size, pending)
        if self._pending_local:
            self._pending_local = False
        else:
            self.n_injections += 1
