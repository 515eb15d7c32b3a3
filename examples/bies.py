"""BiES end to end: data -> S-MDP (cached) -> behaviour cloning -> BiES -> real-env evaluation.

    python examples/bies.py env=hopper data=medium
    python examples/bies.py env=hopper data=medium algo=es_wp            # ablations: es_wp, bies_no_bc,
    python examples/bies.py env=hopper data=medium algo=como_cma_es      #   bies_fixed_alpha; baselines:
    python examples/bies.py env=hopper data=medium +experiment=quick     #   como_cma_es, bc; quick preset
    python examples/bies.py -m env=hopper data=medium,medium-replay seed=0,1 hydra/launcher=joblib

The run directory (``outputs/<env>-<level>/<algo>/seed<k>`` by default) holds the
resolved config (``.hydra/``), ``metrics.csv``, ``checkpoint.pt``, ``summary.json``,
the logger's files and PNG plots. Restarting the same command resumes from the
checkpoint (``resume=false`` starts over).
"""
from __future__ import annotations

import math
import logging
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_bies.builders import make_evaluator, make_experiment_env, make_initial_policy
from torchrl_bies.data import make_offline_data
from torchrl_bies.es.from_config import make_problem, make_searcher, rollout_workers, search_iterations
from torchrl_bies.loggers import (log_config, log_summary, logger_callback, make_logger, replay_history,
                                  restart_logger_files, run_hparams, wandb_next_step,
                                  wandb_run_id_of)
from torchrl_bies.run_identity import group_config_key, method_name, register_resolvers, run_config_key
from torchrl_bies.evaluation.plots import plot_learning_curves, plot_population_cloud
from torchrl_bies.evaluation.summary import RunSummary
from torchrl_bies.runtime import provenance
from torchrl_bies.refusals import check_resume, guarded_run, start_run
from torchrl_bies.trainers.loop import ESLoop, mean_length

register_resolvers()  # hydra.run.dir's run_tag, resolved as the app starts

log = logging.getLogger(__name__)


