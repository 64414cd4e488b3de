"""Statistics of a leaderboard group: per-optimizer summaries and the paired comparison
with the best, Holm-corrected.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.stats import mannwhitneyu

#: Significance level of the comparisons against the best optimizer.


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
    def subtitle(self) -> str:
        parts = []
        if self.dataset:
            parts.append(f"dataset {self.dataset}")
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
    """One optimizer's ok cells in a group, aggregated over seeds."""

    optimizer: str
    seeds: list[Any]
    per_seed_mean_m: list[float]
    values: dict[str, list[float]]
    failed: list[dict]

    @property
    def n(self) -> int:
        return len(self.seeds)

    def mean(self, key: str) -> float:
        v = [x for x in self.values.get(key, []) if math.isfinite(x)]
        return float(np.mean(v)) if v else math.nan

    def std(self, key: str) -> float:
        v = [x for x in self.values.get(key, []) if math.isfinite(x)]
        return float(np.std(v, ddof=1)) if len(v) > 1 else math.nan

    def var(self, key: str) -> float:
        s = self.std(key)
        return s * s


STAT_KEYS = (
    "mean_translation_m", "rmse_translation_m", "mean_rotation_deg", "mean_feature_space",
    "mean_translation_m_outage", "ms_per_frame", "evaluations_per_frame",
)  # fmt: skip


def optimizer_stats(cells: Sequence[dict]) -> list[OptStats]:
    """Per-optimizer aggregates of ``cells``, ranked by mean translation error (optimizers
    with no ok cell last); ties broken by name."""
    by_opt: dict[str, list[dict]] = {}
    for c in cells:
        by_opt.setdefault(str(c["optimizer"]), []).append(c)
    out = []
    for opt in sorted(by_opt):
        ok = [c for c in by_opt[opt] if c.get("status") == "ok" and _ok_summary(c)]
        failed = [c for c in by_opt[opt] if c not in ok]
        vals: dict[str, list[float]] = {k: [] for k in (*STAT_KEYS, "diverged")}
        for c in ok:
            s = c.get("summary") or {}
            for k in STAT_KEYS:
                vals[k].append(_num(s.get(k)))
            vals["diverged"].append(1.0 if s.get("diverged") else 0.0)
        out.append(OptStats(opt, [c.get("seed") for c in ok], vals["mean_translation_m"],
                            vals, failed))  # fmt: skip

    def rank_key(o: OptStats) -> tuple[int, float, str]:
        m = o.mean("mean_translation_m")
        return (0, m, o.optimizer) if math.isfinite(m) else (1, 0.0, o.optimizer)

    return sorted(out, key=rank_key)


def _ok_summary(c: dict) -> bool:
    return math.isfinite(_num((c.get("summary") or {}).get("mean_translation_m")))


def min_two_sided_p(n1: int, n2: int) -> float:
    """Smallest p an exact two-sided Mann-Whitney U test can give with ``n1``, ``n2``
    samples: ``2 / C(n1 + n2, n1)`` (1 when either is empty)."""
    if n1 == 0 or n2 == 0:
        return 1.0
    return min(1.0, 2.0 / math.comb(n1 + n2, n1))


@dataclass
class Comparison:
    """The best optimizer against one other: raw and Holm-adjusted p."""

    optimizer: str
    p: float
    p_holm: float
    n_too_small: bool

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
    """Two-sided Mann-Whitney U of the first (best) of ``ranked`` against each other
    optimizer with ok cells, on per-seed mean translation error; Holm-corrected over
    those comparisons. ``n_too_small`` where no outcome could reach ``ALPHA``."""
    ok = [o for o in ranked if o.n > 0]
    if len(ok) < 2:
        return {}
    best, others = ok[0], ok[1:]
    ps = []
    for o in others:
        a, b = best.per_seed_mean_m, o.per_seed_mean_m
        if len(set(a) | set(b)) == 1:
            ps.append(1.0)
        else:
            ps.append(float(mannwhitneyu(a, b, alternative="two-sided").pvalue))
    adj = holm(ps)
    return {
        o.optimizer: Comparison(o.optimizer, p, pa, min_two_sided_p(best.n, o.n) > ALPHA)
        for o, p, pa in zip(others, ps, adj, strict=True)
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
