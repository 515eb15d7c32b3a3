"""MOPO's own budget, as the code states it, is the one its paper preset runs."""
from omegaconf import OmegaConf

from torchrl_bies.config import CONFIG_DIR
from torchrl_bies.trainers.mopo import MOPO_OWN_BUDGET


def test_mopo_own_budget_is_the_paper_presets():
    preset = OmegaConf.load(CONFIG_DIR / "mopo_preset" / "paper.yaml").mopo
    default = OmegaConf.load(CONFIG_DIR / "mopo.yaml").mopo
    assert {"epochs": preset.epochs, "steps_per_epoch": preset.get("steps_per_epoch", default.steps_per_epoch),
            "rollout_batch": preset.rollout_batch} == MOPO_OWN_BUDGET
