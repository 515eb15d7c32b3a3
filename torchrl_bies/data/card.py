"""The dataset card: a Markdown table of the generated datasets, computed from the data.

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

__all__ = ["CardRow", "card_row", "render_card", "behavior_steps"]


@dataclasses.dataclass
class CardRow:
    env: str
    level: str
    transitions: int
    episodes: int
    return_mean: float
    return_std: float
    score_mean: float
    score_std: float
    behavior_steps: str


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
    return CardRow(env, level, s.num_transitions, s.num_episodes, float(ret.mean()), float(ret.std()),
                   float(score.mean()), float(score.std()), behavior_steps(env, level, snapshot_dir))


def render_card(rows: list[CardRow]) -> str:
    """The Markdown table."""
    lines = ["| env | level | transitions | episodes | return (mean ± std) | normalised score (mean ± std) "
             "| behaviour SAC frames |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r.env} | {r.level} | {r.transitions:,} | {r.episodes:,} | "
                     f"{r.return_mean:.1f} ± {r.return_std:.1f} | {r.score_mean:.1f} ± {r.score_std:.1f} | "
                     f"{r.behavior_steps} |")
    return "\n".join(lines)
