"""The range table's casting (:mod:`.range_table`): the beams cast along one route.

:class:`_Caster` casts every beam at given arc lengths (the pipe's geometry and the cones' rings
built once) and along windows of arc length, adaptively: points about a coarse step apart, and
the points between two of them only where the readings are not linear or a patch of echoing rays
could appear in between (the others interpolated). Reading jumps and small steps are located by
bisection (:func:`_locate_jumps`). The windows can be split among worker processes
(:func:`_run_all`); the result does not depend on the split. :func:`_plain_reading` is the reading
of a plain straight pipe, the same all along it.
"""

from __future__ import annotations

import numpy as np

from pipebot.core.geometry.route import PieceSpec, Route, compile_route
from pipebot.core.sensing.beams import BeamSearch, ConeSampling
from pipebot.core.sensing.walls import PipeGeometry, pipe_geometry

_STEP_M = 2e-3  # a step of the readings larger than this, where they run on straight, is located
_MAX_SLOPE = 3.0  # neighbours' slopes (m of reading per m of travel) carried over an interval


class _Caster:
    """Casts the beams along one route (the geometry and the cone's rings built once)."""

    def __init__(self, route: Route, beams, sampling: ConeSampling, rings, open_length_m: float,
                 geometry: PipeGeometry | None = None):
        self.route = route
        self.beams = list(beams)
        self.sampling = sampling
        self.rings = rings
        self.geometry = geometry if geometry is not None else pipe_geometry(
            route, open_length_m=open_length_m)
        self.searches = [BeamSearch(b, sampling, rings=r) for b, r in zip(self.beams, rings,
                                                                         strict=True)]
        self.n_cast = 0
        self._k = np.abs(np.array([g.curvature_per_m for g in route.segments]))
        self._s0 = np.array([g.s_start_m for g in route.segments])

    def spin(self, s: np.ndarray, reach_m: float) -> np.ndarray:
        """The largest rate (rad/m) at which the robot's frame turns within ``reach_m`` of each
        of ``s`` (the route's curvature)."""
        i0 = np.clip(np.searchsorted(self._s0, s - reach_m, side="right") - 1, 0, self._k.size - 1)
        i1 = np.clip(np.searchsorted(self._s0, s + reach_m, side="right") - 1, 0, self._k.size - 1)
        out = np.empty(s.size)
        for a, b in set(zip(i0.tolist(), i1.tolist(), strict=True)):
            out[(i0 == a) & (i1 == b)] = self._k[a:b + 1].max()
        return out

    def cast(self, s_m) -> np.ndarray:
        return self.cast_near(s_m)[0]

    def cast_near(self, s_m, reach_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Readings (n_beams, n), and how far (m) the robot is from a change of their cause, for
        moves up to ``reach_m`` (see :func:`~pipebot.core.sensing.casting.beam_min_kernel`)."""
        s = np.asarray(s_m, dtype=float)
        self.n_cast += s.size
        out = np.empty((len(self.beams), s.size))
        near = np.full(s.size, np.inf)
        if s.size:
            spin = self.spin(s, reach_m)
            for k, search in enumerate(self.searches):
                out[k], nk = search.cast(self.route, self.geometry, s, spin)
                np.minimum(near, nk, out=near)
        return out, near

    def run(self, windows, threshold_m: float, tol_m: float, coarse_m: float = 0.0,
            linear_tol_m: float = 5e-4) -> list[tuple[np.ndarray, np.ndarray]]:
        """Readings along each of ``windows`` (sorted arc lengths), with the pairs of points that
        bracket each jump within a window to ``tol_m`` added: [(points, readings)], in order.

        With ``coarse_m`` > 0 not every point is cast: points about ``coarse_m`` apart are, and an
        interval between two of them is taken as linear (its points interpolated) where the
        readings bend by less than ``linear_tol_m`` at both ends (against their neighbours) and no
        ray of either end could begin to echo within the interval's length (its incidence margin
        over the rate at which moving can change it: a patch of echoing rays cannot appear in
        between); else its midpoint is cast and the halves checked the same way, down to adjacent
        points. Jumps (steps larger than ``threshold_m`` plus twice the distance) are never
        interpolated across. All the windows are cast together (one call of the kernel per step).
        """
        sizes = [int(np.asarray(w).size) for w in windows]
        if not sizes or sum(sizes) == 0:
            return [(np.zeros(0), np.zeros((len(self.beams), 0))) for _ in windows]
        s = np.concatenate([np.asarray(w, dtype=float) for w in windows])
        wid = np.repeat(np.arange(len(windows)), sizes)
        if coarse_m > 0.0:
            vals = self._adaptive(s, wid, threshold_m, coarse_m, linear_tol_m)
        else:
            vals = self.cast(s)
        lo, hi, at = _locate_jumps(self.cast, s, vals, threshold_m, tol_m, wid)
        extra = np.concatenate([lo, hi])
        extra_w = np.concatenate([wid[at], wid[at]])
        extra_v = self.cast(extra) if extra.size else np.zeros((len(self.beams), 0))
        out = []
        starts = np.concatenate([[0], np.cumsum(sizes)])
        for w in range(len(windows)):
            mine = extra_w == w
            s_w = np.concatenate([s[starts[w]:starts[w + 1]], extra[mine]])
            v_w = np.concatenate([vals[:, starts[w]:starts[w + 1]], extra_v[:, mine]], axis=1)
            order = np.argsort(s_w, kind="stable")
            out.append((s_w[order], v_w[:, order]))
        return out

    def _adaptive(self, s, wid, threshold_m, coarse_m, linear_tol_m) -> np.ndarray:
        n = s.size
        first = np.concatenate([[True], wid[1:] != wid[:-1]])
        last = np.concatenate([wid[1:] != wid[:-1], [True]])
        picks = []
        prev = -np.inf
        for i in range(n):
            if first[i] or last[i] or s[i] - prev >= coarse_m - 1e-9:
                picks.append(i)
                prev = s[i]
        picks = np.array(picks)
        vals = np.full((len(self.beams), n), np.nan)
        near = np.full(n, np.inf)
        have = np.zeros(n, dtype=bool)
        vals[:, picks], near[picks] = self.cast_near(s[picks], coarse_m)
        have[picks] = True

        def calm(i, j):
            """No ray close enough to echoing that it could within the interval."""
            return np.minimum(near[i], near[j]) >= s[j] - s[i]

        def bend(i, k, j):
            """How far the readings at k are from the line through i and j (all beams)."""
            w = (s[k] - s[i]) / (s[j] - s[i])
            line = vals[:, i] + w * (vals[:, j] - vals[:, i])
            return np.max(np.abs(vals[:, k] - line), axis=0)

        def step(i, j):
            """Whether no reading changes between i and j by more than a jump would (as
            :func:`_locate_jumps` tells a jump)."""
            return np.max(np.abs(vals[:, j] - vals[:, i]), axis=0) <= threshold_m + 2.0 * (s[j] - s[i])

        same = wid[picks[:-1]] == wid[picks[1:]]
        straight = np.zeros(picks.size, dtype=bool)
        if picks.size >= 3:
            inner = same[:-1] & same[1:]
            straight[1:-1] = inner & (bend(picks[:-2], picks[1:-1], picks[2:]) <= linear_tol_m)
        i, j = picks[:-1][same], picks[1:][same]
        ok = (straight[:-1][same] & straight[1:][same] & step(i, j) & calm(i, j)) | (j - i <= 1)
        i, j = i[~ok], j[~ok]
        while i.size:
            k = (i + j) // 2
            vals[:, k], near[k] = self.cast_near(s[k], coarse_m)
            have[k] = True
            ok = (bend(i, k, j) <= linear_tol_m) & step(i, j) & calm(i, k) & calm(k, j)
            i, j = i[~ok], j[~ok]
            k = k[~ok]
            i, j = np.concatenate([i, k]), np.concatenate([k, j])
            keep = j - i > 1
            i, j = i[keep], j[keep]
        if not have.all():
            for w in np.unique(wid[~have]):
                sel = wid == w
                idx = np.flatnonzero(sel & have)
                miss = np.flatnonzero(sel & ~have)
                for b in range(vals.shape[0]):
                    vals[b, miss] = np.interp(s[miss], s[idx], vals[b, idx])
        return vals


def _locate_jumps(cast, s, vals, threshold_m, tol_m, wid=None, step_m=_STEP_M):
    """Brackets [lo, hi] (each ``tol_m`` wide or less) of the jumps between consecutive points
    (of the same window, where ``wid`` names them), and the index of the point before each.

    A jump: a change by more than ``threshold_m`` plus twice the distance, or a step of more
    than ``step_m`` in readings that run on straight on both sides (:func:`_steps`). Each is
    bisected toward the side whose reading, carried on along its neighbouring interval's slope,
    the midpoint's matches."""
    los, his, ats = [], [], []
    ds = np.diff(s)
    same = np.ones(ds.size, dtype=bool) if wid is None else wid[1:] == wid[:-1]
    for k in range(vals.shape[0]):
        dr = np.diff(vals[k])
        slope_before, slope_after, small = _steps(ds, dr, same, tol_m, step_m)
        big = np.abs(dr) > threshold_m + 2.0 * ds
        jump = np.flatnonzero((big | small) & (ds > tol_m) & same)
        if jump.size == 0:
            continue
        a, c = s[jump].copy(), s[jump + 1].copy()
        ra, rc = vals[k, jump].copy(), vals[k, jump + 1].copy()
        pa, pc = slope_before[jump], slope_after[jump]
        while float(np.max(c - a)) > tol_m:
            mid = 0.5 * (a + c)
            rm = cast(mid)[k]
            left = np.abs(rm - (ra + pa * (mid - a))) <= np.abs(rm - (rc - pc * (c - mid)))
            a = np.where(left, mid, a)
            ra = np.where(left, rm, ra)
            c = np.where(left, c, mid)
            rc = np.where(left, rc, rm)
        los.append(a)
        his.append(c)
        ats.append(jump)
    if not los:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.intp)
    return np.concatenate(los), np.concatenate(his), np.concatenate(ats)


