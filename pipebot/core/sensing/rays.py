"""Compiled casting of one ray against the wall primitives (the kernels under :mod:`.casting` and
:mod:`.walls`).

The primitives of a :class:`~pipebot.core.sensing.walls.PipeGeometry` are packed into flat arrays
(:func:`pack`), one row per primitive, and every ray is cast by one compiled function,
:func:`cast_ray`: the intervals of the ray inside each primitive it can meet (a tube by its
quadratic; an elbow by its quartic, split at the real roots of its derivative into monotonic
pieces so that every sign change is found), the walk through the union of those intervals from
the origin to where the ray leaves the pipe, and the specular echo rule at that point.
:func:`cast_rays_kernel` casts given rays; a beam's cone is searched in :mod:`.casting`.

This is the only implementation of casting in pipebot; the reference for the tests (numpy, all
the quartic's real roots, a dense uniform cone) is ``tests/core/sensing/reference_cast.py``.
"""

from __future__ import annotations

import math

import numpy as np

from pipebot.core._jit import njit

# Primitive kinds and the columns of a packed row.
KIND_TUBE, KIND_TORUS = 0, 1
# Tube: start (3), axis (3), length, radius at start, radius at end.
_T_START, _T_AXIS, _T_LEN, _T_R0, _T_R1 = 0, 3, 6, 7, 8
# Torus: centre (3), e1 (3), e2 (3), e3 (3), bend radius, tube radius, angle, end-plane normal (3).
_O_CEN, _O_E1, _O_E2, _O_E3, _O_BR, _O_R, _O_ANG, _O_EN = 0, 3, 6, 9, 12, 13, 14, 15
# Every row: the bounding sphere's centre (3) and radius.
_B_CEN, _B_RAD = 18, 21
N_COLS = 22

# Where a ray leaves a primitive (the code of an interval's end).
CODE_WALL, CODE_START, CODE_END, CODE_CLIP = 0, 1, 2, 3
FACE_OPEN, FACE_CAP = 0, 1  # as in walls.py
_EPS = 1e-7
_BIG = 1e9
# Integers the kernels pass on, typed int64 (numba compiles a callee once more for each literal)
_ZERO = np.int64(0)


def pack(geometry):
    """Flat arrays of the primitives: ``rows`` (n, N_COLS) float and ``kinds`` (n, 3) int (kind,
    start face, end face)."""
    from pipebot.core.sensing.walls import Torus, Tube

    prims = geometry.primitives
    n = len(prims)
    rows = np.zeros((n, N_COLS))
    kinds = np.zeros((n, 3), dtype=np.int64)
    for i, p in enumerate(prims):
        if isinstance(p, Tube):
            rows[i, _T_START:_T_START + 3] = p.start_m
            rows[i, _T_AXIS:_T_AXIS + 3] = p.axis
            rows[i, _T_LEN] = p.length_m
            rows[i, _T_R0] = p.radius_start_m
            rows[i, _T_R1] = p.radius_end_m
            kinds[i] = (KIND_TUBE, p.start_face, p.end_face)
        elif isinstance(p, Torus):
            rows[i, _O_CEN:_O_CEN + 3] = p.centre_m
            rows[i, _O_E1:_O_E1 + 3] = p.e1
            rows[i, _O_E2:_O_E2 + 3] = p.e2
            rows[i, _O_E3:_O_E3 + 3] = p.e3
            rows[i, _O_BR] = p.bend_radius_m
            rows[i, _O_R] = p.radius_m
            rows[i, _O_ANG] = p.angle_rad
            rows[i, _O_EN:_O_EN + 3] = p.end_normal
            kinds[i] = (KIND_TORUS, p.start_face, p.end_face)
        else:  # pragma: no cover - PipeGeometry holds only these two
            raise TypeError(f"unknown primitive {type(p).__name__}")
        c, r = p.bound
        rows[i, _B_CEN:_B_CEN + 3] = c
        rows[i, _B_RAD] = r
    return rows, kinds


# --------------------------------------------------------------------------------------------
# One primitive


@njit(refcount=False)
def _fmin(a, b):
    if a != a:
        return b
    if b != b:
        return a
    return a if a < b else b


@njit(refcount=False)
def _fmax(a, b):
    if a != a:
        return b
    if b != b:
        return a
    return a if a > b else b


