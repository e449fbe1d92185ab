"""The evaluation suite: problem sets per family (the dataset's test split, and MPD), grouped
into ``seen`` (the training families), ``unseen`` (the others) and ``mpd``, each evaluated with
``evaluate.evaluate_problems`` and summarised into one JSON-ready dict (``eval.json``).

MPD maps (32 x 32, Neural A*'s) are upsampled x2 (each cell becomes 2 x 2, coordinates
doubled) so the model and the planner see them at the size of this project's maps; their
oracle is the near-optimal corridor (eps 0.05) since they carry no rrt50 ground truth.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import numpy as np

from rgm_jax import data, evaluate, ground_truth, mapio, problems, stats


def dataset_sets(data_dir, per_family: int, split: str = "test") -> dict[str, dict]:
    """family -> {occ [B, H, W] (planning resolution), start, goal [B, 2], oracle [B, s, s],
    group}: ``per_family`` problems of each family from ``split`` (the final evaluation reads
    "test"; choices are made on "val"), spread over its maps (the first problem of every map,
    then the second, ...), so a small set still sees many maps."""
    man = json.loads((Path(data_dir) / "manifest.json").read_text())
    seen = set(man["config"]["split"]["train"])
    fams = sorted({s["family"] for s in man["shards"] if s["split"] == split})
    if not fams:
        raise ValueError(f"{data_dir}: no {split!r} split in this dataset")
    out = {}
    for fam in fams:
        d = data.load(data_dir, split, families=(fam,))
        files = [s for s in man["shards"] if s["split"] == split and s["family"] == fam]
        maps_, ids = zip(*(_plan_maps(Path(data_dir) / s["file"]) for s in files), strict=True)
        offsets = np.cumsum([0] + [len(m) for m in maps_[:-1]])
        map_id = np.concatenate([i + o for i, o in zip(ids, offsets, strict=True)])
        idx = spread_over_maps(map_id, per_family)
        occ = np.concatenate(maps_)[map_id[idx]]
        out[fam] = dict(occ=occ, start=d["start"][idx].astype(np.float64),
                        goal=d["goal"][idx].astype(np.float64),
                        oracle=d["heuristic"][idx].astype(np.float32) / 255,
                        group="seen" if fam in seen else "unseen")
    return out


def _plan_maps(shard: Path) -> tuple[np.ndarray, np.ndarray]:
    """A shard's maps ``[M, H, W]`` and each problem's map ``[P]``."""
    with np.load(shard) as z:
        return z["maps"], z["map_index"]


def spread_over_maps(map_id_P: np.ndarray, n: int) -> np.ndarray:
    """The indices of ``n`` problems, round robin over their maps: every map's first problem
    (in order), then every map's second, and so on."""
    map_id_P = np.asarray(map_id_P)
    rank = np.zeros(len(map_id_P), int)
    for m in np.unique(map_id_P):
        rank[map_id_P == m] = np.arange((map_id_P == m).sum())
    return np.lexsort((np.arange(len(map_id_P)), rank))[:n]


