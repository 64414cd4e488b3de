"""Name checks shared by the suite loader and the cells."""

from __future__ import annotations

import numpy as np

from stereoloc_gym.optimizers.registry import get_factory


def check_optimizer_name(name: str) -> None:
    """Raise the registry's error unless ``name`` can be built (an optimizer of the
    depth tracker, or a baseline tracker of :mod:`stereoloc_gym.tracking.baselines`).

    A family name (``"ng:<Name>"``) is checked by building it once, so an unknown
    qualifier (``ng:NoSuchOpt``) or a missing optional dependency is refused here and
    not at the first tracked frame.

    Raises:
        UnknownOptimizerError: an unknown name, family or qualifier (a ``ValueError``).
        PluginLoadError: the plugin of that name fails to load.
        MissingDependencyError: the family needs an extra that is not installed.
        OptimizerError: a third-party family factory raised while building it.
    """
    from stereoloc_gym import optimizers
    from stereoloc_gym.trackers.registry import is_tracker

    if is_tracker(name):
        from stereoloc_gym.trackers.registry import check_tracker_name

        check_tracker_name(name)  # a plugin that fails to load is refused here
        return
    prefix, sep, _ = name.partition(":")
    if sep:
        if prefix not in optimizers.prefixes():
            raise optimizers.UnknownOptimizerError(
                f"unknown optimizer family {prefix!r} in {name!r}; families: "
                f"{', '.join(optimizers.prefixes()) or 'none'}"
            )
        optimizers.make_optimizer(name, np.random.default_rng(0))
        return

    get_factory(name)
