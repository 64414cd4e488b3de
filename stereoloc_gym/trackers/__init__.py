"""Whole-approach trackers: the tracker protocol, map services and the tracker registry.

See :mod:`stereoloc_gym.trackers.protocol` for the protocol and
:mod:`stereoloc_gym.trackers.registry` for names and plugins.
"""

from stereoloc_gym.trackers.protocol import (
    SERVICES,
    MappingDrive,
    MappingFrame,
    MapServices,
    TrackerContext,
    TrackOutput,
    WholeTracker,
)
from stereoloc_gym.trackers.registry import (
    ENTRY_POINT_GROUP,
    TrackerPluginError,
    UnknownTrackerError,
    available_trackers,
    check_tracker,
    check_tracker_name,
    is_tracker,
    make_tracker,
    register_tracker,
    unregister_tracker,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "SERVICES",
    "MapServices",
    "MappingDrive",
    "MappingFrame",
    "TrackOutput",
    "TrackerContext",
    "TrackerPluginError",
    "UnknownTrackerError",
    "WholeTracker",
    "available_trackers",
    "check_tracker",
    "check_tracker_name",
    "is_tracker",
    "make_tracker",
    "register_tracker",
    "unregister_tracker",
]
