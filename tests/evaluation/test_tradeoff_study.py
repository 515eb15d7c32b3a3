"""The trade-off study's declared selection rule and its script, on hand-made runs."""
import csv
import json
import subprocess
import sys
from pathlib import Path

from torchrl_bies.evaluation.tradeoff import acceptance, held_out, linear_check, select, weight_trend

REPO = Path(__file__).resolve().parents[2]


def test_selection_rule_eligibility_wins_and_ties():
    tasks = ["a", "b"]
    bc = {"a": 30.0, "b": 40.0}
    finals = {"es_wp_sgd_decay": {"a": 50.0, "b": 50.0}, "es_wp_adam_crn": {"a": 60.0, "b": 45.0},
              "v1_sgd": {"a": 56.0, "b": 53.0},    # beats its SGD baseline on both (mean 54.5)
              "v2_adam": {"a": 70.0, "b": 90.0},   # higher scores, but exploits the model on b
              "v3_adam": {"a": 61.5, "b": 46.5},   # beats the Adam baseline on both, mean 54.0
              "v4_sgd": {"a": 27.0, "b": 60.0}}    # below BC − 2 on a
    exploit = {"v2_adam": {"b": 45.0}, "v1_sgd": {"a": 10.0}}
    trend = {"v1_sgd": {"a": True, "b": False}}
    out = select(finals, bc, exploit, trend, tasks, ["v1_sgd", "v2_adam", "v3_adam", "v4_sgd"])
    rows = {r["variant"]: r for r in out["rows"]}
    assert not rows["v2_adam"]["eligible"] and "M − E = +45.0" in rows["v2_adam"]["why_not"][0]
    assert not rows["v4_sgd"]["eligible"] and "BC" in rows["v4_sgd"]["why_not"][0]
    assert rows["v1_sgd"]["wins"] == 2 and rows["v3_adam"]["wins"] == 2
    assert out["ranking"] == ["v1_sgd", "v3_adam"]  # same wins: the higher mean first
    partial = select(finals, bc, exploit, trend, tasks + ["c"], ["v1_sgd"])
    assert not partial["complete"] and partial["ranking"] == []
    no_baseline = {k: v for k, v in finals.items() if k != "es_wp_adam_crn"}  # its ES w/p has not run: not 0 wins
    waiting = select(no_baseline, bc, exploit, trend, tasks, ["v3_adam"])
    assert not waiting["complete"] and waiting["rows"][0]["missing"] == ["a", "b"]
    # a variant rule 1 excludes, or one the run order leaves out, is not waited for on the tasks it lacks
    done = select({**finals, "v4_sgd": {"a": 27.0}}, bc, exploit, trend, tasks,
                  ["v1_sgd", "v3_adam", "v4_sgd", "v5_adam_nocrn"], left_out=("v5_adam_nocrn",))
    assert done["complete"] and done["ranking"] == ["v1_sgd", "v3_adam"]
    assert [r["left_out"] for r in done["rows"]] == [False, False, False, True]


def test_weight_trend_without_a_weight_and_with_a_flat_one():
    assert weight_trend([{"eval_score": "1"}])["trends"] is None
    flat = [{"alpha": "0.47", "multiplier": ""} for _ in range(100)]
    assert weight_trend(flat)["trends"] is False


def _run(root: Path, task: str, algo: str, final: float, model: float | None, alphas=None, seed: int = 0,
         digest: str | None = "abc", multipliers=None):
    d = root / task / algo / f"seed{seed}"
    d.mkdir(parents=True)
    env, level = task.split("-", 1)
    summary = {"env": env, "level": level, "algo": algo, "seed": seed, "final_score": final, "best_score": final,
               "model_score": model, "dataset": f"torchrl_bies/{env}/{level}-v1"}
    (d / "summary.json").write_text(json.dumps(summary | ({"data_digest": digest} if digest else {})))
    with open(d / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["iteration", "alpha", "multiplier", "eval_score"])
        w.writeheader()
        for i, a in enumerate(alphas or [], 1):
            w.writerow({"iteration": i, "alpha": a, "multiplier": "" if multipliers is None else multipliers[i - 1],
                        "eval_score": final if i == len(alphas) else ""})


