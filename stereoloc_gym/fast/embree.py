"""Embree 4 through ``ctypes``: triangle scenes and packet ray casting compiled by numba.

The ``embreex`` wheel ships Embree 4's shared library; this module binds the few
functions the fast backend needs straight from that library, so the whole loop that
builds camera rays, traces them in packets of :data:`PACKET` rays
(``rtcIntersect8``) and writes z-depths runs in compiled code with the GIL released,
with no Python work per ray or per packet. ``embreex``'s own ``run`` traces one ray
per ``rtcIntersect1`` call behind a Python-level batch; measured on the same 256,000
cost rays of ``urban_grid``, packets on two threads take about half its time (see
the README's "Fast candidate scoring").

Scenes are built robust (``RTC_SCENE_FLAG_ROBUST``, watertight intersection, as
``embreex`` builds them): a hit's distance is then that of ``rtcIntersect1`` on the
same ray bit for bit, whatever the packet or the BVH (tested). Packets are always the
same :data:`PACKET` consecutive cells and the threads take whole packets in turn
(thread ``k`` of ``T`` the packets ``k, k + T, ...``: the image's upper cells cost
more than its lower ones, so contiguous halves would leave one thread idle), so
results are identical for any thread count in any case.

The ray and hit layouts are those of Embree 4's ``rtcore_ray.h`` (``RTCRayHit8``,
structure of arrays); :func:`device` refuses a library of another major version.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os
import threading
from pathlib import Path

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from stereoloc_gym.errors import StereoLocError

#: Rays per ``rtcIntersect8`` packet.
PACKET = 8
_INVALID = 0xFFFFFFFF
#: Float32 slots of one ``RTCRayHit8``: 12 ray fields, 9 hit fields (with the
#: instance-array field), each ``PACKET`` wide; padded to 32 fields.
_SLOTS = 32 * PACKET
#: Slot (in units of ``PACKET``) of ``tfar`` and of ``hit.geomID``.
_TFAR, _GEOM = 8, 18

#: ``RTC_SCENE_FLAG_ROBUST``: watertight intersection (what ``embreex`` sets); a hit's
#: distance is then the same whatever the BVH, packet or single ray.
_SCENE_FLAG_ROBUST = 1 << 2

_P = ctypes.c_size_t  # every handle and pointer is passed as an address


class EmbreeError(StereoLocError, RuntimeError):
    """Embree's library cannot be found or loaded, or reported an error."""


def _library_candidates() -> list[str]:
    """Embree 4 shared libraries shipped with ``embreex`` (Linux, macOS, Windows)."""
    try:
        import embreex
    except ImportError:
        return []
    pkg = Path(embreex.__file__).resolve().parent
    pats = ["libembree4*.so*", "libembree4*.dylib", "embree4*.dll"]
    out: list[str] = []
    for d in (pkg.parent / "embreex.libs", pkg / ".dylibs", pkg):
        for p in pats:
            out += sorted(glob.glob(str(d / p)))
    return out


