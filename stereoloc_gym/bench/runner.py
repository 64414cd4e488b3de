"""Benchmark runs: a suite's cells run, resumably, into a results file.

A *suite* (``scenarios/suites/NAME.toml``, shipped in ``stereoloc_gym.scenarios``, or a
path) lists *groups*; each group crosses one scenario (with overrides) with optimizers
and seeds, and every (group, optimizer, seed) is a *cell*: one
:func:`~stereoloc_gym.envs.episode.run_episode`. :func:`run_suite` runs the cells that have
no results row of their content yet (a finished cell is never recomputed; one whose
scenario, a file it names or the package version changed is computed again, the rows
of the old content kept, not used: :mod:`stereoloc_gym.bench.content`), in isolated
``spawn`` worker processes or as Ray tasks, and only the parent process writes the output
(through :mod:`stereoloc_gym.bench.results`). A cell that kills its process or runs past
the per-cell time limit is recorded failed and the suite goes on
(:mod:`stereoloc_gym.bench.executors`). Local runs render each (scenario content, seed) once
and replay it for every optimizer (:mod:`stereoloc_gym.bench.replay_cache`).

The suite file's schema and the cell ids are in :mod:`stereoloc_gym.bench.suites`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stereoloc_gym.bench.calibration_cells import (
    CALIBRATION_DEFAULTS,
)
from stereoloc_gym.bench.content import base_cell_id, keyed_cells
from stereoloc_gym.bench.executors import (
    DEFAULT_CELL_TIMEOUT_S,
    EXECUTORS,
    BenchError,
    _run_pool,
    _run_ray,
    check_cell_timeout,
)
from stereoloc_gym.bench.names import check_optimizer_name
from stereoloc_gym.bench.results import ResultsWriter, lock_output_dir, prepare_resume, results_path
from stereoloc_gym.bench.suites import Cell, Suite, expand_cells, load_suite
from stereoloc_gym.bench.worker import _error_text, _failed, make_row

# --------------------------------------------------------------------------- run_suite


@dataclass
class RunStats:
    """What one :func:`run_suite` call did.

    ``stale``: rows of the results file for cells of this run whose content differs
    from the cells' (an edited scenario, file or package version): kept, not used.
    """

    total: int = 0
    skipped: int = 0
    computed: int = 0
    failed: int = 0
    stale: int = 0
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
    cell_timeout_s: float | None = DEFAULT_CELL_TIMEOUT_S,
) -> Path:
    """Run a suite's unfinished cells and append them to ``out_dir/results.jsonl``.

    With ``replay`` (the default, local executor), each (scenario content, seed) is
    rendered once into ``out_dir/.replay/`` and every optimizer cell of it runs from
    that log; the results equal live episodes bit for bit
    (:mod:`stereoloc_gym.bench.replay_cache`). An edited scenario is rendered again.
    The episodes to render start first, side by side, and no episode is rendered by two
    workers at once (:func:`~stereoloc_gym.bench.executors.replay_order`); rows are
    appended in the order cells finish.

    Args:
        suite: a :class:`Suite`, a shipped suite name or a path.
        out_dir: output directory (default ``runs/<suite name>``).
        workers: parallel cells. ``local``: that many long-lived ``spawn`` worker
            processes (also for 1: a cell that kills its process does not kill the
            bench), each with its own EGL contexts, one cell at a time; a cell whose
            process dies is run once more in a fresh process, then recorded failed
            (``"worker process died (signal 9 SIGKILL) twice running it"``), and no
            other cell is affected. ``ray``: the local cluster's CPUs when ray is
            started here.
        executor: ``"local"`` or ``"ray"`` (``address`` of a cluster, else local).
        progress: draw a progress bar (tqdm, on stderr).
        retry_failed: remove failed rows first and run those cells again.
        cells: only these cells, by readable or keyed id (default all).
        replay: render each (scenario, seed) once and replay it for every optimizer;
            ``False`` renders every cell live. Ray runs always render live (its
            workers need not share a disk).
        cell_timeout_s: a cell running longer (seconds, from when its worker picks
            it up; replay rendering included) is killed and recorded failed with
            ``"timed out after S s"``; ``None`` or ``0``: no limit. Default
            :data:`~stereoloc_gym.bench.executors.DEFAULT_CELL_TIMEOUT_S` (2 h). On
            Ray it counts from the task's submission.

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
    cell_timeout_s = check_cell_timeout(cell_timeout_s)
    out = Path(out_dir) if out_dir is not None else default_out_dir(suite)
    all_cells = _selected(keyed_cells(expand_cells(suite)), cells)
    stats = RunStats(total=len(all_cells))
    last_run = stats
    t_start = time.perf_counter()
    replay_dir = str(out / ".replay") if replay and executor == "local" else None
    with lock_output_dir(out):
        state = prepare_resume(out, retry_failed=retry_failed)
        todo = [c for c in all_cells if c.cell_id not in state.done]
        stats.skipped = len(all_cells) - len(todo)
        stats.stale = len(stale_rows(all_cells, state.rows))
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
                _run_ray(todo, workers, address, on_result, cell_timeout_s)
            else:
                _run_pool(todo, min(workers, len(todo)), on_result, replay_dir, cell_timeout_s)
        finally:
            if bar is not None:
                bar.close()
            stats.wall_time_s = time.perf_counter() - t_start
    return results_path(out)


