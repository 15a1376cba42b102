"""The recorder: rows in blocks, derived columns, snapshots thinned on long runs."""

from __future__ import annotations

import math

import numpy as np

from pipebot.core.loop import recorder as rec
from pipebot.core.loop.result import COLUMNS, PHASE_TRACK
from pipebot.core.robot.plant import N_STATE, X


class _Line:
    """A straight world along x whose map is 2 % longer than the truth."""

    class route:  # noqa: N801  (the world's attribute)
        @staticmethod
        def position(s):
            s = np.asarray(s, dtype=float)
            return np.stack([s, np.zeros_like(s), np.zeros_like(s)], axis=-1)

    @staticmethod
    def truth_to_map_s(s):
        return 1.02 * np.asarray(s, dtype=float)


class _Target:
    phase = PHASE_TRACK
    command = np.array([0.0, 0.2])


def _state(k: int) -> list[float]:
    x = [0.0] * N_STATE
    x[X.S], x[X.V], x[X.PHI], x[X.PSI] = 0.01 * k, 0.2, 1e-3 * k, -2e-3 * k
    x[X.W1], x[X.W2], x[X.W3], x[X.ENERGY_J] = 5.0, 5.1, 4.9, 36.0 * k
    return x


def test_rows_across_blocks_give_the_columns_of_every_row():
    r = rec.Recorder(_Line(), snapshot_every=0)
    n = rec.BLOCK_ROWS + 17
    for k in range(n):
        xl = _state(k)
        r.record(0.25 * k, xl, _Target(), (1.02 * 0.01 * k + 0.003, 0.05), 1.5, 1.4, k % 7)
    c = r.columns()
    assert tuple(c) == COLUMNS
    k = np.arange(n)
    assert np.array_equal(c["t_s"], 0.25 * k)
    assert np.array_equal(c["s_true_m"], 0.01 * k)
    assert np.allclose(c["s_true_map_m"], 1.02 * 0.01 * k)
    assert np.array_equal(c["x_m"], 0.01 * k) and not c["y_m"].any()
    assert np.allclose(c["heading_error_rad"], [math.hypot(1e-3 * i, 2e-3 * i) for i in k])
    assert np.array_equal(c["ct_index"], k % 7) and c["ct_index"].dtype == np.int64
    assert np.array_equal(c["phase"], np.full(n, PHASE_TRACK))
    assert np.allclose(c["energy_wh"], 0.01 * k)
    assert np.array_equal(c["v_target_m_per_s"], np.full(n, 0.2))


def test_a_non_finite_state_is_not_recorded():
    r = rec.Recorder(_Line(), snapshot_every=0)
    xl = _state(1)
    r.record(0.0, xl, _Target(), (0.0, 0.1), 1.0, 1.0, 0)
    xl = list(xl)
    xl[X.V] = float("nan")
    r.record(0.25, xl, _Target(), (0.0, 0.1), 1.0, 1.0, 0)
    assert r.columns()["t_s"].tolist() == [0.0]


def test_snapshots_are_thinned_to_the_cap_at_even_spacing(monkeypatch):
    monkeypatch.setattr(rec, "MAX_SNAPSHOTS", 8)
    r = rec.Recorder(_Line(), snapshot_every=2)
    xl = _state(1)
    for k in range(100):
        r.record(float(k), xl, _Target(), (0.0, 0.1), 1.0, 1.0, 0, particles=lambda k=k: np.full(300, k, float))
    t, s = r.snapshots()
    assert len(t) <= 8
    steps = np.diff(t)
    assert np.all(steps == steps[0]) and t[0] == 0.0  # evenly spaced from the start
    assert s.shape == (len(t), rec.SNAPSHOT_PARTICLES) and np.array_equal(s[:, 0], t)