@njit(refcount=False)
def _segment_meets_sphere(cx, cy, cz, rad, ox, oy, oz, dx, dy, dz, t_max):
    """Does the ray's segment [0, t_max] come within ``rad`` of the centre?"""
    wx, wy, wz = cx - ox, cy - oy, cz - oz
    tc = wx * dx + wy * dy + wz * dz
    if tc < 0.0:
        tc = 0.0
    elif tc > t_max:
        tc = t_max
    ex, ey, ez = wx - tc * dx, wy - tc * dy, wz - tc * dz
    return ex * ex + ey * ey + ez * ez <= rad * rad


@njit(refcount=False)
def _tube_intervals(rows, prim, ox, oy, oz, dx, dy, dz, t_max, fs, iw, m, k):
    """Append the ray's intervals inside a tube from slot ``k`` (see :func:`cast_ray`); the new
    count. Where the ray is within the tube's end planes only before its origin or beyond
    ``t_max``, none of them can matter and none is appended."""
    ax, ay, az = rows[prim, _T_AXIS], rows[prim, _T_AXIS + 1], rows[prim, _T_AXIS + 2]
    length = rows[prim, _T_LEN]
    rx = ox - rows[prim, _T_START]
    ry = oy - rows[prim, _T_START + 1]
    rz = oz - rows[prim, _T_START + 2]
    ou = rx * ax + ry * ay + rz * az
    du = dx * ax + dy * ay + dz * az
    # slab 0 <= u <= length
    if du > 1e-15:
        sa, sb, scode = (0.0 - ou) / du, (length - ou) / du, CODE_END
    elif du < -1e-15:
        sa, sb, scode = (length - ou) / du, (0.0 - ou) / du, CODE_START
    else:
        scode = CODE_CLIP
        if ou >= 0.0 and ou <= length:
            sa, sb = -_BIG, _BIG
        else:
            sa, sb = _BIG, -_BIG
    if sb <= 1e-9 or sa > t_max:
        return k
    r0, r1 = rows[prim, _T_R0], rows[prim, _T_R1]
    opx, opy, opz = rx - ou * ax, ry - ou * ay, rz - ou * az
    dpx, dpy, dpz = dx - du * ax, dy - du * ay, dz - du * az
    kk = (r1 - r0) / length
    ra = r0 + kk * ou
    qa = dpx * dpx + dpy * dpy + dpz * dpz - kk * kk * du * du
    qb = 2.0 * (opx * dpx + opy * dpy + opz * dpz - kk * du * ra)
    qc = opx * opx + opy * opy + opz * opz - ra * ra
    disc = qb * qb - 4.0 * qa * qc
    sq = math.sqrt(disc) if disc > 0.0 else 0.0
    q = -0.5 * (qb + math.copysign(sq, qb))
    t1 = q / qa if qa != 0.0 else (math.inf if q > 0 else (-math.inf if q < 0 else math.nan))
    t2 = qc / q if q != 0.0 else (math.inf if qc > 0 else (-math.inf if qc < 0 else math.nan))
    lo_r = _fmin(t1, t2)
    hi_r = _fmax(t1, t2)
    tiny = abs(qa) < 1e-14
    if kk == 0.0:
        if tiny:
            lo_w, hi_w = (-_BIG, _BIG) if qc < 0.0 else (_BIG, -_BIG)
        elif disc > 0.0:
            lo_w, hi_w = lo_r, hi_r
        else:
            lo_w, hi_w = _BIG, -_BIG
        return _clip_append(fs, iw, m, k, prim, lo_w, hi_w, sa, sb, scode)
    # Cone frustum: qa may be negative (inside outside the roots): up to two intervals.
    neg_a = qa < -1e-14
    pos_a = qa > 1e-14
    if pos_a:
        first_lo = lo_r if disc > 0.0 else _BIG
        first_hi = hi_r if disc > 0.0 else -_BIG
    else:
        first_lo = -_BIG
        if neg_a and disc > 0.0:
            first_hi = lo_r
        else:
            first_hi = _BIG if qc < 0.0 else -_BIG
    if neg_a and disc > 0.0:
        second_lo, second_hi = hi_r, _BIG
    else:
        second_lo, second_hi = _BIG, -_BIG
    k = _clip_append(fs, iw, m, k, prim, first_lo, first_hi, sa, sb, scode)
    return _clip_append(fs, iw, m, k, prim, second_lo, second_hi, sa, sb, scode)


