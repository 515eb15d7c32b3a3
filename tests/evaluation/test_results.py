"""results.py: a table from fake run directories with known numbers; refuses an empty directory."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_bies.evaluation.results import collect_runs, results_table

REPO = Path(__file__).resolve().parents[2]


def _fake_run(folder, algo, seed, score, env="hopper", level="medium"):
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"env": env, "level": level, "algo": algo, "seed": seed,
                                                     "final_score": score}))
    (folder / "metrics.csv").write_text("iteration,eval_score\n1,10\n2,\n3,%s\n" % score)


def test_table_from_known_runs(tmp_path):
    _fake_run(tmp_path / "a" / "bies" / "s0", "bies", 0, 50.0)
    _fake_run(tmp_path / "a" / "bies" / "s1", "bies", 1, 60.0)
    _fake_run(tmp_path / "b" / "bc" / "s0", "bc", 0, 40.0)
    _fake_run(tmp_path / "b" / "mopo" / "s0", "mopo", 0, 30.0, level="random")
    runs = collect_runs([tmp_path / "a", tmp_path / "b"])
    md, rows = results_table(runs)
    assert "| dataset | env | bc | bies | mopo |" in md
    assert "| medium | hopper | 40.0 ± 0.0 (1) | 55.0 ± 5.0 (2) | – |" in md
    assert "| random | hopper | – | – | 30.0 ± 0.0 (1) |" in md
    assert rows[0][:5] == ["dataset", "env", "bc_mean", "bc_std", "bc_n"]
    out = tmp_path / "out" / "results"
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path / "a"),
                           str(tmp_path / "b"), "--out", str(out)], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr
    assert (out.parent / "results.md").is_file() and (out.parent / "results.csv").is_file()
    assert (out.parent / "results_curves" / "hopper-medium.png").read_bytes()[:4] == b"\x89PNG"


def test_refuses_directory_without_runs(tmp_path):
    with pytest.raises(ValueError, match="no runs found under"):
        collect_runs([tmp_path])
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "results.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0 and "error: no runs found under" in proc.stderr
