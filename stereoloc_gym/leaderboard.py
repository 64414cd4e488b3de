"""The leaderboard: tables, significance tests and a static page from a benchmark run.

:func:`build_leaderboard` reads ``results.jsonl`` (one row per benchmark cell, written
by :mod:`stereoloc_gym.bench`), the ``steps.jsonl`` beside it and the TUM files under
``trajectories/``, and writes into ``out_dir``:

* ``README.md``: one table per group of cells (same scenario, table tag and
  overrides), optimizers ranked by mean translation error (mean ± std over seeds),
  failed cells as failed rows; a two-sided Mann-Whitney U test of the best optimizer
  against each other one over per-seed mean translation error, Holm-Bonferroni
  corrected; a calibration table for calibration cells (``"task": "calibration"``, see
  :mod:`stereoloc_gym.leaderboard_calib`); paper-style tables for the cells tagged
  ``table1`` .. ``table6``; and how the run was made.
* ``index.html``: the same tables on a self-contained page (inline CSS, no scripts, no
  external resources) with the plots of :mod:`stereoloc_gym.plots` as PNGs beside it.

The output is a pure function of the input files: the same inputs give byte-identical
``README.md`` and ``index.html`` (PNG bytes may differ between matplotlib versions).

Command line: ``python -m stereoloc_gym.leaderboard runs/quick/results.jsonl --out
leaderboard`` (the ``stereoloc leaderboard`` subcommand calls :func:`main`).
"""

from __future__ import annotations

import argparse
import hashlib
import html
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import mannwhitneyu

from stereoloc_gym import results_io

#: Significance level of the comparisons against the best optimizer.
ALPHA = 0.05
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
    from stereoloc_gym.bench import SuiteError, load_suite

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


# --------------------------------------------------------------------------- reading


def _load_inputs(results_path: Path) -> tuple[list[dict], dict[str, list[dict]]]:
    """The result rows and the per-cell step records (``{}`` if no ``steps.jsonl``)."""
    rows = [dict(r) for r in results_io.read_results(results_path)]
    steps_path = results_path.parent / "steps.jsonl"
    steps: dict[str, list[dict]] = {}
    if steps_path.exists():
        steps = {str(k): list(v) for k, v in results_io.read_steps(steps_path).items()}
    return rows, steps


def read_track(results_path: Path, cell_id: str, which: str) -> np.ndarray | None:
    """``(T, 3)`` positions of a cell's ``est`` or ``gt`` TUM file, ``None`` if absent."""
    p = results_path.parent / "trajectories" / f"{cell_id}.{which}.tum"
    if not p.exists():
        return None
    return np.asarray(results_io.read_tum(p).xyz, dtype=np.float64).reshape(-1, 3)


# --------------------------------------------------------------------------- grouping


def _num(v: Any) -> float:
    """A summary value as float; ``None`` / missing / bool-free NaN for absent numbers."""
    if v is None or isinstance(v, str):
        return math.nan
    return float(v)


def overrides_key(overrides: dict | None) -> str:
    """Canonical JSON of a cell's overrides (the grouping key)."""
    return json.dumps(overrides or {}, sort_keys=True, separators=(",", ":"))


def slug(text: str) -> str:
    """A filesystem-safe name: ``[A-Za-z0-9._-]`` only."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "group"


def table_tags(row: dict) -> list[str]:
    """The paper-table tags of a row: ``tables`` (a list), else its ``table`` tag."""
    tags = row.get("tables")
    if isinstance(tags, list) and tags:
        return sorted({str(t) for t in tags if t})
    return [str(row["table"])] if row.get("table") else []


@dataclass
class Group:
    """The cells of one scenario (and dataset) under one bench group / table tag and
    one set of overrides."""

    scenario: str
    dataset: str
    name: str  # the bench's group name, else the table tag, else ""
    overrides: str
    cells: list[dict] = field(default_factory=list)

    @property
    def gid(self) -> str:
        parts = [self.scenario]
        if self.dataset:
            parts.append(self.dataset)
        if self.name and self.name != self.scenario:
            parts.append(self.name)
        if self.overrides != "{}":
            parts.append(hashlib.sha1(self.overrides.encode()).hexdigest()[:8])
        return slug("-".join(parts))

    @property
    def title(self) -> str:
        t = self.scenario
        if self.name and self.name != self.scenario:
            t += f" · {self.name}"
        return t

    @property
    def subtitle(self) -> str:
        parts = []
        if self.dataset:
            parts.append(f"dataset {self.dataset}")
        if self.overrides != "{}":
            parts.append(f"overrides {_variant(self.overrides)}")
        return "; ".join(parts)

    def optimizers(self) -> list[str]:
        return sorted({str(c["optimizer"]) for c in self.cells})


def group_cells(rows: Sequence[dict]) -> list[Group]:
    """Rows grouped by (scenario, dataset, bench group or table tag, overrides), sorted."""
    groups: dict[tuple[str, str, str, str], Group] = {}
    for r in rows:
        name = r.get("group") or r.get("table") or ""
        key = (str(r["scenario"]), str(r.get("dataset") or ""), str(name),
               overrides_key(r.get("overrides")))  # fmt: skip
        g = groups.setdefault(key, Group(*key))
        g.cells.append(r)
    out = [groups[k] for k in sorted(groups)]
    for g in out:
        g.cells.sort(key=lambda c: (str(c["optimizer"]), _seed_key(c), str(c["cell_id"])))
    return out


def _seed_key(c: dict) -> tuple[int, str]:
    s = c.get("seed")
    return (int(s), "") if isinstance(s, int) else (1 << 62, str(s))


# --------------------------------------------------------------------------- statistics


@dataclass
class OptStats:
    """One optimizer's ok cells in a group, aggregated over seeds."""

    optimizer: str
    seeds: list[Any]
    per_seed_mean_m: list[float]
    values: dict[str, list[float]]
    failed: list[dict]

    @property
    def n(self) -> int:
        return len(self.seeds)

    def mean(self, key: str) -> float:
        v = [x for x in self.values.get(key, []) if math.isfinite(x)]
        return float(np.mean(v)) if v else math.nan

    def std(self, key: str) -> float:
        v = [x for x in self.values.get(key, []) if math.isfinite(x)]
        return float(np.std(v, ddof=1)) if len(v) > 1 else math.nan

    def var(self, key: str) -> float:
        s = self.std(key)
        return s * s


