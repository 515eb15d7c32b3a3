"""The trade-off study's declared selection rule and its script, on hand-made runs."""
import csv
import json
import subprocess
import sys
from pathlib import Path

from torchrl_bies.evaluation.tradeoff import select, weight_trend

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
    # a variant rule 1 excludes, or one the run order leaves out, is not waited for on the tasks it lacks
    done = select({**finals, "v4_sgd": {"a": 27.0}}, bc, exploit, trend, tasks,
                  ["v1_sgd", "v3_adam", "v4_sgd", "v5_adam_nocrn"], left_out=("v5_adam_nocrn",))
    assert done["complete"] and done["ranking"] == ["v1_sgd", "v3_adam"]
    assert [r["left_out"] for r in done["rows"]] == [False, False, False, True]


def test_weight_trend_without_a_weight_and_with_a_flat_one():
    assert weight_trend([{"eval_score": "1"}])["trends"] is None
    flat = [{"alpha": "0.47", "multiplier": ""} for _ in range(100)]
    assert weight_trend(flat)["trends"] is False


def _run(root: Path, task: str, algo: str, final: float, model: float | None, alphas=None):
    d = root / task / algo / "seed0"
    d.mkdir(parents=True)
    env, level = task.split("-", 1)
    (d / "summary.json").write_text(json.dumps({"env": env, "level": level, "algo": algo, "seed": 0,
                                                "final_score": final, "best_score": final, "model_score": model,
                                                "data_digest": "abc"}))
    with open(d / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["iteration", "alpha", "multiplier", "eval_score"])
        w.writeheader()
        for i, a in enumerate(alphas or [], 1):
            w.writerow({"iteration": i, "alpha": a, "multiplier": "", "eval_score": final if i == len(alphas) else ""})


def test_script_prints_the_screening_and_the_partial_verdict(tmp_path):
    _run(tmp_path, "hopper-medium", "bc", 37.6, None)
    _run(tmp_path, "hopper-medium", "es_wp_sgd_decay", 60.0, 70.0, [1.0] * 40)
    _run(tmp_path, "hopper-medium", "bies_smf_sgd", 80.0, 90.0, [0.3] * 20 + [0.6] * 20)
    out = tmp_path / "t.md"
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "tradeoff_study.py"), "--archive", str(tmp_path),
                           "--reference", str(tmp_path / "none"), "--out", str(out), "--plot", str(tmp_path / "w.png")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = out.read_text()
    assert "| `bies_smf_sgd` | 80.0 | 80.0 | 90.0 | +10.0 | 0.30 → 0.60 | – → – | yes |" in text
    assert "| `bies_smf_sgd` | `es_wp_sgd_decay` | 1/7 | not yet | 1 | 80.0 | 1 |" in text
    assert "Partial screening" in text and (tmp_path / "w.png").stat().st_size > 0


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
