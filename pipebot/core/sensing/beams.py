"""Ultrasonic ranging against the 3-D pipe geometry: beam casting and the expected-range table.

Model (DESIGN section 6, paper Fig. 7)
-------------------------------------
The pipe's inside is a union of wall primitives built from the route (:func:`pipe_geometry`):

- a straight pipe or a concentric reducer is a tube (a cylinder or a cone frustum) between two
  end planes;
- an elbow is a section of a torus (centreline radius R, tube radius r) between two planes
  through its bend axis;
- a T-junction or cross passed along its run is the run tube plus a branch tube of the branch
  diameter leaving the middle of the body on ``branch_side``; one taken into its branch is the run
  tube continuing straight through plus the branch tube (the route's D/2 arc is the robot's path,
  not the wall);
- the route's end is a cap (a wall across the pipe) or an open end; the pipe behind the start,
  the run beyond a branch taken, and a branch not taken continue ``open_length_m`` and are open.

A beam is a cone of rays. A ray travels from the sensor until it leaves the pipe's inside, where
it meets a surface. **Echoes are specular**: the surface returns the pulse only if the ray meets
it within ``incidence_limit`` of its normal; otherwise the ray is lost (multipath is not
modelled). Consequences:

- the pipe's own wall, met at grazing angles by the cone's edge (a 7.5 deg ray from the axis of a
  14-in pipe reaches it 1.28 m ahead, at 82.5 deg from its normal), is no echo;
- an end cap returns its distance; an open end returns nothing;
- a concentric reducer's taper and a tee passed along its run give no *axial* echo; the branch
  of a tee returns an echo from its far wall to the rays of the cone that enter its opening
  (visible from a little beyond ``r / tan(half_cone)`` before the tee to the maximum range);
- shallow elbows (22.5 deg, 45 deg at R/D = 1) are seen through: the axial ray leaves the bend and
  meets the outlet pipe's wall at 90 deg - angle from its normal; a 90 deg elbow returns an echo
  from its outer wall to the rays that hug the inside of the turn (their incidence is down to
  ``asin((R - r)/(R + r))``: 30 deg at R/D = 1.5, 19.5 deg at R/D = 1), so the default incidence
  limit is 35 deg (see ``docs/localization.md``).

The reading of a beam is the shortest echo over the rays of its cone; no echo within the maximum
range reads the maximum range. The cone is searched, not just sampled (:class:`ConeSampling`): a
grid of rays (the axis, rings spaced evenly in angle and rings that meet the pipe's wall every
``ring_step_m``, ``n_azimuth`` rays on each) finds where echoes are; around the shortest ones the
azimuth is refined by Brent's method and the edges of the echoing rays along each azimuth by
bisection; and the rays that miss the incidence limit narrowly are followed by a pattern search, so
that a small patch of echoing rays between the grid's rays is found at every pose rather than at
some (the readings would flicker between an echo and none). Against a dense reference cone the
reading is then within ~2 mm (docs/localization.md). The expected range along the route is
precomputed on a grid of arc length (fine near every configuration, coarse on featureless
straights) by :func:`pipebot.core.sensing.range_table.range_table`.
"""


from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipebot.core.geometry.frames import route_frames
from pipebot.core.geometry.route import Route
from pipebot.core.sensing.walls import PipeGeometry, pipe_geometry

__all__ = ["Beam", "BeamSearch", "ConeSampling", "beam_poses", "cast_range", "cone_directions",
           "cone_rings", "pipe_radii", "sensor_rays"]