def test_script_prints_the_screening_and_the_partial_verdict(tmp_path):
    _run(tmp_path, "hopper-medium", "bc", 37.6, None)
    _run(tmp_path, "hopper-medium", "es_wp_sgd_decay", 60.0, 70.0, [1.0] * 40)
    _run(tmp_path, "hopper-medium", "bies_smf_sgd", 80.0, 90.0, [0.3] * 20 + [0.6] * 20)
    first = tmp_path.with_name(tmp_path.name + "_first")  # the first edition's archive, beside the study's
    _run(first, "hopper-medium", "es_wp", 98.0, 99.0, [1.0] * 40, digest=None)  # no digest: not shown
    out = tmp_path / "t.md"
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "tradeoff_study.py"), "--archive", str(tmp_path),
                           "--reference", str(first), "--out", str(out), "--plot", str(tmp_path / "w.png")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = out.read_text()
    assert "| `bies_smf_sgd` | 80.0 | 80.0 | 90.0 | +10.0 | 0.30 → 0.60 | – → – | yes |" in text
    assert "| `bies_smf_sgd` | `es_wp_sgd_decay` | 1/7 | not yet | 1 | 80.0 | 1 |" in text
    assert "Partial screening" in text and (tmp_path / "w.png").stat().st_size > 0
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "tradeoff_study.py"), "--archive", str(tmp_path),
                           "--reference", str(first), "--weight-plot", str(tmp_path / "weight.png")],
                          capture_output=True, text=True, timeout=300)
    assert "no winner yet" in proc.stdout and not (tmp_path / "weight.png").exists()  # nothing to draw before rule 3
    assert "data `torchrl_bies/hopper/medium-v1` (second edition), digest abc" in text and "98.0" not in text
    assert "First edition's `es_wp` on `torchrl_bies/hopper/medium-v1`: not shown" in text


def test_paper_numbers_reproduce_the_papers_table2_means_and_fill_its_columns():
    """docs/paper_numbers.csv (transcribed from the paper's Tables 2-4): its 12-task means are the paper's totals,
    which is how its flattened table's columns were told apart; Table 2 shows them beside ours."""
    from torchrl_bies.evaluation.paper import PAPER_REFERENCE, PAPER_TABLES, load_paper_numbers, paper_table

    paper = load_paper_numbers(REPO / "docs" / "paper_numbers.csv")
    tasks, methods = PAPER_TABLES["Table 2: the 12 D4RL-style tasks"]
    totals = {"bies": 42.8, "bies_k500": 40.8, "mopo": 36.6, "mopo_k500": 23.7, "como_cma_es": 40.1, "mbpo": 23.5,
              "bear": 39.8, "brac_v": 31.4, "bco": 40.45}
    for m, total in totals.items():
        vals = [paper[(e, lv, m)][0] for e, lv in tasks]
        assert abs(sum(vals) / len(vals) - total) <= 0.06, m  # the paper rounds its totals (CMA-ES: 40.05 → 40.1)
    table = paper_table([], tasks, methods, paper, PAPER_REFERENCE)
    header = table.splitlines()[0]
    assert all(f"paper: {m}" in header for m in ("bies", "es_wp", "bies_no_bc", "mopo", "como_cma_es", *PAPER_REFERENCE))


