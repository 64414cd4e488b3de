"""The tracking tables of a leaderboard: per group, the paper-shaped tables, the overview;
as Markdown and HTML.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Sequence

from stereoloc_gym.leaderboard.stats import (
    ALPHA,
    Comparison,
    Group,
    OptStats,
    compare_to_best,
    group_cells,
    optimizer_stats,
    table_tags,
)
from stereoloc_gym.leaderboard.tables import Table, first_line, fmt

#: Significance level of the comparisons against the best optimizer.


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
    "rank", "optimizer", "seeds", "mean trans. m", "RMSE m", "rot. deg", "feature-space",
    "outage trans. m", "diverged", "ms / frame", "evals / frame", "p vs best (Holm)",
]  # fmt: skip


def group_table(g: Group) -> Table:
    """A group's ranked table with failed rows and the significance column."""
    ranked = optimizer_stats(g.cells)
    comps = compare_to_best(ranked)
    rows, classes = [], []
    rank = 0
    for o in ranked:
        if o.n:
            rank += 1
            c = comps.get(o.optimizer)
            if rank == 1:
                pcol = "best" if comps else "—"
            elif c is None:
                pcol = "—"
            elif c.n_too_small:
                pcol = f"{fmt_p(c.p_holm)} (n too small)"
            else:
                pcol = fmt_p(c.p_holm) + (f" {MARK}" if c.significant else "")
            div = o.values["diverged"]
            rows.append([
                str(rank), o.optimizer, str(o.n), fmt_pm(o, "mean_translation_m"),
                fmt_pm(o, "rmse_translation_m"), fmt_pm(o, "mean_rotation_deg"),
                fmt_pm(o, "mean_feature_space"), fmt_pm(o, "mean_translation_m_outage"),
                f"{sum(div):.0f}/{len(div)}", fmt_pm(o, "ms_per_frame", 1),
                fmt_pm(o, "evaluations_per_frame", 0), pcol,
            ])  # fmt: skip
            classes.append("best" if rank == 1 else "")
        for f in o.failed:
            status = f.get("status", "?")
            what = "failed" if status == "failed" else f"{status}, no summary"
            rows.append(["—", o.optimizer, f"seed {f.get('seed')}",
                         f"{what}: {first_line(f.get('error'))}"] + [""] * 8)  # fmt: skip
            classes.append("failed")
    notes = [_significance_note(ranked, comps)]
    return Table(MAIN_HEADER, rows, classes, [n for n in notes if n])


def _significance_note(ranked: list[OptStats], comps: dict[str, Comparison]) -> str:
    if not comps:
        return "Only one optimizer has results here: nothing to compare."
    best = ranked[0]
    m = len(comps)
    text = (
        f"p vs best: two-sided Mann-Whitney U test of {best.optimizer} (best) against each "
        f"other optimizer on the per-seed mean translation error, Holm-Bonferroni corrected "
        f"over the {m} comparison{'s' if m > 1 else ''}; {MARK} marks a significant "
        f"difference at α = {ALPHA}."
    )
    small = sorted(c.optimizer for c in comps.values() if c.n_too_small)
    if small:
        text += (
            f" n too small ({', '.join(small)}): with these seed counts the smallest p the "
            f"exact test can give, 2 / C(n₁ + n₂, n₁), is above α, so no difference can be "
            f"shown whatever the errors; run more seeds."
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
    for g in group_cells([c for c in cells if tag in table_tags(c)]):
        name = g.title
        for o in optimizer_stats(g.cells):
            if o.n:
                row = [
                    name, g.dataset or "—", o.optimizer, str(o.n),
                    fmt(o.mean("mean_feature_space")), fmt(o.var("mean_feature_space"), 4),
                    fmt_pm(o, "mean_translation_m"), fmt_pm(o, "mean_rotation_deg"),
                    fmt_pm(o, "ms_per_frame", 1), fmt_pm(o, "evaluations_per_frame", 0),
                ]  # fmt: skip
                if paper:
                    row.append(paper.get(o.optimizer, ""))
                rows.append(row)
                classes.append("")
            for f in o.failed:
                row = [name, g.dataset or "—", o.optimizer, f"seed {f.get('seed')}",
                       f"failed: {first_line(f.get('error'))}"]  # fmt: skip
                rows.append(row + [""] * (len(header) - len(row)))
                classes.append("failed")
    notes = ["Mean and variance (ddof 1) over seeds (trials) of each run's mean 7-dim "
             "feature-space error; the other columns mean ± std over seeds. Each group's "
             "settings are under its own table above."]  # fmt: skip
    if paper:
        notes.append("paper: the seed paper's reported numbers, quoted for reference.")
    return Table(header, rows, classes, notes, left=(2, 0, 1))


def overview_table(groups: Sequence[Group]) -> Table:
    rows, classes = [], []
    for g in groups:
        ranked = optimizer_stats(g.cells)
        n_ok = sum(o.n for o in ranked)
        n_failed = sum(len(o.failed) for o in ranked)
        best = ranked[0] if ranked and ranked[0].n else None
        rows.append([g.title, g.subtitle or "default", best.optimizer if best else "—",
                     fmt_pm(best, "mean_translation_m") if best else "—",
                     str(n_ok), str(n_failed)])  # fmt: skip
        classes.append("")
    return Table(["group", "setting", "best", "mean trans. m", "ok cells", "failed cells"],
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

