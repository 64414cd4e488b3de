"""Fixtures of the whole-approach tracker tests.

* ``laser_env``: a ``StereoLoc-v0`` env with the laser services: the real scan of the
  synthetic world at the true pose (:func:`~stereoloc_gym.sensing.laser_sim.scan_world`)
  on every frame's problem, and the map's virtual scan
  (:func:`~stereoloc_gym.sensing.laser_sim.map_scanner`) in the tracker context.
* ``vision_context``, ``depth_only_context``: contexts built without rendering, for
  construction checks.
* ``play``: an urban_grid episode played with a tracker by name, per-frame records
  (with the tracker's info, which :func:`~stereoloc_gym.envs.episode.run_episode` does
  not keep).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.envs.stereoloc import StereoLocEnv
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.sensing.laser import LaserConfig
from stereoloc_gym.sensing.laser_sim import map_scanner, scan_world
from stereoloc_gym.trackers.protocol import MapServices, TrackerContext
from stereoloc_gym.trackers.registry import make_tracker

#: Stream of the laser's range noise (beside the episode seed and the frame).
LASER_STREAM = 0x6C6173


class LaserEnv(StereoLocEnv):
    """``StereoLoc-v0`` on a synthetic source, with ``laser`` and ``virtual_scan``."""

    def __init__(self, *args, laser: LaserConfig | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.laser_config = laser or LaserConfig()
        self._map_scanner = None

    def services(self) -> frozenset[str]:
        return super().services() | {"laser", "virtual_scan"}

    def _frame_sensors(self):
        base = super()._frame_sensors()
        k = self._k
        src = self.source
        cfg = self.laser_config
        T = src.trajectory.world_T_vehicle[k] @ cfg.vehicle_T_laser
        rng = np.random.default_rng([int(self.np_random_seed) % 2**63, LASER_STREAM, k])
        return dataclasses.replace(
            base, laser=lambda: scan_world(src.world, src.actors, k, T, cfg, rng)
        )

    def tracker_context(self):
        ctx = super().tracker_context()
        if self._map_scanner is None:
            self._map_scanner = map_scanner(self.source.map_model, self.laser_config)
        s = ctx.services
        services = MapServices(
            scenario=s.scenario,
            map_model=s.map,
            available=s.available,
            view=lambda T, full: self.map_renderer.view(T, full_resolution=full),
            vehicle_T_camera=self.tracker_rig.vehicle_T_camera,
            laser_config=self.laser_config,
            scan=self._map_scanner.scan,
        )
        return dataclasses.replace(ctx, services=services)


@pytest.fixture
def laser_env():
    """Factory of :class:`LaserEnv` (closed after the test)."""
    envs: list[LaserEnv] = []

    def _make(scenario: str = "urban_grid", **overrides) -> LaserEnv:
        env = LaserEnv(scenario, **overrides)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def _context(available: tuple[str, ...]) -> TrackerContext:
    sc = load_scenario("urban_grid")
    rig = StereoRig.from_config(sc.rig)
    services = MapServices(
        scenario="urban_grid",
        map_model=MapModel(kind="points", points_m=np.zeros((1, 3), np.float32)),
        available=available,
        view=None,
        vehicle_T_camera=rig.vehicle_T_camera,
    )
    return TrackerContext("urban_grid", rig, sc.rate_hz, sc.tracker, services)


@pytest.fixture
def vision_context() -> TrackerContext:
    """A context that claims images and virtual views (for construction checks only)."""
    return _context(("images", "virtual_view"))


@pytest.fixture
def depth_only_context() -> TrackerContext:
    """A context of a scenario with neither images nor virtual views."""
    return _context(())


@pytest.fixture
def play() -> Callable[..., list[dict[str, Any]]]:
    """``play(tracker, seed, frames, **overrides)``: one urban_grid episode, per-frame
    records (frame, mode, gnss, t_m, r_deg, ms, info)."""

    def run(name: str, seed: int, frames: int, **overrides: Any) -> list[dict[str, Any]]:
        env = gym.make(
            "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=frames,
            **overrides,
        )  # fmt: skip
        try:
            env.reset(seed=seed)
            u = env.unwrapped
            tracker = make_tracker(name, u.tracker_context(), u.np_random.spawn(1)[0])
            out = []
            for _ in range(frames):
                ts = tracker.step(u.problem(max_evaluations=u.scenario.tracker.budget))
                _, _, _, _, info = env.step(u.encode_pose(ts.estimate))
                e = info["errors"]
                out.append({
                    "frame": int(info["frame"]), "mode": ts.mode,
                    "gnss": bool(info["gnss_valid"]), "t_m": float(e["translation_m"]),
                    "r_deg": float(e["rotation_deg"]), "ms": float(ts.search_ms),
                    "info": ts.info,
                })  # fmt: skip
            return out
        finally:
            env.close()

    return run
