"""SMDPEnv: TorchRL specs, keys, rollouts, collectors, reset semantics, q and u."""
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import halfcheetah, hopper

OBS, ACT = 11, 3


def _env(batch_size=(), **kw):
    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=4, num_elites=3, hidden=(16,), weight_decay=(0.0, 0.0))
    init = torch.randn(20, OBS) * 0.01
    init[:, 0] = 1.25
    kw.setdefault("termination_fn", halfcheetah)
    return SMDPEnv(model, init, action_low=-1.0, action_high=1.0, batch_size=batch_size, seed=0, **kw)


@pytest.mark.parametrize("batch_size", [(), (5,), (2, 3)])
def test_check_env_specs(batch_size):
    check_env_specs(_env(batch_size))
    check_env_specs(_env(batch_size, penalty=False, next_state="mean"))


def test_rollout_keys_shapes_and_values():
    env = _env((6,))
    td = env.rollout(7, break_when_any_done=False)
    assert td.shape == (6, 7)
    for key in [("next", "observation"), ("next", "reward"), ("next", "q"), ("next", "u"),
                ("next", "done"), ("next", "terminated"), ("next", "truncated"), "action"]:
        assert key in td.keys(True), key
    assert (td["next", "q"] <= 0).all() and (td["next", "u"] > 0).all()
    assert not td["next", "reward"].requires_grad
    # q, r̂ and u recomputed from the ensemble (all four members by default) on the same inputs
    model = env.world.ensemble
    mean, logvar = model(td["observation"][:, 0], td["action"][:, 0])
    q = -torch.stack([(mean[i] - mean[j]).pow(2).sum(-1) for i in range(4) for j in range(4)]).amax(0)
    torch.testing.assert_close(td["next", "q"][:, 0, 0], q, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(td["next", "reward"][:, 0, 0], mean[..., -1].mean(0), atol=1e-5, rtol=1e-5)
    u = torch.exp(0.5 * logvar).norm(dim=-1).amax(0)
    torch.testing.assert_close(td["next", "u"][:, 0, 0], u, atol=1e-5, rtol=1e-5)


def test_uncertainty_over_elites_only():
    env = _env((6,), uncertainty_members="elites", next_state="mean")
    td = env.rollout(2, break_when_any_done=False)
    model = env.world.ensemble
    mean, _ = model(td["observation"][:, 0], td["action"][:, 0])
    mu = mean[model.elites]
    q = -torch.stack([(mu[i] - mu[j]).pow(2).sum(-1) for i in range(3) for j in range(3)]).amax(0)
    torch.testing.assert_close(td["next", "q"][:, 0, 0], q, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="valid choices: all, elites"):
        _env(uncertainty_members="best")


def test_q_keeps_small_disagreements_at_large_magnitudes():
    from torchrl_bies.envs.smdp import SMDPWorldModel

    class _Fixed(torch.nn.Module):
        elites = torch.arange(2)

        def forward(self, s, a):
            mean = torch.full((2, s.shape[0], OBS + 1), 100.0)
            mean[1] += 2e-3  # true squared distance 12 * 4e-6 = 4.8e-5
            return mean, torch.zeros_like(mean)

    q = SMDPWorldModel(_Fixed(), halfcheetah, next_state="mean")(torch.zeros(3, OBS), torch.zeros(3, ACT))[2]
    torch.testing.assert_close(q, torch.full((3, 1), -4.8e-5), rtol=1e-2, atol=1e-9)


def test_nonfinite_predictions_terminate_with_the_worst_q():
    from torchrl_bies.envs.smdp import SMDPWorldModel

    class _Exploding(torch.nn.Module):
        elites = torch.arange(2)

        def forward(self, s, a):
            mean = torch.zeros(2, s.shape[0], OBS + 1)
            mean[:, 0] = float("inf")  # row 0 explodes
            return mean, torch.zeros_like(mean)

    nxt, r, q, term, u = SMDPWorldModel(_Exploding(), halfcheetah)(torch.ones(3, OBS), torch.zeros(3, ACT))
    assert term.squeeze(-1).tolist() == [True, False, False]
    assert all(torch.isfinite(x).all() for x in (nxt, r, u))
    # q = 0 would be the best disagreement: a diverging row must get the worst one
    assert q.squeeze(-1).tolist() == [-float("inf"), 0.0, 0.0]
    # the same with the row subset of the compacted rollout
    _, _, q_rows, term_rows, _ = SMDPWorldModel(_Exploding(), halfcheetah)(torch.ones(3, OBS), torch.zeros(3, ACT),
                                                                         torch.tensor([0, 2]))
    assert q_rows.squeeze(-1).tolist() == [-float("inf"), 0.0, 0.0] and term_rows.squeeze(-1).tolist()[0]




def test_transition_packs_forwards_outputs_and_a_diverging_row_leaves_the_others_bits():
    """``transition`` is ``forward`` with r̂, q, u in one ``[B, 3]`` tensor; a step with a diverging row (the masked
    path) gives every other row the bits of a step where all rows are finite (the path that skips the masks)."""
    from torchrl_bies.envs.smdp import SMDPWorldModel

    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=5, num_elites=3, hidden=(32, 32), weight_decay=(0.0,) * 3)
    world = SMDPWorldModel(model.eval(), hopper)
    s, a = torch.randn(40, OBS) * 0.01 + torch.tensor([1.25] + [0.0] * (OBS - 1)), torch.rand(40, ACT) * 2 - 1
    draws = world.draw(40)
    with torch.inference_mode():
        nxt, r, q, term, u = world(s, a, None, draws)
        packed = world.transition(s, a, None, draws)
        assert torch.equal(packed[0], nxt) and torch.equal(packed[1], torch.cat([r, q, u], -1))
        assert torch.equal(packed[2], term)
        bad = s.clone()
        bad[7, 2] = 3e38  # its prediction overflows
        nxt_b, r_b, q_b, term_b, u_b = world(bad, a, None, draws)
    assert q_b[7].item() == -float("inf") and term_b[7].item() and torch.equal(nxt_b[7], bad[7])
    keep = torch.arange(40) != 7
    for x, y in zip((nxt, r, q, term, u), (nxt_b, r_b, q_b, term_b, u_b)):
        assert torch.equal(x[keep], y[keep])
