"""The dataset card: a Markdown table of the generated datasets, computed from the data.

Per level: transitions, episodes, their mean and longest length, returns, normalised scores,
the behaviour's SAC frames, and D4RL v2's size of that level for reference
(:data:`D4RL_TRANSITIONS`) and the data digest (the same on every CPU: compare it on another machine).
Each row also counts the episodes cut (:func:`cut_episodes`: none, where every episode is whole), and
:func:`edition_comparison` sets a level's behaviour and archived BC scores next to another edition's.

On another CPU model, :func:`card_digests` reads the digests back from the card and :func:`check_digests`
compares the local datasets' with them; the checks are kept in a CSV (:func:`record_checks`) that the card
shows (:func:`render_checks`): ``python examples/dataset_card.py --check``.

Example:
    >>> rows = [card_row("hopper", "random", num_steps=1000, root="/tmp/tb_doc")]  # doctest: +SKIP
    >>> print(render_card(rows))  # doctest: +SKIP
"""
from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import re
from pathlib import Path

import torch

from torchrl_bies.behavior.snapshots import read_package_index
from torchrl_bies.data.generate import DEFAULT_STEPS
from torchrl_bies.data.offline import load_offline_data
from torchrl_bies.tasks import COMPOSITE_LEVELS, EPISODE_STEPS

__all__ = ["CardRow", "card_row", "render_card", "behavior_steps", "cut_episodes", "archived_scores",
           "edition_comparison", "D4RL_TRANSITIONS", "DigestCheck", "card_digests", "check_digests",
           "record_checks", "read_checks", "render_checks", "checks_section", "card_with_checks", "replace_section",
           "card_rows", "REPLAY_HEADING"]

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
    cut: int = 0  # episodes that end neither by termination nor at the time limit (:func:`cut_episodes`)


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


def cut_episodes(rows, max_steps: int = EPISODE_STEPS) -> int:
    """Episodes of ``rows`` (a flat transition TensorDict with ``episode``) that the env did not end: an episode
    is whole when it ends by termination, or at its ``max_steps``-th step with ``truncated`` set there, and no
    other row of it is done or truncated. A cut one (an episode stopped to fit a shard, say) is counted.

    >>> from tensordict import TensorDict
    >>> f = lambda *v: torch.tensor(v).unsqueeze(-1)
    >>> rows = TensorDict({"episode": torch.tensor([0, 0, 1, 1]), ("next", "terminated"): f(False, True, False, False),
    ...                    ("next", "truncated"): f(False, False, False, True)}, batch_size=[4])
    >>> cut_episodes(rows, max_steps=3)  # episode 1 is truncated at its 2nd step, not its 3rd
    1
    """
    ep = rows["episode"]
    term, trunc = rows["next", "terminated"].squeeze(-1), rows["next", "truncated"].squeeze(-1)
    last = torch.ones_like(term)
    last[:-1] = ep[1:] != ep[:-1]
    starts = torch.nonzero(torch.cat([torch.tensor([True]), ep[1:] != ep[:-1]])).squeeze(-1)
    index = torch.arange(len(ep))
    step = index - starts[torch.searchsorted(starts, index, right=True) - 1]  # 0 at each episode's first row
    timeout = trunc & (step == max_steps - 1)
    bad = (trunc & ~timeout) | (term & ~last) | (last & ~(term | timeout))
    return len(torch.unique(ep[bad]))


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
                   behavior_steps(env, level, snapshot_dir), d4rl_transitions(env, level), data.digest,
                   cut_episodes(data.data))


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


def archived_scores(archive: str | Path, env: str, level: str, algo: str, version: int) -> list[dict]:
    """The ``summary.json`` of every archived run of ``algo`` on ``env``-``level`` (``<archive>/<env>-<level>/
    <algo>/seed*/``) whose dataset is edition ``version`` (its id ends in ``-v<version>``), by seed folder."""
    runs = [json.loads(p.read_text()) for p in sorted(Path(archive).glob(f"{env}-{level}/{algo}/seed*/summary.json"))]
    return [r for r in runs if str(r.get("dataset", "")).endswith(f"-v{version}")]


