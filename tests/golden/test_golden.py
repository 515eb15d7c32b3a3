"""Golden regression: the quick preset's metrics and final search state for bies, bies_paper, es_wp, como_cma_es.

Written before the driver refactor of issue #12: a refactor must reproduce these runs bit for bit
(every metrics.csv column but the wall time, and the searcher's final state), or change them only
where a bug fix says so in its commit. One torch thread, so float reductions are reproducible.

Bit for bit holds on one CPU model only (float rounding differs between CPUs: on an AMD EPYC the quick
preset's hopper-medium data already differs from the Intel Xeon's), so ``golden.json`` holds one record
per CPU model (:func:`torchrl_bies.runtime.machine_name`) beside ``"reference"``, the Intel Xeon's that
the driver refactor was checked on; a CPU without its own record is held to the reference and says how
to record its own, which is only valid on a commit whose run matches the reference on a machine that has it.

Regenerate this machine's record (after an intended change, stated in the commit message; regenerate
every recorded machine's then):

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

from torchrl_bies.runtime import machine_name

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
    if os.environ.get("TORCHRL_BIES_UPDATE_GOLDEN") == "1":  # this machine's record only
        recorded = json.loads(GOLDEN.read_text())
        recorded[machine_name()] = out
        GOLDEN.write_text(json.dumps(recorded, indent=1, sort_keys=True) + "\n")
    return out


def _golden() -> tuple[str, dict]:
    """This machine's record if it has one, else the reference's: ``(whose, record)``."""
    recorded = json.loads(GOLDEN.read_text())
    whose = machine_name() if machine_name() in recorded else "reference"
    return whose, recorded[whose]


#: metrics columns added after a machine's record was made (the trade-off study's): compared where a record has them
COLUMNS_ADDED = {"lr", "sigma", "scale_r", "scale_q", "multiplier", "J_q_bound", "J_r_lcb_mean",
                 "model_return_member_min", "model_return_member_max", "model_return_member_std", "model_return_lcb"}


@pytest.mark.parametrize("algo", ALGOS)
def test_quick_preset_reproduces_the_golden_run(records, algo):
    whose, goldens = _golden()
    golden = goldens[algo]
    got = records[algo]
    hint = ("" if whose != "reference" else f" (against the reference machine's record: this CPU, {machine_name()!r}, "
            "has none; record it with TORCHRL_BIES_UPDATE_GOLDEN=1 at a commit that matches the reference on its CPU)")
    assert got["search"] == golden["search"], f"{algo}: the final search state changed" + hint
    assert len(got["metrics"]) == len(golden["metrics"])
    for i, (a, b) in enumerate(zip(got["metrics"], golden["metrics"])):
        # a record made before a column existed holds the columns it had; a new column is an addition only
        added = set(a) - set(b)
        assert added <= COLUMNS_ADDED, f"{algo}: metrics.csv has columns no record knows: {added - COLUMNS_ADDED}"
        a = {k: v for k, v in a.items() if k in b}
        assert a == b, f"{algo}: metrics.csv row {i + 1} changed: {set(k for k in b if a.get(k) != b.get(k))}" + hint
    assert got["final_score"] == golden["final_score"]
