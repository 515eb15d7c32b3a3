"""TorchRL environments: the learned S-MDP."""
from torchrl_bies.envs.smdp import SMDPEnv, SMDPWorldModel
from torchrl_bies.envs.factory import make_smdp_env
from torchrl_bies.envs.transforms import PenalizedReward

__all__ = ["SMDPEnv", "SMDPWorldModel", "make_smdp_env", "PenalizedReward"]
