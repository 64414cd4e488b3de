"""Cross-scenario summary and budget sweeps: pure functions on known numbers."""

from __future__ import annotations

import math

import pytest

from stereoloc_gym.leaderboard.anytime import budget_of, budget_sweeps, sweep_table
from stereoloc_gym.leaderboard.stats import group_cells
from stereoloc_gym.leaderboard.summary import (
    PRIMARY,
    cross_summary,
    group_scores,
    rank_table,
    seed_mean,
    win_table,
)


def _cell(opt: str, seed: int, recall: object, *, scenario: str = "s", status: str = "ok",
          overrides: dict | None = None) -> dict:  # fmt: skip
    summary = None if status != "ok" else ({} if recall is None else {PRIMARY: recall})
    return {"cell_id": f"{scenario}-{opt}-{seed}-{overrides}", "scenario": scenario,
            "optimizer": opt, "seed": seed, "status": status, "summary": summary,
            "suite": "t", "group": "g", "overrides": overrides or {}}  # fmt: skip


def test_seed_mean_uses_ok_cells_with_a_number_only():
    cells = [
        _cell("a", 0, 0.2), _cell("a", 1, 0.4), _cell("a", 2, 0.9, status="failed"),
        _cell("b", 0, None), _cell("c", 0, True), _cell("d", 0, math.nan), _cell("e", 0, 1),
    ]  # fmt: skip
    assert seed_mean(cells) == {"a": pytest.approx(0.3), "e": 1.0}


def test_group_scores_per_group_and_empty_groups_left_out():
    rows = [_cell("a", 0, 0.5, scenario="x"), _cell("b", 0, 0.7, scenario="x"),
            _cell("a", 0, None, scenario="y")]  # fmt: skip
    scores = group_scores(group_cells(rows))
    assert list(scores.values()) == [{"a": 0.5, "b": 0.7}]


def test_mean_rank_with_ties_averaged_and_win_matrix():
    scores = {
        "g1": {"a": 0.9, "b": 0.5, "c": 0.1},  # a 1, b 2, c 3
        "g2": {"a": 0.4, "b": 0.4, "c": 0.8},  # c 1, a and b tie at 2.5
        "g3": {"a": 0.7, "b": 0.6, "c": 0.6},  # a 1, b and c tie at 2.5
    }
    cs = cross_summary(scores)
    assert cs.groups == ["g1", "g2", "g3"] and cs.n_groups == 3
    assert cs.mean_rank == pytest.approx({"a": 4.5 / 3, "b": 7 / 3, "c": 6.5 / 3})
    assert cs.ranked == ["a", "c", "b"]
    assert cs.wins[("a", "b")] == (2, 3)  # a tie is no win
    assert cs.wins[("b", "a")] == (0, 3)
    assert cs.wins[("c", "a")] == (1, 3) and cs.wins[("c", "b")] == (1, 3)
    assert ("a", "a") not in cs.wins
    rank = rank_table(cs)
    assert [r[:3] for r in rank.rows] == [["1", "a", "1.50"], ["2", "c", "2.17"],
                                          ["3", "b", "2.33"]]  # fmt: skip
    assert rank.rows[0][3] == str(2 + 2)  # a beats b twice and c twice
    assert "over the 3 groups" in rank.notes[0]
    wins = win_table(cs)
    assert wins.header == ["tracker", "a", "b", "c"]
    assert wins.rows[0] == ["a", "—", "2/3", "2/3"]


def test_mean_rank_only_over_groups_that_share_the_trackers():
    scores = {
        "g1": {"a": 0.9, "b": 0.5},
        "g2": {"a": 0.2, "b": 0.6},
        "g3": {"a": 0.9, "b": 0.1, "c": 0.95},
        "g4": {"c": 0.3},  # one tracker alone: nothing to rank
        "g5": {"d": math.nan, "a": 0.1},  # NaN counts as absent
    }
    cs = cross_summary(scores)
    # {a, b} in 3 groups (3 x 2) beats {a, b, c} in 1 group (1 x 3)
    assert cs.ranked == ["a", "b"] and cs.groups == ["g1", "g2", "g3"]
    assert cs.mean_rank == pytest.approx({"a": 4 / 3, "b": 5 / 3})
    assert cs.trackers == ["a", "b", "c"] and cs.n_groups == 5
    assert cs.wins[("c", "a")] == (1, 1) and cs.wins[("b", "c")] == (0, 1)
    assert "all 2 of these trackers" in rank_table(cs).notes[0]
    assert "5 groups report" in rank_table(cs).notes[0]


