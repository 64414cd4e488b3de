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

from stereoloc_gym.errors import ServiceUnavailableError
from stereoloc_gym.localization.problem import FrameSensors, make_problem
from stereoloc_gym.trackers.protocol import MapServices, TrackerContext
from stereoloc_gym.trackers.registry import make_tracker


def tracker_context(u: Any) -> TrackerContext:
    """The env's tracker context, built here where the env does not give one yet."""
    if hasattr(u, "tracker_context"):
        return u.tracker_context()
    services = MapServices(
        scenario=u.scenario.name,
        map_model=u.source.map_model,
        available=("images", "virtual_view"),
        view=lambda T, full: u.map_renderer.view(T, full_resolution=full),
        vehicle_T_camera=u.tracker_rig.vehicle_T_camera,
    )
    return TrackerContext(
        scenario=u.scenario.name, rig=u.tracker_rig, rate_hz=float(u.source.rate_hz),
        config=u.scenario.tracker, services=services, frames=int(u.source.num_frames),
    )  # fmt: skip


def frame_problem(u: Any, budget: int | None) -> Any:
    """The frame's problem with its camera images."""
    p = u.problem(max_evaluations=budget)
    try:
        p.left_image  # noqa: B018 - the env already gives the images
        return p
    except ServiceUnavailableError:
        pass
    f = u._frame
    return make_problem(
        f, u._stereo, u.map_renderer, u.tracker_rig, u.scenario.cost,
        dt_s=1.0 / u.source.rate_hz,
        previous_estimates=np.array(u._estimates[-2:]).reshape(-1, 4, 4),
        max_evaluations=budget, backend=u.cost_backend, caster_factory=lambda: u.ray_caster,
        sensors=FrameSensors(u.scenario.name, left=f.left, right=f.right),
    )  # fmt: skip


def play(name: str, seed: int, frames: int, **overrides: Any) -> list[dict[str, Any]]:
    """One urban_grid episode with tracker ``name``: per-frame records."""
    env = gym.make(
        "stereoloc_gym:StereoLoc-v0", scenario="urban_grid", episode_frames=frames,
        images=True, **overrides,
    )  # fmt: skip
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        tracker = make_tracker(name, tracker_context(u), u.np_random.spawn(1)[0])
        out = []
        for _ in range(frames):
            ts = tracker.step(frame_problem(u, u.scenario.tracker.budget))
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
