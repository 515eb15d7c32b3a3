"""The trade-off study's pieces: common random numbers, scale-fixed gradients, the constrained weight, CAGrad,
step-size decay, the member-wise lower confidence bound and θ's fixed-draw diagnostics."""
import pytest
import torch

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.es.core import BiES, BiESConfig, cagrad_direction, dual_ascent, objective_gradient
from torchrl_bies.es.problem import SMDPProblem, lower_confidence_bound
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import hopper
from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation
from torchrl_bies.config import CONFIG_DIR

OBS, ACT = 11, 3


def _problem(horizon=60, members=3, elites=2, **kw):
    torch.manual_seed(0)
    model = GaussianEnsemble(OBS, ACT, num_members=members, num_elites=elites, hidden=(16,), weight_decay=(0.0, 0.0))
    with torch.no_grad():
        model.head.weight.mul_(0.05)
        model.max_logvar.fill_(-6.0)  # noise small enough for rows to live a while, large enough to matter
    init = torch.randn(30, OBS) * 0.005
    init[:, 0] = 0.7 + torch.rand(30) * 0.2
    env = SMDPEnv(model, init, hopper, -1.0, 1.0, next_state="sample", seed=0)
    policy = MLPPolicy(OBS, ACT, hidden=(8,))
    problem = SMDPProblem(env, PolicyPopulation(policy), horizon=horizon, num_starts=3, **kw)
    theta = policy.flat_parameters() + 0.3 * torch.randn(3, policy.num_parameters)
    return problem, theta


@pytest.mark.parametrize("crn", ["pairs", "population"])
def test_identical_candidates_get_identical_objectives_under_crn(crn):
    problem, theta = _problem(crn=crn)
    out = problem.evaluate(torch.cat([theta, theta]))  # candidate k and k + 3 are the same policy: ε = 0
    for key in ("J_r", "J_q", "J_pen", "length"):
        assert torch.equal(out[key][:3], out[key][3:]), key
    assert (out["length"] > 1).all() and (out["length"] < 60).any()  # the noise matters: rows fall at varied times


def test_without_crn_a_pair_of_identical_candidates_differs():
    problem, theta = _problem(crn="none")
    out = problem.evaluate(torch.cat([theta, theta]))
    assert not torch.equal(out["J_r"][:3], out["J_r"][3:])  # the test above can fail


def test_population_crn_shares_starts_and_draws_across_all_candidates():
    problem, theta = _problem(crn="population")
    starts = problem.start_states(3)
    assert all(torch.equal(starts[0], starts[k]) for k in range(6))
    same = theta[:1].expand(6, -1)
    out = problem.evaluate(same)
    assert torch.equal(out["J_r"], out["J_r"][:1].expand(6))


def test_crn_needs_the_fused_path_and_valid_modes():
    problem, _ = _problem()
    with pytest.raises(ValueError, match="valid choices: none, pairs, population"):
        SMDPProblem(problem.env, problem.population, crn="all")
    with pytest.raises(ValueError, match="rollout='fused'"):
        SMDPProblem(problem.env, problem.population, crn="pairs", rollout="env")


def test_lower_confidence_bound_by_hand_on_a_three_member_toy():
    j = torch.tensor([[3.0, 5.0, 10.0], [1.0, 1.0, 1.0], [2.0, -float("inf"), 1.0]])
    mean, std = 6.0, ((9 + 1 + 16) / 3) ** 0.5  # members 3, 5, 10: deviations −3, −1, 4
    lcb = lower_confidence_bound(j, 2.0)
    assert lcb[0].item() == pytest.approx(mean - 2 * std, rel=1e-5)  # float32
    assert lcb[1].item() == 1.0 and lcb[2].item() == -float("inf")


