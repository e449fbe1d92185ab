"""The evaluation suite: problem sets per family (the dataset's test split, and MPD), grouped
into ``seen`` (the training families), ``unseen`` (the others) and ``mpd``, each evaluated with
``evaluate.evaluate_problems`` and summarised into one JSON-ready dict (``eval.json``).

MPD maps (32 x 32, Neural A*'s) are upsampled x2 (each cell becomes 2 x 2, coordinates
doubled) so the model and the planner see them at the size of this project's maps; their
oracle is the near-optimal corridor (eps 0.05) since they carry no rrt50 ground truth.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import jax
import numpy as np

from rgm_jax import data, evaluate, ground_truth, machine, mapio, problems, stats
from rgm_jax.io_utils import to_json
from rgm_jax.results import EvalSummary, ProblemSet, SetResult


def dataset_sets(data_dir, per_family: int, split: str = "test",
                 maps: tuple[int, int] | None = None) -> dict[str, ProblemSet]:
    """family -> its ``ProblemSet`` (maps at the planning resolution, the dataset's ground
    truth as the oracle, group "seen" or "unseen"): ``per_family`` problems of each family
    from ``split`` (the final evaluation reads "test"; choices are made on "val"), spread
    over its maps (the first problem of every map,
    then the second, ...), so a small set still sees many maps. ``maps=(lo, hi)`` draws
    them from the family's maps lo..hi-1 only (in the split's order): two disjoint ranges
    are two samples that share no map, a selection sample and its confirmation."""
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
        pool = np.arange(len(map_id))
        if maps is not None:
            lo, hi = maps
            if not 0 <= lo < hi <= len(np.concatenate(maps_)):
                raise ValueError(f"maps={maps}: {fam} has maps 0..{len(np.concatenate(maps_)) - 1}"
                                 f" in the {split} split of {data_dir}")
            pool = np.nonzero((map_id >= lo) & (map_id < hi))[0]
        if maps is not None and per_family > len(pool):
            raise ValueError(f"per_family={per_family}: {fam} has {len(pool)} problems in the "
                             f"{split} split of {data_dir}" + (f" on maps {maps}" if maps else ""))
        idx = pool[spread_over_maps(map_id[pool], per_family)]
        occ = np.concatenate(maps_)[map_id[idx]]
        out[fam] = ProblemSet(occ=occ, start=d["start"][idx].astype(np.float64),
                              goal=d["goal"][idx].astype(np.float64),
                              oracle=d["heuristic"][idx].astype(np.float32) / 255,
                              group="seen" if fam in seen else "unseen",
                              source=f"{data_dir} ({man['config']['name']}, "
                                     f"{man['ground_truth']}), {split} split")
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
             gt: ground_truth.GroundTruthConfig | None = None) -> dict[str, ProblemSet]:
    """``mpd/<name>`` -> a ``ProblemSet`` (group "mpd") from the test split of every MPD file in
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
        out[f"mpd/{f.stem}"] = ProblemSet(occ=occ, start=s, goal=g, group="mpd",
                                          oracle=ground_truth.to_model_res(mask, model_size),
                                          source=f"{f} (oracle {gt.method}), test split")
    return out


