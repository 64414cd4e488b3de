"""Executors that run cells: inline, a local process pool, or a Ray cluster."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from stereoloc_gym.bench.suites import Cell
from stereoloc_gym.bench.worker import _error_text, _failed, _worker_init, run_cell
from stereoloc_gym.errors import StereoLocError

EXECUTORS = ("local", "ray")


class BenchError(StereoLocError, RuntimeError):
    """A bench run cannot proceed (bad executor, missing ray, locked directory...)."""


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

