"""Checkpoints of a ``TrainState`` with orbax-checkpoint's ``CheckpointManager``.

A checkpoint directory ``<dir>/<step>/`` holds two items: ``state`` (the TrainState's arrays,
``StandardSave``: params, batch statistics, Adam states, step, key data, hyperparameters) and
``meta`` (``JsonSave``: the ``ModelConfig`` and ``Hyper`` that rebuild the state's structure,
and whatever the caller adds, e.g. the run config). Orbax writes a step to a temporary
directory and renames it when complete, so a killed save never leaves a step that restores
half-written; saves are synchronous because the training loop donates the state's buffers to
the next step right after saving. After a save, ``<dir>/sha256/<step>.json`` records the hash
of every file of the step; a restore checks them first, so a truncated or corrupt checkpoint
is reported by path (with the other steps offered) before orbax reads a byte of it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from flax import serialization

from rgm_jax.io_utils import sha256, write_json_atomic
from rgm_jax.train.config import Hyper, ModelConfig
from rgm_jax.train.step import TrainState, init_state, optimizer

_OPT = ("g_opt", "d1_opt", "d2_opt")


class CheckpointError(ValueError):
    """A checkpoint step that cannot be restored: unreadable, truncated, or arrays that do not
    match its model config. The message names the step's path and the other steps there."""


def _to_tree(state: TrainState, optimizer: bool = True) -> dict:
    """The state as a dict of arrays (typed PRNG key as its raw uint32 data); without the
    three Adam states when ``optimizer`` is False."""
    d = serialization.to_state_dict(state.replace(key=jax.random.key_data(state.key)))
    d = {k: v for k, v in d.items() if optimizer or k not in _OPT}
    return jax.tree.map(np.asarray, d)


def _abstract_tree(config: ModelConfig, hyper: Hyper) -> tuple[TrainState, dict]:
    like = jax.eval_shape(lambda k: init_state(k, config, hyper), jax.random.key(0))
    raw = like.replace(key=jax.eval_shape(jax.random.key_data, like.key))
    return like, serialization.to_state_dict(raw)


def _from_tree(tree: dict, config: ModelConfig, hyper: Hyper) -> TrainState:
    like, _ = _abstract_tree(config, hyper)
    if _OPT[0] not in tree:  # saved without optimizer states: Adam restarts from zero moments
        adam = optimizer(hyper.as_arrays())
        tree = {**tree, **{k: serialization.to_state_dict(adam.init(tree[k[:-4] + "_params"]))
                           for k in _OPT}}
    st = serialization.from_state_dict(like, tree)
    st = jax.tree.map(jnp.asarray, st)  # device arrays, so the next step can donate them
    return st.replace(key=jax.random.wrap_key_data(st.key), config=config)


def meta_of(state: TrainState, **extra) -> dict:
    hyper = {k: float(v) for k, v in serialization.to_state_dict(state.hyper).items()}
    return dict(model=state.config.to_json(), hyper=hyper, step=int(state.step), **extra)