def _steps(ds, dr, same, tol_m, step_m):
    """For each interval between consecutive points: the slopes of the intervals before and after
    it (0 where there is none of the same window, or it is a located step), and whether it holds
    a step larger than ``step_m``: its change differs from what both neighbours' slopes carry
    over it by more than that, the same way (a bend in readings that are continuous makes the
    two differences of opposite signs)."""
    slope = np.where(ds > 0, dr / np.where(ds > 0, ds, 1.0), 0.0)
    usable = same & (ds > 1.5 * tol_m)  # not across windows, not a step located already
    before = np.zeros(ds.size)
    after = np.zeros(ds.size)
    has_before = np.zeros(ds.size, dtype=bool)
    has_after = np.zeros(ds.size, dtype=bool)
    before[1:] = np.clip(slope[:-1], -_MAX_SLOPE, _MAX_SLOPE)
    has_before[1:] = usable[:-1] & usable[1:]
    after[:-1] = np.clip(slope[1:], -_MAX_SLOPE, _MAX_SLOPE)
    has_after[:-1] = usable[1:] & usable[:-1]
    before = np.where(has_before, before, 0.0)
    after = np.where(has_after, after, 0.0)
    e_before = dr - before * ds
    e_after = dr - after * ds
    small = (has_before & has_after & (np.sign(e_before) == np.sign(e_after))
             & (np.minimum(np.abs(e_before), np.abs(e_after)) > step_m))
    return before, after, small


