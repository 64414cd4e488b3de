"""Trajectory files: TUM and KITTI round trips, malformed lines named by file:line,
atomic writes that never lose what a file held."""

from __future__ import annotations

import numpy as np
import pytest
from drive_testlib import make_drive

from stereoloc_gym.errors import InvalidValueError, MissingFileError
from stereoloc_gym.evaluation.trajectory_io import (
    TrajectoryFileError,
    format_kitti,
    read_kitti,
    read_times,
    read_tum,
    write_kitti,
    write_times,
    write_tum,
)


@pytest.fixture
def poses() -> np.ndarray:
    return make_drive(np.random.default_rng(3), 40)


def test_kitti_round_trip_is_exact_to_print_precision(tmp_path, poses):
    p = write_kitti(tmp_path / "x.kitti.txt", poses)
    lines = p.read_text().splitlines()
    assert len(lines) == 40
    assert all(len(ln.split(" ")) == 12 for ln in lines)
    # row-major top 3x4: the 4th, 8th and 12th numbers are the position
    first = [float(v) for v in lines[0].split()]
    np.testing.assert_allclose(first[3::4], poses[0, :3, 3], rtol=1e-12)
    np.testing.assert_allclose(first[0:3], poses[0, 0, :3], rtol=1e-12, atol=1e-15)
    back = read_kitti(p)
    assert back.shape == (40, 4, 4)
    np.testing.assert_allclose(back, poses, rtol=1e-11, atol=1e-12)
    np.testing.assert_array_equal(back[:, 3], np.tile([0.0, 0.0, 0.0, 1.0], (40, 1)))


def test_tum_round_trip(tmp_path, poses):
    t = 1e3 + 0.1 * np.arange(40)
    tr = read_tum(write_tum(tmp_path / "x.tum", t, poses))
    np.testing.assert_allclose(tr.t_s, t, atol=1e-6)
    np.testing.assert_allclose(tr.poses(), poses, atol=1e-6)


def test_times_round_trip(tmp_path):
    t = 0.1 * np.arange(25) + 12.5
    np.testing.assert_allclose(read_times(write_times(tmp_path / "times.txt", t)), t, atol=1e-9)


def test_empty_trajectories_round_trip(tmp_path):
    assert read_kitti(write_kitti(tmp_path / "e.kitti.txt", np.zeros((0, 4, 4)))).shape == (
        0,
        4,
        4,
    )
    assert len(read_tum(write_tum(tmp_path / "e.tum", [], np.zeros((0, 4, 4))))) == 0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n", r"bad\.kitti\.txt:2: expected 12"),
        ("\n1 0 0 0 0 1 0 0 0 0 1 x\n", r"bad\.kitti\.txt:2: expected 12"),
        ("1 0 0 0 0 1 0 0 0 0 1 nan\n", r"bad\.kitti\.txt:1: expected 12"),
        ("2 0 0 0 0 1 0 0 0 0 1 0\n", r"bad\.kitti\.txt:1: the rotation block is not"),
        ("-1 0 0 0 0 1 0 0 0 0 1 0\n", r"bad\.kitti\.txt:1: .*det R = -1"),
    ],
)
def test_kitti_bad_line_names_file_and_line(tmp_path, text, match):
    p = tmp_path / "bad.kitti.txt"
    p.write_text(text)
    with pytest.raises(TrajectoryFileError, match=match):
        read_kitti(p)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("# c\n0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0\n", r"bad\.tum:3: expected 8 numbers"),
        ("0 1 2 3 0 0 0 1\n0 1 2 3 a 0 0 1\n", r"bad\.tum:2: expected 8 numbers"),
        # qw first (a common column-order mistake) still has norm 1; a scaled one not
        ("0 1 2 3 0 0 0 2\n", r"bad\.tum:1: quaternion .* norm 2"),
    ],
)
def test_tum_bad_line_names_file_and_line(tmp_path, text, match):
    p = tmp_path / "bad.tum"
    p.write_text(text)
    with pytest.raises(TrajectoryFileError, match=match):
        read_tum(p)


def test_times_bad_line_names_file_and_line(tmp_path):
    p = tmp_path / "times.txt"
    p.write_text("0.0\n0.1 0.2\n")
    with pytest.raises(TrajectoryFileError, match=r"times\.txt:2: expected one time stamp"):
        read_times(p)


@pytest.mark.parametrize("reader", [read_kitti, read_tum, read_times])
def test_missing_file_is_named(tmp_path, reader):
    with pytest.raises(MissingFileError, match="nope.txt"):
        reader(tmp_path / "nope.txt")


def test_failed_write_keeps_the_old_file(tmp_path, poses):
    p = write_kitti(tmp_path / "x.kitti.txt", poses)
    before = p.read_bytes()
    bad = poses.copy()
    bad[5, 0, 3] = np.nan
    with pytest.raises(InvalidValueError, match="pose 5 is not finite"):
        write_kitti(p, bad)
    with pytest.raises(InvalidValueError, match="3 timestamps for 40 poses"):
        write_tum(tmp_path / "x.tum", [0.0, 0.1, 0.2], poses)
    assert p.read_bytes() == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["x.kitti.txt"]  # no temp left


def test_writers_do_not_modify_their_input(poses):
    ref = poses.copy()
    poses.setflags(write=False)
    format_kitti(poses)
    np.testing.assert_array_equal(poses, ref)
