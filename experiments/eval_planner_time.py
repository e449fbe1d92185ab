"""The evaluation's planner time, this checkout against an earlier revision, on the same runs.

    python experiments/eval_planner_time.py --data data/small_v2_corridor --old 31de06e

The planning runs of ``rgm-jax eval`` (``evaluate.planning_runs``: its five methods, 2 seeds,
6000 iterations, ``heuristic_prob`` 0.45, the same keys) on the validation split of every
family, once with the package of ``--old`` (a git worktree of that revision, in a process of
its own) and once with this checkout's, one after the other in each round. Both plan on the same
inputs, written once: the problems, their exact optima, the dataset's ground truth (the oracle)
and the shipped model's heuristics. Reported per method: planner seconds (compilation left out),
the iterations the runs made, and whether the first-path, 5 % and 10 % iterations of every run
are identical in both. Writes ``experiments/results/eval_planner_time.{json,md}``.

Decision rule, fixed before the run: the goal (issue 34) is met when the new total planner time
is at most a third of the old, in every round, with every first-path and 5 % iteration the same.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("rrt_star", "hrrt_star", "hrrt_star_oracle", "informed_rrt_star",
           "hrrt_star_informed")


def write_inputs(data: str, per_family: int, checkpoint: str, out: Path) -> dict:
    """The validation problems of every family with optima, oracle and the model's output."""
    import jax

    from rgm_jax import encodings, evaluate
    from rgm_jax.evaluate import suite as eval_suite
    from rgm_jax.train import checkpoint as ckpt
    from rgm_jax.train import infer

    state, meta = ckpt.load(checkpoint)
    sets = eval_suite.dataset_sets(data, per_family, "val")
    s = state.config.size
    arrays, fams = {}, []
    for fam, ps in sets.items():
        occ = np.asarray(ps.occ, bool)
        scale = s / occ.shape[-1]
        h = infer.predict(state, encodings.model_maps(occ, s), ps.start * scale, ps.goal * scale,
                          jax.random.key(0), disk_radius=ckpt.disk_radius(meta))[-1]
        arrays |= {f"{fam}/occ": occ, f"{fam}/start": ps.start, f"{fam}/goal": ps.goal,
                   f"{fam}/oracle": ps.oracle, f"{fam}/model": h,
                   f"{fam}/opt": evaluate.optimal_costs(occ, ps.start, ps.goal)}
        fams.append(fam)
    np.savez(out, **arrays)
    return dict(families=fams, problems={f: int(len(arrays[f"{f}/occ"])) for f in fams})


