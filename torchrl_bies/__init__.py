"""torchrl_bies: BiES (bi-objective evolution strategy for model-based offline RL) on TorchRL."""
from torchrl_bies import mkl_dispatch

mkl_dispatch.enable()  # before torch is imported (below): on an AMD CPU, MKL's Intel path
from torchrl_bies.data import OfflineData, load_offline_data
from torchrl_bies.envs import PenalizedReward, SMDPEnv
from torchrl_bies.experiment import make_smdp_env
from torchrl_bies.models import GaussianEnsemble

__version__ = "0.1.0"
__all__ = ["load_offline_data", "OfflineData", "SMDPEnv", "make_smdp_env", "PenalizedReward", "GaussianEnsemble"]
