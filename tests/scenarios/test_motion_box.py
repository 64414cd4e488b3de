"""Every shipped scenario's true motion fits its tracker's search box.

The tracker searches each frame within ``+-search_limits`` of the previous estimate
(:func:`~stereoloc_gym.tracking.task.search_limits`: forward, lateral and vertical
metres from ``max_speed_mps`` and ``lateral_fraction``, yaw from ``max_yaw_rate_dps``,
roll and pitch from ``max_roll_pitch_deg``). A route that moves more than that between
two frames cannot be followed by any optimizer: the truth is outside the box. That is
how urban_canyon's 40 deg/s turns (4 m/s on the corner arcs of 9 m streets) ended
every tracker's run at its first turn while the box held the default 30 deg/s.

Synthetic scenarios are checked on the routes of :data:`SEEDS` episode seeds (the
route alone is drawn: nothing is rendered), log scenarios on their recorded truth.
The scenarios are discovered, so one added later is covered.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.core.geometry import relative_delta
from stereoloc_gym.sources.synthetic import SyntheticSource
from stereoloc_gym.tracking.task import search_limits

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
SCENARIOS = sorted(SCENARIO_DIR.glob("*.toml"))
SEEDS = (0, 1, 2, 3, 4)
AXES = ("forward m", "lateral m", "vertical m", "roll rad", "pitch rad", "yaw rad")


def _true_trajectories(path: Path) -> list[np.ndarray]:
    """``(T, 4, 4)`` world_T_vehicle of each checked episode."""
    s = load_scenario(path)
    if s.world.kind == "log":
        env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(path))
        try:
            return [env.unwrapped.source.true_trajectory()]
        finally:
            env.close()
    src = SyntheticSource(s)
    out = []
    for seed in SEEDS:
        src.reset(np.random.default_rng(seed))  # the env's np_random for this seed
        out.append(src.true_trajectory())
    src.close()
    return out


def box_excess(path: Path) -> list[str]:
    """Each (episode, axis) whose largest inter-frame motion is beyond the box."""
    s = load_scenario(path)
    limits = search_limits(s.tracker, 1.0 / s.rate_hz)
    defects = []
    for i, T in enumerate(_true_trajectories(path)):
        d = np.abs(relative_delta(T[:-1], T[1:]))  # motion of frame k in frame k-1's frame
        worst = d.max(axis=0)
        for a, name in enumerate(AXES):
            if worst[a] > limits[a]:
                k = int(np.argmax(d[:, a])) + 1
                defects.append(
                    f"{path.stem} episode {i}: frame {k} moves {worst[a]:.4f} {name} "
                    f"from frame {k - 1}, beyond the box's {limits[a]:.4f}"
                )
    return defects


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_true_motion_is_inside_the_search_box(path: Path):
    assert box_excess(path) == []


def test_the_check_sees_a_turn_beyond_the_box(tmp_path: Path):
    # urban_canyon with the default 30 deg/s box: its 40 deg/s turns are outside
    text = (SCENARIO_DIR / "urban_canyon.toml").read_text()
    assert "max_yaw_rate_dps = 45.0" in text
    p = tmp_path / "urban_canyon.toml"
    p.write_text(text.replace("max_yaw_rate_dps = 45.0", "max_yaw_rate_dps = 30.0"))
    defects = box_excess(p)
    assert defects and all("yaw rad" in d for d in defects)
    assert any("moves 0.069" in d and "box's 0.0524" in d for d in defects)  # 4 deg vs 3
