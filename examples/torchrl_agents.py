"""TorchRL's PPO or SAC on the learned S-MDP: the project gives one line, the env.

    python examples/torchrl_agents.py ppo                  # hopper-medium, the main job's S-MDP (seed 0)
    python examples/torchrl_agents.py sac --penalty 1.0    # SAC on MOPO's penalised reward r̂ − λu
    python examples/torchrl_agents.py ppo --level random --overrides model=tiny data.num_steps=20000

Everything but the ``make_smdp_env`` line is plain TorchRL (a ``Collector``, a replay buffer, ``ClipPPOLoss``
with ``GAE``, or ``SACLoss`` with ``SoftUpdate``, a ``TanhNormal`` actor), as in TorchRL's own examples. The
S-MDP is a batched TorchRL env (``batch_size=[B]``: B model rollouts advance in one ensemble forward) with the
task's termination and time limit, so ``done``/``terminated``/``truncated`` mean what they mean for
``GymEnv``. Its reward is the ensemble-mean r̂; ``--penalty λ`` wraps it in ``PenalizedReward`` (r̂ − λu, u the
largest member standard deviation). What is printed is the model's reward, not a real-env score
(``torchrl_bies.evaluation.real_env.evaluate_policy`` gives that).
"""
from __future__ import annotations

import argparse

import torchrl_bies  # noqa: F401  (before torch: MKL's Intel path on an AMD CPU, torchrl_bies.mkl_dispatch)
import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss, SACLoss, SoftUpdate
from torchrl.objectives.value import GAE

from torchrl_bies import PenalizedReward, make_smdp_env


def tanh_normal_actor(env: EnvBase, hidden: list[int]) -> ProbabilisticActor:
    """A TanhNormal policy on ``"observation"`` within the env's action bounds."""
    obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    net = nn.Sequential(MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=hidden), NormalParamExtractor())
    return ProbabilisticActor(TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"]),
                              spec=env.action_spec, in_keys=["loc", "scale"], distribution_class=TanhNormal,
                              distribution_kwargs={"low": env.action_spec.space.low[0],
                                                   "high": env.action_spec.space.high[0]},
                              return_log_prob=True)


def ppo(env: EnvBase, collector_kwargs: dict):
    """Clipped PPO, 4 epochs of minibatches of 256 per batch; yields each batch and its losses."""
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor = tanh_normal_actor(env, [64, 64])
    critic = ValueOperator(MLP(in_features=obs_dim, out_features=1, num_cells=[64, 64]), in_keys=["observation"])
    advantage = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=1e-4)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(env, actor, **collector_kwargs)
    buffer = ReplayBuffer(storage=LazyTensorStorage(collector_kwargs["frames_per_batch"]),
                          sampler=SamplerWithoutReplacement())
    for batch in collector:
        with torch.no_grad():
            advantage(batch)
        buffer.extend(batch.reshape(-1))
        for _ in range(4 * batch.numel() // 256):
            losses = loss(buffer.sample(256))
            optim.zero_grad()
            (losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]).backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optim.step()
        yield batch, losses
    collector.shutdown()


def sac(env: EnvBase, collector_kwargs: dict):
    """SAC with two Q-nets and soft target updates, one gradient step per 8 frames; yields each batch and its
    losses."""
    obs_dim, act_dim = env.observation_spec["observation"].shape[-1], env.action_spec.shape[-1]
    qvalue = ValueOperator(MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=[256, 256]),
                           in_keys=["observation", "action"])
    loss = SACLoss(tanh_normal_actor(env, [256, 256]), qvalue, num_qvalue_nets=2, delay_qvalue=True)
    target = SoftUpdate(loss, tau=0.005)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(env, loss.actor_network, **collector_kwargs)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000))
    for batch in collector:
        buffer.extend(batch.reshape(-1))
        for _ in range(batch.numel() // 8):
            losses = loss(buffer.sample(256))
            optim.zero_grad()
            (losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]).backward()
            optim.step()
            target.step()
        yield batch, losses
    collector.shutdown()


AGENTS = {"ppo": ppo, "sac": sac}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("agent", choices=sorted(AGENTS))
    parser.add_argument("--env", default="hopper")
    parser.add_argument("--level", default="medium")
    parser.add_argument("--seed", type=int, default=0, help="the run seed whose S-MDP is used")
    parser.add_argument("--frames", type=int, default=100_000, help="S-MDP transitions to collect")
    parser.add_argument("--batch", type=int, default=8, help="parallel model rollouts")
    parser.add_argument("--penalty", type=float, default=0.0, help="MOPO's λ (0: the model reward r̂ itself)")
    parser.add_argument("--overrides", nargs="*", default=[], help="Hydra overrides of the experiment config")
    parser.add_argument("--train", default="auto", choices=["auto", "never"],
                        help="train a missing S-MDP (auto, 20-65 min on a CPU thread) or refuse (never)")
    args = parser.parse_args()
    torch.manual_seed(args.seed)

    env = make_smdp_env(args.env, args.level, seed=args.seed, batch_size=[args.batch], overrides=args.overrides,
                        train=args.train)
    if args.penalty:
        env = TransformedEnv(env, PenalizedReward(args.penalty))

    collector_kwargs = {"frames_per_batch": args.batch * 100, "total_frames": args.frames}
    for i, (batch, losses) in enumerate(AGENTS[args.agent](env, collector_kwargs)):
        print(f"batch {i + 1}: {batch.numel()} frames, mean model reward {batch['next', 'reward'].mean():.3f}, "
              f"{int(batch['next', 'done'].sum())} episodes ended, "
              + ", ".join(f"{k} {v.item():.3f}" for k, v in sorted(losses.items()) if k.startswith("loss_")))


if __name__ == "__main__":
    main()