def test_member_returns_are_each_members_own_mdp():
    """Member k's MDP steps with member k's Gaussian only: one elite per row, with every member the same noise;
    here members differ, so their returns differ, and the LCB objective is computed from them."""
    problem, theta = _problem(members=3, elites=3, lcb_k=1.0, crn="pairs")
    with torch.no_grad():  # make the members clearly different
        for p in problem.env.world.ensemble.parameters():
            p.add_(0.05 * torch.randn_like(p))
    cand = torch.cat([theta, theta])
    starts, state = problem.start_states(3), problem.state_dict()
    members = problem.member_returns(cand, starts)
    assert members.shape == (6, 3) and torch.equal(members[:3], members[3:])
    assert (members.std(-1) > 0).all()
    problem.load_state_dict(state)
    out = problem.evaluate(cand, starts)
    torch.testing.assert_close(out["J_r_members"], members)
    torch.testing.assert_close(out["J_r"], members.mean(-1))
    torch.testing.assert_close(out["J_r_lcb"], lower_confidence_bound(members, 1.0))
    # by hand for one member: fix member 1's Gaussian in every row and the noise of the draws
    world = problem.env.world
    gen = torch.Generator().manual_seed(5)
    starts = problem.env.init_states[:2].unsqueeze(0)  # [1, 2, obs]
    j_all = problem._member_objectives(theta[:1], starts, gen)["J_r_members"][0]
    gen = torch.Generator().manual_seed(5)
    noise_seq = [world.draw(2, gen)[1] for _ in range(problem.horizon)]
    s, alive, total = starts[0].clone(), torch.ones(2, dtype=torch.bool), torch.zeros(2)
    for t in range(problem.horizon):
        a = problem.population(theta[:1], s.unsqueeze(0))[0]
        nxt, r, q, term, u = world(s, a, None, (world.ensemble.elites[1].repeat(2), noise_seq[t]))
        total += torch.where(alive, r.squeeze(-1), torch.zeros(2))
        alive = alive & ~term.squeeze(-1)
        s = torch.where(alive.unsqueeze(-1), nxt, s)
    torch.testing.assert_close(j_all[1], total.mean(), atol=1e-5, rtol=1e-5)


def test_theta_diagnostics_use_fixed_draws_and_leave_the_env_generators_alone():
    problem, theta = _problem(diag_starts=5, crn="pairs")
    state = problem.state_dict()
    a = problem.evaluate_theta(theta[0])
    b = problem.evaluate_theta(theta[0])
    assert a == b and {"J_r_member_min", "J_r_member_max", "J_r_member_std", "J_r_lcb"} <= a.keys()
    assert a["J_r_member_min"] <= a["J_r_lcb"] + 1e-6 or a["J_r_member_std"] == 0
    after = problem.state_dict()
    assert torch.equal(state["env_rng"]["transition"], after["env_rng"]["transition"])
    plain, _ = _problem()
    first, second = plain.evaluate_theta(theta[0]), plain.evaluate_theta(theta[0])
    assert first["J_r"] != second["J_r"]  # one pair of fresh draws: noisy, which the fixed draws remove


def test_dual_ascent_rises_when_violated_and_falls_with_slack():
    """Hand-made objectives: J^q_0 = −1, δ = 1, so the bound is −2; λ rises while J^q < −2 and falls above it."""
    es = BiES(torch.zeros(4), BiESConfig(num_pairs=4, num_elites=2, sigma=0.1, lr=0.01, optimizer="sgd",
                                         grad_normalization="ars", weighting="constrained", constraint_delta=1.0,
                                         dual_lr=0.5, multiplier_init=1.0, seed=0))
    lams, alphas = [], []
    for jq_level in (-1.0, -1.0, -3.0, -3.0, -3.0, -1.5):
        x = es.ask()
        info = es.tell(-(x - 1).pow(2).sum(-1), jq_level - 0.01 * x.pow(2).sum(-1))
        lams.append(info["multiplier"])
        alphas.append(info["alpha"])
        assert info["J_q_bound"] == pytest.approx(-2.0, rel=1e-3)
    assert lams[1] < lams[0] < 1.0  # slack: falls
    assert lams[4] > lams[3] > lams[2]  # violated: rises
    assert lams[5] < lams[4]  # slack again
    assert all(a == pytest.approx(1 / (1 + lam)) for a, lam in zip(alphas, lams))
    assert dual_ascent(0.0, -1.0, -2.0, 0.5) == 0.0  # projected: never negative


