"""Every shipped scenario can be tracked: with the default tracker and with ``pf``, on
three seeds, no episode ends at a bootstrap frame and every one reaches tracked frames.

The scenarios are discovered (``scenarios/*.toml``), so a scenario added later is
covered without editing this file. Each runs its real configuration (stereo mode, map,
tracker) for its first :data:`FRAMES` frames, or the whole clip when it is shorter; the
episode length and the cost backend are the only overrides: candidates are scored with
the fast backend (the reference's agreement is tested in ``tests/fast`` and
``tests/bench/test_cost_agreement.py``), as every log scenario and suite does, because
the pyrender reference's ~0.6 s per tracked frame on CPU would put this set past CI's
time. What is tested, the bootstrap and the start of tracking, is the scenario's.

Each (scenario, seed) is rendered once, through the benchmark's replay cache
(:func:`~stereoloc_gym.bench.replay_cache.replay_env`, bit for bit the live episode),
and both trackers run from it, so the set costs 3 renderings per scenario. One episode
is selected with ``-k``, e.g. ``-k "urban_canyon and seed0"``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest

from stereoloc_gym.bench.replay_cache import replay_env
from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.envs.episode import run_episode

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
SCENARIOS = sorted(SCENARIO_DIR.glob("*.toml"))
#: Frames played per episode (fewer when the scenario is shorter).
FRAMES = 100
SEEDS = (0, 1, 2)
#: ``None``: the scenario's own ``tracker.optimizer``.
TRACKERS = (None, "pf")
ENV_ID = "stereoloc_gym:StereoLoc-v0"


def _episode_env(path: Path, seed: int, cache: Path) -> gym.Env:
    """The scenario's env, cut to :data:`FRAMES` frames when it is longer; synthetic
    scenarios replay their cached rendering of ``seed``."""
    s = load_scenario(path)
    if s.world.kind != "log":
        n = s.episode_frames if s.episode_frames > 0 else FRAMES
        overrides = {"episode_frames": min(n, FRAMES), "cost__backend": "fast"}
        return replay_env(str(path), overrides, seed, cache)
    env = gym.make(ENV_ID, scenario=str(path))  # a log's length is known once it is read
    if env.unwrapped.source.num_frames <= FRAMES:
        return env
    env.close()
    return gym.make(ENV_ID, scenario=str(path), episode_frames=FRAMES)


def test_the_shipped_scenarios_are_discovered():
    names = {p.stem for p in SCENARIOS}
    assert {"urban_grid", "urban_canyon", "kitti06_clip"} <= names


def _trackability_defects(path: Path, seed: int, tracker: str | None, cache: Path) -> list[str]:
    """What keeps one episode from being tracked; empty when it is."""
    env = _episode_env(path, seed, cache)
    try:
        res = run_episode(env, optimizer=tracker, seed=seed)
        scheduled = env.unwrapped.source.num_frames
    finally:
        env.close()
    d = res.to_json_dict()
    modes = {r.frame: r.mode for r in res.records}
    where = f"{path.stem}, tracker {tracker or 'default'}, seed {seed}"
    boot = [f for f, m in modes.items() if m == "bootstrap"]
    tracked = [r for r in res.records if r.mode == "track"]
    defects = []
    # the bootstrap's own estimate stays inside the divergence threshold ...
    if d["terminated_at"] is not None and modes[d["terminated_at"]] == "bootstrap":
        errs = [round(r.translation_m, 1) for r in res.records if r.mode == "bootstrap"]
        defects.append(
            f"{where}: the env terminated at bootstrap frame {d['terminated_at']} "
            f"(bootstrap errors {errs} m, divergence_m {d['divergence_m']})"
        )
    # ... the tracker plays past it ...
    if d["stopped_at_frame"] is not None and d["stopped_at_frame"] <= max(boot, default=-1):
        stop = f"frame {d['stopped_at_frame']}: {d['stop_reason']}"
        defects.append(f"{where}: play stopped at {stop}")
    # ... and tracks: tracked frames were played, the first of them within the threshold
    if not tracked:
        defects.append(f"{where}: no frame of {len(res.records)} was tracked")
    elif tracked[0].translation_m > d["divergence_m"]:
        defects.append(
            f"{where}: the first tracked frame ({tracked[0].frame}) starts "
            f"{tracked[0].translation_m:.1f} m from the truth"
        )
    if scheduled > FRAMES:
        defects.append(f"{where}: {scheduled} frames scheduled, more than {FRAMES}")
    return defects


@pytest.mark.slow  # rendered episodes of the real configurations: a minute or more each
@pytest.mark.parametrize("seed", SEEDS, ids=lambda s: f"seed{s}")
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_shipped_scenario_can_be_tracked(path: Path, seed: int, tmp_path: Path):
    """The default tracker and ``pf`` on one (scenario, seed), from one rendering."""
    defects = [m for t in TRACKERS for m in _trackability_defects(path, seed, t, tmp_path)]
    assert not defects, "\n".join(defects)
