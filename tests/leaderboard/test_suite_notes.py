"""A shipped suite's notes on its leaderboard: shown for its own cells only."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from stereoloc_gym.bench.suites import SuiteError, load_suite
from stereoloc_gym.leaderboard.build import build_leaderboard, suite_notes
from stereoloc_gym.leaderboard.stats import newest_content, retired_groups, without_retired

FIXTURE = Path(__file__).resolve().parents[1] / "data" / "leaderboard"


def test_notes_are_shown_for_the_suites_own_cells_only():
    quick = load_suite("quick")
    assert quick.notes.startswith("Where each approach wins")
    cell = quick.cells()[0].cell_id
    assert suite_notes([{"suite": "quick", "base_id": cell}]) == quick.notes
    # another version of the suite (a cell it no longer has), or a suite from a path
    assert suite_notes([{"suite": "quick", "base_id": "quick.urban_grid.pso.s99.x"}]) == ""
    assert suite_notes([{"suite": "my_suite", "base_id": cell}]) == ""


def test_leaderboard_page_carries_the_notes(tmp_path):
    data = tmp_path / "data"
    shutil.copytree(FIXTURE, data, ignore=shutil.ignore_patterns("expected"))
    rows = [json.loads(x) for x in (data / "results.jsonl").read_text().splitlines()]
    rows[0]["base_id"] = load_suite("quick").cells()[0].cell_id  # one cell of quick
    (data / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    index = build_leaderboard(data / "results.jsonl", tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "## What the numbers say" in readme
    assert readme.index("## What the numbers say") < readme.index("## How this was made")
    assert load_suite("quick").notes in readme
    page = index.read_text()
    assert '<h2 id="notes">What the numbers say</h2>' in page
    assert "<li>The seed papers report 0.324 m" in page  # a "- " item becomes a list item


def test_notes_must_be_a_string(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "bad"\nnotes = 3\nseeds = [0]\noptimizers = ["pf"]\n'
        '[[groups]]\nname = "g"\ntable = "t"\nscenario = "urban_grid"\n'
    )
    with pytest.raises(SuiteError, match="notes"):
        load_suite(bad)


def _quick_rows() -> list[dict]:
    rows = [json.loads(x) for x in (FIXTURE / "results.jsonl").read_text().splitlines()]
    cells = load_suite("quick").cells()
    for r, c in zip(rows, cells, strict=False):  # rows that are cells of quick as shipped
        if r["group"] == "core":
            r["base_id"], r["group"] = c.cell_id, c.group
    return rows


def test_rows_of_a_group_the_shipped_suite_no_longer_has_are_left_out(tmp_path):
    rows = _quick_rows()
    assert {r["group"] for r in rows} == {"quick", "table3"}
    assert retired_groups(rows) == {"quick": ["table3"]}
    kept = without_retired(rows)
    assert kept == [r for r in rows if r["group"] == "quick"] and len(kept) < len(rows)
    assert {r["group"] for r in newest_content(rows)} == {"quick"}
    # another suite of the same groups, or a shipped suite's name with none of its
    # cells (a user's own suite, or an older version): every group stays
    mine = [dict(r, suite="my_suite") for r in rows]
    assert retired_groups(mine) == {} and without_retired(mine) == mine
    old = [r for r in rows if r["group"] == "table3"]
    assert retired_groups(old) == {}
    # the leaderboard says what it left out, and the results file keeps it
    data = tmp_path / "data"
    data.mkdir()
    text = "".join(json.dumps(r) + "\n" for r in rows)
    (data / "results.jsonl").write_text(text)
    index = build_leaderboard(data / "results.jsonl", tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "suite `quick` no longer has `table3`" in readme
    assert f"{len(kept)} benchmark cells" in readme
    assert "## urban_grid · table3" not in readme and "## urban_grid · quick" in readme
    assert "no longer has" in index.read_text()
    assert (data / "results.jsonl").read_text() == text
