"""Compiled beam casting: the shortest echo over a ranger's cone (the hot path of :mod:`.beams`).

Every ray is cast by :func:`~pipebot.core.sensing.rays.cast_ray` against the packed primitives
(:mod:`.rays`). :func:`cone_min_kernel` gives the shortest echo over fixed directions of the cone.
:func:`beam_min_kernel` gives a beam's reading, the shortest echo over its cone: a grid of rays,
then a search around the grid's shortest echoes and from its rays that narrowly miss the
incidence limit (:func:`_refine`), so that the shortest echo is found where it lies, on the edge
of the patch of echoing rays, and a patch smaller than the grid's spacing is found at every pose.

This is the only implementation of casting in pipebot; the reference for the tests (numpy, all
the quartic's real roots, a dense uniform cone) is ``tests/core/sensing/reference_cast.py``.
"""

from __future__ import annotations

import math

import numpy as np

from pipebot.core._jit import njit
from pipebot.core.sensing.rays import _ZERO, _candidates, _incidence_rate, cast_ray

_SEED_SLACK_M = 0.1  # a grid echo longer than the best by more is not refined
# Integers the kernels pass on, typed int64 (numba compiles a callee once more for each literal)
_MODE_RINGS, _MODE_WINDOW = np.int64(0), np.int64(1)  # how _column searches


# --------------------------------------------------------------------------------------------
# Fixed directions of the cone


@njit(refcount=False)
def cone_min_kernel(rows, kinds, origins, frames, dirs_local, reach, cos_lim, out, cand, fs, iw):
    """Shortest echo over fixed cone directions (beam frame: rows of ``dirs_local`` are the
    components along the axis, e1, e2; row 0 the axis) at each pose (``inf``: none)."""
    m = (fs.size - 8) // 2
    for i in range(origins.shape[0]):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        fr = frames[i]
        nc = _candidates(rows, ox, oy, oz, fr[0, 0], fr[0, 1], fr[0, 2], reach, cand)
        best = math.inf
        for j in range(dirs_local.shape[0]):
            la, l1, l2 = dirs_local[j, 0], dirs_local[j, 1], dirs_local[j, 2]
            dx = la * fr[0, 0] + l1 * fr[1, 0] + l2 * fr[2, 0]
            dy = la * fr[0, 1] + l1 * fr[1, 1] + l2 * fr[2, 1]
            dz = la * fr[0, 2] + l1 * fr[1, 2] + l2 * fr[2, 2]
            r = cast_ray(rows, kinds, cand, nc, fs, iw, m, ox, oy, oz, dx, dy, dz, reach, cos_lim)[0]
            if r < best:
                best = r
        out[i] = best


# --------------------------------------------------------------------------------------------
# One beam: the shortest echo over its cone, refined where it matters
#
# ``geo`` is the tuple (rows, kinds) from :func:`.rays.pack`; ``scr`` the tuple (cand, fs, iw)
# of :func:`.rays.scratch`; a pose is ``origin`` (3,) and ``frame`` (3, 3), whose rows are the
# beam's axis and the two directions of azimuth 0 and 90 deg, in world coordinates. A ray of the
# cone is (beta, phi): its angle from the axis and its azimuth.


@njit(refcount=False)
def _ray_local(geo, scr, nc, origin, frame, la, l1, l2, reach, cos_lim):
    """(echo distance, incidence margin, exit primitive, exit code) of the ray ``la`` axis +
    ``l1`` e1 + ``l2`` e2 (a unit vector in the beam's frame); the margin is
    ``cos_lim - cos(incidence)`` where the ray leaves through a surface that can echo, else inf."""
    dx = la * frame[0, 0] + l1 * frame[1, 0] + l2 * frame[2, 0]
    dy = la * frame[0, 1] + l1 * frame[1, 1] + l2 * frame[2, 1]
    dz = la * frame[0, 2] + l1 * frame[1, 2] + l2 * frame[2, 2]
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    rows, kinds = geo
    cand, fs, iw = scr
    iw[iw.size - 1] += 1  # rays cast (a statistic)
    r, _, cosi, capable, prim, code = cast_ray(rows, kinds, cand, nc, fs, iw, (fs.size - 8) // 2,
                                               origin[0], origin[1], origin[2], dx / n, dy / n,
                                               dz / n, reach, cos_lim)
    return r, (cos_lim - cosi) if capable else math.inf, prim, code