def _mean_std(values: list[float]) -> str:
    if not values:
        return "–"
    m = sum(values) / len(values)
    std = (sum((v - m) ** 2 for v in values) / len(values)) ** 0.5
    return f"{m:.1f} ± {std:.1f} ({len(values)})"


def edition_comparison(rows: list[CardRow], old_archive: str | Path, new_archive: str | Path, old_version: int,
                       new_version: int, level: str = "medium-replay") -> str:
    """A Markdown table of ``level``'s behaviour score (the dataset's mean normalised return) and BC score (the
    archived ``bc`` runs' final scores, mean ± std over seeds, (seeds)) in two editions: the old edition's
    behaviour score as its runs recorded it (``dataset_score``), the new one's from ``rows`` (this card);
    ``–`` where no run of that edition is archived yet."""
    lines = [f"| env | behaviour score `-v{old_version}` | behaviour score `-v{new_version}` | BC score `-v{old_version}` "
             f"| BC score `-v{new_version}` |", "|---|---:|---:|---:|---:|"]
    for r in (r for r in rows if r.level == level):
        old = archived_scores(old_archive, r.env, level, "bc", old_version)
        new = archived_scores(new_archive, r.env, level, "bc", new_version)
        old_behaviour = f"{old[0]['dataset_score']:.1f}" if old and old[0].get("dataset_score") is not None else "–"
        lines.append(f"| {r.env} | {old_behaviour} | {r.score_mean:.1f} | {_mean_std([x['final_score'] for x in old])} "
                     f"| {_mean_std([x['final_score'] for x in new])} |")
    return "\n".join(lines)


#: a card table row: ``| env | level | ... | `digest` |``
_CARD_ROW = re.compile(r"^\| (?P<env>[a-z0-9]+) \| (?P<level>[a-z-]+) \|.*\| `(?P<digest>[0-9a-f]{16})` \|$")

#: the card's sections that :func:`card_with_checks` finds
CHECKS_HEADING = "## Checked on other machines"
REPLAY_HEADING = "## medium-replay: the first edition and this one"
PROTOCOL_HEADING = "## Protocol: D4RL's, and where ours differs"

#: the columns of the digest checks' CSV
CHECK_FIELDS = ("date", "machine", "env", "level", "digest", "card_digest", "match")


@dataclasses.dataclass
class DigestCheck:
    """One dataset regenerated on ``machine``: its digest and the card's."""

    date: str
    machine: str
    env: str
    level: str
    digest: str
    card_digest: str

    @property
    def match(self) -> bool:
        return self.digest == self.card_digest


def card_digests(text: str) -> dict[tuple[str, str], str]:
    """``{(env, level): digest}`` from a card's table (the Markdown :func:`render_card` writes).

    >>> card_digests("| hopper | medium | 1,000 | 2 | x | y | z | - | 1,000,000 | `385ee5add17ef9c9` |")
    {('hopper', 'medium'): '385ee5add17ef9c9'}
    """
    return {(m["env"], m["level"]): m["digest"] for m in map(_CARD_ROW.match, text.splitlines()) if m}


def check_digests(card: dict[tuple[str, str], str], pairs, machine: str, seed: int = 0,
                  num_steps: int = DEFAULT_STEPS, root=None) -> list[DigestCheck]:
    """Loads (generating where missing) each ``(env, level)`` of ``pairs`` and compares its digest with the
    card's; a pair the card does not list is refused before any generation."""
    missing = [f"{e}-{lv}" for e, lv in pairs if (e, lv) not in card]
    if missing:
        raise KeyError(f"the card lists no {', '.join(missing)}; it lists "
                       f"{', '.join(f'{e}-{lv}' for e, lv in card)}")
    today = datetime.date.today().isoformat()
    return [DigestCheck(today, machine, env, level,
                        load_offline_data(env, level, seed=seed, num_steps=num_steps, root=root,
                                          progress=False).digest, card[env, level])
            for env, level in pairs]


