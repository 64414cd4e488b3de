"""Paired tests between any two sets of runs of a results file, across groups.

The leaderboard tests the pairs a table defines (a variant against its plain method,
the subject against the others). A question that crosses tables, such as "does MPML
with 25 particles (an ablation group) beat PF (a Table 3 group)?", is asked here::

    python -m stereoloc_gym.leaderboard.paired runs/paper/results.jsonl \\
        'ab-D1-*-mpml-25-particles:mpml' 't3-D1-*:pf'

Each side is ``GROUP_PATTERN:OPTIMIZER`` (fnmatch on the group name). Runs are paired
by scenario, sequence (``world.seed``, ``route.seed``) and trial (seed), as in the
paper-layout tables; the test is the two-sided sign-flip permutation test of the mean
difference of a summary metric (default the capped mean translation error), and with
several comparisons the p values are Holm-corrected over them.
"""

from __future__ import annotations

import argparse
import fnmatch
import sys
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from stereoloc_gym.bench import results as results_io
from stereoloc_gym.errors import InvalidValueError, StereoLocError
from stereoloc_gym.leaderboard.group_tables import table_md
from stereoloc_gym.leaderboard.paper_layout import TEST_METRIC, is_ok_run, pair_key, paired_arrays
from stereoloc_gym.leaderboard.stats import _num, holm, newest_content, paired_permutation_p
from stereoloc_gym.leaderboard.tables import Table, fmt


@dataclass(frozen=True)
class Side:
    """One side of a comparison: the ok runs of ``optimizer`` in groups ``pattern``."""

    pattern: str
    optimizer: str

    @classmethod
    def parse(cls, text: str) -> Side:
        """``'GROUP_PATTERN:OPTIMIZER'`` (the optimizer after the last colon)."""
        pattern, sep, optimizer = text.rpartition(":")
        if not sep or not pattern or not optimizer:
            raise InvalidValueError(
                f"comparison side {text!r}: expected GROUP_PATTERN:OPTIMIZER, "
                "for example 't3-D1-*:pf'"
            )
        return cls(pattern, optimizer)

    def values(self, rows: Sequence[dict], metric: str) -> dict[tuple, float]:
        """``{pair key: metric}`` of the side's runs."""
        out: dict[tuple, float] = {}
        for r in rows:
            if (is_ok_run(r) and r.get("optimizer") == self.optimizer
                    and fnmatch.fnmatchcase(str(r.get("group")), self.pattern)):  # fmt: skip
                out[pair_key(r)] = _num(r["summary"].get(metric))
        return out

    def __str__(self) -> str:
        return f"{self.pattern}:{self.optimizer}"


#: summary metrics where a larger value is the better one (recall, shares, success).
HIGHER_IS_BETTER = ("recall_", "share_", "success")


def higher_is_better(metric: str) -> bool:
    """Whether a larger value of the summary ``metric`` is the better one (recall at a
    threshold, a share of frames, success); every other metric is an error or a cost."""
    return metric.startswith(HIGHER_IS_BETTER)


@dataclass(frozen=True)
class Paired:
    """A paired comparison: ``pairs`` runs of each side, their means (the metric's
    unit), how often A's value was the better one (the smaller, or the larger for
    :func:`higher_is_better` metrics), and the two-sided p."""

    a: Side
    b: Side
    pairs: int
    mean_a: float
    mean_b: float
    a_better: int
    p: float


def compare(
    rows: Sequence[dict],
    a: Side,
    b: Side,
    metric: str = TEST_METRIC,
    seeds: Collection[int] | None = None,
) -> Paired:
    """The paired sign-flip test of ``a`` against ``b`` on ``metric``.

    Only the rows of each group's newest content count
    (:func:`~stereoloc_gym.leaderboard.stats.newest_content`), and of those only the
    trials (episode seeds) in ``seeds`` when it is given.

    Raises:
        InvalidValueError: a side has no ok runs, or the two share no pair key.
    """
    rows = newest_content(rows)
    if seeds is not None:
        keep = {int(s) for s in seeds}
        rows = [r for r in rows if r.get("seed") is not None and int(r["seed"]) in keep]
    va, vb = a.values(rows, metric), b.values(rows, metric)
    for side, v in ((a, va), (b, vb)):
        if not v:
            raise InvalidValueError(f"comparison side {side}: no ok runs in the results")
    x, y = paired_arrays(va, vb)
    if not x.size:
        raise InvalidValueError(f"{a} and {b} share no sequence and trial with a finite {metric}")
    better = int(np.sum(x > y)) if higher_is_better(metric) else int(np.sum(x < y))
    return Paired(a, b, x.size, float(x.mean()), float(y.mean()), better,
                  paired_permutation_p(x, y))  # fmt: skip


def paired_table(results: Sequence[Paired], metric: str = TEST_METRIC) -> Table:
    """The comparisons as a table, Holm-corrected over them."""
    header = ["A", "B", "pairs", "mean A", "mean B", "A better", "p", "p (Holm)"]
    adj = holm([c.p for c in results]) if results else []
    rows = [[str(c.a), str(c.b), str(c.pairs), fmt(c.mean_a), fmt(c.mean_b),
             f"{c.a_better} of {c.pairs}", f"{c.p:.2g}", f"{pa:.2g}"]
            for c, pa in zip(results, adj, strict=True)]  # fmt: skip
    notes = [f"Two-sided paired sign-flip permutation test of mean(A − B) = 0 on each run's "
             f"{metric}, runs paired by scenario, sequence and trial; Holm-Bonferroni "
             "corrected over the comparisons listed."]  # fmt: skip
    return Table(header, rows, [""] * len(rows), notes, left=(0, 1))


def main(argv: Sequence[str] | None = None) -> int:
    """Print the paired comparisons (Markdown)."""
    ap = argparse.ArgumentParser(prog="python -m stereoloc_gym.leaderboard.paired",
                                 description=__doc__.split("\n\n")[0])  # fmt: skip
    ap.add_argument("results", help="results file (results.jsonl)")
    ap.add_argument("sides", nargs="+", metavar="GROUP:OPTIMIZER",
                    help="A B [A B ...]: each pair of sides is one comparison")  # fmt: skip
    ap.add_argument("--metric", default=TEST_METRIC, help=f"summary metric (default {TEST_METRIC})")
    ap.add_argument("--seed", type=int, action="append", default=None,
                    help="only these trials (episode seeds; repeatable)")  # fmt: skip
    args = ap.parse_args(argv)
    if len(args.sides) % 2:
        ap.error(f"sides come in pairs (A B); got {len(args.sides)}")
    try:
        sides = [Side.parse(s) for s in args.sides]
        rows = results_io.read_results(args.results)
        pairs = zip(sides[::2], sides[1::2], strict=True)
        out = [compare(rows, a, b, args.metric, args.seed) for a, b in pairs]
    except StereoLocError as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 2
    print(table_md(paired_table(out, args.metric)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
