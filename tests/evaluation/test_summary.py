"""RunSummary: every summary.json the repository archives loads and writes back the same keys and values;
what no summary holds is refused; the table bies.py prints; archived runs grouped by the key they recorded."""
import json
import re
import warnings
from pathlib import Path

import pytest

from torchrl_bies.checkpoint import json_safe
from torchrl_bies.evaluation.results import collect_runs, method_labels
from torchrl_bies.evaluation.summary import UNRECORDED, RunSummary

REPO = Path(__file__).resolve().parents[2]
ARCHIVED = sorted(REPO.glob("docs/**/summary.json"))


def test_the_repository_archives_summaries_of_both_scripts():
    algos = {json.loads(p.read_text())["algo"] for p in ARCHIVED}
    assert len(ARCHIVED) > 100 and {"bies", "bc", "como_cma_es", "mopo"} <= algos


@pytest.mark.parametrize("path", ARCHIVED, ids=lambda p: str(p.relative_to(REPO / "docs")))
def test_every_archived_summary_loads_and_writes_back_what_it_read(path):
    text = path.read_text()
    summary = RunSummary.from_json(text, source=path)
    # no key added, none lost, every value kept (the bare NaN of runs older than strict JSON written as null)
    assert json.loads(summary.to_json()) == json_safe(json.loads(text))


def test_a_summary_older_than_a_field_leaves_it_unrecorded():
    old = RunSummary.from_json(json.dumps({"env": "hopper", "level": "medium", "algo": "bies", "seed": 1,
                                           "final_score": 40, "bc_score": None}))
    assert old.final_length is UNRECORDED and old.bc_score is None and not old.config_key
    assert "final_length" not in old.to_dict() and old.to_dict()["bc_score"] is None


@pytest.mark.parametrize("change, message", [
    ({"final_score": "40.0"}, "final_score is str ('40.0'), expected float or null"),
    ({"seed": True}, "seed is bool (True), expected int"),
    ({"times": [1.0]}, "times is list ([1.0]), expected dict"),
    ({"score": 40.0}, "unknown key(s) 'score'"),
    ({"env": None}, "env is NoneType (None), expected str"),
])
def test_a_key_or_a_type_no_summary_has_is_refused(tmp_path, change, message):
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"env": "hopper", "level": "medium", "algo": "bies", "seed": 0, "final_score": 1.0,
                                **change}))
    with pytest.raises(ValueError, match=re.escape(f"{path}: {message}")):
        RunSummary.read(path)


def test_a_summary_without_a_required_key_or_not_json_is_refused(tmp_path):
    with pytest.raises(ValueError, match="x.json: no seed, final_score"):
        RunSummary.from_json('{"env": "hopper", "level": "medium", "algo": "bies"}', source="x.json")
    with pytest.raises(ValueError, match="corrupt summary file x.json"):
        RunSummary.from_json('{"env": ', source="x.json")
    with pytest.raises(ValueError, match="x.json: a summary is a JSON object, not list"):
        RunSummary.from_json("[]", source="x.json")


def test_the_table_shows_the_deployed_theta_the_weight_trend_and_a_run_without_bc():
    rows = [{"iteration": i, "eval_score": 50.0 if i == 40 else None, "eval_score_std": 2.0, "alpha": a,
             "multiplier": None, "model_return": 1000.0, "model_score": 33.0, "wall_time_s": float(i)}
            for i, a in zip(range(1, 41), [0.2] * 20 + [0.8] * 20)]
    summary = RunSummary.from_search(rows, {"score_mean": 10.0, "score_std": 1.0}, start_length=None,
                                     bc_enabled=False, env="hopper", level="medium", algo="bies_no_bc", seed=0,
                                     times={"es_s": 40.0})
    summary.deployed_uncertainty_stop = {"score": 45.0, "iteration": 30}
    assert summary.table().splitlines() == [
        "initial score                       10.0",
        "final score                         50.0 ± 2.0",
        "best score                          50.0",
        "deployed (uncertainty_stop)         45.0 (θ of iteration 30)",
        "model return (θ)                    1000.0 (score 33.0)",
        "alpha mean [min, max] (IQR)         0.50 [0.20, 0.80] (0.60)",
        "weight, first → last 20 iterations  α 0.20 → 0.80",
        "wall time                           es 40s"]
    bc = RunSummary.from_search([], {"score_mean": 10.0, "score_std": 1.0}, start_length=900.0, bc_enabled=True,
                                env="hopper", level="medium", algo="bc", seed=0, times={})
    assert bc.final_length == 900.0 and bc.iterations == 0 and bc.bc_score == 10.0
    assert "alpha mean [min, max] (IQR)  –" in bc.table() and json.loads(bc.to_json())["alpha_mean"] is None


def test_archived_runs_are_grouped_by_the_config_key_their_summary_recorded(tmp_path):
    """An archive keeps summary.json, not .hydra/config.yaml: the key the run recorded groups it."""
    for config, seeds in (("a1b2c3d4e5f6a7b8", (0, 1)), ("ffff0000ffff0000", (0,))):
        for seed in seeds:
            RunSummary(env="hopper", level="medium", algo="bies", seed=seed, final_score=50.0 + seed,
                       config_key=config).write(tmp_path / config / f"seed{seed}" / "summary.json")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # seed 0 of each: two groups, no duplicate dropped
        runs = collect_runs([tmp_path])
    assert sorted(r["config_key"] for r in runs) == ["a1b2c3d4e5f6a7b8", "a1b2c3d4e5f6a7b8", "ffff0000ffff0000"]
    assert sorted(set(method_labels(runs).values())) == ["bies@a1b2c3d4", "bies@ffff0000"]
