"""TorchRL transforms for the S-MDP.

``PenalizedReward`` turns ``SMDPEnv``'s reward into MOPO's ``r̂ − λ u`` (λ = 0 is
MBPO), so any TorchRL agent trains on the penalised S-MDP unchanged.

Example:
    >>> from torchrl.envs import TransformedEnv
    >>> env = TransformedEnv(smdp_env, PenalizedReward(penalty=5.0))  # doctest: +SKIP
"""
from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

__all__ = ["PenalizedReward"]


class PenalizedReward(Transform):
    """``("next", reward) <- reward − penalty · ("next", u)``: a penalty that never raises the reward.

    MOPO's penalty is ``u = max_i ||σ_i||₂ ≥ 0`` (the default ``u_key="u"``). The disagreement ``q`` is ≤ 0
    (minus the members' spread), so penalising it is ``reward + λ q``: pass ``u_key="q"`` with
    ``penalty=-λ``. A step whose ``penalty · u`` is negative (it would reward the uncertainty, e.g.
    ``u_key="q"`` with a positive penalty) raises ``ValueError``.

    Args:
        penalty: λ.
        reward_key: the reward entry (default ``"reward"``).
        u_key: the penalty entry emitted by :class:`~torchrl_bies.envs.SMDPEnv` (default ``"u"``).
    """

    def __init__(self, penalty: float, reward_key: str = "reward", u_key: str = "u"):
        super().__init__(in_keys=[reward_key, u_key], out_keys=[reward_key])
        self.penalty, self.reward_key, self.u_key = float(penalty), reward_key, u_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        u = next_tensordict.get(self.u_key, None)
        if u is None:
            raise KeyError(f"PenalizedReward needs the penalty {self.u_key!r} from the env, which does not emit it: "
                           f"build the S-MDP with penalty=True (SMDPEnv(..., penalty=True), make_smdp_env's default), "
                           f"or pass u_key= the env's penalty key")
        term = self.penalty * u
        if (term < 0).any():
            raise ValueError(f"PenalizedReward(penalty={self.penalty:g}, u_key={self.u_key!r}) would raise the reward: "
                             f"penalty · {self.u_key} is negative (min {float(term.min()):.3g}). MOPO's penalty is "
                             f"u ≥ 0 (u_key='u'); the disagreement q is ≤ 0, so penalise it with u_key='q', "
                             f"penalty=-λ")
        next_tensordict.set(self.reward_key, next_tensordict.get(self.reward_key) - term)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset
