"""Where a run's behaviour clone goes, next to what its dataset does near the states it visits.

    python scripts/probe_clone.py env=halfcheetah data=mixed seed=0
    python scripts/probe_clone.py env=halfcheetah data=medium-expert seed=0 probe.k=100

The clone is rebuilt exactly as ``examples/bies.py`` builds a run's θ₀ (same config, same seeds:
:func:`~torchrl_bies.builders.make_initial_policy`) and evaluated with the run's evaluation episodes and
seeds, so its score reproduces the BC run's ``summary.json``. At each step of ``probe.steps`` an episode
reaches, the state it is in is probed (:mod:`torchrl_bies.evaluation.clone_probe`): the ``probe.k``
dataset rows nearest to it, in the policy's normalised coordinates, how many come from each part of a
composite dataset (``medium-expert``: medium, expert; ``mixed``: random, medium, expert), and their mean
action next to the clone's; and over all rows, how well the clone fits each part (its MSE next to that
part's mean action's, the spread of its actions next to the part's). Writes ``clone_probe.json`` to the probe's directory
(``outputs/probes/...``, or ``hydra.run.dir``) and prints episode 0's probes. The score reproduces the
BC run's on the same device.
"""
from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torchrl_bies  # noqa: F401  (before torch: MKL's Intel path on an AMD CPU, torchrl_bies.mkl_dispatch)
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_bies.builders import make_initial_policy
from torchrl_bies.checkpoint import write_json
from torchrl_bies.data import OfflineDataError, composite_parts, make_offline_data
from torchrl_bies.evaluation.clone_probe import fit_by_part, mean_abs, neighbour_actions, part_labels
from torchrl_bies.evaluation.real_env import evaluate_policy
from torchrl_bies.run_identity import method_name, register_resolvers
from torchrl_bies.runtime import configure_threads, flush_denormals, provenance
from torchrl_bies.seeding import run_seeds
from torchrl_bies.validation import ConfigError, validate_run_config

register_resolvers()  # hydra.run.dir's run_tag, resolved as the app starts

log = logging.getLogger(__name__)


@hydra.main(config_path="../torchrl_bies/conf", config_name="probe_clone", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        validate_run_config(cfg)
        if not cfg.algo.bc.enabled:
            raise ConfigError(f"algo.bc.enabled=false (method {method_name(cfg.algo)}): there is no clone to probe")
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    configure_threads(cfg.threads, 1)
    flush_denormals()
    seeds = run_seeds(cfg.seed)
    torch.manual_seed(seeds.run)

    # Create the dataset and label its rows by part
    data = make_offline_data(cfg.env.name, cfg.data, progress=cfg.progress)
    if cfg.probe.k > len(data):
        raise SystemExit(f"error: probe.k={cfg.probe.k}: must be ≤ the dataset's {len(data)} rows")
    try:
        part_lengths = composite_parts(cfg.env.name, cfg.data, data, cfg.progress)
    except OfflineDataError as err:
        raise SystemExit(f"error: {err}") from None
    parts, lengths = tuple(part_lengths), list(part_lengths.values())

    # Create the clone (the run's θ₀) and its evaluation, recording where its episodes go
    policy, bc_report = make_initial_policy(cfg.algo, data, seeds, cfg.device, cfg.progress)
    log.info("behaviour cloning: held-out MSE %.4f", bc_report["holdout_loss"])
    ev = evaluate_policy(cfg.env.name, policy, episodes=cfg.algo.eval.episodes, seed=seeds.eval,
                         ref_scores=data.stats.ref_scores, record=True)
    log.info("clone: score %.2f ± %.2f, mean episode length %.1f", ev["score_mean"], ev["score_std"],
             sum(ev["length"]) / len(ev["length"]))

    # Probe: each episode's state at each step it reaches, against the dataset's rows, in the policy's coordinates
    where = [(e, t) for e, obs in enumerate(ev["observations"]) for t in cfg.probe.steps if t < len(obs)]
    if not where:
        raise SystemExit(f"error: probe.steps={list(cfg.probe.steps)}: no episode reaches any of them "
                         f"(episode lengths {ev['length']})")
    policy = policy.cpu()
    states = torch.stack([torch.as_tensor(ev["observations"][e][t]) for e, t in where])
    rows = data.data
    labels = part_labels(lengths)
    with torch.no_grad():
        probes = neighbour_actions(policy.normalize(rows["observation"].float()), rows["action"].float(),
                                   labels, policy.normalize(states.float()), cfg.probe.k, parts)
    fit = fit_by_part(policy, rows["observation"], rows["action"], labels, parts)
    for (e, t), probe in zip(where, probes):
        clone_action = [round(float(v), 4) for v in ev["actions"][e][t]]
        probe.update(episode=e, step=t, clone_action=clone_action, clone_mean_abs=round(mean_abs(clone_action), 4),
                     mean_abs=round(mean_abs(probe["mean_action"]), 4))
        for part in probe["parts"].values():
            part["mean_abs"] = None if part["mean_action"] is None else round(mean_abs(part["mean_action"]), 4)

    summary = {"env": cfg.env.name, "level": cfg.data.level, "seed": cfg.seed, "dataset": data.dataset_id,
               "data_digest": data.digest, "rows": len(data), "parts": part_lengths,
               "k": cfg.probe.k, "steps": list(cfg.probe.steps), "bc": bc_report, "score_mean": ev["score_mean"],
               "score_std": ev["score_std"], "scores": ev["scores"], "length": ev["length"], "fit": fit,
               "probes": probes, **provenance()}
    write_json(summary, run_dir / "clone_probe.json")
    print(f"{cfg.env.name}-{cfg.data.level} seed {cfg.seed}: clone score {ev['score_mean']:.2f}, episode 0 "
          f"({ev['length'][0]} steps), mean |action| of the clone and of its state's {cfg.probe.k} nearest rows")
    print("step | clone |a| | k-nn |a| | " + " | ".join(f"{p}: rows, |mean a|" for p in parts))
    for probe in probes:
        if probe["episode"] == 0:
            cells = [f"{v['rows']}, {'-' if v['mean_abs'] is None else format(v['mean_abs'], '.2f')}"
                     for v in probe["parts"].values()]
            print(f"{probe['step']} | {probe['clone_mean_abs']:.2f} | {probe['mean_abs']:.2f} | " + " | ".join(cells))
    print("fit per part | rows | clone MSE | part-mean MSE | clone action std | data action std | "
          "clone |mean a| | data |mean a|")
    for part, f in fit.items():
        cells = [f[key] for key in ("clone_mse", "mean_mse", "clone_action_std", "action_std")]
        cells += [None if f[key] is None else mean_abs(f[key]) for key in ("clone_mean_action", "mean_action")]
        print(f"{part} | {f['rows']} | " + " | ".join("-" if v is None else f"{v:.4f}" for v in cells))
    print(f"-> {run_dir / 'clone_probe.json'}")
    return summary


if __name__ == "__main__":
    main()
