"""How trackers lose the track: their errors along the road, across it and vertically,
from a benchmark run's trajectory files.

``python -m stereoloc_gym.leaderboard.axes runs/paper --group 't3-D1-*'`` prints, per
data set and method, the RMS of each error component over the tracked frames while the
track holds (before the first frame beyond ``--lost-m``), and, for the runs that lose
it, which component was the largest at that first frame. With ``--after-convergence``
the track is held from each run's first tracked frame within ``--lost-m`` (for
bootstraps farther off than that, as on D3). With ``--per-run`` it prints instead one
row per run: the frame it first got within ``--lost-m``, the frame it lost the track
after that, and its capped mean error from convergence on. It needs the run's own
``trajectories/`` and ``steps.jsonl`` (a results file alone does not hold them).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.bench import results as results_io
from stereoloc_gym.evaluation.axes import AxisErrors, axis_errors, track_window
from stereoloc_gym.leaderboard.group_tables import table_md
from stereoloc_gym.leaderboard.stats import method_label, ok_rows_in_groups
from stereoloc_gym.leaderboard.tables import Table, fmt

_AXES = ("along_m", "cross_m", "up_m")


@dataclass
class _Acc:
    runs: int = 0
    frames: int = 0
    sq: dict[str, float] = field(default_factory=lambda: dict.fromkeys(_AXES + ("yaw_deg",), 0.0))
    lost: list[str] = field(default_factory=list)
    lost_frame: list[int] = field(default_factory=list)
    lost_yaw: list[float] = field(default_factory=list)
    start_frame: list[int] = field(default_factory=list)


def steps_track(recs: Sequence[dict]) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """``(tracked, error_m)`` of one run's step records (``steps.jsonl``): ``(T,) bool``
    the frames estimated from depth alone, ``(T,) float64`` the translation error, m."""
    tracked = np.array([s.get("mode") == "track" for s in recs], bool)
    return tracked, np.array([s["translation_m"] for s in recs], np.float64)


def _cell_errors(run_dir: Path, cell_id: str) -> AxisErrors | None:
    est, gt = results_io.trajectory_paths(run_dir, cell_id)
    if not (est.exists() and gt.exists()):
        return None
    return axis_errors(results_io.read_tum(est).poses(), results_io.read_tum(gt).poses())


def axis_table(
    run_dir: str | Path,
    groups: Sequence[str] = ("*",),
    lost_m: float = 1.0,
    *,
    after_convergence: bool = False,
) -> Table:
    """The table described in the module doc for the ok cells of ``run_dir`` whose group
    matches one of ``groups`` (fnmatch), ``lost_m`` metres the error that counts as the
    track lost. With ``after_convergence`` the track is held from each run's first
    tracked frame within ``lost_m`` (see :func:`~stereoloc_gym.evaluation.axes.track_window`),
    and two columns say how many runs got there and at which median frame.

    Raises:
        MissingFileError: ``run_dir`` has no results file.
    """
    run_dir = Path(run_dir)
    rows = results_io.read_results(run_dir)
    steps = results_io.read_steps(run_dir) if (run_dir / "steps.jsonl").exists() else {}
    acc: dict[tuple[str, str], _Acc] = {}
    missing = 0
    for r in ok_rows_in_groups(rows, groups):
        cid = str(r["cell_id"])
        err = _cell_errors(run_dir, cid)
        recs = steps.get(cid)
        if err is None or not recs or len(recs) != len(err):
            missing += 1
            continue
        mode = np.array([s.get("mode") == "track" for s in recs])
        trans = np.hypot(np.hypot(err.along_m, err.cross_m), err.up_m)
        w = track_window(mode, trans, lost_m, after_convergence=after_convergence)
        a = acc.setdefault((str(r.get("dataset") or "—"), method_label(r)), _Acc())
        a.runs += 1
        a.frames += int(w.holds.sum())
        for k in a.sq:
            a.sq[k] += float(np.sum(getattr(err, k)[w.holds] ** 2))
        if w.start_frame is not None:
            a.start_frame.append(w.start_frame)
        if w.lost_frame is not None:
            f = w.lost_frame
            comp = np.abs([getattr(err, k)[f] for k in _AXES])
            a.lost.append(_AXES[int(np.argmax(comp))])
            a.lost_frame.append(f)
            a.lost_yaw.append(abs(float(err.yaw_deg[f])))
    header = ["data set", "method", "runs", "frames held", "RMS along m", "RMS cross m",
              "RMS up m", "RMS yaw deg", "along share", "lost", "largest when lost",
              "median frame lost", "median |yaw| when lost deg"]  # fmt: skip
    if after_convergence:
        header[3:3] = ["converged", "median frame converged"]
    out = []
    for (ds, m), a in acc.items():
        rms = {k: math.sqrt(v / a.frames) if a.frames else math.nan for k, v in a.sq.items()}
        tot = sum(a.sq[k] for k in _AXES)
        share = f"{100 * a.sq['along_m'] / tot:.0f} %" if tot > 0 else "—"
        largest = ", ".join(f"{k.split('_')[0]} {a.lost.count(k)}" for k in _AXES
                            if a.lost.count(k)) or "—"  # fmt: skip
        row = [ds, m, str(a.runs), str(a.frames), fmt(rms["along_m"]), fmt(rms["cross_m"]),
               fmt(rms["up_m"]), fmt(rms["yaw_deg"], 2), share, f"{len(a.lost)} of {a.runs}",
               largest, str(int(np.median(a.lost_frame))) if a.lost_frame else "—",
               fmt(float(np.median(a.lost_yaw)), 1) if a.lost_yaw else "—"]  # fmt: skip
        if after_convergence:
            row[3:3] = [f"{len(a.start_frame)} of {a.runs}",
                        str(int(np.median(a.start_frame))) if a.start_frame else "—"]  # fmt: skip
        out.append(row)
    notes = [
        "Errors of the estimate in the true vehicle frame (along: x forward, cross: y "
        f"left, up: z). frames held: tracked frames before the first one beyond {lost_m:g} m "
        "(the RMS columns are over these); along share: the along-road component's share "
        "of the squared position error over them. lost: runs with a tracked frame beyond "
        f"{lost_m:g} m; largest when lost: the component largest at that first frame; "
        "median frame lost: its frame index."
    ]
    if after_convergence:
        notes.append(
            f"Held from each run's first tracked frame within {lost_m:g} m (converged: the "
            "runs that reached one; median frame converged: its frame index); a run that "
            "never converged holds no frames and is not counted as lost."
        )
    if missing:
        notes.append(f"{missing} ok cells had no trajectory or steps files and are left out.")
    return Table(header, out, [""] * len(out), notes, left=(0, 1))


def run_table(run_dir: str | Path, groups: Sequence[str] = ("*",), lost_m: float = 1.0) -> Table:
    """One row per ok run of ``run_dir`` in ``groups`` (fnmatch): when it converged and
    lost the track (:func:`~stereoloc_gym.evaluation.axes.track_window` with
    ``after_convergence``, ``lost_m`` metres) and its mean error over the tracked frames
    from convergence to the end, each capped at the run's ``divergence_m`` (the
    results' capped mean, from convergence on). Read from ``steps.jsonl``.

    Raises:
        MissingFileError: ``run_dir`` has no results or steps file.
    """
    run_dir = Path(run_dir)
    rows = results_io.read_results(run_dir)
    steps = results_io.read_steps(run_dir)
    out, missing = [], 0
    for r in ok_rows_in_groups(rows, groups):
        recs = steps.get(str(r["cell_id"]))
        if not recs:
            missing += 1
            continue
        tracked, err = steps_track(recs)
        w = track_window(tracked, err, lost_m, after_convergence=True)
        cap = float(r["summary"].get("divergence_m", math.inf))
        start = len(err) if w.start_frame is None else w.start_frame
        after = tracked & (np.arange(len(err)) >= start)
        mean = float(np.mean(np.minimum(err[after], cap))) if after.any() else math.nan
        out.append([str(r.get("dataset") or "—"), str(r.get("group")), method_label(r),
                    str(r.get("seed")), "—" if w.start_frame is None else str(w.start_frame),
                    "—" if w.lost_frame is None else str(w.lost_frame), str(int(w.holds.sum())),
                    fmt(mean)])  # fmt: skip
    out.sort(key=lambda row: (row[0], row[1], row[2], int(row[3])))
    header = ["data set", "group", "method", "trial", "converged frame", "lost frame",
              "frames held", "mean m from converged"]  # fmt: skip
    notes = [
        f"converged frame: the first tracked frame within {lost_m:g} m; lost frame: the "
        f"first tracked frame beyond {lost_m:g} m after it; frames held: the tracked frames "
        "between them; mean m from converged: the mean error of every tracked frame from "
        "the converged frame to the end, each capped at the run's divergence radius."
    ]
    if missing:
        notes.append(f"{missing} ok cells had no steps and are left out.")
    return Table(header, out, [""] * len(out), notes, left=(0, 1, 2))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stereoloc_gym.leaderboard.axes",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    ap.add_argument("run_dir", help="a benchmark output directory (results.jsonl, "
                    "steps.jsonl, trajectories/)")  # fmt: skip
    ap.add_argument("--group", action="append", default=None,
                    help="only groups matching (fnmatch; repeatable)")  # fmt: skip
    ap.add_argument("--lost-m", type=float, default=1.0,
                    help="error counted as the track lost, metres (default 1)")  # fmt: skip
    ap.add_argument("--after-convergence", action="store_true",
                    help="hold the track from each run's first tracked frame within "
                    "--lost-m, not its first tracked frame (bootstraps farther off)")  # fmt: skip
    ap.add_argument("--per-run", action="store_true",
                    help="one row per run: its converged and lost frames and its mean "
                    "error from convergence on (implies --after-convergence)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.per_run:
        t = run_table(args.run_dir, args.group or ["*"], args.lost_m)
    else:
        t = axis_table(args.run_dir, args.group or ["*"], args.lost_m,
                       after_convergence=args.after_convergence)  # fmt: skip
    print(table_md(t), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
