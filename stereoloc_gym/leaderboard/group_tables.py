"""The tracking tables of a leaderboard: per group, the paper-shaped tables, the overview;
as Markdown and HTML.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Sequence

from stereoloc_gym.core.scoring import PRIMARY_METRIC
from stereoloc_gym.leaderboard.stats import (
    ALPHA,
    SELF_MAP_NOTE,
    Comparison,
    Group,
    OptStats,
    _num,
    compare_to_best,
    group_cells,
    has_scores,
    min_paired_p,
    optimizer_stats,
    table_tags,
)
from stereoloc_gym.leaderboard.tables import Table, first_line, fmt

#: Marker of a significant difference (Holm-corrected p < ALPHA).
MARK = "†"


#: Titles of the paper-style tables, by table tag.
PAPER_TABLES: dict[str, str] = {
    "table1": "Table 1 — calibration of vehicle_T_camera: PSO vs GA vs SA (pruned depth)",
    "table2": "Table 2 — pruned vs unpruned depth cost",
    "table3": "Table 3 — MPML vs PF vs APF",
    "table4": "Table 4 — missing GPS (b = k = 5)",
    "table5": "Table 5 — MPML vs SPSL",
    "table6": "Table 6 — MPML vs SPSL",
    "ablation": "Ablations — what decides MPML vs PF (PF and APF without odometry; the "
    "paper-faithful MPML with the odometry anchor; MPML's swarm size and budget)",
    "tracking_calib": "What a calibration error costs the tracker (true vs calibrated "
    "vehicle_T_camera)",
}


#: The seed paper's reported 7-dim feature-space errors (mean ± spread, as printed), by
#: table tag and optimizer. Only numbers known for certain are listed.
PAPER_NUMBERS: dict[str, dict[str, str]] = {
    "table1": {"pso": "0.62 ± 0.08", "ga": "1.52 ± 0.6", "sa": "1.32 ± 0.5"},
}


def fmt_pm(o: OptStats, key: str, digits: int = 3) -> str:
    m, s = o.mean(key), o.std(key)
    if not math.isfinite(m):
        return "—"
    return f"{m:.{digits}f}" if not math.isfinite(s) else f"{m:.{digits}f} ± {s:.{digits}f}"


def fmt_p(p: float) -> str:
    return f"{p:.2g}" if p < 0.001 else f"{p:.3f}"


MAIN_HEADER = [
    "rank", "tracker", "seeds", "recall 0.5 m / 5° (95 % CI)", "recall 0.25 m / 2°",
    "recall 2 m / 10°", "capped mean m (95 % CI)", "median m", "RMSE m", "rot. deg",
    "success", "div. / km", "drift % · °/100 m", "bootstrap m", "ms / frame",
    "evals / frame", "p vs best (Holm)",
]  # fmt: skip

#: The header of groups whose rows predate the benchmark score (ranked by mean error).
LEGACY_HEADER = [
    "rank", "optimizer", "seeds", "mean trans. m", "RMSE m", "rot. deg", "feature-space",
    "outage trans. m", "diverged", "ms / frame", "evals / frame", "p vs best (Holm)",
]  # fmt: skip


def fmt_ci(o: OptStats, key: str, digits: int = 3, pct: bool = False) -> str:
    """``mean (low–high)`` (the bootstrap interval over seeds), as % when ``pct``."""
    m = o.mean(key)
    if not math.isfinite(m):
        return "—"
    k = 100.0 if pct else 1.0
    d = 1 if pct else digits
    lo, hi = o.interval(key)
    text = f"{m * k:.{d}f}"
    if math.isfinite(lo):
        text += f" ({lo * k:.{d}f}–{hi * k:.{d}f})"
    return text + (" %" if pct else "")


def _pct(o: OptStats, key: str) -> str:
    m = o.mean(key)
    return "—" if not math.isfinite(m) else f"{100.0 * m:.1f} %"


def _evals(o: OptStats) -> str:
    v = o.values.get("evaluations_per_frame", [])
    if v and not any(math.isfinite(x) for x in v):
        return "n/a"  # a tracker that evaluates no cost
    return fmt_pm(o, "evaluations_per_frame", 0)


def _pcol(rank: int, comps: dict[str, Comparison], c: Comparison | None) -> str:
    if rank == 1:
        return "best" if comps else "—"
    if c is None:
        return "—"
    return fmt_p(c.p_holm) + (f" {MARK}" if c.significant else "")


def group_table(g: Group) -> Table:
    """A group's ranked table with failed rows and the significance column."""
    ranked = optimizer_stats(g.cells)
    comps = compare_to_best(ranked)
    scored = has_scores(g.cells)
    header = MAIN_HEADER if scored else LEGACY_HEADER
    rows, classes = [], []
    rank = 0
    for o in ranked:
        if o.n:
            rank += 1
            pcol = _pcol(rank, comps, comps.get(o.optimizer))
            name = o.optimizer  # the page marks baselines (row["baseline"])
            if scored:
                drift_t, drift_r = (
                    o.mean("drift_translation_pct"),
                    o.mean("drift_rotation_deg_per_100m"),
                )
                drift = "—" if not math.isfinite(drift_t) else f"{drift_t:.1f} · {drift_r:.2f}"
                succ = o.values["success"]
                rows.append([
                    str(rank), name, str(o.n), fmt_ci(o, PRIMARY_METRIC, pct=True),
                    _pct(o, "recall_0.25m_2deg"), _pct(o, "recall_2m_10deg"),
                    fmt_ci(o, "capped_mean_translation_m"),
                    fmt(o.mean("capped_median_translation_m")),
                    fmt(o.mean("capped_rmse_translation_m")),
                    fmt(o.mean("mean_rotation_deg_tracked")),
                    f"{sum(x > 0.5 for x in succ)}/{len(succ)}",
                    fmt(o.mean("divergences_per_km"), 1), drift,
                    fmt(o.mean("mean_translation_m_bootstrap")),
                    fmt_pm(o, "ms_per_frame", 1), _evals(o), pcol,
                ])  # fmt: skip
            else:
                div = o.values["diverged"]
                rows.append([
                    str(rank), name, str(o.n), fmt_pm(o, "mean_translation_m"),
                    fmt_pm(o, "rmse_translation_m"), fmt_pm(o, "mean_rotation_deg"),
                    fmt_pm(o, "mean_feature_space"), fmt_pm(o, "mean_translation_m_outage"),
                    f"{sum(div):.0f}/{len(div)}", fmt_pm(o, "ms_per_frame", 1),
                    _evals(o), pcol,
                ])  # fmt: skip
            classes.append("best" if rank == 1 else "")
        for f in o.failed:
            status = f.get("status", "?")
            what = "failed" if status == "failed" else f"{status}, no summary"
            rows.append(["—", o.optimizer, f"seed {f.get('seed')}",
                         f"{what}: {first_line(f.get('error'))}"]
                        + [""] * (len(header) - 4))  # fmt: skip
            classes.append("failed")
    notes = [_scoring_note(g) if scored else _legacy_note(), _significance_note(ranked, comps)]
    missed = _missed_note(ranked)
    if missed:
        notes.insert(1, missed)
    if g.map_note:
        notes.insert(0, f"Map: {g.map_note}.")
    return Table(header, rows, classes, [n for n in notes if n])