def test_no_shared_group_gives_an_empty_summary():
    cs = cross_summary({"g1": {"a": 0.5}, "g2": {"b": 0.5}})
    assert cs.ranked == [] and cs.groups == [] and cs.wins == {}
    assert cross_summary({}).ranked == []


def test_budget_of_reads_the_nested_override():
    assert budget_of({"overrides": {"tracker": {"budget": 50}}}) == 50.0
    assert budget_of({"overrides": {"tracker": {"other": 1}}}) is None
    assert budget_of({"overrides": {"tracker": {"budget": True}}}) is None
    assert budget_of({"overrides": {}}) is None and budget_of({}) is None


def test_budget_sweeps_group_rows_differing_only_in_the_budget():
    rows = []
    for b, (ra, rb) in {25: (0.1, 0.3), 100: (0.5, 0.4), 1000: (0.9, 0.6)}.items():
        for seed in (0, 1):
            ov = {"tracker": {"budget": b}, "gnss": {"rate": 1}}
            rows.append(_cell("a", seed, ra + 0.02 * seed, overrides=ov))
            if b != 100:
                rows.append(_cell("b", seed, rb, overrides=ov))
    # another setting of gnss: its own sweep; a single budget: no sweep
    rows += [_cell("a", 0, 0.2, overrides={"tracker": {"budget": 25}, "gnss": {"rate": 2}}),
             _cell("a", 0, 0.3, overrides={"tracker": {"budget": 50}, "gnss": {"rate": 2}}),
             _cell("a", 0, 0.3, scenario="lone", overrides={"tracker": {"budget": 50}}),
             _cell("a", 0, 0.3)]  # fmt: skip
    sweeps = budget_sweeps(rows)
    assert len(sweeps) == 2
    s = next(x for x in sweeps if '"rate":1' in x.title)
    assert s.budgets == [25.0, 100.0, 1000.0]
    assert s.points["a"] == [(25.0, pytest.approx(0.11), 2), (100.0, pytest.approx(0.51), 2),
                             (1000.0, pytest.approx(0.91), 2)]  # fmt: skip
    assert [p[0] for p in s.points["b"]] == [25.0, 1000.0]
    t = sweep_table(s)
    assert t.header == ["tracker", "budget 25", "budget 100", "budget 1000"]
    assert t.rows == [["a", "0.110", "0.510", "0.910"], ["b", "0.300", "—", "0.600"]]
    assert len({x.sid for x in sweeps}) == 2


def test_budget_sweep_without_the_metric_is_left_out():
    rows = [_cell("a", 0, None, overrides={"tracker": {"budget": b}}) for b in (25, 50)]
    assert budget_sweeps(rows) == []


def test_the_shipped_full_suite_makes_one_sweep_of_its_budget_groups():
    """A suite gives each budget its own group (one overrides table per group): the
    groups of one table tag whose overrides differ only in the budget are one sweep."""
    from stereoloc_gym.bench.suites import load_suite

    rows = []
    for c in load_suite("full").cells():
        if "anytime" in c.tables:
            budget = c.overrides["tracker"]["budget"]
            rows.append({**_cell(c.optimizer, c.seed, min(1.0, budget / 1000.0),
                                 overrides=c.overrides),
                         "group": c.group, "table": c.table, "suite": "full",
                         "dataset": c.dataset})  # fmt: skip
    (s,) = budget_sweeps(rows)
    assert s.budgets == [25.0, 50.0, 100.0, 250.0, 500.0, 1000.0]
    assert sorted(s.points) == ["mpml", "pf", "pso"]
    assert [p[1] for p in s.points["pf"]] == pytest.approx([0.025, 0.05, 0.1, 0.25, 0.5, 1.0])
