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

``tests/localization/test_cost.py`` re-measures the bias of both comparisons on the shipped
city. Invalid pixels are handled explicitly:

* observation: a cell of the cost grid is used only if at least a quarter of its
  full-resolution pixels carry a valid, unpruned disparity; its value is their
  median (robust to SGBM speckle). Cells nearer than ``min_depth_m`` are dropped.
* virtual depth, mesh map: a pixel where the map has no surface is sky, i.e. at
  infinity: disparity 0, the physically right limit (never a NaN).
* virtual depth, point map: a pixel without a splat is *unknown* (the survey has a
  hole there), not sky: it scores ``tau / 2``, halfway between a match and a miss.
  That is not neutral where the residuals are smaller: near the truth the search
  then prefers poses that see fewer holes (on the paper suite's D1 point map at 1-px
  splats, about 0.25 deg nose up; see that suite's notes).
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

import numba
import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.schema import CostConfig
from stereoloc_gym.errors import InvalidValueError, StereoLocError

#: Virtual depth beyond this multiple of the rig's ``max_depth_m`` counts as sky.
VIRTUAL_RANGE_FACTOR = 1.1


class CostError(StereoLocError, ValueError):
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
        raise InvalidValueError(f"virtual depth must be (N, {len(observed.cells)}), got {z.shape}")
    if cfg.comparison not in ("disparity", "depth"):
        raise InvalidValueError(f"unknown cost comparison {cfg.comparison!r}")
    depth = cfg.comparison == "depth"
    fb = fx * baseline_m
    tau = cfg.truncation_m if depth else cfg.truncation_px
    # The dtypes numpy gives ``fb / z`` and ``min(|.|, tau)`` (a Python float adapts to
    # float32, a numpy float64 widens), so the compiled loop rounds as numpy would.
    v_type = (fb / np.ones(1, np.float32)).dtype.type
    r_type = np.minimum(np.ones(1, v_type), tau).dtype.type
    return _cost_rows(
        np.ascontiguousarray(observed.cell_disparity_px, dtype=np.float32),
        np.ascontiguousarray(z),
        v_type(fb),
        np.float32(VIRTUAL_RANGE_FACTOR * max_depth_m),
        r_type(tau),
        r_type(0.5 * tau),
        depth,
        map_kind == "points",
        # numpy sums a float32 row in float64 through its cast buffer, block by block
        int(np.getbufsize()) if r_type is np.float32 else max(1, z.shape[1]),
    )


@numba.njit(cache=True)
def _pairwise_sum(a: NDArray[np.float64], lo: int, n: int) -> float:  # pragma: no cover
    """numpy's pairwise summation of ``a[lo:lo + n]`` (the same grouping, so the same
    rounding as ``np.add.reduce``)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            k = lo + i
            r0 += a[k]
            r1 += a[k + 1]
            r2 += a[k + 2]
            r3 += a[k + 3]
            r4 += a[k + 4]
            r5 += a[k + 5]
            r6 += a[k + 6]
            r7 += a[k + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(a, lo, n2) + _pairwise_sum(a, lo + n2, n - n2)


@numba.njit(cache=True)
def _cost_rows(  # pragma: no cover - compiled
    d_obs: NDArray[np.float32],
    z: NDArray[np.float32],
    fb: float,
    far_m: np.float32,
    tau: float,
    half_tau: float,
    depth: bool,
    points: bool,
    bufsize: int,
) -> NDArray[np.float64]:
    """The truncated mean residual of each row of ``z``, as numpy computes it.

    ``empty = (z <= 0) | (z > far_m)``; ``"disparity"``: ``r = min(|d_obs - fb / z|,
    tau)`` with ``fb / z = 0`` where empty; ``"depth"``: ``r = min(|fb / d_obs - z|,
    tau)``, ``tau`` where empty; points: ``r = half_tau`` where ``z <= 0``; then
    ``r.mean(axis=1, dtype=float64)``: the residuals in the scalars' dtypes, summed in
    float64 pairwise (in blocks of numpy's buffer size where they are cast). The result
    equals the numpy expression bit for bit (tested), in one pass without temporaries.
    """
    n, m = z.shape
    zero = fb - fb
    out = np.empty(n)
    row = np.empty(m)
    for c in range(n):
        for j in range(m):
            zz = z[c, j]
            empty = zz <= 0 or zz > far_m
            if depth:
                r = tau if empty else min(abs(fb / d_obs[j] - zz), tau)
            else:
                r = min(abs(d_obs[j] - (zero if empty else fb / zz)), tau)
            if points and zz <= 0:
                r = half_tau
            row[j] = np.float64(r)
        s = 0.0
        for lo in range(0, m, bufsize):
            s += _pairwise_sum(row, lo, min(bufsize, m - lo))
        out[c] = s / m
    return out
