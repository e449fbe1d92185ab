"""The evaluation suite: problem sets per family (the dataset's test split, and MPD), grouped
into ``seen`` (the training families), ``unseen`` (the others) and ``mpd``, each evaluated with
``evaluate_problems`` and summarised into one JSON-ready dict (``eval.json``).

MPD maps (32 x 32, Neural A*'s) are upsampled x2 (each cell becomes 2 x 2, coordinates
doubled) so the model and the planner see them at the size of this project's maps; their
oracle is the near-optimal corridor (eps 0.05) since they carry no rrt50 ground truth.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import jax
import numpy as np

from rgm_jax import data
from rgm_jax.data import ground_truth, mapio, problems
from rgm_jax.encodings import layout_hash, to_model_res
from rgm_jax.evaluate import stats
from rgm_jax.evaluate.config import EvalConfig
from rgm_jax.evaluate.quality import optimal_costs
from rgm_jax.evaluate.results import EvalSummary, ProblemSet, SetResult
from rgm_jax.evaluate.runs import METHODS, evaluate_problems
from rgm_jax.evaluate.summary import summarise


def dataset_sets(data_dir, per_family: int, split: str = "test",
                 maps: tuple[int, int] | None = None) -> dict[str, ProblemSet]:
    """family -> its ``ProblemSet`` (maps at the planning resolution, the dataset's ground
    truth as the oracle, group "seen" or "unseen"): ``per_family`` problems of each family
    from ``split`` (the final evaluation reads "test"; choices are made on "val"), spread
    over its maps (the first problem of every map,
    then the second, ...), so a small set still sees many maps. ``maps=(lo, hi)`` draws
    them from the family's maps lo..hi-1 only (in the split's order): two disjoint ranges
    are two samples that share no map, a selection sample and its confirmation."""
    ds = data.open(data_dir)
    fams = ds.families(split)
    if not fams:
        raise ValueError(f"{data_dir}: no {split!r} split in this dataset")
    out = {}
    for fam in fams:
        d = ds.load(split, families=(fam,))
        maps_, map_id = ds.plan_maps(split, fam)
        pool = np.arange(len(map_id))
        if maps is not None:
            lo, hi = maps
            if not 0 <= lo < hi <= len(maps_):
                raise ValueError(f"maps={maps}: {fam} has maps 0..{len(maps_) - 1}"
                                 f" in the {split} split of {data_dir}")
            pool = np.nonzero((map_id >= lo) & (map_id < hi))[0]
        if maps is not None and per_family > len(pool):
            raise ValueError(f"per_family={per_family}: {fam} has {len(pool)} problems in the "
                             f"{split} split of {data_dir}" + (f" on maps {maps}" if maps else ""))
        idx = pool[spread_over_maps(map_id[pool], per_family)]
        out[fam] = ProblemSet(occ=maps_[map_id[idx]], start=d["start"][idx].astype(np.float64),
                              goal=d["goal"][idx].astype(np.float64),
                              oracle=d["heuristic"][idx].astype(np.float32) / 255,
                              group="seen" if fam in ds.train_families else "unseen",
                              source=f"{data_dir} ({ds.name}, "
                                     f"{ds.ground_truth.method}), {split} split")
    return out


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
            h = layout_hash(occ_all[i])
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
                                          oracle=to_model_res(mask, model_size),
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
            opt[missing] = optimal_costs(occ[missing], st[missing], gl[missing])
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
        oracle = to_model_res(mask, model_size)
        name = root.name if len(shapes) == 1 else f"{root.name} {shape[0]}x{shape[1]}"
        src = pj if pj.is_file() else f"{len(scens)} .scen files in {root}"
        out[name] = ProblemSet(occ=occ, start=st, goal=gl, oracle=oracle, opt_cost=opt,
                               group=root.name, source=f"{src} (oracle corridor {eps})")
    return out


def run(state, sets: dict[str, ProblemSet], cfg: EvalConfig, *, disk_radius: float,
        methods=tuple(METHODS), progress: bool = True
        ) -> tuple[EvalSummary, dict[str, SetResult]]:
    """Evaluate every set and summarise each set (a family) and each group (its sets' problems
    together); returns the summary (``to_json`` of it is eval.json) and the per-set results."""
    from tqdm import tqdm

    key = jax.random.key(cfg.seed)
    raw = {}
    for i, (name, s) in enumerate(tqdm(sets.items(), desc="eval", disable=not progress)):
        raw[name] = evaluate_problems(state, s, jax.random.fold_in(key, i),
                                               disk_radius=disk_radius, cfg=cfg,
                                               methods=methods)
    k_sum = jax.random.fold_in(key, 1 << 20)
    families = {n: summarise(r, k_sum, cfg, group=sets[n].group).replace(
        source=sets[n].source) for n, r in raw.items()}
    groups = {}
    for g in dict.fromkeys(s.group for s in sets.values()):
        members = [raw[n] for n in raw if sets[n].group == g]
        groups[g] = summarise(SetResult.concat(members), k_sum, cfg, group=g)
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
