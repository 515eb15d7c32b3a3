"""BiES policies: MLP on normalised states, its population view, behaviour cloning."""
from torchrl_bies.policies.bc import BCConfig, behavior_cloning
from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation

__all__ = ["MLPPolicy", "PolicyPopulation", "behavior_cloning", "BCConfig"]
