"""The leaderboard's plots (matplotlib, Agg canvas; no pyplot global state).

:func:`group_plots` writes four PNGs for one group of benchmark cells:

* ``<gid>_error_time.png``: translation error over time per optimizer (median over
  seeds, min-max band), GNSS outages shaded (frames where any run of the group had no
  valid GNSS);
* ``<gid>_tracks.png``: estimated vs true tracks, top-down x/y, from the TUM files
  (each optimizer's lowest ok seed);
* ``<gid>_ecdf.png``: the ECDF of per-frame translation errors per optimizer (all seeds
  pooled, log x);
* ``<gid>_accuracy_speed.png``: recall at 0.5 m / 5° (older rows: mean translation error)
  against ms per frame (log x),
  one point per optimizer with its seeds and std bars.

A plot without data still gets a file, saying what is missing, so the page's images
always resolve.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from stereoloc_gym.core.scoring import PRIMARY_METRIC
from stereoloc_gym.leaderboard.stats import has_scores

#: Fixed colours for the built-in optimizers; others take the rest of tab10 by name.
COLORS = {
    "pso": "#1f77b4", "mpml": "#d62728", "spsl": "#2ca02c", "pf": "#ff7f0e",
    "apf": "#9467bd", "ga": "#8c564b", "sa": "#e377c2",
}  # fmt: skip
_SPARE = ("#7f7f7f", "#bcbd22", "#17becf", "#393b79", "#637939", "#8c6d31", "#843c39")

RC = {
    "svg.hashsalt": "stereoloc-leaderboard",
    "font.family": "DejaVu Sans",
    "font.size": 9.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "figure.dpi": 100,
    "savefig.dpi": 100,
}
FIGSIZE = (6.4, 4.0)
KINDS = ("error_time", "tracks", "ecdf", "accuracy_speed")

TrackReader = Callable[[str, str], "np.ndarray | None"]


def color_of(opt: str, all_opts: Sequence[str]) -> str:
    if opt in COLORS:
        return COLORS[opt]
    extra = sorted(o for o in all_opts if o not in COLORS)
    return _SPARE[extra.index(opt) % len(_SPARE)] if opt in extra else _SPARE[0]


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(path, format="png", metadata={"Software": None})


def _new(title: str) -> tuple[Figure, object]:
    fig = Figure(figsize=FIGSIZE, layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title, fontsize=10)
    return fig, ax


def _plain_log(axis) -> None:
    """Plain numbers at 1, 2, 5 x 10^k on a log axis instead of powers of ten."""
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_locator(LogLocator(base=10.0, subs=tuple(range(1, 10))))
    axis.set_minor_formatter(NullFormatter())


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, what, ha="center", va="center", transform=ax.transAxes, color="#666")
    ax.set_xticks([])
    ax.set_yticks([])


def _ok(cells: Sequence[Mapping]) -> list[Mapping]:
    return [c for c in cells if c.get("status") == "ok"]


def _by_opt(cells: Sequence[Mapping]) -> dict[str, list[Mapping]]:
    out: dict[str, list[Mapping]] = {}
    for c in cells:
        out.setdefault(str(c["optimizer"]), []).append(c)
    return {k: out[k] for k in sorted(out)}


def _f(v) -> float:
    return math.nan if v is None else float(v)


def plot_error_time(ax, cells, steps, opts) -> None:
    any_data = False
    outage: dict[float, bool] = {}
    for opt, cs in _by_opt(_ok(cells)).items():
        series = [steps[str(c["cell_id"])] for c in cs if steps.get(str(c["cell_id"]))]
        if not series:
            continue
        # runs may end early (terminated on divergence): pad with NaN, median of the rest
        longest = max(series, key=len)
        n = len(longest)
        t = np.array([_f(r.get("t_s", r.get("frame"))) for r in longest])
        err = np.full((len(series), n), np.nan)
        for i, s in enumerate(series):
            err[i, : len(s)] = [_f(r.get("translation_m")) for r in s]
            for r in s:
                key = _f(r.get("t_s", r.get("frame")))
                outage[key] = outage.get(key, False) or not r.get("gnss_valid", True)
        col = color_of(opt, opts)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames stay NaN
            med = np.nanmedian(err, axis=0)
            lo, hi = np.nanmin(err, axis=0), np.nanmax(err, axis=0)
        ax.plot(t, med, color=col, lw=1.4, label=f"{opt} (n={len(series)})")
        if len(series) > 1:
            ax.fill_between(t, lo, hi, color=col, alpha=0.15, lw=0)
        any_data = True
    if not any_data:
        _no_data(ax, "no per-frame records (steps.jsonl)")
        return
    ts = np.array(sorted(outage))
    dt = float(np.median(np.diff(ts))) if len(ts) > 1 else 1.0
    first = True
    for tk in ts:
        if outage[tk]:
            ax.axvspan(tk - dt / 2, tk + dt / 2, color="#f5b041", alpha=0.25, lw=0,
                       label="GNSS outage" if first else None)  # fmt: skip
            first = False
    ax.set_yscale("log")
    _plain_log(ax.yaxis)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("translation error [m]")
    ax.legend(fontsize=7.5, loc="upper left")


def plot_tracks(ax, cells, read_track: TrackReader, opts) -> None:
    gt_drawn: set[str] = set()
    any_data = False
    for opt, cs in _by_opt(_ok(cells)).items():
        for c in cs:
            cid = str(c["cell_id"])
            est = read_track(cid, "est")
            if est is None or len(est) == 0:
                continue
            gt = read_track(cid, "gt")
            seed = str(c.get("seed"))
            if gt is not None and len(gt) and seed not in gt_drawn:
                ax.plot(gt[:, 0], gt[:, 1], color="k", lw=2.2, alpha=0.55,
                        label="true" if not gt_drawn else None)  # fmt: skip
                gt_drawn.add(seed)
            ax.plot(est[:, 0], est[:, 1], color=color_of(opt, opts), lw=1.1,
                    label=f"{opt} (seed {seed})")  # fmt: skip
            any_data = True
            break
    if not any_data:
        _no_data(ax, "no trajectory files")
        return
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7.5, loc="best")


def plot_ecdf(ax, cells, steps, opts) -> None:
    any_data = False
    for opt, cs in _by_opt(_ok(cells)).items():
        e = [_f(r.get("translation_m")) for c in cs for r in steps.get(str(c["cell_id"]), [])]
        e = np.sort(np.array([x for x in e if math.isfinite(x)]))
        if e.size == 0:
            continue
        y = np.arange(1, e.size + 1) / e.size
        ax.step(np.maximum(e, 1e-3), y, where="post", color=color_of(opt, opts), lw=1.4,
                label=f"{opt} ({e.size} frames)")  # fmt: skip
        any_data = True
    if not any_data:
        _no_data(ax, "no per-frame records (steps.jsonl)")
        return
    ax.axvline(0.5, color="#555", lw=0.8, ls="--")
    ax.set_xscale("log")
    _plain_log(ax.xaxis)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("per-frame translation error [m] (dashed: 0.5 m)")
    ax.set_ylabel("share of frames ≤ x")
    ax.legend(fontsize=7.5, loc="lower right")


def plot_accuracy_speed(ax, cells, opts) -> None:
    """The ranking metric against ms per frame: recall at 0.5 m / 5 deg for scored rows
    (rows written before the score: mean translation error)."""
    any_data = False
    scored = has_scores(cells)
    key = PRIMARY_METRIC if scored else "mean_translation_m"
    for opt, cs in _by_opt(_ok(cells)).items():
        pts = [((c.get("summary") or {}).get("ms_per_frame"),
                (c.get("summary") or {}).get(key)) for c in cs]  # fmt: skip
        pts = np.array([(_f(a), _f(b)) for a, b in pts], dtype=float).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1) & (pts[:, 0] > 0)]
        if len(pts) == 0:
            continue
        col = color_of(opt, opts)
        ax.scatter(pts[:, 0], pts[:, 1], s=10, color=col, alpha=0.45, lw=0)
        mx, my = pts.mean(axis=0)
        sx, sy = pts.std(axis=0, ddof=1) if len(pts) > 1 else (0.0, 0.0)
        ax.errorbar([mx], [my], xerr=[[min(sx, mx * 0.999)], [sx]], yerr=[[sy], [sy]],
                    fmt="o", ms=7, color=col, capsize=3, label=f"{opt} (n={len(pts)})")  # fmt: skip
        any_data = True
    if not any_data:
        _no_data(ax, "no timing / accuracy summaries")
        return
    ax.set_xscale("log")
    _plain_log(ax.xaxis)
    lo, hi = ax.get_xlim()
    if hi / lo < 2.5:  # under one 1-2-5 step: label the minor ticks too
        ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.tick_params(axis="x", which="minor", labelsize=7)
    ax.set_xlabel("ms per frame (log)")
    ax.set_ylabel("recall at 0.5 m / 5° (tracked frames)" if scored
                  else "mean translation error [m]")  # fmt: skip
    ax.legend(fontsize=7.5, loc="best")


def group_plots(
    gid: str,
    title: str,
    cells: Sequence[Mapping],
    steps: Mapping[str, Sequence[Mapping]],
    read_track: TrackReader,
    out_dir: Path,
) -> dict[str, str]:
    """Write the group's four PNGs into ``out_dir``; returns ``{kind: file name}``."""
    opts = sorted({str(c["optimizer"]) for c in cells})
    out: dict[str, str] = {}
    with matplotlib.rc_context(RC):
        for kind in KINDS:
            fig, ax = _new(f"{title}: " + {
                "error_time": "translation error over time",
                "tracks": "estimated vs true track (top-down)",
                "ecdf": "ECDF of per-frame translation error",
                "accuracy_speed": "accuracy vs time per frame",
            }[kind])  # fmt: skip
            if kind == "error_time":
                plot_error_time(ax, cells, steps, opts)
            elif kind == "tracks":
                plot_tracks(ax, cells, read_track, opts)
            elif kind == "ecdf":
                plot_ecdf(ax, cells, steps, opts)
            else:
                plot_accuracy_speed(ax, cells, opts)
            name = f"{gid}_{kind}.png"
            _save(fig, Path(out_dir) / name)
            out[kind] = name
    return out


