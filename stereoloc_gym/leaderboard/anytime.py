"""Budget sweeps: the primary metric against the evaluation budget, per tracker.

A sweep is a set of result rows of one suite, scenario, dataset and table tag (or, for
rows without one, bench group) whose overrides differ only in ``tracker.budget``
(``row["overrides"]`` is nested: ``{"tracker": {"budget": 50}, ...}``), with two budgets
at least. Pure functions.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from stereoloc_gym.leaderboard.stats import map_note, slug
from stereoloc_gym.leaderboard.summary import PRIMARY, seed_mean, seed_values
from stereoloc_gym.leaderboard.tables import Table, fmt


def budget_of(row: Mapping) -> float | None:
    """``overrides.tracker.budget`` of a row as a number, ``None`` when it has none."""
    tracker = (row.get("overrides") or {}).get("tracker")
    b = tracker.get("budget") if isinstance(tracker, Mapping) else None
    if isinstance(b, bool) or not isinstance(b, int | float) or not math.isfinite(b):
        return None
    return float(b)


def _rest_of_overrides(overrides: Mapping | None) -> str:
    """Canonical JSON of the overrides without ``tracker.budget``."""
    rest = copy.deepcopy(dict(overrides or {}))
    tracker = rest.get("tracker")
    if isinstance(tracker, dict):
        tracker.pop("budget", None)
        if not tracker:
            rest.pop("tracker")
    return json.dumps(rest, sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class Sweep:
    """One budget sweep.

    Attributes:
        sid: a file-name-safe id.
        title: ``scenario · group`` and, if any, the other overrides.
        budgets: the budgets swept, ascending (evaluations per frame).
        points: per tracker, ``(budget, mean over seeds of the metric, seeds)`` for each
            budget it has a score at, ascending budget.
    """

    sid: str
    title: str
    budgets: list[float]
    points: dict[str, list[tuple[float, float, int]]] = field(default_factory=dict)
    #: :func:`~stereoloc_gym.leaderboard.stats.map_note` of the sweep's rows.
    map_note: str = ""


def budget_sweeps(rows: Sequence[Mapping], key: str = PRIMARY) -> list[Sweep]:
    """The budget sweeps in ``rows`` (see the module doc), sorted by id.

    Sweeps where no cell reports ``key`` are left out.
    """
    found: dict[tuple[str, ...], dict[float, list[Mapping]]] = {}
    for r in rows:
        b = budget_of(r)
        if b is None:
            continue
        # a suite gives each budget its own group (one overrides table per group), so
        # the groups of a sweep share their table tag
        name = str(r.get("table") or r.get("group") or "")
        k = (str(r.get("suite") or ""), str(r.get("scenario")), str(r.get("dataset") or ""),
             name, _rest_of_overrides(r.get("overrides")))  # fmt: skip
        found.setdefault(k, {}).setdefault(b, []).append(r)
    out = []
    for k, by_budget in found.items():
        if len(by_budget) < 2:
            continue
        points: dict[str, list[tuple[float, float, int]]] = {}
        for b in sorted(by_budget):
            for t, m in seed_mean(by_budget[b], key).items():
                n = len(seed_values(by_budget[b], key).get(t, []))
                points.setdefault(t, []).append((b, m, n))
        if not points:
            continue
        suite, scenario, _dataset, name, rest = k
        title = scenario + (f" · {name}" if name and name != scenario else "")
        if rest != "{}":
            title += f" ({rest})"
        sid = slug("-".join(p for p in (suite, scenario, name) if p) + "-budget")
        if rest != "{}":
            sid += "-" + slug(rest)[:40]
        note = map_note([r for rs in by_budget.values() for r in rs])
        out.append(Sweep(sid, title, sorted(by_budget), dict(sorted(points.items())), note))
    return sorted(out, key=lambda s: s.sid)


def _budget_label(b: float) -> str:
    return f"{b:g}"


def sweep_table(s: Sweep) -> Table:
    """Tracker by budget: the metric's mean over seeds (``—`` where not run)."""
    rows = []
    for t, pts in s.points.items():
        at = {b: m for b, m, _ in pts}
        rows.append([t] + [fmt(at.get(b, math.nan)) for b in s.budgets])
    notes = [f"{PRIMARY} (mean over seeds) at each evaluation budget (tracker.budget)."]
    if s.map_note:
        notes.append(f"Map: {s.map_note}.")
    header = ["tracker"] + [f"budget {_budget_label(b)}" for b in s.budgets]
    return Table(header, rows, [""] * len(rows), notes, left=(0,))
