"""The truth world's range table, derived from the map's instead of cast again.

The truth route has the map's segments with the plain straights' lengths changed (fittings are
standard parts: :mod:`pipebot.core.world`). What a ranger reads at arc length ``s`` depends only on
the geometry within ``[s - behind, s + ahead]`` of it (:func:`~pipebot.core.ultrasonic.beam_reach`).
Call a maximal run of consecutive non-plain segments (a fitting, or fittings back to back; the
route's start and end count as blocks of length 0) a *rigid block*: it is the same in both routes.
So at a truth point whose reach window meets

- one rigid block: the geometry in reach is the map's around the same block, shifted by the block's
  offset between the routes; the reading is the map table's at the shifted point (exact);
- no block: plain pipe of the same diameter; the reading is the map's at the proportionally mapped
  point (exact);
- two or more blocks (fittings closer than the reach, with a perturbed straight between them): the
  geometry differs from the map's, and the truth route is cast directly there.

This turns a per-seed cost of tens of seconds (casting every grid point of a long route) into
milliseconds plus the casting of the few crowded windows.
"""

from __future__ import annotations

import numpy as np

from pipebot.core.ultrasonic import RangeTable


def rigid_blocks(route) -> np.ndarray:
    """(n, 2) arc-length spans ``[start, end]`` of the rigid blocks of ``route``, in order."""
    spans = [[0.0, 0.0]]
    prev = None
    for g in route.segments:
        if g.config_index < 0:
            # a joint between two plain straights (a kink in graph form) is a block of length 0
            # (plain segments are straights: their tangent is constant)
            if prev is not None and prev.config_index < 0 and float(np.dot(prev.tangent, g.tangent)) < 1 - 1e-9:
                spans.append([g.s_start_m, g.s_start_m])
        elif len(spans) > 1 and abs(spans[-1][1] - g.s_start_m) < 1e-9:
            spans[-1][1] = g.s_end_m
        else:
            spans.append([g.s_start_m, g.s_end_m])
        prev = g
    L = route.length_m
    spans.append([L, L])
    return np.array(spans)


def _blocks_in_reach(blocks: np.ndarray, s: np.ndarray, ahead_m: float, behind_m: float):
    """For each point: the number of blocks meeting its reach window, and the first such block."""
    lo, hi = s - behind_m, s + ahead_m
    # a block [a, b] meets [lo, hi] iff a <= hi and b >= lo
    first = np.searchsorted(blocks[:, 1], lo, side="left")  # first block with b >= lo
    last = np.searchsorted(blocks[:, 0], hi, side="right") - 1  # last block with a <= hi
    count = np.maximum(last - first + 1, 0)
    return count, np.minimum(first, len(blocks) - 1)


def truth_range_table(map_table: RangeTable, map_route, truth_route, ahead_m: float, behind_m: float,
                      cast) -> tuple[RangeTable, int]:
    """The truth route's range table from the map's (see the module docstring).

    Parameters
    ----------
    map_table : RangeTable
        Expected readings along the map.
    map_route, truth_route : Route
        The map and the truth (same segments, plain straights rescaled).
    ahead_m, behind_m : float
        How far ahead of / behind the robot's centre the beams reach (``beam_reach``).
    cast : callable
        ``cast(s_truth_array) -> (n_sensors, n)`` readings cast on the truth route, for the
        crowded windows.

    Returns
    -------
    (RangeTable, int)
        The truth table and the number of grid points that had to be cast.
    """
    mb, tb = rigid_blocks(map_route), rigid_blocks(truth_route)
    if mb.shape != tb.shape:
        raise ValueError("map and truth routes do not have the same fittings")
    offset = tb[:, 0] - mb[:, 0]  # truth = map + offset, per block
    # Truth grid: every map grid point carried over by its block's offset (or proportionally on
    # plain pipe), which keeps the map's fine spacing and its located jumps.
    g_m = map_table.s_m
    count_m, first_m = _blocks_in_reach(mb, g_m, ahead_m, behind_m)
    from_block = count_m >= 1
    g_t = np.where(from_block, g_m + offset[first_m], 0.0)
    plain = ~from_block
    if plain.any():
        g_t[plain] = _map_to_truth(map_route, truth_route, g_m[plain])
    grid = np.unique(np.clip(g_t, 0.0, truth_route.length_m))
    # Values at the truth grid.
    count_t, first_t = _blocks_in_reach(tb, grid, ahead_m, behind_m)
    s_map = np.empty_like(grid)
    one = count_t == 1
    s_map[one] = grid[one] - offset[first_t[one]]
    none = count_t == 0
    if none.any():
        s_map[none] = _truth_to_map(map_route, truth_route, grid[none])
    values = np.empty((map_table.n_sensors, grid.size))
    ok = one | none
    for k in range(map_table.n_sensors):
        values[k, ok] = map_table.expected(s_map[ok], k)
    crowded = ~ok
    n_cast = int(crowded.sum())
    if n_cast:
        values[:, crowded] = np.asarray(cast(grid[crowded])).reshape(map_table.n_sensors, -1)
    return RangeTable(grid, values, map_table.max_range_m.copy(), map_table.names), n_cast


def _breaks(route) -> np.ndarray:
    return np.array([g.s_start_m for g in route.segments] + [route.length_m])


def _map_to_truth(map_route, truth_route, s):
    return np.interp(s, _breaks(map_route), _breaks(truth_route))


def _truth_to_map(map_route, truth_route, s):
    return np.interp(s, _breaks(truth_route), _breaks(map_route))
