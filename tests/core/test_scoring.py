"""The benchmark score of an episode: every scheduled frame, capped errors, recall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stereoloc_gym.core.scoring import (
    PRIMARY_METRIC,
    path_length_m,
    recall_key,
    score_episode,
)
from stereoloc_gym.errors import InvalidValueError


def _modes(boot: int, track: int) -> list[str]:
    return ["bootstrap"] * boot + ["track"] * track


def test_capped_mean_recall_and_divergence_onsets_by_hand():
    # 2 bootstrap frames, 6 tracked: errors 0.1, 0.4, 12 (diverged), 30, 0.2 (recovered), 15
    t = [5.0, 5.0, 0.1, 0.4, 12.0, 30.0, 0.2, 15.0]
    r = [0.0, 0.0, 1.0, 4.0, 1.0, 1.0, 6.0, 1.0]
    s = score_episode(t, r, _modes(2, 6), 8, 10.0, 1000.0)
    assert s.frames_tracked == 6 and s.frames_bootstrap == 2 and s.frames_missed == 0
    assert s.capped_mean_translation_m == pytest.approx((0.1 + 0.4 + 10 + 10 + 0.2 + 10) / 6)
    assert s.capped_median_translation_m == pytest.approx((0.4 + 10) / 2)
    # recall 0.5 m / 5 deg: frames 0.1/1 and 0.4/4 (0.2 m has 6 deg)
    assert s.recall[PRIMARY_METRIC] == pytest.approx(2 / 6)
    assert s.recall[recall_key(0.25, 2.0)] == pytest.approx(1 / 6)
    assert s.recall[recall_key(2.0, 10.0)] == pytest.approx(3 / 6)
    assert not s.success and s.first_divergence_frame == 4
    assert s.frames_diverged == 3 and s.divergences == 2  # two onsets: frames 4 and 7
    assert s.divergences_per_km == pytest.approx(2.0)
    assert s.mean_translation_m_bootstrap == pytest.approx(5.0)  # reported apart


def test_unplayed_frames_are_misses_at_the_cap():
    s = score_episode([1.0, 0.1, 0.2], [0.1, 0.1, 0.1], _modes(1, 2), 10, 10.0, 100.0,
                      stop_reason="frame 3: the tracker raised")  # fmt: skip
    assert s.frames_tracked == 9 and s.frames_missed == 7 and s.frames_played == 3
    assert s.capped_mean_translation_m == pytest.approx((0.1 + 0.2 + 7 * 10.0) / 9)
    assert s.recall[PRIMARY_METRIC] == pytest.approx(2 / 9)
    assert s.first_divergence_frame == 3 and s.stopped_at_frame == 3
    assert s.mean_rotation_deg_tracked == pytest.approx(0.1)  # misses have no rotation
    d = s.to_dict()
    assert d["frames_missed"] == 7 and d[PRIMARY_METRIC] == pytest.approx(2 / 9)
    assert d["stop_reason"].startswith("frame 3")


def test_a_clean_episode_succeeds_and_inputs_are_not_modified():
    t = np.array([0.3, 0.1, 0.2])
    before = t.copy()
    s = score_episode(t, [0.5, 0.5, 0.5], _modes(1, 2), 3, 10.0, 0.0)
    assert np.array_equal(t, before)
    assert s.success and s.first_divergence_frame is None and s.divergences == 0
    assert math.isnan(s.divergences_per_km)  # a standing vehicle: no distance
    assert s.to_dict()["divergences_per_km"] is None


@pytest.mark.parametrize(
    ("kw", "msg"),
    [
        (dict(frames_scheduled=2), "below the frames played"),
        (dict(frames_scheduled=5), "say why"),
        (dict(divergence_m=0.0), "divergence_m"),
        (dict(distance_m=-1.0), "distance_m"),
    ],
)
def test_bad_input_is_refused_with_the_field(kw, msg):
    args = dict(frames_scheduled=3, divergence_m=10.0, distance_m=1.0) | kw
    with pytest.raises(InvalidValueError, match=msg):
        score_episode([0.1, 0.2, 0.3], [0.1] * 3, _modes(1, 2), **args)


def test_non_finite_errors_name_the_frame():
    with pytest.raises(InvalidValueError, match="frame 12"):
        score_episode([0.1, math.nan], [0.1, 0.1], _modes(1, 1), 2, 10.0, 1.0, first_frame=11)


def test_path_length():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :3, 3] = [3.0, 4.0, 0.0]
    T[2, :3, 3] = [3.0, 4.0, 2.0]
    assert path_length_m(T) == pytest.approx(7.0)
