"""How well the cost constrains along-street, across-street and yaw offsets on urban_grid."""

from __future__ import annotations

import numpy as np

from stereoloc_gym.localization.analysis import format_table, survey


def test_cost_constrains_every_direction_at_sampled_poses(capsys):
    """Reports the cost's rise and curvature along, across and in yaw at sampled poses.

    A street of flat facades leaves the along-street direction unconstrained; the
    generated city's relief, cross streets, poles, trees and parked cars must give a
    positive rise along the street at every sampled pose.
    """
    rows = survey("urban_grid", frames=4, stride=6, seed=3)
    with capsys.disabled():
        print("\n[observability, urban_grid, SGBM depth]\n" + format_table(rows))
    for r in rows:
        assert r["rise_along"] > 0.02, r
        assert r["rise_across"] > 0.0 and r["rise_yaw"] > 0.0, r
        assert r["curvature_along_px_per_m2"] > 0.0, r
    # the disparity comparison should not put the minimum further from the truth than 0.3 m
    assert np.median([abs(r["argmin_along_disparity_m"]) for r in rows]) <= 0.3
