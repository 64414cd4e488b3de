"""Point-cloud map files: round trips through real PLY/PCD/LAS/LAZ files, facts of what is
read, files written by other tools, and broken headers."""

from __future__ import annotations

import struct
from pathlib import Path

import laspy
import numpy as np
import pytest
import trimesh

from stereoloc_gym.maps.pointcloud_io import PointCloudError, read_point_cloud, write_point_cloud


@pytest.fixture(scope="module")
def points() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.uniform([-40.0, -25.0, -1.0], [60.0, 35.0, 18.0], (2000, 3))


@pytest.mark.parametrize(
    "name, binary, tol",
    [
        ("m.ply", True, 1e-5),
        ("m.ply", False, 1e-5),
        ("m.pcd", True, 1e-5),
        ("m.pcd", False, 1e-5),
        ("m.las", True, 5e-4),
        ("m.laz", True, 5e-4),
    ],
)
def test_round_trip(tmp_path, points, name, binary, tol):
    path = tmp_path / name
    write_point_cloud(path, points, binary=binary)
    got = read_point_cloud(path)
    assert got.dtype == np.float32 and got.shape == (2000, 3)
    np.testing.assert_allclose(got, points, atol=tol)
    np.testing.assert_allclose(got.min(axis=0), points.min(axis=0), atol=tol)
    np.testing.assert_allclose(got.max(axis=0), points.max(axis=0), atol=tol)


def test_ascii_and_binary_files_really_differ(tmp_path, points):
    write_point_cloud(tmp_path / "a.pcd", points, binary=False)
    write_point_cloud(tmp_path / "b.pcd", points, binary=True)
    assert b"DATA ascii" in (tmp_path / "a.pcd").read_bytes()
    assert b"DATA binary" in (tmp_path / "b.pcd").read_bytes()
    assert (tmp_path / "b.pcd").stat().st_size < (tmp_path / "a.pcd").stat().st_size


def test_las_scale_and_offset_are_applied(tmp_path):
    """Georeferenced LAS: integers times scale plus a large offset (RD New metres)."""
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales = np.array([0.01, 0.01, 0.001])
    header.offsets = np.array([84000.0, 447000.0, -5.0])
    las = laspy.LasData(header)
    las.X = np.array([0, 150, 100000], dtype=np.int32)
    las.Y = np.array([0, 250, 200000], dtype=np.int32)
    las.Z = np.array([0, 5000, 12345], dtype=np.int32)
    las.write(str(tmp_path / "geo.las"))
    got = read_point_cloud(tmp_path / "geo.las", offset_m=(-84000.0, -447000.0, 0.0))
    np.testing.assert_allclose(
        got, [[0.0, 0.0, -5.0], [1.5, 2.5, 0.0], [1000.0, 2000.0, 7.345]], atol=1e-4
    )


def test_ply_written_by_trimesh_with_extra_properties(tmp_path, points):
    colours = np.tile(np.array([[10, 20, 30, 255]], np.uint8), (len(points), 1))
    trimesh.PointCloud(points, colors=colours).export(tmp_path / "t.ply")
    np.testing.assert_allclose(read_point_cloud(tmp_path / "t.ply"), points, atol=1e-5)


def test_ply_big_endian_double_and_element_before_vertex(tmp_path):
    head = (
        b"ply\nformat binary_big_endian 1.0\ncomment made by hand\nelement camera 1\n"
        b"property float f\nelement vertex 2\nproperty double x\nproperty uchar i\n"
        b"property double y\nproperty double z\nend_header\n"
    )
    body = struct.pack(">f", 1.0) + struct.pack(">dBdd", 1.0, 7, 2.0, 3.0)
    body += struct.pack(">dBdd", -4.0, 8, 5.5, 6.25)
    (tmp_path / "be.ply").write_bytes(head + body)
    np.testing.assert_array_equal(
        read_point_cloud(tmp_path / "be.ply"), [[1, 2, 3], [-4, 5.5, 6.25]]
    )


def test_pcd_with_extra_fields_and_counts(tmp_path):
    text = (
        "VERSION 0.7\nFIELDS intensity x y z rgb\nSIZE 4 4 4 4 4\nTYPE F F F F U\n"
        "COUNT 2 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
        "9 9 1 2 3 0\n9 9 4 5 6 0\n"
    )
    (tmp_path / "x.pcd").write_text(text)
    np.testing.assert_array_equal(read_point_cloud(tmp_path / "x.pcd"), [[1, 2, 3], [4, 5, 6]])


def _pcd_header(**over: str) -> str:
    fields = {
        "VERSION": "0.7",
        "FIELDS": "x y z",
        "SIZE": "4 4 4",
        "TYPE": "F F F",
        "COUNT": "1 1 1",
        "WIDTH": "1",
        "HEIGHT": "1",
        "POINTS": "1",
        "DATA": "ascii",
    }
    fields.update(over)
    return "".join(f"{k} {v}\n" for k, v in fields.items() if v != "")


@pytest.mark.parametrize(
    "text, match",
    [
        (_pcd_header(DATA="binary_compressed"), r"DATA binary_compressed"),
        (_pcd_header(FIELDS="x y intensity"), r"header field 'FIELDS' has no 'z'"),
        (_pcd_header(POINTS=""), r"header field 'POINTS' is missing"),
        (_pcd_header(SIZE="4 4"), r"FIELDS, SIZE, TYPE, COUNT differ"),
        (_pcd_header(TYPE="F F Q"), r"'TYPE'/'SIZE' Q/4"),
        (_pcd_header(POINTS="3") + "1 2 3\n", r"expected 3 rows of 3 values"),
        (_pcd_header(DATA="binary") + "abc", r"'POINTS 1' needs 12 bytes"),
        (_pcd_header() + "1 nan 3\n", r"point 0 has non-finite"),
    ],
)
def test_broken_pcd_headers_name_file_and_field(tmp_path, text, match):
    path = tmp_path / "broken.pcd"
    path.write_text(text)
    with pytest.raises(PointCloudError, match=r"broken\.pcd: .*" + match):
        read_point_cloud(path)


