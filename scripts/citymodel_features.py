"""Compare OpenCV's features for citymodel_vision on rendered urban_grid frames.

The camera's left image at the true pose is matched against the map's virtual view at a
pose offset by ``U(-OFFSET, OFFSET)`` metres forward and sideways and ``U(-YAW, YAW)``
degrees in yaw (two offsets per frame), through the whole pipeline
(:func:`stereoloc_gym.trackers.citymodel_vision.locate`).

Usage::

    python scripts/citymodel_features.py --frames 5,15,25,35,45,55 --offset 0.8 --yaw 2
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from stereoloc_gym.core.geometry import perturb, rotation_angle_deg
from stereoloc_gym.trackers.citymodel_vision import AVAILABLE_FEATURES, locate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="5,15,25,35,45,55")
    ap.add_argument("--offset", type=float, default=0.8, help="metres")
    ap.add_argument("--yaw", type=float, default=2.0, help="degrees")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    frames = sorted(int(f) for f in a.frames.split(","))
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=frames[-1] + 1,
        images=True, stereo__mode="noise_model",
    )  # fmt: skip
    obs, _ = env.reset(seed=a.seed)
    u = env.unwrapped
    truth = u.source.true_trajectory()
    rng = np.random.default_rng(7)
    K, vTc = u.tracker_rig.K, u.tracker_rig.vehicle_T_camera
    rows: dict[str, list[tuple[float, ...]]] = {f: [] for f in AVAILABLE_FEATURES}
    for k in range(frames[-1] + 1):
        if k in frames:
            for _ in range(2):
                off = rng.uniform(-a.offset, a.offset, 2)
                yaw = np.radians(rng.uniform(-a.yaw, a.yaw))
                cam = perturb(truth[k], [off[0], off[1], 0, 0, 0, yaw]) @ vTc
                view = u.map_renderer.view(cam)
                for f in AVAILABLE_FEATURES:
                    t0 = time.perf_counter()
                    fix = locate(obs["left"], view, cam, K, np.random.default_rng(k), feature=f)
                    ms = (time.perf_counter() - t0) * 1e3
                    et = er = np.nan
                    if fix.world_T_camera is not None:
                        T = fix.world_T_camera @ np.linalg.inv(vTc)
                        et = float(np.linalg.norm(T[:3, 3] - truth[k][:3, 3]))
                        er = float(rotation_angle_deg(truth[k][:3, :3].T @ T[:3, :3]))
                    rows[f].append((fix.matches, fix.ransac_inliers, fix.pnp_inliers, et, er, ms))
        if k < frames[-1]:
            obs, *_ = env.step(u.encode_pose(truth[k]))
    env.close()
    print(f"urban_grid seed {a.seed}, frames {frames}, offsets {a.offset} m / {a.yaw} deg")
    for f, r in rows.items():
        v = np.array(r, dtype=float)
        ok = np.isfinite(v[:, 3])
        print(
            f"{f:6s} matches {v[:, 0].mean():6.1f}  RANSAC {v[:, 1].mean():6.1f}  PnP inliers "
            f"{v[:, 2].mean():6.1f}  fixes {ok.sum()}/{len(v)}  error "
            f"{np.nanmean(v[:, 3]):.3f} m (max {np.nanmax(v[:, 3]):.3f}) / "
            f"{np.nanmean(v[:, 4]):.3f} deg  {v[:, 5].mean():.0f} ms"
        )


if __name__ == "__main__":
    main()
