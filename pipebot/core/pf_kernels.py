"""Compiled inner loops of the particle filter (:mod:`pipebot.core.pf`).

Each kernel is one pass over the particles doing what numpy would do in several (draw, add, bound,
search, interpolate): the filter's step is then a few of these passes plus numpy's SIMD ``exp`` and
``log1p``, which numba (without Intel's SVML) computes 5-10x slower than numpy does. Compiled by
numba and cached on disk (plain Python without numba: correct, slow; see
:mod:`pipebot.core.dynamics`).

The expected reading of a particle is the map's table read at its *table coordinate*
``q = max(x, E)`` (pf.py's docstring): the sensed position, held at the exit ``E`` of the fitting
behind while ``x`` is below it (a particle whose stretch is longer than the map says starts with
``x`` before ``E``, where the table describes the previous fitting, not this stretch).
"""

from __future__ import annotations

import math

import numpy as np

from pipebot.core.dynamics import HAVE_NUMBA, njit

if HAVE_NUMBA:
    from numba import njit as _numba_njit

    from pipebot.core.dynamics import _NRT_OPTION

    def njit_sums(fn):
        """:func:`njit` without reference counting, with sums allowed to be reordered
        (``reassoc``, ``nsz``): the reductions are vectorised (3x faster); a sum then differs from a
        left-to-right loop's in its last bits, the same on every run."""
        opts = {"cache": True, "error_model": "numpy", "fastmath": {"reassoc", "nsz"}}
        if _NRT_OPTION:
            opts["_nrt"] = False
        return _numba_njit(**opts)(fn)

else:  # pragma: no cover - exercised only without numba
    njit_sums = njit


@njit
def fill_normals(rng, out):
    """``out[:] = N(0, 1)`` draws from ``rng`` (numba's ziggurat: ~2x faster than numpy's here).

    Passing a Generator into a compiled function costs ~10 us, so the filter draws many steps'
    noise in one call and hands each step its slice.
    """
    for i in range(out.size):
        out[i] = rng.standard_normal()


@njit(refcount=False)
def predict_pass(x, q, lower, exit_m, d, sigma, noise):
    """``x += d + sigma noise`` per particle, then its table coordinate ``q = max(x, lower)``.

    ``noise``: one standard normal per particle. Returns
    ``(x_min, x_max, q_min, q_max, min(exit - x))``.
    """
    n = x.size
    x_lo = math.inf
    x_hi = -math.inf
    q_lo = math.inf
    q_hi = -math.inf
    margin = math.inf
    for i in range(n):
        xi = x[i] + d + sigma * noise[i]
        x[i] = xi
        qi = xi if xi > lower[i] else lower[i]
        q[i] = qi
        if xi < x_lo:
            x_lo = xi
        if xi > x_hi:
            x_hi = xi
        if qi < q_lo:
            q_lo = qi
        if qi > q_hi:
            q_hi = qi
        m = exit_m[i] - xi
        if m < margin:
            margin = m
    return x_lo, x_hi, q_lo, q_hi, margin


@njit(refcount=False)
def table_coordinates(x, q, lower):
    """``q = max(x, lower)`` of every particle (after an initialisation, crossing or resampling)."""
    for i in range(x.size):
        xi = x[i]
        q[i] = xi if xi > lower[i] else lower[i]


@njit
def cell_slopes(grid, row):
    """``(row[j + 1] - row[j]) / (grid[j + 1] - grid[j])`` per cell (0 for an empty cell)."""
    out = np.zeros(row.size)
    for j in range(row.size - 1):
        h = grid[j + 1] - grid[j]
        if h > 0.0:
            out[j] = (row[j + 1] - row[j]) / h
    return out


@njit(refcount=False)
def _cell(grid, qi):
    """``j`` with ``grid[j] <= qi < grid[j + 1]`` by bisection (``grid[0] <= qi < grid[-1]``)."""
    lo = 0
    hi = grid.size - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if grid[mid] <= qi:
            lo = mid
        else:
            hi = mid
    return lo


def padded_table(grid, row):
    """``(grid, row, slope)`` with a sentinel point far beyond each end (the end values repeated):
    :func:`hit_exponents` then needs no end tests, and reads constant values beyond the ends as
    ``np.interp`` does."""
    g = np.concatenate([[grid[0] - 1e12], grid, [grid[-1] + 1e12]])
    r = np.concatenate([[row[0]], row, [row[-1]]])
    return g, r, cell_slopes(g, r)


