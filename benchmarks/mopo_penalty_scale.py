"""How MOPO's penalised reward r̂ − λu looks on a dataset, with the cached S-MDP of a seed.

    python benchmarks/mopo_penalty_scale.py --env walker2d --seed 0 --penalty 5

Takes 4096 random dataset transitions, steps the S-MDP once from each state with (a) the
dataset's own action and (b) a uniform random action, and prints the mean r̂, the mean and
median u, and the mean and the negative fraction of r̂ − λu. A mostly negative penalised
reward, with a termination function, makes the shortest episode the best one for SAC.
Uses the same config and cache as ``examples/mopo.py`` (trains the S-MDP when it is missing).
"""
from __future__ import annotations

import argparse

import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch
from tensordict import TensorDict
from hydra import compose, initialize

from torchrl_bies.builders import make_smdp_model
from torchrl_bies.data import make_offline_data
from torchrl_bies.envs.factory import make_smdp_env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--level", default="medium")
    parser.add_argument("--seed", type=int, default=0, help="the S-MDP's seed")
    parser.add_argument("--penalty", type=float, default=5.0, help="λ")
    parser.add_argument("--num", type=int, default=4096, help="dataset transitions probed")
    args = parser.parse_args()
    with initialize(config_path="../torchrl_bies/conf", version_base="1.3"):
        cfg = compose("mopo", overrides=[f"env={args.env}", f"data={args.level}", f"seed={args.seed}"])
    data = make_offline_data(cfg.env.name, cfg.data, progress=True)
    model, _ = make_smdp_model(cfg.model, data, cfg.seed, "cpu", progress=True)
    g = torch.Generator().manual_seed(0)
    rows = data.data[torch.randint(len(data), (args.num,), generator=g)]
    env = make_smdp_env(model, data, batch_size=[args.num], seed=0, init_states=rows["observation"],
                        uncertainty_members=cfg.model.uncertainty_members)
    td = env.reset(TensorDict(start_state=rows["observation"], batch_size=[args.num]))  # each with its own action
    random_action = torch.rand(rows["action"].shape, generator=g) * 2 - 1
    for name, action in (("dataset action", rows["action"]), ("uniform random action", random_action)):
        nxt = env.step(td.clone().set("action", action))["next"]
        r, u = nxt["reward"].squeeze(-1), nxt["u"].squeeze(-1)
        pen = r - args.penalty * u
        print(f"{args.env}-{args.level} seed {args.seed}, {name}: r̂ {r.mean():.3f}, u {u.mean():.3f} "
              f"(median {u.median():.3f}), r̂ − {args.penalty:g}u {pen.mean():.3f}, "
              f"negative on {(pen < 0).float().mean():.0%}")


if __name__ == "__main__":
    main()
