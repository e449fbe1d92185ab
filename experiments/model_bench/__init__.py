"""The model benchmarks: what the train step (and ``train.generate``) costs, and where it goes.

Each is a script, run from the repository root as ``python experiments/model_bench/<name>.py``,
writing to ``experiments/results/``:

* ``bench_model``    each preset's train step: params, FLOPs, compile and step time, memory,
  the sweep strategies, and the PyTorch peer's step (``model_bench.{json,md}``);
* ``torch_peer``     the PyTorch peer of the train step, which ``bench_model``, ``step_parts``
  and ``tests/test_torch_peer.py`` import (the ``bench-torch`` extra);
* ``step_variants``  the step as shipped against variants that undo one of its choices;
* ``step_parts``     whole networks, JAX against the PyTorch peer, side by side;
* ``conv_layers``    every convolution alone, XLA:CPU against PyTorch's oneDNN;
* ``profile_step``   XLA:CPU's thunk profile of the step, by layer;
* ``harness``        what they share (the synthetic batch, compiling and timing a step, the
  sweep strategies, the results folder); ``experiments/gpu_check.py`` uses it too.

The scripts import ``harness`` and ``torch_peer`` as ``model_bench.<name>``, with
``experiments/`` on the path; no script imports another that imports it back.
Not part of the installed package: these files live in the repository checkout only.
"""
