"""The dataset card: episode lengths and D4RL's sizes next to the data's own numbers, cut episodes, editions."""
import json

import torch

from torchrl_bies.data import load_offline_data
import pytest

from torchrl_bies.data.card import (CardRow, archived_scores, card_digests, card_row, card_rows,
                                    card_with_checks,
                                    check_digests, cut_episodes, d4rl_transitions, edition_comparison, read_checks,
                                    record_checks, render_card)


def test_card_row_reports_whole_episodes_and_d4rl_size(root):
    row = card_row("halfcheetah", "random", num_steps=1500, root=root)
    assert (row.transitions, row.episodes, row.mean_length, row.max_length) == (2000, 2, 1000.0, 1000)
    assert row.d4rl_transitions == 1_000_000 and len(row.digest) == 16
    assert row.cut == 0  # two episodes truncated at their 1000th step, and only there
    table = render_card([row])
    assert "| halfcheetah | random | 2,000 | 2 | 1000 / 1,000 |" in table and "| 1,000,000 |" in table


def test_d4rl_sizes():
    assert [d4rl_transitions(e, "medium-replay") for e in ("hopper", "halfcheetah", "walker2d")] == \
        [402_000, 202_000, 302_000]
    assert d4rl_transitions("hopper", "medium-expert") == 2_000_000 and d4rl_transitions("hopper", "mixed") is None


def test_cut_episodes_counts_what_the_env_did_not_end(root):
    """A small generation has none; an episode stopped short, or truncated before its 1000th step, is cut."""
    rows = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False).data.to_tensordict()
    assert cut_episodes(rows) == 0
    ep = rows["episode"]
    first_end = int(torch.nonzero(ep[1:] != ep[:-1])[0])  # the last row of the first episode
    assert cut_episodes(torch.cat([rows[:first_end], rows[first_end + 1:]])) == 1  # its end dropped: ends undone
    early = rows.clone()
    early["next", "truncated"][0] = True  # a time-out at step 1 of 1000
    assert cut_episodes(early) == 1
    assert cut_episodes(rows[:-1]) == 1  # the data's last episode, stopped one step before its end


def _archive(folder, env, level, seed, dataset, final, behaviour):
    run = folder / f"{env}-{level}" / "bc" / f"seed{seed}"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"env": env, "level": level, "algo": "bc", "seed": seed,
                                                  "dataset": dataset, "final_score": final,
                                                  "dataset_score": behaviour}))


def test_edition_comparison_reads_each_editions_archived_bc_runs(tmp_path):
    old, new = tmp_path / "runs", tmp_path / "runs_v1"
    _archive(old, "hopper", "medium-replay", 0, "torchrl_bies/hopper/medium-replay-v0", 8.0, 4.9)
    _archive(old, "hopper", "medium-replay", 1, "torchrl_bies/hopper/medium-replay-v0", 10.0, 4.9)
    _archive(old, "hopper", "medium-replay", 2, "torchrl_bies/hopper/medium-replay-v1", 99.0, 7.6)  # other edition
    _archive(new, "hopper", "medium-replay", 0, "torchrl_bies/hopper/medium-replay-v1", 20.0, 7.6)
    assert [r["seed"] for r in archived_scores(old, "hopper", "medium-replay", "bc", 0)] == [0, 1]
    rows = [CardRow(env, "medium-replay", 1, 1, 1.0, 1, 0.0, 0.0, score, 0.0, "")
            for env, score in (("hopper", 7.6), ("walker2d", 5.4))] + \
        [CardRow("hopper", "medium", 1, 1, 1.0, 1, 0.0, 0.0, 45.0, 0.0, "")]
    lines = edition_comparison(rows, old, new, 0, 1).splitlines()
    assert lines[0] == "| env | behaviour score `-v0` | behaviour score `-v1` | BC score `-v0` | BC score `-v1` |"
    assert lines[2:] == ["| hopper | 4.9 | 7.6 | 9.0 ± 1.0 (2) | 20.0 ± 0.0 (1) |",
                         "| walker2d | – | 5.4 | – | – |"]  # nothing archived: a dash, not a zero


def test_digest_check_reads_the_card_back_and_tells_other_bits(root, tmp_path):
    """On another CPU the card's digests are read back and compared; other bits are flagged, never hidden."""
    row = card_row("halfcheetah", "random", num_steps=1500, root=root)
    assert render_card(card_rows(render_card([row]))) == render_card([row])  # the table reads back as it was
    card = card_digests(render_card([row]))
    assert card == {("halfcheetah", "random"): row.digest}
    same = check_digests(card, [("halfcheetah", "random")], "cpu A", num_steps=1500, root=root)
    other = check_digests({("halfcheetah", "random"): "0" * 16}, [("halfcheetah", "random")], "cpu B",
                          num_steps=1500, root=root)
    assert (same[0].digest, same[0].match, other[0].match) == (row.digest, True, False)
    with pytest.raises(KeyError, match="lists no hopper-medium; it lists halfcheetah-random"):
        check_digests(card, [("hopper", "medium")], "cpu A", num_steps=1500, root=root)  # before generating
    assert not (root / "minari" / "torchrl_bies" / "hopper").exists()

    csv_path = tmp_path / "checks.csv"
    record_checks(csv_path, same)
    rows = record_checks(csv_path, same + other)  # the same check twice is one row
    assert read_checks(csv_path) == rows and len(rows) == 2
    text = card_with_checks("# Card\n\n## Protocol: D4RL's, and where ours differs\n\n- text\n", rows, "checks.csv")
    assert "- cpu A (" in text and "halfcheetah-random: every digest as above." in text
    assert "- cpu B (" in text and "OTHER BITS: halfcheetah-random (`" + row.digest + "`)" in text
    assert text.index("## Checked on other machines") < text.index("## Protocol") and text.endswith("- text\n")
    again = card_with_checks(text, rows[:1], "checks.csv")  # the section is replaced, not added again
    assert again.count("## Checked on other machines") == 1 and "cpu B" not in again
