"""Self-maps are labelled in every leaderboard table that ranks rows on them.

Rows carry ``map`` (``{"kind", "self_map"}``, written by the bench worker); a group on a
self-map says so in its title line, its table's notes, the overview's setting column,
the paper-style tables and the cross-group summary; a map from the drive's other frames
gets its own note; rows written before ``map`` existed get no label.
"""

from __future__ import annotations

from pathlib import Path

from stereoloc_gym.bench.results import dumps_line
from stereoloc_gym.leaderboard.anytime import budget_sweeps, sweep_table
from stereoloc_gym.leaderboard.build import build_leaderboard
from stereoloc_gym.leaderboard.group_tables import group_table, overview_table, paper_table
from stereoloc_gym.leaderboard.stats import MAP_NOTES, SELF_MAP_NOTE, group_cells, map_note

SELF = {"kind": "stereo", "self_map": True}
OTHER = {"kind": "stereo_other_frames", "self_map": False}


def _row(scenario: str, opt: str, seed: int, recall: float, mp: dict | None, **kw) -> dict:
    summary = {"frames": 10, "recall_0.5m_5deg": recall, "mean_translation_m": 1 - recall,
               "capped_mean_translation_m": 1 - recall, "ms_per_frame": 10.0,
               "evaluations_per_frame": 100.0, "success": True}  # fmt: skip
    row = {
        "cell_id": f"{scenario}-{opt}-s{seed}-{kw.get('overrides')}", "suite": "real",
        "group": scenario, "table": "table3", "tables": ["table3"], "dataset": scenario,
        "scenario": scenario, "optimizer": opt, "seed": seed, "overrides": {},
        "optimizer_params": {}, "status": "ok", "error": None, "summary": summary,
        "wall_time_s": 1.0, "finished_at": "x", "executor": "inline", "versions": {},
    }  # fmt: skip
    row.update(kw)
    if mp is not None:
        row["map"] = mp
    return row


def _rows(scenario: str, mp: dict | None) -> list[dict]:
    return [_row(scenario, o, k, r + 0.01 * k, mp) for o, r in (("pf", 0.8), ("mpml", 0.6))
            for k in range(3)]  # fmt: skip


def test_map_note_by_row():
    assert map_note(_rows("a", SELF)) == SELF_MAP_NOTE
    assert map_note(_rows("a", OTHER)) == MAP_NOTES["stereo_other_frames"]
    assert map_note(_rows("a", {"kind": "mesh", "self_map": False})) == ""
    assert map_note(_rows("a", None)) == ""  # older rows: nothing is claimed


def test_group_overview_and_paper_tables_label_the_self_map():
    rows = _rows("self06", SELF) + _rows("turn01", OTHER) + _rows("plain", None)
    groups = {g.scenario: g for g in group_cells(rows)}
    self_g, other_g, plain_g = groups["self06"], groups["turn01"], groups["plain"]
    assert SELF_MAP_NOTE in self_g.subtitle
    assert f"Map: {SELF_MAP_NOTE}." in group_table(self_g).notes
    assert any(MAP_NOTES["stereo_other_frames"] in n for n in group_table(other_g).notes)
    assert SELF_MAP_NOTE not in " ".join(group_table(other_g).notes)
    assert not any(n.startswith("Map:") for n in group_table(plain_g).notes)
    setting = {r[0]: r[1] for r in overview_table(list(groups.values())).rows}
    assert SELF_MAP_NOTE in setting["self06"] and SELF_MAP_NOTE not in setting["turn01"]
    paper = paper_table("table3", rows)
    datasets = {r[0]: r[1] for r in paper.rows}
    assert datasets == {"self06": "self06 (self-map)", "turn01": "turn01", "plain": "plain"}
    assert any(SELF_MAP_NOTE in n for n in paper.notes)


def test_budget_sweep_table_labels_the_self_map():
    rows = [_row("s", "pf", 0, 0.5 + b / 1000, SELF, overrides={"tracker": {"budget": b}},
                 group=f"b{b}", table="sweep", tables=["sweep"])
            for b in (50, 100)]  # fmt: skip
    (sweep,) = budget_sweeps(rows)
    assert f"Map: {SELF_MAP_NOTE}." in sweep_table(sweep).notes


def test_built_page_says_self_map_in_the_group_and_summary(tmp_path: Path):
    rows = _rows("self06", SELF) + _rows("turn01", OTHER)
    results = tmp_path / "results.jsonl"
    results.write_text("".join(dumps_line(r) for r in rows), encoding="utf-8")
    build_leaderboard(results, tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text(encoding="utf-8")
    self_part = readme.split("## self06", 1)[1].split("\n## ", 1)[0]
    assert "self-map: the map is built from the localized frames" in self_part
    turn_part = readme.split("## turn01", 1)[1].split("\n## ", 1)[0]
    assert "self-map: the map is built" not in turn_part
    assert "not a self-map" in turn_part
    summary = readme.split("self-map (the map is built from the localized frames): ", 1)
    assert len(summary) == 2 and summary[1].startswith("self06")
    html = (tmp_path / "out" / "index.html").read_text(encoding="utf-8")
    assert html.count("self-map: the map is built from the localized frames") >= 2
