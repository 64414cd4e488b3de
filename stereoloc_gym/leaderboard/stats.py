"""Statistics of a leaderboard group: per-optimizer summaries and the paired comparison
with the best, Holm-corrected.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereoloc_gym.core.scoring import PRIMARY_METRIC, RECALL_THRESHOLDS, recall_key

#: Significance level of the comparisons against the best optimizer.
ALPHA = 0.05


def _num(v: Any) -> float:
    """A summary value as float; ``None`` / missing / bool-free NaN for absent numbers."""
    if v is None or isinstance(v, str):
        return math.nan
    return float(v)


def overrides_key(overrides: dict | None) -> str:
    """Canonical JSON of a cell's overrides (the grouping key)."""
    return json.dumps(overrides or {}, sort_keys=True, separators=(",", ":"))


def slug(text: str) -> str:
    """A filesystem-safe name: ``[A-Za-z0-9._-]`` only."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "group"


def table_tags(row: dict) -> list[str]:
    """The paper-table tags of a row: ``tables`` (a list), else its ``table`` tag."""
    tags = row.get("tables")
    if isinstance(tags, list) and tags:
        return sorted({str(t) for t in tags if t})
    return [str(row["table"])] if row.get("table") else []


def ok_rows_in_groups(rows: Sequence[dict], groups: Sequence[str]) -> Iterator[dict]:
    """The ok rows whose group matches one of the fnmatch patterns ``groups``, of each
    group's newest content only (:func:`newest_content`)."""
    for r in newest_content(rows):
        if r.get("status") == "ok" and any(fnmatch.fnmatch(str(r.get("group")), g)
                                           for g in groups):  # fmt: skip
            yield r


def method_label(row: dict) -> str:
    """``optimizer · key=value ...``: the optimizer and its parameters (sorted)."""
    params = row.get("optimizer_params") or {}
    return " · ".join([str(row.get("optimizer"))] + [f"{k}={v}" for k, v in sorted(params.items())])


#: How the leaderboard describes a map a log scenario built from its own drive.
SELF_MAP_NOTE = "self-map: the map is built from the localized frames"
#: Notes for the other map kinds of a log (by ``map.kind``).
MAP_NOTES = {
    "stereo_other_frames": (
        "map from the drive's other frames (stereo of the frames not localized, e.g. "
        "the even ones for the odd): not a self-map, but the same drive interleaved, "
        "a lower bar of a separate survey"
    ),
}


def map_note(rows: Sequence[dict]) -> str:
    """What the map of these rows is, for a table's title and notes (``""``: nothing
    to say, or rows written before ``map`` was recorded).

    A self-map (any row's ``map.self_map``) gets :data:`SELF_MAP_NOTE`; a map kind of
    :data:`MAP_NOTES` its note.
    """
    maps = [r["map"] for r in rows if isinstance(r.get("map"), dict)]
    if any(m.get("self_map") for m in maps):
        return SELF_MAP_NOTE
    notes = sorted({MAP_NOTES[str(m.get("kind"))] for m in maps if m.get("kind") in MAP_NOTES})
    return "; ".join(notes)


@dataclass
class Group:
    """The cells of one scenario (and dataset) under one bench group / table tag and
    one set of overrides."""

    scenario: str
    dataset: str
    name: str  # the bench's group name, else the table tag, else ""
    overrides: str
    cells: list[dict] = field(default_factory=list)
    #: the scenario hash of the ranked cells (``""``: rows without one, content unknown).
    content: str = ""
    #: rows of the group's key with other (older) scenario content: not ranked.
    left_out: list[dict] = field(default_factory=list)

    @property
    def gid(self) -> str:
        parts = [self.scenario]
        if self.dataset:
            parts.append(self.dataset)
        if self.name and self.name != self.scenario:
            parts.append(self.name)
        if self.overrides != "{}":
            parts.append(hashlib.sha1(self.overrides.encode()).hexdigest()[:8])
        return slug("-".join(parts))

    @property
    def title(self) -> str:
        t = self.scenario
        if self.name and self.name != self.scenario:
            t += f" · {self.name}"
        return t

    @property
    def map_note(self) -> str:
        """:func:`map_note` of the ranked cells."""
        return map_note(self.cells)

    @property
    def subtitle(self) -> str:
        parts = []
        if self.dataset:
            parts.append(f"dataset {self.dataset}")
        if self.map_note:
            parts.append(self.map_note)
        if self.overrides != "{}":
            parts.append(f"overrides {_variant(self.overrides)}")
        if self.left_out:
            n = len(self.left_out)
            parts.append(f"{n} row{'s' if n != 1 else ''} of older scenario content left out "
                         f"(ranked: content {self.content or 'unknown'})")  # fmt: skip
        return "; ".join(parts)

    def optimizers(self) -> list[str]:
        return sorted({str(c["optimizer"]) for c in self.cells})


