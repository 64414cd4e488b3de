"""Summary statistics of an error series, computed as ``evo`` computes them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ErrorStats", "error_stats"]


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of ``n`` errors, in the errors' unit (NaN everywhere when ``n == 0``).

    Attributes:
        mean: arithmetic mean.
        median: median.
        rmse: root of the mean square.
        max: largest error.
        min: smallest error.
        std: population standard deviation (``numpy.std``, as evo).
        n: how many errors.
    """

    mean: float
    median: float
    rmse: float
    max: float
    min: float
    std: float
    n: int

    def to_dict(self, prefix: str, unit: str) -> dict[str, float]:
        """``{f"{prefix}_{stat}_{unit}": value}`` for mean, median, rmse, max, min, std."""
        return {
            f"{prefix}_{k}_{unit}": getattr(self, k)
            for k in ("mean", "median", "rmse", "max", "min", "std")
        }


def error_stats(errors: ArrayLike) -> ErrorStats:
    """:class:`ErrorStats` of a 1-D series (the series is not modified)."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1)
    if e.size == 0:
        nan = math.nan
        return ErrorStats(nan, nan, nan, nan, nan, nan, 0)
    return ErrorStats(
        mean=float(np.mean(e)),
        median=float(np.median(e)),
        rmse=math.sqrt(float(np.mean(np.power(e, 2)))),
        max=float(np.max(e)),
        min=float(np.min(e)),
        std=float(np.std(e)),
        n=int(e.size),
    )
