"""benchmarks/report.py: the ES profile's bound and the hand-written notes it includes."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import report  # noqa: E402
from es_profile import summarise  # noqa: E402


def test_es_profile_section_states_the_bound_the_matmul_share_sets():
    prof = {"machine": "m", "cpus": 2, "threads": 1, "loadavg_1min": [1.0, 1.0], "date": "d", "evaluate_s": 6.0,
            **summarise({"aten::bmm": {"self_s": 7.0, "calls": 5}, "aten::tanh": {"self_s": 3.0, "calls": 3}})}
    stage = {"s_per_iteration": {"this@1": 6.0, "baseline@2": 4.0}}
    text = "\n".join(report._es_profile(prof, stage))
    assert "**70.0 %**" in text and "| `aten::tanh` | 30.0 % | 3 |" in text
    assert "0.700 × 6.00 s / 2 = **2.10 s**" in text and "**2.20 s**, +5 % from that bound" in text
    assert report._es_profile(None, stage) == []


def test_every_note_the_report_includes_exists_and_is_a_section():
    for where, names in report.NOTES.items():
        for text in report._notes(where):
            assert text.startswith("### ") and text.endswith("\n")


def test_eval_share_reads_the_evaluations_cost_from_a_runs_metrics(tmp_path):
    from eval_share import by_task

    run = tmp_path / "hopper-medium" / "bies" / "seed0"
    run.mkdir(parents=True)
    wall, lines = 0.0, ["iteration,wall_time_s,eval_score"]
    for it in range(40):  # 2 s an iteration, 3 s more when it ends with a real-env evaluation (every 10th)
        wall += 2.0 + (3.0 if (it + 1) % 10 == 0 else 0.0)
        lines.append(f"{it},{wall},{'50.0' if (it + 1) % 10 == 0 else ''}")
    (run / "metrics.csv").write_text("\n".join(lines) + "\n")
    (run / "summary.json").write_text('{"machine": "m", "threads": 1}')
    tasks = by_task([run])
    t = tasks["hopper-medium"]
    assert (t["runs"], t["eval_s"], t["iteration_s"], t["eval_every"]) == (1, 3.0, 2.0, 10)
    assert abs(t["share"] - 3 / 23) < 1e-12
    stage = {"s_per_iteration": {"this@1": 6.0, "this@2": 3.0}}
    text = "\n".join(report._eval_share({"runs_glob": "g", "tasks": tasks}, stage))
    assert "| hopper-medium | 1 | 10 | 3.00 | 2.00 | 13.0 % | m | 1 |" in text
    assert "13.0 % of the stage at most at one thread, and about 23.1 % at two" in text  # 3 / (10·2·0.5 + 3)
    assert report._eval_share(None, stage) == []


def test_mkl_dispatch_section_tabulates_both_paths():
    from mkl_dispatch import summarise

    rounds = [{"auto": {"bmm": 1.0, "fused step": 30.0}, "off": {"bmm": 2.0, "fused step": 60.0}}] * 3
    res = {"machines": {"auto": "A, MKL Intel path", "off": "A"}, "cpus": 2, "threads": 1, "rounds": 3, "steps": 5,
           "loadavg_1min": [1.0, 2.0], "date": "d", "workloads": summarise(rounds)}
    text = "\n".join(report._mkl_dispatch(res))
    assert "| bmm | 2.00 | 1.00 | 0.50× |" in text and "| fused step | 60.00 | 30.00 | 0.50× |" in text
    assert "A, MKL Intel path against A" in text and report._mkl_dispatch(None) == []


def test_train_profile_section_states_what_is_left_for_the_rest_at_70_percent():
    from train_profile import bounds

    ms = {"step": 8.0, "gradients": 7.0, "adam": 0.3, "adam, caches evicted": 0.5, "matmuls alone": 5.0,
          "SiLU passes": 0.5, "stream add": 0.1}
    flop, peak = 1.4e9, 320.0
    frac = bounds(flop, peak, ms["step"], ms["matmuls alone"], 0.2)
    eager = ms["matmuls alone"] + ms["SiLU passes"] + ms["adam"]
    frac["eager_floor"] = flop / (eager / 1e3) / 1e9 / peak
    frac["eager_floor_adam_in_step"] = flop / ((eager + 0.7) / 1e3) / 1e9 / peak
    target = flop / (0.7 * peak * 1e9) * 1e3  # 6.25 ms
    res = {"machine": "m", "cpus": 2, "threads": 2, "loadavg_1min": [1.0, 1.0], "date": "d", "params": 10,
           "batch": 256, "bmm_peak_gflops": peak, "stream_gb_per_s": 100.0, "rounds": 3, "steps": 5, "ms": ms,
           "adam_in_step_ms": 1.0, "adam_floor_ms": 0.2, "fraction_of_peak": frac,
           "rest": {"target_ms": target, "allowed_at_70_ms": target - eager, "measured_ms": 1.5,
                    "adam_cache_misses_ms": 0.7},
           "profile_shares": {"matmuls": 0.6, "adam": 0.1, "rest": 0.3}}
    text = "\n".join(report._train_profile(res))
    assert "At 70 % of the peak the step takes 6.25 ms; it takes 8.00 ms" in text
    assert "which leaves 0.45 ms for everything else" in text and "cutting the rest by 1.05 ms" in text
    assert "| Adam alone, its state evicted from the caches first | 0.50 | – |" in text
    res["rest"]["allowed_at_70_ms"] = -0.1
    assert "no step built from these eager kernels reaches 70 %" in "\n".join(report._train_profile(res))
    assert report._train_profile(None) == []


def test_the_cold_main_job_row_reads_the_latest_cold_record_that_names_its_machine():
    """Issue #45's cold main job: the latest record without a cached S-MDP that names its machine (end_to_end.py
    records it from the S20 recipe on); issue #13's 40-epoch row keeps the first cold record."""
    old = {"smdp_cache_hit": False, "wall_s": 2500.0, "stages_s": {"data_s": 76, "smdp_s": 2340, "bc_s": 22, "es_s": 56},
           "final_score": 1.2, "bc_score": 40.0}
    new = {"smdp_cache_hit": False, "wall_s": 1317.0, "machine": "M", "run_threads": 2, "loadavg_1min": [2.1, 1.9],
           "stages_s": {"data_s": 69, "smdp_s": 876, "bc_s": 17, "es_s": 348}, "final_score": 91.76, "bc_score": 46.87,
           "label": "cold"}
    text = "\n".join(report._targets_45(None, None, e2e=[old, new]))
    assert "| cold main job" in text and "M, torch threads 2) | ≤ 25 min | 21.9 min | data 69 s, S-MDP 876 s" in text
    assert "final 91.8 from BC 46.9" in text
    assert report._targets_45(None, None, e2e=[old]) == []  # a record without its machine predates S20
    assert "| 39 min of S-MDP |" in "\n".join(report._targets(None, None, [old, new]))