@njit(refcount=False)
def _ray_at(geo, scr, nc, origin, frame, beta, phi, reach, cos_lim):
    """:func:`_ray_local` of the ray (beta, phi)."""
    sb = math.sin(beta)
    return _ray_local(geo, scr, nc, origin, frame, math.cos(beta), sb * math.cos(phi),
                      sb * math.sin(phi), reach, cos_lim)


@njit(refcount=False)
def _column_min(geo, scr, nc, origin, frame, phi, b_lo, b_hi, n_win, half, reach, cos_lim,
                n_bisect, vals):
    """Shortest echo along the azimuth ``phi`` near beta in [b_lo, b_hi] (``n_win`` samples; a
    minimum at an end of the window is followed beyond it while the echo shortens; the edges of
    the echo run next to the minimum located by bisection, a smooth minimum by a parabola)."""
    b_lo = max(b_lo, 0.0)
    b_hi = min(b_hi, half)
    h = (b_hi - b_lo) / (n_win - 1)
    vk = math.inf
    kb = -1
    for k in range(n_win):
        v, _, _, _ = _ray_at(geo, scr, nc, origin, frame, b_lo + h * k, phi, reach, cos_lim)
        vals[k] = v
        if v < vk:
            vk, kb = v, k
    if kb < 0:
        return vk
    bk = b_lo + h * kb
    vn = vals[kb - 1] if kb > 0 else math.nan  # the values next to the minimum, below and above
    vp = vals[kb + 1] if kb < n_win - 1 else math.nan
    for side in (-1, 1):
        if (side < 0 and kb > 0) or (side > 0 and kb < n_win - 1):
            continue
        for _ in range(4 * n_win):
            bn = bk + side * h
            if bn < 0.0 or bn > half:
                break
            v, _, _, _ = _ray_at(geo, scr, nc, origin, frame, bn, phi, reach, cos_lim)
            if v < vk:
                if side < 0:
                    vp = vk
                else:
                    vn = vk
                vk, bk = v, bn
                continue
            if side < 0:
                vn = v
            else:
                vp = v
            break
    best = vk
    if vn < math.inf and vp < math.inf:
        den = vn - 2.0 * vk + vp
        if den > 0.0:
            off = 0.5 * (vn - vp) / den
            if -1.0 < off < 1.0:
                v, _, _, _ = _ray_at(geo, scr, nc, origin, frame, bk + off * h, phi, reach, cos_lim)
                best = min(best, v)
    for side in (-1, 1):
        if not (vn if side < 0 else vp) == math.inf:
            continue
        a, c = bk, bk + side * h  # a echoes, c does not
        for _ in range(n_bisect):
            m = 0.5 * (a + c)
            v, _, _, _ = _ray_at(geo, scr, nc, origin, frame, m, phi, reach, cos_lim)
            if v < math.inf:
                a = m
                best = min(best, v)
            else:
                c = m
    return best


