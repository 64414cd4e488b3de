"""The depth cost's compiled loop against the numpy expression it implements."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.config.schema import CostConfig
from stereoloc_gym.localization.cost import (
    VIRTUAL_RANGE_FACTOR,
    CostError,
    ObservedGrid,
    depth_cost,
)


def numpy_cost(d_obs, z, fb, max_depth_m, cfg, map_kind):
    """The cost as numpy expressions (the definition the compiled loop must equal)."""
    d_obs = d_obs[None, :]
    empty = (z <= 0.0) | (z > VIRTUAL_RANGE_FACTOR * max_depth_m)
    if cfg.comparison == "disparity":
        tau = cfg.truncation_px
        d_virt = np.where(empty, 0.0, fb / np.where(empty, 1.0, z))
        r = np.minimum(np.abs(d_obs - d_virt), tau)
    else:
        tau = cfg.truncation_m
        r = np.where(empty, tau, np.minimum(np.abs(fb / d_obs - z), tau))
    if map_kind == "points":
        r = np.where(z <= 0.0, 0.5 * tau, r)
    return r.mean(axis=1, dtype=np.float64)


def _observed(d_obs):
    m = len(d_obs)
    cells = np.stack([np.arange(m) // 64, np.arange(m) % 64], axis=1).astype(np.int64)
    return ObservedGrid(
        disparity_px=np.zeros((1, 1), np.float32), used=np.zeros((1, 1), bool),
        cells=cells, cell_disparity_px=d_obs,
    )  # fmt: skip


def _case(rng, m, n):
    """Disparities and depths with exact fits, saturated and empty cells, and cells at
    and around the range's end."""
    d_obs = rng.uniform(1.0, 60.0, m).astype(np.float32)
    fb = float(rng.uniform(100.0, 400.0))
    z = (fb / d_obs * rng.choice([1.0, 1.0001, 0.97, 1.3, 3.0], (n, m))).astype(np.float32)
    z[rng.random((n, m)) < 0.1] = 0.0
    far = np.float32(VIRTUAL_RANGE_FACTOR * 80.0)
    edge = rng.random((n, m)) < 0.05
    z[edge] = rng.choice([far, np.nextafter(far, 0), np.nextafter(far, 1e9), -1.0], edge.sum())
    return d_obs, z, fb


@pytest.mark.parametrize("m", [1, 7, 8, 129, 1024, 8192, 8193, 20000])
@pytest.mark.parametrize("comparison", ["disparity", "depth"])
@pytest.mark.parametrize("map_kind", ["mesh", "points"])
def test_compiled_cost_equals_numpy_bit_for_bit(m, comparison, map_kind):
    rng = np.random.default_rng([m, len(comparison), len(map_kind)])
    cfg = CostConfig(comparison=comparison, truncation_px=2.0, truncation_m=1.5)
    for n in (1, 5):
        d_obs, z, fb = _case(rng, m, n)
        for fx, base in ((fb, 1.0), (np.float64(fb), 1.0)):  # a numpy fx widens to float64
            got = depth_cost(
                _observed(d_obs), z, fx=fx, baseline_m=base, max_depth_m=80.0, cfg=cfg,
                map_kind=map_kind,
            )  # fmt: skip
            want = numpy_cost(d_obs, z, fx * base, 80.0, cfg, map_kind)
            assert got.dtype == np.float64 and got.shape == (n,)
            assert np.array_equal(got, want), (fx, np.abs(got - want).max())


def test_residuals_of_tiny_magnitude_sum_like_numpy():
    """Residuals spread over 60 binary orders (where the order of summation matters)."""
    rng = np.random.default_rng(5)
    m = 3000
    d_obs = rng.uniform(1.0, 2.0, m).astype(np.float32)
    off = (2.0 ** rng.integers(-60, 0, (3, m))).astype(np.float32)
    z = (100.0 / (d_obs + off)).astype(np.float32)
    cfg = CostConfig()
    got = depth_cost(_observed(d_obs), z, fx=100.0, baseline_m=1.0, max_depth_m=80.0, cfg=cfg)
    assert np.array_equal(got, numpy_cost(d_obs, z, 100.0, 80.0, cfg, "mesh"))


def test_bad_inputs_are_named():
    obs = _observed(np.ones(4, np.float32))
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        depth_cost(obs, np.ones((2, 3), np.float32), fx=1.0, baseline_m=1.0, max_depth_m=1.0,
                   cfg=CostConfig())  # fmt: skip
    empty = _observed(np.ones(0, np.float32))
    with pytest.raises(CostError, match="no valid stereo depth"):
        depth_cost(empty, np.ones((1, 0), np.float32), fx=1.0, baseline_m=1.0, max_depth_m=1.0,
                   cfg=CostConfig())  # fmt: skip