def _scoring_note(g: Group) -> str:
    caps = sorted({_num((c.get("summary") or {}).get("divergence_m")) for c in g.cells
                   if c.get("status") == "ok"} - {math.nan})  # fmt: skip
    cap = "/".join(f"{c:g}" for c in caps if math.isfinite(c)) or "divergence_m"
    return (
        "Scoring: every scheduled frame is scored; a divergence does not end an episode "
        "(the tracker is not told and may recover). Headline columns are over tracked "
        "(depth-only) frames; bootstrap and re-initialisation frames, whose pose comes "
        'from the GNSS Kalman filter, are in "bootstrap m". Translation errors enter '
        f"the means, median and RMSE capped at {cap} m; a frame the tracker could not "
        "play (it raised, or its pose left the map) counts as a miss at the cap. Recall: "
        "share of tracked frames within both thresholds; ranked by recall at 0.5 m / 5° "
        "(bounded, and it needs position and heading both), ties by capped mean. success: "
        "episodes with no tracked frame above the cap; div. / km: onsets of divergence "
        "per km driven; drift: KITTI-style relative error over 25, 50 and 100 m "
        "segments of the tracked stretch (translation %, rotation ° per 100 m). "
        "Intervals: 95 % percentile bootstrap over seeds of the mean."
    )


