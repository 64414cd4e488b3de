"""stereoloc-gym: map-based stereo vehicle localization under GNSS outages."""

from stereoloc_gym import _gl  # noqa: F401  (must precede any OpenGL import)

__version__ = "0.1.0"