@pytest.mark.parametrize(
    "text, match",
    [
        (b"ply\nformat binary_middle_endian 1.0\nend_header\n", r"header field 'format'"),
        (
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
            b"end_header\n1 2\n",
            r"element 'vertex' has no property 'z'",
        ),
        (b"ply\nformat ascii 1.0\nelement vertex two\nend_header\n", r"header field 'element'"),
        (b"ply\nformat ascii 1.0\nelement face 1\nend_header\n", r"no 'element vertex'"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", r"no 'end_header'"),
        (
            b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n" + b"\0" * 12,
            r"'element vertex 5' needs 60 bytes",
        ),
        (b"PK\x03\x04", r"not a PLY file"),
    ],
)
def test_broken_ply_headers_name_file_and_field(tmp_path, text, match):
    path = tmp_path / "broken.ply"
    path.write_bytes(text)
    with pytest.raises(PointCloudError, match=r"broken\.ply: .*" + match):
        read_point_cloud(path)


def test_broken_las_and_unknown_suffix_and_missing_file(tmp_path, points):
    (tmp_path / "bad.las").write_bytes(b"LASF" + b"\0" * 50)
    with pytest.raises(PointCloudError, match=r"bad\.las: not a readable LAS/LAZ"):
        read_point_cloud(tmp_path / "bad.las")
    (tmp_path / "pts.xyz").write_text("1 2 3\n")
    with pytest.raises(PointCloudError, match=r"pts\.xyz: unsupported point-cloud format"):
        read_point_cloud(tmp_path / "pts.xyz")
    with pytest.raises(FileNotFoundError, match="gone.ply"):
        read_point_cloud(tmp_path / "gone.ply")
    with pytest.raises(ValueError, match=r"finite \(N, 3\)"):
        write_point_cloud(tmp_path / "x.ply", points[:, :2])


def test_reading_does_not_depend_on_the_suffix_case(tmp_path, points):
    write_point_cloud(tmp_path / "UP.PLY", points)
    assert Path(tmp_path / "UP.PLY").is_file()
    assert read_point_cloud(tmp_path / "UP.PLY").shape == (2000, 3)


def test_pcd_binary_compressed_written_by_pypcd4(tmp_path, points):
    """An independent writer (pypcd4, liblzf through python-neo-lzf), with an extra
    field and repeated values (LZF back references that overlap their output)."""
    pypcd4 = pytest.importorskip("pypcd4")
    pts = points.astype(np.float32).copy()
    pts[:500, 2] = 1.5  # long runs: back references
    intensity = np.arange(len(pts), dtype=np.uint16) % 7
    pc = pypcd4.PointCloud.from_points(
        [pts[:, 0], pts[:, 1], pts[:, 2], intensity],
        ("x", "y", "z", "intensity"),
        (np.float32, np.float32, np.float32, np.uint16),
    )
    path = tmp_path / "c.pcd"
    pc.save(path, encoding=pypcd4.Encoding.BINARY_COMPRESSED)
    assert b"DATA binary_compressed" in path.read_bytes()[:400]
    got = read_point_cloud(path)
    np.testing.assert_array_equal(got, pts)


def test_pcd_binary_compressed_from_hand_built_bytes(tmp_path):
    """Bytes built from the PCD and LZF specs: a literal run, then a back reference
    that repeats the first point's 12 bytes 3 more times (overlapping its output)."""
    p = np.array([1.0, 2.0, 3.0], "<f4")
    # field-major: x x x x y y y y z z z z; a literal of one x (4 bytes), a reference
    # of 12 bytes at distance 4 (x repeated), then the same for y and z
    body = b""
    for v in p:
        lit = struct.pack("<f", v)
        # control byte: length-2 = 10 -> (7 << 5) then 10-7 = 3 extra; offset 4-1 = 3
        body += bytes([len(lit) - 1]) + lit + bytes([(7 << 5) | 0, 10 - 7, 3])
    head = _pcd_header(POINTS="4", WIDTH="4", DATA="binary_compressed").encode()
    path = tmp_path / "hand.pcd"
    path.write_bytes(head + struct.pack("<II", len(body), 48) + body)
    np.testing.assert_array_equal(read_point_cloud(path), np.tile(p, (4, 1)))
    # the same bytes with a reference before the start of the output
    bad = bytearray(body)
    bad[5 + 2] = 200  # the first reference's offset byte: distance 201 > 4 bytes written
    path.write_bytes(head + struct.pack("<II", len(bad), 48) + bytes(bad))
    with pytest.raises(PointCloudError, match=r"hand\.pcd: DATA binary_compressed: corrupt LZF"):
        read_point_cloud(path)


def test_ply_negative_vertex_count_before_faces_is_refused(tmp_path):
    """``element vertex -1`` used to read the face bytes as 13 garbage points."""
    face = struct.pack("<B3i", 3, 0, 1, 2) * 13
    path = tmp_path / "neg.ply"
    path.write_bytes(
        b"ply\nformat binary_little_endian 1.0\nelement vertex -1\nproperty float x\n"
        b"property float y\nproperty float z\nelement face 13\n"
        b"property list uchar int vertex_indices\nend_header\n" + face
    )
    with pytest.raises(PointCloudError, match=r"neg\.ply: header field 'element vertex -1': "
                       r"the element count must be >= 0"):  # fmt: skip
        read_point_cloud(path)
