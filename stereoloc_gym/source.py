"""Episode sources: where the env reads each frame from.

The env consumes an :class:`EpisodeSource`: a rig, a map, and per frame a
:class:`SensorFrame` (stereo images and/or depth, GNSS-INS reading with its validity,
odometry, timestamp) plus the ground truth that only the scorer sees. The synthetic
world is one source (:class:`SyntheticSource`); recorded drives are others. Nothing
in the env or the trackers may assume the world is synthetic.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.geometry import xyzrpy_to_matrix
from stereoloc_gym.render import MapModel, WorldRenderer
from stereoloc_gym.rig import StereoRig
from stereoloc_gym.scenario import (
    MapConfig,
    Scenario,
    WorldConfig,
    resolve_relative,
    resolve_world_path,
)
from stereoloc_gym.world.types import Actor, Trajectory, World


@dataclass(frozen=True)
class GnssSample:
    """One frame's GNSS-INS reading.

    Fill rule: when ``valid`` is False the receiver has no fix and the numeric fields
    are zeros (never NaN, so observations stay inside their space); consumers must
    check ``valid``.

    Attributes:
        valid: a fix is available.
        position_m: ``(3,) float64`` antenna position in the world frame.
        rpy_rad: ``(3,) float64`` INS roll, pitch, yaw.
        sigma_m: reported horizontal 1-sigma, metres.
    """

    valid: bool
    position_m: NDArray[np.float64]
    rpy_rad: NDArray[np.float64]
    sigma_m: float

    @property
    def world_T_vehicle(self) -> NDArray[np.float64]:
        """``(4, 4)`` pose of the reading (identity when invalid)."""
        if not self.valid:
            return np.eye(4)
        return xyzrpy_to_matrix(np.concatenate([self.position_m, self.rpy_rad]))


@dataclass(frozen=True)
class SensorFrame:
    """Everything the sensors deliver at one frame, plus the hidden ground truth.

    Attributes:
        index: frame index.
        t_s: timestamp, seconds from episode start.
        left, right: ``(H, W, 3) uint8`` rectified images, or ``None``.
        depth_m: ``(H, W) float32`` stereo depth already computed by the source (0 =
            invalid), or ``None`` to have the env run the stereo matcher on the images.
        gnss: the GNSS-INS reading.
        speed_mps, yaw_rate_rps: odometry (always available).
        world_T_vehicle_true: ``(4, 4)`` ground truth, for the scorer only.
        true_depth_m: ``(H, W) float32`` exact depth where the source knows it.
        labels: ``(H, W) uint8`` semantic labels where the source knows them.
        disparity_px: ``(H, W) float32`` the matcher's disparity (pixels, NaN =
            invalid) where the source has it (a replayed log); the env then uses it
            instead of ``depth_m``, so a replay sees exactly the numbers the matcher
            gave.
    """

    index: int
    t_s: float
    left: NDArray[np.uint8] | None
    right: NDArray[np.uint8] | None
    depth_m: NDArray[np.float32] | None
    gnss: GnssSample
    speed_mps: float
    yaw_rate_rps: float
    world_T_vehicle_true: NDArray[np.float64]
    true_depth_m: NDArray[np.float32] | None = None
    labels: NDArray[np.uint8] | None = None
    disparity_px: NDArray[np.float32] | None = None


class EpisodeSource(Protocol):
    """What the env needs from a recording or a simulator."""

    rig: StereoRig
    map_model: MapModel
    rate_hz: float
    num_frames: int

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode; all randomness comes from ``rng``."""

    def frame(self, k: int, *, labels: bool = False) -> SensorFrame:
        """Frame ``k`` of the current episode."""

    def true_trajectory(self) -> NDArray[np.float64]:
        """``(T, 4, 4)`` ground truth of the episode (scorer and plots only)."""

    def gnss_valid(self) -> NDArray[np.bool_]:
        """``(T,) bool`` GNSS validity of every frame of the episode."""

    def close(self) -> None:
        """Release resources (renderers, files)."""


