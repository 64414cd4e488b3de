"""pyrender on EGL: the only package that imports OpenGL."""

from stereoloc_gym.render.renderer import (
    BACKENDS,
    CameraView,
    MapRenderer,
    WorldRenderer,
    check_backend,
    dynamic_label_mask,
)

__all__ = [
    "BACKENDS",
    "CameraView",
    "MapRenderer",
    "WorldRenderer",
    "check_backend",
    "dynamic_label_mask",
]
