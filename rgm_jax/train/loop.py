"""The training run: data in, checkpoints, metrics and figures out. All side effects live here;
the step itself is ``train.guarded_step_jit``.

A run directory ``RUN`` holds ``config.json`` (the resolved run, model, hyperparameters and
data), ``metrics.jsonl`` (one line a step, ``{"step", "kind": "train", ...}``, and one line an
evaluation, ``"kind": "eval"``), ``checkpoints/<step>/`` (orbax) and ``figures/step_*.png``.
Batch i of a run depends only on (data, seed, batch size, i), and a restored state equals the
saved one bit for bit, so a resumed run repeats the uninterrupted run's steps exactly.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rgm_jax import data as data_lib
from rgm_jax.io_utils import to_json, write_json_atomic
from rgm_jax.train.checkpoint import Checkpoints
from rgm_jax.train.config import HYPER_PRESETS, Hyper, ModelConfig
from rgm_jax.train.config import PRESETS as MODEL_PRESETS
from rgm_jax.train.step import (
    GUARDED,
    STEP_COMPILER_OPTIONS,
    TrainState,
    generate,
    generate_jit,
    guarded_step_jit,
    init_state,
    recompute_stats,
)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    steps: int = 200
    batch_size: int = 8
    seed: int = 0
    save_every: int = 100
    keep: int = 3  # checkpoints kept (the last few)
    eval_every: int = 50
    figure_every: int = 100
    eval_problems: int = 64  # held-out problems of the training families, fixed for the run
    disk_radius: float = 2.0  # start / goal disks of the state image, model cells
    augment: bool = False  # the 8 symmetries of the square, drawn per problem and epoch

    def __post_init__(self):
        for f in ("steps", "batch_size", "save_every", "keep", "eval_every", "figure_every",
                  "eval_problems"):
            v = getattr(self, f)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"RunConfig.{f}={v!r}: must be a positive int")
        if not self.disk_radius > 0:
            raise ValueError(f"RunConfig.disk_radius={self.disk_radius!r}: must be > 0")


# What ``rgm-jax train --preset`` starts from; every field can be overridden.
RUN_PRESETS = {
    "tiny": RunConfig(steps=20, batch_size=4, save_every=10, eval_every=10, figure_every=10,
                      eval_problems=8, disk_radius=1.5),
    # sized for an hour of a 2-core CPU (docs/config.md has the step time)
    "small": RunConfig(steps=5000, batch_size=8, save_every=250, eval_every=250,
                       figure_every=500),
    "paper": RunConfig(steps=50_000, batch_size=32, save_every=1000, eval_every=1000,
                       figure_every=2000),
}


class NonFiniteLoss(RuntimeError):
    """A loss or gradient norm became NaN or inf; the message names the step and the loss."""


def _coerce(name: str, old, v):
    """``v`` as the type of the field's current value ``old`` (None: anything)."""
    if isinstance(old, tuple) and isinstance(v, list):
        return tuple(v)
    ok = (old is None or isinstance(old, tuple) and isinstance(v, tuple)
          or isinstance(old, bool) and isinstance(v, bool)
          or not isinstance(old, bool) and isinstance(old, int) and type(v) is int
          or isinstance(old, float) and type(v) in (int, float)
          or isinstance(old, str) and isinstance(v, str))
    if not ok:
        raise ValueError(f"--set {name}={json.dumps(v)}: expected a {type(old).__name__} "
                         f"like the default {old!r}")
    return float(v) if isinstance(old, float) else v


def resolve_config(preset: str, sets: list[tuple[str, object]], **run_over):
    """The preset's (RunConfig, ModelConfig, Hyper) with ``--set NAME=VALUE`` applied to
    whichever of the three has a field NAME, then the explicit run flags."""
    parts = {"run": RUN_PRESETS[preset], "model": MODEL_PRESETS[preset],
             "hyper": HYPER_PRESETS[preset]}
    for k, v in sets:
        owner = [n for n, c in parts.items() if k in {f.name for f in dataclasses.fields(c)}]
        if not owner:
            raise ValueError(f"--set {k}=...: no run, model or hyperparameter field {k!r}")
        c = parts[owner[0]]
        parts[owner[0]] = dataclasses.replace(c, **{k: _coerce(k, getattr(c, k), v)})
    run = dataclasses.replace(parts["run"], **{k: v for k, v in run_over.items() if v is not None})
    return run, parts["model"], parts["hyper"]


