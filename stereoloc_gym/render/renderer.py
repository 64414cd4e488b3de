"""Rendering with pyrender on EGL: the cameras' view of the world and the map's virtual depth.

Two renderers, each with its own scene and OpenGL context (a pyrender mesh can be
bound to one context only):

* :class:`WorldRenderer` draws what the cameras see: the static world *and* the
  dynamic clutter, lit and textured, at the rig resolution; it also gives the true
  depth and a per-pixel semantic label (pyrender's SEG pass).
* :class:`MapRenderer` draws the prior map handed to trackers (the static mesh or a
  sampled point cloud) at any pose and any resolution: the *virtual depth* the cost
  compares against, and a virtual image for trackers that match features.

Camera poses are given in the OpenCV convention (``world_T_camera``); the conversion
to pyrender's OpenGL camera is :func:`stereoloc_gym.core.geometry.opengl_T_opencv` alone.
pyrender places pixel centres at half-integers, OpenCV at integers: the intrinsics
passed to pyrender are shifted by half a pixel so that a point projecting to OpenCV
pixel ``(u, v)`` lands in row ``v``, column ``u`` of the rendered image.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyrender
import pyrender.renderer as _pyrender_renderer
import trimesh
from numpy.typing import NDArray

from stereoloc_gym import _gl  # noqa: F401  (EGL before OpenGL)
from stereoloc_gym.core.geometry import opengl_T_opencv
from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import InvalidValueError, StateError
from stereoloc_gym.maps.model import MapModel
from stereoloc_gym.world.types import Actor, Label, MeshPart

BACKENDS = ("pyrender",)

# pyrender always renders into a 4x multisampled framebuffer and blits its depth with
# GL_NEAREST, i.e. it returns the depth of ONE sample, which Mesa places at (-1/8, +3/8)
# px from the pixel centre (another driver may choose another place). Depth for the
# cost must be sampled at the pixel centre, where a ray through the pixel goes, so a
# renderer built with ``multisample=False`` gets single-sample buffers. The hook below
# is inert unless such a renderer is configuring its framebuffer.
_SINGLE_SAMPLE = [False]
_pyrender_storage_ms = _pyrender_renderer.glRenderbufferStorageMultisample

#: this process's GL use: renders done and the first context's GL_RENDERER string.
_GL_CONTEXTS: dict[str, Any] = {"renders": 0, "renderer": None}


def gl_usage() -> tuple[int, str | None]:
    """``(renders done in this process, the GL_RENDERER string or None)``; the string
    is read once per process, from the first context created."""
    return int(_GL_CONTEXTS["renders"]), _GL_CONTEXTS["renderer"]


def _storage_multisample(target, samples, internalformat, width, height):  # noqa: ANN001
    return _pyrender_storage_ms(
        target, 0 if _SINGLE_SAMPLE[0] else samples, internalformat, width, height
    )


_pyrender_renderer.glRenderbufferStorageMultisample = _storage_multisample
_ZNEAR_M = 0.2


def check_backend(backend: str) -> str:
    """Validate a rendering backend name; no silent fallback to another one."""
    if backend not in BACKENDS:
        raise InvalidValueError(
            f"unknown render backend {backend!r}; available: {', '.join(BACKENDS)}"
        )
    return backend


class _OffscreenRenderer(pyrender.OffscreenRenderer):
    """pyrender's offscreen renderer, minus ``eglTerminate`` on delete.

    pyrender's EGL platform terminates the EGL display when one renderer is deleted
    (explicitly or by the garbage collector). The display is shared by every context
    of the process, so that kills all other renderers (``EGL_BAD_DISPLAY``): two envs
    in one process, a closed env beside a live one, ``make_vec``. Here deleting a
    renderer destroys its own context only.
    """

    def __init__(
        self, width: int, height: int, point_size: float = 1.0, multisample: bool = True
    ) -> None:
        super().__init__(width, height, point_size=point_size)
        self._renderer._sorted_mesh_nodes = self._sorted_mesh_nodes
        self.multisample = multisample
        if _GL_CONTEXTS["renderer"] is None:
            _GL_CONTEXTS["renderer"] = self.gl_renderer()

    def render(self, scene, flags=0, seg_node_map=None):  # noqa: ANN001, ANN201
        """pyrender's render; single-sample buffers when ``multisample`` is False."""
        _SINGLE_SAMPLE[0] = not self.multisample
        _GL_CONTEXTS["renders"] += 1
        try:
            return super().render(scene, flags=flags, seg_node_map=seg_node_map)
        finally:
            _SINGLE_SAMPLE[0] = False

    def gl_renderer(self) -> str:
        """This context's ``GL_RENDERER`` string (``llvmpipe (LLVM ...)`` on Mesa's
        software renderer, the GPU's name under a GPU driver)."""
        from OpenGL.GL import GL_RENDERER, glGetString

        self._platform.make_current()
        return glGetString(GL_RENDERER).decode(errors="replace")

    def _sorted_mesh_nodes(self, scene: pyrender.Scene) -> list[pyrender.Node]:
        """pyrender's order (opaque far-to-near, then transparent) with ties broken by
        node name (every node here gets a unique, ordered name) instead of set
        iteration order, so that coincident surfaces always resolve the same way and
        renders are bit-for-bit reproducible."""
        cam = scene.get_pose(scene.main_camera_node)[:3, 3]

        def key(n: pyrender.Node) -> tuple[bool, float, str]:
            dist = float(np.linalg.norm(scene.get_pose(n)[:3, 3] - cam))
            return (n.mesh.is_transparent, -dist, n.name or "")

        return sorted(scene.mesh_nodes, key=key)

    def __del__(self) -> None:
        if sys.is_finalizing():  # GL calls at interpreter exit only print noise
            return
        try:
            self.delete()
        except Exception:  # noqa: BLE001  (a destructor must not raise)
            pass

    def delete(self) -> None:
        plat = getattr(self, "_platform", None)
        if plat is None:
            return
        plat.make_current()
        self._renderer.delete()
        display = getattr(plat, "_egl_display", None)
        if display is not None:
            from OpenGL.EGL import (
                EGL_NO_CONTEXT,
                EGL_NO_SURFACE,
                eglDestroyContext,
                eglMakeCurrent,
            )

            eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
            if plat._egl_context is not None:
                eglDestroyContext(display, plat._egl_context)
            plat._egl_context = None
            plat._egl_display = None
        else:
            plat.delete_context()
        self._renderer = None
        self._platform = None


