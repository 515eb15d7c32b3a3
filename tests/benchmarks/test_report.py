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