def check_data(d: dict, model: ModelConfig, data_dir) -> None:
    """Raise ValueError when the dataset cannot feed ``model`` (resolution, array ranks)."""
    h, m = d["heuristic"], d["maps_model"]
    if h.dtype != np.uint8 or m.dtype != np.bool_:
        raise ValueError(f"{data_dir}: expected heuristic uint8 (0..255) and maps_model bool, "
                         f"got {h.dtype} and {m.dtype}: not a dataset of rgm-jax data build")
    if h.ndim != 3 or m.ndim != 3 or h.shape[1:] != m.shape[1:] or h.shape[1] != h.shape[2]:
        raise ValueError(f"{data_dir}: expected heuristic and maps_model [P, s, s], got "
                         f"{h.shape} and {m.shape}")
    if h.shape[1] != model.size:
        raise ValueError(
            f"{data_dir}: the dataset is at model resolution {h.shape[1]} x {h.shape[1]}, but "
            f"the model config {model.name!r} takes {model.size} x {model.size} inputs; build "
            f"a dataset with a matching preset or choose another --preset")


def _eval_fn(state: TrainState, batch: dict, key: jax.Array) -> dict:
    """Scores of the T outputs on a fixed held-out batch, eval-mode BatchNorm: per step t,
    pixel BCE, IoU of (h > 0.5) with (ground truth > 0.5), recall of the ground truth, and the
    share of the heuristic's mass on obstacles (the safety the paper's D1 judges)."""
    h = generate(state, batch["map"], batch["state"], key)  # [T, B, s, s, 1]
    gt, occ = batch["heuristic"][None] > 0.5, batch["map"][None] > 0.5
    p = jnp.clip(h, 1e-6, 1 - 1e-6)
    y = batch["heuristic"][None]
    bce = -(y * jnp.log(p) + (1 - y) * jnp.log(1 - p)).mean(axis=(1, 2, 3, 4))
    pos = h > 0.5
    ax = (2, 3, 4)
    inter, union = (pos & gt).sum(ax), (pos | gt).sum(ax)
    iou = (inter / jnp.maximum(union, 1)).mean(1)
    recall = (inter / jnp.maximum(gt.sum(ax), 1)).mean(1)
    on_obst = ((h * occ).sum(ax) / jnp.maximum(h.sum(ax), 1e-6)).mean(1)
    return dict(bce_t=bce, iou_t=iou, recall_t=recall, on_obstacles_t=on_obst)


_eval_jit = jax.jit(_eval_fn, compiler_options=STEP_COMPILER_OPTIONS)  # generate_jit's


def _held_out(d: dict, n: int, radius: float) -> dict:
    """The first ``n`` problems of a fixed shuffle of ``d``, as one batch (numpy)."""
    n = min(n, len(d["start"]))
    return next(data_lib.batches(d, jax.random.key(12345), n, disk_radius=radius))


def _resolved(run: RunConfig, model: ModelConfig, hyper: Hyper, ds: data_lib.Dataset) -> dict:
    return dict(
        run=dataclasses.asdict(run),
        model=model.to_json(),
        hyper={k: float(v) for k, v in dataclasses.asdict(hyper).items()},
        data=dict(dir=str(ds.root.absolute()), name=ds.name, seed=ds.seed,
                  resolution=dict(plan=ds.plan_res, model=ds.model_res)),
    )


# Run fields a resume may change: they decide how long the run goes on and what it writes
# down, never what a step computes.
RESUMABLE = ("steps", "save_every", "keep", "eval_every", "figure_every")


def _check_same_run(old: dict, new: dict, path: Path) -> None:
    """A resumed run must be the run that was started (only ``RESUMABLE`` fields may change).
    A field the run's config lacks was added since it started: it ran with its default."""
    added = {"model": ModelConfig().to_json(),
             "hyper": {f.name: f.default for f in dataclasses.fields(Hyper)}}
    diff = []
    for sec in ("run", "model", "hyper", "data"):
        for k in sorted(set(old.get(sec, {})) | set(new[sec])):
            if sec == "run" and k in RESUMABLE:
                continue
            a, b = old.get(sec, {}).get(k, added.get(sec, {}).get(k)), new[sec].get(k)
            if a != b and not (isinstance(a, float) and isinstance(b, float)
                               and np.float32(a) == np.float32(b)):
                diff.append(f"{sec}.{k}: {a!r} in the run, {b!r} now")
    if diff:
        raise ValueError(f"{path}: --resume with other settings than the run was started with ("
                         + "; ".join(diff) + "); start a new --out instead")


