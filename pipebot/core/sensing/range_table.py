"""Expected-range tables: what each ranger reads along the route, precomputed on a grid of arc length.

The map's table (:func:`range_table`, :func:`mission_range_table`) is cast once per plan and cached
(it depends only on the route and the sensors). The filter reads it for every particle; the
simulator reads the truth world's table for the robot's readings.

How the map's table is cast. What a ranger reads at arc length ``s`` depends only on the geometry
within ``[s - behind, s + ahead]`` of it (:func:`beam_reach`). The route is cut into *blocks*: the
fittings (runs of consecutive non-plain segments), the kinks and diameter changes between plain
straights, and the route's start and end. A grid point whose reach meets

- no block sees plain pipe: its reading is that of a plain straight of its diameter, cast once per
  diameter;
- one block sees that block between plain straights: blocks alike (the same segments and fittings
  in the frame of the straight before them, turned about its axis when every beam is a cone about
  the robot's axis) read alike at the same offset from their start, so each kind of block is cast
  once, on the member with the most clearance, at the offsets every member needs;
- two or more blocks (fittings closer than the reach) is cast where it is.

Reading jumps (an echo appearing or vanishing; also a step of a few millimetres, where the
shortest echo's patch vanishes beside a slightly longer one) are located by bisection and kept as
steps. The casting can run in worker processes (``jobs``); the table does not depend on how it is
split.

The truth world's range table (:func:`truth_range_table`), derived from the map's instead of cast
again. The truth route has the map's segments with the plain straights' lengths changed (fittings
are standard parts: :mod:`pipebot.core.geometry.world`). Call a maximal run of consecutive
non-plain segments (a fitting, or fittings back to back; the route's start and end count as blocks
of length 0) a *rigid block*: it is the same in both routes. So at a truth point whose reach window
meets

- one rigid block: the geometry in reach is the map's around the same block, shifted by the block's
  offset between the routes; the reading is the map table's at the shifted point (exact);
- no block: plain pipe of the same diameter; the reading is the map's at the proportionally mapped
  point (exact);
- two or more blocks (fittings closer than the reach, with a perturbed straight between them): the
  geometry differs from the map's, and the truth route is cast directly there.

Pipe joints of the truth world (segments ``within_piece``: a straight laid as pipe lengths with
kinks of a fraction of a degree, :mod:`pipebot.core.geometry.world`) are plain pipe here: their
walls return no echo (the beam meets them at grazing incidence, beyond the incidence limit), and a
fitting seen across a joint is read as on the map, shifted along the route: across a kink of
``a`` rad at ``d`` m the fitting's wall is displaced by about ``a d`` sideways (1.7 cm at 0.5 deg
and 2 m), which changes the reading by less than that (the ranger's noise is 1 cm).

This turns a per-seed cost of tens of seconds (casting every grid point of a long route) into
milliseconds plus the casting of the few crowded windows.

The blocks, the grid and which blocks read alike are in :mod:`pipebot.core.sensing.table_blocks`;
the casting along windows (adaptive spacing, located jumps, worker processes) in
:mod:`pipebot.core.sensing.table_casting`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipebot.core.geometry.route import Route
from pipebot.core.sensing.beams import Beam, ConeSampling, cone_rings, pipe_radii
from pipebot.core.sensing.table_blocks import _blocks, _carry, _grid, _kinds, _reach_count, _windows
from pipebot.core.sensing.table_casting import _Caster, _locate_jumps, _plain_reading, _run_all
from pipebot.core.sensing.walls import PipeGeometry

__all__ = ["RangeTable", "beam_reach", "mission_range_table", "range_table", "table_grid",
           "truth_range_table"]


@dataclass(frozen=True)
class RangeTable:
    """Expected range of each sensor on a grid of the route's arc length (read with ``np.interp``).

    ``range_m[k]`` is sensor ``k``'s noiseless reading at robot arc lengths ``s_m`` (increasing);
    between grid points it is linear, beyond the ends constant.
    """

    s_m: np.ndarray
    range_m: np.ndarray
    max_range_m: np.ndarray
    names: tuple[str, ...]

    def __post_init__(self):
        if self.range_m.ndim != 2 or self.range_m.shape[1] != self.s_m.size:
            raise ValueError(
                f"range_m must have shape (n_sensors, {self.s_m.size}), got {self.range_m.shape}"
            )

    @property
    def n_sensors(self) -> int:
        return self.range_m.shape[0]

    def expected(self, s_m, sensor: int = 0) -> np.ndarray:
        """Expected reading of ``sensor`` at arc lengths ``s_m`` (linear interpolation)."""
        return np.interp(s_m, self.s_m, self.range_m[sensor])

    def scaled(self, factor: float) -> RangeTable:
        """The table in other units (e.g. geometric metres -> reported metres)."""
        return RangeTable(self.s_m, self.range_m * factor, self.max_range_m * factor, self.names)


# --------------------------------------------------------------------------------------------
# The grid and the beams' reach


def table_grid(route: Route, ahead_m: float, behind_m: float | None = None, *,
               fine_step_m: float = 0.01, coarse_step_m: float = 0.5) -> np.ndarray:
    """Arc-length grid: ``fine_step_m`` within reach of every feature, ``coarse_step_m`` elsewhere.

    ``ahead_m`` / ``behind_m``: how far ahead of / behind the robot's centre a beam can see. The
    fine points of each feature's window are spaced from the window's start (so that features
    alike have grid points at the same offsets); coarse points and plain joints only outside the
    windows.
    """
    if fine_step_m <= 0 or coarse_step_m < fine_step_m:
        raise ValueError("need 0 < fine_step_m <= coarse_step_m")
    behind_m = ahead_m if behind_m is None else behind_m
    return _grid(route, _blocks(route), ahead_m, behind_m, fine_step_m, coarse_step_m)


def beam_reach(beam: Beam, *, margin_m: float = 0.5) -> tuple[float, float]:
    """How far ahead of and behind the robot's centre (along the pipe) the beam can see [m]."""
    axis = beam.axis_local
    half = beam.half_cone_rad
    # the extreme x component over the cone: the axis tilted by the half-cone toward +-x
    tilt = math.acos(max(-1.0, min(1.0, float(axis[0]))))
    fwd = math.cos(max(0.0, tilt - half))
    back = -math.cos(min(math.pi, tilt + half))
    mount = float(np.linalg.norm(beam.mount_m)) + margin_m
    ahead = beam.max_range_m * max(0.0, fwd) + mount
    behind = beam.max_range_m * max(0.0, back) + mount
    return ahead, behind


