"""Issue #50 item 6's harness: the sweeps it prints and its table, on hand-made runs."""
import csv
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "scripts"))

import sensitivity_study as study  # noqa: E402


def _run(root: Path, cell: str, task: str, algo: str, start: float, final: float, model: list[float]):
    d = root / cell / task / algo / "seed0"
    d.mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps({"algo": algo, "seed": 0, "initial_score": start, "final_score": final}))
    with open(d / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["iteration", "model_score"])
        w.writeheader()
        w.writerows({"iteration": i, "model_score": m} for i, m in enumerate(model, 1))


def test_commands_cover_the_declared_grid_with_b_half_of_n():
    lines = study.commands(["bies", "es_wp"], Path("a"), Path("s"))
    assert len(lines) == len(study.SIGMAS) * len(study.PAIRS) == 6
    assert len({line.split("--dir ")[1].split()[0] for line in lines}) == 6  # one sweep folder per cell
    assert all("--tasks halfcheetah-random walker2d-random halfcheetah-mixed" in line and "--seeds 0" in line
               for line in lines)
    assert lines[-1].endswith("-- algo.sigma=0.1 algo.num_pairs=64 algo.num_elites=32")


def test_report_reads_each_cell_and_whether_the_run_moved(tmp_path):
    _run(tmp_path, "sigma0.05_N64", "walker2d-random", "es_wp_sgd_decay", 1.2, 1.3, [2.0, 2.1, 2.3])
    _run(tmp_path, "sigma0.1_N32", "walker2d-random", "es_wp_sgd_decay", 1.2, 6.0, [2.0, 5.0, 9.5])
    _run(tmp_path, "other", "walker2d-random", "bies", 1.2, 99.0, [2.0, 50.0])  # not a declared cell: not read
    text = study.report(tmp_path)
    assert "| `es_wp_sgd_decay` | 0.05 | 64 | 1.2 | 1.3 | 2.00 → 2.30 | +1.0 | no |" in text
    assert "| `es_wp_sgd_decay` | 0.1 | 32 | 1.2 | 6.0 | 2.00 → 9.50 | +3.5 | yes |" in text
    assert "99.0" not in text and "## halfcheetah-random" not in text
    assert "No run archived" in study.report(tmp_path / "empty")


def test_cli_refuses_an_unknown_method_naming_the_valid_ones():
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "sensitivity_study.py"), "commands", "--methods",
                           "bies", "nope"], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 2 and "unknown algo config(s) nope; valid: " in proc.stderr and "es_wp" in proc.stderr
