"""The task registry now lives in :mod:`torchrl_bies.tasks` (a ground-floor module every package may
import); this name stays for existing imports."""
from torchrl_bies.tasks import (BASE_LEVELS, COMPOSITE_LEVELS, D4RL_REF_SCORES, DIMS, ENVS, LEVELS, action_bounds,
                                check_dims, check_env, check_level, gym_id, normalized_score)

__all__ = ["BASE_LEVELS", "COMPOSITE_LEVELS", "D4RL_REF_SCORES", "DIMS", "ENVS", "LEVELS", "action_bounds",
           "check_dims", "check_env", "check_level", "gym_id", "normalized_score"]
