"""What a benchmark cell computes, as a hash: the key of its results row.

A cell's readable id (``<group>.<scenario>.<optimizer>.s<seed>.<overrides hash>``,
:func:`~stereoloc_gym.bench.suites.make_cell_id`) names what the suite file says; it
does not change when the scenario file, or a file the scenario names, is edited.
The *content* of a cell is that plus:

- the **scenario hash** (:func:`scenario_hash`): the SHA-1 of the loaded scenario (every
  key after overrides, its path excluded), of the bytes of every file it names
  (``world.mesh_file``, ``world.cityjson_file``, ``map.file``, ``rig.calibration_file``,
  ``log.poses_file`` and every file under the ``log.path`` directory), of the native
  log format version and of the package version (and :data:`ROUTE_SEED_DRAWN` for a
  scenario that sets ``route.seed``, :data:`ROAD_PROFILE` for a city model);
- the cell's task, optimizer, seed, overrides, optimizer and calibration parameters.

The **content hash** (:func:`cell_content`) is the SHA-1 of all of it. A results row is
keyed by ``<readable id>.<first 8 hex digits of the content hash>``
(:func:`keyed_cell`), so a cell whose scenario or files changed gets a new key and is
computed again, while the rows of the old content stay in the results file.

A scenario that cannot be loaded (its cell will fail when it runs) hashes the error
message and the bytes of its TOML file instead, so fixing the file changes the key.

File bytes are hashed once per process for each ``(path, size, mtime_ns)``; a log of
~100 MB costs a fraction of a second the first time and nothing after.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: file digests of this process: ``(resolved path, size, mtime_ns) -> sha1 hex``.
_DIGESTS: dict[tuple[str, int, int], str] = {}

#: hex digits of the content hash kept in a results row's cell id.
KEY_DIGITS = 8

#: since this change a scenario's ``route.seed`` (when not 0) draws its route; until then
#: it was read by nothing. Scenarios that set it hash this marker too, so the rows made
#: before it (the route of the episode seed alone) are not taken for today's.
ROUTE_SEED_DRAWN = 1

#: since this change the road heights a route follows in a city model
#: (``world.kind = "cityjson"``) are Gaussian-smoothed and bridged over dips
#: (:mod:`stereoloc_gym.world.route`); until then a 4 m moving average let the pitch jump
#: by up to 17 deg in a frame. City-model scenarios hash this marker, so rows driven on
#: the old road profile are not taken for today's.
ROAD_PROFILE = 1

__all__ = [
    "KEY_DIGITS",
    "ROAD_PROFILE",
    "ROUTE_SEED_DRAWN",
    "CellContent",
    "base_cell_id",
    "cell_content",
    "file_digest",
    "keyed_cell",
    "keyed_cells",
    "path_digest",
    "scenario_files",
    "scenario_hash",
]


def file_digest(path: str | Path) -> str:
    """SHA-1 (hex) of a file's bytes, cached per ``(path, size, mtime_ns)``.

    Args:
        path: an existing regular file.

    Raises:
        OSError: the file cannot be read.
    """
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    hit = _DIGESTS.get(key)
    if hit is not None:
        return hit
    h = hashlib.sha1()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    _DIGESTS[key] = h.hexdigest()
    return _DIGESTS[key]


def path_digest(path: str | Path) -> str:
    """SHA-1 (hex) of a file, or of a directory's files (relative names and bytes,
    recursively, in sorted order); ``"missing"`` for a path that does not exist."""
    p = Path(path)
    if p.is_file():
        return file_digest(p)
    if not p.is_dir():
        return "missing"
    h = hashlib.sha1()
    for root, dirs, files in os.walk(p):
        dirs.sort()
        for name in sorted(files):
            f = Path(root) / name
            if f.is_file():
                h.update(f"{f.relative_to(p).as_posix()}\0{file_digest(f)}\n".encode())
    return h.hexdigest()


def scenario_files(scenario: Any) -> dict[str, Path]:
    """Every file (or, for ``log.path``, directory) a loaded scenario names.

    Args:
        scenario: a :class:`~stereoloc_gym.config.schema.Scenario`.

    Returns:
        ``{key as written in the TOML: resolved path}``, only for the keys that are set.
    """
    from stereoloc_gym.config.paths import resolve_relative

    named = {
        "world.mesh_file": scenario.world.mesh_file,
        "world.cityjson_file": scenario.world.cityjson_file,
        "map.file": scenario.map.file,
        "rig.calibration_file": scenario.rig.calibration_file,
        "log.path": scenario.log.path,
        "log.poses_file": scenario.log.poses_file,
    }
    return {k: resolve_relative(scenario, v) for k, v in named.items() if v}


#: Fields added after the first committed results, as (path of keys, default): left out
#: of the hash while at their default, so the cells of every committed results file
#: keep their keys (a scenario that sets one hashes it).
NEW_FIELDS: tuple[tuple[tuple[str, ...], Any], ...] = (
    (("world", "city", "texture_contrast"), 1.0),
)


def _drop_new_defaults(d: dict[str, Any]) -> None:
    """Remove the :data:`NEW_FIELDS` at their default from ``d`` (in place)."""
    for keys, default in NEW_FIELDS:
        node = d
        for k in keys[:-1]:
            node = node.get(k, {})
        if keys[-1] in node and node[keys[-1]] == default:
            del node[keys[-1]]


def scenario_hash(scenario: Any, *, sensors_only: bool = False) -> str:
    """12 hex digits of the SHA-1 of a scenario's content (its path excluded), the
    bytes of every file it names (:func:`scenario_files`), the native log format
    version and the package version.

    Args:
        scenario: a loaded :class:`~stereoloc_gym.config.schema.Scenario`.
        sensors_only: leave out the ``tracker`` and ``map`` sections and the splat
            size of the prior map's virtual depth (``cost.point_size_px``), which shape
            no sensor data: the key of the replay cache, so the cells of a budget
            sweep, or of one world with another prior map, share one rendering per seed.
    """
    from stereoloc_gym import __version__
    from stereoloc_gym.recordings.native import FORMAT_VERSION

    d = dataclasses.asdict(scenario)
    d.pop("source_file", None)
    if sensors_only:
        d.pop("tracker", None)
        # the prior map is built from the world at reset, with a generator of its own
        # (the survey's noise from world.seed), and is not recorded: every map kind of
        # one world replays one rendering. The default stands in for it, so the keys of
        # mesh-map scenarios are the ones they had
        d["map"] = dataclasses.asdict(type(scenario.map)())
        # likewise the splat size, which only draws that map (the default stands in:
        # the keys of scenarios that keep it are the ones they had)
        d["cost"]["point_size_px"] = type(scenario.cost)().point_size_px
    _drop_new_defaults(d)
    files = {k: path_digest(p) for k, p in scenario_files(scenario).items()}
    content = {"log_format": FORMAT_VERSION, "package": __version__, "scenario": d, "files": files}
    if scenario.route.seed:
        # route.seed draws the route since ROUTE_SEED_DRAWN; rows computed before it
        # (the route from the episode seed alone) keep their old keys
        content["route_seed_drawn"] = ROUTE_SEED_DRAWN
    if scenario.world.kind == "cityjson":
        content["road_profile"] = ROAD_PROFILE
    blob = json.dumps(content, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def _unloadable_hash(ref: str, error: BaseException) -> str:
    """The scenario hash of a scenario that does not load: its error and TOML bytes."""
    p = Path(ref)
    toml = file_digest(p) if p.suffix == ".toml" and p.is_file() else "none"
    blob = json.dumps({"unloadable": f"{type(error).__name__}: {error}", "toml": toml})
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


@dataclass(frozen=True)
class CellContent:
    """The content of one cell.

    Attributes:
        scenario_hash: 12 hex digits (:func:`scenario_hash`).
        content_hash: 12 hex digits over the scenario hash and what the cell runs.
    """

    scenario_hash: str
    content_hash: str


def cell_content(cell: Any, scenario_digest: str) -> CellContent:
    """The content of ``cell`` given its scenario's hash.

    Args:
        cell: a :class:`~stereoloc_gym.bench.suites.Cell` (with its readable id).
        scenario_digest: :func:`scenario_hash` of its loaded scenario.
    """
    from stereoloc_gym import __version__

    what = {
        "cell": cell.cell_id,
        "task": cell.task,
        "optimizer": cell.optimizer,
        "seed": int(cell.seed),
        "overrides": cell.overrides,
        "optimizer_params": cell.optimizer_params,
        "calibration": cell.calibration,
        "scenario_hash": scenario_digest,
        "package": __version__,
    }
    canon = json.dumps(what, sort_keys=True, separators=(",", ":"), default=str)
    return CellContent(scenario_digest, hashlib.sha1(canon.encode()).hexdigest()[:12])


def keyed_cell(cell: Any, content: CellContent) -> Any:
    """The cell with its results key as ``cell_id``
    (``<readable id>.<content hash[:8]>``) and ``base_id``, ``scenario_hash`` and
    ``content_hash`` set."""
    return dataclasses.replace(
        cell,
        cell_id=f"{cell.cell_id}.{content.content_hash[:KEY_DIGITS]}",
        base_id=cell.cell_id,
        scenario_hash=content.scenario_hash,
        content_hash=content.content_hash,
    )


def keyed_cells(cells: Iterable[Any]) -> list[Any]:
    """:func:`keyed_cell` of every cell; each (scenario, overrides) is loaded and hashed
    once.

    Args:
        cells: cells with their readable ids (:func:`~stereoloc_gym.bench.suites.expand_cells`).
    """
    from stereoloc_gym.config.loading import load_scenario

    by_scenario: dict[str, str] = {}
    out = []
    for c in cells:
        k = json.dumps([c.scenario_ref, c.overrides], sort_keys=True, default=str)
        if k not in by_scenario:
            try:
                by_scenario[k] = scenario_hash(load_scenario(c.scenario_ref, **c.overrides))
            except Exception as exc:  # noqa: BLE001 (the cell fails when it runs)
                by_scenario[k] = _unloadable_hash(c.scenario_ref, exc)
        out.append(keyed_cell(c, cell_content(c, by_scenario[k])))
    return out


def base_cell_id(row: dict[str, Any]) -> str:
    """The readable id of a results row: its ``base_id`` (rows keyed by content), else
    its ``cell_id`` (rows written before content keys)."""
    return str(row.get("base_id") or row["cell_id"])
