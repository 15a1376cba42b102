"""Route compilation: pieces -> 3-D centreline (straights and circular arcs) and the CT array.

The robot's frame is (t, l, u): t along the pipe, l to its left, u up, with ``t x l = u`` and no
roll (paper Sec. II-A: "the rotation around x-axis is zero"). A left turn is a rotation of the
frame by +angle about u, an up turn by -angle about l.

Fitting geometry
----------------
- Elbow: circular arc of centreline radius ``R = radius_d * D`` and angle ``theta``; arc length
  ``R * theta``; its tangent points lie ``R tan(theta / 2)`` from the intersection of the axes.
- T-junction or cross, run: a straight body as long as the branch diameter; the branch opening is
  on ``branch_side`` along that body.
- T-junction or cross, branch: a 90 degree turn around the sharp corner, modelled as an arc of
  centreline radius ``D / 2`` (DESIGN section 4: "R_b ~ r").
- Reducer: a straight taper from the current to the new diameter.
- End: a cap (a wall) or an open end, length zero.
- Pipe joints (truth world only, :mod:`pipebot.core.geometry.world`): a straight piece laid as
  several pipe lengths whose axes deviate slightly from the piece's design line; at each joint the
  axis turns to the next pipe's along a short arc (:class:`Joint`). The segments after a piece's
  first one are marked ``within_piece``; a joint is not a configuration (no CT entry).

The CT array (paper Eq. 6, Fig. 6) has one entry per non-straight configuration in route order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from pipebot.core.geometry.frames import carry_frame, frame_from_tangent, rotate, unit
from pipebot.errors import Issue, PlanningError


class ConfigType(str, Enum):
    """Configuration types of the CT array; :attr:`code` is the firmware map's (docs/firmware-map.md)."""

    BEND = "bend"
    TEE = "tee"
    CROSS = "cross"
    REDUCER = "reducer"
    END = "end"

    @property
    def code(self) -> int:
        return CONFIG_TYPE_CODES[self.value]


class Action(str, Enum):
    """What the robot does at a configuration; :attr:`code` is the firmware map's."""

    STRAIGHT = "straight"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    TURN_UP = "turn_up"
    TURN_DOWN = "turn_down"
    STOP = "stop"

    @property
    def code(self) -> int:
        return ACTION_CODES[self.value]

    @property
    def is_turn(self) -> bool:
        return self.value.startswith("turn")


#: the firmware map's integer codes (the one table; :mod:`pipebot.io.firmware` writes them)
CONFIG_TYPE_CODES = {"bend": 1, "tee": 2, "cross": 3, "reducer": 4, "end": 5}
ACTION_CODES = {"straight": 0, "turn_left": 1, "turn_right": 2, "turn_up": 3, "turn_down": 4, "stop": 5}
END_KIND_CODES = {"none": 0, "cap": 1, "open": 2}
_SIDES = ("left", "right", "up", "down")


@dataclass(frozen=True)
class Joint:
    """A joint between two pipe lengths of a straight piece (truth world only).

    Centred ``at_m`` from the piece's start, the pipe's axis turns along an arc of centreline
    radius ``radius_m`` to the direction ``t0 + tan(tilt_l) l0 + tan(tilt_u) u0`` of the piece's
    start frame (t0, l0, u0): the next pipe's axis, tilted from the design line. The piece's last
    joint has tilt (0, 0): the piece ends on its design line, in its design frame.
    """

    at_m: float
    tilt_l_rad: float
    tilt_u_rad: float
    radius_m: float


@dataclass(frozen=True)
class PieceSpec:
    """One piece of a resolved route, before geometry (both mission forms produce these).

    ``turn_axis_local`` is the rotation axis of a turn in the (t, l, u) frame at the piece's
    start, for turns that are not purely left/right/up/down (graph form); otherwise None.
    """

    kind: str  # straight | bend | tee | cross | reducer | end
    path: str
    length_m: float = 0.0
    diameter_m: float | None = None
    slope_rad: float | None = None
    material: str | None = None
    flow_m_per_s: float | None = None
    angle_rad: float = 0.0
    radius_d: float = 1.5
    direction: str | None = None
    exit: str | None = None
    branch_side: str | None = None
    branch_diameter_m: float | None = None
    end_kind: str = "cap"
    turn_axis_local: tuple[float, float, float] | None = None
    tangent_world: tuple[float, float, float] | None = None
    joints: tuple[Joint, ...] = ()  # a straight laid as pipe lengths (truth world only)


