"""OMPL's RRTstar on the same grid problems: the external peer of the benchmark.

Uses the ``ompl`` PyPI package (``pip install -e '.[bench]'``), imported lazily so the rest of
``rgm_jax`` works without it. The setup mirrors ``PlannerConfig``:

* ``RealVectorStateSpace(2)`` with bounds ``[0, W] x [0, H]``; OMPL samples uniformly in them;
* a state is valid iff it lies in the map and in a free cell (``occ[floor(y), floor(x)]`` is
  False): a Python callback, called by OMPL's C++ code;
* motions are checked by OMPL's ``DiscreteMotionValidator``, which tests states spaced at most
  ``getLongestValidSegmentLength()`` apart. ``setStateValidityCheckingResolution`` takes a
  fraction of the space's maximum extent (the map diagonal, ``hypot(W, H)``); we set it to
  ``MOTION_RESOLUTION_CELLS / hypot(W, H)`` so the spacing is 1/4 cell. That is *less exact*
  than the planner's checks (exact segment-vs-cell tests): a segment that cuts an obstacle
  cell's corner by less than ~1/8 cell can pass, so OMPL's paths may be slightly shorter than
  the exact optimum.
* ``setRange(step)``, ``setGoalBias(goal_bias)``, ``setRewireFactor(rewire_factor)``,
  ``setKNearest(False)`` (the radius variant, as ``PlannerConfig.neighbors = "radius"``; OMPL's
  default is k-nearest);
* the goal is a ``GoalState`` with threshold ``goal_radius``: OMPL stops its paths at the first
  node inside that ball. The planner and the NumPy reference instead end every path *at* the
  goal with a straight hop, so ``cost`` here is OMPL's path plus the hop from its last state to
  the exact goal (the hop's collision check, exact, is reported in ``hop_free``); ``cost_raw``
  is OMPL's own number. OMPL optimises its own number, so its choice of goal node can be up to
  ``goal_radius`` worse under the hop-inclusive cost;
* a fixed iteration budget: ompl 2.0.1's bindings have no iteration termination condition, so a
  ``PlannerTerminationCondition`` wraps a Python callable that reads ``numIterations()``. It is
  evaluated once per iteration before the next one starts, so exactly ``iterations`` run.
  ``solve`` is called once per ``record_every`` iterations (RRTstar resumes its tree), which
  yields the cost curve at the same checkpoints as the planner; the same callable polls
  ``bestCost()`` for the first-solution iteration (the intermediate-solution callback of
  2.0.1 cannot be bound from Python);
* OMPL's RNG is seeded with ``seed + 1`` (OMPL rejects 0) before the planner is made. OMPL logs
  an error when the seed changes after its first RNG exists, but it does reseed: runs are
  reproducible per call.

The timings include the Python callbacks (validity checks and the termination condition); a
C++ validity checker would be faster. ``rrt_star_ompl(..., all_valid=True)`` replaces the
checker by OMPL's C++ ``AllValidStateValidityChecker`` (exact on an obstacle-free map) to
measure that overhead.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rgm_jax.geometry import segments_free_np

MOTION_RESOLUTION_CELLS = 0.25  # longest unchecked piece of a motion, in cells


def _import_ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(
            "rgm_jax.planner.ompl_peer needs the `ompl` package (OMPL's Python bindings): "
            "pip install -e '.[bench]'"
        ) from e
    return ob, og, ou


def rrt_star_ompl(
    occ: np.ndarray,
    start,
    goal,
    iterations: int,
    step: float,
    goal_radius: float,
    goal_bias: float,
    seed: int,
    record_every: int,
    *,
    rewire_factor: float = 1.1,
    k_nearest: bool = False,
    all_valid: bool = False,
) -> dict:
    """OMPL RRTstar for ``iterations`` iterations on ``occ[H, W]`` (True = obstacle).

    Returns a dict: ``success``; ``cost`` (start -> exact goal, see the module docstring; inf
    without a path); ``cost_raw`` (OMPL's cost, to its goal-region node); ``hop_free``;
    ``first_iter`` (-1: never), ``first_cost`` (raw), ``first_wall_s`` (seconds of solving
    until the first path, nan: never); ``cost_curve`` (hop-inclusive best cost after every
    ``record_every`` iterations); ``path`` ([P, 2], ending at the goal); ``wall_s`` and
    ``cpu_s`` (process CPU seconds) of the solve calls only (setup excluded); ``iterations``
    done; ``nodes`` (tree vertices); ``motions_checked`` (OMPL's checked-motion count).
    """
    if iterations % record_every:
        raise ValueError(
            f"iterations={iterations} must be a multiple of record_every={record_every}"
        )
    ob, og, ou = _import_ompl()
    occ = np.asarray(occ, dtype=bool)
    H, W = occ.shape
    start = np.asarray(start, np.float64).reshape(2)
    goal = np.asarray(goal, np.float64).reshape(2)

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # the "seed changed after first use" error is expected
    ou.RNG.setSeed(int(seed) + 1)
    ou.setLogLevel(
        ou.LOG_WARN if level in (ou.LOG_DEBUG, ou.LOG_INFO, ou.LOG_DEV1, ou.LOG_DEV2) else level
    )

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    bounds.setLow(0, 0.0)
    bounds.setHigh(0, float(W))
    bounds.setLow(1, 0.0)
    bounds.setHigh(1, float(H))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    if all_valid:
        si.setStateValidityChecker(ob.AllValidStateValidityChecker(si))
    else:
        free_rows = (~occ).tolist()  # nested lists: the fastest lookup from Python

        def is_valid(state) -> bool:
            x = state[0]
            y = state[1]
            if not (0.0 <= x < W and 0.0 <= y < H):
                return False
            return free_rows[int(y)][int(x)]

        si.setStateValidityChecker(is_valid)
    si.setStateValidityCheckingResolution(MOTION_RESOLUTION_CELLS / space.getMaximumExtent())
    si.setup()

    s = si.allocState()
    s[0], s[1] = float(start[0]), float(start[1])
    g = si.allocState()
    g[0], g[1] = float(goal[0]), float(goal[1])
    pdef = ob.ProblemDefinition(si)
    pdef.addStartState(s)
    goal_obj = ob.GoalState(si)
    goal_obj.setState(g)
    goal_obj.setThreshold(float(goal_radius))
    pdef.setGoal(goal_obj)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))

    planner = og.RRTstar(si)
    planner.setRange(float(step))
    planner.setGoalBias(float(goal_bias))
    planner.setRewireFactor(float(rewire_factor))
    planner.setKNearest(bool(k_nearest))
    planner.setProblemDefinition(pdef)
    planner.setup()

    first = {"iter": -1, "cost": math.inf, "wall": math.nan}
    target = [0]
    t_solve = [0.0]  # wall seconds of earlier solve calls
    t_call = [0.0]  # when the current solve call began

    def done() -> bool:
        k = planner.numIterations()
        if first["iter"] < 0:
            c = planner.bestCost().value()
            if c < math.inf:
                first["iter"], first["cost"] = k, c
                first["wall"] = t_solve[0] + (time.perf_counter() - t_call[0])
        return k >= target[0]

    curve = []
    path = np.zeros((0, 2))
    cost_raw = math.inf
    wall = 0.0
    cpu0 = time.process_time()
    for c in range(1, iterations // record_every + 1):
        target[0] = c * record_every
        pdef.clearSolutionPaths()
        t_call[0] = time.perf_counter()
        planner.solve(ob.PlannerTerminationCondition(done))  # a fresh one: they latch
        wall += time.perf_counter() - t_call[0]
        t_solve[0] = wall
        cost_raw = planner.bestCost().value()
        if cost_raw < math.inf and pdef.hasExactSolution():
            states = pdef.getSolutionPath().getStates()
            path = np.array([[st[0], st[1]] for st in states] + [goal.tolist()])
            curve.append(float(np.hypot(*np.diff(path, axis=0).T).sum()))
        else:
            path = np.zeros((0, 2))
            curve.append(math.inf)
    cpu = time.process_time() - cpu0
    n_done = planner.numIterations()

    success = path.shape[0] > 0
    hop_free = bool(success and segments_free_np(occ, path[-2][None], path[-1][None])[0])
    pd = ob.PlannerData(si)
    planner.getPlannerData(pd)
    out = dict(
        success=success,
        cost=curve[-1] if curve else math.inf,
        cost_raw=cost_raw,
        hop_free=hop_free,
        first_iter=first["iter"],
        first_cost=first["cost"],
        first_wall_s=first["wall"],
        cost_curve=np.asarray(curve),
        path=path,
        wall_s=wall,
        cpu_s=cpu,
        iterations=n_done,
        nodes=pd.numVertices(),
        motions_checked=si.getCheckedMotionCount(),
    )
    return out
