"""The robot's wheel geometry, which the robot knows of itself: three wheels at 0, 120 and 240 deg
around the axis (wheel 1 at the bottom), their radial directions in the route's (l, u)
cross-section axes, and where a wheel's contact line meets a branch's bore in the wall.

The plant (:mod:`pipebot.core.robot.plant`) takes a wheel's normal force to zero over a bore with
:func:`opening_half_length`; the robot side places itself with :func:`opening_edge_m` when it feels
a wheel come off the wall (:mod:`pipebot.core.loop.robot_side`): one implementation for both.
"""

from __future__ import annotations

import math

import numpy as np

from pipebot.core._jit import njit

__all__ = ["N_WHEELS", "WHEEL_ANGLES_RAD", "WHEEL_DIR_L", "WHEEL_DIR_U", "opening_edge_m",
           "opening_half_length"]

N_WHEELS = 3
WHEEL_ANGLES_RAD = np.radians([0.0, 120.0, 240.0])
#: radial direction of each wheel in the route's (l, u) cross-section axes
WHEEL_DIR_L = np.sin(WHEEL_ANGLES_RAD)
WHEEL_DIR_U = -np.cos(WHEEL_ANGLES_RAD)


@njit(inline=True)
def opening_half_length(rho, half_d, wl, wu, ol, ou):
    """Half the length along the pipe over which a wheel in direction ``(wl, wu)`` at contact radius
    ``rho`` is over a branch opening of radius ``half_d`` in direction ``(ol, ou)``; -1.0 when its
    contact line misses the opening (the circle of the branch's bore on the run's wall, seen as a
    chord at the wheel's lateral offset from the branch axis)."""
    cosd = wl * ol + wu * ou
    if cosd <= 0.0:
        return -1.0
    lat = rho * math.sqrt(max(0.0, 1.0 - cosd * cosd))
    if lat >= half_d:
        return -1.0
    return math.sqrt(half_d * half_d - lat * lat)


def opening_edge_m(length_m: float, diameter_m: float, direction_lu) -> float:
    """Where the first wheel meets a branch opening, from the upstream face of a tee or cross of body
    length ``length_m`` (= the branch's bore) in a run of ``diameter_m``, the branch toward
    ``direction_lu``. ``length_m / 2`` if no wheel meets it."""
    half_d = 0.5 * length_m
    ol, ou = direction_lu
    reach = max(opening_half_length(0.5 * diameter_m, half_d, float(WHEEL_DIR_L[i]), float(WHEEL_DIR_U[i]),
                                    float(ol), float(ou)) for i in range(N_WHEELS))
    return half_d - max(reach, 0.0)
