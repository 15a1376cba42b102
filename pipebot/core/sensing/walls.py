"""The pipe's inside as wall primitives, and rays cast against them (DESIGN section 6).

The inside is a union of primitives built from the route (:func:`pipe_geometry`): a tube (cylinder
or cone frustum) between two end planes for a straight pipe or a reducer, a section of a torus
between two planes through its bend axis for an elbow, branch tubes at tees and crosses, open pipe
behind the start, beyond an open end and beyond what is not taken. A ray travels until it leaves the inside
(:func:`cast_rays`); where it meets a surface, the echo is specular: returned only within the
incidence limit of the surface's normal (:mod:`pipebot.core.sensing.beams` has the whole model).
The casting itself is compiled (:mod:`pipebot.core.sensing.rays`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pipebot.core.geometry.route import ConfigType, Route

FACE_OPEN = 0  # the pipe continues beyond (or the route's open end): no echo
FACE_CAP = 1  # a wall across the pipe (end cap)
FACE_JOINT = 2  # shared with the next primitive; reached only at a kink (mitre), treated as wall



@dataclass(frozen=True)
class Tube:
    """A straight tube from ``start_m`` along unit ``axis``: cylinder or cone frustum."""

    start_m: np.ndarray
    axis: np.ndarray
    length_m: float
    radius_start_m: float
    radius_end_m: float
    start_face: int
    end_face: int
    label: str = ""

    @property
    def bound(self) -> tuple[np.ndarray, float]:
        centre = self.start_m + 0.5 * self.length_m * self.axis
        return centre, 0.5 * self.length_m + max(self.radius_start_m, self.radius_end_m)


@dataclass(frozen=True)
class Torus:
    """An elbow: the torus section of centreline radius ``bend_radius_m`` over ``angle_rad``.

    ``centre_m`` is the bend centre; ``e1`` points from it to the centreline's start, ``e2`` is the
    start tangent, ``e3 = e1 x e2`` the bend axis.
    """

    centre_m: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    e3: np.ndarray
    bend_radius_m: float
    radius_m: float
    angle_rad: float
    start_face: int
    end_face: int
    label: str = ""

    @property
    def end_normal(self) -> np.ndarray:
        """Normal of the end plane pointing into the section."""
        return math.sin(self.angle_rad) * self.e1 - math.cos(self.angle_rad) * self.e2

    @property
    def bound(self) -> tuple[np.ndarray, float]:
        return self.centre_m, self.bend_radius_m + self.radius_m


@dataclass(frozen=True)
class PipeGeometry:
    """The inside of the pipe along a route: a union of :class:`Tube` and :class:`Torus`."""

    primitives: tuple
    _bounds: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        c = np.array([p.bound[0] for p in self.primitives])
        r = np.array([p.bound[1] for p in self.primitives])
        self._bounds.update(centre=c, radius=r)

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """The primitives as the compiled kernels read them (:func:`rays.pack`), built once."""
        if "packed" not in self._bounds:
            from pipebot.core.sensing.rays import pack

            self._bounds["packed"] = pack(self)
        return self._bounds["packed"]

    def near(self, centre_m: np.ndarray, radius_m: float) -> list[int]:
        """Indexes of the primitives whose bounding sphere meets the sphere given."""
        d = np.linalg.norm(self._bounds["centre"] - centre_m, axis=1)
        return [int(i) for i in np.flatnonzero(d <= self._bounds["radius"] + radius_m)]

    def ahead(self, origins_m: np.ndarray, axes: np.ndarray, reach_m: float,
              cos_half_cone: float) -> list[int]:
        """Primitives that some ray of a cone (unit ``axes``, half-angle with cosine
        ``cos_half_cone``) from some of ``origins_m`` can reach within ``reach_m``.

        A bounding sphere is skipped when it lies beyond reach of every origin, or entirely
        behind the plane through every origin normal to its beam axis (rays of a cone narrower
        than a half-space all go forward of that plane).
        """
        c, r = self._bounds["centre"], self._bounds["radius"]
        rel = c[:, None, :] - origins_m[None, :, :]
        dist = np.linalg.norm(rel, axis=2)
        along = np.einsum("poj,oj->po", rel, axes)
        reachable = dist <= r[:, None] + reach_m
        if cos_half_cone > 0:
            reachable &= along >= -r[:, None]
        return [int(i) for i in np.flatnonzero(reachable.any(axis=1))]


# --------------------------------------------------------------------------------------------
# Geometry from a route


def _side_vector(side: str, left: np.ndarray, up: np.ndarray) -> np.ndarray:
    return {"left": left, "right": -left, "up": up, "down": -up}[side]


def pipe_geometry(route: Route, *, open_length_m: float = 20.0) -> PipeGeometry:
    """Wall primitives of the pipe along ``route`` (see the module docstring).

    Parameters
    ----------
    route : Route
        The compiled route (map or truth).
    open_length_m : float
        Length of the open pipe continuing behind the start, beyond a tee's run when its branch is
        taken, and along a branch not taken; longer than any beam's reach.
    """
    if open_length_m <= 0:
        raise ValueError(f"open_length_m must be > 0, got {open_length_m}")
    ct = {e.index: e for e in route.ct}
    end = route.ct[-1] if route.ct and route.ct[-1].type is ConfigType.END else None
    # a cap closes the pipe; an open end joins the pipe beyond it (appended below)
    end_face = FACE_CAP if end is not None and end.end_kind == "cap" else (
        FACE_JOINT if end is not None and end.end_kind == "open" else FACE_OPEN)
    prims: list = []
    segs = route.segments
    n = len(segs)
    for j, g in enumerate(segs):
        start_face = FACE_OPEN if j == 0 else FACE_JOINT
        last_face = end_face if j == n - 1 else FACE_JOINT
        entry = ct.get(g.config_index)
        r0, r1 = 0.5 * g.diameter_start_m, 0.5 * g.diameter_end_m
        if j == 0:
            # The pipe continues behind the insertion point.
            prims.append(Tube(g.start_m - open_length_m * g.tangent, g.tangent.copy(), open_length_m,
                              r0, r0, FACE_OPEN, FACE_JOINT, "behind start"))
            start_face = FACE_JOINT
        if g.kind == "straight":
            prims.append(Tube(g.start_m, g.tangent, g.length_m, r0, r1, start_face, last_face, g.path))
            if entry is not None and entry.type in (ConfigType.TEE, ConfigType.CROSS):
                centre = g.start_m + 0.5 * g.length_m * g.tangent
                for side in (entry.branch_side or "left").split("+"):
                    axis = _side_vector(side, g.left, g.up)
                    prims.append(Tube(centre, axis, open_length_m, 0.5 * g.length_m, 0.5 * g.length_m,
                                      FACE_JOINT, FACE_OPEN, g.path + f" branch {side}"))
            continue
        # An arc: an elbow, or the path of a turn into a tee's or cross's branch.
        if entry is not None and entry.type in (ConfigType.TEE, ConfigType.CROSS):
            d_run = entry.diameter_m
            prims.append(Tube(g.start_m, g.tangent, open_length_m, 0.5 * d_run, 0.5 * d_run,
                              start_face, FACE_OPEN, g.path + " run"))
            centre = g.start_m + 0.5 * d_run * g.tangent
            rb = 0.5 * entry.diameter_after_m
            prims.append(Tube(centre, g.normal, 0.5 * d_run, rb, rb, FACE_JOINT, last_face,
                              g.path + " branch"))
            taken = entry.direction
            for side in (entry.branch_side or taken or "left").split("+"):
                if side == taken:
                    continue
                axis = _side_vector(side, g.left, g.up)
                prims.append(Tube(centre, axis, open_length_m, rb, rb, FACE_JOINT, FACE_OPEN,
                                  g.path + f" branch {side}"))
            continue
        radius = g.radius_m
        prims.append(Torus(g.start_m + radius * g.normal, -g.normal, g.tangent.copy(),
                           np.cross(-g.normal, g.tangent), radius, r0, g.length_m / radius,
                           start_face, last_face, g.path))
    if n and end is not None and end.end_kind == "open":
        # An open end is where the route stops, not the pipe: it goes on beyond (no echo, and a
        # ranger reaching past the end is still inside it).
        g = segs[-1]
        p_end = np.ravel(route.position(route.length_m))
        t_end = np.ravel(route.tangent(route.length_m))
        r_end = 0.5 * g.diameter_end_m
        prims.append(Tube(p_end, t_end, open_length_m, r_end, r_end, FACE_JOINT, FACE_OPEN,
                          "beyond open end"))
    return PipeGeometry(tuple(prims))


def cast_rays(geometry: PipeGeometry, origins: np.ndarray, directions: np.ndarray, reach_m: float,
              incidence_limit_rad: float, *, candidates: list[int] | None = None):
    """Distance to the first echo of each ray, or ``inf`` where it returns none.

    Parameters
    ----------
    geometry : PipeGeometry
        The pipe's inside.
    origins, directions : (M, 3) arrays
        Ray origins (inside the pipe) and unit directions.
    reach_m : float
        Rays are followed this far.
    incidence_limit_rad : float
        Specular echo rule: the ray must meet the surface within this angle of its normal.
    candidates : list of int, optional
        Primitives to test (default: those within reach of the origins).

    Returns
    -------
    distance_m : (M,) array
        Path length to the echoing surface; ``inf`` for no echo within reach; ``0`` for an origin
        outside the pipe.
    """
    from pipebot.core.sensing.rays import cast_rays_kernel, scratch

    o = np.ascontiguousarray(origins, dtype=float).reshape(-1, 3)
    d = np.ascontiguousarray(directions, dtype=float).reshape(-1, 3)
    m = o.shape[0]
    if candidates is None:
        centre = o.mean(axis=0) if m else np.zeros(3)
        spread = float(np.max(np.linalg.norm(o - centre, axis=1))) if m else 0.0
        candidates = geometry.near(centre, spread + reach_m)
    out = np.zeros(m)
    if not len(candidates) or not m:
        return out
    rows, kinds = geometry.packed
    _, fs, iw = scratch(len(geometry.primitives))
    cast_rays_kernel(rows, kinds, np.asarray(candidates, dtype=np.int64), o, d, float(reach_m),
                     math.cos(incidence_limit_rad), out, fs, iw)
    return out
