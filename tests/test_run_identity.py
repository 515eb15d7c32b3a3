"""A run's identity: its resume key keeps the runs of before an option, the config entries that change no
result are one list, and the configs' sweep directories drop none that changes a result."""
import pytest
from omegaconf import OmegaConf

from torchrl_bies.config import CONFIG_DIR
from torchrl_bies.run_identity import (GROUP_IGNORED, RESULT_NEUTRAL, RESUMABLE_CHANGES, RUN_DIR_IGNORED,
                                       run_config_key, run_tag)


def test_a_run_from_before_holdout_unit_keeps_its_resume_key():
    """Generated data resolves ``holdout_unit: auto`` to ``rows``, which leaves the run key as it was, so runs
    checkpointed before the option existed still resume; Minari data (episodes) gets another key."""
    old = OmegaConf.create({"seed": 0, "data": {"source": "generated"}, "model": {"train": {"lr": 1e-3}}})
    new = OmegaConf.merge(old, {"model": {"train": {"holdout_unit": "auto"}}})
    assert run_config_key(new) == run_config_key(old)
    minari = OmegaConf.merge(new, {"data": {"source": "minari"}})
    assert run_config_key(minari) != run_config_key(OmegaConf.merge(old, {"data": {"source": "minari"}}))


def test_a_run_from_before_the_lr_schedule_and_fused_adam_keeps_its_resume_key():
    """The default config's new training options sit at their original values, so a run checkpointed before
    they existed resumes; a cosine schedule is another run."""
    old = OmegaConf.create({"seed": 0, "data": {"source": "generated"}, "model": {"train": {"lr": 1e-3}}})
    new = OmegaConf.merge(old, {"model": {"train": {"lr_schedule": "constant", "lr_min": 0.0, "fused_adam": False}}})
    assert run_config_key(new) == run_config_key(old)
    cosine = OmegaConf.merge(new, {"model": {"train": {"lr_schedule": "cosine"}}})
    assert run_config_key(cosine) != run_config_key(old)


def test_the_ignore_lists_derive_from_the_one_list_of_entries_that_change_no_result():
    """A resumption may change what changes no result and the budget; the directory's tag ignores those and
    Hydra's own options; a group those and the seed and task."""
    assert set(RESUMABLE_CHANGES) == set(RESULT_NEUTRAL) | {"algo.iterations", "mopo.epochs"}
    assert set(RUN_DIR_IGNORED) == set(RESUMABLE_CHANGES) | {"hydra"}
    assert set(GROUP_IGNORED) == set(RESULT_NEUTRAL) | {"seed", "env", "data.level", "model.cache"}


@pytest.mark.parametrize("config", sorted(p.name for p in CONFIG_DIR.glob("*.yaml")))
def test_a_config_s_override_dirname_drops_only_entries_that_change_no_result(config):
    """``exclude_keys`` leaves an override out of ``hydra:job.override_dirname``, which is ``run_tag``'s input:
    one that changed results would put two runs in one directory. It may drop fewer (a sweep's jobs that
    differ by ``logger`` keep a subdirectory each), never another."""
    cfg = OmegaConf.load(CONFIG_DIR / config)
    excluded = OmegaConf.select(cfg, "hydra.job.config.override_dirname.exclude_keys", default=[]) or []
    for key in excluded:
        assert any(key == k or key.startswith(k + ".") for k in RUN_DIR_IGNORED), (config, key)
        assert run_tag(f"{key}=1") == "", (config, key)


def test_importing_the_package_registers_no_resolver_until_a_script_asks():
    """No import side effect: the scripts call ``register_resolvers()`` themselves, before ``@hydra.main``."""
    import subprocess
    import sys

    code = """
from omegaconf import OmegaConf
import torchrl_bies, torchrl_bies.builders, torchrl_bies.run_identity as r
assert not OmegaConf.has_resolver("run_tag")
r.register_resolvers(); r.register_resolvers()  # idempotent
assert OmegaConf.create({"d": "${run_tag:'model=tiny'}"}).d == r.run_tag("model=tiny") != ""
"""
    subprocess.run([sys.executable, "-c", code], check=True)