def _camera(rig: StereoRig, zfar: float) -> pyrender.IntrinsicsCamera:
    return pyrender.IntrinsicsCamera(
        fx=rig.fx, fy=rig.fy, cx=rig.cx + 0.5, cy=rig.cy + 0.5, znear=_ZNEAR_M, zfar=zfar
    )


def _sun_pose() -> NDArray[np.float64]:
    """A directional light from the south-east, 50 degrees above the horizon."""
    elev, azim = np.radians(50.0), np.radians(135.0)
    d = -np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    z = -d  # pyrender lights shine along their node's -z
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    return T


def _label_color(label: int) -> tuple[int, int, int]:
    return (int(label), 0, 0)


@dataclass(frozen=True)
class CameraView:
    """One rendered camera image.

    Attributes:
        color: ``(H, W, 3) uint8`` RGB, or ``None`` if not requested.
        depth_m: ``(H, W) float32`` z-depth along the optical axis; 0 where no
            geometry was hit.
        labels: ``(H, W) uint8`` :class:`~stereoloc_gym.world.types.Label` ids, or
            ``None`` if not requested.
    """

    color: NDArray[np.uint8] | None
    depth_m: NDArray[np.float32]
    labels: NDArray[np.uint8] | None = None


class WorldRenderer:
    """Renders the world as the stereo cameras see it (static parts and actors).

    Args:
        parts: static geometry with visuals.
        actors: dynamic objects with their per-frame poses.
        rig: the stereo rig (resolution and intrinsics).
        backend: ``"pyrender"`` (the only one so far).
        multisample: anti-aliased colour (4x MSAA). The depth of a multisampled render
            is that of one sample, off the pixel centre (see ``_SINGLE_SAMPLE``); with
            ``multisample=False`` depth is exact at pixel centres and colour aliased.
    """

    def __init__(
        self,
        parts: Sequence[MeshPart],
        actors: Sequence[Actor],
        rig: StereoRig,
        backend: str = "pyrender",
        multisample: bool = True,
    ) -> None:
        check_backend(backend)
        self.rig = rig
        self._scene = pyrender.Scene(ambient_light=np.full(3, 0.45), bg_color=[0.62, 0.74, 0.9, 1])
        self._seg: dict[pyrender.Node, tuple[int, int, int]] = {}
        for i, part in enumerate(parts):
            node = self._scene.add(pyrender.Mesh.from_trimesh(part.mesh), name=f"s{i:05d}")
            self._seg[node] = _label_color(part.label)
        self._actor_nodes: list[tuple[pyrender.Node, Actor]] = []
        self.set_actors(actors)
        self._scene.add(pyrender.DirectionalLight(intensity=3.0), pose=_sun_pose())
        self._cam = self._scene.add(_camera(rig, rig.max_depth_m * 4.0), pose=np.eye(4))
        self._renderer = _OffscreenRenderer(rig.width, rig.height, multisample=multisample)
        self._frame = -1

    def set_actors(self, actors: Sequence[Actor]) -> None:
        """Replace the dynamic clutter (a new episode); the static world stays uploaded."""
        for node, _ in self._actor_nodes:
            self._scene.remove_node(node)
            del self._seg[node]
        self._actor_nodes = []
        mesh_cache: dict[int, pyrender.Mesh] = {}
        for i, actor in enumerate(actors):
            key = id(actor.mesh)
            if key not in mesh_cache:
                mesh_cache[key] = pyrender.Mesh.from_trimesh(actor.mesh)
            node = self._scene.add(mesh_cache[key], pose=actor.world_T_actor[0], name=f"a{i:05d}")
            self._seg[node] = _label_color(actor.label)
            self._actor_nodes.append((node, actor))
        self._frame = -1

    def set_frame(self, k: int) -> None:
        """Move every actor to its pose at frame ``k``."""
        if k == self._frame:
            return
        for node, actor in self._actor_nodes:
            self._scene.set_pose(node, actor.world_T_actor[min(k, len(actor.world_T_actor) - 1)])
        self._frame = k

    def render(
        self, world_T_camera: NDArray[np.float64], *, color: bool = True, labels: bool = False
    ) -> CameraView:
        """Render one view from an OpenCV camera pose ``(4, 4)``."""
        self._scene.set_pose(self._cam, np.asarray(world_T_camera) @ opengl_T_opencv())
        if color:
            rgb, depth = self._renderer.render(self._scene)
            rgb = np.ascontiguousarray(rgb[..., :3])
        else:
            depth = self._renderer.render(self._scene, flags=pyrender.RenderFlags.DEPTH_ONLY)
            rgb = None
        lab = None
        if labels:
            seg, _ = self._renderer.render(
                self._scene, flags=pyrender.RenderFlags.SEG, seg_node_map=self._seg
            )
            lab = np.ascontiguousarray(seg[..., 0])
        return CameraView(color=rgb, depth_m=depth.astype(np.float32, copy=False), labels=lab)

    def close(self) -> None:
        """Release the OpenGL context."""
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None


