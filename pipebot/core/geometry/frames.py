"""3-D frames and rotations (pure numpy): the robot's frame along a route, written once.

The robot's frame is (t, l, u): t along the pipe, l to its left, u up, with ``t x l = u`` and no
roll (paper Sec. II-A: "the rotation around x-axis is zero"). Along a straight the frame is
constant; along an arc of curvature kappa it turns about the bend axis ``b = t0 x n0`` by
``kappa * (s - s0)`` (:func:`route_frames`); at a plain joint it is carried to the new axis by the
smallest rotation (:func:`carry_frame`).
"""

from __future__ import annotations

import numpy as np

WORLD_UP = np.array([0.0, 0.0, 1.0])

#: A side of the robot as a direction in the cross-section axes (l, u). With b = t x n, it is also
#: the turn axis, in (phi, psi) components, of a turn toward that side (phi about u: a left turn is
#: +phi; psi about -l: an up turn is +psi).
SIDES_LU = {"left": (1.0, 0.0), "right": (-1.0, 0.0), "up": (0.0, 1.0), "down": (0.0, -1.0)}


def side_lu(side: str) -> tuple[float, float]:
    """:data:`SIDES_LU` of ``side``, or a ValueError naming the choices."""
    try:
        return SIDES_LU[side]
    except KeyError:
        raise ValueError(f"direction must be one of left, right, up, down; got {side!r}") from None


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` scaled to unit length (raises ValueError on a zero vector)."""
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise ValueError("cannot normalise a zero vector")
    return np.asarray(v, dtype=float) / n


def rotate(v: np.ndarray, axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotate ``v`` about unit ``axis`` by ``angle_rad`` (Rodrigues' formula)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return v * c + np.cross(axis, v) * s + axis * np.dot(axis, v) * (1.0 - c)


def frame_from_tangent(tangent: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-handed frame (t, l, u) with ``t x l = u``: u as close to world up as possible."""
    t = unit(tangent)
    ref = WORLD_UP if abs(t[2]) < 0.999 else np.array([1.0, 0.0, 0.0])
    u = unit(ref - np.dot(ref, t) * t)
    left = np.cross(u, t)
    return t, left, u


def carry_frame(t, left, up, t_new):
    """Frame (t, l, u) re-oriented to the axis ``t_new`` by the smallest rotation (a joint)."""
    t_new = unit(t_new)
    axis = np.cross(t, t_new)
    n = float(np.linalg.norm(axis))
    if n < 1e-12:
        if float(np.dot(t, t_new)) > 0:
            return t_new, left, up
        return frame_from_tangent(t_new)
    ang = float(np.arctan2(n, float(np.dot(t, t_new))))
    axis = axis / n
    return t_new, unit(rotate(left, axis, ang)), unit(rotate(up, axis, ang))


def route_frames(route, s_m) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Centreline point and robot frame (t, l, u) at arc lengths ``s_m``; each (n, 3).

    ``route`` is a :class:`~pipebot.core.geometry.route.Route` (its per-segment arrays are built
    once with it); ``s_m`` is clipped to it. On an arc the frame at the segment's start is rotated
    about the bend axis ``b = t x n`` by ``kappa * sigma`` (Rodrigues).
    """
    s = np.atleast_1d(np.asarray(s_m, dtype=float))
    pos = route.position(s)
    sc = np.clip(s, 0.0, route.length_m)
    i = route.segment_index(sc)
    a = route._arrays
    ang = (a["k"][i] * (sc - a["s0"][i]))[:, None]
    b = a["b0"][i]
    c, sn = np.cos(ang), np.sin(ang)

    def rot(v):
        bxv = np.stack([b[:, 1] * v[:, 2] - b[:, 2] * v[:, 1], b[:, 2] * v[:, 0] - b[:, 0] * v[:, 2],
                        b[:, 0] * v[:, 1] - b[:, 1] * v[:, 0]], axis=1)
        return v * c + bxv * sn + b * np.sum(b * v, axis=1, keepdims=True) * (1.0 - c)

    return pos, rot(a["t0"][i]), rot(a["l0"][i]), rot(a["u0"][i])


def frame_matrices(route, s_m) -> np.ndarray:
    """:func:`route_frames` as rotation matrices (n, 3, 3) whose columns are t, l, u: the rotation
    from the robot's frame (x along the pipe, y left, z up) to the world."""
    _, t, left, up = route_frames(route, s_m)
    return np.stack([t, left, up], axis=-1)
