"""Optimizer registry: built-ins, prefix families (``ng:<Name>``) and entry-point plugins.

Built-in optimizers register with the :func:`register` class decorator when the
:mod:`optimizers` package is imported. Third-party optimizers are discovered through
the entry-point group ``stereoloc_gym.optimizers``: each entry point's name is the
optimizer name and it must load to an :class:`~stereoloc_gym.optimizers.base.Optimizer` subclass (or
a factory ``(rng, **params) -> Optimizer``). Plugins are discovered on the first lookup
and each is imported only when its name is requested, so a broken plugin fails with an
error naming it and its distribution, and never breaks the rest of the registry.

Example::

    @register("my_search")
    class MySearch(Optimizer): ...

    opt = make_optimizer("my_search", np.random.default_rng(0), sigma=0.1)
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any, TypeVar

import numpy as np

from stereoloc_gym.errors import InvalidTypeError, InvalidValueError, StereoLocError
from stereoloc_gym.optimizers.base import Optimizer, OptimizerError

ENTRY_POINT_GROUP = "stereoloc_gym.optimizers"
"""Entry-point group third-party optimizers register under."""

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*(:[A-Za-z0-9_.-]+)?$")
"""Valid optimizer names: a lowercase identifier, optionally ``:qualifier``."""

Factory = Callable[..., Optimizer]
PrefixFactory = Callable[..., Optimizer]
T = TypeVar("T")


class UnknownOptimizerError(StereoLocError, KeyError, ValueError):
    """No optimizer of that name; the message lists the available ones."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class PluginLoadError(StereoLocError, ImportError):
    """An entry-point plugin failed to load; names the plugin and its distribution."""


@dataclass
class _Entry:
    factory: Factory | None
    origin: str
    entry_point: metadata.EntryPoint | None = None


_REGISTRY: dict[str, _Entry] = {}
_PREFIXES: dict[str, tuple[PrefixFactory, str]] = {}
_plugins_scanned = False


def _origin_of(obj: object) -> str:
    module = getattr(obj, "__module__", "?")
    qual = getattr(obj, "__qualname__", type(obj).__name__)
    return f"{module}.{qual}"


def _check_name(name: object) -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise InvalidValueError(
            f"malformed optimizer name {name!r}: expected a lowercase identifier "
            f"matching {NAME_RE.pattern} (e.g. 'pso', 'my_tracker')"
        )
    prefix = name.split(":", 1)[0]
    if ":" in name and prefix in _PREFIXES:
        raise InvalidValueError(
            f"optimizer name {name!r} is in the {prefix!r}: family, resolved by "
            f"{_PREFIXES[prefix][1]}; choose another name"
        )
    return name


def _add(name: str, entry: _Entry) -> None:
    if name in _REGISTRY:
        raise InvalidValueError(
            f"duplicate optimizer name {name!r}: already registered by "
            f"{_REGISTRY[name].origin}; refusing {entry.origin}"
        )
    _REGISTRY[name] = entry


def register(name: str, factory: Factory | None = None) -> Any:
    """Register an optimizer class or factory under ``name``.

    Usable as a class decorator (``@register("pso")``) or as a call
    (``register("pso", PSO)``). A class without its own ``name`` gets ``name``.

    Args:
        name: lowercase identifier (``NAME_RE``).
        factory: an :class:`Optimizer` subclass or a callable ``(rng, **params)``
            returning an :class:`Optimizer`; omitted for decorator use.

    Returns:
        ``factory`` itself (or the decorator when ``factory`` is omitted).

    Raises:
        ValueError: malformed name, or a name already registered (naming both).
    """
    _check_name(name)

    def deco(obj: T) -> T:
        if not callable(obj):
            raise InvalidTypeError(f"register({name!r}): {obj!r} is not a class or factory")
        if isinstance(obj, type) and issubclass(obj, Optimizer) and not obj.__dict__.get("name"):
            obj.name = name
        _add(name, _Entry(factory=obj, origin=_origin_of(obj)))
        return obj

    return deco if factory is None else deco(factory)


def unregister(name: str) -> None:
    """Remove ``name`` from the registry (for tests); unknown names are ignored."""
    _REGISTRY.pop(name, None)


def register_prefix(prefix: str, factory: PrefixFactory) -> None:
    """Register a family resolved by prefix: ``"<prefix>:<Name>"``.

    Args:
        prefix: lowercase identifier, e.g. ``"ng"``.
        factory: ``(qualifier, rng, **params) -> Optimizer``.
    """
    if not re.match(r"^[a-z][a-z0-9_]*$", prefix):
        raise InvalidValueError(f"malformed optimizer prefix {prefix!r}")
    if prefix in _PREFIXES:
        raise InvalidValueError(
            f"duplicate optimizer prefix {prefix!r}: already registered by "
            f"{_PREFIXES[prefix][1]}; refusing {_origin_of(factory)}"
        )
    _PREFIXES[prefix] = (factory, _origin_of(factory))


