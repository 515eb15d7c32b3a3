"""BiES inside ``torchrl.trainers.Trainer``: a population source and a ``TrainerHookBase``.

TorchRL's trainer iterates a data source and calls hooks on every batch. Here
the data source (:class:`ESPopulationCollector`) yields one evaluated
population per ES iteration (a TensorDict of ``[2N]`` candidates with their
``J_r``, ``J_q``, ``J_pen``, ``length``), and :class:`BiESHook`, registered on
``batch_process``, tells the searcher; the loop's own ``log`` callback logs
every iteration with the iteration as step (the trainer's frame-based
interval would skip iterations), and ``pre_steps_log`` puts α and the scores
in the trainer's progress bar. The trainer does no gradient steps
(``optim_steps_per_batch=0``): the ES update is the hook. The hook's
``state_dict`` is the whole search state, so the trainer's checkpoint holds it.

Example:
    >>> trainer = make_es_trainer(loop, iterations=100, logger=logger)  # doctest: +SKIP
    >>> trainer.train()  # doctest: +SKIP
"""
from __future__ import annotations

import warnings
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.trainers import Trainer, TrainerHookBase

from torchrl_bies.trainers.loop import ESLoop

__all__ = ["ESPopulationCollector", "BiESHook", "make_es_trainer"]


class ESPopulationCollector:
    """The trainer's data source: one evaluated population (``[2N]`` candidates) per ES iteration."""

    init_random_frames = 0

    def __init__(self, loop: ESLoop, iterations: int):
        self.loop, self.iterations = loop, iterations

    def __iter__(self):
        while not self.loop.done(self.iterations):
            population = self.loop.ask(self.iterations)
            size = population.candidates.shape[0]
            yield TensorDict({**population.objectives, "candidate": torch.arange(size)}, batch_size=[size])

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        return seed

    def shutdown(self) -> None:
        pass

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state_dict: dict) -> None:
        pass


class BiESHook(TrainerHookBase):
    """Tells the searcher on every population batch and reports the iteration to the trainer's logger."""

    def __init__(self, loop: ESLoop):
        self.loop = loop
        self.last: dict = {}

    def __call__(self, batch: TensorDict) -> TensorDict:
        self.last = self.loop.tell({k: batch[k] for k in batch.keys() if k != "candidate"})
        return batch

    def log(self, batch: TensorDict) -> dict:
        """α and the scores of the last iteration, for the trainer's progress bar (``pre_steps_log``)."""
        shown = {k: float(self.last[k]) for k in ("alpha", "model_score", "eval_score")
                 if self.last.get(k) is not None}
        return {**shown, "log_pbar": True}

    def register(self, trainer: Trainer, name: str = "bies") -> None:
        trainer.register_op("batch_process", self)
        trainer.register_op("pre_steps_log", self.log)
        trainer.register_module(name, self)

    def state_dict(self) -> dict[str, Any]:
        return self.loop.state_dict(with_history=True)  # the trainer's file stands alone

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.loop.load_state_dict(state_dict)


class _NoLoss(torch.nn.Module):
    """ES takes no gradient steps: the trainer's loss slot is empty."""

    def forward(self, td):  # pragma: no cover - never called with optim_steps_per_batch=0
        return TensorDict()


def make_es_trainer(loop: ESLoop, iterations: int, logger=None, progress: bool = True,
                    save_trainer_file=None) -> Trainer:
    """A TorchRL ``Trainer`` that runs ``loop`` for ``iterations`` ES iterations through :class:`BiESHook`.

    ``logger`` is the trainer's own (frame-indexed, for trainer-level hooks); per-iteration metrics go
    through the loop's ``log`` callback. With ``save_trainer_file`` the trainer also writes its own checkpoint (loop state included) every
    iteration; ``trainer.load_from_file(path)`` restores it.
    """
    population = loop.searcher.population_size
    # torchrl 0.14 announces its next checkpoint format on every save; the legacy one is what 0.14 loads
    warnings.filterwarnings("ignore", message=".*CKPT_BACKEND.*", module="torchrl.trainers")
    # intervals are compared with ">": population - 1 acts every iteration
    trainer = Trainer(collector=ESPopulationCollector(loop, iterations), total_frames=iterations * population,
                      frame_skip=1, optim_steps_per_batch=0, loss_module=_NoLoss(), optimizer=None, logger=logger,
                      progress_bar=progress, log_interval=population - 1, save_trainer_interval=population - 1,
                      save_trainer_file=save_trainer_file, auto_log_optim_steps=False)
    if loop.resume():  # continue the trainer's frame count too (progress bar, save schedule)
        trainer.collected_frames = loop.searcher.iteration * population
        trainer._last_save = trainer.collected_frames
    BiESHook(loop).register(trainer)
    return trainer
