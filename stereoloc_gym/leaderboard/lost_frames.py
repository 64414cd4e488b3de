"""Why a tracker lost the track: the depth cost at the frame it did, at the truth and at
its estimate, and the cost's profile along and across the road through the truth.

If the cost at the estimate is lower than at the truth, the search did its job and the
cost itself prefers the wrong pose (the map and the noisy depth cannot tell the two
apart); if it is higher, the search failed to find what the cost offered. The profile
says how well the cost observes each axis: how much it rises 1 m along the road against
0.3 m across it.

``python -m stereoloc_gym.leaderboard.lost_frames runs/paper --group 't3-D1-*'`` replays the
cells' episodes from the run's replay cache (``.replay/``; rendering any that are not
there) and prints a table. It needs the run's ``trajectories/`` and ``steps.jsonl``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.bench import results as results_io
from stereoloc_gym.bench.replay_cache import replay_env
from stereoloc_gym.evaluation.axes import track_window
from stereoloc_gym.leaderboard.axes import steps_track
from stereoloc_gym.leaderboard.group_tables import table_md
from stereoloc_gym.leaderboard.stats import method_label, ok_rows_in_groups
from stereoloc_gym.leaderboard.tables import Table, fmt

#: Offsets of the cost profile through the truth, metres: along the road, across it.
ALONG_M = np.round(np.arange(-2.0, 2.0001, 0.25), 10)
CROSS_M = np.round(np.arange(-0.6, 0.6001, 0.1), 10)


@dataclass(frozen=True)
class LostFrame:
    """The cost at one cell's first tracked frame beyond the loss radius.

    Attributes:
        cell_id, method: the cell and its optimizer (with params).
        frame: the frame index.
        error_m: the estimate's translation error there, metres.
        cost_true, cost_est: the cost at the true pose and at the estimate (pixels).
        along_m, cross_m: ``(A,)``/``(C,)`` offsets of the profile, metres.
        along_cost, cross_cost: ``(A,)``/``(C,)`` the cost at the truth moved by each
            offset along the true vehicle's x / y axis.
    """

    cell_id: str
    method: str
    dataset: str
    frame: int
    error_m: float
    cost_true: float
    cost_est: float
    along_m: NDArray[np.float64]
    cross_m: NDArray[np.float64]
    along_cost: NDArray[np.float64]
    cross_cost: NDArray[np.float64]

    @property
    def prefers_estimate(self) -> bool:
        """The cost is lower at the estimate than at the truth."""
        return self.cost_est < self.cost_true

    @property
    def along_min_m(self) -> float:
        """Offset along the road of the along-profile's minimum, metres."""
        return float(self.along_m[int(np.argmin(self.along_cost))])

    def rise(self, axis: str, offset_m: float) -> float:
        """Mean cost rise from the truth at ``±offset_m`` on ``axis`` (``"along"`` or
        ``"cross"``), pixels."""
        if axis == "along":
            off, c = self.along_m, self.along_cost
        else:
            off, c = self.cross_m, self.cross_cost
        at = [float(c[int(np.argmin(np.abs(off - s)))]) for s in (-offset_m, offset_m)]
        return float(np.mean(at)) - self.cost_true


def _shifted(
    T: NDArray[np.float64], axis: int, offsets: NDArray[np.float64]
) -> NDArray[np.float64]:
    out = np.repeat(T[None], len(offsets), axis=0)
    out[:, :3, 3] += offsets[:, None] * T[:3, axis][None, :]
    return out


