"""S-MDP rollout throughput against this machine's own batched-matmul rate, measured in one run.

    python benchmarks/rollout.py                      # default sizes, JSON to benchmarks/results/rollout.json
    python benchmarks/rollout.py --device cuda --threads 0

(a) peak ``torch.bmm`` GFLOP/s at the ensemble's hidden-layer shape ``[E, B, 200] x [E, 200, 200]``;
(b) one S-MDP step (policy population + ensemble + termination + q + u) for 64, 512, 4096 rows:
    rows/s, achieved GFLOP/s and its fraction of (a);
(c) one full BiES iteration (2N candidates x M starts x H steps) through ``SMDPEnv.rollout`` and through
    the fused loop, and their ratio, at H = 100 and at the paper's H = 1000.
(d) with ``--trained``: the fused iteration on the trained hopper-medium S-MDP (seed 0, from the cache:
    run ``python examples/train_smdp.py env=hopper data=medium`` first), where rows terminate: the
    ensemble on every row vs only on the rows still alive (``SMDPProblem(compact=True)``, the default),
    from a briefly behaviour-cloned policy and from a random one.
Medians over repeats; (a)-(c) use an untrained ensemble with termination disabled (halfcheetah), so every
row lives for the whole horizon (the worst case).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, installed or not
sys.path.insert(0, str(Path(__file__).parent))
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch

from common import bmm_peak_gflops, machine_info, median_time, print_header, write_result  # noqa: E402

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.es.problem import SMDPProblem
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import halfcheetah
from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation
from torchrl_bies.runtime import flush_denormals
from torchrl_bies.config import CONFIG_DIR

OBS, ACT = 11, 3  # hopper


def ensemble_flops(model: GaussianEnsemble, rows: int) -> float:
    sizes = [(layer.weight.shape[1], layer.weight.shape[2]) for layer in [*model.layers, model.head]]
    return 2.0 * rows * model.num_members * sum(i * o for i, o in sizes)


def policy_flops(policy: MLPPolicy, rows: int) -> float:
    return 2.0 * rows * sum(layer.in_features * layer.out_features for layer in policy.layers)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's default)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--iteration-repeats", type=int, default=3)
    parser.add_argument("--trained", action="store_true", help="also (d): compaction on the trained S-MDP")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "rollout.json"))
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    flush_denormals()  # trained ensembles hold denormal floats: ~1.5x slower without this
    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT).to(device).eval()
    policy = MLPPolicy(OBS, ACT, hidden=(64, 64)).to(device)
    pop = PolicyPopulation(policy)
    result = machine_info(device)

    # (a) peak bmm rate at the ensemble's hidden shape
    peak = bmm_peak_gflops(device, repeats=args.repeats)
    result["bmm_gflops"] = peak
    peak_rate = max(peak.values())

    # (b) one S-MDP step
    init = torch.randn(100, OBS, device=device)
    env = SMDPEnv(model, init, halfcheetah, -1.0, 1.0, device=device, seed=0)
    step = {}
    with torch.inference_mode():
        for rows in (64, 512, 4096):
            P = 64 if rows >= 64 else rows
            s = torch.randn(P, rows // P, OBS, device=device)
            theta = policy.flat_parameters().to(device).expand(P, -1).contiguous()

            def one_step():
                a = pop(theta, s).reshape(rows, ACT)
                return env.world(s.reshape(rows, OBS), a)

            dt = median_time(one_step, args.repeats, device)
            flops = ensemble_flops(model, rows) + policy_flops(policy, rows)
            a = torch.zeros(rows, ACT, device=device)
            dt_ens = median_time(lambda: model(s.reshape(rows, OBS), a), args.repeats, device)
            step[rows] = {"rows_per_s": rows / dt, "gflops": flops / dt / 1e9,
                          "fraction_of_peak": flops / dt / 1e9 / peak_rate, "ms": dt * 1e3,
                          "ensemble_ms": dt_ens * 1e3, "ensemble_mflop": ensemble_flops(model, rows) / 1e6,
                          "ensemble_gflops": ensemble_flops(model, rows) / dt_ens / 1e9}
    result["smdp_step"] = step

    # (c) a whole BiES iteration: SMDPEnv.rollout vs the fused loop
    iteration = {}
    for horizon in (100, 1000):
        problem = SMDPProblem(env, pop, horizon=horizon, num_starts=4)
        theta = policy.flat_parameters().to(device) + 0.01 * torch.randn(64, policy.num_parameters, device=device)
        compiled = SMDPProblem(env, pop, horizon=horizon, num_starts=4, compile=True)
        times = {}
        for mode in ("fused", "env"):
            problem.rollout = mode
            times[mode] = median_time(lambda: problem.evaluate(theta), args.iteration_repeats, device)
        times["compiled"] = median_time(lambda: compiled.evaluate(theta), args.iteration_repeats, device)
        iteration[horizon] = {"fused_s": times["fused"], "env_s": times["env"], "compiled_s": times["compiled"],
                              "env_over_fused": times["env"] / times["fused"],
                              "compiled_over_fused": times["compiled"] / times["fused"], "rows": 64 * 4}
    result["bies_iteration"] = iteration
    if args.trained:
        result["compaction"] = compaction(device, args.iteration_repeats)

    print_header(result, peak)
    print("(b) S-MDP step     rows/s      GFLOP/s   of peak | ensemble forward alone: ms, MFLOP, GFLOP/s")
    for rows, s in step.items():
        print(f"    {rows:>5} rows {s['rows_per_s']:>11,.0f} {s['gflops']:>10.1f} {100 * s['fraction_of_peak']:>7.0f} % | "
              f"{s['ensemble_ms']:.2f} ms, {s['ensemble_mflop']:.0f} MFLOP, {s['ensemble_gflops']:.1f}")
    print("(c) BiES iteration (64 candidates x 4 starts): fused | SMDPEnv.rollout (ratio) | compiled (ratio)")
    for h, it in iteration.items():
        print(f"    H={h:<5} {it['fused_s']:.2f} s | {it['env_s']:.2f} s ({it['env_over_fused']:.2f}) | "
              f"{it['compiled_s']:.2f} s ({it['compiled_over_fused']:.2f})")
    for label, c in result.get("compaction", {}).items():
        print(f"(d) trained hopper-medium S-MDP, {label}: mean length {c['mean_length']:.0f} of 1000, "
              f"all rows {c['full_s']:.2f} s | live rows {c['compact_s']:.2f} s ({c['compact_over_full']:.2f})")
    write_result(result, args.out)


def compaction(device, repeats: int) -> dict:
    """(d): one BiES iteration (64 candidates x 4 starts, H = 1000) on the trained hopper-medium S-MDP."""
    from hydra import compose, initialize_config_dir

    from torchrl_bies.builders import make_policy, make_smdp_model
    from torchrl_bies.data import make_offline_data
    from torchrl_bies.es.from_config import make_problem
    from torchrl_bies.envs import make_smdp_env
    from torchrl_bies.policies import BCConfig, behavior_cloning

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["env=hopper", "data=medium", "seed=0"])
    data = make_offline_data(cfg.env.name, cfg.data, progress=False)
    model, info = make_smdp_model(cfg.model, data, 0, str(device), progress=False)
    if not info["cache_hit"]:
        raise SystemExit("--trained needs the cached hopper-medium S-MDP: python examples/train_smdp.py env=hopper data=medium")
    env = make_smdp_env(model, data, device=device, seed=1)
    policy = make_policy(cfg.algo.policy, data).to(device)
    problem = make_problem(cfg.algo, env, policy)
    out = {}
    for label in ("random policy", "BC policy (2000 steps)"):
        if label.startswith("BC"):
            behavior_cloning(policy, data, BCConfig(steps=2000), device=device, progress=False)
        theta = policy.flat_parameters().to(device) + 0.02 * torch.randn(64, policy.num_parameters, device=device)
        starts = problem.start_states(32)
        times, length = {}, None
        for compact in (False, True):
            problem.compact = compact
            state = problem.state_dict()

            def run():
                problem.load_state_dict(state)
                return problem.evaluate(theta, starts)

            times[compact] = median_time(run, repeats, device)
            length = float(run()["length"].mean())
        out[label] = {"mean_length": length, "full_s": times[False], "compact_s": times[True],
                      "compact_over_full": times[True] / times[False]}
    return out


if __name__ == "__main__":
    main()
