"""The off-line calibration of ``vehicle_T_camera`` on real rendered training frames.

The training frames are rendered with pyrender (EGL/Mesa), their depth comes from the
noise model (rendered depth + disparity-domain noise and dropout: the SGBM path is
exercised by the bench test and ``stereoloc calibrate``), pruned with v-disparity; the
cost's virtual depth is ray cast (the ``fast`` backend, tested equal to the pyrender
reference in ``tests/fast/test_raycast.py``). The GNSS-INS is survey grade (5 mm,
0.01 deg) so that the poses of the training set do not dominate the error.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.calibration.offline import (
    CalibrationError,
    aligned_to_camera,
    calibrate,
    camera_to_aligned,
    make_calibration_task,
    select_training_frames,
    write_calibration_file,
)
from stereoloc_gym.core.rig import read_calibration_file
from stereoloc_gym.optimizers import FrameResult, FrameTask, Optimizer, OptimizerError

SURVEY_GNSS = {
    "gnss__sigma_m": 0.005,
    "gnss__vertical_sigma_m": 0.005,
    "gnss__bias_sigma_m": 0.005,
    "gnss__attitude_sigma_deg": 0.01,
    "gnss__heading_sigma_deg": 0.01,
}
SMALL = {
    "stereo__mode": "noise_model",
    "outages__intervals_s": [],
    "episode_frames": 300,
    **SURVEY_GNSS,
}
LIMITS = (0.25, 0.25, 0.25, 2.5, 2.5, 2.5)
GUESS_ERROR = (0.15, 0.15, 0.15, 1.5, 1.5, 1.5)


@pytest.fixture(scope="module")
def task():
    t = make_calibration_task(
        "urban_grid", 1, frames=6, limits=LIMITS, guess_error=GUESS_ERROR, **SMALL
    )
    yield t
    t.close()


def test_aligned_camera_round_trip():
    x = np.array([1.0, -0.2, 0.1, 0.01, -0.02, 0.03])
    T = aligned_to_camera(x)
    assert np.allclose(camera_to_aligned(T), x, atol=1e-12)
    # the optical frame looks along the vehicle's x axis
    assert np.allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=0.05)


def test_training_frames_are_open_sky_gnss_and_spread(task):
    frames = [f.frame for f in task.frames]
    assert len(frames) == 6 and frames == sorted(frames)
    assert min(np.diff(frames)) >= 5
    assert all(f.sky_openness >= 0.6 for f in task.frames)
    for f in task.frames:  # the objective's poses are the GNSS-INS readings, not the truth
        assert not np.array_equal(f.world_T_vehicle, f.world_T_vehicle_true)
        assert np.linalg.norm(f.world_T_vehicle[:3, 3] - f.world_T_vehicle_true[:3, 3]) < 0.1


def test_select_training_frames_rules():
    valid = np.ones(60, bool)
    valid[10:20] = False
    sky = np.full(60, 0.9)
    sky[40:] = 0.3
    rng = np.random.default_rng(0)
    idx = select_training_frames(valid, sky, 4, rng, min_sky_openness=0.6, min_spacing_frames=5)
    assert len(idx) == 4 and (np.diff(idx) >= 5).all()
    assert valid[idx].all() and (sky[idx] >= 0.6).all()
    with pytest.raises(CalibrationError, match="only .* training frames qualify"):
        select_training_frames(valid, sky, 10, rng, min_sky_openness=0.6, min_spacing_frames=5)


@pytest.mark.parametrize(
    ("axis", "step"),
    [(0, 0.1), (1, 0.1), (2, 0.1), (0, -0.1), (1, -0.1), (2, -0.1),
     (3, 1.0), (4, 1.0), (5, 1.0), (3, -1.0), (4, -1.0), (5, -1.0)],
)  # fmt: skip
def test_wrong_transform_costs_more_than_the_true_one(task, axis, step):
    """10 cm along x, y, z or 1 deg about each axis: a higher summed cost."""
    x = task.true_xyzrpy
    x[axis] += step if axis < 3 else np.radians(step)
    true_cost = task.total_cost(task.rig.vehicle_T_camera)[0]
    wrong_cost = task.total_cost(aligned_to_camera(x))[0]
    assert wrong_cost > true_cost


def test_calibration_recovers_the_true_transform(task):
    """Bound (measured on 3 training sets x 2 trials of this setting, 6 frames, 1000
    evaluations: at most 98 mm / 0.24 deg overall, 23 mm in height, 0.06 deg in roll
    and pitch, from guesses 160 mm / 0.9 deg off): within 120 mm and 0.35 deg, height
    within 40 mm, roll and pitch within 0.1 deg. Forward, lateral and yaw are the
    weakly observed axes (facades along the street)."""
    res = calibrate(task, "pso", budget=1000, seed=1)
    assert res.evaluations == 1000
    assert res.guess_translation_mm > 120.0 and res.guess_rotation_deg > 0.5  # a real search
    assert res.translation_mm < 120.0
    assert res.rotation_deg < 0.35
    err = res.estimate_xyzrpy - np.concatenate(
        [task.true_xyzrpy[:3], np.degrees(task.true_xyzrpy[3:])]
    )
    assert abs(err[2]) < 0.04
    assert abs(err[3]) < 0.1 and abs(err[4]) < 0.1
    # the search found a lower summed cost than the guess had
    assert res.cost < task.objective(np.zeros((1, 6)))[0]
    assert np.isclose(res.cost, task.total_cost(res.vehicle_T_camera)[0])


def test_same_seed_same_result_bit_for_bit(task):
    a = calibrate(task, "ga", budget=60, seed=3)
    b = calibrate(task, "ga", budget=60, seed=3)
    c = calibrate(task, "ga", budget=60, seed=4)
    assert np.array_equal(a.vehicle_T_camera, b.vehicle_T_camera) and a.cost == b.cost
    assert not np.array_equal(a.vehicle_T_camera, c.vehicle_T_camera)
    t1 = make_calibration_task("urban_grid", 5, frames=2, **SMALL)
    t2 = make_calibration_task("urban_grid", 5, frames=2, **SMALL)
    try:
        assert [f.frame for f in t1.frames] == [f.frame for f in t2.frames]
        assert np.array_equal(t1.guess, t2.guess)
        for f1, f2 in zip(t1.frames, t2.frames, strict=True):
            assert np.array_equal(f1.world_T_vehicle, f2.world_T_vehicle)
            assert np.array_equal(f1.problem.depth_m, f2.problem.depth_m)
        X = np.random.default_rng(0).uniform(t1.low, t1.high, (4, 6))
        assert np.array_equal(t1.objective(X), t2.objective(X))
    finally:
        t1.close()
        t2.close()


class _Greedy(Optimizer):
    """Asks for one candidate more than the budget."""

    name = "greedy"

    def solve(self, task: FrameTask) -> FrameResult:
        x = np.zeros((task.budget + 1, task.dim))
        f = task.cost(x)
        return FrameResult(x=x[0], cost=float(f[0]), evaluations=len(x))


def test_budget_is_enforced_and_counted(task):
    before = [f.problem.evaluations for f in task.frames]
    res = calibrate(task, "sa", budget=40, seed=0)
    assert res.evaluations == 40
    # every candidate is scored on every frame once (+1: the cost of the true transform)
    after = [f.problem.evaluations for f in task.frames]
    assert [a - b for a, b in zip(after, before, strict=True)] == [41] * len(task.frames)
    with pytest.raises(OptimizerError, match="optimizer 'greedy'.*exceed the budget of 7"):
        calibrate(task, _Greedy(np.random.default_rng(0)), budget=7)


def test_result_file_round_trip(task, tmp_path):
    res = calibrate(task, "pso", budget=25, seed=0)
    path = write_calibration_file(tmp_path / "calib.json", res, task)
    assert read_calibration_file(path) == tuple(float(v) for v in res.estimate_xyzrpy)


def test_bad_arguments_are_named():
    with pytest.raises(CalibrationError, match="limits must be 6 finite numbers"):
        make_calibration_task("urban_grid", 0, limits=(0.1, 0.1), **SMALL)
    with pytest.raises(CalibrationError, match="limits must be > 0"):
        make_calibration_task("urban_grid", 0, limits=(0.1, 0.1, 0, 1, 1, 1), **SMALL)
    with pytest.raises(CalibrationError, match="only 0 training frames qualify"):
        make_calibration_task("urban_grid", 0, frames=3, min_sky_openness=1.01, **SMALL)
    with pytest.raises(CalibrationError, match="unknown backend 'gl'"):
        make_calibration_task("urban_grid", 0, backend="gl", **SMALL)
