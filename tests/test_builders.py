"""Config factories: every algo config builds its searcher; unknown choices name the valid ones."""
import pytest
import torch
from omegaconf import OmegaConf

from torchrl_bies.config import CONFIG_DIR
from torchrl_bies.es.from_config import make_searcher


def test_unknown_choices():
    with pytest.raises(ValueError, match="valid choices: bies, como_cma_es"):
        make_searcher(OmegaConf.create({"searcher": "nes"}), torch.zeros(3), 0)


ALGOS = sorted(p.stem for p in (CONFIG_DIR / "algo").glob("*.yaml"))


@pytest.mark.parametrize("algo", ALGOS)
def test_every_algo_config_composes_and_builds_its_searcher(algo):
    """Each ``torchrl_bies/conf/algo/*.yaml`` composes under ``torchrl_bies/conf/config.yaml``, is named after its file, and its
    searcher is built and asked for one population."""
    import torch
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"algo={algo}"])
    assert cfg.algo.name == algo
    searcher = make_searcher(cfg.algo, torch.zeros(10), seed=0)
    assert searcher.ask().shape[-1] == 10


def test_the_parts_of_a_method_are_groups_a_user_swaps():
    """``algo/bc=none`` is Table 4's ablation as a swap: the same config as ``algo=bies_no_bc`` but the name;
    a choice that does not exist is refused naming the valid ones."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import MissingConfigException

    conf = str(CONFIG_DIR)
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        swapped = compose("config", overrides=["algo=bies", "algo/bc=none"])
        ablation = compose("config", overrides=["algo=bies_no_bc"])
        assert swapped.algo.bc.enabled is False
        from torchrl_bies.run_identity import method_name

        assert method_name(swapped.algo) == method_name(ablation.algo) == "bies_no_bc"  # grouped as the ablation
        from torchrl_bies.run_identity import group_config_key

        assert group_config_key(swapped) == group_config_key(ablation)  # one column of the tables, not two
        assert group_config_key(compose("config", overrides=["algo=bies"])) != group_config_key(ablation)
        swapped.algo.name = ablation.algo.name
        assert swapped == ablation
        with pytest.raises(MissingConfigException, match="Available options in 'algo/bc'"):
            compose("config", overrides=["algo/bc=maybe"])
    from torchrl_bies.builders import make_bc_config, make_evaluator

    assert make_bc_config(ablation.algo.bc, seed=3).seed == 3 and make_bc_config(ablation.algo.bc, 3).steps == 20000
    assert callable(make_evaluator(ablation.algo.eval, "hopper", seed=10_003))


def test_the_ablations_of_the_default_differ_from_it_in_their_one_part():
    """``bies_no_bc`` and ``bies_fixed_alpha`` ablate the default ``bies`` (not the literal reading): each
    differs from it only in its name and the part it removes."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    conf = str(CONFIG_DIR)
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        default = OmegaConf.to_container(compose("config", overrides=["algo=bies"]).algo)
        for name, part in (("bies_no_bc", {"bc": {**default["bc"], "enabled": False}}),
                           ("bies_fixed_alpha", {"alpha": 0.5})):
            ablation = OmegaConf.to_container(compose("config", overrides=[f"algo={name}"]).algo)
            assert ablation == {**default, "name": name, **part}, name


def test_the_study_configurations_do_not_follow_the_default(tmp_path):
    """The trade-off study's variants, its ES w/p baselines and the first edition's default (``bies_mgda``) resolve
    the same whatever ``algo=bies`` is: adopting the study's winner as the default changes none of them, while the
    ablations of the default (``bies_no_bc``, ``bies_fixed_alpha``, ``bies_k500``) follow it."""
    import shutil

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from torchrl_bies.evaluation.tradeoff import ADAM_BASELINE, SGD_BASELINE

    variants = sorted(p.stem for p in (CONFIG_DIR / "algo").glob("bies_*_*.yaml")  # the study's: bies_<rule>_<opt>…
                      if p.stem.split("_")[1] in ("smf", "con", "cagrad"))
    assert len(variants) == 13, variants  # round 1's ten, round 2's three (bies_con_sgd_{med,d3,med_d3})

    other = tmp_path / "conf"
    shutil.copytree(CONFIG_DIR, other)
    (other / "algo" / "bies.yaml").write_text("defaults:\n  - bies_paper\n  - _self_\nname: bies\nlr: 0.123\n")

    def resolve(conf, names):
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            return {n: OmegaConf.to_container(compose("config", overrides=[f"algo={n}"]).algo) for n in names}

    fixed = [*variants, SGD_BASELINE, ADAM_BASELINE, "bies_mgda", "bies_paper", "bies_l2_alive"]
    assert resolve(CONFIG_DIR, fixed) == resolve(other, fixed)
    following = ["bies_no_bc", "bies_fixed_alpha", "bies_k500"]
    assert all(cfg["lr"] == 0.123 for cfg in resolve(other, following).values())


