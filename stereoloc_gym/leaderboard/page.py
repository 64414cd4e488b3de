"""The leaderboard page: README.md and index.html, with provenance and failed cells.

The HTML tables scroll inside their own containers and sort by a click on a header
(:mod:`stereoloc_gym.leaderboard.html_tables`); each tracker's name links to its
drill-down page (:mod:`stereoloc_gym.leaderboard.cells`); every table has its CSV and
LaTeX under ``tables/``.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from urllib.parse import quote

from stereoloc_gym.leaderboard.group_tables import (
    PAPER_TABLES,
    _md_cell,
    overview_table,
    table_md,
)
from stereoloc_gym.leaderboard.html_tables import CSS, SORT_SCRIPT, table_html
from stereoloc_gym.leaderboard.provenance import provenance_section
from stereoloc_gym.leaderboard.stats import Group, _num, _seed_key
from stereoloc_gym.leaderboard.summary import PRIMARY
from stereoloc_gym.leaderboard.tables import Table, first_line

#: How the groups are ranked, said at the top of both pages.
RANKING_TEXT = (
    "Every scheduled frame of an episode is scored: a divergence does not end it, and "
    "frames a tracker could not play count as misses at the cap. Within each group the "
    "trackers are ranked by recall at 0.5 m / 5° (the share of tracked, depth-only frames "
    "within both), the mean over seeds with its 95 % bootstrap interval, and compared "
    "with the best by a paired test over seeds; each table's notes give the rules in full "
    "(groups of rows written before these scores rank by mean translation error)."
)


def commands(suites: Sequence[str], groups: dict[str, list[str]] | None = None) -> list[str]:
    """The commands that make this page from scratch, per suite (``quick`` if unknown).

    ``groups``: per suite, the bench groups the results hold when they are only part of
    the suite (each becomes a ``--group`` option). The page of the ``quick`` suite goes
    to ``leaderboard``, any other suite's to ``leaderboard/<suite>``.
    """
    lines = []
    for s in suites or ["quick"]:
        only = "".join(f" --group {g}" for g in (groups or {}).get(s, []))
        out = "leaderboard" if s == "quick" else f"leaderboard/{s}"
        lines.append(f"stereoloc bench --suite {s}{only} --workers 2")
        lines.append(f"stereoloc leaderboard runs/{s}/results.jsonl --out {out}")
    return lines


def _partial_groups(rows: Sequence[dict]) -> dict[str, list[str]]:
    """Per shipped suite whose groups the rows cover only in part: the groups present."""
    from stereoloc_gym.bench.suites import SuiteError, load_suite

    out: dict[str, list[str]] = {}
    for name in sorted({str(r.get("suite")) for r in rows if r.get("suite")}):
        present = sorted({str(r.get("group")) for r in rows if r.get("suite") == name})
        try:
            every = {g.name for g in load_suite(name).groups}
        except (SuiteError, OSError):
            continue
        if set(present) < every:
            out[name] = present
    return out


def _provenance(rows: Sequence[dict]) -> dict[str, list[str]]:
    suites = sorted({str(r.get("suite")) for r in rows if r.get("suite") is not None})
    seeds = sorted({r.get("seed") for r in rows if r.get("seed") is not None},
                   key=lambda s: _seed_key({"seed": s}))  # fmt: skip
    walls = [_num(r.get("wall_time_s")) for r in rows]
    versions: dict[str, set[str]] = {}
    for r in rows:
        for k, v in (r.get("versions") or {}).items():
            versions.setdefault(str(k), set()).add(str(v))
    return {
        "suites": suites,
        "seeds": [str(s) for s in seeds],
        "versions": [f"{k} {' / '.join(sorted(v))}" for k, v in sorted(versions.items())],
        "wall": [f"{sum(w for w in walls if math.isfinite(w)):.1f}"],
    }


def _failed_cells(rows: Sequence[dict]) -> list[dict]:
    return sorted((r for r in rows if r.get("status") != "ok"), key=lambda r: str(r["cell_id"]))


@dataclass
class _Sweep:
    """A budget sweep as the page shows it: its title, table and plot file."""

    title: str
    key: str
    table: Table
    plot: str | None


@dataclass
class _Page:
    rows: list[dict]
    groups: list[Group]
    tables: dict[str, Table]
    paper: dict[str, list[tuple[str, Table]]]
    plots: dict[str, dict[str, str]]
    calibration: Table | None = None
    partial: dict[str, list[str]] = field(default_factory=dict)
    #: per group id, per tracker: its drill-down page (relative href)
    cells: dict[str, dict[str, str]] = field(default_factory=dict)
    #: per table key (group id, ``overview``, ...): its ``(format, href)`` files
    files: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    #: the cross-scenario summary: mean-rank table, win matrix (absent: no scores)
    summary: tuple[Table, Table] | None = None
    sweeps: list[_Sweep] = field(default_factory=list)
    #: the suites' notes (Markdown), shown after the overview
    notes: str = ""
    #: per shipped suite, the groups it no longer has, whose rows are left out
    retired: dict[str, list[str]] = field(default_factory=dict)


def retired_text(retired: dict[str, list[str]]) -> str:
    """One sentence naming the groups left out because their suite no longer has them
    (empty if none)."""
    if not retired:
        return ""
    parts = [f"suite `{s}` no longer has {', '.join(f'`{g}`' for g in gs)}"
             for s, gs in sorted(retired.items())]  # fmt: skip
    return ("Left out: the rows of groups that their shipped suite no longer has ("
            + "; ".join(parts) + "); the results file keeps them.")


def paper_key(tag: str, i: int, n: int) -> str:
    """The file key of part ``i`` of ``n`` of a paper-style table."""
    return tag if n == 1 else f"{tag}-{i + 1}"


def _md_link(text: str, href: str) -> str:
    return f"[{_md_cell(text)}]({quote(href)})"


def _md_files(p: _Page, key: str) -> str | None:
    files = p.files.get(key)
    if not files:
        return None
    return "This table as " + ", ".join(_md_link(x, h) for x, h in files) + ".\n"


def _baselines(g: Group) -> set[str]:
    return {str(c.get("optimizer")) for c in g.cells if c.get("baseline")}


def _md_group_links(p: _Page, g: Group) -> str | None:
    links = p.cells.get(g.gid) or {}
    if not links:
        return None
    base = _baselines(g)
    items = [_md_link(t, h) + (" (baseline)" if t in base else "") for t, h in links.items()]
    return "Per-seed curves, trajectory files and results rows: " + ", ".join(items) + ".\n"


def _summary_intro() -> str:
    return (
        f"Over the groups by {PRIMARY} (the share of tracked frames within 0.5 m and 5 deg, "
        "higher is better), each tracker's mean over seeds."
    )


def render_readme(p: _Page) -> str:
    prov = _provenance(p.rows)
    n_failed = len(_failed_cells(p.rows))
    out: list[str | None] = [
        "# StereoLoc leaderboard\n",
        f"{len(p.rows)} benchmark cells ({len(p.rows) - n_failed} ok, {n_failed} failed) in "
        f"{len(p.groups)} groups (scenario × table tag × overrides). {RANKING_TEXT} The "
        "plots are in [index.html](index.html).\n",
    ]
    if p.retired:
        out.append(retired_text(p.retired) + "\n")
    if p.groups:  # a page of calibration cells alone has no tracking groups
        out += ["## Overview\n", table_md(overview_table(p.groups))]
        out.append(_md_files(p, "overview"))
    if p.notes:
        out += ["## What the numbers say\n", p.notes + "\n"]
    if p.summary is not None:
        out += ["## Across scenarios\n", _summary_intro() + "\n", "Mean rank:\n"]
        out += [table_md(p.summary[0]), _md_files(p, "summary-rank"), "Wins:\n"]
        out += [table_md(p.summary[1]), _md_files(p, "summary-wins")]
    for g in p.groups:
        out.append(f"## {_md_cell(g.title)}\n")
        if g.subtitle:
            out.append(f"{_md_cell(g.subtitle[0].upper() + g.subtitle[1:])}.\n")
        out.append(table_md(p.tables[g.gid]))
        out.append(_md_files(p, g.gid))
        out.append(_md_group_links(p, g))
    if p.sweeps:
        out.append("## Anytime: the primary metric against the budget\n")
        for s in p.sweeps:
            out += [f"### {_md_cell(s.title)}\n", table_md(s.table), _md_files(p, s.key)]
    if p.calibration is not None:
        out.append("## Calibration of vehicle_T_camera\n")
        out.append(table_md(p.calibration))
        out.append(_md_files(p, "calibration"))
    if p.paper:
        out.append("## Paper-style tables\n")
        out.append(_paper_reference() + "\n")
        for tag, parts in p.paper.items():
            out.append(f"### {PAPER_TABLES.get(tag, tag)}\n")
            for i, (sub, t) in enumerate(parts):
                if sub:
                    out.append(f"{sub}\n")
                out.append(table_md(t))
                out.append(_md_files(p, paper_key(tag, i, len(parts))))
    failed = _failed_cells(p.rows)
    out.append("## Failed cells\n")
    if failed:
        out += [
            f"- {_md_code(str(r['cell_id']))} ({_md_cell(str(r.get('scenario')))}, "
            f"{_md_cell(str(r.get('optimizer')))}, seed {_md_cell(str(r.get('seed')))}): "
            f"{_md_cell(first_line(r.get('error')))}"
            for r in failed
        ]
        out.append("")
    else:
        out.append("None.\n")
    out.append("## How this was made\n")
    cmds = commands(prov["suites"], p.partial)
    out.append("```sh\n" + "\n".join(cmds) + "\n```\n")
    out.append(_WORKERS_NOTE + "\n")
    out.append(f"- suites: {_md_cell(', '.join(prov['suites']) or '—')}")
    out.append(f"- seeds: {_md_cell(', '.join(prov['seeds']) or '—')}")
    out.append(f"- versions: {_md_cell('; '.join(prov['versions']) or '—')}")
    out.append(f"- total cell wall time: {prov['wall'][0]} s\n")
    out.append(provenance_section(p.rows)[0])
    return "\n".join(x for x in out if x is not None)


def _md_code(s: str) -> str:
    """``s`` as a Markdown code span; angle brackets and ampersands escaped as entities
    would show literally inside one, so a name holding them is escaped text instead."""
    if any(ch in s for ch in "<>&`"):
        return _md_cell(s)
    return f"`{s}`"


_WORKERS_NOTE = (
    "`--workers` sets only how many cells run at once; a cell's numbers depend on its "
    "scenario, overrides, optimizer and seed (ms per frame also on the machine and load)."
)


def _paper_reference() -> str:
    return (
        "For reference, the seed paper's Table 1 reports the 7-dim feature-space error of "
        "PSO 0.62 ± 0.08, GA 1.52 ± 0.6 and SA 1.32 ± 0.5 (its own setting, not this "
        "benchmark's)."
    )


_CAPTIONS = {
    "error_time": "Translation error over time (median over seeds, band: min–max); "
    "shaded: GNSS outage.",
    "tracks": "Estimated vs true track, top-down (one seed per optimizer).",
    "ecdf": "ECDF of per-frame translation errors (all seeds pooled).",
    "accuracy_speed": "Recall at 0.5 m / 5° (older rows: mean translation error) against "
    "ms per frame (large: mean, small: seeds, bars: std).",
}


def _group_table_html(p: _Page, g: Group) -> str:
    t = p.tables[g.gid]
    col = t.left[0] if t.left else 0
    links = p.cells.get(g.gid) or {}
    base = _baselines(g)
    names = [r[col] if col < len(r) else "" for r in t.rows]
    return table_html(
        t,
        label=f"{g.title}: ranked trackers",
        links=[links.get(n) for n in names],
        baseline=[n in base for n in names],
        files=p.files.get(g.gid, ()),
    )


def _notes_html(md: str) -> str:
    """The notes' paragraphs and ``- `` lists as HTML (text escaped, no other markup)."""
    out = []
    for block in md.strip().split("\n\n"):
        lines = block.splitlines()
        if lines and all(ln.startswith(("- ", "  ")) for ln in lines):
            items, cur = [], []
            for ln in lines:
                if ln.startswith("- ") and cur:
                    items.append(" ".join(cur))
                    cur = []
                cur.append(ln[2:].strip())
            items.append(" ".join(cur))
            out.append("<ul>" + "".join(f"<li>{html.escape(i)}</li>" for i in items) + "</ul>")
        else:
            out.append(f"<p>{html.escape(' '.join(ln.strip() for ln in lines))}</p>")
    return "\n".join(out)


