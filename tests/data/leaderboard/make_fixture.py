"""Writes the small recorded benchmark run the leaderboard tests read (deterministic).

    python tests/data/leaderboard/make_fixture.py            # results, steps, TUM files
    python tests/data/leaderboard/make_fixture.py --golden   # ... and expected/ (golden)

The golden files (``expected/README.md``, ``expected/index.html``) can also be rebuilt
from the test: ``STEREOLOC_REGEN_GOLDEN=1 pytest tests/leaderboard/test_leaderboard.py``.

Content: scenarios ``urban_grid`` (a GNSS outage at frames 8-13) and ``missing_gps``
(GNSS 5 frames on, 5 off) x optimizers pso, mpml, pf x seeds 0-2; one failed ``ga``
cell; a ``table3``-tagged group (mpml, pf, apf; ``tracker.budget`` overridden). Errors
are drawn around a known level per optimizer (mpml < pso < pf), so the ranking is known;
one pf run on ``missing_gps`` diverges (> 5 m).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[2]))
from stereoloc_gym.bench.results import dumps_line, format_tum  # noqa: E402
from stereoloc_gym.core.scoring import score_episode  # noqa: E402

FRAMES = 20
DT = 0.1
DIVERGENCE_M = 5.0
LEVEL = {"mpml": 0.25, "pso": 0.6, "pf": 1.2, "apf": 0.9}
MS = {"mpml": 120.0, "pso": 40.0, "pf": 80.0, "apf": 95.0}
EVALS = {"mpml": 2000.0, "pso": 500.0, "pf": 1000.0, "apf": 1200.0}
VERSIONS = {"stereoloc_gym": "0.1.0", "numpy": "2.1.3", "opencv": "4.10.0", "pyrender": "0.2.0",
            "python": "3.11.9"}  # fmt: skip


def gnss(scenario: str) -> np.ndarray:
    k = np.arange(FRAMES)
    if scenario == "missing_gps":
        return (k // 5) % 2 == 0
    return ~((k >= 8) & (k <= 13))


def modes(valid: np.ndarray, b: int = 3) -> list[str]:
    out, run, prev = [], 0, True
    for k, v in enumerate(valid):
        if k == 0 or (v and not prev):
            run = b
            tag = "bootstrap" if k == 0 else "reinit"
        if run > 0 and v:
            out.append(tag)
            run -= 1
        else:
            out.append("track")
            run = 0
        prev = bool(v)
    return out


def truth(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) positions and (T,) yaw of a route: straight, then a left curve."""
    s = np.arange(FRAMES) * 1.0 + 0.2 * seed
    yaw = np.where(s < 10, 0.0, (s - 10) * 0.12)
    x = np.cumsum(np.cos(yaw)) + 3.0 * seed
    y = np.cumsum(np.sin(yaw))
    return np.stack([x, y, np.full(FRAMES, 1.6)], axis=1), yaw


def stats(t: np.ndarray, r: np.ndarray) -> dict:
    if t.size == 0:
        return {k: None for k in ("mean_translation_m", "rmse_translation_m",
                                  "median_translation_m", "max_translation_m",
                                  "share_under_0_5m", "mean_rotation_deg",
                                  "rmse_rotation_deg")}  # fmt: skip
    return {
        "mean_translation_m": float(np.mean(t)),
        "rmse_translation_m": float(np.sqrt(np.mean(t * t))),
        "median_translation_m": float(np.median(t)), "max_translation_m": float(np.max(t)),
        "share_under_0_5m": float(np.mean(t < 0.5)), "mean_rotation_deg": float(np.mean(r)),
        "rmse_rotation_deg": float(np.sqrt(np.mean(r * r))),
    }  # fmt: skip


def r6(d: dict) -> dict:
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in d.items()}


def poses(p: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(p), 1, 1))
    c, s = np.cos(yaw), np.sin(yaw)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, :3, 3] = p
    return T


def base_row(cid, scenario, opt, seed, table, overrides) -> dict:
    return {"cell_id": cid, "suite": "quick", "group": table or "core", "table": table or "",
            "tables": [table] if table else [], "dataset": "synthetic", "scenario": scenario,
            "optimizer": opt, "seed": seed, "overrides": overrides or {},
            "optimizer_params": {}, "finished_at": f"2025-01-01T00:00:{seed:02d}Z",
            "executor": "process", "versions": VERSIONS}  # fmt: skip


