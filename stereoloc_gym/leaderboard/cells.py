"""Drill-down pages: one per tracker and group, with its per-seed curves and files.

:func:`write_cells` writes, under ``<out>/cells/<group id>/``:

* ``<tracker>.html``: the tracker's seeds in that group (status and the summary keys of
  :data:`SUMMARY_KEYS`), the per-seed error-over-time plot, links to each cell's
  trajectory files and results row, and the rows themselves as JSON;
* ``<tracker>_seeds.png``: translation error against frame, one line per seed, frames
  without valid GNSS shaded, the modes (bootstrap / track / reinit) in a strip below;
* ``<cell id>.json``: the cell's results row (sorted keys, indented);
* copies of the cell's trajectory files from the results directory's
  ``trajectories/`` (:data:`TRAJECTORY_SUFFIXES`, those that exist; files over
  :data:`MAX_COPY_BYTES` are listed but not copied), so the links work wherever the
  leaderboard folder goes.

``cells/`` is this module's: a rebuild replaces it whole. A ``cells/`` that an earlier
build did not write (no :data:`MARKER` in it) is left alone and the build stops.
"""

from __future__ import annotations

import html
import json
import math
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from stereoloc_gym.errors import ExistingOutputError
from stereoloc_gym.leaderboard.html_tables import CSS, SORT_SCRIPT, table_html
from stereoloc_gym.leaderboard.stats import Group, _seed_key, slug
from stereoloc_gym.leaderboard.summary import PRIMARY, tracker_of
from stereoloc_gym.leaderboard.tables import Table, first_line

CELLS_DIR = "cells"
MARKER = ".stereoloc-leaderboard"
TRAJECTORY_SUFFIXES = (".est.tum", ".gt.tum", ".est.kitti.txt", ".gt.kitti.txt")
#: Trajectory files larger than this are linked by name only, not copied (bytes).
MAX_COPY_BYTES = 2 * 1024 * 1024

#: The per-seed summary keys shown, with their column titles and decimals.
SUMMARY_KEYS: tuple[tuple[str, str, int], ...] = (
    (PRIMARY, "recall 0.5 m 5°", 3),
    ("recall_0.25m_2deg", "recall 0.25 m 2°", 3),
    ("recall_2m_10deg", "recall 2 m 10°", 3),
    ("success", "success", 0),
    ("mean_translation_m", "mean trans. m", 3),
    ("capped_mean_translation_m", "capped mean trans. m", 3),
    ("divergences_per_km", "divergences / km", 2),
    ("ms_per_frame", "ms / frame", 1),
    ("evaluations_per_frame", "evals / frame", 0),
)


def check_dir(path: Path) -> None:
    """Check that :func:`prepare_dir` may replace ``path``: absent, or an earlier build's.

    Raises:
        ExistingOutputError: ``path`` exists but an earlier build did not write it.
    """
    if path.exists() and not (path / MARKER).is_file():
        raise ExistingOutputError(
            f"{path} exists and is not a leaderboard build's (no {MARKER} in it): "
            "move it away or choose another --out"
        )


def prepare_dir(path: Path) -> None:
    """Empty ``path`` for a fresh build (created with :data:`MARKER` in it).

    Raises:
        ExistingOutputError: ``path`` exists but an earlier build did not write it.
    """
    check_dir(path)
    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)
    (path / MARKER).write_text("written by stereoloc leaderboard; replaced on rebuild\n")


def summary_value(summary: Mapping | None, key: str, digits: int) -> str:
    """One summary value as text: ``—`` when the key is absent (older results files),
    ``n/a`` for a ``None`` evaluation count (a tracker that counts none), yes / no for
    booleans."""
    if summary is None or key not in summary:
        return "—"
    v = summary[key]
    if v is None:
        return "n/a" if key == "evaluations_per_frame" else "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{v:.{digits}f}" if math.isfinite(v) else "—"
    return str(v)


@dataclass(frozen=True)
class CellFiles:
    """One cell's files in ``cells/<gid>/``: ``(link text, file name)`` pairs."""

    cell_id: str
    files: list[tuple[str, str]]
    too_large: list[str]


def _copy_cell_files(row: Mapping, traj_dir: Path, dest: Path) -> CellFiles:
    cid = str(row["cell_id"])
    files, big = [], []
    for suffix in TRAJECTORY_SUFFIXES:
        src = traj_dir / f"{cid}{suffix}"
        if not src.is_file():
            continue
        if src.stat().st_size > MAX_COPY_BYTES:
            big.append(src.name)
            continue
        shutil.copyfile(src, dest / src.name)
        files.append((suffix.lstrip("."), src.name))
    name = f"{slug(cid)}.json"
    (dest / name).write_text(json.dumps(row, sort_keys=True, indent=1, allow_nan=False) + "\n",
                             encoding="utf-8")  # fmt: skip
    files.append(("results row (JSON)", name))
    return CellFiles(cid, files, big)


