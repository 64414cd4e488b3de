"""Benchmark suites: TOML suite files, cells, executors and resumable runs.

A *suite* (``scenarios/suites/NAME.toml``, shipped in ``stereoloc_gym.scenarios``, or a
path) lists *groups*; each group crosses one scenario (with overrides) with optimizers
and seeds, and every (group, optimizer, seed) is a *cell*: one
:func:`~stereoloc_gym.tracking.run_episode`. :func:`run_suite` runs the cells that have
no results row yet (a finished cell is never recomputed), in a ``spawn`` process pool
or as Ray tasks, and only the parent process writes the output (through
:mod:`stereoloc_gym.results_io`). Local runs render each (scenario content, seed) once
and replay it for every optimizer (:mod:`stereoloc_gym.logs.replay_cache`).

Suite schema (unknown keys and wrong types are errors naming the file and key)::

    name = "quick"                       # required, str
    description = "..."                  # str
    seeds = [0, 1]                       # list of int: default seeds of every group
    optimizers = ["pso", "mpml"]         # list of str: default optimizers
    overrides = { episode_frames = 40 }  # table: scenario overrides of every group
    optimizer_params = {}                # table: optimizer parameters of every group

    [[groups]]                           # one or more
    name = "d1s1"                        # str, default: the table tags joined by "+"
    table = "table3"                     # str or list of str: leaderboard table tags
    dataset = "D1"                       # str: data set / sequence label
    scenario = "urban_grid"              # required: shipped name or path (relative
                                         #   to the suite file)
    optimizers = ["mpml", "pf"]          # optional, replaces the suite's
    seeds = [0, 1, 2]                    # optional, replaces the suite's
    optimizer_params = { }               # optional, merged over the suite's
    [groups.overrides]                   # optional, deep-merged over the suite's
    episode_frames = 300
    stereo.prune = false                 # nested tables or flat "stereo__prune" keys

**Calibration groups** (the off-line phase, :mod:`stereoloc_gym.calibration`): a group
with ``task = "calibration"`` makes each (optimizer, seed) cell one calibration of
``vehicle_T_camera`` on a training set drawn from the group's scenario (with its
overrides; ``stereo.prune`` says whether the training depth is pruned); the seed is
the optimizer's trial seed, the training set comes from ``calibration.training_seed``,
so the trials of a group share it::

    [[groups]]
    name = "t1-calib-pruned"
    task = "calibration"                 # "tracking" (the default) or "calibration"
    table = ["table1"]
    scenario = "urban_grid"
    optimizers = ["pso", "ga", "sa"]
    [groups.calibration]                 # every key optional (defaults shown)
    frames = 15                          # training frames
    budget = 500                         # evaluations of the summed objective
    training_seed = 0                    # seed of the training episode and the guess
    limits = [0.2, 0.2, 0.2, 2.0, 2.0, 2.0]        # search half-widths (m, deg)
    guess_error = [0.1, 0.1, 0.1, 1.0, 1.0, 1.0]   # error of the drawn guess (m, deg)
    min_sky_openness = 0.6
    min_spacing_frames = 5
    backend = "fast"

Override *values* are checked when the cell runs (by
:func:`~stereoloc_gym.scenario.load_scenario`): a cell whose scenario or optimizer is
broken is recorded with ``status = "failed"`` and the suite goes on;
:func:`check_suite` lists such problems up front.

**Cell id**: ``<group>.<scenario>.<optimizer>.s<seed>.<hash>``, the hash being the first
8 hex digits of the SHA-1 of the canonical JSON of the cell's nested overrides and
optimizer parameters; characters outside ``[A-Za-z0-9_+-]`` become ``-``. It depends
only on what the cell computes and its group, not on the order of the file.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
import os
import platform
import re
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from stereoloc_gym.bench_calib import (
    CALIBRATION_DEFAULTS,
    calibration_params,
    run_calibration_cell,
)
from stereoloc_gym.results_io import (
    ResultsWriter,
    lock_output_dir,
    prepare_resume,
    results_path,
)
from stereoloc_gym.scenario import read_toml, resolve_shipped_toml, shipped_names

EXECUTORS = ("local", "ray")
ENV_ID = "stereoloc_gym:StereoLoc-v0"


class SuiteError(ValueError):
    """A suite file is malformed or unknown; the message names the file and key."""


class BenchError(RuntimeError):
    """A bench run cannot proceed (bad executor, missing ray, locked directory...)."""


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class Group:
    """One ``[[groups]]`` table, with the suite's defaults applied."""

    name: str
    scenario: str
    tables: tuple[str, ...]
    dataset: str
    optimizers: tuple[str, ...]
    seeds: tuple[int, ...]
    overrides: dict[str, Any]
    optimizer_params: dict[str, Any]
    task: str = "tracking"
    calibration: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Suite:
    """A loaded suite (see the module docstring for the schema)."""

    name: str
    description: str
    groups: tuple[Group, ...]
    source_file: str = ""

    def cells(self) -> list[Cell]:
        """The expanded cells, in file order (see :func:`expand_cells`)."""
        return expand_cells(self)