@njit(inline=True, refcount=False)
def _clip_append(fs, iw, m, k, prim, lo_w, hi_w, sa, sb, scode):
    """Clip the wall interval ``(lo_w, hi_w)`` of a ray to the slab ``(sa, sb)`` and append it as
    candidate ``k`` (its entry in ``fs[k]``, exit in ``fs[m + k]``, its primitive and how it ends:
    at the wall, or at the slab's face ``scode``) when it is not empty. Returns the new count."""
    a = max(lo_w, sa)
    b = min(hi_w, sb)
    if b > a:
        fs[k], fs[m + k], iw[m + k] = a, b, prim
        iw[k] = CODE_WALL if hi_w < sb else scode
        k += 1
    return k


@njit(refcount=False)
def _quartic(c1, c2, c3, c4, t):
    """Monic quartic t^4 + c1 t^3 + c2 t^2 + c3 t + c4."""
    return (((t + c1) * t + c2) * t + c3) * t + c4


@njit(refcount=False)
def _root_in(c1, c2, c3, c4, a, fa, b, fb):
    """The root of the quartic in [a, b] where it is monotonic and changes sign (Illinois)."""
    side = 0
    for _ in range(60):
        if b - a <= 1e-12:
            break
        m = (a * fb - b * fa) / (fb - fa)
        if not (m > a and m < b):
            m = 0.5 * (a + b)
        fm = _quartic(c1, c2, c3, c4, m)
        if fm == 0.0:
            return m
        if (fm < 0.0) == (fa < 0.0):
            a, fa = m, fm
            if side == -1:
                fb *= 0.5
            side = -1
        else:
            b, fb = m, fm
            if side == 1:
                fa *= 0.5
            side = 1
    return 0.5 * (a + b)


@njit(refcount=False)
def _cubic_roots(p2, p1, p0, out):
    """Real roots of t^3 + p2 t^2 + p1 t + p0 into ``out``, ascending; their number."""
    q = (3.0 * p1 - p2 * p2) / 9.0
    r = (9.0 * p2 * p1 - 27.0 * p0 - 2.0 * p2 * p2 * p2) / 54.0
    disc = q * q * q + r * r
    shift = -p2 / 3.0
    if disc > 0.0:
        sq = math.sqrt(disc)
        s = math.copysign(abs(r + sq) ** (1.0 / 3.0), r + sq)
        t = math.copysign(abs(r - sq) ** (1.0 / 3.0), r - sq)
        out[0] = shift + s + t
        return 1
    if q == 0.0:
        out[0] = shift
        return 1
    mq = math.sqrt(-q)
    c = max(-1.0, min(1.0, r / (mq * mq * mq)))
    th = math.acos(c)
    a = 2.0 * mq * math.cos(th / 3.0) + shift
    b = 2.0 * mq * math.cos((th + 2.0 * math.pi) / 3.0) + shift
    d = 2.0 * mq * math.cos((th + 4.0 * math.pi) / 3.0) + shift
    if a > b:
        a, b = b, a
    if b > d:
        b, d = d, b
    if a > b:
        a, b = b, a
    out[0], out[1], out[2] = a, b, d
    return 3


@njit(refcount=False)
def _halfline(a, b):
    """Interval of t with a + b t >= 0."""
    if b > 1e-15:
        return -a / b, _BIG
    if b < -1e-15:
        return -_BIG, -a / b
    if a >= 0.0:
        return -_BIG, _BIG
    return _BIG, -_BIG


