"""Each example script runs end to end as a subprocess with tiny budgets."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from tests.logger_files import wandb_history

REPO = Path(__file__).resolve().parents[2]


def _run(args, root, cwd, threads="1"):
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root), "OMP_NUM_THREADS": threads}
    if threads is None:  # the run chooses (threads=auto)
        env.pop("OMP_NUM_THREADS")
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc


def test_generate_datasets_script(root, tmp_path):
    proc = _run([str(REPO / "examples" / "generate_datasets.py"), "--env", "hopper", "--level", "random",
                 "--num-steps", "2000", "--workers", "1"], root, tmp_path)
    # whole episodes (v1): at least the budget, at most one episode (≤ 1000 steps) past it
    found = re.search(r"hopper-random: (\d+) transitions, (\d+) episodes", proc.stdout)
    assert found and 2000 <= int(found[1]) < 3000 and int(found[2]) >= 1, proc.stdout


def test_dataset_card_script(root, tmp_path):
    """A small medium-replay card: its row, the cut count, and the BC scores of both editions' archived runs."""
    for edition, score in ((0, 9.0), (1, 20.0)):
        run = tmp_path / f"runs_v{edition}" / "hopper-medium-replay" / "bc" / "seed0"
        run.mkdir(parents=True)
        (run / "summary.json").write_text(json.dumps({"dataset": f"torchrl_bies/hopper/medium-replay-v{edition}",
                                                      "final_score": score, "dataset_score": 4.9}))
    out = tmp_path / "card.md"
    _run([str(REPO / "examples" / "dataset_card.py"), "--env", "hopper", "--levels", "medium-replay",
          "--num-steps", "2000", "--out", str(out), "--runs-v0", str(tmp_path / "runs_v0"),
          "--runs", str(tmp_path / "runs_v1")], root, tmp_path)
    card = out.read_text()
    assert re.search(r"^\| hopper \| medium-replay \| [\d,]+ \|", card, re.M), card
    assert "Episodes cut: none." in card and "Levels on this card: medium-replay only" in card
    assert re.search(r"^\| hopper \| 4\.9 \| [\d.]+ \| 9\.0 ± 0\.0 \(1\) \| 20\.0 ± 0\.0 \(1\) \|$", card, re.M), card

    # a BC run archived later: --replay-scores rewrites only that section, from the card's own table
    later = tmp_path / "runs_v1" / "hopper-medium-replay" / "bc" / "seed1"
    later.mkdir(parents=True)
    (later / "summary.json").write_text(json.dumps({"dataset": "torchrl_bies/hopper/medium-replay-v1",
                                                    "final_score": 30.0, "dataset_score": 4.9}))
    _run([str(REPO / "examples" / "dataset_card.py"), "--replay-scores", "--out", str(out), "--runs-v0",
          str(tmp_path / "runs_v0"), "--runs", str(tmp_path / "runs_v1")], root, tmp_path)
    rescored = out.read_text()
    assert re.search(r"^\| hopper \| 4\.9 \| [\d.]+ \| 9\.0 ± 0\.0 \(1\) \| 25\.0 ± 5\.0 \(2\) \|$", rescored, re.M)
    assert rescored.replace("25.0 ± 5.0 (2)", "20.0 ± 0.0 (1)") == card
    card = rescored
    # --check on the same data: the card's digest again; then a card with another digest: exit 1, flagged
    checks = tmp_path / "checks.csv"
    check = [str(REPO / "examples" / "dataset_card.py"), "--check", "--env", "hopper", "--levels", "medium-replay",
             "--num-steps", "2000", "--out", str(out), "--checks", str(checks)]
    proc = _run(check, root, tmp_path)
    assert "hopper-medium-replay: " in proc.stdout and "= the card's" in proc.stdout, proc.stdout
    checked = out.read_text()
    assert checked.count("## Checked on other machines") == 1 and "every digest as above" in checked
    assert checked.replace(checked[checked.index("## Checked"):checked.index("## Protocol")], "") == \
        card.replace(card[card.index("## Checked"):card.index("## Protocol")], "")  # the rest unchanged
    digest = re.search(r"`([0-9a-f]{16})` \|$", card, re.M)[1]
    out.write_text(checked.replace(digest, "0" * 16))
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root), "OMP_NUM_THREADS": "1"}
    bad = subprocess.run([sys.executable, *check], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert bad.returncode == 1 and f"!= the card's {'0' * 16}" in bad.stdout, bad.stdout + bad.stderr[-2000:]
    assert "OTHER BITS: hopper-medium-replay" in out.read_text()


def test_generate_datasets_bad_level(root, tmp_path):
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root)}
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "generate_datasets.py"), "--level", "epic"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "unknown level 'epic'; valid choices: random, medium, medium-replay" in proc.stderr


def test_train_smdp_script(root, tmp_path):
    run_dir = tmp_path / "run"
    _run([str(REPO / "examples" / "train_smdp.py"), "env=hopper", "data=random", "data.num_steps=3000",
          "model=tiny", "progress=false", f"hydra.run.dir={run_dir}"], root, tmp_path)
    report = json.loads((run_dir / "smdp_report.json").read_text())
    assert report["epochs"] == 2 and len(report["holdout_mse"]) == 3 and not report["cache_hit"]
    assert report["open_loop"]["mse"]["1"] > 0 and report["open_loop"]["horizon"] == 10  # random: short episodes
    _run([str(REPO / "examples" / "train_smdp.py"), "env=hopper", "data=random", "data.num_steps=3000",
          "model=tiny", "progress=false", f"hydra.run.dir={run_dir}"], root, tmp_path)
    assert json.loads((run_dir / "smdp_report.json").read_text())["cache_hit"]


def test_train_smdp_scores_a_minari_dataset_on_episodes_it_held_out(root, tmp_path):
    """For a source without a second generated dataset, the open-loop report uses the whole episodes the
    S-MDP's training held out (``holdout_unit: auto``), never its training rows."""
    from torchrl_bies.behavior.collect import RandomBehavior, collect_episodes
    from torchrl_bies.data.minari_io import write_minari_dataset

    episodes = collect_episodes("hopper", RandomBehavior(), num_steps=3000, seed=0, num_envs=4, progress=False)
    write_minari_dataset("mine/hopper/tiny-v0", episodes, root / "minari", "hopper", (0.0, 100.0))
    run_dir = tmp_path / "run"
    _run([str(REPO / "examples" / "train_smdp.py"), "env=hopper", "data=random", "data.source=minari",
          "data.dataset_id=mine/hopper/tiny-v0", "model=tiny", "progress=false", f"hydra.run.dir={run_dir}"],
         root, tmp_path)
    report = json.loads((run_dir / "smdp_report.json").read_text())
    assert "episodes of mine/hopper/tiny-v0 held out of the S-MDP's training" in report["open_loop_data"]
    assert report["open_loop"]["mse"]["1"] > 0
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_smdp.py"), "env=hopper", "data=random",
                           "data.source=minari", "data.dataset_id=mine/hopper/tiny-v0", "model=tiny",
                           "model.train.holdout_unit=rows", "progress=false", f"hydra.run.dir={run_dir}"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    # a rows holdout leaves no trajectory unseen: the report says so and has no open-loop part, and the script
    # (a sweep's S-MDP job) succeeds, so a sweep over such S-MDPs runs its methods
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads((run_dir / "smdp_report.json").read_text())
    assert report["open_loop"] == {} and report["open_loop_data"].startswith("none: ")
    assert "held out random rows" in report["open_loop_data"] and "no open-loop report" in proc.stdout + proc.stderr


