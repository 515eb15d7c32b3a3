# torchrl.record.loggers.TensorboardLogger under the run directory
backend: tensorboard
project: torchrl_bies