@dataclass(frozen=True)
class Beam:
    """One ranger's beam: mount pose on the robot, cone, limits and echo rule.

    ``mount_m`` is (x, y, z) in the robot frame (x along the pipe, y left, z up) from the robot's
    centre, which is at the route's arc length ``s``; yaw turns the beam toward +y, pitch toward
    +z. ``max_range_m`` is the geometric reach of the beam (the sensor model converts to readings).
    """

    name: str = "front"
    mount_m: tuple[float, float, float] = (0.15, 0.0, 0.0)
    yaw_rad: float = 0.0
    pitch_rad: float = 0.0
    half_cone_rad: float = math.radians(7.5)
    min_range_m: float = 0.02
    max_range_m: float = 4.0
    incidence_limit_rad: float = math.radians(35.0)

    def __post_init__(self):
        if not 0 < self.half_cone_rad < math.pi / 2:
            raise ValueError(f"half_cone_rad must be in (0, pi/2), got {self.half_cone_rad}")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise ValueError(
                f"ranges must satisfy 0 <= min_range_m < max_range_m, got {self.min_range_m}, "
                f"{self.max_range_m}"
            )
        if not 0 < self.incidence_limit_rad < math.pi / 2:
            raise ValueError(f"incidence_limit_rad must be in (0, pi/2), got {self.incidence_limit_rad}")

    @classmethod
    def from_config(cls, cfg, *, range_scale: float = 1.0) -> Beam:
        """A beam from a mission ``Ultrasonic`` model.

        ``range_scale`` is geometric metres per reported metre (speed of sound of the medium over
        the one the sensor assumes, see :class:`pipebot.core.sensors.RangerModel`).
        """
        return cls(
            name=cfg.name,
            mount_m=(cfg.mount_x_m, cfg.mount_y_m, cfg.mount_z_m),
            yaw_rad=math.radians(cfg.mount_yaw_deg),
            pitch_rad=math.radians(cfg.mount_pitch_deg),
            half_cone_rad=math.radians(0.5 * cfg.cone_deg),
            min_range_m=cfg.min_range_m * range_scale,
            max_range_m=cfg.max_range_m * range_scale,
            incidence_limit_rad=math.radians(cfg.incidence_limit_deg),
        )

    @property
    def axis_local(self) -> np.ndarray:
        """Beam axis in the robot frame (t, l, u)."""
        cp = math.cos(self.pitch_rad)
        return np.array([cp * math.cos(self.yaw_rad), cp * math.sin(self.yaw_rad), math.sin(self.pitch_rad)])


    @property
    def axisymmetric(self) -> bool:
        """Whether the beam is a cone about the robot's x axis (a rotation about it changes nothing)."""
        return (self.mount_m[1] == 0.0 and self.mount_m[2] == 0.0 and self.yaw_rad == 0.0
                and self.pitch_rad == 0.0)

    @property
    def basis_local(self) -> np.ndarray:
        """Rows: the beam's axis and the directions of azimuth 0 and 90 deg, in the robot frame."""
        axis = self.axis_local
        ref = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(ref, axis)
        e1 /= np.linalg.norm(e1)
        return np.array([axis, e1, np.cross(axis, e1)])


@dataclass(frozen=True)
class ConeSampling:
    """How the beam's cone is searched for its shortest echo (see the module docstring).

    ``n_azimuth`` rays on each ring of :func:`cone_rings` (``n_uniform_rings``, ``ring_step_m``)
    form the grid; with ``refine``, the ``n_seeds`` shortest column minima of the grid are refined
    in azimuth (Brent, to ``tol_azimuth_rad``, at most ``max_evaluations``) with the edges of the
    echoing rays located by ``n_bisections`` bisections, and the ``n_seeds`` rays that miss the
    incidence limit by less than ``near_miss_deg`` start a pattern search for echoing rays. The
    search follows echoes up to ``search_beyond_m`` beyond the maximum range, so that the few rays
    whose echo just comes within range (where it first appears) are found from their neighbours;
    the reading keeps only echoes within range.
    """

    n_azimuth: int = 16
    n_uniform_rings: int = 4
    ring_step_m: float = 0.1
    refine: bool = True
    n_seeds: int = 3
    n_bisections: int = 8
    tol_azimuth_rad: float = 2e-3
    max_evaluations: int = 12
    near_miss_deg: float = 12.0
    search_beyond_m: float = 0.25

    def __post_init__(self):
        if self.n_azimuth < 1 or self.n_uniform_rings < 1:
            raise ValueError("n_azimuth and n_uniform_rings must be >= 1")
        if self.ring_step_m <= 0:
            raise ValueError(f"ring_step_m must be > 0, got {self.ring_step_m}")
        if self.n_seeds < 1 or self.n_bisections < 0 or self.max_evaluations < 1:
            raise ValueError("n_seeds and max_evaluations must be >= 1, n_bisections >= 0")
        if not self.tol_azimuth_rad > 0 or self.near_miss_deg < 0 or self.search_beyond_m < 0:
            raise ValueError("tol_azimuth_rad must be > 0, near_miss_deg and search_beyond_m >= 0")


# --------------------------------------------------------------------------------------------
# Rays


def cone_rings(beam: Beam, pipe_radii_m=(), *, n_uniform_rings: int = 4,
               ring_step_m: float = 0.1) -> np.ndarray:
    """Angles from the beam's axis of the cone's rings, ascending, the first 0 (the axis).

    ``n_uniform_rings`` evenly spaced in angle up to the half-cone, plus, for each pipe radius
    ``r`` given, the angles ``atan(r / d)`` for ``d`` from ``r / tan(half_cone)`` to the maximum
    range in steps of ``ring_step_m`` (so that rays meet the wall of a pipe of that radius every
    ``ring_step_m``).
    """
    if n_uniform_rings < 1:
        raise ValueError("n_uniform_rings must be >= 1")
    if ring_step_m <= 0:
        raise ValueError(f"ring_step_m must be > 0, got {ring_step_m}")
    half = beam.half_cone_rad
    rings = list(np.linspace(0.0, half, n_uniform_rings + 1))
    for r in pipe_radii_m:
        d0 = r / math.tan(half)
        d = np.arange(d0 + ring_step_m, beam.max_range_m + ring_step_m, ring_step_m)
        rings.extend(np.arctan(r / d))
    return np.unique(np.round(np.asarray(rings), 12))


