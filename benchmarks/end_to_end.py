"""Wall time per stage and peak resident memory of ``examples/bies.py`` (one subprocess run).

    python benchmarks/end_to_end.py                                # env=hopper data=medium, the default run
    python benchmarks/end_to_end.py -- +experiment=quick           # extra Hydra overrides after --

Stages come from the run's ``summary.json`` (data, S-MDP, BC, ES iterations incl. evaluation);
peak memory is the child's maximum resident set size. Run it twice to see cold and warm caches
(the second run reuses the generated dataset, its memory map and the trained S-MDP); a cold run from
nothing at all: ``TORCHRL_BIES_DATA=$(mktemp -d) python benchmarks/end_to_end.py``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--data", default="medium")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "end_to_end.json"))
    parser.add_argument("--run-dir", default=None, help="the run's Hydra directory (default: a new temporary one)")
    parser.add_argument("--label", default="", help="what this record is, e.g. 'before' / 'after' (shown in the report)")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    run_dir = Path(args.run_dir) if args.run_dir else Path(tempfile.mkdtemp(prefix="bies_e2e_"))
    cmd = [sys.executable, str(REPO / "examples" / "bies.py"), f"env={args.env}", f"data={args.data}",
           "resume=false", f"hydra.run.dir={run_dir}", *args.overrides]
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t0
    load_after = os.getloadavg()[0]
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    summary = json.loads((run_dir / "summary.json").read_text())
    result = {"command": " ".join(cmd[1:]), "data_root": os.environ.get("TORCHRL_BIES_DATA", "default"),
              "threads": os.environ.get("OMP_NUM_THREADS", "default"), "wall_s": wall, "peak_rss_mb": peak_kb / 1024,
              "stages_s": summary["times"], "smdp_cache_hit": summary["smdp_cache_hit"],
              "final_score": summary["final_score"], "bc_score": summary["bc_score"], "algo": summary["algo"],
              "label": args.label, "cpus": os.cpu_count(), "loadavg_1min": [load_before, load_after],
              "machine": summary.get("machine"), "run_threads": summary.get("threads"),
              "date": time.strftime("%Y-%m-%d %H:%M")}
    print(json.dumps(result, indent=1))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    previous = json.loads(out.read_text()) if out.is_file() else []
    out.write_text(json.dumps([*previous, result], indent=1))


if __name__ == "__main__":
    main()
