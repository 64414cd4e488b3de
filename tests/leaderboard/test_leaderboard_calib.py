"""The leaderboard's calibration table, from a small hand-written results file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from stereoloc_gym.bench.results import dumps_line
from stereoloc_gym.leaderboard.build import build_leaderboard
from stereoloc_gym.leaderboard.calibration import calibration_table, is_calibration

OLD = Path(__file__).parents[1] / "data" / "leaderboard" / "results.jsonl"


def _row(group: str, opt: str, seed: int, fs: float, prune: bool = True,
         status: str = "ok", tables: tuple[str, ...] = ("table1",)) -> dict:  # fmt: skip
    summary = None
    if status == "ok":
        summary = {
            "task": "calibration", "feature_space": fs, "translation_mm": 1000 * fs,
            "rotation_deg": fs / 10, "evaluations": 500, "budget": 500,
            "wall_time_s": 2.0 + seed, "frames": 15, "prune": prune, "cost": 1.0,
            "true_cost": 1.1, "vehicle_T_camera_xyzrpy": [1, 0, -0.1, 0, 0, 0],
        }  # fmt: skip
    return {
        "cell_id": f"{group}.urban_grid.{opt}.s{seed}.0", "suite": "t", "group": group,
        "table": tables[0] if tables else "", "tables": list(tables), "dataset": "calib",
        "scenario": "urban_grid", "optimizer": opt, "seed": seed,
        "overrides": {"stereo": {"prune": prune}}, "optimizer_params": {}, "status": status,
        "error": None if status == "ok" else "CalibrationError: too few frames\nTraceback",
        "summary": summary, "wall_time_s": 5.0, "finished_at": "x", "executor": "inline",
        "versions": {}, "task": "calibration", "calibration": {"frames": 15, "budget": 500},
    }  # fmt: skip


ROWS = (
    [_row("p", "pso", k, v) for k, v in enumerate((0.1, 0.2, 0.3))]
    + [_row("p", "ga", k, v) for k, v in enumerate((0.4, 0.6, 0.8))]
    + [_row("p", "sa", 0, 0.0, status="failed")]
    + [_row("u", "pso", k, v, prune=False, tables=("table2",)) for k, v in enumerate((0.5, 0.7))]
)


def _lines(table) -> dict[tuple[str, str], list[str]]:
    return {(r[0], r[2]): r for r in table.rows}


def test_calibration_table_numbers():
    t = calibration_table(ROWS)
    rows = _lines(t)
    pso = rows[("p", "pso")]
    assert pso[1] == "yes" and pso[3] == "3"
    assert pso[4] == "0.2000" and pso[5] == "0.01000"  # mean, variance (ddof 1)
    assert pso[6] == "200.0 ± 100.0" and pso[8] == "500" and pso[9] == "3.00 ± 1.00"
    ga = rows[("p", "ga")]
    assert ga[4] == "0.6000" and math.isclose(float(ga[5]), np.var([0.4, 0.6, 0.8], ddof=1))
    assert rows[("u", "pso")][1] == "no"
    # optimizers ranked by mean feature-space error within a group; the failed cell shown
    names = [r[2] for r in t.rows if r[0] == "p"]
    assert names == ["pso", "ga", "sa"]
    failed = [r for r, c in zip(t.rows, t.classes, strict=True) if c == "failed"]
    assert len(failed) == 1 and "failed: CalibrationError: too few frames" in failed[0][4]


def test_page_has_calibration_and_paper_tables_and_old_rows_still_build(tmp_path):
    old = OLD.read_text(encoding="utf-8")
    p = tmp_path / "results.jsonl"
    p.write_text(old + "".join(dumps_line(r) for r in ROWS), encoding="utf-8")
    build_leaderboard(p, tmp_path / "lb", plots=False)
    readme = (tmp_path / "lb" / "README.md").read_text(encoding="utf-8")
    calib = readme.split("## Calibration of vehicle_T_camera\n", 1)[1].split("\n## ", 1)[0]
    assert "| p | yes | pso | 3 | 0.2000 | 0.01000 |" in calib
    t1 = readme.split("### Table 1", 1)[1].split("\n### ", 1)[0]
    assert "| p | yes | pso | 3 | 0.2000 |" in t1 and t1.rstrip().count("0.62 ± 0.08") == 1
    assert "| u |" not in t1  # the unpruned group is tagged table2 only
    t2 = readme.split("### Table 2", 1)[1].split("\n## ", 1)[0]
    assert "| u | no | pso | 2 |" in t2
    # the old (tracking-only) rows still make their groups; calibration rows make none
    assert sum(not is_calibration(r) for r in map(json.loads, old.splitlines())) > 0
    assert "## urban_grid · p" not in readme
    html = (tmp_path / "lb" / "index.html").read_text(encoding="utf-8")
    assert '<h2 id="calibration">Calibration of vehicle_T_camera</h2>' in html


def test_commands_name_the_groups_of_a_partial_suite(tmp_path):
    rows = [_row("t1-pruned-pso", "pso", 0, 0.1), _row("t1-pruned-ga-sa", "ga", 0, 0.2)]
    for r in rows:
        r["suite"] = "paper"
    p = tmp_path / "results.jsonl"
    p.write_text("".join(dumps_line(r) for r in rows), encoding="utf-8")
    build_leaderboard(p, tmp_path / "lb", plots=False)
    readme = (tmp_path / "lb" / "README.md").read_text(encoding="utf-8")
    assert (
        "stereoloc bench --suite paper --group t1-pruned-ga-sa --group t1-pruned-pso "
        "--workers 2\nstereoloc leaderboard runs/paper/results.jsonl --out leaderboard/paper"
    ) in readme
