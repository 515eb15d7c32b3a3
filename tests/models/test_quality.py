"""Open-loop prediction error and return gap: zero for the true dynamics, growing for a biased model."""
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_bies.models.quality import open_loop_report, real_segments


def _trajectories(episodes=6, length=30, seed=0):
    g = torch.Generator().manual_seed(seed)
    rows = []
    for e in range(episodes):
        s = torch.randn(2, generator=g)
        for _ in range(length):
            a = torch.rand(1, generator=g) * 2 - 1
            nxt = 0.9 * s + 0.1 * a
            rows.append((s, a, nxt, s.sum(0, keepdim=True), e))
            s = nxt
    obs, act, nxt, rew, ep = zip(*rows)
    n = len(rows)
    return TensorDict({"observation": torch.stack(obs), "action": torch.stack(act), "episode": torch.tensor(ep),
                       "next": {"observation": torch.stack(nxt), "reward": torch.stack(rew)}}, [n])


class _Oracle(nn.Module):
    """Predicts the toy system exactly (plus an optional bias) for every member."""

    def __init__(self, bias=0.0):
        super().__init__()
        self.bias = bias
        self.w = nn.Parameter(torch.zeros(1))
        self.register_buffer("elites", torch.arange(2))

    def forward(self, s, a):
        delta = -0.1 * s + 0.1 * a + self.bias
        out = torch.cat([delta, s.sum(-1, keepdim=True)], -1)
        return out.expand(3, *out.shape), torch.zeros(3, *out.shape)


def test_segments_stay_inside_episodes():
    seg = real_segments(_trajectories(), horizon=10)
    assert seg.shape == (18, 10)  # 3 windows per 30-step episode
    assert (seg["episode"] == seg["episode"][:, :1]).all()
    assert torch.equal(seg["next", "observation"][:, :-1], seg["observation"][:, 1:])


def test_oracle_has_no_error_and_bias_grows_with_horizon():
    seg = real_segments(_trajectories(), horizon=10)
    exact = open_loop_report(_Oracle(), seg, horizons=(1, 5, 10))
    assert max(exact["mse"].values()) < 1e-10 and abs(exact["return_gap_mean"]) < 1e-4
    biased = open_loop_report(_Oracle(bias=0.01), seg, horizons=(1, 5, 10))
    assert 0 < biased["mse"][1] < biased["mse"][5] < biased["mse"][10]


def test_median_error_ignores_one_diverging_segment():
    seg = real_segments(_trajectories(), horizon=10)
    seg["action"][0] = 1e3  # one segment's actions drive the oracle far off the recorded states
    report = open_loop_report(_Oracle(), seg, horizons=(10,))
    assert report["mse"][10] > 1.0 and report["mse_median"][10] < 1e-10