def test_mean_mode_is_deterministic_and_sample_mode_seeded():
    a = _env((4,), next_state="mean").rollout(5, break_when_any_done=False)
    b = _env((4,), next_state="mean").rollout(5, break_when_any_done=False, tensordict=None)
    assert torch.equal(a["observation"][:, 1:], a["next", "observation"][:, :-1])
    env1, env2 = _env((4,)), _env((4,))
    torch.manual_seed(1)
    r1 = env1.rollout(5, break_when_any_done=False)
    torch.manual_seed(1)
    r2 = env2.rollout(5, break_when_any_done=False)
    assert torch.equal(r1["next", "observation"], r2["next", "observation"])
    del b


def _from_rho0(env, obs):
    return ((obs.unsqueeze(1) - env.init_states.unsqueeze(0)).abs().sum(-1).min(-1).values == 0).all()


def test_reset_from_given_states_and_start_states_from_rho0():
    env = _env()
    start = TensorDict(start_state=torch.full((9, OBS), 0.5), batch_size=[9])
    td = env.reset(start)
    assert td.batch_size == (9,) and (td["observation"] == 0.5).all() and (td["smdp_state"] == 0.5).all()
    assert _from_rho0(env, env.reset(TensorDict(batch_size=[50]))["observation"])


def test_reset_of_a_used_tensordict_resets():
    """``env.reset(td)`` on a tensordict that holds a state (even a terminal one) starts over from ρ₀."""
    env = _env((6,), termination_fn=hopper)
    td = env.rollout(5, break_when_any_done=False)[:, -1]["next"].clone()
    td["observation"] = td["smdp_state"] = torch.full((6, OBS), 7.0)
    td["done"][:] = True
    again = env.reset(td)
    assert _from_rho0(env, again["observation"]) and torch.equal(again["observation"], again["smdp_state"])
    assert not again["done"].any()


def test_in_place_observation_norm_keeps_the_dynamics():
    """The first transform many users add: it rewrites "observation" in place. The S-MDP's state is its
    own key, so the termination rate is that of the plain env (it was 100 % when the state was read back)."""
    from torchrl.envs import ObservationNorm, TransformedEnv

    def rollout(env):
        torch.manual_seed(0)
        policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], ACT), in_keys=["observation"],
                                  out_keys=["action"])
        return env.rollout(30, policy, break_when_any_done=False)

    plain = rollout(_env((16,), termination_fn=hopper))
    def normed_env():
        return TransformedEnv(_env((16,), termination_fn=hopper),
                              ObservationNorm(loc=-3.0, scale=10.0, in_keys=["observation"]))

    check_env_specs(normed_env())
    normed = rollout(normed_env())
    assert torch.equal(plain["next", "terminated"], normed["next", "terminated"])
    assert torch.equal(plain["next", "smdp_state"], normed["next", "smdp_state"])
    torch.testing.assert_close(normed["next", "observation"], plain["next", "observation"] * 10.0 - 3.0)
    rate = float(plain["next", "terminated"].float().mean())
    assert 0.0 < rate < 1.0, rate  # terminations exercised, not every step