@dataclass(frozen=True)
class Cell:
    """One episode of a suite: a (group, scenario, optimizer, seed, overrides)."""

    cell_id: str
    suite: str
    group: str
    tables: tuple[str, ...]
    dataset: str
    scenario: str
    scenario_ref: str
    optimizer: str
    seed: int
    overrides: dict[str, Any] = field(default_factory=dict)
    optimizer_params: dict[str, Any] = field(default_factory=dict)
    task: str = "tracking"
    calibration: dict[str, Any] = field(default_factory=dict)

    @property
    def table(self) -> str:
        """The first table tag (``""`` if none)."""
        return self.tables[0] if self.tables else ""

    def spec(self) -> dict[str, Any]:
        """A plain, picklable description of the cell (what workers get)."""
        d = dataclasses.asdict(self)
        d["tables"] = list(self.tables)
        return d


_TOP_KEYS = {
    "name": str,
    "description": str,
    "seeds": "ints",
    "optimizers": "strs",
    "overrides": dict,
    "optimizer_params": dict,
    "groups": "groups",
}
_GROUP_KEYS = {
    "name": str,
    "table": "str_or_strs",
    "dataset": str,
    "scenario": str,
    "optimizers": "strs",
    "seeds": "ints",
    "overrides": dict,
    "optimizer_params": dict,
    "task": str,
    "calibration": dict,
}
#: Tasks a group can run.
TASKS = ("tracking", "calibration")
_KIND_TEXT = {
    str: "a string",
    dict: "a table",
    "ints": "a list of integers",
    "strs": "a list of strings",
    "str_or_strs": "a string or a list of strings",
    "groups": "an array of tables ([[groups]])",
}


def _check_type(value: Any, kind: Any, where: str, path: Path) -> None:
    ok: bool
    if kind is str:
        ok = isinstance(value, str)
    elif kind is dict:
        ok = isinstance(value, dict)
    elif kind == "ints":
        ok = isinstance(value, list) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value
        )
    elif kind == "strs":
        ok = isinstance(value, list) and all(isinstance(v, str) for v in value)
    elif kind == "str_or_strs":
        ok = isinstance(value, str) or (
            isinstance(value, list) and all(isinstance(v, str) for v in value)
        )
    elif kind == "groups":
        ok = isinstance(value, list) and all(isinstance(v, dict) for v in value)
    else:  # pragma: no cover
        raise TypeError(kind)
    if not ok:
        raise SuiteError(f"{path}: {where}: expected {_KIND_TEXT[kind]}, got {value!r}")


