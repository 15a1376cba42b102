"""An independent reference for the ranger: the same geometry and echo rule, cast another way.

Used by the tests (and ``benchmarks/bench_tables.py``) to judge the compiled casting of
:mod:`pipebot.core.sensing.rays` (one ray) and :mod:`pipebot.core.sensing.casting` (the cone
search) and the sampling of the cone in the range tables:

- ray against primitive in numpy, vectorised over rays: a tube by its quadratic, an elbow by *all*
  real roots of its quartic (eigenvalues of the companion matrix, polished by Newton steps), so
  no sign change is missed however thin;
- the walk through the union of every interval, the specular rule at the exit;
- the beam as a dense, uniform cone: ``n_azimuth`` rays on each of ``n_rings`` rings evenly spaced
  in angle up to the half-cone (the cone's edge included), plus the axis.

Nothing here is imported by pipebot.
"""

from __future__ import annotations

import math

import numpy as np

from pipebot.core.geometry.frames import route_frames
from pipebot.core.sensing.walls import FACE_OPEN, Tube

_WALL, _START, _END, _CLIP = 0, 1, 2, 3
_BIG = 1e9


def dense_cone(beam, n_azimuth: int = 360, n_rings: int = 150) -> np.ndarray:
    """Unit directions in the robot frame: the axis, then ``n_rings`` x ``n_azimuth`` rays."""
    axis = beam.axis_local
    ref = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(ref, axis)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    b = np.linspace(0.0, beam.half_cone_rad, n_rings + 1)[1:]
    phi = 2.0 * np.pi * np.arange(n_azimuth) / n_azimuth
    dirs = (np.cos(b)[:, None, None] * axis
            + np.sin(b)[:, None, None] * (np.cos(phi)[None, :, None] * e1
                                          + np.sin(phi)[None, :, None] * e2))
    return np.vstack([axis[None], dirs.reshape(-1, 3)])


def _slab(ou, du, length):
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = -ou / du
        t1 = (length - ou) / du
    pos, neg = du > 1e-15, du < -1e-15
    inside = (ou >= 0) & (ou <= length)
    a = np.where(pos, t0, np.where(neg, t1, np.where(inside, -_BIG, _BIG)))
    b = np.where(pos, t1, np.where(neg, t0, np.where(inside, _BIG, -_BIG)))
    return a, b, np.where(pos, _END, np.where(neg, _START, _CLIP))


def _tube(tube, o, d):
    """(M, 2) interval starts, ends and end codes of each ray inside a tube (empty: start > end)."""
    ax = tube.axis
    rel = o - tube.start_m
    ou, du = rel @ ax, d @ ax
    op, dp = rel - ou[:, None] * ax, d - du[:, None] * ax
    k = (tube.radius_end_m - tube.radius_start_m) / tube.length_m
    ra = tube.radius_start_m + k * ou
    qa = np.sum(dp * dp, axis=1) - k * k * du * du
    qb = 2.0 * (np.sum(op * dp, axis=1) - k * du * ra)
    qc = np.sum(op * op, axis=1) - ra * ra
    disc = qb * qb - 4 * qa * qc
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = (-qb - sq) / (2 * qa)
        r2 = (-qb + sq) / (2 * qa)
    lo_r, hi_r = np.fmin(r1, r2), np.fmax(r1, r2)
    real = disc > 0
    # Inside where the quadratic is negative: between the roots (qa > 0), outside them (qa < 0).
    pos = qa > 1e-14
    neg = qa < -1e-14
    flat = ~pos & ~neg
    i1 = np.where(pos, np.where(real, lo_r, _BIG), -_BIG)
    j1 = np.where(pos, np.where(real, hi_r, -_BIG),
                  np.where(neg & real, lo_r, np.where(qc < 0, _BIG, -_BIG)))
    i1 = np.where(flat, np.where(qc < 0, -_BIG, _BIG), i1)
    j1 = np.where(flat, np.where(qc < 0, _BIG, -_BIG), j1)
    i2 = np.where(neg & real, hi_r, _BIG)
    j2 = np.where(neg & real, _BIG, -_BIG)
    sa, sb, scode = _slab(ou, du, tube.length_m)
    starts, ends, codes = [], [], []
    for lo, hi in ((i1, j1), (i2, j2)):
        starts.append(np.maximum(lo, sa))
        ends.append(np.minimum(hi, sb))
        codes.append(np.where(hi < sb, _WALL, scode))
    return np.stack(starts, 1), np.stack(ends, 1), np.stack(codes, 1)


