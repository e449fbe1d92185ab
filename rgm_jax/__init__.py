"""rgm-jax: the Recurrent Generative Model's heuristic for RRT*, and a batched jnp planner.

What a notebook needs, from one place::

    import rgm_jax as rj

    ds = rj.load_dataset("data/tiny", "train")
    state = rj.init_state(jax.random.key(0), rj.MODEL_PRESETS["tiny"])
    state, metrics = rj.train_step(state, next(rj.batches(ds, jax.random.key(1), 4)))
    h = rj.heuristic_for(state, occ, start, goal)
    res = rj.plan_batch(occ_B, start_B, goal_B, h_B, keys, rj.PlannerConfig("hrrt_star"))

Names resolve on first use (PEP 562), so ``import rgm_jax`` loads no JAX: the command line can
still choose its XLA devices before JAX starts.
"""

from __future__ import annotations

import importlib

# public name -> (module, attribute)
_EXPORTS = {
    # the planner
    "PlannerConfig": ("rgm_jax.planner", "PlannerConfig"),
    "PlanResult": ("rgm_jax.planner", "PlanResult"),
    "plan": ("rgm_jax.planner", "plan"),
    "plan_batch": ("rgm_jax.planner", "plan_batch"),
    "ALGORITHMS": ("rgm_jax.planner", "ALGORITHMS"),
    # the model and its training
    "ModelConfig": ("rgm_jax.train", "ModelConfig"),
    "Hyper": ("rgm_jax.train", "Hyper"),
    "TrainState": ("rgm_jax.train", "TrainState"),
    "MODEL_PRESETS": ("rgm_jax.train", "PRESETS"),
    "HYPER_PRESETS": ("rgm_jax.train", "HYPER_PRESETS"),
    "init_state": ("rgm_jax.train", "init_state"),
    "init_sweep": ("rgm_jax.train", "init_sweep"),
    "train_step": ("rgm_jax.train", "train_step_jit"),  # the pure one: rgm_jax.train.train_step
    "generate": ("rgm_jax.train", "generate_jit"),  # nestable in a jit: rgm_jax.train.generate
    "recompute_stats": ("rgm_jax.train", "recompute_stats"),
    "sweep_step": ("rgm_jax.train", "sweep_step"),
    "sweep_strategy": ("rgm_jax.train", "sweep_strategy"),
    "sweep_workers": ("rgm_jax.train", "sweep_workers"),
    "RunConfig": ("rgm_jax.train.loop", "RunConfig"),
    "RUN_PRESETS": ("rgm_jax.train.loop", "RUN_PRESETS"),
    "fit": ("rgm_jax.train.loop", "fit"),
    "param_count": ("rgm_jax.train", "param_count"),
    "load_checkpoint": ("rgm_jax.train.checkpoint", "load"),
    "disk_radius": ("rgm_jax.train.checkpoint", "disk_radius"),
    # inference
    "heuristic_for": ("rgm_jax.train.infer", "heuristic_for"),
    "model_maps": ("rgm_jax.encodings", "model_maps"),
    "predict": ("rgm_jax.train.infer", "predict"),
    # maps and map files
    "FAMILIES": ("rgm_jax.data.maps", "FAMILIES"),
    "generate_map": ("rgm_jax.data.maps", "generate"),
    "generate_maps": ("rgm_jax.data.maps", "generate_batch"),
    "load_map": ("rgm_jax.data.mapio", "load_map"),
    "load_scenarios": ("rgm_jax.data.mapio", "load_scenarios"),
    "save_map": ("rgm_jax.data.mapio", "save_map"),
    "make_problem": ("rgm_jax.data.problems", "make_problem"),
    "optimal_cost": ("rgm_jax.geometry", "optimal_cost"),
    "corridor": ("rgm_jax.geometry", "corridor"),
    "lattice_path": ("rgm_jax.geometry", "lattice_path"),
    "coarse_occupancy": ("rgm_jax.geometry", "coarse_occupancy"),
    # datasets
    "Dataset": ("rgm_jax.data", "Dataset"),
    "open_dataset": ("rgm_jax.data", "open"),
    "DatasetConfig": ("rgm_jax.data", "DatasetConfig"),
    "DATA_PRESETS": ("rgm_jax.data", "PRESETS"),
    "build_dataset": ("rgm_jax.data", "build"),
    "load_dataset": ("rgm_jax.data", "load"),
    "batches": ("rgm_jax.data", "batches"),
    # evaluation
    "EvalConfig": ("rgm_jax.evaluate", "EvalConfig"),
    "ProblemSet": ("rgm_jax.evaluate.results", "ProblemSet"),
    "evaluate_problems": ("rgm_jax.evaluate", "evaluate_problems"),
    "optimal_costs": ("rgm_jax.evaluate", "optimal_costs"),
    "speedup": ("rgm_jax.evaluate", "speedup"),
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'rgm_jax' has no attribute {name!r}")
    module, attr = _EXPORTS[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # resolved once
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
