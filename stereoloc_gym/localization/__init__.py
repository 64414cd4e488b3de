"""The per-frame localization problem: the depth cost and its budget."""

from stereoloc_gym.localization.cost import (
    CostError,
    ObservedGrid,
    depth_cost,
    pool_observation,
)
from stereoloc_gym.localization.problem import (
    COST_BACKENDS,
    BudgetExceededError,
    FrameSensors,
    LocalizationProblem,
    Prior,
    make_problem,
    resolve_backend,
)

__all__ = [
    "COST_BACKENDS",
    "BudgetExceededError",
    "CostError",
    "FrameSensors",
    "LocalizationProblem",
    "ObservedGrid",
    "Prior",
    "depth_cost",
    "make_problem",
    "pool_observation",
    "resolve_backend",
]
