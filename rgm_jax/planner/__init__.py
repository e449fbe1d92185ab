"""Batched RRT / RRT* / HRRT* / Informed RRT* on fixed-size node buffers."""

from rgm_jax.planner.batch import plan, plan_batch, plan_batch_jit
from rgm_jax.planner.config import ALGORITHMS, RRT_GROUND_TRUTH, PlannerConfig
from rgm_jax.planner.rrt import PlanResult, plan_one
from rgm_jax.planner.tree import Tree, path_costs

__all__ = [
    "ALGORITHMS",
    "RRT_GROUND_TRUTH",
    "PlanResult",
    "PlannerConfig",
    "Tree",
    "path_costs",
    "plan",
    "plan_batch",
    "plan_batch_jit",
    "plan_one",
]
