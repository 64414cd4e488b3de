"""Tiles of map primitives and the active window near the vehicle."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.fast.tiles import TileIndex, TileWindow


def _boxes(n, seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-500, 500, (n, 2))
    return lo, lo + rng.uniform(0, 30, (n, 2))


def test_select_returns_every_primitive_of_every_touched_tile():
    lo, hi = _boxes(5000, 0)
    index = TileIndex(lo, hi, 100.0)
    q_lo, q_hi = np.array([-120.0, 40.0]), np.array([60.0, 90.0])
    got = index.select(q_lo, q_hi)
    # brute force: tile of each primitive's centre; a tile is touched when the union
    # box of its primitives intersects the query box
    key = np.floor((lo + hi) / 200.0).astype(int)
    want = []
    for k in np.unique(key, axis=0):
        members = np.flatnonzero((key == k).all(axis=1))
        b_lo, b_hi = lo[members].min(axis=0), hi[members].max(axis=0)
        if (b_lo <= q_hi).all() and (b_hi >= q_lo).all():
            want.extend(members)
    assert np.array_equal(got, np.sort(want))
    # and every primitive that itself intersects the query is in it
    inter = np.flatnonzero(((lo <= q_hi) & (hi >= q_lo)).all(axis=1))
    assert np.isin(inter, got).all()
    assert 0 < len(got) < len(lo)


def test_window_rebuilds_only_when_the_vehicle_leaves_its_cover_square():
    lo, hi = _boxes(5000, 1)
    win = TileWindow(TileIndex(lo, hi, 100.0), reach_m=50.0)
    assert win.update(np.array([[10.0, 10.0], [12.0, 11.0]]))
    first = win.items.copy()
    # within the tile grown by half a tile: no rebuild
    assert not win.update(np.array([[-45.0, 140.0], [95.0, -40.0]]))
    assert np.array_equal(win.items, first)
    assert win.update(np.array([[260.0, 10.0]]))
    assert win.rebuilds == 2
    # every primitive within reach of an origin is active
    o = np.array([260.0, 10.0])
    gap = np.maximum(np.maximum(lo - o, o - hi), 0.0)
    near = np.flatnonzero(np.linalg.norm(gap, axis=1) <= 50.0)
    assert np.isin(near, win.items).all()


def test_a_batch_wider_than_a_tile_is_still_covered():
    lo, hi = _boxes(3000, 2)
    win = TileWindow(TileIndex(lo, hi, 20.0), reach_m=10.0)
    xy = np.array([[-300.0, -300.0], [300.0, 300.0]])
    win.update(xy)
    inter = np.flatnonzero(((lo <= 310.0) & (hi >= -310.0)).all(axis=1))
    assert np.isin(inter, win.items).all()


def test_bad_input_is_named():
    lo, hi = _boxes(10, 3)
    with pytest.raises(ValueError, match="tile_m"):
        TileIndex(lo, hi, 0.0)
    lo[4, 1] = np.nan
    with pytest.raises(ValueError, match="primitive 4 "):
        TileIndex(lo, hi, 10.0)
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        TileIndex(lo[:, :1], hi[:, :1], 10.0)
