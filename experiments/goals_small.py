"""The `small` v2 issue's goals, read off the shipped model's test evaluation: met or missed.

    python experiments/goals_small.py [--eval experiments/results/eval.json]

Nothing is run: every number is one that ``rgm-jax eval`` wrote to ``eval.json`` (test split;
its command is in RESULTS.md), set beside the issue's target. A goal is *met* when the median
reaches the target; a missed one says whether its 95 % bootstrap interval still reaches the
target (the sample cannot rule the goal out) or not. Shares (mazes connected) get a Wilson
95 % interval over problems; the oracle ratio is a ratio of two medians and has none here.
Beside each, the same measure for the oracle (HRRT* with the ground truth as its heuristic,
the same problems and seeds) where the evaluation ran it: what a model that drew the ground
truth exactly would reach.
Writes ``goals_small.json`` and ``.md`` beside ``eval.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

RESULTS = Path(__file__).parent / "results"

# (goal as the issue words it, where in eval.json, target, what the number is)
GOALS = [
    ("HRRT* within 5 % of the optimum at least 3x sooner than RRT*", ("groups", "unseen"),
     "near_optimal_speedup", 3.0),
    ("HRRT* + informed at least 2x sooner to 5 % than Informed RRT*", ("groups", "unseen"),
     "informed_near_optimal_speedup", 2.0),
    ("hard problems (RRT* over 1000 iterations to a first path): first path at least 2x sooner",
     ("groups", "unseen", "by_difficulty", "hard (> 1000)"), "first_solution_speedup", 2.0),
    ("mazes: HRRT* never slower than RRT* to the first path", ("families", "maze"),
     "first_solution_speedup", 1.0),
    ("mazes: heuristics 4-connected start to goal in at least 60 % of problems",
     ("families", "maze"), "connected", 0.60),
    ("the model's gain to 5 % at least 75 % of the oracle's (ratio of log speedups)",
     ("groups", "unseen"), "oracle_log_ratio", 0.75),
    ("MPD: at least 3x to 5 %", ("groups", "mpd"), "near_optimal_speedup", 3.0),
]


def wilson(p: float, n: int, z: float = 1.96) -> list[float]:
    """The Wilson score interval of a share ``p`` of ``n``."""
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [c - h, c + h]


def measure(ev: dict, where: tuple, what: str) -> dict:
    node = ev
    for k in where:
        node = node[k]
    if what == "connected":
        p, n = node["heuristic"]["connected"], node["problems"]
        po = node["oracle_heuristic"]["connected"]
        return dict(value=p, ci95=wilson(p, n), n=f"{n} problems",
                    oracle=dict(value=po, ci95=wilson(po, n)))
    if what == "oracle_log_ratio":
        model = node["near_optimal_speedup"]["median"]
        oracle = node["methods"]["hrrt_star_oracle"]["near_optimal_speedup"]["median"]
        return dict(value=math.log(model) / math.log(oracle), ci95=None,
                    n=f"{node['problems']} problems, {node['runs']} runs a method",
                    model=model, oracle="in the ratio")
    s = node[what]
    # the ground truth as the heuristic, on the same problems, where the evaluation ran it
    ora = node.get("methods", {}).get("hrrt_star_oracle", {}).get(what)
    return dict(value=s["median"], ci95=s["ci95"],
                n=f"{s['maps']} maps, {s['problems']} problems, {s['runs']} runs",
                oracle=None if ora is None else dict(value=ora["median"], ci95=ora["ci95"]))


def verdict(value: float, ci, target: float) -> str:
    if value >= target:
        return "met"
    if ci is None:
        return "missed"
    return ("missed (its interval reaches the target)" if ci[1] >= target
            else "missed (its interval is below the target)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--eval", type=Path, default=RESULTS / "eval.json")
    a = ap.parse_args(argv)
    ev = json.loads(a.eval.read_text())
    rows = []
    for goal, where, what, target in GOALS:
        m = measure(ev, where, what)
        group = "/".join(w for w in where if w not in ("groups", "families", "by_difficulty"))
        rows.append(dict(goal=goal, group=group, target=target, **m,
                         verdict=verdict(m["value"], m["ci95"], target)))
    ck = ev["checkpoint"]
    out = dict(eval=str(a.eval), checkpoint=ck["path"], step=ck["step"],
               heuristic_prob=ev["config"]["heuristic_prob"], rows=rows)
    from rgm_jax.io_utils import write_json_atomic, write_text_atomic

    write_json_atomic(a.eval.parent / "goals_small.json", out)

    def num(x):
        return f"{x:.2f}"

    lines = ["# The `small` v2 goals on the test split\n",
             f"`{ck['path']}` (step {ck['step']}), read from `{a.eval.name}` (the test "
             f"evaluation above: heuristic_prob {out['heuristic_prob']}, "
             f"{ev['config']['seeds']} seeds, {ev['config']['iterations']} iterations). Speedups "
             "are medians over problems with their 95 % two-level bootstrap interval; the maze "
             "share has a Wilson interval over problems; the oracle ratio is log(model's "
             "speedup to 5 %) / log(the oracle's), both medians. *The oracle*: the same "
             "measure for HRRT* with the ground truth as its heuristic on the same problems "
             "and seeds, at the same heuristic_prob (not run: the evaluation has no such "
             "run).\n",
             "| goal | group | n | measured [95 %] | target | verdict | the oracle [95 %] |",
             "|---|---|---|---|---:|---|---|"]
    for r in rows:
        ci = "" if r["ci95"] is None else f" [{num(r['ci95'][0])}, {num(r['ci95'][1])}]"
        o = r["oracle"]
        ora = ("not run" if o is None else o if isinstance(o, str) else
               f"{num(o['value'])} [{num(o['ci95'][0])}, {num(o['ci95'][1])}]")
        lines.append(f"| {r['goal']} | {r['group']} | {r['n']} | {num(r['value'])}{ci} "
                     f"| {num(r['target'])} | {r['verdict']} | {ora} |")
    md = "\n".join(lines) + "\n"
    write_text_atomic(a.eval.parent / "goals_small.md", md)
    print(md, end="")


if __name__ == "__main__":
    main()
