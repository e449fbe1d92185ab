"""The evaluation's settings (``EvalConfig``) and the planner each method runs with."""

from __future__ import annotations

import dataclasses

from rgm_jax.planner import PlannerConfig


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    threshold: float = 0.5  # h > threshold is "in the heuristic"
    seeds: int = 16  # runs per problem and algorithm (the paper's four-map figure: 120)
    iterations: int = 6000  # chosen on validation: experiments/budget.py, docs/config.md
    step: float = 3.0
    goal_radius: float = PlannerConfig.goal_radius  # nodes this close try to join the goal
    # HRRT* samples the heuristic with this probability: chosen on validation for v2
    # (docs/evaluation.md), which the committed experiments rely on; a checkpoint's own rule
    # (its sampling.json) replaces it in the CLI. The planner's own default is the paper's
    # P_h = 0.4.
    heuristic_prob: float = 0.45
    heuristic_mode: str = "proportional"  # how (PlannerConfig.heuristic_mode)
    # HRRT* stops sampling a heuristic that has not led to a path by this iteration
    # (PlannerConfig.fallback_after); None: it samples it for the whole budget.
    fallback_after: int | None = None
    target_ratios: tuple[float, ...] = (1.01, 1.05, 1.10)
    n_boot: int = 2000
    seed: int = 0
    # OMPL's RRTstar on the first ``ompl_problems`` problems of each set (0: none), an outside
    # check on the RRT* baseline; its hit iterations are known to ``ompl_record_every``.
    ompl_problems: int = 4
    ompl_record_every: int = 20
    # A run stops once within this ratio of its optimum, the last target the summaries
    # report, and hands its slot to the next run (PlannerConfig.stop_at_target): the
    # iterations past it change nothing reported but the final cost, the cost curve and the
    # tighter targets, which come back nan. None: every run makes the whole budget (the
    # convergence plots, the final costs).
    stop_at_target: float | None = 1.05
    # The near-optimal corridor that ``hrrt_star_corridor`` samples and ``iou_corridor``
    # scores against: cells on a path within (1 + corridor_eps) of the best (the datasets'
    # ground-truth default, so on them it is the oracle computed on the spot).
    corridor_eps: float = 0.1

    def __post_init__(self):
        if not (isinstance(self.iterations, int) and self.iterations > 0
                and self.iterations % 100 == 0):
            raise ValueError(f"EvalConfig.iterations={self.iterations!r}: a positive multiple "
                             "of 100 (the planner records its best cost every 100)")
        if 1.05 not in self.target_ratios:
            raise ValueError(f"EvalConfig.target_ratios={self.target_ratios}: must hold 1.05 "
                             "(the near-optimal speedup is to within 5 %)")
        if self.stop_at_target is not None and self.stop_at_target not in self.target_ratios:
            raise ValueError(f"EvalConfig.stop_at_target={self.stop_at_target}: None or one of "
                             f"target_ratios {self.target_ratios} (a run stops at a target "
                             "it reports)")
        if self.seeds < 1 or self.ompl_problems < 0 or self.iterations % self.ompl_record_every:
            raise ValueError("EvalConfig: seeds >= 1, ompl_problems >= 0, and iterations a "
                             "multiple of ompl_record_every")
        if self.fallback_after is not None and (not isinstance(self.fallback_after, int)
                                                or isinstance(self.fallback_after, bool)
                                                or self.fallback_after < 0):
            raise ValueError(f"EvalConfig.fallback_after={self.fallback_after!r}: must be None "
                             "or an int >= 0")
        if not self.corridor_eps >= 0:
            raise ValueError(f"EvalConfig.corridor_eps={self.corridor_eps!r}: must be >= 0")


def planner_config(algorithm: str, cfg: EvalConfig) -> PlannerConfig:
    return PlannerConfig(algorithm=algorithm, iterations=cfg.iterations,
                         max_nodes=cfg.iterations + 1, step=cfg.step,
                         goal_radius=cfg.goal_radius,
                         heuristic_prob=cfg.heuristic_prob, heuristic_mode=cfg.heuristic_mode,
                         heuristic_threshold=cfg.threshold, fallback_after=cfg.fallback_after,
                         target_ratios=cfg.target_ratios, stop_at_target=cfg.stop_at_target,
                         keep_tree=False, max_path=2)
