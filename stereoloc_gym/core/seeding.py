"""Random streams derived from an episode generator.

Every random draw of an episode comes from a generator derived from the episode seed.
A source splits its episode generator into independent child generators, one per
stream, in a fixed order, so that changing what one stream draws never shifts the
draws of another.
"""

from __future__ import annotations

import numpy as np


def child_rngs(rng: np.random.Generator, n: int) -> list[np.random.Generator]:
    """``n`` independent generators seeded from ``n`` draws of ``rng`` (in order)."""
    seeds = rng.integers(0, 2**63 - 1, size=n)
    return [np.random.default_rng(int(s)) for s in seeds]
