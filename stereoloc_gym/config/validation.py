"""Semantic checks of a loaded scenario beyond types; every error names the dotted key."""

from __future__ import annotations

from pathlib import Path

from stereoloc_gym.config.paths import resolve_calibration_path, resolve_log_path, resolve_relative
from stereoloc_gym.config.schema import Scenario, ScenarioError


def validate(s: Scenario) -> None:
    """Semantic checks beyond types; raises :class:`ScenarioError` naming the key."""
    where = s.source_file or s.name

    def fail(key: str, msg: str) -> None:
        raise ScenarioError(f"{where}: {key}: {msg}")

    if s.rate_hz <= 0:
        fail("rate_hz", "must be > 0")
    if s.episode_frames < 2 and not (s.world.kind == "log" and s.episode_frames == 0):
        fail("episode_frames", 'must be >= 2 (or 0 = all frames of the log, world.kind = "log")')
    if s.world.kind == "mesh":
        if not s.world.mesh_file:
            fail("world.mesh_file", 'required when world.kind = "mesh"')
        mesh = Path(s.world.mesh_file)
        if not mesh.is_absolute() and s.source_file:
            mesh = Path(s.source_file).parent / mesh
        if not mesh.is_file():
            fail("world.mesh_file", f"file {str(mesh)!r} does not exist")
        if len(s.route.waypoints_xy) < 2:
            fail("route.waypoints_xy", "a mesh world has no street graph: give >= 2 waypoints")
    if s.world.kind == "cityjson":
        if not s.world.cityjson_file:
            fail("world.cityjson_file", 'required when world.kind = "cityjson"')
        path = resolve_relative(s, s.world.cityjson_file)
        if not path.is_file():
            fail("world.cityjson_file", f"file {str(path)!r} does not exist")
    if s.map.kind == "file":
        if not s.map.file:
            fail("map.file", 'required when map.kind = "file"')
        path = resolve_relative(s, s.map.file)
        if not path.is_file():
            fail("map.file", f"file {str(path)!r} does not exist")
    if s.world.kind == "log":
        if not s.log.path:
            fail("log.path", 'required when world.kind = "log"')
        log_dir = resolve_log_path(s)
        if not log_dir.is_dir():
            fail("log.path", f"directory {str(log_dir)!r} does not exist")
        if s.log.poses_file:
            poses = resolve_relative(s, s.log.poses_file)
            if not poses.is_file():
                fail("log.poses_file", f"file {str(poses)!r} does not exist")
        if s.map.kind in ("mesh", "points"):
            fail("map.kind", f'a log world has no mesh to give a {s.map.kind!r} map; use '
                 '"stereo" (a self-map from the log) or "lidar"')  # fmt: skip
    elif s.map.kind in ("stereo", "lidar"):
        fail("map.kind", f'{s.map.kind!r} maps are built from a log: needs world.kind = "log"')
    if s.log.first_frame < 0:
        fail("log.first_frame", "must be >= 0")
    if s.log.num_frames < 0:
        fail("log.num_frames", "must be >= 0 (0 = all frames)")
    if not s.map.voxel_m > 0:
        fail("map.voxel_m", "must be > 0")
    if s.map.mapping_stride < 1:
        fail("map.mapping_stride", "must be >= 1")
    if s.map.mapping_min_views < 1:
        fail("map.mapping_min_views", "must be >= 1")
    lo, hi = s.world.city.building_height_m
    if not 0 < lo <= hi:
        fail("world.city.building_height_m", "expected 0 < min <= max")
    if s.stereo.num_disparities % 16 or s.stereo.num_disparities <= 0:
        fail("stereo.num_disparities", "must be a positive multiple of 16")
    if s.stereo.block_size % 2 == 0:
        fail("stereo.block_size", "must be odd")
    if not 0 <= s.stereo.dropout < 1:
        fail("stereo.dropout", "must be in [0, 1)")
    if s.cost.downsample < 1:
        fail("cost.downsample", "must be >= 1")
    if not s.cost.point_size_px > 0:
        fail("cost.point_size_px", "must be > 0")
    if s.cost.sample_cells < 0:
        fail("cost.sample_cells", "must be >= 0 (0 = every used cell)")
    for i, (t0, t1) in enumerate(s.outages.intervals_s):
        if t1 <= t0:
            fail(f"outages.intervals_s[{i}]", f"end {t1} must be after start {t0}")
    if (s.outages.periodic_on_frames > 0) != (s.outages.periodic_off_frames > 0):
        fail("outages.periodic_off_frames", "set both periodic_on_frames and _off_frames")
    if s.gnss.rate_hz <= 0 or s.gnss.rate_hz > s.rate_hz:
        fail("gnss.rate_hz", f"must be in (0, rate_hz = {s.rate_hz}]")
    tvc = s.rig.tracker_vehicle_T_camera
    if tvc and s.rig.calibration_file:
        fail("rig.calibration_file", "give rig.tracker_vehicle_T_camera or this, not both")
    if tvc and len(tvc) != 6:
        fail("rig.tracker_vehicle_T_camera", f"expected 6 values (x, y, z m; roll, pitch, "
             f"yaw deg), got {len(tvc)}")  # fmt: skip
    if s.rig.calibration_file:
        from stereoloc_gym.core.rig import CalibrationFileError, read_calibration_file

        try:
            read_calibration_file(resolve_calibration_path(s))
        except CalibrationFileError as exc:
            fail("rig.calibration_file", str(exc))

