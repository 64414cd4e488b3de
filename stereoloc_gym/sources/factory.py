"""The episode source a scenario describes."""

from __future__ import annotations

from stereoloc_gym.config.schema import Scenario
from stereoloc_gym.sources.protocol import EpisodeSource
from stereoloc_gym.sources.recorded import RecordedSource, scenario_recording
from stereoloc_gym.sources.synthetic import SyntheticSource


def make_source(scenario: Scenario, backend: str = "pyrender") -> EpisodeSource:
    """The episode source a scenario describes: a replayed log for
    ``world.kind = "log"``, else the synthetic world.

    Raises:
        ScenarioError: naming the key, when the log does not fit the scenario.
        RecordingError: naming the file, when the log is malformed.
    """
    if scenario.world.kind == "log":
        return RecordedSource(scenario_recording(scenario), scenario)
    return SyntheticSource(scenario, backend)
