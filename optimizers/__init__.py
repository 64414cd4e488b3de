"""Per-frame optimizers for stereo localization, behind one registry.

Optimizers minimise a batched cost over a box in R^d (:class:`FrameTask`) within a
budget of evaluations and return a :class:`FrameResult`. Build one by name::

    from stereoloc_gym.optimizers import make_optimizer
    opt = make_optimizer("mpml", np.random.default_rng(0))
    result = checked_solve(opt, task)

Built-ins: ``pso``, ``mpml``, ``spsl``, ``pf``, ``apf``, ``ga``, ``sa``, ``random`` (the
uniform-search baseline), ``cma`` and the
``ng:<Name>`` family (the last two need ``pip install 'stereoloc-gym[ng]'``).
Third-party optimizers register through the entry-point group
``stereoloc_gym.optimizers`` (:mod:`stereoloc_gym.optimizers.registry`).
"""
import sys as _sys

if __name__ == "optimizers":  # pragma: no cover - a source checkout imported by its 0.1 name
    # Installed, this folder is only ``stereoloc_gym.optimizers``. From a checkout the
    # 0.1 name still imports it; alias it to the installed package (one registry, one
    # ``Optimizer`` class) and say so.
    import warnings as _warnings

    import stereoloc_gym.optimizers as _installed

    _warnings.warn(
        "`import optimizers` is deprecated and works only from a source checkout; "
        "import stereoloc_gym.optimizers",
        DeprecationWarning,
        stacklevel=2,
    )
    for _name, _mod in list(_sys.modules.items()):
        if _name.startswith("stereoloc_gym.optimizers."):
            _sys.modules["optimizers." + _name[len("stereoloc_gym.optimizers.") :]] = _mod
    _sys.modules["optimizers"] = _installed


from stereoloc_gym.optimizers import external, ga, mpml, particle, pso, random_search, sa  # noqa: F401  (registration)
from stereoloc_gym.optimizers.base import (
    AskTellOptimizer,
    FrameResult,
    FrameTask,
    Optimizer,
    OptimizerError,
    checked_reset,
    checked_solve,
    clip_reverse,
    resample_out_of_box,
)
from stereoloc_gym.optimizers.registry import (
    ENTRY_POINT_GROUP,
    PluginLoadError,
    UnknownOptimizerError,
    available,
    make_optimizer,
    prefixes,
    refresh_plugins,
    register,
    register_prefix,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "AskTellOptimizer",
    "FrameResult",
    "FrameTask",
    "Optimizer",
    "OptimizerError",
    "PluginLoadError",
    "UnknownOptimizerError",
    "available",
    "checked_reset",
    "checked_solve",
    "clip_reverse",
    "make_optimizer",
    "prefixes",
    "refresh_plugins",
    "register",
    "register_prefix",
    "resample_out_of_box",
]
