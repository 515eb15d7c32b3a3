"""Golden regression: the quick preset's metrics and final search state for bies, bies_paper, es_wp, como_cma_es.

Written before the driver refactor of issue #12: a refactor must reproduce these runs bit for bit
(every metrics.csv column but the wall time, and the searcher's final state), or change them only
where a bug fix says so in its commit. One torch thread, so float reductions are reproducible.

Regenerate (after an intended change, stated in the commit message):

    TORCHRL_BIES_UPDATE_GOLDEN=1 python -m pytest tests/golden
"""
import csv
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).with_name("golden.json")
ALGOS = ("bies", "bies_paper", "es_wp", "como_cma_es")
QUICK = ["env=hopper", "data=medium", "+experiment=quick", "progress=false", "seed=0"]


def _digest(t: torch.Tensor) -> str:
    return hashlib.sha256(t.detach().cpu().contiguous().numpy().tobytes()).hexdigest()


def _record(run_dir: Path) -> dict:
    with open(run_dir / "metrics.csv") as f:
        rows = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]
    state = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=True)["searcher"]
    if "theta" in state:  # BiES: θ and the optimiser's moments
        search = {"theta": _digest(state["theta"]),
                  "optimizer": [_digest(v) for s in state["optimizer"]["state"].values() for v in s.values()
                                if isinstance(v, torch.Tensor)]}
    else:  # COMO-CMA-ES: every objective value it was told (its state is their replay)
        search = {"told": _digest(state["told"])}
    summary = json.loads((run_dir / "summary.json").read_text())
    return {"metrics": rows, "search": search, "final_score": summary["final_score"]}


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("golden")
    env = {**os.environ, "TORCHRL_BIES_DATA": str(tmp / "root"), "OMP_NUM_THREADS": "1"}
    out = {}
    for algo in ALGOS:
        run_dir = tmp / algo
        proc = subprocess.run([sys.executable, str(REPO / "examples" / "bies.py"), *QUICK, f"algo={algo}",
                               f"hydra.run.dir={run_dir}"], cwd=tmp, env=env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        out[algo] = _record(run_dir)
    if os.environ.get("TORCHRL_BIES_UPDATE_GOLDEN") == "1":
        GOLDEN.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return out


@pytest.mark.parametrize("algo", ALGOS)
def test_quick_preset_reproduces_the_golden_run(records, algo):
    golden = json.loads(GOLDEN.read_text())[algo]
    got = records[algo]
    assert got["search"] == golden["search"], f"{algo}: the final search state changed"
    assert len(got["metrics"]) == len(golden["metrics"])
    for i, (a, b) in enumerate(zip(got["metrics"], golden["metrics"])):
        assert a == b, f"{algo}: metrics.csv row {i + 1} changed: {set(k for k in a if a.get(k) != b.get(k))}"
    assert got["final_score"] == golden["final_score"]
