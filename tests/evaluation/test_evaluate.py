"""evaluate_trajectories and ``stereoloc eval``: matching, output, and one-line errors
that name the file at fault."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from drive_testlib import add_noise, make_drive

from stereoloc_gym.cli import main
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.evaluation.evaluate import associate_timestamps, evaluate_trajectories
from stereoloc_gym.evaluation.trajectory_io import write_kitti, write_tum


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(8)
    true = make_drive(rng, 120, step_m=0.5)  # 60 m
    est = add_noise(rng, true, 0.2, 0.01)
    t = 0.1 * np.arange(120)
    return (
        write_tum(tmp_path / "gt.tum", t, true),
        write_tum(tmp_path / "est.tum", t, est),
        true,
        est,
    )


def _run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def test_exact_estimate_scores_zero(files):
    gt, _, _, _ = files
    ev = evaluate_trajectories(gt, gt, drift_lengths_m=(25, 50))
    d = ev.to_dict()
    for k in ("ape_translation_max_m", "rpe_translation_max_m", "drift_translation_pct"):
        assert d[k] == pytest.approx(0.0, abs=1e-6), k
    assert d["ape_rotation_max_deg"] == pytest.approx(0.0, abs=1e-4)  # 9-digit quaternions
    assert d["matched_poses"] == 120 and d["drift_segments"] > 0


def test_ape_is_the_per_frame_position_error(files):
    gt, est, true, est_poses = files
    ev = evaluate_trajectories(gt, est)
    err = np.linalg.norm(est_poses[:, :3, 3] - true[:, :3, 3], axis=1)
    assert ev.ape_translation.mean == pytest.approx(err.mean(), abs=1e-5)
    assert ev.ape_translation.rmse == pytest.approx(math.sqrt((err**2).mean()), abs=1e-5)
    assert ev.rpe_translation.n == 119 and ev.alignment == "none"


def test_to_dict_states_frame_units_and_alignment(files):
    gt, est, _, _ = files
    d = evaluate_trajectories(gt, est).to_dict()
    assert d["frame"] == "world_T_vehicle of the files as given"
    assert d["alignment"] == "none" and d["alignment_scale"] == 1.0
    assert "m, deg, s" in d["units"]
    stat_keys = [k for k in d if k.startswith(("ape_", "rpe_")) and k != "rpe_pairs"]
    stat_keys = [k for k in stat_keys if k not in ("rpe_delta", "rpe_delta_unit")]
    assert len(stat_keys) == 24
    assert all(k.endswith(("_m", "_deg")) for k in stat_keys)
    # 60 m of drive: the devkit's 100..800 m segments do not fit
    assert d["drift_segments"] == 0 and math.isnan(d["drift_translation_pct"])


def test_association_takes_the_nearest_stamp_within_tolerance():
    t_ref = np.array([0.0, 0.1, 0.2, 0.3])
    t_est = np.array([0.004, 0.095, 0.15, 0.308, 0.5])  # 0.15 and 0.5 have no partner
    i_ref, i_est = associate_timestamps(t_ref, t_est, 0.01)
    assert i_ref.tolist() == [0, 1, 3] and i_est.tolist() == [0, 1, 3]
    # the longer series unsorted: evo's linear search, the same pairs
    i_ref, i_est = associate_timestamps(t_ref, t_est[::-1].copy(), 0.01)
    assert sorted(zip(i_ref.tolist(), i_est.tolist(), strict=True)) == [(0, 4), (1, 3), (3, 1)]
    # the shorter one (the estimate here) is the one searched from
    i_ref, i_est = associate_timestamps(t_est, t_ref, 0.01)
    assert i_ref.tolist() == [0, 1, 3] and i_est.tolist() == [0, 1, 3]


def test_human_output_is_a_table(files, capsys):
    gt, est, _, _ = files
    rc, out, _ = _run(["eval", "--gt", str(gt), "--est", str(est), "--drift-lengths",
                       "5,10"], capsys)  # fmt: skip
    assert rc == 0
    labels = ("APE translation (m)", "APE rotation (deg)", "RPE translation (m)",
              "RPE rotation (deg)", "KITTI drift", "alignment none", "120 matched")  # fmt: skip
    for label in labels:
        assert label in out
    assert "segments of 5, 10 m" in out


def test_json_writes_null_for_no_value(files, capsys):
    gt, est, _, _ = files
    rc, out, _ = _run(["eval", "--gt", str(gt), "--est", str(est), "--json"], capsys)
    assert rc == 0
    d = json.loads(out)  # strict JSON: NaN would not parse back as null
    assert d["drift_translation_pct"] is None and d["drift_segments"] == 0
    assert d["ape_translation_mean_m"] > 0.1


def test_kitti_files_of_different_lengths_are_refused(tmp_path, capsys):
    true = make_drive(np.random.default_rng(1), 10)
    g = write_kitti(tmp_path / "gt.kitti.txt", true)
    e = write_kitti(tmp_path / "est.kitti.txt", true[:9])
    with pytest.raises(InvalidValueError, match="gt.kitti.txt has 10 poses.*est.kitti.txt has 9"):
        evaluate_trajectories(g, e, fmt="kitti")


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("missing", "nope.tum"),
        ("bad_line", r"est\.tum:2: expected 8 numbers"),
        ("no_match", r"no time stamps of .*est\.tum .* match those of .*gt\.tum"),
        ("kitti_as_tum", r"est\.tum:1: expected 8 numbers"),
    ],
)
def test_cli_errors_are_one_line_naming_the_file(case, match, files, tmp_path, capsys):
    gt, est, true, _ = files
    if case == "missing":
        est = tmp_path / "nope.tum"
    elif case == "bad_line":
        est.write_text("0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 1\n")
    elif case == "no_match":
        write_tum(est, 1000.0 + 0.1 * np.arange(120), true)
    else:
        est.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")  # a KITTI line read as TUM
    rc, out, err = _run(["eval", "--gt", str(gt), "--est", str(est)], capsys)
    assert rc == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("stereoloc: error: ")
    assert re.search(match, lines[0]), lines[0]


def test_cli_rejects_bad_drift_lengths(files, capsys):
    gt, est, _, _ = files
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--gt", str(gt), "--est", str(est), "--drift-lengths", "25,-5"])
    assert exc.value.code == 2
    assert "positive lengths" in capsys.readouterr().err
