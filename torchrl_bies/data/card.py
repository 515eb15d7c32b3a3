"""The dataset card: a Markdown table of the generated datasets, computed from the data.

Per level: transitions, episodes, their mean and longest length, returns, normalised scores,
the behaviour's SAC frames, and D4RL v2's size of that level for reference
(:data:`D4RL_TRANSITIONS`) and the data digest (the same on every CPU: compare it on another machine).

Example:
    >>> rows = [card_row("hopper", "random", num_steps=1000, root="/tmp/tb_doc")]  # doctest: +SKIP
    >>> print(render_card(rows))  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses

from torchrl_bies.behavior.snapshots import read_package_index
from torchrl_bies.data.generate import DEFAULT_STEPS
from torchrl_bies.data.offline import load_offline_data
from torchrl_bies.tasks import COMPOSITE_LEVELS

__all__ = ["CardRow", "card_row", "render_card", "behavior_steps", "D4RL_TRANSITIONS"]

#: transitions of D4RL v2's MuJoCo datasets, per level (medium-replay per env), for reference
D4RL_TRANSITIONS = {
    "random": 1_000_000, "medium": 1_000_000, "expert": 1_000_000, "medium-expert": 2_000_000,
    "medium-replay": {"hopper": 402_000, "halfcheetah": 202_000, "walker2d": 302_000},
}


@dataclasses.dataclass
class CardRow:
    env: str
    level: str
    transitions: int
    episodes: int
    mean_length: float
    max_length: int
    return_mean: float
    return_std: float
    score_mean: float
    score_std: float
    behavior_steps: str
    d4rl_transitions: int | None = None
    digest: str = ""  # the data digest that keys S-MDPs: the same on every CPU


def d4rl_transitions(env: str, level: str) -> int | None:
    """D4RL v2's size of ``level`` (``None`` where D4RL has no such level, e.g. ``mixed``)."""
    size = D4RL_TRANSITIONS.get(level)
    return size.get(env) if isinstance(size, dict) else size


def behavior_steps(env: str, level: str, snapshot_dir=None) -> str:
    """SAC training frames behind a level's behaviour (``-`` for random)."""
    if level in COMPOSITE_LEVELS:
        return " + ".join(behavior_steps(env, part, snapshot_dir) for part in COMPOSITE_LEVELS[level])
    if level == "random":
        return "-"
    index, _ = read_package_index(env, snapshot_dir)
    if level == "medium-replay":
        return f"0–{index['medium']['step']:,}"
    return f"{index[level]['step']:,}"


def card_row(env: str, level: str, seed: int = 0, num_steps: int = DEFAULT_STEPS, root=None,
             snapshot_dir=None) -> CardRow:
    """Generates (or loads) one dataset and summarises it."""
    data = load_offline_data(env, level, seed=seed, num_steps=num_steps, root=root, snapshot_dir=snapshot_dir)
    s = data.stats
    ret = s.episode_returns
    score = s.normalized_score(ret)
    lengths = s.episode_lengths
    return CardRow(env, level, s.num_transitions, s.num_episodes, float(lengths.float().mean()),
                   int(lengths.max()), float(ret.mean()), float(ret.std()), float(score.mean()), float(score.std()),
                   behavior_steps(env, level, snapshot_dir), d4rl_transitions(env, level), data.digest)


def render_card(rows: list[CardRow]) -> str:
    """The Markdown table."""
    lines = ["| env | level | transitions | episodes | episode length (mean / longest) | return (mean ± std) "
             "| normalised score (mean ± std) | behaviour SAC frames | D4RL v2 transitions | data digest |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        d4rl = f"{r.d4rl_transitions:,}" if r.d4rl_transitions else "–"
        lines.append(f"| {r.env} | {r.level} | {r.transitions:,} | {r.episodes:,} | "
                     f"{r.mean_length:.0f} / {r.max_length:,} | "
                     f"{r.return_mean:.1f} ± {r.return_std:.1f} | {r.score_mean:.1f} ± {r.score_std:.1f} | "
                     f"{r.behavior_steps} | {d4rl} | `{r.digest}` |")
    return "\n".join(lines)
