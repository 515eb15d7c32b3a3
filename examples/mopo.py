"""MOPO as a TorchRL program on the project's S-MDP: SACLoss on real data + penalised branched rollouts.

    python examples/mopo.py env=hopper data=medium                 # MOPO's (h, lambda) for the task
    python examples/mopo.py env=hopper data=medium mopo.penalty=0  # MBPO
    python examples/mopo.py env=hopper data=medium +mopo_preset=paper

``SMDPEnv`` is used as any TorchRL env: start states are the dataset's states
(branched rollouts), ``PenalizedReward`` gives r̂ − λu, ``StepCounter`` cuts
rollouts at h, a TorchRL ``Collector`` runs the SAC actor in it, and SAC trains
on a mix of real and model transitions drawn from two replay buffers. Writes
``metrics.csv`` and ``summary.json`` in the run directory.

A ``checkpoint.pt`` is written after every epoch (the SAC networks, optimisers,
model replay buffer, random states and history): restarting the same command
continues from the last finished epoch (``resume=false`` starts over; raising
``mopo.epochs`` extends a finished run). The branched rollouts in flight when
the run stopped are not saved: the resumed collector starts new ones.
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import StepCounter, TransformedEnv
from tqdm.auto import tqdm

from torchrl_bies.agents import DeterministicPolicy, SACAgent
from torchrl_bies.policies.actor import ActorSpec
from torchrl_bies.checkpoint import atomic_save, load_checkpoint, write_json
from torchrl_bies.builders import make_offline_data, make_smdp_model, run_config_key
from torchrl_bies.envs import PenalizedReward, make_smdp_env
from torchrl_bies.evaluation.real_env import evaluate_policy
from torchrl_bies.seeding import run_seeds
from torchrl_bies.runtime import configure_threads, flush_denormals, launcher_jobs
from torchrl_bies.validation import ConfigError, validate_run_config

SAC_KEYS = ["observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
            ("next", "terminated")]


def mopo_task_choice(cfg: DictConfig, env: str, level: str) -> tuple[int, float]:
    """(h, λ): the config's, else MOPO's published choice for the task, else the default."""
    h, lam = cfg.per_task.get(env, {}).get(level, cfg.per_task.default)
    return (cfg.mopo.horizon if cfg.mopo.horizon is not None else int(h),
            cfg.mopo.penalty if cfg.mopo.penalty is not None else float(lam))


@hydra.main(config_path="../conf", config_name="mopo", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:  # every value checked before any work: one line naming the key and its range
        validate_run_config(cfg)
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    threads = configure_threads(cfg.threads, launcher_jobs())  # before any torch work: no oversubscription
    flush_denormals()  # trained ensembles hold denormal floats: ~1.5x slower without this
    seeds = run_seeds(cfg.seed)  # every random stream of the run, in one place
    torch.manual_seed(seeds.run)
    m = cfg.mopo
    horizon, penalty = mopo_task_choice(cfg, cfg.env.name, cfg.data.level)

    # Create the dataset and the S-MDP (shared cache with BiES)
    n_real = max(1, int(round(m.real_ratio * m.batch_size)))  # real rows per SAC batch, the rest from the model
    data = make_offline_data(cfg.env.name, cfg.data, progress=cfg.progress, batch_size=n_real)
    model, _ = make_smdp_model(cfg.model, data, seeds.model, cfg.device, progress=cfg.progress)
    smdp = make_smdp_env(model, data, batch_size=[m.rollout_batch], device=cfg.device, seed=seeds.smdp,
                         init_states=data.data["observation"][:], uncertainty_members=cfg.model.uncertainty_members)
    env = TransformedEnv(smdp, PenalizedReward(penalty))
    env.append_transform(StepCounter(max_steps=horizon))

    # Create the agent
    obs_dim, act_dim = smdp.observation_spec["observation"].shape[-1], smdp.action_spec.shape[-1]
    spec = ActorSpec(obs_dim, act_dim, smdp.action_spec.space.low[0].tolist(),
                     smdp.action_spec.space.high[0].tolist(), hidden=tuple(m.hidden))
    agent = SACAgent(spec, smdp.action_spec[0], lr=m.lr, gamma=m.gamma, tau=m.tau, device=cfg.device)

    # Create the collector (branched rollouts) and the model replay buffer
    collector = Collector(env, agent.actor, frames_per_batch=m.rollout_batch * horizon, total_frames=-1,
                          device=cfg.device, auto_register_policy_transforms=False)
    rollouts = iter(collector)
    model_rb = TensorDictReplayBuffer(storage=LazyTensorStorage(m.model_buffer, device=cfg.device),
                                      batch_size=m.batch_size - n_real)

    # Resume from the last finished epoch
    ckpt_path, config_key = run_dir / "checkpoint.pt", run_config_key(cfg)
    history, elapsed = [], 0.0
    if not cfg.resume:
        ckpt_path.unlink(missing_ok=True)
    elif ckpt_path.is_file():
        state = load_checkpoint(ckpt_path, map_location=cfg.device, config_key=config_key)
        agent.load_state_dict(state["agent"])
        if state["model_rb"] is not None:
            model_rb.extend(TensorDict(state["model_rb"], batch_size=[state["model_rb_size"]], device=cfg.device))
        smdp.set_rng_state(state["env_rng"])
        torch.set_rng_state(state["torch_rng"])
        history, elapsed = state["history"], state["elapsed"]

    def checkpoint(epoch: int) -> None:
        atomic_save({"agent": agent.state_dict(),
                     "model_rb": model_rb[:len(model_rb)].to_dict() if len(model_rb) else None,
                     "model_rb_size": len(model_rb), "env_rng": smdp.rng_state(), "torch_rng": torch.get_rng_state(),
                     "history": history, "epoch": epoch, "elapsed": time.perf_counter() - t0,
                     "config_key": config_key}, ckpt_path)

    # Train
    t0 = time.perf_counter() - elapsed
    policy = DeterministicPolicy(agent.actor)
    bar = tqdm(total=m.epochs * m.steps_per_epoch, initial=len(history) * m.steps_per_epoch,
               disable=not cfg.progress, desc="MOPO", unit="step")
    for epoch in range(len(history) + 1, m.epochs + 1):
        for step in range(m.steps_per_epoch):
            if step % m.rollout_every == 0:
                collector.update_policy_weights_()  # the collector acts with the current actor
                model_rb.extend(next(rollouts).reshape(-1).select(*SAC_KEYS).to(cfg.device))
            real = data.buffer.sample().select(*SAC_KEYS).to(cfg.device)
            fake = model_rb.sample().select(*SAC_KEYS)
            losses = agent.update(torch.cat([real, fake]))
            bar.update(1)
        row = {"epoch": epoch, **losses, "model_transitions": len(model_rb), "wall_time_s": time.perf_counter() - t0,
               "eval_score": None, "eval_score_std": None}
        if epoch % m.eval_every == 0 or epoch == m.epochs:
            ev = evaluate_policy(cfg.env.name, policy, episodes=m.eval_episodes, seed=seeds.eval,
                                 ref_scores=data.stats.ref_scores, progress=cfg.progress)
            row.update(eval_score=ev["score_mean"], eval_score_std=ev["score_std"])
            bar.set_postfix(score=f"{ev['score_mean']:.1f}", alpha=f"{losses['alpha']:.3f}")
        history.append(row)
        checkpoint(epoch)
    bar.close()
    collector.shutdown()

    # Report
    with open(run_dir / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(history[0]))
        writer.writeheader()
        writer.writerows(history)
    evals = [h for h in history if h["eval_score"] is not None]
    summary = {"threads": threads, "env": cfg.env.name, "level": cfg.data.level, "algo": "mopo" if penalty else "mbpo",
               "seed": cfg.seed, "dataset": data.dataset_id, "horizon": horizon, "penalty": penalty,
               "final_score": evals[-1]["eval_score"], "final_score_std": evals[-1]["eval_score_std"],
               "best_score": max(h["eval_score"] for h in evals), "wall_time_s": time.perf_counter() - t0}
    write_json(summary, run_dir / "summary.json")
    print(json.dumps(summary, indent=1))
    return summary


if __name__ == "__main__":
    main()
