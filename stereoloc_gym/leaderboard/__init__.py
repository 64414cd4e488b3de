"""The leaderboard: statistics, tables, page and plots, from a results file alone."""

from stereoloc_gym.leaderboard.build import build_leaderboard

__all__ = [
    "build_leaderboard",
]