TINY_BIES = ["env=hopper", "data=random", "+experiment=quick", "model=tiny", "data.num_steps=5000",
             "algo.iterations=4", "algo.eval.every=2", "algo.bc.steps=200", "algo.horizon=30", "progress=false"]


def _pin(name: str):
    """The version specifier setup.cfg's ``install_requires`` gives distribution ``name`` (``>=4.0,<4.1``).

    >>> "4.0.2" in _pin("mujoco"), "4.1.0" in _pin("mujoco")
    (True, False)
    """
    import configparser

    from packaging.requirements import Requirement

    setup = configparser.ConfigParser()
    setup.read(REPO / "setup.cfg")
    lines = [line.split("#")[0].strip() for line in setup["options"]["install_requires"].splitlines()]
    pins = [Requirement(line).specifier for line in lines if line and Requirement(line).name == name]
    assert len(pins) == 1, f"setup.cfg pins {name} {len(pins)} times"
    return pins[0]


def test_bies_end_to_end_outputs(root, tmp_path):
    run_dir = tmp_path / "run"
    proc = _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, f"hydra.run.dir={run_dir}"], root, tmp_path)
    assert "BC score" in proc.stdout and "alpha mean" in proc.stdout
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["iterations"] == 4 and 0 <= summary["alpha_min"] <= summary["alpha_max"] <= 1
    import torch

    from torchrl_bies.runtime import machine_name  # which data, on which CPU: a regeneration elsewhere may differ

    assert summary["machine"] == machine_name() and len(summary["data_digest"]) == 16
    assert summary["versions"]["mujoco"] in _pin("mujoco") and summary["versions"]["torch"] == torch.__version__
    lines = (run_dir / "metrics.csv").read_text().strip().splitlines()
    assert len(lines) == 5 and lines[0].startswith("iteration,alpha")
    import csv
    rows = list(csv.DictReader(lines))  # the real episode length beside each real-env score (iterations 2, 4)
    assert [bool(r["eval_length"]) for r in rows] == [bool(r["eval_score"]) for r in rows] == [False, True] * 2
    assert 1 <= summary["final_length"] == float(rows[-1]["eval_length"]) <= 1000
    # examples/evaluate.py rebuilds the final policy from the run directory: the run's last evaluation, exactly
    again = json.loads(_run([str(REPO / "examples" / "evaluate.py"), str(run_dir)], root, tmp_path).stdout)
    assert again["score_mean"] == summary["final_score"] and again["length_mean"] == summary["final_length"]
    assert again["iteration"] == 4 and len(again["lengths"]) == len(again["scores"]) == 2
    other = json.loads(_run([str(REPO / "examples" / "evaluate.py"), str(run_dir), "--episodes", "3", "--seed", "7"],
                            root, tmp_path).stdout)
    assert len(other["lengths"]) == 3 and other["eval_seed"] == 7
    assert (run_dir / "checkpoint.pt").is_file() and (run_dir / ".hydra" / "config.yaml").is_file()
    assert summary["config_key"] == _group_key(run_dir)  # an archive without .hydra/ is grouped by it
    for png in ("learning_curves.png", "population_cloud.png"):
        assert (run_dir / "plots" / png).read_bytes()[:4] == b"\x89PNG"
    assert any((run_dir).glob("*/scalars/alpha.csv"))  # torchrl CSVLogger


def _group_key(run_dir):
    """The run's group (results.py's config key) from its ``.hydra/config.yaml``."""
    from omegaconf import OmegaConf

    from torchrl_bies.run_identity import group_config_key

    return group_config_key(OmegaConf.load(run_dir / ".hydra" / "config.yaml"))


def test_bies_resume_matches_uninterrupted_run(root, tmp_path):
    import torch

    full, part = tmp_path / "full", tmp_path / "part"
    _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, f"hydra.run.dir={full}"], root, tmp_path)
    _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, "algo.iterations=2", f"hydra.run.dir={part}"], root, tmp_path)
    assert torch.load(part / "checkpoint.pt", weights_only=True)["searcher"]["iteration"] == 2
    _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, f"hydra.run.dir={part}"], root, tmp_path)  # resumes
    a = torch.load(full / "checkpoint.pt", weights_only=True)
    b = torch.load(part / "checkpoint.pt", weights_only=True)
    assert b["searcher"]["iteration"] == 4
    assert torch.equal(a["searcher"]["theta"], b["searcher"]["theta"])
    assert a["rows"] == b["rows"] == 4 and "history" not in a  # the rows are in history.jsonl, not re-saved
    assert (full / "history.jsonl").read_text().splitlines() != []
    strip = lambda d: [{k: v for k, v in json.loads(x).items() if k != "wall_time_s"}  # noqa: E731
                       for x in (d / "history.jsonl").read_text().splitlines()]
    assert strip(full) == strip(part)


