"""The episode runner scores every scheduled frame: a divergence does not end the
episode, a tracker that cannot go on leaves misses at the cap, baselines run alike."""

from __future__ import annotations

import numpy as np
import pytest

from stereoloc_gym.core.scoring import PRIMARY_METRIC
from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.optimizers import FrameResult, FrameTask, Optimizer, register
from stereoloc_gym.optimizers import registry as reg

FRAMES = 24
KW = dict(
    scenario="urban_grid",
    episode_frames=FRAMES,
    stereo__mode="noise_model",
    tracker__budget=10,
    tracker__bootstrap_frames=3,
    cost__backend="fast",
    outages={"intervals_s": [[0.25, 100.0]]},
)


class _Drifter(Optimizer):
    """Always answers the far corner of the box along x: 2+ m of error per frame."""

    name = "test_drifter"

    def solve(self, task: FrameTask) -> FrameResult:
        x = np.asarray(task.center, dtype=np.float64).copy()
        x[0] = task.high[0]
        return FrameResult(x, float(task.cost(x[None])[0]), 1)


class _Quitter(Optimizer):
    """Tracks with the prediction, then raises from frame 10 on."""

    name = "test_quitter"

    def solve(self, task: FrameTask) -> FrameResult:
        if task.frame >= 10:
            raise InvalidValueError(f"frame {task.frame}: cannot go on")
        x = np.asarray(task.anchors["predicted"], dtype=np.float64)
        return FrameResult(x, float(task.cost(x[None])[0]), 1)


@pytest.fixture
def registered():
    for cls in (_Drifter, _Quitter):
        register(cls.name)(cls)
    yield
    for cls in (_Drifter, _Quitter):
        reg.unregister(cls.name)


def test_a_diverging_tracker_is_scored_on_every_scheduled_frame(registered):
    res = run_episode(optimizer="test_drifter", seed=0, **KW)
    d = res.to_json_dict()
    assert len(res.records) == FRAMES  # played past the divergence (the env's terminated)
    assert res.terminated and d["terminated_at"] is not None
    assert d["frames_scheduled"] == FRAMES and d["frames_missed"] == 0
    assert d["frames_tracked"] == FRAMES - 3 and d["frames_bootstrap"] == 3
    trans = np.array([r.translation_m for r in res.records if r.mode == "track"])
    cap = d["divergence_m"]
    assert (trans > cap).any() and d["diverged"] and not d["success"]
    assert d["first_divergence_frame"] == res.records[3 + int(np.argmax(trans > cap))].frame
    # the capped error of every tracked frame is in the mean, uncapped errors are not
    assert d["capped_mean_translation_m"] == pytest.approx(np.minimum(trans, cap).mean())
    assert d["capped_mean_translation_m"] < trans.mean()
    assert d["frames_diverged"] == int((trans > cap).sum()) and d["divergences"] >= 1


def test_a_tracker_that_raises_leaves_misses_at_the_cap(registered):
    res = run_episode(optimizer="test_quitter", seed=0, **KW)
    d = res.to_json_dict()
    assert len(res.records) == 10 and d["frames_missed"] == FRAMES - 10
    assert d["stopped_at_frame"] == 10 and "cannot go on" in d["stop_reason"]
    played = np.array([r.translation_m for r in res.records if r.mode == "track"])
    cap = d["divergence_m"]
    want = (np.minimum(played, cap).sum() + cap * (FRAMES - 10)) / (FRAMES - 3)
    assert d["capped_mean_translation_m"] == pytest.approx(want)
    assert d["frames_tracked"] == FRAMES - 3 and not d["success"]
    assert d[PRIMARY_METRIC] <= len(played) / (FRAMES - 3)


@pytest.mark.slow  # six rendered episodes: about 20 s
@pytest.mark.parametrize("name", ["dead_reckoning", "gnss_kf", "random"])
def test_baselines_run_and_are_scored_alike(name):
    res = run_episode(optimizer=name, seed=1, **KW)
    d = res.to_json_dict()
    assert len(res.records) == FRAMES and d["frames_tracked"] == FRAMES - 3
    assert 0.0 <= d[PRIMARY_METRIC] <= 1.0
    if name == "random":
        assert d["evaluations_per_frame"] == 10
    else:  # they evaluate no cost: None, never 0
        assert d["evaluations_per_frame"] is None
        assert all(r.evaluations == 0 and r.cost is None for r in res.records)
    again = run_episode(optimizer=name, seed=1, **KW)
    assert np.array_equal(again.estimates, res.estimates)


@pytest.mark.slow  # two rendered episodes
def test_gnss_kf_uses_gnss_on_tracked_frames_and_dead_reckoning_does_not():
    kw = dict(KW, outages={"intervals_s": [[0.25, 1.2]]})  # GNSS back at frame 12
    gk = run_episode(optimizer="gnss_kf", seed=2, **kw)
    dr = run_episode(optimizer="dead_reckoning", seed=2, **kw)
    assert [r.mode for r in gk.records] == [r.mode for r in dr.records]  # same frames
    # before GNSS returns both dead-reckon from the same hand-over
    assert np.array_equal(gk.estimates[:12], dr.estimates[:12])
    last_g = np.array([r.translation_m for r in gk.records[-4:]])
    last_d = np.array([r.translation_m for r in dr.records[-4:]])
    assert last_g.mean() < 1.5 and last_g.mean() <= last_d.mean() + 1e-9
