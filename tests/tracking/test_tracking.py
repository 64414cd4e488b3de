"""The tracking loop: Kalman bootstrap, the bootstrap/track/reinit protocol, frame tasks,
and tracked episodes with real rendering and real SGBM."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from stereoloc_gym.config.loading import load_scenario
from stereoloc_gym.config.schema import ScenarioError, TrackerConfig
from stereoloc_gym.core.geometry import perturb, relative_delta, xyzrpy_to_matrix
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.optimizers import make_optimizer
from stereoloc_gym.sensing.sensors import outage_mask
from stereoloc_gym.tracking.kalman import PoseKalman
from stereoloc_gym.tracking.policy import BootstrapError, BootstrapPolicy
from stereoloc_gym.tracking.task import (
    constant_velocity_prediction,
    make_frame_task,
    offset_task,
    search_limits,
)
from stereoloc_gym.tracking.tracker import Tracker

BUILTINS = ["pso", "mpml", "spsl", "pf", "apf", "ga", "sa"]
#: GNSS lost after bootstrap (frame 5 on at 10 Hz) for the rest of a short episode.
GNSS_OFF_AFTER_BOOTSTRAP = {"outages": {"intervals_s": [[0.5, 100.0]]}}


def test_tracker_section_of_the_scenario_schema():
    assert load_scenario("urban_grid").tracker == TrackerConfig()
    assert load_scenario("urban_grid", tracker__budget=50).tracker.budget == 50
    scn = load_scenario("urban_grid", tracker={"optimizer": "pf", "bootstrap_frames": 3})
    assert scn.tracker.optimizer == "pf" and scn.tracker.bootstrap_frames == 3
    with pytest.raises(ScenarioError, match="tracker.params"):
        load_scenario("urban_grid", tracker__params={"inertia": 0.2})
    with pytest.raises(ScenarioError, match="tracker.budget"):
        load_scenario("urban_grid", tracker__budget=2.5)


# --------------------------------------------------------------------------- Kalman


def _straight_run(seed: int, n: int = 100, dt: float = 0.1, sigma: float = 0.5):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    truth = np.stack([10.0 * t, 2.0 + 0.5 * t, np.full(n, 1.7)], axis=1)
    yaw = math.atan2(0.5, 10.0)
    meas = truth + sigma * rng.standard_normal((n, 3))
    yaw_meas = yaw + math.radians(1.0) * rng.standard_normal(n)
    return truth, yaw, meas, yaw_meas


def _filter(meas, yaw_meas, sigma=0.5, dt=0.1, odometry=None):
    kf = PoseKalman(dt)
    out = []
    for k in range(len(meas)):
        if k == 0:
            kf.reset(meas[0], yaw_meas[0], sigma)
        else:
            kf.predict()
            kf.update_gnss(meas[k], yaw_meas[k], sigma)
            if odometry is not None:
                kf.update_odometry(*odometry)
        out.append(kf.state)
    return np.array(out)


def test_kalman_stabilises_noisy_gnss_and_is_deterministic():
    truth, yaw, meas, yaw_meas = _straight_run(0)
    x = _filter(meas, yaw_meas)
    raw = np.linalg.norm(meas - truth, axis=1)[20:].mean()
    filt = np.linalg.norm(x[:, :3] - truth, axis=1)[20:].mean()
    assert filt < 0.6 * raw, (filt, raw)
    assert np.allclose(x[-1, 4:6], [10.0, 0.5], atol=0.5)  # velocity learnt
    assert abs(x[-1, 3] - yaw) < math.radians(0.5)
    speed = math.hypot(10.0, 0.5)
    xo = _filter(meas, yaw_meas, odometry=(speed, 0.0))
    assert np.linalg.norm(xo[:, :3] - truth, axis=1)[20:].mean() <= filt
    assert np.allclose(xo[5, 4:6], [10.0, 0.5], atol=0.2)  # odometry: right velocity early
    assert np.array_equal(x, _filter(meas, yaw_meas))  # bit for bit


def test_kalman_yaw_wraps_across_pi():
    kf = PoseKalman(0.1)
    kf.reset([0.0, 0.0, 0.0], math.radians(179.0), 0.5)
    for _ in range(20):
        kf.predict()
        kf.update_gnss([0.0, 0.0, 0.0], math.radians(-179.0), 0.5)
    yaw = kf.state[3]
    assert -math.pi <= yaw < math.pi
    assert abs(math.remainder(yaw - math.radians(-179.0), 2 * math.pi)) < math.radians(0.5)
    with pytest.raises(RuntimeError, match="reset"):
        PoseKalman(0.1).predict()


# --------------------------------------------------------------------------- policy


def _modes(valid, b=5, reinit=True):
    pol = BootstrapPolicy(b, reinit)
    ds = [pol.decide(k, v) for k, v in enumerate(valid)]
    return [d.mode for d in ds], [k for k, d in enumerate(ds) if d.initialize]


def test_policy_missing_gps_pattern():
    valid = ([True] * 5 + [False] * 5) * 4
    modes, init = _modes(valid)
    expect = (["bootstrap"] * 5 + ["track"] * 5) + (["reinit"] * 5 + ["track"] * 5) * 3
    assert modes == expect and init == [5, 15, 25, 35]


def test_policy_tracks_while_gnss_stays_and_handles_short_runs():
    modes, init = _modes([True] * 12)  # GNSS all along: bootstrap once, then track
    assert modes == ["bootstrap"] * 5 + ["track"] * 7 and init == [5]
    modes, init = _modes([True] * 7 + [False] * 2 + [True] * 2 + [False] + [True] * 3)
    # the reinit run at 9-10 is cut short by the outage at 11: initialised at 11 anyway
    assert modes[9:11] == ["reinit"] * 2 and init == [5, 11]
    assert modes[12:] == ["reinit"] * 3
    modes, init = _modes([True] * 5 + [False] + [True] * 4, reinit=False)
    assert modes == ["bootstrap"] * 5 + ["track"] * 5 and init == [5]
    with pytest.raises(BootstrapError, match="frame 0.*GNSS"):
        _modes([False, True])
    with pytest.raises(ValueError):
        BootstrapPolicy(0)


# --------------------------------------------------------------------------- tasks


class _FakeProblem:
    """Just what make_frame_task reads: a prior, a budget and a pose cost."""

    def __init__(self, target):
        from stereoloc_gym.localization.problem import Prior

        self.prior = Prior(
            frame=7, t_s=0.7, dt_s=0.1, previous_estimates=np.zeros((0, 4, 4)),
            gnss_valid=False, gnss_world_T_vehicle=np.eye(4), gnss_sigma_m=0.0,
            speed_mps=10.0, yaw_rate_rps=0.1,
        )  # fmt: skip
        self.max_evaluations = 40
        self.target = target

    def cost(self, T):
        return np.linalg.norm(T[:, :3, 3] - self.target[:3, 3], axis=1)


def test_frame_task_geometry():
    cfg = TrackerConfig(prediction="constant_velocity")
    lim = search_limits(cfg, 0.1)
    assert np.allclose(lim, [2.0, 0.6, 0.6, *np.radians([1.0, 1.0, 3.0])])
    T0 = xyzrpy_to_matrix([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    T1 = perturb(T0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.02])
    pred = constant_velocity_prediction(np.array([T0, T1]))
    assert np.allclose(relative_delta(T1, pred), [1.0, 0.0, 0.0, 0.0, 0.0, 0.02], atol=1e-12)
    prob = _FakeProblem(pred)
    opt = make_optimizer("spsl", np.random.default_rng(0))  # box_scale 2
    task = make_frame_task(prob, opt, cfg, np.array([T0, T1]), box_factor=0.5)
    assert np.allclose(task.high, lim) and np.allclose(task.low, -lim)
    assert np.allclose(task.anchors["previous"], 0.0)
    assert np.allclose(task.anchors["predicted"], [1.0, 0, 0, 0, 0, 0.02], atol=1e-12)
    assert task.budget == 40 and task.frame == 7 and not task.reinitialized
    assert np.allclose(task.motion[[0, 5]], [1.0 * math.cos(0.005), 0.01])
    X = np.array([[0.3, -0.1, 0.05, 0.001, -0.002, 0.01]])
    assert np.allclose(task.to_pose(X)[0], perturb(T1, X[0]))
    assert np.allclose(task.from_pose(task.to_pose(X)), X)
    assert task.cost(task.anchors["predicted"][None])[0] == pytest.approx(0.0, abs=1e-9)
    far = make_frame_task(prob, opt, cfg, np.array([T0, perturb(T0, [9.0, 0, 0, 0, 0, 0])]))
    assert far.anchors["predicted"][0] == pytest.approx(far.high[0])  # clipped into the box
    # the default anchor: the previous estimate moved by this frame's odometry
    odo = make_frame_task(prob, opt, TrackerConfig(), np.array([T0, T1]), box_factor=0.5)
    assert np.allclose(odo.anchors["predicted"], odo.motion)
    # an optimizer that names its anchor gets it, whatever tracker.prediction says
    paper = make_optimizer("mpml_paper", np.random.default_rng(0))
    cv = make_frame_task(prob, paper, TrackerConfig(), np.array([T0, T1]))
    assert np.allclose(cv.anchors["predicted"], [1.0, 0, 0, 0, 0, 0.02], atol=1e-12)
    paper_odo = make_optimizer("mpml_paper", np.random.default_rng(0), prediction="odometry")
    both = make_frame_task(prob, paper_odo, cfg, np.array([T0, T1]))
    assert np.allclose(both.anchors["predicted"], both.motion)


def test_offset_task_is_the_box_and_anchors_of_both_tasks():
    """The builder shared by the tracking and the calibration tasks."""
    half = np.array([2.0, 0.6, 0.6, 0.01, 0.01, 0.05])
    t = offset_task(lambda X: np.zeros(len(X)), half, 25, predicted=[9.0, 0, 0, 0, 0, -1.0],
                    frame=3, reinitialized=False)  # fmt: skip
    assert np.array_equal(t.low, -half) and np.array_equal(t.high, half)
    assert not np.shares_memory(t.high, half) and not np.shares_memory(t.low, t.high)
    assert np.array_equal(t.anchors["previous"], np.zeros(6))
    assert np.array_equal(t.anchors["predicted"], [2.0, 0, 0, 0, 0, -0.05])  # clipped
    assert t.budget == 25 and t.frame == 3 and not t.reinitialized and t.motion is None
    guess = offset_task(lambda X: np.zeros(len(X)), half, 5)  # the calibration's shape
    assert np.array_equal(guess.anchors["predicted"], np.zeros(6)) and guess.reinitialized
    with pytest.raises(ValueError, match="half_width"):
        offset_task(lambda X: X, [1.0, -1.0], 5)
    with pytest.raises(ValueError, match="predicted has shape"):
        offset_task(lambda X: X, half, 5, predicted=np.zeros(3))
    with pytest.raises(ValueError, match="budget"):
        offset_task(lambda X: X, half, -1)


def test_frame_task_refuses_a_negative_box_scale_naming_the_optimizer():
    opt = make_optimizer("pso", np.random.default_rng(0))
    opt.box_scale = -1.0
    T = np.eye(4)
    with pytest.raises(ValueError, match="optimizer 'pso': box_scale"):
        make_frame_task(_FakeProblem(T), opt, TrackerConfig(), np.array([T, T]))


# --------------------------------------------------------------------------- episodes


def test_missing_gps_reinitialises_at_the_scripted_frames():
    """missing_gps (b = k = 5): tracking starts (from the Kalman state) at 5, 15, 25."""
    n = 26
    kw = dict(episode_frames=n, stereo__mode="noise_model", tracker__budget=5)
    res = run_episode(scenario="missing_gps", optimizer="mpml", seed=2, **kw)
    scn = load_scenario("missing_gps", **kw)
    t = np.arange(n) / scn.rate_hz
    out = outage_mask(t, np.zeros((n, 2)), scn.outages, {})
    valid = np.array([r.gnss_valid for r in res.records])
    assert np.array_equal(valid, ~out)
    modes = [r.mode for r in res.records]
    returns = [k for k in range(1, n) if valid[k] and not valid[k - 1]]
    starts = [k for k in range(1, n) if not valid[k] and valid[k - 1]]
    assert returns == [10, 20] and starts == [5, 15, 25]
    assert res.init_frames == starts
    assert [r.frame for r in res.records if r.reinitialized] == starts
    for k, m in enumerate(modes):
        expect = "track" if out[k] else ("bootstrap" if k < 5 else "reinit")
        assert m == expect, (k, m)
    assert all(r.evaluations == 5 for r in res.records if r.mode == "track")
    assert all(r.evaluations == 0 for r in res.records if r.mode != "track")
    d = res.to_json_dict()
    for key in ("mean_translation_m", "rmse_translation_m", "mean_rotation_deg",
                "ms_per_frame", "evaluations_per_frame", "diverged"):  # fmt: skip
        assert key in d
    assert d["evaluations_per_frame"] == 5.0 and d["init_frames"] == [5, 15, 25]


def test_no_gnss_at_start_is_an_error():
    tracker = Tracker("mpml", TrackerConfig(), np.random.default_rng(0))
    prob = _FakeProblem(np.eye(4))
    prob.prior = dataclasses.replace(prob.prior, frame=0)
    with pytest.raises(BootstrapError, match="frame 0: no valid GNSS"):
        tracker.step(prob)


#: a near-RTK GNSS-INS: the bootstrap then starts the tracker within a few centimetres.
RTK_GNSS = {"gnss": {"sigma_m": 0.02, "bias_sigma_m": 0.02, "vertical_sigma_m": 0.02,
                     "canyon_gain": 0.0, "heading_sigma_deg": 0.1,
                     "attitude_sigma_deg": 0.05}}  # fmt: skip


def _tracked_table(optimizer: str, seed: int = 0, **extra) -> dict:
    """urban_grid, real SGBM: bootstrap 5 frames, then 30 depth-only (GNSS out)."""
    t0 = time.perf_counter()
    res = run_episode(
        scenario="urban_grid", optimizer=optimizer, seed=seed, episode_frames=35,
        **GNSS_OFF_AFTER_BOOTSTRAP, **extra,
    )  # fmt: skip
    d = res.to_json_dict()
    d["wall_s"] = time.perf_counter() - t0
    d["records"] = res.records
    assert res.init_frames == [5]
    return d


def _row(name: str, d: dict) -> str:
    def f(v):
        return "   nan" if v is None else f"{v:6.2f}"

    return (
        f"{name:6s} {f(d['mean_translation_m_tracked'])} {f(d['rmse_translation_m_tracked'])} "
        f"{f(d['mean_rotation_deg_tracked'])} {d['ms_per_frame']:9.0f} "
        f"{d['evaluations_per_frame']:6.0f} {d['frames_tracked']:5d} {str(d['diverged']):>5s} "
        f"{d['wall_s']:6.0f}"
    )


HEADER = "opt    mean_m rmse_m rot_deg  ms/frame  evals track   div wall_s"


MPML_SEEDS = (0, 1, 2, 3)


@pytest.mark.slow  # several rendered SGBM episodes (100-140 s on 2 cores)
def test_mpml_tracks_urban_grid_with_sgbm():
    """The brief's target: mean tracked translation error < 0.5 m, nothing diverges.

    Four episodes (seeds 0-3) of urban_grid with real rendering and SGBM: 5 frames of
    Kalman bootstrap on the scenario's GNSS-INS (itself ~0.5 m off), then 30 frames
    on depth alone. The criterion is the mean over all 120 tracked frames; measured
    per seed: 0.42, 0.56, 0.22, 0.55 m (mean 0.44 m). The fast backend is used for
    speed; ``test_backends_score_a_drive_alike_and_both_track`` shows the reference scores alike.
    """
    rows = [_tracked_table("mpml", seed=s, cost={"backend": "fast"}) for s in MPML_SEEDS]
    print("\n" + HEADER)
    for s, d in zip(MPML_SEEDS, rows, strict=True):
        print(_row(f"mpml{s}", d))
    assert all(d["frames_tracked"] == 30 and not d["diverged"] for d in rows)
    assert np.mean([d["mean_translation_m_tracked"] for d in rows]) < 0.5


@pytest.mark.slow  # several rendered SGBM episodes (100-140 s on 2 cores)
def test_mpml_with_the_papers_constant_velocity_anchor_diverges():
    """Why the tracker's default prediction is odometry: with the seed paper's
    x(t-1) + (x(t-1) - x(t-2)) anchor MPML diverges on the same frames."""
    d = _tracked_table(
        "mpml", seed=0, cost={"backend": "fast"}, tracker={"prediction": "constant_velocity"}
    )
    print("\n" + HEADER + "\n" + _row("mpml-cv", d))
    assert d["diverged"]


@pytest.mark.slow  # several rendered SGBM episodes (100-140 s on 2 cores)
def test_pf_tracks_urban_grid_with_sgbm_from_an_accurate_bootstrap():
    """The loop holds 0.5 m once bootstrapped accurately (pf: 0.17 m measured, ~30 s)."""
    d = _tracked_table("pf", **RTK_GNSS)
    print("\n" + HEADER + "\n" + _row("pf", d))
    assert d["frames_tracked"] == 30 and not d["diverged"]
    assert d["mean_translation_m_tracked"] < 0.5


@pytest.mark.slow
@pytest.mark.parametrize("bootstrap", ["scenario_gnss", "rtk_gnss"])
def test_every_builtin_optimizer_tracks_urban_grid(bootstrap):
    extra = RTK_GNSS if bootstrap == "rtk_gnss" else {}
    # the fast backend scores like the reference (test_raycast.py, test_backends_score_...)
    rows = {name: _tracked_table(name, cost={"backend": "fast"}, **extra) for name in BUILTINS}
    print(f"\nbootstrap: {bootstrap}\n" + HEADER)
    for name, d in rows.items():
        print(_row(name, d))
    assert all(d["evaluations_per_frame"] <= 250 for d in rows.values())


@pytest.mark.slow
def test_backends_score_a_drive_alike_and_both_track():
    """The reference and the fast backend along a whole drive (urban_grid, real SGBM,
    35 frames): on the same candidate poses around the truth at every frame they pick
    the same best candidate and agree on every cost to a small fraction of its spread;
    and MPML tracks the 30 depth-only frames with either backend.

    The two backends' mean tracking errors are not compared: a tracker is chaotic, so
    last-bit differences in the costs move one seed's mean error by tens of centimetres
    (0.42 m with the reference, 0.34 m with the fast backend on seed 0, the same at the
    commit before the stage layout); only many seeds and a paired test compare them."""
    import gymnasium as gym

    kw = dict(scenario="urban_grid", episode_frames=35, **GNSS_OFF_AFTER_BOOTSTRAP)
    envs = {
        b: gym.make("stereoloc_gym:StereoLoc-v0", backend=b, **kw) for b in ("pyrender", "fast")
    }
    for e in envs.values():
        e.reset(seed=0)
    rng = np.random.default_rng(7)
    same_best, rel_err = [], []
    for k in range(34):
        truth = envs["pyrender"].unwrapped.source.true_trajectory()[k]
        d = np.concatenate([rng.normal(0, 0.4, (24, 3)), rng.normal(0, 0.01, (24, 3))], axis=1)
        cand = np.concatenate([truth[None], perturb(truth, d)])
        costs = {b: e.unwrapped.problem().cost(cand) for b, e in envs.items()}
        same_best.append(costs["pyrender"].argmin() == costs["fast"].argmin())
        rel_err.append(np.abs(costs["pyrender"] - costs["fast"]).max() / np.ptp(costs["pyrender"]))
        for e in envs.values():
            e.step(e.unwrapped.encode_pose(truth))
    for e in envs.values():
        e.close()
    print(
        f"\nsame best candidate at {np.mean(same_best):.0%} of frames; max |cost "
        f"difference| / cost spread: median {np.median(rel_err):.4f}, max {np.max(rel_err):.4f}"
    )
    assert np.mean(same_best) >= 0.9
    assert np.max(rel_err) < 0.05

    for backend in ("pyrender", "fast"):
        d = _tracked_table("mpml", seed=0, cost={"backend": backend})
        print(HEADER + "\n" + _row(backend[:6], d))
        assert not d["diverged"] and d["mean_translation_m_tracked"] < 0.75