def folder_sets(maps_dir, model_size: int, eps: float = 0.1, *, per_map: int = 8,
                skip_bad: bool = False) -> dict[str, ProblemSet]:
    """``ProblemSet``s from any folder of maps of any shape, with its problems in either form:

    - ``maps_dir/problems.json``: ``[{"map": "name.npy" | ".png" | ".map", "start": [x, y],
      "goal": [x, y]}, ...]`` (an ``"optimal_cost"`` may be given; otherwise the exact optimum
      is computed);
    - MovingAI ``.scen`` files (``maps_dir/*.scen``, as downloaded beside their ``.map``
      files): ``per_map`` scenarios a map, spread evenly over its buckets (all when it has
      fewer); the map a scenario names is looked up under ``maps_dir`` as written, then by its
      file name. The exact optimum is computed and checked against the file's octile length,
      which bounds it from above.

    One set per map shape (a set is one batch), all in the group named after the folder; the
    oracle is the near-optimal corridor (``eps``), resampled to the model's size, as no ground
    truth comes with the maps. The model sees every map resampled to its square input (a
    non-square map stretched, start and goal scaled with it); the planner and the corridor
    work at the map's own shape. A bad entry (a map that is not there or not readable, a start
    or goal off the map or blocked, a malformed line) raises ValueError naming its file and
    entry or line; with ``skip_bad`` it is left out with a warning that names it, and the rest
    of the folder runs."""
    root = Path(maps_dir)
    pj, scens = root / "problems.json", sorted(root.glob("*.scen"))
    if pj.is_file() and scens:
        raise ValueError(f"{root}: holds problems.json and .scen files; keep one of the two")
    if not pj.is_file() and not scens:
        raise FileNotFoundError(f"{root}: no problems.json (a list of {{\"map\", \"start\", "
                                "\"goal\"}} entries) and no MovingAI .scen files")
    if not (isinstance(per_map, int) and per_map >= 1):
        raise ValueError(f"per_map={per_map!r}: must be a positive int")
    bad: list[str] = []

    def refuse(msg: str):
        if not skip_bad:
            raise ValueError(msg)
        bad.append(msg)

    # a map read once however many entries name it; a failure is kept bare, so that every
    # entry naming that map is refused under its own name
    cache: dict[Path, np.ndarray | Exception] = {}

    def load(path: Path):
        if path not in cache:
            try:
                cache[path] = mapio.load_map(path)
            except (OSError, ValueError) as e:
                cache[path] = e
        return cache[path]

    # rows: (where, map as named, its path, start, goal, optimum or nan, octile bound or nan)
    rows = []
    if pj.is_file():
        try:
            entries = json.loads(pj.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{pj}: not JSON ({e})") from None
        if not isinstance(entries, list) or not entries:
            raise ValueError(f"{pj}: must be a non-empty list of problems")
        for i, e in enumerate(entries):
            where = f"{pj} entry {i}"
            if not isinstance(e, dict) or not {"map", "start", "goal"} <= set(e):
                refuse(f"{where}: needs \"map\", \"start\" and \"goal\", got {e!r}")
                continue
            opt = e.get("optimal_cost")
            if opt is not None and not (isinstance(opt, int | float) and opt > 0):
                refuse(f"{where}: optimal_cost must be a positive number, got {opt!r}")
                continue
            rows.append((where, e["map"], root / e["map"], e["start"], e["goal"],
                         np.nan if opt is None else float(opt), np.nan))
    for f in scens:
        try:
            scs = mapio.load_scenarios(f)
        except mapio.ScenarioFormatError as e:
            refuse(str(e))
            continue
        by_map: dict[str, list] = {}
        for sc in scs:
            by_map.setdefault(sc.map, []).append(sc)
        for name, group in by_map.items():
            group = sorted(group, key=lambda sc: (sc.bucket, sc.line))
            pick = np.unique(np.round(np.linspace(0, len(group) - 1, min(per_map, len(group)))))
            path = root / name
            if not path.is_file():
                path = root / Path(name).name
            for sc in (group[int(k)] for k in pick):
                where = f"{f}:{sc.line}"
                occ = load(path)
                if not isinstance(occ, Exception):
                    try:
                        mapio.check_scenario(occ, sc, f)
                    except mapio.ScenarioFormatError as e:
                        refuse(str(e))
                        continue
                rows.append((where, name, path, list(sc.start), list(sc.goal), np.nan,
                             sc.octile_length))
    problems_ = []
    for where, name, path, st, gl, opt, octile in rows:
        occ = load(path)
        if isinstance(occ, Exception):
            refuse(f"{where} ({name}): {occ}")
            continue
        try:
            s_xy, g_xy = problems.make_problem(occ, st, gl)
        except ValueError as err:
            refuse(f"{where} ({name}): {err}")
            continue
        problems_.append((where, occ, s_xy, g_xy, opt, octile))
    if bad:
        warnings.warn(f"{len(bad)} bad entries left out (skip_bad): " + "; ".join(bad),
                      stacklevel=2)
    if not problems_:
        raise ValueError(f"{root}: no problem to evaluate")
    out = {}
    shapes = sorted({r[1].shape for r in problems_})
    for shape in shapes:
        sel = [r for r in problems_ if r[1].shape == shape]
        occ = np.stack([r[1] for r in sel])
        st, gl = np.stack([r[2] for r in sel]), np.stack([r[3] for r in sel])
        opt, octile = np.array([r[4] for r in sel]), np.array([r[5] for r in sel])
        missing = np.isnan(opt)
        if missing.any():
            opt[missing] = evaluate.optimal_costs(occ[missing], st[missing], gl[missing])
        if not np.isfinite(opt).all():
            k = int(np.flatnonzero(~np.isfinite(opt))[0])
            raise ValueError(f"{sel[k][0]}: the goal cannot be reached from the start")
        over = opt > octile * (1 + 1e-6) + 1e-6  # nan octile (problems.json): never
        if over.any():
            k = int(np.flatnonzero(over)[0])
            raise ValueError(f"{sel[k][0]}: the exact optimum {opt[k]:.4f} is longer than the "
                             f"file's octile length {octile[k]:.4f}, which bounds it: the map "
                             "or the scenario is misread")
        mask, _ = ground_truth.corridor(occ, st, gl, ground_truth.GroundTruthConfig(
            method="corridor", eps=eps))
        oracle = ground_truth.to_model_res(mask, model_size)
        name = root.name if len(shapes) == 1 else f"{root.name} {shape[0]}x{shape[1]}"
        src = pj if pj.is_file() else f"{len(scens)} .scen files in {root}"
        out[name] = ProblemSet(occ=occ, start=st, goal=gl, oracle=oracle, opt_cost=opt,
                               group=root.name, source=f"{src} (oracle corridor {eps})")
    return out


def run(state, sets: dict[str, ProblemSet], cfg: evaluate.EvalConfig, *, disk_radius: float,
        methods=tuple(evaluate.METHODS), progress: bool = True
        ) -> tuple[EvalSummary, dict[str, SetResult]]:
    """Evaluate every set and summarise each set (a family) and each group (its sets' problems
    together); returns the summary (``to_json`` of it is eval.json) and the per-set results."""
    from tqdm import tqdm

    key = jax.random.key(cfg.seed)
    raw = {}
    for i, (name, s) in enumerate(tqdm(sets.items(), desc="eval", disable=not progress)):
        raw[name] = evaluate.evaluate_problems(state, s, jax.random.fold_in(key, i),
                                               disk_radius=disk_radius, cfg=cfg,
                                               methods=methods)
    k_sum = jax.random.fold_in(key, 1 << 20)
    families = {n: evaluate.summarise(r, k_sum, cfg, group=sets[n].group).replace(
        source=sets[n].source) for n, r in raw.items()}
    groups = {}
    for g in dict.fromkeys(s.group for s in sets.values()):
        members = [raw[n] for n in raw if sets[n].group == g]
        groups[g] = evaluate.summarise(SetResult.concat(members), k_sum, cfg, group=g)
    return EvalSummary(config=cfg, groups=groups, families=families), raw


def per_problem_speedups(raw: dict[str, SetResult], budget: int,
                         methods=("hrrt_star", "hrrt_star_oracle")) -> dict:
    """set -> {"<method> first" | "<method> 5%": per-problem speedups [B]} (ratios of
    restricted means, ``stats.ratios``) for box plots."""
    out = {}
    for name, r in raw.items():
        base = r.runs["rrt_star"]
        out[name] = {}
        for m in methods:
            if m in r.runs:
                new = r.runs[m]
                out[name][f"{m} first"] = stats.ratios(base.first_iter, new.first_iter, budget)
                out[name][f"{m} 5%"] = stats.ratios(base.near_optimal, new.near_optimal, budget)
    return out


def _interval(obj, value: str, ci: str, fmt: str = "{:.2f}") -> str:
    """"value [low, high]" of a result (a dataclass or its JSON) whose fields ``value`` and
    ``ci`` hold a number and its interval; "n/a" without one."""
    if dataclasses.is_dataclass(obj):
        obj = to_json(obj)
    if not obj or obj.get(value) is None:
        return "n/a"
    lo, hi = obj[ci]
    return f"{_f(obj[value], fmt)} [{_f(lo, fmt)}, {_f(hi, fmt)}]"


def fmt_speedup(sp) -> str:
    """"median [low, high]" of a ``stats.Speedup`` or its JSON; "n/a" without one."""
    return _interval(sp, "median", "ci95")


def fmt_ratio_of_means(sp) -> str:
    """"ratio [low, high]" of a speedup's ratio of means; "n/a" without one."""
    return _interval(sp, "ratio_of_means", "ratio_of_means_ci95")


def fmt_estimate(e, fmt="{:.1f}") -> str:
    """"mean [low, high]" of a ``stats.Estimate`` or its JSON."""
    return _interval(e, "mean", "ci95", fmt)


# How the wall-time tables name the methods (and the order they come in).
METHOD_LABELS = {
    "rrt_star": "RRT*",
    "informed_rrt_star": "Informed RRT*",
    "lattice_path": "lattice path (no sampling)",
    "hrrt_star_corridor": "HRRT*, corridor computed",
    "hrrt_star": "HRRT*, model at batch 1",
    "hrrt_star/batched": "HRRT*, model batched",
    "hrrt_star_informed": "HRRT* + informed, model at batch 1",
    "hrrt_star_informed/batched": "HRRT* + informed, model batched",
    "hrrt_star_oracle": "HRRT*, oracle (given, not timed)",
}

WALL_TIME_NOTE = (
    "Milliseconds per problem, the heuristic's own time included: per run the planner's "
    "iterations to the target x its seconds per iteration (the batched call's time over the "
    "iterations its runs made, compilation left out: all of the machine's cores at once), or "
    "the budget's time for a run that missed it (censored: what the problem cost, solved or "
    "not), plus the heuristic's time: the model one problem at a time or its share of a "
    "batch, the corridor on one core (numpy), the oracle not counted (it is the dataset's "
    "ground truth). The lattice path is the answer of one lattice search, timed on one "
    "core; it reaches 5 % where its length is within 5 % of the optimum. Mean over problems "
    "[95 % two-level bootstrap interval] and median; success = share of runs that reached "
    "the target. Speedup in time = RRT*'s time over the method's: median over problems of "
    "the ratios, and the ratio of the means (what a user pays on average); beside them the "
    "same two for iterations.")


def wall_time_rows(summ_groups: dict) -> list[str]:
    """The wall-time table of eval.json's groups (``SetSummary.wall_time``)."""
    rows = ["| group | method | heuristic ms | to first path: ms mean [95 %] | median | "
            "success | to within 5 %: ms mean [95 %] | median | success | "
            "time speedup 5 %: median of ratios | ratio of means | "
            "iteration speedup 5 %: median / ratio of means |",
            "| --- " * 12 + "|"]
    for g, r in summ_groups.items():
        if not r.get("wall_time"):
            continue
        wt, it = r["wall_time"], r["methods"]
        for m, label in METHOD_LABELS.items():
            if m not in wt:
                continue
            t = wt[m]
            f, n = t["first"], t["near_optimal"]
            isp = it.get(m.split("/")[0], {}).get("near_optimal_speedup")
            its = "n/a" if m == "lattice_path" else ("1 (base)" if m == "rrt_star" else
                                                      f"{_f((isp or {}).get('median'))} / "
                                                      f"{_f((isp or {}).get('ratio_of_means'))}")
            base = m == "rrt_star"
            rows.append(
                f"| {g} | {label} | {t['heuristic_ms']:.1f} | {fmt_estimate(f)} | "
                f"{_f(f['median'], '{:.1f}')} | {_f(f['success'])} | {fmt_estimate(n)} | "
                f"{_f(n['median'], '{:.1f}')} | {_f(n['success'])} | "
                f"{'1 (base)' if base else fmt_speedup(t.get('near_optimal_speedup'))} | "
                f"{'1 (base)' if base else fmt_ratio_of_means(t.get('near_optimal_speedup'))} | "
                f"{its} |")
    return rows


def _f(v, fmt="{:.2f}") -> str:
    return "n/a" if v is None else v if isinstance(v, str) else fmt.format(v)


def markdown(summ) -> str:
    """Tables of an eval summary (an ``EvalSummary`` or eval.json's content): per group, then
    per family, then time, then the OMPL check."""
    if dataclasses.is_dataclass(summ):
        summ = to_json(summ)
    cfg = summ["config"]
    fallback = cfg.get("fallback_after")  # absent: None (to_json drops it), or an older file
    fallback = ("" if fallback is None else
                f"; a run without a path by iteration {fallback} samples no heuristic from then "
                "on (fallback_after)")
    lines = [f"Seeds {cfg['seeds']} per problem and method, a budget of {cfg['iterations']} "
             f"iterations, heuristic_prob {cfg['heuristic_prob']}, sampling "
             f"{cfg.get('heuristic_mode', 'proportional')}{fallback}. Runs that miss the budget "
             "are censored there: speedup = median over problems of (RRT*'s restricted mean "
             "iterations / the method's), 95 % two-level bootstrap interval (maps, then runs); "
             "every method on the same problems. Success = share of runs within the budget. "
             "Connected: 4-connected (the planner's grid), on the heuristic's free cells. "
             "Oracle gap = the oracle's median speedup / the model's (1: the model does as well "
             "as the ground truth). HRRT*+inf. vs Informed: the learned heuristic against the "
             "best sampling planner that learns nothing, HRRT* + informed sampling over "
             "Informed RRT*. Corridor: HRRT* on the near-optimal corridor computed from the "
             "problem (equal to the oracle where the ground truth is that corridor at the "
             "planning resolution). Lattice path: the length of the lattice search's path "
             "over the optimum, mean [95 %]. Every speedup's ratio of means, and every "
             "method's wall time, are in \"Wall time\" below.", ""]
    sources = dict.fromkeys(r.get("source") for r in summ["families"].values())
    lines += ["Problems from: " + "; ".join(f"`{s}`" for s in sources if s) + ".", ""]
    if summ.get("wall_s") is not None and summ.get("machine"):
        lines += [f"The whole evaluation took {summ['wall_s'] / 60:.1f} min on "
                  f"{machine.one_line(summ['machine'])}.", ""]
    for title, rows in (("Groups", summ["groups"]), ("Families", summ["families"])):
        lines += [f"## {title}", "", "| set | maps | problems | runs | safe | connected | "
                  "safe & conn. | IoU GT / corridor | HRRT* first | HRRT* 5 % | "
                  "success 5 % RRT* / HRRT* | "
                  "oracle first | oracle 5 % | oracle gap first / 5 % | Informed RRT* 5 % | "
                  "HRRT*+inf. vs Informed 5 % | corridor 5 % | lattice path length / opt. |",
                  "| --- " * 18 + "|"]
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
                f"{fmt_speedup(r.get('informed_near_optimal_speedup'))} | "
                f"{sp('hrrt_star_corridor', 'near_optimal_speedup')} | "
                f"{fmt_estimate(r.get('lattice_cost_ratio'), '{:.3f}')} |")
        lines.append("")
    diff = {n: r["by_difficulty"] for n, r in summ["groups"].items() if "by_difficulty" in r}
    if diff:
        lines += ["## By difficulty", "",
                  "HRRT*'s speedups on the problems grouped by RRT*'s restricted mean "
                  "iterations to a first path (a first path has room to come sooner only where "
                  "RRT* needs long for it).", "",
                  "| group | difficulty | problems | HRRT* first | HRRT* 5 % |",
                  "| --- | --- | --- | --- | --- |"]
        for n, d in diff.items():
            for label, r in d.items():
                lines.append(f"| {n} | {label} | {r['problems']} | "
                             f"{fmt_speedup(r['first_solution_speedup'])} | "
                             f"{fmt_speedup(r['near_optimal_speedup'])} |")
        lines.append("")
    times = {n: r["timing"] for n, r in summ["groups"].items() if "timing" in r}
    if times:
        ms = lambda v: _f(v * 1e3, "{:.1f}")  # noqa: E731
        lines += ["## Time", "",
                  "Milliseconds per problem, means over the group's problems. Model: the "
                  "generator's T passes, one problem at a time and in batches of up to 64. "
                  "Planner: wall time per iteration of one run (the batched call's time, "
                  "compilation left out, over the iterations its runs made: all of this "
                  "machine's cores at once) x the problem's restricted mean iterations. "
                  "Iterations a run made: the mean over runs (the budget, less where runs "
                  "stopped at their target). Net saved: RRT*'s "
                  "planner time less HRRT*'s less the model's batch-1 time; > 0 is a gain.", "",
                  "| group | model batch 1 / batched | us per iteration RRT* / HRRT* | "
                  "iterations a run made RRT* / HRRT* | "
                  "planner to first RRT* / HRRT* | planner to 5 % RRT* / HRRT* | "
                  "net saved first | net saved 5 % | share with net gain 5 % |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for n, t in times.items():
            us, ran = t["iteration_us"], t.get("iterations_run") or {}
            lines.append(
                f"| {n} | {ms(t['inference_batch1_s'])} / {ms(t['inference_batched_s'])} | "
                f"{_f(us.get('rrt_star'), '{:.1f}')} / {_f(us.get('hrrt_star'), '{:.1f}')} | "
                f"{_f(ran.get('rrt_star'), '{:.0f}')} / {_f(ran.get('hrrt_star'), '{:.0f}')} | "
                f"{ms(t['rrt_first_s'])} / {ms(t['hrrt_first_s'])} | "
                f"{ms(t['rrt_near_optimal_s'])} / {ms(t['hrrt_near_optimal_s'])} | "
                f"{ms(t['net_saved_first_s'])} | {ms(t['net_saved_near_optimal_s'])} | "
                f"{t['net_positive_near_optimal']:.2f} |")
        lines.append("")
    if any(r.get("wall_time") for r in summ["groups"].values()):
        lines += ["## Wall time", "", WALL_TIME_NOTE, ""] + wall_time_rows(summ["groups"])
        wins = {n: r["learned_wins_near_optimal"] for n, r in summ["groups"].items()
                if r.get("learned_wins_near_optimal") is not None}
        if wins:
            lines += ["", "Share of problems on which a learned method (HRRT* or HRRT* + "
                      "informed, the model at batch 1) reaches 5 % sooner than every method "
                      "that learns nothing (RRT*, Informed RRT*, the corridor, the lattice "
                      "path): " + ", ".join(f"{n} {v:.2f}" for n, v in wins.items()) + "."]
        vs = {n: r for n, r in summ["groups"].items() if r.get("learned_vs_best_classical")}
        if vs:
            lines += ["", "The fastest method that learns nothing (the smallest mean to 5 % "
                      "of those whose success at 5 % is within 2 points of the best one's, "
                      "picked on the same problems) against each learned one: its time over "
                      "the learned method's, median of ratios / ratio of means (> 1: the "
                      "learned method is sooner).", "",
                      "| group | fastest that learns nothing | learned method | median of "
                      "ratios | ratio of means |", "| --- " * 5 + "|"]
            for n, r in vs.items():
                for m, v in r["learned_vs_best_classical"].items():
                    lines.append(f"| {n} | {METHOD_LABELS.get(r['best_classical'])} | "
                                 f"{METHOD_LABELS.get(m, m)} | {fmt_speedup(v)} | "
                                 f"{fmt_ratio_of_means(v)} |")
            # the model's own label, computed on the spot, where it is not the fastest
            corr = "hrrt_star_corridor"
            for n, r in vs.items():
                if r["best_classical"] != corr and corr in (r.get("learned_vs_classical") or {}):
                    for m, v in r["learned_vs_classical"][corr].items():
                        lines.append(f"| {n} | {METHOD_LABELS.get(corr)} (not the fastest) | "
                                     f"{METHOD_LABELS.get(m, m)} | {fmt_speedup(v)} | "
                                     f"{fmt_ratio_of_means(v)} |")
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
