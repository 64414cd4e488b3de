"""Tracker registry: built-in whole-approach trackers, baselines and entry-point plugins.

Names resolve in this order: a registered tracker (``citygps``, ``dead_reckoning``, a
plugin), else an optimizer of the depth tracker (``mpml`` is the depth tracker with
MPML). A tracker may not take an optimizer's name, nor an optimizer a tracker's, so a
name means one thing. Third-party trackers register through the entry-point group
``stereoloc_gym.trackers``: each entry point's name is the tracker name and it must
load to a :class:`~stereoloc_gym.trackers.protocol.WholeTracker` subclass or a factory
``(context, rng, **params) -> tracker`` whose result has ``step(problem)``. Plugins are
discovered on the first lookup and imported only when their name is asked for, so a
broken plugin fails with an error naming it and its distribution.

Example (in a package's ``pyproject.toml``)::

    [project.entry-points."stereoloc_gym.trackers"]
    my_tracker = "my_pkg.tracker:MyTracker"

then ``gymnasium.make("stereoloc_gym:StereoLocTrack-v0", tracker="my_tracker")`` and
``stereoloc episode --tracker my_tracker``.
"""

from __future__ import annotations

import importlib
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import numpy as np

from stereoloc_gym.errors import InvalidTypeError, InvalidValueError, StereoLocError
from stereoloc_gym.optimizers import registry as optimizer_registry
from stereoloc_gym.optimizers.registry import _dist_label, _origin_of  # the same labels
from stereoloc_gym.trackers.protocol import TrackerContext, WholeTracker
from stereoloc_gym.tracking.baselines import DeadReckoningTracker, GnssKalmanTracker
from stereoloc_gym.tracking.tracker import Tracker

ENTRY_POINT_GROUP = "stereoloc_gym.trackers"
"""Entry-point group third-party trackers register under."""

NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")
"""Valid tracker names: a lowercase identifier."""

Factory = Callable[..., Any]

#: Built-in trackers: name -> "module:attribute" (imported on first use, so that the
#: registry stays cheap to import and a tracker's heavy dependencies load only with it).
BUILTIN: dict[str, str] = {
    "citygps": "stereoloc_gym.trackers.citygps:CityGpsTracker",
    "citymodel_laser": "stereoloc_gym.trackers.citymodel_laser:CityModelLaserTracker",
    "citymodel_vision": "stereoloc_gym.trackers.citymodel_vision:CityModelVisionTracker",
    "imm_ukf": "stereoloc_gym.trackers.imm:ImmUkfTracker",
}


class UnknownTrackerError(optimizer_registry.UnknownOptimizerError):
    """No tracker or optimizer of that name; the message lists both (an
    :class:`~stereoloc_gym.optimizers.registry.UnknownOptimizerError`, so code that
    catches unknown optimizers catches it)."""


class TrackerPluginError(StereoLocError, ImportError):
    """A tracker plugin failed to load, or built something that is not a tracker;
    names the plugin and its distribution."""


@dataclass
class _Entry:
    factory: Factory | None
    origin: str
    target: str | None = None
    entry_point: metadata.EntryPoint | None = None


_REGISTRY: dict[str, _Entry] = {}
_plugins_scanned = False


def _check_name(name: object) -> str:
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise InvalidValueError(
            f"malformed tracker name {name!r}: expected a lowercase identifier matching "
            f"{NAME_RE.pattern} (e.g. 'citygps', 'my_tracker')"
        )
    if name in optimizer_registry.available():
        raise InvalidValueError(
            f"tracker name {name!r} is an optimizer's name (the depth tracker with that "
            "optimizer); choose another name"
        )
    return name


def _add(name: str, entry: _Entry) -> None:
    if name in _REGISTRY:
        raise InvalidValueError(
            f"duplicate tracker name {name!r}: already registered by "
            f"{_REGISTRY[name].origin}; refusing {entry.origin}"
        )
    _REGISTRY[name] = entry