def cell(scenario, opt, seed, table=None, overrides=None):
    tag = f"-{table}" if table else ""
    cid = f"quick{tag}-{scenario}-{opt}-s{seed}"
    rng = np.random.default_rng([seed, sum(map(ord, scenario + opt + (table or "")))])
    valid = gnss(scenario)
    md = modes(valid)
    level = LEVEL[opt]
    err = level * (1 + 0.25 * rng.standard_normal(FRAMES)).clip(0.3)
    err = np.where(valid, err, err * 1.8)
    err = np.where(np.array(md) == "track", err, 0.15 * (1 + 0.2 * rng.random(FRAMES)))
    if scenario == "missing_gps" and opt == "pf" and seed == 2 and not table:
        err[15:] = np.linspace(3.0, 7.5, FRAMES - 15)  # this run diverges
    rot = err * 0.8 + 0.05 * rng.random(FRAMES)
    feat = np.sqrt(err**2 + np.radians(rot) ** 2)
    ms = MS[opt] * (1 + 0.1 * rng.standard_normal(FRAMES)).clip(0.5)
    ev = np.where(np.array(md) == "track", EVALS[opt], 0.0)
    over = np.flatnonzero(err > DIVERGENCE_M)
    summary = {"frames": FRAMES, **stats(err, rot), "mean_feature_space": float(np.mean(feat)),
               "diverged": bool(over.size), "divergence_frame": int(over[0]) if over.size else -1,
               "frames_gnss": int(valid.sum())}  # fmt: skip
    summary.update({f"{k}_gnss": v for k, v in stats(err[valid], rot[valid]).items()})
    summary["frames_outage"] = int((~valid).sum())
    summary.update({f"{k}_outage": v for k, v in stats(err[~valid], rot[~valid]).items()})
    summary["ms_per_frame"] = float(np.mean(ms))
    summary["evaluations_per_frame"] = float(np.mean(ev))
    pos_true, _ = truth(seed)
    dist = float(np.linalg.norm(np.diff(pos_true, axis=0), axis=1).sum())
    summary.update(score_episode(err, rot, md, FRAMES, DIVERGENCE_M, dist).to_dict())
    row = {
        **base_row(cid, scenario, opt, seed, table, overrides),
        "status": "ok",
        "error": None,
        "summary": r6(summary),
        "wall_time_s": round(float(np.sum(ms)) / 1000 + 1.5, 3),
    }
    records = [{"frame": k, "t_s": round(k * DT, 3), "mode": md[k], "gnss_valid": bool(valid[k]),
                "translation_m": round(float(err[k]), 4), "rotation_deg": round(float(rot[k]), 4),
                "feature_space": round(float(feat[k]), 4), "evaluations": int(ev[k]),
                "search_ms": round(float(ms[k]), 3), "cost": round(float(err[k]) * 0.1, 4),
                "reinitialized": md[k] == "track" and k > 0 and md[k - 1] != "track"}
               for k in range(FRAMES)]  # fmt: skip
    pos, yaw = truth(seed)
    ang = rng.uniform(0, 2 * np.pi, FRAMES)
    est = pos + np.stack([err * np.cos(ang), err * np.sin(ang), np.zeros(FRAMES)], axis=1)
    t = np.arange(FRAMES) * DT
    gt_tum = format_tum(t, poses(pos, yaw))
    est_tum = format_tum(t, poses(est, yaw + np.radians(rot)))
    return row, {"cell_id": cid, "records": records}, gt_tum, est_tum


def write(root: Path = HERE) -> None:
    rows, steps = [], []
    traj = root / "trajectories"
    traj.mkdir(parents=True, exist_ok=True)
    for f in traj.glob("*.tum"):
        f.unlink()
    specs = [(sc, o, s, None, None) for sc in ("urban_grid", "missing_gps")
             for o in ("pso", "mpml", "pf") for s in range(3)]  # fmt: skip
    specs += [("urban_grid", o, s, "table3", {"tracker.budget": 300})
              for o in ("mpml", "pf", "apf") for s in range(3)]  # fmt: skip
    for sc, o, s, tab, ov in specs:
        row, st, gt, est = cell(sc, o, s, tab, ov)
        rows.append(row)
        steps.append(st)
        (traj / f"{row['cell_id']}.gt.tum").write_text(gt)
        (traj / f"{row['cell_id']}.est.tum").write_text(est)
    cid = "quick-urban_grid-ga-s0"
    rows.append({**base_row(cid, "urban_grid", "ga", 0, None, None), "status": "failed",
                 "error": "RuntimeError: EGL context lost | while rendering frame 7\n"
                          "Traceback (most recent call last): ...",
                 "summary": None, "wall_time_s": 0.8})  # fmt: skip
    dump = lambda objs: "".join(dumps_line(o) for o in objs)  # noqa: E731
    (root / "results.jsonl").write_text(dump(rows))
    (root / "steps.jsonl").write_text(dump(steps))


def golden(root: Path = HERE) -> None:
    import tempfile

    from stereoloc_gym.leaderboard.build import build_leaderboard

    exp = root / "expected"
    exp.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        build_leaderboard(root / "results.jsonl", Path(tmp))
        for name in ("README.md", "index.html"):
            (exp / name).write_bytes((Path(tmp) / name).read_bytes())


if __name__ == "__main__":
    write()
    if "--golden" in sys.argv[1:]:
        golden()
