"""Replaying a recorded drive in the env: :class:`RecordedSource`.

A :class:`~stereoloc_gym.recordings.recording.Recording` becomes an
:class:`~stereoloc_gym.sources.protocol.EpisodeSource`: every frame's images, depth or
disparity come from the log's files; the ground truth from its poses. Per episode
(:meth:`RecordedSource.reset`) the source draws five child generators from the
episode generator in the same order as :class:`~stereoloc_gym.sources.synthetic.SyntheticSource`
(route, clutter, GNSS, odometry, stereo), and uses the GNSS and odometry ones:

* GNSS: the log's own readings when it has them and ``log.gnss = "recorded"``,
  else simulated from the ground truth with
  :func:`~stereoloc_gym.sensing.sensors.simulate_gnss` (the scenario's ``[gnss]``, open
  sky). The scenario's ``[outages]`` script applies in both cases: a recorded fix
  on an outage frame is dropped (readings on invalid frames are zeros).
* odometry: the log's own when it has it, else
  :func:`~stereoloc_gym.sensing.sensors.simulate_odometry` over the speed and yaw rate
  derived from the poses (:func:`trajectory_from_poses`).

The map is the scenario's: for ``world.kind = "log"`` one built from the log
(``map.kind = "stereo"``, ``"stereo_other_frames"`` or ``"lidar"``, see
:mod:`stereoloc_gym.sources.log_maps`, cached per scenario); for a synthetic scenario
(replaying an episode exported from it) the scenario's own map.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.config.paths import resolve_log_path, resolve_log_poses_file
from stereoloc_gym.config.schema import LogConfig, MapConfig, Scenario, ScenarioError, StereoConfig
from stereoloc_gym.core.seeding import child_rngs
from stereoloc_gym.errors import FrameIndexError, InvalidValueError, StateError
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import RecordedGnss, RecordingError
from stereoloc_gym.sensing import sensors
from stereoloc_gym.sensing.frames import GnssSample, SensorFrame
from stereoloc_gym.sources.log_maps import frame_sensor_data, lidar_map, stereo_mapping_pass
from stereoloc_gym.sources.scene import scenario_world_and_map
from stereoloc_gym.world.types import Trajectory

__all__ = [
    "RecordedSource",
    "clip_recording",
    "load_log",
    "log_map",
    "log_rate_hz",
    "scenario_recording",
    "split_frames",
    "take_frames",
    "trajectory_from_poses",
]


# --------------------------------------------------------------------------- helpers


def trajectory_from_poses(
    t_s: NDArray[np.float64], world_T_vehicle: NDArray[np.float64]
) -> Trajectory:
    """The :class:`Trajectory` of a pose sequence, with speed and yaw rate derived.

    Forward speed is the finite-difference velocity (``numpy.gradient``: central
    inside, one-sided at the ends) projected on the vehicle's x axis; yaw rate the
    finite difference of the unwrapped yaw of that axis.

    Args:
        t_s: ``(T,)`` strictly increasing timestamps, seconds (``T >= 2``).
        world_T_vehicle: ``(T, 4, 4)`` poses.

    Returns:
        A new :class:`Trajectory` (inputs are not modified).
    """
    t = np.asarray(t_s, dtype=np.float64)
    W = np.asarray(world_T_vehicle, dtype=np.float64)
    if len(t) < 2:
        raise InvalidValueError(f"need at least 2 poses to derive speeds, got {len(t)}")
    vel = np.gradient(W[:, :3, 3], t, axis=0)
    fwd = W[:, :3, 0]
    speed = np.einsum("ij,ij->i", vel, fwd)
    yaw = np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))
    yaw_rate = np.gradient(yaw, t)
    return Trajectory(
        t_s=t.copy(), world_T_vehicle=W.copy(), speed_mps=speed, yaw_rate_rps=yaw_rate
    )


def clip_recording(recording: Recording, first_frame: int, num_frames: int) -> Recording:
    """Frames ``first_frame .. first_frame + num_frames - 1`` of a recording (0 = all
    from ``first_frame``), timestamps shifted to start at 0.

    Raises:
        ValueError: naming ``log.first_frame`` / ``log.num_frames`` when the clip is
            not inside the recording.
    """
    n = len(recording)
    if not 0 <= first_frame < n:
        raise InvalidValueError(f"log.first_frame = {first_frame} is outside the log's {n} frames")
    stop = n if num_frames == 0 else first_frame + num_frames
    if num_frames < 0 or stop > n:
        raise InvalidValueError(
            f"log.num_frames = {num_frames} from log.first_frame = {first_frame} asks for "
            f"frames up to {stop - 1}; the log has {n}"
        )
    if first_frame == 0 and stop == n:
        return recording
    s = slice(first_frame, stop)
    g = recording.gnss
    return dataclasses.replace(
        recording,
        t_s=recording.t_s[s] - recording.t_s[first_frame],
        world_T_vehicle=recording.world_T_vehicle[s].copy(),
        frames=recording.frames[s],
        gnss=None
        if g is None
        else RecordedGnss(g.valid[s], g.position_m[s], g.rpy_rad[s], g.sigma_m[s]),
        odometry=None if recording.odometry is None else recording.odometry[s].copy(),
    )


def take_frames(recording: Recording, index: NDArray[np.intp], step: int = 1) -> Recording:
    """The frames ``index`` of a recording (increasing), timestamps shifted to start at 0.

    Args:
        recording: the drive.
        index: ``(M,)`` increasing frame indices into ``recording`` (``M >= 1``).
        step: the spacing of ``index`` when it is regular, which divides the log's
            stated ``rate_hz`` (1: the rate is kept).

    Returns:
        A new :class:`Recording` with the frames' files, poses, GNSS readings and
        odometry (each frame keeps its ``frame_id``, so errors name the log's frame).

    Raises:
        ValueError: on an empty, unsorted or out-of-range ``index``.
    """
    idx = np.asarray(index, dtype=np.intp)
    n = len(recording)
    if idx.ndim != 1 or not len(idx) or idx[0] < 0 or idx[-1] >= n or np.any(np.diff(idx) <= 0):
        raise InvalidValueError(
            f"{recording.root}: frames {idx.tolist()} are not increasing indices into the "
            f"log's {n} frames"
        )
    g = recording.gnss
    return dataclasses.replace(
        recording,
        t_s=recording.t_s[idx] - recording.t_s[idx[0]],
        world_T_vehicle=recording.world_T_vehicle[idx].copy(),
        frames=tuple(recording.frames[i] for i in idx),
        gnss=None
        if g is None
        else RecordedGnss(g.valid[idx], g.position_m[idx], g.rpy_rad[idx], g.sigma_m[idx]),
        odometry=None if recording.odometry is None else recording.odometry[idx].copy(),
        rate_hz=None if recording.rate_hz is None else recording.rate_hz / step,
    )


def split_frames(recording: Recording, step: int, phase: int) -> tuple[Recording, Recording]:
    """A clip's frames split into those an episode replays and the others.

    The episode replays frames ``phase, phase + step, phase + 2 step, ...``
    (``log.frame_step``, ``log.frame_phase``); the rest are the frames a
    ``map.kind = "stereo_other_frames"`` map is built from. With ``step = 2, phase =
    1``: localize on the odd frames, map from the even ones.

    Returns:
        ``(replayed, others)``; for ``step = 1`` both are ``recording`` itself
        (nothing is held out: :func:`log_map` refuses a ``"stereo_other_frames"`` map).

    Raises:
        ValueError: naming ``log.frame_step`` / ``log.frame_phase`` when the phase is
            not below the step or the clip has no frame at it.
    """
    if step < 1:
        raise InvalidValueError(f"log.frame_step must be >= 1, got {step}")
    if not 0 <= phase < step:
        raise InvalidValueError(
            f"log.frame_phase = {phase} must be in [0, log.frame_step = {step})"
        )
    n = len(recording)
    if phase >= n:
        raise InvalidValueError(f"log.frame_phase = {phase}: the clip has only {n} frames")
    replayed_idx = np.arange(phase, n, step)
    if step == 1:
        return recording, recording
    others_idx = np.setdiff1d(np.arange(n), replayed_idx)
    return take_frames(recording, replayed_idx, step), take_frames(recording, others_idx)


@functools.lru_cache(maxsize=8)
def load_log(fmt: str, path: str, poses_file: str = "", rate_hz: float = 10.0) -> Recording:
    """Read a log (cached per arguments).

    Args:
        fmt: ``"native"``, ``"kitti_odometry"`` or ``"kitti_raw"``.
        path: the log directory.
        poses_file: ground-truth poses file (``"kitti_odometry"``; empty: default).
        rate_hz: frame rate for formats without timestamps.
    """
    if fmt == "native":
        from stereoloc_gym.recordings.native import read_native

        return read_native(path)
    try:
        from stereoloc_gym.recordings import kitti
    except ImportError as exc:
        raise RecordingError(f"{path}: the {fmt!r} reader is not available ({exc})") from None
    if fmt == "kitti_odometry":
        return kitti.read_kitti_odometry(Path(path), Path(poses_file) if poses_file else None,
                                         rate_hz=rate_hz)  # fmt: skip
    if fmt == "kitti_raw":
        return kitti.read_kitti_raw(Path(path))
    raise InvalidValueError(f"log.format: unknown format {fmt!r}")


def scenario_recording(scenario: Scenario) -> Recording:
    """The clip of the log a ``world.kind = "log"`` scenario replays.

    Raises:
        ScenarioError: naming the scenario file and the key, when the clip does not fit.
        RecordingError: naming the file, when the log is malformed.
    """
    cfg = scenario.log
    where = scenario.source_file or scenario.name
    poses = resolve_log_poses_file(scenario)
    rec = load_log(cfg.format, str(resolve_log_path(scenario)), str(poses or ""),
                   log_rate_hz(scenario))  # fmt: skip
    try:
        clip = clip_recording(rec, cfg.first_frame, cfg.num_frames)
        return split_frames(clip, cfg.frame_step, cfg.frame_phase)[0]
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def log_rate_hz(scenario: Scenario) -> float:
    """The frame rate of the log itself, Hz: the episode's ``rate_hz`` times
    ``log.frame_step`` (used to time logs without timestamps)."""
    return float(scenario.rate_hz) * scenario.log.frame_step


@functools.lru_cache(maxsize=8)
def _log_map(
    log_cfg: LogConfig, map_cfg: MapConfig, stereo_cfg: StereoConfig, path: str, poses: str,
    rate_hz: float,
) -> MapModel:  # fmt: skip
    clip = clip_recording(
        load_log(log_cfg.format, path, poses, rate_hz), log_cfg.first_frame, log_cfg.num_frames
    )
    replayed, others = split_frames(clip, log_cfg.frame_step, log_cfg.frame_phase)
    if map_cfg.kind in ("stereo", "stereo_other_frames"):
        if map_cfg.kind == "stereo_other_frames" and log_cfg.frame_step < 2:
            raise InvalidValueError(
                'map.kind = "stereo_other_frames" maps from the frames the episode does '
                "not replay: needs log.frame_step >= 2 (e.g. 2: localize on every other "
                "frame, map from the rest)"
            )
        pts = stereo_mapping_pass(
            replayed if map_cfg.kind == "stereo" else others, stereo_cfg,
            voxel_m=map_cfg.voxel_m, stride=map_cfg.mapping_stride,
            max_range_m=map_cfg.max_range_m, min_views=map_cfg.mapping_min_views,
        )  # fmt: skip
    elif map_cfg.kind == "lidar":
        pts = lidar_map(clip, voxel_m=map_cfg.voxel_m, max_range_m=map_cfg.max_range_m)
    else:
        raise InvalidValueError(f"map.kind {map_cfg.kind!r} is not built from a log")
    pts.setflags(write=False)
    return MapModel(kind="points", points_m=pts)


def log_map(scenario: Scenario) -> MapModel:
    """The map a ``world.kind = "log"`` scenario builds from its log (cached per
    scenario content, so several envs of one scenario build it once)."""
    poses = resolve_log_poses_file(scenario)
    return _log_map(
        scenario.log, scenario.map, scenario.stereo, str(resolve_log_path(scenario)),
        str(poses or ""), log_rate_hz(scenario),
    )  # fmt: skip


def _check_rate(recording: Recording, rate_hz: float, where: str) -> None:
    if len(recording) < 2:
        return
    dt = float(np.median(np.diff(recording.t_s)))
    if abs(dt * rate_hz - 1.0) > 0.1:
        raise ScenarioError(
            f"{where}: rate_hz = {rate_hz} does not match the log {recording.root} "
            f"(median frame interval {dt:.6g} s)"
        )


# --------------------------------------------------------------------------- source


class RecordedSource:
    """An :class:`~stereoloc_gym.sources.protocol.EpisodeSource` replaying a recording.

    Args:
        recording: the drive (already clipped to the frames to replay).
        scenario: sets the map, the GNSS/odometry models, the outage script and
            ``episode_frames`` (at most the recording's frames; 0 plays them all).
        map_model: use this map instead of the scenario's.

    Attributes:
        bounds_xy: ``(2, 2)`` extent for the env's pose box: the recording's own when
            it states one, else the trajectory and the map with 50 m around.

    Raises:
        ScenarioError: naming ``episode_frames`` when the scenario asks for more
            frames than the recording has, or ``rate_hz`` when it does not match.
    """

    def __init__(
        self, recording: Recording, scenario: Scenario, *, map_model: MapModel | None = None
    ) -> None:
        where = scenario.source_file or scenario.name
        self.recording = recording
        self.scenario = scenario
        self.rig = recording.rig
        self.rate_hz = float(recording.rate_hz or scenario.rate_hz)
        _check_rate(recording, self.rate_hz, where)
        n = len(recording)
        if n < 2:
            raise ScenarioError(f"{where}: the log {recording.name!r} has {n} frame; need >= 2")
        if scenario.episode_frames > n:
            raise ScenarioError(
                f"{where}: episode_frames = {scenario.episode_frames} asks for more frames "
                f"than the log {recording.name!r} gives ({n}, after log.first_frame and "
                "log.num_frames)"
            )
        self.num_frames = scenario.episode_frames or n
        self._zones: dict[str, NDArray[np.float64]] = {}
        world_bounds = None
        if map_model is not None:
            self.map_model = map_model
        elif scenario.world.kind == "log":
            self.map_model = log_map(scenario)
        else:
            world, self.map_model = scenario_world_and_map(scenario)
            self._zones = world.zones
            world_bounds = world.bounds_xy
        self.bounds_xy = self._bounds(world_bounds)
        self._traj = trajectory_from_poses(
            recording.t_s[: self.num_frames], recording.world_T_vehicle[: self.num_frames]
        )
        self.gnss: RecordedGnss | None = None
        self.odometry: NDArray[np.float64] | None = None

    def _bounds(self, world_bounds: NDArray[np.float64] | None) -> NDArray[np.float64]:
        if self.recording.bounds_xy is not None:
            return np.asarray(self.recording.bounds_xy, dtype=np.float64).copy()
        if world_bounds is not None:
            return np.asarray(world_bounds, dtype=np.float64).copy()
        xy = self.recording.world_T_vehicle[:, :2, 3]
        if self.map_model.points_m is not None and len(self.map_model.points_m):
            xy = np.concatenate([xy, self.map_model.points_m[:, :2].astype(np.float64)])
        return np.array([xy.min(axis=0) - 50.0, xy.max(axis=0) + 50.0])

    def reset(self, rng: np.random.Generator) -> None:
        """Start an episode: GNSS and odometry for every frame from ``rng``'s children."""
        s = self.scenario
        traj = self._traj
        _, _, r_gnss, r_odo, _ = child_rngs(rng, 5)
        xy = traj.world_T_vehicle[:, :2, 3]
        outage = sensors.outage_mask(traj.t_s, xy, s.outages, self._zones)
        n = self.num_frames
        rec = self.recording
        if rec.gnss is not None and s.log.gnss == "recorded":
            valid = np.asarray(rec.gnss.valid[:n], dtype=bool) & ~outage
            keep = valid[:, None]
            self.gnss = RecordedGnss(
                valid=valid,
                position_m=np.where(keep, rec.gnss.position_m[:n], 0.0),
                rpy_rad=np.where(keep, rec.gnss.rpy_rad[:n], 0.0),
                sigma_m=np.where(valid, rec.gnss.sigma_m[:n], 0.0),
            )
        else:
            g = sensors.simulate_gnss(traj, s.gnss, outage, np.ones(n), r_gnss)
            self.gnss = RecordedGnss(
                valid=np.asarray(g.valid), position_m=np.asarray(g.world_p_antenna),
                rpy_rad=np.asarray(g.rpy_rad), sigma_m=np.asarray(g.sigma_m),
            )  # fmt: skip
        if rec.odometry is not None:
            self.odometry = np.asarray(rec.odometry[:n], dtype=np.float64)
        else:
            o = sensors.simulate_odometry(traj, s.odometry, r_odo)
            self.odometry = np.stack([o.speed_mps, o.yaw_rate_rps], axis=1)

    def _require_episode(self) -> tuple[RecordedGnss, NDArray[np.float64]]:
        if self.gnss is None or self.odometry is None:
            raise StateError("RecordedSource.frame() called before reset()")
        return self.gnss, self.odometry

    def frame(self, k: int, *, labels: bool = False) -> SensorFrame:
        """Frame ``k``, loaded from the log's files (``labels`` are never known)."""
        g, odo = self._require_episode()
        if not 0 <= k < self.num_frames:
            raise FrameIndexError(f"frame {k} outside the episode of {self.num_frames} frames")
        left, right, depth, disp = frame_sensor_data(self.recording, k)
        return SensorFrame(
            index=k,
            t_s=float(self.recording.t_s[k]),
            left=left,
            right=right,
            depth_m=depth,
            gnss=GnssSample.from_arrays(g.valid, g.position_m, g.rpy_rad, g.sigma_m, k),
            speed_mps=float(odo[k, 0]),
            yaw_rate_rps=float(odo[k, 1]),
            world_T_vehicle_true=self.recording.world_T_vehicle[k].copy(),
            disparity_px=disp,
        )

    def true_trajectory(self) -> NDArray[np.float64]:
        return self.recording.world_T_vehicle[: self.num_frames].copy()

    def gnss_valid(self) -> NDArray[np.bool_]:
        g, _ = self._require_episode()
        return np.asarray(g.valid, dtype=bool).copy()

    def close(self) -> None:
        """Nothing to release: frames are read from disk on demand."""
