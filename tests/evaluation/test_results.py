"""results.py: a table from fake run directories with known numbers; refuses an empty directory."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_bies.run_identity import group_config_key
from torchrl_bies.evaluation.results import collect_runs, details_table, results_table

REPO = Path(__file__).resolve().parents[2]


def _fake_run(folder, algo, seed, score, env="hopper", level="medium", metrics=True, **extra):
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"env": env, "level": level, "algo": algo, "seed": seed,
                                                     "final_score": score, **extra}))
    if metrics:
        (folder / "metrics.csv").write_text("iteration,eval_score\n1,10\n2,\n3,%s\n" % score)


def test_table_from_known_runs(tmp_path):
    times = {"data_s": 1.0, "smdp_s": 10.0, "bc_s": 2.0, "es_s": 30.0}
    d = {"dataset": "torchrl_bies/hopper/medium-v0"}
    _fake_run(tmp_path / "a" / "bies" / "s0", "bies", 0, 50.0, initial_score=20.0, best_score=70.0, times=times, **d)
    _fake_run(tmp_path / "a" / "bies" / "s1", "bies", 1, 60.0, initial_score=30.0, best_score=80.0,
              times={**times, "es_s": 50.0}, **d)
    _fake_run(tmp_path / "b" / "bc" / "s0", "bc", 0, 40.0, metrics=False, initial_score=40.0, **d)  # a level
    _fake_run(tmp_path / "b" / "mopo" / "s0", "mopo", 0, 30.0, level="random")  # no dataset id recorded
    runs = collect_runs([tmp_path / "a", tmp_path / "b"])
    md, rows = results_table(runs)
    assert "| dataset | env | dataset id | bc | bies | mopo |" in md
    assert "| medium | hopper | torchrl_bies/hopper/medium-v0 | 40.0 (1) | 55.0 ± 5.0 (2) | – |" in md
    assert "| random | hopper | – | – | – | 30.0 (1) |" in md
    assert rows[0][:6] == ["dataset", "env", "dataset_id", "bc_mean", "bc_std", "bc_n"]
    assert [r["curve"] for r in runs if r["algo"] == "bc"] == [[(0.0, 40.0)]]
    assert [r["curve"] for r in runs if r["seed"] == 0 and r["algo"] == "bies"] == [[(0.0, 20.0), (1.0, 10.0),
                                                                                     (3.0, 50.0)]]
    details = details_table(runs)
    # start 25 ± 5, final 55 ± 5, best 75 ± 5, no model return / alpha, stages, total 43 and 63 -> 53 ± 10
    assert ("| medium | hopper | torchrl_bies/hopper/medium-v0 | bies | 2 | 25.0 ± 5.0 | 55.0 ± 5.0 | 75.0 ± 5.0 | "
            "– | – | 1.0 ± 0.0 | 10.0 ± 0.0 | 2.0 ± 0.0 | 40.0 ± 10.0 | 53.0 ± 10.0 |") in details
    assert details.index("| medium | hopper | torchrl_bies/hopper/medium-v0 | bc |") < details.index(
        "| medium | hopper | torchrl_bies/hopper/medium-v0 | bies |")
    preamble = tmp_path / "pre.md"
    preamble.write_text("# Results\n\n    python examples/bies.py env=hopper data=medium\n")
    out = tmp_path / "out" / "results"  # a folder
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "a"),
                           str(tmp_path / "b"), "--out", str(out), "--preamble", str(preamble), "--paper-tables"],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert (out / "results.csv").is_file() and not out.with_suffix(".md").exists()  # inside the folder
    text = (out / "results.md").read_text()
    assert text.startswith("# Results") and "| medium | hopper | torchrl_bies/hopper/medium-v0 | bies | 2 |" in text
    assert "![hopper-medium](results_curves/hopper-medium.png)" in text
    diagnostics = text[text.index("### Diagnostics per task"):]  # gains 30, 30; drops 20, 20; no α, cos or model
    assert "| hopper-medium | bies | 2 | 55.0 | +30.0 | 20.0 [20.0, 20.0] | – | – | – | – | – |" in diagnostics
    assert "### Ablation" not in text  # no es_wp_sgd runs: no section
    assert "every method under the name its runs were made with.\n" in text  # no alias runs: no alias sentence
    _fake_run(tmp_path / "b" / "alias" / "s2", "bies_ars_alive_sgd", 2, 65.0)  # the default's config, α-study name
    out = tmp_path / "docs" / "table.md"  # a Markdown file: the others beside it
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "a"),
                           str(tmp_path / "b"), "--out", str(out)], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert ("its runs under the name of the same configuration, `bies_ars_alive_sgd`, are in their own column, "
            "and the paper's tables below count both as `bies`.") in out.read_text()
    assert "![hopper-medium](table_curves/hopper-medium.png)" in out.read_text()
    assert (out.parent / "table.csv").is_file()
    assert (out.parent / "table_curves" / "hopper-medium.png").read_bytes()[:4] == b"\x89PNG"


def test_the_optimiser_ablation_has_its_own_table_verdicts_and_diagnostics(tmp_path):
    for algo, scores in (("bies", (90.0, 80.0)), ("es_wp", (95.0, 97.0)), ("es_wp_sgd", (60.0, 62.0))):
        for seed, score in enumerate(scores):
            _fake_run(tmp_path / algo / f"s{seed}", algo, seed, score, initial_score=40.0, best_score=score)
            if algo == "es_wp_sgd":  # it logs a constant α = 1, which is not an MGDA weight, and its steps
                (tmp_path / algo / f"s{seed}" / "metrics.csv").write_text(
                    f"iteration,alpha,step_norm,eval_score\n1,1.0,0.2,10\n2,1.0,0.{3 + seed},\n3,1.0,0.25,{score}\n")
    out = tmp_path / "out" / "results"
    smdp = tmp_path / "smdp"  # the S-MDP both seeds ran on, for the table of S-MDPs under the paper's tables
    for seed in (0, 1):
        _report(smdp, f"hopper-medium-seed{seed}.json", dataset="torchrl_bies/hopper/medium-v0")
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "bies"),
                           str(tmp_path / "es_wp"), str(tmp_path / "es_wp_sgd"), "--out", str(out),
                           "--paper-tables", "--smdp-reports", str(smdp)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    smdps = (out / "results.md").read_text().split("### The S-MDPs behind the tables")[1]
    for args in (["--smdp-reports", str(smdp)], ["--paper-tables", "--smdp-reports", str(tmp_path / "nowhere")]):
        bad = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "bies"), "--out",
                              str(tmp_path / "bad" / "results"), *args], capture_output=True, text=True, timeout=300)
        assert bad.returncode != 0 and ("add --paper-tables" in bad.stderr or "no such S-MDP" in bad.stderr)
        assert not (tmp_path / "bad").exists()  # refused before any table or plot was written
    assert "| hopper-medium | 1 | – | – | 40 | max_epochs | 100 | 1 | 0.200 | – | 3: bies, es_wp, + 1 other |" in smdps
    ablation = (out / "results.md").read_text().split("### Ablation: ES w/p with the default's optimiser")[1]
    assert "| hopper-medium | – | – | 85.0 ± 5.0 (2) | 96.0 ± 1.0 (2) | 61.0 ± 1.0 (2) |" in ablation
    # 85 ± 5 against 61 ± 1: ahead by more than the larger std, on the one task of the protocol's 5 with runs
    assert "| BiES ≫ ES w/p with the default's optimiser (hopper and walker2d) | 1 | 0 | 0 | 0 | 4 | – |" in ablation
    # its diagnostics: no cosine, α withheld, the median step (0.25 on both seeds), no model score, no length
    assert "| hopper-medium | es_wp_sgd | 2 | 61.0 | +21.0 | 0.0 [0.0, 0.0] | – | – | 0.250 | – | – |" in ablation
    assert "| hopper-random | – | – | – (0) | – (0) | – (0) |" in ablation  # the protocol's five tasks, no more
    assert "walker2d-mixed" not in ablation


def _hydra_run(folder, overrides, score, seed=0, dataset="torchrl_bies/hopper/medium-v0"):
    """A run folder as examples/bies.py leaves it: the composed config in .hydra/, its summary and metrics."""
    from omegaconf import OmegaConf

    from torchrl_bies.config import experiment_config

    cfg = experiment_config("hopper", "medium", seed, overrides)
    _fake_run(folder, cfg.algo.name, cfg.seed, score, dataset=dataset)
    (folder / ".hydra").mkdir()
    OmegaConf.save(cfg, folder / ".hydra" / "config.yaml")
    return cfg


def test_runs_group_by_dataset_and_config_and_a_copied_run_counts_once(tmp_path):
    """A quick preset, a model=tiny run and the full runs of one task × method are separate groups; a copied run
    folder is one run; the paper's tables refuse the mix in one line."""
    import shutil

    full = _hydra_run(tmp_path / "outputs" / "hopper-medium" / "bies" / "seed0", [], 90.0)
    _hydra_run(tmp_path / "outputs" / "hopper-medium" / "bies" / "seed1", ["device=cuda", "progress=false"], 80.0,
               seed=1)
    quick = _hydra_run(tmp_path / "outputs" / "hopper-medium" / "bies" / "seed0-quick", ["+experiment=quick"], 10.0,
                       dataset="torchrl_bies/hopper/medium-n20000-v0")
    tiny = _hydra_run(tmp_path / "outputs" / "hopper-medium" / "bies" / "seed0-tiny", ["model=tiny"], 20.0)
    shutil.copytree(tmp_path / "outputs" / "hopper-medium" / "bies" / "seed0", tmp_path / "multirun" / "bies" / "0")
    with pytest.warns(UserWarning, match="duplicate run .*seed 0.*keeping .*outputs/hopper-medium/bies/seed0, "
                                         "dropping .*multirun/bies/0"):
        runs = collect_runs([tmp_path / "outputs", tmp_path / "multirun"], config_key=group_config_key)
    assert len(runs) == 4
    md, _ = results_table(runs)

    k_full, k_quick, k_tiny = (group_config_key(c)[:8] for c in (full, quick, tiny))
    columns = sorted([f"bies@{k_full}", f"bies@{k_quick}", f"bies@{k_tiny}"])
    assert len(set(columns)) == 3
    assert md.splitlines()[0] == "| dataset | env | dataset id | " + " | ".join(columns) + " |"
    cells = {f"bies@{k_full}": "85.0 ± 5.0 (2)", f"bies@{k_quick}": "–", f"bies@{k_tiny}": "20.0 (1)"}
    assert md.splitlines()[-1] == ("| medium | hopper | torchrl_bies/hopper/medium-v0 | "
                                   + " | ".join(cells[c] for c in columns) + " |")
    cells = {f"bies@{k_full}": "–", f"bies@{k_quick}": "10.0 (1)", f"bies@{k_tiny}": "–"}
    assert md.splitlines()[-2] == ("| medium | hopper | torchrl_bies/hopper/medium-n20000-v0 | "
                                   + " | ".join(cells[c] for c in columns) + " |")
    # the command line: the same table, the warning on stderr, and the paper's tables refused in one line
    script = [sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "outputs"),
              str(tmp_path / "multirun")]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([*script, "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300,
                          env=env)
    assert proc.returncode == 0, proc.stderr
    text = (tmp_path / "out" / "results.md").read_text()
    assert "duplicate run" in proc.stderr and "85.0 ± 5.0 (2)" in text and "has a column per configuration" in text
    assert "4 runs ->" in proc.stdout
    bad = subprocess.run([*script, "--out", str(tmp_path / "bad"), "--paper-tables"], capture_output=True, text=True,
                         timeout=300, env=env)
    assert bad.returncode != 0 and not (tmp_path / "bad").exists()
    assert bad.stderr.strip().splitlines()[-1].startswith("error: the paper's tables take one dataset and "
                                                          "configuration per task and method, and hopper-medium bies: ")


def test_refuses_directory_without_runs(tmp_path):
    with pytest.raises(ValueError, match="no runs found under"):
        collect_runs([tmp_path])
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "error: no runs found under" in proc.stderr


def test_curve_starts_at_its_first_evaluation():
    """A curve whose first evaluation is at epoch 5 of 30 (MOPO) has no value before 5/30,
    and the seed mean follows the evaluations in between."""
    import numpy as np

    from torchrl_bies.evaluation.results import curve_mean_std

    grid = np.linspace(0, 1, 31)
    curves = [[(5, 10.0), (30, 35.0)], [(5, 20.0), (30, 45.0)]]
    mean, std = curve_mean_std(curves, grid)
    assert np.isnan(mean[:5]).all()
    np.testing.assert_allclose(mean[5:], 15.0 + (grid[5:] * 30 - 5), atol=1e-9)
    np.testing.assert_allclose(std[5:], 5.0, atol=1e-9)


def _metrics_run(folder, algo, seed, alphas, evals):
    """A run whose metrics.csv holds α per iteration and (model_return, eval_return) at some iterations."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"env": "hopper", "level": "medium", "algo": algo, "seed": seed,
                                                     "final_score": 50.0, "initial_score": 40.0}))
    lines = ["iteration,alpha,model_return,model_score,eval_return,eval_score"]
    for i, a in enumerate(alphas, 1):
        m, e = evals.get(i, (1000.0, None))
        lines.append(f"{i},{a},{m},{m / 30},{'' if e is None else e},{'' if e is None else e / 30}")
    (folder / "metrics.csv").write_text("\n".join(lines) + "\n")


def test_alpha_table_says_which_runs_adapt(tmp_path):
    from torchrl_bies.evaluation.results import alpha_table

    _metrics_run(tmp_path / "a", "bies", 0, [0.1, 0.2, 0.3, 0.4, 0.5], {})
    _metrics_run(tmp_path / "b", "bies_l2_alive", 0, [0.5] * 5, {})
    _metrics_run(tmp_path / "c", "es_wp", 0, [1.0] * 5, {})
    _metrics_run(tmp_path / "d", "es_wp_sgd", 0, [1.0] * 5, {})
    md = alpha_table(collect_runs([tmp_path]))
    assert "| medium | hopper | bies | 0 | 0.1 | 0.5 | 0.2 | yes |" in md
    assert "| medium | hopper | bies_l2_alive | 0 | 0.5 | 0.5 | 0 | no |" in md
    assert "es_wp" not in md  # single objective (either optimiser): no MGDA weight


def test_figure2_accuracy_and_plot(tmp_path):
    from torchrl_bies.evaluation.results import plot_model_accuracy

    evals = {2: (900.0, 1000.0), 4: (3000.0, 1000.0)}  # A = 0.9, then -1.0
    for seed in (0, 1):
        _metrics_run(tmp_path / "r" / f"s{seed}", "bies", seed, [0.5] * 4, evals)
    runs = collect_runs([tmp_path / "r"])
    path = plot_model_accuracy(runs, "hopper", "medium", ["bies", "es_wp"], tmp_path / "fig2.png")
    assert path is not None and path.stat().st_size > 10_000
    assert plot_model_accuracy(runs, "walker2d", "medium", ["bies"], tmp_path / "none.png") is None


def test_curves_lying_on_each_other_stay_distinguishable(tmp_path, monkeypatch):
    """bies_no_bc and MOPO both at 0 used to draw one line: every method gets its own colour, style, marker."""
    import matplotlib.axes

    from torchrl_bies.evaluation.results import plot_task_curves

    drawn = []
    original = matplotlib.axes.Axes.plot
    monkeypatch.setattr(matplotlib.axes.Axes, "plot",
                        lambda self, *a, **k: drawn.append(k) or original(self, *a, **k))
    flat = [(10, 0.0), (50, 0.0), (100, 0.0)]
    runs = [{"env": "hopper", "level": "medium", "algo": m, "seed": 0, "curve": flat} for m in ("bies_no_bc", "mopo")]
    (path,) = plot_task_curves(runs, tmp_path)
    assert path.is_file() and len(drawn) == 2
    styles = [(k["color"], k["linestyle"], k["marker"], k["markevery"]) for k in drawn]
    assert all(a != b for a, b in zip(*styles))  # colour, style, marker and marker phase all differ


def test_safeguard_deploys_by_model_disagreement_never_by_the_real_score():
    """uncertainty_stop reads model_J_q to choose; a real score that would favour another θ changes nothing."""
    from torchrl_bies.deploy import uncertainty_stop
    from torchrl_bies.evaluation.results import safeguard_table

    rows = [{"iteration": str(i), "model_J_q": str(-0.01 * (1 + i / 10)), "eval_score": ""} for i in range(1, 31)]
    for i, score in ((10, "70"), (20, "90"), (30, "20")):
        rows[i - 1]["eval_score"] = score
    dep = uncertainty_stop(rows, initial_score=40.0)  # q1 = -0.011; 2·q1 = -0.022 first crossed at iteration 20
    assert dep == {"rule": "uncertainty_stop", "iteration": 10, "score": 70.0, "crossed_at": 20}
    rows[19]["eval_score"] = "0"  # the real score at the crossing does not move the choice
    assert uncertainty_stop(rows, initial_score=40.0)["iteration"] == 10
    rows[9]["model_J_q"] = "nan"  # a diverged θ crosses: back to θ₀
    assert uncertainty_stop(rows, initial_score=40.0) == {"rule": "uncertainty_stop", "iteration": 0, "score": 40.0,
                                                          "crossed_at": 10}
    assert uncertainty_stop([], 40.0) is None and uncertainty_stop([{"iteration": 1}], 40.0) is None
    with pytest.raises(ValueError, match="factor must be > 1"):
        uncertainty_stop(rows, 40.0, factor=0.5)
    runs = [{"env": "hopper", "level": "medium", "algo": "bies", "seed": 0, "initial_score": 40.0,
             "final_score": 20.0, "metrics": rows}, {"env": "hopper", "level": "medium", "algo": "bc", "seed": 0,
                                                      "initial_score": 40.0, "final_score": 40.0, "metrics": []}]
    table = safeguard_table(runs)
    assert "| medium | hopper | bies | 0 | 40.0 | 20.0 | 40.0 | 0 | 10 |" in table and "| bc |" not in table


def test_paper_table_counts_a_run_of_the_same_configuration_once_per_seed():
    from torchrl_bies.evaluation.paper import paper_table

    runs = [{"env": "hopper", "level": "medium", "algo": "bies", "seed": 0, "final_score": 93.3},
            {"env": "hopper", "level": "medium", "algo": "bies_ars_alive_sgd", "seed": 0, "final_score": 93.1},
            {"env": "hopper", "level": "medium", "algo": "bies_ars_alive_sgd", "seed": 1, "final_score": 89.4}]
    row = paper_table(runs, [("hopper", "medium")], ["bies"]).splitlines()[-1]
    assert row.endswith("| 91.3 ± 1.9 (2) |"), row  # seed 0 from the bies run itself, seed 1 from the alias


def test_claims_table_counts_where_each_claim_holds_fails_or_has_no_runs():
    from torchrl_bies.evaluation.paper import claims_table

    def run(env, algo, seed, score, level="medium"):
        return {"env": env, "level": level, "algo": algo, "seed": seed, "final_score": score}

    runs = [run("hopper", "bies", 0, 90.0), run("hopper", "bies", 1, 80.0),          # mean 85 ± 5
            run("hopper", "es_wp", 0, 82.0), run("hopper", "es_wp", 1, 78.0),        # 80 ± 2: ahead within spread
            run("hopper", "bc", 0, 40.0),
            run("walker2d", "bies_ars_alive_sgd", 0, 30.0), run("walker2d", "bc", 0, 35.0),  # below BC: fails
            run("walker2d", "es_wp", 0, 10.0),                               # 30 vs 10 on one seed each: no spread
            run("halfcheetah", "bies", 0, 40.0), run("halfcheetah", "bies_no_bc", 0, 41.0),
            run("halfcheetah", "bc", 0, 35.0), run("halfcheetah", "es_wp", 0, 30.0)]
    lines = claims_table(runs).splitlines()
    assert lines[2].startswith("| BiES ≥ BC (Table 2) | 2 | 0 | 0 | 1 | 9 | walker2d-medium 30.0 vs 35.0 (1/1) |")
    assert lines[3].startswith("| BiES ≫ ES w/p on hopper and walker2d (Table 3) | 0 | 1 | 1 | 0 | 8 | "
                               "hopper-medium 85.0 vs 80.0 (2/2) (within spread); "
                               "walker2d-medium 30.0 vs 10.0 (1/1) (one seed) |"), lines[3]
    assert lines[4].startswith("| BC initialisation ≫ none (Table 4) | 0 | 0 | 0 | 1 | 14 |")
    # the mean over the tasks with BiES runs compares the methods with runs on all three: bc and es_wp ...
    best = [line for line in lines if line.startswith("Best mean")]
    assert len(best) == 1 and "over the 3 task(s) with BiES runs" in best[0], best
    assert "bies 51.7, es_wp 40.0, bc 36.7; BiES is first" in best[0], best[0]
    assert "left out, without runs on all of them: bies_k500, bies_no_bc, como_cma_es, mopo" in best[0], best[0]
    # ... and a second line ranks the four project methods over the tasks where all four have runs
    assert lines[-1] == ("Over the 1 task(s) where every one of bc, bies, es_wp, bies_no_bc has runs "
                         "(halfcheetah-medium): bies_no_bc 41.0, bies 40.0, bc 35.0, es_wp 30.0; BiES is #2 of 4."), \
        lines[-1]


def test_one_seed_cells_show_no_spread():
    from torchrl_bies.evaluation.paper import paper_table
    from torchrl_bies.evaluation.results import results_table

    runs = [{"env": "hopper", "level": "medium-replay", "algo": "bies", "seed": 0, "final_score": 36.3},
            {"env": "hopper", "level": "medium-replay", "algo": "bc", "seed": 0, "final_score": 7.3},
            {"env": "hopper", "level": "medium-replay", "algo": "bc", "seed": 1, "final_score": 9.3}]
    row = paper_table(runs, [("hopper", "medium-replay")], ["bc", "bies", "es_wp"]).splitlines()[-1]
    assert row.endswith("| 8.3 ± 1.0 (2) | 36.3 (1) | – (0) |"), row
    md, csv_rows = results_table(runs)
    assert md.splitlines()[-1] == "| medium-replay | hopper | – | 8.3 ± 1.0 (2) | 36.3 (1) |"
    assert csv_rows[-1] == ["medium-replay", "hopper", "", "8.300", "1.000", "2", "36.300", "0.000", "1"]


def test_the_paper_numbers_need_their_columns_and_a_source_and_show_next_to_ours(tmp_path):
    from torchrl_bies.evaluation.paper import load_paper_numbers, paper_table

    f = tmp_path / "paper.csv"
    f.write_text("env,level,method,mean,std\nhopper,medium,bies,50,1\n")
    with pytest.raises(ValueError, match="missing column.*source"):
        load_paper_numbers(f)
    f.write_text("env,level,method,mean,std,source\nhopper,medium,bies,50,1,\n")
    with pytest.raises(ValueError, match="line 2.*source"):
        load_paper_numbers(f)
    f.write_text("env,level,method,mean,std,source\nhopper,medium,mopo,28.0,,Table 2\n")
    table = paper_table([], [("hopper", "medium")], ["bies", "mopo"], load_paper_numbers(f))
    assert table.splitlines()[0].endswith("| paper: bies | paper: mopo |")
    assert table.splitlines()[2].endswith("| – (0) | – (0) | – | 28.0 |")


def test_the_behaviour_score_shows_every_regeneration_of_a_tasks_dataset():
    """Runs of one task on two regenerations of its dataset (another CPU model) show both behaviour scores,
    not the first one found."""
    from torchrl_bies.evaluation.paper import paper_table

    runs = [{"env": "hopper", "level": "medium", "algo": "bies", "seed": seed, "final_score": 50.0,
             "dataset": "d/hopper/medium-v0", "dataset_score": score}
            for seed, score in ((0, 45.093), (1, 45.093), (2, 45.494))]
    row = paper_table(runs, [("hopper", "medium")], ["bies"]).splitlines()[2]
    assert row == "| hopper-medium | d/hopper/medium-v0 | 45.1 / 45.5 (2 regenerations) | 50.0 ± 0.0 (3) |"
    row = paper_table(runs[:2], [("hopper", "medium")], ["bies"]).splitlines()[2]
    assert row == "| hopper-medium | d/hopper/medium-v0 | 45.1 | 50.0 ± 0.0 (2) |"
    close = [{**runs[0], "data_digest": "a"}, {**runs[1], "dataset_score": 45.0931, "data_digest": "b"}]
    row = paper_table(close, [("hopper", "medium")], ["bies"]).splitlines()[2]  # the same to one decimal
    assert row == "| hopper-medium | d/hopper/medium-v0 | 45.1 (2 regenerations) | 50.0 ± 0.0 (2) |"


def _report(folder: Path, name: str, **fields) -> dict:
    report = {"dataset": "torchrl_bies/hopper/random-v0", "epochs": 40, "stopped_by": "max_epochs",
              "train_wall_s": 100.0, "threads": 1, "holdout_mse": [0.1, 0.3], **fields}
    (folder / name).parent.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(report))
    return report


def test_each_run_is_listed_under_the_smdp_it_was_made_on(tmp_path):
    """Two S-MDPs of one task and seed (two machines: one report from before data digests, one with its digest),
    the same S-MDP found twice (docs/smdp and beside it in the store), and a run whose S-MDP has no report: every
    run goes under its own S-MDP's row, the duplicate is listed once, and the orphan gets a row of its own."""
    from torchrl_bies.evaluation.smdp_reports import load_smdp_reports, report_of, smdp_table

    docs, store = tmp_path / "smdp", tmp_path / "store"
    _report(docs, "hopper-random-seed2.json", train_wall_s=7339.0)  # the first machine's, no digest
    amd = dict(data_digest="8f25", machine="AMD EPYC", train_wall_s=5148.0, holdout_mse=[0.2],
               train_pieces=[{"epochs": [1, 5], "threads": 1}, {"epochs": [6, 40], "threads": 2}],
               model="torchrl_bies__hopper__random-v0-seed2-abcd", open_loop={"mse": {"100": 1.5}})
    _report(store, "torchrl_bies__hopper__random-v0-seed2-abcd/smdp_report.json", **amd)
    _report(docs, "hopper-random-seed0.json", data_digest="0a", model="torchrl_bies__hopper__random-v0-seed0-1")
    _report(store, "torchrl_bies__hopper__random-v0-seed0-1/smdp_report.json", data_digest="0a",
            model="torchrl_bies__hopper__random-v0-seed0-1")  # the same S-MDP again
    (store / "README.md").write_text("| name |\n")  # the store's index is not a report
    reports = load_smdp_reports([docs, store])
    assert sorted((r["seed"], str(r.get("data_digest"))) for r in reports) == [(0, "0a"), (2, "8f25"), (2, "None")]

    def run(algo, seed, **extra):
        return {"env": "hopper", "level": "random", "algo": algo, "seed": seed, **extra}
    runs = [run("bc", 2), run("bies", 2), run("bies_no_bc", 2, data_digest="8f25"), run("bies_ars_alive_sgd", 0,
            data_digest="0a", machine="AMD EPYC"), run("es_wp", 0, data_digest="ff"), run("mopo", 1)]
    assert report_of(runs[0], reports)["train_wall_s"] == 7339.0  # no digest on either side: the same era
    assert report_of(runs[2], reports)["train_wall_s"] == 5148.0  # the digest decides
    assert report_of(runs[4], reports) is None and report_of(runs[5], reports) is None  # another dataset; no report
    rows = smdp_table(reports, runs, [("hopper", "random")], ["bc", "bies", "bies_no_bc"]).splitlines()
    assert rows[2] == "| hopper-random | 0 | AMD EPYC | `0a` | 40 | max_epochs | 100 | 1 | 0.200 | – | 1: bies |"
    assert rows[3] == "| hopper-random | 2 | – | – | 40 | max_epochs | 7339 | 1 | 0.200 | – | 2: bc, bies |"
    assert rows[4] == ("| hopper-random | 2 | AMD EPYC | `8f25` | 40 | max_epochs | 5148 | 1/2 | 0.200 | 1.50 | "
                       "1: bies_no_bc |")
    assert rows[5:] == ["| hopper-random | 0 | no report | – | – | – | – | – | – | – | 1: + 1 other |",
                        "| hopper-random | 1 | no report | – | – | – | – | – | – | – | 1: + 1 other |"]
    _report(docs, "hopper-random.json")  # neither a model name nor a file name with its seed
    with pytest.raises(ValueError, match="names its dataset.*and its seed"):
        load_smdp_reports([docs])
    with pytest.raises(FileNotFoundError, match="no such S-MDP report directory"):
        load_smdp_reports([tmp_path / "nowhere"])


def test_a_runs_archive_holds_its_summary_and_metrics_and_no_plot(tmp_path):
    """Per-run plots are generated from the metrics (examples/results.py), not archived nor committed."""
    from torchrl_bies.evaluation.results import archive_run

    run = tmp_path / "run"
    _fake_run(run, "bies", 0, 50.0)
    (run / "plots").mkdir()
    for name in ("learning_curves.png", "population_cloud.png"):
        (run / "plots" / name).write_bytes(b"\x89PNG\r\n\x1a\n")
    dst = archive_run(run, tmp_path / "archive" / "hopper-medium" / "bies" / "seed0")
    assert sorted(p.name for p in dst.rglob("*")) == ["metrics.csv", "summary.json"]
    assert (dst / "metrics.csv").read_text() == (run / "metrics.csv").read_text()
    assert not list((tmp_path / "archive").rglob("*.png"))


def test_columns_put_another_names_runs_in_a_tables_column_and_editions_do_not_mix(tmp_path):
    """``--column bies=bies_con_sgd es_wp=es_wp_sgd_decay``: the second edition's winner and its ES w/p fill the
    ``bies`` and ``es_wp`` cells of every table and claim; Table 2 shows only the paper's Table 2 columns; a task with
    runs under both a column's name and the name mapped to it, or runs of two dataset editions, is refused."""
    from torchrl_bies.evaluation.paper import as_columns

    v1 = {"dataset": "torchrl_bies/hopper/medium-v1"}
    for seed, (a, b) in enumerate(((90.0, 80.0), (94.0, 82.0))):
        _fake_run(tmp_path / "v1" / "w" / f"s{seed}", "bies_con_sgd", seed, a, **v1)
        _fake_run(tmp_path / "v1" / "e" / f"s{seed}", "es_wp_sgd_decay", seed, b, **v1)
    paper = tmp_path / "paper.csv"
    paper.write_text("env,level,method,mean,std,source\nhopper,medium,bies,50,1,Table 2\n"
                     "hopper,medium,es_wp,40,2,Table 3\nhopper,medium,bear,52,,Table 2\n")
    out = tmp_path / "out" / "results"
    base = [sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "v1"), "--paper-tables",
            "--paper-numbers", str(paper)]
    proc = subprocess.run([*base, "--out", str(out), "--column", "bies=bies_con_sgd", "es_wp=es_wp_sgd_decay"],
                          capture_output=True, text=True, timeout=300, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    text = (out / "results.md").read_text()
    table2 = text.split("### Table 2")[1].split("###")[0]
    assert "| paper: bies | paper: bear |" in table2 and "paper: es_wp" not in table2  # Table 2's own columns
    assert "| hopper-medium | torchrl_bies/hopper/medium-v1 | – | – (0) | 92.0 ± 2.0 (2) | – (0) | 81.0 ± 1.0 (2) |" \
        in table2
    table3 = text.split("### Table 3")[1].split("###")[0]
    assert "| paper: bies | paper: es_wp |" in table3
    assert "Columns: `bies` holds the runs of `bies_con_sgd`, `es_wp` those of `es_wp_sgd_decay`" in text
    assert "| BiES ≫ ES w/p on hopper and walker2d (Table 3) | 1 |" in text  # the claim reads the mapped runs
    _fake_run(tmp_path / "v1" / "d" / "s0", "bies", 0, 70.0, **v1)  # the plain default beside the winner
    clash = subprocess.run([*base, "--out", str(tmp_path / "bad"), "--column", "bies=bies_con_sgd"],
                           capture_output=True, text=True, timeout=300)
    assert clash.returncode != 0 and "the column bies=bies_con_sgd would also hold runs made as bies" in clash.stderr
    alias = [{"env": "walker2d", "level": "medium", "algo": "bies_ars_alive_sgd", "seed": 1, "final_score": 1.0}]
    with pytest.raises(ValueError, match="walker2d-medium bies_ars_alive_sgd"):  # another task, the column's alias
        as_columns(alias, {"bies": "bies_con_sgd"})
    _fake_run(tmp_path / "v0" / "s0", "bc", 0, 40.0, dataset="torchrl_bies/hopper/medium-v0")
    mixed = subprocess.run([base[0], base[1], str(tmp_path / "v1"), str(tmp_path / "v0"), *base[3:], "--out",
                            str(tmp_path / "bad2")], capture_output=True, text=True, timeout=300)
    assert mixed.returncode != 0 and "versions v0, v1: give the folders of one edition" in mixed.stderr
    twice = subprocess.run([*base, "--out", str(tmp_path / "bad3"), "--column", "bies=a", "bies=b"],
                           capture_output=True, text=True, timeout=300)
    assert twice.returncode == 2 and "names a column twice" in twice.stderr
    with pytest.raises(ValueError, match="two columns take the same runs"):
        as_columns([], {"bies": "x", "es_wp": "x"})
