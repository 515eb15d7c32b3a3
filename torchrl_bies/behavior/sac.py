"""Behaviour-policy learner: TorchRL SAC on Gymnasium MuJoCo v5, with snapshots and resume.

This produces the behaviour policies of the D4RL protocol: the actor is
snapshotted every ``snapshot_every`` frames and each snapshot is evaluated;
``medium`` is later chosen as the first snapshot reaching about one third of
the final return, ``expert`` is the final actor and ``medium-replay`` replays
the snapshots up to medium, each for the frames it collected in training.

A run directory holds ``checkpoint.pt`` (everything needed to resume: networks,
optimisers, replay buffer, frame counter, RNG) and ``snapshots/`` with one
``step_XXXXXXX.pt`` per snapshot plus ``index.json`` (steps, evaluation
returns, and the frames each snapshot collected). A killed run restarted with
the same arguments resumes from its last checkpoint.

Example (tiny; the real budget is ~1M frames):
    >>> from torchrl_bies.behavior.sac import SACConfig, train_sac
    >>> cfg = SACConfig(env="hopper", total_frames=2000, init_random_frames=1000,
    ...                 frames_per_batch=500, snapshot_every=1000, checkpoint_every=1000,
    ...                 eval_episodes=1)
    >>> index = train_sac(cfg, "/tmp/sac_doc_run")  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_bies.agents.sac import SACAgent
from torchrl_bies.checkpoint import atomic_save, load_checkpoint, write_json
from torchrl_bies.policies.actor import ActorSpec, save_snapshot
from torchrl_bies.tasks import gym_id, mujoco_warnings
from torchrl_bies.runtime import show_bars
from torchrl_bies.seeding import EVAL_SEED_OFFSET

__all__ = ["SACConfig", "train_sac", "make_gym_env", "read_index"]

log = logging.getLogger(__name__)


@dataclasses.dataclass
class SACConfig:
    """SAC hyperparameters (TorchRL sota-implementations defaults) and run budget."""

    env: str = "hopper"  # short env name (hopper, halfcheetah, walker2d)
    seed: int = 0
    total_frames: int = 1_000_000  # environment steps
    init_random_frames: int = 5_000  # uniform-random warm-up steps
    frames_per_batch: int = 1_000  # collector batch; utd_ratio updates per frame follow it
    utd_ratio: float = 1.0  # gradient updates per collected frame
    batch_size: int = 256
    buffer_size: int = 1_000_000
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    hidden: tuple[int, ...] = (256, 256)
    snapshot_every: int = 10_000  # frames between actor snapshots
    checkpoint_every: int = 25_000  # frames between resumable checkpoints
    eval_episodes: int = 5  # stochastic-policy episodes per snapshot evaluation
    threads: int = 1


def make_gym_env(env: str, seed: int | None = None) -> TransformedEnv:
    """The TorchRL env used for behaviour training: ``GymEnv(<v5 id>)`` in float32."""
    with mujoco_warnings():
        base = GymEnv(gym_id(env), device="cpu")
    out = TransformedEnv(base, DoubleToFloat())
    if seed is not None:
        out.set_seed(seed)
    return out


def read_index(run_dir: str | Path) -> dict:
    """Reads ``snapshots/index.json`` of a behaviour run."""
    path = Path(run_dir) / "snapshots" / "index.json"
    if not path.is_file():
        raise FileNotFoundError(f"no snapshot index at {path}")
    return json.loads(path.read_text())


@torch.no_grad()
def evaluate_actor(actor: TensorDictModule, env: TransformedEnv, episodes: int,
                   exploration: ExplorationType) -> list[float]:
    """Undiscounted returns of ``episodes`` episodes (max 1000 steps each)."""
    returns = []
    with set_exploration_type(exploration):
        for _ in range(episodes):
            td = env.rollout(1000, actor, break_when_any_done=True)
            returns.append(float(td["next", "reward"].sum()))
    return returns


def train_sac(cfg: SACConfig, run_dir: str | Path, progress: bool = True) -> dict:
    """Trains (or resumes) a SAC behaviour learner; returns the snapshot index.

    Args:
        cfg: the configuration; a resumed run must use the same one.
        run_dir: run directory (created; holds checkpoint and snapshots).
        progress: show a tqdm bar.
    """
    torch.set_num_threads(cfg.threads)
    run_dir = Path(run_dir)
    snap_dir = run_dir / "snapshots"
    snap_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = run_dir / "checkpoint.pt"

    torch.manual_seed(cfg.seed)
    env = make_gym_env(cfg.env, cfg.seed)
    eval_env = make_gym_env(cfg.env, EVAL_SEED_OFFSET + cfg.seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_spec = env.action_spec
    spec = ActorSpec(obs_dim=obs_dim, act_dim=act_spec.shape[-1],
                     low=act_spec.space.low.tolist(), high=act_spec.space.high.tolist(),
                     hidden=tuple(cfg.hidden))
    agent = SACAgent(spec, act_spec, lr=cfg.lr, gamma=cfg.gamma, tau=cfg.tau)
    actor = agent.actor
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size),
                                batch_size=cfg.batch_size)

    frames = 0
    index = {"env": cfg.env, "gym_id": gym_id(cfg.env), "config": dataclasses.asdict(cfg),
             "init_random_frames": cfg.init_random_frames, "snapshots": []}
    if ckpt_path.is_file():
        state = load_checkpoint(ckpt_path, fix="delete it to train the behaviour policy from scratch")
        agent.load_state_dict(state)
        if state["buffer"] is not None:
            rb.extend(TensorDict(state["buffer"], batch_size=[state["buffer_size"]]))
        frames = state["frames"]
        index = state["index"]
        index["config"] = dataclasses.asdict(cfg)
        torch.set_rng_state(state["torch_rng"])
        log.info("resumed %s at %d frames", run_dir, frames)
    if frames >= cfg.total_frames:
        return index

    def snapshot(step: int) -> None:
        name = f"step_{step:07d}.pt"
        save_snapshot(actor, spec, snap_dir / name)
        rets = evaluate_actor(actor, eval_env, cfg.eval_episodes, ExplorationType.RANDOM)
        det = evaluate_actor(actor, eval_env, max(1, cfg.eval_episodes // 2),
                             ExplorationType.DETERMINISTIC)
        index["snapshots"].append({
            "step": step, "file": name,
            "return_mean": float(torch.tensor(rets).mean()),
            "return_std": float(torch.tensor(rets).std()) if len(rets) > 1 else 0.0,
            "deterministic_return_mean": float(torch.tensor(det).mean()),
            "frames": cfg.snapshot_every,
            "wall_time": time.time(),
        })
        write_json(index, snap_dir / "index.json")

    def checkpoint() -> None:
        # the buffer as a plain dict of tensors: the file then loads with weights_only=True
        state = {**agent.state_dict(), "buffer": rb[:len(rb)].to_dict() if len(rb) else None,
                 "buffer_size": len(rb), "frames": frames, "index": index, "torch_rng": torch.get_rng_state()}
        atomic_save(state, ckpt_path)

    if frames == 0:
        snapshot(0)
    collector = Collector(
        env, actor, frames_per_batch=cfg.frames_per_batch,
        total_frames=cfg.total_frames - frames,
        init_random_frames=max(0, cfg.init_random_frames - frames),
        device="cpu", auto_register_policy_transforms=False,
    )
    bar = tqdm(total=cfg.total_frames, initial=frames, disable=not show_bars(progress),
               desc=f"SAC {cfg.env}", unit="frame", smoothing=0.05)
    updates_per_batch = int(cfg.frames_per_batch * cfg.utd_ratio)
    for batch in collector:
        batch = batch.reshape(-1)
        rb.extend(batch)
        frames += batch.numel()
        if frames >= cfg.init_random_frames:
            for _ in range(updates_per_batch):
                agent.update(rb.sample())
        collector.update_policy_weights_()
        bar.update(batch.numel())
        if frames % cfg.snapshot_every == 0:
            snapshot(frames)
            bar.set_postfix(eval_return=index["snapshots"][-1]["return_mean"])
        if frames % cfg.checkpoint_every == 0 or frames >= cfg.total_frames:
            checkpoint()
    bar.close()
    collector.shutdown()
    return index

