"""City models as they come: a model standing 417 m up (Swiss heights, EPSG:2056), one
without road surfaces (driven along ``route.waypoints_xy`` over a synthesized ground)
and one in a geographic CRS (EPSG:4979, lon/lat degrees, reprojected) each load, keep
the true poses inside the env's pose box, and are tracked by ``pf``.

The models are grid cities made here (:mod:`stereoloc_gym.world.cityjson_grid`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stereoloc_gym.envs.episode import run_episode
from stereoloc_gym.envs.stereoloc import StereoLocEnv
from stereoloc_gym.world.cityjson_grid import GridCity, grid_city_document

#: GNSS lost after the 5 bootstrap frames, for the rest of the episode.
GNSS_OFF_AFTER_BOOTSTRAP = {"outages": {"intervals_s": [[0.5, 100.0]]}}
#: along the street through the model's centre (no road surfaces needed)
WAYPOINTS = "waypoints_xy = [[-140.0, 0.0], [140.0, 0.0]]\n"

CASES = {
    # name: (layout, EPSG, CRS position of the centre, route lines)
    "high": (GridCity(ground_z_m=417.0), 2056, (2_600_000.0, 1_200_000.0), ""),
    "roadless": (
        GridCity(ground_z_m=417.0, roads=False),
        2056,
        (2_600_000.0, 1_200_000.0),
        WAYPOINTS,
    ),
    "geographic": (GridCity(ground_z_m=55.0), 4979, (4.37, 52.0), ""),
}


def _scenario(root: Path, case: str, route: str | None = None) -> Path:
    layout, epsg, origin, default_route = CASES[case]
    d = root / case
    d.mkdir(parents=True, exist_ok=True)
    doc = grid_city_document(layout, np.random.default_rng(1), epsg=epsg, origin=origin)
    (d / "city.json").write_text(json.dumps(doc))
    path = d / f"{case}{'-wp' if route else ''}.toml"
    path.write_text(
        f'name = "{case}"\nrate_hz = 10.0\nepisode_frames = 60\ndivergence_m = 10.0\n'
        '[world]\nkind = "cityjson"\ncityjson_file = "city.json"\n[map]\nkind = "mesh"\n'
        "[route]\ncruise_speed_mps = 8.0\nturn_speed_mps = 7.0\n"
        f'{route if route is not None else default_route}[stereo]\nmode = "sgbm"\n'
    )
    return path


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("cities")
    return {case: _scenario(root, case) for case in CASES}


@pytest.mark.parametrize("case", list(CASES))
def test_world_loads_and_the_pose_box_holds_the_true_poses(scenarios, case):
    env = StereoLocEnv(scenarios[case], episode_frames=40, cost={"backend": "fast"})
    try:
        env.reset(seed=0)
        world = env.source.world
        truth = env.source.true_trajectory()
        ground = world.ground_z(truth[:, :2, 3])
        np.testing.assert_allclose(truth[:, 2, 3] - ground, 1.7, atol=0.05)  # on the ground
        layout = CASES[case][0]
        np.testing.assert_allclose(ground, layout.ground_z_m, atol=0.01)
        assert all(env.pose_in_box(T) for T in truth)
        for T in truth[::10]:  # the action encodes the truth to the millimetre
            back = env.decode_action(env.encode_pose(T))
            np.testing.assert_allclose(back[:3, 3], T[:3, 3], atol=1e-3)
        lo, hi = env.pose_height_range_m
        assert lo == pytest.approx(layout.ground_z_m, abs=0.01) and hi > lo + 5.0
        meta = world.metadata
        if case == "roadless":
            assert meta["ground"].startswith(f"synthesized plane at z = {layout.ground_z_m:.2f} m")
            assert "ground" in {p.name for p in world.parts} and world.route_xy is None
            np.testing.assert_allclose(truth[[0, -1], 1, 3], 0.0, atol=1e-6)  # the waypoints
        else:
            assert meta["ground"] == "road surfaces" and world.route_xy is not None
        if case == "geographic":
            assert meta["crs"] == "EPSG:4979"
            assert meta["origin_lon_deg"] == pytest.approx(4.37, abs=1e-6)
            assert meta["origin_lat_deg"] == pytest.approx(52.0, abs=1e-6)
            assert meta["local_projection"].startswith("+proj=tmerc")
        else:
            assert meta["crs"] == "EPSG:2056" and meta["origin_easting_m"] == 2_600_000.0
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_pf_tracks_sixty_frames(scenarios, case):
    """5 frames of Kalman bootstrap, then 55 on depth alone (seed 0), along the street
    through the centre. Measured mean tracked error: high 0.28 m, roadless 0.31 m,
    geographic 0.29 m (0.45, 0.41, 0.46 deg); about 70 s each on two CPU cores."""
    path = scenarios[case]
    if case != "roadless":
        path = _scenario(path.parents[1], case, WAYPOINTS)
    res = run_episode(
        scenario=str(path),
        optimizer="pf",
        seed=0,
        cost={"backend": "fast"},
        **GNSS_OFF_AFTER_BOOTSTRAP,
    )
    d = res.to_json_dict()
    assert d["frames_tracked"] == 55 and not d["diverged"] and d["stop_reason"] is None
    assert d["mean_translation_m_tracked"] < 1.0
