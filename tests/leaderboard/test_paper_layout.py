"""The paper-layout tracking tables: data set x method over sequences and trials, the
paper's numbers in brackets, runs paired by sequence and trial across groups."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from stereoloc_gym.bench.results import dumps_line
from stereoloc_gym.leaderboard.build import build_leaderboard
from stereoloc_gym.leaderboard.paper_layout import (
    by_dataset,
    collect_runs,
    comparisons,
    layout_parts,
)
from stereoloc_gym.leaderboard.stats import paired_permutation_p


def _row(
    group: str,
    dataset: str,
    opt: str,
    seq: int,
    seed: int,
    err_m: float,
    tables: list[str],
    params: dict | None = None,
    extra: dict | None = None,
) -> dict:
    overrides = {"world": {"seed": 100 + seq}, "route": {"seed": seq}, **(extra or {})}
    return {
        "cell_id": f"{group}-{opt}-{seq}-{seed}-{sorted((params or {}).items())}",
        "suite": "paper", "group": group, "table": tables[0], "tables": tables,
        "dataset": dataset, "scenario": "urban_grid", "optimizer": opt, "seed": seed,
        "overrides": overrides, "optimizer_params": params or {}, "status": "ok",
        "error": None, "wall_time_s": 3600.0, "finished_at": "x", "executor": "inline",
        "versions": {},
        "summary": {
            "frames": 300, "mean_translation_m": err_m, "capped_mean_translation_m": err_m,
            "mean_feature_space": 2 * err_m, "mean_rotation_deg": err_m,
            "mean_rotation_deg_tracked": err_m, "recall_0.5m_5deg": float(err_m < 0.5),
            "diverged": err_m > 5, "ms_per_frame": 50.0, "evaluations_per_frame": 250.0,
            "divergence_m": 10.0, "frames_missed": 0,
        },
    }  # fmt: skip


def _suite_rows() -> list[dict]:
    """D1: 4 sequences x 3 trials of mpml, pf, spsl (table3/5/6); D2: 2 x 3; the PF
    ablation on D1 (pf without odometry) in groups of its own."""
    rng = np.random.default_rng(7)
    t356 = ["table3", "table5", "table6"]
    rows = []
    for ds, nseq in (("D1", 4), ("D2", 2)):
        for seq in range(1, nseq + 1):
            g = f"t3-{ds}-seq{seq}"
            for seed in range(3):
                rows.append(_row(g, ds, "pf", seq, seed, 0.2 + 0.01 * rng.random(), t356))
                rows.append(_row(g, ds, "mpml", seq, seed, 1.0 + rng.random(), t356))
                rows.append(_row(g, ds, "spsl", seq, seed, 7.0 + rng.random(), t356))
                if ds == "D1":
                    rows.append(
                        _row(
                            f"ab-D1-seq{seq}",
                            ds,
                            "pf",
                            seq,
                            seed,
                            9.0 + rng.random(),
                            ["ablation"],
                            params={"motion_model": "random_walk"},
                        )
                    )
    return rows


def test_feature_space_by_data_set_with_paper_numbers():
    rows = _suite_rows()
    parts = dict(layout_parts("table3", rows))
    t = parts["By data set, the paper's layout (7-dim feature-space error):"]
    assert t.header == ["data set", "sequences × trials", "mpml", "pf"]  # spsl is table 5's
    d1 = dict(zip(t.header, t.rows[0], strict=True))
    assert d1["sequences × trials"] == "4 × 3"
    fs = np.array([r["summary"]["mean_feature_space"] for r in rows if r["dataset"] == "D1"
                   and r["optimizer"] == "pf" and not r["optimizer_params"]])  # fmt: skip
    assert fs.size == 12
    assert d1["pf"] == f"{fs.mean():.3f} ({fs.var(ddof=1):.3g}) [0.89]"
    assert d1["mpml"].endswith("[0.23]")
    d2 = dict(zip(t.header, t.rows[1], strict=True))
    assert d2["data set"] == "D2" and d2["sequences × trials"] == "2 × 3"
    assert d2["pf"].endswith("[1.3]")
    t5 = dict(layout_parts("table5", rows))[
        "By data set, the paper's layout (7-dim feature-space error):"
    ]
    assert t5.header == ["data set", "sequences × trials", "mpml", "spsl"]
    assert t5.rows[0][3].endswith("[0.63]") and "[" not in t5.rows[0][2]  # nothing invented


def test_paired_tests_pair_by_sequence_and_trial():
    rows = _suite_rows()
    tests = dict(layout_parts("table3", rows))["Paired tests:"]
    d1 = [r for r in tests.rows if r[0] == "D1"]
    assert [(r[1], r[2]) for r in d1] == [("mpml", "pf")]
    pf = sorted((r["overrides"]["world"]["seed"], r["seed"], r["summary"][
        "capped_mean_translation_m"]) for r in rows if r["dataset"] == "D1"
        and r["optimizer"] == "pf" and not r["optimizer_params"])  # fmt: skip
    mp = sorted((r["overrides"]["world"]["seed"], r["seed"], r["summary"][
        "capped_mean_translation_m"]) for r in rows if r["dataset"] == "D1"
        and r["optimizer"] == "mpml")  # fmt: skip
    a, b = [x[2] for x in mp], [x[2] for x in pf]
    p = paired_permutation_p(a, b)
    assert p == pytest.approx(2 / 4096)  # 12 pairs, all one way
    assert d1[0][3:6] == ["12", f"{np.mean(np.subtract(a, b)):.3f}", "0 of 12"]
    assert d1[0][6] == f"{p:.1e}"


def test_ablation_pairs_with_its_reference_in_other_groups():
    rows = _suite_rows()
    runs = collect_runs("ablation", rows)
    names = {r.method for r in runs}
    assert names == {"pf", "pf · motion_model=random_walk"}  # no mpml or spsl pulled in
    ms = by_dataset(runs)["D1"]
    assert [(a.name, b.name) for a, b in comparisons(ms)] == [
        ("pf", "pf · motion_model=random_walk")
    ]
    tests = dict(layout_parts("ablation", rows))["Paired tests:"]
    assert tests.rows[0][1:6] == ["pf", "pf · motion_model=random_walk", "12",
                                  tests.rows[0][4], "12 of 12"]  # fmt: skip


def test_an_override_that_differs_between_paired_runs_names_the_method():
    rows = []
    for seq in (1, 2):
        for seed in range(3):
            for prune, err in ((True, 0.3), (False, 0.5 + 0.1 * seed)):
                r = _row(
                    f"t2-D1-seq{seq}-{'pruned' if prune else 'unpruned'}",
                    "D1",
                    "mpml",
                    seq,
                    seed,
                    err,
                    ["table2"],
                    extra={"stereo": {"prune": prune}},
                )
                rows.append(r)
    runs = collect_runs("table2", rows)
    assert {r.method for r in runs} == {"mpml · stereo.prune=true", "mpml · stereo.prune=false"}
    tests = dict(layout_parts("table2", rows))["Paired tests:"]
    assert len(tests.rows) == 1 and tests.rows[0][3] == "6"
    assert tests.rows[0][5] in ("6 of 6", "0 of 6")


def test_cost_table_and_the_leaderboard_files(tmp_path: Path):
    rows = _suite_rows()
    (tmp_path / "results.jsonl").write_text("".join(dumps_line(r) for r in rows),
                                            encoding="utf-8")  # fmt: skip
    build_leaderboard(tmp_path / "results.jsonl", tmp_path / "out", plots=False)
    readme = (tmp_path / "out" / "README.md").read_text(encoding="utf-8")
    assert "### Ablations — what decides MPML vs PF" in readme
    t6 = readme.split("### Table 6", 1)[1].split("\n### ", 1)[0]
    assert "By data set, cost per frame and wall time:" in t6 and "Paired tests:" not in t6
    tables = tmp_path / "out" / "tables"
    with (tables / "table3-4.csv").open(encoding="utf-8", newline="") as f:
        got = list(csv.reader(f))
    assert got[0][:3] == ["data set", "A", "B"]
    with (tables / "table3-3.csv").open(encoding="utf-8", newline="") as f:
        metric = {(r[0], r[1]): r for r in csv.reader(f)}
    # 12 runs of 1 h each: the wall time of D1's pf is 12 h
    assert metric[("D1", "pf")][2] == "12" and metric[("D1", "pf")][-1] == "12.00"
    assert ("D1", "spsl") not in metric  # table 5's
    with (tables / "table5-3.csv").open(encoding="utf-8", newline="") as f:
        metric5 = {(r[0], r[1]): r for r in csv.reader(f)}
    assert metric5[("D1", "spsl")][6] == "12 of 12" and metric5[("D1", "mpml")][6] == "0 of 12"


def test_rows_of_an_old_content_are_not_counted():
    """A results file keeps the rows of a cell's old content (the bench never deletes):
    with old and new rows of the same cells, the tables count each run once, the new."""
    t356 = ["table3", "table5", "table6"]
    rows = []
    contents = (("old", "2026-12-01T00:00:00", 9.0), ("new", "2026-12-20T00:00:00", 0.2))
    for content, finished, err in contents:
        for seq in (1, 2):
            for seed in (0, 1, 2):
                r = _row(f"t3-D1-seq{seq}", "D1", "pf", seq, seed, err, t356)
                r["cell_id"] += f".{content}"
                r["scenario_hash"], r["finished_at"] = content, finished
                rows.append(r)
    rows = rows[3:] + rows[:3]  # the file's order does not decide
    runs = collect_runs("table3", rows)
    assert len(runs) == 6
    assert {r.summary["capped_mean_translation_m"] for r in runs} == {0.2}
