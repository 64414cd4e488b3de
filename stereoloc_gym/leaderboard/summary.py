"""The cross-scenario summary: mean rank of each tracker over the groups and a win matrix.

Both are by the primary metric (:data:`PRIMARY`, the share of tracked frames within
0.5 m and 5 deg, higher is better), each tracker's mean over its ok seeds in a group.

* The mean rank is over the groups that share one set of trackers: of the groups'
  tracker sets (two trackers at least), the one held by the most groups times its size
  (ties: more groups, then the names), ranks taken among those trackers in each of
  those groups (rank 1 best, ties averaged).
* The win matrix counts, for every pair of trackers, the groups both have results in
  and in how many of them the first scores higher than the second.

Everything here is a pure function of the result rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import rankdata

from stereoloc_gym.core.scoring import PRIMARY_METRIC
from stereoloc_gym.leaderboard.stats import Group
from stereoloc_gym.leaderboard.tables import Table

#: The summary key every ranking here is by (higher is better).
PRIMARY = PRIMARY_METRIC


def tracker_of(row: Mapping) -> str:
    """The tracker (optimizer) name of a results row."""
    return str(row.get("optimizer"))


def seed_values(cells: Sequence[Mapping], key: str = PRIMARY) -> dict[str, list[float]]:
    """Per tracker, ``summary[key]`` of each of its ok cells that has a finite number
    there (booleans are not numbers here); trackers without any left out."""
    values: dict[str, list[float]] = {}
    for c in cells:
        v = (c.get("summary") or {}).get(key) if c.get("status") == "ok" else None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            continue
        values.setdefault(tracker_of(c), []).append(float(v))
    return dict(sorted(values.items()))


def seed_mean(cells: Sequence[Mapping], key: str = PRIMARY) -> dict[str, float]:
    """Per tracker, the mean of :func:`seed_values` (trackers without any left out)."""
    return {t: float(np.mean(v)) for t, v in seed_values(cells, key).items()}


def group_scores(groups: Sequence[Group], key: str = PRIMARY) -> dict[str, dict[str, float]]:
    """Per group id, :func:`seed_mean` of its cells; groups without any score left out."""
    out = {g.gid: seed_mean(g.cells, key) for g in groups}
    return {gid: s for gid, s in out.items() if s}


@dataclass(frozen=True)
class CrossSummary:
    """The mean ranks and the win matrix of :func:`cross_summary`.

    Attributes:
        ranked: the trackers the mean rank is over, best (lowest mean rank) first.
        groups: the group ids the mean rank is over, sorted.
        mean_rank: per tracker of ``ranked``, its mean rank (1 = best).
        trackers: every tracker with a score in some group, sorted by name.
        wins: per ordered pair ``(a, b)`` of ``trackers`` that share a group,
            ``(groups where a scores higher than b, groups both have scores in)``.
        n_groups: how many groups have a score at all.
    """

    ranked: list[str] = field(default_factory=list)
    groups: list[str] = field(default_factory=list)
    mean_rank: dict[str, float] = field(default_factory=dict)
    trackers: list[str] = field(default_factory=list)
    wins: dict[tuple[str, str], tuple[int, int]] = field(default_factory=dict)
    n_groups: int = 0


def _shared_set(scores: Mapping[str, Mapping[str, float]]) -> tuple[list[str], list[str]]:
    """The tracker set and its groups the mean rank is over (see the module doc)."""
    best: tuple[int, int, list[str], list[str]] | None = None
    for s in sorted({tuple(sorted(v)) for v in scores.values() if len(v) >= 2}):
        gids = sorted(g for g, v in scores.items() if set(s) <= set(v))
        cand = (len(gids) * len(s), len(gids), list(s), gids)
        if best is None or cand[:2] > best[:2]:
            best = cand
    return ([], []) if best is None else (best[2], best[3])


def cross_summary(scores: Mapping[str, Mapping[str, float]]) -> CrossSummary:
    """Mean ranks and the win matrix from per-group per-tracker scores (higher better).

    Args:
        scores: ``{group id: {tracker: score}}``, e.g. :func:`group_scores`; NaN
            scores count as absent.

    Returns:
        The :class:`CrossSummary`; empty when no group has two trackers.
    """
    clean = {g: {t: float(x) for t, x in v.items() if math.isfinite(x)} for g, v in scores.items()}
    clean = {g: v for g, v in clean.items() if v}
    shared, gids = _shared_set(clean)
    ranks: dict[str, list[float]] = {t: [] for t in shared}
    for g in gids:
        r = rankdata([-clean[g][t] for t in shared], method="average")
        for t, k in zip(shared, r, strict=True):
            ranks[t].append(float(k))
    mean_rank = {t: float(np.mean(v)) for t, v in ranks.items()}
    ranked = sorted(shared, key=lambda t: (mean_rank[t], t))
    trackers = sorted({t for v in clean.values() for t in v})
    wins: dict[tuple[str, str], tuple[int, int]] = {}
    for a in trackers:
        for b in trackers:
            both = [v for v in clean.values() if a in v and b in v]
            if a != b and both:
                wins[(a, b)] = (sum(v[a] > v[b] for v in both), len(both))
    return CrossSummary(ranked, gids, mean_rank, trackers, wins, len(clean))


def rank_table(cs: CrossSummary) -> Table:
    """The mean-rank table: rank, tracker, mean rank, groups won outright."""
    rows, classes = [], []
    for i, t in enumerate(cs.ranked):
        won = sum(cs.wins.get((t, o), (0, 0))[0] for o in cs.ranked if o != t)
        rows.append([str(i + 1), t, f"{cs.mean_rank[t]:.2f}", str(won)])
        classes.append("best" if i == 0 else "")
    note = (
        f"Mean rank by {PRIMARY} (mean over seeds; rank 1 best, ties averaged) over the "
        f"{len(cs.groups)} group{'s' if len(cs.groups) != 1 else ''} in which all "
        f"{len(cs.ranked)} of these trackers have results ({cs.n_groups} group"
        f"{'s' if cs.n_groups != 1 else ''} report {PRIMARY}); pairwise wins: the sum over "
        "the other trackers listed of the groups where this one scores higher."
    )
    return Table(["rank", "tracker", "mean rank", "pairwise wins"], rows, classes, [note])


def win_table(cs: CrossSummary) -> Table:
    """The win matrix: row tracker beats column tracker in ``k/n`` shared groups."""
    rows = []
    for a in cs.trackers:
        row = [a]
        for b in cs.trackers:
            k_n = cs.wins.get((a, b))
            row.append("—" if a == b or k_n is None else f"{k_n[0]}/{k_n[1]}")
        rows.append(row)
    note = (
        f"k/n: the row's tracker has the higher {PRIMARY} (mean over seeds) in k of the n "
        "groups both have results in; —: no shared group."
    )
    return Table(["tracker", *cs.trackers], rows, [""] * len(rows), [note], left=(0,))