def render_html(p: _Page) -> str:
    e = html.escape
    prov = _provenance(p.rows)
    failed = _failed_cells(p.rows)
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>StereoLoc leaderboard</title>",
        f"<style>{CSS}</style></head><body>",
        "<h1>StereoLoc leaderboard</h1>",
        f"<p>{len(p.rows)} benchmark cells ({len(p.rows) - len(failed)} ok, {len(failed)} "
        f"failed) in {len(p.groups)} groups (scenario × table tag × overrides). "
        f"{html.escape(RANKING_TEXT)} Click a column header to sort by it, a tracker's name "
        "for its seeds, curves and files.</p>",
    ]
    if p.retired:
        out.append(f"<p>{html.escape(retired_text(p.retired))}</p>")
    if p.groups:
        out.append("<h2>Overview</h2>")
        out.append(table_html(overview_table(p.groups), label="overview",
                              files=p.files.get("overview", ())))  # fmt: skip
    if p.notes:
        out += ['<h2 id="notes">What the numbers say</h2>', _notes_html(p.notes)]
    if p.summary is not None:
        out += ['<h2 id="across-scenarios">Across scenarios</h2>', f"<p>{e(_summary_intro())}</p>"]
        out.append(table_html(p.summary[0], label="mean rank",
                              files=p.files.get("summary-rank", ())))  # fmt: skip
        out.append(table_html(p.summary[1], label="win matrix",
                              files=p.files.get("summary-wins", ())))  # fmt: skip
    for g in p.groups:
        out.append(f'<h2 id="{e(g.gid)}">{e(g.title)}</h2>')
        if g.subtitle:
            out.append(f"<p>{e(g.subtitle[0].upper() + g.subtitle[1:])}.</p>")
        out.append(_group_table_html(p, g))
        figs = p.plots.get(g.gid, {})
        if figs:
            out.append('<div class="plots">')
            for kind in ("error_time", "tracks", "ecdf", "accuracy_speed"):
                if kind in figs:
                    src = e(figs[kind])
                    out.append(f'<figure><img src="{src}" alt="{e(g.title)}: {kind}" '
                               f'width="640" height="400"><figcaption>{e(_CAPTIONS[kind])}'
                               "</figcaption></figure>")  # fmt: skip
            out.append("</div>")
    if p.sweeps:
        out.append('<h2 id="anytime">Anytime: the primary metric against the budget</h2>')
        for s in p.sweeps:
            out.append(f"<h3>{e(s.title)}</h3>")
            out.append(table_html(s.table, label=f"{s.title}: budget sweep",
                                  files=p.files.get(s.key, ())))  # fmt: skip
            if s.plot:
                out.append(f'<div class="plots"><figure><img src="{e(s.plot)}" alt="{e(s.title)}'
                           f': {PRIMARY} against budget" width="640" height="400"><figcaption>'
                           f"{e(PRIMARY)} (mean over seeds) against the evaluation budget, one "
                           "line per tracker.</figcaption></figure></div>")  # fmt: skip
    if p.calibration is not None:
        out.append('<h2 id="calibration">Calibration of vehicle_T_camera</h2>')
        out.append(table_html(p.calibration, label="calibration",
                              files=p.files.get("calibration", ())))  # fmt: skip
    if p.paper:
        out.append("<h2>Paper-style tables</h2>")
        out.append(f'<p class="note">{e(_paper_reference())}</p>')
        for tag, parts in p.paper.items():
            out.append(f"<h3>{e(PAPER_TABLES.get(tag, tag))}</h3>")
            for i, (sub, t) in enumerate(parts):
                if sub:
                    out.append(f"<p>{e(sub)}</p>")
                key = paper_key(tag, i, len(parts))
                out.append(table_html(t, label=PAPER_TABLES.get(tag, tag),
                                      files=p.files.get(key, ())))  # fmt: skip
    out.append("<h2>Failed cells</h2>")
    if failed:
        out.append('<ul class="failed">')
        out += [f"<li><code>{e(str(r['cell_id']))}</code> ({e(str(r.get('scenario')))}, "
                f"{e(str(r.get('optimizer')))}, seed {e(str(r.get('seed')))}): "
                f"{e(first_line(r.get('error')))}</li>" for r in failed]  # fmt: skip
        out.append("</ul>")
    else:
        out.append("<p>None.</p>")
    out.append("<h2>How this was made</h2>")
    cmds = commands(prov["suites"], p.partial)
    out.append("<pre>" + e("\n".join(cmds)) + "</pre>")
    note = re.sub(r"`([^`]+)`", r"<code>\1</code>", e(_WORKERS_NOTE))
    out.append(f'<p class="note">{note}</p>')
    out.append("<ul>")
    out.append(f"<li>suites: {e(', '.join(prov['suites']) or '—')}</li>")
    out.append(f"<li>seeds: {e(', '.join(prov['seeds']) or '—')}</li>")
    out.append(f"<li>versions: {e('; '.join(prov['versions']) or '—')}</li>")
    out.append(f"<li>total cell wall time: {e(prov['wall'][0])} s</li>")
    out.append("</ul>")
    out.append(provenance_section(p.rows)[1])
    out.append(SORT_SCRIPT)
    out.append("</body></html>")
    return "\n".join(out) + "\n"