@njit(refcount=False)
def _column_min_rings(geo, scr, nc, origin, frame, phi, rings, mask, reach, cos_lim, n_bisect,
                      vals):
    """Shortest echo along the azimuth ``phi`` on the rings where ``mask`` is set: the edges of
    every echo run located by bisection between a ring that echoes and its neighbour that does
    not, a smooth minimum inside a run by a parabola through three rings."""
    nr = rings.size
    best = math.inf
    for r in range(nr):
        if mask[r]:
            v, _, _, _ = _ray_at(geo, scr, nc, origin, frame, rings[r], phi, reach, cos_lim)
            vals[r] = v
            best = min(best, v)
    if best == math.inf:
        return best
    for r in range(nr):
        if not mask[r]:
            continue
        v = vals[r]
        if r + 1 < nr and mask[r + 1] and ((v < math.inf) != (vals[r + 1] < math.inf)):
            if v < math.inf:
                a, c = rings[r], rings[r + 1]
            else:
                a, c = rings[r + 1], rings[r]
            for _ in range(n_bisect):
                m = 0.5 * (a + c)
                w, _, _, _ = _ray_at(geo, scr, nc, origin, frame, m, phi, reach, cos_lim)
                if w < math.inf:
                    a = m
                    best = min(best, w)
                else:
                    c = m
        if (0 < r < nr - 1 and mask[r - 1] and mask[r + 1] and v < math.inf
                and vals[r - 1] < math.inf and vals[r + 1] < math.inf
                and v <= vals[r - 1] and v <= vals[r + 1]):
            x0, x1, x2 = rings[r - 1], rings[r], rings[r + 1]
            f0, f1, f2 = vals[r - 1], v, vals[r + 1]
            num = (x1 - x0) ** 2 * (f1 - f2) - (x1 - x2) ** 2 * (f1 - f0)
            den = (x1 - x0) * (f1 - f2) - (x1 - x2) * (f1 - f0)
            if den != 0.0:
                xv = x1 - 0.5 * num / den
                if x0 < xv < x2:
                    w, _, _, _ = _ray_at(geo, scr, nc, origin, frame, xv, phi, reach, cos_lim)
                    best = min(best, w)
    return best


@njit(refcount=False)
def _column(geo, scr, nc, origin, frame, phi, mode, rings, mask, b_lo, b_hi, half, reach,
            cos_lim, n_bisect, vals):
    if mode == _MODE_RINGS:
        return _column_min_rings(geo, scr, nc, origin, frame, phi, rings, mask, reach, cos_lim,
                                 n_bisect, vals)
    return _column_min(geo, scr, nc, origin, frame, phi, b_lo, b_hi, 5, half, reach, cos_lim,
                       n_bisect, vals)


@njit(refcount=False)
def _refine_azimuth(geo, scr, nc, origin, frame, phi0, hp, mode, rings, mask, b_lo, b_hi, half,
                    reach, cos_lim, n_bisect, tol_phi, max_eval, vals):
    """Shortest echo over the azimuths [phi0 - hp, phi0 + hp]: Brent's bounded minimisation (as
    scipy.optimize.fminbound, starting at phi0) of the column minimum (:func:`_column`: on the
    rings of ``mask`` for mode 0, near beta in [b_lo, b_hi] for mode 1)."""
    lo, hi = phi0 - hp, phi0 + hp
    penalty = reach + 1.0
    golden = 0.3819660112501051
    x = w = v = phi0
    fx = _column(geo, scr, nc, origin, frame, x, mode, rings, mask, b_lo, b_hi, half, reach,
                 cos_lim, n_bisect, vals)
    best = fx
    if fx == math.inf:
        fx = penalty
    fw = fv = fx
    d = e = 0.0
    for _ in range(max_eval):
        xm = 0.5 * (lo + hi)
        tol1 = 1e-9 * abs(x) + tol_phi / 3.0
        tol2 = 2.0 * tol1
        if abs(x - xm) <= tol2 - 0.5 * (hi - lo):
            break
        golden_step = True
        if abs(e) > tol1:
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r = e
            e = d
            if abs(p) < abs(0.5 * q * r) and p > q * (lo - x) and p < q * (hi - x):
                d = p / q
                u = x + d
                if (u - lo) < tol2 or (hi - u) < tol2:
                    d = tol1 if xm >= x else -tol1
                golden_step = False
        if golden_step:
            e = (hi - x) if x < xm else (lo - x)
            d = golden * e
        u = x + (d if abs(d) >= tol1 else (tol1 if d > 0 else -tol1))
        fu = _column(geo, scr, nc, origin, frame, u, mode, rings, mask, b_lo, b_hi, half, reach,
                     cos_lim, n_bisect, vals)
        best = min(best, fu)
        if fu == math.inf:
            fu = penalty + abs(u - phi0)
        if fu <= fx:
            if u >= x:
                lo = x
            else:
                hi = x
            v, fv = w, fw
            w, fw = x, fx
            x, fx = u, fu
        else:
            if u < x:
                lo = u
            else:
                hi = u
            if fu <= fw or w == x:
                v, fv = w, fw
                w, fw = u, fu
            elif fu <= fv or v == x or v == w:
                v, fv = u, fu
    return best


