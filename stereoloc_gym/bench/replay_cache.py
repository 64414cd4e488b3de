"""Render once, replay many: the benchmark runner's episode cache.

Every optimizer cell of a (scenario, seed) sees the same sensor data, so the runner
renders and matches each (scenario content, seed) once, as a native log
(:func:`~stereoloc_gym.envs.export.export_episode`) under a cache directory, and
runs every cell from that log (:class:`~stereoloc_gym.sources.recorded.RecordedSource`).
The replay reproduces the live observations bit for bit, so the results are those
of live episodes. The cache key is the SHA-1 of the loaded scenario's content (all
keys after overrides but the ``tracker`` section, which shapes no sensor data; not its
path), of every file it names (world, map, calibration, log), and of the package
version: an edited scenario, mesh or city model gets a new entry
and is rendered again. Scenarios that already replay a log (``world.kind = "log"``) run
directly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym

from stereoloc_gym.bench.content import scenario_hash as _content_hash

ENV_ID = "stereoloc_gym:StereoLoc-v0"

__all__ = ["cached_episode_dir", "replay_env", "replay_path", "scenario_hash"]


def scenario_hash(scenario: Any, *, sensors_only: bool = False) -> str:
    """12 hex digits identifying a scenario's content: its keys after overrides, the
    bytes of every file it names, the log format and package versions (see
    :func:`stereoloc_gym.bench.content.scenario_hash`).

    Args:
        scenario: a loaded :class:`~stereoloc_gym.config.schema.Scenario`.
        sensors_only: leave out what shapes no sensor data (the ``tracker`` and
            ``map`` sections, ``cost.point_size_px``): the key of the replay cache, so
            the cells of a budget sweep, or of one world with another prior map, share
            one rendering per seed.
    """
    return _content_hash(scenario, sensors_only=sensors_only)


def cached_episode_dir(cache_dir: str | Path, scenario: Any, seed: int) -> Path:
    """Where the episode of ``(scenario, seed)`` is cached: ``<cache>/<name>-<hash>-s<seed>``."""
    key = scenario_hash(scenario, sensors_only=True)
    return Path(cache_dir) / f"{scenario.name}-{key}-s{int(seed)}"


def replay_path(cache_dir: str | Path, scenario: Any, seed: int) -> Path | None:
    """Where the episode of ``(scenario, seed)`` is cached (:func:`cached_episode_dir`),
    or ``None`` for a scenario that replays a log already (``world.kind = "log"``: it
    runs directly, nothing is cached)."""
    if scenario.world.kind == "log":
        return None
    return cached_episode_dir(cache_dir, scenario, seed)


def replay_env(
    scenario: str, overrides: dict[str, Any], seed: int, cache_dir: str | Path
) -> gym.Env:
    """A ``StereoLoc-v0`` env for one cell that replays the cached episode.

    The episode is exported first when the cache has no entry for it (concurrent
    workers may both export; the first to finish wins, the other uses its log).

    Args:
        scenario: shipped scenario name or path.
        overrides: scenario overrides of the cell.
        seed: the episode seed the cell will reset with.
        cache_dir: the cache directory.

    Returns:
        The env (the caller closes it); a plain ``gymnasium.make`` env for scenarios
        that replay a log already.

    Raises:
        ScenarioError: the scenario or an override is malformed.
    """
    from stereoloc_gym.config.loading import load_scenario
    from stereoloc_gym.envs.export import export_episode
    from stereoloc_gym.envs.stereoloc import StereoLocEnv
    from stereoloc_gym.recordings.native import read_native
    from stereoloc_gym.sources.recorded import RecordedSource

    scn = load_scenario(scenario, **overrides)
    path = replay_path(cache_dir, scn, seed)
    if path is None:
        return gym.make(ENV_ID, scenario=scenario, **overrides)
    if not (path / "manifest.json").is_file():
        live = gym.make(ENV_ID, scenario=scn)
        try:
            export_episode(live, seed, path)
        except FileExistsError:
            pass  # another worker exported it meanwhile
        finally:
            live.close()
    return StereoLocEnv(scn, source=RecordedSource(read_native(path), scn))
