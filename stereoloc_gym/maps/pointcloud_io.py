"""Point-cloud map files: PLY, PCD, LAS and LAZ in, ``(N, 3)`` points out (and back).

Formats read by :func:`read_point_cloud` (chosen by the file suffix):

- PLY (``.ply``): ``ascii``, ``binary_little_endian`` and ``binary_big_endian``; the
  ``x``, ``y``, ``z`` properties of the ``vertex`` element (other properties and
  elements are skipped; binary files whose elements before ``vertex`` have list
  properties are refused). Element counts must be >= 0, and a binary file must hold
  every element's bytes the header announces before ``vertex``.
- PCD (``.pcd``): ``DATA ascii``, ``binary`` and ``binary_compressed`` (PCL's LZF of the
  fields one after the other, read by :mod:`stereoloc_gym.maps.lzf`), fields ``x``,
  ``y``, ``z`` of any ``SIZE``/``TYPE``.
- LAS/LAZ (``.las``, ``.laz``) with ``laspy`` (and ``lazrs`` for LAZ): coordinates with
  the header's scale and offset applied.

Non-finite points are an error. :func:`write_point_cloud` writes PLY (binary little
endian or ascii), PCD (binary or ascii) and LAS/LAZ (1 mm scale, offset at the minimum).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereoloc_gym.errors import InvalidValueError, MissingFileError, StereoLocError

SUFFIXES = (".ply", ".pcd", ".las", ".laz")

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("I", 8): "i8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("U", 8): "u8",
}


class PointCloudError(StereoLocError, ValueError):
    """A point-cloud file is malformed; the message names the file and the field."""


def _header_lines(
    path: Path, raw: bytes, end_marker: bytes, max_lines: int
) -> tuple[list[str], int]:
    """Header lines up to and including ``end_marker``, and the offset of the body."""
    pos, lines = 0, []
    for _ in range(max_lines):
        nl = raw.find(b"\n", pos)
        if nl < 0:
            break
        line = raw[pos:nl].decode("ascii", errors="replace").strip()
        pos = nl + 1
        lines.append(line)
        if line.split(" ")[0] == end_marker.decode():
            return lines, pos
    raise PointCloudError(f"{path}: header has no {end_marker.decode()!r} line")


def _read_ply(path: Path) -> NDArray[np.float64]:
    raw = path.read_bytes()
    if not raw.startswith(b"ply"):
        raise PointCloudError(f"{path}: not a PLY file (no 'ply' magic line)")
    lines, body = _header_lines(path, raw, b"end_header", 10000)
    fmt = ""
    elements: list[tuple[str, int, list[tuple[str, str, bool]]]] = []
    for line in lines[1:-1]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) < 2 or tok[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise PointCloudError(f"{path}: header field 'format': unknown {line!r}")
            fmt = tok[1]
        elif tok[0] == "element":
            try:
                elements.append((tok[1], int(tok[2]), []))
            except (IndexError, ValueError):
                raise PointCloudError(f"{path}: header field 'element': bad {line!r}") from None
            if elements[-1][1] < 0:
                raise PointCloudError(
                    f"{path}: header field {line!r}: the element count must be >= 0"
                )
        elif tok[0] == "property":
            if not elements:
                raise PointCloudError(f"{path}: header field 'property' before any element")
            if len(tok) == 5 and tok[1] == "list":
                elements[-1][2].append((tok[4], tok[3], True))
            elif len(tok) == 3 and tok[1] in _PLY_TYPES:
                elements[-1][2].append((tok[2], _PLY_TYPES[tok[1]], False))
            else:
                raise PointCloudError(f"{path}: header field 'property': bad {line!r}")
        else:
            raise PointCloudError(f"{path}: unknown header line {line!r}")
    if not fmt:
        raise PointCloudError(f"{path}: header field 'format' is missing")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise PointCloudError(f"{path}: header has no 'element vertex'")
    k = names.index("vertex")
    _, n, props = elements[k]
    pnames = [p[0] for p in props]
    for axis in "xyz":
        if axis not in pnames:
            raise PointCloudError(f"{path}: element 'vertex' has no property {axis!r}")
    if fmt == "ascii":
        text = raw[body:].decode("ascii", errors="replace").split("\n")
        skip = sum(e[1] for e in elements[:k])
        if any(p[2] for p in props):
            raise PointCloudError(f"{path}: element 'vertex' has list properties")
        rows = [r for r in text[skip : skip + n]]
        try:
            arr = np.array([r.split() for r in rows], dtype=np.float64).reshape(n, len(props))
        except ValueError:
            raise PointCloudError(
                f"{path}: element 'vertex': expected {n} rows of {len(props)} numbers"
            ) from None
        return arr[:, [pnames.index(a) for a in "xyz"]]
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body
    for _, cnt, pr in elements[:k]:
        if any(p[2] for p in pr):
            raise PointCloudError(f"{path}: binary element before 'vertex' has list properties")
        offset += cnt * int(np.dtype([(p[0], order + p[1]) for p in pr]).itemsize)
    if any(p[2] for p in props):
        raise PointCloudError(f"{path}: element 'vertex' has list properties")
    dt = np.dtype([(p[0], order + p[1]) for p in props])
    if len(raw) - offset < n * dt.itemsize:
        raise PointCloudError(
            f"{path}: header field 'element vertex {n}' needs {n * dt.itemsize} bytes, the "
            f"file has {len(raw) - offset}"
        )
    rec = np.frombuffer(raw, dtype=dt, count=n, offset=offset)
    return np.stack([rec[a].astype(np.float64) for a in "xyz"], axis=1)


def _read_pcd(path: Path) -> NDArray[np.float64]:
    raw = path.read_bytes()
    lines, body = _header_lines(path, raw, b"DATA", 200)
    head: dict[str, list[str]] = {}
    for line in lines:
        tok = line.split()
        if tok and not tok[0].startswith("#"):
            head[tok[0].upper()] = tok[1:]
    for key in ("FIELDS", "SIZE", "TYPE", "POINTS", "DATA"):
        if key not in head:
            raise PointCloudError(f"{path}: header field {key!r} is missing")
    fields = head["FIELDS"]
    count = [int(c) for c in head.get("COUNT", ["1"] * len(fields))]
    try:
        sizes = [int(v) for v in head["SIZE"]]
        n = int(head["POINTS"][0])
    except (ValueError, IndexError):
        raise PointCloudError(
            f"{path}: header field 'SIZE' or 'POINTS' is not an integer"
        ) from None
    types = head["TYPE"]
    if not len(fields) == len(sizes) == len(types) == len(count):
        raise PointCloudError(f"{path}: header fields FIELDS, SIZE, TYPE, COUNT differ in length")
    for axis in "xyz":
        if axis not in fields:
            raise PointCloudError(f"{path}: header field 'FIELDS' has no {axis!r}")
    data = head["DATA"][0].lower() if head["DATA"] else ""
    cols = []  # (name, dtype, count)
    for f, s, t, c in zip(fields, sizes, types, count, strict=True):
        if (t.upper(), s) not in _PCD_TYPES:
            raise PointCloudError(f"{path}: header field 'TYPE'/'SIZE' {t}/{s} of {f!r} unknown")
        cols.append((f, _PCD_TYPES[(t.upper(), s)], c))
    idx = {f: i for i, f in enumerate(fields)}
    if data == "ascii":
        text = raw[body:].decode("ascii", errors="replace").split("\n")
        rows = [r.split() for r in text if r.strip()][:n]
        width = sum(count)
        try:
            arr = np.array(rows, dtype=np.float64).reshape(n, width)
        except ValueError:
            raise PointCloudError(
                f"{path}: DATA ascii: expected {n} rows of {width} values (header field POINTS)"
            ) from None
        starts = np.concatenate([[0], np.cumsum(count)])
        return arr[:, [int(starts[idx[a]]) for a in "xyz"]]
    if data == "binary":
        dt = np.dtype([(f, "<" + d, (c,)) if c > 1 else (f, "<" + d) for f, d, c in cols])
        if len(raw) - body < n * dt.itemsize:
            raise PointCloudError(
                f"{path}: header field 'POINTS {n}' needs {n * dt.itemsize} bytes of DATA "
                f"binary, the file has {len(raw) - body}"
            )
        rec = np.frombuffer(raw, dtype=dt, count=n, offset=body)
        return np.stack([rec[a].astype(np.float64).reshape(n) for a in "xyz"], axis=1)
    if data == "binary_compressed":
        return _pcd_compressed(path, raw, body, cols, n)
    raise PointCloudError(
        f"{path}: header field 'DATA {data}' is not supported (ascii, binary and "
        "binary_compressed are)"
    )


def _pcd_compressed(
    path: Path, raw: bytes, body: int, cols: list[tuple[str, str, int]], n: int
) -> NDArray[np.float64]:
    """``DATA binary_compressed``: ``uint32`` compressed and decompressed sizes, then
    LZF of the fields one after the other (all points' ``x``, then all ``y``, ...)."""
    from stereoloc_gym.maps.lzf import LzfError, lzf_decompress

    if len(raw) - body < 8:
        raise PointCloudError(f"{path}: DATA binary_compressed: no size words after the header")
    csize, usize = (int(v) for v in np.frombuffer(raw, "<u4", count=2, offset=body))
    need = sum(np.dtype(d).itemsize * c for _, d, c in cols) * n
    if usize != need:
        raise PointCloudError(
            f"{path}: DATA binary_compressed: decompressed size {usize} bytes, but header "
            f"fields POINTS {n}, SIZE and COUNT need {need}"
        )
    if len(raw) - body - 8 < csize:
        raise PointCloudError(
            f"{path}: DATA binary_compressed: {csize} compressed bytes announced, the file "
            f"has {len(raw) - body - 8}"
        )
    src = np.frombuffer(raw, np.uint8, count=csize, offset=body + 8)
    try:
        buf = lzf_decompress(src, usize) if n else np.empty(0, np.uint8)
    except LzfError as exc:
        raise PointCloudError(f"{path}: DATA binary_compressed: {exc}") from None
    out, pos = {}, 0
    for f, d, c in cols:
        nbytes = np.dtype(d).itemsize * c * n
        if f in "xyz" and len(f) == 1:
            a = np.frombuffer(buf[pos : pos + nbytes].tobytes(), "<" + d).reshape(n, c)
            out[f] = a[:, 0].astype(np.float64)
        pos += nbytes
    return np.stack([out[a] for a in "xyz"], axis=1)


def _read_las(path: Path) -> NDArray[np.float64]:
    import laspy

    try:
        las = laspy.read(str(path))
    except Exception as exc:  # laspy raises its own and OS errors on corrupt headers
        raise PointCloudError(f"{path}: not a readable LAS/LAZ file: {exc}") from None
    return np.stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)], axis=1)


