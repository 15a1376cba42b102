"""The particle filter's compiled passes against their numpy definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipebot.core import pf_kernels as K


@pytest.fixture
def table():
    rng = np.random.default_rng(0)
    # a coarse grid with a fine stretch and a located jump (two points 0.2 mm apart)
    grid = np.unique(np.r_[np.arange(0.0, 4.8, 0.5), np.arange(4.8, 5.3, 0.01), [5.0305, 5.0307],
                           np.arange(5.5, 20.0, 0.5)])
    row = rng.uniform(0.5, 200.0, grid.size)
    return grid, row


@pytest.mark.parametrize("order", ["sorted", "shuffled", "two_clouds"])
def test_hit_exponents_match_numpy_interp(table, order):
    grid, row = table
    rng = np.random.default_rng(1)
    q = np.sort(rng.uniform(-1.0, 21.0, 5000))  # includes points beyond both ends
    q[:50] = rng.uniform(4.95, 5.1, 50)
    if order == "shuffled":
        q = rng.permutation(q)
    elif order == "two_clouds":  # far jumps between neighbours: the bisection path
        q = np.r_[rng.uniform(5.02, 5.04, 300), rng.uniform(12.0, 13.0, 300)]
        q = q[rng.permutation(q.size)]
    pg, pr, ps = K.padded_table(grid, row)
    zs, b, cap = 80.0, 7.5, 707.5
    t, t2 = np.empty(q.size), np.full(q.size, -1.0)
    K.hit_exponents(q, pg, pr, ps, zs, b, cap, t, True, t2)
    r = np.interp(q, grid, row)
    np.testing.assert_allclose(t, b - np.minimum((r - zs) ** 2, cap), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(t2, np.where(r > zs, r, math.inf), rtol=1e-12)
    t3 = np.full(q.size, -1.0)
    K.hit_exponents(q, pg, pr, ps, zs, b, cap, t, False, t3)
    assert np.all(t3 == -1.0)  # no short term asked: untouched


def test_predict_pass_moves_and_bounds(table):
    rng = np.random.default_rng(2)
    n = 1000
    x = np.sort(rng.uniform(3.0, 6.0, n))
    lower = np.full(n, 4.0)
    exit_m = np.full(n, 6.5)
    noise = rng.standard_normal(n)
    x0 = x.copy()
    q = np.empty(n)
    x_lo, x_hi, q_lo, q_hi, margin = K.predict_pass(x, q, lower, exit_m, 0.02, 0.001, noise)
    np.testing.assert_allclose(x, x0 + 0.02 + 0.001 * noise, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(q, np.maximum(x, lower))
    assert (x_lo, x_hi, q_lo, q_hi) == (x.min(), x.max(), q.min(), q.max())
    assert margin == pytest.approx((exit_m - x).min(), abs=1e-15)
    q2 = np.empty(n)
    K.table_coordinates(x, q2, lower)
    np.testing.assert_array_equal(q2, q)


def test_moments_sums_and_window_mass():
    rng = np.random.default_rng(3)
    n = 2000
    x = 1000.0 + rng.uniform(-0.5, 0.5, n)  # far along the route: the shifted sums matter
    anchor = np.full(n, 1000.2)
    c = rng.normal(0.0, 0.03, n)
    w = rng.uniform(0.0, 2.0, n)
    s = np.empty(n)
    sw, s1, s2, ref = K.map_moments(x, anchor, c, w, s)
    expect = x + c * np.maximum(anchor - x, 0.0)
    np.testing.assert_allclose(s, expect, rtol=0, atol=1e-12)
    mean = np.average(expect, weights=w)
    var = np.average((expect - mean) ** 2, weights=w)
    assert sw == pytest.approx(w.sum())
    assert ref + s1 / sw == pytest.approx(mean, abs=1e-10)
    assert s2 / sw - (s1 / sw) ** 2 == pytest.approx(var, rel=1e-8)
    tot, sq = K.sum_and_squares(w)
    assert tot == pytest.approx(w.sum()) and sq == pytest.approx(np.dot(w, w))
    lo, hi = 999.9, 1000.1
    assert K.window_mass(s, w, lo, hi) == pytest.approx(w[(s >= lo) & (s <= hi)].sum())
    logw = np.log(w + 1e-300) - 695.0
    inc = rng.uniform(0.0, 8.0, n)
    expect = logw + inc
    out = np.empty(n)
    K.accumulate_and_shift(logw, inc, 0.5, -700.0, out)
    np.testing.assert_array_equal(logw, expect)
    np.testing.assert_allclose(out, np.maximum(expect - 0.5, -700.0))
    assert np.any(out == -700.0)  # the floor is reached


def test_fill_normals_is_a_standard_normal_stream_from_the_generator():
    a, b = np.empty(200_000), np.empty(200_000)
    K.fill_normals(np.random.default_rng(9), a)
    K.fill_normals(np.random.default_rng(9), b)
    np.testing.assert_array_equal(a, b)  # the same seed, the same draws
    assert abs(a.mean()) < 0.01 and abs(a.std() - 1.0) < 0.01
    # tails: P(|N| > 3) = 0.0027
    assert abs(np.mean(np.abs(a) > 3.0) - 0.0027) < 0.0006


def test_weight_sums_and_moments_match_the_separate_passes():
    rng = np.random.default_rng(4)
    n = 1500
    x = 500.0 + rng.uniform(-1.0, 1.0, n)
    anchor = np.full(n, 500.5)
    c = rng.normal(0.0, 0.03, n)
    w = rng.uniform(0.0, 1.0, n)
    s_a, s_b = np.empty(n), np.empty(n)
    tot, sq, s1, s2, ref = K.weight_sums_and_moments(x, anchor, c, w, s_a)
    assert (tot, sq) == pytest.approx(K.sum_and_squares(w))
    sw, t1, t2, ref_b = K.map_moments(x, anchor, c, w, s_b)
    np.testing.assert_array_equal(s_a, s_b)
    assert (tot, s1, s2, ref) == pytest.approx((sw, t1, t2, ref_b))
