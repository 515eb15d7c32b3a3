"""Trains (or loads from the cache) the S-MDP of a dataset and reports its quality.

    python examples/train_smdp.py env=hopper data=medium
    python examples/train_smdp.py env=hopper data=medium model.train.max_time_s=3600
    python examples/train_smdp.py env=hopper data=medium 'model.snapshots=[38870,77740]'  # + 10- and 20-epoch S-MDPs

Writes ``smdp_report.json`` in the Hydra run directory: training wall time
(summed over kills and resumes), epochs, the thread count of each piece of the
training (``train_pieces``: a resume may run at another; ``smdp_s`` and
``threads`` are this process's, after a resume its last piece's), holdout MSE per
member, elites, and the 1/10/100-step open-loop prediction errors and return
gap on held-out real trajectories: a dataset of the same level generated with
another seed for ``data.source=generated``, the
episodes the S-MDP's training held out for every other source (Minari, D4RL;
``model.train.holdout_unit: auto``); see ``torchrl_bies.models.quality``. An S-MDP that held out random rows
(``model.train.holdout_unit=rows``) has no unseen trajectory: its report has no open-loop part and says why.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import hydra
import torchrl_bies  # noqa: F401  (before torch: MKL's Intel path on an AMD CPU, torchrl_bies.mkl_dispatch)
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_bies.builders import make_smdp_model
from torchrl_bies.data import load_offline_data, make_offline_data
from torchrl_bies.models.quality import open_loop_report, real_segments
from torchrl_bies.models.trainer import thread_pieces
from torchrl_bies.checkpoint import write_json
from torchrl_bies.refusals import guarded_run, start_run
from torchrl_bies.run_identity import register_resolvers
from torchrl_bies.runtime import provenance

register_resolvers()  # hydra.run.dir's run_tag, resolved as the app starts

log = logging.getLogger(__name__)


def heldout_rows(cfg: DictConfig, data, info: dict):
    """``(rows, what they are)``: real trajectories the S-MDP never trained on; ``(None, why not)`` for an S-MDP
    that held out random rows (``model.train.holdout_unit=rows``), which leaves no whole trajectory unseen."""
    if cfg.data.source == "generated":
        other = load_offline_data(cfg.env.name, cfg.data.level, cfg.data.source, seed=cfg.data.seed + 1000,
                                  num_steps=min(cfg.data.num_steps, 100_000), progress=cfg.progress)
        return other.data[:], f"{other.dataset_id} (generated with seed {cfg.data.seed + 1000})"
    episodes = info.get("holdout_episodes")
    if not episodes:  # a user's holdout_unit=rows: no whole episode was held out, so no open-loop score
        return None, (f"none: the S-MDP of {data.dataset_id} held out random rows, so no real trajectory is unseen "
                      f"(model.train.holdout_unit=episodes or auto gives one)")
    rows = data.data[:]
    rows = rows[torch.isin(rows["episode"].reshape(-1), torch.tensor(episodes))]
    return rows, f"{len(episodes)} episodes of {data.dataset_id} held out of the S-MDP's training"


@hydra.main(config_path="../torchrl_bies/conf", config_name="config", version_base="1.3")
@guarded_run  # a refusal is one line, not a traceback
def main(cfg: DictConfig) -> None:
    threads, seeds = start_run(cfg)  # config checked, threads, denormals flushed, every random stream seeded
    # Create the dataset
    t0 = time.perf_counter()
    data = make_offline_data(cfg.env.name, cfg.data, progress=cfg.progress)
    t_data = time.perf_counter() - t0
    # Create (or load) the S-MDP
    t0 = time.perf_counter()
    model, info = make_smdp_model(cfg.model, data, seeds.model, cfg.device, progress=cfg.progress)
    t_model = time.perf_counter() - t0
    # Held-out real trajectories: the same level, another generation seed; else the episodes training held out
    heldout, heldout_from = heldout_rows(cfg, data, info)
    quality = {}
    if heldout is None:  # reported without its open-loop part, which a sweep's tables show as missing
        log.warning("no open-loop report: %s", heldout_from.removeprefix("none: "))
    for horizon in (100, 10) if heldout is not None else ():  # the longest windows the held-out episodes allow
        try:
            segments = real_segments(heldout, horizon=horizon, max_segments=512, seed=cfg.seed)
        except ValueError as err:
            log.warning("%s", err)
            continue
        quality = open_loop_report(model, segments, horizons=(1, 10, 100))
        break
    report = {"dataset": data.dataset_id, "data_digest": data.digest, **provenance(),
              "transitions": len(data), "data_s": t_data, "smdp_s": t_model,
              "cache_hit": info["cache_hit"], "epochs": info["epochs"], "train_wall_s": info["wall_time_s"],
              "stopped_by": info["stopped_by"], "holdout_mse": info["holdout_mse"], "elites": info["elites"],
              "open_loop": quality, "open_loop_data": heldout_from, "threads": threads,  # this process's
              "train_pieces": thread_pieces(info.get("history") or []),  # every piece's, if resumed
              "model": Path(info["path"]).parent.name,  # its name in any cache or store (cache.stored_ensemble)
              "snapshots": info.get("snapshots", []),  # shorter budgets' S-MDPs saved while it trained (model.snapshots)
              "snapshot_of": info.get("snapshot_of"),  # a snapshot's: the longer training it was taken from
              "max_gradient_steps": cfg.model.train.max_gradient_steps}
    out = Path(HydraConfig.get().runtime.output_dir) / "smdp_report.json"
    write_json(report, out)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