def test_bies_multirun_two_jobs(root, tmp_path):
    """Two joblib jobs side by side, each with its share of the CPUs (never more torch threads than CPUs)."""
    from torchrl_bies.runtime import available_cpus

    sweep = tmp_path / "sweep"
    _run([str(REPO / "examples" / "bies.py"), "-m", *TINY_BIES, "algo.iterations=2", "seed=0,1",
          "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", f"hydra.sweep.dir={sweep}"], root, tmp_path,
         threads=None)
    summaries = [json.loads(p.read_text()) for p in sorted(sweep.glob("*/summary.json"))]
    assert len(summaries) == 2
    assert {s["seed"] for s in summaries} == {0, 1}
    assert [s["threads"] for s in summaries] == [max(1, available_cpus() // 2)] * 2


def test_a_multirun_job_with_many_overrides_gets_a_directory(root, tmp_path):
    """Hydra names a job's subdirectory by its overrides; past the file system's 255 bytes a name fails
    (``File name too long``) before any job runs: a long one is cut and hashed (``sweep_subdir``)."""
    sweep = tmp_path / "sweep"
    many = ["algo.sigma=0.0201", "algo.lr=0.0101", "model.train.lr=0.00101", "algo.policy.hidden=[16,16]",
            "data.seed=0", "model.train.patience=5", "algo.num_pairs=4", "algo.eval.episodes=1"]
    _run([str(REPO / "examples" / "bies.py"), "-m", *TINY_BIES, "algo.iterations=1", *many, "seed=0",
          f"hydra.sweep.dir={sweep}"], root, tmp_path)
    (job,) = [p.parent for p in sweep.glob("*/summary.json")]
    assert len(job.name.encode()) <= 200 and len(",".join(TINY_BIES + many).encode()) > 255


def test_mopo_script_tiny_and_resumed(root, tmp_path):
    """A tiny MOPO run end to end; the same command with more epochs continues the finished run."""
    run_dir = tmp_path / "mopo"
    args = [str(REPO / "examples" / "mopo.py"), "env=hopper", "data=random", "data.num_steps=5000", "model=tiny",
            "progress=false", "mopo.steps_per_epoch=20", "mopo.rollout_every=10",
            "mopo.rollout_batch=50", "mopo.eval_every=1", "mopo.eval_episodes=2", "mopo.hidden=[32,32]",
            f"hydra.run.dir={run_dir}"]
    proc = _run([*args, "mopo.epochs=1"], root, tmp_path)
    assert "conflicting batch_sizes" not in proc.stderr  # each buffer samples its own share of the batch
    first = (run_dir / "metrics.csv").read_text().strip().splitlines()
    assert len(first) == 2 and (run_dir / "checkpoint.pt").is_file()
    score = json.loads((run_dir / "summary.json").read_text())["final_score"]  # in the csv logger's files too
    assert (run_dir / "hopper-random-mopo-s0" / "scalars" / "summary" / "final_score.csv").read_text() == f"1,{score}\n"
    _run([*args, "mopo.epochs=2", "logger=tensorboard"], root, tmp_path)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["algo"] == "mopo" and (summary["horizon"], summary["penalty"]) == (5, 1.0)  # MOPO: hopper-random
    assert summary["budget"] == {"epochs": 2, "steps_per_epoch": 20, "rollout_batch": 50,  # vs 1000 × 1000, 50,000
                                 "sac_fraction": pytest.approx(4e-5), "rollout_fraction": pytest.approx(1e-3)}
    assert summary["config_key"] == _group_key(run_dir)
    assert 1 <= summary["final_length"] <= 1000
    lines = (run_dir / "metrics.csv").read_text().strip().splitlines()
    assert len(lines) == 3 and lines[:2] == first  # epoch 1 was not redone: its row (wall time included) is kept
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    steps = set()  # the logger is used: epoch 1 replayed into the new backend, epoch 2 logged as it ran
    for path in run_dir.rglob("events.out.tfevents*"):
        acc = EventAccumulator(str(path))
        acc.Reload()
        if "eval_score" in acc.Tags()["scalars"]:
            steps |= {e.step for e in acc.Scalars("eval_score")}
    assert steps == {1, 2}
    assert list((run_dir / "hopper-random-mopo-s0").rglob("eval_score*"))  # the csv logger's run of epoch 1
    hparams, scalars = _tensorboard_hparams(run_dir)  # hparams once, with the summary's scores as metrics
    experiments = [data.experiment for data in hparams if data.HasField("experiment")]
    assert len(experiments) == 1 and "summary/final_score" in {m.name.tag for m in experiments[0].metric_infos}
    assert scalars["summary/final_score"] == {2: pytest.approx(summary["final_score"])}


def test_bies_script_baselines_como_and_bc(root, tmp_path):
    for algo in ("como_cma_es", "bc"):
        run_dir = tmp_path / algo
        _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, f"algo={algo}", "algo.iterations=2",
              "algo.como.num_kernels=2", "algo.como.popsize=4", f"hydra.run.dir={run_dir}"]
             if algo == "como_cma_es" else
             [str(REPO / "examples" / "bies.py"), *TINY_BIES, f"algo={algo}", "algo.iterations=0",
              f"hydra.run.dir={run_dir}"], root, tmp_path)
        # strict JSON: α of a run without MGDA weight is null, not a bare NaN
        summary = json.loads((run_dir / "summary.json").read_text(), parse_constant=pytest.fail)
        assert summary["algo"] == algo and summary["alpha_mean"] is None
        if algo == "bc":
            assert summary["iterations"] == 0 and summary["final_score"] == summary["bc_score"]
            assert 1 <= summary["final_length"] <= 1000  # the BC policy's own evaluation
            # its checkpoint holds θ₀ (the BC start): evaluate.py scores the BC policy, episode for episode
            evaluated = json.loads(_run([str(REPO / "examples" / "evaluate.py"), str(run_dir)], root, tmp_path).stdout)
            assert evaluated["iteration"] == 0 and evaluated["score_mean"] == summary["final_score"]
            # the clone probe rebuilds the same clone: its evaluation is the BC run's, score for score
            probe_dir = tmp_path / "probe"
            _run([str(REPO / "scripts" / "probe_clone.py"), "env=hopper", "data=random", "data.num_steps=5000",
                  "algo.bc.steps=200", "algo.eval.episodes=2", "probe.k=10", "progress=false",
                  f"hydra.run.dir={probe_dir}"], root, tmp_path)
            probe = json.loads((probe_dir / "clone_probe.json").read_text())
            assert probe["score_mean"] == summary["final_score"] and probe["bc"] == summary["bc"]
        else:
            assert summary["iterations"] == 2 and (run_dir / "plots" / "population_cloud.png").is_file()
            # its deployed θ (the knee of its front) is rebuilt by replaying the checkpoint's ask/tells
            again = json.loads(_run([str(REPO / "examples" / "evaluate.py"), str(run_dir)], root, tmp_path).stdout)
            assert again["score_mean"] == summary["final_score"] and again["iteration"] == 2


def _tensorboard_hparams(run_dir):
    """The hparams events of a run's TensorBoard files (``HParamsPluginData``), and its scalars
    ``{tag: {step: value}}``, read with tensorboard's own event loader."""
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader
    from tensorboard.plugins.hparams import plugin_data_pb2
    from tensorboard.util import tensor_util

    hparams, scalars = [], {}
    for path in sorted(run_dir.rglob("events.out.tfevents*")):
        for event in EventFileLoader(str(path)).Load():
            for value in event.summary.value:
                if value.metadata.plugin_data.plugin_name == "hparams":
                    hparams.append(plugin_data_pb2.HParamsPluginData.FromString(value.metadata.plugin_data.content))
                elif value.HasField("tensor"):
                    scalars.setdefault(value.tag, {})[event.step] = float(tensor_util.make_ndarray(value.tensor))
    return hparams, scalars


