"""Population evaluation in the S-MDP: fused path == SMDPEnv.rollout path, shared starts, J definitions."""
import threading

import pytest
import torch

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.es.problem import SMDPProblem, tiled_rows
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import hopper
from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation

OBS, ACT = 11, 3


def _setup(next_state="mean", horizon=25, **kw):
    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0.0, 0.0))
    with torch.no_grad():
        model.head.weight.mul_(0.05)  # small steps: rows survive a while, then some fall
    init = torch.randn(30, OBS) * 0.005
    init[:, 0] = 0.7 + torch.rand(30) * 0.2  # near the height limit: some rows fall within the horizon
    env = SMDPEnv(model, init, hopper, -1.0, 1.0, next_state=next_state, seed=0)
    policy = MLPPolicy(OBS, ACT, hidden=(8,))
    problem = SMDPProblem(env, PolicyPopulation(policy), horizon=horizon, num_starts=3, **kw)
    theta = policy.flat_parameters() + 0.3 * torch.randn(6, policy.num_parameters)
    return problem, theta


def test_fused_and_env_rollout_agree():
    problem, theta = _setup()
    starts = problem.start_states(3)
    fused = problem.evaluate(theta, starts)
    problem.rollout = "env"
    env = problem.evaluate(theta, starts)
    for k in fused:
        torch.testing.assert_close(fused[k], env[k], atol=1e-4, rtol=1e-4)
    assert (fused["length"] < 25).any() and (fused["length"] > 1).any()  # terminations exercised


def test_fused_and_env_rollout_agree_in_sample_mode():
    """Resets draw from their own generator, so the transition noise lines up in both paths; the fused
    path draws every step's noise first, so its generator ends where the env path's does however early
    its rollouts stop: the next evaluation agrees too."""
    problem, theta = _setup(next_state="sample")
    starts = problem.start_states(3)
    state = problem.state_dict()
    fused = [problem.evaluate(theta, starts) for _ in range(2)]
    problem.load_state_dict(state)
    problem.rollout = "env"
    env = [problem.evaluate(theta, starts) for _ in range(2)]
    for f, e in zip(fused, env):
        for k in f:
            torch.testing.assert_close(f[k], e[k], atol=1e-4, rtol=1e-4)
    assert (fused[0]["length"] < 25).any()
    assert not torch.equal(fused[0]["J_r"], fused[1]["J_r"])  # the second evaluation had other draws


@pytest.mark.parametrize("next_state", ["mean", "sample"])
def test_compaction_skips_dead_rows_and_keeps_the_objectives(next_state):
    problem, theta = _setup(next_state=next_state, horizon=80)
    with torch.no_grad():  # small predicted noise: sampled rows live a while too
        problem.env.world.ensemble.max_logvar.fill_(-8.0)
    starts = problem.start_states(3)
    state = problem.state_dict()
    computed = []
    world = problem.env.world
    original = world.forward

    def spy(obs, action, rows=None, draws=None):  # a patched forward: the fused step goes through it
        computed.append(obs.shape[0] if rows is None else rows.numel())
        return original(obs, action, rows, draws)

    world.forward = spy
    compact = problem.evaluate(theta, starts)
    rows = theta.shape[0] * 3  # 18 rows, computed as 3 tiles of 8
    assert min(computed) < rows and computed[0] == 24
    problem.load_state_dict(state)
    problem.compact = False
    computed.clear()
    full = problem.evaluate(theta, starts)
    assert set(computed) == {24}
    for k in full:  # whole tiles: a row's transition does not depend on the rows beside it
        assert torch.equal(compact[k], full[k]), k


def test_the_fused_step_honours_forward_hooks_and_keeps_the_bits():
    """A forward hook on the world model sees every step of the fused rollout (the step goes through the module
    call, not around it), and the objectives are the hookless step's bits."""
    problem, theta = _setup(next_state="sample", horizon=20)
    starts = problem.start_states(3)
    state = problem.state_dict()
    plain = problem.evaluate(theta, starts)
    calls = []
    handle = problem.env.world.register_forward_hook(lambda module, args, out: calls.append(args[0].shape[0]))
    problem.load_state_dict(state)
    hooked = problem.evaluate(theta, starts)
    handle.remove()
    assert len(calls) >= 16 and all(n % 8 == 0 for n in calls)  # every step, in whole tiles
    for k in plain:
        assert torch.equal(plain[k], hooked[k]), k