# --------------------------------------------------------------------------------------------
# The table


def range_table(route: Route, beams, *, fine_step_m: float = 0.01, coarse_step_m: float = 0.5,
                geometry: PipeGeometry | None = None, n_azimuth: int | None = None,
                ring_step_m: float | None = None, jump_threshold_m: float = 0.05,
                jump_tol_m: float = 2e-4, chunk: int = 64, sampling: ConeSampling | None = None,
                jobs: int = 1, adaptive_m: float = 0.16) -> RangeTable:
    """Precompute the expected range of every beam along the route (the fast form of casting).

    Parameters
    ----------
    route : Route
        The route (the robot's map for the filter; the truth route for a simulator).
    beams : sequence of Beam
        The rangers.
    fine_step_m, coarse_step_m : float
        Grid spacing within reach of features, and on featureless straights (where the reading is
        that of a plain pipe, constant).
    geometry : PipeGeometry, optional
        Prebuilt wall primitives (default: built from ``route``).
    n_azimuth, ring_step_m : int, float, optional
        Override the cone's grid of ``sampling`` (:class:`~pipebot.core.sensing.beams.ConeSampling`).
    jump_threshold_m, jump_tol_m : a change of the reading by more than the threshold (plus twice
        the grid step) between grid points is a jump, and so is a step of more than 2 mm in
        readings that run on straight on both sides; it is located to ``jump_tol_m`` by bisection
        and kept as a step (two grid points ``jump_tol_m`` apart).
    chunk : int
        Kept for compatibility (unused).
    sampling : ConeSampling, optional
        How the cone is searched (default :class:`ConeSampling`).
    jobs : int
        Worker processes for the casting (1: in this process). The table is the same for any.
    adaptive_m : float
        Within reach of features, cast points about this far apart and the points between them
        only where the readings are not linear (within 0.5 mm) or jump; the others are
        interpolated (0: cast every grid point).

    Returns
    -------
    RangeTable
        Geometric metres; use :meth:`RangeTable.scaled` for readings of a sensor whose assumed
        speed of sound differs from the medium's.
    """
    beams = list(beams)
    if not beams:
        raise ValueError("range_table needs at least one beam")
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if fine_step_m <= 0 or coarse_step_m < fine_step_m:
        raise ValueError("need 0 < fine_step_m <= coarse_step_m")
    sampling = ConeSampling() if sampling is None else sampling
    if n_azimuth is not None or ring_step_m is not None:
        from dataclasses import replace

        sampling = replace(sampling, n_azimuth=sampling.n_azimuth if n_azimuth is None else n_azimuth,
                           ring_step_m=sampling.ring_step_m if ring_step_m is None else ring_step_m)
    reaches = [beam_reach(b) for b in beams]
    ahead = max(r[0] for r in reaches)
    behind = max(r[1] for r in reaches)
    open_length = max(ahead, behind) + 2.0
    radii = pipe_radii(route)[:1]  # the narrowest pipe's, as cast_range's (BeamSearch)
    rings = [cone_rings(b, radii, n_uniform_rings=sampling.n_uniform_rings,
                        ring_step_m=sampling.ring_step_m) for b in beams]
    caster = _Caster(route, beams, sampling, rings, open_length, geometry)
    init_args = (route, beams, sampling, rings, open_length, caster.geometry)
    blocks = _blocks(route)
    win = _windows(blocks, ahead, behind)
    grid = _grid(route, blocks, ahead, behind, fine_step_m, coarse_step_m)
    values = np.full((len(beams), grid.size), np.nan)
    count, first = _reach_count(win, grid)
    plain = np.flatnonzero(count == 0)
    if plain.size:  # plain pipe: one reading per diameter
        diam = np.round(route.diameter(grid[plain]), 9)
        for d in np.unique(diam):
            values[:, plain[diam == d]] = _plain_reading(beams, sampling, rings, float(d), ahead,
                                                         behind)[:, None]
    kinds = _kinds(route, blocks, grid, count, first, ahead, behind,
                   all(b.axisymmetric for b in beams))
    direct = count >= 2
    crowded = _runs(np.flatnonzero(direct))
    windows = [s_rep for _, s_rep, _ in kinds] + [grid[run] for run in crowded]
    results = _run_all(caster, init_args, windows, (jump_threshold_m, jump_tol_m, adaptive_m), jobs)
    extra_s, extra_v = [], []
    for (rep, _, need), done in zip(kinds, results[:len(kinds)], strict=True):
        for idx, s_new, v_new in _carry(blocks, win, grid, rep, need, done, route.length_m):
            values[:, idx[0]] = idx[1]
            direct[idx[2]] = True  # not cast at the representative: cast where it is
            extra_s.append(s_new)
            extra_v.append(v_new)
    for run, (s_done, v_done) in zip(crowded, results[len(kinds):], strict=True):
        values[:, run] = v_done[:, np.searchsorted(s_done, grid[run])]
        extra = ~np.isin(s_done, grid[run])
        extra_s.append(s_done[extra])
        extra_v.append(v_done[:, extra])
    rest = np.flatnonzero(direct & np.isnan(values[0]))
    if rest.size:
        values[:, rest] = caster.cast(grid[rest])
    grid, values = _merged(grid, values, extra_s, extra_v)
    # Jumps left unlocated (between points cast in different places): located where they are.
    lo, hi, _ = _locate_jumps(caster.cast, grid, values, jump_threshold_m, jump_tol_m)
    extra = np.unique(np.concatenate([lo, hi]))
    extra = extra[~np.isin(extra, grid)]
    if extra.size:
        grid, values = _merged(grid, values, [extra], [caster.cast(extra)])
    return RangeTable(grid, values, np.array([b.max_range_m for b in beams]),
                      tuple(b.name for b in beams))


