"""Planner configuration: a frozen, hashable dataclass, so jit can take it as a static argument."""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

Algorithm = Literal["rrt", "rrt_star", "hrrt_star", "informed_rrt_star", "hrrt_star_informed"]
ALGORITHMS: tuple[str, ...] = (
    "rrt",
    "rrt_star",
    "hrrt_star",
    "informed_rrt_star",
    "hrrt_star_informed",
)


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static settings of one compiled planner.

    Lengths are in cells. ``iterations`` must be a multiple of ``record_every``: the best cost is
    recorded after every ``record_every`` iterations (``cost_curve``).
    """

    algorithm: Algorithm = "rrt_star"
    iterations: int = 4000
    max_nodes: int = 2048
    step: float = 3.0  # OMPL's "range": longest extension
    goal_radius: float = 1.5  # nodes this close to the goal try to connect to it
    goal_bias: float = 0.05  # probability of sampling the goal itself (OMPL's default)
    heuristic_prob: float = 0.6  # probability of sampling from the heuristic (1 - the paper's P_h)
    # How a heuristic becomes a distribution over cells (sampling.heuristic_weights): in
    # proportion to h, to h on free cells, or uniform over free cells with h > threshold.
    heuristic_mode: Literal["proportional", "free", "threshold"] = "proportional"
    heuristic_threshold: float = 0.5
    # A heuristic that has not led to a path by iteration fallback_after is not trusted for
    # the rest of the run: it samples its base sampler (uniform; informed for
    # hrrt_star_informed) from then on, so a heuristic drawn across walls (mazes) cannot keep
    # the tree from the goal for the whole budget. A run with a path by then keeps it.
    # None: never fall back.
    fallback_after: int | None = None
    neighbors: Literal["radius", "knn"] = "radius"
    k_near: int = 32  # static cap on the near set: the first k_near (oldest) nodes in the radius
    rewire_factor: float = 1.1  # OMPL's rewireFactor
    informed_tries: int = 8  # rejection tries for ellipse samples that fall off the map
    record_every: int = 100
    stop_at_first: bool = False  # stop (done = True) at the first solution, as RRT ground truth
    # Stop a run once its best cost is within this ratio of its problem's optimum (opt_cost;
    # runs without a finite one never stop): the evaluation's last reported target, so the
    # iterations past it, which it would discard, are never run. What such a run cannot know
    # is marked in its result (rrt.finish): later records NaN, unreached targets UNKNOWN.
    stop_at_target: float | None = None
    target_ratios: tuple[float, ...] = (1.01, 1.05, 1.10)  # iterations to cost <= r * optimum
    # How a rewire's cost drop reaches the subtree (both exact): "relax" pushes it down one
    # level per round from the rewired nodes; "doubling" re-sums every path by pointer jumping.
    cost_update: Literal["relax", "doubling"] = "doubling"
    # How nearest-node, near-set and goal queries find their nodes (both exact, same results):
    # "grid" looks in the buckets around the query (index.py), "scan" at the whole buffer.
    index: Literal["grid", "scan"] = "grid"
    # Nodes a bucket of the grid holds (None: bucket_spread times the mean occupancy of a full
    # buffer (or of iterations + 1 nodes, if fewer), rounded up to a multiple of 8); queries
    # touching a fuller bucket fall back.
    bucket_cap: int | None = None
    bucket_spread: float = 2.0
    # Runs vmapped together on one device; more go through in sequence (lax.map). On a CPU
    # small chunks keep the buffers in cache (docs/planner.md has the measurements).
    # None: 8 on a CPU, the whole batch on an accelerator (its lanes want width).
    chunk: int | None = None
    # A run that stops early (stop_at_first, stop_at_target) hands its slot in the chunk to
    # the next run waiting (batch.py), where a chunk would otherwise run until its slowest
    # run ends. The same results either way.
    refill: bool = True
    # What comes back: the final tree (N x 7 numbers a run) and a path buffer of max_path
    # points (None: max_nodes + 1, never cut). 50 ground-truth runs x 256 problems of 20 k
    # nodes would be 7 GB of trees.
    keep_tree: bool = True
    max_path: int | None = None

    def __post_init__(self):
        def bad(field, why):
            raise ValueError(f"PlannerConfig.{field}={getattr(self, field)!r}: {why}")

        if self.algorithm not in ALGORITHMS:
            bad("algorithm", f"must be one of {ALGORITHMS}")
        if self.neighbors not in ("radius", "knn"):
            bad("neighbors", "must be 'radius' or 'knn'")
        for f, least in (("chunk", 1), ("max_path", 2)):
            v = getattr(self, f)
            if v is not None and (not isinstance(v, int) or isinstance(v, bool) or v < least):
                bad(f, f"must be None or an int >= {least}")
        for f in ("iterations", "max_nodes", "record_every", "k_near", "informed_tries"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                bad(f, "must be a positive int")
        if self.max_nodes < 2:
            bad("max_nodes", "must be >= 2 (the root and one more)")
        if self.iterations % self.record_every:
            bad("iterations", f"must be a multiple of record_every={self.record_every}")
        if self.index not in ("grid", "scan"):
            bad("index", "must be 'grid' or 'scan'")
        if self.bucket_cap is not None and (not isinstance(self.bucket_cap, int)
                                            or isinstance(self.bucket_cap, bool)
                                            or self.bucket_cap < 1):
            bad("bucket_cap", "must be None or a positive int")
        for f in ("step", "goal_radius", "rewire_factor", "bucket_spread"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                bad(f, "must be a positive finite number")
        for f in ("goal_bias", "heuristic_prob"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and 0.0 <= v <= 1.0):
                bad(f, "must be a probability in [0, 1]")
        if self.heuristic_mode not in ("proportional", "free", "threshold"):
            bad("heuristic_mode", "must be 'proportional', 'free' or 'threshold'")
        if not (isinstance(self.heuristic_threshold, int | float)
                and 0.0 <= self.heuristic_threshold < 1.0):
            bad("heuristic_threshold", "must be in [0, 1)")
        if self.fallback_after is not None and (not isinstance(self.fallback_after, int)
                                                or isinstance(self.fallback_after, bool)
                                                or self.fallback_after < 0):
            bad("fallback_after", "must be None or an int >= 0")
        if self.cost_update not in ("relax", "doubling"):
            bad("cost_update", "must be 'relax' or 'doubling'")
        if self.stop_at_target is not None and not (
                isinstance(self.stop_at_target, int | float)
                and not isinstance(self.stop_at_target, bool)
                and math.isfinite(self.stop_at_target) and self.stop_at_target >= 1.0):
            bad("stop_at_target", "must be None or a finite ratio >= 1")
        if any(not (r >= 1.0) for r in self.target_ratios):
            bad("target_ratios", "every ratio must be >= 1")

    @property
    def stops_early(self) -> bool:
        """Whether a run may end before its budget (its slot can then take the next run)."""
        return self.stop_at_first or self.stop_at_target is not None

    @property
    def rewires(self) -> bool:
        return self.algorithm != "rrt"

    @property
    def uses_heuristic(self) -> bool:
        return self.algorithm in ("hrrt_star", "hrrt_star_informed")

    @property
    def informed(self) -> bool:
        return self.algorithm in ("informed_rrt_star", "hrrt_star_informed")

    @property
    def max_segment(self) -> float:
        """Longest segment the planner ever checks: extensions, rewires and goal connections."""
        return max(self.step, self.goal_radius)

    def replace(self, **kw) -> PlannerConfig:
        return dataclasses.replace(self, **kw)


# Ground truth for the dataset (the paper: union of the paths of 50 RRT runs).
RRT_GROUND_TRUTH = PlannerConfig(algorithm="rrt", iterations=4000, stop_at_first=True)
