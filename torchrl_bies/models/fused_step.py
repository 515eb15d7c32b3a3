"""The training step of a :class:`GaussianEnsemble` with hand-written gradients (``TrainConfig.step="fused"``).

The same loss as :meth:`GaussianEnsemble.nll_loss` (Gaussian NLL, log-variance bounds, per-layer weight
decay) and the same Adam update as the autograd step, in fewer and larger kernels and without a large
allocation per step:

- every parameter lives in one flat buffer, a layer's weight and bias as one ``[E, in + 1, out]`` block
  (the bias its last row), and the layer's input carries a column of ones: the forward of a layer is one
  ``bmm`` (no bias add) and its weight and bias gradients are one ``bmm`` (no sum over the batch);
- the gradients are computed in closed form into a flat buffer of the same layout (no autograd graph,
  no zeroing), and Adam updates one block per layer, weight decay as its L2 term (PyTorch's Adam adds
  ``decay · θ`` to the gradient, the gradient of ``decay/2 · ||θ||²``); the bias row's share of that term
  is taken back out of its gradient first, so the biases are not decayed, as in the loss;
- the activations, their gradients and the batch live in buffers allocated once: a step allocates no
  large tensor (the autograd step's temporaries cost ~5 % of a CPU step in page faults alone);
- optionally (``matmul_dtype=torch.bfloat16``) the matmuls run in bfloat16, mixed precision in the usual
  sense: the weights, their Adam state and update, the loss, its gradient at the output and the weight
  gradients are float32 tensors; each step casts the weights, the batch's inputs and the output gradient
  to bfloat16 for the 14 matmuls, whose results (the hidden activations and their gradients, the head's
  output, each weight gradient before its float32 copy) are rounded to bfloat16. The CPU kernels
  accumulate in float32; on CUDA, cuBLAS may reduce in lower precision
  (``torch.backends.cuda.matmul.allow_bf16_reduced_precision_reduction``). On a CPU with AVX512-BF16 or
  AMX the matmuls run ~4x faster than float32; elsewhere (no bfloat16 units) they are emulated and
  slower. It is another model than float32's, not a rounding of it: its holdout MSE is compared in
  ``docs/performance.md``.

The model's parameters are views into the flat buffer while the step is alive (its holdout evaluation,
checkpoints and best-weight copies work as before); :meth:`FusedTrainStep.release` gives them their own
storage back. The result is the autograd step's up to float rounding: the kernels sum in another order
(``tests/models/test_fused_step.py`` compares the gradients and a short training).

Example:
    >>> import torch
    >>> model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=(8,), weight_decay=(1e-4, 1e-4))
    >>> x, y = torch.randn(100, 4), torch.randn(100, 4)
    >>> model.set_input_stats(x)
    >>> step = FusedTrainStep(model, lr=1e-3)
    >>> table = step.table(x, y)
    >>> loss = step(table, torch.randint(100, (2, 16)))  # one Adam step on rows [members, batch]
    >>> loss.shape, step.release() is None
    (torch.Size([]), True)
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from torchrl_bies.models.ensemble import GaussianEnsemble

__all__ = ["FusedTrainStep"]


class FusedTrainStep:
    """One Adam step of ``model`` on a minibatch, gradients in closed form (see the module docstring).

    Args:
        model: the ensemble; its input statistics must be set (:meth:`GaussianEnsemble.set_input_stats`):
            :meth:`table` standardises the inputs with them once.
        lr: Adam's learning rate (``optimizer.param_groups[i]["lr"]`` for a schedule).
        fused_adam: Adam as one fused kernel per block (``torch.optim.Adam(fused=True)``), else PyTorch's
            default kernels.
        matmul_dtype: the matmuls' dtype: the parameters' own (float32), or ``torch.bfloat16`` (see the
            module docstring).

    Attributes:
        optimizer: the ``torch.optim.Adam`` over the blocks (one parameter group per layer, with the layer's
            weight decay, and one for the log-variance bounds): its ``state_dict`` is the checkpoint's.
    """

    def __init__(self, model: GaussianEnsemble, lr: float, fused_adam: bool = True,
                 matmul_dtype: torch.dtype | None = None):
        self.model = model
        E, D = model.num_members, model.out_dim
        ref = model.head.weight
        self.matmul_dtype = matmul_dtype or ref.dtype
        if self.matmul_dtype not in (ref.dtype, torch.bfloat16):  # before the parameters move into the buffer
            raise ValueError(f"matmul_dtype {self.matmul_dtype} is not supported; valid choices: "
                             f"{ref.dtype}, torch.bfloat16")
        self.linears = [*model.layers, model.head]
        self.decay = list(model.config.weight_decay)
        shapes = [(E, lin.weight.shape[1] + 1, lin.weight.shape[2]) for lin in self.linears]
        total = sum(e * i * o for e, i, o in shapes) + 2 * D
        self.flat = torch.empty(total, device=ref.device, dtype=ref.dtype)
        self.flat_grad = torch.zeros_like(self.flat)
        self.blocks, self.grad_blocks, groups, off = [], [], [], 0
        for lin, shape, decay in zip(self.linears, shapes, self.decay):
            n = shape[0] * shape[1] * shape[2]
            block, grad = self.flat[off:off + n].view(shape), self.flat_grad[off:off + n].view(shape)
            block[:, :-1].copy_(lin.weight.detach())
            block[:, -1:].copy_(lin.bias.detach())
            lin.weight.data, lin.bias.data = block[:, :-1], block[:, -1:]
            groups.append({"params": [self._leaf(off, n)], "weight_decay": decay})
            self.blocks.append(block)
            self.grad_blocks.append(grad)
            off += n
        for name in ("max_logvar", "min_logvar"):
            p = getattr(model, name)
            self.flat[off:off + D].copy_(p.detach().reshape(-1))
            p.data = self.flat[off:off + D].view(p.shape)
            off += D
        self.grad_max = self.flat_grad[off - 2 * D:off - D].view(1, 1, D)
        self.grad_min = self.flat_grad[off - D:off].view(1, 1, D)
        groups.append({"params": [self._leaf(off - 2 * D, 2 * D)], "weight_decay": 0.0})
        self.optimizer = torch.optim.Adam(groups, lr=lr, **({"fused": True} if fused_adam else {}))
        self._buffers: dict[int, dict] = {}
        self.low = self.matmul_dtype != ref.dtype  # mixed precision: the matmuls' copies of the weights
        self.mm_blocks = [b.to(self.matmul_dtype) for b in self.blocks] if self.low else self.blocks

    def _leaf(self, off: int, n: int) -> torch.nn.Parameter:
        """A parameter over ``flat[off:off + n]`` whose gradient is ``flat_grad[off:off + n]``."""
        p = torch.nn.Parameter(self.flat[off:off + n])
        p.grad = self.flat_grad[off:off + n]
        return p

    @torch.no_grad()
    def table(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """``[N, in + 1 + D]``: the inputs standardised (as the model's forward does), a column of ones, the
        targets; the rows a step gathers from."""
        m = self.model
        x = (x - m.input_mean) / m.input_std
        return torch.cat([x, torch.ones_like(x[:, :1]), y], dim=-1)

    def _buffers_for(self, batch: int) -> dict:
        if batch not in self._buffers:
            if len(self._buffers) > 1:  # the full batch and an epoch's last, smaller one
                self._buffers.pop(next(k for k in self._buffers if k != self._full))
            E = self.model.num_members
            kw = {"device": self.flat.device, "dtype": self.flat.dtype}
            mm = {"device": self.flat.device, "dtype": self.matmul_dtype}  # what the matmuls read and write
            outs = [b.shape[2] for b in self.blocks]
            ins = [b.shape[1] for b in self.blocks]
            # a hidden layer's output with a column of ones: the next layer's input
            acts = [torch.ones(E, batch, o + 1, **mm) for o in outs[:-1]]
            self._buffers[batch] = {
                "rows": torch.empty(E * batch, ins[0] + self.model.out_dim, **kw),
                "pre": [torch.empty(E, batch, o, **mm) for o in outs[:-1]],
                "acts": acts,
                "out": torch.empty(E, batch, outs[-1], **kw),
                "grad_out": torch.empty(E, batch, outs[-1], **kw),
                "grad_pre": [torch.empty(E, batch, o, **mm) for o in outs[:-1]],
                "grad_act": [torch.empty(E, batch, o, **mm) for o in outs[:-1]],
            }
            if self.low:  # the matmuls' bfloat16 copies of the batch's inputs, the output and its gradient
                self._buffers[batch].update({
                    "inputs": torch.empty(E, batch, ins[0], **mm),
                    "out_mm": torch.empty(E, batch, outs[-1], **mm),
                    "grad_out_mm": torch.empty(E, batch, outs[-1], **mm),
                    "grad_blocks": [torch.empty(b.shape, **mm) for b in self.blocks],
                })
            self._full = max(self._buffers)
        return self._buffers[batch]

    def __call__(self, table: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """One Adam step on the rows ``rows`` (``[E, B]`` indices into ``table``, each member its own);
        returns the loss at the weights before the step (a 0-d tensor: what ``nll_loss`` returns first)."""
        loss = self.gradients(table, rows)
        self.optimizer.step()
        return loss

    @torch.no_grad()
    def gradients(self, table: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """Writes the loss gradients into :attr:`flat_grad` (each weight block's without its weight decay,
        which Adam adds; the bias rows' minus the share Adam will add); returns the loss."""
        m, E, B = self.model, rows.shape[0], rows.shape[1]
        D, c = m.out_dim, m.config.logvar_bound_coef
        buf = self._buffers_for(B)
        torch.index_select(table, 0, rows.reshape(-1), out=buf["rows"])
        batch = buf["rows"].view(E, B, -1)
        n_in = self.blocks[0].shape[1]
        h, target = batch[..., :n_in], batch[..., n_in:]
        if self.low:
            for block, low in zip(self.blocks, self.mm_blocks):
                low.copy_(block)
            h = buf["inputs"].copy_(h)
        blocks = self.mm_blocks
        inputs = [h]
        for block, pre, act in zip(blocks[:-1], buf["pre"], buf["acts"]):
            torch.bmm(h, block, out=pre)
            torch.ops.aten.silu.out(pre, out=act[..., :-1])
            h = act
            inputs.append(h)
        if self.low:
            out = buf["out"].copy_(torch.bmm(h, blocks[-1], out=buf["out_mm"]))
        else:
            out = torch.bmm(h, blocks[-1], out=buf["out"])
        mean, raw = out[..., :D], out[..., D:]
        max_lv, min_lv = m.max_logvar.detach(), m.min_logvar.detach()
        # the model's soft bounds, as GaussianEnsemble._trunk computes them
        upper = max_lv - raw
        lv_upper = max_lv - F.softplus(upper)
        lower = lv_upper - min_lv
        logvar = min_lv + F.softplus(lower)
        inv_var = torch.exp(-logvar)
        err = mean - target
        scaled = err.square().mul_(inv_var)
        N = B * D  # nll_loss: the mean over the batch and outputs of each member, summed over members
        loss = (scaled + logvar).sum() / N + c * (max_lv.sum() - min_lv.sum())
        for decay, block in zip(self.decay, self.blocks):
            if decay:
                flat, bias = block.reshape(-1), block[:, -1:]
                loss = loss + decay / 2 * (flat.dot(flat) - bias.square().sum())
        grad_out = buf["grad_out"]
        torch.mul(err, inv_var, out=grad_out[..., :D]).mul_(2.0 / N)
        grad_lv = scaled.neg_().add_(1.0).div_(N)
        grad_lv_upper = grad_lv * torch.sigmoid(lower)
        torch.sum(grad_lv - grad_lv_upper, (0, 1), keepdim=True, out=self.grad_min).sub_(c)
        torch.mul(grad_lv_upper, torch.sigmoid(upper), out=grad_out[..., D:])
        torch.sum(grad_lv_upper - grad_out[..., D:], (0, 1), keepdim=True, out=self.grad_max).add_(c)
        grad = buf["grad_out_mm"].copy_(grad_out) if self.low else grad_out
        last = len(self.blocks) - 1
        for i in range(last, -1, -1):
            if i < last:
                grad = torch.ops.aten.silu_backward.grad_input(grad, buf["pre"][i], grad_input=buf["grad_pre"][i])
            if self.low:
                self.grad_blocks[i].copy_(torch.bmm(inputs[i].transpose(1, 2), grad, out=buf["grad_blocks"][i]))
            else:
                torch.bmm(inputs[i].transpose(1, 2), grad, out=self.grad_blocks[i])
            if self.decay[i]:  # Adam adds decay · θ to the whole block: not to the bias row
                self.grad_blocks[i][:, -1:].sub_(self.blocks[i][:, -1:], alpha=self.decay[i])
            if i > 0:
                grad = torch.bmm(grad, blocks[i][:, :-1].transpose(1, 2), out=buf["grad_act"][i - 1])
        return loss

    def release(self) -> None:
        """The model's parameters get their own storage again (the step is not usable afterwards)."""
        with torch.no_grad():
            for p in self.model.parameters():
                p.data = p.data.clone()
        self._buffers.clear()
