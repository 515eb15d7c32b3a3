"""TorchRL transforms for the S-MDP.

``PenalizedReward`` turns ``SMDPEnv``'s reward into MOPO's ``r̂ − λ u`` (λ = 0 is
MBPO), so any TorchRL agent trains on the penalised S-MDP unchanged; in a replay
buffer it penalises stored transitions the same way.

Example:
    >>> from torchrl.envs import TransformedEnv
    >>> env = TransformedEnv(smdp_env, PenalizedReward(penalty=5.0))  # doctest: +SKIP
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

__all__ = ["PenalizedReward"]


class PenalizedReward(Transform):
    """``reward <- reward − penalty · u``: a penalty that never raises the reward, and never a non-finite reward.

    MOPO's penalty is ``u = max_i ||σ_i||₂ ≥ 0`` (the default ``u_key="u"``). The disagreement ``q`` is ≤ 0
    (minus the members' spread), so penalising it is ``reward + λ q``: pass ``u_key="q"`` with
    ``penalty=-λ``. A step whose ``penalty · u`` is negative (it would reward the uncertainty, e.g.
    ``u_key="q"`` with a positive penalty) raises ``ValueError``.

    A row the S-MDP could not predict (a non-finite prediction: :class:`~torchrl_bies.envs.SMDPEnv`
    terminates it and marks it ``q = −inf``, with ``r̂ = u = 0``) gets ``diverged_reward`` instead of
    ``r̂ − penalty · u``, which would be ``−inf`` or ``NaN`` for a penalty on ``q``. Its termination already
    ends the trajectory there; set ``diverged_reward`` below the task's lowest per-step reward to penalise
    it as well. A row counts as diverged where ``u_key``'s or ``q_key``'s entry is not finite.

    On an env (``TransformedEnv(env, PenalizedReward(λ))``) the keys are those of a step's ``"next"``
    entries. On stored transitions (a replay buffer's ``transform=``, or ``transform(tensordict)``) give
    them as they are stored: ``reward_key=("next", "reward")``, ``u_key=("next", "u")``,
    ``q_key=("next", "q")``.

    Args:
        penalty: λ.
        reward_key: the reward entry (default ``"reward"``).
        u_key: the penalty entry emitted by :class:`~torchrl_bies.envs.SMDPEnv` (default ``"u"``).
        diverged_reward: the reward of a diverged row (default ``0.0``, the env's ``r̂`` there).
        q_key: the env's disagreement entry, read only to find diverged rows (default ``"q"``; skipped when
            absent).

    Example:
        >>> from tensordict import TensorDict
        >>> rows = TensorDict({"next": {"reward": torch.tensor([[1.0], [0.0]]), "u": torch.tensor([[0.5], [0.0]]),
        ...                             "q": torch.tensor([[-0.2], [-float("inf")]])}}, [2])
        >>> t = PenalizedReward(-2.0, reward_key=("next", "reward"), u_key=("next", "q"), q_key=("next", "q"),
        ...                     diverged_reward=-10.0)
        >>> t(rows)["next", "reward"].squeeze(-1).tolist()  # 1 + 2·(−0.2); the diverged row
        [0.6000000238418579, -10.0]
    """

    def __init__(self, penalty: float, reward_key: NestedKey = "reward", u_key: NestedKey = "u",
                 diverged_reward: float = 0.0, q_key: NestedKey = "q"):
        super().__init__(in_keys=[reward_key, u_key], out_keys=[reward_key])
        self.penalty, self.reward_key, self.u_key, self.q_key = float(penalty), reward_key, u_key, q_key
        self.diverged_reward = float(diverged_reward)
        if not torch.isfinite(torch.tensor([self.penalty, self.diverged_reward])).all():
            raise ValueError(f"penalty and diverged_reward must be finite, got {penalty!r} and {diverged_reward!r}")

    def _call(self, tensordict: TensorDictBase) -> TensorDictBase:
        u, reward = tensordict.get(self.u_key, None), tensordict.get(self.reward_key, None)
        if reward is None:
            raise KeyError(f"PenalizedReward needs the reward {self.reward_key!r}, which is not in the tensordict; on "
                           f"stored transitions give nested keys: reward_key=('next', 'reward'), u_key=('next', 'u'), "
                           f"q_key=('next', 'q')")
        if u is None:
            raise KeyError(f"PenalizedReward needs the penalty {self.u_key!r}, which is not in the tensordict: build "
                           f"the S-MDP with penalty=True (SMDPEnv(..., penalty=True), make_smdp_env's default), pass "
                           f"u_key= the env's penalty key, or, on stored transitions, nested keys such as "
                           f"u_key=('next', 'u')")
        diverged = ~torch.isfinite(u)
        q = tensordict.get(self.q_key, None) if self.q_key != self.u_key else None
        if q is not None:
            diverged = diverged | ~torch.isfinite(q)
        term = self.penalty * u.masked_fill(diverged, 0.0)
        if (term < 0).any():
            raise ValueError(f"PenalizedReward(penalty={self.penalty:g}, u_key={self.u_key!r}) would raise the reward: "
                             f"penalty · {self.u_key} is negative (min {float(term.min()):.3g}). MOPO's penalty is "
                             f"u ≥ 0 (u_key='u'); the disagreement q is ≤ 0, so penalise it with u_key='q', "
                             f"penalty=-λ")
        reward = (reward - term).masked_fill(diverged, self.diverged_reward)
        tensordict.set(self.reward_key, reward)
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Penalises stored transitions (a replay buffer's sample, a rollout): the same as a step."""
        return self._call(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return tensordict_reset
