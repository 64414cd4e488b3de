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
* virtual depth beyond ``VIRTUAL_RANGE_FACTOR`` times the rig's ``max_depth_m``
  counts as sky: the map is used out to 1.1 x the stereo range, which both virtual
  depth backends (the pyrender reference and the ray caster) see identically.
* no valid observation cell at all: :class:`CostError`, since every candidate
  would tie.

**Sampled cells.** The cost is evaluated at the used cells of the grid, subsampled
to at most ``cfg.sample_cells`` by a fixed stride in raster order (no randomness):
the reference backend renders the whole grid and reads those cells, the fast
backend casts one ray per sampled cell. Both compute the same cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.scenario import CostConfig

#: Virtual depth beyond this multiple of the rig's ``max_depth_m`` counts as sky.
VIRTUAL_RANGE_FACTOR = 1.1


class CostError(ValueError):
    """The observation cannot constrain the pose (e.g. no valid depth at all)."""


@dataclass(frozen=True)
class ObservedGrid:
    """The observed stereo depth pooled to the cost grid.

    Attributes:
        disparity_px: ``(h, w) float32`` median full-resolution disparity per cell;
            NaN where the cell is unused.
        used: ``(h, w) bool`` cells with a valid, unpruned observation.
        cells: ``(M, 2) int64`` ``(row, col)`` of the cells the cost evaluates (the
            used cells, stride-subsampled to at most ``sample_cells``).
        cell_disparity_px: ``(M,) float32`` observed disparity at ``cells``.
    """

    disparity_px: NDArray[np.float32]
    used: NDArray[np.bool_]
    cells: NDArray[np.int64]
    cell_disparity_px: NDArray[np.float32]


def pool_observation(
    disparity_px: NDArray[np.float32],
    keep: NDArray[np.bool_],
    factor: int,
    grid_hw: tuple[int, int],
    *,
    fx: float,
    baseline_m: float,
    cfg: CostConfig,
) -> ObservedGrid:
    """Pool a full-resolution disparity map onto the ``(h, w)`` cost grid.

    Args:
        disparity_px: ``(H, W)`` disparity, NaN where invalid.
        keep: ``(H, W)`` pixels allowed in the cost (valid and not pruned).
        factor: cell size in full-resolution pixels.
        grid_hw: ``(h, w)`` of the cost grid; ``h * factor <= H``.
        fx, baseline_m: full-resolution focal length (px) and baseline (m).
        cfg: minimum depth and the number of cells to sample.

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
    used &= med < fx * baseline_m / cfg.min_depth_m
    cells = np.argwhere(used)
    if cfg.sample_cells and len(cells) > cfg.sample_cells:
        idx = np.floor(np.arange(cfg.sample_cells) * (len(cells) / cfg.sample_cells)).astype(int)
        cells = cells[idx]
    return ObservedGrid(
        disparity_px=med,
        used=used,
        cells=cells.astype(np.int64),
        cell_disparity_px=med[cells[:, 0], cells[:, 1]].astype(np.float32),
    )


def depth_cost(
    observed: ObservedGrid,
    virtual_depth_m: NDArray[np.float32],
    *,
    fx: float,
    baseline_m: float,
    max_depth_m: float,
    cfg: CostConfig,
    map_kind: str = "mesh",
) -> NDArray[np.float64]:
    """Cost of a batch of virtual depths against one observation.

    Args:
        observed: the pooled observation.
        virtual_depth_m: ``(N, M)`` virtual z-depth at ``observed.cells``, 0 where the
            map is empty.
        fx: full-resolution focal length, pixels.
        baseline_m: stereo baseline, metres.
        max_depth_m: the rig's stereo range; virtual depth beyond
            ``VIRTUAL_RANGE_FACTOR * max_depth_m`` counts as sky.
        cfg: truncation and comparison.
        map_kind: ``"mesh"`` or ``"points"`` (how empty virtual pixels count).

    Returns:
        ``(N,) float64`` cost, lower is better; in pixels (``"disparity"``) or
        metres (``"depth"``).
    """
    if len(observed.cells) == 0:
        raise CostError("the observation has no valid stereo depth in the cost grid")
    z = np.asarray(virtual_depth_m, dtype=np.float32)
    if z.ndim != 2 or z.shape[1] != len(observed.cells):
        raise ValueError(f"virtual depth must be (N, {len(observed.cells)}), got {z.shape}")
    fb = fx * baseline_m
    d_obs = observed.cell_disparity_px[None, :]
    empty = (z <= 0.0) | (z > VIRTUAL_RANGE_FACTOR * max_depth_m)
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
        r = np.where(z <= 0.0, 0.5 * tau, r)
    return r.mean(axis=1, dtype=np.float64)