@dataclass(frozen=True)
class Segment:
    """One geometric element of the centreline: a straight (curvature 0) or a circular arc."""

    index: int
    kind: str  # straight | arc
    s_start_m: float
    length_m: float
    start_m: np.ndarray
    tangent: np.ndarray
    left: np.ndarray
    up: np.ndarray
    normal: np.ndarray  # direction the arc turns toward (zero for a straight)
    curvature_per_m: float
    diameter_start_m: float
    diameter_end_m: float
    material: str
    flow_m_per_s: float
    path: str
    config_index: int  # CT index this segment belongs to, -1 for plain pipe
    within_piece: bool = False  # continues the previous segment's piece (a pipe joint, the pipe after)

    @property
    def s_end_m(self) -> float:
        return self.s_start_m + self.length_m

    @property
    def radius_m(self) -> float:
        return math.inf if self.curvature_per_m == 0 else 1.0 / self.curvature_per_m


@dataclass(frozen=True, kw_only=True)
class CTEntry:
    """One entry of the CT array (paper Eq. 6): a non-straight configuration and what to do there.

    ``index`` is 0-based (the firmware's and JSON's); text calls entry ``index`` "CT<index + 1>",
    the paper's CT1 ... CTn (:attr:`label`).
    """

    index: int
    type: ConfigType
    action: Action
    s_m: float
    diameter_m: float
    diameter_after_m: float
    path: str
    angle_deg: float = 0.0
    direction: str | None = None
    length_m: float = 0.0
    radius_m: float | None = None
    branch_side: str | None = None
    end_kind: str | None = None
    axis_lu: tuple[float, float] | None = None  # a turn: the direction it turns toward in (l, u)

    @property
    def label(self) -> str:
        """``CT<n>``, the paper's 1-based name of the entry."""
        return f"CT{self.index + 1}"

    def as_dict(self) -> dict:
        return {
            "index": self.index,
            "type": self.type.value,
            "action": self.action.value,
            "angle_deg": round(self.angle_deg, 6),
            "direction": self.direction,
            "s_m": round(self.s_m, 6),
            "length_m": round(self.length_m, 6),
            "radius_m": None if self.radius_m is None else round(self.radius_m, 6),
            "diameter_m": round(self.diameter_m, 6),
            "diameter_after_m": round(self.diameter_after_m, 6),
            "branch_side": self.branch_side,
            "end_kind": self.end_kind,
        }


@dataclass(frozen=True)
class Route:
    """A compiled route: centreline segments, the CT array, and vectorised look-ups along s."""

    segments: tuple[Segment, ...]
    ct: tuple[CTEntry, ...]
    warnings: tuple[Issue, ...] = ()
    _arrays: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        seg = self.segments
        self._arrays.update(
            s0=np.array([g.s_start_m for g in seg]),
            length=np.array([g.length_m for g in seg]),
            p0=np.array([g.start_m for g in seg]),
            t0=np.array([g.tangent for g in seg]),
            n0=np.array([g.normal for g in seg]),
            l0=np.array([g.left for g in seg]),
            u0=np.array([g.up for g in seg]),
            k=np.array([g.curvature_per_m for g in seg]),
            d0=np.array([g.diameter_start_m for g in seg]),
            d1=np.array([g.diameter_end_m for g in seg]),
            flow=np.array([g.flow_m_per_s for g in seg]),
        )
        a = self._arrays
        a["b0"] = np.cross(a["t0"], a["n0"])  # each arc's bend axis (frames.route_frames)

    @property
    def length_m(self) -> float:
        last = self.segments[-1]
        return last.s_start_m + last.length_m

    def segment_index(self, s_m: np.ndarray | float) -> np.ndarray:
        """Index of the segment holding each arc length (clipped to the route)."""
        s0 = self._arrays["s0"]
        idx = np.searchsorted(s0, np.asarray(s_m, dtype=float), side="right") - 1
        return np.clip(idx, 0, len(s0) - 1)

    def _local(self, s_m):
        s = np.clip(np.asarray(s_m, dtype=float), 0.0, self.length_m)
        i = self.segment_index(s)
        return s, i, s - self._arrays["s0"][i]

    def position(self, s_m: np.ndarray | float) -> np.ndarray:
        """Centreline point(s) at arc length ``s_m`` [m]; shape (..., 3)."""
        s, i, sig = self._local(s_m)
        a = self._arrays
        k = a["k"][i]
        along = sig * np.sinc(k * sig / np.pi)  # sin(k s)/k, exact at k = 0
        across = 0.5 * k * sig**2 * np.sinc(k * sig / (2 * np.pi)) ** 2  # (1 - cos(k s))/k
        return a["p0"][i] + along[..., None] * a["t0"][i] + across[..., None] * a["n0"][i]

    def tangent(self, s_m: np.ndarray | float) -> np.ndarray:
        """Unit tangent(s) at arc length ``s_m``; shape (..., 3)."""
        s, i, sig = self._local(s_m)
        a = self._arrays
        ang = a["k"][i] * sig
        return np.cos(ang)[..., None] * a["t0"][i] + np.sin(ang)[..., None] * a["n0"][i]

    def curvature(self, s_m: np.ndarray | float) -> np.ndarray:
        """Centreline curvature 1/R [1/m] at ``s_m`` (0 on straights)."""
        _, i, _ = self._local(s_m)
        return self._arrays["k"][i]

    def diameter(self, s_m: np.ndarray | float) -> np.ndarray:
        """Inner pipe diameter [m] at ``s_m`` (linear along reducer tapers)."""
        _, i, sig = self._local(s_m)
        a = self._arrays
        frac = np.where(a["length"][i] > 0, sig / np.maximum(a["length"][i], 1e-12), 0.0)
        return a["d0"][i] + (a["d1"][i] - a["d0"][i]) * frac

    def slope_rad(self, s_m: np.ndarray | float) -> np.ndarray:
        """Inclination of the pipe axis to the horizontal [rad] at ``s_m``."""
        return np.arcsin(np.clip(self.tangent(s_m)[..., 2], -1.0, 1.0))

    def flow_m_per_s(self, s_m: np.ndarray | float) -> np.ndarray:
        """Water velocity along the route direction [m/s] at ``s_m``."""
        _, i, _ = self._local(s_m)
        return self._arrays["flow"][i]

    def next_config(self, s_m: float) -> CTEntry | None:
        """The first CT entry whose entry point lies at or after ``s_m``."""
        for e in self.ct:
            if e.s_m >= s_m:
                return e
        return None


