"""Leaderboard: rows of different scenario content are never ranked together; the
provenance section per group."""

from __future__ import annotations

import copy
import json
from pathlib import Path

from stereoloc_gym.bench.results import dumps_line, read_results
from stereoloc_gym.leaderboard.build import build_leaderboard
from stereoloc_gym.leaderboard.provenance import FLAG, group_provenance, provenance_section
from stereoloc_gym.leaderboard.stats import group_cells, optimizer_stats

RESULTS = Path(__file__).parents[1] / "data" / "leaderboard" / "results.jsonl"


def _core_rows() -> list[dict]:
    """The recorded rows of the urban_grid ``core`` group (3 pso, mpml and pf seeds, a
    failed ga)."""
    rows = [r for r in read_results(RESULTS) if r["scenario"] == "urban_grid"
            and r["group"] == "core" and not r["overrides"]]  # fmt: skip
    assert len(rows) == 10
    return rows


def _provenance(**changes: object) -> dict:
    p = {
        "commit": "0123456789abcdef",
        "dirty": False,
        "date": "2026-01-01T00:00:00+00:00",
        "cpu_model": "Test CPU",
        "cpu_count": 2,
        "gl_renderer": "llvmpipe (LLVM 15.0.6, 256 bits)",
        "cost_backend": "fast",
        "numba_threading_layer": "omp",
        "numba_threading_layer_source": "ran",
        "python": "3.11.9",
        "dependencies": {"numpy": "2.1.3", "scipy": "1.14.1", "numba": "0.60.0"},
    }
    p.update(changes)
    return p


def _mixed(rows: list[dict]) -> list[dict]:
    """The old rows as content "aaaa" (January), and a re-run of pso on content "bbbb"."""
    old = []
    for r in rows:
        r = copy.deepcopy(r)
        r.update(scenario_hash="aaaa", finished_at="2026-01-01T00:00:00+00:00")
        old.append(r)
    new = []
    for r in old:
        if r["optimizer"] == "pso":
            r = copy.deepcopy(r)
            r.update(scenario_hash="bbbb", finished_at="2026-02-01T00:00:00+00:00",
                     cell_id=r["cell_id"] + ".bbbb")  # fmt: skip
            r["summary"]["mean_translation_m"] = 99.0
            r["summary"]["capped_median_translation_m"] = 99.0
            new.append(r)
    return old + new


def test_group_ranks_only_its_newest_content():
    rows = _mixed(_core_rows())
    (g,) = group_cells(rows)
    assert g.content == "bbbb" and {c["scenario_hash"] for c in g.cells} == {"bbbb"}
    assert len(g.cells) == 3 and len(g.left_out) == 10
    assert [o.optimizer for o in optimizer_stats(g.cells)] == ["pso"]
    assert "10 rows of older scenario content left out (ranked: content bbbb)" in g.subtitle
    # the older content is newest once its rows are later
    for r in rows[:10]:
        r["finished_at"] = "2026-03-01T00:00:00+00:00"
    (g,) = group_cells(rows)
    assert g.content == "aaaa" and len(g.cells) == 10 and len(g.left_out) == 3


def test_rows_without_content_are_read_as_unknown():
    plain = _core_rows()
    (g,) = group_cells(plain)
    assert g.content == "" and not g.left_out and len(g.cells) == 10
    assert "older scenario content" not in g.subtitle
    md, _ = provenance_section(plain)
    assert "10 rows carry no scenario hash" in md and "10 rows carry no provenance" in md
    # unknown content beside a newer known one: not ranked together
    newer = copy.deepcopy(plain[0])
    newer.update(scenario_hash="cccc", finished_at="2026-05-01T00:00:00+00:00",
                 cell_id="new.cccc")  # fmt: skip
    (g,) = group_cells([*plain, newer])
    assert g.content == "cccc" and [c["cell_id"] for c in g.cells] == ["new.cccc"]
    assert len(g.left_out) == 10


def test_page_does_not_rank_mixed_content(tmp_path):
    results = tmp_path / "results.jsonl"
    results.write_text("".join(dumps_line(r) for r in _mixed(_core_rows())))
    build_leaderboard(results, tmp_path / "lb", plots=False)
    readme = (tmp_path / "lb" / "README.md").read_text(encoding="utf-8")
    section = readme.split("## urban_grid · core", 1)[1].split("\n## ", 1)[0]
    assert "10 rows of older scenario content left out" in section
    table = [ln for ln in section.splitlines() if ln.startswith("| ")][1:]
    assert len(table) == 1 and "| pso |" in table[0] and "99.000" in table[0]
    page = (tmp_path / "lb" / "index.html").read_text(encoding="utf-8")
    assert "10 rows of older scenario content left out" in page
    assert '<h2 id="provenance">Provenance</h2>' in page


def test_provenance_section_per_group_and_flags(tmp_path):
    rows = _core_rows()
    for i, r in enumerate(rows):
        r["scenario_hash"] = "aaaa"
        r["provenance"] = _provenance(
            dirty=i == 0, gl_renderer="none (replayed)" if i % 2 else "llvmpipe (LLVM 15.0.6)"
        )
    p = group_provenance(rows)
    assert p["rows"] == 10 and p["without"] == 0 and p["differs"] == []
    assert p["commit"] == "0123456789 (9), 0123456789+dirty (1)"
    assert p["cpu"] == "Test CPU ×2" and p["backend"] == "fast" and p["threading"] == "omp"
    assert p["gl"] == "llvmpipe (LLVM 15.0.6) (5), none (replayed) (5)"
    # one row on another scipy and another GL renderer: the group is flagged
    rows[3]["provenance"] = _provenance(
        gl_renderer="NVIDIA H100/PCIe/SSE2",
        dependencies={"numpy": "2.1.3", "scipy": "1.15.0", "numba": "0.60.0"},
    )
    assert group_provenance(rows)["differs"] == ["scipy", "GL renderer"]
    md, html = provenance_section(rows)
    flagged = f"{FLAG} scipy 1.14.1 / 1.15.0; GL renderer NVIDIA H100/PCIe/SSE2 / llvmpipe"
    line = next(ln for ln in md.splitlines() if ln.startswith("| urban_grid · core"))
    assert flagged in line
    assert flagged in html and "<table>" in html
    results = tmp_path / "results.jsonl"
    results.write_text("".join(dumps_line(r) for r in rows))
    build_leaderboard(results, tmp_path / "lb", plots=False)
    readme = (tmp_path / "lb" / "README.md").read_text(encoding="utf-8")
    assert "## Provenance" in readme and flagged in readme
    assert (
        json.loads(results.read_text().splitlines()[3])["provenance"]["dependencies"]["scipy"]
        == "1.15.0"
    )