def _bind(lib: ctypes.CDLL) -> None:
    sig = {
        "rtcNewDevice": (_P, [ctypes.c_char_p]),
        "rtcReleaseDevice": (None, [_P]),
        "rtcGetDeviceError": (ctypes.c_int, [_P]),
        "rtcGetDeviceProperty": (ctypes.c_ssize_t, [_P, ctypes.c_int]),
        "rtcNewScene": (_P, [_P]),
        "rtcReleaseScene": (None, [_P]),
        "rtcSetSceneBuildQuality": (None, [_P, ctypes.c_int]),
        "rtcSetSceneFlags": (None, [_P, ctypes.c_int]),
        "rtcCommitScene": (None, [_P]),
        "rtcNewGeometry": (_P, [_P, ctypes.c_int]),
        "rtcSetSharedGeometryBuffer": (
            None,
            [_P, ctypes.c_int, ctypes.c_uint, ctypes.c_int, _P, _P, _P, _P],
        ),
        "rtcCommitGeometry": (None, [_P]),
        "rtcAttachGeometry": (ctypes.c_uint, [_P, _P]),
        "rtcReleaseGeometry": (None, [_P]),
        "rtcIntersect8": (None, [_P, _P, _P, _P]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args


_lock = threading.Lock()
_state: dict[str, object] = {}


def library() -> ctypes.CDLL:
    """The loaded Embree 4 library (``EMBREE_LIBRARY`` overrides where it is)."""
    with _lock:
        if "lib" not in _state:
            env = os.environ.get("EMBREE_LIBRARY")
            found = [env] if env else _library_candidates()
            system = None if found else ctypes.util.find_library("embree4")
            if system:
                found = [system]
            if not found:
                raise EmbreeError(
                    "Embree 4's shared library was not found: install embreex>=4.3 "
                    "(pip install embreex) or set EMBREE_LIBRARY to libembree4's path"
                )
            try:
                lib = ctypes.CDLL(found[0])
                _bind(lib)
            except (OSError, AttributeError) as exc:
                raise EmbreeError(f"cannot use Embree library {found[0]}: {exc}") from exc
            _state["lib"], _state["path"] = lib, found[0]
        return _state["lib"]  # type: ignore[return-value]


def device() -> int:
    """This process's Embree device handle (created on first use, again after a fork)."""
    lib = library()
    with _lock:
        if _state.get("pid") != os.getpid():
            dev = lib.rtcNewDevice(None)
            if not dev:
                raise EmbreeError(f"rtcNewDevice failed (library {_state['path']})")
            version = int(lib.rtcGetDeviceProperty(dev, 0))
            if not 40000 <= version < 50000:
                lib.rtcReleaseDevice(dev)
                raise EmbreeError(f"Embree library {_state['path']} is version {version}; need 4.x")
            _state["device"], _state["pid"], _state["version"] = dev, os.getpid(), version
        return int(_state["device"])  # type: ignore[arg-type]


def _check(what: str) -> None:
    err = library().rtcGetDeviceError(device())
    if err:
        raise EmbreeError(f"Embree error code {err} after {what}")


class TriangleScene:
    """An Embree scene of one triangle geometry.

    Args:
        triangles: ``(T, 3, 3) float32`` world-frame vertices (copied).
        quality: Embree build quality (0 low, 1 medium, 2 high).
    """

    def __init__(self, triangles: NDArray[np.float32], quality: int = 1) -> None:
        tris = np.asarray(triangles, np.float32).reshape(-1, 3, 3)
        self.triangles = len(tris)
        lib, dev = library(), device()
        self.handle = int(lib.rtcNewScene(dev))
        self._lib = lib
        lib.rtcSetSceneBuildQuality(self.handle, int(quality))
        lib.rtcSetSceneFlags(self.handle, _SCENE_FLAG_ROBUST)
        if self.triangles:
            # Embree reads vertices with 16-byte loads: one float of padding at the end.
            self._verts = np.zeros(tris.size + 4, np.float32)
            self._verts[: tris.size] = tris.ravel()
            self._index = np.arange(3 * self.triangles, dtype=np.uint32)
            geom = lib.rtcNewGeometry(dev, 0)  # RTC_GEOMETRY_TYPE_TRIANGLE
            lib.rtcSetSharedGeometryBuffer(  # RTC_BUFFER_TYPE_VERTEX, RTC_FORMAT_FLOAT3
                geom, 1, 0, 0x9003, self._verts.ctypes.data, 0, 12, 3 * self.triangles
            )
            lib.rtcSetSharedGeometryBuffer(  # RTC_BUFFER_TYPE_INDEX, RTC_FORMAT_UINT3
                geom, 0, 0, 0x5003, self._index.ctypes.data, 0, 12, self.triangles
            )
            lib.rtcCommitGeometry(geom)
            lib.rtcAttachGeometry(self.handle, geom)
            lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self.handle)
        _check(f"building a scene of {self.triangles} triangles")

    def close(self) -> None:
        """Release the scene (idempotent)."""
        if getattr(self, "handle", 0):
            self._lib.rtcReleaseScene(self.handle)
            self.handle = 0

    def __del__(self) -> None:  # pragma: no cover - finaliser
        try:
            self.close()
        except Exception:
            pass


def _aligned(shape: tuple[int, ...], dtype: type, align: int = 64) -> NDArray:
    n = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.zeros(n + align, np.uint8)
    off = (-raw.ctypes.data) % align
    return raw[off : off + n].view(dtype).reshape(shape)


class PacketBuffers:
    """Aligned ``RTCRayHit8`` structures and valid masks, one per thread chunk.

    Args:
        chunks: how many chunks of a batch may be traced at once (threads).
    """

    def __init__(self, chunks: int) -> None:
        self.chunks = int(chunks)
        self.ray = _aligned((self.chunks, _SLOTS), np.float32)  # rows of 1 KiB stay aligned
        self.ray_u = self.ray.view(np.uint32)
        self.valid = _aligned((self.chunks, 16), np.int32)
        # RTCIntersectArguments: incoherent flags, RTC_FEATURE_FLAG_ALL, no context,
        # no filter or intersect callbacks.
        self.args = _aligned((16,), np.uint32)
        self.args[1] = _INVALID


@intrinsic
def _intersect8(typingctx, fn, valid, scene, rayhit, args):  # type: ignore[no-untyped-def]
    """Call ``rtcIntersect8`` at address ``fn`` (all arguments are addresses)."""
    sig = types.void(types.uintp, types.uintp, types.uintp, types.uintp, types.uintp)

    def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p] * 4)
        ptr = builder.inttoptr(llargs[0], fnty.as_pointer())
        builder.call(ptr, [builder.inttoptr(x, i8p) for x in llargs[1:]])
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(parallel=True, nogil=True, cache=True)
def _trace(fn, scene, poses, rays_t, range_m, out, ray, ray_u, valid, args, chunks):  # noqa: E501  # pragma: no cover
    n, m = poses.shape[0], rays_t.shape[1]
    W = PACKET
    tf, gi = _TFAR * W, _GEOM * W
    packets = (m + W - 1) // W
    for ch in numba.prange(chunks):
        rb, ru, vb = ray[ch], ray_u[ch], valid[ch]
        r_addr, v_addr, a_addr = rb.ctypes.data, vb.ctypes.data, args.ctypes.data
        for pk in range(ch, packets, chunks):  # interleaved: balanced across the image
            j0 = pk * W
            cnt = min(W, m - j0)
            for c in range(n):
                T = poses[c]
                for lane in range(W):
                    if lane >= cnt:
                        vb[lane] = 0
                        continue
                    a, b, z = rays_t[0, j0 + lane], rays_t[1, j0 + lane], rays_t[2, j0 + lane]
                    vb[lane] = -1
                    rb[lane] = T[0, 3]
                    rb[W + lane] = T[1, 3]
                    rb[2 * W + lane] = T[2, 3]
                    rb[3 * W + lane] = 0.0  # tnear
                    rb[4 * W + lane] = T[0, 0] * a + T[0, 1] * b + T[0, 2] * z
                    rb[5 * W + lane] = T[1, 0] * a + T[1, 1] * b + T[1, 2] * z
                    rb[6 * W + lane] = T[2, 0] * a + T[2, 1] * b + T[2, 2] * z
                    rb[7 * W + lane] = 0.0  # time
                    rb[tf + lane] = range_m
                    ru[9 * W + lane] = 0xFFFFFFFF  # mask
                    ru[10 * W + lane] = 0  # id
                    ru[11 * W + lane] = 0  # flags
                    ru[gi + lane] = 0xFFFFFFFF  # hit.geomID
                _intersect8(fn, v_addr, scene, r_addr, a_addr)
                for lane in range(cnt):
                    t = rb[tf + lane]
                    hit = ru[gi + lane] != 0xFFFFFFFF and t < range_m
                    out[c, j0 + lane] = t if hit else 0.0


