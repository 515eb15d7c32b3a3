"""Ensemble training throughput against the machine's batched-matmul peak, measured in one run.

    python benchmarks/train.py                    # JSON to benchmarks/results/train.json
    python benchmarks/train.py --threads 2 --label "quiet machine"
    python benchmarks/train.py --device cuda

For batch sizes 256 (the default), 1024 and 4096: samples/s (rows x members), achieved GFLOP/s
(forward + backward ~ 3x the forward FLOPs) and the fraction of the bmm peak, and the implied
epoch time on 1M transitions (995k training rows after the default 5000-row holdout), for both
training steps of ``fit_ensemble`` (``TrainConfig.step``), timed alternately in this one run:

- ``autograd`` (the original): gather, NLL + bounds + weight decay, backward, Adam (PyTorch's default
  kernels, as ``fused_adam=False``);
- ``fused`` (issue #45): :class:`~torchrl_bies.models.fused_step.FusedTrainStep`, the same loss and
  update with hand-written gradients and fused Adam (``step="fused", fused_adam=True``).

Then one epoch of ``fit_ensemble`` itself with each step on 100k synthetic rows (the whole loop:
shuffling, gathers from the full tensor, progress bar, holdout evaluation), scaled to 1M transitions:
the epoch time a real training sees.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, installed or not
sys.path.insert(0, str(Path(__file__).parent))
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch

from common import alternating_medians, bmm_peak_gflops, machine_info, median_time, print_header, write_result  # noqa: E402
from rollout import ensemble_flops  # noqa: E402

from tensordict import TensorDict  # noqa: E402

from torchrl_bies.models.ensemble import GaussianEnsemble  # noqa: E402
from torchrl_bies.models.fused_step import FusedTrainStep  # noqa: E402
from torchrl_bies.models.trainer import TrainConfig, fit_ensemble  # noqa: E402
from torchrl_bies.runtime import flush_denormals  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--trained", default=None, metavar="ENSEMBLE_PT",
                        help="also time the default-batch step from a trained ensemble (a cached ensemble.pt), "
                             "with denormal floats flushed to zero and without")
    parser.add_argument("--rounds", type=int, default=5, help="rounds of the alternating old/new cells")
    parser.add_argument("--label", default="", help="what else ran on the machine (recorded in the JSON)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "train.json"))
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    flush_denormals()  # trained ensembles hold denormal floats: ~1.5x slower without this
    torch.manual_seed(0)
    result = machine_info(device)
    peak = bmm_peak_gflops(device, repeats=args.repeats)
    result["bmm_gflops"] = peak
    peak_rate = max(peak.values())
    n_rows = 200_000
    x = torch.randn(n_rows, 14, device=device)
    y = torch.randn(n_rows, 12, device=device)
    model = GaussianEnsemble(11, 3).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    fused_model = GaussianEnsemble(11, 3).to(device)
    fused_model.set_input_stats(x)
    fused = FusedTrainStep(fused_model, lr=1e-3, fused_adam=True)
    table = fused.table(x, y)
    E = model.num_members
    out, out_fused = {}, {}
    for batch in (256, 1024, 4096):
        idx = torch.randint(n_rows, (E, batch), device=device)
        times = alternating_medians({"autograd": lambda: train_step(model, opt, x[idx], y[idx]),
                                     "fused": lambda: fused(table, idx)}, args.rounds,
                                    max(1, args.repeats // args.rounds), device)
        flops = 3 * ensemble_flops(model, batch)
        for cells, dt in ((out, times["autograd"]), (out_fused, times["fused"])):
            cells[batch] = {"samples_per_s": E * batch / dt, "gflops": flops / dt / 1e9,
                            "fraction_of_peak": flops / dt / 1e9 / peak_rate, "ms_per_step": dt * 1e3,
                            "epoch_s_1M": TRAIN_ROWS_1M / batch * dt}
    result["train_step"] = out
    result["train_step_fused"] = out_fused
    result["label"] = args.label
    result["loadavg"] = os.getloadavg()[0]
    result["fit_ensemble_epoch"] = fit_epoch(device)
    result["fit_ensemble_epoch_fused"] = fit_epoch(device, step="fused")
    result["train_rows_1M"] = TRAIN_ROWS_1M
    if args.trained:
        result["trained"] = trained_step(args.trained, x, y, args.repeats, device)
    print_header(result, peak)
    print("step       batch   samples/s (x members)   GFLOP/s   of peak   ms/step   epoch on 1M")
    for name, cells in (("autograd", out), ("fused", out_fused)):
        for b, r in cells.items():
            print(f"{name:<9} {b:>6} {r['samples_per_s']:>22,.0f} {r['gflops']:>10.1f} "
                  f"{100 * r['fraction_of_peak']:>8.0f} % {r['ms_per_step']:>8.2f} {r['epoch_s_1M']:>10.0f} s")
    for name in ("fit_ensemble_epoch", "fit_ensemble_epoch_fused"):
        fe = result[name]
        print(f"fit_ensemble ({fe['step']}), one epoch on {fe['rows']:,} rows: {fe['ms_per_batch']:.1f} ms per "
              f"batch-256 step, {fe['epoch_s_1M']:.0f} s per epoch on 1M transitions")
    for label, ms in result.get("trained", {}).items():
        print(f"trained ensemble, batch 256, {label}: {ms:.1f} ms/step (fresh: {out[256]['ms_per_step']:.1f})")
    write_result(result, args.out)


#: training rows of a 1M-transition dataset: torchrl_bies/conf/model/default.yaml holds out max_holdout = 5000
TRAIN_ROWS_1M = 1_000_000 - 5000


def fit_epoch(device, rows: int = 100_000, step: str = "autograd") -> dict:
    """One epoch of :func:`fit_ensemble` (default settings; ``step="fused"``: with fused Adam) on synthetic
    hopper-shaped rows."""
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(rows, 11, generator=gen)
    td = TensorDict({"observation": obs, "action": torch.rand(rows, 3, generator=gen) * 2 - 1,
                     "next": {"observation": obs + 0.05 * torch.randn(rows, 11, generator=gen),
                              "reward": torch.randn(rows, 1, generator=gen)}}, batch_size=[rows])
    cfg = TrainConfig(max_holdout=5000, max_epochs=1, step=step, fused_adam=step == "fused")
    report = fit_ensemble(GaussianEnsemble(11, 3), td, cfg, device=device, progress=False)
    batches = -(-report.num_train // cfg.batch_size)
    return {"rows": rows, "step": step, "wall_s": report.wall_time_s,
            "ms_per_batch": report.wall_time_s / batches * 1e3,
            "epoch_s_1M": report.wall_time_s / report.num_train * TRAIN_ROWS_1M}


def train_step(model: GaussianEnsemble, opt, x, y) -> None:
    """One minibatch step of ``fit_ensemble``: NLL + bounds + weight decay, backward, Adam."""
    loss, _ = model.nll_loss(x, y)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def trained_step(path: str, x, y, repeats: int, device) -> dict:
    """ms per batch-256 training step continuing a trained ensemble, denormals flushed vs not."""
    from torchrl_bies.models.cache import load_ensemble

    model, _ = load_ensemble(path, device)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = x * model.input_std + model.input_mean  # inputs on the scale the model was trained on
    y = y * 0.05
    idx = torch.randint(x.shape[0], (model.num_members, 256), device=device)
    times = {}
    for flush in (False, True):
        torch.set_flush_denormal(flush)
        times["denormals flushed" if flush else "denormals kept"] = median_time(
            lambda: train_step(model, opt, x[idx], y[idx]), repeats, device) * 1e3
    return times


if __name__ == "__main__":
    main()
