"""Summary metrics of a simulated mission, computed from its recorded time series (pure numpy)."""

from __future__ import annotations

import math

import numpy as np

STABLE_ANGLE_RAD = math.radians(2.0)  # paper Fig. 3 / S3: angles within +-2 deg


def settling_time_s(t_s: np.ndarray, phi_rad: np.ndarray, psi_rad: np.ndarray,
                    band_rad: float = STABLE_ANGLE_RAD, t0_s: float = 0.0) -> float | None:
    """First time (from ``t0_s``) after which |phi| and |psi| stay below ``band_rad``; None if never."""
    outside = (np.abs(phi_rad) >= band_rad) | (np.abs(psi_rad) >= band_rad)
    if not outside.any():
        return 0.0
    last = int(np.flatnonzero(outside)[-1])
    if last + 1 >= len(t_s):
        return None
    return float(t_s[last + 1] - t0_s)


def rmse(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    return None if x.size == 0 else float(np.sqrt(np.mean(x * x)))


def max_abs(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    return None if x.size == 0 else float(np.max(np.abs(x)))


def round_or_none(x: float | None, digits: int = 6) -> float | None:
    return None if x is None else round(float(x), digits)
