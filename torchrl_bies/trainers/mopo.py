"""MOPO's training loop (Yu et al. 2020): SAC on real rows mixed with penalised branched model rollouts.

:class:`MOPOTrainer` owns the loop, the model replay buffer, exact-enough resume and the
per-epoch history; the pieces are plain TorchRL: any env yielding ``r̂ − λu`` transitions
(``SMDPEnv`` + ``PenalizedReward`` + ``StepCounter``), a ``Collector`` running the SAC actor
in it, and :class:`~torchrl_bies.agents.SACAgent`. ``penalty = 0`` is MBPO.

Every epoch it makes ``steps_per_epoch`` SAC updates on batches of ``n_real`` real rows and
``batch_size − n_real`` model rows; every ``rollout_every`` updates the collector adds a round
of branched rollouts with the current actor; every ``eval_every`` epochs (and at the last)
``evaluate(policy)`` scores the deterministic actor in the real env. After every epoch a
``checkpoint.pt`` (agent, model buffer, RNG states, history) is written atomically, and a
trainer built on the same run directory continues after the last finished epoch. The
rollouts in flight when a run stopped are not saved: the resumed collector starts new ones.

Example:
    >>> trainer = MOPOTrainer(agent, collector, data.buffer, env, MOPOConfig(epochs=30), evaluate,
    ...                       run_dir="runs/mopo")  # doctest: +SKIP
    >>> trainer.resume(); history = trainer.run()  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from tqdm.auto import tqdm

from torchrl_bies.agents import DeterministicPolicy, SACAgent
from torchrl_bies.checkpoint import atomic_save, load_checkpoint, write_csv
from torchrl_bies.runtime import show_bars
from torchrl_bies.trainers.loop import mean_length

__all__ = ["MOPOConfig", "MOPOTrainer", "SAC_KEYS", "MOPO_OWN_BUDGET", "budget_of"]

#: the entries SAC reads from real and model transitions
SAC_KEYS = ["observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"),
            ("next", "terminated")]


@dataclasses.dataclass
class MOPOConfig:
    """The loop's budget and batch mix (the S-MDP, h and λ are the env's; SAC's settings the agent's)."""

    epochs: int = 30
    steps_per_epoch: int = 1000  # SAC updates per epoch
    rollout_every: int = 250  # SAC updates between two rounds of branched rollouts
    model_buffer: int = 500_000  # model-transition capacity
    real_ratio: float = 0.05  # fraction of real rows in each SAC batch
    batch_size: int = 256
    eval_every: int = 5  # epochs

    @property
    def n_real(self) -> int:
        """Real rows per SAC batch (at least one); the rest come from the model buffer."""
        return max(1, int(round(self.real_ratio * self.batch_size)))


#: MOPO's own budget (Yu et al. 2020's released configs; ``conf/mopo_preset/paper.yaml``): SAC epochs, updates
#: per epoch and branched rollouts per round
MOPO_OWN_BUDGET = {"epochs": 1000, "steps_per_epoch": 1000, "rollout_batch": 50_000}


def budget_of(epochs: int, steps_per_epoch: int, rollout_batch: int) -> dict:
    """A MOPO run's budget and its fractions of :data:`MOPO_OWN_BUDGET` (SAC updates; rollouts per round).

    >>> budget_of(30, 1000, 2000)["sac_fraction"], budget_of(30, 1000, 2000)["rollout_fraction"]
    (0.03, 0.04)
    """
    own = MOPO_OWN_BUDGET
    return {"epochs": epochs, "steps_per_epoch": steps_per_epoch, "rollout_batch": rollout_batch,
            "sac_fraction": epochs * steps_per_epoch / (own["epochs"] * own["steps_per_epoch"]),
            "rollout_fraction": rollout_batch / own["rollout_batch"]}


class MOPOTrainer:
    """SAC on real rows plus model rollouts, checkpointed every epoch.

    Args:
        agent: the SAC agent (its ``actor`` acts in the collector).
        collector: a TorchRL collector on the penalised model-env, yielding one round of rollouts per ``next``.
        real: the offline replay buffer; its ``sample()`` gives ``cfg.n_real`` rows.
        env: the model-env whose RNG state a checkpoint keeps (``rng_state`` / ``set_rng_state``).
        cfg: the loop's budget.
        evaluate: ``policy -> {"score_mean", "score_std", ...}`` in the real env.
        run_dir: where ``checkpoint.pt`` and ``metrics.csv`` go.
        config_key: recorded in the checkpoint; a checkpoint of another config is refused.
        device: where SAC's batches live.
        progress: show a bar of SAC updates (on a terminal).
        log: ``(metrics: dict, epoch: int) -> None`` (e.g. a TorchRL logger), called after every epoch with
            the epoch's numeric metrics.

    ``extra`` is a dict kept in the checkpoint (e.g. which logger the run was logged to).
    """

    def __init__(self, agent: SACAgent, collector, real: TensorDictReplayBuffer, env, cfg: MOPOConfig,
                 evaluate: Callable[[torch.nn.Module], dict], run_dir: str | Path, config_key: str | None = None,
                 device: str | torch.device = "cpu", progress: bool = True,
                 log: Callable[[dict, int], None] | None = None):
        self.agent, self.collector, self.real, self.env, self.cfg = agent, collector, real, env, cfg
        self.evaluate, self.config_key, self.device, self.progress = evaluate, config_key, device, progress
        self.log = log
        self.extra: dict = {}
        self.run_dir = Path(run_dir)
        self.model_rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.model_buffer, device=device),
                                               batch_size=cfg.batch_size - cfg.n_real)
        self.policy = DeterministicPolicy(agent.actor)
        self.history: list[dict] = []
        self._elapsed = 0.0
        self._rollouts = None
        self._bar = None

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoint.pt"

    def state_dict(self) -> dict:
        n = len(self.model_rb)
        return {"agent": self.agent.state_dict(), "model_rb": self.model_rb[:n].to_dict() if n else None,
                "model_rb_size": n, "env_rng": self.env.rng_state(), "torch_rng": torch.get_rng_state(),
                "history": self.history, "epoch": len(self.history), "elapsed": self._elapsed,
                "config_key": self.config_key, "extra": self.extra}

    def load_state_dict(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        if state["model_rb"] is not None:
            self.model_rb.extend(TensorDict(state["model_rb"], batch_size=[state["model_rb_size"]],
                                            device=self.device))
        self.env.set_rng_state(state["env_rng"])
        torch.set_rng_state(state["torch_rng"])
        self.history, self._elapsed = state["history"], state["elapsed"]
        self.extra = state.get("extra", {})  # checkpoints from before it have none

    def save(self) -> None:
        """Writes ``checkpoint.pt`` (atomically): the state after the last finished epoch, and ``extra``."""
        atomic_save(self.state_dict(), self.checkpoint_path)

    def resume(self) -> bool:
        """Loads ``checkpoint.pt`` if the run directory has one; ``True`` if it did."""
        if not self.checkpoint_path.is_file():
            return False
        self.load_state_dict(load_checkpoint(self.checkpoint_path, map_location=self.device,
                                             config_key=self.config_key))
        return True

    def epoch(self) -> dict:
        """One epoch of SAC updates (with rollout rounds) and, when due, a real-env evaluation."""
        cfg = self.cfg
        if self._rollouts is None:
            self._rollouts = iter(self.collector)
        t0 = time.perf_counter()
        for step in range(cfg.steps_per_epoch):
            if step % cfg.rollout_every == 0:
                self.collector.update_policy_weights_()  # the collector acts with the current actor
                self.model_rb.extend(next(self._rollouts).reshape(-1).select(*SAC_KEYS).to(self.device))
            real = self.real.sample().select(*SAC_KEYS).to(self.device)
            fake = self.model_rb.sample().select(*SAC_KEYS)
            losses = self.agent.update(torch.cat([real, fake]))
            if self._bar is not None:
                self._bar.update(1)
        epoch = len(self.history) + 1
        row = {"epoch": epoch, **losses, "model_transitions": len(self.model_rb), "wall_time_s": None,
               "eval_score": None, "eval_score_std": None, "eval_length": None}
        if epoch % cfg.eval_every == 0 or epoch == cfg.epochs:
            ev = self.evaluate(self.policy)
            row.update(eval_score=ev["score_mean"], eval_score_std=ev["score_std"], eval_length=mean_length(ev))
        self._elapsed += time.perf_counter() - t0
        row["wall_time_s"] = self._elapsed
        self.history.append(row)
        self.save()
        if self.log is not None:
            self.log({k: v for k, v in row.items() if v is not None}, epoch)
        return row

    def run(self) -> list[dict]:
        """Epochs until ``cfg.epochs`` (after any resumed ones); writes ``metrics.csv``; returns the history."""
        cfg = self.cfg
        self._bar = tqdm(total=cfg.epochs * cfg.steps_per_epoch, initial=len(self.history) * cfg.steps_per_epoch,
                         disable=not show_bars(self.progress), desc="MOPO", unit="step")
        try:
            while len(self.history) < cfg.epochs:
                row = self.epoch()
                if row["eval_score"] is not None:
                    self._bar.set_postfix(score=f"{row['eval_score']:.1f}", alpha=f"{row['alpha']:.3f}")
        finally:
            self._bar.close()
            self._bar = None
        self.write_metrics()
        return self.history

    def write_metrics(self) -> Path:
        path = self.run_dir / "metrics.csv"
        write_csv(self.history, path)
        return path