def worker(inputs: str, out: str, full_runs: bool = False) -> None:
    """Every method on every family with the ``rgm_jax`` on ``sys.path``; writes JSON.
    ``full_runs``: runs make the whole budget (new code only: the prefix change alone)."""
    from rgm_jax.machine import split_cpu_into_devices

    split_cpu_into_devices()
    import dataclasses

    import jax

    from rgm_jax import evaluate

    fields = {f.name for f in dataclasses.fields(evaluate.EvalConfig)}
    cfg = evaluate.EvalConfig(seeds=2, iterations=6000)  # the evaluation's own settings
    if full_runs:
        cfg = dataclasses.replace(cfg, stop_at_target=None)
    z = np.load(inputs)
    fams = sorted({k.split("/")[0] for k in z.files})
    res = {}
    for name in METHODS:
        alg, which = evaluate.METHODS[name]
        row = dict(seconds=0.0, iterations=0, runs=0, first={}, near={}, within_10={})
        for fam in fams:
            g = lambda k, fam=fam: z[f"{fam}/{k}"]  # noqa: E731
            heur = None if which is None else g(which).astype(np.float32)
            r = evaluate.planning_runs(g("occ"), g("start"), g("goal"), heur, g("opt"), alg,
                                       cfg, jax.random.key(0))
            made = (r.iters_run if getattr(r, "iters_run", None) is not None
                    else np.full(r.first_iter.shape, cfg.iterations))
            row["seconds"] += float(r.iter_s[0] * np.sum(-(-made // 100) * 100))
            row["iterations"] += int(made.sum())
            row["runs"] += int(made.size)
            for k, v in (("first", r.first_iter), ("near", r.near_optimal),
                         ("within_10", r.hit_at(1.1))):
                row[k][fam] = np.where(np.isfinite(v), v, -1).astype(int).tolist()
        res[name] = row
        print(name, f"{row['seconds']:.1f} s", flush=True)
    Path(out).write_text(json.dumps(dict(stops="stop_at_target" in fields, methods=res)))


def run_worker(pkg_root: Path, inputs: Path, out: Path, full_runs: bool = False) -> dict:
    env = dict(os.environ, PYTHONPATH=str(pkg_root))
    subprocess.run([sys.executable, __file__, "--worker", str(inputs), str(out)]
                   + (["--full-runs"] if full_runs else []), env=env, check=True, cwd=pkg_root)
    return json.loads(out.read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/small_v2_corridor")
    ap.add_argument("--old", default="31de06e", help="the revision to compare against")
    ap.add_argument("--checkpoint", default=str(ROOT / "checkpoints" / "small"))
    ap.add_argument("--per-family", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results"))
    ap.add_argument("--full-runs", action="store_true",
                    help="also this checkout with runs to the whole budget (what the buffer "
                    "prefixes alone gave); with --worker: that mode")
    ap.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return worker(*a.worker, full_runs=a.full_runs)

    tmp = Path(tempfile.mkdtemp(prefix="eval_planner_time_"))
    old_tree = tmp / "old"
    subprocess.run(["git", "worktree", "add", "--detach", str(old_tree), a.old], cwd=ROOT,
                   check=True, capture_output=True)
    try:
        inputs = tmp / "inputs.npz"
        meta = write_inputs(a.data, a.per_family, a.checkpoint, inputs)
        rounds = []
        for k in range(a.rounds):
            old = run_worker(old_tree, inputs, tmp / f"old_{k}.json")
            new = run_worker(ROOT, inputs, tmp / f"new_{k}.json")
            full = (run_worker(ROOT, inputs, tmp / f"full_{k}.json", True) if a.full_runs
                    else None)
            rounds.append(dict(old=old, new=new, full=full))
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(old_tree)], cwd=ROOT,
                       check=False)
    from rgm_jax import machine

    m = machine.describe()
    summ = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                machine=f"{m['cpu_model']}, {m['cpu_affinity']} cores, jax {m['jax_version']}",
                old=a.old,
                new=subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                   capture_output=True, text=True).stdout.strip(),
                data=a.data, split="val", per_family=a.per_family, seeds=2, iterations=6000,
                **meta, rounds=[summarise(r["old"], r["new"], r["full"]) for r in rounds])
    out = Path(a.out)
    (out / "eval_planner_time.json").write_text(json.dumps(summ, indent=1) + "\n")
    (out / "eval_planner_time.md").write_text(markdown(summ))
    print(markdown(summ))


def summarise(old: dict, new: dict, full: dict | None = None) -> dict:
    rows = {}
    for m in METHODS:
        o, n = old["methods"][m], new["methods"][m]
        rows[m] = dict(old_s=o["seconds"], new_s=n["seconds"], ratio=n["seconds"] / o["seconds"],
                       old_iterations=o["iterations"], new_iterations=n["iterations"],
                       runs=n["runs"],
                       **{f"same_{k}": o[k] == n[k] for k in ("first", "near", "within_10")})
        if full is not None:
            f = full["methods"][m]
            rows[m] |= dict(full_runs_s=f["seconds"], full_runs_ratio=f["seconds"] / o["seconds"],
                            full_runs_same=all(o[k] == f[k] for k in ("first", "near",
                                                                       "within_10")))
    tot_o = sum(r["old_s"] for r in rows.values())
    tot_n = sum(r["new_s"] for r in rows.values())
    out = dict(methods=rows, old_s=tot_o, new_s=tot_n, ratio=tot_n / tot_o,
               met=tot_n <= tot_o / 3 and all(r["same_first"] and r["same_near"]
                                              for r in rows.values()))
    if full is not None:
        out["full_runs_s"] = sum(r["full_runs_s"] for r in rows.values())
        out["full_runs_ratio"] = out["full_runs_s"] / tot_o
    return out


def markdown(s: dict) -> str:
    lines = [f"The evaluation's planning runs ({', '.join(METHODS)}; {s['seeds']} seeds, "
             f"{s['iterations']} iterations, heuristic_prob 0.45) on the {s['split']} split of "
             f"{s['data']}: {s['per_family']} problems a family, families "
             f"{', '.join(s['families'])} ({sum(s['problems'].values())} problems); revision "
             f"{s['old']} against {s['new']}, each in a process of its own, one after the other "
             f"({s['date']}, {s['machine']}). Planner seconds with compilation left out; same: "
             "every run's iteration identical in both.",
             ""]
    for k, r in enumerate(s["rounds"]):
        full = "full_runs_s" in r
        lines += [f"Round {k + 1}: total {r['old_s']:.1f} s -> {r['new_s']:.1f} s, "
                  f"{r['ratio']:.3f} of the old time ({1 / r['ratio']:.2f}x); goal (at most a "
                  f"third, hits identical) {'met' if r['met'] else 'not met'}."
                  + (f" This checkout with whole runs (the buffer prefixes alone): "
                     f"{r['full_runs_s']:.1f} s, {r['full_runs_ratio']:.3f} of the old."
                     if full else ""), "",
                  "| method | runs | old s | new s | new / old | iterations old / new | "
                  "same first / 5 % / 10 % |" + (" whole runs s (/ old) | same |" if full else ""),
                  "| --- | --- | --- | --- | --- | --- | --- |" + (" --- | --- |" if full else "")]
        for m, x in r["methods"].items():
            lines.append(f"| {m} | {x['runs']} | {x['old_s']:.1f} | {x['new_s']:.1f} | "
                         f"{x['ratio']:.3f} | {x['old_iterations']} / {x['new_iterations']} | "
                         f"{x['same_first']} / {x['same_near']} / {x['same_within_10']} |"
                         + (f" {x['full_runs_s']:.1f} ({x['full_runs_ratio']:.3f}) | "
                            f"{x['full_runs_same']} |" if full else ""))
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