class MapRenderer:
    """Virtual depth (and image) of the prior map at arbitrary camera poses.

    The cost renders depth only, hundreds of times per frame, at the small cost grid,
    where Mesa's rasteriser spends its time on vertices rather than pixels. So the
    depth path draws a *local submap*: the map's triangles (or points) within
    ``cull_radius_m`` of the candidates, merged into one untextured primitive (one
    draw call), rebuilt only when the candidates move more than ``cull_cell_m``. The
    radius defaults to 1.5 x the rig's ``max_depth_m``: geometry beyond it has a
    disparity below 2/3 of the nearest valid observation's, so culling it changes
    no residual of a pixel whose map surface lies within the stereo range.
    :meth:`view` draws the full textured map in its own GL context, so the two
    paths never evict each other's GPU buffers.

    Args:
        map_model: the map.
        rig: the full-resolution rig; :meth:`depth` renders at ``rig.scaled(factor)``.
        factor: resolution divisor of the virtual depth (the cost's grid).
        point_size_px: splat size for point maps.
        backend: ``"pyrender"``.
        cull_radius_m: radius of the local submap (default ``1.5 * rig.max_depth_m``).
        cull_cell_m: how far the candidates may move before the submap is rebuilt.
    """

    def __init__(
        self,
        map_model: MapModel,
        rig: StereoRig,
        factor: int = 1,
        point_size_px: float = 3.0,
        backend: str = "pyrender",
        cull_radius_m: float | None = None,
        cull_cell_m: float = 10.0,
    ) -> None:
        check_backend(backend)
        self.map = map_model
        self.rig = rig
        self.factor = factor
        self.small_rig = rig.scaled(factor)
        self.point_size_px = point_size_px
        self.cull_radius_m = 1.5 * rig.max_depth_m if cull_radius_m is None else cull_radius_m
        self.cull_cell_m = cull_cell_m
        self._zfar = rig.max_depth_m * 4.0
        if map_model.kind == "mesh":
            if map_model.parts:
                geoms = [p.mesh for p in map_model.parts]
            elif map_model.mesh is not None:
                geoms = [map_model.mesh]
            else:
                raise InvalidValueError("mesh map has neither parts nor a mesh")
            verts, faces, off = [], [], 0
            for g in geoms:
                verts.append(np.asarray(g.vertices, np.float64))
                faces.append(np.asarray(g.faces, np.int64) + off)
                off += len(g.vertices)
            self._verts = np.concatenate(verts)
            self._faces = np.concatenate(faces)
            tri = self._verts[self._faces][:, :, :2]
            self._centres = tri.mean(axis=1)
            self._radii = np.linalg.norm(tri - self._centres[:, None], axis=2).max(axis=1)
        elif map_model.kind == "points":
            if map_model.points_m is None or len(map_model.points_m) == 0:
                raise InvalidValueError("point map has no points")
            self._points = np.asarray(map_model.points_m, dtype=np.float32)
            self._centres = self._points[:, :2].astype(np.float64)
            self._radii = np.zeros(len(self._points))
        else:
            raise InvalidValueError(
                f"unknown map kind {map_model.kind!r}; expected 'mesh' or 'points'"
            )
        self._depth_scene = pyrender.Scene()
        self._depth_cam = self._depth_scene.add(_camera(self.small_rig, self._zfar), pose=np.eye(4))
        self._local_node: pyrender.Node | None = None
        self._local_centre: NDArray[np.float64] | None = None
        self._local_margin = 0.0
        self._renderer: _OffscreenRenderer | None = _OffscreenRenderer(
            self.small_rig.width, self.small_rig.height, point_size=point_size_px, multisample=False
        )
        self._view: tuple[pyrender.Scene, pyrender.Node, _OffscreenRenderer] | None = None

    def _update_submap(self, cams_xy: NDArray[np.float64]) -> None:
        """Make the local submap cover every camera of the batch ``(N, 2)``."""
        if self._local_centre is not None:
            if np.linalg.norm(cams_xy - self._local_centre, axis=1).max() <= self._local_margin:
                return
        centre = cams_xy.mean(axis=0)
        margin = max(self.cull_cell_m, float(np.linalg.norm(cams_xy - centre, axis=1).max()))
        reach = self.cull_radius_m + margin
        near = np.linalg.norm(self._centres - centre, axis=1) - self._radii < reach
        if self._local_node is not None:
            self._depth_scene.remove_node(self._local_node)
            self._local_node = None
        if near.any():
            if self.map.kind == "mesh":
                local = trimesh.Trimesh(self._verts, self._faces[near], process=False)
                local.remove_unreferenced_vertices()
                mesh = pyrender.Mesh.from_trimesh(local, smooth=False)
            else:
                pts = self._points[near]
                mesh = pyrender.Mesh.from_points(pts, colors=np.full((len(pts), 3), 0.7))
            self._local_node = self._depth_scene.add(mesh, name="d00000")
        self._local_centre = centre
        self._local_margin = margin

    def depth(self, world_T_camera: NDArray[np.float64]) -> NDArray[np.float32]:
        """Virtual depth at the cost grid for a batch of OpenCV camera poses.

        Args:
            world_T_camera: ``(N, 4, 4)`` poses.

        Returns:
            ``(N, h, w) float32`` z-depth in metres, 0 where the map has nothing.
        """
        if self._renderer is None:
            raise StateError("MapRenderer used after close()")
        poses = np.asarray(world_T_camera, dtype=np.float64).reshape(-1, 4, 4)
        out = np.zeros((len(poses), self.small_rig.height, self.small_rig.width), np.float32)
        if len(poses) == 0:
            return out
        self._update_submap(poses[:, :2, 3])
        gl = opengl_T_opencv()
        scene, cam = self._depth_scene, self._depth_cam
        for i, T in enumerate(poses):
            if self._local_node is None:
                break
            scene.set_pose(cam, T @ gl)
            out[i] = self._renderer.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)
        return out

    def depth_at_cells(
        self, world_T_camera: NDArray[np.float64], cells: NDArray[np.int64]
    ) -> NDArray[np.float32]:
        """Virtual z-depth at ``(M, 2)`` ``(row, col)`` cells of the cost grid.

        The reference path: renders the whole grid per pose (:meth:`depth`) and reads
        the cells. Returns ``(N, M) float32``, 0 where the map has nothing.
        """
        full = self.depth(world_T_camera)
        c = np.asarray(cells, dtype=np.int64)
        return full[:, c[:, 0], c[:, 1]]

    def _view_context(self) -> tuple[pyrender.Scene, pyrender.Node, _OffscreenRenderer]:
        if self._view is None:
            scene = pyrender.Scene(ambient_light=np.full(3, 0.45), bg_color=[0.62, 0.74, 0.9, 1])
            if self.map.kind == "mesh":
                geoms = [p.mesh for p in self.map.parts] or [self.map.mesh]
                for i, g in enumerate(geoms):
                    scene.add(pyrender.Mesh.from_trimesh(g), name=f"s{i:05d}")
            else:
                pts = self._points
                scene.add(
                    pyrender.Mesh.from_points(pts, colors=np.full((len(pts), 3), 0.7)),
                    name="s00000",
                )
            scene.add(pyrender.DirectionalLight(intensity=3.0), pose=_sun_pose())
            cam = scene.add(_camera(self.rig, self._zfar), pose=np.eye(4))
            r = _OffscreenRenderer(self.rig.width, self.rig.height, point_size=self.point_size_px)
            self._view = (scene, cam, r)
        return self._view

    def view(
        self, world_T_camera: NDArray[np.float64], *, full_resolution: bool = True
    ) -> CameraView:
        """Virtual colour image and depth of the whole map at one OpenCV camera pose.

        Args:
            world_T_camera: ``(4, 4)`` pose.
            full_resolution: rig resolution (True) or the cost grid (False).
        """
        scene, cam, r = self._view_context()
        rig = self.rig if full_resolution else self.small_rig
        cam.camera = _camera(rig, self._zfar)
        r.viewport_width, r.viewport_height = rig.width, rig.height
        scene.set_pose(cam, np.asarray(world_T_camera) @ opengl_T_opencv())
        rgb, depth = r.render(scene)
        return CameraView(
            color=np.ascontiguousarray(rgb[..., :3]), depth_m=depth.astype(np.float32)
        )

    def gl_renderer(self) -> str:
        """The OpenGL renderer drawing the virtual depth (see
        :meth:`_OffscreenRenderer.gl_renderer`)."""
        if self._renderer is None:
            raise StateError("the map renderer is closed")
        return self._renderer.gl_renderer()

    def close(self) -> None:
        """Release the OpenGL contexts."""
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None
        if self._view is not None:
            self._view[2].delete()
            self._view = None


def dynamic_label_mask(labels: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """``(H, W) bool`` True on pixels of dynamic clutter (moving cars, pedestrians)."""
    return (labels == Label.MOVING_CAR) | (labels == Label.PEDESTRIAN)
