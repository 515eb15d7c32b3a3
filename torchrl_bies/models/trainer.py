"""Training a :class:`GaussianEnsemble` on offline transitions (MOPO/MBPO protocol).

- inputs ``(s, a)``, targets ``[s' − s, r]``; only rows with a real next
  observation (the offline loader keeps only those);
- a holdout split of ``min(holdout_ratio · N, max_holdout)`` rows: random rows
  (``holdout_unit="rows"``, MOPO's) or whole episodes (``"episodes"``: the held-out
  episodes are unseen trajectories, on which open-loop quality can be scored);
- every member trains on its own bootstrap resample (or permutation) of the
  training rows, in one batched step per minibatch for all members;
- the learning rate: constant (MOPO's), or ``lr_schedule="cosine"``: decayed from ``lr`` to
  ``lr_min`` over the run's ``max_epochs`` (a closed form of the step, so a resumed run is exact);
- Adam as PyTorch's default for-loop kernel, or ``fused_adam=True`` (one fused kernel per
  parameter group: the same update, ~10 % of a CPU step less);
- the step: ``step="autograd"`` (the loss through autograd, the original) or ``"fused"`` (the same
  loss and update with hand-written gradients over one flat buffer: fewer, larger kernels and no
  allocation per step, :mod:`torchrl_bies.models.fused_step`; the same model up to float rounding);
- early stopping: stop after ``patience`` epochs in which no member improved its
  holdout MSE by more than ``improvement`` (relative); each member keeps the
  weights of its best epoch; the elites are the members of lowest holdout MSE;
- snapshots: ``snapshot_epochs`` hands ``on_snapshot`` the ensemble a run capped at each of those
  epochs would have returned (its members' best weights so far, its elites), bit for bit: at a
  constant learning rate the first epochs of a longer run are that shorter run.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> n = 512
    >>> rows = TensorDict({"observation": torch.randn(n, 3), "action": torch.randn(n, 1),
    ...                    "next": {"observation": torch.randn(n, 3), "reward": torch.randn(n, 1)}}, [n])
    >>> model = GaussianEnsemble(3, 1, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0., 0.))
    >>> report = fit_ensemble(model, rows, TrainConfig(max_epochs=2), progress=False)
    >>> len(report.holdout_mse), report.epochs
    (3, 2)
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import torch
from tensordict import TensorDict
from tqdm.auto import tqdm

from torchrl_bies.checkpoint import atomic_save, load_checkpoint
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.fused_step import FusedTrainStep
from torchrl_bies.runtime import has_bfloat16_units, module_device, show_bars

__all__ = ["STEPS", "MATMUL_DTYPES", "TrainConfig", "TrainReport", "fit_ensemble", "holdout_unit", "omit_original_values",
           "thread_pieces"]

log = logging.getLogger(__name__)


#: options added to :class:`TrainConfig` after S-MDPs were trained and shipped, at the value every earlier
#: training had: :func:`omit_original_values` leaves them out of cache and run keys at that value
ORIGINAL_VALUES = {"holdout_unit": "rows", "lr_schedule": "constant", "lr_min": 0.0, "fused_adam": False,
                   "step": "autograd", "matmul_dtype": "float32"}

#: the learning-rate schedules of :class:`TrainConfig`
LR_SCHEDULES = ("constant", "cosine")

#: how :func:`fit_ensemble` computes a minibatch step
STEPS = ("autograd", "fused")

#: the dtypes of the fused step's matmuls (``bfloat16``: mixed precision, see :mod:`~torchrl_bies.models.fused_step`)
MATMUL_DTYPES = ("float32", "bfloat16")

#: how :func:`fit_ensemble` holds rows out (``auto`` is resolved from the data source: :func:`holdout_unit`)
HOLDOUT_UNITS = ("rows", "episodes")


@dataclasses.dataclass
class TrainConfig:
    """Ensemble training settings."""

    lr: float = 1e-3
    batch_size: int = 256
    holdout_ratio: float = 0.2
    max_holdout: int = 1000  # MOPO's cap; raise it for large datasets
    bootstrap: str = "bootstrap"  # "bootstrap" (resample with replacement) | "permutation"
    holdout_unit: str = "rows"  # "rows" (random rows, MOPO) | "episodes" (whole episodes, needs rows["episode"])
    max_epochs: int | None = None  # None: until early stopping
    max_gradient_steps: int | None = None  # a budget that does not grow with the dataset (see epoch_budget)
    max_time_s: float | None = None  # wall-time cap
    patience: int = 5
    improvement: float = 0.01
    lr_schedule: str = "constant"  # "constant" (MOPO) | "cosine" (lr -> lr_min over max_epochs; needs a cap)
    lr_min: float = 0.0  # the cosine schedule's last learning rate
    fused_adam: bool = False  # torch.optim.Adam(fused=True): the same update in one kernel per group
    step: str = "autograd"  # "autograd" (the original) | "fused" (hand-written gradients, fewer kernels)
    matmul_dtype: str = "float32"  # "float32" | "bfloat16" (the fused step's matmuls in mixed precision)
    seed: int = 0

    def __post_init__(self):
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"unknown lr_schedule {self.lr_schedule!r}; valid choices: {', '.join(LR_SCHEDULES)}")
        if self.lr_schedule == "cosine" and self.max_epochs is None and self.max_gradient_steps is None:
            raise ValueError("lr_schedule='cosine' decays over the run's length: set max_epochs or max_gradient_steps")
        if self.bootstrap not in ("bootstrap", "permutation"):
            raise ValueError(f"unknown bootstrap mode {self.bootstrap!r}; valid choices: bootstrap, permutation")
        if self.step not in STEPS:
            raise ValueError(f"unknown step {self.step!r}; valid choices: {', '.join(STEPS)}")
        if self.matmul_dtype not in MATMUL_DTYPES:
            raise ValueError(f"unknown matmul_dtype {self.matmul_dtype!r}; valid choices: {', '.join(MATMUL_DTYPES)}")
        if self.matmul_dtype != "float32" and self.step != "fused":
            raise ValueError(f"matmul_dtype={self.matmul_dtype!r} needs step='fused' (the autograd step runs in "
                             f"the parameters' float32)")
        if self.holdout_unit not in HOLDOUT_UNITS:
            raise ValueError(f"unknown holdout_unit {self.holdout_unit!r}; valid choices: {', '.join(HOLDOUT_UNITS)}")

    def lr_at(self, step: int, total: int) -> float:
        """The learning rate of gradient step ``step`` (0-based) of ``total``.

        >>> cfg = TrainConfig(lr=1e-3, lr_schedule="cosine", lr_min=1e-5, max_epochs=10)
        >>> cfg.lr_at(0, 100), round(cfg.lr_at(50, 100), 6), round(cfg.lr_at(100, 100), 6)
        (0.001, 0.000505, 1e-05)
        >>> TrainConfig().lr_at(50, 100)
        0.001
        """
        if self.lr_schedule == "constant":
            return self.lr
        return self.lr_min + 0.5 * (self.lr - self.lr_min) * (1.0 + math.cos(math.pi * min(step, total) / total))

    def split(self, n: int) -> tuple[int, int]:
        """``(n_train, n_holdout)`` for a dataset of ``n`` rows."""
        n_hold = int(min(self.holdout_ratio * n, self.max_holdout))
        return n - n_hold, n_hold

    def epoch_budget(self, n: int) -> "TrainConfig":
        """This config for a dataset of ``n`` rows with ``max_gradient_steps`` turned into whole epochs:
        ``max_epochs = min(max_epochs, max(1, max_gradient_steps // batches_per_epoch))`` and no step cap.

        So a 3M-row dataset gets about the gradient steps of a 1M-row one (fewer epochs), a small one
        stops by early stopping or ``max_epochs``, and a config whose step cap does not bind is the
        same config (the same cached S-MDP) as without it.

        >>> TrainConfig(max_epochs=40, max_gradient_steps=155_480, max_holdout=5000).epoch_budget(3_000_000).max_epochs
        13
        >>> TrainConfig(max_epochs=40, max_gradient_steps=155_480, max_holdout=5000).epoch_budget(1_000_000).max_epochs
        40
        """
        if self.max_gradient_steps is None:
            return self
        batches = -(-self.split(n)[0] // self.batch_size)
        epochs = max(1, self.max_gradient_steps // batches)
        if self.max_epochs is not None:
            epochs = min(epochs, self.max_epochs)
        return dataclasses.replace(self, max_epochs=epochs, max_gradient_steps=None)


def holdout_unit(setting: str, source: str) -> str:
    """``model.train.holdout_unit`` resolved: ``auto`` holds out random rows for ``generated`` data (its
    open-loop quality is scored on a dataset generated with another seed) and whole episodes for every
    other source (so that the held-out episodes are the unseen trajectories the quality report uses).

    >>> holdout_unit("auto", "generated"), holdout_unit("auto", "minari"), holdout_unit("rows", "d4rl")
    ('rows', 'episodes', 'rows')
    """
    if setting == "auto":
        return "rows" if source == "generated" else "episodes"
    return setting


def omit_original_values(train: dict) -> dict:
    """``train`` (a training config as a dict, ``holdout_unit`` resolved) without the options of
    :data:`ORIGINAL_VALUES` at their original value, so that adding an option keeps every key.

    >>> omit_original_values({"lr": 1e-3, "lr_schedule": "constant", "fused_adam": True})
    {'lr': 0.001, 'fused_adam': True}
    """
    return {k: v for k, v in train.items() if not (k in ORIGINAL_VALUES and v == ORIGINAL_VALUES[k])}


@dataclasses.dataclass
class TrainReport:
    """What the training did: per-member best holdout MSE, elites, epochs, wall time, history."""

    holdout_mse: list[float]
    elites: list[int]
    epochs: int
    wall_time_s: float
    stopped_by: str  # "early_stopping" | "max_epochs" | "max_time"
    history: list[dict]
    num_train: int
    num_holdout: int
    holdout_episodes: list[int] | None = None  # the held-out episode ids (``holdout_unit="episodes"``)


def thread_pieces(history: list[dict]) -> list[dict]:
    """How a training's epochs ran: one entry per run of consecutive epochs at one torch thread count
    (a killed training may resume at another; a resume at the same count continues its piece, and
    1 → 2 → 1 threads make three), ``{"epochs": [first, last], "threads": n, "seconds": s}``.
    ``threads`` is None for epochs trained before the history recorded it (a checkpoint from then),
    ``seconds`` where the history has no ``time_s`` (the history kept in an ``ensemble.pt`` saved
    before then) for the piece's or the previous piece's last epoch.

    Example:
        >>> history = [{"epoch": 1, "time_s": 380.0, "threads": 1}, {"epoch": 2, "time_s": 760.0, "threads": 1},
        ...            {"epoch": 3, "time_s": 1005.0, "threads": 2}]
        >>> thread_pieces(history)
        [{'epochs': [1, 2], 'threads': 1, 'seconds': 760.0}, {'epochs': [3, 3], 'threads': 2, 'seconds': 245.0}]
        >>> thread_pieces([{"epoch": 1}, {"epoch": 2}])  # an older ensemble's history: nothing recorded
        [{'epochs': [1, 2], 'threads': None, 'seconds': None}]
    """
    pieces, before = [], 0.0  # ``time_s`` is the training's own time up to the end of each epoch
    for h in history:
        threads, end = h.get("threads"), h.get("time_s")
        if not pieces or pieces[-1]["threads"] != threads:
            pieces.append({"epochs": [h["epoch"], h["epoch"]], "threads": threads, "seconds": 0.0})
        piece = pieces[-1]
        piece["epochs"][1] = h["epoch"]
        piece["seconds"] = None if end is None or before is None or piece["seconds"] is None \
            else piece["seconds"] + end - before
        before = end
    return pieces


def _elect(model: GaussianEnsemble, x_hold: torch.Tensor, y_hold: torch.Tensor) -> torch.Tensor:
    """The elites of a trained ``model`` (set in place): its members of lowest holdout MSE; returns that MSE
    per member."""
    final = model.mse(x_hold, y_hold)
    elites = torch.argsort(final)[: model.config.num_elites]
    model.elites.copy_(elites.sort().values.to(model.elites.device))
    return final


def _load_best(per_member: list[torch.Tensor], best_state: list[torch.Tensor]) -> None:
    """Every member takes the weights of its best epoch so far."""
    with torch.no_grad():
        for p, b in zip(per_member, best_state):
            p.copy_(b)


def _members_of(model: GaussianEnsemble) -> list[torch.nn.Parameter]:
    """The parameters with one slice per member (those each member's best epoch is kept for)."""
    E = model.num_members
    return [p for p in model.parameters() if p.dim() >= 1 and p.shape[0] == E]


def _snapshot(model: GaussianEnsemble, best_state: list[torch.Tensor], x_hold, y_hold, report: dict
              ) -> tuple[GaussianEnsemble, "TrainReport"]:
    """A copy of ``model`` ended as a training stopped now would end it, with its report."""
    with torch.random.fork_rng(devices=[]):  # building the copy draws an initialisation: not from the run's stream
        copy = GaussianEnsemble(model.obs_dim, model.act_dim, **dataclasses.asdict(model.config))
    copy.load_state_dict({k: v.detach().clone() for k, v in model.state_dict().items()})
    copy.to(device=module_device(model), dtype=next(model.parameters()).dtype).eval()
    _load_best(_members_of(copy), best_state)
    final = _elect(copy, x_hold, y_hold)
    return copy, TrainReport(holdout_mse=final.tolist(), elites=copy.elites.tolist(), **report)


def fit_ensemble(model: GaussianEnsemble, rows: TensorDict, cfg: TrainConfig | None = None,
                 device: str | torch.device | None = None, progress: bool = True,
                 checkpoint: str | Path | None = None, snapshot_epochs: Iterable[int] = (),
                 on_snapshot: Callable[[GaussianEnsemble, "TrainReport"], None] | None = None) -> TrainReport:
    """Trains ``model`` in place on ``rows``; returns a :class:`TrainReport`.

    Args:
        model: the ensemble (its input statistics are set from the training rows).
        rows: transitions in TorchRL's layout (``observation``, ``action``,
            ``("next", "observation")``, ``("next", "reward")``).
        cfg: training settings.
        device: where to train (default: the model's device).
        progress: show a tqdm bar (minibatches) with the epoch, train loss and holdout MSE.
        checkpoint: a file written after every epoch (atomically); if it exists, training resumes
            from it and ends as an uninterrupted run would. Removed when training ends.
        snapshot_epochs: epoch caps shorter than this training's; after each, ``on_snapshot(ensemble,
            report)`` receives a copy of the ensemble that a run of ``cfg`` with ``max_epochs`` at that cap
            would have returned, with that run's report (the same bits: the runs agree up to there). A cap
            the training stops at or before by early stopping gets the final ensemble (the shorter run stops
            there too); one a resumed training had passed (handed over before the kill, if at all) or a wall-time
            cap skips is logged and skipped.
            Needs a constant learning rate (a schedule's steps depend on the run's length).

    Example:
        >>> n = 512
        >>> rows = TensorDict({"observation": torch.randn(n, 3), "action": torch.randn(n, 1),
        ...                    "next": {"observation": torch.randn(n, 3), "reward": torch.randn(n, 1)}}, [n])
        >>> model = GaussianEnsemble(3, 1, num_members=3, num_elites=2, hidden=(16,), weight_decay=(0., 0.))
        >>> snaps = {}
        >>> report = fit_ensemble(model, rows, TrainConfig(max_epochs=3, patience=99), progress=False,
        ...                       snapshot_epochs=[1, 2], on_snapshot=lambda m, r: snaps.update({r.epochs: m}))
        >>> sorted(snaps), report.epochs
        ([1, 2], 3)
    """
    snapshot_epochs = sorted(set(int(e) for e in snapshot_epochs))
    if snapshot_epochs and on_snapshot is None:
        raise ValueError("snapshot_epochs needs on_snapshot, the function that receives each snapshot")
    if snapshot_epochs and (cfg or TrainConfig()).lr_schedule != "constant":
        raise ValueError("snapshots need lr_schedule='constant': a schedule's rate depends on the run's length, "
                         "so a longer run's first epochs are not a shorter run")
    if any(e < 1 for e in snapshot_epochs):
        raise ValueError(f"snapshot epochs must be >= 1, got {snapshot_epochs}")
    cfg = cfg or TrainConfig()
    device = torch.device(device) if device is not None else module_device(model)
    model.to(device)
    gen = torch.Generator().manual_seed(cfg.seed)
    x, y = model.inputs_targets(rows)
    n = x.shape[0]
    cfg = cfg.epoch_budget(n)
    if cfg.max_epochs is not None and any(e >= cfg.max_epochs for e in snapshot_epochs):
        raise ValueError(f"snapshot epochs {snapshot_epochs} must be shorter than the training's "
                         f"{cfg.max_epochs} epochs")
    n_hold = cfg.split(n)[1]
    if n_hold < 1:
        raise ValueError(f"the holdout is empty ({n} rows, holdout_ratio={cfg.holdout_ratio}, "
                         f"max_holdout={cfg.max_holdout}): early stopping and elites need held-out rows")
    if n - n_hold < cfg.batch_size:
        raise ValueError(f"too few rows to train: {n} rows, {n_hold} held out, batch {cfg.batch_size}")
    held_episodes = None
    if cfg.holdout_unit == "episodes":
        perm, n_hold, held_episodes = _episode_holdout(rows, n_hold, gen)
        if n - n_hold < cfg.batch_size:
            raise ValueError(f"too few rows to train: {n} rows, {n_hold} held out in whole episodes, "
                             f"batch {cfg.batch_size}")
    else:
        perm = torch.randperm(n, generator=gen)
    x, y = x[perm].to(device), y[perm].to(device)
    x_hold, y_hold = x[:n_hold], y[:n_hold]
    x_train, y_train = x[n_hold:], y[n_hold:]
    n_train = x_train.shape[0]
    model.set_input_stats(x_train)
    E = model.num_members
    if cfg.bootstrap == "bootstrap":
        member_rows = torch.randint(n_train, (E, n_train), generator=gen)
    else:
        member_rows = torch.stack([torch.randperm(n_train, generator=gen) for _ in range(E)])
    member_rows = member_rows.to(device)
    if cfg.step == "fused":  # the model's parameters become views into the step's flat buffer until the end
        fused = FusedTrainStep(model, cfg.lr, fused_adam=cfg.fused_adam,
                               matmul_dtype=getattr(torch, cfg.matmul_dtype))
        if cfg.matmul_dtype == "bfloat16" and not has_bfloat16_units(device):
            log.warning("matmul_dtype=bfloat16 on %s, which has no bfloat16 matrix units (no AVX512-BF16/AMX, or a "
                        "GPU before sm80): the matmuls are emulated and the training is slower than in float32",
                        torch.device(device))
        opt, table = fused.optimizer, fused.table(x_train, y_train)
    else:
        fused = None
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, **({"fused": True} if cfg.fused_adam else {}))

    per_member = _members_of(model)
    best_state = [p.detach().clone() for p in per_member]
    best_mse = model.mse(x_hold, y_hold)
    history, epoch, since_update, stopped_by = [], 0, 0, "early_stopping"
    elapsed = 0.0
    if checkpoint is not None and Path(checkpoint).is_file():
        state = load_checkpoint(checkpoint, map_location=device,
                                fix="delete it to train the S-MDP from its first epoch")
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        best_state, best_mse = state["best_state"], state["best_mse"]
        history, epoch, since_update, elapsed = state["history"], state["epoch"], state["since_update"], \
            state["elapsed"]
        gen.set_state(state["generator"])
        log.info("S-MDP training resumes after epoch %d from %s", epoch, checkpoint)
    resumed_after = epoch
    t0 = time.perf_counter() - elapsed

    def hand_over(stopped: str) -> None:  # what a run capped at this epoch would have returned, to on_snapshot
        on_snapshot(*_snapshot(model, best_state, x_hold, y_hold, dict(
            epochs=epoch, wall_time_s=time.perf_counter() - t0, stopped_by=stopped, history=list(history),
            num_train=n_train, num_holdout=n_hold, holdout_episodes=held_episodes)))

    batches = -(-n_train // cfg.batch_size)
    budget = cfg.max_epochs * batches if cfg.max_epochs is not None else None  # a total (and an ETA) when capped
    bar = tqdm(total=budget, initial=epoch * batches, disable=not show_bars(progress), unit="batch", smoothing=0.05,
               desc=f"ensemble (resumed after epoch {epoch})" if epoch else "ensemble")
    while True:
        order = torch.argsort(torch.rand(E, n_train, generator=gen), dim=1).to(device)
        idx = torch.gather(member_rows, 1, order)
        model.train()
        losses = []
        for i, b in enumerate(range(0, n_train, cfg.batch_size)):
            if cfg.lr_schedule != "constant":
                for group in opt.param_groups:
                    group["lr"] = cfg.lr_at(epoch * batches + i, budget)
            ib = idx[:, b:b + cfg.batch_size]
            if fused is not None:
                loss = fused(table, ib)
            else:
                loss, _ = model.nll_loss(x_train[ib], y_train[ib])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            losses.append(loss.detach())
            bar.update(1)
        epoch += 1
        model.eval()
        mse = model.mse(x_hold, y_hold)
        improved = (best_mse - mse) / best_mse > cfg.improvement
        if improved.any():
            with torch.no_grad():
                for p, b in zip(per_member, best_state):
                    b[improved] = p[improved]
            best_mse = torch.where(improved, mse, best_mse)
            since_update = 0
        else:
            since_update += 1
        train_loss = float(torch.stack(losses).mean())
        history.append({"epoch": epoch, "train_loss": train_loss, "holdout_mse": mse.tolist(),
                        "time_s": time.perf_counter() - t0,  # summed over kills and resumes
                        "threads": torch.get_num_threads()})  # a resume may run at another count
        bar.set_description(f"ensemble epoch {epoch}" + (f"/{cfg.max_epochs}" if cfg.max_epochs else ""))
        bar.set_postfix(train_loss=f"{train_loss:.4f}", holdout_mse=f"{float(mse.mean()):.5f}")
        if progress and not show_bars(progress):  # a file: one line per epoch instead of bar frames
            log.info("S-MDP epoch %d%s: train loss %.4f, holdout MSE %.5f (%.0f s)", epoch,
                     f"/{cfg.max_epochs}" if cfg.max_epochs else "", train_loss, float(mse.mean()),
                     time.perf_counter() - t0)
        if epoch in snapshot_epochs and since_update < cfg.patience:  # the run goes on: what a run capped here
            # would have returned; before the checkpoint, so a kill while it is handed over redoes the epoch
            hand_over("max_epochs")
        if checkpoint is not None:
            atomic_save({"model": model.state_dict(), "opt": opt.state_dict(), "best_state": best_state,
                         "best_mse": best_mse, "history": history, "epoch": epoch, "since_update": since_update,
                         "elapsed": time.perf_counter() - t0, "generator": gen.get_state()}, checkpoint)
        if since_update >= cfg.patience:
            break
        if cfg.max_epochs is not None and epoch >= cfg.max_epochs:
            stopped_by = "max_epochs"
            break
        if cfg.max_time_s is not None and time.perf_counter() - t0 >= cfg.max_time_s:
            stopped_by = "max_time"
            break
    bar.close()
    if checkpoint is not None:
        Path(checkpoint).unlink(missing_ok=True)
    _load_best(per_member, best_state)  # every member ends with the weights of its best epoch
    if fused is not None:
        fused.release()
    final = _elect(model, x_hold, y_hold)
    report = TrainReport(holdout_mse=final.tolist(), elites=model.elites.tolist(), epochs=epoch,
                         wall_time_s=time.perf_counter() - t0, stopped_by=stopped_by, history=history,
                         num_train=n_train, num_holdout=n_hold, holdout_episodes=held_episodes)
    for cap in snapshot_epochs:
        if cap >= epoch and stopped_by == "early_stopping":  # a run capped there stops where this one did
            hand_over(stopped_by)
        elif cap > epoch:
            log.warning("no snapshot at epoch %d: the training stopped at epoch %d (%s)", cap, epoch, stopped_by)
        elif cap <= resumed_after:  # handed over before the kill, if the process got that far (the caller knows)
            log.info("no snapshot at epoch %d in this process: the training resumed after epoch %d", cap, resumed_after)
    return report


def _episode_holdout(rows: TensorDict, n_hold: int, gen: torch.Generator) -> tuple[torch.Tensor, int, list[int]]:
    """A row order whose first rows are whole episodes, then the other rows shuffled:
    ``(order, rows held out, held-out episode ids)``.

    Episodes are visited in a seeded random order and taken while they fit in ``n_hold`` rows (one that
    would overflow is skipped, the next ones may still fit); at least one episode is held out and at
    least one is kept for training.
    """
    if "episode" not in rows.keys():
        raise ValueError("holdout_unit='episodes' needs an 'episode' entry in the rows; use holdout_unit='rows'")
    episode = rows["episode"].reshape(-1)
    ids, counts = torch.unique(episode, return_counts=True)
    if ids.numel() < 2:
        raise ValueError(f"holdout_unit='episodes' needs at least 2 episodes, the data has {ids.numel()}; "
                         f"use holdout_unit='rows'")
    order = torch.randperm(ids.numel(), generator=gen)
    chosen, total = [], 0
    for k in order.tolist():  # one pass over episodes (not rows), once per training
        if total + int(counts[k]) <= n_hold and len(chosen) < ids.numel() - 1:
            chosen.append(k)
            total += int(counts[k])
    if not chosen:  # every episode is longer than the target: the shortest one
        chosen = [int(torch.argmin(counts))]
    held = ids[torch.tensor(chosen)]
    mask = torch.isin(episode, held)
    hold_rows, train_rows = mask.nonzero().squeeze(-1), (~mask).nonzero().squeeze(-1)
    train_rows = train_rows[torch.randperm(train_rows.numel(), generator=gen)]
    return torch.cat([hold_rows, train_rows]), int(hold_rows.numel()), held.sort().values.tolist()