STAT_KEYS = (
    "mean_translation_m", "rmse_translation_m", "mean_rotation_deg", "mean_feature_space",
    "mean_translation_m_outage", "ms_per_frame", "evaluations_per_frame",
)  # fmt: skip


def optimizer_stats(cells: Sequence[dict]) -> list[OptStats]:
    """Per-optimizer aggregates of ``cells``, ranked by mean translation error (optimizers
    with no ok cell last); ties broken by name."""
    by_opt: dict[str, list[dict]] = {}
    for c in cells:
        by_opt.setdefault(str(c["optimizer"]), []).append(c)
    out = []
    for opt in sorted(by_opt):
        ok = [c for c in by_opt[opt] if c.get("status") == "ok" and _ok_summary(c)]
        failed = [c for c in by_opt[opt] if c not in ok]
        vals: dict[str, list[float]] = {k: [] for k in (*STAT_KEYS, "diverged")}
        for c in ok:
            s = c.get("summary") or {}
            for k in STAT_KEYS:
                vals[k].append(_num(s.get(k)))
            vals["diverged"].append(1.0 if s.get("diverged") else 0.0)
        out.append(OptStats(opt, [c.get("seed") for c in ok], vals["mean_translation_m"],
                            vals, failed))  # fmt: skip

    def rank_key(o: OptStats) -> tuple[int, float, str]:
        m = o.mean("mean_translation_m")
        return (0, m, o.optimizer) if math.isfinite(m) else (1, 0.0, o.optimizer)

    return sorted(out, key=rank_key)


def _ok_summary(c: dict) -> bool:
    return math.isfinite(_num((c.get("summary") or {}).get("mean_translation_m")))


def min_two_sided_p(n1: int, n2: int) -> float:
    """Smallest p an exact two-sided Mann-Whitney U test can give with ``n1``, ``n2``
    samples: ``2 / C(n1 + n2, n1)`` (1 when either is empty)."""
    if n1 == 0 or n2 == 0:
        return 1.0
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))


@dataclass
class Comparison:
    """The best optimizer against one other: raw and Holm-adjusted p."""

    optimizer: str
    p: float
    p_holm: float
    n_too_small: bool

    @property
    def significant(self) -> bool:
        return (not self.n_too_small) and self.p_holm < ALPHA