@njit(refcount=False)
def _near_miss(geo, scr, nc, origin, frame, beta0, phi0, g0, prim, hb, hp, half, reach, cos_lim,
               tol_phi, max_iter):
    """Pattern search from a ray that just misses the incidence limit (margin ``g0``) on the
    surface of primitive ``prim``, over the rays that leave through that surface, for one that
    echoes there: (found, beta, phi, step in beta, step in phi)."""
    b, p, g = beta0, phi0, g0
    for _ in range(max_iter):
        if hp < tol_phi:
            break
        bb, bp, bg = b, p, g
        for ib in (-1, 0, 1):
            for ip in (-1, 0, 1):
                if ib == 0 and ip == 0:
                    continue
                nb = min(max(b + ib * hb, 0.0), half)
                npp = p + ip * hp
                v, gm, pm, _ = _ray_at(geo, scr, nc, origin, frame, nb, npp, reach, cos_lim)
                if pm != prim:
                    continue
                if v < math.inf:
                    return True, nb, npp, hb, hp
                if gm < bg:
                    bb, bp, bg = nb, npp, gm
        if bg < g:
            b, p, g = bb, bp, bg
        else:
            hb *= 0.5
            hp *= 0.5
    return False, b, p, hb, hp


@njit(refcount=False)
def _insert_seed(seeds, ns, n_max, x, r, j, prim):
    """Keep the ``n_max`` smallest ``x`` in ``seeds`` (rows: x, ring, azimuth, primitive)."""
    pos = ns
    while pos > 0 and seeds[pos - 1, 0] > x:
        pos -= 1
    if pos >= n_max:
        return ns
    for q in range(min(ns, n_max - 1), pos, -1):
        for c in range(4):
            seeds[q, c] = seeds[q - 1, c]
    seeds[pos, 0], seeds[pos, 1], seeds[pos, 2], seeds[pos, 3] = x, r, j, prim
    return min(ns + 1, n_max)


