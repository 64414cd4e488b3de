"""Measure the virtual-city-model trackers against dead reckoning on urban_grid.

Usage::

    python scripts/citymodel_measure.py --trackers dead_reckoning,citymodel_vision,imm_ukf \
        --seeds 0,1,2 --frames 60 [--override outages__intervals_s='[[1.5,4.5]]']

Prints, per tracker, the mean translation and rotation error over the tracked frames of
every seed, the share of vision fixes and the tracker's ms per tracked frame (its whole
``track`` call: virtual render, features, PnP, filter).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import gymnasium as gym
import numpy as np

from stereoloc_gym.trackers.registry import make_tracker


def play(name: str, seed: int, frames: int, **overrides: Any) -> list[dict[str, Any]]:
    """One urban_grid episode with tracker ``name``: per-frame records."""
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=frames,
        **overrides,
    )  # fmt: skip
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        tracker = make_tracker(name, u.tracker_context(), u.np_random.spawn(1)[0])
        out = []
        for _ in range(frames):
            ts = tracker.step(u.problem(max_evaluations=u.scenario.tracker.budget))
            _, _, _, _, info = env.step(u.encode_pose(ts.estimate))
            e = info["errors"]
            out.append({
                "frame": int(info["frame"]), "mode": ts.mode, "gnss": bool(info["gnss_valid"]),
                "t_m": float(e["translation_m"]), "r_deg": float(e["rotation_deg"]),
                "ms": float(ts.search_ms), "info": ts.info,
            })  # fmt: skip
        return out
    finally:
        env.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trackers", default="dead_reckoning,citymodel_vision,imm_ukf")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--override", action="append", default=[], help="key=json")
    ap.add_argument("--dump", default="", help="write every record to this JSON file")
    a = ap.parse_args()
    ov = {k: json.loads(v) for k, v in (o.split("=", 1) for o in a.override)}
    dump: dict[str, Any] = {}
    for name in a.trackers.split(","):
        rows = []
        for seed in (int(s) for s in a.seeds.split(",")):
            recs = play(name, seed, a.frames, **ov)
            dump[f"{name}/{seed}"] = recs
            tr = [r for r in recs if r["mode"] == "track"]
            rows += tr
            t = [r["t_m"] for r in tr]
            print(
                f"  {name} seed {seed}: {len(tr)} tracked, mean {np.mean(t):.3f} m / "
                f"{np.mean([r['r_deg'] for r in tr]):.3f} deg, max {np.max(t):.3f} m",
                flush=True,
            )
        t = np.array([r["t_m"] for r in rows])
        rd = np.array([r["r_deg"] for r in rows])
        ms = np.array([r["ms"] for r in rows])
        ok = [r["info"].get("vision_ok") for r in rows if "vision_ok" in r["info"]]
        share = f", vision fixes {np.mean(ok) * 100:.1f} %" if ok else ""
        print(
            f"{name}: {len(rows)} tracked frames, mean {t.mean():.3f} m / {rd.mean():.3f} deg, "
            f"RMSE {np.sqrt((t**2).mean()):.3f} m, max {t.max():.3f} m, "
            f"{ms.mean():.1f} ms/frame{share}",
            flush=True,
        )
    if a.dump:
        with open(a.dump, "w") as fh:
            json.dump(dump, fh)


if __name__ == "__main__":
    main()