def _merged(grid, values, extra_s, extra_v):
    """The grid with the extra points (and their readings), sorted, duplicates dropped."""
    grid = np.concatenate([grid] + list(extra_s))
    values = np.concatenate([values] + list(extra_v), axis=1)
    order = np.argsort(grid, kind="stable")
    grid, values = grid[order], values[:, order]
    keep = np.concatenate([[True], np.diff(grid) > 1e-12])
    return grid[keep], values[:, keep]


def _runs(idx: np.ndarray) -> list[np.ndarray]:
    """Consecutive runs of sorted indexes."""
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > 1) + 1
    return np.split(idx, cut)


def mission_range_table(route: Route, sensors, **kwargs) -> RangeTable:
    """Expected *readings* of a mission's rangers along ``route`` (reported metres).

    Each beam reaches the ranger's time-out as a geometric distance; the table is then converted
    with ``c_assumed / c_medium`` (:class:`pipebot.core.sensing.ranger.RangerModel`). Keyword arguments go
    to :func:`range_table` (e.g. ``jobs``).
    """
    from pipebot.core.sensing.ranger import RangerModel

    models = [RangerModel.from_config(u, sensors) for u in sensors.ultrasonic]
    beams = [Beam.from_config(u, range_scale=1.0 / m.reading_per_metre)
             for u, m in zip(sensors.ultrasonic, models, strict=True)]
    tab = range_table(route, beams, **kwargs)
    scale = np.array([m.reading_per_metre for m in models])
    return RangeTable(tab.s_m, tab.range_m * scale[:, None], tab.max_range_m * scale, tab.names)


