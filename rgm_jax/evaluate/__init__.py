"""The evaluation stage: how good a heuristic is, how much faster HRRT* plans with it, in
iterations and in wall time, on problem sets from a dataset, MPD or a folder of maps
(``evaluate.suite``), reported as ``eval.md`` (``evaluate.report``)."""

from rgm_jax.evaluate.config import EvalConfig, planner_config
from rgm_jax.evaluate.quality import heuristic_metrics, iou, optimal_costs
from rgm_jax.evaluate.results import ProblemSet
from rgm_jax.evaluate.runs import (
    CLASSICAL,
    LEARNED,
    METHODS,
    corridors,
    efficient,
    evaluate_problems,
    gain_ratio,
    map_ids,
    model_heuristic,
    ompl_runs,
    planning_runs,
    speedup,
)
from rgm_jax.evaluate.summary import (
    DIFFICULTY,
    SUCCESS_TOL,
    fastest,
    run_seconds,
    summarise,
    timing_summary,
    wall_time,
)

__all__ = [
    "CLASSICAL",
    "DIFFICULTY",
    "LEARNED",
    "METHODS",
    "SUCCESS_TOL",
    "EvalConfig",
    "ProblemSet",
    "corridors",
    "efficient",
    "evaluate_problems",
    "fastest",
    "gain_ratio",
    "heuristic_metrics",
    "iou",
    "map_ids",
    "model_heuristic",
    "ompl_runs",
    "optimal_costs",
    "planner_config",
    "planning_runs",
    "run_seconds",
    "speedup",
    "summarise",
    "timing_summary",
    "wall_time",
]