def group_cells(rows: Sequence[dict]) -> list[Group]:
    """Rows grouped by (scenario, dataset, bench group or table tag, overrides), sorted.

    Rows of one group with different scenario content (``scenario_hash``: an edited
    scenario or file, another package version) are never ranked together: the group
    ranks the rows of its newest content (the latest ``finished_at``) and keeps the
    others in ``left_out``. Rows without a scenario hash (results written before content
    keys) count as one content, ``""`` (unknown).
    """
    groups: dict[tuple[str, str, str, str], Group] = {}
    for r in rows:
        name = r.get("group") or r.get("table") or ""
        key = (str(r["scenario"]), str(r.get("dataset") or ""), str(name),
               overrides_key(r.get("overrides")))  # fmt: skip
        g = groups.setdefault(key, Group(*key))
        g.cells.append(r)
    out = [groups[k] for k in sorted(groups)]
    for g in out:
        _keep_newest_content(g)
        g.cells.sort(key=lambda c: (str(c["optimizer"]), _seed_key(c), str(c["cell_id"])))
    return out


def newest_content(rows: Sequence[dict], groups: Sequence[Group] | None = None) -> list[dict]:
    """The rows of each group's newest content (:func:`group_cells`'s rule), in order.

    A results file keeps the rows of a cell's old content when its scenario changed (the
    bench appends the new rows and never deletes): the paper tables, the paired tests and
    the analyses must read the rows :func:`group_cells` ranks, or a run would count once
    for each content it was computed with.

    Args:
        rows: results rows.
        groups: ``group_cells(rows)`` where the caller has it already.
    """
    if groups is None:
        groups = group_cells(without_retired(rows))
    keep = {id(c) for g in groups for c in g.cells}
    return [r for r in rows if id(r) in keep]


def current_shipped_suites(rows: Sequence[dict]) -> list[tuple[str, Any, set[str]]]:
    """``(name, suite, cell ids)`` of the shipped suites (loaded by name) that some of
    ``rows`` (by their ``suite`` field) are cells of as shipped now (their ``base_id``
    among the suite's cells).

    A suite of a user's own, or an older version of a shipped one, whose rows share a
    shipped suite's name but none of its cells, is not among them.
    """
    from stereoloc_gym.bench.suites import load_suite, suite_names

    out = []
    for name in sorted({str(r.get("suite")) for r in rows} & set(suite_names())):
        suite = load_suite(name)
        ids = {c.cell_id for c in suite.cells()}
        if any(r.get("base_id") in ids for r in rows if r.get("suite") == name):
            out.append((name, suite, ids))
    return out


def retired_groups(rows: Sequence[dict]) -> dict[str, list[str]]:
    """Per shipped suite, the groups of ``rows`` that the suite as shipped now no longer
    has (sorted): a group renamed or removed from the suite file, whose rows the results
    file keeps. A group with a row that is a cell of the suite now is never retired.

    Only the suites of :func:`current_shipped_suites` count, so a suite of a user's own
    that shares a shipped suite's name keeps all its groups.
    """
    out: dict[str, list[str]] = {}
    for name, suite, ids in current_shipped_suites(rows):
        mine = [r for r in rows if r.get("suite") == name]
        names = {g.name for g in suite.groups}
        names |= {str(r.get("group")) for r in mine if r.get("base_id") in ids}
        gone = sorted({str(r.get("group")) for r in mine} - names)
        if gone:
            out[name] = gone
    return out


def without_retired(
    rows: Sequence[dict], retired: dict[str, list[str]] | None = None
) -> list[dict]:
    """``rows`` less those of the retired groups, in order (``retired``: what
    :func:`retired_groups` gives for ``rows``, where the caller has it already)."""
    if retired is None:
        retired = retired_groups(rows)
    gone = {(s, g) for s, gs in retired.items() for g in gs}
    if not gone:
        return list(rows)
    return [r for r in rows if (str(r.get("suite")), str(r.get("group"))) not in gone]


def _keep_newest_content(g: Group) -> None:
    """Split ``g.cells`` by scenario hash: the newest content stays, the rest is left out."""
    by: dict[str, list[dict]] = {}
    for c in g.cells:
        by.setdefault(str(c.get("scenario_hash") or ""), []).append(c)
    newest = max(by, key=lambda h: (max(str(c.get("finished_at") or "") for c in by[h]), h))
    g.content = newest
    g.cells = by[newest]
    g.left_out = [c for h in sorted(by) if h != newest for c in by[h]]


def _seed_key(c: dict) -> tuple[int, str]:
    s = c.get("seed")
    return (int(s), "") if isinstance(s, int) else (1 << 62, str(s))