def _turn_axis(direction: str, t, left, up) -> tuple[np.ndarray, float]:
    """Rotation axis and sign for a turn toward ``direction`` in the (t, l, u) frame."""
    if direction == "left":
        return up, 1.0
    if direction == "right":
        return up, -1.0
    if direction == "up":
        return left, -1.0
    if direction == "down":
        return left, 1.0
    raise ValueError(f"unknown direction {direction!r}")


class _Builder:
    """Accumulates segments and CT entries while walking the pieces."""

    def __init__(self, start_m, tangent):
        self.p = np.asarray(start_m, dtype=float)
        self.t, self.l, self.u = frame_from_tangent(tangent)
        self.s = 0.0
        self.segments: list[Segment] = []
        self.ct: list[CTEntry] = []
        self.diameter: float | None = None
        self.material = "pvc"
        self.flow = 0.0

    def add_straight(self, length_m, path, config_index=-1, diameter_end=None, within_piece=False):
        d0 = self.diameter
        d1 = d0 if diameter_end is None else diameter_end
        self.segments.append(
            Segment(len(self.segments), "straight", self.s, length_m, self.p.copy(), self.t.copy(),
                    self.l.copy(), self.u.copy(), np.zeros(3), 0.0, d0, d1, self.material,
                    self.flow, path, config_index, within_piece)
        )
        self.p = self.p + length_m * self.t
        self.s += length_m
        self.diameter = d1

    def add_arc(self, radius_m, angle_rad, axis, path, config_index, within_piece=False):
        normal = unit(np.cross(axis, self.t))
        length = radius_m * angle_rad
        self.segments.append(
            Segment(len(self.segments), "arc", self.s, length, self.p.copy(), self.t.copy(),
                    self.l.copy(), self.u.copy(), normal, 1.0 / radius_m, self.diameter,
                    self.diameter, self.material, self.flow, path, config_index, within_piece)
        )
        self.p = self.p + radius_m * math.sin(angle_rad) * self.t + radius_m * (1 - math.cos(angle_rad)) * normal
        self.t = unit(rotate(self.t, axis, angle_rad))
        self.l = unit(rotate(self.l, axis, angle_rad))
        self.u = unit(rotate(self.u, axis, angle_rad))
        self.s += length

    def add_jointed_straight(self, length_m, joints, path):
        """A straight piece laid as pipe lengths joined by :class:`Joint` arcs (``length_m`` is the
        piece's whole arc length, arcs included); it ends in its start frame (the last joint's
        tilt must be zero)."""
        t0, l0, u0 = self.t.copy(), self.l.copy(), self.u.copy()
        done = 0.0  # arc length of the piece built so far
        for n, j in enumerate(joints):
            target = unit(t0 + math.tan(j.tilt_l_rad) * l0 + math.tan(j.tilt_u_rad) * u0)
            cross = np.cross(self.t, target)
            angle = math.atan2(float(np.linalg.norm(cross)), float(np.dot(self.t, target)))
            half = 0.5 * j.radius_m * angle if angle > 1e-12 else 0.0
            if not (done < j.at_m - half and j.at_m + half < length_m):
                raise ValueError(f"{path}: joint {n} at {j.at_m:.3f} m does not fit in the piece "
                                 f"({done:.3f} to {length_m:.3f} m)")
            self.add_straight(j.at_m - half - done, path, within_piece=n > 0)
            if half > 0.0:
                self.add_arc(j.radius_m, angle, unit(cross), path, -1, within_piece=True)
            done = j.at_m + half
            if n == len(joints) - 1:
                if j.tilt_l_rad != 0.0 or j.tilt_u_rad != 0.0:
                    raise ValueError(f"{path}: the last joint must bring the pipe back to its design line")
                # back on the design line: the design frame (the arcs' roll, O(tilt^2), dropped)
                self.t, self.l, self.u = t0, l0, u0
        self.add_straight(length_m - done, path, within_piece=bool(joints))

    def turn_direction_lu(self, axis) -> tuple[float, float]:
        """The direction ``n = axis x t`` a turn about ``axis`` turns toward, in the frame's (l, u)."""
        n = unit(np.cross(axis, self.t))
        return (round(float(np.dot(n, self.l)), 12), round(float(np.dot(n, self.u)), 12))

    def carry_to(self, tangent):
        """Re-orient the frame to a new axis direction by the smallest rotation (a joint)."""
        self.t, self.l, self.u = carry_frame(self.t, self.l, self.u, np.asarray(tangent, dtype=float))

    def pitch_to(self, slope_rad):
        """Re-orient the frame (a joint, no CT entry) so the axis has the given inclination."""
        current = math.asin(max(-1.0, min(1.0, self.t[2])))
        delta = slope_rad - current
        if abs(delta) < 1e-12:
            return 0.0
        # Rotating by -delta about l raises t by delta (up turn convention).
        self.t = unit(rotate(self.t, self.l, -delta))
        self.u = unit(rotate(self.u, self.l, -delta))
        return delta


