"""Assemble experiments/RESULTS.md and a page for every experiment from what the experiment
scripts wrote to results/, and the README's results tables from results/eval_v3/eval.json.

RESULTS.md opens with the headline sections (``HEADLINES``) in full, then an index of every
section, one line each, grouped by ``PARTS``; each line links its page,
``results/sections/<name>.md``: the section's command, what its table shows, the script's own
table (its .md, generated from its .json) and figures. Nothing here computes a number.
``python experiments/make_results.py``
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

HERE = Path(__file__).parent
RES = HERE / "results"
PAGES = RES / "sections"  # make_results's alone: a page no section names is removed


class Section(NamedTuple):
    name: str  # its page: results/sections/<name>.md
    title: str
    gist: str  # its line in RESULTS.md's index
    command: str  # what made the table
    table: str  # the script's .md, under results/
    figures: tuple[str, ...] = ()  # under results/
    what: str = ""  # what the table shows, under the command


# (part of the index, its sections), in the index's order
PARTS: list[tuple[str, list[Section]]] = [
    ("The evaluation on the test split", [
        Section("eval_v3", "Does the learned heuristic make RRT* faster? The shipped model (v3) "
                "on seen, unseen and MPD families",
                "v3, the model that ships, at its own sampling rule on the test split and MPD: "
                "the heuristic's quality, the iteration speedups, every method's wall time",
                "rgm-jax eval --run checkpoints/small --data data/small_v2_corridor --split test "
                "--mpd ../shared/data/mpd --per-family 32 --seeds 2 --heuristic-prob 0.6 "
                "--fallback-after 500 --out experiments/results/eval_v3",
                "eval_v3/eval.md",
                what="Heuristic quality of `checkpoints/small` (v3, the model study's winner) and "
                     "the median speedups of HRRT* over RRT* at its rule (iterations to the first "
                     "solution and to within 5 % of the exact optimum), beside the oracle (HRRT* "
                     "with the ground truth) and Informed RRT*; then every method's wall time a "
                     "problem with its heuristic's time counted, beside two methods that learn "
                     "nothing but know the map: HRRT* on the corridor computed on the spot and the "
                     "lattice path. The README's two headline tables are this run's. (The flags "
                     "are the model's `sampling.json`, which `rgm-jax eval` now reads by itself.)"),
        Section("eval", "The same evaluation of v2 (`checkpoints/small_v2`, shipped before v3) "
                "at its rule",
                "v2 on the same problems and seeds at 0.45, which the older sections cite",
                "rgm-jax eval --run checkpoints/small_v2 --data data/small_v2_corridor --split "
                "test --mpd ../shared/data/mpd --per-family 32 --seeds 2 --heuristic-prob 0.45 "
                "--out experiments/results",
                "eval.md",
                what="The headline until v3 shipped. Heuristic quality of the `small` v2 "
                     "checkpoint and the median speedups of "
                     "HRRT* over RRT* (iterations to the first solution and to within 5 % of the "
                     "exact optimum), beside the oracle (HRRT* with the ground truth) and "
                     "Informed RRT*; then every method's wall time a problem with its heuristic's "
                     "time counted, beside two methods that learn nothing but know the map: HRRT* "
                     "on the corridor computed on the spot and the lattice path."),
        Section("goals_small", "The `small` v2 goals on the test split",
                "the issue's goals for v2, read from the evaluation's eval.json",
                "python experiments/goals_small.py",
                "goals_small.md",
                what="The issue's goals, read from the v2 evaluation's `eval.json` (`eval.md`; "
                     "nothing rerun)."),
        Section("eval_hp030", "The same model and problems at heuristic_prob 0.3 (the earlier "
                "default)",
                "v2 on the same problems at heuristic_prob 0.3, the earlier default",
                "rgm-jax eval --run checkpoints/small_v2 --data data/small_v2_corridor --split "
                "test --mpd ../shared/data/mpd --per-family 32 --seeds 2 --heuristic-prob 0.3 "
                "--out experiments/results/eval_hp030",
                "eval_hp030/eval.md",
                what="HRRT* sampling the heuristic with probability 0.3, the value the rule "
                     "picked on pilot A's sweep; the v2 evaluation (`eval.md`) runs at 0.45, the "
                     "rule's pick for the shipped model on validation (`heuristic_prob_small.md`, "
                     "chosen before either test table was made). Smaller speedups, but on the "
                     "unseen families HRRT* reaches 5 % in as many runs as RRT* here (0.82 "
                     "against 0.80), where at 0.45 it does not (0.74 against 0.83)."),
        Section("eval_small_deep", "The deeper candidate on the same test problems (not shipped)",
                "six residual blocks at v2's training compute on the same problems: why it was "
                "not shipped",
                "rgm-jax eval --run checkpoints/small_deep --data data/small_v2_corridor --split "
                "test --mpd ../shared/data/mpd --per-family 32 --seeds 2 --ompl-problems 4 --out "
                "experiments/results/eval_small_deep",
                "eval_small_deep/eval.md",
                what="`checkpoints/small_deep` (six residual blocks, 1500 steps: the shipped "
                     "model's compute for training) at heuristic_prob 0.45 (the validation rule's "
                     "pick for it), run once on 2026-12-18 with the headline's problems and "
                     "seeds; its RRT* and Informed RRT* runs equal the headline's to the "
                     "iteration (checked), so the comparison is paired. To within 5 %: seen 3.27x "
                     "(shipped 2.79x), unseen 2.06x (2.34x), MPD 2.26x (2.16x), every interval "
                     "overlapping the shipped model's; maze heuristics 4-connected in 22 % (25 "
                     "%). It was not shipped: validation had left the two level on its larger "
                     "sample (`heuristic_prob_deep.md`), the deeper generator costs 1.27x the "
                     "FLOPs, and this table, seen before the decision, shows no consistent gain; "
                     "the headline is unchanged, so no reported number was chosen by it."),
        Section("movingai", "A real MovingAI benchmark map (den312d, 65 x 81, with its scenarios)",
                "v2 on a Dragon Age map at 65 x 81 with its scenarios, the model shown it at 64 x "
                "64",
                "rgm-jax eval --checkpoint checkpoints/small_v2 --maps examples/movingai "
                "--per-map 32 --seeds 8 --out experiments/results/movingai",
                "movingai/eval.md",
                what="`examples/movingai/` as downloaded (a Dragon Age: Origins map and its "
                     "`.scen` file): 32 scenarios spread over its 29 buckets, the model seeing "
                     "the map stretched to 64 x 64, the planner and the corridor at 65 x 81. One "
                     "map: the intervals resample runs only."),
        Section("four_maps", "The paper's four-map experiment",
                "the paper's four-map experiment at 64 x 64: one problem from each of four "
                "families",
                "python experiments/four_maps.py --checkpoint checkpoints/small_v2 --data "
                "data/small_v2_corridor --iterations 6000",
                "four_maps.md", figures=("four_maps.png", "four_maps_box.png"),
                what="120 runs per method on one problem from each of four families, from the "
                     "test split of the `small` dataset (corridor build; the oracle is the "
                     "corridor), with the shipped model (`checkpoints/small_v2`; until 2026-12-21 "
                     "this section held `small_v1`'s run)."),
    ]),
    ("The model study (issue 38): which recipe ships", [
        Section("model_study_arms", "The model study: the arms at equal compute",
                "the five recipes and each arm's steps at v2's training compute",
                "python experiments/model_study.py plan",
                "model_study/arms.md",
                what="Issue 38's five recipes (docs/model.md, \"The model study\", holds the "
                     "rules, written before any run): each arm's steps at the compute of v2's "
                     "1800, and arm E's calibration."),
        Section("model_study_rule", "The model study: the sampling rule every arm is scored at",
                "heuristic_prob and the fallback, chosen with v2 on the selection sample before "
                "any arm was scored",
                "python experiments/model_study.py rule --checkpoint checkpoints/small_v2",
                "model_study/rule.md",
                what="Chosen on the selection sample with the model shipped then (v2), before any "
                     "arm was scored; `rule_confirmation.md` has it on the confirmation sample."),
        Section("model_study_report", "The model study: the decision on validation",
                "every arm and seed on validation at a third, two thirds and all of the compute: "
                "the decision",
                "python experiments/model_study.py score --sample selection && python "
                "experiments/model_study.py score --sample confirmation --final-only && python "
                "experiments/model_study.py report",
                "model_study/report.md",
                what="Every arm and seed at a third, two thirds and all of the compute; "
                     "`score_selection.md` and `score_confirmation.md` have every row. The arm "
                     "that ships is `checkpoints/small` (v3) since 2026-12-24."),
        Section("model_study_test", "The model study: the test split, read once",
                "the survivors and A on the test split, read once: issue 38's goals for the model "
                "that ships",
                "python experiments/model_study.py test",
                "model_study/test.md",
                what="The survivors and A, both training seeds, pooled with a bootstrap over "
                     "seeds, maps and runs; issue 38's goals for the model that ships."),
        Section("model_study_pilot_E60", "The model study, after it: arm E at four times the path "
                "weight (a pilot)",
                "after the study: arm E at four times the path weight, one seed, on validation",
                "rgm-jax train --preset small --data data/small_v2_corridor --out runs/pilot_E60 "
                "--steps 2340 --set adversarial=false --set path_iters=192 --set path_weight=60 "
                "--save-every 2340 --set eval_every=2340 --set figure_every=2340 --devices 1 && "
                "python experiments/model_study.py pilot --run runs/pilot_E60",
                "model_study/pilot_E60.md",
                what="One seed, validation, not part of the study's decision: whether a larger "
                     "path weight buys maze connectivity (docs/model.md)."),
    ]),
    ("Where a heuristic can pay: the ceiling and finer grids", [
        Section("ceiling", "What a perfect heuristic can buy under this sampling rule: the ceiling",
                "the oracle and the corridor across heuristic_prob: what any heuristic can buy "
                "this planner",
                "python experiments/ceiling.py --data data/small_v2_corridor --split val",
                "ceiling.md",
                what="HRRT* with the oracle and with the corridor computed on the spot at "
                     "heuristic_prob 0.3-0.95, on the validation split: how far any heuristic, "
                     "learned or not, can take this planner."),
        Section("regime", "Is there a regime where the learned heuristic pays? The same problems "
                "on finer grids",
                "the test problems on grids two and three times finer: every method's time to 5 %",
                "python experiments/regime.py --data data/small_v2_corridor --scales 1,2,3",
                "regime.md",
                what="The test problems with every cell made k x k cells: the model's cost stays "
                     "fixed (it sees the same 64 x 64 input), the lattice search's and the "
                     "corridor's grow with the cells. Every method's milliseconds a problem to "
                     "within 5 %, its heuristic's time counted, at each scale. An earlier run of "
                     "the same problems and seeds, an hour before and with the script before its "
                     "paired table (and before the model's input resampling was timed with it), "
                     "is in `results/regime_first_run/`: the same pick on the seen families at "
                     "192 x 192 (HRRT* + informed, the model batched: 30.3 against Informed "
                     "RRT*'s 33.2 ms); at 128 x 128 on them it was the pick there (21.2 against "
                     "21.9) and is not here (25.1 against 24.4), a tie within the noise; its pick "
                     "compared success with RRT*'s instead of the best method's, which changes "
                     "only the unseen rows (Informed RRT*, at 89 % success, against the lattice "
                     "path's 100 %)."),
        Section("regime_x4", "The same problems at 256 x 256",
                "the same problems four times finer",
                "python experiments/regime.py --data data/small_v2_corridor --scales 4 --name "
                "regime_x4",
                "regime_x4.md",
                what="The finer-grid experiment (`regime.md`) one step further (k = 4), run after "
                     "it: does the learned heuristic's edge on the seen families grow with the "
                     "grid?"),
        Section("regime_x4_confirm", "The 256 x 256 regime on other maps and seeds: the "
                "confirmation",
                "four times finer on other maps and seeds, its rule written before the run",
                "python experiments/regime.py --data data/small_v2_corridor --scales 4 --skip 16 "
                "--seed 1 --name regime_x4_confirm",
                "regime_x4_confirm.md",
                what="The next 16 test maps of each family and other planning seeds, with the "
                     "rule written before the run: the 256 x 256 regime holds if the seen "
                     "families' paired ratio of means of HRRT* + informed (model batched) over "
                     "the fastest method that learns nothing has its 95 % interval above 1. It "
                     "does not: 1.03 [0.92, 1.16] (the first sample: 1.33 [1.11, 1.60]). The "
                     "learned method is again the pick by mean, by a margin within the noise."),
    ]),
    ("At the paper's scale: 201 x 201", [
        Section("paper_experiment", "The paper's experiment at 201 x 201: four problems, 120 runs",
                "the paper's four problems planned at 201 x 201, the model shown 64 x 64",
                "python experiments/paper_experiment.py --data data/paper_corridor --checkpoint "
                "small=checkpoints/small_v2 --checkpoint paper=checkpoints/paper_small "
                "--iterations 10000",
                "paper_scale/paper_experiment.md",
                figures=("paper_scale/paper_experiment_box.png",
                         "paper_scale/paper_experiment_maps.png"),
                what="The paper's own experiment at its own scale: planned at 201 x 201, the "
                     "model shown the map coarsened to 64 x 64 (walls and gaps kept), its output "
                     "resized back; the four problems chosen by the rule in the script's "
                     "docstring before any run; every method on the same 120 seeds, every run the "
                     "whole budget (the length at the budget is known)."),
        Section("paper_experiment_budget", "Is the four-map budget enough? RRT* on the four "
                "problems",
                "RRT* on those four problems at a larger budget: is the experiment's enough?",
                "python experiments/paper_experiment.py --data data/paper_corridor --checkpoint "
                "small=checkpoints/small_v2 --rrt-budget 40000",
                "paper_scale/paper_experiment_budget.md",
                what="Measured after the four-problem experiment (`paper_experiment.md`): on its "
                     "forest problem RRT* reaches 5 % in only 46 % of its runs by the 10 000 "
                     "iterations that validation chose (where forests reach 99 %), short of the "
                     "90 % the experiment asks; 25 000 gets 93 %. The same seeds as the "
                     "experiment, so the same runs."),
        Section("paper_forest_25000", "The forest problem again at 25 000 iterations",
                "the forest problem again, at a budget RRT* reaches 5 % within",
                "python experiments/paper_experiment.py --data data/paper_corridor --checkpoint "
                "small=checkpoints/small_v2 --checkpoint paper=checkpoints/paper_small --families "
                "forest --iterations 25000 --out experiments/results/paper_scale/forest_25000",
                "paper_scale/forest_25000/paper_experiment.md",
                what="The four-map experiment's forest problem with a budget at which RRT* "
                     "reaches 5 % in at least 90 % of its runs (97 % here): every method, whole "
                     "runs, 120 runs each on seeds shared by the methods; not the four-problem "
                     "experiment's runs (its seeds are split over the problems planned together, "
                     "so a one-problem rerun draws others: an independent sample). Planned "
                     "2026-12-21/22 over two sessions, its rows cached in "
                     "`results/paper_scale/forest_25000/runs/`."),
        Section("paper_eval_small", "The whole 201 x 201 test split: the shipped model",
                "every method on the whole 201 x 201 test split, with v2",
                "rgm-jax eval --checkpoint checkpoints/small_v2 --data data/paper_corridor "
                "--split test --per-family 128 --seeds 2 --iterations 10000 --step 9.42 "
                "--goal-radius 4.71 --heuristic-prob 0.45 --out "
                "experiments/results/paper_scale/eval_small",
                "paper_scale/eval_small/eval.md",
                what="Every method of the 64 x 64 headline on the whole test split (128 problems "
                     "of each family, four on each of its 32 maps), the planner's geometry scaled "
                     "by 201 / 64. The oracle row is the corridor after the 64 x 64 round trip; "
                     "HRRT* on the corridor computed at 201 is beside it."),
        Section("paper_eval_paper_small", "The whole 201 x 201 test split: `small` trained on the "
                "paper's training set",
                "the same with `small` trained on the paper's 201 x 201 training set",
                "rgm-jax eval --checkpoint checkpoints/paper_small --data data/paper_corridor "
                "--split test --per-family 128 --seeds 2 --iterations 10000 --step 9.42 "
                "--goal-radius 4.71 --heuristic-prob 0.45 --out "
                "experiments/results/paper_scale/eval_paper_small",
                "paper_scale/eval_paper_small/eval.md",
                what="The same problems, seeds and settings as v2's on the whole split "
                     "(`eval_small/eval.md`), with the model trained on the `paper` preset's 10 "
                     "390 problems at 201 x 201 (`checkpoints/paper_small/README.md`)."),
        Section("paper_choose_201", "Choosing the paper-data model's step at 201 x 201, on "
                "validation",
                "the paper-data run's step, chosen by planning gain on validation",
                "python experiments/choose_run.py --data data/paper_corridor --split val "
                "--per-family 16 --seeds 2 --iterations 10000 --step 9.42 --goal-radius 4.71 "
                "--heuristic-prob 0.45 --checkpoint runs/paper_small_x600 --checkpoint "
                "runs/paper_small_x1200 --checkpoint runs/paper_small_x1800 --checkpoint "
                "checkpoints/small_v2 --out experiments/results/paper_scale --name "
                "choose_paper_201",
                "paper_scale/choose_paper_201.md",
                what="The run's steps 600, 1200 and 1800 (each exported with recomputed "
                     "statistics), the shipped model as a reference row: the rule picks among the "
                     "run's steps (1800); the script's `chosen` names the best row overall, which "
                     "is the shipped model."),
        Section("paper_budget_201", "The budget at 201 x 201, on validation",
                "RRT*'s success against the budget at 201 x 201, on validation",
                "python experiments/budget.py --data data/paper_corridor --step 9.42 "
                "--goal-radius 4.71 --iterations 16000 --budgets 4000,6000,8000,10000,12000,16000 "
                "--per-family 16 --seeds 8 --out experiments/results/paper_scale --name budget_201",
                "paper_scale/budget_201.md",
                what="RRT*'s success against the budget at 201 x 201 (validation split): 10 000 "
                     "iterations, the evaluation's budget there, lets it reach 5 % in at least 93 "
                     "% of its runs on every family, mazes included."),
        Section("paper_heuristic_prob_201", "heuristic_prob for the shipped model at 201 x 201, "
                "on validation",
                "the 64 x 64 rule for heuristic_prob, applied at 201 x 201",
                "python experiments/heuristic_prob.py --data data/paper_corridor --split val "
                "--per-family 12 --seeds 4 --iterations 10000 --step 9.42 --goal-radius 4.71 "
                "--probs 0.3,0.45,0.6,0.8,0.95 --modes '' --out experiments/results/paper_scale "
                "--name heuristic_prob_small_201",
                "paper_scale/heuristic_prob_small_201.md",
                what="The rule of the 64 x 64 choice, at 201: it picks 0.45 again."),
    ]),
    ("Choices made on validation", [
        Section("pilots", "Choosing the run: 600-step pilots on validation",
                "four 600-step recipes against small_v1: the run v2 was trained from",
                "python experiments/choose_run.py --data data/small_v2_corridor --split val "
                "--per-family 32 --seeds 3 --checkpoint checkpoints/small_v1 --checkpoint "
                "RUN_A@600 ... --name pilots",
                "pilots.md",
                what="Four `small` runs of 600 steps from the same seed on the `small` dataset "
                     "(corridor ground truth): A per-step BatchNorm statistics (the new default), "
                     "B A + the 8 symmetries as augmentation, C A + per-step GRU weights, E A "
                     "with statistics shared across steps (as `small_v1`); `small_v1` (the "
                     "previous shipped model, 5000 steps on 79 maps) for reference. A was chosen "
                     "and trained on (`checkpoints/small_v2/README.md`)."),
        Section("checkpoint_step", "Choosing the checkpoint step on validation",
                "the shipped step of run A, by planning gain, not by IoU",
                "python experiments/choose_run.py --data data/small_v2_corridor --split val "
                "--per-family 16 --seeds 2 --checkpoint CANDIDATE ... --name checkpoint_step",
                "checkpoint_step.md",
                what="Run A's steps 1800, 2400 and 3000, each exported with statistics recomputed "
                     "over 64 training batches (`rgm-jax export --recompute-stats 64`): the "
                     "shipped step is chosen here, by planning gain, not by IoU."),
        Section("capacity", "Capacity at equal compute: the `small` preset against a wider "
                "generator, on validation",
                "a wider generator against the `small` preset at equal compute",
                "python experiments/choose_run.py --data data/small_v2_corridor --split val "
                "--per-family 16 --seeds 2 --heuristic-prob 0.3 --checkpoint checkpoints/small_v2 "
                "--checkpoint CANDIDATE ... --name capacity",
                "capacity.md",
                what="Two runs from the same seed on the `small` dataset (corridor ground truth), "
                     "each on one core of the 2-core CPU at the same time: `base` the `small` "
                     "preset (3000 steps), `wide` the same with every convolution 1.5x wider "
                     "(in_width 24, enc_widths 48/96/96, dec_widths 48/24; 2000 steps), 71 and 73 "
                     "minutes, a test-suite run beside them for 25 of them (`rgm-jax train "
                     "--preset small --data data/small_v2_corridor --steps N --save-every 500 "
                     "--devices 1 [--set ...]` under `taskset`). A wide step costs about 1.5x a "
                     "base one, so base 1500 / wide 1000 and base 3000 / wide 2000 are pairs at "
                     "equal compute. Each candidate is a step exported with statistics recomputed "
                     "over 64 training batches (`rgm-jax export --run RUN --out CANDIDATE --step "
                     "N --recompute-stats 64`); `checkpoints/small_v2` is the shipped model (1800 "
                     "steps of the `small` preset), for reference. The rule, fixed before the "
                     "runs, keeps it: no candidate plans better."),
        Section("ground_truth_depth", "Ground truth (rrt50 against the corridor) and depth (six "
                "residual blocks), on validation",
                "rrt50 against the corridor as ground truth, and six residual blocks",
                "python experiments/choose_run.py --data data/small_v2_corridor --split val "
                "--per-family 16 --seeds 2 --heuristic-prob 0.45 --checkpoint "
                "checkpoints/small_v2 --checkpoint CANDIDATE ... --name ground_truth_depth",
                "ground_truth_depth.md",
                what="Two runs from the shipped model's seed and settings (`rgm-jax train "
                     "--preset small --save-every 300 --set keep=20 --set eval_every=150 --set "
                     "figure_every=600 --devices 1`, one core each, side by side): `rrt50` on "
                     "`data/small_v2_rrt50` (the paper's ground truth on the same 10 500 training "
                     "problems, `rgm-jax data build --preset small --ground-truth rrt50`), steps "
                     "1200 and 1800 (the shipped model's 1800 on the corridor: equal data and "
                     "steps); `deep` with `--set n_res=6` on the corridor data, steps 1200 and "
                     "1500 (1500 six-block steps are the shipped model's compute within 6 %: a "
                     "step costs 1.27x by XLA's FLOP count of the lowered step, computed by hand, "
                     "no script prints it). Each exported with statistics recomputed over 64 "
                     "training batches. IoU is against the corridor, so the rrt50 runs' is low by "
                     "construction; the choice is by planning gain. The rule, fixed before, picks "
                     "`deep` at 1500 (`checkpoints/small_deep`); the corridor beats rrt50 at "
                     "equal data and steps. The candidates' paths (logs/cand/..., not kept) were "
                     "shortened to their names by hand; the numbers are the script's."),
        Section("seeds", "A second seed of both arms, on validation",
                "both recipes of the depth table again from a second seed",
                "python experiments/choose_run.py --data data/small_v2_corridor --split val "
                "--per-family 16 --seeds 2 --heuristic-prob 0.45 --checkpoint "
                "checkpoints/small_v2 --checkpoint checkpoints/small_deep --checkpoint "
                "SMALL_SEED1 --checkpoint DEEP_SEED1 --name seeds",
                "seeds.md",
                what="The shipped model's recipe and the deeper one's, each trained again from "
                     "seed 1 (`--set seed=1`, otherwise the commands of their cards: 1800 and "
                     "1500 steps, one core each side by side, 2026-12-18; exported with "
                     "statistics recomputed over 64 training batches), on the problems and seeds "
                     "of the depth table (`ground_truth_depth.md`, whose two rows this table "
                     "repeats). To within 5 %: the two-block recipe 2.47x and 2.39x, the "
                     "six-block 2.92x and 2.49x; unseen families 2.43x / 1.89x against 2.85x / "
                     "2.36x. The deeper one leads in both seeds, by less than its own "
                     "seed-to-seed spread; on test (seed 0 only) it trailed on the unseen "
                     "families. SMALL_SEED1 and DEEP_SEED1 are the table's `logs/seed1/...` "
                     "exports (not kept in the repository)."),
        Section("heuristic_prob_deep", "heuristic_prob for the deeper candidate, on validation",
                "three heuristic_prob for `checkpoints/small_deep`, on the problems of the "
                "shipped model's sweep",
                "python experiments/heuristic_prob.py --checkpoint checkpoints/small_deep --data "
                "data/small_v2_corridor --split val --per-family 12 --seeds 4 --probs "
                "0.3,0.45,0.6 --modes '' --name heuristic_prob_deep",
                "heuristic_prob_deep.md",
                what="`checkpoints/small_deep` (six residual blocks, 1500 steps) on the same "
                     "problems and seeds as the shipped model's sweep "
                     "(`heuristic_prob_small.md`): the rule picks 0.45 for it too. On these 60 "
                     "problems it is level with the shipped model (2.73x against 2.70x to within "
                     "5 % at 0.45, 3.39x against 3.24x at 0.6), where the 80 of the seeds table "
                     "(`seeds.md`) gave it 2.92x against 2.47x: the gap is within the sampling of "
                     "problems."),
        Section("heuristic_prob_wide", "heuristic_prob for the widest, best-IoU candidate, on "
                "validation",
                "three heuristic_prob for the capacity table's wide run, on the same problems",
                "python experiments/heuristic_prob.py --checkpoint CANDIDATE --data "
                "data/small_v2_corridor --split val --per-family 12 --seeds 4 --probs "
                "0.3,0.45,0.6 --modes '' --name heuristic_prob_wide",
                "heuristic_prob_wide.md",
                what="The wide run's step 2000 (`wide_2000` of the capacity table) at three "
                     "heuristic_prob, on the same problems and seeds as the shipped model's sweep "
                     "(`heuristic_prob_small.md`)."),
        Section("heuristic_prob_small", "heuristic_prob for the shipped model, on validation, "
                "beside the wide one",
                "heuristic_prob for v2 on the wide one's problems: the evaluation's default",
                "python experiments/heuristic_prob.py --checkpoint checkpoints/small_v2 --data "
                "data/small_v2_corridor --split val --per-family 12 --seeds 4 --probs "
                "0.3,0.45,0.6 --modes '' --name heuristic_prob_small",
                "heuristic_prob_small.md",
                what="The model then shipped (`checkpoints/small_v2`) on the same problems and "
                     "seeds: the rule now picks 0.45 for it, where the earlier sweep (pilot A at "
                     "600 steps, `heuristic_prob.md`) picked 0.3; the test evaluation's default "
                     "is 0.45 since."),
        Section("recurrence", "The recurrence step by step, eval against train mode",
                "every recurrent step's IoU in eval and train mode",
                "python experiments/recurrence.py --data data/small_v2_corridor --split val "
                "--checkpoint checkpoints/small_v1 --checkpoint RUN_A ... --name recurrence",
                "recurrence.md",
                what="IoU of every step's heuristic with the ground truth, with running averages "
                     "(eval), and with each batch's own statistics (train), for the previous "
                     "model and the pilots; steps past T show what T_infer > T would give."),
        Section("recurrence_recomputed", "Recomputed statistics",
                "running averages against statistics recomputed at the final parameters",
                "python experiments/recurrence.py --data data/small_v2_corridor --split val "
                "--checkpoint RUN_A@600 --extra 0 --recompute 64 --name recurrence_recomputed",
                "recurrence_recomputed.md",
                what="Pilot A with its running averages, with statistics recomputed at its final "
                     "params over 64 training batches (`train.recompute_stats`), and in train "
                     "mode."),
        Section("heuristic_prob", "How to sample the heuristic: how often and from which "
                "distribution, on validation",
                "how often and from which distribution HRRT* samples the heuristic",
                "python experiments/heuristic_prob.py --checkpoint RUN_A@600 --data "
                "data/small_v2_corridor --split val --per-family 12 --seeds 4",
                "heuristic_prob.md",
                what="HRRT* with pilot A's heuristic at several heuristic_prob (1 - the paper's "
                     "P_h) and three sampling distributions (`PlannerConfig.heuristic_mode`): the "
                     "evaluation's are chosen here."),
        Section("budget", "The planning budget, chosen on validation",
                "RRT*'s success against the budget: the evaluation's budget",
                "python experiments/budget.py --data data/small_v2_corridor",
                "budget.md",
                what="RRT*'s success at a first path and at 5 % of the optimum against the "
                     "budget, on the validation split of the `small` dataset (corridor build): "
                     "the evaluation's budget is the smallest at which every family but mazes "
                     "reaches 5 % in at least 90 % of runs."),
        Section("ablations", "Ablations at a short budget (the previous data)",
                "T = 1, one discriminator, corridor ground truth, at a short budget (before a "
                "validation split)",
                "python experiments/ablations.py --data data/small_v1 --split test --iterations "
                "4000 --steps 400 --per-family 8",
                "ablations.md",
                what="T = 1, one discriminator, corridor ground truth, each against the "
                     "configured model. With T = 1 the paper's step weights (i - 1)^2 / T^2 are "
                     "all 0, so that model has no adversarial term at all. Made before the "
                     "dataset had a validation split, on small_v1's test problems: the choices it "
                     "informs are to be made again on validation."),
        Section("loss_choice", "Which losses train `small`",
                "the paper's losses against the options (before a validation split)",
                "python experiments/loss_choice.py --data data/small_v1",
                "loss_choice.md",
                what="The paper's losses against the options, same seed and batches. Made before "
                     "the dataset had a validation split (scored on small_v1's test split); a "
                     "rerun on a dataset with one scores on validation."),
    ]),
    ("The model's cost", [
        Section("model_bench", "Model train-step cost",
                "each preset's train step: parameters, FLOPs, compile and step time, memory, "
                "sweeps, the PyTorch peer",
                "python experiments/model_bench/bench_model.py",
                "model_bench.md",
                what="With the PyTorch peer (`experiments/model_bench/torch_peer.py`) where torch "
                     "is installed."),
        Section("step_variants", "The train step against variants that undo one of its choices",
                "XLA's defaults, JAX's own BatchNorm derivative and direct stride-2 convolutions, "
                "each against the shipped step",
                "python experiments/model_bench/step_variants.py --rounds 7",
                "step_variants.md",
                what="The step as `train.py` compiles it against XLA's defaults, JAX's own "
                     "derivative of BatchNorm and the discriminators' stride-2 convolutions "
                     "unfolded (docs/model.md, \"XLA options\", \"BatchNorm's gradient\" and "
                     "\"Stride-2 convolutions\")."),
        Section("conv_layers", "Each convolution against PyTorch's",
                "every convolution alone, XLA's kernel and the taps against PyTorch's oneDNN",
                "python experiments/model_bench/conv_layers.py --presets small,paper --rounds 11",
                "conv_layers.md",
                what="Every convolution kind of a preset alone at its shape in the step, forward "
                     "pass and both gradients, XLA's kernel (and the thin convolutions' taps) "
                     "against oneDNN's (docs/model.md, \"Each convolution against PyTorch's\")."),
        Section("thin_conv_step", "Thin convolutions by taps against XLA's: the train step",
                "thin convolutions by taps against XLA's in the train step",
                "python experiments/model_bench/step_variants.py --presets small,paper --rounds "
                "15 --variants \"direct thin convs\" --out experiments/results/thin_conv/step",
                "thin_conv/step/step_variants.md",
                what="docs/model.md, \"Thin convolutions\"."),
        Section("thin_conv_generate", "Thin convolutions by taps against XLA's: G's forward pass",
                "thin convolutions by taps against XLA's in G's forward pass",
                "python experiments/model_bench/step_variants.py --program generate --presets "
                "small,paper --rounds 21 --variants \"direct thin convs\" --out "
                "experiments/results/thin_conv/generate",
                "thin_conv/generate/step_variants.md",
                what="`train.generate`, the heuristic that inference and the planner read, "
                     "compiled with XLA's defaults as it then was; "
                     "`thin_conv/generate_jit/step_variants.md` has `small` with the step's "
                     "compiler options, as `generate_jit` compiles it."),
        Section("generate_options", "G's inference (`train.generate`) with the step's compiler "
                "options against XLA's defaults",
                "the heuristic's inference as `generate_jit` compiles it, against XLA's defaults",
                "python experiments/model_bench/step_variants.py --program generate --presets "
                "small,paper --rounds 21 --variants \"XLA defaults\" --out "
                "experiments/results/generate_options",
                "generate_options/step_variants.md",
                what="`generate_options/batch64/step_variants.md` has `small` at batch 64 "
                     "(docs/model.md, \"XLA options\")."),
        Section("step_parts", "The train step's parts against PyTorch",
                "G's and D1's passes and the whole step, JAX beside PyTorch",
                "python experiments/model_bench/step_parts.py",
                "step_parts.md",
                what="Whole networks timed in both frameworks side by side, where the thunk "
                     "profile (`profile_step.md`) undercounts the convolutions (docs/model.md)."),
        Section("profile_step", "Where the train step's time goes",
                "every XLA:CPU thunk of the step, by network, layer and kind",
                "python experiments/model_bench/profile_step.py",
                "profile_step.md",
                what="Every XLA:CPU thunk of the profiled steps, matched to the HLO instruction "
                     "and the layer it came from (docs/model.md)."),
        Section("devices", "Data-parallel scaling (CPU simulation) and the paper preset per device",
                "the data-parallel step and planner against device count (simulated on the CPU)",
                "python experiments/bench_devices.py",
                "devices.md"),
        Section("f32_equivalence", "float32 against float64: why the equivalence tests run in "
                "float64",
                "the 4-device and the 1-device step in float32 and float64: why the tests run in "
                "float64",
                "python experiments/f32_equivalence.py",
                "f32_equivalence.md",
                what="The 4-device and the 1-device train step, each in float32 and float64, "
                     "against the float64 1-device step; docs/model.md explains the columns."),
    ]),
    ("The planner's and the pipeline's speed", [
        Section("planner_bench", "Planner speed",
                "the jnp planner against OMPL's RRTstar and a NumPy RRT*, first at the "
                "evaluation's configuration",
                "python experiments/bench_planner.py",
                "bench.md",
                what="The headline is the evaluation's own configuration (its first table); the "
                     "fixed-map rows below it are the earlier benchmark, kept for its history."),
        Section("eval_planner_time", "The evaluation's planner time, before and after runs stop "
                "at their target",
                "`rgm-jax eval`'s planning time before and after runs stop at their target",
                "python experiments/eval_planner_time.py --data data/small_v2_corridor --old "
                "31de06e",
                "eval_planner_time.md",
                what="The planning runs of `rgm-jax eval` on the validation split, with the code "
                     "before issue 34 (runs to the whole budget, odd buffers worked on whole) and "
                     "with this checkout's defaults (a run stops within 5 % of its optimum and "
                     "its slot takes the next run; any buffer worked on by its used prefix), the "
                     "same inputs and keys."),
        Section("planner_codegen", "The planner's programs under XLA:CPU's defaults and with its "
                "fusion emitters off",
                "faster compiles, slower calls, the same results: why the planner keeps XLA's "
                "defaults",
                "python experiments/planner_codegen.py --rounds 5",
                "planner_codegen.md",
                what="Faster compiles, slower calls, other results bit for bit: the planner keeps "
                     "XLA's defaults (docs/planner.md, \"Decisions\")."),
        Section("geometry_bench", "Exact geometry speed",
                "the numpy/scipy exact geometry the evaluation and the ground truth use",
                "python experiments/bench_geometry.py",
                "geometry_bench.md",
                what="The numpy/scipy geometry the evaluation and the ground truth use (the tests "
                     "once asserted these times; speed belongs here)."),
        Section("data_bench", "Dataset pipeline speed",
                "ground truth per problem, the batch iterator, a dataset build",
                "python experiments/bench_data.py",
                "data_bench.md", figures=("map_families.png", "ground_truth.png")),
    ]),
]
SECTIONS = [s for _, part in PARTS for s in part]
# shown in full at the top of RESULTS.md: the evaluation of the model that ships, the model
# study's one read of the test split that chose it, and the same evaluation of the model before
HEADLINES = ("eval_v3", "model_study_test", "eval")


def page_path(s: Section) -> Path:
    return PAGES / f"{s.name}.md"


def _body(s: Section, subhead: str, figures_at: str) -> list[str]:
    """The section under its heading: the command, what its table shows, the script's table
    with its own title dropped (the heading replaces it) and its subheadings at ``subhead``,
    then its figures (``figures_at``: the way from the file that shows them to results/)."""
    lines = [f"`{s.command}`", ""]
    if s.what:
        lines += [s.what, ""]
    f = RES / s.table
    if f.exists():
        body = f.read_text().strip().splitlines()
        if body and body[0].startswith("# "):
            body = body[1:]
        lines += [subhead + ln[3:] if ln.startswith("## ") else ln for ln in body] + [""]
    else:
        lines += ["Not run yet.", ""]
    return lines + [f"![{fig}]({figures_at}{fig})" for fig in s.figures if (RES / fig).exists()]


def page(s: Section) -> str:
    lines = [f"# {s.title}", "",
             f"One section of [the results](../../RESULTS.md), written by `python "
             f"experiments/make_results.py` from `experiments/results/{s.table}`, the table its "
             "script wrote.", "", *_body(s, "## ", "../")]
    return "\n".join(lines).rstrip() + "\n"


def index_line(s: Section) -> str:
    return f"- [{s.title}](results/sections/{s.name}.md): {s.gist}"


def results_md() -> str:
    by_name = {s.name: s for s in SECTIONS}
    lines = ["# Results", "",
             "Generated by `python experiments/make_results.py` from `experiments/results/`; "
             "each table is the one its script wrote, with the command that made it. Unless a "
             "section says otherwise the machine is the project's 2-core CPU (no GPU was lent "
             "to the sessions that ran them).", "",
             "The headline sections come first; then [every experiment](#every-experiment), a "
             "line each, linking its page under `results/sections/` (its command, what it "
             "shows, its tables).", ""]
    for n in HEADLINES:
        s = by_name[n]
        lines += [f"## {s.title}", "", *_body(s, "### ", "results/"), ""]
    lines += ["## Every experiment", ""]
    for part, sections in PARTS:
        lines += [f"### {part}", "", *map(index_line, sections), ""]
    ckpt = HERE.parent / "checkpoints" / "small_v2" / "config.json"
    if ckpt.exists():
        cfg = json.loads(ckpt.read_text())
        step = max(int(p.name) for p in ckpt.parent.iterdir() if p.name.isdigit())
        lines += ["## The checkpoint these used", "",
                  f"`checkpoints/small_v2/`: model `{cfg['model']['name']}`, step {step} at batch "
                  f"{cfg['run']['batch_size']} (`checkpoints/small_v2/README.md` has the command "
                  "and the choices). Sections that name `small_v1` used the model before it, "
                  "`checkpoints/small_v1/`. `checkpoints/small` has shipped v3 since 2026-12-24 "
                  "(the model study, `docs/model.md`); sections that use it say so.", ""]
    return "\n".join(lines).rstrip() + "\n"


def main() -> None:
    PAGES.mkdir(exist_ok=True)
    for s in SECTIONS:
        page_path(s).write_text(page(s))
    for stale in set(PAGES.glob("*.md")) - {page_path(s) for s in SECTIONS}:
        stale.unlink()
    (HERE / "RESULTS.md").write_text(results_md())
    if HEADLINE_EVAL.exists():
        write_readme_table(json.loads(HEADLINE_EVAL.read_text()))


README = HERE.parent / "README.md"
HEADLINE_EVAL = RES / "eval_v3" / "eval.json"  # the shipped model's evaluation
MARK = ("<!-- results table: experiments/make_results.py writes it from eval_v3/eval.json -->",
        "<!-- end of results table -->")
LABELS = {"seen": "seen families", "unseen": "unseen families", "mpd": "MPD (never trained on)"}


def readme_table(ev: dict) -> str:
    """The README's headline table: per group, what it rests on and HRRT*'s speedups beside
    the oracle's, success at the budget, and the heuristic's quality."""
    from rgm_jax.evaluate.report import fmt_ratio_of_means, fmt_speedup

    rows = ["| group | maps | problems | runs | HRRT* first solution | HRRT* within 5 % | "
            "HRRT* within 5 %, ratio of means | oracle first | oracle within 5 % | "
            "success 5 % RRT* / HRRT* | safe and connected | IoU |", "| --- " * 12 + "|"]
    for g, label in LABELS.items():
        r = ev["groups"].get(g)
        if r is None:
            continue
        m = r["methods"]
        orc = m["hrrt_star_oracle"]
        ok = lambda k, m=m: m[k]["success_at_budget"]["near_optimal"]  # noqa: E731
        rows.append(f"| {label} | {r['maps']} | {r['problems']} | {r['runs']} | "
                    f"{fmt_speedup(r['first_solution_speedup'])} | "
                    f"{fmt_speedup(r['near_optimal_speedup'])} | "
                    f"{fmt_ratio_of_means(r['near_optimal_speedup'])} | "
                    f"{orc['first_solution_speedup']['median']:.2f} | "
                    f"{orc['near_optimal_speedup']['median']:.2f} | "
                    f"{ok('rrt_star'):.2f} / {ok('hrrt_star'):.2f} | "
                    f"{r['heuristic']['safe_and_connected']:.2f} | {r['heuristic']['iou']:.2f} |")
    return "\n".join(rows)


WALL_MARK = ("<!-- wall-time table: experiments/make_results.py writes it from "
             "eval_v3/eval.json -->",
             "<!-- end of wall-time table -->")


def readme_wall_table(ev: dict) -> str:
    """The README's wall-time headline: per method and group, milliseconds a problem to
    within 5 % (mean [95 %], the heuristic's time included) with success at 5 %, and to a
    first path (mean)."""
    from rgm_jax.evaluate.report import METHOD_LABELS, fmt_estimate

    groups = [(g, label) for g, label in LABELS.items() if g in ev["groups"]]
    head = " | ".join(f"{label}: {ev['groups'][g]['problems']} problems, "
                      f"{ev['groups'][g]['runs']} runs" for g, label in groups)
    rows = [f"| method | {head} |", "| --- " * (len(groups) + 1) + "|"]
    for m, label in METHOD_LABELS.items():
        cells = []
        for g, _ in groups:
            t = ev["groups"][g].get("wall_time", {}).get(m)
            n = None if t is None else t["near_optimal"]
            cells.append("n/a" if t is None else
                         f"{fmt_estimate(n, '{:.0f}')} ({n['success']:.2f}); "
                         f"first {t['first']['mean']:.0f}")
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _replace_between(text: str, mark: tuple[str, str], body: str) -> str:
    if mark[0] not in text or mark[1] not in text:
        raise SystemExit(f"{README}: the table markers are missing ({mark[0]!r})")
    head, rest = text.split(mark[0], 1)
    _, tail = rest.split(mark[1], 1)
    return f"{head}{mark[0]}\n{body}\n{mark[1]}{tail}"


def write_readme_table(ev: dict) -> None:
    text = _replace_between(README.read_text(), MARK, readme_table(ev))
    if ev["groups"] and all("wall_time" in r for r in ev["groups"].values()):
        text = _replace_between(text, WALL_MARK, readme_wall_table(ev))
    README.write_text(text)


if __name__ == "__main__":
    main()
