"""The truth world: the route as built, which differs from the robot's map (DESIGN sections 1, 8).

A map's straight pipe lengths are uncertain (as-built drawings, tape errors); fittings are
standard parts and keep their size. :func:`truth_route` perturbs every straight piece's length by a
uniform fraction in ``[-length_error_frac, +length_error_frac]`` and compiles the result, so a
simulated sensor sees the truth geometry while the filter uses the map.

Pipe joints (:class:`JointLaying`, optional): a straight piece longer than one pipe length is laid
as pipe lengths of ``spacing_m``, the first joint at a seeded offset. The pipes touching the
piece's ends lie on its design line (the fittings and the route's start and end are where the map
has them, in direction); every other pipe's axis is tilted from it by a small random angle, so
the axis kinks at each joint (along a short arc of a few diameters' radius, which the plant can
follow). The deviations do not accumulate along the piece: it is laid to line and grade. A joint
is not a configuration: the truth route keeps the map's CT entries and ``config_index`` values.
The map stays smooth.

The two routes have the same pieces in the same order (a jointed straight is one piece of several
segments), so arc length maps piece by piece: within piece ``i``,
``s_map = S_map[i] + (s_truth - S_truth[i]) * L_map[i] / L_truth[i]`` (piecewise linear,
continuous, increasing). :class:`TruthWorld` gives both directions, vectorised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pipebot.core.geometry.route import Joint, PieceSpec, Route, compile_route

__all__ = ["JOINT_RADIUS_D", "JointLaying", "TruthWorld", "joint_kinks_rad", "piece_breaks",
           "truth_route"]

#: centreline radius of a joint's arc in pipe diameters: a joint is a kink at the bell, spread
#: over a short arc so that the plant, which holds the geometry over a step, follows it (at
#: 0.5 deg the arc is 8 mm long in a 300 mm pipe: a few plant steps at 0.3 m/s)
JOINT_RADIUS_D = 3.0


@dataclass(frozen=True)
class JointLaying:
    """How the truth world lays a straight piece: pipe lengths joined at small deflections.

    ``spacing_m``: the laying length of one pipe; ``deflection_rms_rad``: the root-mean-square
    angle between two neighbouring tilted pipes' axes (each tilted pipe's axis deviates from the
    design line by a normal angle of std ``deflection_rms_rad / 2`` about each transverse axis;
    a joint next to a pipe on the design line deflects by ``1/sqrt(2)`` of that);
    ``end_margin_m``: no joint closer than this to a piece's end (the mission's
    :data:`~pipebot.mission.scenario.JOINT_END_MARGIN_M`); ``radius_d``: the joint arc's radius in
    pipe diameters.
    """

    spacing_m: float
    deflection_rms_rad: float
    end_margin_m: float
    radius_d: float = JOINT_RADIUS_D

    def __post_init__(self):
        if not self.end_margin_m >= 0.0:
            raise ValueError(f"end_margin_m must be >= 0, got {self.end_margin_m}")
        if not self.spacing_m > 2 * self.end_margin_m:
            raise ValueError(f"spacing_m must be > {2 * self.end_margin_m} m, got {self.spacing_m}")
        if not 0.0 <= self.deflection_rms_rad <= math.radians(10.0):
            raise ValueError(f"deflection_rms_rad must be in [0, 10 deg], got {self.deflection_rms_rad}")
        if not self.radius_d > 0:
            raise ValueError(f"radius_d must be > 0, got {self.radius_d}")


@dataclass(frozen=True)
class TruthWorld:
    """The truth route beside the map's, and the arc-length mapping between them.

    ``map_breaks_m`` / ``truth_breaks_m`` are the arc lengths of the piece boundaries (segment
    starts and the route's end) on each route; they pair up one to one.
    """

    map_route: Route
    route: Route
    map_breaks_m: np.ndarray
    truth_breaks_m: np.ndarray
    length_factors: tuple[float, ...]
    #: truth arc lengths of the pipe joints (centres of their arcs), in order [m]
    joint_s_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    not_built: tuple[int, ...] = ()  # map pieces the pipe does not have (a map error)

    def map_to_truth_s(self, s_map_m) -> np.ndarray:
        """Truth arc length of map arc lengths (piecewise linear by piece; clamped to the route)."""
        return np.interp(s_map_m, self.map_breaks_m, self.truth_breaks_m)

    def truth_to_map_s(self, s_truth_m) -> np.ndarray:
        """Map arc length of truth arc lengths (the inverse of :meth:`map_to_truth_s`)."""
        return np.interp(s_truth_m, self.truth_breaks_m, self.map_breaks_m)


def piece_breaks(route: Route) -> np.ndarray:
    """Arc lengths of a route's piece starts (segments not ``within_piece``) and of its end:
    where map and truth pair up."""
    return np.array([g.s_start_m for g in route.segments if not g.within_piece] + [route.length_m])


def joint_kinks_rad(route: Route) -> np.ndarray:
    """The deflection angle of every pipe joint of a route (its joint arcs), in order [rad]."""
    return np.array([g.length_m * g.curvature_per_m for g in route.segments
                     if g.within_piece and g.kind == "arc"])


def _lay_joints(length_m: float, diameter_m: float, laying: JointLaying, rng) -> tuple[Joint, ...]:
    """The joints of one straight of truth length ``length_m`` (none if it is one pipe long)."""
    if not length_m > laying.spacing_m:
        return ()
    offset = float(rng.uniform(0.0, laying.spacing_m))
    at = offset + laying.spacing_m * np.arange(int(length_m // laying.spacing_m) + 2)
    at = at[(at >= laying.end_margin_m) & (at <= length_m - laying.end_margin_m)]
    if at.size == 0:
        return ()
    # pipes 1 .. n-1 tilted (pipe 0 and pipe n touch the piece's ends: on the design line)
    tilts = np.zeros((at.size, 2))
    tilts[:-1] = rng.normal(0.0, 0.5 * laying.deflection_rms_rad, size=(at.size - 1, 2))
    radius = laying.radius_d * diameter_m
    return tuple(Joint(float(a), float(t[0]), float(t[1]), radius) for a, t in zip(at, tilts, strict=True))


def truth_route(
    map_pieces,
    *,
    rng: np.random.Generator,
    length_error_frac: float,
    start_m=(0.0, 0.0, 0.0),
    start_tangent=(1.0, 0.0, 0.0),
    joints: JointLaying | None = None,
    joint_rng: np.random.Generator | None = None,
    not_built=frozenset(),
) -> TruthWorld:
    """Build the truth world from the map's pieces with per-piece length errors (and joints).

    Parameters
    ----------
    map_pieces : sequence of PieceSpec
        The map's resolved pieces (``Plan.pieces``).
    rng : numpy.random.Generator
        Source of the length errors (one uniform draw per straight piece, in order).
    length_error_frac : float
        Each straight's truth length is ``L * (1 + e)``, ``e ~ U[-frac, +frac]``; in [0, 0.5].
    start_m, start_tangent : 3-vectors
        Where the route starts and its first direction (those of the map; the defaults are those of
        an explicit route).
    joints : JointLaying, optional
        Lay every straight longer than ``joints.spacing_m`` (in truth length) as pipe lengths
        (module docstring); None: straights are one smooth pipe.
    joint_rng : numpy.random.Generator
        Source of the joints (needed with ``joints``): per jointed straight, in order, the first
        joint's offset (uniform in one spacing) and the tilted pipes' angles (normal).
    not_built : set of int
        Indices of map pieces (bends) the pipe does not have: a map error
        (``scenario.map_error``); the truth has a straight of the bend's arc length there, so the
        arc lengths still pair up piece by piece.

    Returns
    -------
    TruthWorld
    """
    if not 0.0 <= length_error_frac <= 0.5:
        raise ValueError(f"length_error_frac must be in [0, 0.5], got {length_error_frac}")
    pieces = list(map_pieces)
    if not pieces or not all(isinstance(p, PieceSpec) for p in pieces):
        raise ValueError("map_pieces must be a non-empty sequence of PieceSpec")
    map_route = compile_route(pieces, start_m=start_m, start_tangent=start_tangent)
    truth_pieces = []
    factors = []
    for j, p in enumerate(pieces):
        if j in not_built:
            if p.kind != "bend":
                raise ValueError(f"only a bend can be left out of the truth (piece {j} is a {p.kind})")
            truth_pieces.append(replace(p, kind="straight", length_m=map_route.segments[j].length_m,
                                        angle_rad=0.0, direction=None, turn_axis_local=None))
        elif p.kind == "straight":
            f = 1.0 + float(rng.uniform(-length_error_frac, length_error_frac))
            factors.append(f)
            truth_pieces.append(replace(p, length_m=p.length_m * f))
        else:
            truth_pieces.append(p)
    route = compile_route(truth_pieces, start_m=start_m, start_tangent=start_tangent)
    joint_s = np.zeros(0)
    if joints is not None:
        if joint_rng is None:
            raise ValueError("joints need a joint_rng")
        laid, at = [], []
        for p, g in zip(truth_pieces, route.segments, strict=False):  # an end piece has no segment
            if p.kind == "straight":
                js = _lay_joints(p.length_m, g.diameter_start_m, joints, joint_rng)
                at.extend(g.s_start_m + j.at_m for j in js)
                p = replace(p, joints=js)
            laid.append(p)
        truth_pieces = laid + truth_pieces[len(laid):]
        route = compile_route(truth_pieces, start_m=start_m, start_tangent=start_tangent)
        joint_s = np.array(at)
    mb, tb = piece_breaks(map_route), piece_breaks(route)
    if mb.size != tb.size:  # pragma: no cover - same pieces give the same segments
        raise ValueError("map and truth routes do not have the same pieces")
    return TruthWorld(map_route, route, mb, tb, tuple(factors), joint_s, tuple(sorted(not_built)))
