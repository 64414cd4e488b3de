"""Scenario files: TOML in, frozen typed dataclasses out.

A scenario names everything an episode needs: the world, the map handed to trackers,
the route, the stereo rig, the sensors with their noise, the GNSS outage script, the
dynamic clutter and the episode length. :func:`load_scenario` reads a shipped name
(``"urban_grid"``) or a path, rejects unknown keys and wrong types with the file, the
dotted key and what was expected, and applies caller overrides the same strict way.

Overrides (``gymnasium.make(..., episode_frames=50, stereo={"mode": "noise_model"})``
or the flat form ``stereo__mode="noise_model"``) are validated exactly like file keys.
:func:`check_overrides` checks overrides alone, without a scenario file (what a suite
file can be checked for when it is loaded).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from stereoloc_gym.config.overrides import deep_merge, nest_overrides
from stereoloc_gym.config.paths import read_toml, resolve_scenario_path
from stereoloc_gym.config.schema import Scenario, ScenarioError, WorldConfig
from stereoloc_gym.config.validation import check_ranges, validate
from stereoloc_gym.errors import InvalidTypeError


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0])}"
        return f"a list of {len(args)} values ({', '.join(_type_name(a) for a in args)})"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check ``value`` against annotation ``tp``; return the typed value."""
    origin = typing.get_origin(tp)
    bad = ScenarioError(f"{where}: expected {_type_name(tp)}, got {value!r}")
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise bad
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise bad
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in pairs)
    if origin in (typing.Union, types.UnionType):
        raise InvalidTypeError("unions are not used in scenario schemas")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise bad
        return _build(tp, value, where)
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise bad
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    raise InvalidTypeError(f"unsupported schema type {tp!r}")


def _build(cls: type, table: dict[str, Any], where: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.name != "source_file"}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{where}.{key}" if where else key
        if key not in names:
            raise ScenarioError(
                f"unknown key {dotted!r}; expected one of: {', '.join(sorted(names))}"
            )
        kwargs[key] = _coerce(value, hints[key], dotted)
    try:
        return cls(**kwargs)
    except TypeError as exc:  # a required field is missing
        raise ScenarioError(f"{where or 'scenario'}: {exc}") from None


#: Defaults that depend on ``world.kind``, laid under the scenario's own keys. A
#: recorded drive's map is a point cloud (or a mesh) that the fast backend serves
#: within the reference's tolerances, at a fraction of its time (README, "Fast
#: candidate scoring"); ``cost.backend = "pyrender"`` in the file, or an override,
#: still picks the reference.
KIND_DEFAULTS: dict[str, dict[str, Any]] = {"log": {"cost": {"backend": "fast"}}}


def with_kind_defaults(table: Mapping[str, Any]) -> dict[str, Any]:
    """``table`` (a scenario's nested keys) over the defaults of its ``world.kind``.

    Args:
        table: nested scenario keys (a file, with any overrides merged in).

    Returns:
        A new nested dict: :data:`KIND_DEFAULTS` of the kind, then ``table`` on top.
    """
    world = table.get("world")
    kind = world.get("kind", WorldConfig.kind) if isinstance(world, Mapping) else None
    return deep_merge(KIND_DEFAULTS.get(kind, {}) if isinstance(kind, str) else {}, table)


def load_scenario(name_or_path: str | Path, **overrides: Any) -> Scenario:
    """Load and validate a scenario.

    Args:
        name_or_path: a shipped scenario name (see :func:`scenario_names`) or a path.
        **overrides: keys to replace, as nested dicts (``rig={"width": 320}``) or
            flat with ``__`` (``rig__width=320``); validated like file keys.

    Returns:
        The frozen :class:`Scenario`; ``source_file`` holds the resolved path.

    Raises:
        ScenarioError: naming the file and the dotted key at fault.
    """
    path = resolve_scenario_path(name_or_path)
    table = read_toml(path, ScenarioError)
    try:
        base = _build(Scenario, with_kind_defaults(table), "")
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    if overrides:
        try:
            merged = deep_merge(table, nest_overrides(overrides))
            base = _build(Scenario, with_kind_defaults(merged), "")
        except ScenarioError as exc:
            raise ScenarioError(f"{path} (with overrides): {exc}") from None
    scn = dataclasses.replace(base, source_file=str(path))
    validate(scn)
    return scn


def check_overrides(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Check overrides on their own: keys, types and the schema's ranges.

    What does not depend on the scenario they will be applied to is checked here:
    unknown keys, wrong types, values outside a key's range (the
    :class:`~stereoloc_gym.config.schema.Range` in the schema). What does (files that
    must exist, ``gnss.rate_hz <= rate_hz``, ...) is left to :func:`load_scenario`.

    Args:
        overrides: as for :func:`load_scenario` (nested tables and/or flat ``a__b`` keys).

    Returns:
        The overrides in nested form (see
        :func:`~stereoloc_gym.config.overrides.nest_overrides`).

    Raises:
        ScenarioError: naming the dotted key at fault.
    """
    nested = nest_overrides(overrides)
    check_ranges(_build(Scenario, {"name": "overrides", **nested}, ""))
    return nested
