"""``python -m stereoloc_gym.leaderboard RESULTS --out DIR``: the leaderboard of a results file
(the same as ``stereoloc leaderboard``)."""

import sys

from stereoloc_gym.leaderboard.build import main

if __name__ == "__main__":
    sys.exit(main())
