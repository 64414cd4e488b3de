"""Fixtures of the whole-approach tracker tests: a context without rendering, and
urban_grid episodes played with a tracker."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import ServiceUnavailableError
from stereoloc_gym.localization.problem import FrameSensors, LocalizationProblem, make_problem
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


def env_tracker_context(u: Any) -> TrackerContext:
    """The env's tracker context (built here where the env does not give one)."""
    if hasattr(u, "tracker_context"):
        return u.tracker_context()
    services = MapServices(
        scenario=u.scenario.name,
        map_model=u.source.map_model,
        available=("images", "virtual_view"),
        view=lambda T, full: u.map_renderer.view(T, full_resolution=full),
        vehicle_T_camera=u.tracker_rig.vehicle_T_camera,
    )
    return TrackerContext(
        scenario=u.scenario.name, rig=u.tracker_rig, rate_hz=float(u.source.rate_hz),
        config=u.scenario.tracker, services=services, frames=int(u.source.num_frames),
    )  # fmt: skip


def frame_problem(u: Any, budget: int | None) -> LocalizationProblem:
    """The frame's problem with its camera images (the env's, where it gives them)."""
    p = u.problem(max_evaluations=budget)
    try:
        p.left_image  # noqa: B018
        return p
    except ServiceUnavailableError:
        pass
    f = u._frame
    return make_problem(
        f, u._stereo, u.map_renderer, u.tracker_rig, u.scenario.cost,
        dt_s=1.0 / u.source.rate_hz,
        previous_estimates=np.array(u._estimates[-2:]).reshape(-1, 4, 4),
        max_evaluations=budget, backend=u.cost_backend, caster_factory=lambda: u.ray_caster,
        sensors=FrameSensors(u.scenario.name, left=f.left, right=f.right),
    )  # fmt: skip


@pytest.fixture
def play() -> Callable[..., list[dict[str, Any]]]:
    """``play(tracker, seed, frames, **overrides)``: one urban_grid episode, per-frame
    records (frame, mode, gnss, t_m, r_deg, ms, info)."""

    def run(name: str, seed: int, frames: int, **overrides: Any) -> list[dict[str, Any]]:
        env = gym.make(
            "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=frames,
            images=True, **overrides,
        )  # fmt: skip
        try:
            env.reset(seed=seed)
            u = env.unwrapped
            tracker = make_tracker(name, env_tracker_context(u), u.np_random.spawn(1)[0])
            out = []
            for _ in range(frames):
                ts = tracker.step(frame_problem(u, u.scenario.tracker.budget))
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
