"""A finished run's policy in the real environment again: score, return and episode length per episode.

    python examples/evaluate.py outputs/hopper-medium/bies/seed0                # the run's own 10 evaluation episodes
    python examples/evaluate.py outputs/hopper-medium/bies/seed0 --episodes 50 --seed 5000   # other start states

The policy is rebuilt from the run's resolved config (``RUN_DIR/.hydra/config.yaml``: the dataset
whose state statistics normalise it, the architecture) and its searcher's state from
``RUN_DIR/checkpoint.pt`` (``weights_only``): θ is the search's current one, the final one for a
finished run (COMO-CMA-ES: the point of its front it deploys). With the default episodes and seed,
on the run's device, the evaluation is exactly the run's last one, so the score reproduces
``summary.json``'s ``final_score``; the per-episode lengths say what a score alone cannot (on
hopper, 1000 steps and a return near 1000 is a policy that stands without moving; halfcheetah's
episodes always last 1000). Prints one JSON object and writes nothing to the run directory, so it
is safe on a running run; a dataset missing from the cache is generated first, as the run did.
It needs a run directory of ``examples/bies.py`` (an ``outputs/`` or sweep run): the archive in
``docs/results_runs`` keeps no checkpoint.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from omegaconf import OmegaConf  # noqa: E402

import torchrl_bies  # noqa: F401, E402  (before torch: MKL's Intel path on an AMD CPU, torchrl_bies.mkl_dispatch)
import torch  # noqa: E402

from torchrl_bies.builders import make_policy  # noqa: E402
from torchrl_bies.data import make_offline_data  # noqa: E402
from torchrl_bies.run_identity import run_config_key  # noqa: E402
from torchrl_bies.checkpoint import json_safe, load_checkpoint  # noqa: E402
from torchrl_bies.refusals import one_line_errors  # noqa: E402
from torchrl_bies.evaluation.real_env import evaluate_policy  # noqa: E402
from torchrl_bies.runtime import configure_threads  # noqa: E402
from torchrl_bies.seeding import run_seeds  # noqa: E402
from torchrl_bies.trainers.loop import mean_length  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run directory of examples/bies.py")
    parser.add_argument("--episodes", type=int, default=None, help="default: the run's algo.eval.episodes")
    parser.add_argument("--seed", type=int, default=None,
                        help="episode i is reset with seed + i (default: the run's evaluation seed)")
    parser.add_argument("--device", default=None, help="the policy's device (default: the run's)")
    args = parser.parse_args()
    config, checkpoint = args.run_dir / ".hydra" / "config.yaml", args.run_dir / "checkpoint.pt"
    if not config.is_file():
        raise SystemExit(f"error: {config} not found: give the directory of a run of examples/bies.py")
    if not checkpoint.is_file():
        raise SystemExit(f"error: {checkpoint} not found: a run writes it at its first iteration (an algo=bc run "
                         "at its end)")
    if args.episodes is not None and args.episodes < 1:
        raise SystemExit(f"error: --episodes must be ≥ 1, got {args.episodes}")
    cfg = OmegaConf.load(config)
    if "algo" not in cfg:
        raise SystemExit(f"error: {args.run_dir} is not a run of examples/bies.py (no algo in its config; a MOPO "
                         "run deploys a SAC actor, not a θ)")
    device = args.device or cfg.get("device", "cpu")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit(f"error: the run used device={device}, which this machine lacks: pass --device cpu "
                         "(the score may then differ from the run's in the last digits)")
    state = load_checkpoint(checkpoint, fix="rerun the run's command to remake it")
    if state.get("config_key") != run_config_key(cfg):  # an edited config would score θ on another dataset
        raise SystemExit(f"error: {checkpoint} was written by a run of another configuration than {config} (edited "
                         "since?): restore the run's config, or rerun the run to evaluate this one")
    theta = state.get("theta", state.get("searcher", {}).get("theta"))  # BiES checkpoints from before "theta"
    if theta is None:
        raise SystemExit(f"error: {checkpoint} predates the deployed θ in checkpoints (algo={cfg.algo.name} keeps "
                         "only a replay of its search): rerun the run with resume=false to evaluate it")
    if not torch.is_tensor(theta) or not torch.isfinite(theta).all():
        bad = int((~torch.isfinite(theta)).sum()) if torch.is_tensor(theta) else "all"
        raise SystemExit(f"error: θ in {checkpoint} is not finite ({bad} of its entries): there is no policy to "
                         "evaluate; rerun the run (resume=false) with a smaller algo.lr")
    configure_threads(cfg.get("threads", "auto"))

    data = make_offline_data(cfg.env.name, cfg.data, progress=True)
    policy = make_policy(cfg.algo.policy, data).to(device)
    policy.load_flat_parameters(theta.to(policy.flat_parameters()))
    seed = run_seeds(cfg.seed).eval if args.seed is None else args.seed
    out = evaluate_policy(cfg.env.name, policy, episodes=args.episodes or cfg.algo.eval.episodes, seed=seed,
                          ref_scores=data.stats.ref_scores)
    lengths = out["length"]
    print(json.dumps(json_safe({"run": str(args.run_dir), "env": cfg.env.name, "level": cfg.data.level, "algo": cfg.algo.name,
                      "seed": cfg.seed, "iteration": state["searcher"].get("iteration"), "eval_seed": seed,
                      "score_mean": out["score_mean"], "score_std": out["score_std"],
                      "return_mean": sum(out["returns"]) / len(out["returns"]),
                      "length_mean": mean_length(out), "length_min": min(lengths),
                      "length_max": max(lengths), "scores": out["scores"], "lengths": lengths}),
                     indent=1, allow_nan=False))  # strict JSON: a non-finite score is null


if __name__ == "__main__":
    with one_line_errors():
        main()