_WORKER: _Caster | None = None


def _init_worker(args):
    global _WORKER
    _WORKER = _Caster(*args)


def _run_chunk(windows, params):
    return _WORKER.run(windows, *params)


def _run_all(caster: _Caster, init_args, windows, params, jobs: int):
    """``caster.run(windows, *params)``, the windows split among ``jobs`` processes (each
    window's result does not depend on the split)."""
    if jobs <= 1 or len(windows) <= 1:
        return caster.run(windows, *params)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    n_chunks = min(len(windows), 4 * jobs)
    order = sorted(range(len(windows)), key=lambda i: -len(windows[i]))
    chunks = [order[c::n_chunks] for c in range(n_chunks)]  # dealt out, largest first
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=min(jobs, n_chunks), mp_context=ctx,
                             initializer=_init_worker, initargs=(init_args,)) as pool:
        futures = [pool.submit(_run_chunk, [windows[i] for i in ch], params) for ch in chunks]
        out = [None] * len(windows)
        for ch, fut in zip(chunks, futures, strict=True):
            for i, res in zip(ch, fut.result(), strict=True):
                out[i] = res
        return out


def _plain_reading(beams, sampling, rings, diameter_m: float, ahead_m: float,
                   behind_m: float) -> np.ndarray:
    """Each beam's reading in a plain straight pipe of ``diameter_m`` (the same all along it)."""
    length = 2.0 * (ahead_m + behind_m) + 4.0
    route = compile_route([PieceSpec("straight", "plain", length_m=length, diameter_m=diameter_m),
                           PieceSpec("end", "end", end_kind="open")])
    caster = _Caster(route, beams, sampling, rings, max(ahead_m, behind_m) + 2.0)
    return caster.cast([behind_m + 2.0 + 0.5 * (length - 4.0 - ahead_m - behind_m)])[:, 0]