@functools.lru_cache(maxsize=8)
def build_world(cfg: WorldConfig, mesh_path: str = "") -> World:
    """The static world of a scenario (cached: it depends on the scenario only).

    Args:
        cfg: the scenario's ``[world]``.
        mesh_path: the resolved world file for the ``mesh`` and ``cityjson`` kinds.
    """
    if cfg.kind == "procedural":
        from stereoloc_gym.world.city import generate_city

        return generate_city(cfg.city, cfg.seed)
    if cfg.kind == "cityjson":
        from stereoloc_gym.world.city_model import city_world
        from stereoloc_gym.world.cityjson import load_cityjson

        model = load_cityjson(Path(mesh_path), lod=cfg.cityjson_lod or None)
        return city_world(model, cfg.seed)

    from stereoloc_gym.world.mesh_io import load_mesh_world

    return load_mesh_world(Path(mesh_path))


@functools.lru_cache(maxsize=8)
def build_map(
    world_cfg: WorldConfig, map_cfg: MapConfig, mesh_path: str = "", map_path: str = ""
) -> MapModel:
    """The prior map handed to trackers (cached per scenario).

    Args:
        world_cfg, map_cfg: the scenario's ``[world]`` and ``[map]``.
        mesh_path: the resolved world file (see :func:`build_world`).
        map_path: the resolved point-cloud file for ``map.kind = "file"``.
    """
    if map_cfg.kind == "file":
        from stereoloc_gym.world.pointcloud_io import read_point_cloud

        pts = read_point_cloud(Path(map_path), offset_m=map_cfg.offset_m)
        return MapModel(kind="points", points_m=pts)
    world = build_world(world_cfg, mesh_path)
    if map_cfg.kind == "mesh":
        return MapModel(kind="mesh", parts=world.parts)
    from stereoloc_gym.world.mesh_io import sample_point_map

    rng = np.random.default_rng([world_cfg.seed, 0x6D6170])
    return MapModel(kind="points", points_m=sample_point_map(world, map_cfg, rng))


def scenario_world_and_map(scenario: Scenario) -> tuple[World, MapModel]:
    """The static world and the prior map of a scenario whose world is not a log
    (both cached), with every file the scenario names resolved against it."""
    world_file = resolve_world_path(scenario)
    mesh = str(world_file) if world_file is not None else ""
    map_file = str(resolve_relative(scenario, scenario.map.file)) if scenario.map.file else ""
    world = build_world(scenario.world, mesh)
    return world, build_map(scenario.world, scenario.map, mesh, map_file)


def _child_rngs(rng: np.random.Generator, n: int) -> list[np.random.Generator]:
    seeds = rng.integers(0, 2**63 - 1, size=n)
    return [np.random.default_rng(int(s)) for s in seeds]