def mpd_sets(mpd_dir, per_family: int, key: jax.Array, model_size: int = 64,
             gt: ground_truth.GroundTruthConfig | None = None) -> dict[str, dict]:
    """``mpd/<name>`` -> the same fields, from the test split of every MPD file in
    ``mpd_dir``: a random sample of ``per_family`` maps with no layout twice (MPD files repeat
    layouts), starts drawn as Neural A* draws them (``problems.mpd_problems``). The oracle is
    built as for the dataset groups, by ``gt`` (pass the dataset's ground-truth config;
    default: the corridor at eps 0.1, the dataset builds' default)."""
    gt = gt or ground_truth.GroundTruthConfig(method="corridor")
    out = {}
    for f in sorted(Path(mpd_dir).glob("*.npz")):
        k_pick, k_prob, k_gt = jax.random.split(jax.random.fold_in(key, len(out)), 3)
        occ_all = mapio.load_mpd(f, "test")
        goals_all = mapio.load_mpd_goals(f, "test")
        order = np.asarray(jax.random.permutation(k_pick, len(occ_all)))
        seen, pick = set(), []
        for i in order:
            h = data.layout_hash(occ_all[i])
            if h not in seen:
                seen.add(h)
                pick.append(int(i))
            if len(pick) == per_family:
                break
        occ, goals = occ_all[pick], goals_all[pick]
        s, g = problems.mpd_problems(occ, goals, k_prob)
        k = max(1, model_size // occ.shape[-1])
        occ = occ.repeat(k, axis=1).repeat(k, axis=2)
        s, g = s * k, g * k
        mask, _ = ground_truth.compute(occ, s, g, k_gt, gt)
        out[f"mpd/{f.stem}"] = dict(occ=occ, start=s, goal=g, group="mpd",
                                    oracle=ground_truth.to_model_res(mask, model_size))
    return out


def folder_sets(maps_dir, model_size: int, eps: float = 0.1) -> dict[str, dict]:
    """The same fields from any folder of maps: ``maps_dir/problems.json`` lists problems
    ``{"map": "name.npy" | ".png" | ".map", "start": [x, y], "goal": [x, y]}`` (an
    ``"optimal_cost"`` may be given; otherwise the exact optimum is computed). One set per map
    size (a set is one batch), all in the group named after the folder; the oracle is the
    near-optimal corridor (``eps``), resampled to the model's size, as no ground truth comes
    with the maps. Bad entries are refused with their index and what is wrong."""
    root = Path(maps_dir)
    pj = root / "problems.json"
    if not pj.is_file():
        raise FileNotFoundError(f"{pj}: no problems.json (a list of {{\"map\", \"start\", "
                                "\"goal\"}} entries)")
    try:
        entries = json.loads(pj.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{pj}: not JSON ({e})") from None
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{pj}: must be a non-empty list of problems")
    cache, rows = {}, []
    for i, e in enumerate(entries):
        where = f"{pj} entry {i}"
        if not isinstance(e, dict) or not {"map", "start", "goal"} <= set(e):
            raise ValueError(f"{where}: needs \"map\", \"start\" and \"goal\", got {e!r}")
        if e["map"] not in cache:
            occ = mapio.load_map(root / e["map"])
            if occ.shape[0] != occ.shape[1]:
                raise ValueError(f"{where}: {e['map']} is {occ.shape[0]} x {occ.shape[1]}; "
                                 "the evaluation takes square maps")
            cache[e["map"]] = occ
        occ = cache[e["map"]]
        try:
            st, gl = problems.make_problem(occ, e["start"], e["goal"])
        except ValueError as err:
            raise ValueError(f"{where} ({e['map']}): {err}") from None
        opt = e.get("optimal_cost")
        if opt is not None and not (isinstance(opt, int | float) and opt > 0):
            raise ValueError(f"{where}: optimal_cost must be a positive number, got {opt!r}")
        rows.append((i, occ, st, gl, np.nan if opt is None else float(opt)))
    out = {}
    sizes = sorted({r[1].shape for r in rows})
    for shape in sizes:
        sel = [r for r in rows if r[1].shape == shape]
        occ = np.stack([r[1] for r in sel])
        st, gl = np.stack([r[2] for r in sel]), np.stack([r[3] for r in sel])
        opt = np.array([r[4] for r in sel])
        missing = np.isnan(opt)
        if missing.any():
            opt[missing] = evaluate.optimal_costs(occ[missing], st[missing], gl[missing])
        if not np.isfinite(opt).all():
            bad = sel[int(np.flatnonzero(~np.isfinite(opt))[0])][0]
            raise ValueError(f"{pj} entry {bad}: the goal cannot be reached from the start")
        mask, _ = ground_truth.corridor(occ, st, gl, ground_truth.GroundTruthConfig(
            method="corridor", eps=eps))
        oracle = ground_truth.to_model_res(mask, model_size)
        name = root.name if len(sizes) == 1 else f"{root.name} {shape[0]}x{shape[1]}"
        out[name] = dict(occ=occ, start=st, goal=gl, oracle=oracle, opt_cost=opt,
                         group=root.name)
    return out


def _concat(results: list[dict]) -> dict:
    """Problems of several families as one set (runs concatenated along the problem axis)."""
    cat = lambda xs, ax: np.concatenate(xs, axis=ax)  # noqa: E731
    map_off = np.cumsum([0] + [int(r["map_id"].max()) + 1 for r in results[:-1]])
    out = dict(opt_cost=cat([r["opt_cost"] for r in results], 0),
               map_id=cat([r["map_id"] + o for r, o in zip(results, map_off, strict=True)], 0),
               metrics={k: cat([r["metrics"][k] for r in results], 0)
                        for k in results[0]["metrics"]},
               runs={m: {k: cat([r["runs"][m][k] for r in results], 1)
                         for k in results[0]["runs"][m]} for m in results[0]["runs"]})
    if all("ompl" in r for r in results):
        out["ompl"] = {k: cat([r["ompl"][k] for r in results], 1) for k in results[0]["ompl"]}
        offsets = np.cumsum([0] + [len(r["opt_cost"]) for r in results[:-1]])
        out["ompl_problems"] = cat([r["ompl_problems"] + o for r, o in zip(results, offsets,
                                                                          strict=True)], 0)
    if all("oracle_metrics" in r for r in results):
        out["oracle_metrics"] = {k: cat([r["oracle_metrics"][k] for r in results], 0)
                                 for k in results[0]["oracle_metrics"]}
    return out


def run(state, sets: dict[str, dict], cfg: evaluate.EvalConfig, *, disk_radius: float,
        progress: bool = True) -> tuple[dict, dict]:
    """Evaluate every set; returns (summary for eval.json, raw per-family results)."""
    from tqdm import tqdm

    key = jax.random.key(cfg.seed)
    raw = {}
    for i, (name, s) in enumerate(tqdm(sets.items(), desc="eval", disable=not progress)):
        raw[name] = evaluate.evaluate_problems(state, s["occ"], s["start"], s["goal"],
                                               jax.random.fold_in(key, i),
                                               oracle_BxSxS=s["oracle"],
                                               opt_cost_B=s.get("opt_cost"),
                                               disk_radius=disk_radius, cfg=cfg)
    k_sum = jax.random.fold_in(key, 1 << 20)
    families = {n: evaluate.summarise(r, k_sum, cfg) | {"group": sets[n]["group"]}
                for n, r in raw.items()}
    groups = {}
    for g in dict.fromkeys(s["group"] for s in sets.values()):
        members = [raw[n] for n in raw if sets[n]["group"] == g]
        if members:
            summ = evaluate.summarise(_concat(members), k_sum, cfg)
            hr = summ["methods"].get("hrrt_star", {})
            groups[g] = dict(first_solution_speedup=hr.get("first_solution_speedup"),
                             near_optimal_speedup=hr.get("near_optimal_speedup"), **summ)
            # (``summ`` carries informed_near_optimal_speedup and maps / problems / runs)
    return json_safe(dict(config=cfg.__dict__, groups=groups, families=families)), raw


def per_problem_speedups(raw: dict, budget: int,
                         methods=("hrrt_star", "hrrt_star_oracle")) -> dict:
    """set -> {"<method> first" | "<method> 5%": per-problem speedups [B]} (ratios of
    restricted means, ``stats.ratios``) for box plots."""
    out = {}
    for name, r in raw.items():
        base = r["runs"]["rrt_star"]
        out[name] = {}
        for m in methods:
            if m in r["runs"]:
                for f, label in (("first_iter", "first"), ("hit_1.05", "5%")):
                    out[name][f"{m} {label}"] = stats.ratios(base[f], r["runs"][m][f], budget)
    return out


def json_safe(x):
    """JSON has no inf: +-inf -> "inf" / "-inf" (a speedup of "inf": only the new method got
    there), nan -> None; numpy scalars -> Python, tuples -> lists."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def fmt_speedup(sp) -> str:
    if not sp or sp.get("median") is None:
        return "n/a"
    lo, hi = sp["ci95"]
    f = lambda v: v if isinstance(v, str) else f"{v:.2f}"  # noqa: E731
    return f"{f(sp['median'])} [{f(lo)}, {f(hi)}]"


def _f(v, fmt="{:.2f}") -> str:
    return "n/a" if v is None else v if isinstance(v, str) else fmt.format(v)


def markdown(summ: dict) -> str:
    """Tables of an eval summary: per group, then per family, then the OMPL check."""
    cfg = summ["config"]
    lines = [f"Seeds {cfg['seeds']} per problem and method, a budget of {cfg['iterations']} "
             f"iterations, heuristic_prob {cfg['heuristic_prob']}. Runs that miss the budget "
             "are censored there: speedup = median over problems of (RRT*'s restricted mean "
             "iterations / the method's), 95 % two-level bootstrap interval (maps, then runs); "
             "every method on the same problems. Success = share of runs within the budget. "
             "Connected: 4-connected (the planner's grid), on the heuristic's free cells. "
             "Oracle gap = the oracle's median speedup / the model's (1: the model does as well "
             "as the ground truth). The last column is the learned heuristic against the best "
             "planner that learns nothing: HRRT* + informed sampling over Informed RRT*.", ""]
    for title, rows in (("Groups", summ["groups"]), ("Families", summ["families"])):
        lines += [f"## {title}", "", "| set | maps | problems | runs | safe | connected | "
                  "safe & conn. | IoU GT / corridor | HRRT* first | HRRT* 5 % | "
                  "success 5 % RRT* / HRRT* | "
                  "oracle first | oracle 5 % | oracle gap first / 5 % | Informed RRT* 5 % | "
                  "HRRT*+inf. vs Informed 5 % |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | "
                  "--- | --- | --- | --- |"]
        for name, r in rows.items():
            h, m = r["heuristic"], r["methods"]
            sp = lambda k, f, m=m: fmt_speedup(m.get(k, {}).get(f))  # noqa: E731
            ok = lambda k, m=m: _f(m.get(k, {}).get("success_at_budget", {}).get(  # noqa: E731
                "near_optimal"))
            gap = r.get("oracle_gain_ratio", {})
            lines.append(
                f"| {name} | {r.get('maps', 'n/a')} | {r['problems']} | {r.get('runs', 'n/a')} | "
                f"{h['safe']:.2f} | {h['connected']:.2f} | "
                f"{h['safe_and_connected']:.2f} | {_f(h.get('iou'))} / "
                f"{_f(h.get('iou_corridor'))} | "
                f"{sp('hrrt_star', 'first_solution_speedup')} | "
                f"{sp('hrrt_star', 'near_optimal_speedup')} | "
                f"{ok('rrt_star')} / {ok('hrrt_star')} | "
                f"{sp('hrrt_star_oracle', 'first_solution_speedup')} | "
                f"{sp('hrrt_star_oracle', 'near_optimal_speedup')} | "
                f"{_f(gap.get('first_solution_speedup'))} / "
                f"{_f(gap.get('near_optimal_speedup'))} | "
                f"{sp('informed_rrt_star', 'near_optimal_speedup')} | "
                f"{fmt_speedup(r.get('informed_near_optimal_speedup'))} |")
        lines.append("")
    checks = {n: r["ompl_check"] for n, r in summ["groups"].items() if "ompl_check" in r}
    if checks:
        lines += ["## The RRT* baseline against OMPL's RRTstar", "",
                  "The same problems (the first few of each family), settings and budget; "
                  "ratio = median over problems of OMPL's restricted mean iterations / ours "
                  "(> 1: OMPL needs more, so our baseline is not a slow one). OMPL's iterations "
                  f"to 5 % are known to {cfg['ompl_record_every']} iterations.", "",
                  "| group | problems | runs | first iter OMPL / ours | 5 % iter OMPL / ours | "
                  "ratio first | ratio 5 % | success OMPL / ours |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for n, c in checks.items():
            lines.append(
                f"| {n} | {c['problems']} | {c['runs']} | "
                f"{_f(c['ompl_restricted_mean_first_iter'], '{:.0f}')} / "
                f"{_f(c['ours_restricted_mean_first_iter'], '{:.0f}')} | "
                f"{_f(c['ompl_restricted_mean_near_optimal_iter'], '{:.0f}')} / "
                f"{_f(c['ours_restricted_mean_near_optimal_iter'], '{:.0f}')} | "
                f"{fmt_speedup(c['first_solution_ratio'])} | "
                f"{fmt_speedup(c['near_optimal_ratio'])} | "
                f"{c['ompl_success']:.2f} / {c['ours_success']:.2f} |")
        lines.append("")
    return "\n".join(lines)
