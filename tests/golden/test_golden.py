"""Golden regression: the quick preset's metrics and final search state for bies, bies_paper, es_wp, como_cma_es.

Written before the driver refactor of issue #12: a refactor must reproduce these runs bit for bit
(every metrics.csv column but the wall time, and the searcher's final state), or change them only
where a bug fix says so in its commit. One torch thread, so float reductions are reproducible.

Bit for bit holds on one CPU model only (the S-MDP training and the ES run float32 kernels whose rounding
differs between CPUs), so ``golden.json`` holds one record per CPU model
(:func:`torchrl_bies.runtime.machine_name`). On a CPU with a record the runs must match it bit for bit; on
a CPU without one the test skips, saying so and how to record one (only valid on a commit whose runs match
the record of a machine that has one). ``TORCHRL_BIES_GOLDEN_MACHINE`` overrides the machine name (to
check the skip).

An AMD EPYC whose MKL takes its Intel path (``torchrl_bies.mkl_dispatch``, the default there) matched the
Intel Xeon's record bit for bit (2026-12-24: the data, the S-MDP training and all four runs), so its entry
named the Xeon's (``same_as``) until ``bies`` was recorded on it (2026-12-25, with the other four runs checked
equal to the Xeon's first); with ``TORCHRL_BIES_MKL_DISPATCH=off`` it has a record of its own.

A record may lack an algo added after it was made (``bies`` once issue #50 adopted its winner, recorded on the AMD
EPYC first): that algo's test skips on such a CPU, naming the command that records it; the others still run.

Regenerate this machine's record (after an intended change, stated in the commit message; regenerate
every recorded machine's then, or drop the records that can no longer be checked):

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

#: one worker computes the module's golden runs (a module fixture), not each worker that gets a test
pytestmark = pytest.mark.xdist_group("golden")

REPO = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).with_name("golden.json")
#: the first edition's default is bies_mgda (the same config and bits as algo=bies before issue #50 adopted its
#: winner), so the records stay comparable across that change; ``bies`` is the default of today
ALGOS = ("bies", "bies_mgda", "bies_paper", "es_wp", "como_cma_es")
RECORD_COMMAND = "TORCHRL_BIES_UPDATE_GOLDEN=1 python -m pytest tests/golden"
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


def _machine() -> str:
    return os.environ.get("TORCHRL_BIES_GOLDEN_MACHINE") or machine_name()


def _updating() -> bool:
    return os.environ.get("TORCHRL_BIES_UPDATE_GOLDEN") == "1"


def golden_record(machine: str) -> dict | None:
    """The record of ``machine``, or ``None`` when golden.json has none for it. An entry ``{"same_as": other}``
    is a machine measured to reproduce ``other``'s record bit for bit (an AMD CPU whose MKL takes its Intel
    path, :mod:`torchrl_bies.mkl_dispatch`, reproduces an Intel CPU with the same torch kernels)."""
    recorded = json.loads(GOLDEN.read_text())
    record = recorded.get(machine)
    return recorded[record["same_as"]] if record is not None and set(record) == {"same_as"} else record


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    if golden_record(_machine()) is None and not _updating():
        pytest.skip(f"no golden record for this CPU ({_machine()!r}; recorded: "
                    f"{', '.join(json.loads(GOLDEN.read_text()))}): bit-for-bit runs hold per CPU model. Record one "
                    f"with {RECORD_COMMAND} at a commit whose runs match a recorded machine's")
    tmp = tmp_path_factory.mktemp("golden")
    env = {**os.environ, "TORCHRL_BIES_DATA": str(tmp / "root"), "OMP_NUM_THREADS": "1"}
    out = {}
    recorded = golden_record(_machine()) or {}
    for algo in ALGOS if _updating() else [a for a in ALGOS if a in recorded]:
        run_dir = tmp / algo
        proc = subprocess.run([sys.executable, str(REPO / "examples" / "bies.py"), *QUICK, f"algo={algo}",
                               f"hydra.run.dir={run_dir}"], cwd=tmp, env=env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        out[algo] = _record(run_dir)
    if _updating():  # this machine's record only (an alias becomes a record of its own)
        recorded = json.loads(GOLDEN.read_text())
        recorded[_machine()] = out
        GOLDEN.write_text(json.dumps(recorded, indent=1, sort_keys=True) + "\n")
    return out


#: metrics columns added after a machine's record was made (the trade-off study's): compared where a record has them
COLUMNS_ADDED = {"lr", "sigma", "scale_r", "scale_q", "multiplier", "J_q_bound", "J_r_lcb_mean",
                 "model_return_member_min", "model_return_member_max", "model_return_member_std", "model_return_lcb"}


@pytest.mark.parametrize("algo", ALGOS)
def test_quick_preset_reproduces_the_golden_run(request, algo):
    recorded = golden_record(_machine())
    if recorded is not None and algo not in recorded and not _updating():  # before the runs: nothing to compare
        pytest.skip(f"the golden record of this CPU ({_machine()!r}) has no {algo!r} run (added after the record was "
                    f"made): record it with {RECORD_COMMAND} at a commit whose other runs match the record")
    records = request.getfixturevalue("records")
    golden = golden_record(_machine())[algo]
    got = records[algo]
    hint = f" (the record of {_machine()!r})"
    assert got["search"] == golden["search"], f"{algo}: the final search state changed" + hint
    assert len(got["metrics"]) == len(golden["metrics"])
    for i, (a, b) in enumerate(zip(got["metrics"], golden["metrics"])):
        # a record made before a column existed holds the columns it had; a new column is an addition only
        added = set(a) - set(b)
        assert added <= COLUMNS_ADDED, f"{algo}: metrics.csv has columns no record knows: {added - COLUMNS_ADDED}"
        a = {k: v for k, v in a.items() if k in b}
        assert a == b, f"{algo}: metrics.csv row {i + 1} changed: {set(k for k in b if a.get(k) != b.get(k))}" + hint
    assert got["final_score"] == golden["final_score"]


def test_every_alias_names_a_full_record():
    recorded = json.loads(GOLDEN.read_text())
    for machine, record in recorded.items():
        if "same_as" in record:
            assert set(record) == {"same_as"} and "same_as" not in recorded[record["same_as"]], machine


def test_a_cpu_without_a_record_skips_with_the_command():
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", str(Path(__file__)), "-k", "reproduces"],
                          env={**{k: v for k, v in os.environ.items() if k != "TORCHRL_BIES_UPDATE_GOLDEN"},
                               "TORCHRL_BIES_GOLDEN_MACHINE": "A CPU no one recorded"},  # (an update records nothing)
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0 and f"{len(ALGOS)} skipped" in proc.stdout, proc.stdout[-2000:]
    assert "no golden record for this CPU ('A CPU no one recorded'" in proc.stdout
    assert "TORCHRL_BIES_UPDATE_GOLDEN=1" in proc.stdout


def test_an_algo_a_record_lacks_skips_with_the_command():
    """A CPU whose record predates an algo (the Intel Xeon's and the AMD EPYC's without MKL's Intel path predate
    ``bies`` = ``bies_con_sgd``) skips that algo's test, naming the command that records it, and runs nothing for it."""
    lacking = [m for m, r in json.loads(GOLDEN.read_text()).items() if "same_as" not in r and set(ALGOS) - set(r)]
    if not lacking:
        pytest.skip("every record has every algo: no record to check the skip with")
    algo = sorted(set(ALGOS) - set(golden_record(lacking[0])))[0]
    node = f"{Path(__file__)}::test_quick_preset_reproduces_the_golden_run[{algo}]"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", node],
                          env={**{k: v for k, v in os.environ.items() if k != "TORCHRL_BIES_UPDATE_GOLDEN"},
                               "TORCHRL_BIES_GOLDEN_MACHINE": lacking[0]},
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0 and "1 skipped" in proc.stdout and "passed" not in proc.stdout, proc.stdout[-2000:]
    assert f"has no {algo!r} run" in proc.stdout and "TORCHRL_BIES_UPDATE_GOLDEN=1" in proc.stdout