def test_max_steps_truncates_and_restarts():
    env = _env((3,), max_steps=4)  # halfcheetah's termination: never
    check_env_specs(env)
    td = env.rollout(10, break_when_any_done=False)
    assert td["next", "truncated"][0, :, 0].tolist() == [False, False, False, True] * 2 + [False, False]
    assert torch.equal(td["next", "done"], td["next", "truncated"]) and not td["next", "terminated"].any()
    assert td["step_count"][0, :, 0].tolist() == [0, 1, 2, 3, 0, 1, 2, 3, 0, 1]
    with pytest.raises(ValueError, match="max_steps must be a positive integer"):
        _env(max_steps=0)


def test_partial_reset_after_termination_keeps_live_rows():
    env = _env((8,), termination_fn=hopper)
    td = env.rollout(20, break_when_any_done=False)
    assert td["next", "done"].any()  # untrained models fall fast
    # after a done row the next root observation is a rho_0 state
    b, t = td["next", "done"][:, :-1, 0].nonzero()[0].tolist()
    restart = td["observation"][b, t + 1]
    assert ((env.init_states - restart).abs().sum(-1) == 0).any()


def test_policy_rollout_and_collector():
    env = _env((4,))
    policy = TensorDictModule(torch.nn.Sequential(torch.nn.Linear(OBS, ACT), torch.nn.Tanh()),
                              in_keys=["observation"], out_keys=["action"])
    td = env.rollout(10, policy, break_when_any_done=False)
    assert td.shape == (4, 10)
    collector = Collector(env, policy, frames_per_batch=40, total_frames=120)
    batches = [b for b in collector]
    collector.shutdown()
    assert len(batches) == 3 and all(b.numel() == 40 for b in batches)
    assert all(("next", "q") in b.keys(True) for b in batches)


def test_bad_arguments():
    model = GaussianEnsemble(OBS, ACT, num_members=2, num_elites=1, hidden=(4,), weight_decay=(0.0, 0.0))
    with pytest.raises(ValueError, match="valid choices: sample, mean"):
        SMDPEnv(model, torch.zeros(3, OBS), hopper, -1.0, 1.0, next_state="mode")
    with pytest.raises(ValueError, match=r"init_states must be \[N, 11\]"):
        SMDPEnv(model, torch.zeros(3, 5), hopper, -1.0, 1.0)


def test_penalized_reward_transform():
    from torchrl.envs import StepCounter, TransformedEnv

    from torchrl_bies.envs import PenalizedReward

    env = TransformedEnv(_env((4,), next_state="mean"), PenalizedReward(2.0))
    env.append_transform(StepCounter(max_steps=3))
    check_env_specs(env)
    policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], ACT), in_keys=["observation"],
                              out_keys=["action"])
    env.set_seed(0)
    td = env.rollout(3, policy, break_when_any_done=False)
    raw = _env((4,), next_state="mean")
    raw.set_seed(0)
    ref = raw.rollout(3, policy, break_when_any_done=False)
    torch.testing.assert_close(td["next", "reward"], ref["next", "reward"] - 2.0 * ref["next", "u"])
    assert td["next", "truncated"][:, -1].all()


def test_chunked_ensemble_forward_equals_one_block():
    from torchrl_bies.envs.smdp import SMDPWorldModel

    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0.0, 0.0))
    world = SMDPWorldModel(model, halfcheetah, next_state="mean")
    s, a = torch.randn(1000, OBS), torch.rand(1000, ACT)
    world.chunk_rows = 10_000
    whole = world(s, a)
    world.chunk_rows = 96
    for x, y in zip(whole, world(s, a)):
        torch.testing.assert_close(x, y)


def test_penalized_reward_on_an_env_without_penalty_says_what_to_pass():
    from torchrl.envs import TransformedEnv

    from torchrl_bies.envs import PenalizedReward

    env = TransformedEnv(_env((2,), penalty=False), PenalizedReward(1.0))
    with pytest.raises(KeyError, match="build the S-MDP with penalty=True"):
        env.rollout(2)