@pytest.mark.parametrize("logger", ["csv", "tensorboard", "wandb"])
def test_logger_files_carry_the_run_config_and_its_summary_once(root, tmp_path, logger, monkeypatch):
    """A TensorBoard run's hparams and a W&B offline run's config hold the resolved config; the numbers of
    its summary (BC, final and deployed scores, ...) are in its logger's files too, at the last iteration's
    step, once, even after a rerun of the finished run: TensorBoard's as the metrics of its one hparams
    event, csv's in its scalar files, W&B's in one history row of its (resumed) run."""
    run_dir = tmp_path / logger
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    # each process its own W&B service, as from a shell: not this one's (an earlier in-process test's), which
    # would still hold the first process's run id when the rerun resumes it ("run ID ... is in use")
    monkeypatch.delenv("WANDB_SERVICE", raising=False)
    for _ in range(2):  # the run, then a rerun of the finished run (the README's advice after a kill)
        _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, "algo.iterations=1", f"logger={logger}",
              "algo.sigma=0.0123", f"hydra.run.dir={run_dir}"], root, tmp_path)
    summary = json.loads((run_dir / "summary.json").read_text())
    deployed = summary["deployed_uncertainty_stop"]
    expected = {"summary/final_score": summary["final_score"], "summary/bc_score": summary["bc_score"],
                "summary/deployed_uncertainty_stop.score": deployed["score"],
                "summary/deployed_uncertainty_stop.iteration": deployed["iteration"]}
    if logger == "csv":
        folder = run_dir / "hopper-random-bies-s0"
        for key, value in expected.items():
            assert (folder / "scalars" / f"{key}.csv").read_text() == f"1,{float(value)}\n", key
        assert "algo.sigma: 0.0123" in (folder / "texts" / "hparams0.txt").read_text()
        return
    if logger == "wandb":
        blobs = [p.read_bytes() for p in run_dir.rglob("run-*.wandb")]
        # keys that are not on the command line (which W&B records too): only the logged config has them
        assert blobs and any(b"algo.num_pairs" in b and b"model.ensemble.num_members" in b for b in blobs)
        rows = [row for row in wandb_history(run_dir) if "summary/final_score" in row]
        assert len(blobs) == 2 and len(rows) == 1, rows  # two processes, one W&B run, the summary logged once
        assert rows[0]["summary/step"] == 1 and {k: rows[0][k] for k in expected} == pytest.approx(expected)
        return
    hparams, scalars = _tensorboard_hparams(run_dir)
    experiments = [data.experiment for data in hparams if data.HasField("experiment")]
    assert len(experiments) == 1  # written once, with its metrics: the HParams tab shows the scores
    assert set(expected) <= {m.name.tag for m in experiments[0].metric_infos}
    starts = [data.session_start_info.hparams for data in hparams if data.HasField("session_start_info")]
    assert len(starts) == 1 and starts[0]["algo.sigma"].number_value == pytest.approx(0.0123)
    assert starts[0]["env.name"].string_value == "hopper"
    assert {k: scalars[k] for k in expected} == {k: {1: pytest.approx(v)} for k, v in expected.items()}


