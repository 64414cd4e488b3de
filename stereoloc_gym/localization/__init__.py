"""The per-frame localization problem: the depth cost and its budget."""

from stereoloc_gym.localization.cost import (
    CostError,
    ObservedGrid,
    depth_cost,
    pool_observation,
)
from stereoloc_gym.localization.problem import (
    BudgetExceededError,
    LocalizationProblem,
    Prior,
)

__all__ = [
    "BudgetExceededError",
    "CostError",
    "LocalizationProblem",
    "ObservedGrid",
    "Prior",
    "depth_cost",
    "pool_observation",
]
