"""Real-environment evaluation: reproducible by seed; its bar shows on a terminal and changes nothing."""
import torch

from torchrl_bies.evaluation import real_env
from torchrl_bies.policies.mlp import MLPPolicy


def test_evaluation_is_seeded_and_its_bar_reads_well(monkeypatch, capsys):
    torch.manual_seed(0)
    policy = MLPPolicy(11, 3, hidden=(8,))
    quiet = real_env.evaluate_policy("hopper", policy, episodes=3, seed=5, max_steps=50)
    assert quiet == real_env.evaluate_policy("hopper", policy, episodes=3, seed=5, max_steps=50)
    assert capsys.readouterr().err == ""  # progress=False: no bar
    monkeypatch.setattr(real_env, "show_bars", lambda progress: progress)  # as on a terminal
    shown = real_env.evaluate_policy("hopper", policy, episodes=3, seed=5, max_steps=50, progress=True)
    assert shown == quiet
    err = capsys.readouterr().err
    assert "real-env eval (3 episodes)" in err and err.endswith("\r")  # transient: cleared when done
    assert all(0 < n <= 50 for n in quiet["length"])