def _check_keys(table: dict[str, Any], spec: dict[str, Any], where: str, path: Path) -> None:
    for key, value in table.items():
        dotted = f"{where}.{key}" if where else key
        if key not in spec:
            raise SuiteError(
                f"{path}: unknown key {dotted!r}; expected one of: {', '.join(sorted(spec))}"
            )
        _check_type(value, spec[key], dotted, path)


def _nest(overrides: dict[str, Any], where: str, path: Path) -> dict[str, Any]:
    """Nested form of overrides given as nested tables and/or flat ``a__b`` keys."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        parts = key.split("__")
        if any(not p for p in parts):
            raise SuiteError(f"{path}: {where}.{key}: empty key part")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SuiteError(f"{path}: {where}.{key}: conflicts with another override")
        leaf = parts[-1]
        if isinstance(value, dict):
            value = _nest(value, f"{where}.{key}", path)
            if isinstance(node.get(leaf), dict):
                value = _deep_merge(node[leaf], value)
        node[leaf] = value
    return out


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def suite_names() -> list[str]:
    """Names of the suites shipped with the package."""
    return shipped_names("suites")


def resolve_suite_path(name_or_path: str | Path) -> Path:
    """A shipped suite name or a path, as an existing file path."""
    return resolve_shipped_toml(name_or_path, subdir="suites", kind="suite", error=SuiteError)


def _resolve_scenario_ref(scenario: str, suite_path: Path) -> str:
    p = Path(scenario)
    if p.suffix == ".toml" or "/" in scenario:
        if not p.is_absolute():
            p = suite_path.parent / p
        return str(p)
    return scenario


def load_suite(name_or_path: str | Path) -> Suite:
    """Load and check a suite file (types and keys; see the module docstring).

    Raises:
        SuiteError: naming the file and the dotted key at fault.
    """
    path = resolve_suite_path(name_or_path)
    table = read_toml(path, SuiteError)
    _check_keys(table, _TOP_KEYS, "", path)
    for req in ("name", "groups"):
        if req not in table:
            raise SuiteError(f"{path}: missing required key {req!r}")
    if not table["groups"]:
        raise SuiteError(f"{path}: groups: at least one [[groups]] table is needed")
    seeds = table.get("seeds")
    opts = table.get("optimizers")
    top_over = _nest(table.get("overrides", {}), "overrides", path)
    top_params = dict(table.get("optimizer_params", {}))
    groups: list[Group] = []
    names: dict[str, int] = {}
    for i, g in enumerate(table["groups"]):
        where = f"groups[{i}]"
        _check_keys(g, _GROUP_KEYS, where, path)
        if "scenario" not in g:
            raise SuiteError(f"{path}: {where}: missing required key 'scenario'")
        tag = g.get("table", [])
        tables = (tag,) if isinstance(tag, str) else tuple(tag)
        g_seeds = g.get("seeds", seeds)
        g_opts = g.get("optimizers", opts)
        if not g_seeds:
            raise SuiteError(f"{path}: {where}.seeds: no seeds (set seeds here or at the top)")
        if not g_opts:
            raise SuiteError(
                f"{path}: {where}.optimizers: no optimizers (set them here or at the top)"
            )
        if len(set(g_seeds)) != len(g_seeds):
            raise SuiteError(f"{path}: {where}.seeds: repeated seed in {g_seeds}")
        if len(set(g_opts)) != len(g_opts):
            raise SuiteError(f"{path}: {where}.optimizers: repeated name in {g_opts}")
        if any(not s.strip() for s in g_opts):
            raise SuiteError(f"{path}: {where}.optimizers: empty optimizer name")
        name = g.get("name") or ("+".join(tables) if tables else "main")
        if not re.fullmatch(r"[A-Za-z0-9_+\-]+", name):
            raise SuiteError(
                f"{path}: {where}.name: {name!r} must use only letters, digits, '_', '+', '-'"
            )
        over = _deep_merge(top_over, _nest(g.get("overrides", {}), f"{where}.overrides", path))
        params = {**top_params, **g.get("optimizer_params", {})}
        task = g.get("task", "tracking")
        if task not in TASKS:
            raise SuiteError(f"{path}: {where}.task: {task!r} is not one of {', '.join(TASKS)}")
        calib = calibration_params(
            g.get("calibration"), task, f"{where}.calibration", path, SuiteError
        )
        groups.append(
            Group(
                name=name,
                scenario=g["scenario"],
                tables=tables,
                dataset=g.get("dataset", ""),
                optimizers=tuple(g_opts),
                seeds=tuple(g_seeds),
                overrides=over,
                optimizer_params=params,
                task=task,
                calibration=calib,
            )
        )
        names.setdefault(name, i)
    suite = Suite(
        name=table["name"],
        description=table.get("description", ""),
        groups=tuple(groups),
        source_file=str(path),
    )
    ids: dict[str, str] = {}
    for c in expand_cells(suite):
        if c.cell_id in ids:
            raise SuiteError(
                f"{path}: groups {ids[c.cell_id]!r} and {c.group!r} define the same cell "
                f"{c.cell_id!r} (give the groups different names)"
            )
        ids[c.cell_id] = c.group
    return suite


def select_groups(suite: Suite, patterns: Iterable[str]) -> Suite:
    """The suite restricted to the groups whose name matches one of ``patterns``.

    Patterns are shell-style (:mod:`fnmatch`, e.g. ``"t1-*"``); cell ids do not change.

    Raises:
        SuiteError: a pattern matches no group (the message lists the group names).
    """
    pats = list(patterns)
    for pat in pats:
        if not any(fnmatch.fnmatchcase(g.name, pat) for g in suite.groups):
            raise SuiteError(
                f"{suite.source_file or suite.name}: no group matches {pat!r}; groups: "
                f"{', '.join(g.name for g in suite.groups)}"
            )
    keep = tuple(g for g in suite.groups if any(fnmatch.fnmatchcase(g.name, p) for p in pats))
    return dataclasses.replace(suite, groups=keep)


# --------------------------------------------------------------------------- cells


def overrides_hash(
    overrides: dict[str, Any],
    optimizer_params: dict[str, Any],
    calibration: dict[str, Any] | None = None,
) -> str:
    """8 hex digits identifying a cell's overrides and optimizer parameters (and, for a
    calibration cell, its calibration parameters; tracking cells hash as before)."""
    what: dict[str, Any] = {"overrides": overrides, "optimizer_params": optimizer_params}
    if calibration:
        what["calibration"] = calibration
    canon = json.dumps(
        what,
        sort_keys=True,
        separators=(",", ":"),
        default=str,
    )
    return hashlib.sha1(canon.encode("utf-8")).hexdigest()[:8]


def _safe(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_+\-]", "-", s)


def make_cell_id(
    group: str,
    scenario: str,
    optimizer: str,
    seed: int,
    overrides: dict[str, Any],
    optimizer_params: dict[str, Any] | None = None,
    calibration: dict[str, Any] | None = None,
) -> str:
    """The stable id ``<group>.<scenario>.<optimizer>.s<seed>.<hash>``."""
    stem = Path(scenario).stem if scenario.endswith(".toml") or "/" in scenario else scenario
    h = overrides_hash(overrides, optimizer_params or {}, calibration)
    return ".".join([_safe(group), _safe(stem), _safe(optimizer), f"s{int(seed)}", h])


def expand_cells(suite: Suite) -> list[Cell]:
    """Every cell of the suite: groups in file order, optimizers, then seeds."""
    src = Path(suite.source_file) if suite.source_file else Path(".")
    out: list[Cell] = []
    for g in suite.groups:
        ref = _resolve_scenario_ref(g.scenario, src)
        for opt in g.optimizers:
            for seed in g.seeds:
                out.append(
                    Cell(
                        cell_id=make_cell_id(
                            g.name,
                            g.scenario,
                            opt,
                            seed,
                            g.overrides,
                            g.optimizer_params,
                            g.calibration,
                        ),
                        suite=suite.name,
                        group=g.name,
                        tables=g.tables,
                        dataset=g.dataset,
                        scenario=g.scenario,
                        scenario_ref=ref,
                        optimizer=opt,
                        seed=int(seed),
                        overrides=g.overrides,
                        optimizer_params=g.optimizer_params,
                        task=g.task,
                        calibration=g.calibration,
                    )
                )
    return out


def check_optimizer_name(name: str) -> None:
    """Raise ``ValueError`` (the registry's message) unless ``name`` can be built."""
    import optimizers

    prefix, sep, _ = name.partition(":")
    if sep:
        if prefix not in optimizers.prefixes():
            raise optimizers.UnknownOptimizerError(
                f"unknown optimizer family {prefix!r} in {name!r}; families: "
                f"{', '.join(optimizers.prefixes()) or 'none'}"
            )
        return
    from optimizers.registry import get_factory

    get_factory(name)


def check_suite(suite: Suite) -> list[str]:
    """Problems the suite's cells will hit (unknown optimizers, invalid overrides).

    Cheap (no world is built). Each message names the group; such cells would be
    recorded as failed by :func:`run_suite`.
    """
    from stereoloc_gym.scenario import load_scenario

    problems: list[str] = []
    for g in suite.groups:
        ref = _resolve_scenario_ref(
            g.scenario, Path(suite.source_file) if suite.source_file else Path(".")
        )
        try:
            load_scenario(ref, **g.overrides)
        except Exception as exc:  # noqa: BLE001 (reported, not raised)
            problems.append(f"group {g.name!r}: scenario {g.scenario!r}: {exc}")
        for opt in g.optimizers:
            try:
                check_optimizer_name(opt)
            except Exception as exc:  # noqa: BLE001
                problems.append(f"group {g.name!r}: optimizer {opt!r}: {exc}")
    return problems


# --------------------------------------------------------------------------- worker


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


def run_cell(spec: dict[str, Any]) -> dict[str, Any]:
    """Run one cell (in any process); never raises for the cell's own errors.

    Args:
        spec: :meth:`Cell.spec`, optionally with ``"replay_dir"``: run the episode from
            the replay cache there (:mod:`stereoloc_gym.logs.replay_cache`).

    Returns:
        ``{"cell_id", "status", "error", "summary", "records", "t_s", "est", "gt",
        "wall_time_s", "versions"}``; failed cells have ``None`` for the data.
    """
    t0 = time.perf_counter()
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
            out.update(status="ok", summary=run_calibration_cell(spec))
            out["wall_time_s"] = time.perf_counter() - t0
            out["versions"] = versions()
            return out
        import gymnasium as gym

        import stereoloc_gym  # noqa: F401  (registers the env ids)
        from stereoloc_gym.tracking import run_episode

        check_optimizer_name(spec["optimizer"])
        if spec.get("replay_dir"):
            from stereoloc_gym.logs.replay_cache import replay_env

            env = replay_env(spec["scenario_ref"], spec["overrides"], int(spec["seed"]),
                             spec["replay_dir"])  # fmt: skip
        else:
            env = gym.make(ENV_ID, scenario=spec["scenario_ref"], **spec["overrides"])
        try:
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
    ``calibration``; rows without ``task`` are tracking cells)."""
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
        "status": res["status"],
        "error": res["error"],
        "summary": res["summary"],
        "wall_time_s": float(res.get("wall_time_s", 0.0)),
        "finished_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "executor": executor,
        "versions": res.get("versions") or versions(),
    }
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


# --------------------------------------------------------------------------- executors

OnResult = Callable[[Cell, dict[str, Any]], None]


def _spec(cell: Cell, replay_dir: str | None) -> dict[str, Any]:
    return {**cell.spec(), "replay_dir": replay_dir}


def _run_inline(cells: list[Cell], on_result: OnResult, replay_dir: str | None = None) -> None:
    for c in cells:
        on_result(c, run_cell(_spec(c, replay_dir)))


def _run_pool(
    cells: list[Cell], workers: int, on_result: OnResult, replay_dir: str | None = None
) -> None:
    """A ``spawn`` process pool; a dead worker process restarts the pool once per cell."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // workers)
    todo = list(cells)
    crashes: dict[str, int] = {}
    while todo:
        pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init,
                                   initargs=(threads,))  # fmt: skip
        broken = False
        try:
            futs = {pool.submit(run_cell, _spec(c, replay_dir)): c for c in todo}
            todo = []
            pending = set(futs)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    c = futs[f]
                    try:
                        res = f.result()
                    except BrokenProcessPool:
                        broken = True
                        crashes[c.cell_id] = crashes.get(c.cell_id, 0) + 1
                        if crashes[c.cell_id] >= 2:
                            on_result(c, _failed(c, "worker process died twice running it"))
                        else:
                            todo.append(c)
                        continue
                    except Exception as exc:  # noqa: BLE001  (e.g. unpicklable result)
                        res = _failed(c, _error_text(exc))
                    on_result(c, res)
        finally:
            pool.shutdown(wait=not broken, cancel_futures=True)