@dataclass
class OptStats:
    """One tracker's ok cells in a group, aggregated over seeds.

    Attributes:
        optimizer: the row's name (an optimizer of the depth tracker, or a baseline).
        seeds: the seeds of its ok cells, in order.
        per_seed_primary: the ranking metric of each ok cell (:attr:`primary_key`).
        values: every :data:`STAT_KEYS` value of each ok cell, by key.
        failed: its failed cells (rows).
        baseline: the row is a baseline (``row["baseline"]``).
        primary_key: the summary key it is ranked by.
    """

    optimizer: str
    seeds: list[Any]
    per_seed_primary: list[float]
    values: dict[str, list[float]]
    failed: list[dict]
    baseline: bool = False
    primary_key: str = PRIMARY_METRIC

    @property
    def n(self) -> int:
        return len(self.seeds)

    @property
    def per_seed_mean_m(self) -> list[float]:
        """Per-seed mean translation error (kept for older callers)."""
        return self.values.get("mean_translation_m", [])

    def mean(self, key: str) -> float:
        v = [x for x in self.values.get(key, []) if math.isfinite(x)]
        return float(np.mean(v)) if v else math.nan

    def std(self, key: str) -> float:
        v = [x for x in self.values.get(key, []) if math.isfinite(x)]
        return float(np.std(v, ddof=1)) if len(v) > 1 else math.nan

    def var(self, key: str) -> float:
        s = self.std(key)
        return s * s

    def interval(self, key: str) -> tuple[float, float]:
        """95 % bootstrap interval over seeds of the mean of ``key`` (NaNs if < 2)."""
        return bootstrap_interval([x for x in self.values.get(key, []) if math.isfinite(x)])

    def by_seed(self, key: str) -> dict[Any, float]:
        return dict(zip(self.seeds, self.values.get(key, []), strict=True))


#: Summary keys aggregated per tracker (absent keys give NaN).
STAT_KEYS = (
    "mean_translation_m", "rmse_translation_m", "mean_rotation_deg", "mean_feature_space",
    "mean_translation_m_outage", "ms_per_frame", "evaluations_per_frame",
    *(recall_key(d, a) for d, a in RECALL_THRESHOLDS),
    "capped_mean_translation_m", "capped_median_translation_m", "capped_rmse_translation_m",
    "mean_rotation_deg_tracked", "divergences_per_km", "divergences", "frames_missed",
    "frames_tracked", "frames_scheduled", "drift_translation_pct",
    "drift_rotation_deg_per_100m", "mean_translation_m_bootstrap", "success",
)  # fmt: skip


def has_scores(cells: Sequence[dict]) -> bool:
    """Whether every ok cell carries the benchmark score (rows written before it did
    are ranked by mean translation error instead)."""
    ok = [c for c in cells if c.get("status") == "ok" and _ok_summary(c)]
    return bool(ok) and all(PRIMARY_METRIC in (c.get("summary") or {}) for c in ok)


def optimizer_stats(cells: Sequence[dict]) -> list[OptStats]:
    """Per-tracker aggregates of ``cells``, ranked by the primary metric (recall at
    0.5 m / 5 deg, higher first; ties by capped mean error, then name), trackers with
    no ok cell last. Cells written before the score existed rank by mean translation
    error (lower first)."""
    scored = has_scores(cells)
    key = PRIMARY_METRIC if scored else "mean_translation_m"
    by_opt: dict[str, list[dict]] = {}
    for c in cells:
        by_opt.setdefault(str(c["optimizer"]), []).append(c)
    out = []
    for opt in sorted(by_opt):
        ok = [c for c in by_opt[opt] if c.get("status") == "ok" and _ok_summary(c)]
        ok.sort(key=_seed_key)
        failed = [c for c in by_opt[opt] if c not in ok]
        vals: dict[str, list[float]] = {k: [] for k in (*STAT_KEYS, "diverged")}
        for c in ok:
            s = c.get("summary") or {}
            for k in STAT_KEYS:
                vals[k].append(_num(s.get(k)))
            vals["diverged"].append(1.0 if s.get("diverged") else 0.0)
        base = any(bool(c.get("baseline")) for c in by_opt[opt])
        out.append(OptStats(opt, [c.get("seed") for c in ok], vals[key], vals, failed,
                            base, key))  # fmt: skip

    def rank_key(o: OptStats) -> tuple[int, float, float, str]:
        m = o.mean(key)
        tie = o.mean("capped_mean_translation_m") if scored else 0.0
        if not math.isfinite(m):
            return (1, 0.0, 0.0, o.optimizer)
        return (0, -m if scored else m, tie if math.isfinite(tie) else 0.0, o.optimizer)

    return sorted(out, key=rank_key)