def test_reset_seed_is_honoured_and_unknown_arguments_refused():
    a, b = _env((4,)), _env((4,))
    b.set_seed(123)
    ra = a.reset(seed=5)
    rb = b.reset(seed=5)
    assert torch.equal(ra["observation"], rb["observation"])
    policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], ACT), in_keys=["observation"],
                              out_keys=["action"])
    sa, sb = a.rollout(4, policy, break_when_any_done=False, tensordict=ra, auto_reset=False), \
        b.rollout(4, policy, break_when_any_done=False, tensordict=rb, auto_reset=False)
    assert torch.equal(sa["next", "observation"], sb["next", "observation"])  # the transition noise too
    with pytest.raises(TypeError, match="unexpected arguments"):
        a.reset(sed=5)


def test_the_state_is_an_observation_because_step_mdp_carries_state_spec_entries_from_the_root():
    """Why ``smdp_state`` sits in observation_spec: moved to state_spec, TorchRL's step_mdp would carry it over
    from the current tensordict and the S-MDP's state would never advance."""
    from torchrl.data import Composite

    from torchrl_bies.envs.smdp import STATE_KEY

    env = _env((2,))
    assert STATE_KEY in env.observation_keys
    td = env.rollout(3, break_when_any_done=False)
    assert torch.equal(td[:, 1:][STATE_KEY], td[:, :-1]["next", STATE_KEY])  # the state advances
    moved = _env((2,))
    obs = moved.observation_spec.clone()
    state = obs[STATE_KEY].clone()
    del obs[STATE_KEY]
    moved.observation_spec = obs
    moved.state_spec = Composite(**{STATE_KEY: state}, shape=moved.batch_size)
    td = moved.rollout(3, break_when_any_done=False)
    assert torch.equal(td[:, 1][STATE_KEY], td[:, 0][STATE_KEY])  # stuck at the start state
    assert not torch.equal(td[:, 1][STATE_KEY], td[:, 0]["next", STATE_KEY])


def test_make_smdp_env_has_the_tasks_time_limit(tmp_path):
    from torchrl_bies.envs import make_smdp_env
    from torchrl_bies.tasks import EPISODE_STEPS

    class _Data:  # the two things make_smdp_env reads of an OfflineData
        env = "halfcheetah"

        class stats:
            init_states = torch.zeros(5, 17)

    model = GaussianEnsemble(17, 6, num_members=2, num_elites=2, hidden=(8,), weight_decay=(0.0, 0.0))
    env = make_smdp_env(model, _Data(), batch_size=[2], seed=0)
    assert env.max_steps == EPISODE_STEPS == 1000
    assert make_smdp_env(model, _Data(), batch_size=[2], seed=0, max_steps=None).max_steps is None


def test_penalized_reward_refuses_a_penalty_that_would_reward_uncertainty():
    from torchrl.envs import TransformedEnv

    from torchrl_bies.envs import PenalizedReward

    policy = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], ACT), in_keys=["observation"],
                              out_keys=["action"])
    with torch.no_grad():
        base = _env((4,), next_state="mean")
        for p in base.world.ensemble.parameters():  # members that disagree: q < 0
            p.add_(0.1 * torch.randn_like(p))
    with pytest.raises(ValueError, match="would raise the reward"):
        TransformedEnv(base, PenalizedReward(1.0, u_key="q")).rollout(2, policy, break_when_any_done=False)
    base.set_seed(0)
    td = TransformedEnv(base, PenalizedReward(-1.0, u_key="q")).rollout(2, policy, break_when_any_done=False)
    base.set_seed(0)
    ref = base.rollout(2, policy, break_when_any_done=False)
    assert (ref["next", "q"] < 0).all()
    torch.testing.assert_close(td["next", "reward"], ref["next", "reward"] + ref["next", "q"])


def _batched_env():
    """A module-level factory: ``ParallelEnv`` pickles it into its workers."""
    return _env((3,), max_steps=5)


