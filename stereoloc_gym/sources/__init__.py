"""Episode sources: the synthetic world and recorded drives behind one protocol."""

from stereoloc_gym.sources.factory import (
    make_source,
)
from stereoloc_gym.sources.protocol import (
    EpisodeSource,
)
from stereoloc_gym.sources.recorded import (
    RecordedSource,
)
from stereoloc_gym.sources.scene import (
    scenario_world_and_map,
)
from stereoloc_gym.sources.synthetic import (
    SyntheticSource,
)

__all__ = [
    "EpisodeSource",
    "RecordedSource",
    "SyntheticSource",
    "make_source",
    "scenario_world_and_map",
]