@njit(refcount=False)
def _torus_intervals(rows, prim, ox, oy, oz, dx, dy, dz, reach, t_in, t_out, fs, iw, m, k):
    """Append the ray's first interval inside an elbow (torus section) within [0, reach].

    ``t_in, t_out``: where the ray meets the torus's bounding sphere (the torus lies inside it).
    The quartic F (negative inside) is split at the roots of its derivative into monotonic
    pieces, so every sign change is found and refined (no sampling that could miss a thin one).
    """
    row = rows[prim]
    work = fs[2 * m:]
    wx, wy, wz = ox - row[_O_CEN], oy - row[_O_CEN + 1], oz - row[_O_CEN + 2]
    e2x, e2y, e2z = row[_O_E2], row[_O_E2 + 1], row[_O_E2 + 2]
    nx, ny, nz = row[_O_EN], row[_O_EN + 1], row[_O_EN + 2]
    lo1, hi1 = _halfline(wx * e2x + wy * e2y + wz * e2z, dx * e2x + dy * e2y + dz * e2z)
    lo2, hi2 = _halfline(wx * nx + wy * ny + wz * nz, dx * nx + dy * ny + dz * nz)
    lo = max(lo1, lo2)
    hi = min(hi1, hi2)
    hi_code = CODE_START if hi1 < hi2 else CODE_END
    lo = max(lo, -1e-6)
    if hi > reach:
        hi = reach
        hi_code = CODE_CLIP
    if not hi > lo:
        return k
    s_lo = max(lo, t_in)
    s_hi = min(hi, t_out)
    if not s_hi > s_lo:
        return k
    if s_hi < hi:
        hi_code = CODE_WALL  # the bounding sphere lies outside the torus
    R, r = row[_O_BR], row[_O_R]
    e3x, e3y, e3z = row[_O_E3], row[_O_E3 + 1], row[_O_E3 + 2]
    # F(t) = (|w|^2 + R^2 - r^2)^2 - 4 R^2 (|w|^2 - (w.e3)^2), |d| = 1; F < 0 inside.
    ww = wx * wx + wy * wy + wz * wz
    a1 = 2.0 * (wx * dx + wy * dy + wz * dz)
    a0 = ww + R * R - r * r
    wz3 = wx * e3x + wy * e3y + wz * e3z
    dz3 = dx * e3x + dy * e3y + dz * e3z
    b2 = 1.0 - dz3 * dz3
    b1 = a1 - 2.0 * wz3 * dz3
    b0 = ww - wz3 * wz3
    four_r2 = 4.0 * R * R
    c1 = 2.0 * a1
    c2 = a1 * a1 + 2.0 * a0 - four_r2 * b2
    c3 = 2.0 * a1 * a0 - four_r2 * b1
    c4 = a0 * a0 - four_r2 * b0
    # knots: s_lo, the critical points inside, s_hi
    nr = _cubic_roots(0.75 * c1, 0.5 * c2, 0.25 * c3, work)
    n = 0
    work[3] = s_lo
    n = 1
    for i in range(nr):
        if work[i] > s_lo and work[i] < s_hi:
            work[3 + n] = work[i]
            n += 1
    work[3 + n] = s_hi
    n += 1
    t_a = work[3]
    f_a = _quartic(c1, c2, c3, c4, t_a)
    inside = f_a < 0.0
    start = t_a
    for i in range(1, n):
        t_b = work[3 + i]
        f_b = _quartic(c1, c2, c3, c4, t_b)
        if not inside:
            if f_b < 0.0:
                start = _root_in(c1, c2, c3, c4, t_a, f_a, t_b, f_b)
                inside = True
        elif not f_b < 0.0:
            fs[k], fs[m + k] = start, _root_in(c1, c2, c3, c4, t_a, f_a, t_b, f_b)
            iw[k], iw[m + k] = CODE_WALL, prim
            return k + 1
        t_a, f_a = t_b, f_b
    if inside:
        fs[k], fs[m + k], iw[k], iw[m + k] = start, s_hi, hi_code, prim
        k += 1
    return k


# --------------------------------------------------------------------------------------------
# One ray


@njit(refcount=False)
def _walk(fs, m, n):
    """Where the ray leaves the union of its intervals, walking from 0; and that interval.

    Any interval that holds the ray beyond the current exit, however little, extends the walk:
    a ray that crosses a joint of two coaxial tubes at the rim leaves the first through its end
    plane (a joint, which counts as wall) and the second through its wall a hair further on; it
    must leave through the wall, not echo from the seam (it did, at isolated poses: 2.51 m for
    2.65 m on the 1 km reference mission)."""
    cur = 0.0
    arg = 0
    for _ in range(n + 1):
        best = -math.inf
        bi = -1
        for i in range(n):
            e = fs[m + i]
            if fs[i] <= cur + 1e-6 and e > cur and e > best:
                best = e
                bi = i
        if bi < 0 or not best > cur:
            break
        cur = best
        arg = bi
    return cur, arg


