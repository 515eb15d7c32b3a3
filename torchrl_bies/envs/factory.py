"""``make_smdp_env``: an :class:`SMDPEnv` for a dataset and its trained ensemble. (The S-MDP an experiment's
run searches in, from names in one call, is :func:`torchrl_bies.make_smdp_env`, :mod:`torchrl_bies.experiment`.)

Example:
    >>> env = make_smdp_env(model, data, batch_size=[64])  # doctest: +SKIP
"""
from __future__ import annotations

from torchrl_bies.data.offline import OfflineData
from torchrl_bies.tasks import EPISODE_STEPS, action_bounds
from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import get_termination_fn

__all__ = ["make_smdp_env"]


def make_smdp_env(model: GaussianEnsemble, data: OfflineData, *, batch_size=None, device="cpu",
                  next_state: str = "sample", penalty: bool = True, seed: int | None = None,
                  init_states=None, uncertainty_members: str = "all", max_steps: int | None = EPISODE_STEPS
                  ) -> SMDPEnv:
    """The S-MDP of ``data``'s task: the task's termination and action bounds, start states from the dataset,
    and the task's time limit.

    ``init_states`` defaults to ρ₀ (the dataset's episode starts); MOPO-style branched rollouts pass every
    dataset state instead (``data.data["observation"]``). ``max_steps`` defaults to the tasks' episode
    length (1000, Gymnasium's ``TimeLimit`` for the MuJoCo v5 tasks), so a collector's episodes end as they
    do in the real env; ``None`` never truncates. It writes ``"step_count"``: do not add TorchRL's
    ``StepCounter`` on top (pass ``max_steps`` instead).

    >>> make_smdp_env("hopper", "medium")
    Traceback (most recent call last):
    TypeError: torchrl_bies.envs.make_smdp_env(model, data) takes a GaussianEnsemble and its OfflineData; the S-MDP of an experiment's run from names is torchrl_bies.make_smdp_env('hopper', 'medium', seed=k)
    """
    if isinstance(model, str):
        raise TypeError("torchrl_bies.envs.make_smdp_env(model, data) takes a GaussianEnsemble and its OfflineData; "
                        f"the S-MDP of an experiment's run from names is torchrl_bies.make_smdp_env({model!r}, "
                        f"{data!r}, seed=k)")
    low, high = action_bounds(data.env)
    init = data.stats.init_states if init_states is None else init_states
    return SMDPEnv(model.to(device), init, get_termination_fn(data.env), low, high,
                   next_state=next_state, penalty=penalty, device=device, batch_size=batch_size, seed=seed,
                   uncertainty_members=uncertainty_members, max_steps=max_steps)
