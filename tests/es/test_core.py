"""BiES core: MGDA α vs brute force, elite selection, ES gradient direction, learning, resume."""
import pytest
import torch

from torchrl_bies.es.core import BiES, BiESConfig, elite_gradient, elite_indices, mgda_alpha


def _brute_alpha(g1, g2, n=200001):
    a = torch.linspace(0, 1, n, dtype=torch.float64)
    norms = (a[:, None] * g1 + (1 - a[:, None]) * g2).norm(dim=-1)
    return a[norms.argmin()]


@pytest.mark.parametrize("seed", range(8))
def test_alpha_matches_brute_force_minimiser(seed):
    g = torch.Generator().manual_seed(seed)
    g1, g2 = torch.randn(2, 10, generator=g, dtype=torch.float64)
    assert abs(float(mgda_alpha(g1, g2)) - float(_brute_alpha(g1, g2))) < 1e-4


def test_alpha_clipped_cases_and_equal_gradients():
    g1 = torch.tensor([1.0, 0.0], dtype=torch.float64)
    # g2 = 3 g1: the minimum over all α would be outside [0, 1] -> clipped to 1 (take the smaller g1)
    assert float(mgda_alpha(g1, 3 * g1)) == 1.0 == float(_brute_alpha(g1, 3 * g1))
    assert float(mgda_alpha(3 * g1, g1)) == 0.0 == float(_brute_alpha(3 * g1, g1))
    assert float(mgda_alpha(g1, g1)) == 0.5  # zero denominator: any α, guarded
    assert float(mgda_alpha(torch.zeros(3), torch.zeros(3))) == 0.5
    orth = mgda_alpha(torch.tensor([1.0, 0.0]), torch.tensor([0.0, 2.0]))
    assert abs(float(orth) - 0.8) < 1e-6  # ||αe1 + (1−α)2e2||² minimised at α = 4/5


def test_elite_indices_pick_best_pairs_by_max():
    j_plus = torch.tensor([1.0, 5.0, 0.0, 2.0, -1.0])
    j_minus = torch.tensor([4.0, 0.0, 0.5, 2.5, 6.0])
    assert elite_indices(j_plus, j_minus, 3).tolist() == [4, 1, 0]  # max: 4, 5, 0.5, 2.5, 6


def test_elite_gradient_formula():
    eps = torch.eye(3)
    g, top = elite_gradient(torch.tensor([3.0, 1.0, 0.0]), torch.tensor([1.0, 2.0, 0.0]), eps, 2, sigma=0.5)
    # top pairs 0 and 1: (3-1) e0 + (1-2) e1, / (2 * 2 * 0.5)
    assert top.tolist() == [0, 1] and torch.allclose(g, torch.tensor([1.0, -0.5, 0.0]))


def test_es_gradient_of_quadratic_points_the_right_way():
    d = 20
    target = torch.linspace(-1, 1, d)
    es = BiES(torch.zeros(d), BiESConfig(num_pairs=4000, num_elites=4000, sigma=0.01, seed=0))
    x = es.ask()
    f = -(x - target).pow(2).sum(-1)
    n = es.cfg.num_pairs
    g, _ = elite_gradient(f[:n], f[n:], es._eps, n, es.cfg.sigma)
    true = 2 * target  # ∇ of −||θ − t||² at θ = 0
    assert float(torch.nn.functional.cosine_similarity(g, true, dim=0)) > 0.9


def test_bi_objective_sphere_reaches_pareto_set():
    """Two spheres: MGDA steps land between their optima (the Pareto set is the segment)."""
    a, b = torch.tensor([1.0, 0.0]), torch.tensor([0.0, 1.0])
    es = BiES(torch.tensor([-2.0, -2.0]), BiESConfig(num_pairs=50, num_elites=25, sigma=0.05, lr=0.05, seed=1))
    for _ in range(300):
        x = es.ask()
        info = es.tell(-(x - a).pow(2).sum(-1), -(x - b).pow(2).sum(-1))
    t = es.theta
    assert abs(float(t.sum()) - 1.0) < 0.15 and (t > -0.15).all() and (t < 1.15).all()
    assert 0.0 <= info["alpha"] <= 1.0


def test_fixed_alpha_and_bad_config():
    es = BiES(torch.zeros(3), BiESConfig(num_pairs=4, num_elites=2, alpha=1.0))
    x = es.ask()
    assert es.tell(x.sum(-1), -x.sum(-1))["alpha"] == 1.0
    with pytest.raises(ValueError, match="num_elites must be in 1..num_pairs=4"):
        BiESConfig(num_pairs=4, num_elites=5)
    with pytest.raises(ValueError, match="valid choices: adam, sgd"):
        BiESConfig(optimizer="lbfgs")
    with pytest.raises(RuntimeError, match="tell\\(\\) before ask\\(\\)"):
        BiES(torch.zeros(3), BiESConfig(num_pairs=4, num_elites=2)).tell(torch.zeros(8), None)


