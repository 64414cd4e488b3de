"""Fixtures of the whole-approach tracker tests.

* ``vision_context``, ``depth_only_context``: contexts built without rendering, for
  construction checks.
* ``rig``, ``street``: the default rig and a synthetic street of poses and facade
  landmarks (the City GPS tests).
* ``play``: an urban_grid episode played with a tracker by name, per-frame records
  (with the tracker's info, which :func:`~stereoloc_gym.envs.episode.run_episode` does
  not keep).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.schema import RigConfig
from stereoloc_gym.core.geometry import xyzrpy_to_matrix
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.trackers.protocol import MapServices, TrackerContext
from stereoloc_gym.trackers.registry import make_tracker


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


@pytest.fixture(scope="session")
def rig() -> StereoRig:
    """The ``default`` preset (640 x 192, fx 358 px, 0.54 m baseline)."""
    return StereoRig.from_config(RigConfig())


def _street(rng: np.random.Generator, n_poses: int = 15, n_points: int = 400):
    """Poses along a gently curving street and landmarks on its two facades.

    Returns:
        ``(world_T_vehicle (N, 4, 4), points (M, 3))``.
    """
    xyzrpy = np.zeros((n_poses, 6))
    xyzrpy[:, 0] = np.arange(n_poses) * 1.0
    xyzrpy[:, 5] = np.linspace(0.0, 0.05, n_poses)
    xyzrpy[:, 2] = 1.7
    T = xyzrpy_to_matrix(xyzrpy)
    x = rng.uniform(5.0, n_poses + 25.0, n_points)
    side = rng.choice([-1.0, 1.0], n_points)
    y = side * 7.0 + rng.normal(0.0, 0.2, n_points)
    z = rng.uniform(0.5, 10.0, n_points)
    return T, np.column_stack([x, y, z])


@pytest.fixture(scope="session")
def street():
    """``street(rng, n_poses=15, n_points=400) -> (world_T_vehicle, points)``: poses
    along a gently curving street and landmarks on its two facades."""
    return _street