@hydra.main(config_path="../torchrl_bies/conf", config_name="config", version_base="1.3")
@guarded_run  # one run per run directory; a refusal is one line, not a traceback
def main(cfg: DictConfig) -> dict:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    threads, seeds = start_run(cfg)  # config checked, threads, denormals flushed, every random stream seeded
    method = method_name(cfg.algo)  # algo.name, '_no_bc' added when algo/bc=none turned BC off
    times = {}
    resuming = check_resume(run_dir, run_config_key(cfg), cfg.resume)  # refused now, not after the data and S-MDP

    # Create the dataset
    t0 = time.perf_counter()
    data = make_offline_data(cfg.env.name, cfg.data, progress=cfg.progress)
    times["data_s"] = time.perf_counter() - t0
    log.info("data: %s, %d transitions, %d episodes (%.0f s)", data.dataset_id, len(data), data.stats.num_episodes,
             times["data_s"])

    # Create the S-MDP (trained once per dataset, seed and model config; cached)
    t0 = time.perf_counter()
    env, smdp_info = make_experiment_env(cfg, data, cfg.device, progress=cfg.progress)
    times["smdp_s"] = time.perf_counter() - t0
    log.info("S-MDP: %s, holdout MSE %.4f (mean over members) (%.0f s)",
             "cached" if smdp_info["cache_hit"] else f"trained {smdp_info['epochs']} epochs",
             sum(smdp_info["holdout_mse"]) / len(smdp_info["holdout_mse"]), times["smdp_s"])

    # Create the policy: behaviour cloning gives theta_0 (unless resuming or ablated)
    t0 = time.perf_counter()
    policy, bc_report = make_initial_policy(cfg.algo, data, seeds, cfg.device, cfg.progress, fit=not resuming)
    if bc_report is not None:
        log.info("behaviour cloning: held-out MSE %.4f", bc_report["holdout_loss"])
    times["bc_s"] = time.perf_counter() - t0

    # Create the searcher, the problem and the loop
    searcher = make_searcher(cfg.algo, policy.flat_parameters(), seeds.searcher)
    problem = make_problem(cfg.algo, env, policy, seed=cfg.seed, workers=rollout_workers(cfg.parallel, threads))
    exp_name = f"{cfg.env.name}-{cfg.data.level}-{method}-s{cfg.seed}"
    restart_logger_files(cfg.logger, run_dir, exp_name)  # csv/tensorboard: rewritten from the checkpoint below
    logger = make_logger(cfg.logger, run_dir, exp_name=exp_name,  # resume=false: a new W&B run too
                         # (kept for every backend: a later logger=wandb resume of a restarted run gets a new id)
                         run_id=wandb_run_id_of(run_dir, run_config_key(cfg), restart=not cfg.resume))
    hparams = run_hparams(cfg)
    log_config(logger, hparams)  # the run's config, in its logger's files (TensorBoard: with the summary, at the end)
    ref = data.stats.ref_scores

    evaluate = make_evaluator(cfg.algo.eval, cfg.env.name, seeds.eval, ref, progress=cfg.progress)

    loop = ESLoop(searcher, problem, policy, evaluate, run_dir, score=data.stats.normalized_score,
                  eval_every=cfg.algo.eval.every, cloud_every=cfg.algo.cloud_every,
                  log=logger_callback(logger),
                  progress=cfg.progress, config_key=run_config_key(cfg), extra={"bc": bc_report},
                  name=method)

    # A resumed run under another logger (logger=wandb after a csv run) replays its history into it first,
    # so the new logger's run holds the whole curve, not only the iterations still to come
    loop.resume()  # a fresh run has no history: nothing replayed, its logger recorded
    # A rerun of a finished run (the README's advice after a kill) changes nothing: its summary's facts stay
    finished = loop.searcher.iteration >= search_iterations(cfg.algo) and (run_dir / "summary.json").is_file()
    # (a resumed W&B run also gets the iterations its killed process had not written: W&B buffers them)
    if replayed := replay_history(loop.history, loop.log, "iteration", loop.extra, cfg.logger.backend,
                                  from_step=None if finished else wandb_next_step(logger)):
        log.info("replayed %d logged iterations into the %s logger", replayed, cfg.logger.backend)
    # stage times add up over the processes a run took (kept in its checkpoint); the first S-MDP answer stays
    times = accumulate_times(loop.extra, times)
    loop.extra.setdefault("smdp_cache_hit", smdp_info["cache_hit"])

    # Search: ask -> S-MDP rollouts -> tell, with real-env evaluations and a checkpoint every iteration
    loop.run(search_iterations(cfg.algo))  # algo=bc: 0 iterations, θ₀ evaluated only
    history = loop.history
    times["es_s"] = loop.elapsed  # the search's own time, over every process of the run (checkpointed)
    loop.extra["times"] = dict(times)
    loop.save()
    if finished:
        summary = RunSummary.read(run_dir / "summary.json")
        log.info("%s: already finished, its summary kept (%s)", method, run_dir / "summary.json")
        if log_summary(logger, summary.to_dict(), loop.searcher.iteration, hparams, loop.extra, cfg.logger.backend):
            loop.save()  # (a logger that had not had it yet: logged once, and recorded)
        print(f"already finished: final score {summary.final_score:.1f}; {run_dir / 'summary.json'}")
        return summary.to_dict()

    # Report
    title = f"{cfg.env.name}-{cfg.data.level} {method} seed {cfg.seed}"
    if history:
        plot_learning_curves(history, run_dir / "plots" / "learning_curves.png", title, initial=loop.initial_eval)
        plot_population_cloud(loop.clouds, run_dir / "plots" / "population_cloud.png", title)
    start = loop.initial_eval
    summary = RunSummary.from_search(
        history, start, start_length=mean_length(start), bc_enabled=cfg.algo.bc.enabled,
        env=cfg.env.name, level=cfg.data.level, algo=method, seed=cfg.seed, dataset=data.dataset_id,
        data_digest=data.digest, data_sha256=data.content_sha256, **provenance(), ref_source=data.stats.ref_source,
        dataset_score=float(data.stats.normalized_score(data.stats.episode_returns.mean())),
        smdp_cache_hit=loop.extra["smdp_cache_hit"], bc=loop.extra.get("bc"), times=times, threads=threads,
        config_key=group_config_key(cfg))  # its group, also where an archive keeps no .hydra/config.yaml
    summary.write(run_dir / "summary.json")
    if not math.isfinite(summary.final_score):  # a run that produced garbage must not look like a result
        raise SystemExit(f"error: the final score is not finite ({summary.final_score}) after "
                         f"{summary.iterations} iterations; see {run_dir / 'metrics.csv'}")
    # the summary's scalars at the last iteration's step, once per logger (a rerun adds nothing to a W&B run)
    if log_summary(logger, summary.to_dict(), loop.searcher.iteration, hparams, loop.extra, cfg.logger.backend):
        loop.save()
    log.info("%s: final score %.1f ± %.1f from %.1f (%s), best %.1f, model return %.1f, α mean %.2f, IQR %.2f; %s",
             method, summary.final_score, summary.final_score_std, summary.initial_score,
             "BC" if cfg.algo.bc.enabled else "random θ₀", summary.best_score, summary.model_return,
             summary.alpha_mean, summary.alpha_iqr, run_dir)
    print(summary.table())
    print(f"run directory: {run_dir}")
    return summary.to_dict()


def accumulate_times(extra: dict, times: dict) -> dict:
    """This process's stage times added to those a run's earlier processes recorded in ``extra["times"]``
    (``es_s`` excepted: the loop keeps the search's own total); records the sum in ``extra``.

    >>> extra = {"times": {"data_s": 100.0, "smdp_s": 3000.0, "bc_s": 20.0, "es_s": 50.0}}
    >>> accumulate_times(extra, {"data_s": 1.0, "smdp_s": 0.5, "bc_s": 0.0})
    {'data_s': 101.0, 'smdp_s': 3000.5, 'bc_s': 20.0}
    """
    before = extra.get("times", {})
    total = {k: before.get(k, 0.0) + v for k, v in times.items()}
    extra["times"] = {**before, **total}
    return total


if __name__ == "__main__":
    main()
