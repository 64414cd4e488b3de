"""The one I/O module for benchmark results: results rows, per-step records, and where
a cell's trajectory files go.

Nothing else in the package reads or writes these formats; :mod:`stereoloc_gym.bench`
writes through :class:`ResultsWriter`, the leaderboard and the tests read through
:func:`read_results`, :func:`read_steps` and :func:`read_tum`. The trajectory formats
(TUM, KITTI poses, KITTI times) live in :mod:`stereoloc_gym.evaluation.trajectory_io`;
their functions are re-exported here for the callers that always imported them here.

Layout of an output directory (``runs/<suite>`` by default)::

    results.jsonl                  one JSON object per line, one line per finished cell
    steps.jsonl                    one JSON object per line: {"cell_id", "records": [...]}
    trajectories/<cell_id>.est.tum the estimated trajectory (TUM format)
    trajectories/<cell_id>.gt.tum  the ground-truth trajectory (TUM format)
    trajectories/<cell_id>.est.kitti.txt  the same poses, KITTI poses format
    trajectories/<cell_id>.gt.kitti.txt   (12 numbers a line, no time stamps)
    trajectories/<cell_id>.times.txt      their time stamps, s (KITTI times.txt)
    .lock                          held (flock) while a bench run writes the directory

**results.jsonl** rows (UTF-8, ``json.dumps(sort_keys=True)``, ``\\n``-terminated):
``cell_id`` (str), ``suite`` (str), ``group`` (str), ``table`` (str, the group's first
table tag, ``""`` if none), ``tables`` (list of str), ``dataset`` (str), ``scenario``
(str), ``optimizer`` (str), ``seed`` (int), ``overrides`` (nested dict of scenario
overrides), ``optimizer_params`` (dict), ``status`` (``"ok"`` | ``"failed"``), ``error``
(``null`` or a one-line message followed by the traceback summary), ``summary``
(``null`` for failed cells, else every :class:`~stereoloc_gym.core.metrics.EpisodeSummary`
metric (NaN written as ``null``) plus ``ms_per_frame``, ``evaluations_per_frame``,
``frames``, ``frames_tracked``, ``init_frames``, ``terminated`` and the ``*_tracked``
statistics of :meth:`~stereoloc_gym.envs.episode.EpisodeResult.to_json_dict`),
``wall_time_s`` (float), ``finished_at`` (ISO-8601 UTC), ``executor`` (str) and
``versions`` (``stereoloc_gym``, ``numpy``, ``opencv``, ``pyrender``, ``python``).
Rows written since cells are keyed by content also have ``provenance`` (a dict, see
:mod:`stereoloc_gym.bench.provenance`), ``base_id`` (the readable cell id; ``cell_id``
is ``<base_id>.<content hash[:8]>``), ``scenario_hash`` and ``content_hash`` (12 hex
digits each, :mod:`stereoloc_gym.bench.content`); readers treat rows without them as
of unknown content.
Tracking rows written since map kinds are recorded also have ``map``: ``{"kind":
the scenario's map.kind, "self_map": bool}`` (true: a map built from the localized
frames themselves, see :func:`~stereoloc_gym.sources.log_maps.map_info`).
Calibration cells (:mod:`stereoloc_gym.bench.calibration_cells`) add ``task`` (``"calibration"``)
and ``calibration`` (the group's calibration parameters); their ``summary`` holds the
:class:`~stereoloc_gym.calibration.offline.CalibrationResult` (``feature_space``,
``translation_mm``, ``rotation_deg``, ``evaluations``, ``wall_time_s`` of the search,
``vehicle_T_camera_xyzrpy`` ...) and the training set (``frames``,
``training_frames``, ``prune``, ``guess_xyzrpy``, ``limits_xyzrpy``,
``prepare_time_s``); they have no steps line and no trajectories. A row without
``task`` is a tracking cell (so results files written before calibration cells existed
read as before).

**steps.jsonl** lines: ``{"cell_id": str, "records": [record, ...]}`` with one record
per scored frame: ``frame`` (int), ``t_s`` (float, s), ``mode`` (``"bootstrap"`` |
``"track"`` | ``"reinit"``), ``gnss_valid`` (bool), ``translation_m``,
``rotation_deg``, ``feature_space`` (floats), ``evaluations`` (int), ``search_ms``
(float, wall time of the search), ``cost`` (float or ``null``), ``reinitialized``
(bool). Only ok cells have a line.

**TUM** files: an optional ``#`` comment line, then one line per frame
``timestamp tx ty tz qx qy qz qw`` (seconds, metres, unit quaternion with ``qw >= 0``),
space separated: the format ``evo`` and the TUM RGB-D tools read (8 columns). The pose
is ``world_T_vehicle`` of :mod:`stereoloc_gym.envs.stereoloc`. **KITTI** files: the
top 3x4 of each pose, row-major, one pose a line, and the time stamps in ``times.txt``
(see :mod:`stereoloc_gym.evaluation.trajectory_io`); ``stereoloc eval`` scores either.

**Commit order.** Per cell: the trajectories (TUM, KITTI, times; each written to a
temporary file and renamed), then the steps line, then the results row last; each line
is appended in one ``write`` and followed by ``flush`` + ``os.fsync``. The results row
is the commit marker: a cell without one is not finished, whatever else is on disk. A
run killed mid-write leaves at most a partial trailing line: :func:`read_results`
tolerates and reports it (:class:`PartialLineWarning`), :func:`prepare_resume` truncates
it (and drops steps lines of uncommitted cells). A complete row is never dropped; a
corrupt line anywhere but at the end is a :class:`ResultsFileError` naming the file and
line.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereoloc_gym.errors import InvalidValueError, MissingFileError, StereoLocError
from stereoloc_gym.evaluation.trajectory_io import (
    KITTI_SUFFIX,
    TUM_HEADER,
    TrajectoryFileError,
    TumTrajectory,
    format_tum,
    read_kitti,
    read_times,
    read_tum,
    write_kitti,
    write_times,
    write_tum,
)

RESULTS_FILE = "results.jsonl"
STEPS_FILE = "steps.jsonl"
TRAJECTORIES_DIR = "trajectories"
LOCK_FILE = ".lock"

#: keys every results row has.
ROW_KEYS = (
    "cell_id", "suite", "group", "table", "tables", "dataset", "scenario", "optimizer",
    "seed", "overrides", "optimizer_params", "status", "error", "summary", "wall_time_s",
    "finished_at", "executor", "versions",
)  # fmt: skip
STATUSES = ("ok", "failed")

ArrayLike1D = Any  # a 1-D sequence of floats


class ResultsFileError(StereoLocError, ValueError):
    """A results or steps file is malformed; the message names the file and line.

    A malformed trajectory file raises
    :class:`~stereoloc_gym.evaluation.trajectory_io.TrajectoryFileError` (also a
    ``StereoLocError`` and a ``ValueError``).
    """


class PartialLineWarning(UserWarning):
    """A JSONL file ends in a partial line (a killed run); it was ignored."""


# --------------------------------------------------------------------------- JSONL core


@dataclass(frozen=True)
class JsonlScan:
    """What :func:`scan_jsonl` found in a JSONL file.

    Attributes:
        rows: the complete objects, in file order.
        lines: 1-based line number of each row.
        good_bytes: length of the file prefix made of complete lines (where a resume
            truncates).
        partial: the trailing partial line's text (``None`` if the file ends cleanly).
        needs_newline: the last row is complete JSON but lacks its ``\\n``.
    """

    rows: list[dict[str, Any]]
    lines: list[int]
    good_bytes: int
    partial: str | None
    needs_newline: bool


def scan_jsonl(path: str | Path) -> JsonlScan:
    """Read a JSONL file of objects, separating complete rows from a partial tail.

    The last line is *partial* when it is not ``\\n``-terminated and does not parse as
    a JSON object (a write cut short). A last line that parses but lacks ``\\n`` is a
    complete row (only the newline was lost). Any other unparsable or non-object line
    is corruption.

    Raises:
        ResultsFileError: a corrupt line before the end, naming file and line number.
    """
    p = Path(path)
    if not p.exists():
        return JsonlScan([], [], 0, None, False)
    data = p.read_bytes()
    rows: list[dict[str, Any]] = []
    lines: list[int] = []
    pos = 0
    lineno = 0
    partial: str | None = None
    needs_newline = False
    good = 0
    while pos < len(data):
        lineno += 1
        nl = data.find(b"\n", pos)
        last = nl < 0
        end = len(data) if last else nl
        raw = data[pos:end]
        nxt = len(data) if last else nl + 1
        if raw.strip() == b"":
            if not last:
                good = nxt
            pos = nxt
            continue
        try:
            obj = json.loads(raw.decode("utf-8"))
            ok = isinstance(obj, dict)
            err = "" if ok else f"expected a JSON object, got {type(obj).__name__}"
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            obj, ok, err = None, False, str(exc)
        if ok:
            rows.append(obj)
            lines.append(lineno)
            if last:
                needs_newline = True
            good = nxt
        elif last:
            partial = raw.decode("utf-8", errors="replace")
        else:
            raise ResultsFileError(f"{p}:{lineno}: corrupt line ({err})")
        pos = nxt
    return JsonlScan(rows, lines, good, partial, needs_newline)


def _warn_partial(path: Path, scan: JsonlScan) -> None:
    if scan.partial is not None:
        warnings.warn(
            f"{path}: ignoring a partial last line ({len(scan.partial)} characters, "
            "from an interrupted run); a resumed bench run truncates it",
            PartialLineWarning,
            stacklevel=3,
        )


def _clean(value: Any) -> Any:
    """JSON-friendly copy: numpy scalars to Python, non-finite floats to ``None``."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return f if math.isfinite(f) else None
    return value