@njit(refcount=False)
def cast_ray(rows, kinds, cand, n_cand, fs, iw, m, ox, oy, oz, dx, dy, dz, reach, cos_lim):
    """Cast one ray (unit direction). Returns (echo distance, exit distance, cosine of the
    incidence at the exit, whether the exit surface can echo, exit primitive, its exit code).

    The echo distance is ``inf`` for no echo within reach, ``0`` for an origin outside the pipe.
    ``cand[:n_cand]`` are the primitives to consider. Scratch (:func:`scratch`): ``fs`` holds the
    intervals' starts at ``[0, m)``, their ends at ``[m, 2m)``, the torus solver's work after;
    ``iw`` their end codes at ``[0, m)``, primitives at ``[m, 2m)``, flags at ``[2m, 3m)``. Tubes
    first, then the elbows the walk so far can reach, until no further primitive can extend it
    (a primitive that does not meet the ray's segment up to the exit cannot contain it there).
    """
    k = _ZERO  # typed int64: a literal 0 would compile the callees once more for it
    for c in range(n_cand):
        p = cand[c]
        iw[2 * m + c] = 0
        if kinds[p, 0] == KIND_TUBE:
            iw[2 * m + c] = 1
            if _segment_meets_sphere(rows[p, _B_CEN], rows[p, _B_CEN + 1], rows[p, _B_CEN + 2],
                                     rows[p, _B_RAD], ox, oy, oz, dx, dy, dz, reach):
                k = _tube_intervals(rows, p, ox, oy, oz, dx, dy, dz, reach, fs, iw, m, k)
    cur, arg = _walk(fs, m, k)
    while True:
        added = False
        t_max = min(cur + 1e-5, reach)
        for c in range(n_cand):
            if iw[2 * m + c]:
                continue
            p = cand[c]
            cx, cy, cz, rad = rows[p, _B_CEN], rows[p, _B_CEN + 1], rows[p, _B_CEN + 2], rows[p, _B_RAD]
            if not _segment_meets_sphere(cx, cy, cz, rad, ox, oy, oz, dx, dy, dz, t_max):
                continue
            iw[2 * m + c] = 1
            added = True
            # where the ray meets the bounding sphere
            wx, wy, wz = ox - cx, oy - cy, oz - cz
            bq = wx * dx + wy * dy + wz * dz
            cq = wx * wx + wy * wy + wz * wz - rad * rad
            h = bq * bq - cq
            sh = math.sqrt(h) if h > 0.0 else 0.0
            k = _torus_intervals(rows, p, ox, oy, oz, dx, dy, dz, reach, -bq - sh - 1e-9,
                                 -bq + sh + 1e-9, fs, iw, m, k)
        if not added:
            break
        cur, arg = _walk(fs, m, k)
    inside = False
    for i in range(k):
        if fs[i] <= _EPS and fs[m + i] > _EPS:
            inside = True
            break
    if not inside:
        return 0.0, 0.0, 1.0, True, -1, -1
    p = iw[m + arg]
    code = iw[arg]
    x, y, z = ox + cur * dx, oy + cur * dy, oz + cur * dz
    row = rows[p]
    if kinds[p, 0] == KIND_TUBE:
        ax, ay, az = row[_T_AXIS], row[_T_AXIS + 1], row[_T_AXIS + 2]
        if code == CODE_START:
            nx, ny, nz = -ax, -ay, -az
        elif code == CODE_END:
            nx, ny, nz = ax, ay, az
        else:
            rx, ry, rz = x - row[_T_START], y - row[_T_START + 1], z - row[_T_START + 2]
            ou = rx * ax + ry * ay + rz * az
            px, py, pz = rx - ou * ax, ry - ou * ay, rz - ou * az
            pn = max(math.sqrt(px * px + py * py + pz * pz), 1e-12)
            kk = (row[_T_R1] - row[_T_R0]) / row[_T_LEN]
            sc = 1.0 / math.sqrt(1.0 + kk * kk)
            nx, ny, nz = (px / pn - kk * ax) * sc, (py / pn - kk * ay) * sc, (pz / pn - kk * az) * sc
    else:
        if code == CODE_START:
            nx, ny, nz = -row[_O_E2], -row[_O_E2 + 1], -row[_O_E2 + 2]
        elif code == CODE_END:
            nx, ny, nz = -row[_O_EN], -row[_O_EN + 1], -row[_O_EN + 2]
        else:
            wx, wy, wz = x - row[_O_CEN], y - row[_O_CEN + 1], z - row[_O_CEN + 2]
            e3x, e3y, e3z = row[_O_E3], row[_O_E3 + 1], row[_O_E3 + 2]
            h = wx * e3x + wy * e3y + wz * e3z
            ix, iy, iz = wx - h * e3x, wy - h * e3y, wz - h * e3z
            inn = max(math.sqrt(ix * ix + iy * iy + iz * iz), 1e-12)
            R = row[_O_BR]
            nx, ny, nz = wx - R * ix / inn, wy - R * iy / inn, wz - R * iz / inn
            nn = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-12)
            nx, ny, nz = nx / nn, ny / nn, nz / nn
    cosi = abs(nx * dx + ny * dy + nz * dz)
    if code == CODE_START:
        face = kinds[p, 1]
    elif code == CODE_END:
        face = kinds[p, 2]
    else:
        face = FACE_CAP
    capable = face != FACE_OPEN and code != CODE_CLIP and cur <= reach
    if capable and cosi >= cos_lim:
        return cur, cur, cosi, True, p, code
    return math.inf, cur, cosi, capable, p, code