@pytest.mark.parametrize("rows", [8, 16, 24, 64, 128, 200])
def test_a_row_in_whole_tiles_gets_the_same_bits_in_any_batch(rows):
    """The machine property the blocks and the compaction rest on: on this CPU's kernels, a row of a batch
    of whole tiles (TILE rows) gets the transition it gets in any other such batch. A CPU where this
    fails would give results that depend on the number of workers: this test names it."""
    from torchrl_bies.envs.smdp import SMDPWorldModel

    torch.manual_seed(rows)
    world = SMDPWorldModel(GaussianEnsemble(OBS, ACT, num_members=7), hopper)
    s, a = torch.randn(256, OBS), torch.randn(256, ACT)
    draws = world.draw(256)
    with torch.inference_mode():
        full = world(s, a, None, draws)
        idx = torch.randperm(256)[:rows]
        part = world(s[idx], a[idx], None, tuple(x[idx] for x in draws))
    for name, f, p in zip(("next_obs", "reward", "q", "terminated", "u"), full, part):
        assert torch.equal(f[idx], p), name


def test_tiled_rows_pads_with_the_first_row():
    assert tiled_rows(8) is None and tiled_rows(8, torch.arange(8)) is None
    rows, n = tiled_rows(20, torch.tensor([4, 9, 11]))
    assert n == 3 and rows.tolist() == [4, 9, 11, 4, 4, 4, 4, 4]
    rows, n = tiled_rows(12)
    assert n == 12 and rows.numel() == 16 and rows[:12].tolist() == list(range(12))


@pytest.mark.parametrize("crn,next_state,lcb_k", [("none", "sample", None), ("pairs", "sample", None),
                                                  ("none", "mean", None), ("pairs", "sample", 1.0)])
def test_the_objectives_are_the_same_bits_on_any_number_of_workers(crn, next_state, lcb_k):
    problem, theta = _setup(next_state=next_state, horizon=40, crn=crn, lcb_k=lcb_k)
    state = problem.state_dict()
    outs = []
    for workers in (1, 2, 3, 6):
        problem.load_state_dict(state)
        problem.workers = workers
        outs.append(problem.evaluate(theta) | {"rng": problem.env.rng_state()})
    for out in outs[1:]:
        for k in ("J_r", "J_q", "J_pen", "length", "diverged"):
            assert torch.equal(outs[0][k], out[k]), k
        assert str(out["rng"]) == str(outs[0]["rng"])  # the generators end in the same state


def test_every_block_runs_at_one_torch_thread_on_its_own_thread(monkeypatch):
    """A pool thread's OpenMP/BLAS thread count starts at the process default, not at the caller's: each
    block's thread sets its own to 1 (without it, two blocks on two cores each spread their ops over both)."""
    problem, theta = _setup(horizon=8)
    problem.workers = 3
    calls = []
    real = torch.set_num_threads
    monkeypatch.setattr(torch, "set_num_threads", lambda n: (calls.append((threading.current_thread().name, n)),
                                                             real(n))[1])
    before = torch.get_num_threads()
    problem.evaluate(theta)
    pool = [n for name, n in calls if name.startswith("smdp-block")]
    # each of the two blocks given to the pool sets its thread's count to 1 (one pool thread may run both: a
    # thread that finished its block before the next was submitted is reused, as on a loaded machine)
    assert pool == [1, 1], calls
    assert torch.get_num_threads() == before


@pytest.mark.parametrize("crn,next_state,lcb_k", [("none", "sample", None), ("pairs", "sample", None),
                                                  ("none", "mean", None), ("pairs", "sample", 1.0)])
def test_one_block_is_the_same_bits_on_any_number_of_torch_threads(crn, next_state, lcb_k):
    """``parallel=intra_op``: one block on torch's intra-op threads gives the objectives of one thread (rows
    computed in whole tiles, so each op's split over the threads falls on tile bounds; checked, not assumed:
    a kernel that split a row's reduction over threads would fail this)."""
    problem, theta = _setup(next_state=next_state, horizon=40, crn=crn, lcb_k=lcb_k)
    problem.workers = 1
    state, before = problem.state_dict(), torch.get_num_threads()
    outs = []
    try:
        for threads in (1, 2, 3):
            torch.set_num_threads(threads)
            problem.load_state_dict(state)
            outs.append(problem.evaluate(theta))
    finally:
        torch.set_num_threads(before)
    for out in outs[1:]:
        for k in ("J_r", "J_q", "J_pen", "length", "diverged"):
            assert torch.equal(outs[0][k], out[k]), k


