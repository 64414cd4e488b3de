"""Per-frame optimizers for stereo localization, behind one registry.

Optimizers minimise a batched cost over a box in R^d (:class:`FrameTask`) within a
budget of evaluations and return a :class:`FrameResult`. Build one by name::

    from stereoloc_gym.optimizers import make_optimizer
    opt = make_optimizer("mpml", np.random.default_rng(0))
    result = checked_solve(opt, task)

Built-ins: ``pso``, ``mpml``, ``spsl``, ``pf``, ``apf``, ``ga``, ``sa``, ``cma`` and the
``ng:<Name>`` family (the last two need ``pip install 'stereoloc-gym[ng]'``).
Third-party optimizers register through the entry-point group
``stereoloc_gym.optimizers`` (:mod:`optimizers.registry`).
"""

from stereoloc_gym.optimizers import external, ga, mpml, particle, pso, sa  # noqa: F401  (registration)
from stereoloc_gym.optimizers.base import (
    AskTellOptimizer,
    FrameResult,
    FrameTask,
    Optimizer,
    OptimizerError,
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
    "checked_solve",
    "clip_reverse",
    "make_optimizer",
    "prefixes",
    "refresh_plugins",
    "register",
    "register_prefix",
    "resample_out_of_box",
]
