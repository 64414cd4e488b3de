"""Suite files: the schema of a suite, its groups, and the cells they expand to.

Suite schema (unknown keys and wrong types are errors naming the file and key)::

    name = "quick"                       # required, str
    description = "..."                  # str
    notes = '''...'''                    # str (Markdown): what the committed results
                                         #   say, shown on the leaderboard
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

Override keys, types and ranges are checked when the suite is loaded
(:func:`~stereoloc_gym.config.loading.check_overrides`, for the suite's and each
group's merged overrides), so a suite with a bad value is refused before any cell
runs. What depends on the scenario is checked when the cell runs (by
:func:`~stereoloc_gym.config.loading.load_scenario`): such a cell is recorded with
``status = "failed"`` and the suite goes on; :func:`check_suite` lists these problems
up front.

**Cell id**: ``<group>.<scenario>.<optimizer>.s<seed>.<hash>``, the hash being the first
8 hex digits of the SHA-1 of the canonical JSON of the cell's nested overrides and
optimizer parameters; characters outside ``[A-Za-z0-9_+-]`` become ``-``. It depends
only on what the suite file says of the cell and its group, not on the order of the
file. A results row is keyed by the cell's *content* as well (the scenario file after
overrides and every file it names, the package version):
``<cell id>.<content hash>``, see :mod:`stereoloc_gym.bench.content`. Cells from
:func:`expand_cells` carry the readable id only (``base_id``, ``scenario_hash`` and
``content_hash`` empty); :func:`~stereoloc_gym.bench.content.keyed_cells` fills them.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import hashlib
import json
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stereoloc_gym.bench.calibration_cells import (
    calibration_params,
)
from stereoloc_gym.bench.names import check_optimizer_name
from stereoloc_gym.config.loading import check_overrides
from stereoloc_gym.config.overrides import deep_merge, nest_overrides
from stereoloc_gym.config.paths import (
    read_toml,
    resolve_relative,
    resolve_shipped_toml,
    shipped_names,
)
from stereoloc_gym.config.schema import ScenarioError
from stereoloc_gym.errors import InvalidTypeError, StereoLocError


class SuiteError(StereoLocError, ValueError):
    """A suite file is malformed or unknown; the message names the file and key."""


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
    notes: str = ""

    def cells(self) -> list[Cell]:
        """The expanded cells, in file order (see :func:`expand_cells`)."""
        return expand_cells(self)


@dataclass(frozen=True)
class Cell:
    """One episode of a suite: a (group, scenario, optimizer, seed, overrides).

    ``cell_id`` is the readable id; once keyed by content
    (:func:`~stereoloc_gym.bench.content.keyed_cell`) it is the results key
    ``<readable id>.<content hash[:8]>``, ``base_id`` the readable id and
    ``scenario_hash`` / ``content_hash`` the hashes (12 hex digits each).
    """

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
    base_id: str = ""
    scenario_hash: str = ""
    content_hash: str = ""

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
    "notes": str,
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
        raise InvalidTypeError(kind)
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


def _nested_overrides(raw: dict[str, Any], where: str, path: Path) -> dict[str, Any]:
    """Nested form of an ``overrides`` table (flat ``a__b`` keys and/or nested tables)."""
    try:
        return nest_overrides(raw, where)
    except ScenarioError as exc:
        raise SuiteError(f"{path}: {exc}") from None


def _check_overrides(over: dict[str, Any], where: str, path: Path) -> None:
    """Keys, types and ranges of overrides, before any scenario is loaded."""
    try:
        check_overrides(over)
    except ScenarioError as exc:
        raise SuiteError(f"{path}: {where}: {exc}") from None


def suite_names() -> list[str]:
    """Names of the suites shipped with the package."""
    return shipped_names("suites")


def resolve_suite_path(name_or_path: str | Path) -> Path:
    """A shipped suite name or a path, as an existing file path."""
    return resolve_shipped_toml(name_or_path, subdir="suites", kind="suite", error=SuiteError)


def _resolve_scenario_ref(scenario: str, suite_path: Path) -> str:
    if Path(scenario).suffix == ".toml" or "/" in scenario:
        return str(resolve_relative(suite_path, scenario))
    return scenario


def load_suite(name_or_path: str | Path) -> Suite:
    """Load and check a suite file (types and keys; see the module docstring).

    The overrides (the top-level ones, and each group's merged onto them) are checked
    against the scenario schema here, before any scenario is loaded: unknown keys,
    wrong types and values outside a key's range (``tracker.budget = 0``) fail the
    load. What depends on the scenario file is left to :func:`check_suite`.

    Raises:
        SuiteError: naming the file, the group and the dotted key at fault.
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
    top_over = _nested_overrides(table.get("overrides", {}), "overrides", path)
    _check_overrides(top_over, "overrides", path)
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
        over = deep_merge(
            top_over, _nested_overrides(g.get("overrides", {}), f"{where}.overrides", path)
        )
        _check_overrides(over, f"{where} ({name!r}).overrides", path)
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
        notes=table.get("notes", "").strip(),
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


def check_suite(suite: Suite) -> list[str]:
    """Problems the suite's cells will hit (unknown optimizers, unknown scenarios,
    overrides that do not fit their scenario).

    Cheap (no world is built). Each message names the group; such cells would be
    recorded as failed by :func:`run_suite`. Overrides that are wrong whatever the
    scenario already failed :func:`load_suite`.
    """
    from stereoloc_gym.config.loading import load_scenario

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
