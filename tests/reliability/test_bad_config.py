"""Every bad config value is refused when the run starts, in one line naming the key and the range (issue #10)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_bies.validation import ConfigError, validate_run_config

REPO = Path(__file__).resolve().parents[2]

BAD = [
    ("algo.horizon=0", "algo.horizon=0: must be a positive integer"),
    ("algo.horizon=-5", "algo.horizon=-5: must be a positive integer"),
    ("algo.num_starts=0", "algo.num_starts=0: must be a positive integer"),
    ("algo.eval.episodes=0", "algo.eval.episodes=0: must be a positive integer"),
    ("algo.eval.every=0", "algo.eval.every=0: must be a positive integer"),
    ("algo.sigma=0", "algo.sigma=0: must be > 0"),
    ("algo.sigma=-0.1", "algo.sigma=-0.1: must be > 0"),
    ("algo.lr=0", "algo.lr=0: must be > 0"),
    ("seed=-1", "seed=-1: must be a non-negative integer"),
    ("seed=1.5", "seed=1.5: must be a non-negative integer"),
    ("algo.num_elites=40", "algo.num_elites=40: must be ≤ algo.num_pairs=32"),
    ("algo.alpha=1.5", "algo.alpha=1.5: must be null (MGDA) or in [0, 1]"),
    ("threads=0", "threads=0: must be 'auto' or a positive integer"),
    ("data.path=/tmp/x.hdf5", "data.path='/tmp/x.hdf5' is read only with data.source=d4rl"),
    ("model.ensemble.num_members=1", "model.ensemble.num_members=1: must be an integer ≥ 2"),
]


def _cfg(*overrides, algo="bies"):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return compose("config", overrides=[f"algo={algo}", *overrides])


@pytest.mark.parametrize("override,message", BAD)
def test_bad_value_gives_one_line(override, message):
    with pytest.raises(ConfigError) as err:
        validate_run_config(_cfg(override))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize("override,message", [("algo.como.popsize=1", "algo.como.popsize=1: must be null or an "
                                                                   "integer ≥ 2"),
                                              ("algo.como.sigma0=0", "algo.como.sigma0=0: must be > 0")])
def test_bad_como_value(override, message):
    with pytest.raises(ConfigError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        validate_run_config(_cfg(override, algo="como_cma_es"))


@pytest.mark.parametrize("algo", ["bies", "bies_paper", "es_wp", "es_wp_sgd", "bies_l2_alive", "como_cma_es",
                                  "bc", "bies_no_bc"])
def test_shipped_configs_are_valid(algo):
    validate_run_config(_cfg(algo=algo))
    validate_run_config(_cfg("+experiment=quick", algo=algo))


def test_script_refuses_before_any_work(tmp_path):
    """No dataset is generated, no S-MDP trained: the error comes first, with a non-zero exit."""
    env = {**os.environ, "TORCHRL_BIES_DATA": str(tmp_path / "root"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "bies.py"), "algo.sigma=0",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1] == "error: algo.sigma=0: must be > 0"
    assert not (tmp_path / "root").exists()


@pytest.mark.parametrize("override,message", [("probe.k=0", "probe.k=0: must be a positive integer"),
                                              ("probe.steps=[]", "probe.steps=[]: must be a non-empty list"),
                                              ("probe.steps=[0,-1]", "probe.steps=[0, -1]: must be a non-empty list")])
def test_bad_probe_value(override, message):
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("probe_clone", overrides=[override])
    with pytest.raises(ConfigError) as err:
        validate_run_config(cfg)
    assert str(err.value).startswith(message)


def test_shipped_probe_config_is_valid():
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        validate_run_config(compose("probe_clone"))
