"""Round 3 of docs/smdp_budget.md: the declared rule for a shorter S-MDP recipe, and its script."""
import json
import math
import runpy
import statistics
import sys
from pathlib import Path

from torchrl_bies.evaluation.recipe import ENVS, EnvRecord, judge, judge_env
from torchrl_bies.evaluation.summary import RunSummary

REPO = Path(__file__).resolve().parents[2]
REF = EnvRecord([0.09, 0.10, 0.11], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0])


def test_each_of_the_three_tests_can_fail_alone():
    assert judge_env(REF, EnvRecord([0.09, 0.10, 0.11], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0]))["passes"]
    worse_model = judge_env(REF, EnvRecord([0.3, 0.3, 0.31], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0]))
    assert not worse_model["open_loop_ok"] and worse_model["final_ok"] and not worse_model["passes"]
    worse_score = judge_env(REF, EnvRecord([0.09, 0.10, 0.11], [70.0, 72.0, 71.0], [38.0, 55.0, 38.0]))
    assert worse_score["open_loop_ok"] and not worse_score["final_ok"] and not worse_score["passes"]
    below_bc = judge_env(REF, EnvRecord([0.09, 0.10, 0.11], [110.0, 54.0, 110.0], [38.0, 55.0, 38.0]))
    assert below_bc["final_ok"] and not below_bc["above_bc"] and not below_bc["passes"]


def test_a_diverging_seed_fails_the_open_loop_test_whatever_its_spread():
    """A candidate whose mean is inside its own (huge) tolerance still fails (a) when a seed exceeds 10x the
    reference's largest open-loop MSE (the amendment of 2026-12-24)."""
    heavy = EnvRecord([6.7e20, 0.1, 0.1], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0])
    out = judge_env(REF, heavy)
    assert statistics.fmean(heavy.open_loop) <= statistics.fmean(REF.open_loop) + out["open_loop_tol"]
    assert out["open_loop_ok"] is False and out["passes"] is False
    assert judge_env(REF, EnvRecord([1.5, 0.1, 0.1], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0]))["open_loop_ok"] is False
    assert judge_env(REF, EnvRecord([0.1, 0.1, 0.12], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0]))["open_loop_ok"]


def test_a_mean_below_the_references_lowest_seed_fails_the_score_test_whatever_its_spread():
    """The amendment of 2026-12-24 19:15: a candidate whose own spread widens the tolerance enough for its mean
    still fails (b) when that mean is below every seed of the reference's."""
    ref = EnvRecord([0.1, 0.1, 0.1], [46.0, 47.0, 48.0], [28.3, 28.3, 28.3])
    noisy = EnvRecord([0.1, 0.1, 0.1], [70.0, 30.0, 30.0], [28.3, 28.3, 28.3])
    out = judge_env(ref, noisy)
    assert statistics.fmean(noisy.final) >= statistics.fmean(ref.final) - out["final_tol"]  # the old test: passes
    assert out["final_ok"] is False and out["above_bc"] is True and out["passes"] is False
    assert judge_env(ref, EnvRecord([0.1] * 3, [46.5, 45.0, 47.0], [28.3] * 3))["final_ok"]  # mean 46.2 >= 46


def test_a_non_finite_number_fails_and_missing_seeds_give_no_verdict():
    diverged = judge_env(REF, EnvRecord([0.1, math.inf, 0.1], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0]))
    assert diverged["passes"] is False and diverged["open_loop_ok"] is False
    assert diverged["final_ok"] and diverged["above_bc"]  # the scores are reported for what they are
    collapsed = judge_env(REF, EnvRecord([0.1, 0.1, 0.1], [90.0, -math.inf, 94.0], [38.0, 55.0, 38.0]))
    assert collapsed["open_loop_ok"] and collapsed["final_ok"] is False and collapsed["passes"] is False
    assert judge_env(REF, EnvRecord([0.1, 0.1], [90.0, 92.0], [38.0, 55.0]))["passes"] is None
    # one seed at or below its BC start fails test (c) whatever the other seeds do: decided before they run
    early = judge_env(REF, EnvRecord([], [24.3], [28.3]))
    assert early["passes"] is False and early["above_bc"] is False
    assert judge_env(REF, EnvRecord([], [30.0], [28.3]))["passes"] is None


def test_candidates_are_judged_in_order_and_an_undecided_one_blocks_the_next():
    good, bad = REF, EnvRecord([0.5, 0.5, 0.6], [10.0, 12.0, 11.0], [38.0, 55.0, 38.0])
    ref = {e: REF for e in ENVS}
    out = judge({"reference": ref, "S10": {**{e: good for e in ENVS}, "walker2d": bad}, "S20": ref})
    assert out["passes"] == {"S10": False, "S20": True} and out["adopted"] == "S20" and out["decided"]
    out = judge({"reference": ref, "S10": {e: bad for e in ENVS}, "S20": {e: bad for e in ENVS}})
    assert out["adopted"] is None and out["decided"]
    out = judge({"reference": ref, "S10": {e: bad for e in ENVS}, "S20": {"hopper": good}})
    assert out["passes"]["S20"] is None and not out["decided"]


