"""The dataset card: episode lengths and D4RL's sizes next to the data's own numbers."""
from torchrl_bies.data.card import card_row, d4rl_transitions, render_card


def test_card_row_reports_whole_episodes_and_d4rl_size(root):
    row = card_row("halfcheetah", "random", num_steps=1500, root=root)
    assert (row.transitions, row.episodes, row.mean_length, row.max_length) == (2000, 2, 1000.0, 1000)
    assert row.d4rl_transitions == 1_000_000 and len(row.digest) == 16
    table = render_card([row])
    assert "| halfcheetah | random | 2,000 | 2 | 1000 / 1,000 |" in table and "| 1,000,000 |" in table


def test_d4rl_sizes():
    assert [d4rl_transitions(e, "medium-replay") for e in ("hopper", "halfcheetah", "walker2d")] == \
        [402_000, 202_000, 302_000]
    assert d4rl_transitions("hopper", "medium-expert") == 2_000_000 and d4rl_transitions("hopper", "mixed") is None