def test_sweep_resumes_after_a_kill_and_skips_finished_jobs(root, tmp_path):
    """examples/sweep.py on a tiny config: killed after its first finished run, the same command finishes
    the rest and leaves the finished jobs untouched; a third call runs nothing and only remakes an archive copy
    that is missing; ``--status`` lists every job finished. ``--archive`` holds each finished run's summary,
    metrics and curve, and only those."""
    import shutil
    import signal
    import time

    sweep = tmp_path / "sweep"
    cmd = [sys.executable, str(REPO / "examples" / "sweep.py"), "--tasks", "hopper-random", "--methods", "bc",
           "bies", "--seeds", "0", "--jobs", "1", "--dir", str(sweep), "--archive", str(tmp_path / "archive"),
           "--smdp-reports", str(tmp_path / "reports"), "--",
           "model=tiny", "+experiment=quick",
           "data.num_steps=3000", "algo.iterations=2", "algo.horizon=20", "algo.bc.steps=50"]
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root)}
    first = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             start_new_session=True)
    bc_summary = sweep / "runs" / "hopper-random" / "bc" / "seed0" / "summary.json"
    deadline = time.time() + 400
    while not bc_summary.is_file() and first.poll() is None and time.time() < deadline:
        time.sleep(0.5)
    assert bc_summary.is_file(), first.stdout.read().decode()[-3000:]
    os.killpg(first.pid, signal.SIGKILL)
    first.wait()
    stamp = bc_summary.stat().st_mtime_ns
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stdout[-3000:] + again.stderr[-3000:]
    assert "S-MDP: 1 jobs, 1 already done" in again.stdout and "runs: 2 jobs, 1 already done" in again.stdout
    assert bc_summary.stat().st_mtime_ns == stamp
    assert (sweep / "runs" / "hopper-random" / "bies" / "seed0" / "summary.json").is_file()
    assert (sweep / "smdp" / "hopper-random" / "seed0" / "smdp_report.json").is_file()
    shutil.rmtree(tmp_path / "archive" / "hopper-random" / "bc")  # as if killed between finishing and archiving
    (tmp_path / "reports" / "hopper-random-seed0.json").unlink()
    third = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert "runs: 2 jobs, 2 already done" in third.stdout and "done in" not in third.stdout
    assert "archived: " in third.stdout and "S-MDP report: " in third.stdout  # missing copies remade, nothing rerun
    status = subprocess.run([*cmd[:cmd.index("--")], "--status"], cwd=tmp_path, env=env, capture_output=True,
                            text=True, timeout=60)
    assert status.returncode == 0 and "S-MDP  smdp/hopper-random/seed0  finished" in status.stdout, status.stderr
    assert "runs  runs/hopper-random/bies/seed0  finished" in status.stdout
    elsewhere = [arg if arg != str(sweep) else str(tmp_path / "fresh") for arg in cmd]  # a fresh machine's sweep
    fourth = subprocess.run(elsewhere, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert fourth.returncode == 0, fourth.stdout[-3000:] + fourth.stderr[-3000:]
    assert "runs: 2 jobs, 0 already done, 2 archived" in fourth.stdout, fourth.stdout
    assert "S-MDP: 1 jobs, 0 already done, 1 not needed (its runs done or archived)" in fourth.stdout
    assert "done in" not in fourth.stdout and not (tmp_path / "fresh" / "smdp").exists()
    assert (f"[sweep] complete: python examples/results.py {tmp_path / 'archive'} --out {tmp_path / 'fresh' / 'results'} "
            f"--paper-tables --smdp-reports {tmp_path / 'reports'}") in fourth.stdout  # the archive's tables
    archived = {str(p.relative_to(tmp_path / "archive")) for p in (tmp_path / "archive").rglob("*") if p.is_file()}
    assert archived == {"hopper-random/bc/seed0/summary.json", "hopper-random/bies/seed0/summary.json",
                        "hopper-random/bies/seed0/metrics.csv"}
    assert [p.name for p in (tmp_path / "reports").iterdir()] == ["hopper-random-seed0.json"]
    assert "S-MDP epoch 1/" in (sweep / "smdp" / "hopper-random" / "seed0" / "job.log").read_text()


def test_sweep_stores_each_trained_smdp_where_a_fresh_machine_loads_it(root, tmp_path):
    """``--smdp-store``: the trained S-MDP lands in the store under the name its report gives, and a job on
    a fresh data root (a fresh machine: no cache, the dataset generated anew) loads it from there
    instead of training it; a sweep whose S-MDP is already stored copies nothing. The store's index links
    the S-MDP's report, kept beside it when ``--smdp-reports`` holds another S-MDP's."""
    from torchrl_bies.models.cache import load_ensemble

    store = tmp_path / "store"
    cmd = [sys.executable, str(REPO / "examples" / "sweep.py"), "--tasks", "hopper-random", "--methods", "bc",
           "--seeds", "0", "--jobs", "1", "--dir", str(tmp_path / "sweep"), "--smdp-store", str(store),
           "--smdp-reports", str(tmp_path / "reports"), "--",
           "model=tiny", "+experiment=quick", "data.num_steps=3000", "algo.bc.steps=50",
           "model.snapshots=[11]"]  # 2,800 training rows: 11 batches, so a 1-epoch snapshot of the 2-epoch S-MDP
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root), "TORCHRL_BIES_MODEL_STORE": "none"}
    (tmp_path / "reports").mkdir()
    other = tmp_path / "reports" / "hopper-random-seed0.json"  # another machine's S-MDP of this (task, seed)
    other.write_text(json.dumps({"model": "torchrl_bies__hopper__random-n3000-v0-seed0-0123456789abcdef"}))
    first = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    assert "S-MDP report not copied" in first.stdout and "0123456789abcdef" in other.read_text()  # kept
    report = json.loads((tmp_path / "sweep" / "smdp" / "hopper-random" / "seed0" / "smdp_report.json").read_text())
    assert not report["cache_hit"] and report["model"].startswith("torchrl_bies__hopper__random")
    assert [(p["epochs"], p["threads"]) for p in report["train_pieces"]] == [([1, report["epochs"]], report["threads"])]
    stored = store / report["model"] / "ensemble.pt"
    assert f"S-MDP stored: {stored}" in first.stdout
    assert stored.read_bytes() == (root / "models" / report["model"] / "ensemble.pt").read_bytes()
    load_ensemble(stored)  # a whole, loadable file
    [snapshot] = report["snapshots"]  # the 1-epoch S-MDP saved while it trained, stored beside it
    assert f"S-MDP snapshot stored: {store / snapshot / 'ensemble.pt'}" in first.stdout
    assert load_ensemble(store / snapshot / "ensemble.pt", store=store)[1]["epochs"] == 1  # in the store's manifest
    index = (store / "README.md").read_text()  # the store's index: one row per S-MDP, from its report
    assert index.count(f"`{report['model']}`") == 1 and "| hopper-random | 0 | " in index, index
    assert f"{min(report['holdout_mse']):.3g}–{max(report['holdout_mse']):.3g}" in index
    beside = store / report["model"] / "smdp_report.json"  # its report has no --smdp-reports copy: kept in the store
    assert f"`{beside}`" in index and json.loads(beside.read_text()) == report  # (no checkout: the full path)
    (store / "README.md").write_text(index.replace(report["model"], "another"))  # killed before listing it
    listed = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert "S-MDP listed in" in listed.stdout and "done in" not in listed.stdout, listed.stdout[-3000:]
    stored.unlink()  # as if killed between finishing the S-MDP and storing it: the next call stores it, runs nothing
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert f"S-MDP stored: {stored}" in again.stdout and "done in" not in again.stdout, again.stdout[-3000:]
    assert (store / "README.md").read_text().count(f"`{report['model']}`") == 1  # listed once, not again
    report_file = tmp_path / "sweep" / "smdp" / "hopper-random" / "seed0" / "smdp_report.json"
    report_file.write_text(json.dumps({k: v for k, v in report.items() if k != "model"}))  # an older report
    stored.unlink()
    old = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert old.returncode == 0 and "names no model" in old.stdout and not stored.exists(), old.stdout[-3000:]
    report_file.write_text(json.dumps(report))
    again = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert stored.is_file(), again.stdout[-3000:]
    fresh = {**env, "TORCHRL_BIES_DATA": str(tmp_path / "fresh_root"), "TORCHRL_BIES_MODEL_STORE": str(store)}
    elsewhere = [arg if arg != str(tmp_path / "sweep") else str(tmp_path / "fresh_sweep") for arg in cmd]
    other.write_text(json.dumps(report))  # the training's own report in --smdp-reports: a cache hit keeps it
    second = subprocess.run(elsewhere, cwd=tmp_path, env=fresh, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stdout[-3000:] + second.stderr[-3000:]
    assert f"S-MDP report kept: {other}" in second.stdout and json.loads(other.read_text()) == report
    loaded = json.loads((tmp_path / "fresh_sweep" / "smdp" / "hopper-random" / "seed0" / "smdp_report.json")
                        .read_text())
    assert loaded["cache_hit"] and loaded["model"] == report["model"]
    assert loaded["data_digest"] == report["data_digest"]  # the dataset regenerated bit for bit, on this machine
    assert loaded["holdout_mse"] == report["holdout_mse"]
    assert loaded["train_pieces"] == report["train_pieces"]  # how it was trained travels with the ensemble
    assert "S-MDP stored" not in second.stdout and not (tmp_path / "fresh_root" / "models").exists()


def test_console_output_reads_well(root, tmp_path):
    """progress=true written to a pipe: no carriage-return bar frames from the search, the summary table's
    lines start at the start of a line, and bies.log records every stage and the result."""
    run_dir = tmp_path / "console"
    proc = _run([str(REPO / "examples" / "bies.py"), *[a for a in TINY_BIES if a != "progress=false"],
                 "progress=true", f"hydra.run.dir={run_dir}"], root, tmp_path)
    out = proc.stdout
    table = [line for line in out.splitlines() if line.startswith(("BC score", "final score", "best score"))]
    assert len(table) == 3, out[-2000:]
    assert not any("it/s" in line and "score" in line for line in (out + proc.stderr).splitlines())
    log_text = (run_dir / "bies.log").read_text()
    for stage in ("data: ", "S-MDP: ", "behaviour cloning: held-out MSE", "iteration 4/4", "final score"):
        assert stage in log_text, (stage, log_text)


def test_readme_library_snippet_runs_as_pasted(root, tmp_path):
    """The README's Python block, pasted into a script (worker processes and all)."""
    text = (REPO / "README.md").read_text()
    block = text.split("## The library", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    script = tmp_path / "snippet.py"
    script.write_text(block)
    proc = _run([str(script)], root, tmp_path)
    assert "tensor(" in proc.stdout


def test_readme_experiments_smdp_snippet_names_real_objects():
    """The README's second library block (the experiments' S-MDP, which trains for an hour if not cached) is
    not run; it must compile, its imports must resolve, and its calls must fit their signatures."""
    import inspect

    from torchrl_bies import make_smdp_env

    text = (REPO / "README.md").read_text().split("## The library", 1)[1]
    block = text.split("```python")[2].split("```", 1)[0]
    compile(block, "README.md", "exec")
    for line in block.splitlines():
        if line.startswith(("from ", "import ")):
            exec(line, {})
    assert 'make_smdp_env("hopper", "medium", seed=0, batch_size=[64], train="never")' in block
    inspect.signature(make_smdp_env).bind("hopper", "medium", seed=0, batch_size=[64], train="never")


def test_the_one_call_env_is_the_main_jobs(root, tmp_path, monkeypatch):
    """After a run of examples/bies.py, make_smdp_env(env, level, seed=k, overrides=the run's) finds the run's
    S-MDP (train="never" would refuse anything else), from outside the repository's directory."""
    run_dir = tmp_path / "run"
    args = [a for a in TINY_BIES if not a.startswith(("env=", "data="))]
    _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, "algo.iterations=1", f"hydra.run.dir={run_dir}"],
         root, tmp_path)
    code = ("from torchrl_bies import make_smdp_env; "
            f"env = make_smdp_env('hopper', 'random', seed=0, overrides={args!r}, train='never', progress=False); "
            "print(type(env).__name__, tuple(env.batch_size), env.max_steps)")
    proc = _run(["-c", code], root, tmp_path)  # cwd: the test's temporary folder, not the checkout
    assert proc.stdout.split() == ["SMDPEnv", "()", "1000"]