def test_rule3_takes_the_top_two_and_waits_for_their_held_out_runs():
    finals = {1: {"a_sgd": {"t": 50.0, "u": 10.0}, "b_sgd": {"t": 40.0, "u": 30.0}, "c_sgd": {"t": 99.0, "u": 99.0}},
              2: {"a_sgd": {"t": 52.0, "u": 12.0}, "b_sgd": {"t": 38.0}}}
    for s in (1, 2):  # every (task, seed) also needs BC's and the same-family ES w/p's run
        finals[s].update({"bc": {"t": 1.0, "u": 1.0}, "es_wp_sgd_decay": {"t": 2.0, "u": 2.0}})
    out = held_out(finals, ["a_sgd", "b_sgd", "c_sgd"], ["t", "u"])  # c is third: its scores do not count
    assert out["top_two"] == ["a_sgd", "b_sgd"]
    assert out["missing"] == {"a_sgd": [], "b_sgd": [("u", 2)], "es_wp_sgd_decay": [], "bc": []}
    assert out["winner"] is None
    finals[2]["b_sgd"]["u"] = 28.0
    out = held_out(finals, ["a_sgd", "b_sgd", "c_sgd"], ["t", "u"])
    assert out["means"] == {"a_sgd": 31.0, "b_sgd": 34.0} and out["winner"] == "b_sgd"
    assert held_out(finals, [], ["t"])["winner"] is None  # rule 2 has not ranked


def test_rule3_names_no_winner_while_a_pair_lacks_bc_or_es_wp():
    """The note of 2026-12-25 00:55: until all 14 (task, seed) pairs have their four runs, no winner."""
    finals = {s: {"a_sgd": {"t": 50.0}, "b_adam": {"t": 40.0}, "bc": {"t": 1.0}, "es_wp_sgd_decay": {"t": 2.0},
                  "es_wp_adam_crn": {"t": 3.0}} for s in (1, 2)}
    assert held_out(finals, ["a_sgd", "b_adam"], ["t"])["winner"] == "a_sgd"
    for missing in ("bc", "es_wp_sgd_decay", "es_wp_adam_crn"):  # each variant's own family, and BC
        partial = {s: {k: v for k, v in f.items() if not (s == 2 and k == missing)} for s, f in finals.items()}
        out = held_out(partial, ["a_sgd", "b_adam"], ["t"])
        assert out["winner"] is None and out["missing"][missing] == [("t", 2)]


def test_acceptance_reads_means_over_seeds_the_guard_bc_trends_and_collapse():
    tasks = ["hopper-medium", "a", "b"]
    finals = {s: {"w_adam": {"hopper-medium": 95.0, "a": 50.0 + s, "b": 20.0},
                  "es_wp_adam_crn": {"hopper-medium": 98.0, "a": 45.0, "b": 25.0},
                  "bc": {"hopper-medium": 40.0, "a": 10.0, "b": 21.0}} for s in (0, 1, 2)}
    trend = {s: {"w_adam": {"hopper-medium": True, "a": s > 0, "b": False}} for s in (0, 1, 2)}
    exploit = {2: {"w_adam": {"a": 41.0, "b": 39.0}}}
    out = acceptance(finals, exploit, trend, "w_adam", tasks)
    rows = {r["task"]: r for r in out["rows"]}
    assert out["baseline"] == "es_wp_adam_crn" and rows["a"]["winner"] == 51.0 and out["complete"]
    assert out["wins"] == 1 and out["of"] == 2 and out["beats"] is False  # 1 of 2 < 5
    assert out["guard"] is False  # 95 < 98 − 2
    assert out["above_bc"] is False  # b: 20 < 21
    assert [rows[t]["trends"] for t in tasks] == [True, True, False] and out["trends"] is True  # 2 of 3 tasks
    assert not out["no_collapse"] and out["collapsed"] == [("a", 2, 41.0)]
    del finals[2]["bc"]["b"]
    partial = acceptance(finals, exploit, trend, "w_adam", tasks)
    assert not partial["complete"] and partial["beats"] is partial["guard"] is partial["above_bc"] is None
    assert partial["no_collapse"] is False  # a collapse already seen stays one