def read_point_cloud(
    path: str | Path, *, offset_m: ArrayLike = (0.0, 0.0, 0.0)
) -> NDArray[np.float32]:
    """Read a point-cloud file.

    Args:
        path: a ``.ply``, ``.pcd``, ``.las`` or ``.laz`` file.
        offset_m: ``(3,)`` metres added to every point (in float64, before the cast),
            e.g. to move georeferenced points into the world frame.

    Returns:
        ``(N, 3) float32`` points, metres.

    Raises:
        FileNotFoundError: the file does not exist.
        PointCloudError: unsupported suffix, malformed header (naming the field), short
            or unreadable data, no points, or non-finite coordinates.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"point-cloud file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        pts = _read_ply(path)
    elif suffix == ".pcd":
        pts = _read_pcd(path)
    elif suffix in (".las", ".laz"):
        pts = _read_las(path)
    else:
        raise PointCloudError(
            f"{path}: unsupported point-cloud format {suffix!r}; expected one of "
            f"{', '.join(SUFFIXES)}"
        )
    if len(pts) == 0:
        raise PointCloudError(f"{path}: no points")
    if not np.all(np.isfinite(pts)):
        bad = int(np.flatnonzero(~np.isfinite(pts).all(axis=1))[0])
        raise PointCloudError(f"{path}: point {bad} has non-finite coordinates")
    off = np.asarray(offset_m, dtype=np.float64).reshape(3)
    return (pts + off).astype(np.float32)


def write_point_cloud(path: str | Path, points: ArrayLike, *, binary: bool = True) -> None:
    """Write points to a PLY, PCD, LAS or LAZ file (format by suffix).

    Args:
        path: the file to write (``.ply``, ``.pcd``, ``.las``, ``.laz``).
        points: ``(N, 3)`` points, metres; written as float32 to PLY/PCD, with 1 mm
            resolution to LAS/LAZ.
        binary: binary PLY/PCD (``False``: ascii); ignored for LAS/LAZ.

    Raises:
        ValueError: points not ``(N, 3)`` finite, or an unsupported suffix.
    """
    path = Path(path)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise InvalidValueError(f"{path}: points must be a finite (N, 3) array, got {pts.shape}")
    n = len(pts)
    suffix = path.suffix.lower()
    f32 = pts.astype("<f4")
    if suffix == ".ply":
        fmt = "binary_little_endian" if binary else "ascii"
        head = (
            f"ply\nformat {fmt} 1.0\nelement vertex {n}\n"
            "property float x\nproperty float y\nproperty float z\nend_header\n"
        )
        body = (
            f32.tobytes()
            if binary
            else "".join(f"{a!r} {b!r} {c!r}\n" for a, b, c in f32.astype(float).tolist()).encode()
        )
        path.write_bytes(head.encode() + body)
    elif suffix == ".pcd":
        data = "binary" if binary else "ascii"
        head = (
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
            f"SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
            f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
        )
        body = (
            f32.tobytes()
            if binary
            else "".join(f"{a!r} {b!r} {c!r}\n" for a, b, c in f32.astype(float).tolist()).encode()
        )
        path.write_bytes(head.encode() + body)
    elif suffix in (".las", ".laz"):
        import laspy

        header = laspy.LasHeader(point_format=0, version="1.2")
        header.scales = np.array([0.001, 0.001, 0.001])
        header.offsets = np.floor(pts.min(axis=0)) if n else np.zeros(3)
        las = laspy.LasData(header)
        las.x, las.y, las.z = pts[:, 0], pts[:, 1], pts[:, 2]
        las.write(str(path))
    else:
        raise InvalidValueError(
            f"{path}: unsupported point-cloud format {suffix!r}; expected one of "
            f"{', '.join(SUFFIXES)}"
        )
