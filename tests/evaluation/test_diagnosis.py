"""The per-task diagnostics table (torchrl_bies/evaluation/diagnosis.py) on hand-made runs."""
import math

from torchrl_bies.evaluation.diagnosis import diagnosis_table, run_diagnosis


def _rows(alphas, cosines, evaluations, steps=None):
    """metrics.csv rows as collect_runs reads them (strings, empty where not logged); evaluations: {i: (M, E)};
    steps: the ``step_norm`` column (archived runs from before it have none)."""
    rows = []
    for i, (a, c) in enumerate(zip(alphas, cosines), start=1):
        m, e = evaluations.get(i, ("", ""))
        rows.append({"iteration": str(i), "alpha": "" if a is None else str(a),
                     "grad_cos": "" if c is None else str(c), "model_score": str(m), "eval_score": str(e)})
        if steps is not None:
            rows[-1]["step_norm"] = str(steps[i - 1])
    return rows


def _run(algo, seed, final, best, start, rows, env="hopper", level="medium-replay", length=None):
    run = {"env": env, "level": level, "algo": algo, "seed": seed, "final_score": final, "best_score": best,
           "initial_score": start, "metrics": rows}
    return run if length is None else {**run, "final_length": length}  # archived runs before it have no key


def test_the_model_gap_is_the_last_evaluation_s_and_nonfinite_values_are_ignored():
    rows = _rows([0.1, float("nan"), 0.2, 0.9], [-0.9, float("inf"), -0.1, -0.2],
                 {1: (10, 30), 3: (95, 40), 4: ("", 41)})  # iteration 4 has no model score
    d = run_diagnosis(_run("bies", 0, 40.0, 90.0, 9.0, rows))
    assert d["gain"] == 31.0 and d["drop"] == 50.0 and d["model_gap"] == 55.0  # iteration 3: the last with both
    assert math.isclose(d["alpha"], 0.2) and math.isclose(d["cos"], -0.2)  # medians (the means: 0.4, -0.4)


def test_es_wp_has_no_alpha_or_cosine_and_a_run_without_evaluations_no_gap():
    es = run_diagnosis(_run("es_wp", 0, 50.0, 50.0, 9.0, _rows([1.0, 1.0], [None, None], {2: (60, 50)})))
    assert es["cos"] is None and es["alpha"] is None and es["model_gap"] == 10.0  # α = 1 is not MGDA's
    bc = run_diagnosis({"algo": "bc", "final_score": 9.0, "best_score": 9.0, "initial_score": 9.0, "metrics": []})
    assert bc == {"gain": 0.0, "drop": 0.0, "cos": None, "alpha": None, "step": None, "model_gap": None,
                  "length": None}


def test_the_step_is_the_median_of_the_logged_step_norms_for_every_method():
    es = run_diagnosis(_run("es_wp", 0, 50.0, 50.0, 9.0, _rows([1.0] * 3, [None] * 3, {}, [0.3, 0.36, 9.0])))
    assert es["step"] == 0.36  # the median: one huge step does not move it (the mean: 3.22)
    old = run_diagnosis(_run("bies", 0, 50.0, 50.0, 9.0, _rows([0.5], [-0.5], {})))
    assert old["step"] is None  # a run from before step_norm was logged


def test_the_table_averages_over_seeds_shows_ranges_where_one_seed_can_dominate_and_lists_only_tasks_with_runs():
    runs = [_run("bies", s, f, f + d, 9.0, _rows([0.5], [c], {1: (f + g, f)}), length=n)
            for s, f, d, c, g, n in ((0, 36.3, 0.0, -0.6, 1.0, 146.0), (1, 73.4, 0.8, -0.5, -3.0, 1000.0))]
    runs.append(_run("es_wp", 0, 40.0, 90.9, 9.0, _rows([1.0], [None], {1: (94.8, 40.0)})))
    runs.append(_run("bies_ars_alive_sgd", 0, 91.8, 91.8, 43.6, _rows([0.5], [-0.1], {}), level="medium"))
    runs.append(_run("bies_ars_alive_sgd", 1, 80.0, 80.0, 43.6, _rows([0.5], [-0.1], {1: (80.0, 80.0)}),
                     level="medium"))
    runs.append(_run("bies", 1, 85.0, 85.0, 40.0, _rows([0.5], [-0.3], {1: (85.0, 85.0)}), level="medium"))
    lines = diagnosis_table(runs).splitlines()
    # seed 0 from the α study's run of the same configuration; seed 1 from bies's own run, not the study's;
    # only seed 1 has an evaluation with a model score, so the gap is over 1 of the 2 seeds
    assert lines[2] == ("| hopper-medium | bies | 2 | 88.4 | +46.6 | 0.0 [0.0, 0.0] | -0.20 | 0.50 | – | "
                        "0.0 (1/2) | – |")
    assert lines[3] == ("| hopper-medium-replay | bies | 2 | 54.9 | +45.9 | 0.4 [0.0, 0.8] | -0.55 | 0.50 | – | "
                        "-1.0 [-3.0, +1.0] | 573 [146, 1000] |")  # one seed falls, one stays up: the range says so
    assert lines[4] == "| hopper-medium-replay | es_wp | 1 | 40.0 | +31.0 | 50.9 | – | – | – | +54.8 | – |"
    assert len(lines) == 5