def lost_frames(
    run_dir: str | Path,
    groups: Sequence[str] = ("*",),
    lost_m: float = 1.0,
    *,
    after_convergence: bool = False,
) -> list[LostFrame]:
    """The :class:`LostFrame` of every ok cell of ``run_dir`` in ``groups`` (fnmatch)
    that has a tracked frame beyond ``lost_m`` metres (its first such frame; with
    ``after_convergence`` the first after its first tracked frame within ``lost_m``, see
    :func:`~stereoloc_gym.evaluation.axes.track_window`)."""
    run_dir = Path(run_dir)
    rows = results_io.read_results(run_dir)
    steps = results_io.read_steps(run_dir)
    out = []
    for r in ok_rows_in_groups(rows, groups):
        cid = str(r["cell_id"])
        recs = steps.get(cid) or []
        w = track_window(*steps_track(recs), lost_m, after_convergence=after_convergence)
        if w.lost_frame is None:
            continue
        f = int(recs[w.lost_frame]["frame"])
        est_path, gt_path = results_io.trajectory_paths(run_dir, cid)
        est = results_io.read_tum(est_path).poses()
        gt = results_io.read_tum(gt_path).poses()
        env = replay_env(str(r["scenario"]), r.get("overrides") or {}, int(r["seed"]),
                         run_dir / ".replay")  # fmt: skip
        try:
            u = env.unwrapped
            u.reset(seed=int(r["seed"]))
            for k in range(f):
                u.step(u.encode_pose(est[k]))
            problem = u.problem()
            T_true, T_est = gt[f], est[f]
            c = problem.cost(np.stack([T_true, T_est]))
            along = problem.cost(_shifted(T_true, 0, ALONG_M))
            cross = problem.cost(_shifted(T_true, 1, CROSS_M))
        finally:
            env.close()
        method = method_label(r)
        err = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
        ds = str(r.get("dataset") or "—")
        out.append(LostFrame(cid, method, ds, f, err, float(c[0]), float(c[1]),
                             ALONG_M.copy(), CROSS_M.copy(), along, cross))  # fmt: skip
    return out


def lost_table(frames: Sequence[LostFrame]) -> Table:
    """Per data set and method: how many lost frames the cost prefers the estimate at,
    the along-profile's minimum, and the cost's rise along and across the road."""
    by: dict[tuple[str, str], list[LostFrame]] = {}
    for lf in frames:
        by.setdefault((lf.dataset, lf.method), []).append(lf)
    header = ["data set", "method", "lost runs", "cost prefers estimate",
              "median cost true px", "median cost est. px", "median |along min| m",
              "median rise 1 m along px", "median rise 0.3 m across px"]  # fmt: skip
    rows = []
    for (ds, m), lfs in by.items():
        rows.append([
            ds, m, str(len(lfs)), f"{sum(x.prefers_estimate for x in lfs)} of {len(lfs)}",
            fmt(float(np.median([x.cost_true for x in lfs])), 3),
            fmt(float(np.median([x.cost_est for x in lfs])), 3),
            fmt(float(np.median([abs(x.along_min_m) for x in lfs])), 2),
            fmt(float(np.median([x.rise("along", 1.0) for x in lfs])), 3),
            fmt(float(np.median([x.rise("cross", 0.3) for x in lfs])), 3),
        ])  # fmt: skip
    notes = [
        "At each run's first tracked frame beyond the loss radius: the depth cost (pixels) "
        "at the true pose and at the tracker's estimate; cost prefers estimate: runs where "
        "the estimate's cost is the lower (the search found a better-scoring pose than the "
        "truth: the cost, not the search, is at fault). The profile moves the true pose "
        f"along the road ({ALONG_M[0]:g} to {ALONG_M[-1]:g} m) and across it "
        f"({CROSS_M[0]:g} to {CROSS_M[-1]:g} m): |along min| is how far along the road "
        "its minimum lies; rise: the mean cost increase at ±1 m along and ±0.3 m across."
    ]
    return Table(header, rows, [""] * len(rows), notes, left=(0, 1))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stereoloc_gym.leaderboard.lost_frames",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    ap.add_argument("run_dir", help="a benchmark output directory")
    ap.add_argument("--group", action="append", default=None,
                    help="only groups matching (fnmatch; repeatable)")  # fmt: skip
    ap.add_argument("--lost-m", type=float, default=1.0,
                    help="error counted as the track lost, metres (default 1)")  # fmt: skip
    ap.add_argument("--after-convergence", action="store_true",
                    help="the first frame beyond --lost-m after the run's first tracked "
                    "frame within it (for bootstraps farther off)")  # fmt: skip
    args = ap.parse_args(argv)
    frames = lost_frames(args.run_dir, args.group or ["*"], args.lost_m,
                         after_convergence=args.after_convergence)  # fmt: skip
    if not frames:
        print("no cell lost the track")
        return 0
    print(table_md(lost_table(frames)), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