def dumps_line(obj: dict[str, Any]) -> str:
    """One ``\\n``-terminated JSONL line (sorted keys, NaN/inf as ``null``)."""
    return json.dumps(_clean(obj), sort_keys=True, allow_nan=False) + "\n"


def _append_durable(path: Path, text: str) -> None:
    with open(path, "a", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- results


def _check_row(row: dict[str, Any], path: Path, line: int) -> None:
    missing = [k for k in ("cell_id", "status") if k not in row]
    if missing:
        raise ResultsFileError(f"{path}:{line}: results row lacks {', '.join(missing)}")
    if not isinstance(row["cell_id"], str) or row["status"] not in STATUSES:
        raise ResultsFileError(
            f"{path}:{line}: bad results row (cell_id {row['cell_id']!r}, "
            f"status {row['status']!r}; status must be one of {STATUSES})"
        )


def results_path(out_dir: str | Path) -> Path:
    """``out_dir/results.jsonl``."""
    return Path(out_dir) / RESULTS_FILE


def _resolve_results(path: str | Path) -> Path:
    p = Path(path)
    return p / RESULTS_FILE if p.is_dir() else p


def read_results(path: str | Path) -> list[dict[str, Any]]:
    """The complete rows of a ``results.jsonl`` (or of the directory holding one).

    A partial trailing line is ignored with a :class:`PartialLineWarning`.

    Raises:
        FileNotFoundError: no such file.
        ResultsFileError: a corrupt line before the end, a row without ``cell_id`` /
            ``status``, or a cell id twice (each names the file and line).
    """
    p = _resolve_results(path)
    if not p.is_file():
        raise MissingFileError(f"results file {str(p)!r} does not exist")
    scan = scan_jsonl(p)
    _warn_partial(p, scan)
    seen: dict[str, int] = {}
    for row, line in zip(scan.rows, scan.lines, strict=True):
        _check_row(row, p, line)
        cid = row["cell_id"]
        if cid in seen:
            raise ResultsFileError(
                f"{p}:{line}: cell {cid!r} already has a row at line {seen[cid]}"
            )
        seen[cid] = line
    return scan.rows


def read_steps(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Per-step records of ``steps.jsonl`` (or of the directory holding one).

    Returns:
        ``{cell_id: records}``; if a cell has several lines (an interrupted run that a
        resume has not compacted yet), the last one wins. A partial trailing line is
        ignored with a :class:`PartialLineWarning`.

    Raises:
        ResultsFileError: a corrupt line before the end, or a line without
            ``cell_id`` / ``records``.
    """
    p = Path(path)
    if p.is_dir():
        p = p / STEPS_FILE
    if not p.is_file():
        raise MissingFileError(f"steps file {str(p)!r} does not exist")
    scan = scan_jsonl(p)
    _warn_partial(p, scan)
    out: dict[str, list[dict[str, Any]]] = {}
    for row, line in zip(scan.rows, scan.lines, strict=True):
        if not isinstance(row.get("cell_id"), str) or not isinstance(row.get("records"), list):
            raise ResultsFileError(f"{p}:{line}: a steps line needs cell_id and records")
        out[row["cell_id"]] = row["records"]
    return out


@dataclass(frozen=True)
class ResumeState:
    """What a resumed run starts from (see :func:`prepare_resume`).

    Attributes:
        rows: the committed results rows.
        done: their cell ids.
        truncated_bytes: bytes of a partial trailing line removed from results.jsonl.
        dropped_steps: steps lines removed (uncommitted or duplicate cells).
        dropped_failed: failed rows removed for a retry (``retry_failed``).
    """

    rows: list[dict[str, Any]]
    done: frozenset[str]
    truncated_bytes: int
    dropped_steps: int
    dropped_failed: int


def _rewrite_jsonl(path: Path, rows: Iterable[dict[str, Any]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        for r in rows:
            fh.write(dumps_line(r))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _repair_tail(path: Path, scan: JsonlScan) -> int:
    """Truncate a partial last line / add a lost newline; returns bytes truncated."""
    size = path.stat().st_size
    cut = 0
    if scan.partial is not None or scan.good_bytes < size:
        cut = size - scan.good_bytes
        with open(path, "r+b") as fh:
            fh.truncate(scan.good_bytes)
            fh.flush()
            os.fsync(fh.fileno())
    if scan.needs_newline:
        _append_durable(path, "\n")
    return cut


def prepare_resume(out_dir: str | Path, retry_failed: bool = False) -> ResumeState:
    """Make ``out_dir`` consistent before appending to it, and say what is done.

    Truncates a partial trailing line of ``results.jsonl`` (and of ``steps.jsonl``),
    restores a lost final newline, optionally removes failed rows (``retry_failed``,
    an atomic rewrite), and compacts ``steps.jsonl`` to one line per committed ok cell.
    Complete rows are never dropped except failed ones with ``retry_failed``.

    Raises:
        ResultsFileError: as :func:`read_results`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rp = out / RESULTS_FILE
    truncated = 0
    rows: list[dict[str, Any]] = []
    dropped_failed = 0
    if rp.exists():
        scan = scan_jsonl(rp)
        if scan.partial is not None:
            warnings.warn(
                f"{rp}: truncating a partial last line ({len(scan.partial)} characters) "
                "left by an interrupted run",
                PartialLineWarning,
                stacklevel=2,
            )
        truncated = _repair_tail(rp, scan)
        rows = read_results(rp)
        if retry_failed and any(r["status"] == "failed" for r in rows):
            kept = [r for r in rows if r["status"] != "failed"]
            dropped_failed = len(rows) - len(kept)
            _rewrite_jsonl(rp, kept)
            rows = kept
    committed_ok = {r["cell_id"] for r in rows if r["status"] == "ok"}
    sp = out / STEPS_FILE
    dropped_steps = 0
    if sp.exists():
        scan = scan_jsonl(sp)
        _repair_tail(sp, scan)
        last: dict[str, dict[str, Any]] = {}
        for r in scan.rows:
            cid = r.get("cell_id")
            if isinstance(cid, str) and cid in committed_ok:
                last[cid] = r
        dropped_steps = len(scan.rows) - len(last)
        if dropped_steps:
            _rewrite_jsonl(sp, last.values())
    return ResumeState(
        rows=rows,
        done=frozenset(r["cell_id"] for r in rows),
        truncated_bytes=truncated,
        dropped_steps=dropped_steps,
        dropped_failed=dropped_failed,
    )


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True)
class TrajectoryFiles:
    """The trajectory files of one cell (all in ``out_dir/trajectories``).

    Attributes:
        est_tum, gt_tum: estimated / true poses, TUM.
        est_kitti, gt_kitti: the same poses, KITTI poses format.
        times: the time stamps of the KITTI files' lines (KITTI ``times.txt`` format).
    """

    est_tum: Path
    gt_tum: Path
    est_kitti: Path
    gt_kitti: Path
    times: Path

    def all(self) -> tuple[Path, ...]:
        """Every path, in the order :meth:`ResultsWriter.write_cell` writes them."""
        return (self.est_tum, self.gt_tum, self.est_kitti, self.gt_kitti, self.times)


def trajectory_files(out_dir: str | Path, cell_id: str) -> TrajectoryFiles:
    """Every trajectory file path of a cell (:class:`TrajectoryFiles`)."""
    d = Path(out_dir) / TRAJECTORIES_DIR
    return TrajectoryFiles(
        est_tum=d / f"{cell_id}.est.tum",
        gt_tum=d / f"{cell_id}.gt.tum",
        est_kitti=d / f"{cell_id}.est{KITTI_SUFFIX}",
        gt_kitti=d / f"{cell_id}.gt{KITTI_SUFFIX}",
        times=d / f"{cell_id}.times.txt",
    )


def trajectory_paths(out_dir: str | Path, cell_id: str) -> tuple[Path, Path]:
    """``(est, gt)`` TUM paths of a cell (:func:`trajectory_files` has them all)."""
    f = trajectory_files(out_dir, cell_id)
    return f.est_tum, f.gt_tum


# --------------------------------------------------------------------------- writer


class ResultsWriter:
    """Appends finished cells to an output directory in commit order (parent only).

    Args:
        out_dir: the output directory (created).
    """

    def __init__(self, out_dir: str | Path) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.results = self.out_dir / RESULTS_FILE
        self.steps = self.out_dir / STEPS_FILE

    def write_cell(
        self,
        row: dict[str, Any],
        records: list[dict[str, Any]] | None = None,
        t_s: ArrayLike1D | None = None,
        est: NDArray[np.float64] | None = None,
        gt: NDArray[np.float64] | None = None,
    ) -> None:
        """Write one cell: trajectories, steps line, then the results row (commit).

        Args:
            row: the results row (must have every key of :data:`ROW_KEYS`).
            records: per-step records (ok cells).
            t_s, est, gt: timestamps and ``(T, 4, 4)`` estimated / true poses, written
                as TUM and KITTI files (:func:`trajectory_files`), each atomically.
        """
        missing = [k for k in ROW_KEYS if k not in row]
        if missing:
            raise InvalidValueError(f"results row lacks {', '.join(missing)}")
        if row["status"] not in STATUSES:
            raise InvalidValueError(f"status must be one of {STATUSES}, got {row['status']!r}")
        cid = row["cell_id"]
        if est is not None and gt is not None and t_s is not None:
            f = trajectory_files(self.out_dir, cid)
            write_tum(f.est_tum, t_s, est)
            write_tum(f.gt_tum, t_s, gt)
            write_kitti(f.est_kitti, est)
            write_kitti(f.gt_kitti, gt)
            write_times(f.times, t_s)
            _fsync_dir(f.est_tum.parent)
        if records is not None:
            _append_durable(self.steps, dumps_line({"cell_id": cid, "records": records}))
        _append_durable(self.results, dumps_line(row))


class OutputLockedError(StereoLocError, RuntimeError):
    """Another process is writing the output directory."""


@contextlib.contextmanager
def lock_output_dir(out_dir: str | Path) -> Iterator[Path]:
    """Hold an exclusive ``flock`` on ``out_dir/.lock`` (one writer per directory).

    Raises:
        OutputLockedError: another process holds it.
    """
    import fcntl

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lp = out / LOCK_FILE
    fh = open(lp, "a+")
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputLockedError(
                f"{out} is being written by another bench run (lock {lp} is held)"
            ) from None
        yield out
    finally:
        fh.close()


def iter_ok(rows: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    """The rows with ``status == "ok"``."""
    return (r for r in rows if r.get("status") == "ok")


__all__ = [
    "LOCK_FILE",
    "RESULTS_FILE",
    "ROW_KEYS",
    "STEPS_FILE",
    "TRAJECTORIES_DIR",
    "TUM_HEADER",
    "TrajectoryFileError",
    "TrajectoryFiles",
    "JsonlScan",
    "OutputLockedError",
    "PartialLineWarning",
    "ResultsFileError",
    "ResultsWriter",
    "ResumeState",
    "TumTrajectory",
    "dumps_line",
    "format_tum",
    "iter_ok",
    "lock_output_dir",
    "prepare_resume",
    "read_results",
    "read_steps",
    "read_kitti",
    "read_times",
    "read_tum",
    "results_path",
    "scan_jsonl",
    "trajectory_files",
    "trajectory_paths",
    "write_kitti",
    "write_times",
    "write_tum",
]