def test_the_median_budget_ignores_a_few_outlier_rollouts_that_move_the_mean():
    """``constrained_median``: the same dual ascent on the population's median J^q. Hand-made objectives: every
    candidate's J^q is −1 but three outliers at −1000, so the mean crosses the bound (−2) and λ rises; the median
    stays at −1 (slack) and λ falls. Without outliers the two rules take (nearly) the same steps."""
    def run(weighting, outliers):
        es = BiES(torch.zeros(4), BiESConfig(num_pairs=4, num_elites=2, sigma=0.1, lr=0.01, optimizer="sgd",
                                             grad_normalization="ars", weighting=weighting, constraint_delta=1.0,
                                             dual_lr=0.5, multiplier_init=1.0, seed=0))
        lams = []
        for it in range(3):
            x = es.ask()
            j_q = -1.0 - 0.001 * x.pow(2).sum(-1)
            if it > 0 and outliers:
                j_q[:outliers] = -1000.0
            lams.append(es.tell(-(x - 1).pow(2).sum(-1), j_q)["multiplier"])
        return lams, es.theta
    mean, _ = run("constrained", 3)
    median, _ = run("constrained_median", 3)
    assert mean[2] > mean[1] and median[2] < median[1] < 1.0
    # outliers in the first population: the mean's J^q_0 (hence its bound) moves with them, the median's does not
    for weighting, reference in (("constrained", -375.625), ("constrained_median", -1.0)):
        es = BiES(torch.zeros(4), BiESConfig(num_pairs=4, num_elites=2, sigma=0.1, lr=0.01, optimizer="sgd",
                                             grad_normalization="ars", weighting=weighting, seed=0))
        x = es.ask()
        j_q = torch.full((8,), -1.0)
        j_q[:3] = -1000.0
        es.tell(-(x - 1).pow(2).sum(-1), j_q)
        assert es.q_reference == pytest.approx(reference), weighting
    (a, theta_a), (b, theta_b) = run("constrained", 0), run("constrained_median", 0)
    assert a == pytest.approx(b, abs=1e-4) and torch.allclose(theta_a, theta_b, atol=1e-5)


def test_scale_fixed_gradient_keeps_the_first_scale_so_its_norm_carries_the_signal():
    es = BiES(torch.zeros(20), BiESConfig(num_pairs=8, num_elites=4, sigma=0.1, lr=0.01, optimizer="sgd",
                                          grad_normalization="ars_initial", seed=0))
    x = es.ask()
    es.tell(-(x - 1).pow(2).sum(-1), None)
    first = es.scales["r"]
    x = es.ask()
    info = es.tell(-0.01 * (x - 1).pow(2).sum(-1), None)  # the objective's differences shrink 100×
    assert es.scales["r"] == first and info["scale_r"] == first
    n, eps = 8, None
    # the per-iteration ARS scaling would have given a unit-free gradient of the same norm as before
    x = es.ask()
    eps = es._eps.clone()
    j = -0.01 * (x - 1).pow(2).sum(-1)
    g_ars, _, _ = objective_gradient(j[:n], j[n:], eps, 4, es.sigma, "ars")
    g_fix, _, _ = objective_gradient(j[:n], j[n:], eps, 4, es.sigma, "ars_initial", first)
    assert g_fix.norm() < 0.1 * g_ars.norm()


def test_ema_scale_moves_slowly():
    es = BiES(torch.zeros(20), BiESConfig(num_pairs=8, num_elites=4, sigma=0.1, lr=0.01, optimizer="sgd",
                                          grad_normalization="ars_ema", scale_ema=0.1, seed=0))
    x = es.ask()
    es.tell(-(x - 1).pow(2).sum(-1), None)
    first = es.scales["r"]
    x = es.ask()
    es.tell(-100 * (x - 1).pow(2).sum(-1), None)
    assert first < es.scales["r"] < 0.1 * 100 * first + first  # 0.9 · s + 0.1 · (≈100 s)


