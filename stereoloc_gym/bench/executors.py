"""Executors that run cells: isolated local worker processes, or a Ray cluster.

Local runs (:func:`_run_pool`, any ``workers`` >= 1) keep ``workers`` long-lived ``spawn``
processes, each fed one cell at a time over its own pipe, so the parent always knows
which cell each process holds:

- a cell whose process dies (a signal, ``os._exit``, a segfault in native code) is run
  once more in a fresh process; if that one dies too, the cell is recorded failed with
  ``"worker process died (signal 9 SIGKILL) twice running it"``. No other cell is blamed
  or rerun: every other process goes on with its own cell.
- a cell running longer than ``cell_timeout_s`` (counted from when its process picks it
  up, replay rendering included) has its process killed and is recorded failed with
  ``"timed out after S s"``; it is not retried (``--retry-failed`` reruns it).

With a replay cache, the first cell of each episode not yet rendered starts first
(:func:`replay_order`), so the renderings run side by side, and a worker never takes a
cell whose episode another worker is rendering (:func:`next_cell`): it takes the next
cell that does not wait, or waits itself, instead of rendering the same episode twice.

The parent alone writes results (through the ``on_result`` callback), so a killed bench
loses no finished row. Ray runs (:func:`_run_ray`) give each task its own worker
process, retry a task whose worker died once (``max_retries=1``) and apply the same
timeout with ``ray.cancel(force=True)``, counted from submission (no more tasks are in
flight than the cluster has CPUs).
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stereoloc_gym.bench.suites import Cell
from stereoloc_gym.bench.worker import _error_text, _failed, _worker_init, run_cell, uses_replay
from stereoloc_gym.errors import StereoLocError

EXECUTORS = ("local", "ray")

#: default per-cell time limit (s): the slowest shipped cells (the paper suite's
#: 1200-frame SGBM episodes, rendered into the replay cache by their first cell) should
#: take about 15 min on an idle core (scaled from the quick suite's slowest 40-frame
#: cell, 27 s with its rendering); 2 h leaves room for a loaded machine.
DEFAULT_CELL_TIMEOUT_S = 7200.0

#: how long a worker may take to exit after it is told to stop (s).
_EXIT_WAIT_S = 10.0


class BenchError(StereoLocError, RuntimeError):
    """A bench run cannot proceed (bad executor, missing ray, locked directory...)."""


OnResult = Callable[[Cell, dict[str, Any]], None]


def check_cell_timeout(value: float | None) -> float | None:
    """The per-cell time limit in seconds, ``None`` for none (``None`` or ``0``).

    Raises:
        BenchError: a negative, non-finite or non-numeric value.
    """
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise BenchError(f"cell_timeout_s must be seconds >= 0 or None, got {value!r}") from None
    if not math.isfinite(v) or v < 0:
        raise BenchError(f"cell_timeout_s must be seconds >= 0 or None, got {value!r}")
    return v or None


def _spec(cell: Cell, replay_dir: str | None) -> dict[str, Any]:
    return {**cell.spec(), "replay_dir": replay_dir}


def _timed_out(cell: Cell, limit_s: float, elapsed_s: float) -> dict[str, Any]:
    res = _failed(cell, f"timed out after {limit_s:g} s")
    res["wall_time_s"] = elapsed_s
    return res


def _death_text(exitcode: int | None) -> str:
    """``"signal 9 SIGKILL"``, ``"exit code 3"``: how a worker process ended."""
    if exitcode is None:
        return "exit status unknown"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown signal"
        return f"signal {-exitcode} {name}"
    return f"exit code {exitcode}"


# --------------------------------------------------------------------------- local


def replay_paths(cells: list[Cell], replay_dir: str | None) -> dict[str, Path | None]:
    """The replay directory each cell runs from (``None``: no replay cache, a cell that
    does not replay (:func:`~stereoloc_gym.bench.worker.uses_replay`), a scenario that
    replays a log already, or one that does not load, which its worker reports).

    Args:
        cells: the cells.
        replay_dir: the replay cache directory, or ``None`` for live episodes.

    Returns:
        ``{cell_id: path or None}``; cells of one (sensor content, seed) share a path.
    """
    from stereoloc_gym.bench.replay_cache import replay_path
    from stereoloc_gym.config.loading import load_scenario

    out: dict[str, Path | None] = {c.cell_id: None for c in cells}
    if replay_dir is None:
        return out
    loaded: dict[str, Any] = {}
    for c in cells:
        try:
            if not uses_replay(c.task, c.optimizer):
                continue
        except StereoLocError:  # a plugin that does not load: its worker reports it
            continue
        key = json.dumps([c.scenario_ref, c.overrides], sort_keys=True, default=str)
        if key not in loaded:
            try:
                loaded[key] = load_scenario(c.scenario_ref, **c.overrides)
            except StereoLocError:
                loaded[key] = None  # the cells' workers report it
        if loaded[key] is not None:
            out[c.cell_id] = replay_path(replay_dir, loaded[key], c.seed)
    return out


def _rendered(path: Path | None) -> bool:
    return path is None or (path / "manifest.json").is_file()


def replay_order(cells: list[Cell], replays: dict[str, Path | None]) -> list[Cell]:
    """``cells`` with the first cell of each replay not yet rendered moved to the front
    (in their order), then the rest in their order: the renderings start first, side
    by side on the workers, and the cells that replay them follow.

    Args:
        cells: the cells, in suite order.
        replays: :func:`replay_paths` of the cells.

    Returns:
        A new list; ``cells`` is not changed.
    """
    seen: set[Path] = set()
    first: list[Cell] = []
    rest: list[Cell] = []
    for c in cells:
        path = replays[c.cell_id]
        if path is not None and path not in seen and not _rendered(path):
            seen.add(path)
            first.append(c)
        else:
            rest.append(c)
    return first + rest


def next_cell(
    todo: list[Cell], replays: dict[str, Path | None], rendering: set[Path | None]
) -> Cell | None:
    """Remove and return the first cell of ``todo`` that does not wait for a replay
    another worker is rendering (it would render the same episode a second time).

    Args:
        todo: the cells left, in order (the chosen one is removed from it).
        replays: :func:`replay_paths` of the cells.
        rendering: the replay paths of the cells the busy workers hold.

    Returns:
        The cell, or ``None`` when every cell left waits for a rendering under way.
    """
    for i, c in enumerate(todo):
        path = replays[c.cell_id]
        if path is None or path not in rendering or _rendered(path):
            return todo.pop(i)
    return None


def _worker_main(conn: Any, threads: int) -> None:
    """A worker process: run the cells sent over ``conn`` until ``None`` comes.

    Messages to the parent: ``("start", cell_id)`` when a cell is picked up, then
    ``("done", result)`` (:func:`~stereoloc_gym.bench.worker.run_cell`'s dict).
    Ctrl-C is left to the parent, which stops its workers.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_init(threads)
    while True:
        try:
            spec = conn.recv()
        except EOFError:  # the parent is gone
            return
        if spec is None:
            return
        conn.send(("start", spec["cell_id"]))
        res = run_cell(spec)
        try:
            conn.send(("done", res))
        except Exception as exc:  # noqa: BLE001  (an unpicklable result: nothing was sent)
            err = f"the cell's result could not be sent to the bench: {_error_text(exc)}"
            keep = ("cell_id", "wall_time_s", "versions")
            conn.send(("done", {**{k: res.get(k) for k in keep}, "status": "failed",
                                "error": err, "summary": None, "records": None}))  # fmt: skip


@dataclass
class _Worker:
    """One worker process, the parent's end of its pipe and the cell it holds."""

    process: Any
    conn: Any
    cell: Cell | None = None
    started: float | None = None  # time.monotonic() when the worker picked the cell up

    def stop(self, kill: bool) -> None:
        if kill:
            self.process.kill()
        else:
            try:
                self.conn.send(None)
            except OSError:
                pass
        self.process.join(_EXIT_WAIT_S)
        if self.process.is_alive():  # pragma: no cover  (a worker stuck on exit)
            self.process.kill()
            self.process.join()
        self.conn.close()


def _run_pool(
    cells: list[Cell],
    workers: int,
    on_result: OnResult,
    replay_dir: str | None = None,
    cell_timeout_s: float | None = None,
) -> None:
    """Run ``cells`` in ``workers`` isolated ``spawn`` processes (see the module doc).

    Args:
        cells: the cells, started in this order.
        workers: processes at once (>= 1).
        on_result: called in this process with each cell and its result dict, once
            per cell.
        replay_dir: the replay cache directory, or ``None`` for live episodes.
        cell_timeout_s: per-cell limit in seconds (``None``: none).
    """
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    threads = max(1, (os.cpu_count() or 1) // workers)
    replays = replay_paths(cells, replay_dir)
    todo = replay_order(cells, replays)
    deaths: dict[str, int] = {}
    pool: list[_Worker] = []

    def start(cell: Cell) -> None:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(child, threads), daemon=True,
                           name=f"stereoloc-bench-{cell.cell_id}")  # fmt: skip
        proc.start()
        child.close()
        w = _Worker(proc, parent)
        pool.append(w)
        give(w, cell)

    def give(w: _Worker, cell: Cell) -> None:
        w.cell, w.started = cell, None
        try:
            w.conn.send(_spec(cell, replay_dir))
        except OSError:  # died between cells: the next wait() sees its sentinel
            pass

    def finish(w: _Worker, res: dict[str, Any]) -> None:
        cell = w.cell
        assert cell is not None
        w.cell, w.started = None, None
        on_result(cell, res)

    def died(w: _Worker) -> None:
        cell = w.cell
        w.process.join(_EXIT_WAIT_S)
        how = _death_text(w.process.exitcode)
        w.stop(kill=True)
        pool.remove(w)
        if cell is None:
            return
        deaths[cell.cell_id] = deaths.get(cell.cell_id, 0) + 1
        if deaths[cell.cell_id] >= 2:
            w.cell = cell
            finish(w, _failed(cell, f"worker process died ({how}) twice running it"))
        else:
            start(cell)  # once more, in a fresh process

    def take() -> Cell | None:
        rendering = {replays[w.cell.cell_id] for w in pool if w.cell is not None}
        return next_cell(todo, replays, rendering)

    try:
        while todo or pool:
            for w in [w for w in pool if w.cell is None]:
                cell = take() if todo and w.process.is_alive() else None
                if cell is not None:
                    give(w, cell)
                elif not (todo and w.process.is_alive()):
                    w.stop(kill=False)
                    pool.remove(w)
                # else: every cell left needs a replay another worker is rendering
            while todo and len(pool) < workers:
                cell = take()
                if cell is None:
                    break
                start(cell)
            if not pool:
                break
            now = time.monotonic()
            timeout = None
            if cell_timeout_s is not None:
                left = [w.started + cell_timeout_s - now for w in pool if w.started is not None]
                timeout = max(0.0, min(left)) if left else None
            ready = set(wait([w.conn for w in pool] + [w.process.sentinel for w in pool],
                             timeout))  # fmt: skip
            for w in list(pool):
                if w.conn in ready or (w.process.sentinel in ready and w.conn.poll()):
                    try:
                        kind, payload = w.conn.recv()
                    except (EOFError, OSError):
                        died(w)
                        continue
                    except Exception as exc:  # noqa: BLE001  (the result does not unpickle)
                        assert w.cell is not None
                        finish(w, _failed(w.cell, f"the cell's result could not be read: "
                                                  f"{_error_text(exc)}"))  # fmt: skip
                        continue
                    if kind == "start":
                        w.started = time.monotonic()
                    else:
                        finish(w, payload)
                elif w.process.sentinel in ready:
                    died(w)
            if cell_timeout_s is not None:
                now = time.monotonic()
                for w in list(pool):
                    if w.started is not None and now - w.started >= cell_timeout_s:
                        elapsed = now - w.started
                        cell = w.cell
                        assert cell is not None
                        w.stop(kill=True)
                        pool.remove(w)
                        w.cell = cell
                        finish(w, _timed_out(cell, cell_timeout_s, elapsed))
    finally:
        for w in pool:
            w.stop(kill=True)


# --------------------------------------------------------------------------- ray


def _run_ray(
    cells: list[Cell],
    workers: int,
    address: str | None,
    on_result: OnResult,
    cell_timeout_s: float | None = None,
) -> None:
    """Run ``cells`` as Ray tasks (live episodes); see the module doc for failures."""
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
        capacity = max(1, int(ray.cluster_resources().get("CPU", workers)))
        task = ray.remote(num_cpus=1, max_retries=1)(run_cell)
        todo = deque(cells)
        pending: dict[Any, tuple[Cell, float]] = {}
        while todo or pending:
            while todo and len(pending) < capacity:
                c = todo.popleft()
                pending[task.remote(c.spec())] = (c, time.monotonic())
            timeout = None
            if cell_timeout_s is not None:
                first = min(t for _, t in pending.values())
                timeout = max(0.0, first + cell_timeout_s - time.monotonic())
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=timeout)
            for ref in ready:
                c, _ = pending.pop(ref)
                try:
                    res = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 (worker died twice, ...)
                    res = _failed(c, _error_text(exc))
                on_result(c, res)
            if cell_timeout_s is not None:
                now = time.monotonic()
                for ref, (c, t0) in list(pending.items()):
                    if now - t0 >= cell_timeout_s:
                        ray.cancel(ref, force=True)
                        del pending[ref]
                        on_result(c, _timed_out(c, cell_timeout_s, now - t0))
    finally:
        if started:
            ray.shutdown()
