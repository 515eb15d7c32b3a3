"""Drivers: the resumable ES loop, its torchrl.trainers.Trainer hook, and MOPO's SAC loop."""
from torchrl_bies.trainers.hook import BiESHook, ESPopulationCollector, make_es_trainer
from torchrl_bies.trainers.loop import ESLoop
from torchrl_bies.trainers.mopo import MOPOConfig, MOPOTrainer

__all__ = ["ESLoop", "MOPOConfig", "MOPOTrainer", "BiESHook", "ESPopulationCollector", "make_es_trainer"]