def test_workers_must_be_a_positive_integer():
    problem, _ = _setup()
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers must be a positive integer"):
            SMDPProblem(problem.env, problem.population, workers=bad)


def test_pairs_share_starts():
    problem, _ = _setup()
    starts = problem.start_states(4)
    assert starts.shape == (8, 3, OBS) and torch.equal(starts[:4], starts[4:])


def test_objective_definitions():
    problem, theta = _setup(q_average="horizon", penalty_lambda=0.5)
    starts = problem.start_states(3)
    r, q, u, alive = problem._fused(theta, starts)
    out = problem.evaluate(theta, starts)
    P, M, H = 6, 3, 25
    torch.testing.assert_close(out["J_r"], (r * alive).sum(-1).reshape(P, M).mean(-1))
    torch.testing.assert_close(out["J_q"], ((q * alive).sum(-1) / H).reshape(P, M).mean(-1))
    torch.testing.assert_close(out["J_pen"], ((r - 0.5 * u) * alive).sum(-1).reshape(P, M).mean(-1))
    # alive is 1 up to and including the terminating step, then 0
    assert ((alive[:, 1:] - alive[:, :-1]) <= 0).all()
    problem.q_average = "alive"
    alive_avg = problem.evaluate(theta, starts)["J_q"]
    assert (alive_avg <= out["J_q"] + 1e-6).all()  # q ≤ 0: dividing by fewer steps is more negative


def test_bad_modes():
    problem, _ = _setup()
    with pytest.raises(ValueError, match="valid choices: horizon, alive"):
        SMDPProblem(problem.env, problem.population, q_average="max")
    with pytest.raises(ValueError, match="valid choices: fused, env"):
        SMDPProblem(problem.env, problem.population, rollout="gpu")


class _ToyWorld(torch.nn.Module):
    """A 1-D task: reward −(a − 0.5)², no termination, q = −a² / 10 (prefers small actions)."""

    def forward(self, s, a):
        r = -(a - 0.5).pow(2).sum(-1, keepdim=True)
        q = -a.pow(2).sum(-1, keepdim=True) / 10
        return s, r, q, torch.zeros_like(r, dtype=torch.bool), torch.zeros_like(r)


def test_bies_learns_on_a_toy_smdp():
    from torchrl_bies.es.core import BiES, BiESConfig

    torch.manual_seed(0)
    model = GaussianEnsemble(2, 1, num_members=2, num_elites=2, hidden=(4,), weight_decay=(0.0, 0.0))
    env = SMDPEnv(model, torch.randn(10, 2), hopper, -1.0, 1.0, seed=0)
    env.set_world(_ToyWorld())
    policy = MLPPolicy(2, 1, hidden=(8,))
    problem = SMDPProblem(env, PolicyPopulation(policy), horizon=10, num_starts=2)
    es = BiES(policy.flat_parameters(), BiESConfig(num_pairs=16, num_elites=8, sigma=0.05, lr=0.03, seed=0,
                                                   grad_normalization="l2"))
    start = problem.evaluate(es.theta.expand(2, -1))["J_r"][0]
    for _ in range(60):
        out = problem.evaluate(es.ask())
        info = es.tell(out["J_r"], out["J_q"])
    end = problem.evaluate(es.theta.expand(2, -1))
    # the return improves a lot; the actions settle between the two optima (0 and 0.5)
    assert end["J_r"][0] > start + 1.0 and end["J_r"][0] > -1.0, (start, end)
    assert 0.0 < info["alpha"] < 1.0


def test_compiled_step_matches_eager_in_mean_mode():
    problem, theta = _setup()
    starts = problem.start_states(3)
    eager = problem.evaluate(theta, starts)
    compiled = SMDPProblem(problem.env, problem.population, horizon=25, num_starts=3, compile=True)
    out = compiled.evaluate(theta, starts)
    for k in eager:
        torch.testing.assert_close(out[k], eager[k], atol=1e-3, rtol=1e-3)