def test_a_finished_run_rerun_under_another_logger_gets_its_whole_history(root, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "relog"
    args = [str(REPO / "examples" / "bies.py"), *TINY_BIES, "algo.iterations=2", f"hydra.run.dir={run_dir}"]
    _run(args, root, tmp_path)  # csv
    proc = _run([*args, "logger=tensorboard"], root, tmp_path)
    assert "replayed 2 logged iterations into the tensorboard logger" in proc.stdout + proc.stderr
    events = [p for p in run_dir.rglob("events.out.tfevents*")]
    steps = set()
    for path in events:
        acc = EventAccumulator(str(path))
        acc.Reload()
        if "alpha" in acc.Tags()["scalars"]:
            steps |= {e.step for e in acc.Scalars("alpha")}
    assert steps == {1, 2}


def test_bc_makes_no_search_iterations_even_under_a_preset(root, tmp_path):
    """``+experiment=quick`` sets algo.iterations for every algo; algo=bc must still evaluate θ₀ only."""
    run_dir = tmp_path / "bcq"
    _run([str(REPO / "examples" / "bies.py"), *TINY_BIES, "algo=bc", f"hydra.run.dir={run_dir}"], root, tmp_path)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["iterations"] == 0 and summary["final_score"] == summary["bc_score"]


def test_alpha_study_acceptance_reports_the_default_over_seeds_and_what_is_missing(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("alpha_study", Path(__file__).parents[2] / "scripts" / "alpha_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)

    def archive(task, algo, seed, final, start, alphas=()):
        env, level = task.split("-", 1)
        d = tmp_path / task / algo / f"seed{seed}"
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps({"env": env, "level": level, "algo": algo, "seed": seed,
                                                    "final_score": final, "initial_score": start}))
        if alphas:
            (d / "metrics.csv").write_text("iteration,alpha,eval_score\n"
                                           + "".join(f"{i},{a},\n" for i, a in enumerate(alphas)))

    for seed in (0, 1, 2):
        archive("hopper-medium", "bies" if seed == 0 else "bies_ars_alive_sgd", seed, 90.0 + seed, 40.0,
                (0.2, 0.4, 0.5, 0.6))
        archive("hopper-medium", "es_wp", seed, 50.0, 40.0)
        archive("walker2d-medium", "bies_ars_alive_sgd", seed, 20.0, 30.0, (0.5,) * 4)  # below its BC start
        archive("walker2d-medium", "es_wp", seed, 40.0, 30.0)
    archive("halfcheetah-medium", "bies_ars_alive_sgd", 0, 41.0, 36.0, (0.4, 0.5))
    for seed in (0, 1, 2):
        archive("halfcheetah-medium", "es_wp", seed, 40.0 + seed, 36.0)
    report = study.acceptance(tmp_path).splitlines()
    assert report[1].startswith("hopper-medium | 0: 90.0 (40.0; [0.20, 0.60], 0.175); 1: 91.0")  # quartiles 0.35, 0.525
    assert report[1].endswith("| 91.0 (3) | 40.0 | 50.0 (3) | 91.5 (2)")
    assert report[3].endswith("| 41.0 (1) | 36.0 | 40.0 (1) | –")  # ES w/p on the default's seed only
    assert "above its BC start (mean over seeds) on 2 of 3 task(s)" in report
    assert "mean over the tasks: bies 50.7, ES w/p 43.3" in report
    assert report[-1] == "partial: missing halfcheetah-medium bies seed 1, halfcheetah-medium bies seed 2"


def test_sweep_paper_preset_covers_every_table_and_status_runs_nothing(tmp_path):
    """``--preset paper`` is the 15 tasks of Tables 2-4 × the project's four methods × 3 seeds, S-MDP-first
    per (task, seed); ``--status`` lists them all as pending and starts no job."""
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "sweep.py"), "--preset", "paper", "--dir",
                           str(tmp_path / "sweep"), "--status"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "S-MDP: 45 jobs, 0 already done" in proc.stdout and "runs: 180 jobs, 0 already done" in proc.stdout
    lines = [line.split() for line in proc.stdout.splitlines() if not line.startswith("[sweep]")]
    assert len(lines) == 225 and all(state == "pending" for *_, state in lines)
    assert [line[1] for line in lines[:6]] == ["smdp/halfcheetah-medium/seed0"] + [
        f"runs/halfcheetah-medium/{m}/seed0" for m in ("bc", "bies", "es_wp", "bies_no_bc")] + [
        "smdp/halfcheetah-medium/seed1"]
    tasks = {line[1].split("/")[1] for line in lines}
    assert len(tasks) == 15 and {"walker2d-mixed", "hopper-random", "halfcheetah-medium-expert"} <= tasks
    assert not (tmp_path / "sweep").exists()


def test_sweep_killed_with_sigterm_stops_its_jobs_too(root, tmp_path):
    """A SIGTERM to the sweep process alone (Slurm's, or ``kill PID``) ends the job it runs instead of leaving it
    behind to race the next call's copy of it."""
    import signal
    import time

    sweep = tmp_path / "sweep"
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root)}
    proc = subprocess.Popen([sys.executable, str(REPO / "examples" / "sweep.py"), "--tasks", "hopper-random",
                             "--methods", "bc", "--seeds", "0", "--jobs", "1", "--dir", str(sweep), "--",
                             "model=tiny", "data.num_steps=3000", "model.train.max_epochs=100000",
                             "model.train.patience=100000", "model.cache=false"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    log = sweep / "smdp" / "hopper-random" / "seed0" / "job.log"
    deadline = time.time() + 300
    while "S-MDP epoch 1/" not in (log.read_text() if log.is_file() else "") and time.time() < deadline:
        assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
        time.sleep(0.2)
    children = subprocess.run(["pgrep", "-f", str(sweep)], capture_output=True, text=True).stdout.split()
    assert len(children) == 2, children  # the sweep and its S-MDP job
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert subprocess.run(["pgrep", "-f", str(sweep)], capture_output=True).returncode == 1  # none left


def test_sweep_skips_what_the_archive_or_the_sweep_directory_already_holds(tmp_path):
    """No training here (``--status``, or a call with nothing to do): a run archived under its own name or a name
    with its configuration (``bies_ars_alive_sgd`` for ``bies``) is not rerun; an S-MDP is needed while one of
    its runs is pending, and not when its runs are all finished, even with its own product gone."""
    sweep, archive, reports = tmp_path / "sweep", tmp_path / "archive", tmp_path / "smdp"
    summaries = {"hopper-random/bc/seed0": {"times": {"smdp_s": 3600.0, "bc_s": 20.0, "es_s": 0.0}},  # S-MDP: not its
                 # resumed: times["es_s"] is the last piece's (80 s), es_wall_time_s the whole search's
                 "hopper-random/bies_ars_alive_sgd/seed1": {"times": {"smdp_s": 0.1, "bc_s": 20.0, "es_s": 80.0},
                                                            "es_wall_time_s": 980.0}}
    for run, summary in summaries.items():
        (archive / run).mkdir(parents=True)
        (archive / run / "summary.json").write_text(json.dumps(summary))
    reports.mkdir()
    (reports / "hopper-medium-seed0.json").write_text(json.dumps({"train_wall_s": 3600.0}))
    base = [sys.executable, str(REPO / "examples" / "sweep.py"), "--tasks", "hopper-random", "--dir", str(sweep)]
    status = subprocess.run([*base, "--methods", "bc", "bies", "--seeds", "0", "1", "--archive", str(archive),
                             "--smdp-reports", str(reports), "--jobs", "1", "--status"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=60)
    assert status.returncode == 0, status.stderr[-2000:]
    # left: 2 S-MDPs at hopper-medium's 3600 s, bies seed 0 at its alias's 1000 s, bc seed 1 at bc seed 0's 20 s
    assert "[sweep] left: 2 S-MDP, 2 runs: about 2.3 h at 1 side by side" in status.stdout, status.stdout
    assert "[sweep] runs per task: hopper-random 2/4 done" in status.stdout  # the two archived cells
    states = dict(line.split()[1:3] for line in status.stdout.splitlines() if not line.startswith("[sweep]"))
    assert states == {"smdp/hopper-random/seed0": "pending",  # its bies run is pending
                      "runs/hopper-random/bc/seed0": "archived", "runs/hopper-random/bies/seed0": "pending",
                      "smdp/hopper-random/seed1": "pending", "runs/hopper-random/bc/seed1": "pending",
                      "runs/hopper-random/bies/seed1": "archived"}
    finished = sweep / "runs" / "hopper-random" / "bc" / "seed0"  # a finished run whose S-MDP folder is gone
    finished.mkdir(parents=True)
    (finished / "summary.json").write_text("{}")
    done = subprocess.run([*base, "--methods", "bc", "--seeds", "0"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "S-MDP: 1 jobs, 0 already done, 1 not needed" in done.stdout and "[sweep] complete" in done.stdout
    assert not (sweep / "smdp").exists()


def test_sweep_runs_mopo_by_its_own_program_and_refuses_an_unknown_method(tmp_path):
    """``mopo``/``mbpo`` are sweep methods (``examples/mopo.py``), archived and timed like any run; a method that is
    neither an ``algo`` config nor such a program is refused in one line before anything runs."""
    sys.path.insert(0, str(REPO / "examples"))
    import sweep as sweep_script

    assert sweep_script.run_command("mopo", "hopper", "random", 0, ["x=1"], Path("r"))[1:] == [
        "examples/mopo.py", "env=hopper", "data=random", "seed=0", "x=1", "hydra.run.dir=r"]
    assert sweep_script.run_command("bies", "hopper", "random", 0, [], Path("r"), ["mopo.epochs=9"])[1:] == [
        "examples/bies.py", "env=hopper", "data=random", "algo=bies", "seed=0", "hydra.run.dir=r"]  # not MOPO's
    assert sweep_script.run_command("bies_con_sgd_no_bc", "hopper", "random", 0, [], Path("r"))[1:6] == [
        "examples/bies.py", "env=hopper", "data=random", "algo=bies_con_sgd", "algo/bc=none"]  # the name bies.py gives
    assert sweep_script.run_command("bies_no_bc", "hopper", "random", 0, [], Path("r"))[4] == "algo=bies_no_bc"
    sweep, archive = tmp_path / "sweep", tmp_path / "archive"
    (archive / "hopper-random" / "mopo" / "seed0").mkdir(parents=True)
    (archive / "hopper-random" / "mopo" / "seed0" / "summary.json").write_text(json.dumps({"wall_time_s": 1800.0}))
    base = [sys.executable, str(REPO / "examples" / "sweep.py"), "--tasks", "hopper-random", "--dir", str(sweep),
            "--seeds", "0", "1", "--archive", str(archive), "--jobs", "1", "--status"]
    status = subprocess.run([*base, "--methods", "mopo", "mbpo"], cwd=tmp_path, capture_output=True, text=True,
                            timeout=60)
    assert status.returncode == 0, status.stderr[-2000:]
    states = dict(line.split()[1:3] for line in status.stdout.splitlines() if not line.startswith("[sweep]"))
    assert states["runs/hopper-random/mopo/seed0"] == "archived" and states["runs/hopper-random/mopo/seed1"] == "pending"
    assert states["runs/hopper-random/mbpo/seed0"] == "pending"
    refused = subprocess.run([*base, "--methods", "bies", "mopoo"], cwd=tmp_path, capture_output=True, text=True,
                             timeout=60)
    assert refused.returncode == 2 and "unknown method(s) mopoo; valid: bc, bies" in refused.stderr
    assert "mbpo" in refused.stderr and not sweep.exists()
    idle = subprocess.run([*base, "--methods", "bies", "--mopo-args", "mopo.epochs=60"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert idle.returncode == 2 and "--mopo-args without a MOPO method" in idle.stderr


def test_probe_clone_labels_a_composite_by_part(root, tmp_path):
    """On medium-expert (generated: medium's rows, then expert's), every probed state's k nearest rows are
    split between the two parts, whose lengths are the parts' own; bad values are refused in one line, a
    config without BC before any work."""
    run_dir = tmp_path / "probe"
    proc = _run([str(REPO / "scripts" / "probe_clone.py"), "env=hopper", "data=medium-expert",
                 "data.num_steps=1000", "algo.bc.steps=50", "algo.eval.episodes=2", "probe.k=10",
                 "probe.steps=[0,3,5000]", "progress=false", f"hydra.run.dir={run_dir}"], root, tmp_path)
    probe = json.loads((run_dir / "clone_probe.json").read_text())
    parts = {}
    for level in ("medium", "expert"):  # each part alone, as the sweep's generated datasets are
        part_dir = tmp_path / level
        _run([str(REPO / "scripts" / "probe_clone.py"), "env=hopper", f"data={level}", "data.num_steps=1000",
              "algo.bc.steps=5", "algo.eval.episodes=1", "probe.k=1", "probe.steps=[0]", "progress=false",
              f"hydra.run.dir={part_dir}"], root, tmp_path)
        parts[level] = json.loads((part_dir / "clone_probe.json").read_text())["rows"]
    assert probe["parts"] == parts and probe["rows"] == sum(parts.values())
    assert {name: f["rows"] for name, f in probe["fit"].items()} == parts  # the fit is per part, every row once
    assert all(0 <= f["clone_mse"] and 0 <= f["clone_action_std"] for f in probe["fit"].values())
    assert "fit per part | rows | clone MSE" in proc.stdout
    assert [(p["episode"], p["step"]) for p in probe["probes"]] == [(0, 0), (0, 3), (1, 0), (1, 3)]  # 5000: never reached
    for p in probe["probes"]:
        assert sum(part["rows"] for part in p["parts"].values()) == 10 and len(p["clone_action"]) == 3
    assert "step | clone |a|" in proc.stdout
    env = {**os.environ, "TORCHRL_BIES_DATA": str(tmp_path / "fresh"), "OMP_NUM_THREADS": "1"}
    for override, message in [("algo=bies_no_bc", "error: algo.bc.enabled=false (method bies_no_bc): there is no "
                                                   "clone to probe"),
                              ("probe.k=0", "error: probe.k=0: must be a positive integer")]:
        bad = subprocess.run([sys.executable, str(REPO / "scripts" / "probe_clone.py"), override,
                              f"hydra.run.dir={tmp_path / 'bad'}"], cwd=tmp_path, env=env, capture_output=True,
                             text=True, timeout=120)
        assert bad.returncode != 0 and bad.stderr.strip().splitlines()[-1] == message
    assert not (tmp_path / "fresh").exists() and not (tmp_path / "bad" / "clone_probe.json").exists()
    far = subprocess.run([sys.executable, str(REPO / "scripts" / "probe_clone.py"), "env=hopper",
                          "data=medium-expert", "data.num_steps=1000", "algo.bc.steps=5", "algo.eval.episodes=1",
                          "probe.steps=[5000]", "progress=false", f"hydra.run.dir={tmp_path / 'far'}"], cwd=tmp_path,
                         env={**env, "TORCHRL_BIES_DATA": str(root)}, capture_output=True, text=True, timeout=300)
    assert far.returncode != 0 and "probe.steps=[5000]: no episode reaches any of them" in far.stderr


def test_rerunning_a_finished_run_keeps_its_summary_and_times(root, tmp_path):
    """The README's advice after a kill is to rerun the command: for a run that had finished, that must not
    rewrite its summary's facts (its stage times dropped to 0 and smdp_cache_hit flipped before)."""
    run_dir = tmp_path / "again"
    args = [str(REPO / "examples" / "bies.py"), *TINY_BIES, "algo.iterations=2", f"hydra.run.dir={run_dir}"]
    _run(args, root, tmp_path)
    first = json.loads((run_dir / "summary.json").read_text())
    assert first["times"]["es_s"] > 0 and first["times"]["smdp_s"] > 0
    proc = _run(args, root, tmp_path)
    assert "already finished" in proc.stdout
    assert json.loads((run_dir / "summary.json").read_text()) == first


@pytest.mark.parametrize("agent", ["ppo", "sac"])
def test_torchrl_agents_train_on_the_one_call_env_with_two_statements_of_glue(agent, root, tmp_path):
    """PPO and SAC from TorchRL's own pieces run on the S-MDP (a tiny one here, from outside the checkout); the
    project's part of the script is two statements, its import and the env (MOPO's penalty is an option)."""
    import ast

    tree = ast.parse((REPO / "examples" / "torchrl_agents.py").read_text())
    imports = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module.startswith("torchrl_bies")]
    ours = {alias.asname or alias.name for node in imports for alias in node.names}
    uses = [n for n in ast.walk(tree) if isinstance(n, (ast.Assign, ast.Expr, ast.Return)) and any(
        isinstance(m, ast.Name) and m.id in ours for m in ast.walk(n))]
    assert len(imports) == 1 and [ast.unparse(n).split("(")[0] for n in uses] == [
        "env = make_smdp_env", "env = TransformedEnv"], [ast.unparse(n)[:80] for n in uses]
    optional = next(n for n in ast.walk(tree) if isinstance(n, ast.If) and uses[1] in n.body)
    assert ast.unparse(optional.test) == "args.penalty"  # the penalty's wrapper only when asked for
    proc = _run([str(REPO / "examples" / "torchrl_agents.py"), agent, "--level", "random", "--frames", "1600",
                 "--batch", "8", *(["--penalty", "1.0"] if agent == "sac" else []),
                 "--overrides", "+experiment=quick", "model=tiny", "data.num_steps=2000", "progress=false"],
                root, tmp_path)
    batches = re.findall(r"^batch \d+: 800 frames, mean model reward (-?\d+\.\d+), \d+ episodes ended, loss_",
                         proc.stdout, re.M)
    assert len(batches) == 2, proc.stdout  # 1600 frames of 8 rollouts: two batches of 800, finite rewards