def cone_directions(
    beam: Beam,
    pipe_radii_m=(),
    *,
    n_azimuth: int = 8,
    n_uniform_rings: int = 4,
    ring_step_m: float = 0.1,
) -> np.ndarray:
    """Unit ray directions of the beam's cone in the robot frame, shape (n_rays, 3); row 0 is the axis.

    The rings of :func:`cone_rings` (the axis apart), ``n_azimuth`` rays on each: the grid that
    :class:`ConeSampling` starts from, as plain directions.
    """
    if n_azimuth < 1:
        raise ValueError("n_azimuth and n_uniform_rings must be >= 1")
    rings = cone_rings(beam, pipe_radii_m, n_uniform_rings=n_uniform_rings,
                       ring_step_m=ring_step_m)[1:]
    axis, e1, e2 = beam.basis_local
    phi = 2.0 * np.pi * np.arange(n_azimuth) / n_azimuth
    b = rings[:, None]
    dirs = (np.cos(b)[..., None] * axis
            + np.sin(b)[..., None] * (np.cos(phi)[None, :, None] * e1 + np.sin(phi)[None, :, None] * e2))
    return np.vstack([axis[None, :], dirs.reshape(-1, 3)])


def sensor_rays(route: Route, beam: Beam, s_m, directions_local: np.ndarray):
    """Origins (n, 3) and ray directions (n, n_rays, 3) of the beam at robot arc lengths ``s_m``."""
    return _mounted(route, beam, s_m, directions_local)


def beam_poses(route: Route, beam: Beam, s_m) -> tuple[np.ndarray, np.ndarray]:
    """Sensor origins (n, 3) and beam frames (n, 3, 3) at robot arc lengths ``s_m``: each frame's
    rows are :attr:`Beam.basis_local` in world coordinates."""
    origin, frames = _mounted(route, beam, np.atleast_1d(np.asarray(s_m, dtype=float)), beam.basis_local)
    return np.ascontiguousarray(origin), np.ascontiguousarray(frames)


