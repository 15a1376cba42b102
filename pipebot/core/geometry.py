"""Small 3-D helpers: rotations and frames (pure numpy)."""

from __future__ import annotations

import numpy as np

WORLD_UP = np.array([0.0, 0.0, 1.0])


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