@njit(refcount=False)
def hit_exponents(q, grid, row, slope, zs, b, cap, t, short, t2):
    """``t = b - min((row(q) - zs)^2, cap)``; if ``short``, ``t2 = row(q)`` where ``row(q) > zs``
    (a nearer echo than expected is possible), else ``inf`` (numpy then divides, vectorised).

    ``grid, row, slope``: the scaled table (``a r``) from :func:`padded_table`, linear in between.
    The search walks from the previous particle's cell: particles are kept nearly sorted, so it
    moves by at most a cell; a particle farther away is found by bisection.
    """
    j = 1
    floor = b - cap
    for i in range(q.size):
        qi = q[i]
        # grid[j] <= qi < grid[j + 1]: one step from the last cell, else bisect
        if grid[j] > qi:
            j -= 1
            if grid[j] > qi:
                j = _cell(grid, qi)
        elif grid[j + 1] <= qi:
            j += 1
            if grid[j + 1] <= qi:
                j = _cell(grid, qi)
        r = row[j] + (qi - grid[j]) * slope[j]
        e = r - zs
        e *= e
        t[i] = b - e if e < cap else floor
        if short:
            t2[i] = r if r > zs else math.inf


@njit(refcount=False)
def accumulate_and_shift(logw, t, bound, floor, out):
    """``logw += t``, then ``out = max(logw - bound, floor)`` (one pass)."""
    for i in range(logw.size):
        v = logw[i] + t[i]
        logw[i] = v
        v -= bound
        out[i] = v if v > floor else floor


@njit_sums
def sum_and_squares(w):
    """``(sum w, sum w^2)``."""
    s = 0.0
    s2 = 0.0
    for i in range(w.size):
        v = w[i]
        s += v
        s2 += v * v
    return s, s2


@njit_sums
def weight_sums_and_moments(x, anchor, c, w, s):
    """:func:`sum_and_squares` of ``w`` and :func:`map_moments` in one pass.

    Returns ``(sum w, sum w^2, sum w (s - ref), sum w (s - ref)^2, ref)``.
    """
    n = x.size
    ref = 0.0
    sw = 0.0
    sq = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(n):
        xi = x[i]
        gap = anchor[i] - xi
        si = xi + c[i] * gap if gap > 0.0 else xi
        s[i] = si
        if i == 0:
            ref = si
        wi = w[i]
        dv = si - ref
        sw += wi
        sq += wi * wi
        s1 += wi * dv
        s2 += wi * dv * dv
    return sw, sq, s1, s2, ref


@njit_sums
def map_moments(x, anchor, c, w, s):
    """Map arc lengths ``s = x + c max(A - x, 0)`` into ``s``, and their weighted moments.

    Returns ``(sum w, sum w (s - ref), sum w (s - ref)^2, ref)`` with ``ref`` the first particle's
    ``s`` (shifted sums: no cancellation however far along the route).
    """
    n = x.size
    ref = 0.0
    sw = 0.0
    s1 = 0.0
    s2 = 0.0
    for i in range(n):
        xi = x[i]
        gap = anchor[i] - xi
        si = xi + c[i] * gap if gap > 0.0 else xi
        s[i] = si
        if i == 0:
            ref = si
        wi = w[i]
        dv = si - ref
        sw += wi
        s1 += wi * dv
        s2 += wi * dv * dv
    return sw, s1, s2, ref


@njit_sums
def window_mass(s, w, lo, hi):
    """``sum w [lo <= s <= hi]``."""
    m = 0.0
    for i in range(s.size):
        si = s[i]
        if lo <= si <= hi:
            m += w[i]
    return m


_READY = False


def compile_all() -> None:
    """Compile (or load from numba's cache) every pass now, on tiny arrays, once per process: the
    filter's first update then measures the filter, not the compiler."""
    global _READY
    if _READY:
        return
    f = np.zeros(2)
    fill_normals(np.random.default_rng(0), f[:1])
    predict_pass(f.copy(), f.copy(), f, f + 1.0, 0.0, 0.0, f)
    table_coordinates(f.copy(), f.copy(), f)
    g, r, s = padded_table(np.array([0.0, 1.0]), np.array([1.0, 2.0]))
    hit_exponents(f, g, r, s, 1.0, 1.0, 2.0, f.copy(), True, f.copy())
    accumulate_and_shift(f.copy(), f, 0.0, -700.0, f.copy())
    sum_and_squares(f)
    weight_sums_and_moments(f, f, f, f, f.copy())
    map_moments(f, f, f, f, f.copy())
    window_mass(f, f, 0.0, 1.0)
    _READY = True