@pytest.mark.parametrize("kind", ["serial", pytest.param("parallel", marks=pytest.mark.slow)])
def test_serial_and_parallel_envs_over_smdp_env_pass_specs_and_match_the_env_alone(kind):
    """SerialEnv/ParallelEnv of a batched SMDPEnv: specs check, and each worker's rollout is the env's own
    (every worker builds the same env, seed 0: the same start states and noise)."""
    from torchrl.envs import ParallelEnv, SerialEnv

    envs = (SerialEnv if kind == "serial" else ParallelEnv)(2, _batched_env)
    try:
        policy = TensorDictModule(lambda obs: torch.tanh(obs[..., :ACT]), in_keys=["observation"], out_keys=["action"])
        td = envs.rollout(6, policy, break_when_any_done=False)
        alone = _batched_env().rollout(6, policy, break_when_any_done=False)
        assert td.shape == (2, 3, 6) and td["next", "truncated"][..., 4, :].all()  # step 5: the time limit
        for worker in range(2):
            torch.testing.assert_close(td[worker]["next", "observation"], alone["next", "observation"])
        check_env_specs(envs)
    finally:
        envs.close()


def _bits(outputs):
    return [t.clone() for t in outputs]


@pytest.mark.parametrize("kw", [{}, {"next_state": "mean"}, {"uncertainty_members": "elites"}])
def test_the_workspace_step_is_the_allocating_step_bit_for_bit(kw):
    """Without autograd the world model keeps its activations in buffers between steps: the same bits as
    the step that allocates them (every output, every size: one block, several blocks with a short last
    one, row subsets), and nothing it returns is a buffer a later step overwrites."""
    import copy

    from torchrl_bies.envs.smdp import SMDPWorldModel

    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=5, num_elites=3, hidden=(32, 32, 32), weight_decay=(0.0,) * 4)
    model.set_input_stats(torch.randn(100, OBS + ACT) * 2 + 1)
    with torch.no_grad():  # log-variances from far below the lower bound to far above the upper one:
        model.min_logvar.fill_(-30.0)  # both soft bounds bite, each softplus on both sides of its threshold
        model.max_logvar.fill_(-1.0)
        model.head.bias[..., OBS + 1:] = torch.linspace(-60.0, 40.0, OBS + 1)
    world = SMDPWorldModel(model, hopper, **kw)
    world.chunk_rows = 64
    allocating = copy.deepcopy(world)  # a copied workspace starts empty
    allocating._work = None
    g = torch.Generator().manual_seed(1)
    modes = iter([torch.inference_mode, torch.no_grad] * 3)  # buffers made in inference mode serve no_grad steps
    for rows_n, subset in ((200, None), (64, None), (30, None), (200, 150), (500, 77)):
        with next(modes)():
            s, a = torch.randn(rows_n, OBS, generator=g), torch.rand(rows_n, ACT, generator=g) * 2 - 1
            s[:, 0] += 1.25
            rows = None if subset is None else torch.randperm(rows_n, generator=g)[:subset].sort().values
            draws = world.draw(rows_n, generator=g)
            got = _bits(world(s, a, rows, draws))
            want = allocating(s, a, rows, draws)
            for x, y in zip(got, want):
                assert torch.equal(x, y)
            kept = world(s, a, rows, draws)
            world(torch.randn(rows_n, OBS), torch.rand(rows_n, ACT), rows, draws)  # another step overwrites buffers
            for x, y in zip(kept, want):
                assert torch.equal(x, y)  # what a step returned is the caller's


def test_two_threads_stepping_one_world_model_get_their_own_buffers():
    import threading

    from torchrl_bies.envs.smdp import SMDPWorldModel

    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=4, num_elites=3, hidden=(64, 64), weight_decay=(0.0,) * 3)
    world = SMDPWorldModel(model, halfcheetah, next_state="mean")
    inputs = [(torch.randn(300, OBS), torch.rand(300, ACT)) for _ in range(2)]
    with torch.no_grad():
        alone = [_bits(world(s, a)) for s, a in inputs]
    results, barrier = [None, None], threading.Barrier(2)

    def run(k):
        barrier.wait()
        with torch.no_grad():
            for _ in range(20):
                results[k] = _bits(world(*inputs[k]))

    threads = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for got, want in zip(results, alone):
        assert all(torch.equal(x, y) for x, y in zip(got, want))


def _fixed_policy():
    class _Policy(torch.nn.Module):
        def forward(self, obs):
            return torch.tanh(3 * obs[..., :ACT] + 0.3)

    return TensorDictModule(_Policy(), in_keys=["observation"], out_keys=["action"])


