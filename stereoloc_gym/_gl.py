"""Headless OpenGL set-up: the one place ``PYOPENGL_PLATFORM`` is chosen.

Imported first by ``stereoloc_gym/__init__.py`` so that it runs before anything
imports PyOpenGL. EGL works with Mesa's software renderer (llvmpipe) on a plain CPU
machine and with the GPU driver where one exists. A user who has already set
``PYOPENGL_PLATFORM`` (before importing this package) keeps their choice.
"""

from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
PLATFORM = os.environ["PYOPENGL_PLATFORM"]
