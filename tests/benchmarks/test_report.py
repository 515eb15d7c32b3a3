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
