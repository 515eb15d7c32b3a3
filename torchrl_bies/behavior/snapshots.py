"""The behaviour snapshots shipped in the package and how dataset levels map onto them.

``torchrl_bies/behavior/snapshots/<env>/index.json`` records, for one trained
behaviour learner:

- ``expert``: the best of the learner's last five snapshots, each re-evaluated on
  20 episodes (``expert_rule="best_recent"``; ``"final"`` takes the last one);
- ``medium``: the first snapshot whose (stochastic-policy) evaluation return
  reaches ``medium_fraction`` (1/3) of the expert's, as D4RL's protocol has it;
- ``replay_segments``: what the learner collected before it reached medium, in
  order: ``{"policy": "random" | <snapshot file>, "frames": n}``. Regenerating
  ``medium-replay`` replays each segment for its number of frames.

Example:
    >>> from torchrl_bies.behavior.snapshots import select_levels
    >>> snaps = [{"step": 0, "file": "a", "return_mean": 10.0, "frames": 10},
    ...          {"step": 10, "file": "b", "return_mean": 400.0, "frames": 10},
    ...          {"step": 20, "file": "c", "return_mean": 900.0, "frames": 10}]
    >>> sel = select_levels(snaps, init_random_frames=5)
    >>> sel["medium"]["file"], sel["expert"]["file"]
    ('b', 'c')
    >>> sel["replay_segments"]
    [{'policy': 'random', 'frames': 5}, {'policy': 'a', 'frames': 5}]
"""
from __future__ import annotations

import json
import shutil
from importlib import resources
from pathlib import Path

from torchrl_bies.checkpoint import write_json
from torchrl_bies.tasks import check_env

__all__ = ["select_levels", "choose_expert", "reevaluate", "export_snapshots", "package_snapshot_dir",
           "read_package_index"]


def package_snapshot_dir(env: str) -> Path:
    """Folder of the snapshots shipped for ``env`` inside the installed package."""
    return Path(str(resources.files("torchrl_bies.behavior"))) / "snapshots" / check_env(env)


def select_levels(snapshots: list[dict], init_random_frames: int, medium_fraction: float = 1 / 3,
                  expert: dict | None = None) -> dict:
    """Chooses the medium and expert snapshots and the medium-replay segments.

    Args:
        snapshots: the learner's snapshot records in step order (``step``, ``file``,
            ``return_mean``, ``frames``).
        init_random_frames: the uniform-random warm-up frames at the start of training.
        medium_fraction: medium's return as a fraction of the expert's.
        expert: the expert record (default: the last snapshot); its ``return_mean`` sets medium's target.
    """
    if not snapshots:
        raise ValueError("no snapshots to choose from")
    expert = expert if expert is not None else snapshots[-1]
    target = medium_fraction * expert["return_mean"]
    medium = next(s for s in snapshots if s["return_mean"] >= target)
    segments = []
    random_left = init_random_frames
    for s in snapshots:
        if s["step"] >= medium["step"]:
            break
        frames = min(s["frames"], medium["step"] - s["step"])
        take_random = min(random_left, frames)
        if take_random:
            segments.append({"policy": "random", "frames": take_random})
            random_left -= take_random
        if frames - take_random:
            segments.append({"policy": s["file"], "frames": frames - take_random})
    return {"medium": medium, "expert": expert, "replay_segments": segments,
            "medium_fraction": medium_fraction}


def reevaluate(env: str, path: str | Path, episodes: int = 20, seed: int = 777) -> dict:
    """Mean and std of the undiscounted return of a snapshot over ``episodes`` complete episodes,
    acting as in the datasets (TanhNormal sampled)."""
    import numpy as np

    from torchrl_bies.policies.actor import load_snapshot
    from torchrl_bies.behavior.collect import PolicyBehavior, collect_episodes

    actor, _ = load_snapshot(path)
    # whole episodes holding at least episodes * 1000 steps: at least `episodes` of them; the first are kept
    eps = collect_episodes(env, PolicyBehavior(actor), episodes * 1000, seed=seed, num_envs=episodes,
                           progress=False)[:episodes]
    full = [float(e["rewards"].sum()) for e in eps]
    return {"return_mean": float(np.mean(full)), "return_std": float(np.std(full)), "episodes": len(full)}


def choose_expert(run_dir: Path, env: str, snapshots: list[dict], rule: str = "best_recent", recent: int = 5,
                  episodes: int = 20, evaluate=reevaluate) -> dict:
    """The expert snapshot: the last one (``final``) or the best of the last ``recent`` re-evaluated
    on ``episodes`` episodes (``best_recent``, as RL Zoo keeps its best evaluated checkpoint: SAC's
    last policy can sit in a dip, and 5 evaluation episodes are noisy)."""
    if rule == "final":
        return snapshots[-1]
    if rule != "best_recent":
        raise ValueError(f"unknown expert rule {rule!r}; valid choices: final, best_recent")
    scored = []
    for snap in snapshots[-recent:]:
        ev = evaluate(env, run_dir / "snapshots" / snap["file"], episodes)
        scored.append({**snap, "return_mean": ev["return_mean"], "return_std": ev["return_std"],
                       "reevaluated_episodes": ev["episodes"]})
    best = max(scored, key=lambda s: s["return_mean"])
    best["candidates"] = [{"step": s["step"], "return_mean": s["return_mean"]} for s in scored]
    return best


def export_snapshots(run_dir: str | Path, env: str, dest: str | Path | None = None,
                     expert_rule: str = "best_recent", recent: int = 5, episodes: int = 20) -> Path:
    """Copies the snapshots the levels need from a behaviour run into the package.

    Returns the written ``index.json``. Snapshots that the new selection no
    longer needs are removed from ``dest``. See :func:`choose_expert` for ``expert_rule``.
    """
    run_dir = Path(run_dir)
    index = json.loads((run_dir / "snapshots" / "index.json").read_text())
    expert = choose_expert(run_dir, env, index["snapshots"], expert_rule, recent, episodes)
    sel = select_levels(index["snapshots"], index["init_random_frames"], expert=expert)
    dest = Path(dest) if dest is not None else package_snapshot_dir(env)
    dest.mkdir(parents=True, exist_ok=True)
    needed = {sel["medium"]["file"], sel["expert"]["file"]}
    needed |= {s["policy"] for s in sel["replay_segments"] if s["policy"] != "random"}
    for old in dest.glob("*.pt"):
        if old.name not in needed:
            old.unlink()
    for name in sorted(needed):
        shutil.copy2(run_dir / "snapshots" / name, dest / name)
    out = {
        "env": env,
        "gym_id": index["gym_id"],
        "trained_frames": index["snapshots"][-1]["step"],
        "sac_config": index["config"],
        "expert_rule": expert_rule,
        **sel,
        "history": [{k: s[k] for k in ("step", "return_mean", "return_std",
                                        "deterministic_return_mean")}
                    for s in index["snapshots"]],
    }
    write_json(out, dest / "index.json")
    return dest / "index.json"


def read_package_index(env: str, snapshot_dir: str | Path | None = None) -> tuple[dict, Path]:
    """Reads the shipped snapshot index of ``env``; a clear error if none is shipped."""
    folder = Path(snapshot_dir) if snapshot_dir is not None else package_snapshot_dir(env)
    path = folder / "index.json"
    if not path.is_file():
        raise FileNotFoundError(
            f"no behaviour snapshots for {env!r} at {folder}; train them with "
            f"`python examples/train_behavior.py --env {env}` then `--export`")
    return json.loads(path.read_text()), folder
