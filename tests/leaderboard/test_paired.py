"""Paired tests across groups of a results file (stereoloc_gym.leaderboard.paired)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stereoloc_gym.errors import InvalidValueError
from stereoloc_gym.leaderboard.paired import Side, compare, main, paired_table

PAPER = Path(__file__).parents[2] / "leaderboard" / "paper" / "results.jsonl"


def _row(group, opt, world, seed, err, status="ok"):
    return {
        "cell_id": f"{group}.{opt}.{world}.{seed}",
        "status": status,
        "group": group,
        "optimizer": opt,
        "scenario": "urban_grid",
        "seed": seed,
        "overrides": {"world": {"seed": world}, "route": {"seed": 1}},
        "summary": {"capped_mean_translation_m": err} if status == "ok" else None,
    }


def _rows():
    rows = []
    for w in (1, 2):
        for s in (0, 1):
            rows.append(_row(f"t3-seq{w}", "pf", w, s, 0.1 * w + 0.01 * s))
            rows.append(_row(f"ab-seq{w}-wide", "mpml", w, s, 0.1 * w + 0.01 * s - 0.05))
    rows.append(_row("ab-seq3-wide", "mpml", 3, 0, 0.0))  # no pf run to pair with
    rows.append(_row("t3-seq3", "pf", 3, 0, 0.0, status="failed"))
    return rows


def test_sides_pair_by_sequence_and_trial_across_groups():
    c = compare(_rows(), Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"))
    assert c.pairs == 4 and c.a_better == 4
    assert c.mean_a == pytest.approx(c.mean_b - 0.05)
    assert c.p == pytest.approx(2 / 16)  # the smallest p with 4 pairs
    table = paired_table([c, compare(_rows(), Side("t3-*", "pf"), Side("t3-*", "pf"))])
    assert table.rows[1][-2:] == ["1", "1"]  # A against itself: no difference


def test_only_the_trials_asked_for():
    c = compare(_rows(), Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"), seeds=[1])
    assert c.pairs == 2 and c.a_better == 2
    assert c.mean_b == pytest.approx((0.11 + 0.21) / 2)  # the seed-1 runs of seq1, seq2
    with pytest.raises(InvalidValueError, match="no ok runs"):
        compare(_rows(), Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"), seeds=[7])


def test_better_follows_the_metric_direction():
    """A recall is better when larger: the count flips, the p and the means do not."""
    rows = _rows()
    for r in rows:
        if r["summary"]:
            r["summary"]["recall_0.5m_5deg"] = 1.0 - r["summary"]["capped_mean_translation_m"]
    err = compare(rows, Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"))
    rec = compare(rows, Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"), "recall_0.5m_5deg")
    assert err.a_better == rec.a_better == 4  # mpml has the smaller error, the larger recall
    assert rec.p == pytest.approx(err.p)
    assert rec.mean_a == pytest.approx(rec.mean_b + 0.05)


def test_on_the_committed_d1_runs_mpml_against_pf():
    """The paper suite's results file: all 12 D1 sequence-trial pairs, PF ahead in each."""
    rows = [json.loads(line) for line in PAPER.read_text().splitlines() if line.strip()]
    c = compare(rows, Side.parse("t3-D1-*:mpml"), Side.parse("t3-D1-*:pf"))
    assert c.pairs == 12 and c.a_better == 0
    assert c.p == pytest.approx(2 / 4096)
    assert c.mean_a > 1.0 > 0.5 > c.mean_b


def test_bad_sides_are_named():
    with pytest.raises(InvalidValueError, match="GROUP_PATTERN:OPTIMIZER"):
        Side.parse("t3-D1-*")
    with pytest.raises(InvalidValueError, match="no ok runs"):
        compare(_rows(), Side("t3-*", "apf"), Side("t3-*", "pf"))
    with pytest.raises(InvalidValueError, match="share no sequence"):
        compare(_rows(), Side("ab-seq3-*", "mpml"), Side("t3-seq1", "pf"))


def test_cli_prints_the_table(tmp_path, capsys):
    path = tmp_path / "results.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in _rows()))
    assert main([str(path), "ab-*-wide:mpml", "t3-*:pf"]) == 0
    out = capsys.readouterr().out
    assert "| ab-\\*-wide:mpml | t3-\\*:pf | 4 |" in out and "4 of 4" in out
    assert main([str(path), "ab-*-wide:mpml", "t3-*:pf", "--seed", "0"]) == 0
    assert "| ab-\\*-wide:mpml | t3-\\*:pf | 2 |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main([str(path), "ab-*-wide:mpml"])
    assert main([str(path), "ab-*-wide:mpml", "t3-*:apf"]) == 2  # an error, not a traceback
    err = capsys.readouterr().err
    assert "error: comparison side t3-*:apf: no ok runs" in err and "Traceback" not in err
    assert main([str(tmp_path / "none.jsonl"), "ab-*-wide:mpml", "t3-*:pf"]) == 2
    assert "none.jsonl" in capsys.readouterr().err


def test_rows_of_an_old_content_are_not_paired():
    """The rows of a cell's old content (kept in the file) do not stand in for runs the
    new content has not computed yet, nor count twice where it has."""
    new = _rows()
    old = []
    for r in _rows():
        if r["status"] == "ok":
            r = {**r, "cell_id": r["cell_id"] + ".old", "scenario_hash": "old",
                 "finished_at": "2026-12-01T00:00:00",
                 "summary": {"capped_mean_translation_m": 9.0}}  # fmt: skip
            old.append(r)
    for r in new:
        r["scenario_hash"], r["finished_at"] = "new", "2026-12-20T00:00:00"
    partial = [r for r in new if not (r["group"] == "t3-seq2" and r["seed"] == 1)]
    c = compare(old + partial, Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"))
    assert c.pairs == 3 and c.mean_b < 1.0  # the missing new pf run is not the old one
    c = compare(old + new, Side.parse("ab-*-wide:mpml"), Side.parse("t3-*:pf"))
    assert c.pairs == 4 and c.a_better == 4
