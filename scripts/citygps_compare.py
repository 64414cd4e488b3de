"""City GPS beside dead reckoning on the same frames: urban_grid, GNSS off after the
bootstrap, each seed's mapping drive recorded once and shared by the variants.

Variants: ``dead_reckoning``; ``citygps`` (grey-patch descriptors, the map frame
averaged with the bootstrap's); ``citygps_w0`` (the same map, its own frame:
``bootstrap_weight=0``); ``citygps_orb`` (ORB descriptors, its own map). Per variant and
seed: mean/max translation error (m), mean rotation error (deg) over the tracked
frames, the mean error once the episode's constant offset is removed (the map-relative
precision), inliers, ms per tracked frame and the map's build seconds.

Usage::

    python scripts/citygps_compare.py --frames 60 --seeds 0,1,2 [--no-orb] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from stereoloc_gym.core.metrics import step_errors
from stereoloc_gym.trackers.registry import make_tracker


def compare(frames: int, seed: int, orb: bool, workdir: Path) -> dict[str, dict[str, Any]]:
    """One seed: every variant on the same frames (the env is stepped with citygps)."""
    env = gym.make("stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=frames,
                   outages={"intervals_s": [[0.5, 1e6]]})  # fmt: skip
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        ctx = u.tracker_context()
        t0 = time.perf_counter()
        ctx.services.mapping_drive()  # recorded once, shared by the variants
        record_s = time.perf_counter() - t0
        patch = str(workdir / f"patch_{seed}.npz")
        variants = [
            ("dead_reckoning", "dead_reckoning", {}),
            ("citygps", "citygps", {"map_path": patch}),
            ("citygps_w0", "citygps", {"map_path": patch, "bootstrap_weight": 0.0}),
        ]
        if orb:
            variants.append(("citygps_orb", "citygps", {"descriptor": "orb"}))  # fmt: skip
        trackers, build = {}, {}
        for label, name, params in variants:
            t0 = time.perf_counter()
            trackers[label] = make_tracker(name, ctx, u.np_random.spawn(1)[0], **params)
            build[label] = time.perf_counter() - t0
        truth = u.source.true_trajectory()
        rows: dict[str, list[tuple]] = {label: [] for label in trackers}
        for k in range(int(u.source.num_frames)):
            steps = {
                label: t.step(u.problem(max_evaluations=u.scenario.tracker.budget))
                for label, t in trackers.items()
            }
            env.step(u.encode_pose(steps["citygps"].estimate))
            for label, s in steps.items():
                e = step_errors(s.estimate, truth[k])
                info = s.info or {}
                rows[label].append((s.mode, e.translation_m, e.rotation_deg, s.search_ms,
                                    s.estimate[:3, 3] - truth[k][:3, 3], info.get("inliers"),
                                    info.get("fallback")))  # fmt: skip
    finally:
        env.close()
    out = {}
    for label, rs in rows.items():
        tr = [r for r in rs if r[0] == "track"]
        ev = np.array([r[4] for r in tr])
        inl = [r[5] for r in tr if r[5] is not None]
        t = trackers[label]
        out[label] = {
            "tracked": len(tr),
            "mean_t_m": float(np.mean([r[1] for r in tr])),
            "max_t_m": float(np.max([r[1] for r in tr])),
            "mean_r_deg": float(np.mean([r[2] for r in tr])),
            "offset_free_t_m": float(np.linalg.norm(ev - ev.mean(0), axis=1).mean()),
            "mean_error_xyz_m": ev.mean(0).round(3).tolist(),
            "ms_per_frame": float(np.mean([r[3] for r in tr])),
            "inliers": float(np.mean(inl)) if inl else None,
            "fallbacks": sum(r[6] is not None for r in tr),
            "construct_s": build[label],
            "mapping_drive_s": record_s,
            "map": getattr(getattr(t, "landmark_map", None), "build_info", None),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--no-orb", action="store_true")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    res: dict[str, dict[int, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (int(s) for s in a.seeds.split(",")):
            for label, d in compare(a.frames, seed, not a.no_orb, Path(tmp)).items():
                res.setdefault(label, {})[seed] = d
                print(f"seed {seed} {label:15s} mean_t {d['mean_t_m']:.3f} m (max "
                      f"{d['max_t_m']:.3f}) offset-free {d['offset_free_t_m']:.3f} m mean_r "
                      f"{d['mean_r_deg']:.3f} deg {d['ms_per_frame']:.1f} ms/frame inliers "
                      f"{d['inliers']} fallbacks {d['fallbacks']}", flush=True)  # fmt: skip
    for label, per in res.items():
        v = list(per.values())
        print(f"mean {label:15s} mean_t {np.mean([x['mean_t_m'] for x in v]):.3f} m "
              f"offset-free {np.mean([x['offset_free_t_m'] for x in v]):.3f} m mean_r "
              f"{np.mean([x['mean_r_deg'] for x in v]):.3f} deg "
              f"{np.mean([x['ms_per_frame'] for x in v]):.1f} ms/frame")  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
