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
