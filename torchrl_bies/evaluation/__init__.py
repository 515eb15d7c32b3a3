"""Real-environment evaluation, plots and results tables."""
from torchrl_bies.evaluation.real_env import evaluate_policy

__all__ = ["evaluate_policy"]
