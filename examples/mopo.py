"""MOPO as a TorchRL program on the project's S-MDP: SACLoss on real data + penalised branched rollouts.

    python examples/mopo.py env=hopper data=medium                 # MOPO's (h, lambda) for the task
    python examples/mopo.py env=hopper data=medium mopo.penalty=0  # MBPO
    python examples/mopo.py env=hopper data=medium +mopo_preset=paper

``SMDPEnv`` is used as any TorchRL env: start states are the dataset's states
(branched rollouts), ``PenalizedReward`` gives r̂ − λu, the env's ``max_steps`` cuts
rollouts at h, a TorchRL ``Collector`` runs the SAC actor in it, and SAC trains
on a mix of real and model transitions drawn from two replay buffers. Writes
``metrics.csv`` and ``summary.json`` in the run directory, and logs every epoch, then the summary's
scalars, to ``logger`` (csv | wandb | tensorboard, as ``examples/bies.py``).

The loop, its checkpoint and resume are :class:`torchrl_bies.trainers.MOPOTrainer`:
restarting the same command continues from the last finished epoch
(``resume=false`` starts over; raising ``mopo.epochs`` extends a finished run).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig
import torchrl_bies  # noqa: F401  (before torch: MKL's Intel path on an AMD CPU, torchrl_bies.mkl_dispatch)
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv

from torchrl_bies.agents import SACAgent
from torchrl_bies.policies.actor import ActorSpec
from torchrl_bies.builders import make_smdp_model
from torchrl_bies.data import make_offline_data
from torchrl_bies.loggers import (log_config, log_summary, logger_callback, make_logger, replay_history,
                                  restart_logger_files, run_hparams, wandb_next_step,
                                  wandb_run_id_of)
from torchrl_bies.run_identity import group_config_key, register_resolvers, run_config_key
from torchrl_bies.refusals import check_resume, guarded_run, start_run
from torchrl_bies.envs import PenalizedReward, make_smdp_env
from torchrl_bies.evaluation.real_env import evaluate_policy
from torchrl_bies.evaluation.summary import RunSummary
from torchrl_bies.trainers.mopo import MOPOConfig, MOPOTrainer, budget_of

register_resolvers()  # hydra.run.dir's run_tag, resolved as the app starts


def mopo_task_choice(cfg: DictConfig, env: str, level: str) -> tuple[int, float]:
    """(h, λ): the config's, else MOPO's published choice for the task, else the default."""
    h, lam = cfg.per_task.get(env, {}).get(level, cfg.per_task.default)
    return (cfg.mopo.horizon if cfg.mopo.horizon is not None else int(h),
            cfg.mopo.penalty if cfg.mopo.penalty is not None else float(lam))


@hydra.main(config_path="../torchrl_bies/conf", config_name="mopo", version_base="1.3")
@guarded_run  # one run per run directory; a refusal is one line, not a traceback
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    threads, seeds = start_run(cfg)  # config checked, threads, denormals flushed, every random stream seeded
    check_resume(run_dir, run_config_key(cfg), cfg.resume)  # refused now, not after the data and S-MDP
    m = cfg.mopo
    horizon, penalty = mopo_task_choice(cfg, cfg.env.name, cfg.data.level)

    # Create the dataset and the S-MDP (shared cache with BiES)
    loop_cfg = MOPOConfig(**{f.name: m[f.name] for f in dataclasses.fields(MOPOConfig)})
    data = make_offline_data(cfg.env.name, cfg.data, progress=cfg.progress, batch_size=loop_cfg.n_real)
    model, _ = make_smdp_model(cfg.model, data, seeds.model, cfg.device, progress=cfg.progress)
    smdp = make_smdp_env(model, data, batch_size=[m.rollout_batch], device=cfg.device, seed=seeds.smdp,
                         init_states=data.data["observation"][:], uncertainty_members=cfg.model.uncertainty_members,
                         max_steps=horizon)  # MOPO's rollout length k: truncated after k steps
    env = TransformedEnv(smdp, PenalizedReward(penalty))

    # Create the agent, the collector (branched rollouts) and the trainer
    obs_dim, act_dim = smdp.observation_spec["observation"].shape[-1], smdp.action_spec.shape[-1]
    spec = ActorSpec(obs_dim, act_dim, smdp.action_spec.space.low[0].tolist(),
                     smdp.action_spec.space.high[0].tolist(), hidden=tuple(m.hidden))
    agent = SACAgent(spec, smdp.action_spec[0], lr=m.lr, gamma=m.gamma, tau=m.tau, device=cfg.device)
    collector = Collector(env, agent.actor, frames_per_batch=m.rollout_batch * horizon, total_frames=-1,
                          device=cfg.device, auto_register_policy_transforms=False)

    def evaluate(policy):
        return evaluate_policy(cfg.env.name, policy, episodes=m.eval_episodes, seed=seeds.eval,
                               ref_scores=data.stats.ref_scores, progress=cfg.progress)

    algo = "mopo" if penalty else "mbpo"
    exp_name = f"{cfg.env.name}-{cfg.data.level}-{algo}-s{cfg.seed}"
    restart_logger_files(cfg.logger, run_dir, exp_name)  # csv/tensorboard: rewritten from the checkpoint below
    logger = make_logger(cfg.logger, run_dir, exp_name=exp_name,  # resume=false: a new W&B run too
                         # (kept for every backend: a later logger=wandb resume of a restarted run gets a new id)
                         run_id=wandb_run_id_of(run_dir, run_config_key(cfg), restart=not cfg.resume))
    hparams = run_hparams(cfg)
    log_config(logger, hparams)  # the run's config, in its logger's files (TensorBoard: with the summary, at the end)
    trainer = MOPOTrainer(agent, collector, data.buffer, smdp, loop_cfg, evaluate, run_dir,
                          config_key=run_config_key(cfg), device=cfg.device, progress=cfg.progress,
                          log=logger_callback(logger))
    trainer.resume()  # from the last finished epoch, if the run directory has a checkpoint
    unfinished = len(trainer.history) < cfg.mopo.epochs  # a W&B run gets what a kill -9 kept from it
    replay_history(trainer.history, trainer.log, "epoch", trainer.extra, cfg.logger.backend,  # (a fresh run: none)
                   from_step=wandb_next_step(logger) if unfinished else None)

    # Train
    history = trainer.run()
    collector.shutdown()

    # Report
    evals = [h for h in history if h["eval_score"] is not None]
    summary = RunSummary(threads=threads, env=cfg.env.name, level=cfg.data.level, algo=algo, seed=cfg.seed,
                         dataset=data.dataset_id, horizon=horizon, penalty=penalty,
                         budget=budget_of(cfg.mopo.epochs, cfg.mopo.steps_per_epoch, cfg.mopo.rollout_batch),
                         final_score=evals[-1]["eval_score"], final_score_std=evals[-1]["eval_score_std"],
                         final_length=evals[-1].get("eval_length"), best_score=max(h["eval_score"] for h in evals),
                         wall_time_s=history[-1]["wall_time_s"], config_key=group_config_key(cfg))
    summary.write(run_dir / "summary.json")
    # its scalars at the last epoch's step, once per logger (a rerun adds nothing to a W&B run)
    if log_summary(logger, summary.to_dict(), len(history), hparams, trainer.extra, cfg.logger.backend):
        trainer.save()
    print(summary.to_json())
    return summary.to_dict()


if __name__ == "__main__":
    main()
