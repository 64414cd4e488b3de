"""results_io: JSONL rows, partial/corrupt lines, resume truncation, TUM files."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from stereoloc_gym.bench.results import (
    ROW_KEYS,
    OutputLockedError,
    PartialLineWarning,
    ResultsFileError,
    ResultsWriter,
    TrajectoryFileError,
    format_tum,
    lock_output_dir,
    prepare_resume,
    read_kitti,
    read_results,
    read_steps,
    read_times,
    read_tum,
    trajectory_files,
    trajectory_paths,
    write_tum,
)
from stereoloc_gym.core.geometry import xyzrpy_to_matrix


def _row(cid: str, status: str = "ok", **extra) -> dict:
    row = {k: None for k in ROW_KEYS}
    row.update(
        cell_id=cid,
        suite="t",
        group="g",
        table="",
        tables=[],
        dataset="",
        scenario="urban_grid",
        optimizer="pso",
        seed=0,
        overrides={},
        optimizer_params={},
        status=status,
        error=None if status == "ok" else "ValueError: boom",
        summary={"mean_translation_m": 0.25, "nan_metric": float("nan")}
        if status == "ok"
        else None,
        wall_time_s=1.5,
        finished_at="2026-01-01T00:00:00+00:00",
        executor="local",
        versions={"python": "3.11"},
    )
    row.update(extra)
    return row


def _poses(n: int) -> np.ndarray:
    return np.array(
        [
            xyzrpy_to_matrix([k * 1.1, -2.0 + 0.1 * k, 1.7, 0.01, -0.02, 0.3 * k - 3.0])
            for k in range(n)
        ]
    )


def test_round_trip(tmp_path):
    w = ResultsWriter(tmp_path)
    recs = [{"frame": 0, "t_s": 0.0, "mode": "bootstrap", "cost": None}]
    t = np.arange(5) * 0.1
    w.write_cell(_row("a"), recs, t, _poses(5), _poses(5))
    w.write_cell(_row("b", "failed"))
    rows = read_results(tmp_path / "results.jsonl")
    assert [r["cell_id"] for r in rows] == ["a", "b"]
    assert rows[0]["summary"]["mean_translation_m"] == 0.25
    assert rows[0]["summary"]["nan_metric"] is None  # NaN -> null, strict JSON
    assert rows[1]["status"] == "failed" and rows[1]["error"].startswith("ValueError")
    assert read_results(tmp_path) == rows  # the directory works too
    steps = read_steps(tmp_path)
    assert steps == {"a": recs}
    est, gt = trajectory_paths(tmp_path, "a")
    assert est.is_file() and gt.is_file()
    assert not trajectory_paths(tmp_path, "b")[0].exists()
    # every line is strict JSON (no NaN tokens)
    for line in (tmp_path / "results.jsonl").read_text().splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-strict JSON {c}"))


def test_writer_writes_kitti_files_beside_the_tum_ones(tmp_path):
    w = ResultsWriter(tmp_path)
    t = 50.0 + np.arange(6) * 0.1
    est, gt = _poses(6), _poses(6)
    est[:, :3, 3] += 0.5
    w.write_cell(_row("a"), [], t, est, gt)
    w.write_cell(_row("b", "failed"))
    f = trajectory_files(tmp_path, "a")
    assert (f.est_tum, f.gt_tum) == trajectory_paths(tmp_path, "a")
    names = sorted(p.name for p in (tmp_path / "trajectories").iterdir())
    assert names == ["a.est.kitti.txt", "a.est.tum", "a.gt.kitti.txt", "a.gt.tum",
                     "a.times.txt"]  # fmt: skip
    for kitti, tum in ((f.est_kitti, f.est_tum), (f.gt_kitti, f.gt_tum)):
        np.testing.assert_allclose(read_kitti(kitti), read_tum(tum).poses(), atol=1e-6)
    np.testing.assert_allclose(read_times(f.times), read_tum(f.est_tum).t_s, atol=1e-9)
    assert not any(p.exists() for p in trajectory_files(tmp_path, "b").all())


def test_writer_rejects_incomplete_rows(tmp_path):
    w = ResultsWriter(tmp_path)
    row = _row("a")
    del row["versions"]
    with pytest.raises(ValueError, match="versions"):
        w.write_cell(row)
    with pytest.raises(ValueError, match="status"):
        w.write_cell(_row("a", status="maybe"))
    assert not (tmp_path / "results.jsonl").exists()


def test_partial_trailing_line_tolerated_and_truncated(tmp_path):
    w = ResultsWriter(tmp_path)
    w.write_cell(_row("a"), [{"frame": 0}])
    w.write_cell(_row("b"), [{"frame": 0}])
    rp = tmp_path / "results.jsonl"
    good = rp.read_bytes()
    with open(rp, "ab") as fh:
        fh.write(b'{"cell_id": "c", "status": "o')  # killed mid-write
    with open(tmp_path / "steps.jsonl", "a") as fh:  # c's steps were committed, its row not
        fh.write(json.dumps({"cell_id": "c", "records": []}) + "\n")
    with pytest.warns(PartialLineWarning, match="partial"):
        rows = read_results(rp)
    assert [r["cell_id"] for r in rows] == ["a", "b"]
    with pytest.warns(PartialLineWarning):
        state = prepare_resume(tmp_path)
    assert state.done == {"a", "b"}
    assert state.truncated_bytes == len(b'{"cell_id": "c", "status": "o')
    assert rp.read_bytes() == good  # complete rows untouched, byte for byte
    assert state.dropped_steps == 1
    assert set(read_steps(tmp_path)) == {"a", "b"}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(read_results(rp)) == 2  # clean now: no warning


def test_complete_last_row_without_newline_is_kept(tmp_path):
    rp = tmp_path / "results.jsonl"
    rp.write_text(json.dumps(_row("a")) + "\n" + json.dumps(_row("b")))
    assert [r["cell_id"] for r in read_results(rp)] == ["a", "b"]
    state = prepare_resume(tmp_path)
    assert state.done == {"a", "b"} and state.truncated_bytes == 0
    assert rp.read_text().endswith("\n")
    ResultsWriter(tmp_path).write_cell(_row("c"))
    assert [r["cell_id"] for r in read_results(rp)] == ["a", "b", "c"]


def test_corrupt_middle_line_names_file_and_line(tmp_path):
    rp = tmp_path / "results.jsonl"
    rp.write_text(json.dumps(_row("a")) + "\n{not json\n" + json.dumps(_row("b")) + "\n")
    with pytest.raises(ResultsFileError, match=r"results\.jsonl:2: corrupt line"):
        read_results(rp)
    with pytest.raises(ResultsFileError, match=r"results\.jsonl:2"):
        prepare_resume(tmp_path)
    rp.write_text(json.dumps(_row("a")) + "\n" + json.dumps(_row("a")) + "\n")
    with pytest.raises(ResultsFileError, match=r":2: cell 'a' already has a row at line 1"):
        read_results(rp)
    rp.write_text(json.dumps({"cell_id": "a"}) + "\n")
    with pytest.raises(ResultsFileError, match=r":1: results row lacks status"):
        read_results(rp)
    with pytest.raises(FileNotFoundError):
        read_results(tmp_path / "nope.jsonl")


def test_retry_failed_drops_only_failed_rows(tmp_path):
    w = ResultsWriter(tmp_path)
    w.write_cell(_row("a"), [])
    w.write_cell(_row("b", "failed"))
    w.write_cell(_row("c"), [])
    state = prepare_resume(tmp_path, retry_failed=True)
    assert state.done == {"a", "c"} and state.dropped_failed == 1
    assert [r["cell_id"] for r in read_results(tmp_path)] == ["a", "c"]


def test_tum_round_trip_and_evo_conventions(tmp_path):
    P = _poses(7)
    t = 0.1 * np.arange(7) + 1e3
    p = write_tum(tmp_path / "x.tum", t, P)
    lines = [ln for ln in p.read_text().splitlines() if not ln.startswith("#")]
    assert len(lines) == 7
    for ln in lines:  # evo / TUM RGB-D: 8 space-separated numbers
        cols = ln.split(" ")
        assert len(cols) == 8
        [float(c) for c in cols]
    arr = np.loadtxt(p, comments="#")  # what evo's reader does
    assert arr.shape == (7, 8)
    q = arr[:, 4:8]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-8)
    assert (q[:, 3] >= 0).all()
    tr = read_tum(p)
    np.testing.assert_allclose(tr.t_s, t, atol=1e-6)
    np.testing.assert_allclose(tr.poses(), P, atol=1e-6)
    assert format_tum([], np.zeros((0, 4, 4))).startswith("#")


def test_tum_bad_line_names_file_and_line(tmp_path):
    p = tmp_path / "bad.tum"
    p.write_text("# header\n0 1 2 3 0 0 0 1\n0 1 2\n")
    with pytest.raises(TrajectoryFileError, match=r"bad\.tum:3: expected 8 numbers"):
        read_tum(p)


def test_lock_is_exclusive(tmp_path):
    with lock_output_dir(tmp_path):
        with pytest.raises(OutputLockedError, match="another bench run"):
            with lock_output_dir(tmp_path):
                pass
    with lock_output_dir(tmp_path):  # released
        pass
