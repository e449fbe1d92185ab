"""The planner benchmark's parts, used by ``experiments/bench_planner.py`` (which runs them).

* ``problems``  start/goal pairs on the fixed map family (``rgm_jax.data.fixed_maps``), with
                exact optima;
* ``stats``     medians, cost checkpoints, memory, the cores a rate is divided by;
* ``peers``     one measurement per peer: the jnp planner, OMPL's RRTstar, the NumPy RRT*;
* ``scaling``   the 201 x 201 row, microseconds per iteration against tree size, HRRT*;
* ``report``    ``bench.md`` from ``bench.json``.

Not part of the installed package: these files live in the repository checkout only.
"""
