"""Model-free agents used by baselines and by the behaviour learner (TorchRL SAC)."""
from torchrl_bies.agents.sac import DeterministicPolicy, SACAgent, make_qvalue

__all__ = ["SACAgent", "make_qvalue", "DeterministicPolicy"]
