"""A ``StereoLoc-v0`` env with the laser services: the real scan of the synthetic world
at the true pose (:func:`~stereoloc_gym.sensing.laser_sim.scan_world`) on every frame's
problem, and the map's virtual scan
(:func:`~stereoloc_gym.sensing.laser_sim.map_scanner`) in the tracker context."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from stereoloc_gym.envs.stereoloc import StereoLocEnv
from stereoloc_gym.sensing.laser import LaserConfig
from stereoloc_gym.sensing.laser_sim import map_scanner, scan_world
from stereoloc_gym.trackers.protocol import MapServices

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