def test_script_reports_rule3_and_the_acceptance_once_the_screening_ranks(tmp_path):
    import scripts.tradeoff_study as study  # the declared tasks and variants

    for task in study.TASKS:
        _run(tmp_path, task, "bc", 10.0, None)
        _run(tmp_path, task, "es_wp_sgd_decay", 50.0, 50.0, [1.0] * 40)
        _run(tmp_path, task, "es_wp_adam_crn", 50.0, 50.0, [1.0] * 40)
        _run(tmp_path, task, "bies_smf_sgd", 52.0, 52.0, [0.5] * 20 + [0.3] * 20)
        _run(tmp_path, task, "bies_con_sgd", 51.0, 51.0, [0.5] * 40)
        for seed in (1, 2):
            _run(tmp_path, task, "bc", 10.0, None, seed=seed)
            _run(tmp_path, task, "es_wp_sgd_decay", 50.0, 50.0, [1.0] * 40, seed=seed)
            _run(tmp_path, task, "bies_smf_sgd", 40.0, 40.0, [0.5] * 40, seed=seed)
            _run(tmp_path, task, "bies_con_sgd", 60.0, 60.0, [0.5] * 20 + [0.2] * 20, seed=seed,
                 multipliers=[1.0] * 20 + [4.0] * 20)  # the constrained rule's λ: the plot's second row
    diverged = tmp_path / "hopper-random" / "bies_smf_sgd" / "seed2" / "summary.json"  # a non-finite final score
    diverged.write_text(json.dumps({**json.loads(diverged.read_text()), "final_score": None}))
    for v in study.VARIANTS:  # every other variant out by rule 1 on its first task
        if v not in ("bies_smf_sgd", "bies_con_sgd") and v not in study.LEFT_OUT:
            _run(tmp_path, study.TASKS[0], v, 1.0, 1.0, [0.5] * 40)
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "tradeoff_study.py"), "--archive", str(tmp_path),
                           "--reference", str(tmp_path / "none"), "--linear", str(tmp_path / "none"),
                           "--weight-plot", str(tmp_path / "weight.png")],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout
    assert (tmp_path / "weight.png").stat().st_size > 0  # the winner's weight, drawn once rule 3 names it
    assert "Ranking: `bies_smf_sgd`, `bies_con_sgd`" in text  # 7 wins each by more than 1: smf's mean is higher
    assert "## Held-out seeds 1–2 (rule 3)" in text and "**Winner (rule 3): `bies_con_sgd`.**" in text
    assert "`bies_smf_sgd`: mean -inf over 14 of 14 runs" in text  # the worst, not a crash or a missing run
    assert "| hopper-medium | 57.0 | 50.0 | 10.0 | 3/3/3 | v1, v1, v1 | yes |" in text  # (51 + 60 + 60) / 3; 2 of 3 trend
    assert "- beats ES w/p in the mean on ≥ 5 of the 6 tasks other than hopper-medium: yes (6; winner − ES w/p: " \
           "ahead walker2d-medium +7.00, hopper-random +7.00" in text and "+7.00; behind none)" in text
    assert "- hopper-medium at most 2 below ES w/p: yes (hopper-medium +7.00)" in text
    assert "- its weight trends on at least half the tasks: yes" in text
    assert "- on the noisy-linear dataset (`none`), ≥ BC in the mean and on every seed: not yet (seed 0: – vs –" in text


def test_linear_check_needs_every_seed_at_or_above_bc_and_the_mean():
    bc = {0: 36.0, 1: 36.0, 2: 36.0}
    assert linear_check({"w": {0: 40.0, 1: 36.0, 2: 50.0}, "bc": bc}, "w")["passes"] is True
    low_seed = linear_check({"w": {0: 90.0, 1: 35.9, 2: 90.0}, "bc": bc}, "w")
    assert low_seed["mean_ok"] and low_seed["every_seed_ok"] is False and low_seed["passes"] is False
    assert linear_check({"w": {0: 40.0, 1: 40.0}, "bc": bc}, "w")["passes"] is None  # seed 2 missing