def _legacy_note() -> str:
    return (
        "These rows were written before the benchmark score existed (no recall fields): "
        "ranked by the mean translation error over the played frames, as then."
    )


def _missed_note(ranked: list[OptStats]) -> str:
    parts = []
    for o in ranked:
        m = [x for x in o.values.get("frames_missed", []) if math.isfinite(x)]
        if m and sum(m) > 0:
            parts.append(f"{o.optimizer} {sum(m):.0f} in {sum(x > 0 for x in m)} episodes")
    if not parts:
        return ""
    return "Frames missed (the tracker stopped; counted at the cap): " + "; ".join(parts) + "."


def _significance_note(ranked: list[OptStats], comps: dict[str, Comparison]) -> str:
    if not comps:
        return "Only one tracker has results here: nothing to compare."
    best = ranked[0]
    m = len(comps)
    metric = "recall at 0.5 m / 5°" if best.primary_key == PRIMARY_METRIC else "mean error"
    text = (
        f"p vs best: two-sided paired sign-flip permutation test of {best.optimizer} "
        f"(best) against each other tracker on the per-seed {metric}, paired by seed, "
        f"Holm-Bonferroni corrected over the {m} comparison{'s' if m > 1 else ''}; "
        f"{MARK} marks a significant difference at α = {ALPHA}."
    )
    small = [c for c in comps.values() if c.n_too_small]
    if small:
        n = min(c.pairs for c in small)
        text += (
            f" With {n} paired seeds the smallest p this test can give is 2 / 2^{n} = "
            f"{min_paired_p(n):.3g}, above α: no difference can be shown here whatever the "
            "errors; run more seeds (6 or more)."
        )
    return text


def paper_table(tag: str, cells: Sequence[dict]) -> Table:
    """A paper-style table of the cells tagged ``tag``: per (group, optimizer) the mean
    and variance over seeds of the 7-dim feature-space error beside translation and
    rotation errors and the cost per frame (mean ± std), with the paper's number where
    known."""
    paper = PAPER_NUMBERS.get(tag, {})
    header = ["group", "dataset", "optimizer", "seeds", "feature-space mean",
              "feature-space var.", "trans. m", "rot. deg", "ms / frame",
              "evals / frame"]  # fmt: skip
    if paper:
        header.append("paper (feature-space)")
    rows, classes = [], []
    self_maps = False
    for g in group_cells([c for c in cells if tag in table_tags(c)]):
        name = g.title
        dataset = g.dataset or "—"
        if g.map_note == SELF_MAP_NOTE:
            self_maps = True
            dataset += " (self-map)"
        for o in optimizer_stats(g.cells):
            if o.n:
                row = [
                    name, dataset, o.optimizer, str(o.n),
                    fmt(o.mean("mean_feature_space")), fmt(o.var("mean_feature_space"), 4),
                    fmt_pm(o, "mean_translation_m"), fmt_pm(o, "mean_rotation_deg"),
                    fmt_pm(o, "ms_per_frame", 1), fmt_pm(o, "evaluations_per_frame", 0),
                ]  # fmt: skip
                if paper:
                    row.append(paper.get(o.optimizer, ""))
                rows.append(row)
                classes.append("")
            for f in o.failed:
                row = [name, dataset, o.optimizer, f"seed {f.get('seed')}",
                       f"failed: {first_line(f.get('error'))}"]  # fmt: skip
                rows.append(row + [""] * (len(header) - len(row)))
                classes.append("failed")
    notes = ["Mean and variance (ddof 1) over seeds (trials) of each run's mean 7-dim "
             "feature-space error; the other columns mean ± std over seeds. Each group's "
             "settings are under its own table above."]  # fmt: skip
    if self_maps:
        notes.append(f"(self-map): {SELF_MAP_NOTE}; it holds the frames' own matching "
                     "errors, so its errors are optimistic.")  # fmt: skip
    if paper:
        notes.append("paper: the seed paper's reported numbers, quoted for reference.")
    return Table(header, rows, classes, notes, left=(2, 0, 1))


