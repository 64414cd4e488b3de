"""One cell run in a worker: the episode or calibration, its row, the versions and the
provenance (:mod:`stereoloc_gym.bench.provenance`) it ran with."""

from __future__ import annotations

import platform
import time
import traceback
from datetime import UTC, datetime
from typing import Any

from stereoloc_gym.bench.calibration_cells import (
    run_calibration_cell,
)
from stereoloc_gym.bench.names import check_optimizer_name
from stereoloc_gym.bench.provenance import cell_provenance, gl_renderer_since, gl_renders
from stereoloc_gym.bench.suites import Cell
from stereoloc_gym.tracking.baselines import is_baseline

ENV_ID = "stereoloc_gym:StereoLoc-v0"


def versions() -> dict[str, str]:
    """Versions of the pieces that shape the numbers."""
    from importlib import metadata

    def dist(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "unknown"

    import numpy

    try:
        import cv2

        cv = str(cv2.__version__)
    except ImportError:  # pragma: no cover
        cv = "unknown"
    import stereoloc_gym

    return {
        "stereoloc_gym": str(stereoloc_gym.__version__),
        "numpy": str(numpy.__version__),
        "opencv": cv,
        "pyrender": dist("pyrender2") if dist("pyrender2") != "unknown" else dist("pyrender"),
        "python": platform.python_version(),
    }


def _error_text(exc: BaseException) -> str:
    head = f"{type(exc).__name__}: {exc}".strip()
    tb = traceback.extract_tb(exc.__traceback__)
    lines = [f"  {f.filename}:{f.lineno} in {f.name}" for f in tb[-8:]]
    text = head if not lines else head + "\nTraceback (most recent call last, last 8):\n"
    text += "\n".join(lines)
    return text[-6000:]


#: Services only a live synthetic episode gives (not a replayed log: it has no world,
#: and a noise-model episode's log has no right image).
LIVE_SERVICES = frozenset({"images", "laser", "mapping_drive"})


def uses_replay(task: str, optimizer: str) -> bool:
    """Whether a cell runs from the replay cache when the bench has one: a tracking cell
    whose tracker needs no live service. A calibration cell renders its own training
    frames, and a tracker that needs the laser, the mapping drive or on-demand images
    plays the episode live (those are made in the synthetic world, which a replayed log
    does not carry; the same sensor data bit for bit, only slower)."""
    from stereoloc_gym.trackers.registry import tracker_requires

    return task != "calibration" and not tracker_requires(optimizer) & LIVE_SERVICES


def run_cell(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one cell (in any process); never raises for the cell's own errors.

    Args:
        spec: :meth:`Cell.spec`, optionally with ``"replay_dir"``: run the episode from
            the replay cache there (:mod:`stereoloc_gym.bench.replay_cache`).

    Returns:
        ``{"cell_id", "status", "error", "summary", "records", "t_s", "est", "gt", "map",
        "wall_time_s", "versions", "provenance"}``; failed cells have ``None`` for the
        data.
    """
    t0 = time.perf_counter()
    renders_before = gl_renders()
    replayed = False
    backend: str | None = None
    out: dict[str, Any] = {
        "cell_id": spec["cell_id"],
        "status": "failed",
        "error": None,
        "summary": None,
        "records": None,
        "t_s": None,
        "est": None,
        "gt": None,
    }
    try:
        if spec.get("task", "tracking") == "calibration":
            from stereoloc_gym.bench.calibration_cells import CALIBRATION_DEFAULTS

            calib = {**CALIBRATION_DEFAULTS, **(spec.get("calibration") or {})}
            backend = str(calib["backend"])
            out.update(status="ok", summary=run_calibration_cell(spec))
            out["wall_time_s"] = time.perf_counter() - t0
            out["versions"] = versions()
            out["provenance"] = cell_provenance(gl_renderer_since(renders_before, False), backend)
            return out
        import gymnasium as gym

        import stereoloc_gym  # noqa: F401  (registers the env ids)
        from stereoloc_gym.envs.episode import run_episode
        from stereoloc_gym.sources.log_maps import map_info

        check_optimizer_name(spec["optimizer"])
        if spec.get("replay_dir") and uses_replay("tracking", spec["optimizer"]):
            from stereoloc_gym.bench.replay_cache import replay_env

            env = replay_env(spec["scenario_ref"], spec["overrides"], int(spec["seed"]),
                             spec["replay_dir"])  # fmt: skip
        else:
            env = gym.make(ENV_ID, scenario=spec["scenario_ref"], **spec["overrides"])
        try:
            from stereoloc_gym.sources.recorded import RecordedSource

            replayed = isinstance(env.unwrapped.source, RecordedSource)
            backend = str(env.unwrapped.cost_backend)
            scenario = env.unwrapped.scenario
            out["map"] = map_info(scenario.world.kind, scenario.map.kind)
            result = run_episode(
                env,
                optimizer=spec["optimizer"],
                seed=int(spec["seed"]),
                optimizer_params=dict(spec["optimizer_params"]) or None,
            )
            gt = env.unwrapped.source.true_trajectory()[: len(result.records)]
        finally:
            env.close()
        d = result.to_json_dict(records=True)
        records = d.pop("records")
        for k in ("scenario", "optimizer", "seed"):
            d.pop(k, None)
        out.update(
            status="ok",
            summary=d,
            records=records,
            t_s=[r["t_s"] for r in records],
            est=result.estimates,
            gt=gt,
        )
    except Exception as exc:  # noqa: BLE001 (a failed cell is a result)
        out["error"] = _error_text(exc)
    out["wall_time_s"] = time.perf_counter() - t0
    try:
        out["versions"] = versions()
    except Exception:  # noqa: BLE001  # pragma: no cover
        out["versions"] = {}
    out["provenance"] = cell_provenance(gl_renderer_since(renders_before, replayed), backend)
    return out


def _worker_init(threads: int) -> None:
    """Share the cores among the worker processes: OpenCV's and numba's threads (the
    fast backends' default thread count follows numba's)."""
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        import cv2

        cv2.setNumThreads(threads)
    except ImportError:  # pragma: no cover
        pass


def make_row(cell: Cell, res: dict[str, Any], executor: str) -> dict[str, Any]:
    """The results row of a finished cell (calibration cells also carry ``task`` and
    ``calibration``; rows without ``task`` are tracking cells).

    A tracking cell whose env was made also has ``map`` (``{"kind", "self_map"}``,
    :func:`~stereoloc_gym.sources.log_maps.map_info`): the leaderboard labels
    self-maps from it.

    Every row has ``provenance`` (:func:`~stereoloc_gym.bench.provenance.cell_provenance`,
    from the worker; taken here, with ``gl_renderer`` ``"unknown"``, for a cell whose
    worker gave none); a cell keyed by content
    (:func:`~stereoloc_gym.bench.content.keyed_cell`) also ``base_id``,
    ``scenario_hash`` and ``content_hash``."""
    row = {
        "cell_id": cell.cell_id,
        "suite": cell.suite,
        "group": cell.group,
        "table": cell.table,
        "tables": list(cell.tables),
        "dataset": cell.dataset,
        "scenario": cell.scenario,
        "optimizer": cell.optimizer,
        "seed": cell.seed,
        "overrides": cell.overrides,
        "optimizer_params": cell.optimizer_params,
        "baseline": is_baseline(cell.optimizer),
        "status": res["status"],
        "error": res["error"],
        "summary": res["summary"],
        "wall_time_s": float(res.get("wall_time_s", 0.0)),
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "executor": executor,
        "versions": res.get("versions") or versions(),
        "provenance": res.get("provenance") or cell_provenance("unknown", None),
    }
    if res.get("map"):
        row["map"] = dict(res["map"])
    if cell.content_hash:
        row["base_id"] = cell.base_id
        row["scenario_hash"] = cell.scenario_hash
        row["content_hash"] = cell.content_hash
    if cell.task != "tracking":
        row["task"] = cell.task
        row["calibration"] = dict(cell.calibration)
    return row


def _failed(cell: Cell, message: str) -> dict[str, Any]:
    return {
        "cell_id": cell.cell_id,
        "status": "failed",
        "error": message,
        "summary": None,
        "records": None,
        "wall_time_s": 0.0,
        "versions": {},
    }