@njit(refcount=False)
def _refine(geo, scr, nc, origin, frame, rings, n_az, half, reach, cos_lim, near_margin, n_seeds,
            n_bisect, tol_phi, max_eval, D, G, Pm, vals, seeds, colmin, mask):
    """The shortest echo found by refining the grid ``D`` (see :func:`beam_min_kernel`).

    Seeds: the azimuths where the grid's column minimum is a local minimum (the best
    ``n_seeds``); the shortest grid echo on each surface that echoes (the best ``n_seeds`` of
    those: a surface whose echoes are all a little longer than another's on the grid may still
    hold the shortest between the grid's rays); the rays that miss the incidence limit by less
    than ``near_margin`` (in cosine) and are local minima of that margin on their surface.
    """
    nr = rings.size
    dphi = 2.0 * math.pi / n_az
    best = math.inf
    for r in range(nr):
        for j in range(n_az):
            best = min(best, D[r, j])
    kept = vals[nr:]  # the azimuths and surfaces of the seeds of kind 0
    n_kept = 0
    for j in range(n_az):
        m = math.inf
        for r in range(nr):
            m = min(m, D[r, j])
        colmin[j] = m
    for kind in range(3):
        ns = _ZERO
        if kind == 0:
            # local minima of the column minima; of a run of equal ones (a plateau), its first
            for j in range(n_az):
                x = colmin[j]
                left, right = colmin[(j - 1) % n_az], colmin[(j + 1) % n_az]
                if x < math.inf and x < left and x <= right:
                    r = 0
                    while D[r, j] != x:
                        r += 1
                    ns = _insert_seed(seeds, ns, n_seeds, x, r, j, Pm[r, j])
            if ns == 0 and colmin[0] < math.inf:  # all equal
                r = 0
                while D[r, 0] != colmin[0]:
                    r += 1
                ns = _insert_seed(seeds, ns, n_seeds, colmin[0], r, _ZERO, Pm[r, 0])
            for q in range(ns):
                kept[2 * q], kept[2 * q + 1] = seeds[q, 2], seeds[q, 3]
            n_kept = ns
        elif kind == 1:
            # the best grid echo of each surface (slots beyond n_seeds: kept in order of value)
            for r in range(nr):
                for j in range(n_az):
                    x = D[r, j]
                    if not x < math.inf:
                        continue
                    q = 0
                    while q < ns and int(seeds[q, 3]) != Pm[r, j]:
                        q += 1
                    if q < ns:
                        if x < seeds[q, 0]:  # drop the surface's old entry, insert anew
                            for q2 in range(q, ns - 1):
                                for c in range(4):
                                    seeds[q2, c] = seeds[q2 + 1, c]
                            ns -= 1
                        else:
                            continue
                    ns = _insert_seed(seeds, ns, n_seeds, x, r, j, Pm[r, j])
        else:
            for r in range(1, nr):
                for j in range(n_az):
                    x = G[r, j]
                    if not D[r, j] == math.inf or not x < near_margin:
                        continue
                    low = True
                    for dr in (-1, 0, 1):
                        rr = r + dr
                        if rr < 1 or rr >= nr:
                            continue
                        for dj in (-1, 0, 1):
                            jj = (j + dj) % n_az
                            if ((dr != 0 or dj != 0) and D[rr, jj] == math.inf
                                    and Pm[rr, jj] == Pm[r, j] and G[rr, jj] < x):
                                low = False
                    if low:
                        ns = _insert_seed(seeds, ns, n_seeds, x, r, j, Pm[r, j])
        for q in range(ns):
            r = int(seeds[q, 1])
            j = int(seeds[q, 2])
            if kind < 2 and seeds[q, 0] > best + _SEED_SLACK_M:
                continue  # refining cannot bring it down to the best found
            if kind == 1:
                # a surface's best echo whose azimuth a seed of kind 0 on it covered already
                covered = False
                for q0 in range(n_kept):
                    dj = abs(j - int(kept[2 * q0])) % n_az
                    if min(dj, n_az - dj) <= 1 and int(kept[2 * q0 + 1]) == int(seeds[q, 3]):
                        covered = True
                if covered:
                    continue
            if kind < 2:
                # the rings that echo at this azimuth or the next ones, and their neighbours
                for rr in range(nr):
                    mask[rr] = False
                for rr in range(nr):
                    for dj in (-1, 0, 1):
                        if D[rr, (j + dj) % n_az] < math.inf:
                            for r2 in (rr - 1, rr, rr + 1):
                                if 0 <= r2 < nr:
                                    mask[r2] = True
                v = _refine_azimuth(geo, scr, nc, origin, frame, j * dphi, 1.5 * dphi,
                                    _MODE_RINGS, rings, mask, 0.0, 0.0, half, reach, cos_lim,
                                    n_bisect, tol_phi, max_eval, vals)
            else:
                hb = max(rings[r] - rings[r - 1], rings[min(r + 1, nr - 1)] - rings[r])
                found, b0, p0, hb, hp = _near_miss(geo, scr, nc, origin, frame, rings[r], j * dphi,
                                                   seeds[q, 0], int(seeds[q, 3]), hb, dphi, half,
                                                   reach, cos_lim, tol_phi, 40)
                if not found:
                    continue
                v = _refine_azimuth(geo, scr, nc, origin, frame, p0, 2.0 * hp, _MODE_WINDOW,
                                    rings, mask, b0 - 2.0 * hb, b0 + 2.0 * hb, half, reach,
                                    cos_lim, n_bisect, tol_phi, max_eval, vals)
            best = min(best, v)
    return best


@njit(refcount=False)
def _travel(D, T, Pm, best, max_range):
    """The least travel before a new patch of the cone may echo: over the grid's rays that do
    not echo and are not next to one that echoes on the same surface (those only widen a patch
    that echoes already, which moves the reading continuously), their travel ``T``; and, when
    nothing echoes within range, how far beyond it the nearest echo is."""
    nr, n_az = D.shape
    out = math.inf
    for r in range(nr):
        for j in range(n_az):
            v = D[r, j]
            if v < math.inf:
                if best > max_range and v - max_range < out:
                    out = v - max_range
                continue
            t = T[r, j]
            if not t < out:
                continue
            edge = False
            for dr in (-1, 0, 1):
                rr = r + dr
                if rr < 0 or rr >= nr:
                    continue
                for dj in (-1, 0, 1):
                    jj = (j + dj) % n_az
                    if D[rr, jj] < math.inf and Pm[rr, jj] == Pm[r, j]:
                        edge = True
            if not edge:
                out = t
    return out


