"""An external mesh (OBJ, PLY, GLB) as the world, driven along waypoints."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import trimesh

from stereoloc_gym.config.schema import ScenarioError


def _street_mesh() -> trimesh.Trimesh:
    """A 120 m street: ground plane and box buildings with noisy vertex colours."""
    rng = np.random.default_rng(0)
    parts = [
        trimesh.creation.box(
            [160.0, 60.0, 0.2], trimesh.transformations.translation_matrix([60, 0, -0.1])
        )
    ]
    for i in range(12):
        for side in (-1, 1):
            h = rng.uniform(6, 20)
            b = trimesh.creation.box([8.0, 6.0, h])
            b.apply_translation([i * 10.0, side * 11.0, h / 2])
            parts.append(b.subdivide().subdivide().subdivide())
    m = trimesh.util.concatenate(parts)
    m.visual.vertex_colors = rng.integers(30, 255, size=(len(m.vertices), 4)).astype(np.uint8)
    return m


@pytest.mark.parametrize("suffix", ["obj", "ply", "glb"])
def test_env_runs_on_an_external_mesh(tmp_path, suffix):
    mesh_path = tmp_path / f"street.{suffix}"
    _street_mesh().export(mesh_path)
    scn = tmp_path / "street.toml"
    scn.write_text(
        f"""
name = "street_{suffix}"
episode_frames = 5
[world]
kind = "mesh"
mesh_file = "street.{suffix}"
[route]
waypoints_xy = [[0.0, -2.0], [100.0, -2.0]]
cruise_speed_mps = 8.0
[stereo]
mode = "noise_model"
"""
    )
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn), divergence_m=1e6)
    try:
        obs, info = env.reset(seed=0)
        u = env.unwrapped
        truth = u.source.true_trajectory()
        assert (obs["depth_m"] > 0).mean() > 0.3  # the cameras see the loaded mesh
        p = u.problem()
        c = p.cost(
            np.stack([truth[0], truth[0] @ trimesh.transformations.translation_matrix([0, 0.5, 0])])
        )
        assert c[0] < c[1]
        _, r, term, trunc, info = env.step(u.encode_pose(truth[0]))
        assert info["errors"]["translation_m"] < 1e-6 and not term
    finally:
        env.close()


def test_mesh_world_without_waypoints_is_refused(tmp_path):
    mesh_path = tmp_path / "street.ply"
    _street_mesh().export(mesh_path)
    scn = tmp_path / "s.toml"
    scn.write_text('name = "s"\n[world]\nkind = "mesh"\nmesh_file = "street.ply"\n')
    with pytest.raises(ScenarioError, match=r"s\.toml.*route\.waypoints_xy"):
        gym.make("stereoloc_gym:StereoLoc-v0", scenario=str(scn))


def test_unreadable_mesh_files_are_mesh_file_errors(tmp_path):
    from stereoloc_gym.errors import MissingFileError, StereoLocError
    from stereoloc_gym.world.mesh_io import MeshFileError, load_mesh_world

    with pytest.raises(MissingFileError, match=r"nope\.ply"):
        load_mesh_world(tmp_path / "nope.ply")
    bad = tmp_path / "broken.ply"
    bad.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\nend_header\n\x00")
    with pytest.raises(MeshFileError, match=r"broken\.ply.* could not be read: ") as err:
        load_mesh_world(bad)
    assert isinstance(err.value, StereoLocError) and isinstance(err.value, ValueError)
    txt = tmp_path / "world.txt"
    txt.write_text("x")
    with pytest.raises(MeshFileError, match="unsupported format '.txt'"):
        load_mesh_world(txt)