def read_checks(path: str | Path) -> list[DigestCheck]:
    """The checks recorded in ``path`` (none when it does not exist)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return [DigestCheck(*(r[k] for k in CHECK_FIELDS[:-1])) for r in csv.DictReader(f)]


def record_checks(path: str | Path, checks: list[DigestCheck]) -> list[DigestCheck]:
    """Adds ``checks`` to the CSV at ``path``: one row per machine, dataset and digest (the latest date);
    returns every recorded check."""
    kept = {(c.machine, c.env, c.level, c.digest, c.card_digest): c for c in read_checks(path) + checks}
    rows = sorted(kept.values(), key=lambda c: (c.machine, c.env, c.level, c.date))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CHECK_FIELDS)
        writer.writerows([c.date, c.machine, c.env, c.level, c.digest, c.card_digest, int(c.match)] for c in rows)
    return rows


def render_checks(checks: list[DigestCheck]) -> str:
    """One line per machine: the datasets regenerated there, and which (if any) drew other bits."""
    by_machine: dict[str, list[DigestCheck]] = {}
    for c in checks:
        by_machine.setdefault(c.machine, []).append(c)
    lines = []
    for machine, cs in sorted(by_machine.items()):
        names = ", ".join(f"{c.env}-{c.level}" for c in cs)
        bad = [f"{c.env}-{c.level} (`{c.digest}`)" for c in cs if not c.match]
        verdict = "every digest as above" if not bad else f"OTHER BITS: {', '.join(bad)}"
        lines.append(f"- {machine} ({max(c.date for c in cs)}): {names}: {verdict}.")
    return "\n".join(lines)


def checks_section(checks: list[DigestCheck], checks_name: str) -> str:
    """The card's section of the checks (recorded in the CSV named ``checks_name``)."""
    return "\n".join([CHECKS_HEADING, "", "Datasets regenerated on other machines (`python examples/dataset_card.py "
                      f"--check`, recorded in `{checks_name}`), their digests against the table's:", "",
                      render_checks(checks) or "- none yet."])


def replace_section(card: str, heading: str, section: str, before: str = PROTOCOL_HEADING) -> str:
    """``card`` with the section under ``heading`` (up to the next ``## `` heading) replaced by ``section``
    (which starts with ``heading``), or, where the card has no such section, ``section`` placed before the
    ``before`` heading (at the end if there is none); the rest of the card unchanged.

    >>> card = "# Card\\n\\n## A\\n\\nold\\n\\n## Protocol\\n\\ntext\\n"
    >>> out = replace_section(card, "## A", "## A\\n\\nnew")
    >>> "old" in out, out.index("new") < out.index("## Protocol") < out.index("text")
    (False, True)
    """
    head, sep, rest = card.partition(heading)
    if sep:
        nxt = rest.find("\n## ")
        return head + section + "\n\n" + (rest[nxt + 1:] if nxt >= 0 else "")
    head, sep, rest = card.partition(before)
    return head + section + "\n\n" + sep + rest if sep else card.rstrip("\n") + "\n\n" + section + "\n"


def card_with_checks(card: str, checks: list[DigestCheck], checks_name: str) -> str:
    """``card`` with its checks section replaced by one of ``checks`` (:func:`replace_section`)."""
    return replace_section(card, CHECKS_HEADING, checks_section(checks, checks_name))


def card_rows(text: str) -> list[CardRow]:
    """The rows of a card's table (the Markdown :func:`render_card` writes) back as :class:`CardRow`\\ s, so
    that a section computed from them can be rewritten without regenerating the data (``cut`` is not in the
    table: 0)."""
    def num(x: str) -> float:
        return float(x.replace(",", "").replace("−", "-"))

    rows = []
    for line in text.splitlines():
        if not _CARD_ROW.match(line):
            continue
        env, level, n, eps, lengths, ret, score, frames, d4rl, digest = (c.strip() for c in line.strip("|").split("|"))
        mean_len, max_len = lengths.split(" / ")
        (rm, rs), (sm, ss) = (x.split(" ± ") for x in (ret, score))
        rows.append(CardRow(env, level, int(num(n)), int(num(eps)), num(mean_len), int(num(max_len)), num(rm),
                            num(rs), num(sm), num(ss), frames, None if d4rl == "–" else int(num(d4rl)),
                            digest.strip("`")))
    return rows
