"""The range table's blocks, its grid, and which blocks read alike (:mod:`.range_table` tells how).

A block is a span of the route whose geometry is not plain straight pipe (a fitting or fittings
back to back, a kink or diameter change between plain straights, the route's start and end). Here:
the route's blocks in order, their reach windows (where the beams can see each) and the table's
arc-length grid (fine within the windows, coarse elsewhere); which blocks read alike (the same
geometry in the frame of the straight before them, turned about its axis for beams that are cones
about the robot's axis), one representative of each kind, and the readings cast on it carried to
the kind's other members.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipebot.core.geometry.route import ConfigType, Route

# --------------------------------------------------------------------------------------------
# Blocks and the grid


@dataclass(frozen=True)
class _Block:
    """A span of arc length whose geometry is not plain straight pipe (see the module docstring)."""

    start_m: float
    end_m: float
    segments: tuple[int, ...]  # the block's segments (none for a joint, the start or the end)
    before: int  # the plain segment before it (-1 at the route's start)
    after: int  # the plain segment after it (-1 at the route's end)


def _blocks(route: Route) -> list[_Block]:
    """The route's blocks in order (spans that touch are one block)."""
    segs = route.segments
    L = route.length_m
    spans: list[list] = [[0.0, 0.0, []]]
    for j, g in enumerate(segs):
        if g.within_piece:
            # a pipe joint inside a straight piece (truth world): plain pipe to the ranger, whose
            # beam meets the joint's kinked wall (a fraction of a degree) far outside its
            # incidence limit; the fitting seen through it is taken as the map's (range_table)
            continue
        if g.config_index >= 0:
            if spans[-1][2] and spans[-1][2][-1] == j - 1:
                spans[-1][1] = g.s_end_m
                spans[-1][2].append(j)
            else:
                spans.append([g.s_start_m, g.s_end_m, [j]])
        elif j > 0 and segs[j - 1].config_index < 0:
            prev = segs[j - 1]
            kink = float(np.dot(prev.tangent, g.tangent)) < 1.0 - 1e-9
            if kink or abs(prev.diameter_end_m - g.diameter_start_m) > 1e-9:
                spans.append([g.s_start_m, g.s_start_m, []])
    spans.append([L, L, []])
    merged: list[list] = []
    for a, b, js in sorted(spans, key=lambda x: (x[0], x[1])):
        if merged and a <= merged[-1][1] + 1e-9:
            merged[-1][1] = max(merged[-1][1], b)
            merged[-1][2] = sorted(set(merged[-1][2]) | set(js))
        else:
            merged.append([a, b, list(js)])
    starts = np.array([g.s_start_m for g in segs])
    out = []
    for a, b, js in merged:
        if js:
            before, after = js[0] - 1, js[-1] + 1
        else:
            after = int(np.searchsorted(starts, a - 1e-9, side="left"))
            before = after - 1
        out.append(_Block(a, b, tuple(js), before, after if after < len(segs) else -1))
    return out


def _windows(blocks, ahead_m: float, behind_m: float) -> np.ndarray:
    """(n, 2) reach windows of the blocks: where the beams can see each."""
    return np.array([[b.start_m - ahead_m, b.end_m + behind_m] for b in blocks])


def _grid(route, blocks, ahead_m, behind_m, fine_step_m, coarse_step_m) -> np.ndarray:
    L = route.length_m
    win = _windows(blocks, ahead_m, behind_m)
    outside = [np.arange(0.0, L, coarse_step_m), [L], [g.s_start_m for g in route.segments]]
    pts = [_outside(np.concatenate([np.asarray(p, dtype=float) for p in outside]), win)]
    for a, b in win:
        n = max(2, int(math.ceil((b - a) / fine_step_m)) + 1)
        pts.append(np.linspace(a, b, n))
    pts.append([0.0, L])
    g = np.concatenate([np.asarray(p, dtype=float) for p in pts])
    g = np.unique(g[(g >= 0.0) & (g <= L)])
    keep = np.concatenate([[True], np.diff(g) > 1e-9])
    return g[keep]