class _CountdownWorld(torch.nn.Module):
    """s[0] counts steps; a row terminates on its ``L``-th step (L = 4 + 3·s[1]); r = 1, q = −2 per step.
    Rows whose s[1] is negative diverge (q = −inf) on their first step."""

    def forward(self, s, a):
        nxt = s.clone()
        nxt[:, 0] += 1
        r = torch.ones(s.shape[0], 1)
        q = torch.full((s.shape[0], 1), -2.0)
        q[s[:, 1] < 0] = -float("inf")
        term = (nxt[:, :1] >= 4 + 3 * s[:, 1:2]) | (s[:, 1:2] < 0)
        return torch.where(term, s, nxt), r, q, term, torch.zeros_like(r)


def _countdown_problem(q_average, lengths_code, horizon=10):
    model = GaussianEnsemble(2, 1, num_members=2, num_elites=2, hidden=(4,), weight_decay=(0.0, 0.0))
    env = SMDPEnv(model, torch.zeros(4, 2), hopper, -1.0, 1.0, seed=0)
    env.set_world(_CountdownWorld())
    policy = MLPPolicy(2, 1, hidden=(4,))
    problem = SMDPProblem(env, PolicyPopulation(policy), horizon=horizon, num_starts=1, q_average=q_average)
    starts = torch.zeros(len(lengths_code), 1, 2)
    starts[:, 0, 1] = torch.tensor(lengths_code, dtype=torch.float32)
    theta = policy.flat_parameters().expand(len(lengths_code), -1)
    return problem, theta, starts


@pytest.mark.parametrize("rollout", ["fused", "env"])
def test_jq_of_a_truncated_rollout_under_each_q_average(rollout):
    """Lengths 4, 7, 10 (full) of H = 10 with q = −2 per step: ``horizon`` gives Σq/H = −2L/10 (falling
    early looks better), ``alive`` gives −2 whatever the length."""
    out = {}
    for q_average in ("horizon", "alive"):
        problem, theta, starts = _countdown_problem(q_average, [0.0, 1.0, 2.0, 5.0])
        problem.rollout = rollout
        out[q_average] = problem.evaluate(theta, starts)
    lengths = torch.tensor([4.0, 7.0, 10.0, 10.0])
    torch.testing.assert_close(out["horizon"]["length"], lengths)
    torch.testing.assert_close(out["horizon"]["J_q"], -2 * lengths / 10)
    torch.testing.assert_close(out["alive"]["J_q"], torch.full((4,), -2.0))
    torch.testing.assert_close(out["alive"]["J_r"], lengths)


@pytest.mark.parametrize("rollout", ["fused", "env"])
def test_a_diverged_rollout_makes_its_candidate_worst_on_every_objective(rollout):
    problem, theta, starts = _countdown_problem("alive", [0.0, -1.0, 2.0, 1.0])
    problem.rollout = rollout
    out = problem.evaluate(theta, starts)
    for key in ("J_r", "J_q", "J_pen"):
        assert torch.isneginf(out[key][1]) and torch.isfinite(out[key][[0, 2, 3]]).all(), key
    assert out["diverged"].tolist() == [0.0, 1.0, 0.0, 0.0]


def test_without_termination_horizon_and_alive_are_the_same_objective():
    """halfcheetah never terminates: every rollout lives H steps, so Σq/H and Σq/L are one number, bit for
    bit (the α study runs only the ``alive`` twin there)."""
    from torchrl_bies.models.termination import halfcheetah

    out = {}
    for q_average in ("horizon", "alive"):
        torch.manual_seed(0)
        model = GaussianEnsemble(OBS, ACT, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0.0, 0.0))
        env = SMDPEnv(model, torch.randn(30, OBS), halfcheetah, -1.0, 1.0, next_state="sample", seed=0)
        policy = MLPPolicy(OBS, ACT, hidden=(8,))
        problem = SMDPProblem(env, PolicyPopulation(policy), horizon=20, num_starts=3, q_average=q_average)
        out[q_average] = problem.evaluate(policy.flat_parameters() + 0.3 * torch.randn(6, policy.num_parameters))
    assert torch.equal(out["horizon"]["length"], torch.full((6,), 20.0))
    for key in ("J_r", "J_q", "J_pen"):
        assert torch.equal(out["horizon"][key], out["alive"][key]), key