#: Colours of the tracker modes in the per-seed plot's mode strip.
MODE_COLORS = {"bootstrap": "#4e79a7", "track": "#c7e9c0", "reinit": "#e15759"}
_SEED_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
                "#7f7f7f", "#bcbd22", "#17becf")  # fmt: skip


def _runs(frames: np.ndarray, flags: Sequence[object]) -> list[tuple[object, float, float]]:
    """Consecutive runs of equal ``flags``: ``(flag, first frame - 0.5, length)``."""
    out: list[tuple[object, float, float]] = []
    for f, v in zip(frames, flags, strict=True):
        if out and out[-1][0] == v and out[-1][1] + out[-1][2] == f - 0.5:
            out[-1] = (v, out[-1][1], out[-1][2] + 1.0)
        else:
            out.append((v, float(f) - 0.5, 1.0))
    return out


def seed_plot(title: str, seeds: Sequence[tuple[str, Sequence[Mapping]]], path: Path) -> None:
    """Write one tracker's per-seed translation error against frame to ``path`` (PNG).

    Args:
        title: the figure title.
        seeds: ``(seed label, per-frame records)`` per seed; records carry ``frame``,
            ``translation_m``, ``gnss_valid`` and ``mode``.
        path: the PNG to write.

    Top: one line per seed (log y), frames without valid GNSS in any seed shaded. Bottom:
    one strip per seed coloured by mode (bootstrap / track / reinit).
    """
    with matplotlib.rc_context(RC):
        fig = Figure(figsize=(6.4, 4.4), layout="constrained")
        ax, strip = fig.subplots(
            2, 1, sharex=True, height_ratios=(4, max(1, len(seeds)) * 0.35 + 0.4)
        )
        ax.set_title(title, fontsize=10)
        outage: dict[float, bool] = {}
        drawn = False
        for i, (label, recs) in enumerate(seeds):
            fr = np.array([_f(r.get("frame", k)) for k, r in enumerate(recs)])
            err = np.array([_f(r.get("translation_m")) for r in recs])
            if fr.size == 0:
                continue
            ax.plot(fr, np.maximum(err, 1e-3), color=_SEED_COLORS[i % len(_SEED_COLORS)],
                    lw=1.2, label=f"seed {label}")  # fmt: skip
            drawn = True
            for f, r in zip(fr, recs, strict=True):
                outage[f] = outage.get(f, False) or not r.get("gnss_valid", True)
            for mode, x0, w in _runs(fr, [str(r.get("mode", "?")) for r in recs]):
                strip.broken_barh(
                    [(x0, w)], (i - 0.4, 0.8), color=MODE_COLORS.get(str(mode), "#bbb"), lw=0
                )
        if not drawn:
            _no_data(ax, "no per-frame records (steps.jsonl)")
            _no_data(strip, "")
        else:
            first = True
            frames = np.array(sorted(outage))
            for flag, x0, w in _runs(frames, [outage[f] for f in frames]):
                if flag:
                    ax.axvspan(x0, x0 + w, color="#f5b041", alpha=0.25, lw=0,
                               label="no valid GNSS" if first else None)  # fmt: skip
                    first = False
            ax.set_yscale("log")
            _plain_log(ax.yaxis)
            ax.set_ylabel("translation error [m]")
            ax.legend(fontsize=7.5, loc="upper left", ncols=2)
            strip.set_yticks(range(len(seeds)), [f"seed {s}" for s, _ in seeds], fontsize=7)
            strip.set_ylim(len(seeds) - 0.5, -0.5)
            strip.grid(False)
            strip.set_xlabel("frame")
            from matplotlib.patches import Patch

            strip.legend(handles=[Patch(color=c, label=m) for m, c in MODE_COLORS.items()],
                         fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))  # fmt: skip
        _save(fig, Path(path))


def anytime_plot(
    title: str, points: Mapping[str, Sequence[tuple[float, float, int]]], metric: str, path: Path
) -> None:
    """Write the metric against the evaluation budget, one line per tracker (log x).

    Args:
        title: the figure title.
        points: per tracker, ``(budget, mean metric over seeds, seeds)`` ascending.
        metric: the y label (the metric's name).
        path: the PNG to write.
    """
    opts = sorted(points)
    with matplotlib.rc_context(RC):
        fig, ax = _new(title)
        for t in opts:
            pts = np.array([(b, m) for b, m, _ in points[t]], dtype=float).reshape(-1, 2)
            ax.plot(pts[:, 0], pts[:, 1], marker="o", ms=4, lw=1.4, color=color_of(t, opts),
                    label=t)  # fmt: skip
        ax.set_xscale("log")
        _plain_log(ax.xaxis)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("evaluation budget per frame (tracker.budget, log)")
        ax.set_ylabel(f"{metric} (mean over seeds)")
        ax.legend(fontsize=7.5, loc="lower right")
        _save(fig, Path(path))
