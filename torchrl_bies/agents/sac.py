"""TorchRL SAC pieces shared by the behaviour learner and the MOPO baseline.

``SACAgent`` bundles ``torchrl.objectives.SACLoss`` (two Q-nets, delayed targets,
learned temperature), its ``SoftUpdate`` and the three Adam optimisers, and does
one gradient step per :meth:`SACAgent.update`.

Example:
    >>> from torchrl_bies.policies.actor import ActorSpec
    >>> from torchrl.data import Bounded
    >>> spec = ActorSpec(obs_dim=11, act_dim=3, low=[-1.0] * 3, high=[1.0] * 3, hidden=(32, 32))
    >>> agent = SACAgent(spec, Bounded(-1.0, 1.0, shape=(3,)))
    >>> import torch; from tensordict import TensorDict
    >>> n = 8
    >>> batch = TensorDict({"observation": torch.randn(n, 11), "action": torch.rand(n, 3) * 2 - 1,
    ...     "next": {"observation": torch.randn(n, 11), "reward": torch.randn(n, 1),
    ...              "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, [n])
    >>> sorted(agent.update(batch))
    ['alpha', 'loss_actor', 'loss_alpha', 'loss_qvalue']
"""
from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_bies.policies.actor import ActorSpec, make_actor

__all__ = ["SACAgent", "make_qvalue", "DeterministicPolicy"]


def make_qvalue(obs_dim: int, act_dim: int, hidden) -> ValueOperator:
    """Q(s, a): an MLP on ``[observation, action]``."""
    net = MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=list(hidden), activation_class=nn.ReLU)
    return ValueOperator(net, in_keys=["observation", "action"])


class SACAgent:
    """Actor, critics, ``SACLoss``, target updater and optimisers.

    Args:
        spec: the actor's :class:`~torchrl_bies.policies.actor.ActorSpec` (critics use its hidden sizes).
        action_spec: the env's action spec (for the target entropy).
        lr, gamma, tau, alpha_init: SAC hyperparameters.
        device: where the networks live (batches passed to :meth:`update` must be there too).
    """

    def __init__(self, spec: ActorSpec, action_spec, lr: float = 3e-4, gamma: float = 0.99, tau: float = 0.005,
                 alpha_init: float = 1.0, device="cpu"):
        self.spec = spec
        self.actor = make_actor(spec).to(device)
        self.qvalue = make_qvalue(spec.obs_dim, spec.act_dim, spec.hidden).to(device)
        from tensordict import TensorDict

        probe = TensorDict(observation=torch.zeros(1, spec.obs_dim, device=device), batch_size=[1], device=device)
        with torch.no_grad():  # materialise lazy shapes
            self.actor(probe)
            self.qvalue(probe)
        self.loss = SACLoss(self.actor, self.qvalue, num_qvalue_nets=2, loss_function="l2", delay_qvalue=True,
                            alpha_init=alpha_init, action_spec=action_spec).to(device)
        self.loss.make_value_estimator(gamma=gamma)
        self.target = SoftUpdate(self.loss, tau=tau)
        self.opt_actor = torch.optim.Adam(self.loss.actor_network_params.flatten_keys().values(), lr=lr)
        self.opt_q = torch.optim.Adam(self.loss.qvalue_network_params.flatten_keys().values(), lr=lr)
        self.opt_alpha = torch.optim.Adam([self.loss.log_alpha], lr=lr)

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One SAC gradient step on ``batch``; returns the losses and the temperature."""
        out = self.loss(batch)
        for opt in (self.opt_q, self.opt_actor, self.opt_alpha):
            opt.zero_grad(set_to_none=True)
        (out["loss_qvalue"] + out["loss_actor"] + out["loss_alpha"]).backward()
        for opt in (self.opt_q, self.opt_actor, self.opt_alpha):
            opt.step()
        self.target.step()
        return {"loss_qvalue": out["loss_qvalue"].item(), "loss_actor": out["loss_actor"].item(),
                "loss_alpha": out["loss_alpha"].item(), "alpha": out["alpha"].item()}

    def state_dict(self) -> dict:
        return {"loss": self.loss.state_dict(), "opt_actor": self.opt_actor.state_dict(),
                "opt_q": self.opt_q.state_dict(), "opt_alpha": self.opt_alpha.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.opt_actor.load_state_dict(state["opt_actor"])
        self.opt_q.load_state_dict(state["opt_q"])
        self.opt_alpha.load_state_dict(state["opt_alpha"])


class DeterministicPolicy(nn.Module):
    """``obs -> action`` of a TorchRL actor in deterministic mode (for real-env evaluation)."""

    def __init__(self, actor: nn.Module):
        super().__init__()
        self.actor = actor

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(TensorDict(observation=obs, batch_size=obs.shape[:-1]))["action"]