class SyntheticSource:
    """A simulated drive through a scenario's world.

    Per episode (:meth:`reset`) it draws the route, the clutter, the GNSS-INS and
    odometry noise and the stereo noise from independent child generators of the
    episode generator, so changing one never shifts the draws of another.

    Args:
        scenario: the loaded scenario.
        backend: rendering backend (``"pyrender"``).
    """

    def __init__(self, scenario: Scenario, backend: str = "pyrender") -> None:
        self.scenario = scenario
        self.rate_hz = scenario.rate_hz
        self.num_frames = scenario.episode_frames
        self.rig = StereoRig.from_config(scenario.rig)
        self.world, self.map_model = scenario_world_and_map(scenario)
        self._backend = backend
        self._renderer: WorldRenderer | None = None
        self.trajectory: Trajectory | None = None
        self.actors: tuple[Actor, ...] = ()

    def reset(self, rng: np.random.Generator) -> None:
        from stereoloc_gym import sensors
        from stereoloc_gym.world.clutter import generate_clutter
        from stereoloc_gym.world.route import generate_route

        s = self.scenario
        r_route, r_clutter, r_gnss, r_odo, self._r_stereo = _child_rngs(rng, 5)
        self.trajectory = traj = generate_route(
            self.world, s.route, s.rate_hz, s.episode_frames, r_route
        )
        self.actors = generate_clutter(self.world, traj, s.clutter, r_clutter)
        xy = traj.world_T_vehicle[:, :2, 3]
        self.outage = sensors.outage_mask(traj.t_s, xy, s.outages, self.world.zones)
        self.gnss = sensors.simulate_gnss(
            traj, s.gnss, self.outage, self.world.sky_openness(xy), r_gnss
        )
        self.odometry = sensors.simulate_odometry(traj, s.odometry, r_odo)
        if self._renderer is None:
            # the noise model perturbs the rendered depth: it must be exact at pixel
            # centres, so that mode renders single-sampled (aliased colour)
            msaa = self.scenario.stereo.mode == "sgbm"
            self._renderer = WorldRenderer(
                self.world.parts, self.actors, self.rig, self._backend, multisample=msaa
            )
        else:
            self._renderer.set_actors(self.actors)
        self._stereo_noise_seeds = self._r_stereo.integers(0, 2**63 - 1, size=len(traj))

    def _require_episode(self) -> Trajectory:
        if self.trajectory is None:
            raise RuntimeError("SyntheticSource.frame() called before reset()")
        return self.trajectory

    def frame(self, k: int, *, labels: bool = False) -> SensorFrame:
        from stereoloc_gym.stereo import noise_model_depth

        traj = self._require_episode()
        if not 0 <= k < len(traj):
            raise IndexError(f"frame {k} outside the episode of {len(traj)} frames")
        if self._renderer is None:
            raise RuntimeError("SyntheticSource.frame() called after close()")
        self._renderer.set_frame(k)
        world_T_left = traj.world_T_vehicle[k] @ self.rig.vehicle_T_camera
        sgbm = self.scenario.stereo.mode == "sgbm"
        left = self._renderer.render(world_T_left, color=True, labels=labels)
        right = None
        depth = None
        if sgbm:
            right = self._renderer.render(world_T_left @ self.rig.left_T_right, color=True).color
        else:
            res = noise_model_depth(
                left.depth_m,
                self.scenario.stereo,
                self.rig.fx,
                self.rig.baseline_m,
                self.rig.max_depth_m,
                np.random.default_rng(int(self._stereo_noise_seeds[k])),
            )
            depth = res.depth_m
        g = self.gnss
        return SensorFrame(
            index=k,
            t_s=float(traj.t_s[k]),
            left=left.color,
            right=right,
            depth_m=depth,
            gnss=GnssSample(
                valid=bool(g.valid[k]),
                position_m=np.array(g.world_p_antenna[k], dtype=np.float64),
                rpy_rad=np.array(g.rpy_rad[k], dtype=np.float64),
                sigma_m=float(g.sigma_m[k]),
            ),
            speed_mps=float(self.odometry.speed_mps[k]),
            yaw_rate_rps=float(self.odometry.yaw_rate_rps[k]),
            world_T_vehicle_true=traj.world_T_vehicle[k].copy(),
            true_depth_m=left.depth_m,
            labels=left.labels,
        )

    def true_trajectory(self) -> NDArray[np.float64]:
        return self._require_episode().world_T_vehicle.copy()

    def gnss_valid(self) -> NDArray[np.bool_]:
        self._require_episode()
        return np.asarray(self.gnss.valid, dtype=bool).copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_source(scenario: Scenario, backend: str = "pyrender") -> EpisodeSource:
    """The episode source a scenario describes: a replayed log for
    ``world.kind = "log"``, else the synthetic world.

    Raises:
        ScenarioError: naming the key, when the log does not fit the scenario.
        RecordingError: naming the file, when the log is malformed.
    """
    if scenario.world.kind == "log":
        from stereoloc_gym.logs.replay import RecordedSource, scenario_recording

        return RecordedSource(scenario_recording(scenario), scenario)
    return SyntheticSource(scenario, backend)