def test_cagrad_is_a_common_ascent_direction_and_the_average_at_c_zero():
    torch.manual_seed(0)
    for _ in range(20):
        g_r, g_q = torch.randn(30), torch.randn(30)
        d, alpha = cagrad_direction(g_r, g_q, c=0.5)
        assert 0 <= alpha <= 1
        if g_r @ g_q > -0.5 * g_r.norm() * g_q.norm():  # not too opposed: CAGrad improves both
            assert d @ g_r > 0 and d @ g_q > 0
    d0, a0 = cagrad_direction(g_r, g_q, c=0.0)
    torch.testing.assert_close(d0, 0.5 * (g_r + g_q))
    assert float(a0) == pytest.approx(0.5)


def test_lr_and_sigma_decay_and_resume():
    cfg = BiESConfig(num_pairs=4, num_elites=2, sigma=0.1, lr=0.01, optimizer="sgd", lr_decay=0.9, sigma_decay=0.5,
                     weighting="constrained", grad_normalization="ars_initial", seed=0)
    es = BiES(torch.zeros(6), cfg)
    rows = []
    for t in range(3):
        x = es.ask()
        assert (x[:4] - es.theta).abs().max() <= 0.1 * 0.5 ** t * 10
        info = es.tell(-(x - 1).pow(2).sum(-1), -x.pow(2).sum(-1))
        rows.append(info)
        assert info["lr"] == pytest.approx(0.01 * 0.9 ** t) and info["sigma"] == pytest.approx(0.1 * 0.5 ** t)
    state = es.state_dict()
    twin = BiES(torch.zeros(6), cfg)
    twin.load_state_dict(state)
    for a, b in ((es, twin),):
        xa, xb = a.ask(), b.ask()
        assert torch.equal(xa, xb)
        ia = a.tell(-(xa - 1).pow(2).sum(-1), -xa.pow(2).sum(-1))
        ib = b.tell(-(xb - 1).pow(2).sum(-1), -xb.pow(2).sum(-1))
        assert ia["multiplier"] == ib["multiplier"] and torch.equal(a.theta, b.theta)


def test_bad_tradeoff_config():
    with pytest.raises(ValueError, match="valid choices: mgda, constrained, constrained_median, cagrad"):
        BiESConfig(weighting="pcgrad")
    with pytest.raises(ValueError, match="lr_decay must be in"):
        BiESConfig(lr_decay=0.0)


@pytest.mark.parametrize("variant", ["bies_smf_sgd", "bies_con_sgd", "bies_smf_adam", "bies_con_adam", "bies_con_adam_lcb",
                                     "bies_cagrad_adam", "bies_smf_sgd_nocrn", "bies_con_adam_nocrn"])
def test_es_wp_faces_each_variant_in_its_own_optimiser_family(variant):
    """Table 3's comparison is between objectives: the ES w/p a variant faces steps with the same optimiser,
    step size and decay, the same perturbations, and (for the CRN variants) the same common random numbers."""

    from hydra import compose, initialize_config_dir

    from torchrl_bies.evaluation.tradeoff import same_family_baseline

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        v = compose("config", overrides=[f"algo={variant}"]).algo
        base = same_family_baseline(dict(v), variant)
        b = compose("config", overrides=[f"algo={base}"]).algo
    assert b.objective == "penalized" and v.objective in ("bi", "lcb")
    for key in ("optimizer", "lr", "lr_decay", "sigma", "sigma_decay", "num_pairs", "num_elites", "horizon",
                "iterations", "diag_starts"):
        assert v[key] == b[key], (key, v[key], b[key])
    if v.crn != "none":
        assert b.crn == v.crn