def _outside(s: np.ndarray, win: np.ndarray) -> np.ndarray:
    inside = np.zeros(s.size, dtype=bool)
    for a, b in win:
        inside |= (s >= a) & (s <= b)
    return s[~inside]


def _reach_count(win: np.ndarray, s: np.ndarray):
    """For each point: the number of block windows holding it, and the first such block."""
    first = np.searchsorted(win[:, 1], s, side="left")  # windows are ordered by start and end
    last = np.searchsorted(win[:, 0], s, side="right") - 1
    return np.maximum(last - first + 1, 0), np.minimum(first, len(win) - 1)


# --------------------------------------------------------------------------------------------
# Which blocks read alike


def _round(v, nd=6) -> tuple:
    return tuple(float(x) for x in np.round(np.asarray(v, dtype=float), nd) + 0.0)


def _signature(route: Route, blk: _Block, roll_free: bool) -> tuple:
    """What the beams can see of a block, in the frame of the straight before it (hashable).

    ``roll_free``: every beam is a cone about the robot's axis, so the block is turned about the
    straight's axis to put its first sideways direction to the left (mirror images are not
    merged: a rotation only).
    """
    segs = route.segments
    ref = segs[blk.before] if blk.before >= 0 else segs[blk.segments[0] if blk.segments else 0]
    t0, l0, u0 = ref.tangent, ref.left, ref.up
    if blk.before < 0:
        p0 = route.position(blk.start_m)
    else:
        p0 = ref.start_m + ref.length_m * ref.tangent
    basis = np.array([t0, l0, u0])
    ct = {e.index: e for e in route.ct}
    items = []
    vectors = []  # sideways directions, in order, for the roll

    def local(v):
        return basis @ np.asarray(v, dtype=float)

    for j in blk.segments:
        g = segs[j]
        entry = ct.get(g.config_index)
        rec = [g.kind, round(g.length_m, 6), round(g.curvature_per_m, 6),
               round(g.diameter_start_m, 6), round(g.diameter_end_m, 6),
               local(g.start_m - p0), local(g.tangent), local(g.normal)]
        if g.kind != "straight":
            vectors.append(local(g.normal))
        if entry is not None and entry.type in (ConfigType.TEE, ConfigType.CROSS):
            sides = (entry.branch_side or entry.direction or "left").split("+")
            side_vec = {"left": g.left, "right": -g.left, "up": g.up, "down": -g.up}
            stubs = [local(side_vec[sd]) for sd in sides if sd != entry.direction or g.kind == "straight"]
            vectors.extend(stubs)
            rec += [entry.type.value, round(entry.diameter_m, 9), round(entry.diameter_after_m, 9),
                    ("stubs", stubs)]
        items.append(rec)
    nxt = segs[blk.after] if blk.after >= 0 else None
    if nxt is not None:
        t_next = local(nxt.tangent)
        if abs(float(t_next[0])) < 1.0 - 1e-12:
            vectors.append(t_next)
        ctx = ["next", round(nxt.diameter_start_m, 9), local(nxt.start_m - p0), t_next]
    else:
        end = route.ct[-1] if route.ct and route.ct[-1].type is ConfigType.END else None
        ctx = ["end", end.end_kind if end is not None else "open"]
    head = ["start" if blk.before < 0 else "after", round(ref.diameter_end_m, 9)]
    rot = np.eye(3)
    if roll_free:
        for v in vectors:
            side = math.hypot(float(v[1]), float(v[2]))
            if side > 1e-9:
                th = math.atan2(float(v[2]), float(v[1]))
                c, sn = math.cos(th), math.sin(th)
                rot = np.array([[1.0, 0.0, 0.0], [0.0, c, sn], [0.0, -sn, c]])
                break

    def canon(x):
        if isinstance(x, np.ndarray):
            return _round(rot @ x)
        if isinstance(x, tuple) and x and x[0] == "stubs":  # a set of directions
            return ("stubs", tuple(sorted(canon(v) for v in x[1])))
        if isinstance(x, list):
            return tuple(canon(y) for y in x)
        return x

    return canon(head), tuple(canon(r) for r in items), canon(ctx)