def _truncate_metrics(path: Path, step: int) -> None:
    """Drop the lines a killed run logged after its last checkpoint (atomically), and a last
    line the kill tore in half."""
    if not path.exists():
        return
    keep = []
    for ln in path.read_text().splitlines():
        try:
            if json.loads(ln)["step"] <= step:
                keep.append(ln)
        except json.JSONDecodeError:  # only ever the last line: a write cut short
            continue
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write("".join(ln + "\n" for ln in keep))
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def _record(step: int, kind: str, m: dict) -> dict:
    rec = {"step": step, "kind": kind}
    for k, v in m.items():
        v = np.asarray(v, np.float64)
        rec[k] = to_json(v if v.ndim == 0 else v.ravel())
    return rec


def _save_figure(path: Path, state: TrainState, ev: dict, key, step: int) -> None:
    from rgm_jax import viz

    n = min(4, ev["map"].shape[0])
    h = np.asarray(generate_jit(state, ev["map"][:n], ev["state"][:n], key))[..., 0]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    viz.save_recurrent_figure(tmp, ev["map"][:n, ..., 0], ev["state"][:n], h,
                              ev["heuristic"][:n, ..., 0], title=f"step {step}")
    os.replace(tmp, path)


def fit(run: RunConfig, model: ModelConfig, hyper: Hyper, data_dir, out, *,
        resume: bool = False, progress: bool = True, devices: int = 1) -> dict:
    """Train ``model`` on the train split of ``data_dir`` for ``run.steps`` steps into ``out``.
    ``devices > 1``: data-parallel over that many devices (``distributed.sharded_step``; the
    batch size must divide by it), the same steps to float tolerance.

    Returns ``{"state", "step", "metrics" (last train record), "eval" (last eval record),
    "samples_per_s"}``. Raises ValueError for a dataset or a resume that does not match,
    ``NonFiniteLoss`` (after saving the last good state) when a loss is NaN or inf.
    """
    from tqdm import tqdm

    out = Path(out)
    ds = data_lib.open(data_dir)
    d_train = ds.load("train")
    check_data(d_train, model, data_dir)
    # The monitor watches the validation split; a dataset without one (small_v1) falls back to
    # its test split, then to training problems. config.json records which (``monitor_split``).
    monitor_split = next((s for s in ("val", "test") if s in ds.splits), "train")
    try:
        d_eval = ds.load(monitor_split, families=ds.train_families)
    except ValueError:  # no held-out problems of the training families: watch training ones
        d_eval, monitor_split = d_train, "train"
    if run.batch_size > len(d_train["start"]):
        raise ValueError(f"batch_size={run.batch_size} exceeds the {len(d_train['start'])} "
                         f"training problems in {data_dir}")

    if run.batch_size % devices:
        raise ValueError(f"batch_size={run.batch_size} does not divide over devices={devices}")
    resolved = _resolved(run, model, hyper, ds)
    cfg_path = out / "config.json"
    if cfg_path.exists():
        if not resume:
            raise ValueError(f"{out}: already holds a run; pass --resume to continue it or "
                             "choose a new --out")
        _check_same_run(json.loads(cfg_path.read_text()), resolved, out)
    elif resume:
        raise FileNotFoundError(f"{cfg_path}: no run to resume here")
    write_json_atomic(cfg_path, resolved)

    k_init, k_data, k_eval = jax.random.split(jax.random.key(run.seed), 3)
    ck = Checkpoints(out / "checkpoints", keep=run.keep)
    if resume and ck.latest_step() is not None:
        state, _ = ck.restore()
    else:
        state = init_state(k_init, model, hyper)
    start = int(state.step)
    step_fn, place = guarded_step_jit, lambda b: b
    if devices > 1:
        from rgm_jax.train import distributed

        mesh = distributed.data_mesh(devices)
        step_fn = distributed.sharded_step(mesh)
        state, _ = distributed.put(state, None, mesh)
        place = lambda b: distributed.put(None, b, mesh)[1]  # noqa: E731
    metrics_path = out / "metrics.jsonl"
    _truncate_metrics(metrics_path, start)
    ev = _held_out(d_eval, run.eval_problems, run.disk_radius)
    it = data_lib.batches(d_train, k_data, run.batch_size, disk_radius=run.disk_radius,
                          start=start, augment=run.augment)
    bar = tqdm(total=run.steps, initial=start, desc=f"train {model.name}", disable=not progress)
    last, last_eval, rate = {}, {}, float("nan")
    n_timed, t_timed = 0, 0.0
    try:
        with open(metrics_path, "a") as log:
            for step in range(start + 1, run.steps + 1):
                batch = place(next(it))
                t0 = time.perf_counter()
                state, m = step_fn(state, batch)
                m = jax.device_get(m)
                # Samples/s of the steps alone, after this process's first (the compile).
                if step > start + 1:
                    n_timed, t_timed = n_timed + 1, t_timed + time.perf_counter() - t0
                    rate = n_timed * run.batch_size / t_timed
                if not m["finite"].all():
                    bad = [k for k, f in zip(GUARDED, m["finite"], strict=True) if not f]
                    where = ck.save(state, run=resolved["run"])
                    raise NonFiniteLoss(
                        f"step {step}: {bad[0]} = {float(m[bad[0]])} (not finite; also "
                        f"{bad[1:] or 'nothing else'}); saved the last good state (step "
                        f"{int(state.step)}) to {where}")
                last = _record(step, "train", {k: v for k, v in m.items() if k != "finite"})
                log.write(json.dumps(last) + "\n")
                if step % run.eval_every == 0 or step == run.steps:
                    last_eval = _record(step, "eval", _eval_jit(state, ev, k_eval)) | dict(
                        split=monitor_split)
                    log.write(json.dumps(last_eval) + "\n")
                log.flush()
                if step % run.figure_every == 0 or step == run.steps:
                    _save_figure(out / "figures" / f"step_{step:06d}.png", state, ev, k_eval,
                                 step)
                if step % run.save_every == 0 or step == run.steps:
                    ck.save(state, run=resolved["run"])
                bar.update(1)
                bar.set_postfix(g=f"{m['g_loss']:.3f}", d1=f"{m['d1_loss']:.3f}",
                                d2=f"{m['d2_loss']:.3f}", px=f"{m['pixel']:.3f}",
                                sps=f"{rate:.1f}")
    except KeyboardInterrupt:
        try:
            saved = f"saved {ck.save(state, run=resolved['run'])}"
        except RuntimeError:  # interrupted inside a step: its input buffers were donated
            saved = f"the last checkpoint is step {ck.latest_step()}"
        raise KeyboardInterrupt(f"interrupted at step {start + bar.n - bar.initial}; {saved}; "
                                "continue with --resume") from None
    finally:
        bar.close()
        ck.close()
    return dict(state=state, step=int(state.step), metrics=last, eval=last_eval,
                samples_per_s=rate)


def recomputed_stats(run_dir, batches: int):
    """An ``export`` transform: G's BatchNorm statistics recomputed at the exported params
    (``train.recompute_stats``) over ``batches`` training batches of the run's dataset, batch
    size and disk radius (a fixed draw, key 0 of the run's data stream). The running averages
    of training lag behind params that moved every step; eval mode with them lost IoU
    against train mode (docs/model.md, "Per-step statistics")."""
    cfg = json.loads((Path(run_dir) / "config.json").read_text())
    run = cfg["run"]

    def transform(state: TrainState):
        d = data_lib.load(cfg["data"]["dir"], "train")
        it = data_lib.batches(d, jax.random.key(0), run["batch_size"],
                              disk_radius=run["disk_radius"])
        stacked = jax.tree.map(lambda *x: np.stack(x), *[next(it) for _ in range(batches)])
        state = recompute_stats(state, stacked, jax.random.key(1))
        return state, dict(recomputed_stats=dict(batches=batches,
                                                 batch_size=run["batch_size"]))

    return transform
