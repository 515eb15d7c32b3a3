"""A run directory has one run at a time, its logger files follow its checkpoint, and the scripts refuse
bad input in one line (issue 46, items 12-14 and 16)."""
import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[2]
TINY = ["env=hopper", "data=random", "+experiment=quick", "model=tiny", "data.num_steps=5000", "algo.iterations=2",
        "algo.eval.every=2", "algo.bc.steps=200", "algo.horizon=30", "progress=false"]


def _script(name, args, root, cwd, ok=True):
    env = {**os.environ, "TORCHRL_BIES_DATA": str(root), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(REPO / "examples" / name), *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)
    assert (proc.returncode == 0) == ok, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc


def _refusal(proc):
    """The one line a refused run ends with (no traceback before it)."""
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return proc.stderr.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished 2-iteration run and its data root."""
    base = tmp_path_factory.mktemp("finished")
    _script("bies.py", [*TINY, f"hydra.run.dir={base / 'run'}"], base / "root", base)
    return base / "run", base / "root"


def _copy(finished, tmp_path):
    run_dir, root = finished
    shutil.copytree(run_dir, tmp_path / "run")
    return tmp_path / "run", root


def _alpha_steps(run_dir):
    return [int(line.split(",")[0]) for line in next(run_dir.glob("*/scalars/alpha.csv")).read_text().split()]


@pytest.mark.xdist_group("finished_run")  # one worker builds the module's finished run
def test_a_second_run_on_a_busy_directory_refuses_in_one_line(finished, tmp_path):
    run_dir, root = _copy(finished, tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from torchrl_bies.checkpoint import "
                               "lock_run_dir; lock_run_dir(sys.argv[1]); print('held', flush=True); time.sleep(900)",
                               str(run_dir)], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = _alpha_steps(run_dir)
        overrides = (run_dir / ".hydra" / "overrides.yaml").read_text()
        proc = _script("bies.py", [*TINY, "algo.iterations=3", f"hydra.run.dir={run_dir}"], root, tmp_path, ok=False)
        assert _refusal(proc) == f"error: {run_dir} is in use by another run (pid {holder.pid}): wait for it to " \
                                 "end, or give this run another directory (hydra.run.dir=...)"
        assert _alpha_steps(run_dir) == before  # nothing written
        assert (run_dir / ".hydra" / "overrides.yaml").read_text() == overrides  # the refused command's is not kept
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.xdist_group("finished_run")  # one worker builds the module's finished run
def test_logger_files_follow_the_checkpoint(finished, tmp_path):
    """kill -9 between the checkpoint and the logger's row, a resumed run, resume=false: each checkpointed
    iteration's row is in the logger files once, and a fresh start drops the old run's rows."""
    run_dir, root = _copy(finished, tmp_path)
    alpha = next(run_dir.glob("*/scalars/alpha.csv"))
    alpha.write_text(alpha.read_text().splitlines()[0] + "\n")  # the row of iteration 2 never written
    (run_dir / "checkpoint.pt.tmp-999999-0a1b2c3d").write_bytes(b"half a checkpoint")  # the kill's debris
    _script("bies.py", [*TINY, "algo.iterations=3", f"hydra.run.dir={run_dir}"], root, tmp_path)
    assert _alpha_steps(run_dir) == [1, 2, 3]
    assert not list(run_dir.glob("*.tmp-*"))
    _script("bies.py", [*TINY, "algo.iterations=1", "resume=false", f"hydra.run.dir={run_dir}"], root, tmp_path)
    assert _alpha_steps(run_dir) == [1]


@pytest.mark.xdist_group("finished_run")  # one worker builds the module's finished run
def test_a_resume_of_another_config_is_refused_before_the_data_and_keeps_the_runs_config(finished, tmp_path):
    """A rerun with another σ in a finished run's directory: refused in one line before the data stage (not
    after the dataset and the S-MDP), and the directory's .hydra/ (which Hydra rewrote) describes its results
    again."""
    run_dir, root = _copy(finished, tmp_path)
    before = (run_dir / ".hydra" / "config.yaml").read_text()
    proc = _script("bies.py", [*TINY, "algo.sigma=0.0456", f"hydra.run.dir={run_dir}"], root, tmp_path, ok=False)
    assert "another configuration" in _refusal(proc)
    assert " - data: " not in proc.stdout + proc.stderr  # the data stage never started
    assert (run_dir / ".hydra" / "config.yaml").read_text() == before and "0.0456" not in before
    assert "algo.sigma=0.0456" not in (run_dir / ".hydra" / "overrides.yaml").read_text()
    proc = _script("bies.py", [*TINY, "+algo.sigmaa=0.1", f"hydra.run.dir={run_dir}"], root, tmp_path, ok=False)
    assert "which the config does not have (a typo?)" in _refusal(proc)  # refused by start_run: .hydra/ too
    assert (run_dir / ".hydra" / "config.yaml").read_text() == before


@pytest.mark.xdist_group("finished_run")  # one worker builds the module's finished run
def test_evaluate_refuses_a_config_edited_after_the_run(finished, tmp_path):
    run_dir, root = _copy(finished, tmp_path)
    config = run_dir / ".hydra" / "config.yaml"
    config.write_text(config.read_text().replace("num_steps: 5000", "num_steps: 6000"))
    proc = _script("evaluate.py", [run_dir], root, tmp_path, ok=False)
    assert "was written by a run of another configuration than" in _refusal(proc)


@pytest.mark.xdist_group("finished_run")  # one worker builds the module's finished run
def test_evaluate_refuses_a_non_finite_theta(finished, tmp_path):
    from torchrl_bies.checkpoint import atomic_save

    run_dir, root = _copy(finished, tmp_path)
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    state["theta"][3] = float("nan")
    atomic_save(state, run_dir / "checkpoint.pt")
    proc = _script("evaluate.py", [run_dir], root, tmp_path, ok=False)
    assert _refusal(proc).startswith("error: θ in ") and "is not finite (1 of its entries)" in proc.stderr
    assert "NaN" not in proc.stdout


def _d4rl(path, obs_dim=11, act_dim=3, nan_rows=0, n=20):
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as h:
        obs = rng.normal(size=(n, obs_dim)).astype(np.float32)
        obs[:nan_rows] = np.nan
        h["observations"] = obs
        h["actions"] = rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32)
        h["rewards"] = rng.normal(size=n).astype(np.float32)
        h["terminals"] = np.zeros(n, bool)
        h["timeouts"] = np.zeros(n, bool)
    return path


def test_a_dataset_refusal_is_one_line_from_the_script(tmp_path):
    path = _d4rl(tmp_path / "nan.hdf5", nan_rows=2)
    proc = _script("bies.py", [*TINY, "data.source=d4rl", f"data.path={path}", f"hydra.run.dir={tmp_path / 'run'}"],
                   tmp_path / "root", tmp_path, ok=False)
    assert _refusal(proc) == "error: dataset nan: 2 of 20 rows contain NaN/inf; drop them with data.nonfinite=drop " \
                             "(nonfinite='drop' in load_offline_data)"


@pytest.mark.parametrize("case", ["wrong dims", "one row"])
def test_dataset_refusals_name_the_cause(tmp_path, case):
    from torchrl_bies.data import OfflineDataError, load_offline_data

    kwargs = {"wrong dims": dict(source="d4rl", path=_d4rl(tmp_path / "h.hdf5", 11, 3)),
              "one row": dict(source="d4rl", path=_d4rl(tmp_path / "two.hdf5", n=2))}[case]  # its last row has no next
    with pytest.raises(OfflineDataError) as err:
        load_offline_data("walker2d" if case == "wrong dims" else "hopper", "random", root=tmp_path / "root",
                          progress=False, **kwargs)
    expected = {"wrong dims": "but walker2d needs 17 and 6 (it fits hopper): choose the matching env=",
                "one row": "has 1 usable row: its state variance needs at least 2"}[case]
    assert expected in str(err.value) and "\n" not in str(err.value)


def test_a_truncated_generated_dataset_is_regenerated(root, caplog):
    from torchrl_bies.data import load_offline_data
    from torchrl_bies.data.generate import generated_dataset_path

    first = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    reference = first.data[:]["observation"].clone()
    hdf5 = generated_dataset_path("hopper", "random", 0, 1500, root) / "data" / "main_data.hdf5"
    hdf5.write_bytes(hdf5.read_bytes()[: hdf5.stat().st_size // 2])
    again = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    assert "is damaged (" in caplog.text and "regenerating it" in caplog.text
    assert torch.equal(again.data[:]["observation"], reference)


def test_a_full_disk_is_one_line_naming_the_file(tmp_path, monkeypatch):
    import torchrl_bies.checkpoint as checkpoint
    from torchrl_bies.refusals import one_line

    def full(tmp):
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598")

    monkeypatch.setattr(checkpoint.shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10 << 30, 10 << 30, 0))
    with pytest.raises(OSError) as err:
        checkpoint._atomic_write(tmp_path / "checkpoint.pt", full)
    assert one_line(err.value) == f"cannot write {tmp_path / 'checkpoint.pt'}: no space left on its disk (0 MB free): " \
                                  "free some, or write elsewhere"
    assert not list(tmp_path.iterdir())


def test_a_buffer_is_not_built_on_a_disk_without_room_for_it(root, monkeypatch):
    import torchrl_bies.checkpoint as checkpoint
    from torchrl_bies.data import load_offline_data
    from torchrl_bies.refusals import one_line

    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)  # generated (room enough)
    shutil.rmtree(root / "buffers")
    monkeypatch.setattr(checkpoint.shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10 << 30, 10 << 30, 1000))
    with pytest.raises(OSError) as err:
        load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    assert f"cannot write the buffer of {data.dataset_id} under" in one_line(err.value)
    assert not [p for p in (root / "buffers" / "generated").iterdir() if ".tmp-" in p.name]


# -- what killed builds leave behind ---------------------------------------------------------------------

def test_a_killed_buffer_build_is_cleaned_up_unless_it_is_still_running(root):
    from torchrl_bies.data import load_offline_data

    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    folder = root / "buffers" / "generated"
    name = data.dataset_id.replace("/", "__")
    dead, running = folder / f"{name}.tmp-0123abcd", folder / "other-v0.tmp-4567ef01"
    for d in (dead, running):
        (d / "rows").mkdir(parents=True)
        (d / "rows" / "observation.memmap").write_bytes(b"\0" * 4096)
    with open(folder / "other-v0.lock", "a") as fh:  # its builder still holds the build lock
        fcntl.flock(fh, fcntl.LOCK_EX)
        load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    assert not dead.exists() and running.exists()


def test_a_killed_smdp_training_leaves_no_partial_temporary(root):
    from torchrl_bies.data import load_offline_data
    from torchrl_bies.models import EnsembleConfig, TrainConfig, fit_or_load_ensemble
    from torchrl_bies.models.cache import ensemble_cache_path

    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    tiny = EnsembleConfig(num_members=2, num_elites=1, hidden=(8,), weight_decay=(0.0, 0.0))
    path = ensemble_cache_path(data, tiny, TrainConfig(max_epochs=1), root)
    debris = path.with_name(f"partial.pt.tmp-{os.getpid()}-0a1b2c3d")  # a live pid: only the lock tells
    debris.parent.mkdir(parents=True)
    debris.write_bytes(b"\0" * 1024)
    fit_or_load_ensemble(data, TrainConfig(max_epochs=1), tiny, root=root, progress=False)
    assert not debris.exists() and path.is_file()