def test_a_winner_run_without_a_model_score_leaves_the_collapse_check_open():
    f = {s: {"w_sgd": {"a": 60.0}, "es_wp_sgd_decay": {"a": 50.0}, "bc": {"a": 10.0}} for s in (0, 1, 2)}
    scored = {s: {"w_sgd": {"a": 5.0}} for s in (0, 1, 2)}
    assert acceptance(f, scored, {}, "w_sgd", ["a"])["no_collapse"] is True
    del scored[1]["w_sgd"]["a"]  # seed 1 has no final model score: M − E cannot be read, so it cannot pass
    out = acceptance(f, scored, {}, "w_sgd", ["a"])
    assert out["no_collapse"] is None and out["unscored"] == [("a", 1)]
    scored[2]["w_sgd"]["a"] = 41.0  # a collapse seen is a failure whatever is missing
    assert acceptance(f, scored, {}, "w_sgd", ["a"])["no_collapse"] is False


def test_rule3_refuses_runs_of_another_edition_or_of_mixed_datasets():
    from torchrl_bies.evaluation.tradeoff import held_out_data

    v1 = "v1"
    runs = [("hopper-medium", 1, c, v1, "d") for c in ("bc", "es_wp_sgd_decay", "a_sgd")]
    assert held_out_data(runs, ["bc", "es_wp_sgd_decay", "a_sgd"]) == []
    assert held_out_data(runs + [("hopper-medium", 0, "a_sgd", "v0", "e")],
                         ["a_sgd"]) == []  # seed 0 is the screening's, not rule 3's
    assert held_out_data(runs + [("hopper-medium", 2, "other", "x", "e")], ["a_sgd"]) == []  # not a rule-3 config
    bad = held_out_data(runs[:2] + [("hopper-medium", 1, "a_sgd", v1, "e")], ["bc", "es_wp_sgd_decay", "a_sgd"])
    assert bad == ["hopper-medium seed 1: data digests differ (d, e)"]
    assert held_out_data(runs[:2] + [("hopper-medium", 1, "a_sgd", None, "d")], ["a_sgd"]) == \
        ["hopper-medium seed 1: `a_sgd` on None data (not v1)"]  # not one of the project's generated datasets


def test_round2_reads_each_baseline_from_its_declared_archive_and_applies_rules_b_and_c():
    """Round 2 (docs/results_preamble.md, "Study, round 2"): hopper-medium's and walker2d-medium's seed-0 baselines
    are round 2's own v1 runs (round 1's there are v0 and are ignored), the other tasks' round 1's; rule B ranks
    by wins over es_wp_sgd_decay, rule C replaces the default only for a ≥ 1-point held-out gain."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
    import tradeoff_round2 as r2

    def run(task, algo, seed, final):
        env, level = task.split("-", 1)
        return {"env": env, "level": level, "algo": algo, "seed": seed, "final_score": final, "model_score": final}

    round1, round2 = [], []
    for t in r2.TASKS:
        (round2 if t in r2.RERUN else round1).extend([run(t, "bc", 0, 10.0), run(t, "es_wp_sgd_decay", 0, 50.0)])
        round2 += [run(t, "bies_con_sgd_med", 0, 60.0), run(t, "bies_con_sgd_d3", 0, 40.0),
                   run(t, "bies_con_sgd_med_d3", 0, 55.0)]
        round1 += [run(t, "bies_con_sgd", s, 48.0) for s in (1, 2)]
    round1 += [run("hopper-medium", "es_wp_sgd_decay", 0, 99.0)]  # a v0 seed-0 run: must not be read
    finals, bc, _ = r2.seed0_inputs(round1, round2)
    assert finals["es_wp_sgd_decay"]["hopper-medium"] == 50.0 and len(bc) == len(r2.TASKS)
    text = r2.report(round1, round2)
    assert "Rule B picks: `bies_con_sgd_med`." in text and "undecided: 14 held-out runs missing" in text
    round2 += [run(t, "bies_con_sgd_med", s, 48.5) for t in r2.TASKS for s in (1, 2)]
    assert "`algo=bies` stays `bies_con_sgd` (gain below 1)" in r2.report(round1, round2)
    round2 = [r for r in round2 if r["seed"] == 0] + [run(t, "bies_con_sgd_med", s, 49.5) for t in r2.TASKS
                                                    for s in (1, 2)]
    assert "`bies_con_sgd_med` replaces `bies_con_sgd` as `algo=bies`" in r2.report(round1, round2)
