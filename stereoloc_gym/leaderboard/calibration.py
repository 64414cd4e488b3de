"""Leaderboard tables of calibration cells (the off-line ``vehicle_T_camera`` estimate).

Calibration rows (``"task": "calibration"`` in ``results.jsonl``, written by
:mod:`stereoloc_gym.bench`) are not tracking runs: they get their own table, one row
per (group, optimizer) with the number of trials (seeds), the mean and variance over
trials of the 7-dim feature-space error of the estimated ``vehicle_T_camera``, its
translation (mm) and rotation (deg) errors, the evaluations spent and the wall time
of the search, and whether the training depth maps were pruned. Rows without
``task`` are tracking rows (results files written before calibration cells existed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from stereoloc_gym.leaderboard.tables import Table, first_line, fmt

#: The task tag of calibration rows.
CALIBRATION_TASK = "calibration"

HEADER = [
    "group", "pruned", "optimizer", "trials", "feature-space mean", "feature-space var.",
    "trans. mm", "rot. deg", "evaluations", "search s", "training frames",
]  # fmt: skip


def is_calibration(row: dict[str, Any]) -> bool:
    """Whether a results row is a calibration cell."""
    return row.get("task") == CALIBRATION_TASK


def _values(cells: Sequence[dict[str, Any]], key: str) -> list[float]:
    out = []
    for c in cells:
        v = (c.get("summary") or {}).get(key)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def _mean(v: list[float]) -> float:
    return float(np.mean(v)) if v else math.nan


def _std(v: list[float]) -> float:
    return float(np.std(v, ddof=1)) if len(v) > 1 else math.nan


def _pm(v: list[float], digits: int) -> str:
    if not v:
        return "—"
    s = _std(v)
    return fmt(_mean(v), digits) + ("" if math.isnan(s) else f" ± {fmt(s, digits)}")


def _ok(c: dict[str, Any]) -> bool:
    return c.get("status") == "ok" and bool(_values([c], "feature_space"))


def _groups(rows: Sequence[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    by: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by.setdefault(str(r.get("group") or r.get("scenario")), []).append(r)
    return sorted(by.items())


def calibration_table(rows: Sequence[dict[str, Any]], paper: dict[str, str] | None = None) -> Table:
    """The calibration table of ``rows`` (calibration rows only are used).

    Args:
        rows: results rows.
        paper: optional reported feature-space error per optimizer (a last column).

    Returns:
        One row per (group, optimizer), optimizers by mean feature-space error; failed
        cells as failed rows.
    """
    header = HEADER + (["paper (feature-space)"] if paper else [])
    out, classes = [], []
    for name, cells in _groups([r for r in rows if is_calibration(r)]):
        by_opt: dict[str, list[dict[str, Any]]] = {}
        for c in cells:
            by_opt.setdefault(str(c.get("optimizer")), []).append(c)

        def key(item: tuple[str, list[dict[str, Any]]]) -> tuple[int, float, str]:
            m = _mean(_values([c for c in item[1] if _ok(c)], "feature_space"))
            return (0, m, item[0]) if math.isfinite(m) else (1, 0.0, item[0])

        for opt, oc in sorted(by_opt.items(), key=key):
            ok = [c for c in oc if _ok(c)]
            prunes = {(c.get("summary") or {}).get("prune") for c in ok}
            pruned = {frozenset({True}): "yes", frozenset({False}): "no"}.get(
                frozenset(prunes), "—"
            )
            if ok:
                fs = _values(ok, "feature_space")
                var = _std(fs) ** 2
                frames = sorted({int(v) for v in _values(ok, "frames")})
                row = [
                    name, pruned, opt, str(len(ok)), fmt(_mean(fs), 4),
                    "—" if math.isnan(var) else fmt(var, 5),
                    _pm(_values(ok, "translation_mm"), 1), _pm(_values(ok, "rotation_deg"), 3),
                    fmt(_mean(_values(ok, "evaluations")), 0),
                    _pm(_values(ok, "wall_time_s"), 2), ", ".join(str(f) for f in frames),
                ]  # fmt: skip
                if paper:
                    row.append(paper.get(opt, ""))
                out.append(row)
                classes.append("")
            for f in oc:
                if f in ok:
                    continue
                row = [name, pruned, opt, f"seed {f.get('seed')}",
                       f"failed: {first_line(f.get('error'))}"]  # fmt: skip
                out.append(row + [""] * (len(header) - len(row)))
                classes.append("failed")
    notes = [
        "Calibration of vehicle_T_camera from a training set of stereo depth maps with "
        "GNSS-INS poses (stereoloc_gym.calibration). Feature-space: the 7-dim "
        "[e_x, e_y, e_z, theta, t_x, t_y, t_z] distance of the estimated optical "
        "vehicle_T_camera to the true one, mean and variance (ddof 1) over trials "
        "(seeds of the optimizer; the trials of a group share one training set); "
        "translation and rotation errors and the search wall time mean ± std.",
    ]
    if paper:
        notes.append("paper: the seed paper's reported numbers, quoted for reference.")
    return Table(header, out, classes, notes, left=(2, 0, 1))


__all__ = ["CALIBRATION_TASK", "HEADER", "calibration_table", "is_calibration"]
