"""The S-MDP's dynamics: the vectorised Gaussian ensemble, its trainer, termination functions."""
from torchrl_bies.models.cache import fit_or_load_ensemble, load_ensemble, save_ensemble
from torchrl_bies.models.ensemble import EnsembleConfig, EnsembleLinear, GaussianEnsemble
from torchrl_bies.models.termination import TERMINATION_FNS, get_termination_fn
from torchrl_bies.models.trainer import TrainConfig, TrainReport, fit_ensemble

__all__ = ["GaussianEnsemble", "EnsembleLinear", "EnsembleConfig", "TrainConfig", "TrainReport",
           "fit_ensemble", "fit_or_load_ensemble", "load_ensemble", "save_ensemble",
           "get_termination_fn", "TERMINATION_FNS"]