def _direction_label(axis_local: np.ndarray, sign: float) -> str:
    """Dominant direction (left/right/up/down) of a turn about ``axis_local`` = (a_t, a_l, a_u)."""
    a_l, a_u = axis_local[1] * sign, axis_local[2] * sign
    if abs(a_u) >= abs(a_l):
        return "left" if a_u > 0 else "right"
    return "up" if a_l < 0 else "down"


def compile_route(
    pieces: list[PieceSpec],
    *,
    start_m=(0.0, 0.0, 0.0),
    start_tangent=(1.0, 0.0, 0.0),
) -> Route:
    """Compile resolved pieces into a :class:`Route`.

    Raises :class:`PlanningError` with every located issue found.
    """
    b = _Builder(start_m, start_tangent)
    issues: list[Issue] = []
    warnings: list[Issue] = []

    def err(path, msg):
        issues.append(Issue(path, msg))

    if not pieces:
        raise PlanningError("the route is empty", [Issue("route", "the route has no pieces")])
    first = pieces[0]
    if first.kind != "straight":
        err(first.path, f"the route must begin with a straight pipe (got a {first.kind})")
    elif first.diameter_m is None:
        err(first.path + ".diameter_m", "the first pipe needs a diameter (diameter_m or diameter_in)")
    if issues:
        raise PlanningError("route cannot be compiled", issues)

    b.diameter = first.diameter_m
    end_seen = False
    for n, p in enumerate(pieces):
        if end_seen:
            err(p.path, "piece after the end of the route")
            break
        if p.kind == "straight":
            if p.diameter_m is not None and b.diameter is not None and abs(p.diameter_m - b.diameter) > 1e-9:
                err(p.path + ".diameter_m",
                    f"diameter changes from {b.diameter:.4g} m to {p.diameter_m:.4g} m without a reducer")
                b.diameter = p.diameter_m  # compare the next pipe with this one, not the first
            if p.material is not None:
                b.material = p.material
            if p.flow_m_per_s is not None:
                b.flow = p.flow_m_per_s
            if p.tangent_world is not None:
                b.carry_to(np.asarray(p.tangent_world, dtype=float))
            elif p.slope_rad is not None:
                delta = b.pitch_to(p.slope_rad)
                if n > 0 and abs(delta) > math.radians(11.25):
                    warnings.append(Issue(p.path + ".slope_deg", f"slope changes by {math.degrees(delta):.1f} deg "
                                          "at a plain joint; a vertical bend would model this better",
                                          severity="warning"))
            if p.joints:
                b.add_jointed_straight(p.length_m, p.joints, p.path)
            else:
                b.add_straight(p.length_m, p.path)
            continue

        idx = len(b.ct)
        d_before = b.diameter
        if p.kind == "bend":
            radius = p.radius_d * d_before
            if p.turn_axis_local is not None:
                al = np.asarray(p.turn_axis_local)
                axis = unit(al[0] * b.t + al[1] * b.l + al[2] * b.u)
                label = _direction_label(al, 1.0)
            else:
                axis, sign = _turn_axis(p.direction, b.t, b.l, b.u)
                axis = axis * sign
                label = p.direction
            s0 = b.s
            n_lu = b.turn_direction_lu(axis)
            b.add_arc(radius, p.angle_rad, axis, p.path, idx)
            b.ct.append(CTEntry(index=idx, type=ConfigType.BEND, action=Action("turn_" + label),
                                angle_deg=math.degrees(p.angle_rad), direction=label, s_m=s0,
                                length_m=b.s - s0, radius_m=radius, diameter_m=d_before,
                                diameter_after_m=b.diameter, path=p.path, axis_lu=n_lu))
        elif p.kind in ("tee", "cross"):
            ctype = ConfigType.TEE if p.kind == "tee" else ConfigType.CROSS
            branch_d = p.branch_diameter_m or d_before
            s0 = b.s
            if p.exit == "run":
                b.add_straight(branch_d, p.path, idx)
                b.ct.append(CTEntry(index=idx, type=ctype, action=Action.STRAIGHT, s_m=s0,
                                    length_m=branch_d, diameter_m=d_before, diameter_after_m=d_before,
                                    branch_side=p.branch_side, path=p.path))
            else:
                side = p.direction
                radius = 0.5 * d_before
                axis, sign = _turn_axis(side, b.t, b.l, b.u)
                n_lu = b.turn_direction_lu(axis * sign)
                b.add_arc(radius, math.pi / 2, axis * sign, p.path, idx)
                b.diameter = branch_d
                b.ct.append(CTEntry(index=idx, type=ctype, action=Action("turn_" + side), angle_deg=90.0,
                                    direction=side, s_m=s0, length_m=b.s - s0, radius_m=radius,
                                    diameter_m=d_before, diameter_after_m=branch_d,
                                    branch_side=p.branch_side, path=p.path, axis_lu=n_lu))
        elif p.kind == "reducer":
            s0 = b.s
            b.add_straight(p.length_m, p.path, idx, diameter_end=p.diameter_m)
            b.ct.append(CTEntry(index=idx, type=ConfigType.REDUCER, action=Action.STRAIGHT, s_m=s0,
                                length_m=p.length_m, diameter_m=d_before, diameter_after_m=p.diameter_m,
                                path=p.path))
        elif p.kind == "end":
            end_seen = True
            b.ct.append(CTEntry(index=idx, type=ConfigType.END, action=Action.STOP, s_m=b.s,
                                diameter_m=d_before, diameter_after_m=d_before, end_kind=p.end_kind,
                                path=p.path))
        else:  # pragma: no cover - the schema admits no other kinds
            raise ValueError(f"unknown piece kind {p.kind!r}")

    if issues:
        raise PlanningError("route cannot be compiled", issues)
    if not end_seen:
        last = pieces[-1]
        warnings.append(Issue(last.path, "the route has no 'end' piece; assuming an open end",
                              severity="warning"))
        b.ct.append(CTEntry(index=len(b.ct), type=ConfigType.END, action=Action.STOP, s_m=b.s,
                            diameter_m=b.diameter, diameter_after_m=b.diameter, end_kind="open",
                            path=last.path))
    if not b.segments:
        raise PlanningError("the route has no length", [Issue("route", "the route has no pipe in it")])
    return Route(tuple(b.segments), tuple(b.ct), tuple(warnings))