def tracker_href(gid: str, tracker: str) -> str:
    """The drill-down page of ``tracker`` in group ``gid``, relative to the page root."""
    return f"{CELLS_DIR}/{slug(gid)}/{slug(tracker)}.html"


def write_cells(
    out_dir: Path,
    results_dir: Path,
    groups: Sequence[Group],
    steps: Mapping[str, Sequence[Mapping]],
    plots: bool = True,
) -> dict[str, dict[str, str]]:
    """Write every group's drill-down pages (see the module doc) under ``out_dir/cells``.

    Returns:
        ``{group id: {tracker: href relative to out_dir}}``.
    """
    root = Path(out_dir) / CELLS_DIR
    prepare_dir(root)
    traj_dir = Path(results_dir) / "trajectories"
    hrefs: dict[str, dict[str, str]] = {}
    for g in groups:
        dest = root / g.gid
        dest.mkdir()
        by_tracker: dict[str, list[dict]] = {}
        for c in g.cells:
            by_tracker.setdefault(tracker_of(c), []).append(c)
        hrefs[g.gid] = {}
        for tracker, cells in sorted(by_tracker.items()):
            cells = sorted(cells, key=lambda c: (_seed_key(c), str(c["cell_id"])))
            files = [_copy_cell_files(c, traj_dir, dest) for c in cells]
            png = None
            if plots:
                from stereoloc_gym.leaderboard.plots import seed_plot

                png = f"{slug(tracker)}_seeds.png"
                seeds = [(str(c.get("seed")), steps.get(str(c["cell_id"]), [])) for c in cells]
                seed_plot(f"{g.title}: {tracker}, error per seed", seeds, dest / png)
            page = _tracker_page(g, tracker, cells, files, png)
            href = tracker_href(g.gid, tracker)
            (Path(out_dir) / href).write_bytes(page.encode("utf-8"))
            hrefs[g.gid][tracker] = href
    return hrefs


def _seed_table(cells: Sequence[Mapping]) -> Table:
    header = ["seed", "status"] + [h for _, h, _ in SUMMARY_KEYS]
    rows, classes = [], []
    for c in cells:
        if c.get("status") == "ok":
            s = c.get("summary") or {}
            rows.append(
                [str(c.get("seed")), "ok"] + [summary_value(s, k, d) for k, _, d in SUMMARY_KEYS]
            )
            classes.append("")
        else:
            msg = f"{c.get('status')}: {first_line(c.get('error'))}"
            rows.append([str(c.get("seed")), msg] + [""] * len(SUMMARY_KEYS))
            classes.append("failed")
    notes = ["—: not in this results file; n/a: the tracker counts no evaluations."]
    return Table(header, rows, classes, notes, left=(0, 1))


def _tracker_page(
    g: Group, tracker: str, cells: Sequence[Mapping], files: Sequence[CellFiles], png: str | None
) -> str:
    e = html.escape
    baseline = any(c.get("baseline") for c in cells)
    title = f"{tracker} in {g.title}"
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(title)} · StereoLoc leaderboard</title>",
        f"<style>{CSS}</style></head><body>",
        f'<p><a href="../../index.html#{e(g.gid)}">← leaderboard: {e(g.title)}</a></p>',
        f"<h1>{e(tracker)}{' <span class=tag>baseline</span>' if baseline else ''} "
        f"in {e(g.title)}</h1>",
    ]
    if g.subtitle:
        out.append(f"<p>{e(g.subtitle[0].upper() + g.subtitle[1:])}.</p>")
    out.append("<h2>Seeds</h2>")
    out.append(table_html(_seed_table(cells), label=f"{tracker}: seeds"))
    if png:
        out.append('<div class="plots"><figure>')
        out.append(f'<img src="{e(png)}" alt="{e(title)}: translation error per seed" '
                   'width="640" height="440">')  # fmt: skip
        out.append("<figcaption>Translation error against frame, one line per seed; shaded: "
                   "frames without valid GNSS. Strip: the tracker's mode per frame and seed."
                   "</figcaption></figure></div>")  # fmt: skip
    out.append("<h2>Files</h2><ul>")
    for c, f in zip(cells, files, strict=True):
        links = ", ".join(f'<a href="{e(quote(n))}">{e(x)}</a>' for x, n in f.files)
        big = "".join(f"; {e(n)} not copied (over {MAX_COPY_BYTES} bytes)" for n in f.too_large)
        out.append(f"<li>seed {e(str(c.get('seed')))} (<code>{e(f.cell_id)}</code>): "
                   f"{links}{big}</li>")  # fmt: skip
    out.append("</ul>")
    out.append("<h2>Results rows</h2>")
    for c in cells:
        text = json.dumps(c, sort_keys=True, indent=1, allow_nan=False)
        out.append(f"<details><summary><code>{e(str(c['cell_id']))}</code></summary><pre>"
                   f"{e(text)}</pre></details>")  # fmt: skip
    out.append(SORT_SCRIPT)
    out.append("</body></html>")
    return "\n".join(out) + "\n"
