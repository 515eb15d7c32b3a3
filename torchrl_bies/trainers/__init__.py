"""Running searchers: the resumable ES loop and its torchrl.trainers.Trainer hook."""
from torchrl_bies.trainers.hook import BiESHook, ESPopulationCollector, make_es_trainer
from torchrl_bies.trainers.loop import ESLoop

__all__ = ["ESLoop", "BiESHook", "ESPopulationCollector", "make_es_trainer"]