def test_parallel_picks_the_rollout_workers_and_is_checked():
    """``parallel=blocks`` splits the population over the threads; ``intra_op`` leaves one block to torch's
    own threads; another value is refused by the config check, naming the choices."""
    from torchrl_bies.config import experiment_config
    from torchrl_bies.es.from_config import rollout_workers
    from torchrl_bies.validation import ConfigError, validate_run_config

    assert [rollout_workers(p, 2) for p in ("blocks", "intra_op")] == [2, 1]
    with pytest.raises(ValueError, match="valid choices: blocks, intra_op"):
        rollout_workers("processes", 2)
    assert experiment_config("hopper", "medium").parallel == "intra_op"  # the default: the faster one measured
    with pytest.raises(ConfigError, match="parallel"):
        validate_run_config(experiment_config("hopper", "medium", overrides=["parallel=processes"]))


@pytest.mark.parametrize("crn,next_state,diag_starts,workers", [
    ("none", "sample", None, 1), ("pairs", "sample", None, 2), ("population", "sample", None, 1),
    ("none", "mean", None, 1), ("none", "sample", 6, 1), ("pairs", "sample", 3, 2), ("none", "mean", 6, 1),
    ("none", "sample", 4, 1)])
def test_theta_beside_the_population_is_the_two_calls_bit_for_bit(crn, next_state, diag_starts, workers):
    """``evaluate_with_theta`` (θ's rows in the population's rollout) gives exactly ``evaluate_theta`` then
    ``evaluate``: every objective, θ's every diagnostic and the generators' end state; a ``diag_starts`` that
    is no multiple of ``num_starts`` (4 against 3) takes the two calls' own path."""
    problem, theta = _setup(next_state=next_state, horizon=40, crn=crn, diag_starts=diag_starts,
                            workers=workers)
    centre = theta[0] + 0.01
    state = problem.state_dict()
    model = problem.evaluate_theta(centre)
    out = problem.evaluate(theta)
    rng = str(problem.env.rng_state())
    problem.load_state_dict(state)
    out2, model2 = problem.evaluate_with_theta(theta, centre)
    assert str(problem.env.rng_state()) == rng
    assert model2 == model  # floats, exactly
    assert out2.keys() == out.keys()
    for k in out:
        assert torch.equal(out[k], out2[k]), k
    assert out["length"].min() < 40  # some rows fell: the comparison covers compaction


def test_theta_beside_the_population_runs_one_rollout(monkeypatch):
    """The merged call steps H times once, not once for the population and again for θ."""
    problem, theta = _setup(next_state="sample", horizon=40, diag_starts=6)
    calls = []
    run = problem._run
    monkeypatch.setattr(problem, "_run", lambda *a: calls.append(a[1].shape) or run(*a))
    problem.evaluate_with_theta(theta, theta[0])
    assert len(calls) == 1 and calls[0][0] == 6 + 2 + 2 * 2  # the population, θ's 6 starts, its 2 × 6 member rows


@pytest.mark.parametrize("num_starts,diag_starts", [(2, 8), (1, 4), (4, 8)])
def test_theta_rides_along_only_where_its_policy_rows_keep_their_bits(num_starts, diag_starts):
    """With ``diag_starts``, θ's rows run as candidates of ``num_starts`` rows: where the policy's kernels give
    them other bits at that shape (MKL's Intel path at 1 or 2 rows per candidate), ``merges_theta`` says no and
    ``evaluate_with_theta`` is the two calls; wherever it merges, θ's numbers are the two calls' bits."""
    torch.manual_seed(0)
    model = GaussianEnsemble(11, 3, num_members=7, num_elites=5, hidden=(64, 64), weight_decay=(0.0,) * 3)
    env = SMDPEnv(model, torch.randn(30, 11) * 0.1, hopper, -1.0, 1.0, next_state="sample", seed=0)
    policy = MLPPolicy(11, 3, hidden=(64, 64))
    problem = SMDPProblem(env, PolicyPopulation(policy), horizon=30, num_starts=num_starts, crn="pairs",
                          diag_starts=diag_starts)
    theta = policy.flat_parameters() + 0.1 * torch.randn(16, policy.num_parameters)
    state = problem.state_dict()
    model_alone, out = problem.evaluate_theta(theta[0]), problem.evaluate(theta)
    problem.load_state_dict(state)
    out2, model2 = problem.evaluate_with_theta(theta, theta[0])
    assert model2 == model_alone
    for k in out:
        assert torch.equal(out[k], out2[k]), k