def _quartic_roots(coef):
    """Real roots of monic quartics (M, 5) as (M, 4), NaN where complex."""
    m = coef.shape[0]
    comp = np.zeros((m, 4, 4))
    comp[:, 0, :] = -coef[:, 1:]
    comp[:, 1, 0] = comp[:, 2, 1] = comp[:, 3, 2] = 1.0
    ev = np.linalg.eigvals(comp)
    scale = 1.0 + np.abs(ev)
    real = np.abs(ev.imag) <= 1e-7 * scale
    t = np.where(real, ev.real, np.nan)
    for _ in range(3):  # Newton polish
        f = (((t + coef[:, 1:2]) * t + coef[:, 2:3]) * t + coef[:, 3:4]) * t + coef[:, 4:5]
        df = ((4 * t + 3 * coef[:, 1:2]) * t + 2 * coef[:, 2:3]) * t + coef[:, 3:4]
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(np.abs(df) > 1e-300, f / df, 0.0)
        t = t - np.clip(step, -1e-3, 1e-3)
    return np.sort(t, axis=1)


def _torus(tor, o, d, reach):
    """(M, 3) intervals of each ray inside the elbow's torus section, within [0, reach]."""
    w0 = o - tor.centre_m
    R, r = tor.bend_radius_m, tor.radius_m
    n_end = tor.end_normal
    a1, b1 = w0 @ tor.e2, d @ tor.e2
    a2, b2 = w0 @ n_end, d @ n_end
    with np.errstate(divide="ignore", invalid="ignore"):
        lo1 = np.where(b1 > 1e-15, -a1 / b1, np.where(b1 < -1e-15, -_BIG, np.where(a1 >= 0, -_BIG, _BIG)))
        hi1 = np.where(b1 < -1e-15, -a1 / b1, np.where(b1 > 1e-15, _BIG, np.where(a1 >= 0, _BIG, -_BIG)))
        lo2 = np.where(b2 > 1e-15, -a2 / b2, np.where(b2 < -1e-15, -_BIG, np.where(a2 >= 0, -_BIG, _BIG)))
        hi2 = np.where(b2 < -1e-15, -a2 / b2, np.where(b2 > 1e-15, _BIG, np.where(a2 >= 0, _BIG, -_BIG)))
    w_lo = np.maximum(np.maximum(lo1, lo2), -1e-6)
    w_hi = np.minimum(hi1, hi2)
    w_code = np.where(hi1 < hi2, _START, _END)
    w_code = np.where(w_hi > reach, _CLIP, w_code)
    w_hi = np.minimum(w_hi, reach)
    ww = np.sum(w0 * w0, axis=1)
    a1q = 2 * np.sum(w0 * d, axis=1)
    a0q = ww + R * R - r * r
    wz, dz = w0 @ tor.e3, d @ tor.e3
    coef = np.stack([np.ones_like(ww), 2 * a1q, a1q * a1q + 2 * a0q - 4 * R * R * (1 - dz * dz),
                     2 * a1q * a0q - 4 * R * R * (a1q - 2 * wz * dz),
                     a0q * a0q - 4 * R * R * (ww - wz * wz)], axis=1)
    roots = _quartic_roots(coef)
    # The line is inside the torus between consecutive real roots where the quartic is negative.
    starts = np.full((o.shape[0], 3), _BIG)
    ends = np.full((o.shape[0], 3), -_BIG)
    codes = np.full((o.shape[0], 3), _WALL)
    rr = np.where(np.isnan(roots), _BIG, roots)
    knots = np.concatenate([np.full((o.shape[0], 1), -_BIG), rr], axis=1)
    knots = np.sort(knots, axis=1)
    col = 0
    for i in range(4):
        a, b = knots[:, i], knots[:, i + 1]
        mid = np.where((a > -_BIG) & (b < _BIG), 0.5 * (a + b), np.where(b < _BIG, b - 1.0, a + 1.0))
        f = (((mid + coef[:, 1]) * mid + coef[:, 2]) * mid + coef[:, 3]) * mid + coef[:, 4]
        inside = (f < 0) & (b > a)
        lo = np.maximum(a, w_lo)
        hi = np.minimum(b, w_hi)
        code = np.where(b < w_hi, _WALL, w_code)
        ok = inside & (hi > lo)
        if col < 3:
            starts[:, col] = np.where(ok, lo, starts[:, col])
            ends[:, col] = np.where(ok, hi, ends[:, col])
            codes[:, col] = np.where(ok, code, codes[:, col])
        if i % 2 == 1:
            col += 1
    return starts, ends, codes