def _selected(keyed: list[Cell], cells: Iterable[str] | None) -> list[Cell]:
    """The keyed cells named in ``cells`` (readable or keyed ids; ``None``: all)."""
    if cells is None:
        return keyed
    wanted = set(cells)
    unknown = wanted - {c.cell_id for c in keyed} - {c.base_id for c in keyed}
    if unknown:
        raise BenchError(f"unknown cell ids: {', '.join(sorted(unknown))}")
    return [c for c in keyed if c.cell_id in wanted or c.base_id in wanted]


def stale_rows(cells: Iterable[Cell], rows: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of ``cells`` (by readable id) whose content is not the cells' own.

    Args:
        cells: keyed cells (:func:`~stereoloc_gym.bench.content.keyed_cells`).
        rows: results rows.
    """
    keys = {c.base_id: c.cell_id for c in cells}
    return [r for r in rows if base_cell_id(r) in keys and r["cell_id"] != keys[base_cell_id(r)]]


@dataclass(frozen=True)
class SuiteState:
    """The state of a suite's cells in an output directory (:func:`suite_state`).

    Attributes:
        cells: the keyed cells, in suite order.
        status: per keyed cell id, ``"ok"``, ``"failed"`` or ``"todo"``.
        stale: rows of these cells with other content (kept, not used).
    """

    cells: list[Cell]
    status: dict[str, str]
    stale: list[dict[str, Any]]

    @property
    def todo(self) -> int:
        """Cells without a row of their content."""
        return sum(s == "todo" for s in self.status.values())


def suite_state(suite: Suite, out_dir: str | Path) -> SuiteState:
    """What :func:`run_suite` would find in ``out_dir`` (read only; nothing is written).

    Raises:
        ResultsFileError: the results file is corrupt.
    """
    import warnings

    from stereoloc_gym.bench.results import read_results

    keyed = keyed_cells(expand_cells(suite))
    rp = results_path(Path(out_dir))
    rows: list[dict[str, Any]] = []
    if rp.exists():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows = read_results(rp)
    done = {r["cell_id"]: str(r["status"]) for r in rows}
    status = {c.cell_id: done.get(c.cell_id, "todo") for c in keyed}
    return SuiteState(keyed, status, stale_rows(keyed, rows))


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
    "DEFAULT_CELL_TIMEOUT_S",
    "EXECUTORS",
    "BenchError",
    "Cell",
    "RunStats",
    "Suite",
    "SuiteState",
    "check_optimizer_name",
    "default_out_dir",
    "expand_cells",
    "last_run",
    "load_suite",
    "make_row",
    "run_suite",
    "stale_rows",
    "suite_state",
]
