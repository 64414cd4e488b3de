"""The leaderboard: tables, significance tests and a static page from a benchmark run.

:func:`build_leaderboard` reads ``results.jsonl`` (one row per benchmark cell, written
by :mod:`stereoloc_gym.bench`), the ``steps.jsonl`` beside it and the TUM files under
``trajectories/``, and writes into ``out_dir``:

* ``README.md``: one table per group of cells (same scenario, table tag and
  overrides), optimizers ranked by mean translation error (mean ± std over seeds),
  failed cells as failed rows; a two-sided Mann-Whitney U test of the best optimizer
  against each other one over per-seed mean translation error, Holm-Bonferroni
  corrected; a calibration table for calibration cells (``"task": "calibration"``, see
  :mod:`stereoloc_gym.leaderboard.calibration`); paper-style tables for the cells tagged
  ``table1`` .. ``table6``; and how the run was made.
* ``index.html``: the same tables on a self-contained page (inline CSS and one inline
  script that sorts the tables; no external resources) with the plots of
  :mod:`stereoloc_gym.leaderboard.plots` as PNGs beside it; a cross-scenario summary
  (:mod:`stereoloc_gym.leaderboard.summary`) and, for budget sweeps, the anytime plot
  (:mod:`stereoloc_gym.leaderboard.anytime`);
* ``cells/<group id>/``: per tracker a drill-down page with its per-seed curves, its
  cells' trajectory files and results rows (:mod:`stereoloc_gym.leaderboard.cells`);
* ``tables/<key>.csv`` and ``.tex``: every table as CSV and LaTeX (key: the group id,
  ``overview``, ``summary-rank``, ``summary-wins``, ``calibration``, the paper table tag,
  the sweep id).

The output is a pure function of the input files: the same inputs give byte-identical
``README.md`` and ``index.html`` (PNG bytes may differ between matplotlib versions).

Command line: ``python -m stereoloc_gym.leaderboard runs/quick/results.jsonl --out
leaderboard`` (the ``stereoloc leaderboard`` subcommand calls :func:`main`).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from stereoloc_gym.bench import results as results_io
from stereoloc_gym.leaderboard.anytime import budget_sweeps, sweep_table
from stereoloc_gym.leaderboard.cells import CELLS_DIR, check_dir, prepare_dir, write_cells
from stereoloc_gym.leaderboard.group_tables import (
    PAPER_NUMBERS,
    PAPER_TABLES,
    group_table,
    overview_table,
    paper_table,
)
from stereoloc_gym.leaderboard.page import (
    _Page,
    _partial_groups,
    _Sweep,
    paper_key,
    render_html,
    render_readme,
)
from stereoloc_gym.leaderboard.paper_layout import layout_parts
from stereoloc_gym.leaderboard.stats import (
    SELF_MAP_NOTE,
    current_shipped_suites,
    group_cells,
    newest_content,
    retired_groups,
    table_tags,
    without_retired,
)
from stereoloc_gym.leaderboard.summary import (
    PRIMARY,
    cross_summary,
    group_scores,
    rank_table,
    win_table,
)
from stereoloc_gym.leaderboard.tables import Table, table_csv, table_latex

TABLES_DIR = "tables"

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


# --------------------------------------------------------------------------- entry points


def suite_notes(rows: Sequence[dict]) -> str:
    """The ``notes`` of the shipped suites the rows come from (Markdown; empty if none).

    A results file of a suite shipped with the package gets that suite's notes, written
    from its committed results, when its rows are cells of that suite as shipped now
    (their ``base_id`` among the suite's cells); rows of a suite given as a path, or of
    another version of the suite, get none.
    """
    return "\n\n".join(s.notes for _, s, _ in current_shipped_suites(rows) if s.notes)


def build_leaderboard(results_path: Path, out_dir: Path, plots: bool = True) -> Path:
    """Write ``README.md``, ``index.html`` and the plot PNGs for ``results_path`` (a
    ``results.jsonl`` or the folder holding one) into ``out_dir`` (created).

    Returns the ``index.html`` path. ``plots=False`` skips the PNGs (the page then has no
    figures). Plot PNGs of an earlier build in ``out_dir`` that this build does not
    write are deleted (only files named like this module's plots)."""
    results_path, out_dir = Path(results_path), Path(out_dir)
    if results_path.is_dir():
        results_path = results_path / results_io.RESULTS_FILE
    from stereoloc_gym.leaderboard.calibration import calibration_table, is_calibration

    rows, steps = _load_inputs(results_path)
    retired = retired_groups(rows)
    rows = without_retired(rows, retired)
    track_rows = [r for r in rows if not is_calibration(r)]
    calib_rows = [r for r in rows if is_calibration(r)]
    groups = group_cells(track_rows)
    # the paper and calibration tables and the sweeps read each group's newest content,
    # as the group tables do (a results file keeps the rows of a cell's old content)
    track_rows = newest_content(track_rows, groups)
    calib_rows = newest_content(calib_rows)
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
            parts += layout_parts(t, track_rows)
        paper[t] = parts
    calib = calibration_table(calib_rows) if calib_rows else None
    scores = group_scores(groups)
    cs = cross_summary(scores)
    summary = (rank_table(cs), win_table(cs)) if len(cs.groups) >= 2 else None
    if summary is not None:
        shared = set(cs.groups)
        self_mapped = [g.title for g in groups if g.gid in shared and g.map_note == SELF_MAP_NOTE]
        for t in summary if self_mapped else ():
            t.notes.append(f"On a self-map (the map is built from the localized frames): "
                           f"{', '.join(self_mapped)}.")  # fmt: skip
    sweeps = budget_sweeps(track_rows)
    for folder in (CELLS_DIR, TABLES_DIR):  # before anything is written
        check_dir(out_dir / folder)
    out_dir.mkdir(parents=True, exist_ok=True)
    figs: dict[str, dict[str, str]] = {}
    sweep_pngs: dict[str, str] = {}
    if plots:
        from stereoloc_gym.leaderboard import plots as plotmod

        for g in groups:
            figs[g.gid] = plotmod.group_plots(
                g.gid, g.title, g.cells, steps,
                lambda cid, which: read_track(results_path, cid, which), out_dir,
            )  # fmt: skip
        for s in sweeps:
            sweep_pngs[s.sid] = f"{s.sid}_anytime.png"
            plotmod.anytime_plot(f"{s.title}: {PRIMARY} against budget", s.points, PRIMARY,
                                 out_dir / sweep_pngs[s.sid])  # fmt: skip
        keep = {n for f in figs.values() for n in f.values()} | set(sweep_pngs.values())
        _remove_stale_plots(out_dir, keep)
    cells = write_cells(out_dir, results_path.parent, groups, steps, plots=plots)
    named: dict[str, Table] = {"overview": overview_table(groups)} if groups else {}
    if summary is not None:
        named["summary-rank"], named["summary-wins"] = summary
    named.update(tables)
    page_sweeps = []
    for s in sweeps:
        named[s.sid] = sweep_table(s)
        page_sweeps.append(_Sweep(s.title, s.sid, named[s.sid], sweep_pngs.get(s.sid)))
    if calib is not None:
        named["calibration"] = calib
    for tag, parts in paper.items():
        for i, (_sub, t) in enumerate(parts):
            named[paper_key(tag, i, len(parts))] = t
    files = write_tables(out_dir / TABLES_DIR, named)
    page = _Page(rows, groups, tables, paper, figs, calib, _partial_groups(rows), cells,
                 files, summary, page_sweeps, suite_notes(rows), retired)  # fmt: skip
    (out_dir / "README.md").write_bytes(render_readme(page).encode("utf-8"))
    index = out_dir / "index.html"
    index.write_bytes(render_html(page).encode("utf-8"))
    return index


def write_tables(dest: Path, tables: dict[str, Table]) -> dict[str, list[tuple[str, str]]]:
    """Write ``<key>.csv`` and ``<key>.tex`` per table into ``dest`` (emptied first, see
    :func:`~stereoloc_gym.leaderboard.cells.prepare_dir`).

    Returns:
        Per key, ``[("CSV", href), ("LaTeX", href)]`` relative to ``dest``'s parent.
    """
    prepare_dir(dest)
    out: dict[str, list[tuple[str, str]]] = {}
    for key, t in tables.items():
        (dest / f"{key}.csv").write_bytes(table_csv(t).encode("utf-8"))
        (dest / f"{key}.tex").write_bytes(table_latex(t).encode("utf-8"))
        out[key] = [("CSV", f"{dest.name}/{key}.csv"), ("LaTeX", f"{dest.name}/{key}.tex")]
    return out


def _remove_stale_plots(out_dir: Path, keep: set[str]) -> None:
    """Delete plot PNGs of an earlier build (this module's names only) not in ``keep``."""
    from stereoloc_gym.leaderboard.plots import KINDS

    pattern = re.compile(r"[A-Za-z0-9._-]+_(" + "|".join((*KINDS, "anytime")) + r")\.png")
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