def holm(ps: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the input order."""
    m = len(ps)
    order = sorted(range(m), key=lambda i: (ps[i], i))
    adj = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * ps[i]))
        adj[i] = running
    return adj


def compare_to_best(ranked: Sequence[OptStats]) -> dict[str, Comparison]:
    """Two-sided Mann-Whitney U of the first (best) of ``ranked`` against each other
    optimizer with ok cells, on per-seed mean translation error; Holm-corrected over
    those comparisons. ``n_too_small`` where no outcome could reach ``ALPHA``."""
    ok = [o for o in ranked if o.n > 0]
    if len(ok) < 2:
        return {}
    best, others = ok[0], ok[1:]
    ps = []
    for o in others:
        a, b = best.per_seed_mean_m, o.per_seed_mean_m
        if len(set(a) | set(b)) == 1:
            ps.append(1.0)
        else:
            ps.append(float(mannwhitneyu(a, b, alternative="two-sided").pvalue))
    adj = holm(ps)
    return {
        o.optimizer: Comparison(o.optimizer, p, pa, min_two_sided_p(best.n, o.n) > ALPHA)
        for o, p, pa in zip(others, ps, adj, strict=True)
    }


# --------------------------------------------------------------------------- tables


def fmt(x: float, digits: int = 3) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}f}"


def fmt_pm(o: OptStats, key: str, digits: int = 3) -> str:
    m, s = o.mean(key), o.std(key)
    if not math.isfinite(m):
        return "—"
    return f"{m:.{digits}f}" if not math.isfinite(s) else f"{m:.{digits}f} ± {s:.{digits}f}"


def fmt_p(p: float) -> str:
    return f"{p:.2g}" if p < 0.001 else f"{p:.3f}"


def first_line(err: Any) -> str:
    lines = [ln.strip() for ln in str(err or "").splitlines() if ln.strip()]
    return lines[0] if lines else "(no error message)"


@dataclass
class Table:
    """A rendered-agnostic table: header, rows of strings, a CSS class per row, notes."""

    header: list[str]
    rows: list[list[str]]
    classes: list[str]
    notes: list[str]
    left: tuple[int, ...] = (1,)  # text (left-aligned) columns; the first of them bold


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


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k in sorted(d):
        if isinstance(d[k], dict) and d[k]:
            out += _flatten(d[k], f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", d[k]))
    return out


def _variant(overrides: str) -> str:
    """Overrides as ``a.b=value, ...`` (nested tables flattened to dotted keys)."""
    items = _flatten(json.loads(overrides))
    if not items:
        return "default"
    return ", ".join(f"{k}={json.dumps(v, sort_keys=True)}" for k, v in items)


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


# --------------------------------------------------------------------------- rendering


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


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
    out.append("</ul></body></html>")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- entry points


def build_leaderboard(results_path: Path, out_dir: Path, plots: bool = True) -> Path:
    """Write ``README.md``, ``index.html`` and the plot PNGs for ``results_path`` (a
    ``results.jsonl`` or the folder holding one) into ``out_dir`` (created).

    Returns the ``index.html`` path. ``plots=False`` skips the PNGs (the page then has no
    figures). Plot PNGs of an earlier build in ``out_dir`` that this build does not
    write are deleted (only files named like this module's plots)."""
    results_path, out_dir = Path(results_path), Path(out_dir)
    if results_path.is_dir():
        results_path = results_path / results_io.RESULTS_FILE
    from stereoloc_gym.leaderboard_calib import calibration_table, is_calibration

    rows, steps = _load_inputs(results_path)
    track_rows = [r for r in rows if not is_calibration(r)]
    calib_rows = [r for r in rows if is_calibration(r)]
    groups = group_cells(track_rows)
    tables = {g.gid: group_table(g) for g in groups}
    tags = sorted({t for r in rows for t in table_tags(r)} & set(PAPER_TABLES))
    paper: dict[str, list[tuple[str, Table]]] = {}
    for t in tags:
        tagged_calib = [r for r in calib_rows if t in table_tags(r)]
        parts: list[tuple[str, Table]] = []
        tagged_track = any(t in table_tags(r) for r in track_rows)
        if tagged_calib:
            sub = "Calibration of vehicle_T_camera:" if tagged_track else ""
            parts.append((sub, calibration_table(tagged_calib, PAPER_NUMBERS.get(t))))
        if tagged_track:
            parts.append(("Tracking:" if tagged_calib else "", paper_table(t, track_rows)))
        paper[t] = parts
    calib = calibration_table(calib_rows) if calib_rows else None
    out_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, dict[str, str]] = {}
    if plots:
        from stereoloc_gym import plots as plotmod

        for g in groups:
            figs[g.gid] = plotmod.group_plots(
                g.gid, g.title, g.cells, steps,
                lambda cid, which: read_track(results_path, cid, which), out_dir,
            )  # fmt: skip
        _remove_stale_plots(out_dir, {n for f in figs.values() for n in f.values()})
    page = _Page(rows, groups, tables, paper, figs, calib, _partial_groups(rows))
    (out_dir / "README.md").write_bytes(render_readme(page).encode("utf-8"))
    index = out_dir / "index.html"
    index.write_bytes(render_html(page).encode("utf-8"))
    return index


def _remove_stale_plots(out_dir: Path, keep: set[str]) -> None:
    """Delete plot PNGs of an earlier build (this module's names only) not in ``keep``."""
    from stereoloc_gym.plots import KINDS

    pattern = re.compile(r"[A-Za-z0-9._-]+_(" + "|".join(KINDS) + r")\.png")
    for p in sorted(out_dir.glob("*.png")):
        if pattern.fullmatch(p.name) and p.name not in keep:
            p.unlink()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="stereoloc leaderboard", description=__doc__.split("\n")[0])
    ap.add_argument("results", type=Path, help="results.jsonl of a benchmark run")
    ap.add_argument("--out", type=Path, default=Path("leaderboard"), help="output folder")
    ap.add_argument("--no-plots", action="store_true", help="tables only")
    args = ap.parse_args(argv)
    index = build_leaderboard(args.results, args.out, plots=not args.no_plots)
    print(index)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
