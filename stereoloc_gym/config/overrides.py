"""Caller overrides: the flat ``a__b=v`` form nested, and the one deep merge of tables.

Both :func:`~stereoloc_gym.config.loading.load_scenario` (keyword overrides) and suite
files (``[overrides]`` tables, see :mod:`stereoloc_gym.bench.suites`) use these.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from stereoloc_gym.config.schema import ScenarioError


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top: tables merge key by key, other values replace.

    Args:
        base: nested tables (not modified).
        over: nested tables whose values win (not modified).

    Returns:
        A new nested dict.
    """
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def nest_overrides(overrides: Mapping[str, Any], where: str = "") -> dict[str, Any]:
    """Nested form of overrides given as flat ``a__b`` keys and/or nested tables.

    ``{"stereo__mode": "sgbm", "rig": {"width": 320}}`` becomes
    ``{"stereo": {"mode": "sgbm"}, "rig": {"width": 320}}``; flat keys inside tables are
    nested too, and two keys naming the same table merge (``rig__width=320,
    rig={"height": 96}`` sets both).

    Args:
        overrides: the overrides as given.
        where: the dotted name of the table holding them, for error messages
            (``"groups[0].overrides"``); empty for keyword overrides.

    Returns:
        A new nested dict (values other than tables are not copied).

    Raises:
        ScenarioError: a key with an empty part (``"rig__"``), or two overrides that
            set the same key both as a table and as a value; the message names the key.
    """
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        dotted = f"{where}.{key}" if where else key
        parts = key.split("__")
        if any(not p for p in parts):
            raise ScenarioError(f"override {dotted!r}: empty key part (write a__b for a.b)")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"override {dotted!r} conflicts with another override")
        leaf = parts[-1]
        if isinstance(value, Mapping):
            value = nest_overrides(value, dotted)
            if leaf in node:
                if not isinstance(node[leaf], dict):
                    raise ScenarioError(f"override {dotted!r} conflicts with another override")
                value = deep_merge(node[leaf], value)
        elif isinstance(node.get(leaf), dict):
            raise ScenarioError(f"override {dotted!r} conflicts with another override")
        node[leaf] = value
    return out
