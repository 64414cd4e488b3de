"""Tests of the particle filters (optimizers.particle): resampling, annealing, tracking."""

from __future__ import annotations

import numpy as np
import pytest
from opt_testlib import DIM, HIGH, LOW, make_task, sphere

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.optimizers import FrameTask, checked_solve, make_optimizer
from stereoloc_gym.optimizers.particle import (
    anneal_beta,
    ess_ratio,
    mad_temperature,
    systematic_resample,
)

MOTION = np.array([0.3, -0.2, 0.25, 0.05, -0.05, 0.1])
START = np.array([-2.0, 2.0, -2.0, 0.5, 0.5, -1.0])


def test_systematic_resample_counts() -> None:
    w = np.array([0.0, 0.5, 0.25, 0.125, 0.125])
    rng = np.random.default_rng(0)
    for _ in range(20):
        idx = systematic_resample(w, rng)
        counts = np.bincount(idx, minlength=len(w))
        assert counts[0] == 0 and counts.sum() == len(w)
        assert (np.abs(counts - len(w) * w / w.sum()) < 1).all()  # floor or ceil of N w
        assert (np.diff(idx) >= 0).all()
    assert len(systematic_resample(w, rng, n=13)) == 13
    a = systematic_resample(w, np.random.default_rng(3))
    b = systematic_resample(w, np.random.default_rng(3))
    assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("bad", [[], [0.0, 0.0], [1.0, -1.0], [np.nan, 1.0]])
def test_systematic_resample_refuses_bad_weights(bad: list[float]) -> None:
    with pytest.raises(ValueError):
        systematic_resample(np.array(bad), np.random.default_rng(0))


@pytest.mark.parametrize("alpha", [0.2, 0.5, 0.8])
def test_anneal_beta_hits_the_survival_rate(alpha: float) -> None:
    costs = np.random.default_rng(1).gamma(2.0, 3.0, size=125)
    beta = anneal_beta(costs, alpha)
    assert beta > 0
    assert ess_ratio(np.exp(-beta * (costs - costs.min()))) == pytest.approx(alpha, abs=1e-6)
    assert anneal_beta(np.ones(10), 0.5) == 0.0
    assert anneal_beta(costs, 1.0) == 0.0


def test_mad_temperature() -> None:
    assert mad_temperature(np.array([0.0, 1.0, 2.0, 3.0, 10.0])) == 1.0
    assert mad_temperature(np.ones(5)) == 1.0


@pytest.mark.parametrize("name", ["pf", "apf"])
def test_mean_estimate_reserves_one_evaluation(name: str) -> None:
    opt = make_optimizer(name, np.random.default_rng(0), estimate="mean")
    res = checked_solve(opt, make_task(sphere, 250))
    assert res.evaluations == (250 if name == "pf" else 2 * 124 + 1)
    assert res.cost == float(sphere(res.x[None, :])[0])
    with pytest.raises(ValueError, match="estimate"):
        make_optimizer(name, np.random.default_rng(0), estimate="median")


def test_default_particle_counts() -> None:
    rng = np.random.default_rng(0)
    pf = checked_solve(make_optimizer("pf", rng), make_task(sphere, 250))
    assert pf.evaluations == 250 and pf.extra["particles"] == 250
    apf = checked_solve(make_optimizer("apf", rng), make_task(sphere, 250))
    assert apf.evaluations == 250 and (apf.extra["particles"], apf.extra["layers"]) == (125, 2)
    assert apf.extra["betas"][1] > apf.extra["betas"][0] > 0  # costs concentrate


def _track(name: str, frames: int, seed: int, stateful: bool = True) -> float:
    """Follow a sphere whose minimiser moves by MOTION each frame (fixed box).

    Returns the final estimate's distance to the minimiser.
    """
    opt = make_optimizer(name, np.random.default_rng(seed))
    est = START + 0.5
    for k in range(frames):
        c = START + k * MOTION
        task = make_task(
            lambda x, c=c: np.sum((x - c) ** 2, axis=1),
            250,
            anchors={"previous": est if stateful else (LOW + HIGH) / 2},
            motion=MOTION,
            motion_sigma=np.full(DIM, 0.1),
            frame=k,
            reinitialized=(k == 0) or not stateful,
        )
        est = checked_solve(opt, task).x
    return float(np.linalg.norm(est - c))


