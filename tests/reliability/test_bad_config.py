"""Every bad config value is refused when the run starts, in one line naming the key and the range (issue #10)."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from torchrl_bies.validation import ConfigError, validate_run_config
from torchrl_bies.config import CONFIG_DIR

REPO = Path(__file__).resolve().parents[2]

BAD = [
    ("algo.horizon=0", "algo.horizon=0: must be a positive integer"),
    ("algo.horizon=-5", "algo.horizon=-5: must be a positive integer"),
    ("algo.num_starts=0", "algo.num_starts=0: must be a positive integer"),
    ("algo.eval.episodes=0", "algo.eval.episodes=0: must be a positive integer"),
    ("algo.eval.every=0", "algo.eval.every=0: must be a positive integer"),
    ("algo.sigma=0", "algo.sigma=0: must be in [1e-06, 1000]"),
    ("algo.sigma=-0.1", "algo.sigma=-0.1: must be in [1e-06, 1000]"),
    ("algo.lr=0", "algo.lr=0: must be in (0, 1000]"),
    # issue 46, item 15: choices and float32 ranges refused before any data or S-MDP work
    ("algo.lr=1e300", "algo.lr=1e+300: must be in (0, 1000]"),
    ("algo.sigma=1e-30", "algo.sigma=1e-30: must be in [1e-06, 1000] (θ is float32"),
    ("algo.penalty_lambda=1e300", "algo.penalty_lambda=1e+300: must be in [0, 1e+06]"),
    ("model.train.lr=1e6", "model.train.lr=1000000.0: must be in (0, 1]"),
    ("algo.optimizer=adamw", "algo.optimizer='adamw': must be one of adam, sgd"),
    ("algo.grad_normalization=arss", "algo.grad_normalization='arss': must be one of"),
    ("algo.q_average=alve", "algo.q_average='alve': must be one of horizon, alive"),
    ("model.next_state=mean2", "model.next_state='mean2': must be one of sample, mean"),
    ("data.nonfinite=keep", "data.nonfinite='keep': must be one of raise, drop"),
    ("algo.policy.activation=gelu", "algo.policy.activation='gelu': must be one of tanh, relu, silu"),
    ("device=tpu", "device='tpu': must be cpu, cuda or cuda:<index>"),
    ("model.ensemble.weight_decay=[0.0]", "model.ensemble.weight_decay=[0.0]: needs one entry per layer"),
    ("seed=-1", "seed=-1: must be a non-negative integer"),
    ("seed=1.5", "seed=1.5: must be a non-negative integer"),
    ("algo.num_elites=40", "algo.num_elites=40: must be ≤ algo.num_pairs=32"),
    ("algo.alpha=1.5", "algo.alpha=1.5: must be null (the weighting's own) or in [0, 1]"),
    ("threads=0", "threads=0: must be 'auto' or a positive integer"),
    ("data.path=/tmp/x.hdf5", "data.path='/tmp/x.hdf5' is read only with data.source=d4rl"),
    ("model.ensemble.num_members=1", "model.ensemble.num_members=1: must be an integer ≥ 2"),
    ("model.snapshots=[0]", "model.snapshots=[0]: must be a list of positive integers"),
    ("model.snapshots=[77740]", "model.snapshots=[77740]: each budget must be below "
                                "model.train.max_gradient_steps=77740"),
]


def _cfg(*overrides, algo="bies"):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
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
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "bies.py"), "model.next_state=mean2",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)  # refused before any work; start-up alone takes minutes when loaded
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines()[-1] == "error: model.next_state='mean2': must be one of sample, mean"
    assert not (tmp_path / "root").exists()


@pytest.mark.parametrize("override,message", [("probe.k=0", "probe.k=0: must be a positive integer"),
                                              ("probe.steps=[]", "probe.steps=[]: must be a non-empty list"),
                                              ("probe.steps=[0,-1]", "probe.steps=[0, -1]: must be a non-empty list")])
def test_bad_probe_value(override, message):
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("probe_clone", overrides=[override])
    with pytest.raises(ConfigError) as err:
        validate_run_config(cfg)
    assert str(err.value).startswith(message)


def test_shipped_probe_config_is_valid():
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        validate_run_config(compose("probe_clone"))


def test_cuda_without_cuda_is_refused_first(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match="^device=cuda: torch sees no CUDA device on this machine: use device=cpu$"):
        validate_run_config(_cfg("device=cuda"))


#: config entries no rule checks, and why: names, free text, tables read by key
UNCHECKED = {"algo.name", "logger.project", "data.dataset_id", "data.path"}


@pytest.mark.parametrize("name,overrides", [("config", ["algo=bies"]), ("config", ["algo=como_cma_es"]),
                                            ("config", ["algo=es_wp", "logger=wandb"]), ("mopo", [])])
def test_every_config_entry_has_a_rule(name, overrides):
    """Checked first means all of it: a new key needs a rule (or a reason to be in UNCHECKED)."""
    from omegaconf import OmegaConf

    from torchrl_bies.validation import RULES

    def leaves(node, prefix=""):
        for k, v in node.items():
            yield from leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"]

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose(name, overrides=overrides), resolve=True)
    missing = [k for k in leaves(cfg) if k not in RULES and k not in UNCHECKED and not k.startswith("per_task.")]
    assert not missing, missing


def test_choices_match_the_modules_that_read_them():
    """validation.py sits below every package, so it spells the choices out; they must not drift."""
    from torchrl_bies.data.offline import ACTIONS_OUT_OF_BOUNDS, NONFINITE, SOURCES
    from torchrl_bies.envs.smdp import MEMBER_SETS, NEXT_STATE_MODES
    from torchrl_bies.es.como import SELECTION_RULES
    from torchrl_bies.es.problem import ROLLOUT_MODES
    from torchrl_bies.models.trainer import LR_SCHEDULES, MATMUL_DTYPES, STEPS
    from torchrl_bies.policies.mlp import _ACTIVATIONS
    from torchrl_bies.tasks import ENVS, LEVELS
    from torchrl_bies.validation import RULES

    expected = {"env.name": ENVS, "data.level": LEVELS, "data.source": SOURCES, "data.nonfinite": NONFINITE,
                "data.actions_out_of_bounds": ACTIONS_OUT_OF_BOUNDS, "model.next_state": NEXT_STATE_MODES,
                "model.uncertainty_members": MEMBER_SETS, "algo.como.select": SELECTION_RULES,
                "algo.rollout": ROLLOUT_MODES, "model.train.lr_schedule": LR_SCHEDULES,
                "model.train.step": STEPS, "model.train.matmul_dtype": MATMUL_DTYPES,
                "algo.policy.activation": _ACTIVATIONS}
    for key, choices in expected.items():
        check, _ = RULES[key]
        assert all(check(c) for c in choices) and not check("not-a-choice"), key
        assert RULES[key][1] == "must be one of " + ", ".join(choices), key


def test_bfloat16_matmuls_need_the_fused_step():
    with pytest.raises(ConfigError, match=r"^model.train.matmul_dtype=bfloat16: needs model.train.step=fused"):
        validate_run_config(_cfg("model.train.matmul_dtype=bfloat16"))
    validate_run_config(_cfg("model.train.matmul_dtype=bfloat16", "model.train.step=fused"))


def test_snapshots_need_a_constant_rate_and_are_result_neutral():
    """Snapshots of shorter budgets are refused where a longer run's first epochs are not the shorter run, and
    change nothing about the run itself (its key, so its directory and group, stay the same)."""
    from torchrl_bies.run_identity import run_config_key

    with pytest.raises(ConfigError, match=r"^model.snapshots=\[40000\]: needs model.train.lr_schedule=constant"):
        validate_run_config(_cfg("model.snapshots=[40000]", "model.train.lr_schedule=cosine"))
    validate_run_config(_cfg("model.snapshots=[38870]"))  # S10 inside the default S20
    validate_run_config(_cfg("model=reference", "model.snapshots=[38870,77740]"))  # as the v1 sweep trains them
    assert run_config_key(_cfg("model.snapshots=[38870]")) == run_config_key(_cfg())
