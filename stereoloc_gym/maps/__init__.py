"""The tracker's prior map: the :class:`MapModel` data type, voxel thinning, point-cloud files.

No OpenGL: building a map by rendering a survey needs the renderer, so it lives in
:mod:`stereoloc_gym.sources.survey`.
"""

from stereoloc_gym.maps.model import (
    MapModel,
)
from stereoloc_gym.maps.pointcloud_io import (
    PointCloudError,
    read_point_cloud,
    write_point_cloud,
)
from stereoloc_gym.maps.voxels import (
    voxel_keys,
    voxel_thin,
)

__all__ = [
    "MapModel",
    "PointCloudError",
    "read_point_cloud",
    "voxel_keys",
    "voxel_thin",
    "write_point_cloud",
]