def test_state_dict_resume_gives_identical_trajectory():
    def f(x):
        return -(x - 3).pow(2).sum(-1)

    cfg = BiESConfig(num_pairs=8, num_elites=4, sigma=0.1, lr=0.1, seed=3)
    full = BiES(torch.zeros(4), cfg)
    for _ in range(10):
        full.tell(f(full.ask()), None)
    first = BiES(torch.zeros(4), cfg)
    for _ in range(4):
        first.tell(f(first.ask()), None)
    state = first.state_dict()
    resumed = BiES(torch.zeros(4), cfg)
    resumed.load_state_dict(state)
    for _ in range(6):
        resumed.tell(f(resumed.ask()), None)
    assert torch.equal(resumed.theta, full.theta) and resumed.iteration == 10


# -- gradient normalisation (issue #8) ----------------------------------------------------------------------------
def test_ars_gradient_matches_a_hand_computation():
    from torchrl_bies.es.core import elite_statistics, objective_gradient

    eps = torch.tensor([[1.0, 0.0, 2.0], [0.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    j_plus, j_minus = torch.tensor([4.0, 0.0, 1.0]), torch.tensor([2.0, 3.0, 1.5])
    # ranks by max(J+, J-): 4, 3, 1.5 -> top 2 = pairs 0, 1; elite values {4, 2, 0, 3}
    values = torch.tensor([4.0, 2.0, 0.0, 3.0])
    sigma_r = ((values - values.mean()) ** 2).mean().sqrt()  # ARS: np.std, ddof 0
    hand = (2.0 * eps[0] + (-3.0) * eps[1]) / (2 * sigma_r)  # 1/(b σ_R) Σ Δ_k ε_k, b = 2
    g, top, stats = objective_gradient(j_plus, j_minus, eps, 2, sigma=0.1, normalization="ars")
    assert top.tolist() == [0, 1]
    torch.testing.assert_close(g, hand)
    torch.testing.assert_close(stats["sigma_R"], sigma_r)
    # κ = 4 Var(pair means) / mean(Δ²): pair means 3 and 1.5, Δ = 2 and -3
    torch.testing.assert_close(stats["kappa"], torch.tensor(4 * 0.5625 / 6.5))
    torch.testing.assert_close(elite_statistics(j_plus, j_minus, top)["kappa"], stats["kappa"])
    # ARS's gradient is unit-free: scaling the objective by 1000 changes nothing
    g1000, _, _ = objective_gradient(1000 * j_plus, 1000 * j_minus, eps, 2, sigma=0.1, normalization="ars")
    torch.testing.assert_close(g1000, g)
    # every elite value equal: σ_R = 0 is guarded (g = 0, not NaN)
    g0, _, _ = objective_gradient(torch.ones(3), torch.ones(3), eps, 2, sigma=0.1, normalization="ars")
    assert torch.equal(g0, torch.zeros(3))
    with pytest.raises(ValueError, match="valid choices: none, ars, ars_initial, ars_ema, l2"):
        objective_gradient(j_plus, j_minus, eps, 2, 0.1, "rank")


def test_ars_norm_ratio_follows_kappa_and_alpha_is_not_one_half():
    """Two objectives of very different scale and signal: with ``ars`` the scale is gone
    (||g^r||/||g^q|| ≈ √((1+κ_q)/(1+κ_r))) and α moves away from 0.5; ``none`` follows the scales."""
    from torchrl_bies.es.core import objective_gradient

    d, n = 20_000, 32
    g = torch.Generator().manual_seed(0)
    eps = torch.randn(n, d, generator=g, dtype=torch.float64)
    w_r, w_q = torch.randn(2, d, generator=g, dtype=torch.float64) / d ** 0.5
    # J^r: large scale, almost pure signal (κ ≈ 0); J^q: tiny scale, another direction, pair means
    # dominated by a noise shared within each pair (the pair's start states): κ large
    j_r_plus, j_r_minus = 1e4 * (eps @ w_r), -1e4 * (eps @ w_r)
    shared = 3.0 * torch.randn(n, generator=g, dtype=torch.float64)
    j_q_plus, j_q_minus = 1e-3 * (eps @ w_q + shared), 1e-3 * (-(eps @ w_q) + shared)
    b = 16
    g_r, _, s_r = objective_gradient(j_r_plus, j_r_minus, eps, b, 0.02, "ars")
    g_q, _, s_q = objective_gradient(j_q_plus, j_q_minus, eps, b, 0.02, "ars")
    predicted = ((1 + s_q["kappa"]) / (1 + s_r["kappa"])).sqrt()
    assert float(s_q["kappa"]) > 5 * float(s_r["kappa"]) + 1
    assert abs(float(g_r.norm() / g_q.norm()) / float(predicted) - 1) < 0.1
    alpha = float(mgda_alpha(g_r, g_q))
    # near-orthogonal directions: α = ||g^q||² / (||g^r||² + ||g^q||²) = (1 + κ_r) / (2 + κ_r + κ_q)
    k_r, k_q = float(s_r["kappa"]), float(s_q["kappa"])
    assert abs(alpha - (1 + k_r) / (2 + k_r + k_q)) < 0.05
    assert 0.02 < alpha < 0.4, alpha  # min-norm: the weight goes to J^q, whose antithetic signal is weaker
    raw_r, _, _ = objective_gradient(j_r_plus, j_r_minus, eps, b, 0.02, "none")
    raw_q, _, _ = objective_gradient(j_q_plus, j_q_minus, eps, b, 0.02, "none")
    assert float(mgda_alpha(raw_r, raw_q)) < 1e-6  # the paper as printed: α ≈ 0, g^q alone


def test_diverged_candidates_are_never_elites_and_nan_is_an_error():
    d, n = 6, 8
    es = BiES(torch.zeros(d), BiESConfig(num_pairs=n, num_elites=4, sigma=0.1, lr=0.1, seed=0))
    es.ask()
    j_r = torch.arange(2 * n, dtype=torch.float32)
    j_q = -torch.arange(2 * n, dtype=torch.float32).flip(0)
    bad = [3, 3 + n, 5]  # pair 3 diverged in both candidates, candidate 5 alone
    j_r[bad] = -float("inf")
    j_q[bad] = -float("inf")
    info = es.tell(j_r, j_q)
    assert 3 not in info["elites_r"] and 3 not in info["elites_q"]
    assert info["diverged"] == 3 and torch.isfinite(es.theta).all()
    # a candidate at -inf ranks below every finite one, even the worst of them
    es.ask()
    j = torch.full((2 * n,), -1e30)
    j[0] = j[n] = -float("inf")
    assert 0 not in es.tell(j, None)["elites_r"]
    for value in (float("nan"), float("inf")):
        es.ask()
        j = torch.zeros(2 * n)
        j[1] = value
        with pytest.raises(ValueError, match="NaN or \\+inf"):
            es.tell(j, None)
    es.ask()
    with pytest.raises(ValueError, match="diverged"):
        es.tell(torch.full((2 * n,), -float("inf")), None)


@pytest.mark.parametrize("normalization", ["none", "ars", "l2"])
def test_sgd_step_is_a_common_ascent_direction(normalization):
    """The plain step (Eq. 5) moves θ along g = αg^r + (1−α)g^q with g·g^r ≥ ||g||² and g·g^q ≥ ||g||² (MGDA)."""
    from torchrl_bies.es.core import objective_gradient

    d, n = 50, 16
    es = BiES(torch.zeros(d), BiESConfig(num_pairs=n, num_elites=8, sigma=0.1, lr=0.01, optimizer="sgd",
                                         grad_normalization=normalization, seed=3))
    x = es.ask()
    eps = es._eps.clone()
    j_r = -(x - 1).pow(2).sum(-1)
    j_q = -(x + torch.linspace(-1, 1, d)).pow(2).sum(-1) * 1e-3
    es.tell(j_r, j_q)
    step = es.theta / es.cfg.lr
    g_r, _, _ = objective_gradient(j_r[:n], j_r[n:], eps, 8, 0.1, normalization)
    g_q, _, _ = objective_gradient(j_q[:n], j_q[n:], eps, 8, 0.1, normalization)
    sq = float(step @ step)
    assert float(step @ g_r) >= sq * (1 - 1e-4) and float(step @ g_q) >= sq * (1 - 1e-4)


def test_a_step_that_makes_theta_non_finite_stops_the_run():
    es = BiES(torch.zeros(4), BiESConfig(num_pairs=4, num_elites=2, sigma=0.1, lr=1e38, optimizer="sgd", seed=0))
    x = es.ask()
    with pytest.raises(FloatingPointError, match="non-finite at iteration 1"):
        es.tell(-(x - 1e3).pow(2).sum(-1), None)


@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_step_norm_is_how_far_theta_moved(optimizer):
    """``step_norm`` = ||θ_{t+1} − θ_t||: lr·||g|| for SGD; lr·√d for Adam's first step (m̂/√v̂ = ±1 per coordinate)."""
    d, n = 30, 8
    es = BiES(torch.zeros(d), BiESConfig(num_pairs=n, num_elites=4, sigma=0.1, lr=0.01, optimizer=optimizer,
                                         grad_normalization="ars", seed=1))
    before = es.theta.clone()
    x = es.ask()
    info = es.tell(-(x - 2).pow(2).sum(-1), -(x - torch.linspace(-1, 3, d)).pow(2).sum(-1))
    moved = float((es.theta - before).norm())
    assert info["step_norm"] == pytest.approx(moved, rel=1e-6) and moved > 0
    expected = 0.01 * info["grad_norm"] if optimizer == "sgd" else 0.01 * d ** 0.5
    assert info["step_norm"] == pytest.approx(expected, rel=1e-4)
