"""stereoloc-gym: map-based stereo vehicle localization under GNSS outages.

Importing the package registers the environments with Gymnasium::

    import gymnasium as gym
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid")
"""

from stereoloc_gym import _gl  # noqa: F401  (must precede any OpenGL import)
from stereoloc_gym._registration import register_envs

__version__ = "0.2.0"

register_envs()