@pytest.mark.parametrize("max_steps", [None, 20])
def test_a_batched_env_takes_torchrls_partial_steps(max_steps):
    """``rollout(break_when_all_done=True)`` steps only the rows not done yet (TorchRL's ``"_step"`` mask): a
    batched env is batch-locked, so TorchRL hands it the mask instead of slicing its tensordicts to fewer
    rows than its specs have; each row's transitions are those of a rollout that steps every row."""
    def env():
        return _env((4,), termination_fn=lambda s, a, n: n[..., 1:2] > 0.6, max_steps=max_steps)

    assert env().batch_locked and not _env(()).batch_locked
    partial = env().rollout(30, _fixed_policy(), break_when_any_done=False, break_when_all_done=True)
    full = env().rollout(30, _fixed_policy(), break_when_any_done=False)
    done = full["next", "done"][..., 0]
    lasts = [int(d.nonzero()[0]) if d.any() else 29 for d in done]  # each row's first done (or the end)
    assert len(set(lasts)) > 1 and partial.shape == (4, max(lasts) + 1)  # rows end at different steps
    for i, last in enumerate(lasts):
        for key in (("next", "observation"), ("next", "reward"), ("next", "q"), ("next", "u")):
            assert torch.equal(partial[key][i, :last + 1], full[key][i, :last + 1]), (i, key)

    e = env()
    td = e.reset()
    td["action"] = torch.zeros(4, ACT)
    td["_step"] = torch.tensor([True, False, True, True])
    out = e.step(td)["next"]
    assert torch.equal(out["observation"][1], td["observation"][1]) and not out["done"][1].any()
    assert out["reward"][1].item() == 0.0 and out["q"][1].item() == 0.0
    if max_steps is not None:
        assert out["step_count"].squeeze(-1).tolist() == [1, 0, 1, 1]


def test_a_step_without_the_envs_own_entries_names_them():
    e = _env((4,), max_steps=10)
    with pytest.raises(KeyError, match="smdp_state.*step_count.*start_state"):
        e.step(TensorDict(observation=torch.zeros(4, OBS), action=torch.zeros(4, ACT), batch_size=[4]))


@pytest.mark.parametrize("penalty,u_key", [(-1.0, "q"), (0.0, "q"), (1.0, "u")])
def test_penalized_reward_of_a_diverged_row_is_finite_and_chosen(penalty, u_key):
    """A NaN action makes its row diverge (terminated, q = −inf, r̂ = u = 0): ``r̂ + λq`` would be −inf (λ > 0)
    or NaN (λ = 0); the row gets ``diverged_reward`` instead, the other rows ``r̂ − penalty · u`` as before."""
    from torchrl.envs import TransformedEnv

    from torchrl_bies.envs import PenalizedReward

    action = torch.tensor([[0.0, 0.0, 0.0], [float("nan"), 0.0, 0.0], [0.5, 0.0, 0.0]])
    raw = _env((3,)).reset()
    raw["action"] = action
    ref = _env((3,)).step(raw)["next"]
    for diverged_reward, want in ((None, 0.0), (-7.5, -7.5)):
        kw = {} if diverged_reward is None else {"diverged_reward": diverged_reward}
        env = TransformedEnv(_env((3,)), PenalizedReward(penalty, u_key=u_key, **kw))
        td = env.reset()
        td["action"] = action
        out = env.step(td)["next"]
        assert torch.isfinite(out["reward"]).all() and out["terminated"][1].item()
        assert out["reward"][1].item() == want
        keep = torch.tensor([0, 2])
        torch.testing.assert_close(out["reward"][keep], ref["reward"][keep] - penalty * ref[u_key][keep], rtol=0, atol=0)
    with pytest.raises(ValueError, match="finite"):
        PenalizedReward(1.0, diverged_reward=float("-inf"))


def test_penalized_reward_penalises_a_replay_buffers_samples():
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    from torchrl_bies.envs import PenalizedReward

    rollout = _env((4,)).rollout(5, _fixed_policy(), break_when_any_done=False).reshape(-1)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=20, transform=PenalizedReward(
        2.0, reward_key=("next", "reward"), u_key=("next", "u"), q_key=("next", "q")))
    buffer.extend(rollout.clone())
    sample, info = buffer.sample(return_info=True)
    plain = rollout[info["index"]]
    assert torch.equal(sample["observation"], plain["observation"])
    torch.testing.assert_close(sample["next", "reward"], plain["next", "reward"] - 2.0 * plain["next", "u"])
    with pytest.raises(KeyError, match=r"reward_key=\('next', 'reward'\)"):
        PenalizedReward(1.0)(rollout.clone())  # root keys on stored transitions: the message says what to pass
