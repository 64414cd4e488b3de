"""Semantic checks of a loaded scenario beyond types; every error names the dotted key.

Two kinds of check:

* :func:`check_ranges`: every numeric key (and every number of a tuple key) is finite
  and within the :class:`~stereoloc_gym.config.schema.Range` the schema declares for
  it. Works on any schema table (a :class:`Scenario`, a :class:`TrackerConfig`, ...).
* :func:`validate`: the ranges, then what involves several keys or the file system
  (files named by the scenario exist, ``gnss.rate_hz <= rate_hz``, ...).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from typing import Any

from stereoloc_gym.config.paths import resolve_relative
from stereoloc_gym.config.schema import Scenario, ScenarioError, TrackerConfig, field_range


def _numbers(value: Any, key: str) -> Iterator[tuple[str, Any]]:
    """``(dotted key, number)`` of a number or of every number of a (nested) tuple."""
    if isinstance(value, tuple | list):
        for i, v in enumerate(value):
            yield from _numbers(v, f"{key}[{i}]")
    else:
        yield key, value


def check_ranges(config: Any, prefix: str = "") -> None:
    """Check every numeric key of a schema table against its declared range.

    Args:
        config: a schema dataclass instance (:class:`Scenario` or one of its tables);
            nested tables are checked too.
        prefix: dotted name of ``config`` in a scenario (``"tracker"``), put in front
            of the keys in messages; empty for a :class:`Scenario`.

    Raises:
        ScenarioError: ``"<dotted key>: must be ..., got ..."`` for the first key whose
            value is not finite or is out of range (``"tracker.budget: must be >= 1,
            got 0"``, ``"world.city.building_height_m[0]: must be finite and > 0,
            got nan"``).
    """
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        dotted = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_ranges(value, dotted)
            continue
        rng = field_range(f)
        if rng is None:
            continue
        for key, v in _numbers(value, dotted):
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ScenarioError(f"{key}: expected a number, got {v!r}")
            problem = rng.problem(v)
            if problem:
                raise ScenarioError(f"{key}: {problem}")


def check_tracker_config(cfg: TrackerConfig) -> None:
    """Check a :class:`TrackerConfig` (built in code or loaded) against the schema.

    Raises:
        ScenarioError: naming the key, ``"tracker.budget: must be >= 1, got 0"``.
    """
    check_ranges(cfg, "tracker")


def validate(s: Scenario) -> None:
    """Ranges (:func:`check_ranges`) and semantic checks beyond types.

    Raises:
        ScenarioError: ``"<scenario file>: <dotted key>: <what is wrong>"``.
    """
    where = s.source_file or s.name

    def fail(key: str, msg: str) -> None:
        raise ScenarioError(f"{where}: {key}: {msg}")

    try:
        check_ranges(s)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None

    def must_exist(key: str, file: str, *, directory: bool = False) -> None:
        path = resolve_relative(s, file)
        if not (path.is_dir() if directory else path.is_file()):
            fail(key, f"{'directory' if directory else 'file'} {str(path)!r} does not exist")

    if s.episode_frames < 2 and not (s.world.kind == "log" and s.episode_frames == 0):
        fail("episode_frames", 'must be >= 2 (or 0 = all frames of the log, world.kind = "log")')
    if s.world.kind == "mesh":
        if not s.world.mesh_file:
            fail("world.mesh_file", 'required when world.kind = "mesh"')
        must_exist("world.mesh_file", s.world.mesh_file)
        if len(s.route.waypoints_xy) < 2:
            fail("route.waypoints_xy", "a mesh world has no street graph: give >= 2 waypoints")
    if s.world.kind == "cityjson":
        if not s.world.cityjson_file:
            fail("world.cityjson_file", 'required when world.kind = "cityjson"')
        must_exist("world.cityjson_file", s.world.cityjson_file)
    if s.map.kind == "file":
        if not s.map.file:
            fail("map.file", 'required when map.kind = "file"')
        must_exist("map.file", s.map.file)
    if s.world.kind == "log":
        if not s.log.path:
            fail("log.path", 'required when world.kind = "log"')
        must_exist("log.path", s.log.path, directory=True)
        if s.log.poses_file:
            must_exist("log.poses_file", s.log.poses_file)
        if s.map.kind in ("mesh", "points"):
            fail("map.kind", f"a log world has no mesh to give a {s.map.kind!r} map; use "
                 '"stereo" (a self-map from the log), "stereo_other_frames" or '
                 '"lidar"')  # fmt: skip
        if s.log.frame_phase >= s.log.frame_step:
            fail("log.frame_phase", f"must be in [0, log.frame_step = {s.log.frame_step}), "
                 f"got {s.log.frame_phase}")  # fmt: skip
        if s.map.kind == "stereo_other_frames" and s.log.frame_step < 2:
            fail("map.kind", '"stereo_other_frames" maps from the frames the episode does not '
                 "replay: needs log.frame_step >= 2")  # fmt: skip
    elif s.map.kind in ("stereo", "stereo_other_frames", "lidar"):
        fail("map.kind", f'{s.map.kind!r} maps are built from a log: needs world.kind = "log"')
    lo, hi = s.world.city.building_height_m
    if lo > hi:
        fail("world.city.building_height_m", f"expected min <= max, got [{lo}, {hi}]")
    lo_n, hi_n = s.world.city.buildings_per_side
    if lo_n > hi_n:
        fail("world.city.buildings_per_side", f"expected min <= max, got [{lo_n}, {hi_n}]")
    if s.stereo.num_disparities % 16:
        fail("stereo.num_disparities", "must be a positive multiple of 16, got "
             f"{s.stereo.num_disparities}")  # fmt: skip
    if s.stereo.block_size % 2 == 0:
        fail("stereo.block_size", f"must be odd, got {s.stereo.block_size}")
    for i, (t0, t1) in enumerate(s.outages.intervals_s):
        if t1 <= t0:
            fail(f"outages.intervals_s[{i}]", f"end {t1} must be after start {t0}")
    if (s.outages.periodic_on_frames > 0) != (s.outages.periodic_off_frames > 0):
        fail("outages.periodic_off_frames", "set both periodic_on_frames and _off_frames")
    if s.gnss.rate_hz > s.rate_hz:
        fail("gnss.rate_hz", f"must be in (0, rate_hz = {s.rate_hz}], got {s.gnss.rate_hz}")
    tvc = s.rig.tracker_vehicle_T_camera
    if tvc and s.rig.calibration_file:
        fail("rig.calibration_file", "give rig.tracker_vehicle_T_camera or this, not both")
    if tvc and len(tvc) != 6:
        fail("rig.tracker_vehicle_T_camera", f"expected 6 values (x, y, z m; roll, pitch, "
             f"yaw deg), got {len(tvc)}")  # fmt: skip
    if s.rig.calibration_file:
        from stereoloc_gym.core.rig import CalibrationFileError, read_calibration_file

        try:
            read_calibration_file(resolve_relative(s, s.rig.calibration_file))
        except CalibrationFileError as exc:
            fail("rig.calibration_file", str(exc))