def _normals(prim, code, x):
    if isinstance(prim, Tube):
        ax = prim.axis
        rel = x - prim.start_m
        radial = rel - (rel @ ax)[:, None] * ax
        radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-12)
        k = (prim.radius_end_m - prim.radius_start_m) / prim.length_m
        n = (radial - k * ax) / math.sqrt(1 + k * k)
        n[code == _START] = -ax
        n[code == _END] = ax
        return n
    w = x - prim.centre_m
    ip = w - (w @ prim.e3)[:, None] * prim.e3
    ip /= np.maximum(np.linalg.norm(ip, axis=1, keepdims=True), 1e-12)
    n = w - prim.bend_radius_m * ip
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    n[code == _START] = -prim.e2
    n[code == _END] = -prim.end_normal
    return n


def reference_rays(geometry, origins, directions, reach_m, incidence_limit_rad):
    """Distance to each ray's echo: ``inf`` for none within reach, 0 for an origin outside."""
    o = np.asarray(origins, dtype=float)
    d = np.asarray(directions, dtype=float)
    m = o.shape[0]
    # primitives out of reach of every origin cannot hold any ray before it ends
    centre = o.mean(axis=0)
    spread = float(np.max(np.linalg.norm(o - centre, axis=1)))
    near = [p for p, prim in enumerate(geometry.primitives)
            if np.linalg.norm(prim.bound[0] - centre) <= prim.bound[1] + spread + reach_m]
    S, E, C, P = [], [], [], []
    for p in near:
        prim = geometry.primitives[p]
        s, e, c = _tube(prim, o, d) if isinstance(prim, Tube) else _torus(prim, o, d, reach_m)
        S.append(s)
        E.append(e)
        C.append(c)
        P.append(np.full(s.shape, p))
    if not S:
        return np.zeros(m)
    S, E, C, P = (np.concatenate(a, axis=1) for a in (S, E, C, P))
    valid = E > S
    inside = np.any(valid & (S <= 1e-7) & (E > 1e-7), axis=1)
    cur = np.zeros(m)
    arg = np.zeros(m, dtype=np.intp)
    for _ in range(S.shape[1] + 1):
        cand = valid & (S <= cur[:, None] + 1e-6) & (E > cur[:, None])
        ecand = np.where(cand, E, -np.inf)
        best = np.argmax(ecand, axis=1)
        bval = ecand[np.arange(m), best]
        upd = bval > cur  # however little: a ray across a joint's rim leaves by the wall
        if not upd.any():
            break
        cur = np.where(upd, bval, cur)
        arg = np.where(upd, best, arg)
    rows = np.arange(m)
    code, prim_id = C[rows, arg], P[rows, arg]
    x = o + cur[:, None] * d
    echo = np.zeros(m, dtype=bool)
    for p in np.unique(prim_id):
        sel = np.flatnonzero(prim_id == p)
        prim = geometry.primitives[int(p)]
        cs = code[sel]
        cosi = np.abs(np.sum(_normals(prim, cs, x[sel]) * d[sel], axis=1))
        face = np.where(cs == _START, prim.start_face, np.where(cs == _END, prim.end_face, 1))
        echo[sel] = (cosi >= math.cos(incidence_limit_rad)) & (face != FACE_OPEN) & (cs != _CLIP)
    out = np.where(echo & (cur <= reach_m), cur, np.inf)
    out[~inside] = 0.0
    return out


def reference_range(route, geometry, beam, s_m, *, n_azimuth=360, n_rings=150, chunk_rays=60000):
    """The beam's noiseless reading at robot arc lengths ``s_m`` with a dense cone (geometric m)."""
    dirs_local = dense_cone(beam, n_azimuth, n_rings)
    pos, t, lft, u = route_frames(route, np.atleast_1d(np.asarray(s_m, dtype=float)))
    mx, my, mz = beam.mount_m
    origins = pos + mx * t + my * lft + mz * u
    out = np.empty(origins.shape[0])
    for i in range(origins.shape[0]):
        dirs = dirs_local[:, 0:1] * t[i] + dirs_local[:, 1:2] * lft[i] + dirs_local[:, 2:3] * u[i]
        best = np.inf
        for a in range(0, dirs.shape[0], chunk_rays):
            dd = dirs[a:a + chunk_rays]
            r = reference_rays(geometry, np.broadcast_to(origins[i], dd.shape), dd,
                               beam.max_range_m, beam.incidence_limit_rad)
            best = min(best, float(r.min()))
        out[i] = beam.max_range_m if not np.isfinite(best) else min(max(best, beam.min_range_m),
                                                                    beam.max_range_m)
    return out