def rigid_blocks(route) -> np.ndarray:
    """(n, 2) arc-length spans ``[start, end]`` of the rigid blocks of ``route``, in order: the
    table's blocks (:func:`~pipebot.core.sensing.table_blocks._blocks`; a truth world's pipe joints
    inside a straight piece are plain pipe to the ranger, so map and truth have the same blocks)."""
    return np.array([[b.start_m, b.end_m] for b in _blocks(route)])


def _blocks_in_reach(blocks: np.ndarray, s: np.ndarray, ahead_m: float, behind_m: float):
    """For each point: the number of blocks ``[a, b]`` its reach ``[s - behind, s + ahead]`` meets
    (``s`` in the block's window ``[a - ahead, b + behind]``), and the first such block."""
    return _reach_count(blocks + np.array([-ahead_m, behind_m]), s)


def truth_range_table(map_table: RangeTable, world, ahead_m: float, behind_m: float,
                      cast) -> tuple[RangeTable, int]:
    """The truth route's range table from the map's (see the module docstring).

    Parameters
    ----------
    map_table : RangeTable
        Expected readings along the map.
    world : TruthWorld
        The map and the truth route (same segments, plain straights rescaled) and the arc-length
        mapping between them (:class:`pipebot.core.geometry.world.TruthWorld`).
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
    map_route, truth_route = world.map_route, world.route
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
        g_t[plain] = world.map_to_truth_s(g_m[plain])
    grid = np.unique(np.clip(g_t, 0.0, truth_route.length_m))
    # Values at the truth grid.
    count_t, first_t = _blocks_in_reach(tb, grid, ahead_m, behind_m)
    s_map = np.empty_like(grid)
    one = count_t == 1
    s_map[one] = grid[one] - offset[first_t[one]]
    none = count_t == 0
    if none.any():
        s_map[none] = world.truth_to_map_s(grid[none])
    values = np.empty((map_table.n_sensors, grid.size))
    ok = one | none
    for k in range(map_table.n_sensors):
        values[k, ok] = map_table.expected(s_map[ok], k)
    crowded = ~ok
    n_cast = int(crowded.sum())
    if n_cast:
        values[:, crowded] = np.asarray(cast(grid[crowded])).reshape(map_table.n_sensors, -1)
    return RangeTable(grid, values, map_table.max_range_m.copy(), map_table.names), n_cast