def test_the_default_is_the_trade_off_study_s_winner():
    """Issue #50: ``algo=bies`` is, but for its name, the configuration that ``docs/tradeoff.md`` (written by
    ``scripts/tradeoff_study.py`` from the archived runs) names as rule 3's winner, and ES w/p in its optimiser family
    is the one the study compared it with."""
    import re
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from torchrl_bies.evaluation.tradeoff import same_family_baseline

    report = (Path(__file__).resolve().parents[1] / "docs" / "tradeoff.md").read_text()
    winner = re.search(r"\*\*Winner \(rule 3\): `(\w+)`\.\*\*", report).group(1)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        default, study = (OmegaConf.to_container(compose("config", overrides=[f"algo={n}"]).algo)
                          for n in ("bies", winner))
    assert default == {**study, "name": "bies"}, winner
    assert same_family_baseline(default, "bies") == "es_wp_sgd_decay" and default["weighting"] == "constrained"


def test_es_wp_sgd_is_es_wp_stepped_like_the_first_edition_s_default():
    """The optimiser ablation (docs/results_preamble.md): ``es_wp``'s config with the first edition's default's
    (``bies_mgda``) optimiser, lr and gradient scaling, nothing else."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        algo = {n: OmegaConf.to_container(compose("config", overrides=[f"algo={n}"]).algo)
                for n in ("bies_mgda", "es_wp", "es_wp_sgd")}
    stepping = {k: algo["bies_mgda"][k] for k in ("optimizer", "lr", "grad_normalization")}
    assert stepping == {"optimizer": "sgd", "lr": 0.01, "grad_normalization": "ars"}
    assert algo["es_wp_sgd"] == {**algo["es_wp"], "name": "es_wp_sgd", **stepping}


def test_the_default_s_mdp_budget_is_gradient_steps_so_small_datasets_stop_by_early_stopping():
    """Issue #9, item 2, with round 3 of docs/smdp_budget.md: the default (S20) trains 1M rows (medium) 20 epochs,
    3M rows (mixed) about the same gradient steps, and medium-replay's 60k rows are not cut by an epoch cap;
    ``model=reference`` trains the 40 epochs of 1M rows it always did (the same cached S-MDPs)."""
    from hydra import compose, initialize_config_dir

    from torchrl_bies.builders import ensemble_configs

    for name, budget, medium, mixed in (("default", 77_740, 20, 6), ("reference", 155_480, 40, 13)):
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            model = compose("config", overrides=[f"model={name}"]).model
        assert model.train.max_gradient_steps == budget
        _, train = ensemble_configs(model, 0, "generated")
        epochs = {n: train.epoch_budget(n).max_epochs for n in (60_000, 1_000_000, 3_000_000)}
        assert (epochs[1_000_000], epochs[3_000_000]) == (medium, mixed), name
        assert epochs[60_000] * -(-train.split(60_000)[0] // train.batch_size) > 0.99 * budget

def test_model_reference_is_the_recipe_before_s20_under_the_same_cache_keys():
    """Every S-MDP trained before round 3 adopted S20 loads with ``model=reference``: its configs are the old
    default's, field for field (the cache key hashes them)."""
    from hydra import compose, initialize_config_dir

    from torchrl_bies.builders import ensemble_configs

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        reference = compose("config", overrides=["model=reference"]).model
        old = compose("config", overrides=["model.train.max_gradient_steps=155480"]).model
        default = compose("config").model
    assert ensemble_configs(reference, 0) == ensemble_configs(old, 0)
    assert ensemble_configs(default, 0) != ensemble_configs(reference, 0)
    assert OmegaConf.to_container(reference.ensemble) == OmegaConf.to_container(default.ensemble)
