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


def test_recorded_episodes_replay_the_evaluation():
    """record=True changes no score and returns each episode's states and actions, one row per step: the
    first state is the reset's, and the policy's action in each recorded state is the recorded action."""
    torch.manual_seed(0)
    policy = MLPPolicy(11, 3, hidden=(8,))
    plain = real_env.evaluate_policy("hopper", policy, episodes=2, seed=3, max_steps=40)
    recorded = real_env.evaluate_policy("hopper", policy, episodes=2, seed=3, max_steps=40, record=True)
    assert {k: recorded[k] for k in plain} == plain
    env = real_env.gym_make("hopper")
    for i, (obs, act) in enumerate(zip(recorded["observations"], recorded["actions"])):
        assert obs.shape == (plain["length"][i], 11) and act.shape == (plain["length"][i], 3)
        assert torch.allclose(torch.as_tensor(obs[0]), torch.as_tensor(env.reset(seed=3 + i)[0], dtype=torch.float32))
        with torch.no_grad():
            assert torch.allclose(policy(torch.as_tensor(obs)), torch.as_tensor(act), atol=1e-6)
    env.close()


def test_the_policy_runs_at_one_thread_whatever_the_runs_threads():
    """A multi-threaded matmul may round otherwise (an AMD EPYC gave another return at threads=2, which the
    simulator amplifies): the evaluation's policy calls run at one torch thread, and the thread count is
    restored after."""
    torch.manual_seed(0)
    policy = MLPPolicy(11, 3, hidden=(8,))
    seen = []

    class Recording(torch.nn.Module):
        def forward(self, obs):
            seen.append(torch.get_num_threads())
            return policy(obs)

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        out = real_env.evaluate_policy("hopper", Recording(), episodes=2, seed=1, max_steps=20)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert seen and set(seen) == {1}
    assert out == real_env.evaluate_policy("hopper", policy, episodes=2, seed=1, max_steps=20)
