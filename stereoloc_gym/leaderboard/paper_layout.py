"""The seed paper's tracking tables in its own layout: data set x method, over all the
sequences and trials of a data set, beside the paper's numbers; and the paired tests
that say which differences are real.

A *run* is one ok cell. Runs pair across methods by their sequence and trial: the
scenario, ``world.seed``, ``route.seed`` and the seed, so a method of another group on
the same sequence (an ablation) pairs with the table's own methods. A *method* is an
optimizer with its ``optimizer_params`` and with any override that differs between runs
of the same sequence and trial in the table (``stereo.prune`` in Table 2), written
``optimizer · key=value``; a run that leaves such a key at its default does not name
it (the reference of an ablation is the plain optimizer).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from stereoloc_gym.core.scoring import PRIMARY_METRIC
from stereoloc_gym.leaderboard.stats import (
    _flatten,
    _num,
    holm,
    newest_content,
    paired_permutation_p,
    table_tags,
)
from stereoloc_gym.leaderboard.tables import Table, fmt

#: The seed paper's 7-dim feature-space errors of its tracking tables, by table tag, data
#: set and method, as printed. ``mpml_paper`` is the paper's MPML as written, so it is
#: shown the paper's MPML number too. Only numbers known for certain are listed.
PAPER_TRACKING: dict[str, dict[str, dict[str, float]]] = {
    "table3": {
        "D1": {"mpml": 0.23, "mpml_paper": 0.23, "pf": 0.89, "apf": 1.57},
        "D2": {"mpml": 0.08, "mpml_paper": 0.08, "pf": 1.3, "apf": 2.04},
        "D3": {"mpml": 0.50, "mpml_paper": 0.50, "pf": 1.1, "apf": 2.3},
    },
    "table5": {"D1": {"spsl": 0.63}, "D2": {"spsl": 0.69}, "D3": {"spsl": 0.89}},
}

#: The optimizers each table compares (tables 3, 5 and 6 are one set of runs); a tag not
#: listed shows every optimizer its runs have.
TABLE_OPTIMIZERS: dict[str, tuple[str, ...]] = {
    "table3": ("mpml", "mpml_paper", "pf", "apf"),
    "table5": ("mpml", "mpml_paper", "spsl"),
    "table6": ("mpml", "mpml_paper", "spsl"),
}
#: Tables of cost only (the paper's Table 6: the cost of Table 5's runs).
COST_TABLES = ("table6",)

#: The method the paper is about: every other method of a table is tested against it.
SUBJECT = "mpml"
#: The per-run value the paired tests compare (bounded: a lost run counts at the cap).
TEST_METRIC = "capped_mean_translation_m"
#: Keys of a run's overrides that never make a method (they say which sequence it is).
_SEQUENCE_KEYS = ("world.seed", "route.seed")


@dataclass
class Run:
    """One ok cell: its method, data set, pairing key and summary."""

    method: str
    optimizer: str
    dataset: str
    key: tuple
    summary: dict
    wall_time_s: float


@dataclass
class Method:
    """The runs of one method on one data set."""

    name: str
    optimizer: str
    runs: list[Run] = field(default_factory=list)

    def values(self, key: str) -> np.ndarray:
        """``(n,) float64``: ``key`` of each run (NaN where absent)."""
        return np.array([_num(r.summary.get(key)) for r in self.runs], dtype=np.float64)

    def by_key(self, key: str) -> dict[tuple, float]:
        return {r.key: _num(r.summary.get(key)) for r in self.runs}


def _flat(row: dict) -> dict[str, str]:
    return {k: json.dumps(v, sort_keys=True) for k, v in _flatten(row.get("overrides") or {})}


def _pair_key(row: dict, flat: dict[str, str]) -> tuple:
    return (row.get("scenario"),) + tuple(flat.get(k) for k in _SEQUENCE_KEYS) + (row.get("seed"),)


def _ok(row: dict) -> bool:
    return row.get("status") == "ok" and isinstance(row.get("summary"), dict)


def is_ok_run(row: dict) -> bool:
    """Whether a results row is an ok cell with a summary."""
    return _ok(row)


def pair_key(row: dict) -> tuple:
    """What pairs runs across methods: scenario, sequence (``world.seed``,
    ``route.seed`` overrides) and trial (seed)."""
    return _pair_key(row, _flat(row))


def _params(row: dict) -> list[str]:
    p = row.get("optimizer_params") or {}
    return [f"{k}={json.dumps(v, sort_keys=True).strip(chr(34))}" for k, v in sorted(p.items())]


def collect_runs(tag: str, rows: Sequence[dict]) -> list[Run]:
    """The ok runs of the table ``tag``, each named by its method.

    For the ``ablation`` tag the runs of every other table on the same sequences and
    trials with the ablated optimizers are added (as their reference methods). Only the
    rows of each group's newest content count
    (:func:`~stereoloc_gym.leaderboard.stats.newest_content`)."""
    only = TABLE_OPTIMIZERS.get(tag)
    rows = newest_content(rows)
    tagged = [r for r in rows if tag in table_tags(r) and _ok(r)
              and (only is None or r.get("optimizer") in only)]  # fmt: skip
    if tag == "ablation":
        keys = {_pair_key(r, _flat(r)) for r in tagged}
        opts = {r.get("optimizer") for r in tagged}
        tagged += [r for r in rows if tag not in table_tags(r) and _ok(r)
                   and r.get("optimizer") in opts and not r.get("optimizer_params")
                   and _pair_key(r, _flat(r)) in keys]  # fmt: skip
    flats = [_flat(r) for r in tagged]
    by_key: dict[tuple, list[dict[str, str]]] = {}
    for r, f in zip(tagged, flats, strict=True):
        by_key.setdefault(_pair_key(r, f), []).append(f)
    varying = set()
    for fs in by_key.values():
        for k in {k for f in fs for k in f} - set(_SEQUENCE_KEYS):
            if len({f.get(k) for f in fs}) > 1:
                varying.add(k)
    runs = []
    for r, f in zip(tagged, flats, strict=True):
        extra = _params(r) + [f"{k}={f[k]}" for k in sorted(varying) if k in f]
        name = " · ".join([str(r.get("optimizer"))] + extra)
        runs.append(Run(name, str(r.get("optimizer")), str(r.get("dataset") or "—"),
                        _pair_key(r, f), r["summary"], _num(r.get("wall_time_s"))))  # fmt: skip
    return runs


def by_dataset(runs: Sequence[Run]) -> dict[str, list[Method]]:
    """Methods per data set (data sets and methods in order of first appearance, the
    subject first)."""
    out: dict[str, dict[str, Method]] = {}
    for r in runs:
        ms = out.setdefault(r.dataset, {})
        ms.setdefault(r.method, Method(r.method, r.optimizer)).runs.append(r)
    return {d: sorted(ms.values(), key=lambda m: m.name != SUBJECT) for d, ms in out.items()}


def _mean_var(v: np.ndarray) -> tuple[float, float]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.var(ddof=1)) if v.size > 1 else math.nan


def _sequences(ms: Sequence[Method]) -> str:
    keys = {r.key for m in ms for r in m.runs}
    seqs = {k[:-1] for k in keys}
    trials = {k[-1] for k in keys}
    return f"{len(seqs)} × {len(trials)}"


def feature_space_table(tag: str, runs: Sequence[Run]) -> Table:
    """Data set x method: mean (variance, ddof 1) over every run of the data set of each
    run's mean 7-dim feature-space error, the paper's number in brackets."""
    data = by_dataset(runs)
    methods = list(dict.fromkeys(m.name for ms in data.values() for m in ms))
    paper = PAPER_TRACKING.get(tag, {})
    header = ["data set", "sequences × trials"] + methods
    rows = []
    for d, ms in data.items():
        cells = {}
        for m in ms:
            mean, var = _mean_var(m.values("mean_feature_space"))
            ref = paper.get(d, {}).get(m.name)
            cells[m.name] = f"{fmt(mean)} ({_g(var)})" + (f" [{ref:g}]" if ref else "")
        rows.append([d, _sequences(ms)] + [cells.get(n, "") for n in methods])
    notes = [
        "The paper's layout: per data set and method the mean and, in parentheses, the "
        "variance (ddof 1) over all its runs (sequences × trials) of each run's mean 7-dim "
        "feature-space error [e_x, e_y, e_z, θ, t_x, t_y, t_z] over every frame, not "
        "capped: a diverged run enters with its whole error, as in the paper."
    ]
    if any("[" in c for r in rows for c in r[2:]):
        notes.append("In brackets: the seed paper's number for the same table and data set "
                     "(its own data, not these worlds); mpml_paper is shown the paper's "
                     "MPML number.")  # fmt: skip
    return Table(header, rows, [""] * len(rows), notes, left=(0,))


def metric_table(tag: str, runs: Sequence[Run]) -> Table:
    """Data set x method in metres and degrees: capped mean translation error, mean
    rotation error and recall over tracked frames, diverged runs, cost and wall time."""
    header = ["data set", "method", "runs", "capped mean m", "mean rot. deg", "recall",
              "diverged", "ms / frame", "wall time h"]  # fmt: skip
    rows = []
    for d, ms in by_dataset(runs).items():
        for m in ms:
            recall = m.values(PRIMARY_METRIC)
            div = m.values("diverged")
            rows.append([
                d, m.name, str(len(m.runs)),
                fmt(float(np.nanmean(m.values(TEST_METRIC)))),
                fmt(float(np.nanmean(m.values("mean_rotation_deg_tracked"))), 2),
                f"{100 * float(np.nanmean(recall)):.1f} %",
                f"{int(np.nansum(div))} of {len(m.runs)}",
                fmt(float(np.nanmean(m.values("ms_per_frame"))), 1),
                fmt(sum(r.wall_time_s for r in m.runs if math.isfinite(r.wall_time_s)) / 3600, 2),
            ])  # fmt: skip
    notes = [
        "Means over the data set's runs. Over tracked (depth-only) frames: capped mean "
        "translation error (each frame's error capped at the divergence radius), mean "
        "rotation error, recall at 0.5 m / 5°. diverged: runs with a tracked frame beyond "
        "the divergence radius. wall time: the cells' own wall time summed (on the "
        "machine of the run; with replay, the first method of a sequence and trial also "
        "rendered and matched its frames)."
    ]
    total = sum(r.wall_time_s for r in runs if math.isfinite(r.wall_time_s))
    notes.append(f"The table's {len(runs)} runs: {total / 3600:.2f} h of cell wall time.")
    return Table(header, rows, [""] * len(rows), notes, left=(0, 1))


def comparisons(ms: Sequence[Method]) -> list[tuple[Method, Method]]:
    """The pairs a table tests: a variant of an optimizer (params or a varying
    override) against its plain or first variant, and the subject against every other
    plain method."""
    pairs = []
    first: dict[str, Method] = {}
    for m in sorted(ms, key=lambda m: m.name != m.optimizer):  # plain variants first
        ref = first.setdefault(m.optimizer, m)
        if ref is not m:
            pairs.append((ref, m))
    plain = [first[o] for o in first]
    subject = next((m for m in plain if m.name == SUBJECT), None)
    if subject is not None:
        pairs += [(subject, m) for m in plain if m is not subject]
    return pairs


def paired_arrays(va: dict[tuple, float], vb: dict[tuple, float]) -> tuple[np.ndarray, np.ndarray]:
    """``(n,) float64`` each: the values of the pair keys both have, finite on both
    sides, in key order."""
    keys = sorted(k for k in va.keys() & vb.keys() if math.isfinite(va[k]) and math.isfinite(vb[k]))
    return np.array([va[k] for k in keys], dtype=np.float64), np.array(
        [vb[k] for k in keys], dtype=np.float64
    )


def paired_table(runs: Sequence[Run]) -> Table:
    """Per data set and tested pair: the paired sign-flip test on each run's capped mean
    translation error, paired by sequence and trial; Holm-corrected within a data
    set."""
    header = ["data set", "A", "B", "pairs", "mean A − B m", "A better", "p", "p (Holm)"]
    rows = []
    for d, ms in by_dataset(runs).items():
        out = []
        for a, b in comparisons(ms):
            x, y = paired_arrays(a.by_key(TEST_METRIC), b.by_key(TEST_METRIC))
            p = paired_permutation_p(x, y) if x.size else math.nan
            diff = float((x - y).mean()) if x.size else math.nan
            out.append([d, a.name, b.name, str(x.size), fmt(diff),
                        f"{int(np.sum(x < y))} of {x.size}", p])  # fmt: skip
        adj = holm([r[-1] if math.isfinite(r[-1]) else 1.0 for r in out]) if out else []
        for r, pa in zip(out, adj, strict=True):
            rows.append(r[:-1] + [_p(r[-1]), _p(pa)])
    notes = [
        f"Two-sided paired sign-flip permutation test of mean(A − B) = 0 on each run's "
        f"{TEST_METRIC}, the runs paired by sequence and trial (exact up to 16 pairs); "
        "Holm-Bonferroni corrected over the data set's comparisons. A better: pairs in "
        "which A's error is the smaller. With n pairs the smallest p is 2 / 2^n."
    ]
    return Table(header, rows, [""] * len(rows), notes, left=(0, 1, 2))


def _g(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:.3g}"


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "—"
    return f"{p:.2g}" if p >= 0.001 else f"{p:.1e}"


def layout_parts(tag: str, rows: Sequence[dict]) -> list[tuple[str, Table]]:
    """The paper-layout parts of table ``tag`` (none when it has no tracking runs)."""
    runs = collect_runs(tag, rows)
    if not runs:
        return []
    if tag in COST_TABLES:
        return [("By data set, cost per frame and wall time:", metric_table(tag, runs))]
    return [
        ("By data set, the paper's layout (7-dim feature-space error):",
         feature_space_table(tag, runs)),
        ("By data set, in metres and degrees:", metric_table(tag, runs)),
        ("Paired tests:", paired_table(runs)),
    ]  # fmt: skip