def overview_table(groups: Sequence[Group]) -> Table:
    """One line per group: its best tracker by the group's ranking metric."""
    rows, classes = [], []
    for g in groups:
        ranked = optimizer_stats(g.cells)
        n_ok = sum(o.n for o in ranked)
        n_failed = sum(len(o.failed) for o in ranked)
        best = ranked[0] if ranked and ranked[0].n else None
        if best is None:
            score = "—"
        elif best.primary_key == PRIMARY_METRIC:
            score = f"recall {fmt_ci(best, PRIMARY_METRIC, pct=True)}"
        else:
            score = f"mean {fmt_pm(best, 'mean_translation_m')} m"
        rows.append([g.title, g.subtitle or "default", best.optimizer if best else "—",
                     score, str(n_ok), str(n_failed)])  # fmt: skip
        classes.append("")
    return Table(["group", "setting", "best", "best's score", "ok cells", "failed cells"],
                 rows, classes, [], left=(0, 1, 2))  # fmt: skip


_MD_ENTITIES = {"&": "&amp;", "<": "&lt;", ">": "&gt;"}
#: A ``_`` between two letters or digits can neither open nor close emphasis.
_MD_LONE_UNDERSCORE = re.compile(r"(?<![A-Za-z0-9])_|_(?![A-Za-z0-9])")


def _md_cell(s: str) -> str:
    """``s`` as literal Markdown text in one table cell or line: ``&``, ``<`` and ``>`` as
    entities (no raw HTML), ``\\``, ``|``, backticks, ``*``, ``~``, ``[``, ``]`` and every
    ``_`` that could delimit emphasis backslash-escaped, line breaks as spaces."""
    s = str(s).replace("\\", "\\\\")
    s = "".join(_MD_ENTITIES.get(ch, ch) for ch in s)
    s = re.sub(r"([|`*~\[\]])", r"\\\1", s)
    s = _MD_LONE_UNDERSCORE.sub(r"\\_", s)
    return s.replace("\r", " ").replace("\n", " ")


def table_md(t: Table) -> str:
    lines = ["| " + " | ".join(t.header) + " |", "|" + "---|" * len(t.header)]
    lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in t.rows]
    out = "\n".join(lines) + "\n"
    if t.notes:
        out += "\n" + "\n\n".join(t.notes) + "\n"
    return out


def table_html(t: Table) -> str:
    e = html.escape
    out = ["<table>", "<thead><tr>" + "".join(f"<th>{e(h)}</th>" for h in t.header)
           + "</tr></thead>", "<tbody>"]  # fmt: skip

    def td(i: int, c: str, span: int = 1) -> str:
        cls = ("l b" if i == t.left[0] else "l") if i in t.left else ""
        attrs = (f' class="{cls}"' if cls else "") + (f' colspan="{span}"' if span > 1 else "")
        return f"<td{attrs}>{e(c)}</td>"

    for r, cls in zip(t.rows, t.classes, strict=True):
        attr = f' class="{cls}"' if cls else ""
        k = max(i for i, c in enumerate(r) if c) if any(r) else 0
        if cls == "failed" and k < len(r) - 1:
            cells = "".join(td(i, c) for i, c in enumerate(r[:k])) + td(k, r[k], len(r) - k)
        else:
            cells = "".join(td(i, c) for i, c in enumerate(r))
        out.append(f"<tr{attr}>{cells}</tr>")
    out.append("</tbody></table>")
    out += [f'<p class="note">{e(n)}</p>' for n in t.notes]
    return "\n".join(out) + "\n"
