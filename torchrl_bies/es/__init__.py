"""Evolution strategies on the S-MDP: BiES (ask/tell), COMO-CMA-ES, and the population problem."""
from torchrl_bies.es.como import ComoCMAES, ComoConfig
from torchrl_bies.es.core import (BiES, BiESConfig, elite_gradient, elite_indices, elite_statistics, mgda_alpha,
                                   objective_gradient)
from torchrl_bies.es.problem import SMDPProblem
from torchrl_bies.es.searcher import Searcher

__all__ = ["BiES", "BiESConfig", "ComoCMAES", "ComoConfig", "SMDPProblem", "Searcher", "mgda_alpha", "elite_gradient",
           "elite_statistics", "objective_gradient",
           "elite_indices"]