def register_tracker(name: str, factory: Factory) -> Factory:
    """Register a tracker class or factory under ``name``.

    Args:
        name: lowercase identifier, not an optimizer's name.
        factory: a :class:`WholeTracker` subclass or a callable ``(context, rng,
            **params)`` returning a tracker (an object with ``step(problem)`` returning
            a :class:`~stereoloc_gym.tracking.tracker.TrackStep`).

    Returns:
        ``factory``.

    Raises:
        InvalidValueError: a malformed or taken name (naming who holds it).
        InvalidTypeError: ``factory`` is not callable.
    """
    _check_name(name)
    if not callable(factory):
        raise InvalidTypeError(f"register_tracker({name!r}): {factory!r} is not a class or factory")
    _add(name, _Entry(factory=factory, origin=_origin_of(factory)))
    return factory


def unregister_tracker(name: str) -> None:
    """Remove ``name`` (for tests); unknown names are ignored."""
    _REGISTRY.pop(name, None)


def _plugin_label(ep: metadata.EntryPoint) -> str:
    return f"tracker plugin {ep.name!r} ({ep.name} = {ep.value!r} from {_dist_label(ep)})"


def refresh_plugins() -> None:
    """Forget discovered plugins and scan the entry points again on the next lookup."""
    global _plugins_scanned
    for name in [n for n, e in _REGISTRY.items() if e.entry_point is not None]:
        del _REGISTRY[name]
    _plugins_scanned = False


def _builtins() -> None:
    if "dead_reckoning" in _REGISTRY:
        return
    _add("dead_reckoning", _Entry(DeadReckoningTracker, _origin_of(DeadReckoningTracker)))
    _add("gnss_kf", _Entry(GnssKalmanTracker, _origin_of(GnssKalmanTracker)))
    for name, target in BUILTIN.items():
        _add(name, _Entry(None, target, target=target))


def _scan_plugins() -> None:
    global _plugins_scanned
    _builtins()
    if _plugins_scanned:
        return
    _plugins_scanned = True
    try:
        eps = metadata.entry_points(group=ENTRY_POINT_GROUP)
    except Exception as exc:  # a corrupt installation must not break the built-ins
        warnings.warn(f"cannot scan entry points {ENTRY_POINT_GROUP!r}: {exc}", stacklevel=3)
        return
    for ep in eps:
        try:
            _check_name(ep.name)
            _add(ep.name, _Entry(None, _plugin_label(ep), entry_point=ep))
        except ValueError as exc:
            warnings.warn(f"{_plugin_label(ep)} ignored: {exc}", stacklevel=3)


def _resolve(entry: _Entry) -> Factory:
    if entry.factory is not None:
        return entry.factory
    if entry.target is not None:
        module, _, attr = entry.target.partition(":")
        entry.factory = getattr(importlib.import_module(module), attr)
        return entry.factory
    ep = entry.entry_point
    assert ep is not None
    try:
        obj = ep.load()
    except Exception as exc:
        raise TrackerPluginError(
            f"{_plugin_label(ep)} failed to load: {type(exc).__name__}: {exc}"
        ) from exc
    if not callable(obj):
        raise TrackerPluginError(f"{_plugin_label(ep)} loads to {obj!r}, not a tracker or factory")
    entry.factory = obj
    return obj


def available_trackers() -> list[str]:
    """Registered tracker names (sorted; plugins included, optimizers not)."""
    _scan_plugins()
    return sorted(_REGISTRY)


def is_tracker(name: str) -> bool:
    """Whether ``name`` is a registered tracker (not an optimizer of the depth tracker)."""
    _scan_plugins()
    return name in _REGISTRY


def check_tracker_name(name: str) -> None:
    """Raise unless ``name`` is a tracker or an optimizer of the depth tracker.

    Raises:
        UnknownTrackerError: listing the trackers and the optimizers.
        TrackerPluginError: the plugin of that name is broken.
    """
    _scan_plugins()
    if name in _REGISTRY:
        _resolve(_REGISTRY[name])
        return
    try:
        if ":" in name:  # a prefix family (ng:<Name>): built once to check the qualifier
            optimizer_registry.make_optimizer(name, np.random.default_rng(0))
        else:
            optimizer_registry.get_factory(name)
    except optimizer_registry.UnknownOptimizerError as exc:
        raise _unknown(name, exc) from None


