"""``stereoloc eval`` and :func:`evaluate_trajectories` agree with evo's ``evo_ape`` and
``evo_rpe`` (evo's Python API, driven as its command-line tools drive it) to 1e-6.

Three drives from a seeded Generator: noisy poses at the truth's time stamps; time
stamps that need association (jittered, dropped and extra stamps, the estimate
longer); a heading drift that bends the whole path. evo is a test-only dependency
(GPL): the package never imports it.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from drive_testlib import add_noise, make_drive, yaw_drift

from stereoloc_gym.cli import main
from stereoloc_gym.evaluation.evaluate import evaluate_trajectories
from stereoloc_gym.evaluation.trajectory_io import read_kitti, write_kitti, write_tum

pytest.importorskip("evo", reason="evo is in the test extra: pip install -e .[test]")
from evo.core import metrics, sync  # noqa: E402
from evo.tools import file_interface  # noqa: E402

TOL = 1e-6
STATS = ("mean", "rmse", "median", "max", "std")
MAX_DT = 0.01


def _case(name: str, tmp_path):
    """``(gt_path, est_path)`` TUM files of one synthetic drive."""
    rng = np.random.default_rng({"noisy": 1, "async": 2, "yaw_drift": 3}[name])
    n = 300
    t = 100.0 + 0.1 * np.arange(n)
    gt = make_drive(rng, n)
    if name == "noisy":
        t_gt, P_gt, t_est, P_est = t, gt, t, add_noise(rng, gt, 0.3, 0.01)
    elif name == "async":
        keep = np.sort(rng.choice(n, size=int(0.8 * n), replace=False))
        t_gt, P_gt = t[keep] + rng.uniform(-0.004, 0.004, len(keep)), gt[keep]
        extra = rng.choice(n - 1, size=40, replace=False)  # stamps 50 ms from any truth
        t_est = np.concatenate([t, t[extra] + 0.05])
        P_est = np.concatenate([add_noise(rng, gt, 0.2, 0.01), gt[extra]])
        order = np.argsort(t_est)
        t_est, P_est = t_est[order], P_est[order]
    else:
        t_gt, P_gt, t_est = t, gt, t
        P_est = add_noise(rng, yaw_drift(gt, 0.002), 0.05, 0.002)
    g = write_tum(tmp_path / f"{name}.gt.tum", t_gt, P_gt)
    e = write_tum(tmp_path / f"{name}.est.tum", t_est, P_est)
    return g, e


def _evo(ref, est, metric) -> dict[str, float]:
    metric.process_data((ref, est))
    return {s: float(metric.get_statistic(getattr(metrics.StatisticsType, s))) for s in STATS}


def _evo_all(ref, est, rpe_delta=1, rpe_unit=metrics.Unit.frames) -> dict[str, float]:
    """Our ``to_dict`` keys -> evo's numbers, for APE and RPE."""
    PR = metrics.PoseRelation
    out: dict[str, float] = {}
    for key, rel, unit in (("translation", PR.translation_part, "m"),
                           ("rotation", PR.rotation_angle_deg, "deg")):  # fmt: skip
        ape = _evo(ref, est, metrics.APE(rel))
        rpe = _evo(ref, est, metrics.RPE(rel, delta=rpe_delta, delta_unit=rpe_unit))
        out.update({f"ape_{key}_{s}_{unit}": v for s, v in ape.items()})
        out.update({f"rpe_{key}_{s}_{unit}": v for s, v in rpe.items()})
    return out


def _evo_tum(gt, est):
    ref = file_interface.read_tum_trajectory_file(str(gt))
    e = file_interface.read_tum_trajectory_file(str(est))
    return sync.associate_trajectories(ref, e, max_diff=MAX_DT)


def _assert_agree(ours: dict, theirs: dict) -> None:
    assert theirs, "nothing compared"
    for k, v in theirs.items():
        assert ours[k] == pytest.approx(v, abs=TOL), k


@pytest.mark.parametrize("name", ["noisy", "async", "yaw_drift"])
def test_cli_json_and_library_agree_with_evo(name, tmp_path, capsys):
    gt, est = _case(name, tmp_path)
    ref, e = _evo_tum(gt, est)
    theirs = _evo_all(ref, e)
    ours = evaluate_trajectories(gt, est, max_dt_s=MAX_DT).to_dict()
    assert ours["matched_poses"] == ref.num_poses
    _assert_agree(ours, theirs)
    assert main(["eval", "--gt", str(gt), "--est", str(est), "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    _assert_agree(cli, theirs)
    assert cli["alignment"] == "none" and cli["format"] == "tum"
    if name == "async":  # the association really dropped and skipped stamps
        assert cli["gt_poses"] == 240 and cli["est_poses"] == 340
        assert 200 < cli["matched_poses"] <= 240


@pytest.mark.parametrize("delta_m", [5.0, 12.5])
def test_rpe_by_path_length_agrees_with_evo(delta_m, tmp_path):
    gt, est = _case("yaw_drift", tmp_path)
    ref, e = _evo_tum(gt, est)
    theirs = _evo_all(ref, e, rpe_delta=delta_m, rpe_unit=metrics.Unit.meters)
    ours = evaluate_trajectories(gt, est, rpe_delta=delta_m, rpe_unit="m").to_dict()
    m = metrics.RPE(metrics.PoseRelation.translation_part, delta=delta_m,
                    delta_unit=metrics.Unit.meters)  # fmt: skip
    m.process_data((ref, e))
    assert ours["rpe_pairs"] == len(m.error) > 10
    _assert_agree(ours, theirs)


@pytest.mark.parametrize("align", ["se3", "sim3"])
def test_alignment_agrees_with_evo(align, tmp_path):
    gt, est = _case("yaw_drift", tmp_path)
    ref, e = _evo_tum(gt, est)
    e = copy.deepcopy(e)
    _, _, scale = e.align(ref, correct_scale=align == "sim3")
    theirs = _evo_all(ref, e)
    ev = evaluate_trajectories(gt, est, align=align)
    _assert_agree(ev.to_dict(), theirs)
    assert ev.to_dict()["alignment_scale"] == pytest.approx(scale, abs=1e-9)
    # the drift bends the path: aligning lowers the absolute error
    assert ev.ape_translation.rmse < evaluate_trajectories(gt, est).ape_translation.rmse


def test_kitti_files_agree_with_evo(tmp_path, capsys):
    rng = np.random.default_rng(4)
    true = make_drive(rng, 250)
    est = add_noise(rng, yaw_drift(true, 0.001), 0.1, 0.005)
    g = write_kitti(tmp_path / "gt.kitti.txt", true)
    e = write_kitti(tmp_path / "est.kitti.txt", est)
    ref_k = file_interface.read_kitti_poses_file(str(g))
    est_k = file_interface.read_kitti_poses_file(str(e))
    np.testing.assert_allclose(np.array(ref_k.poses_se3), read_kitti(g), atol=1e-12)
    theirs = _evo_all(ref_k, est_k)
    assert main(["eval", "--gt", str(g), "--est", str(e), "--format", "kitti", "--json"]) == 0
    cli = json.loads(capsys.readouterr().out)
    _assert_agree(cli, theirs)
    assert cli["matched_poses"] == 250