def _run_ray(cells: list[Cell], workers: int, address: str | None, on_result: OnResult) -> None:
    try:
        import ray
    except ImportError:
        raise BenchError(
            "--executor ray needs ray: pip install 'stereoloc-gym[ray]' (or pip install ray)"
        ) from None
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, include_dashboard=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False)
        started = True
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_cell)
        pending = {task.remote(c.spec()): c for c in cells}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                c = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 (worker died, ...)
                    res = _failed(c, _error_text(exc))
                on_result(c, res)
    finally:
        if started:
            ray.shutdown()


# --------------------------------------------------------------------------- run_suite


@dataclass
class RunStats:
    """What one :func:`run_suite` call did."""

    total: int = 0
    skipped: int = 0
    computed: int = 0
    failed: int = 0
    frames: int = 0
    wall_time_s: float = 0.0
    failed_ids: list[str] = field(default_factory=list)


#: stats of the latest :func:`run_suite` call in this process.
last_run: RunStats = RunStats()


def default_out_dir(suite: Suite) -> Path:
    """``runs/<suite name>``."""
    return Path("runs") / suite.name


def run_suite(
    suite: Suite | str | Path,
    out_dir: str | Path | None = None,
    workers: int = 1,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    cells: Iterable[str] | None = None,
    replay: bool = True,
) -> Path:
    """Run a suite's unfinished cells and append them to ``out_dir/results.jsonl``.

    With ``replay`` (the default, local executor), each (scenario content, seed) is
    rendered once into ``out_dir/.replay/`` and every optimizer cell of it runs from
    that log; the results equal live episodes bit for bit
    (:mod:`stereoloc_gym.logs.replay_cache`). An edited scenario is rendered again.

    Args:
        suite: a :class:`Suite`, a shipped suite name or a path.
        out_dir: output directory (default ``runs/<suite name>``).
        workers: parallel cells. ``local``: 1 runs in this process, more in a
            ``spawn`` process pool (each worker with its own EGL contexts); ``ray``:
            the local cluster's CPUs when ray is started here.
        executor: ``"local"`` or ``"ray"`` (``address`` of a cluster, else local).
        progress: draw a progress bar (tqdm, on stderr).
        retry_failed: remove failed rows first and run those cells again.
        cells: only these cell ids (default all).
        replay: render each (scenario, seed) once and replay it for every optimizer;
            ``False`` renders every cell live. Ray runs always render live (its
            workers need not share a disk).

    Returns:
        The path of ``results.jsonl``. :data:`last_run` holds the counts.

    Raises:
        SuiteError: the suite cannot be loaded.
        BenchError: bad arguments, ray missing, the directory locked by another run.
    """
    global last_run
    if not isinstance(suite, Suite):
        suite = load_suite(suite)
    if executor not in EXECUTORS:
        raise BenchError(f"unknown executor {executor!r}; use one of {', '.join(EXECUTORS)}")
    if int(workers) < 1:
        raise BenchError(f"workers must be >= 1, got {workers!r}")
    workers = int(workers)
    out = Path(out_dir) if out_dir is not None else default_out_dir(suite)
    all_cells = expand_cells(suite)
    if cells is not None:
        wanted = set(cells)
        unknown = wanted - {c.cell_id for c in all_cells}
        if unknown:
            raise BenchError(f"unknown cell ids: {', '.join(sorted(unknown))}")
        all_cells = [c for c in all_cells if c.cell_id in wanted]
    stats = RunStats(total=len(all_cells))
    last_run = stats
    t_start = time.perf_counter()
    replay_dir = str(out / ".replay") if replay and executor == "local" else None
    with lock_output_dir(out):
        state = prepare_resume(out, retry_failed=retry_failed)
        todo = [c for c in all_cells if c.cell_id not in state.done]
        stats.skipped = len(all_cells) - len(todo)
        writer = ResultsWriter(out)
        bar = _progress_bar(suite.name, len(all_cells), stats.skipped, progress)
        computed_frames = 0

        def on_result(cell: Cell, res: dict[str, Any]) -> None:
            nonlocal computed_frames
            row = make_row(cell, res, executor)
            try:
                writer.write_cell(
                    row, res.get("records"), res.get("t_s"), res.get("est"), res.get("gt")
                )
            except (ValueError, TypeError) as exc:  # unwritable data: the cell failed
                res = _failed(cell, f"writing the cell's output failed: {_error_text(exc)}")
                row = make_row(cell, res, executor)
                writer.write_cell(row)
            stats.computed += 1
            if res["status"] != "ok":
                stats.failed += 1
                stats.failed_ids.append(cell.cell_id)
                first = (res["error"] or "").splitlines()[0] if res["error"] else "?"
                _bar_write(bar, f"failed: {cell.cell_id}: {first}")
            else:
                computed_frames += int(res["summary"].get("frames", 0))
            stats.frames = computed_frames
            if bar is not None:
                el = max(time.perf_counter() - t_start, 1e-9)
                bar.set_postfix(fps=f"{computed_frames / el:.1f}", failed=stats.failed,
                                refresh=False)  # fmt: skip
                bar.update(1)

        try:
            if not todo:
                pass
            elif executor == "ray":
                _run_ray(todo, workers, address, on_result)
            elif workers == 1 or len(todo) == 1:
                _run_inline(todo, on_result, replay_dir)
            else:
                _run_pool(todo, min(workers, len(todo)), on_result, replay_dir)
        finally:
            if bar is not None:
                bar.close()
            stats.wall_time_s = time.perf_counter() - t_start
    return results_path(out)


def _progress_bar(name: str, total: int, initial: int, enabled: bool) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        initial=initial,
        desc=name,
        unit="cell",
        file=sys.stderr,
        dynamic_ncols=True,
        smoothing=0.1,
    )


def _bar_write(bar: Any, text: str) -> None:
    if bar is not None:
        bar.write(text, file=sys.stderr)
    else:
        print(text, file=sys.stderr)


__all__ = [
    "CALIBRATION_DEFAULTS",
    "EXECUTORS",
    "TASKS",
    "BenchError",
    "Cell",
    "Group",
    "RunStats",
    "Suite",
    "SuiteError",
    "check_optimizer_name",
    "check_suite",
    "default_out_dir",
    "expand_cells",
    "last_run",
    "load_suite",
    "make_cell_id",
    "make_row",
    "overrides_hash",
    "resolve_suite_path",
    "run_cell",
    "run_suite",
    "select_groups",
    "suite_names",
    "versions",
]
