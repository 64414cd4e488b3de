"""The leaderboard's provenance section: where and with what each group's rows ran.

:func:`provenance_section` gives the section as Markdown and HTML. One table row per
group (the ranked rows of each tracking group, see
:func:`~stereoloc_gym.leaderboard.stats.group_cells`, and each calibration group): the
distinct commits (``+dirty``: uncommitted changes), CPUs, GL renderers, cost backends
and numba threading layers of its rows' ``provenance``
(:mod:`stereoloc_gym.bench.provenance`). A group whose rows differ in a version that
shapes the numbers (:data:`~stereoloc_gym.bench.provenance.NUMBER_SHAPING`, or the GL
renderer among the rows that rendered) is flagged with the differing names. Below the
table, the versions of every dependency over all rows. Rows written before provenance
was recorded show their ``versions`` only; rows without a scenario hash are counted
in a note (their groups cannot tell an edited scenario from the original).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from stereoloc_gym.bench.provenance import NUMBER_SHAPING, REPLAYED
from stereoloc_gym.leaderboard.group_tables import table_html, table_md
from stereoloc_gym.leaderboard.stats import group_cells
from stereoloc_gym.leaderboard.tables import Table

#: ``row["versions"]`` keys (rows written before provenance) of the number-shaping
#: distributions.
_OLD_NAMES = {"numpy": "numpy", "opencv": "opencv-python-headless"}

FLAG = "⚠"

__all__ = ["FLAG", "group_provenance", "provenance_section", "provenance_table"]


def _versions(row: dict[str, Any]) -> dict[str, str]:
    """``{distribution: version}`` of a row: its provenance's, else its old ``versions``."""
    prov = row.get("provenance") or {}
    deps = prov.get("dependencies")
    if isinstance(deps, dict):
        out = {str(k): str(v) for k, v in deps.items()}
        if prov.get("python"):
            out["python"] = str(prov["python"])
        return out
    old = row.get("versions") or {}
    return {_OLD_NAMES.get(str(k), str(k)): str(v) for k, v in old.items()}


def _commit(prov: dict[str, Any]) -> str:
    c = prov.get("commit")
    if not c:
        return "not a checkout"
    return str(c)[:10] + ("+dirty" if prov.get("dirty") else "")


def _distinct(values: list[str]) -> str:
    """``a (3), b (1)`` ordered by count then name; ``—`` for none."""
    counts: dict[str, int] = {}
    for v in values:
        counts[v] = counts.get(v, 0) + 1
    if not counts:
        return "—"
    if len(counts) == 1:
        return next(iter(counts))
    return ", ".join(
        f"{v} ({n})" for v, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))
    )


def group_provenance(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The provenance of one group's rows.

    Returns:
        ``{"rows", "without", "commit", "cpu", "gl", "backend", "threading",
        "differs", "differs_text"}``: counts, distinct-value texts (see the module
        docstring), the names of the number-shaping versions (and ``"GL renderer"``) in
        which the rows differ, and the same with their values.
    """
    provs = [r.get("provenance") for r in rows]
    have = [p for p in provs if isinstance(p, dict)]
    gls = [str(p.get("gl_renderer") or "unknown") for p in have]
    differs: dict[str, list[str]] = {}
    for name in NUMBER_SHAPING:
        seen = {_versions(r).get(name) for r in rows} - {None}
        if len(seen) > 1:
            differs[name] = sorted(seen)
    rendered = {g for g in gls if g not in (REPLAYED, "none", "unknown")}
    if len(rendered) > 1:
        differs["GL renderer"] = sorted(rendered)
    return {
        "rows": len(rows),
        "without": len(rows) - len(have),
        "commit": _distinct([_commit(p) for p in have]),
        "cpu": _distinct([f"{p.get('cpu_model')} ×{p.get('cpu_count')}" for p in have]),
        "gl": _distinct(gls),
        "backend": _distinct([str(p.get("cost_backend")) for p in have]),
        "threading": _distinct([str(p.get("numba_threading_layer")) for p in have]),
        "differs": list(differs),
        "differs_text": "; ".join(f"{k} {' / '.join(v)}" for k, v in differs.items()),
    }


def _groups(rows: Sequence[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    from stereoloc_gym.leaderboard.calibration import is_calibration

    track = [r for r in rows if not is_calibration(r)]
    out = [(g.title + (f" ({g.subtitle})" if g.subtitle else ""), g.cells)
           for g in group_cells(track)]  # fmt: skip
    calib: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if is_calibration(r):
            calib.setdefault(str(r.get("group") or r.get("scenario")), []).append(r)
    out += [(f"calibration · {name}", cs) for name, cs in sorted(calib.items())]
    return out


def provenance_table(rows: Sequence[dict[str, Any]]) -> Table:
    """The per-group provenance table of ``rows`` (see the module docstring)."""
    body, classes = [], []
    for title, cells in _groups(rows):
        p = group_provenance(cells)
        flag = f"{FLAG} {p['differs_text']}" if p["differs"] else "—"
        n = str(p["rows"]) + (f" ({p['without']} without)" if p["without"] else "")
        body.append([title, n, p["commit"], p["cpu"], p["gl"], p["backend"], p["threading"], flag])
        classes.append("")
    header = ["group", "rows", "commit", "CPU", "GL renderer", "cost backend",
              "numba threading", "differs in"]  # fmt: skip
    return Table(header, body, classes, _notes(rows), left=(0, 2, 3, 4, 5, 6, 7))


def _notes(rows: Sequence[dict[str, Any]]) -> list[str]:
    notes = [
        f"{FLAG}: the group's rows differ in a version that shapes the numbers ("
        + ", ".join(NUMBER_SHAPING)
        + ") or in the GL renderer; compare its optimizers with care."
    ]
    versions: dict[str, set[str]] = {}
    for r in rows:
        for k, v in _versions(r).items():
            versions.setdefault(k, set()).add(v)
    if versions:
        notes.append("Versions over all rows: " + "; ".join(
            f"{k} {' / '.join(sorted(v))}" for k, v in sorted(versions.items())) + ".")  # fmt: skip
    without = sum(not isinstance(r.get("provenance"), dict) for r in rows)
    if without:
        notes.append(f"{without} rows carry no provenance (written before it was recorded): "
                     "their versions only.")  # fmt: skip
    unknown = sum(not r.get("scenario_hash") for r in rows)
    if unknown:
        notes.append(f"{unknown} rows carry no scenario hash (written before cells were keyed "
                     "by content): their scenario content is unknown, so an edited scenario "
                     "cannot be told from the original.")  # fmt: skip
    return notes


def provenance_section(rows: Sequence[dict[str, Any]]) -> tuple[str, str]:
    """The provenance section of the page.

    Args:
        rows: every results row of the page.

    Returns:
        ``(markdown, html)``, each starting with its ``Provenance`` heading.
    """
    t = provenance_table(rows)
    md = "## Provenance\n\n" + table_md(t)
    doc = '<h2 id="provenance">Provenance</h2>\n' + table_html(t)
    return md, doc
