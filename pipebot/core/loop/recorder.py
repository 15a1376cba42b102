"""The time series and particle snapshots of a run (:data:`~pipebot.core.loop.result.COLUMNS`).

A third party like the evaluation: it reads the world's truth and the robot's estimate and command.
A row is kept every :data:`RECORD_EVERY_READINGS` readings (~4 Hz) as raw values, 16 float64 per row
in blocks of :data:`BLOCK_ROWS` rows (a 40 h mission's 580 000 rows take 74 MB; as Python lists of
the whole state they took about 1 GB); the block being filled is a flat Python list (appending to it
costs a third of writing into a numpy row), made an array once full; the columns derived from them (map arc length, position,
heading error) are computed at once in :meth:`Recorder.columns`. Particle snapshots are taken every
:data:`SNAPSHOT_PERIOD_S`, thinned to at most :data:`MAX_SNAPSHOTS`.
"""

from __future__ import annotations

import math
from operator import itemgetter

import numpy as np

from pipebot.core.loop.result import COLUMNS, PHASE_STOP
from pipebot.core.robot.plant import X

SNAPSHOT_PERIOD_S = 1.0
SNAPSHOT_PARTICLES = 200
RECORD_EVERY_READINGS = 4  # one time-series row every 4th ranger reading (~4 Hz)
BLOCK_ROWS = 8192  # rows per block of the recorded values
#: at most this many particle snapshots: past it every other one is dropped and the period doubles
#: (a 1 km mission keeps its 1 s period; a 40 h one about one per 20 s, 13 MB instead of 230 MB)
MAX_SNAPSHOTS = 8192

_ENERGY = int(X.ENERGY_J)
#: the plant's state slots the time series keeps, then the loop's values (``record``'s order)
_STATE = (int(X.S), int(X.V), int(X.PHI), int(X.PSI), int(X.W1), int(X.W2), int(X.W3), _ENERGY)
_NS = len(_STATE)
(_S, _V, _PHI, _PSI, _W1, _W2, _W3, _E) = range(_NS)
(_T, _MEAN, _STD, _VT, _RNG, _EXP, _PH, _CT) = range(_NS, _NS + 8)
_WIDTH = _NS + 8
_KEPT = itemgetter(*_STATE)


class Recorder:
    """Rows of the time series and particle snapshots (see the module docstring).

    ``world``: the :class:`~pipebot.core.geometry.world.TruthWorld`; ``snapshot_every``: a particle
    snapshot every this many rows (0: none).
    """

    def __init__(self, world, *, snapshot_every: int):
        self.world = world
        self._blocks: list[np.ndarray] = []  # full blocks of BLOCK_ROWS rows
        self._rows: list[float] = []  # the rows since, their values in order (a block once full)
        self._n = 0
        self._snap_every = snapshot_every
        self.snap_t: list[float] = []
        self.snap_s: list[np.ndarray] = []

    def record(self, t_s: float, xl: list[float], target, estimate: tuple[float, float],
               last_range_m: float, expected_range_m: float, ct_index: int, particles=None) -> None:
        """Keep one row: the plant state ``xl`` (as a list) and what the loop knew then.

        ``particles``: a callable giving the particles' map arc lengths, for a snapshot.
        """
        if not math.isfinite(sum(xl[:_ENERGY + 1])) and not all(map(math.isfinite, xl[:_ENERGY + 1])):
            return  # a non-finite state is a failure (reported), never a recorded row
        mean, std = estimate
        rows = self._rows
        rows += _KEPT(xl)
        rows += (t_s, mean, std, float(target.command[1]) if target.phase != PHASE_STOP else 0.0,
                 last_range_m, expected_range_m, float(target.phase), float(ct_index))
        if len(rows) == BLOCK_ROWS * _WIDTH:
            self._blocks.append(np.array(rows, dtype=float).reshape(BLOCK_ROWS, _WIDTH))
            self._rows = []
        if particles is not None and self._snap_every and self._n % self._snap_every == 0:
            if len(self.snap_t) >= MAX_SNAPSHOTS:
                self.snap_t = self.snap_t[::2]
                self.snap_s = self.snap_s[::2]
                self._snap_every *= 2
            ms = np.sort(particles())
            step = max(1, ms.size // SNAPSHOT_PARTICLES)
            self.snap_t.append(t_s)
            self.snap_s.append(ms[::step][:SNAPSHOT_PARTICLES].copy())
        self._n += 1

    def columns(self) -> dict[str, np.ndarray]:
        """The recorded rows as the :data:`COLUMNS` arrays (the derived ones computed vectorised)."""
        n = self._n
        rows = np.concatenate(self._blocks + [np.array(self._rows, dtype=float).reshape(-1, _WIDTH)])
        s = rows[:, _S].copy()
        pos = self.world.route.position(s).reshape(n, 3)
        phi, psi = rows[:, _PHI].copy(), rows[:, _PSI].copy()
        cols = {
            "t_s": rows[:, _T].copy(),
            "s_true_m": s,
            "s_true_map_m": np.asarray(self.world.truth_to_map_s(s), dtype=float).reshape(n),
            "s_est_m": rows[:, _MEAN].copy(),
            "s_std_m": rows[:, _STD].copy(),
            "x_m": pos[:, 0].copy(),
            "y_m": pos[:, 1].copy(),
            "z_m": pos[:, 2].copy(),
            "v_m_per_s": rows[:, _V].copy(),
            "v_target_m_per_s": rows[:, _VT].copy(),
            "phi_rad": phi,
            "psi_rad": psi,
            # math.hypot, as the supervisor's turn cue uses, not np.hypot (they may differ in the last bit)
            "heading_error_rad": np.array([math.hypot(a, b) for a, b in zip(phi.tolist(), psi.tolist(), strict=True)],
                                          dtype=float),
            "wheel_speed_1_rad_per_s": rows[:, _W1].copy(),
            "wheel_speed_2_rad_per_s": rows[:, _W2].copy(),
            "wheel_speed_3_rad_per_s": rows[:, _W3].copy(),
            "range_m": rows[:, _RNG].copy(),
            "range_expected_m": rows[:, _EXP].copy(),
            "phase": rows[:, _PH].astype(np.int64),
            "ct_index": rows[:, _CT].astype(np.int64),
            "energy_wh": rows[:, _E] / 3600.0,
        }
        return {name: cols[name] for name in COLUMNS}

    def snapshots(self) -> tuple[np.ndarray, np.ndarray]:
        """Particle snapshots: times (K,) and map arc lengths (K, M)."""
        if self.snap_s:
            m = min(len(s) for s in self.snap_s)
            return np.array(self.snap_t), np.array([s[:m] for s in self.snap_s])
        return np.array(self.snap_t), np.zeros((0, 0))