def _ok_summary(c: dict) -> bool:
    return math.isfinite(_num((c.get("summary") or {}).get("mean_translation_m")))


#: Resamples of the bootstrap intervals (drawn from a fixed-seed Generator: the same
#: results file always gives the same page).
BOOTSTRAP_RESAMPLES = 4000


def bootstrap_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one per seed).

    Returns:
        ``(low, high)``; NaNs with fewer than 2 values.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return (math.nan, math.nan)
    rng = np.random.default_rng(20240917)
    means = v[rng.integers(0, v.size, size=(BOOTSTRAP_RESAMPLES, v.size))].mean(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return (float(lo), float(hi))


#: Largest number of pairs the sign-flip test enumerates exactly (beyond: Monte Carlo).
EXACT_PAIRS = 16


def paired_permutation_p(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided paired sign-flip permutation test of mean(a - b) = 0.

    Exact (all ``2^n`` sign patterns) up to :data:`EXACT_PAIRS` pairs, else 100 000
    patterns from a fixed-seed Generator; ``p = share of patterns whose |mean| is at
    least the observed one`` (1 when every difference is 0).
    """
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if d.size == 0 or not np.any(d):
        return 1.0
    obs = abs(d.mean())
    if d.size <= EXACT_PAIRS:
        bits = (np.arange(1 << d.size)[:, None] >> np.arange(d.size)) & 1
        signs = 1.0 - 2.0 * bits
    else:
        rng = np.random.default_rng(20240917)
        signs = rng.choice([-1.0, 1.0], size=(100_000, d.size))
    means = np.abs(signs @ d) / d.size
    return float(np.mean(means >= obs - 1e-12 * max(1.0, obs)))


def min_paired_p(n: int) -> float:
    """Smallest two-sided p the sign-flip test can give with ``n`` pairs: ``2 / 2^n``."""
    return 1.0 if n == 0 else min(1.0, 2.0 / (1 << n))


def min_two_sided_p(n1: int, n2: int) -> float:
    """Smallest p an exact two-sided Mann-Whitney U test can give with ``n1``, ``n2``
    samples: ``2 / C(n1 + n2, n1)`` (1 when either is empty)."""
    if n1 == 0 or n2 == 0:
        return 1.0
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))


@dataclass
class Comparison:
    """The best tracker against one other, paired by seed: raw and Holm-adjusted p.

    Attributes:
        optimizer: the other tracker.
        p: raw two-sided p of the paired test.
        p_holm: Holm-adjusted over the group's comparisons.
        n_too_small: with this many pairs no outcome could reach :data:`ALPHA`.
        pairs: seeds both have ok cells for.
    """

    optimizer: str
    p: float
    p_holm: float
    n_too_small: bool
    pairs: int = 0

    @property
    def significant(self) -> bool:
        return (not self.n_too_small) and self.p_holm < ALPHA


def holm(ps: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the input order."""
    m = len(ps)
    order = sorted(range(m), key=lambda i: (ps[i], i))
    adj = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * ps[i]))
        adj[i] = running
    return adj


def compare_to_best(ranked: Sequence[OptStats]) -> dict[str, Comparison]:
    """The first (best) of ``ranked`` against each other tracker with ok cells: a paired
    sign-flip permutation test on the per-seed primary metric over the seeds both ran,
    Holm-corrected over those comparisons. ``n_too_small`` where no outcome could reach
    :data:`ALPHA` (fewer than 6 pairs)."""
    ok = [o for o in ranked if o.n > 0]
    if len(ok) < 2:
        return {}
    best, others = ok[0], ok[1:]
    bs = dict(zip(best.seeds, best.per_seed_primary, strict=True))
    ps, ns = [], []
    for o in others:
        pairs = [(bs[s], v) for s, v in zip(o.seeds, o.per_seed_primary, strict=True)
                 if s in bs and math.isfinite(bs[s]) and math.isfinite(v)]  # fmt: skip
        ns.append(len(pairs))
        ps.append(paired_permutation_p([p[0] for p in pairs], [p[1] for p in pairs]))
    adj = holm(ps)
    return {
        o.optimizer: Comparison(o.optimizer, p, pa, min_paired_p(n) > ALPHA, n)
        for o, p, pa, n in zip(others, ps, adj, ns, strict=True)
    }


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for k in sorted(d):
        if isinstance(d[k], dict) and d[k]:
            out += _flatten(d[k], f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", d[k]))
    return out


def _variant(overrides: str) -> str:
    """Overrides as ``a.b=value, ...`` (nested tables flattened to dotted keys)."""
    items = _flatten(json.loads(overrides))
    if not items:
        return "default"
    return ", ".join(f"{k}={json.dumps(v, sort_keys=True)}" for k, v in items)