@njit(refcount=False)
def cast_rays_kernel(rows, kinds, cand, origins, dirs, reach, cos_lim, out, fs, iw):
    """:func:`cast_ray` for every ray (rows of ``origins``, ``dirs``), echo distances into ``out``."""
    m = (fs.size - 8) // 2
    for i in range(origins.shape[0]):
        out[i] = cast_ray(rows, kinds, cand, cand.size, fs, iw, m, origins[i, 0], origins[i, 1],
                          origins[i, 2], dirs[i, 0], dirs[i, 1], dirs[i, 2], reach, cos_lim)[0]


@njit(refcount=False)
def _candidates(rows, ox, oy, oz, axx, axy, axz, reach, cand):
    """Primitives whose bounding sphere is within reach of the origin and not behind the beam."""
    n = 0
    for p in range(rows.shape[0]):
        wx = rows[p, _B_CEN] - ox
        wy = rows[p, _B_CEN + 1] - oy
        wz = rows[p, _B_CEN + 2] - oz
        rad = rows[p, _B_RAD]
        if math.sqrt(wx * wx + wy * wy + wz * wz) > rad + reach:
            continue
        if wx * axx + wy * axy + wz * axz < -rad:
            continue
        cand[n] = p
        n += 1
    return n


@njit(refcount=False)
def _incidence_rate(rows, kinds, p, code, t):
    """How fast (rad per metre of travel along unit ``t``) a fixed ray's incidence on the exit
    surface of primitive ``p`` (exit ``code``) can change: a plane's normal is the same
    everywhere (0); a tube's wall turns by 1/r per metre across its axis; an elbow's by 1/r."""
    if code != CODE_WALL or p < 0:
        return 0.0
    if kinds[p, 0] == KIND_TUBE:
        ax, ay, az = rows[p, _T_AXIS], rows[p, _T_AXIS + 1], rows[p, _T_AXIS + 2]
        cx = t[1] * az - t[2] * ay
        cy = t[2] * ax - t[0] * az
        cz = t[0] * ay - t[1] * ax
        return math.sqrt(cx * cx + cy * cy + cz * cz) / min(rows[p, _T_R0], rows[p, _T_R1])
    return 1.0 / rows[p, _O_R]


def scratch(n_prim: int):
    """Scratch arrays of the kernels for a geometry of ``n_prim`` primitives: (cand, fs, iw); the
    last entry of ``iw`` counts the rays :func:`.casting.beam_min_kernel` casts."""
    m = 2 * n_prim + 2
    return (np.empty(n_prim + 1, dtype=np.int64), np.empty(2 * m + 8),
            np.zeros(3 * m + 1, dtype=np.int64))
