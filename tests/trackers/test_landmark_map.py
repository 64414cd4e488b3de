"""City GPS's landmark-map file: round trip, version, corrupt and mismatched files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stereoloc_gym.errors import InvalidValueError, MissingFileError
from stereoloc_gym.trackers.landmark_map import (
    MAP_FORMAT,
    LandmarkMap,
    MapFileError,
    load_map,
    save_map,
)


def _map(rig, rng: np.random.Generator) -> LandmarkMap:
    n, m, k = 6, 40, 120
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n)
    return LandmarkMap(
        world_T_vehicle=T,
        points=rng.normal(0, 10, (m, 3)),
        error_px=rng.uniform(0, 2, m),
        obs_frame=rng.integers(0, n, k),
        obs_landmark=rng.integers(0, m, k),
        obs_uvd=rng.uniform(0, 100, (k, 3)),
        obs_descriptors=rng.normal(0, 1, (k, 256)).astype(np.float32),
        descriptor="patch",
        intrinsics=LandmarkMap.rig_intrinsics(rig),
        vehicle_T_camera=np.array(rig.vehicle_T_camera),
        build_info={"frames": n, "bundle_s": 1.5},
    )


def _rewrite(src, dst, **changes):
    """Copy the map file ``src`` to ``dst`` with some arrays replaced or removed."""
    with np.load(src) as z:
        a = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            a.pop(k)
        else:
            a[k] = v
    np.savez(dst, **a)


def test_a_saved_map_loads_back_identical(tmp_path, rig):
    m = _map(rig, np.random.default_rng(0))
    path = save_map(m, tmp_path / "sub" / "map.npz")
    back = load_map(path)
    for f in dataclasses.fields(LandmarkMap):
        a, b = getattr(m, f.name), getattr(back, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        else:
            assert a == b, f.name
    back.check_rig(rig, str(path))
    assert not list(path.parent.glob("*.tmp"))  # no temporary file left behind
    # saving again replaces the file whole
    m2 = dataclasses.replace(m, points=m.points + 1.0)
    save_map(m2, path)
    np.testing.assert_array_equal(load_map(path).points, m2.points)


def test_a_corrupt_file_is_refused_naming_it(tmp_path):
    path = tmp_path / "broken.npz"
    path.write_bytes(b"PK\x03\x04 this is not a zip archive at all")
    with pytest.raises(MapFileError, match="broken.npz"):
        load_map(path)
    path.write_bytes(b"")
    with pytest.raises(MapFileError, match="broken.npz"):
        load_map(path)
    with pytest.raises(MissingFileError, match="nowhere.npz"):
        load_map(tmp_path / "nowhere.npz")


def test_a_truncated_file_is_refused(tmp_path, rig):
    path = save_map(_map(rig, np.random.default_rng(1)), tmp_path / "map.npz")
    data = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(MapFileError, match="cut.npz"):
        load_map(cut)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"format": np.array("something-else")}, "format 'something-else'"),
        ({"version": np.array(99)}, "version 99"),
        ({"points": None}, "no 'points' array"),
        ({"obs_landmark": np.full(120, 40)}, "'obs_landmark' indexes landmarks outside"),
        ({"obs_frame": np.full(120, -1)}, "'obs_frame' indexes frames outside"),
        ({"error_px": np.zeros(39)}, r"'error_px' has shape \(39,\)"),
        ({"points": np.full((40, 3), np.nan)}, "'points' must be finite"),
        ({"descriptor": np.array("sift")}, "unknown descriptor 'sift'"),
    ],
)
def test_a_malformed_map_names_the_field(tmp_path, rig, changes, message):
    good = save_map(_map(rig, np.random.default_rng(2)), tmp_path / "good.npz")
    bad = tmp_path / "bad.npz"
    _rewrite(good, bad, **changes)
    with pytest.raises(MapFileError, match=message) as info:
        load_map(bad)
    assert "bad.npz" in str(info.value)


def test_a_map_of_another_rig_is_refused(rig, tmp_path):
    m = _map(rig, np.random.default_rng(3))
    other = dataclasses.replace(m, intrinsics=m.intrinsics * [1, 1, 2, 2, 1, 1, 1])
    with pytest.raises(InvalidValueError, match="built for intrinsics"):
        other.check_rig(rig, "map.npz")
    assert np.load(save_map(m, tmp_path / "m.npz"))["format"] == MAP_FORMAT
