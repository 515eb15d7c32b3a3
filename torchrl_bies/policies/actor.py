"""The behaviour-policy actor: a TanhNormal MLP, the same network for training and replay.

A snapshot is the actor's ``state_dict`` plus the few numbers needed to rebuild
it (:class:`ActorSpec`), so that datasets can be regenerated on any machine
from the snapshots shipped in the package, without the SAC critics or the
training run.

Example:
    >>> import torch
    >>> spec = ActorSpec(obs_dim=11, act_dim=3, low=[-1.0] * 3, high=[1.0] * 3)
    >>> actor = make_actor(spec)
    >>> from tensordict import TensorDict
    >>> td = actor(TensorDict(observation=torch.zeros(4, 11), batch_size=[4]))
    >>> td["action"].shape
    torch.Size([4, 3])
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal

from torchrl_bies.checkpoint import atomic_save

__all__ = ["ActorSpec", "make_actor", "save_snapshot", "load_snapshot"]


@dataclasses.dataclass
class ActorSpec:
    """What it takes to rebuild a behaviour actor.

    Args:
        obs_dim: observation size.
        act_dim: action size.
        low: lower action bounds (length ``act_dim``).
        high: upper action bounds (length ``act_dim``).
        hidden: hidden layer widths.
    """

    obs_dim: int
    act_dim: int
    low: list[float]
    high: list[float]
    hidden: tuple[int, ...] = (256, 256)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ActorSpec":
        d = dict(d)
        d["hidden"] = tuple(d["hidden"])
        return cls(**d)


def make_actor(spec: ActorSpec) -> ProbabilisticActor:
    """Builds the SAC actor: MLP -> (loc, scale) -> TanhNormal within the action bounds."""
    net = nn.Sequential(
        MLP(
            in_features=spec.obs_dim,
            out_features=2 * spec.act_dim,
            num_cells=list(spec.hidden),
            activation_class=nn.ReLU,
        ),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0"),
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        distribution_kwargs={
            "low": torch.tensor(spec.low, dtype=torch.float32),
            "high": torch.tensor(spec.high, dtype=torch.float32),
        },
        return_log_prob=False,
    )


def save_snapshot(actor: nn.Module, spec: ActorSpec, path: str | Path) -> None:
    """Writes actor weights (float32, detached) and the spec to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in actor.state_dict().items()}
    atomic_save({"spec": spec.to_dict(), "state_dict": state}, path)


def load_snapshot(path: str | Path) -> tuple[ProbabilisticActor, ActorSpec]:
    """Rebuilds an actor from a snapshot written by :func:`save_snapshot`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"behaviour snapshot not found: {path}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        spec = ActorSpec.from_dict(blob["spec"])
    except Exception as err:  # noqa: BLE001 - any unpickling problem means a corrupt file
        raise ValueError(f"corrupt behaviour snapshot {path}: {err}") from err
    actor = make_actor(spec)
    actor.load_state_dict(blob["state_dict"])
    return actor.eval(), spec


