"""The leaderboard page: README.md and index.html, with provenance and failed cells."""

from __future__ import annotations

import html
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from stereoloc_gym.leaderboard.group_tables import (
    PAPER_TABLES,
    _md_cell,
    overview_table,
    table_html,
    table_md,
)
from stereoloc_gym.leaderboard.provenance import provenance_section
from stereoloc_gym.leaderboard.stats import Group, _num, _seed_key
from stereoloc_gym.leaderboard.tables import Table, first_line

#: Significance level of the comparisons against the best optimizer.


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
class _Page:
    rows: list[dict]
    groups: list[Group]
    tables: dict[str, Table]
    paper: dict[str, list[tuple[str, Table]]]
    plots: dict[str, dict[str, str]]
    calibration: Table | None = None
    partial: dict[str, list[str]] = field(default_factory=dict)


def render_readme(p: _Page) -> str:
    prov = _provenance(p.rows)
    n_failed = len(_failed_cells(p.rows))
    out = [
        "# StereoLoc leaderboard\n",
        f"{len(p.rows)} benchmark cells ({len(p.rows) - n_failed} ok, {n_failed} failed) in "
        f"{len(p.groups)} groups (scenario × table tag × overrides). Within each group "
        "optimizers are ranked by their mean translation error (metres), mean ± std over "
        "seeds. The plots are in [index.html](index.html).\n",
    ]
    if p.groups:  # a page of calibration cells alone has no tracking groups
        out += ["## Overview\n", table_md(overview_table(p.groups))]
    for g in p.groups:
        out.append(f"## {g.title}\n")
        if g.subtitle:
            out.append(f"{g.subtitle[0].upper()}{g.subtitle[1:]}.\n")
        out.append(table_md(p.tables[g.gid]))
    if p.calibration is not None:
        out.append("## Calibration of vehicle_T_camera\n")
        out.append(table_md(p.calibration))
    if p.paper:
        out.append("## Paper-style tables\n")
        out.append(_paper_reference() + "\n")
        for tag, parts in p.paper.items():
            out.append(f"### {PAPER_TABLES.get(tag, tag)}\n")
            for sub, t in parts:
                if sub:
                    out.append(f"{sub}\n")
                out.append(table_md(t))
    failed = _failed_cells(p.rows)
    out.append("## Failed cells\n")
    if failed:
        out += [
            f"- `{r['cell_id']}` ({r.get('scenario')}, {r.get('optimizer')}, seed "
            f"{r.get('seed')}): {_md_cell(first_line(r.get('error')))}"
            for r in failed
        ]
        out.append("")
    else:
        out.append("None.\n")
    out.append("## How this was made\n")
    cmds = commands(prov["suites"], p.partial)
    out.append("```sh\n" + "\n".join(cmds) + "\n```\n")
    out.append(_WORKERS_NOTE + "\n")
    out.append(f"- suites: {', '.join(prov['suites']) or '—'}")
    out.append(f"- seeds: {', '.join(prov['seeds']) or '—'}")
    out.append(f"- versions: {'; '.join(prov['versions']) or '—'}")
    out.append(f"- total cell wall time: {prov['wall'][0]} s\n")
    out.append(provenance_section(p.rows)[0])
    return "\n".join(out)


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


CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;
margin:0 auto;max-width:1240px;padding:16px 24px;color:#1d2330;background:#fff;line-height:1.4}
h1{font-size:1.7em;margin:.3em 0}h2{margin-top:1.6em;border-bottom:2px solid #d8dde6;
padding-bottom:.2em}h3{margin-top:1.2em}
table{border-collapse:collapse;margin:.6em 0;font-size:13px;font-variant-numeric:tabular-nums}
th,td{border:1px solid #d0d5de;padding:3px 7px;text-align:right;white-space:nowrap}
th{background:#eef1f6;text-align:center}td.l{text-align:left;white-space:normal;max-width:460px}td.b{font-weight:600}
tr.best td{background:#e6f4ea}tr.failed td{background:#fdecea;color:#8a1c12;text-align:left}
.note{font-size:12.5px;color:#4a5262;max-width:1100px}
.plots{display:grid;grid-template-columns:1fr 1fr;gap:10px;margin:.6em 0}
figure{margin:0;border:1px solid #e1e5ec;padding:4px;background:#fafbfc}
figure img{width:100%;height:auto;display:block}figcaption{font-size:12px;color:#4a5262}
code,pre{background:#f3f5f8;border-radius:3px}pre{padding:8px 10px;overflow-x:auto}
ul.failed li{color:#8a1c12}
"""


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
        f"failed) in {len(p.groups)} groups (scenario × table tag × overrides). Within each "
        "group optimizers are ranked by their mean translation error (metres), mean ± std "
        "over seeds.</p>",
    ]
    if p.groups:
        out += ["<h2>Overview</h2>", table_html(overview_table(p.groups))]
    captions = {
        "error_time": "Translation error over time (median over seeds, band: min–max); "
        "shaded: GNSS outage.",
        "tracks": "Estimated vs true track, top-down (one seed per optimizer).",
        "ecdf": "ECDF of per-frame translation errors (all seeds pooled).",
        "accuracy_speed": "Mean translation error against ms per frame "
        "(large: mean, small: seeds, bars: std).",
    }
    for g in p.groups:
        out.append(f'<h2 id="{e(g.gid)}">{e(g.title)}</h2>')
        if g.subtitle:
            out.append(f"<p>{e(g.subtitle[0].upper() + g.subtitle[1:])}.</p>")
        out.append(table_html(p.tables[g.gid]))
        figs = p.plots.get(g.gid, {})
        if figs:
            out.append('<div class="plots">')
            for kind in ("error_time", "tracks", "ecdf", "accuracy_speed"):
                if kind in figs:
                    src = e(figs[kind])
                    out.append(f'<figure><img src="{src}" alt="{e(g.title)}: {kind}" '
                               f'width="640" height="400"><figcaption>{e(captions[kind])}'
                               "</figcaption></figure>")  # fmt: skip
            out.append("</div>")
    if p.calibration is not None:
        out.append('<h2 id="calibration">Calibration of vehicle_T_camera</h2>')
        out.append(table_html(p.calibration))
    if p.paper:
        out.append("<h2>Paper-style tables</h2>")
        out.append(f'<p class="note">{e(_paper_reference())}</p>')
        for tag, parts in p.paper.items():
            out.append(f"<h3>{e(PAPER_TABLES.get(tag, tag))}</h3>")
            for sub, t in parts:
                if sub:
                    out.append(f"<p>{e(sub)}</p>")
                out.append(table_html(t))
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
    out.append("</body></html>")
    return "\n".join(out) + "\n"