def _script(monkeypatch, *args):
    monkeypatch.setattr(sys, "argv", ["recipe_study.py", *map(str, args)])
    runpy.run_path(str(REPO / "scripts" / "recipe_study.py"), run_name="__main__")


def _recipes(tmp_path, recipes, **report):
    """Reports and ``algo=bies`` runs of each ``(name, open-loop MSE, final score)`` on the three envs × 3 seeds, in
    the script's layout; returns ``(reports, runs)``."""
    reports, runs = tmp_path / "smdp_v1", tmp_path / "runs"
    for name, mse, final in recipes:
        folder = reports if name == "reference" else tmp_path / f"smdp_v1_{name}"
        folder.mkdir(exist_ok=True)
        for env in ENVS:
            for seed in range(3):
                (folder / f"{env}-medium-seed{seed}.json").write_text(
                    json.dumps({"open_loop": {"mse": {"100": mse + 0.01 * seed}}, **report}))
                RunSummary(env=env, level="medium", algo="bies", seed=seed, final_score=final + seed,
                           initial_score=40.0).write(runs / name / f"{env}-medium" / "bies" / f"seed{seed}" /
                                                     "summary.json")
    return reports, runs


def test_the_script_reads_reports_and_runs_and_rewrites_only_its_section(tmp_path, monkeypatch):
    reports, runs = _recipes(tmp_path, [("reference", 0.1, 90.0), ("S10", 0.11, 91.0)])
    doc = tmp_path / "budget.md"
    doc.write_text("# Budget\n\n## Round 3\n\nprotocol\n")
    _script(monkeypatch, "--reports", reports, "--runs", runs, "--out", doc)
    text = doc.read_text()
    assert text.startswith("# Budget\n\n## Round 3\n\nprotocol\n") and "**S10 passes** and is adopted" in text
    assert "| hopper | S10 (38,870 steps) | 0.12 ± 0.01 (3) | 92.0 ± 1.0 (3) | 40.0 ± 0.0 (3) | yes" in text
    _script(monkeypatch, "--reports", reports, "--runs", runs, "--out", doc)
    assert doc.read_text() == text  # rewritten in place, not appended twice


def test_a_second_config_for_a_seed_or_a_report_of_another_budget_is_refused(tmp_path, monkeypatch):
    import pytest

    reports, runs = tmp_path / "smdp_v1", tmp_path / "runs"
    (tmp_path / "smdp_v1_S10").mkdir(parents=True)
    reports.mkdir()
    (tmp_path / "smdp_v1_S10" / "hopper-medium-seed0.json").write_text(json.dumps({"max_gradient_steps": 77740}))
    with pytest.raises(SystemExit, match="max_gradient_steps=77740, not the recipe's 38870"):
        _script(monkeypatch, "--reports", reports, "--runs", runs)
    (tmp_path / "smdp_v1_S10" / "hopper-medium-seed0.json").unlink()
    for key in ("a", "b"):
        RunSummary(env="hopper", level="medium", algo="bies", seed=0, final_score=90.0, initial_score=40.0,
                   config_key=key).write(runs / "S10" / key / "summary.json")
    with pytest.raises(SystemExit, match="more than one config"):
        _script(monkeypatch, "--reports", reports, "--runs", runs)


def test_round_4_judges_b_in_its_own_section(tmp_path, monkeypatch):
    """``--round 4`` reads the bfloat16 candidate B (``smdp_v1_B``, runs under ``B/``) and writes its own results
    section after round 3's, leaving round 3's as it was."""
    reports, runs = _recipes(tmp_path, [("reference", 0.1, 90.0), ("B", 0.3, 60.0)], max_gradient_steps=155480)
    doc = tmp_path / "budget.md"
    doc.write_text("# Budget\n\n## Results, round 3\n\nround 3's table\n")
    _script(monkeypatch, "--round", "4", "--reports", reports, "--runs", runs, "--out", doc)
    text = doc.read_text()
    assert text.startswith("# Budget\n\n## Results, round 3\n\nround 3's table\n\n## Results, round 4")
    assert "| hopper | B (155,480 steps) | 0.31 ± 0.01 (3) | 61.0 ± 1.0 (3) |" in text
    assert "**No candidate passes; the reference recipe stays.**" in text and "S10" not in text


def test_the_script_reads_a_null_open_loop_mse_as_non_finite(tmp_path, monkeypatch):
    """Strict JSON writes a diverged (non-finite) MSE as null: the script fails (a) on it, not a missing seed."""
    reports, runs = _recipes(tmp_path, [("reference", 0.1, 90.0), ("S10", 0.11, 91.0)])
    (tmp_path / "smdp_v1_S10" / "walker2d-medium-seed1.json").write_text(json.dumps({"open_loop": {"mse": {"100": None}}}))
    doc = tmp_path / "budget.md"
    doc.write_text("# Budget\n")
    _script(monkeypatch, "--reports", reports, "--runs", runs, "--out", doc)
    text = doc.read_text()
    assert "| walker2d | S10 (38,870 steps) | seeds 0.11, inf, 0.13 (3) |" in text and "S10 passes" not in text