@pytest.mark.parametrize("name", ["pf", "apf"])
def test_filters_track_a_moving_optimum(name: str) -> None:
    """After 12 frames the state-carrying filter is within 0.2 (median of 5 seeds) of
    the moving minimiser, far closer than the same filter restarted every frame."""
    tracked = np.median([_track(name, 12, s) for s in range(5)])
    restarted = np.median([_track(name, 12, s, stateful=False) for s in range(5)])
    assert tracked < 0.2
    assert tracked < 0.3 * restarted


def _pose_codec(centre: np.ndarray):
    """Frame-relative d-vectors <-> fake (N, 4, 4) 'poses' holding world coordinates."""

    def to_pose(x: np.ndarray) -> np.ndarray:
        w = centre + np.asarray(x)
        p = np.zeros((len(w), 4, 4))
        p[:, 0, :4], p[:, 1, :2] = w[:, :4], w[:, 4:]
        return p

    def from_pose(p: np.ndarray) -> np.ndarray:
        w = np.concatenate([p[:, 0, :4], p[:, 1, :2]], axis=1)
        return w - centre

    return to_pose, from_pose


@pytest.mark.parametrize("name", ["pf", "apf"])
def test_filters_carry_poses_between_re_centred_boxes(name: str) -> None:
    """Like a tracker: each frame's box is +-1.5 around the prediction (previous
    estimate + motion) and the filter keeps its particles as poses."""
    errors = []
    for seed in range(5):
        opt = make_optimizer(name, np.random.default_rng(seed))
        est_world = START + 0.3
        for k in range(12):
            truth = START + k * MOTION
            centre = est_world + (MOTION if k else 0.0)
            to_pose, from_pose = _pose_codec(centre)
            task = FrameTask(
                cost=lambda x, c=centre, t=truth: np.sum((c + x - t) ** 2, axis=1),
                low=np.full(DIM, -1.5),
                high=np.full(DIM, 1.5),
                budget=250,
                anchors={"previous": est_world - centre, "predicted": np.zeros(DIM)},
                motion=MOTION if k else np.zeros(DIM),
                motion_sigma=np.full(DIM, 0.1),
                frame=k,
                reinitialized=k == 0,
                to_pose=to_pose,
                from_pose=from_pose,
            )
            est_world = centre + checked_solve(opt, task).x
        errors.append(np.linalg.norm(est_world - truth))
    assert np.median(errors) < 0.2


@pytest.mark.parametrize("name", ["pf", "apf"])
def test_reinitialized_drops_the_state(name: str) -> None:
    """A re-initialised frame ignores the carried particles: same result as a fresh filter."""
    a = make_optimizer(name, np.random.default_rng(0))
    checked_solve(a, make_task(sphere, 250, motion=MOTION))
    b = make_optimizer(name, np.random.default_rng(0))
    checked_solve(b, make_task(lambda x: np.sum((x + 3.0) ** 2, axis=1), 250))
    ra = checked_solve(a, make_task(sphere, 250, frame=1, reinitialized=True))
    rb = checked_solve(b, make_task(sphere, 250, frame=1, reinitialized=True))
    assert ra.x.tobytes() == rb.x.tobytes()


@pytest.mark.parametrize("name", ["pf", "apf"])
def test_random_walk_ablation_ignores_the_odometry(name: str) -> None:
    """motion_model="random_walk": the second frame's particles are the first frame's
    posterior plus noise, not moved by the task's motion; "odometry" moves them."""
    low, high = np.full(DIM, -10.0), np.full(DIM, 10.0)  # few particles reach the box
    shift = np.zeros(DIM)
    shift[0] = 1.0
    means = {}
    for model in ("odometry", "random_walk"):
        opt = make_optimizer(name, np.random.default_rng(0), motion_model=model)
        first = FrameTask(cost=sphere, low=low, high=high, budget=250, reinitialized=True,
                          anchors={"previous": np.zeros(DIM)})  # fmt: skip
        checked_solve(opt, first)
        seen: list[np.ndarray] = []

        def cost(x: np.ndarray, seen=seen) -> np.ndarray:
            seen.append(np.array(x))
            return sphere(x)

        second = FrameTask(cost=cost, low=low, high=high, budget=250, reinitialized=False,
                           anchors={"previous": np.zeros(DIM)}, motion=shift,
                           motion_sigma=np.full(DIM, 0.01))  # fmt: skip
        checked_solve(opt, second)
        means[model] = seen[0].mean(axis=0)  # the propagated prior, before any reweighting
    assert means["odometry"][0] - means["random_walk"][0] == pytest.approx(1.0, abs=0.02)
    with pytest.raises(InvalidValueError, match="motion_model"):
        make_optimizer(name, np.random.default_rng(0), motion_model="teleport")
