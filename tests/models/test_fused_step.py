"""The fused training step (``TrainConfig.step="fused"``) is the autograd step up to float rounding."""
import pytest
import torch
from tensordict import TensorDict

from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.fused_step import FusedTrainStep
from torchrl_bies.models.trainer import TrainConfig, fit_ensemble


def _model(seed=0, **kw):
    torch.manual_seed(seed)
    kw = {"num_members": 3, "num_elites": 2, "hidden": (16, 16), "weight_decay": (1e-2, 2e-2, 3e-2), **kw}
    return GaussianEnsemble(4, 2, **kw)


def _rows(n=600, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 4, generator=g)
    act = torch.rand(n, 2, generator=g) * 2 - 1
    nxt = obs + 0.1 * torch.cat([act, obs[:, :1] * act[:, :1], -obs[:, 3:]], -1)
    return TensorDict({"observation": obs, "action": act,
                       "next": {"observation": nxt, "reward": obs[:, :1] - act[:, :1] ** 2}}, [n])


@pytest.mark.parametrize("decay", [(1e-2, 2e-2, 3e-2), (0.0, 0.0, 0.0)])
def test_gradients_and_loss_are_autograds(decay):
    """Every parameter's gradient (weight decay included, as Adam adds it) and the loss match autograd's."""
    reference, model = _model(weight_decay=decay), _model(weight_decay=decay)
    x, y = torch.randn(200, 6) * 2 + 1, torch.randn(200, 5)
    for m in (reference, model):
        m.set_input_stats(x)
        with torch.no_grad():  # logvars near their bounds, so that both softplus branches carry gradient
            m.max_logvar.fill_(0.1)
            m.min_logvar.fill_(-0.5)
            for i, lin in enumerate([*m.layers, m.head]):  # biases off zero: weight decay must not reach them
                lin.bias.copy_(torch.linspace(-1, 1, lin.bias.numel()).view_as(lin.bias) * (i + 1))
    step = FusedTrainStep(model, lr=1e-3)
    rows = torch.randint(200, (3, 32))
    loss, _ = reference.nll_loss(x[rows], y[rows])
    loss.backward()
    fused_loss = step.gradients(step.table(x, y), rows)
    torch.testing.assert_close(fused_loss, loss.detach(), rtol=1e-5, atol=1e-6)
    for lin, ref, block, d in zip(step.linears, [*reference.layers, reference.head], step.grad_blocks, decay):
        # Adam adds decay · θ to the whole block: the weights' decay gradient, and the bias row's share back
        torch.testing.assert_close(block[:, :-1] + d * lin.weight, ref.weight.grad, rtol=1e-4, atol=1e-6)
        torch.testing.assert_close(block[:, -1:] + d * lin.bias, ref.bias.grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(step.grad_max, reference.max_logvar.grad, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(step.grad_min, reference.min_logvar.grad, rtol=1e-4, atol=1e-6)
    assert reference.max_logvar.grad.abs().min() > 1e-3  # the bound terms were exercised, not just ±c


def test_a_short_training_ends_at_the_autograd_trainings_model():
    """A few epochs of ``fit_ensemble`` with either step: the same weights up to float rounding, the same
    holdout MSE per member within 0.1 %, the same elites; the fused model owns contiguous parameters."""
    models, reports = [], []
    for step in ("autograd", "fused"):
        models.append(_model())
        reports.append(fit_ensemble(models[-1], _rows(), TrainConfig(max_epochs=3, max_holdout=100, batch_size=64,
                                                                     step=step), progress=False))
    (a, b), (ra, rb) = models, reports
    for (k, v), (_, w) in zip(a.state_dict().items(), b.state_dict().items()):
        torch.testing.assert_close(w, v, rtol=1e-3, atol=1e-5, msg=k)
    torch.testing.assert_close(torch.tensor(rb.holdout_mse), torch.tensor(ra.holdout_mse), rtol=1e-3, atol=0)
    assert ra.elites == rb.elites
    assert [h["train_loss"] for h in rb.history] == pytest.approx([h["train_loss"] for h in ra.history], rel=1e-4)
    assert all(p.is_contiguous() and p.untyped_storage().nbytes() == p.numel() * 4 for p in b.parameters())


def test_the_fused_step_is_a_real_optimisation_step():
    """A step moves every parameter (so the gradients reach Adam) and a run of steps lowers the loss."""
    model = _model()
    x, y = torch.randn(300, 6), torch.randn(300, 5) * 0.1
    model.set_input_stats(x)
    step = FusedTrainStep(model, lr=1e-2)
    table, before = step.table(x, y), [p.detach().clone() for p in model.parameters()]
    g = torch.Generator().manual_seed(0)
    losses = [float(step(table, torch.randint(300, (3, 64), generator=g))) for _ in range(60)]
    assert all((p != q).any() for p, q in zip(model.parameters(), before))
    assert sum(losses[-10:]) < sum(losses[:10]) - 1.0, losses


def test_a_killed_fused_training_resumes_to_the_same_model(tmp_path, monkeypatch):
    """The fused step's checkpoint (its optimiser over the flat blocks) resumes bit for bit."""
    rows, cfg, ckpt = _rows(), TrainConfig(max_epochs=4, max_holdout=100, batch_size=64, step="fused"), \
        tmp_path / "partial.pt"
    full = _model()
    fit_ensemble(full, rows, cfg, progress=False)
    killed, calls = _model(), {"n": 0}
    real_mse = killed.mse

    def dying_mse(x, y, chunk=8192):
        calls["n"] += 1
        if calls["n"] == 4:  # the initial evaluation and 2 epochs done; the third epoch's evaluation dies
            raise KeyboardInterrupt
        return real_mse(x, y, chunk)

    monkeypatch.setattr(killed, "mse", dying_mse)
    with pytest.raises(KeyboardInterrupt):
        fit_ensemble(killed, rows, cfg, progress=False, checkpoint=ckpt)
    resumed = _model()
    fit_ensemble(resumed, rows, cfg, progress=False, checkpoint=ckpt)
    for (k, v), (_, w) in zip(full.state_dict().items(), resumed.state_dict().items()):
        assert torch.equal(v, w), k


def test_the_step_choice_is_validated_and_keyed():
    from torchrl_bies.models.trainer import omit_original_values

    with pytest.raises(ValueError, match="valid choices: autograd, fused"):
        TrainConfig(step="compiled")
    assert "step" not in omit_original_values({"step": "autograd", "lr": 1e-3})  # the shipped S-MDPs' keys hold
    assert omit_original_values({"step": "fused"}) == {"step": "fused"}  # another model: another key


def _biased(model):
    with torch.no_grad():  # biases off zero, so that the bias rows' decay correction is exercised
        for i, lin in enumerate([*model.layers, model.head]):
            lin.bias.copy_(torch.linspace(-1, 1, lin.bias.numel()).view_as(lin.bias) * (i + 1))
    return model


def _gradient_errors(low, x, y, rows):
    """Relative errors of ``low``'s gradients against a float32 step on a copy of its current weights."""
    import copy

    ref_model = copy.deepcopy(low.model)
    for p in ref_model.parameters():
        p.data = p.data.clone()
    ref = FusedTrainStep(ref_model, lr=1e-3)
    ref_loss, low_loss = ref.gradients(ref.table(x, y), rows), low.gradients(low.table(x, y), rows)
    blocks = [float((a - b).norm() / a.norm()) for a, b in zip(ref.grad_blocks, low.grad_blocks)]
    bounds = [float((a - b).norm() / a.norm()) for a, b in ((ref.grad_max, low.grad_max), (ref.grad_min, low.grad_min))]
    return float((low_loss - ref_loss).abs() / ref_loss.abs()), blocks, bounds


def test_bfloat16_matmuls_give_float32s_gradients_to_bfloat16s_precision():
    """Mixed precision: the loss and every gradient within bfloat16's rounding (8-bit mantissa) of a float32
    step's on the same weights, at the first step and after 20 Adam steps (so the bfloat16 copies of the
    weights follow the float32 ones); the weights, Adam's state and the gradient buffer are float32."""
    x, y = torch.randn(200, 6) * 2 + 1, torch.randn(200, 5)
    model = _biased(_model())
    model.set_input_stats(x)
    low = FusedTrainStep(model, lr=1e-2, matmul_dtype=torch.bfloat16)
    g = torch.Generator().manual_seed(0)
    for steps in (0, 20):
        for _ in range(steps):
            low(low.table(x, y), torch.randint(200, (3, 32), generator=g))
        loss, blocks, bounds = _gradient_errors(low, x, y, torch.randint(200, (3, 32), generator=g))
        assert loss < 1e-2, loss
        assert all(1e-5 < e < 3e-2 for e in blocks), blocks  # bfloat16's rounding: not float32's, not stale
        assert all(e < 3e-2 for e in bounds), bounds
    assert low.flat_grad.dtype == low.flat.dtype == torch.float32
    assert all(b.dtype == torch.bfloat16 for b in low.mm_blocks)


def test_a_bfloat16_training_learns_like_a_float32_one():
    """A few epochs with bfloat16 matmuls: holdout MSE per member within 10 % of the float32 fused training's
    (the full-size comparison is in docs/performance.md), and lower at the end than after its first epoch
    (stale bfloat16 weights are the previous test's to catch: here they would still land within 10 %)."""
    mses = []
    for dtype in ("float32", "bfloat16"):
        model = _model()
        report = fit_ensemble(model, _rows(), TrainConfig(max_epochs=6, max_holdout=100, batch_size=64, step="fused",
                                                          matmul_dtype=dtype), progress=False)
        mses.append(torch.tensor(report.holdout_mse))
        assert all(p.dtype == torch.float32 for p in model.parameters())
        first, last = (sum(report.history[i]["holdout_mse"]) for i in (0, -1))
        assert last < 0.95 * first, report.history
    torch.testing.assert_close(mses[1], mses[0], rtol=0.1, atol=0)
    assert not torch.equal(mses[1], mses[0])


def test_bfloat16_matmuls_are_keyed_and_need_the_fused_step():
    from torchrl_bies.models.trainer import omit_original_values

    with pytest.raises(ValueError, match="needs step='fused'"):
        TrainConfig(matmul_dtype="bfloat16")
    with pytest.raises(ValueError, match="valid choices: float32, bfloat16"):
        TrainConfig(step="fused", matmul_dtype="float16")
    with pytest.raises(ValueError, match="valid choices: torch.float32, torch.bfloat16"):
        FusedTrainStep(_model(), lr=1e-3, matmul_dtype=torch.float16)
    assert "matmul_dtype" not in omit_original_values({"matmul_dtype": "float32", "step": "fused"})
    assert omit_original_values({"matmul_dtype": "bfloat16"}) == {"matmul_dtype": "bfloat16"}


def test_bfloat16_without_bfloat16_units_warns(monkeypatch, caplog):
    """On a CPU without AVX512-BF16/AMX the training says its bfloat16 matmuls are emulated (slower)."""
    import logging

    import torchrl_bies.models.trainer as trainer

    cfg = TrainConfig(max_epochs=1, max_holdout=100, batch_size=64, step="fused", matmul_dtype="bfloat16")
    for units, expected in ((False, True), (True, False)):
        monkeypatch.setattr(trainer, "has_bfloat16_units", lambda device, units=units: units)
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="torchrl_bies.models.trainer"):
            fit_ensemble(_model(), _rows(), cfg, progress=False)
        assert ("emulated" in caplog.text) is expected, caplog.text