def _unknown(name: str, exc: Exception) -> Exception:
    if ":" in name:
        return exc
    return UnknownTrackerError(
        f"unknown tracker {name!r}; trackers: {', '.join(available_trackers())}; or an "
        f"optimizer of the depth tracker: {', '.join(optimizer_registry.available())}"
    )


def tracker_requires(name: str | None) -> frozenset[str]:
    """The services the tracker ``name`` declares it needs (none for the depth tracker,
    the baselines and plugin factories that are not :class:`WholeTracker` classes)."""
    _scan_plugins()
    if name is None or name not in _REGISTRY:
        return frozenset()
    factory = _resolve(_REGISTRY[name])
    if isinstance(factory, type) and issubclass(factory, WholeTracker):
        return frozenset(factory.requires)
    return frozenset()


def check_tracker(name: str | None, context: TrackerContext, **params: Any) -> None:
    """Fail now, not at the first frame: an unknown name, unknown parameters of a
    whole-approach tracker, or a service the scenario cannot give. Builds nothing of
    a whole-approach tracker (its :meth:`~WholeTracker.reset` may need the episode);
    a depth tracker or a baseline is built once and dropped.

    Raises:
        UnknownTrackerError, ServiceUnavailableError, InvalidValueError,
        TrackerPluginError: as :func:`make_tracker`.
    """
    _scan_plugins()
    if name is not None and name in _REGISTRY:
        factory = _resolve(_REGISTRY[name])
        if isinstance(factory, type) and issubclass(factory, WholeTracker):
            factory.check(context, params, name)
            return
        if not (isinstance(factory, type) and issubclass(factory, Tracker)):
            return  # a plugin factory: built with the episode
    make_tracker(name, context, np.random.default_rng(0), **params)


def make_tracker(
    name: str | None, context: TrackerContext, rng: np.random.Generator, **params: Any
) -> Any:
    """Build the tracker ``name`` for one episode.

    Args:
        name: a tracker (:func:`available_trackers`), else an optimizer name (the depth
            tracker with it); ``None``: the depth tracker with the scenario's
            ``tracker.optimizer``.
        context: what is known before the drive.
        rng: the tracker's only source of randomness.
        **params: the tracker's (or the optimizer's) parameters.

    Returns:
        An object with ``step(problem) -> TrackStep``, ``optimizer_name``,
        ``init_frames`` and ``counts_evaluations``.

    Raises:
        UnknownTrackerError: neither a tracker nor an optimizer.
        ServiceUnavailableError: the tracker needs a service the scenario cannot give.
        TrackerPluginError: a plugin failed to load or did not build a tracker.
    """
    _scan_plugins()
    if name is None or name not in _REGISTRY:
        try:
            return Tracker(name, context.config, rng, **params)
        except optimizer_registry.UnknownOptimizerError as exc:
            if name is None:
                raise
            raise _unknown(name, exc) from None
    entry = _REGISTRY[name]
    factory = _resolve(entry)
    if isinstance(factory, type) and issubclass(factory, WholeTracker):
        return factory(context, rng, **params)
    if isinstance(factory, type) and issubclass(factory, Tracker):  # the baselines
        return factory(context.config, rng, **params)
    try:
        tracker = factory(context, rng, **params)
    except StereoLocError:
        raise
    except Exception as exc:
        raise TrackerPluginError(
            f"tracker {name!r} ({entry.origin}) raised while being built: "
            f"{type(exc).__name__}: {exc}"
        ) from exc
    if not callable(getattr(tracker, "step", None)):
        raise TrackerPluginError(
            f"tracker {name!r} ({entry.origin}) built {type(tracker).__name__}, which has "
            "no step(problem) method"
        )
    return tracker


__all__ = [
    "ENTRY_POINT_GROUP",
    "TrackerPluginError",
    "UnknownTrackerError",
    "available_trackers",
    "check_tracker",
    "check_tracker_name",
    "is_tracker",
    "make_tracker",
    "refresh_plugins",
    "register_tracker",
    "tracker_requires",
    "unregister_tracker",
]
