"""Recorded drives: readers of KITTI and of the project's own log format, and the
episode source that replays them (see :mod:`stereoloc_gym.logs.recording`)."""

from stereoloc_gym.logs.recording import FrameFiles, RecordedGnss, Recording, RecordingError

__all__ = ["FrameFiles", "RecordedGnss", "Recording", "RecordingError"]