def _dist_label(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "an unknown distribution"
    return f"distribution {dist.metadata['Name'] or dist.name!r} {dist.version}"


def _plugin_label(ep: metadata.EntryPoint) -> str:
    return f"optimizer plugin {ep.name!r} ({ep.name} = {ep.value!r} from {_dist_label(ep)})"


def refresh_plugins() -> None:
    """Forget discovered plugins and scan the entry points again on the next lookup."""
    global _plugins_scanned
    for name in [n for n, e in _REGISTRY.items() if e.entry_point is not None]:
        del _REGISTRY[name]
    _plugins_scanned = False


def _scan_plugins() -> None:
    global _plugins_scanned
    if _plugins_scanned:
        return
    _plugins_scanned = True
    try:
        eps = metadata.entry_points(group=ENTRY_POINT_GROUP)
    except Exception as exc:  # a corrupt installation must not break the built-ins
        warnings.warn(f"cannot scan entry points {ENTRY_POINT_GROUP!r}: {exc}", stacklevel=3)
        return
    for ep in eps:  # importlib.metadata lists each distribution once
        try:
            _check_name(ep.name)
            _add(ep.name, _Entry(factory=None, origin=_plugin_label(ep), entry_point=ep))
        except ValueError as exc:
            warnings.warn(f"{_plugin_label(ep)} ignored: {exc}", stacklevel=3)


def _resolve(entry: _Entry, name: str) -> Factory:
    if entry.factory is not None:
        return entry.factory
    ep = entry.entry_point
    assert ep is not None
    try:
        obj = ep.load()
    except Exception as exc:
        raise PluginLoadError(
            f"{_plugin_label(ep)} failed to load: {type(exc).__name__}: {exc}"
        ) from exc
    if not callable(obj):
        raise PluginLoadError(
            f"{_plugin_label(ep)} loads to {obj!r}, not an Optimizer subclass or factory"
        )
    if isinstance(obj, type) and not issubclass(obj, Optimizer):
        raise PluginLoadError(
            f"{_plugin_label(ep)} loads to class {_origin_of(obj)}, not an Optimizer subclass"
        )
    entry.factory = obj
    return obj


def available() -> list[str]:
    """Names :func:`make_optimizer` accepts (sorted), plugins included.

    Prefix families are not enumerated: ``"ng:<Name>"`` accepts any nevergrad
    optimizer name (see :func:`prefixes`).
    """
    _scan_plugins()
    return sorted(_REGISTRY)


def prefixes() -> list[str]:
    """Registered prefix families, e.g. ``["ng"]`` (names of the form ``"ng:<Name>"``)."""
    return sorted(_PREFIXES)


def get_factory(name: str) -> Factory:
    """The class or factory registered under ``name`` (plugins are loaded here).

    Raises:
        UnknownOptimizerError: listing the available names.
        PluginLoadError: the plugin of that name is broken.
    """
    _scan_plugins()
    if name in _REGISTRY:
        return _resolve(_REGISTRY[name], name)
    families = ", ".join(f"'{p}:<Name>'" for p in prefixes())
    raise UnknownOptimizerError(
        f"unknown optimizer {name!r}; available: {', '.join(available())}"
        + (f"; and the families {families}" if families else "")
    )


def make_optimizer(name: str, rng: np.random.Generator, **params: Any) -> Optimizer:
    """Build the optimizer registered as ``name``.

    Args:
        name: a name from :func:`available`, a plugin's entry-point name, or
            ``"<prefix>:<Name>"`` for a prefix family (``"ng:TwoPointsDE"``).
        rng: the optimizer's only source of randomness.
        **params: parameters overriding the optimizer's ``defaults``.

    Returns:
        The optimizer, with ``name`` set to the name asked for.

    Raises:
        UnknownOptimizerError: unknown name (subclass of KeyError and ValueError), also
            an unknown ``ng:<Name>``.
        PluginLoadError: the plugin of that name failed to load.
        OptimizerError: a third-party factory (a plugin, a class registered from outside
            stereoloc-gym) raised while building it (the original is the ``__cause__``),
            or a factory returned something that is not an :class:`Optimizer`.
        ValueError: unknown parameters of a built-in optimizer.
        MissingDependencyError: an optional dependency is missing (e.g. the ``ng``
            extra); a subclass of ImportError.
    """
    if not isinstance(rng, np.random.Generator):
        raise InvalidTypeError(
            f"make_optimizer({name!r}): rng must be a numpy Generator, got {rng!r}"
        )
    prefix, sep, qualifier = name.partition(":")
    family = bool(sep) and prefix in _PREFIXES and name not in _REGISTRY
    factory = _PREFIXES[prefix][0] if family else get_factory(name)
    try:
        opt = factory(qualifier, rng, **params) if family else factory(rng, **params)
    except StereoLocError:
        raise
    except Exception as exc:
        origin = _PREFIXES[prefix][1] if family else _REGISTRY[name].origin
        if origin.startswith("stereoloc_gym."):
            raise  # ours: a parameter check (ValueError) or a bug
        if not family and _REGISTRY[name].entry_point is not None:
            who = origin  # "optimizer plugin 'x' (x = 'module:Class' from distribution ...)"
        else:
            who = f"optimizer {name!r} ({origin})"
        raise OptimizerError(f"{who} could not be built: {type(exc).__name__}: {exc}") from exc
    if not isinstance(opt, Optimizer):
        raise OptimizerError(f"optimizer factory for {name!r} returned {opt!r}, not an Optimizer")
    if opt.name != name:
        opt.name = name  # type: ignore[misc]  # instance name = the name it was asked by
    return opt
