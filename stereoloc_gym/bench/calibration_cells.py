"""Calibration cells of benchmark suites: their parameters and how one runs.

A suite group with ``task = "calibration"`` (see :mod:`stereoloc_gym.bench`) runs
:func:`~stereoloc_gym.calibration.offline.calibrate_scenario` per (optimizer, seed); its
``[groups.calibration]`` table takes the keys of :data:`CALIBRATION_DEFAULTS`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

#: Keys of a calibration group's ``calibration`` table and their defaults.
CALIBRATION_DEFAULTS: dict[str, Any] = {
    "frames": 15,
    "budget": 500,
    "training_seed": 0,
    "limits": [0.2, 0.2, 0.2, 2.0, 2.0, 2.0],
    "guess_error": [0.1, 0.1, 0.1, 1.0, 1.0, 1.0],
    "min_sky_openness": 0.6,
    "min_spacing_frames": 5,
    "backend": "fast",
}


def calibration_params(
    table: dict[str, Any] | None,
    task: str,
    where: str,
    path: Path,
    error: type[Exception] = ValueError,
) -> dict[str, Any]:
    """A group's calibration parameters with the defaults filled in (``{}`` for tracking).

    Args:
        table: the group's ``calibration`` table, ``None`` if absent.
        task: the group's task.
        where: the dotted key of the table, for messages.
        path: the suite file, for messages.
        error: the exception raised on bad input.

    Raises:
        error: naming the file and the key at fault.
    """
    if task != "calibration":
        if table is not None:
            raise error(f"{path}: {where}: only groups with task = 'calibration' take it")
        return {}
    table = table or {}
    out = dict(CALIBRATION_DEFAULTS)
    for key, value in table.items():
        if key not in CALIBRATION_DEFAULTS:
            raise error(
                f"{path}: unknown key {where + '.' + key!r}; expected one of: "
                f"{', '.join(sorted(CALIBRATION_DEFAULTS))}"
            )
        default = CALIBRATION_DEFAULTS[key]
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, int):
            ok = isinstance(value, int) and not isinstance(value, bool) and value >= 0
        elif isinstance(default, float):
            ok = isinstance(value, int | float) and not isinstance(value, bool)
        elif isinstance(default, list):
            ok = (
                isinstance(value, list)
                and len(value) == 6
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            )
        else:
            ok = isinstance(value, str)
        if not ok:
            raise error(f"{path}: {where}.{key}: expected a value like {default!r}, got {value!r}")
        out[key] = [float(v) for v in value] if isinstance(default, list) else value
    return out


def run_calibration_cell(spec: dict[str, Any]) -> dict[str, Any]:
    """One calibration cell: build the training set, calibrate, summarise.

    Args:
        spec: the cell's :meth:`~stereoloc_gym.bench.suites.Cell.spec`.

    Returns:
        The JSON-friendly summary of the results row.
    """
    from stereoloc_gym.bench.names import check_optimizer_name
    from stereoloc_gym.calibration.offline import calibrate_scenario, task_json
    from stereoloc_gym.config.loading import load_scenario

    check_optimizer_name(spec["optimizer"])
    p = {**CALIBRATION_DEFAULTS, **spec["calibration"]}
    scn = load_scenario(spec["scenario_ref"], **spec["overrides"])
    t0 = time.perf_counter()
    res, task = calibrate_scenario(
        scn,
        spec["optimizer"],
        budget=int(p["budget"]),
        seed=int(spec["seed"]),
        training_seed=int(p["training_seed"]),
        optimizer_params=dict(spec["optimizer_params"]) or None,
        frames=int(p["frames"]),
        prune=scn.stereo.prune,
        guess_error=p["guess_error"],
        limits=p["limits"],
        min_sky_openness=float(p["min_sky_openness"]),
        min_spacing_frames=int(p["min_spacing_frames"]),
        backend=str(p["backend"]),
    )
    prep = time.perf_counter() - t0 - res.wall_time_s
    info = task_json(task)
    d = res.to_json_dict()
    for k in ("optimizer", "seed"):
        d.pop(k)
    return {
        **d,
        "task": "calibration",
        "frames": len(info["frames"]),
        "training_frames": info["frames"],
        "prune": info["prune"],
        "guess_xyzrpy": info["guess_xyzrpy"],
        "limits_xyzrpy": info["limits_xyzrpy"],
        "prepare_time_s": prep,
    }


__all__ = ["CALIBRATION_DEFAULTS", "calibration_params", "run_calibration_cell"]
