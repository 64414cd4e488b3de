"""Agreement of the fast cost backend with the reference on tracked frames.

Two numbers per map, on the same candidate poses for both backends:

* **depth**: the share of (candidate, sampled cell) pairs whose virtual z-depths agree
  within 1 cm or 0.5 % of the reference's (a cell empty in both agrees);
* **ranking**: Spearman's rank correlation of the cost over a frame's candidates,
  reference against fast (median and minimum over the frames).

:func:`problem_backends` gives a scenario's own map through its frames' problems;
:func:`map_backends` another map of the same world (such as a point cloud sampled
from the scenario's surfaces) against the frames' observations; :func:`agreement`
measures either.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import NDArray
from scipy.stats import spearmanr

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.localization.cost import ObservedGrid, depth_cost, pool_observation
from stereoloc_gym.localization.problem import LocalizationProblem
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.render.renderer import MapRenderer

#: Depths agree within this many metres ...
WITHIN_M = 0.01
#: ... or this fraction of the reference depth.
WITHIN_REL = 0.005

#: Virtual depths ``(N, M)`` at a frame's sampled cells of candidate vehicle poses
#: ``(N, 4, 4)``; a cost ``(N,)`` of them.
PoseFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class FrameBackends:
    """One frame's reference and fast depth and cost, as functions of vehicle poses."""

    depth_ref: PoseFn
    depth_fast: PoseFn
    cost_ref: PoseFn
    cost_fast: PoseFn


@dataclass(frozen=True)
class Agreement:
    """How closely the fast backend follows the reference (see module doc).

    Attributes:
        map: what was measured.
        frames: tracked frames; ``candidates``: poses per frame.
        pairs: (candidate, cell) depth pairs compared.
        within: share of pairs within ``WITHIN_M`` or ``WITHIN_REL``.
        covered: share of pairs where the reference sees the map (depth > 0).
        spearman_median, spearman_min: Spearman of the cost over a frame's candidates.
    """

    map: str
    frames: int
    candidates: int
    pairs: int
    within: float
    covered: float
    spearman_median: float
    spearman_min: float


def within_share(reference: NDArray[np.float32], fast: NDArray[np.float32]) -> float:
    """Share of entries of two same-shape depth arrays (metres, 0: empty) that agree."""
    a = np.asarray(reference, np.float64)
    b = np.asarray(fast, np.float64)
    if a.shape != b.shape or a.size == 0:
        raise InvalidValueError(
            f"depths to compare must share a non-empty shape: {a.shape}, {b.shape}"
        )
    return float(np.mean(np.abs(a - b) <= np.maximum(WITHIN_M, WITHIN_REL * a)))


def agreement(
    name: str, frames: Sequence[FrameBackends], poses: Sequence[NDArray[np.float64]]
) -> Agreement:
    """Compare the backends of each frame on its candidate vehicle poses.

    Args:
        name: label of the map.
        frames: the frames' backends.
        poses: ``(N, 4, 4)`` candidate vehicle poses per frame.
    """
    if not frames or len(frames) != len(poses):
        raise InvalidValueError(f"need poses for every frame: {len(frames)} frames, {len(poses)}")
    within, covered, pairs, rho = 0.0, 0.0, 0, []
    for f, T in zip(frames, poses, strict=True):
        a, b = f.depth_ref(T), f.depth_fast(T)
        within += within_share(a, b) * a.size
        covered += float((a > 0).sum())
        pairs += a.size
        rho.append(float(spearmanr(f.cost_ref(T), f.cost_fast(T)).statistic))
    return Agreement(
        map=name, frames=len(frames), candidates=len(poses[0]), pairs=pairs,
        within=within / pairs, covered=covered / pairs,
        spearman_median=float(np.median(rho)), spearman_min=float(np.min(rho)),
    )  # fmt: skip


def problem_backends(problem: LocalizationProblem) -> FrameBackends:
    """A frame's problem through its two backends, on its own map (each call counts
    its candidates against the problem's budget)."""
    ref, fast = problem.variant(backend="pyrender"), problem.variant(backend="fast")
    return FrameBackends(
        ref.virtual_depth_at_cells, fast.virtual_depth_at_cells, ref.cost, fast.cost
    )


def observed_grid(problem: LocalizationProblem, renderer: MapRenderer) -> ObservedGrid:
    """The problem's observation pooled onto ``renderer``'s cost grid (as the cost pools it)."""
    rig, cfg = problem.rig, problem.cost_config
    depth = np.asarray(problem.depth_m, np.float64)
    with np.errstate(divide="ignore"):
        disparity = np.where(depth > 0, rig.fx * rig.baseline_m / depth, np.nan)
    small = renderer.small_rig
    return pool_observation(
        disparity.astype(np.float32), np.asarray(problem.mask), cfg.downsample,
        (small.height, small.width), fx=rig.fx, baseline_m=rig.baseline_m, cfg=cfg,
    )  # fmt: skip


def map_backends(
    map_model: MapModel, problems: Sequence[LocalizationProblem], threads: int | None = None
) -> tuple[list[FrameBackends], Callable[[], None]]:
    """Frames' backends on another map of their world, against their observations.

    Args:
        map_model: the map (its reference renderer and fast backend are built here).
        problems: tracked frames' problems (only their observation, rig and cost).
        threads: threads of the fast backend.

    Returns:
        The frames' backends and the function that releases the reference renderer.
    """
    from stereoloc_gym.fast.select import fast_backend_for

    rig = problems[0].rig
    ref = MapRenderer(map_model, rig, factor=problems[0].cost_config.downsample)
    fast = fast_backend_for(ref, threads=threads)
    cam = rig.vehicle_T_camera
    out = []
    for p in problems:
        obs = observed_grid(p, ref)

        def depth(T, obs=obs, fn=ref.depth_at_cells):
            return fn(T @ cam, obs.cells)

        def depth_f(T, obs=obs, fn=fast.depth_at_cells):
            return fn(T @ cam, obs.cells)

        def cost(T, obs=obs, p=p, fn=depth):
            return depth_cost(
                obs, fn(T), fx=p.rig.fx, baseline_m=p.rig.baseline_m,
                max_depth_m=p.rig.max_depth_m, cfg=p.cost_config, map_kind=map_model.kind,
            )  # fmt: skip

        out.append(FrameBackends(depth, depth_f, cost, partial(cost, fn=depth_f)))
    return out, ref.close
