"""pyrender on EGL: the only package that imports OpenGL."""

# first, before anything imports pyrender: refuses pyrender and pyrender2 installed together
from stereoloc_gym.render import _pyrender_check  # noqa: F401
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