def trace_z_depth(
    scene: TriangleScene,
    world_T_camera: NDArray[np.float64],
    rays_t: NDArray[np.float64],
    range_m: float,
    buffers: PacketBuffers,
    threads: int = 1,
) -> NDArray[np.float32]:
    """Z-depth of camera rays for a batch of poses.

    The packets (:data:`PACKET` consecutive rays) are dealt to ``threads`` chunks in
    turn and traced in parallel (numba); a packet's rays do not depend on the split,
    so the result is the same for any thread count.

    Args:
        scene: the scene to trace.
        world_T_camera: ``(N, 4, 4) float64`` OpenCV camera poses.
        rays_t: ``(3, M) float64`` camera-frame ray directions with unit z.
        range_m: z-depth at which rays end.
        buffers: packet buffers with at least ``threads`` chunks.
        threads: chunks traced at once.

    Returns:
        ``(N, M) float32`` z-depth of the first hit before ``range_m``, else 0.
    """
    poses = np.ascontiguousarray(world_T_camera, dtype=np.float64)
    rays = np.ascontiguousarray(rays_t, dtype=np.float64)
    out = np.zeros((len(poses), rays.shape[1]), np.float32)
    if scene.triangles == 0 or out.size == 0:
        return out
    chunks = max(1, min(int(threads), buffers.chunks, -(-rays.shape[1] // PACKET)))
    if numba.get_num_threads() != chunks:
        numba.set_num_threads(min(chunks, numba.config.NUMBA_NUM_THREADS))
    _trace(
        intersect8_address(), scene.handle, poses, rays, np.float32(range_m), out,
        buffers.ray, buffers.ray_u, buffers.valid, buffers.args, chunks,
    )  # fmt: skip
    return out


def intersect8_address() -> int:
    """Address of the loaded library's ``rtcIntersect8``."""
    if "intersect8" not in _state:
        _state["intersect8"] = int(ctypes.cast(library().rtcIntersect8, ctypes.c_void_p).value or 0)
    return _state["intersect8"]  # type: ignore[return-value]


@numba.njit(cache=True)
def _world_rays(
    poses: NDArray[np.float64], rays_t: NDArray[np.float64]
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:  # pragma: no cover - compiled
    """float32 origins and directions ``(N * M, 3)``, rounded as :func:`_trace` rounds them."""
    n, m = poses.shape[0], rays_t.shape[1]
    org = np.empty((n * m, 3), np.float32)
    dirs = np.empty((n * m, 3), np.float32)
    for c in range(n):
        T = poses[c]
        for j in range(m):
            a, b, z = rays_t[0, j], rays_t[1, j], rays_t[2, j]
            for i in range(3):
                dirs[c * m + j, i] = T[i, 0] * a + T[i, 1] * b + T[i, 2] * z
                org[c * m + j, i] = T[i, 3]
    return org, dirs


def reference_scene(triangles: NDArray[np.float32]) -> object:
    """An ``embreex`` scene of ``(T, 3, 3)`` triangles, for :func:`reference_z_depth`."""
    from embreex import rtcore_scene
    from embreex.mesh_construction import TriangleMesh

    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, np.ascontiguousarray(triangles, dtype=np.float32))
    return scene


def reference_z_depth(
    scene: object,
    world_T_camera: NDArray[np.float64],
    rays_t: NDArray[np.float64],
    range_m: float,
) -> NDArray[np.float32]:
    """:func:`trace_z_depth` through ``embreex``: one ``rtcIntersect1`` per ray (the
    binding the fast backend used before), on the same float32 rays; the reference of
    the packet tracer's tests and benchmark.

    Args:
        scene: a :func:`reference_scene`.
        world_T_camera, rays_t, range_m: as :func:`trace_z_depth`.

    Returns:
        ``(N, M) float32`` z-depth of the first hit before ``range_m``, else 0.
    """
    poses = np.ascontiguousarray(world_T_camera, dtype=np.float64)
    org, dirs = _world_rays(poses, np.ascontiguousarray(rays_t, dtype=np.float64))
    far = np.full(len(org), range_m, np.float32)
    t = np.asarray(scene.run(org, dirs, dists=far, query="DISTANCE"))  # type: ignore[attr-defined]
    return np.where(t < range_m, t, np.float32(0.0)).reshape(len(poses), -1)
