"""Summary metrics of a simulated mission, computed from its recorded time series (pure numpy)."""

from __future__ import annotations

import numpy as np


def rmse(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    return None if x.size == 0 else float(np.sqrt(np.mean(x * x)))


def max_abs(x: np.ndarray) -> float | None:
    x = np.asarray(x, dtype=float)
    return None if x.size == 0 else float(np.max(np.abs(x)))


def round_or_none(x: float | None, digits: int = 6) -> float | None:
    return None if x is None else round(float(x), digits)
