"""Ensemble training throughput against the machine's batched-matmul peak, measured in one run.

    python benchmarks/train.py                    # JSON to benchmarks/results/train.json
    python benchmarks/train.py --device cuda

For batch sizes 256 (the default), 1024 and 4096: samples/s (rows x members), achieved GFLOP/s
(forward + backward ~ 3x the forward FLOPs) and the fraction of the bmm peak, and the implied
epoch time on 1M transitions (995k training rows after the default 5000-row holdout). A real
minibatch step of ``fit_ensemble``: gather, NLL + bounds + weight decay, backward, Adam. Then one
epoch of ``fit_ensemble`` itself on 100k synthetic rows (the whole loop: shuffling, gathers from the
full tensor, progress bar, holdout evaluation), scaled to 1M transitions: the epoch time a real
training sees.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from common import bmm_peak_gflops, machine_info, median_time, print_header, write_result  # noqa: E402
from rollout import ensemble_flops  # noqa: E402

from tensordict import TensorDict  # noqa: E402

from torchrl_bies.models.ensemble import GaussianEnsemble  # noqa: E402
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
    E = model.num_members
    out = {}
    for batch in (256, 1024, 4096):
        idx = torch.randint(n_rows, (E, batch), device=device)
        dt = median_time(lambda: train_step(model, opt, x[idx], y[idx]), args.repeats, device)
        flops = 3 * ensemble_flops(model, batch)
        out[batch] = {"samples_per_s": E * batch / dt, "gflops": flops / dt / 1e9,
                      "fraction_of_peak": flops / dt / 1e9 / peak_rate, "ms_per_step": dt * 1e3,
                      "epoch_s_1M": TRAIN_ROWS_1M / batch * dt}
    result["train_step"] = out
    result["fit_ensemble_epoch"] = fit_epoch(device)
    result["train_rows_1M"] = TRAIN_ROWS_1M
    if args.trained:
        result["trained"] = trained_step(args.trained, x, y, args.repeats, device)
    print_header(result, peak)
    print("batch   samples/s (x members)   GFLOP/s   of peak   epoch on 1M")
    for b, r in out.items():
        print(f"{b:>5} {r['samples_per_s']:>22,.0f} {r['gflops']:>10.1f} {100 * r['fraction_of_peak']:>8.0f} % "
              f"{r['epoch_s_1M']:>10.0f} s")
    fe = result["fit_ensemble_epoch"]
    print(f"fit_ensemble, one epoch on {fe['rows']:,} rows: {fe['ms_per_batch']:.1f} ms per batch-256 step, "
          f"{fe['epoch_s_1M']:.0f} s per epoch on 1M transitions")
    for label, ms in result.get("trained", {}).items():
        print(f"trained ensemble, batch 256, {label}: {ms:.1f} ms/step (fresh: {out[256]['ms_per_step']:.1f})")
    write_result(result, args.out)


#: training rows of a 1M-transition dataset: torchrl_bies/conf/model/default.yaml holds out max_holdout = 5000
TRAIN_ROWS_1M = 1_000_000 - 5000


def fit_epoch(device, rows: int = 100_000) -> dict:
    """One epoch of :func:`fit_ensemble` (default settings) on synthetic hopper-shaped rows."""
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(rows, 11, generator=gen)
    td = TensorDict({"observation": obs, "action": torch.rand(rows, 3, generator=gen) * 2 - 1,
                     "next": {"observation": obs + 0.05 * torch.randn(rows, 11, generator=gen),
                              "reward": torch.randn(rows, 1, generator=gen)}}, batch_size=[rows])
    cfg = TrainConfig(max_holdout=5000, max_epochs=1)
    report = fit_ensemble(GaussianEnsemble(11, 3), td, cfg, device=device, progress=False)
    batches = -(-report.num_train // cfg.batch_size)
    return {"rows": rows, "wall_s": report.wall_time_s, "ms_per_batch": report.wall_time_s / batches * 1e3,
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
