"""Linear interpolation on a grid, written once and compiled (numba).

:func:`interval` finds the cell of a query (from a hint: queries along a run move little), and
:func:`interp_at` evaluates ``numpy.interp``'s formula in that cell with numpy's rules and numbers,
so a compiled loop and numpy agree to the bit. The particle filter's fused passes read their table
with precomputed cell slopes instead (:mod:`pipebot.core.localization.kernels`: a different, faster
form of the same interpolation, tested against this one).
"""

from __future__ import annotations

from pipebot.core._jit import njit

__all__ = ["interp_at", "interp_hinted", "interval"]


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
def interp_hinted(xp, fp, x, hint):
    """:func:`interval` then :func:`interp_at` in one compiled call (a scalar look-up from Python
    pays one dispatch, not two): returns ``(numpy.interp(x, xp, fp), j)``, ``j`` the next hint."""
    j = interval(xp, x, hint)
    return interp_at(xp, fp, j, x), j
