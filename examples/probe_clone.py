"""Where a run's behaviour clone goes, next to what its dataset does near the states it visits.

    python examples/probe_clone.py env=halfcheetah data=mixed seed=0
    python examples/probe_clone.py env=halfcheetah data=medium-expert seed=0 probe.k=100

The clone is rebuilt exactly as ``examples/bies.py`` builds a run's θ₀ (same config, same seeds:
:func:`~torchrl_bies.builders.make_initial_policy`) and evaluated with the run's evaluation episodes and
seeds, so its score reproduces the BC run's ``summary.json``. At each step of ``probe.steps`` an episode
reaches, the state it is in is probed (:mod:`torchrl_bies.evaluation.clone_probe`): the ``probe.k``
dataset rows nearest to it, in the policy's normalised coordinates, how many come from each part of a
composite dataset (``medium-expert``: medium, expert; ``mixed``: random, medium, expert), and their mean
action next to the clone's. Writes ``clone_probe.json`` to the run directory and prints episode 0's probes.
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchrl_bies.builders import make_initial_policy, make_offline_data
from torchrl_bies.checkpoint import write_json
from torchrl_bies.data.registry import COMPOSITE_LEVELS
from torchrl_bies.evaluation.clone_probe import mean_abs, neighbour_actions, part_labels
from torchrl_bies.evaluation.real_env import evaluate_policy
from torchrl_bies.runtime import configure_threads, flush_denormals, provenance
from torchrl_bies.seeding import run_seeds
from torchrl_bies.validation import ConfigError, validate_run_config

log = logging.getLogger(__name__)


@hydra.main(config_path="../conf", config_name="probe_clone", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        validate_run_config(cfg)
        if not cfg.algo.bc.enabled:
            raise ConfigError(f"algo={cfg.algo.name} turns behaviour cloning off: there is no clone to probe")
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    configure_threads(cfg.threads, 1)
    flush_denormals()
    seeds = run_seeds(cfg.seed)
    torch.manual_seed(seeds.run)

    data = make_offline_data(cfg.env.name, cfg.data, progress=cfg.progress)
    parts = COMPOSITE_LEVELS.get(cfg.data.level, (cfg.data.level,))
    lengths, firsts = [len(data)], [data.data["observation"][0]]
    if len(parts) > 1:  # a composite's rows are its parts' rows in order: their lengths label them
        loaded = [make_offline_data(cfg.env.name, OmegaConf.merge(cfg.data, {"level": p}), progress=cfg.progress)
                  for p in parts]
        lengths, firsts = [len(d) for d in loaded], [d.data["observation"][0] for d in loaded]
    offsets = torch.tensor([0, *lengths[:-1]]).cumsum(0)
    if sum(lengths) != len(data) or not all(torch.equal(data.data["observation"][int(o)], f)
                                            for o, f in zip(offsets, firsts)):
        raise SystemExit(f"error: {data.dataset_id} ({len(data)} rows) is not the concatenation of its parts "
                         f"{dict(zip(parts, lengths))}, so its rows cannot be labelled by part")
    policy, bc_report = make_initial_policy(cfg, data, seeds, cfg.device, cfg.progress)
    log.info("behaviour cloning: held-out MSE %.4f", bc_report["holdout_loss"])
    policy = policy.cpu().eval()
    ev = evaluate_policy(cfg.env.name, policy, episodes=cfg.algo.eval.episodes, seed=seeds.eval,
                         ref_scores=data.stats.ref_scores, record=True)
    log.info("clone: score %.2f ± %.2f, mean episode length %.1f", ev["score_mean"], ev["score_std"],
             sum(ev["length"]) / len(ev["length"]))

    # the probed states: each episode's state at each step it reaches, in the policy's coordinates
    where = [(e, t) for e, obs in enumerate(ev["observations"]) for t in cfg.probe.steps if t < len(obs)]
    states = torch.stack([torch.as_tensor(ev["observations"][e][t]) for e, t in where])
    to_z = lambda obs: (obs.float() - policy.obs_mean) * policy.obs_scale  # noqa: E731
    rows = data.data
    with torch.no_grad():
        probes = neighbour_actions(to_z(rows["observation"]), rows["action"].float(), part_labels(lengths),
                                   to_z(states), cfg.probe.k, tuple(parts))
    for (e, t), probe in zip(where, probes):
        clone_action = [round(float(v), 4) for v in ev["actions"][e][t]]
        probe.update(episode=e, step=t, clone_action=clone_action, clone_mean_abs=round(mean_abs(clone_action), 4),
                     mean_abs=round(mean_abs(probe["mean_action"]), 4))
        for part in probe["parts"].values():
            part["mean_abs"] = None if part["mean_action"] is None else round(mean_abs(part["mean_action"]), 4)

    summary = {"env": cfg.env.name, "level": cfg.data.level, "seed": cfg.seed, "dataset": data.dataset_id,
               "data_digest": data.digest, "parts": dict(zip(parts, lengths)), "k": cfg.probe.k,
               "bc": bc_report, "score_mean": ev["score_mean"], "score_std": ev["score_std"],
               "scores": ev["scores"], "length": ev["length"], "probes": probes, **provenance()}
    write_json(summary, run_dir / "clone_probe.json")
    header = "step | clone |a| | k-nn |a| | " + " | ".join(f"{p}: rows, |mean a|" for p in parts)
    print(f"{cfg.env.name}-{cfg.data.level} seed {cfg.seed}: clone score {ev['score_mean']:.2f}, episode 0 "
          f"({ev['length'][0]} steps), mean |action| of the clone and of its state's {cfg.probe.k} nearest rows")
    print(header)
    for probe in probes:
        if probe["episode"] == 0:
            cells = [f"{v['rows']}, {'-' if v['mean_abs'] is None else format(v['mean_abs'], '.2f')}"
                     for v in probe["parts"].values()]
            print(f"{probe['step']} | {probe['clone_mean_abs']:.2f} | {probe['mean_abs']:.2f} | " + " | ".join(cells))
    print(f"-> {run_dir / 'clone_probe.json'}")
    return summary


if __name__ == "__main__":
    main()