class Checkpoints:
    """The run's checkpoints: ``save`` keeps the last ``keep`` steps; ``restore`` the latest."""

    def __init__(self, directory: str | os.PathLike, keep: int = 3):
        opts = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=False,
                                            create=True)
        self.dir = Path(directory).absolute()
        self._mngr = ocp.CheckpointManager(self.dir, options=opts)

    def save(self, state: TrainState, optimizer: bool = True, **extra) -> Path:
        """Save ``state`` at its step (a no-op if that step is saved); ``optimizer=False``
        leaves out the Adam states (a third of the size: for shipping a trained model)."""
        step = int(state.step)
        if step not in self._mngr.all_steps():
            self._mngr.save(step, args=ocp.args.Composite(
                state=ocp.args.StandardSave(_to_tree(state, optimizer)),
                meta=ocp.args.JsonSave(meta_of(state, optimizer=optimizer, **extra))))
            write_hashes(self.dir, step)
            for old in (self.dir / "sha256").glob("*.json"):  # of steps max_to_keep removed
                if old.stem.isdigit() and not (self.dir / old.stem).is_dir():
                    old.unlink()
        return self.dir / str(step)

    def steps(self) -> list[int]:
        return sorted(self._mngr.all_steps())

    def latest_step(self) -> int | None:
        return self._mngr.latest_step()

    def restore(self, step: int | None = None) -> tuple[TrainState, dict]:
        """The state saved at ``step`` (default: the latest) and its meta dict."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{self.dir}: no checkpoint to restore")
        bad = verify_hashes(self.dir, step)
        if bad:
            raise self._broken(step, f"{bad} is missing, truncated or changed since it was "
                               "saved (its sha256 does not match)")
        try:
            meta = self._mngr.restore(step, args=ocp.args.Composite(
                meta=ocp.args.JsonRestore()))["meta"]
            config, hyper = ModelConfig.from_json(meta["model"]), Hyper(**meta["hyper"])
        except Exception as e:  # noqa: BLE001 - orbax and tensorstore raise many kinds
            raise self._broken(step, "its meta (model config) is unreadable", e) from e
        _, abstract = _abstract_tree(config, hyper)
        if not meta.get("optimizer", True):
            abstract = {k: v for k, v in abstract.items() if k not in _OPT}
        # Hyperparameters added since the checkpoint was written take their defaults.
        abstract["hyper"] = {k: abstract["hyper"][k] for k in meta["hyper"]}
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, abstract)
        try:
            tree = self._mngr.restore(step, args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract)))["state"]
        except Exception as e:  # noqa: BLE001
            raise self._broken(step, "its arrays are unreadable or truncated", e) from e
        # orbax hands back the arrays as saved, whatever shapes were asked for
        for (path, want), got in zip(jax.tree_util.tree_flatten_with_path(abstract)[0],
                                     jax.tree.leaves(tree), strict=True):
            if tuple(want.shape) != tuple(np.shape(got)):
                raise self._broken(step, "its arrays do not match its model config "
                                   f"({jax.tree_util.keystr(path)}: saved {np.shape(got)}, "
                                   f"config wants {tuple(want.shape)})")
        tree["hyper"] = serialization.to_state_dict(hyper.as_arrays()) | tree["hyper"]
        return _from_tree(tree, config, hyper), meta

    def _broken(self, step: int, what: str, e: Exception | None = None) -> CheckpointError:
        why = f" ({type(e).__name__}: {str(e).splitlines()[0][:200]})" if e else ""
        others = [s for s in self.steps() if s != step]
        offer = (f"; the other steps here, {others}, may be good: load one with step=N, or "
                 f"delete {self.dir / str(step)} and --resume from the latest of them"
                 if others else "; there is no other step here")
        return CheckpointError(f"{self.dir / str(step)}: {what}{why}{offer}")

    def close(self) -> None:
        self._mngr.close()

    def __enter__(self) -> Checkpoints:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_hashes(directory: str | os.PathLike, step: int) -> Path:
    """Record the sha256 of every file of ``directory/step`` in ``directory/sha256/step.json``."""
    d = Path(directory)
    files = sorted(f for f in (d / str(step)).rglob("*") if f.is_file())
    out = d / "sha256" / f"{step}.json"
    write_json_atomic(out, {str(f.relative_to(d / str(step))): sha256(f) for f in files})
    return out


def verify_hashes(directory: str | os.PathLike, step: int) -> str | None:
    """The first file of ``directory/step`` whose hash differs from the record (or that is
    gone), None if all match or there is no record (a checkpoint from before records)."""
    d = Path(directory)
    rec = d / "sha256" / f"{step}.json"
    if not rec.exists():
        return None
    for name, digest in json.loads(rec.read_text()).items():
        f = d / str(step) / name
        if not f.is_file() or sha256(f) != digest:
            return str(f)
    return None


def disk_radius(meta: dict) -> float:
    """The start/goal disk radius (model cells) of the state images the model was trained on,
    from the run config saved with it (2.0, the small preset's, for a checkpoint without)."""
    return float((meta.get("run") or {}).get("disk_radius", 2.0))


SAMPLING = "sampling.json"
# The fields of EvalConfig (and PlannerConfig) a model's sampling rule may set: how HRRT*
# samples this model's heuristic, chosen for it on validation.
SAMPLING_FIELDS = {"heuristic_prob": (int, float), "fallback_after": (int, type(None)),
                   "heuristic_mode": (str,)}


def sampling_rule(path: str | os.PathLike) -> dict:
    """The sampling rule shipped beside a checkpoint (``<path>/sampling.json``: some of
    ``SAMPLING_FIELDS``, plus a ``"source"`` saying where it was chosen), as config fields;
    {} where there is none. Raises ValueError naming the file for an unknown field or a value
    of the wrong type."""
    f = Path(path) / SAMPLING
    if not f.is_file():
        return {}
    try:
        rule = json.loads(f.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{f}: not JSON ({e})") from e
    if not isinstance(rule, dict):
        raise ValueError(f"{f}: expected an object of {sorted(SAMPLING_FIELDS)}")
    rule.pop("source", None)
    for k, v in rule.items():
        if k not in SAMPLING_FIELDS:
            raise ValueError(f"{f}: unknown field {k!r}; a rule sets {sorted(SAMPLING_FIELDS)}")
        if isinstance(v, bool) or not isinstance(v, SAMPLING_FIELDS[k]):
            raise ValueError(f"{f}: {k}={v!r} is not a {SAMPLING_FIELDS[k][0].__name__}")
    return rule


def load(path: str | os.PathLike, step: int | None = None) -> tuple[TrainState, dict]:
    """A trained state from a run directory (``RUN`` or ``RUN/checkpoints``) or a checkpoint
    directory such as ``checkpoints/small``: ``(state, meta)``; ``state.config`` and
    ``state.hyper`` are as trained."""
    p = Path(path)
    for d in (p / "checkpoints", p):
        if d.is_dir() and any(c.name.isdigit() for c in d.iterdir()):
            with Checkpoints(d) as ck:
                return ck.restore(step)
    raise FileNotFoundError(f"{path}: no orbax checkpoint steps here or under checkpoints/")


def load_spec(spec: str) -> tuple[TrainState, dict]:
    """``load`` from ``DIR`` (its latest step) or ``DIR@STEP`` (that step), as the experiment
    scripts take their ``--checkpoint``."""
    path, at, step = str(spec).rpartition("@") if "@" in str(spec) else (str(spec), "", "")
    if at and not step.isdigit():
        raise ValueError(f"{spec}: expected DIR or DIR@STEP with STEP an integer")
    return load(path, int(step) if at else None)


def export(run_dir: str | os.PathLike, dest: str | os.PathLike, step: int | None = None,
           transform=None, **extra) -> Path:
    """Ship a run's model: its checkpoint at ``step`` (default: the latest) without the Adam
    states into ``dest/<step>/``, and the run's ``config.json`` and ``metrics.jsonl`` beside
    it. ``transform(state) -> (state, meta_extra)``, when given, changes the state on its way
    (e.g. ``train.loop.recomputed_stats``) and says how in the meta. ``dest`` must not exist
    yet (nothing is overwritten). Returns ``dest``."""
    import shutil

    run_dir, dest = Path(run_dir), Path(dest)
    if dest.exists():
        raise FileExistsError(f"{dest}: already exists; export into a new directory")
    state, meta = load(run_dir, step)
    if transform is not None:
        state, more = transform(state)
        extra = {**extra, **more}
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    with Checkpoints(tmp) as ck:
        ck.save(state, optimizer=False, run=meta.get("run"), **extra)
    for f in ("config.json", "metrics.jsonl"):
        if (run_dir / f).exists():
            shutil.copy2(run_dir / f, tmp / f)
    os.replace(tmp, dest)
    return dest
