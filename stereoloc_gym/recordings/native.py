"""The project's own log format: a directory any logger can write.

Layout (``NNNNNN`` is the zero-based frame index, six digits)::

    manifest.json          what the log holds (below)
    poses.csv              ground truth, one row per frame
    left/NNNNNN.png        rectified left image (8-bit grey or RGB), every frame
    right/NNNNNN.png       rectified right image (optional channel)
    depth/NNNNNN.npy       stereo depth, float32 metres, 0 = invalid (optional), or
    depth/NNNNNN.png       the same as uint16 millimetres, 0 = invalid
    disparity/NNNNNN.npy   the matcher's disparity, float32 pixels, NaN = invalid
                           (optional; a replay then uses it instead of the depth)
    lidar/NNNNNN.bin       KITTI-style scans, (N, 4) float32 x y z reflectance in the
                           lidar frame (optional; needs ``vehicle_T_lidar``)
    gnss.csv               GNSS-INS readings, one row per frame (optional)
    odometry.csv           wheel speed and yaw rate, one row per frame (optional)

``manifest.json``::

    {
      "format": "stereoloc-log", "version": 1,
      "name": "my_drive",
      "rate_hz": 10.0,
      "num_frames": 120,
      "rig": {"width": 640, "height": 192, "fx": 358.0, "fy": 358.0,
              "cx": 319.5, "cy": 95.5, "baseline_m": 0.54,
              "vehicle_T_camera": [[r00, r01, r02, tx], [..], [..], [0, 0, 0, 1]],
              "max_depth_m": 80.0, "camera_height_m": 1.6},
      "channels": {"left": "png", "right": "png", "depth": "npy",
                   "disparity": "npy", "gnss": "csv", "odometry": "csv"},
      "gnss_origin": "receiver",           # or "simulated": where gnss.csv came from
      "vehicle_T_lidar": [[...4 rows...]],  # only with the lidar channel
      "geodetic_origin": [lat_deg, lon_deg, alt_m],   # optional
      "bounds_xy": [[xmin, ymin], [xmax, ymax]],      # optional, world extent, m
      "notes": ["free text", "..."]
    }

``channels`` names the channels present (absent = not recorded); ``left`` is
required and ``depth`` is ``"npy"`` or ``"png"``. Frames: world local metric, z up;
vehicle x forward, y left, z up with its origin at the GNSS antenna; camera OpenCV
(x right, y down, z forward), ``vehicle_T_camera`` the pose of the left camera.

CSV files have a header row, comma separators and one row per frame in frame order;
the ``t_s`` column (seconds, strictly increasing; the reader shifts it so the first
frame is at 0) must be the same in every file:

* ``poses.csv``: ``t_s,T00,T01,T02,T03,T10,T11,T12,T13,T20,T21,T22,T23``, the 3x4
  ``world_T_vehicle`` row-major (rotation rows with the translation last);
* ``gnss.csv``: ``t_s,valid,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,sigma_m``,
  ``valid`` 0 or 1; the position of the antenna in the world frame, the INS attitude
  and the reported horizontal 1-sigma. Values of rows with ``valid = 0`` are ignored
  (read as zeros);
* ``odometry.csv``: ``t_s,speed_mps,yaw_rate_rps``.

:func:`read_native` checks everything it can without decoding images (files, CSV
columns and values, rigid poses, timestamps, frame counts, image and depth sizes)
and raises :class:`~stereoloc_gym.recordings.types.RecordingError` naming the file and
the frame, line or field. :class:`NativeLogWriter` writes a log frame by frame into a
temporary directory beside the target and renames it into place at the end, so an
interrupted write never leaves a half-written log. ``docs/log_format.md`` is the same
description for users of other loggers.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from stereoloc_gym.core.rig import StereoRig
from stereoloc_gym.errors import ExistingOutputError, InvalidValueError, StateError
from stereoloc_gym.recordings.geodetic import (
    check_geodetic,
    check_geodetic_origin,
    geodetic_to_local,
)
from stereoloc_gym.recordings.plausibility import check_pose_steps
from stereoloc_gym.recordings.recording import Recording
from stereoloc_gym.recordings.types import FrameFiles, RecordedGnss, RecordingError

FORMAT_NAME = "stereoloc-log"
FORMAT_VERSION = 1

POSE_COLUMNS = ("t_s",) + tuple(f"T{r}{c}" for r in range(3) for c in range(4))
GNSS_COLUMNS = ("t_s", "valid", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad", "sigma_m")
#: ``gnss.csv`` with WGS-84 fixes instead of world positions (needs ``geodetic_origin``).
GNSS_GEODETIC_COLUMNS = ("t_s", "valid", "lat_deg", "lon_deg", "alt_m", *GNSS_COLUMNS[5:])
ODOMETRY_COLUMNS = ("t_s", "speed_mps", "yaw_rate_rps")
_RIG_KEYS = ("width", "height", "fx", "fy", "cx", "cy", "baseline_m", "max_depth_m")
_CHANNEL_TYPES = {
    "left": ("png",),
    "right": ("png",),
    "depth": ("npy", "png"),
    "disparity": ("npy",),
    "lidar": ("bin",),
    "gnss": ("csv",),
    "odometry": ("csv",),
}
_RIGID_TOL = 1e-6
_T_TOL_S = 1e-6

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "GNSS_GEODETIC_COLUMNS",
    "NativeLogWriter",
    "load_disparity_file",
    "read_native",
    "write_native",
]


def frame_name(k: int) -> str:
    """The file stem of frame ``k`` (``"000042"``)."""
    return f"{k:06d}"


# --------------------------------------------------------------------------- loading


def load_disparity_file(path: Path) -> NDArray[np.float32]:
    """A disparity map as ``(H, W) float32`` pixels, NaN where invalid.

    Raises:
        RecordingError: naming the file, on a wrong dtype or shape, or values that are
            neither NaN nor positive and finite.
    """
    try:
        d = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise RecordingError(f"{path}: cannot read the disparity map: {exc}") from None
    if d.dtype != np.float32 or d.ndim != 2:
        raise RecordingError(f"{path}: expected (H, W) float32 disparity, got {d.dtype} {d.shape}")
    with np.errstate(invalid="ignore"):
        bad = ~np.isnan(d) & ~(np.isfinite(d) & (d > 0))
    if bad.any():
        v, u = np.argwhere(bad)[0]
        raise RecordingError(
            f"{path}: disparity at row {v}, column {u} is {float(d[v, u])!r}; expected > 0 or NaN"
        )
    return d


# --------------------------------------------------------------------------- reading


def _fail(path: Path, msg: str) -> RecordingError:
    return RecordingError(f"{path}: {msg}")


def _matrix(value: Any, rows: int, path: Path, key: str) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=object)
    if a.shape != (rows, 4):
        raise _fail(path, f"{key}: expected {rows} rows of 4 numbers, got {value!r}")
    try:
        m = a.astype(np.float64)
    except (TypeError, ValueError):
        raise _fail(path, f"{key}: expected numbers, got {value!r}") from None
    if not np.isfinite(m).all():
        raise _fail(path, f"{key}: values must be finite")
    return m


def _check_rigid(T: NDArray[np.float64], path: Path, where: str) -> NDArray[np.float64]:
    """A ``(4, 4)`` rigid transform from ``T`` (3x4 or 4x4), or an error naming it."""
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > _RIGID_TOL or np.linalg.det(R) < 0:
        raise _fail(path, f"{where}: rotation is not a proper rotation (|R^T R - I| = {err:.3g})")
    if T.shape[0] == 4 and np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 0:
        raise _fail(path, f"{where}: bottom row must be [0, 0, 0, 1], got {T[3].tolist()}")
    out = np.eye(4)
    out[:3] = T[:3]
    return out


def _read_manifest(root: Path) -> dict[str, Any]:
    path = root / "manifest.json"
    if not root.is_dir():
        raise RecordingError(f"{root}: no such log directory")
    if not path.is_file():
        raise _fail(path, "missing (every native log has a manifest.json)")
    try:
        m = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(path, f"not valid JSON: {exc}") from None
    if not isinstance(m, dict):
        raise _fail(path, "expected a JSON object")
    if m.get("format") != FORMAT_NAME:
        raise _fail(path, f"format: expected {FORMAT_NAME!r}, got {m.get('format')!r}")
    if m.get("version") != FORMAT_VERSION:
        raise _fail(path, f"version: this reader knows {FORMAT_VERSION}, got {m.get('version')!r}")
    for key, kind in (("rate_hz", (int, float)), ("num_frames", int), ("rig", dict)):
        v = m.get(key)
        if isinstance(v, bool) or not isinstance(v, kind):
            raise _fail(path, f"{key}: missing or of the wrong type ({v!r})")
    if not m["rate_hz"] > 0 or not math.isfinite(m["rate_hz"]):
        raise _fail(path, f"rate_hz: must be > 0, got {m['rate_hz']!r}")
    if m["num_frames"] < 1:
        raise _fail(path, f"num_frames: must be >= 1, got {m['num_frames']}")
    ch = m.get("channels")
    if not isinstance(ch, dict) or "left" not in ch:
        raise _fail(path, f"channels: expected an object naming at least 'left', got {ch!r}")
    for name, kind in ch.items():
        if name not in _CHANNEL_TYPES:
            known = ", ".join(sorted(_CHANNEL_TYPES))
            raise _fail(path, f"channels: unknown channel {name!r}; known: {known}")
        if kind not in _CHANNEL_TYPES[name]:
            want = _CHANNEL_TYPES[name]
            raise _fail(path, f"channels.{name}: expected one of {want}, got {kind!r}")
    return m


def _rig(m: dict[str, Any], path: Path) -> StereoRig:
    r = m["rig"]
    vals: dict[str, Any] = {}
    for key in _RIG_KEYS:
        v = r.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise _fail(path, f"rig.{key}: missing or not a number ({v!r})")
        if not v > 0:
            raise _fail(path, f"rig.{key}: must be > 0, got {v!r}")
        vals[key] = v
    for key in ("width", "height"):
        if not isinstance(vals[key], int):
            raise _fail(path, f"rig.{key}: must be an integer, got {vals[key]!r}")
    h = r.get("camera_height_m", 1.6)
    if isinstance(h, bool) or not isinstance(h, int | float) or not math.isfinite(h):
        raise _fail(path, f"rig.camera_height_m: not a number ({h!r})")
    vTc = _matrix(r.get("vehicle_T_camera"), 4, path, "rig.vehicle_T_camera")
    return StereoRig(
        width=int(vals["width"]),
        height=int(vals["height"]),
        fx=float(vals["fx"]),
        fy=float(vals["fy"]),
        cx=float(vals["cx"]),
        cy=float(vals["cy"]),
        baseline_m=float(vals["baseline_m"]),
        vehicle_T_camera=_check_rigid(vTc, path, "rig.vehicle_T_camera"),
        max_depth_m=float(vals["max_depth_m"]),
        camera_height_m=float(h),
    )


def _read_csv(path: Path, columns: tuple[str, ...], num_frames: int) -> NDArray[np.float64]:
    """``(num_frames, len(columns))`` values of a CSV file, every check naming the line."""
    if not path.is_file():
        raise _fail(path, "missing (the manifest lists this channel)")
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise _fail(path, "empty; expected a header row")
    header = tuple(c.strip() for c in rows[0])
    if header != columns:
        raise _fail(path, f"line 1: header {','.join(header)!r}, expected {','.join(columns)!r}")
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if len(body) != num_frames:
        raise _fail(
            path, f"{len(body)} data rows, but manifest.json num_frames is {num_frames} "
            "(one row per frame)"
        )  # fmt: skip
    out = np.empty((num_frames, len(columns)))
    for k, row in enumerate(body):
        line = k + 2
        if len(row) != len(columns):
            raise _fail(
                path, f"line {line} (frame {k}): {len(row)} fields, expected {len(columns)}"
            )
        for j, (name, text) in enumerate(zip(columns, row, strict=True)):
            try:
                v = float(text)
            except ValueError:
                msg = f"line {line} (frame {k}): {name} = {text!r} is not a number"
                raise _fail(path, msg) from None
            if not math.isfinite(v):
                raise _fail(path, f"line {line} (frame {k}): {name} = {text!r} is not finite")
            out[k, j] = v
    return out


def _csv_header(path: Path) -> tuple[str, ...]:
    """The stripped header fields of a CSV file (empty for a missing or empty file)."""
    if not path.is_file():
        return ()
    with open(path, newline="") as fh:
        first = next(csv.reader(fh), [])
    return tuple(c.strip() for c in first)


def _check_times(t: NDArray[np.float64], path: Path) -> None:
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise _fail(
            path, f"line {k + 2} (frame {k}): t_s = {float(t[k])!r} is not after the previous "
            f"frame's {float(t[k - 1])!r} (timestamps must increase)"
        )  # fmt: skip


def _check_same_times(t: NDArray[np.float64], ref: NDArray[np.float64], path: Path) -> None:
    off = np.flatnonzero(np.abs(t - ref) > _T_TOL_S)
    if off.size:
        k = int(off[0])
        raise _fail(
            path,
            f"line {k + 2} (frame {k}): t_s = {float(t[k])!r} differs from poses.csv "
            f"({float(ref[k])!r})",
        )


def _image_size(path: Path, what: str, k: int) -> tuple[int, int]:
    if not path.is_file():
        raise _fail(path, f"missing: the {what} image of frame {k}")
    try:
        with Image.open(path) as im:
            return im.size
    except (OSError, ValueError) as exc:
        raise _fail(path, f"frame {k}: not a readable image ({exc})") from None


def _array_shape(path: Path, what: str, k: int) -> tuple[int, ...]:
    if not path.is_file():
        raise _fail(path, f"missing: the {what} of frame {k}")
    try:
        return tuple(np.load(path, mmap_mode="r", allow_pickle=False).shape)
    except (OSError, ValueError, EOFError) as exc:
        raise _fail(path, f"frame {k}: not a readable .npy file ({exc})") from None


def _frame_files(root: Path, ch: dict[str, str], n: int, rig: StereoRig) -> tuple[FrameFiles, ...]:
    size = (rig.width, rig.height)
    frames = []
    for k in range(n):
        stem = frame_name(k)
        files: dict[str, Path] = {}
        for name in ("left", "right", "depth", "disparity", "lidar"):
            if name in ch:
                files[name] = root / name / f"{stem}.{ch[name]}"
        for name in ("left", "right"):
            if name in files:
                got = _image_size(files[name], name, k)
                if got != size:
                    raise _fail(
                        files[name], f"frame {k}: image is {got[0]}x{got[1]}, the rig in "
                        f"manifest.json says {size[0]}x{size[1]}"
                    )  # fmt: skip
        for name in ("depth", "disparity"):
            if name not in files:
                continue
            p = files[name]
            if p.suffix == ".png":
                w, h = _image_size(p, name, k)
                shape: tuple[int, ...] = (h, w)
            else:
                shape = _array_shape(p, name, k)
            if shape != (rig.height, rig.width):
                raise _fail(
                    p, f"frame {k}: {name} map has shape {shape}, the rig in manifest.json "
                    f"says ({rig.height}, {rig.width})"
                )  # fmt: skip
        if "lidar" in files and not files["lidar"].is_file():
            raise _fail(files["lidar"], f"missing: the lidar scan of frame {k}")
        frames.append(FrameFiles(frame_id=stem, **files))
    return tuple(frames)


def read_native(path: str | Path) -> Recording:
    """Read and check a log in the project's own format (see the module docstring).

    Args:
        path: the log directory (holding ``manifest.json``).

    Returns:
        The :class:`Recording` (``format = "native"``); images and depth maps stay on
        disk until a frame is loaded.

    Raises:
        RecordingError: naming the file and the frame, line or field at fault.
    """
    root = Path(path)
    m = _read_manifest(root)
    mpath = root / "manifest.json"
    rig = _rig(m, mpath)
    n = int(m["num_frames"])
    ch: dict[str, str] = m["channels"]

    ppath = root / "poses.csv"
    P = _read_csv(ppath, POSE_COLUMNS, n)
    t = P[:, 0]
    _check_times(t, ppath)
    if n > 1:
        dt = float(np.median(np.diff(t)))
        if abs(dt * m["rate_hz"] - 1.0) > 0.1:
            raise _fail(
                mpath, f"rate_hz = {m['rate_hz']} does not match poses.csv "
                f"(median frame interval {dt:.6g} s)"
            )  # fmt: skip
    poses = np.empty((n, 4, 4))
    for k in range(n):
        poses[k] = _check_rigid(P[k, 1:].reshape(3, 4), ppath, f"line {k + 2} (frame {k})")
    check_pose_steps(poses[:, :3, 3], t, lambda k: f"{ppath}: line {k + 2} (frame {k})")
    geo = m.get("geodetic_origin")
    if geo is not None:
        geo = check_geodetic_origin(geo, f"{mpath}: geodetic_origin")

    gnss = None
    if "gnss" in ch:
        gpath = root / "gnss.csv"
        geodetic = _csv_header(gpath) == GNSS_GEODETIC_COLUMNS
        G = _read_csv(gpath, GNSS_GEODETIC_COLUMNS if geodetic else GNSS_COLUMNS, n)
        _check_same_times(G[:, 0], t, gpath)
        bad = np.flatnonzero((G[:, 1] != 0) & (G[:, 1] != 1))
        if bad.size:
            k = int(bad[0])
            raise _fail(
                gpath, f"line {k + 2} (frame {k}): valid = {float(G[k, 1])!r}, expected 0 or 1"
            )
        valid = G[:, 1] == 1
        neg = np.flatnonzero(valid & (G[:, 8] < 0))
        if neg.size:
            k = int(neg[0])
            raise _fail(
                gpath, f"line {k + 2} (frame {k}): sigma_m = {float(G[k, 8])!r} must be >= 0"
            )
        if geodetic:
            G[:, 2:5] = _geodetic_rows(G, valid, geo, gpath, mpath)
        keep = valid[:, None]
        gnss = RecordedGnss(
            valid=valid,
            position_m=np.where(keep, G[:, 2:5], 0.0),
            rpy_rad=np.where(keep, G[:, 5:8], 0.0),
            sigma_m=np.where(valid, G[:, 8], 0.0),
        )
    odometry = None
    if "odometry" in ch:
        opath = root / "odometry.csv"
        O = _read_csv(opath, ODOMETRY_COLUMNS, n)  # noqa: E741
        _check_same_times(O[:, 0], t, opath)
        odometry = O[:, 1:3].copy()

    vTl = None
    if "lidar" in ch:
        vTl = _check_rigid(
            _matrix(m.get("vehicle_T_lidar"), 4, mpath, "vehicle_T_lidar"), mpath, "vehicle_T_lidar"
        )
    bounds = m.get("bounds_xy")
    if bounds is not None:
        b = np.asarray(bounds, dtype=object)
        try:
            bounds = b.astype(np.float64)
        except (TypeError, ValueError):
            bounds = None
        if bounds is None or bounds.shape != (2, 2) or not (bounds[1] > bounds[0]).all():
            msg = f"bounds_xy: expected [[xmin, ymin], [xmax, ymax]], got {b.tolist()}"
            raise _fail(mpath, msg)
    notes = m.get("notes", [])
    if not isinstance(notes, list) or not all(isinstance(s, str) for s in notes):
        raise _fail(mpath, f"notes: expected a list of strings, got {notes!r}")
    origin = m.get("gnss_origin")
    if "gnss" in ch and origin is not None:
        notes = [*notes, f"GNSS readings: {origin}"]

    frames = _frame_files(root, ch, n, rig)
    name = m.get("name", root.name)
    if not isinstance(name, str):
        raise _fail(mpath, f"name: expected a string, got {name!r}")
    return Recording(
        name=name,
        root=root,
        format="native",
        rig=rig,
        t_s=t - t[0],
        world_T_vehicle=poses,
        frames=frames,
        gnss=gnss,
        odometry=odometry,
        vehicle_T_lidar=vTl,
        geodetic_origin=geo,
        notes=tuple(notes),
        bounds_xy=bounds,
        rate_hz=float(m["rate_hz"]),
    )


def _geodetic_rows(
    G: NDArray[np.float64],
    valid: NDArray[np.bool_],
    origin: tuple[float, float, float] | None,
    gpath: Path,
    mpath: Path,
) -> NDArray[np.float64]:
    """``(N, 3)`` world positions of the valid WGS-84 fixes of ``gnss.csv`` (zeros else)."""
    if origin is None:
        raise _fail(
            gpath, "line 1: latitude/longitude columns need the world frame's geodetic_origin "
            f"in {mpath}"
        )  # fmt: skip
    for k in np.flatnonzero(valid):
        check_geodetic(*(float(v) for v in G[k, 2:5]), f"{gpath}: line {k + 2} (frame {k})")
    out = np.zeros((len(G), 3))
    if valid.any():
        out[valid] = geodetic_to_local(G[valid, 2], G[valid, 3], G[valid, 4], origin)
    return out


# --------------------------------------------------------------------------- writing


def _num(x: float) -> str:
    """Shortest text that reads back to the same float64."""
    return repr(float(x))


def _rows4(T: NDArray[np.float64]) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=np.float64)]


class NativeLogWriter:
    """Writes a native log frame by frame, atomically.

    Everything goes into a temporary directory beside ``out_dir``; :meth:`close` (or
    leaving the ``with`` block without an error) writes the CSV files and the
    manifest and renames the directory into place. An error, or leaving without
    closing, removes the temporary directory: no half-written log is ever visible.

    Args:
        out_dir: the log directory to create.
        rig: the stereo rig.
        rate_hz: nominal frame rate, Hz.
        name: the log's name (default: the directory name).
        depth: ``"npy"`` (float32 metres) or ``"png"`` (uint16 millimetres) for depth.
        overwrite: replace an existing ``out_dir``.
        gnss_origin: where the GNSS readings come from (``"receiver"``,
            ``"simulated"``), written to the manifest.
        vehicle_T_lidar: ``(4, 4)`` lidar pose, when frames carry scans.
        geodetic_origin: ``(lat_deg, lon_deg, alt_m)`` of the world origin.
        gnss_geodetic: the frames' GNSS positions are ``(lat_deg, lon_deg, alt_m)``
            (written as such, with :data:`GNSS_GEODETIC_COLUMNS`; the reader turns them
            into the world frame with ``geodetic_origin``, which is then required).
        bounds_xy: ``(2, 2)`` world extent, metres.
        notes: free text for the manifest.

    Raises:
        FileExistsError: ``out_dir`` exists and ``overwrite`` is False.
    """

    def __init__(
        self,
        out_dir: str | Path,
        rig: StereoRig,
        rate_hz: float,
        *,
        name: str | None = None,
        depth: str = "npy",
        overwrite: bool = False,
        gnss_origin: str = "receiver",
        vehicle_T_lidar: NDArray[np.float64] | None = None,
        geodetic_origin: tuple[float, float, float] | None = None,
        gnss_geodetic: bool = False,
        bounds_xy: NDArray[np.float64] | None = None,
        notes: tuple[str, ...] | list[str] = (),
    ) -> None:
        if depth not in ("npy", "png"):
            raise InvalidValueError(f"depth must be 'npy' or 'png', got {depth!r}")
        self.out_dir = Path(out_dir)
        if self.out_dir.exists() and not overwrite:
            raise ExistingOutputError(f"{self.out_dir}: exists; pass overwrite=True to replace it")
        self.rig = rig
        self.rate_hz = float(rate_hz)
        self.name = name or self.out_dir.name
        self.depth = depth
        self.overwrite = overwrite
        self.gnss_origin = gnss_origin
        self.vehicle_T_lidar = vehicle_T_lidar
        if geodetic_origin is not None:
            geodetic_origin = check_geodetic_origin(list(geodetic_origin), "geodetic_origin")
        elif gnss_geodetic:
            raise InvalidValueError("gnss_geodetic needs the geodetic_origin of the world frame")
        self.geodetic_origin = geodetic_origin
        self.gnss_geodetic = gnss_geodetic
        self.bounds_xy = bounds_xy
        self.notes = list(notes)
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.out_dir.name}.", dir=self.out_dir.parent))
        self._poses: list[str] = []
        self._gnss: list[str] = []
        self._odo: list[str] = []
        self._channels: dict[str, str] | None = None
        self._n = 0
        self._done = False

    def __enter__(self) -> NativeLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    def abort(self) -> None:
        """Drop everything written so far."""
        if not self._done:
            shutil.rmtree(self._tmp, ignore_errors=True)
            self._done = True

    def add_frame(
        self,
        t_s: float,
        world_T_vehicle: NDArray[np.float64],
        left: NDArray[np.uint8],
        *,
        right: NDArray[np.uint8] | None = None,
        depth_m: NDArray[np.float32] | None = None,
        disparity_px: NDArray[np.float32] | None = None,
        lidar: NDArray[np.float32] | None = None,
        gnss: tuple[bool, NDArray[np.float64], NDArray[np.float64], float] | None = None,
        odometry: tuple[float, float] | None = None,
    ) -> None:
        """Append one frame.

        Every frame must carry the same channels as the first.

        Args:
            t_s: timestamp, seconds.
            world_T_vehicle: ``(4, 4)`` ground truth.
            left, right: ``(H, W, 3)`` or ``(H, W)`` uint8 rectified images.
            depth_m: ``(H, W) float32`` stereo depth, metres, 0 = invalid.
            disparity_px: ``(H, W) float32`` disparity, pixels, NaN = invalid.
            lidar: ``(N, 4) float32`` scan in the lidar frame.
            gnss: ``(valid, position_m (3,), rpy_rad (3,), sigma_m)``.
            odometry: ``(speed_mps, yaw_rate_rps)``.

        Raises:
            ValueError: naming the frame, on a wrong shape or a channel set that
                differs from the first frame's.
        """
        if self._done:
            raise StateError(f"{self.out_dir}: the writer is closed")
        k = self._n
        ch = {"left": "png"}
        for nm, v, kind in (
            ("right", right, "png"),
            ("depth", depth_m, self.depth),
            ("disparity", disparity_px, "npy"),
            ("lidar", lidar, "bin"),
            ("gnss", gnss, "csv"),
            ("odometry", odometry, "csv"),
        ):
            if v is not None:
                ch[nm] = kind
        if self._channels is None:
            if "lidar" in ch and self.vehicle_T_lidar is None:
                raise InvalidValueError(f"frame {k}: a lidar scan needs vehicle_T_lidar")
            self._channels = ch
            for nm in ch:
                if ch[nm] != "csv":
                    (self._tmp / nm).mkdir()
        elif ch != self._channels:
            raise InvalidValueError(
                f"frame {k}: channels {sorted(ch)} differ from the first frame's "
                f"{sorted(self._channels)}"
            )
        hw = (self.rig.height, self.rig.width)
        stem = frame_name(k)
        for nm, img in (("left", left), ("right", right)):
            if img is None:
                continue
            a = np.asarray(img)
            if a.dtype != np.uint8 or a.shape[:2] != hw or a.ndim not in (2, 3):
                raise InvalidValueError(
                    f"frame {k}: {nm} must be {hw} uint8, got {a.dtype} {a.shape}"
                )
            Image.fromarray(a).save(self._tmp / nm / f"{stem}.png", compress_level=1)
        if depth_m is not None:
            d = np.asarray(depth_m, dtype=np.float32)
            if d.shape != hw:
                raise InvalidValueError(f"frame {k}: depth must be {hw}, got {d.shape}")
            if self.depth == "npy":
                np.save(self._tmp / "depth" / f"{stem}.npy", d)
            else:
                mm = np.clip(np.rint(d.astype(np.float64) * 1e3), 0, 65535).astype(np.uint16)
                Image.fromarray(mm).save(self._tmp / "depth" / f"{stem}.png")
        if disparity_px is not None:
            d = np.asarray(disparity_px, dtype=np.float32)
            if d.shape != hw:
                raise InvalidValueError(f"frame {k}: disparity must be {hw}, got {d.shape}")
            np.save(self._tmp / "disparity" / f"{stem}.npy", d)
        if lidar is not None:
            s = np.asarray(lidar, dtype=np.float32)
            if s.ndim != 2 or s.shape[1] != 4:
                raise InvalidValueError(f"frame {k}: lidar scan must be (N, 4), got {s.shape}")
            s.tofile(self._tmp / "lidar" / f"{stem}.bin")
        T = np.asarray(world_T_vehicle, dtype=np.float64)
        if T.shape != (4, 4):
            raise InvalidValueError(f"frame {k}: world_T_vehicle must be (4, 4), got {T.shape}")
        ts = _num(t_s)
        self._poses.append(",".join([ts, *(_num(v) for v in T[:3].ravel())]))
        if gnss is not None:
            valid, pos, rpy, sigma = gnss
            vals = [*np.asarray(pos, float).ravel(), *np.asarray(rpy, float).ravel(), sigma]
            if len(vals) != 7:
                raise InvalidValueError(f"frame {k}: gnss needs position (3,) and rpy (3,)")
            self._gnss.append(",".join([ts, "1" if valid else "0", *(_num(v) for v in vals)]))
        if odometry is not None:
            self._odo.append(",".join([ts, _num(odometry[0]), _num(odometry[1])]))
        self._n += 1

    def _write_csv(self, name: str, columns: tuple[str, ...], rows: list[str]) -> None:
        (self._tmp / name).write_text("\n".join([",".join(columns), *rows]) + "\n")

    def close(self) -> Path:
        """Write the CSV files and the manifest, and move the log into place.

        Returns:
            ``out_dir``.

        Raises:
            ValueError: no frame was added.
            FileExistsError: ``out_dir`` appeared meanwhile and ``overwrite`` is False.
        """
        if self._done:
            return self.out_dir
        try:
            if self._n == 0 or self._channels is None:
                raise InvalidValueError(f"{self.out_dir}: no frames were added")
            ch = self._channels
            self._write_csv("poses.csv", POSE_COLUMNS, self._poses)
            if "gnss" in ch:
                cols = GNSS_GEODETIC_COLUMNS if self.gnss_geodetic else GNSS_COLUMNS
                self._write_csv("gnss.csv", cols, self._gnss)
            if "odometry" in ch:
                self._write_csv("odometry.csv", ODOMETRY_COLUMNS, self._odo)
            rig = self.rig
            manifest: dict[str, Any] = {
                "format": FORMAT_NAME,
                "version": FORMAT_VERSION,
                "name": self.name,
                "rate_hz": self.rate_hz,
                "num_frames": self._n,
                "rig": {
                    **{k: getattr(rig, k) for k in ("width", "height")},
                    **{k: float(getattr(rig, k)) for k in _RIG_KEYS[2:]},
                    "camera_height_m": float(rig.camera_height_m),
                    "vehicle_T_camera": _rows4(rig.vehicle_T_camera),
                },
                "channels": ch,
            }
            if "gnss" in ch:
                manifest["gnss_origin"] = self.gnss_origin
            if self.vehicle_T_lidar is not None and "lidar" in ch:
                manifest["vehicle_T_lidar"] = _rows4(self.vehicle_T_lidar)
            if self.geodetic_origin is not None:
                manifest["geodetic_origin"] = [float(v) for v in self.geodetic_origin]
            if self.bounds_xy is not None:
                manifest["bounds_xy"] = np.asarray(self.bounds_xy, float).tolist()
            manifest["notes"] = self.notes
            (self._tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
            self._move_into_place()
        except BaseException:
            self.abort()
            raise
        self._done = True
        return self.out_dir

    def _move_into_place(self) -> None:
        out = self.out_dir
        old = None
        if out.exists():
            if not self.overwrite:
                raise ExistingOutputError(f"{out}: exists; pass overwrite=True to replace it")
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.replace(out, old / out.name)
        try:
            os.replace(self._tmp, out)
        except BaseException:
            if old is not None:
                os.replace(old / out.name, out)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def write_native(
    recording: Recording,
    out_dir: str | Path,
    *,
    depth: str = "npy",
    overwrite: bool = False,
) -> Path:
    """Write any :class:`Recording` (e.g. one read from KITTI) in the native format.

    Images are decoded and written as PNG, depth as ``depth`` (``"npy"`` or
    ``"png"``), disparity and lidar scans as they are; GNSS and odometry go to
    their CSV files when the recording has them.

    Args:
        recording: the recording to write.
        out_dir: the log directory to create.
        depth: encoding of the depth channel.
        overwrite: replace an existing ``out_dir``.

    Returns:
        ``out_dir``.

    Raises:
        FileExistsError: ``out_dir`` exists and ``overwrite`` is False.
        RecordingError: a frame of the recording has no left image, or a file of it
            cannot be read.
    """
    origin = "receiver"
    notes = list(recording.notes)
    for note in notes:
        if note.startswith("GNSS readings: "):
            origin = note.split(": ", 1)[1]
    notes = [s for s in notes if not s.startswith("GNSS readings: ")]
    with NativeLogWriter(
        out_dir,
        recording.rig,
        _rate(recording),
        name=recording.name,
        depth=depth,
        overwrite=overwrite,
        gnss_origin=origin,
        vehicle_T_lidar=recording.vehicle_T_lidar,
        geodetic_origin=recording.geodetic_origin,
        bounds_xy=recording.bounds_xy,
        notes=notes,
    ) as w:
        g = recording.gnss
        for k, f in enumerate(recording.frames):
            if f.left is None:
                raise RecordingError(f"{recording.root}: frame {f.frame_id} has no left image")
            w.add_frame(
                float(recording.t_s[k]),
                recording.world_T_vehicle[k],
                recording.left_image(k),
                right=recording.right_image(k) if f.right is not None else None,
                depth_m=recording.depth_m(k) if f.depth is not None else None,
                disparity_px=load_disparity_file(f.disparity) if f.disparity is not None else None,
                lidar=recording.lidar_points(k) if f.lidar is not None else None,
                gnss=(
                    (bool(g.valid[k]), g.position_m[k], g.rpy_rad[k], float(g.sigma_m[k]))
                    if g is not None
                    else None
                ),
                odometry=(
                    (float(recording.odometry[k, 0]), float(recording.odometry[k, 1]))
                    if recording.odometry is not None
                    else None
                ),
            )
    return Path(out_dir)


def _rate(recording: Recording) -> float:
    if recording.rate_hz is not None:
        return float(recording.rate_hz)
    if len(recording.t_s) < 2:
        return 10.0
    return float(1.0 / np.median(np.diff(recording.t_s)))