def _kinds(route, blocks, grid, count, first, ahead_m, behind_m, roll_free):
    """The blocks grouped by what the beams see of them (:func:`_signature`); for each group:
    (representative block, the arc lengths to cast there, [(member, its grid indexes)]).

    The representative is the member with the most clearance from its neighbours; the offsets
    cast there are every member's, less those where another block would be in reach of it."""
    groups: dict[tuple, list[int]] = {}
    for k, blk in enumerate(blocks):
        groups.setdefault(_signature(route, blk, roll_free), []).append(k)
    n = len(blocks)
    lo_clear = np.array([-np.inf] + [blocks[k - 1].end_m + behind_m for k in range(1, n)])
    hi_clear = np.array([blocks[k + 1].start_m - ahead_m for k in range(n - 1)] + [np.inf])
    starts = np.array([b.start_m for b in blocks])
    out = []
    for members in groups.values():
        need = [(k, np.flatnonzero((count == 1) & (first == k))) for k in members]
        need = [(k, idx) for k, idx in need if idx.size]
        if not need:
            continue
        clear = [min(starts[k] - lo_clear[k], hi_clear[k] - starts[k]) for k in members]
        rep = members[int(np.argmax(clear))]
        offs = _unique_close(np.concatenate([grid[idx] - starts[k] for k, idx in need]))
        s_rep = starts[rep] + offs
        ok = ((s_rep > lo_clear[rep]) & (s_rep < hi_clear[rep]) & (s_rep >= 0.0)
              & (s_rep <= route.length_m))
        out.append((rep, s_rep[ok], need))
    return out


def _carry(blocks, win, grid, rep, need, done, length_m):
    """The representative's readings carried to each member: yields ((grid indexes given,
    their readings, grid indexes not cast at the representative), the representative's located
    jump points shifted to the member where only it is in reach, their readings)."""
    s_done, v_done = done
    rel = s_done - blocks[rep].start_m
    offs = np.unique(np.concatenate([grid[idx] - blocks[k].start_m for k, idx in need]))
    for k, idx in need:
        want = grid[idx] - blocks[k].start_m
        good = np.zeros(want.size, dtype=bool)
        at = np.zeros(want.size, dtype=np.intp)
        if rel.size:
            at = _nearest(rel, want)
            good = np.abs(rel[at] - want) < 1e-7
        near = _nearest(offs, rel) if offs.size else np.zeros(rel.size, dtype=np.intp)
        new = np.abs(offs[near] - rel) > 1e-7 if offs.size else np.ones(rel.size, dtype=bool)
        s_new = blocks[k].start_m + rel[new]
        c_new, f_new = _reach_count(win, s_new)
        keep = (c_new == 1) & (f_new == k) & (s_new >= 0.0) & (s_new <= length_m)
        yield ((idx[good], v_done[:, at[good]], idx[~good]), s_new[keep],
               v_done[:, new][:, keep])


def _unique_close(x: np.ndarray, tol: float = 1e-7) -> np.ndarray:
    """Sorted values of ``x``, those closer than ``tol`` to the previous kept one dropped."""
    x = np.sort(x)
    if x.size == 0:
        return x
    keep = [0]
    for i in range(1, x.size):
        if x[i] - x[keep[-1]] > tol:
            keep.append(i)
    return x[keep]


def _nearest(sorted_values: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index of the nearest of ``sorted_values`` (non-empty) to each of ``x``."""
    i = np.clip(np.searchsorted(sorted_values, x), 1, max(sorted_values.size - 1, 1))
    i = np.minimum(i, sorted_values.size - 1)
    left = np.maximum(i - 1, 0)
    return np.where(np.abs(sorted_values[left] - x) <= np.abs(sorted_values[i] - x), left, i)
