"""The truth world: per-piece length errors, pipe joints and the arc-length mapping between truth and map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipebot.core.geometry.route import Joint, PieceSpec, compile_route
from pipebot.core.geometry.world import JointLaying, joint_kinks_rad, truth_route

D = 0.3333


def _pieces():
    return [
        PieceSpec("straight", "route[0]", length_m=6.0, diameter_m=D, slope_rad=0.0),
        PieceSpec("bend", "route[1]", angle_rad=math.pi / 2, radius_d=1.5, direction="left"),
        PieceSpec("straight", "route[2]", length_m=4.0),
        PieceSpec("tee", "route[3]", exit="run", branch_side="right", branch_diameter_m=D),
        PieceSpec("straight", "route[4]", length_m=3.0),
        PieceSpec("end", "route[5]", end_kind="cap"),
    ]


def test_straights_change_by_at_most_the_fraction_and_fittings_keep_their_size():
    world = truth_route(_pieces(), rng=np.random.default_rng(0), length_error_frac=0.05)
    assert len(world.length_factors) == 3
    assert all(0.95 <= f <= 1.05 for f in world.length_factors)
    assert len(set(world.length_factors)) == 3
    segs_map, segs_truth = world.map_route.segments, world.route.segments
    assert len(segs_map) == len(segs_truth)
    fi = iter(world.length_factors)
    for a, b in zip(segs_map, segs_truth, strict=True):
        if a.path in ("route[0]", "route[2]", "route[4]"):
            assert b.length_m == pytest.approx(a.length_m * next(fi))
        else:
            assert b.length_m == pytest.approx(a.length_m)
    assert [e.type for e in world.route.ct] == [e.type for e in world.map_route.ct]


def test_mapping_is_piecewise_linear_by_piece_and_invertible():
    world = truth_route(_pieces(), rng=np.random.default_rng(1), length_error_frac=0.05)
    # Piece boundaries map onto each other.
    np.testing.assert_allclose(world.map_to_truth_s(world.map_breaks_m), world.truth_breaks_m)
    # Inside a straight the slope is that piece's truth/map ratio.
    f0 = world.length_factors[0]
    s = np.array([0.5, 2.0, 5.5])
    np.testing.assert_allclose(world.map_to_truth_s(s), s * f0)
    # Inside a fitting the slope is 1.
    e = world.map_route.ct[0]
    a, b = world.map_to_truth_s([e.s_m + 0.1, e.s_m + 0.3])
    assert b - a == pytest.approx(0.2)
    # Both directions, vectorised, inverse of each other, increasing.
    t = np.linspace(0.0, world.route.length_m, 1001)
    np.testing.assert_allclose(world.map_to_truth_s(world.truth_to_map_s(t)), t, atol=1e-12)
    assert np.all(np.diff(world.truth_to_map_s(t)) > 0)
    assert world.truth_to_map_s(world.route.length_m) == pytest.approx(world.map_route.length_m)


def test_zero_error_is_the_map_and_seeds_are_deterministic():
    w0 = truth_route(_pieces(), rng=np.random.default_rng(2), length_error_frac=0.0)
    assert w0.route.length_m == pytest.approx(w0.map_route.length_m)
    a = truth_route(_pieces(), rng=np.random.default_rng(3), length_error_frac=0.05)
    b = truth_route(_pieces(), rng=np.random.default_rng(3), length_error_frac=0.05)
    c = truth_route(_pieces(), rng=np.random.default_rng(4), length_error_frac=0.05)
    assert a.length_factors == b.length_factors != c.length_factors


def test_bad_arguments():
    with pytest.raises(ValueError, match="length_error_frac"):
        truth_route(_pieces(), rng=np.random.default_rng(0), length_error_frac=0.6)
    with pytest.raises(ValueError, match="PieceSpec"):
        truth_route([], rng=np.random.default_rng(0), length_error_frac=0.05)


# ----------------------------------------------------------------------------------------------
# Pipe joints (scenario.disturbances)

LAYING = JointLaying(6.0, math.radians(0.5), 0.3)


def _long_pieces():
    return [
        PieceSpec("straight", "route[0]", length_m=50.0, diameter_m=D, slope_rad=0.0),
        PieceSpec("bend", "route[1]", angle_rad=math.pi / 2, radius_d=1.5, direction="left"),
        PieceSpec("straight", "route[2]", length_m=4.0),
        PieceSpec("tee", "route[3]", exit="run", branch_side="right", branch_diameter_m=D),
        PieceSpec("straight", "route[4]", length_m=31.0, slope_rad=0.05),
        PieceSpec("bend", "route[5]", angle_rad=math.pi / 4, radius_d=1.5, direction="up"),
        PieceSpec("straight", "route[6]", length_m=13.0),
        PieceSpec("end", "route[7]", end_kind="cap"),
    ]


def _jointed(seed=0, laying=LAYING, frac=0.05):
    return truth_route(_long_pieces(), rng=np.random.default_rng(seed), length_error_frac=frac,
                       joints=laying, joint_rng=np.random.default_rng(100 + seed))


def test_joints_keep_the_arc_length_mapping_exact_and_the_ct_array():
    plain = truth_route(_long_pieces(), rng=np.random.default_rng(0), length_error_frac=0.05)
    world = _jointed(0)
    assert world.joint_s_m.size > 10  # 50 + 31 + 13 m of straights at 6 m
    assert len(world.route.segments) > len(plain.route.segments)
    # the pieces keep their truth lengths: the same breaks, the same mapping, both directions
    np.testing.assert_allclose(world.truth_breaks_m, plain.truth_breaks_m, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(world.map_breaks_m, plain.map_breaks_m)
    t = np.linspace(0.0, world.route.length_m, 20001)
    np.testing.assert_allclose(world.map_to_truth_s(world.truth_to_map_s(t)), t, rtol=0, atol=1e-12)
    m = np.linspace(0.0, world.map_route.length_m, 20001)
    np.testing.assert_allclose(world.truth_to_map_s(world.map_to_truth_s(m)), m, rtol=0, atol=1e-12)
    # every CT entry is the map's, at the truth fitting its map position maps to
    assert len(world.route.ct) == len(world.map_route.ct)
    for e_map, e_truth, e_plain in zip(world.map_route.ct, world.route.ct, plain.route.ct, strict=True):
        assert (e_truth.index, e_truth.type, e_truth.action, e_truth.angle_deg, e_truth.direction) == (
            e_map.index, e_map.type, e_map.action, e_map.angle_deg, e_map.direction)
        assert float(world.map_to_truth_s(e_map.s_m)) == pytest.approx(e_truth.s_m, abs=1e-9)
        assert e_truth.s_m == pytest.approx(e_plain.s_m, abs=1e-9)
    # the fittings' segments carry their CT index, a joint's none
    by_index = {g.config_index: g for g in world.route.segments if g.config_index >= 0}
    for e in world.route.ct[:-1]:
        assert by_index[e.index].s_start_m == pytest.approx(e.s_m, abs=1e-9)
    joints = [g for g in world.route.segments if g.within_piece and g.kind == "arc"]
    assert joints and all(g.config_index == -1 for g in joints)
    # a jointed straight still ends on its design line: the fittings point as on the map
    for e_truth, e_plain in zip(world.route.ct, plain.route.ct, strict=True):
        np.testing.assert_allclose(world.route.tangent(e_truth.s_m + 1e-6),
                                   plain.route.tangent(e_plain.s_m + 1e-6), atol=1e-9)
    # the centreline is continuous and turns smoothly at the joints
    s = np.linspace(0.0, world.route.length_m, 200001)
    steps = np.linalg.norm(np.diff(world.route.position(s), axis=0), axis=1)
    assert steps.max() <= (s[1] - s[0]) * (1 + 1e-9)


def test_joints_are_one_pipe_length_apart_inside_straights_longer_than_one():
    world = _jointed(1)
    lengths = {p.path: L for p, L in zip(_long_pieces(), np.diff(world.truth_breaks_m), strict=False)}
    starts = dict(zip([p.path for p in _long_pieces()], world.truth_breaks_m, strict=False))
    for path in ("route[0]", "route[4]", "route[6]"):
        a, L = starts[path], lengths[path]
        js = world.joint_s_m[(world.joint_s_m > a) & (world.joint_s_m < a + L)]
        assert js.size >= int(L // 6.0) - 1
        np.testing.assert_allclose(np.diff(js), 6.0, atol=1e-9)
        assert js[0] - a >= 0.3 and a + L - js[-1] >= 0.3
        assert js[0] - a < 6.3  # the first at an offset within one pipe length
    # the 4 m straight is one pipe: no joint in it
    a = starts["route[2]"]
    assert not np.any((world.joint_s_m > a) & (world.joint_s_m < a + lengths["route[2]"]))


def test_joint_deflections_have_the_configured_rms():
    deflection = math.radians(0.5)
    pieces = [PieceSpec("straight", "route[0]", length_m=6000.0, diameter_m=D, slope_rad=0.0),
              PieceSpec("end", "route[1]", end_kind="cap")]
    world = truth_route(pieces, rng=np.random.default_rng(0), length_error_frac=0.0,
                        joints=JointLaying(6.0, deflection, 0.3), joint_rng=np.random.default_rng(5))
    kinks = joint_kinks_rad(world.route)
    assert kinks.size == world.joint_s_m.size >= 990
    inner = kinks[1:-1]  # the end joints meet a pipe on the design line
    rms = math.sqrt(np.mean(inner**2))
    assert rms == pytest.approx(deflection, rel=0.05)
    # a kink is small: the largest of ~1000 within a few rms (Rayleigh), far below a bend
    assert kinks.max() < 4.0 * deflection < math.radians(11.25)
    # laid to line: the tilts do not accumulate (the end's offset is a random walk of the pipes'
    # own offsets, 6 m x 0.25 deg each), and the pipe ends in its design direction
    end = world.route.position(world.route.length_m)
    assert np.all(np.abs(end[1:]) < 4.0 * 6.0 * (deflection / 2) * math.sqrt(kinks.size))
    np.testing.assert_allclose(world.route.tangent(world.route.length_m), [1.0, 0.0, 0.0], atol=1e-12)


def test_joints_are_seeded_and_absent_when_off():
    a, b, c = _jointed(3), _jointed(3), truth_route(
        _long_pieces(), rng=np.random.default_rng(3), length_error_frac=0.05, joints=LAYING,
        joint_rng=np.random.default_rng(999))
    np.testing.assert_array_equal(joint_kinks_rad(a.route), joint_kinks_rad(b.route))
    assert not np.array_equal(joint_kinks_rad(a.route), joint_kinks_rad(c.route))
    off = truth_route(_long_pieces(), rng=np.random.default_rng(3), length_error_frac=0.05)
    assert off.joint_s_m.size == 0 and not any(g.within_piece for g in off.route.segments)
    assert a.length_factors == off.length_factors  # the joints draw from their own stream
    with pytest.raises(ValueError, match="joint_rng"):
        truth_route(_long_pieces(), rng=np.random.default_rng(0), length_error_frac=0.0, joints=LAYING)
    with pytest.raises(ValueError, match="spacing_m"):
        JointLaying(0.5, 0.01, 0.3)


def test_a_joint_must_fit_and_end_on_the_design_line():
    def pieces(*joints):
        return [PieceSpec("straight", "route[0]", length_m=10.0, diameter_m=D, joints=joints),
                PieceSpec("end", "route[1]")]

    with pytest.raises(ValueError, match="does not fit"):
        compile_route(pieces(Joint(10.0, 0.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="design line"):
        compile_route(pieces(Joint(5.0, 0.01, 0.0, 1.0)))
    route = compile_route(pieces(Joint(3.0, 0.01, -0.02, 1.0), Joint(7.0, 0.0, 0.0, 1.0)))
    assert route.length_m == pytest.approx(10.0, abs=1e-12)
    assert [g.within_piece for g in route.segments] == [False, True, True, True, True]
    tilted = np.array([1.0, math.tan(0.01), math.tan(-0.02)])
    np.testing.assert_allclose(route.tangent(5.0), tilted / np.linalg.norm(tilted), atol=1e-12)
    np.testing.assert_array_equal(route.tangent(9.0), [1.0, 0.0, 0.0])
