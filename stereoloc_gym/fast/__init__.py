"""Fast candidate scoring: Embree ray casting and numba point splats over map tiles."""

from stereoloc_gym.fast.common import (
    FastBackendError,
)
from stereoloc_gym.fast.pointcast import (
    PointCaster,
)
from stereoloc_gym.fast.raycast import (
    RayCaster,
)
from stereoloc_gym.fast.select import (
    fast_backend_for,
)

__all__ = [
    "FastBackendError",
    "PointCaster",
    "RayCaster",
    "fast_backend_for",
]
