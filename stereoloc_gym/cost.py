"""The depth cost: how well a virtual depth map agrees with the observed stereo depth.

**Choice of comparison (measured).** Stereo error is roughly constant in the
*disparity* domain (a fraction of a pixel, from matching), so in metric depth it
grows with the square of the distance: on a textured street rendered at 640x192
(fx 358 px, baseline 0.54 m) SGBM's median depth error was 0.06 m under 10 m and
2.3 m beyond 40 m. A metric residual therefore lets a few far pixels dominate and
biased the minimum along the street by 0.1 m, while the disparity residual put it
on the truth. The cost is the truncated mean absolute disparity residual::

    r_i = min(|d_obs_i - fx * B / Z_virt_i|, tau)        (full-resolution pixels)
    cost = mean_i r_i over the valid cells of the observation

``tests/test_cost.py`` re-measures the bias of both comparisons on the shipped
city. Invalid pixels are handled explicitly:

* observation: a cell of the cost grid is used only if at least a quarter of its
  full-resolution pixels carry a valid, unpruned disparity; its value is their
  median (robust to SGBM speckle). Cells nearer than ``min_depth_m`` are dropped.
* virtual depth, mesh map: a pixel where the map has no surface is sky, i.e. at
  infinity: disparity 0, the physically right limit (never a NaN).
* virtual depth, point map: a pixel without a splat is *unknown* (the survey has a
  hole there), not sky: it scores ``tau / 2`` so that holes neither attract nor
  repel the search.
* no valid observation cell at all: :class:`CostError`, since every candidate
  would tie.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.scenario import CostConfig


class CostError(ValueError):
    """The observation cannot constrain the pose (e.g. no valid depth at all)."""


@dataclass(frozen=True)
class ObservedGrid:
    """The observed stereo depth pooled to the cost grid.

    Attributes:
        disparity_px: ``(h, w) float32`` median full-resolution disparity per cell;
            NaN where the cell is unused.
        used: ``(h, w) bool`` cells entering the cost.
    """

    disparity_px: NDArray[np.float32]
    used: NDArray[np.bool_]


def pool_observation(
    disparity_px: NDArray[np.float32],
    keep: NDArray[np.bool_],
    factor: int,
    grid_hw: tuple[int, int],
) -> ObservedGrid:
    """Pool a full-resolution disparity map onto the ``(h, w)`` cost grid.

    Args:
        disparity_px: ``(H, W)`` disparity, NaN where invalid.
        keep: ``(H, W)`` pixels allowed in the cost (valid and not pruned).
        factor: cell size in full-resolution pixels.
        grid_hw: ``(h, w)`` of the cost grid; ``h * factor <= H``.

    Returns:
        The pooled grid (the inputs are not modified).
    """
    h, w = grid_hw
    d = np.where(keep & np.isfinite(disparity_px), disparity_px, np.nan).astype(np.float32)
    d = d[: h * factor, : w * factor].reshape(h, factor, w, factor).transpose(0, 2, 1, 3)
    d = d.reshape(h, w, factor * factor)
    count = np.isfinite(d).sum(axis=2)
    used = count * 4 >= factor * factor
    med = np.full((h, w), np.nan, np.float32)
    if used.any():
        med[used] = np.nanmedian(d[used], axis=1)
    return ObservedGrid(disparity_px=med, used=used)


def depth_cost(
    observed: ObservedGrid,
    virtual_depth_m: NDArray[np.float32],
    *,
    fx: float,
    baseline_m: float,
    cfg: CostConfig,
    map_kind: str = "mesh",
) -> NDArray[np.float64]:
    """Cost of a batch of virtual depth maps against one observation.

    Args:
        observed: the pooled observation.
        virtual_depth_m: ``(N, h, w)`` virtual z-depth, 0 where the map is empty.
        fx: full-resolution focal length, pixels.
        baseline_m: stereo baseline, metres.
        cfg: truncation, minimum depth, comparison.
        map_kind: ``"mesh"`` or ``"points"`` (how empty virtual pixels count).

    Returns:
        ``(N,) float64`` cost, lower is better; in pixels (``"disparity"``) or
        metres (``"depth"``).
    """
    fb = fx * baseline_m
    used = observed.used & (observed.disparity_px < fb / cfg.min_depth_m)
    if not used.any():
        raise CostError("the observation has no valid stereo depth in the cost grid")
    z = np.asarray(virtual_depth_m, dtype=np.float32)[:, used]
    d_obs = observed.disparity_px[used][None, :]
    empty = z <= 0.0
    if cfg.comparison == "disparity":
        tau = cfg.truncation_px
        d_virt = np.where(empty, 0.0, fb / np.where(empty, 1.0, z))
        r = np.minimum(np.abs(d_obs - d_virt), tau)
    elif cfg.comparison == "depth":
        tau = cfg.truncation_m
        z_obs = fb / d_obs
        r = np.where(empty, tau, np.minimum(np.abs(z_obs - z), tau))
    else:
        raise ValueError(f"unknown cost comparison {cfg.comparison!r}")
    if map_kind == "points":
        r = np.where(empty, 0.5 * tau, r)
    return r.mean(axis=1, dtype=np.float64)