@njit(refcount=False)
def beam_min_kernel(geo, scr, origins, frames, rings, grid, n_az, half, reach, max_range, cos_lim,
                    refine, near_margin, n_seeds, n_bisect, tol_phi, max_eval, motion, spin, lever,
                    out, near, D, G, Pm, T, vals, seeds, colmin, mask):
    """Shortest echo of the beam at each pose (``inf``: none) into ``out``.

    Into ``near``: an estimate of how far (metres of travel) the robot is from a new patch of
    echoing rays (:func:`_travel`), from each grid ray's incidence margin over the rate at which
    moving along ``motion`` (unit, (n, 3)) changes it (:func:`.rays._incidence_rate`), the robot's
    frame turning at ``spin`` rad/m (the route's curvature; ``lever``: the sensor's distance from
    the robot's centre). Where it is less than the distance to the next pose cast, such a patch
    may appear in between. It is not a bound: it leaves out how far a slanting ray's hit point
    slides, the sweep of the hit points as the frame turns, and rays between the grid's (a
    bound with the first two cast 2.7 times as many points on the 14.6 km ky4 route, and in a
    2 mm sweep of it left 207 of 602 876 points more than 5 mm off, against 223); the table's
    linearity and step tests catch the rest.

    ``rings`` (ascending, ``rings[0] == 0`` the axis) x ``n_az`` azimuths are cast first; with
    ``refine``, the grid is refined around its shortest echoes on each surface and from the rays
    that miss the incidence limit narrowly (:func:`_refine`), so that a small patch of echoing
    rays between the grid's rays is found, not missed at some poses and hit at others.
    """
    rows, kinds = geo
    cand = scr[0]
    nr = rings.size
    lim = math.acos(cos_lim)
    for i in range(origins.shape[0]):
        origin = origins[i]
        frame = frames[i]
        nc = _candidates(rows, origin[0], origin[1], origin[2], frame[0, 0], frame[0, 1],
                         frame[0, 2], reach, cand)
        best = math.inf
        for r in range(nr):
            for j in range(n_az):
                if r == 0 and j > 0:
                    D[0, j], G[0, j], Pm[0, j] = D[0, 0], G[0, 0], Pm[0, 0]
                    continue
                v, g, pm, code = _ray_local(geo, scr, nc, origin, frame, grid[r, j, 0],
                                            grid[r, j, 1], grid[r, j, 2], reach, cos_lim)
                D[r, j], G[r, j], Pm[r, j] = v, g, pm
                if v < best:
                    best = v
                # how far the robot must travel before this ray could begin to echo
                if v == math.inf and g < math.inf:
                    rate = _incidence_rate(rows, kinds, pm, code, motion[i]) * (1.0 + spin[i] * lever)
                    rate += spin[i]
                    margin = math.acos(min(1.0, max(-1.0, cos_lim - g))) - lim
                    T[r, j] = margin / rate if rate > 0.0 else math.inf
                else:
                    T[r, j] = math.inf
        for j in range(1, n_az):
            T[0, j] = T[0, 0]
        near[i] = _travel(D, T, Pm, best, max_range)
        if refine:
            best = min(best, _refine(geo, scr, nc, origin, frame, rings, n_az, half, reach,
                                     cos_lim, near_margin, n_seeds, n_bisect, tol_phi, max_eval,
                                     D, G, Pm, vals, seeds, colmin, mask))
        out[i] = best


def beam_scratch(n_rings: int, sampling):
    """Scratch arrays of :func:`beam_min_kernel`: D, G, Pm, T, vals, seeds, colmin, mask."""
    n_az = sampling.n_azimuth
    return (np.empty((n_rings, n_az)), np.empty((n_rings, n_az)),
            np.empty((n_rings, n_az), dtype=np.int64), np.empty((n_rings, n_az)),
            np.empty(n_rings + 2 * sampling.n_seeds + 16),  # _refine keeps 2 per seed after nr
            np.empty((sampling.n_seeds + 1, 4)), np.empty(n_az), np.zeros(n_rings, dtype=np.bool_))