def _mounted(route: Route, beam: Beam, s_m, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The sensor's origin (n, 3) at robot arc lengths ``s_m`` and the vectors ``local`` (m, 3),
    given in the robot's frame (x along the pipe, y left, z up), in the world (n, m, 3)."""
    pos, t, lft, u = route_frames(route, s_m)
    mx, my, mz = beam.mount_m
    origin = pos + mx * t + my * lft + mz * u
    world = (local[None, :, 0:1] * t[:, None, :] + local[None, :, 1:2] * lft[:, None, :]
             + local[None, :, 2:3] * u[:, None, :])
    return origin, world


def pipe_radii(route: Route) -> list[float]:
    radii = set()
    for g in route.segments:
        radii.add(round(0.5 * g.diameter_start_m, 6))
        radii.add(round(0.5 * g.diameter_end_m, 6))
    return sorted(radii)


def _reading(beam: Beam, raw: np.ndarray) -> np.ndarray:
    """Shortest echo -> reading: clipped to the limits, no echo reads the maximum range."""
    r = np.where(np.isfinite(raw), np.maximum(raw, beam.min_range_m), beam.max_range_m)
    return np.minimum(r, beam.max_range_m)


def cast_range(route: Route, beam: Beam, s_m, *, geometry: PipeGeometry | None = None,
               directions_local: np.ndarray | None = None, chunk: int = 64,
               sampling: ConeSampling | None = None, rings: np.ndarray | None = None) -> np.ndarray:
    """Noiseless range of ``beam`` at robot arc lengths ``s_m`` by direct casting.

    The shortest echo over the beam's cone (searched as ``sampling`` says, default
    :class:`ConeSampling`; over exactly the rays ``directions_local`` (robot frame) when those are
    given), clipped below at the minimum range; ``max_range_m`` where no ray returns an echo (the
    sensor's "no echo" reading). Geometric metres. ``rings`` overrides the grid's rings (default
    :func:`cone_rings` for the route's narrowest pipe, as :func:`range_table` uses). ``chunk`` is
    kept for compatibility (unused).
    """
    if geometry is None:
        geometry = pipe_geometry(route, open_length_m=beam.max_range_m + 2.0)
    s = np.atleast_1d(np.asarray(s_m, dtype=float))
    if directions_local is not None:
        from pipebot.core.sensing import casting, rays

        origins, frames = beam_poses(route, beam, s)
        rows, kinds = geometry.packed
        scr = rays.scratch(len(geometry.primitives))
        cos_lim = math.cos(beam.incidence_limit_rad)
        out = np.empty(s.size)
        comps = np.ascontiguousarray(np.asarray(directions_local, dtype=float) @ beam.basis_local.T)
        casting.cone_min_kernel(rows, kinds, origins, frames, comps, beam.max_range_m, cos_lim, out,
                                *scr)
        return _reading(beam, out)
    return _cast(route, beam, s, geometry, sampling, rings)[0]


def _cast(route, beam, s, geometry, sampling, rings, spin=None):
    """:func:`cast_range` by the search, and how far the robot is from a change of each
    reading's cause (metres; see :func:`casting.beam_min_kernel`). ``spin``: the rate (rad/m) at
    which the robot's frame may turn near each pose (default: the route's curvature there)."""
    return BeamSearch(beam, sampling, route if rings is None else None, rings).cast(
        route, geometry, s, spin)


class BeamSearch:
    """One beam's cone search, set up once (its grid of rays and its scratch arrays) and cast at
    any number of poses (:func:`cast_range` builds one per call)."""

    def __init__(self, beam: Beam, sampling: ConeSampling | None = None, route: Route | None = None,
                 rings: np.ndarray | None = None):
        from pipebot.core.sensing import casting

        self.beam = beam
        self.sampling = ConeSampling() if sampling is None else sampling
        if rings is None:
            # the narrowest pipe's rings: they meet every wider pipe's wall too, less far apart
            rings = cone_rings(beam, pipe_radii(route)[:1] if route is not None else (),
                               n_uniform_rings=self.sampling.n_uniform_rings,
                               ring_step_m=self.sampling.ring_step_m)
        self.rings = np.ascontiguousarray(rings, dtype=float)
        self._grid = _grid(self.rings, self.sampling.n_azimuth)
        self._scratch = casting.beam_scratch(self.rings.size, self.sampling)
        self._cos_lim = math.cos(beam.incidence_limit_rad)
        self._near_margin = self._cos_lim - math.cos(beam.incidence_limit_rad
                                                     + math.radians(self.sampling.near_miss_deg))
        self._lever = float(np.linalg.norm(beam.mount_m))
        self._geometry = None
        self._geo_scratch = None

    def cast(self, route: Route, geometry: PipeGeometry, s_m, spin=None):
        """(readings, travel): readings at ``s_m`` (geometric metres) and how far (m) the robot
        is there from a new patch of echoing rays (:func:`casting.beam_min_kernel`)."""
        from pipebot.core.sensing import casting, rays

        s = np.atleast_1d(np.asarray(s_m, dtype=float))
        if geometry is not self._geometry:
            self._geometry = geometry
            self._geo_scratch = rays.scratch(len(geometry.primitives))
        beam, smp = self.beam, self.sampling
        origins, frames = beam_poses(route, beam, s)
        out = np.empty(s.size)
        near = np.empty(s.size)
        reach = beam.max_range_m + (smp.search_beyond_m if smp.refine else 0.0)
        motion = np.ascontiguousarray(route.tangent(s).reshape(-1, 3))
        if spin is None:
            spin = np.abs(np.asarray(route.curvature(s), dtype=float).reshape(-1))
        casting.beam_min_kernel(geometry.packed, self._geo_scratch, origins, frames, *self._grid,
                                beam.half_cone_rad, reach, beam.max_range_m, self._cos_lim,
                                smp.refine, self._near_margin, smp.n_seeds, smp.n_bisections,
                                smp.tol_azimuth_rad, smp.max_evaluations, motion,
                                np.ascontiguousarray(spin, dtype=float), self._lever, out, near,
                                *self._scratch)
        out[out > beam.max_range_m] = np.inf
        return _reading(beam, out), near


def _grid(rings: np.ndarray, n_azimuth: int):
    """The grid's rings, their rays' components (nr, n_azimuth, 3) in the beam frame, n_azimuth."""
    phi = 2.0 * np.pi * np.arange(n_azimuth) / n_azimuth
    nr = rings.size
    comps = np.empty((nr, n_azimuth, 3))
    comps[:, :, 0] = np.cos(rings)[:, None]
    comps[:, :, 1] = np.sin(rings)[:, None] * np.cos(phi)[None, :]
    comps[:, :, 2] = np.sin(rings)[:, None] * np.sin(phi)[None, :]
    return np.ascontiguousarray(rings, dtype=float), comps, n_azimuth
