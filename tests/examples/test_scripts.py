"""Each example script runs end to end as a subprocess with tiny budgets."""
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _run(args, root, cwd):
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc


def test_generate_datasets_script(root, tmp_path):
    proc = _run([str(REPO / "examples" / "generate_datasets.py"), "--env", "hopper", "--level", "random",
                 "--num-steps", "2000"], root, tmp_path)
    assert "hopper-random: 2000 transitions" in proc.stdout


def test_generate_datasets_bad_level(root, tmp_path):
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root)}
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "generate_datasets.py"), "--level", "epic"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "unknown level 'epic'; valid choices: random, medium, medium-replay" in proc.stderr


def test_train_smdp_script(root, tmp_path):
    run_dir = tmp_path / "run"
    _run([str(REPO / "examples" / "train_smdp.py"), "env=hopper", "data=random", "data.num_steps=3000",
          "model=tiny", "progress=false", f"hydra.run.dir={run_dir}"], root, tmp_path)
    report = json.loads((run_dir / "smdp_report.json").read_text())
    assert report["epochs"] == 2 and len(report["holdout_mse"]) == 3 and not report["cache_hit"]
    assert report["open_loop"]["1"]["mse"]["1"] > 0
    _run([str(REPO / "examples" / "train_smdp.py"), "env=hopper", "data=random", "data.num_steps=3000",
          "model=tiny", "progress=false", f"hydra.run.dir={run_dir}"], root, tmp_path)
    assert json.loads((run_dir / "smdp_report.json").read_text())["cache_hit"]
